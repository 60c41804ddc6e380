"""Null-space terms [I − J⁺J] z of the generalized scheme (Eqs. 35, 36).

N(J) = I − J⁺J projects an arbitrary joint vector z onto the null space of J,
so it moves neither the end effector (J N z = 0) nor the contact force.  It is
non-zero only for redundant arms (or a task with fewer rows than joints) and
at singular configurations.  The position term acts on z_θ (stacked with its
rate, like the errors), the torque term on z_τ, added at the torque sum.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from hybrid_drake.blocks.control_laws import gain_matrix
from hybrid_drake.blocks.junctions import error_matrix
from hybrid_drake.blocks.kinematics import spatial_jacobian_rows, task_axis_indices
from hybrid_drake.blocks.linear_blocks import LinearBlock
from hybrid_drake.blocks.mappings import JacobianMapping, joint_metric_factor, null_space_projector, range_projector
from hybrid_drake.blocks.pseudoinverse import SingularityPolicy, as_policy

__all__ = ["EffortRedistribution", "JointErrorObjective", "NullSpaceProjection", "PostureObjective",
           "SelfMotionDamping", "effort_cost", "null_space_conditions", "null_space_projector", "posture_reference",
           "static_torque"]


def NullSpaceProjection(num_joints: int, task_size: int, num_stacked: int = 1,
                        policy: SingularityPolicy | None = None) -> JacobianMapping:
    """The block y = [I − J⁺J] z (Eq. 35 with z = z_θ, Eq. 36 with z = z_τ),
    applied to each of ``num_stacked`` stacked joint vectors.  Its ports are
    ``jacobian``, ``signal`` (z) and ``joint_signal``."""
    return JacobianMapping("null_space", num_joints, task_size, None, num_stacked, policy)


def posture_matrices(reference) -> tuple[np.ndarray, np.ndarray]:
    """(D, y0) of z = [θ_ref − θ; −θ̇] = D [θ; θ̇] + y0."""
    reference = np.asarray(reference, dtype=float).reshape(-1)
    n = reference.size
    return -np.eye(2 * n), np.concatenate([reference, np.zeros(n)])


def PostureObjective(reference, name: str = "posture"):
    """A joint-space posture for the null-space input z_θ of Figure 3
    (Eq. 35): [z_θ; ż_θ] = [θ_ref − θ; −θ̇], so the position law adds
    Kp N (θ_ref − θ) − Kv N θ̇ — a posture spring and damper that, through
    N = I − J⁺J, move neither the end effector nor the contact force to first
    order.  ``reference``: θ_ref (rad), e.g. the middle of the joint limits
    (``posture_reference``) or a task's start.  Affine and stateless: a Drake
    ``AffineSystem`` behind named ports.

    .. pydrake_system::

        name: PostureObjective
        input_ports:
        - estimated_state
        output_ports:
        - z_theta
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import AffineSystem

    D, y0 = posture_matrices(reference)
    k = D.shape[1]
    builder = DiagramBuilder()
    affine = builder.AddSystem(AffineSystem(np.zeros((0, 0)), np.zeros((0, k)), np.zeros(0), np.zeros((k, 0)), D, y0))
    affine.set_name(f"{name}_affine")
    builder.ExportInput(affine.get_input_port(), "estimated_state")
    builder.ExportOutput(affine.get_output_port(), "z_theta")
    diagram = builder.Build()
    diagram.set_name(name)
    diagram.reference = np.asarray(reference, dtype=float).reshape(-1)
    return diagram


def posture_reference(plant, fallback) -> np.ndarray:
    """The middle of each joint's position limits; ``fallback`` where a joint
    has no finite limits (a continuous joint)."""
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    finite = np.isfinite(lower) & np.isfinite(upper)
    middle = 0.5 * (np.where(finite, lower, 0.0) + np.where(finite, upper, 0.0))
    return np.where(finite, middle, np.asarray(fallback, dtype=float))


def JointErrorObjective(num_joints: int, gain: float = 1.0, name: str = "joint_error_objective"):
    """The z_θ of Section 5.3.1 that keeps Figure 3 kinematically stable:
    [z_θ; ż_θ] = α [θ_d − θ; θ̇_d − θ̇] = α θ_e (stacked with its rate), the
    paper's example z_θ = θ_e scaled by 0 ≤ α ≤ 1.

    Eq. 48: θ_eᵀ N z_θ = α θ_eᵀ N θ_e ≥ 0 (N = I − J⁺J is a projector).
    Eq. 52: ‖N z_θ‖ = α ‖N θ_e‖ ≤ ‖[I − (SJ)⁺SJ] θ_e‖, since N(J) ⊆ N(SJ)
    makes N = N [I − (SJ)⁺SJ].  θ_d is a joint reference along the task
    (inverse kinematics of x_d, as Zhang–Paul's).  Linear: a ``LinearBlock``.

    .. pydrake_system::

        name: JointErrorObjective
        input_ports:
        - desired_joint_state
        - estimated_state
        output_ports:
        - z_theta
    """
    gain = float(gain)
    if not (0.0 <= gain <= 1.0):
        raise ValueError(f"the joint-error z_θ gain must be in [0, 1] (Eqs. 48 and 52), got {gain}")
    n = 2 * int(num_joints)
    block = LinearBlock(name, [("desired_joint_state", n), ("estimated_state", n)], "z_theta",
                        gain * error_matrix(n))
    block.gain = gain
    return block


def null_space_conditions(J, S, theta_e, z_theta, policy: SingularityPolicy | None = None,
                          joint_metric=None) -> tuple[float, float]:
    """(θ_eᵀ W N z_θ, ‖[I − (SJ)⁺SJ] θ_e‖_W − ‖N z_θ‖_W): Eq. 48's second
    inequality and Eq. 52's margin; both ≥ 0 where they hold.  In the
    controller's joint metric W (``joint_metric``; None: W = I, the paper's
    Euclidean inequalities) the projectors are the controller's,
    N = I − J⁺_W J and (SJ)⁺_W SJ (W-orthogonal), and the inner product and
    norm are W's, ‖y‖²_W = yᵀ W y, with W normalized to det W = 1 as the
    mappings normalize it (``joint_metric_factor``; the signs do not depend on
    the scale).  The projectors take ``policy``'s rank threshold (None:
    ``DEFAULT_POLICY``'s) relative to σ_max(J R⁻¹), without damping."""
    J, theta_e, z_theta = (np.asarray(a, dtype=float) for a in (J, theta_e, z_theta))
    S = np.asarray(S, dtype=float)
    n = J.shape[1]
    exact = as_policy(policy).undamped
    factor = joint_metric_factor(joint_metric)
    R = np.eye(n) if factor is None else factor[0]
    N = null_space_projector(J, policy=exact, metric=factor)
    complement = np.eye(n) - range_projector(J, S, exact, joint_metric)
    return (float((R @ theta_e) @ (R @ N @ z_theta)),
            float(np.linalg.norm(R @ complement @ theta_e) - np.linalg.norm(R @ N @ z_theta)))


def SelfMotionDamping(num_joints: int, name: str = "self_motion_damping"):
    """z_θ = [0; −θ̇]: Figure 3's null-space term as pure damping of the
    self-motion, −Kv N θ̇, with no posture stiffness, so that a z_τ
    (``EffortRedistribution``) chooses where the self-motion settles.

    .. pydrake_system::

        name: SelfMotionDamping
        input_ports:
        - estimated_state
        output_ports:
        - z_theta
    """
    n = int(num_joints)
    D = np.zeros((2 * n, 2 * n))
    D[n:, n:] = -np.eye(n)
    block = LinearBlock(name, [("estimated_state", 2 * n)], "z_theta", D)
    block.rates_only = True           # z_θ depends on θ̇ only (the analysis' undriven directions)
    return block


def effort_weights(plant) -> np.ndarray:
    """1/τ_max,i² from the actuators' effort limits (a joint without a finite
    limit gets the largest finite one, or 1 N·m if none is finite)."""
    limits = np.asarray(plant.GetEffortUpperLimits(), dtype=float)
    finite = np.isfinite(limits) & (limits > 0)
    fill = limits[finite].max() if finite.any() else 1.0
    return 1.0 / np.where(finite, limits, fill) ** 2


def static_torque(plant, context, frame, task_axes, q, wrench) -> np.ndarray:
    """τ_s(θ) = J(θ)ᵀ f − τ_g(θ): the joint torques that hold the arm at rest
    at θ against gravity while it exerts ``wrench`` f (task rows) on the
    environment (Drake's τ_g = the generalized force of gravity)."""
    plant.SetPositions(context, q)
    J = spatial_jacobian_rows(plant, context, frame, task_axis_indices(task_axes))
    return J.T @ wrench - plant.CalcGravityGeneralizedForces(context)


def effort_cost(plant, context, frame, task_axes, q, wrench, weights) -> float:
    """c(θ) = ½ Σ_i (τ_s,i(θ)/τ_max,i)²: how hard the task works the joints
    relative to what each can give."""
    tau = static_torque(plant, context, frame, task_axes, q, wrench)
    return 0.5 * float(tau @ (weights * tau))


class EffortRedistribution(LeafSystem):
    """z_τ of Eq. 36 that redistributes the task's joint torques by each
    joint's capability.

    At rest the motors must give τ_s(θ) = Jᵀf − τ_g(θ) whatever the control
    law; a null-space torque N z_τ cannot change that at a given θ (it has
    no static tip force, (Jᵀ)⁺ N = 0), but it moves the self-motion.  This
    source steers the self-motion down the effort cost c(θ) (``effort_cost``):
    z_τ = Kv v_s with v_s = −γ N ∇c(θ) (saturated at ``max_speed``), so that
    with the self-motion damped by −Kv N θ̇ (``SelfMotionDamping``) the
    self-motion moves at N v_s until N ∇c = 0 — the least effort-weighted
    torque reachable without moving the end effector.  ∇c by central
    differences, updated every ``period`` s (zero-order hold).  A float
    block outside the analysed controller: the linearization sees z_τ = 0.

    .. pydrake_system::

        name: EffortRedistribution
        input_ports:
        - estimated_state
        - desired_force
        output_ports:
        - z_tau
    """

    def __init__(self, plant, end_effector_frame: str, task_axes, damping, rate: float = 100.0,
                 max_speed: float = 0.3, period: float = 0.02):
        super().__init__()
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._frame = plant.GetFrameByName(end_effector_frame)
        self.task_axes = tuple(task_axes)
        n = plant.num_velocities()
        self.num_joints = n
        self.weights = effort_weights(plant)
        self.damping = gain_matrix("kv", damping, n)
        self.rate, self.max_speed = float(rate), float(max_speed)
        if not (self.rate >= 0 and self.max_speed > 0 and period > 0):
            raise ValueError("effort redistribution needs rate >= 0, max_speed > 0 and period > 0")
        self._state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._force = self.DeclareVectorInputPort("desired_force", len(self.task_axes))
        held = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("z_tau", held)

    def gradient(self, q, wrench) -> np.ndarray:
        """∇c(θ) by central differences (step 1e-6 rad)."""
        h = 1e-6
        grad = np.zeros(self.num_joints)
        for i in range(self.num_joints):
            e = np.zeros(self.num_joints)
            e[i] = h
            up, down = (effort_cost(self._plant, self._context, self._frame, self.task_axes, q + s * e, wrench,
                                    self.weights) for s in (1.0, -1.0))
            grad[i] = (up - down) / (2 * h)
        return grad

    def command(self, q, wrench) -> np.ndarray:
        """Kv v_s, v_s = −γ N ∇c saturated at ``max_speed`` (the gradient's
        self-motion part: its range(Jᵀ) part would only be projected away)."""
        self._plant.SetPositions(self._context, q)
        J = spatial_jacobian_rows(self._plant, self._context, self._frame, task_axis_indices(self.task_axes))
        speed = -self.rate * (null_space_projector(J) @ self.gradient(q, wrench))
        norm = np.linalg.norm(speed)
        if norm > self.max_speed:
            speed *= self.max_speed / norm
        return self.damping @ speed

    def _update(self, context, state):
        q = self._state.Eval(context)[: self.num_joints]
        state.get_mutable_vector().SetFromVector(self.command(q, self._force.Eval(context)))
