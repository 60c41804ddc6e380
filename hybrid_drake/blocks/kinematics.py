"""Forward kinematics block: estimated state → task position, velocity, Jacobian.

This is the "Forward Kinematics" and "J" of the paper's Figures 1–4: the
end-effector position x (Eq. 2 linearises it as x_e = J θ_e), its velocity
ẋ = J θ̇ and the task Jacobian J, computed with a ``MultibodyPlant_[T]`` so the
block differentiates under AutoDiffXd.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake.blocks._template import SCALAR_TYPES

TRANSLATIONAL_AXES = {"x": 0, "y": 1, "z": 2}


def plant_for_scalar(plant, T):
    """``plant`` itself for T = float, else ``plant.ToScalarType[T]()``."""
    return plant if T is float else plant.ToScalarType[T]()


def task_axis_indices(task_axes: Sequence) -> tuple[int, ...]:
    """Row indices (0, 1, 2 = x, y, z of the world frame) of the task space."""
    indices = []
    for axis in task_axes:
        index = TRANSLATIONAL_AXES.get(axis, axis) if isinstance(axis, str) else axis
        if index not in (0, 1, 2):
            raise ValueError(f"task axis {axis!r} is not one of x, y, z (0, 1, 2); rotational task rows are not supported yet")
        indices.append(int(index))
    if len(set(indices)) != len(indices) or not indices:
        raise ValueError(f"task axes must be distinct and non-empty, got {list(task_axes)}")
    return tuple(indices)


@TemplateSystem.define("TaskKinematics_", T_list=SCALAR_TYPES)
def TaskKinematics_(T):
    class Impl(LeafSystem_[T]):
        """Task-space kinematics of the end-effector frame E of ``plant``.

        Outputs ``task_state`` = [x; ẋ] with x = p_WE (the selected rows of the
        position of E's origin in the world W, m of them) and ẋ = J θ̇, and
        ``jacobian`` = J (m x n, flattened row-major), J = ∂x/∂θ (Eq. 2).
        Stateless: in a discrete loop it is evaluated on the sampled state,
        its zero-order-hold form is itself.

        .. pydrake_system::

            name: TaskKinematics
            input_ports:
            - estimated_state
            output_ports:
            - task_state
            - jacobian

        Args:
            plant: a finalized ``MultibodyPlant`` (double) of the arm alone, as
                in Drake's InverseDynamicsController; the block converts it.
            end_effector_frame: the name of frame E.
            task_axes: which world axes form the task space, e.g. ("x", "y").
        """

        def _construct(self, plant, end_effector_frame: str = "end_effector", task_axes=("x", "y"), converter=None):
            LeafSystem_[T].__init__(self, converter)
            if plant.num_positions() != plant.num_velocities():
                raise ValueError("TaskKinematics needs a plant with as many positions as velocities")
            self.source_plant = plant
            self.end_effector_frame = end_effector_frame
            self.task_axes = task_axis_indices(task_axes)
            self._plant = plant_for_scalar(plant, T)
            self._plant_context = self._plant.CreateDefaultContext()
            self._frame_E = self._plant.GetFrameByName(end_effector_frame)
            self._world, self._origin, self._rows = self._plant.world_frame(), np.zeros(3), list(self.task_axes)
            # Contiguous rows (x, y) are a basic slice: no index array per call.
            first = self.task_axes[0]
            contiguous = list(self.task_axes) == list(range(first, first + len(self.task_axes)))
            self._rows = slice(first, first + len(self.task_axes)) if contiguous else self._rows
            self.num_joints = plant.num_velocities()
            self.task_size = len(self.task_axes)
            n, m = self.num_joints, self.task_size
            self._state = self.DeclareVectorInputPort("estimated_state", 2 * n)
            # x, ẋ and J come from one kinematics pass, cached per context.
            self._cache = self.DeclareCacheEntry(
                "task kinematics", ValueProducer(allocate=lambda: AbstractValue.Make(None),
                                                 calc=self._calc_kinematics),
                {self._state.ticket()})
            self.DeclareVectorOutputPort("task_state", 2 * m, self._calc_task_state,
                                         {self._cache.ticket()})
            self.DeclareVectorOutputPort("jacobian", m * n, self._calc_jacobian, {self._cache.ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.source_plant, other.end_effector_frame, other.task_axes, converter=converter)

        def _calc_kinematics(self, context, value):
            task_state, J = task_kinematics(self._plant, self._plant_context, self._frame_E, self._rows,
                                            self._state.Eval(context), self.num_joints)
            value.set_value((task_state, J.reshape(-1)))

        def evaluate(self, inputs: dict, state=None) -> dict:
            task_state, J = task_kinematics(self._plant, self._plant_context, self._frame_E, self._rows,
                                            inputs["estimated_state"], self.num_joints)
            return {"task_state": task_state, "jacobian": J.reshape(-1)}

        def _calc_task_state(self, context, output):
            output.SetFromVector(self._cache.Eval(context)[0])

        def _calc_jacobian(self, context, output):
            output.SetFromVector(self._cache.Eval(context)[1])

    return Impl


TaskKinematics = TaskKinematics_[None]


def task_kinematics(plant, plant_context, frame_E, rows, state, num_joints: int):
    """([x; ẋ], J): the ``rows`` of p_WE and J = ∂p_WE/∂θ at ``state``, and
    ẋ = J θ̇."""
    world = plant.world_frame()
    origin = np.zeros(3)
    plant.SetPositionsAndVelocities(plant_context, state)
    p_WE = plant.CalcPointsPositions(plant_context, frame_E, origin, world)[rows, 0]
    J = plant.CalcJacobianTranslationalVelocity(plant_context, JacobianWrtVariable.kV, frame_E, origin, world,
                                                world)[rows, :]
    return np.concatenate([p_WE, J @ state[num_joints:]]), J


def inverse_kinematics(plant, targets, q_start, end_effector_frame: str = "end_effector",
                       task_axes=("x", "y"), tolerance: float = 1e-12, max_iterations: int = 50,
                       strict: bool = True) -> np.ndarray:
    """Joint angles whose task position x(θ) is each row of ``targets``, by
    Newton steps θ ← θ + J⁺(x_target − x), each solve starting from the
    previous one (so a path keeps its branch).  Raises ValueError if a target
    is not reached, unless ``strict`` is False: then the last iterate (for a
    target beyond reach, the nearest stretched pose)."""
    from hybrid_drake.blocks.mappings import pseudoinverse

    rows = list(task_axis_indices(task_axes))
    context = plant.CreateDefaultContext()
    frame, world = plant.GetFrameByName(end_effector_frame), plant.world_frame()
    q = np.asarray(q_start, dtype=float).copy()
    solutions = []
    for target in np.atleast_2d(targets):
        for _ in range(max_iterations):
            plant.SetPositions(context, q)
            x = plant.CalcPointsPositions(context, frame, np.zeros(3), world)[rows, 0]
            error = target - x
            if np.linalg.norm(error) < tolerance:
                break
            J = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kQDot, frame, np.zeros(3),
                                                        world, world)[rows, :]
            q = q + pseudoinverse(J) @ error
        else:
            if strict:
                raise ValueError(f"inverse kinematics did not reach {target} (left {np.linalg.norm(error):.2e} m)")
        solutions.append(q.copy())
    return np.array(solutions)


def forward_kinematics(plant, q, end_effector_frame: str = "end_effector", task_axes=("x", "y")) -> np.ndarray:
    """x(θ): the task rows of the end-effector position at joint angles q."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    p = plant.CalcPointsPositions(context, plant.GetFrameByName(end_effector_frame), np.zeros(3),
                                  plant.world_frame())[:, 0]
    return p[list(task_axis_indices(task_axes))]
