"""An arm's kinematic tree as plain arrays, for the fused engine's kernel.

``chain_model(plant, frame_E)`` reads a finalized ``MultibodyPlant`` (the
controller's arm model) into the arrays ``kernel.chain_kinematics`` walks:
per body, in topological order, its parent, its joint's kind (weld,
revolute, prismatic), coordinate, frames (X_PF on the parent, a weld's own
X_FM folded into it; X_BM on the body) and axis, its mass and centre of mass, the gravity vector, and the
end-effector frame E's pose on its body.  The kernel then computes R_WE,
p_WE, E's spatial Jacobian and the gravity torque inside its one call per
tick (where it is compiled) instead of four calls into Drake.

It returns None for what the kernel does not model — a joint of another
kind (ball, planar, floating, screw ...), positions that are not the
velocities (q̇ ≠ v), gravity disabled for some of the bodies' model
instances — and the fused engine then asks Drake (``task_kinematics``).
The masses and frames are the plant's defaults (the controller's own model,
whose context is never changed).  tests/test_engines.py checks the kernel's kinematics against Drake's, arm
by arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.tree import BodyIndex

from hybrid_drake.engines import kernel

_KINDS = {"weld": kernel.WELD, "revolute": kernel.REVOLUTE, "prismatic": kernel.PRISMATIC}


@dataclass(frozen=True)
class ChainModel:
    """The arrays of ``kernel.chain_kinematics`` (see the module doc)."""

    parent: np.ndarray          # int, -1: the world
    joint_type: np.ndarray      # kernel.WELD / REVOLUTE / PRISMATIC
    coordinate: np.ndarray      # the joint's q (= v) index, 0 for a weld
    R_PF: np.ndarray            # (bodies, 3, 3)
    p_PF: np.ndarray            # (bodies, 3)
    R_MB: np.ndarray            # (bodies, 3, 3): X_MB = X_BM⁻¹
    p_MB: np.ndarray
    axis: np.ndarray            # (bodies, 3), in F; zero for a weld
    mass: np.ndarray            # (bodies,), zero where gravity is off
    com: np.ndarray             # (bodies, 3), in the body's frame
    end_body: int
    R_BE: np.ndarray
    p_BE: np.ndarray
    gravity: np.ndarray         # (3,), world

    def kinematics(self, q: np.ndarray, num_joints: int, compiled: bool | None = None):
        """(R_WE, p_WE, J (6 x n, [ω; v], world), τ_g) at q
        (``kernel.chain_kinematics``, ``compiled`` as ``kernel.variant``'s;
        None: ``kernel.COMPILED``)."""
        functions = kernel.variant(kernel.COMPILED if compiled is None else compiled)
        return functions.chain_kinematics(np.ascontiguousarray(q, dtype=float), self.parent, self.joint_type,
                                       self.coordinate, self.R_PF, self.p_PF, self.R_MB, self.p_MB, self.axis,
                                       self.mass, self.com, self.end_body, self.R_BE, self.p_BE, self.gravity,
                                       int(num_joints))


def chain_model(plant, frame_E) -> ChainModel | None:
    """``plant``'s bodies and joints as a ``ChainModel`` with E =
    ``frame_E``, or None where the kernel does not model the plant (module
    doc)."""
    if plant.num_positions() != plant.num_velocities():
        return None
    joints = {}
    for index in plant.GetJointIndices():       # (a removed joint leaves a gap in the indices)
        joint = plant.get_joint(index)
        kind = _KINDS.get(joint.type_name())
        if kind is None:
            return None
        if joint.num_velocities() and joint.position_start() != joint.velocity_start():
            return None
        joints[int(joint.child_body().index())] = (joint, kind)
    world = int(plant.world_body().index())
    children: dict[int, list[int]] = {}
    for child, (joint, _) in joints.items():
        children.setdefault(int(joint.parent_body().index()), []).append(child)
    order, frontier = [], [world]
    while frontier:                       # breadth first from the world: parents before children
        body = frontier.pop(0)
        for child in sorted(children.get(body, [])):
            order.append(child)
            frontier.append(child)
    if len(order) != plant.num_bodies() - 1:
        return None
    position = {body: k for k, body in enumerate(order)}
    field = plant.gravity_field()
    count = len(order)
    parent = np.full(count, -1, dtype=np.int64)
    joint_type = np.zeros(count, dtype=np.int64)
    coordinate = np.zeros(count, dtype=np.int64)
    R_PF, R_MB = np.zeros((count, 3, 3)), np.zeros((count, 3, 3))
    p_PF, p_MB, axis, com = (np.zeros((count, 3)) for _ in range(4))
    mass = np.zeros(count)
    for k, body_index in enumerate(order):
        joint, kind = joints[body_index]
        body = plant.get_body(BodyIndex(body_index))
        parent_index = int(joint.parent_body().index())
        parent[k] = -1 if parent_index == world else position[parent_index]
        joint_type[k] = kind
        X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
        if kind == kernel.WELD:                 # a weld's own X_FM (WeldFrames' X_PC), folded into X_PF
            X_PF = X_PF @ joint.X_FM()
        X_MB = joint.frame_on_child().GetFixedPoseInBodyFrame().inverse()
        R_PF[k], p_PF[k] = X_PF.rotation().matrix(), X_PF.translation()
        R_MB[k], p_MB[k] = X_MB.rotation().matrix(), X_MB.translation()
        if kind == kernel.REVOLUTE:
            axis[k], coordinate[k] = joint.revolute_axis(), joint.position_start()
        elif kind == kernel.PRISMATIC:
            axis[k], coordinate[k] = joint.translation_axis(), joint.position_start()
        if field.is_enabled(body.model_instance()):
            mass[k] = body.default_mass()
        com[k] = body.default_com()
    X_BE = frame_E.GetFixedPoseInBodyFrame()
    end = int(frame_E.body().index())
    if end == world:
        return None
    return ChainModel(parent, joint_type, coordinate, R_PF, p_PF, R_MB, p_MB, axis, mass, com, position[end],
                      X_BE.rotation().matrix(), np.asarray(X_BE.translation(), dtype=float),
                      np.asarray(field.gravity_vector(), dtype=float).reshape(3))
