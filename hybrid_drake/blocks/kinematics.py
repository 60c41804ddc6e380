"""Forward kinematics block: estimated state → task position, velocity, Jacobian.

This is the "Forward Kinematics" and "J" of the paper's Figures 1–4: the
end-effector position x (Eq. 2 linearises it as x_e = J θ_e), its velocity
ẋ = J θ̇ and the task Jacobian J, computed with a ``MultibodyPlant_[T]`` so the
block differentiates under AutoDiffXd.

Task rows are any subset of Drake's spatial-velocity order [ω; v] of the
end-effector frame E in the world, named ``rx ry rz x y z`` (or indices
0…5): translational rows are p_WE, rotational rows the rotation vector of
R_WE (``hybrid_drake.blocks.orientation``), and J the matching rows of
``CalcJacobianSpatialVelocity`` (world axes, about E's origin).
"""

from __future__ import annotations


import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake.blocks._template import SCALAR_TYPES
from hybrid_drake.blocks.axes import SPATIAL_AXES, rotational_rows, task_axis_indices  # noqa: F401  (re-exported)
from hybrid_drake.blocks.orientation import orientation_error, rotation_matrix, rotation_vector
from hybrid_drake.blocks.pseudoinverse import pseudoinverse


def plant_for_scalar(plant, T):
    """``plant`` itself for T = float, else ``plant.ToScalarType[T]()``."""
    return plant if T is float else plant.ToScalarType[T]()


@TemplateSystem.define("TaskKinematics_", T_list=SCALAR_TYPES)
def TaskKinematics_(T):
    class Impl(LeafSystem_[T]):
        """Task-space kinematics of the end-effector frame E of ``plant``.

        Outputs ``task_state`` = [x; ẋ] with x the task rows of [r_WE; p_WE]
        (m of them: the rotation vector and the position of E's origin in
        the world W) and ẋ = J θ̇; ``jacobian`` = J (m x n, flattened
        row-major), the task rows of E's spatial Jacobian (Eq. 2); and
        ``orientation`` = R_WE (3 x 3, row-major), which the pose-error
        junction needs for rotational rows.  Stateless: in a discrete loop
        it is evaluated on the sampled state, its zero-order-hold form is
        itself.

        .. pydrake_system::

            name: TaskKinematics
            input_ports:
            - estimated_state
            output_ports:
            - task_state
            - jacobian
            - orientation

        Args:
            plant: a finalized ``MultibodyPlant`` (double) of the arm alone, as
                in Drake's InverseDynamicsController; the block converts it.
            end_effector_frame: the name of frame E.
            task_axes: the task rows, e.g. ("x", "y") or
                ("rx", "ry", "rz", "x", "y", "z") (``task_axis_indices``).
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
            self._rows = task_rows(self.task_axes)
            self.num_joints = plant.num_velocities()
            self.task_size = len(self.task_axes)
            n, m = self.num_joints, self.task_size
            self._state = self.DeclareVectorInputPort("estimated_state", 2 * n)
            # x, ẋ, J and R_WE come from one kinematics pass, cached per context.
            self._cache = self.DeclareCacheEntry(
                "task kinematics", ValueProducer(allocate=lambda: AbstractValue.Make(None),
                                                 calc=self._calc_kinematics),
                {self._state.ticket()})
            self.DeclareVectorOutputPort("task_state", 2 * m, self._calc_task_state,
                                         {self._cache.ticket()})
            self.DeclareVectorOutputPort("jacobian", m * n, self._calc_jacobian, {self._cache.ticket()})
            self.DeclareVectorOutputPort("orientation", 9, self._calc_orientation, {self._cache.ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.source_plant, other.end_effector_frame, other.task_axes, converter=converter)

        def _kinematics(self, state):
            return task_kinematics(self._plant, self._plant_context, self._frame_E, self._rows, state,
                                   self.num_joints)

        def _calc_kinematics(self, context, value):
            task_state, J, R = self._kinematics(self._state.Eval(context))
            value.set_value((task_state, J.reshape(-1), R))

        def evaluate(self, inputs: dict, state=None) -> dict:
            task_state, J, R = self._kinematics(inputs["estimated_state"])
            return {"task_state": task_state, "jacobian": J.reshape(-1), "orientation": R}

        def _calc_task_state(self, context, output):
            output.SetFromVector(self._cache.Eval(context)[0])

        def _calc_jacobian(self, context, output):
            output.SetFromVector(self._cache.Eval(context)[1])

        def _calc_orientation(self, context, output):
            R = self._cache.Eval(context)[2]
            if R is None:        # translational rows only: R_WE was not needed, compute it now
                self._plant.SetPositionsAndVelocities(self._plant_context, self._state.Eval(context))
                R = self._plant.CalcRelativeRotationMatrix(self._plant_context, self._plant.world_frame(),
                                                           self._frame_E).matrix().reshape(-1)
            output.SetFromVector(R)

    return Impl


TaskKinematics = TaskKinematics_[None]


def task_rows(task_axes):
    """How ``task_kinematics`` picks the rows: (translational rows of p_WE as
    a slice or list, None) when all rows are translational, else (None,
    spatial rows as a slice or list).  Contiguous rows are a basic slice:
    no index array per call."""
    axes = list(task_axes)
    translational = min(axes) >= 3
    rows = [a - 3 for a in axes] if translational else axes
    if rows == list(range(rows[0], rows[0] + len(rows))):
        rows = slice(rows[0], rows[0] + len(rows))
    return (rows, None) if translational else (None, rows)


def task_kinematics(plant, plant_context, frame_E, rows, state, num_joints: int):
    """([x; ẋ], J, R_WE flattened or None) at ``state``: the task rows
    (``task_rows``) of [r_WE; p_WE] and of E's spatial Jacobian, and
    ẋ = J θ̇.  With translational rows only, R_WE is not computed (None)."""
    world = plant.world_frame()
    origin = np.zeros(3)
    plant.SetPositionsAndVelocities(plant_context, state)
    translational, spatial = rows
    if spatial is None:
        x = plant.CalcPointsPositions(plant_context, frame_E, origin, world)[translational, 0]
        J = plant.CalcJacobianTranslationalVelocity(plant_context, JacobianWrtVariable.kV, frame_E, origin, world,
                                                    world)[translational, :]
        R = None
    else:
        X_WE = plant.CalcRelativeTransform(plant_context, world, frame_E)
        R_WE = X_WE.rotation().matrix()
        x = np.concatenate([rotation_vector(R_WE), X_WE.translation()])[spatial]
        J = plant.CalcJacobianSpatialVelocity(plant_context, JacobianWrtVariable.kV, frame_E, origin, world,
                                              world)[spatial, :]
        R = R_WE.reshape(-1)
    return np.concatenate([x, J @ state[num_joints:]]), J, R


def spatial_jacobian_rows(plant, context, frame, axes) -> np.ndarray:
    """Float J: the task rows ``axes`` (spatial indices) of the spatial
    Jacobian of ``frame``'s origin at the context's configuration (w.r.t. q̇,
    which is θ̇ for the arms here)."""
    world = plant.world_frame()
    return plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kQDot, frame, np.zeros(3), world,
                                             world)[list(axes), :]


def _pose_and_jacobian(plant, context, frame, axes):
    """Float (R_WE, [r_WE; p_WE] rows, J rows w.r.t. q̇) for the kinematics tools below."""
    X = plant.CalcRelativeTransform(context, plant.world_frame(), frame)
    R = X.rotation().matrix()
    x = np.concatenate([rotation_vector(R), X.translation()])[axes]
    return R, x, spatial_jacobian_rows(plant, context, frame, axes)


def task_error(target, x, R, axes) -> np.ndarray:
    """target − x in the task rows, rotational rows as the rotation vector
    of R_d Rᵀ (``hybrid_drake.blocks.orientation``); R_d from the target's
    rotational rows, the missing ones taken from x's."""
    error = np.asarray(target) - x
    rotational = [i for i, a in enumerate(axes) if a < 3]
    if rotational:
        # All three rows: R_d from the target alone; fewer: the missing ones
        # from the measured orientation (its rotation vector, only then).
        r_d = np.zeros(3, dtype=error.dtype) if len(rotational) == 3 else rotation_vector(R).astype(error.dtype)
        for i in rotational:
            r_d[axes[i]] = target[i]
        e = orientation_error(rotation_matrix(r_d), R)
        error[rotational] = e[[axes[i] for i in rotational]]
    return error


class UnreachableError(ValueError):
    """``inverse_kinematics`` did not reach a target (beyond reach, or a
    singular branch): a property of the task there, not bad input."""


def inverse_kinematics(plant, targets, q_start, end_effector_frame: str = "end_effector",
                       task_axes=("x", "y"), tolerance: float = 1e-12, max_iterations: int = 50,
                       strict: bool = True) -> np.ndarray:
    """Joint angles whose task coordinates x(θ) are each row of ``targets``,
    by Newton steps θ ← θ + J⁺ e (e = ``task_error``), each solve starting
    from the previous one (so a path keeps its branch).  Raises ValueError if
    a target is not reached (``UnreachableError``), unless ``strict`` is False: then the last
    iterate (for a target beyond reach, the nearest stretched pose)."""
    axes = list(task_axis_indices(task_axes))
    context = plant.CreateDefaultContext()
    frame = plant.GetFrameByName(end_effector_frame)
    q = np.asarray(q_start, dtype=float).copy()
    solutions = []
    for target in np.atleast_2d(targets):
        for _ in range(max_iterations):
            plant.SetPositions(context, q)
            R, x, J = _pose_and_jacobian(plant, context, frame, axes)
            error = task_error(target, x, R, axes)
            if np.linalg.norm(error) < tolerance:
                break
            q = q + pseudoinverse(J) @ error
        else:
            if strict:
                raise UnreachableError(f"inverse kinematics did not reach {target} (left {np.linalg.norm(error):.2e})")
        solutions.append(q.copy())
    return np.array(solutions)


def task_pose_and_jacobian(plant, context, q, end_effector_frame: str = "end_effector",
                           task_axes=("x", "y")) -> tuple[np.ndarray, np.ndarray]:
    """(x(θ), J(θ)) of ``forward_kinematics`` and ``task_jacobian`` at q, in
    ``context`` (a context of ``plant``, reused: its positions are set to q)."""
    plant.SetPositions(context, q)
    return _pose_and_jacobian(plant, context, plant.GetFrameByName(end_effector_frame),
                              list(task_axis_indices(task_axes)))[1:]


def forward_kinematics(plant, q, end_effector_frame: str = "end_effector", task_axes=("x", "y")) -> np.ndarray:
    """x(θ): the task rows of [r_WE; p_WE] at joint angles q."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return _pose_and_jacobian(plant, context, plant.GetFrameByName(end_effector_frame),
                              list(task_axis_indices(task_axes)))[1]


def task_jacobian(plant, q, end_effector_frame: str = "end_effector", task_axes=("x", "y")) -> np.ndarray:
    """J(θ): the task rows of E's spatial Jacobian (w.r.t. θ̇) at q."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return _pose_and_jacobian(plant, context, plant.GetFrameByName(end_effector_frame),
                              list(task_axis_indices(task_axes)))[2]
