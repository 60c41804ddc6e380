"""Khatib's operational-space formulation with selection: the fifth scheme.

O. Khatib, "A unified approach for motion and force control of robot
manipulators: the operational space formulation", IEEE J. Robotics and
Automation RA-3(1), 1987 (equation numbers below as secondary summaries of
the paper give them).  With the task-space inertia (his Eqs. 18, 51)

    Λ = (J M⁻¹ Jᵀ)⁻¹,

the dynamically consistent inverse J̄ = M⁻¹ Jᵀ Λ (Eq. 52) and the unified
motion/force law (Eqs. 28, 30–31: Γ = Jᵀ F, F_motion = Λ F*_motion) with the
selection S (motion in range S, force in range S⊥ = I − S), the joint torque
is

    τ = Jᵀ (Λ S (K_x x_e + D_x ẋ_e) + S⊥ w) + N_dᵀ τ_posture,
    N_dᵀ = I − Jᵀ J̄ᵀ          (the decomposition of Eq. 55),
    τ_posture = M (k_p,null (θ_ref − θ) − k_d,null θ̇),

with w the force command of the existing closed-loop force law
(``ForceControlLaw``: feedforward, PI and active damping in range S⊥, after
S⊥ as in Figure 4's force path).  Gravity compensation is added at the
torque sum as for every scheme.  Coriolis and centrifugal compensation
(Khatib's μ) is left out: it is second order in the velocities, so the
linearization does not see it; at the speeds of the tasks it is small.

With decoupling, the position-controlled directions behave as unit masses,
S ẍ = S (K_x x_e + D_x ẋ_e) (at rest; in free space the force-controlled
directions are free: their modes are zero), so the closed loop's roots are
those of s² + D s + K in each of them, whatever the configuration.  Without
decoupling (Λ = I, Isaac Lab's ``inertial_dynamics_decoupling=False``) the
loop is M θ̈ = −Jᵀ S (K J δθ + D J δθ̇), roots from
[[0, I], [−M⁻¹JᵀSKJ, −M⁻¹JᵀSDJ]].  N_dᵀ τ_0 produces no task acceleration
(J M⁻¹ N_dᵀ = 0), which the static projector I − J⁺J does not guarantee.

What the paper's Figures 1–4 lack and this scheme has: the arm's dynamics
(M) in the controller — the figures map errors kinematically (J⁻¹, (SJ)⁺,
Jᵀ) and leave the inertia to the joint PD gains, so the closed loop's modes
move with the configuration; a null-space projector that is dynamically
consistent; and Λ-scaled gains whose units do not mix per row.  What Isaac
Lab's operational-space controller lacks and this one has: a closed-loop
force law (its wrench command is open loop or P only) and stability proved
by Drake's linearization of the closed loop (``ClosedLoopLinearizer``).

Options (``OperationalSpaceOptions``, in ``HybridGains.operational_space``)
map onto Isaac Lab's: motion and wrench axes in a task frame = the
selection S = R diag(s) Rᵀ and S⊥; ``inertial_decoupling``; gravity
compensation (automatic in ``MakeHybridController``); ``null_space_posture``
with θ_ref; stiffness K_x and damping ratio ζ per task direction.

Invariance.  A length unit m → mm scales translational task rows
(T = diag(1, 1000, 1000) on [φ; x; y]); twists referred to an origin moved
by r mix φ into x, y (v' = v + ω × r); wrenches go as w' = T⁻ᵀ w.  Which
joint outputs change (position path θ_es or the motion torque; the force
torque), no damping active, full-rank task (tests/test_operational_space.py)::

    rows, selection                 change   J⁻¹S, J⁻¹SJ, Λ S    (SJ)⁺
    x, y of a point (the blocks)    both     nothing             nothing
    [φ; x; y], axes, φ position     unit     nothing             nothing
                                    origin   position, force     force
    [φ; x; y], axes, φ torque       unit     nothing             nothing
                                    origin   position, force     position, force
    [φ; x; y], mixed φ/x direction  unit     position, force     position, force

The Λ-orthogonal selection S_Λ = E(EᵀΛE)⁻¹EᵀΛ with the wrench selection
(I − S_Λ)ᵀ makes this law (and the weighted inverse with W_x = Λ, W_q = M)
change with neither, since Λ' = T⁻ᵀ Λ T⁻¹ (Duffy 1990's critique answered
by a metric).  The singularity policy's damping is in the units of the
singular values and depends on the unit in every scheme.

Singularity policy of Λ: B = J M^{-1/2} (M = RᵀR, B = J R⁻¹) is inverted
with the controller's rank threshold relative to σ_max(B) — the whole
Jacobian in the joint metric M, the one scale of
``hybrid_drake.blocks.pseudoinverse`` — and the options' own damping
(``inertia_damping``, ``inertia_damping_threshold``; B's singular values are
in 1/√kg for translational rows, so ``--damping`` (m/rad) does not apply to
it).  ``inertia_damping`` says which λ acts at a configuration.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake.blocks._template import SCALAR_TYPES
from hybrid_drake.blocks.control_laws import gain_vector
from hybrid_drake.blocks.kinematics import plant_for_scalar
from hybrid_drake.blocks.pseudoinverse import UNDAMPED, SingularityPolicy, as_policy, pseudoinverse
from hybrid_drake.blocks.selection import flat_matrix, validate_projection
from hybrid_drake.blocks.weighted_inverse import dynamically_consistent_inverse, metric_factor


@dataclass(frozen=True)
class OperationalSpaceOptions:
    """Options of the operational-space scheme.

    stiffness: K_x per task direction (a scalar, one per task axis, or an
        m x m symmetric matrix, e.g. R diag(k) Rᵀ in a rotated task frame):
        1/s² with inertial decoupling (Λ scales it: an acceleration per
        metre), N/m without.  damping: D_x likewise (1/s or N·s/m); None:
        D_x = 2 ζ K_x^{1/2} with ζ = ``damping_ratio`` (critical at 1, exact
        with decoupling).  Default 900 1/s² (ω = 30 rad/s) and ζ = 1, chosen
        on the two-link wall slide.
    inertial_decoupling: Λ = (J M⁻¹ Jᵀ)⁻¹ (True) or Λ = I (False, Isaac
        Lab's default).
    null_space_posture: add N_dᵀ M (k_p (θ_ref − θ) − k_d θ̇); θ_ref is
        ``posture`` or, if None, the loop's posture (``BuildClosedLoop``'s
        ``posture``); with neither the posture term is off.
        posture_stiffness k_p (1/s²) and damping ratio (k_d = 2 ζ √k_p).
    inertia_damping, inertia_damping_threshold: the singularity policy of Λ
        (its rank threshold is the controller's, relative to σ_max(J M^{-1/2})):
        damped least squares on the singular values of J M^{-1/2} (units
        1/√kg for translational rows, 1/(√kg·m) for rotational ones), λ =
        0.025 growing where σ_min < ε = 0.05, so Λ stays bounded
        (|Λ| ≤ 1/(4λ²)) at a stretched arm.
    """

    stiffness: float | Sequence = 900.0
    damping_ratio: float = 1.0
    damping: float | Sequence | None = None
    inertial_decoupling: bool = True
    null_space_posture: bool = True
    posture: Sequence[float] | None = None
    posture_stiffness: float | Sequence[float] = 100.0
    posture_damping_ratio: float = 1.0
    inertia_damping: float = 0.025
    inertia_damping_threshold: float = 0.05

    def task_gains(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """(K_x, D_x) as m x m matrices."""
        K = task_gain_matrix("operational-space stiffness", self.stiffness, m)
        if self.damping is not None:
            return K, task_gain_matrix("operational-space damping", self.damping, m)
        zeta = gain_vector("operational-space damping ratio", self.damping_ratio, 1, "values")[0]
        w, V = np.linalg.eigh(K)
        return K, 2.0 * zeta * (V * np.sqrt(np.maximum(w, 0.0))) @ V.T

    def posture_gains(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(k_p, k_d) per joint of the null-space posture."""
        kp = gain_vector("posture stiffness", self.posture_stiffness, n)
        zeta = gain_vector("posture damping ratio", self.posture_damping_ratio, 1, "values")[0]
        return kp, 2.0 * zeta * np.sqrt(kp)

    def inertia_policy(self, policy: SingularityPolicy | None) -> SingularityPolicy:
        """Λ's policy: the rcond of ``policy`` (None: ``DEFAULT_POLICY``'s)
        with these options' damping."""
        return SingularityPolicy(as_policy(policy).rcond, self.inertia_damping, self.inertia_damping_threshold)

    def with_posture(self, posture) -> "OperationalSpaceOptions":
        """These options with θ_ref = ``posture`` unless one is set already."""
        if self.posture is not None or posture is None:
            return self
        return dataclasses.replace(self, posture=tuple(float(p) for p in np.ravel(posture)))


def task_gain_matrix(name: str, value, m: int) -> np.ndarray:
    """A task-space gain as an m x m symmetric positive semidefinite matrix
    from a scalar, m diagonal entries or the matrix itself."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 2:
        if array.shape != (m, m) or not np.allclose(array, array.T) or not np.all(np.isfinite(array)):
            raise ValueError(f"{name} must be a symmetric {m}x{m} matrix, got {array.tolist()}")
        if np.min(np.linalg.eigvalsh(array)) < -1e-12:
            raise ValueError(f"{name} must be positive semidefinite")
        return 0.5 * (array + array.T)
    return np.diag(gain_vector(name, value, m, "task directions"))


def task_space_inertia(J, M, policy=UNDAMPED):
    """Λ = (J M⁻¹ Jᵀ)⁻¹ = B⁺ᵀ B⁺ with B = J R⁻¹, M = Rᵀ R (Khatib Eq. 51),
    through ``policy`` on B's singular values (threshold relative to σ_max(B);
    default ``UNDAMPED``, None ``DEFAULT_POLICY``): bounded (damped) or
    truncated (rank threshold) near singular configurations.  Float or
    AutoDiffXd."""
    _, R_inverse = metric_factor(M)
    B_plus = pseudoinverse(J @ R_inverse, policy)
    return B_plus.T @ B_plus


def inertia_damping(J, M, policy) -> float:
    """λ that ``policy`` (Λ's: ``OperationalSpaceOptions.inertia_policy``)
    applies to B = J M^{-1/2} at this configuration (1/√kg; 0: not active)."""
    _, R_inverse = metric_factor(np.asarray(M, dtype=float))
    return as_policy(policy).damping_at(np.asarray(J, dtype=float) @ R_inverse)


def dynamically_consistent_null_space(J, M, policy=UNDAMPED):
    """N_dᵀ = I − Jᵀ J̄ᵀ, J̄ = M⁻¹JᵀΛ (Khatib Eq. 55; the policy's rank
    threshold, no damping, so N_d stays a projector): J M⁻¹ N_dᵀ = 0."""
    J_bar = dynamically_consistent_inverse(J, M, as_policy(policy).undamped)
    return np.eye(J.shape[1]) - J.T @ J_bar.T


def operational_space_torque(M, J, S, K, D, position_error, force_command, *, decoupling: bool = True,
                             policy=UNDAMPED, posture=None, state=None, posture_gains=None):
    """τ = Jᵀ(Λ S (K x_e + D ẋ_e) + S⊥ᵀ w) + N_dᵀ M (k_p (θ_ref − θ) − k_d θ̇)
    (see the module doc), float or AutoDiffXd.  ``position_error`` =
    [x_e; ẋ_e], ``force_command`` = w; ``posture`` θ_ref (None: no posture
    term), ``state`` [θ; θ̇] and ``posture_gains`` (k_p, k_d) with it.

    S⊥ᵀ = (I − S)ᵀ selects wrenches: for the orthogonal S of the blocks it is
    S⊥ itself; for a non-orthogonal S (e.g. Λ-orthogonal, S_Λ =
    E(EᵀΛE)⁻¹EᵀΛ) it is the dual that transforms with the coordinates as a
    wrench does (T⁻ᵀ S⊥ᵀ Tᵀ)."""
    m, n = J.shape
    x_e, xdot_e = position_error[:m], position_error[m:]
    command = S @ (K @ x_e + D @ xdot_e)
    if decoupling:
        command = task_space_inertia(J, M, policy) @ command
    tau = J.T @ (command + (np.eye(m) - S).T @ force_command)
    if posture is not None:
        kp, kd = posture_gains
        q, v = state[:n], state[n:]
        tau_posture = M @ (kp * (np.asarray(posture) - q) - kd * v)
        tau = tau + dynamically_consistent_null_space(J, M, policy) @ tau_posture
    return tau


@TemplateSystem.define("OperationalSpaceControlLaw_", T_list=SCALAR_TYPES)
def OperationalSpaceControlLaw_(T):
    class Impl(LeafSystem_[T]):
        """Khatib's unified motion/force law with selection (see the module
        doc): τ = Jᵀ(Λ S (K_x x_e + D_x ẋ_e) + S⊥ w) + N_dᵀ τ_posture, with
        M(θ) (and Λ, J̄) from the controller's own model of the arm, converted
        to the block's scalar type.  Stateless: its discrete form is itself.

        .. pydrake_system::

            name: OperationalSpaceControlLaw
            input_ports:
            - estimated_state
            - jacobian
            - position_error
            - force_command
            - selection (optional)
            output_ports:
            - torque

        ``estimated_state`` [θ; θ̇] (2n), ``jacobian`` J (m x n, row-major),
        ``position_error`` [x_e; ẋ_e] (2m), ``force_command`` w (m, in range
        S⊥, from ``ForceControlLaw``); ``torque`` τ (n).

        Args:
            plant: a finalized ``MultibodyPlant`` (double) of the arm alone.
            selection: S (m x m orthogonal projection).
            options: ``OperationalSpaceOptions`` (its ``posture`` θ_ref, if
                any, switches the null-space posture on).
            policy: the controller's singularity policy (Λ takes its rank
                threshold and the options' damping).
            selection_input: S comes each step from the input ``selection``
                (m x m, row-major: a moving constraint frame's S_W);
                ``selection`` then only gives the size.  K_x, D_x stay in
                world axes.
        """

        def _construct(self, plant, selection, options: OperationalSpaceOptions | None = None,
                       policy: SingularityPolicy | None = None, selection_input: bool = False, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.source_plant = plant
            self.selection = validate_projection(selection)
            self.options = options or OperationalSpaceOptions()
            self.policy = as_policy(policy)
            n, m = plant.num_velocities(), self.selection.shape[0]
            self.num_joints, self.task_size = n, m
            self.K, self.D = self.options.task_gains(m)
            self.inertia_policy = self.options.inertia_policy(self.policy)
            posture = self.options.posture if self.options.null_space_posture else None
            self.posture = None if posture is None else np.asarray(posture, dtype=float).reshape(-1)
            if self.posture is not None and self.posture.size != n:
                raise ValueError(f"posture has {self.posture.size} entries but the arm has {n} joints")
            self.posture_gains = self.options.posture_gains(n)
            self._plant = plant_for_scalar(plant, T)
            self._plant_context = self._plant.CreateDefaultContext()
            self._state = self.DeclareVectorInputPort("estimated_state", 2 * n)
            self._jacobian = self.DeclareVectorInputPort("jacobian", m * n)
            self._error = self.DeclareVectorInputPort("position_error", 2 * m)
            self._force = self.DeclareVectorInputPort("force_command", m)
            self.selection_input = bool(selection_input)
            if self.selection_input:
                self._selection = self.DeclareVectorInputPort("selection", m * m)
            self.DeclareVectorOutputPort("torque", n, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.source_plant, other.selection, other.options, other.policy,
                            other.selection_input, converter=converter)

        def mass_matrix(self, q):
            """M(θ) of the controller's arm model, in the block's scalar type."""
            self._plant.SetPositions(self._plant_context, q)
            return self._plant.CalcMassMatrix(self._plant_context)

        def _calc(self, context, output):
            state = self._state.Eval(context)
            J = self._jacobian.Eval(context).reshape(self.task_size, self.num_joints)
            M = self.mass_matrix(state[:self.num_joints])
            S = flat_matrix(self._selection, context, self.task_size) if self.selection_input else self.selection
            output.SetFromVector(operational_space_torque(
                M, J, S, self.K, self.D, self._error.Eval(context), self._force.Eval(context),
                decoupling=self.options.inertial_decoupling, policy=self.inertia_policy, posture=self.posture,
                state=state, posture_gains=self.posture_gains))

    return Impl


OperationalSpaceControlLaw = OperationalSpaceControlLaw_[None]
