"""The position and force control laws of Figures 1–4.

* Position law (joint space, after the position mapping): PD on the selected
  joint errors, τ = Kp θ_es + Kv θ̇_es, plus Figure 3's null-space term
  [I − J⁺J][z_θ; ż_θ] added at its input (Eq. 35).  Linear: a ``LinearBlock``.
* Force law (task space, before the force mapping (S⊥J)ᵀ of Eq. 34, or Jᵀ
  after S⊥ in Figure 1): feedforward, PI and active damping **in the
  force-controlled directions**, w = E⊥(E⊥ᵀf_d + K_f E⊥ᵀf_e + K_i ξ +
  K_d E⊥ᵀẋ_e) with S⊥ = E⊥E⊥ᵀ and ξ̇ = E⊥ᵀ f_e, one integrator per
  force-controlled direction.  Its gains are N/N, 1/s and N·s/m, and since
  the mapping after it is (S⊥J)ᵀ = JᵀS⊥, the joint torque it produces stays in
  the range of (S⊥J)ᵀ whatever gains are set.  Figure 3's null-space torque
  [I − J⁺J] z_τ (Eq. 36) is added after the law, at the torque sum, and is not
  integrated.

A constraint frame that moves with the tool (``ToolFrameSelection``) gives
the law an input ``constraint_rotation`` R: E⊥ = R E⊥_C with E⊥_C the basis
of S⊥ in the frame's own axes, so ξ keeps the frame's coordinates (the
integrator state does not change as the frame turns) and the gains stay
with their directions.

Discretization (one rule for every block with state: zero-order hold of its
continuous form over the period h): the integrator ξ̇ = u becomes
ξ_{k+1} = ξ_k + h u_k, exact for an input held over the period, whatever the
force measured.  Only the discrete law's optional contact modes (``contact_fraction`` > 0)
depart from it, and only out of contact: before the first touch and after a
loss they do not integrate; after a loss they re-approach at a bounded speed
along f_d (a velocity servo, ``reapproach_command``), and after a bounded
search distance they give up and only damp.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake.blocks._template import SCALAR_TYPES
from hybrid_drake.blocks.linear_blocks import LinearBlock
from hybrid_drake.blocks.pseudoinverse import values_of
from hybrid_drake.blocks.selection import apply_stacked, flat_matrix, orthonormal_range, validate_projection


def gain_vector(name: str, value, size: int, what: str = "joints") -> np.ndarray:
    """A diagonal gain as a length-``size`` vector (a scalar is broadcast);
    raises ValueError for a wrong size, NaN or a negative entry."""
    try:
        gain = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {value!r}") from None
    if gain.size == 1:
        gain = np.full(size, gain[0])
    if gain.size != size:
        raise ValueError(f"{name} has {gain.size} entries but there are {size} {what}")
    if not np.all(np.isfinite(gain)):
        raise ValueError(f"{name} contains NaN or infinity")
    if np.any(gain < 0):
        raise ValueError(f"{name} must be non-negative, got {gain.tolist()}")
    return gain


def gain_matrix(name: str, value, size: int) -> np.ndarray:
    """A joint gain as a ``size`` x ``size`` matrix: a scalar or a vector is
    diagonal (``gain_vector``), a matrix must be symmetric positive
    semidefinite (e.g. inertia-shaped gains ω² M(θ₀)); ValueError otherwise."""
    try:
        gain = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {value!r}") from None
    if gain.ndim < 2:
        return np.diag(gain_vector(name, gain, size))
    if gain.shape != (size, size):
        raise ValueError(f"{name} is a {gain.shape[0]}x{gain.shape[1]} matrix but there are {size} joints")
    if not np.all(np.isfinite(gain)):
        raise ValueError(f"{name} contains NaN or infinity")
    if not np.allclose(gain, gain.T, rtol=1e-12, atol=1e-12 * np.abs(gain).max()) or \
            np.linalg.eigvalsh(gain).min() < -1e-12 * np.abs(gain).max():
        raise ValueError(f"{name} must be a symmetric positive semidefinite matrix")
    return gain


def position_law_matrix(kp, kv, null_space_input: bool = False) -> np.ndarray:
    """[Kp, Kv] acting on [θ_es; θ̇_es] (and again on [N z_θ; N ż_θ]);
    kp, kv: vectors (diagonal gains) or matrices."""
    D = np.hstack([np.diag(kp) if np.ndim(kp) == 1 else kp, np.diag(kv) if np.ndim(kv) == 1 else kv])
    return np.hstack([D, D]) if null_space_input else D


def PositionControlLaw(kp, kv, null_space_input: bool = False, name: str = "position_control_law"):
    """PD on the selected joint errors: τ = Kp θ_es + Kv θ̇_es.

    θ̇_es is mapped exactly as θ_es is (the stacked ``selected_joint_error``
    = [θ_es; θ̇_es]), which at an equilibrium gives An & Hollerbach's
    Eq. 57.  With ``null_space_input`` (Figure 3) the stacked
    [I − J⁺J][z_θ; ż_θ] is added first (Eq. 35).  Stateless: its discrete form
    is itself.  kp, kv: one gain per joint (diagonal) or symmetric positive
    semidefinite matrices (``gain_matrix``).

    .. pydrake_system::

        name: PositionControlLaw
        input_ports:
        - selected_joint_error
        - null_space_term (optional)
        output_ports:
        - torque
    """
    n = int(np.sqrt(np.size(kp))) if np.ndim(kp) == 2 else np.size(kp)
    kp, kv = gain_matrix("kp", kp, n), gain_matrix("kv", kv, n)
    inputs = [("selected_joint_error", 2 * n)] + ([("null_space_term", 2 * n)] if null_space_input else [])
    block = LinearBlock(name, inputs, "torque", position_law_matrix(kp, kv, null_space_input))
    block.kp, block.kv, block.null_space_input = kp, kv, bool(null_space_input)
    return block


# Contact modes of the discrete force law (see ForceControlLaw): before the
# first touch, in contact, gave up the search, searching again after a loss.
APPROACH, CONTACT, LOST, REAPPROACH = 0, 1, 2, 3
MODE_NAMES = {APPROACH: "approach", CONTACT: "contact", LOST: "lost", REAPPROACH: "re-approach"}
APPROACH_SPEED = 0.05           # m/s: the re-approach's speed along the desired force
REAPPROACH_DISTANCE = 0.05      # m: how far it searches (at that speed) before it gives up


def force_law_matrices(E, kf, ki, kd) -> dict:
    """The force law as matrices on u = [f_d; f_e; ẋ_e] (3m) and ξ (r):
    w = W_u u + W_ξ ξ in contact, w = W_lost u after contact loss (only the
    damping); [Eᵀf; Eᵀf_d] = C_contact u, ξ̇ = C_error u, Eᵀẋ_e = C_velocity u;
    E and K_d themselves (the re-approach's velocity servo)."""
    Et = E.T
    Z = np.zeros_like(Et)
    return {
        "W_u": E @ np.hstack([Et, kf[:, None] * Et, kd[:, None] * Et]),
        "W_xi": E * ki[None, :],
        "W_lost": E @ np.hstack([Z, Z, kd[:, None] * Et]),
        "C_contact": np.vstack([np.hstack([Et, -Et, Z]), np.hstack([Et, Z, Z])]),
        "C_error": np.hstack([Z, Et, Z]),
        "C_velocity": np.hstack([Z, Z, Et]),
        "E": E, "kd": np.asarray(kd, dtype=float),
    }


def force_command(matrices: dict, u, integral, lost: bool = False):
    """w = E(Eᵀf_d + K_f Eᵀf_e + K_i ξ + K_d Eᵀẋ_e); after contact loss only
    the damping E K_d Eᵀẋ_e (``matrices`` from ``force_law_matrices``)."""
    if lost:
        return matrices["W_lost"] @ u
    return matrices["W_u"] @ u + matrices["W_xi"] @ integral


def reapproach_command(matrices: dict, u, speed: float):
    """The re-approach after a contact loss: a velocity servo along the
    desired force's direction d = Eᵀf_d/|Eᵀf_d| at ``speed`` (m/s),
    w = E K_d (speed · d + Eᵀẋ_e) (with Eᵀẋ_d = 0, Eᵀẋ_e = −Eᵀẋ: where the
    law alone drives E's directions, the tool comes to Eᵀẋ = speed · d, a
    bounded speed whatever f_d; K_d = 0 directions coast)."""
    values = u if u.dtype != object else values_of(u)
    desired = matrices["C_contact"][matrices["E"].shape[1]:] @ values          # Eᵀf_d
    norm = float(np.linalg.norm(desired))
    d = desired / norm if norm > 0 else 0.0 * desired
    return matrices["E"] @ (matrices["kd"] * (speed * d + matrices["C_velocity"] @ u))


def in_contact(matrices: dict, u, fraction: float) -> bool:
    """Contact is a measured force Eᵀf = Eᵀ(f_d − f_e) along the desired
    one's direction of at least ``fraction`` of it, (Eᵀf)·d ≥ fraction
    |Eᵀf_d| with d = Eᵀf_d/|Eᵀf_d|, and not zero: a pull (a force against
    f_d) is no contact.  With f_d = 0 any non-zero measured force is."""
    forces = matrices["C_contact"] @ (u if u.dtype != object else values_of(u))   # [Eᵀf; Eᵀf_d]
    r = forces.size // 2
    measured, desired = forces[:r], forces[r:]
    desired2 = float(desired @ desired)
    if desired2 == 0.0:
        return float(measured @ measured) > 0.0
    along = float(measured @ desired)                  # |Eᵀf_d| × the measured force along d
    return along > 0.0 and along >= fraction * desired2


def force_law_step(matrices: dict, bound, h: float, fraction: float, loss_time: float,
                   u, integral, mode: int, without: float, reapproach_time: float = 0.0):
    """One period of the discrete law: (ξ, mode, time without contact) after
    it.  The integral grows by h Eᵀf_e (the zero-order hold of ξ̇ = Eᵀf_e,
    exact for u held over the period) — always with ``fraction`` = 0 (no
    contact modes), else only in contact (``in_contact``).  Once contact has
    been lost for ``loss_time`` the integral is reset and the law
    re-approaches (REAPPROACH, ``reapproach_command``) for
    ``reapproach_time`` s more, then gives up (LOST: it only damps); contact
    found again is CONTACT.  |ξ| ≤ ``bound`` (|K_i ξ| ≤ the integral limit,
    N) per direction (anti-windup)."""
    if fraction <= 0.0:             # no contact modes: ξ̇ = Eᵀf_e, held over the period
        integral = integral + h * (matrices["C_error"] @ u)
        return np.minimum(np.maximum(integral, -bound), bound), CONTACT, 0.0
    touching = in_contact(matrices, u, fraction)
    without = 0.0 if touching else without + h
    if touching:
        mode = CONTACT
    elif mode in (CONTACT, REAPPROACH) and without >= loss_time - 1e-12:
        mode = LOST if without >= loss_time + reapproach_time - 1e-12 else REAPPROACH
    if touching:
        integral = integral + h * (matrices["C_error"] @ u)
    elif mode in (LOST, REAPPROACH):
        integral = 0.0 * integral
    return np.minimum(np.maximum(integral, -bound), bound), mode, without


def integral_bound(limit: float, ki) -> np.ndarray:
    """|ξ| ≤ limit / K_i per direction (no bound where K_i = 0)."""
    return np.where(ki > 0, limit / np.where(ki > 0, ki, 1.0), np.inf)


@TemplateSystem.define("ForceControlLaw_", T_list=SCALAR_TYPES)
def ForceControlLaw_(T):
    class Impl(LeafSystem_[T]):
        """Feedforward, PI and active damping in the force-controlled
        directions (see the module doc): ``force_signal`` = [f_d; f_e; ẋ_e]
        (from the force error junction, or after S⊥) ↦ ``force_command`` w,
        a task-space force in the range of S⊥.

        .. pydrake_system::

            name: ForceControlLaw
            input_ports:
            - force_signal
            - constraint_rotation (optional)
            output_ports:
            - force_command

        Args:
            force_projection: S⊥ (m x m); its range is spanned by E⊥, whose
                columns (``orthonormal_range``) order the per-direction gains.
            kf, ki, kd: gains per force-controlled direction (N/N, 1/s,
                N·s/m), a scalar or one per direction.
            time_step: 0 for a continuous integrator (for linearization), or
                the period h of the discrete law (zero-order hold).
            integral_limit: anti-windup bound on |K_i ξ| (N), discrete law.
            contact_fraction: > 0 enables the contact modes of the discrete
                law: integrate only in contact (a measured force along f_d of
                at least this fraction of it, ``in_contact``), and once contact
                has been lost for ``contact_loss_time`` s re-approach: a
                velocity servo at ``approach_speed`` (m/s) along f_d
                (``reapproach_command``) until contact is found again, or,
                after ``reapproach_distance`` (m) at that speed, give up, stop
                pushing and only damp (the tool comes to rest).  The modes are
                a second discrete state group, [mode, time without contact],
                with no continuous counterpart; in contact they are inactive
                (the law is the continuous one's zero-order hold).
            rotation_input: S⊥ is in a moving constraint frame's axes,
                whose rotation R (m x m, row-major) comes on the input
                ``constraint_rotation``: E⊥ = R E⊥_C (see the module doc).
        """

        def _construct(self, force_projection, kf=0.0, ki=0.0, kd=0.0, time_step: float = 0.0,
                       integral_limit: float = np.inf, contact_fraction: float = 0.0,
                       contact_loss_time: float = 0.05, rotation_input: bool = False,
                       approach_speed: float = APPROACH_SPEED, reapproach_distance: float = REAPPROACH_DISTANCE,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.force_projection = validate_projection(force_projection, name="S⊥")
            self.E = orthonormal_range(self.force_projection)
            m, r = self.E.shape
            self.task_size, self.num_directions = m, r
            self.kf = gain_vector("force kf", kf, r, "force-controlled directions")
            self.ki = gain_vector("force ki", ki, r, "force-controlled directions")
            self.kd = gain_vector("force kd", kd, r, "force-controlled directions")
            self.time_step = float(time_step)
            if not np.isfinite(self.time_step) or self.time_step < 0:
                raise ValueError(f"time_step must be >= 0, got {time_step}")
            self.integral_limit = float(integral_limit)
            self.contact_fraction = float(contact_fraction)
            self.contact_loss_time = float(contact_loss_time)
            if not (np.isfinite(self.contact_loss_time) and self.contact_loss_time >= 0):
                raise ValueError(f"contact loss time must be >= 0 s, got {contact_loss_time}")
            if not 0.0 <= self.contact_fraction < 1.0:
                raise ValueError(f"force integral contact fraction must be in [0, 1), got {contact_fraction}")
            self.approach_speed, self.reapproach_distance = float(approach_speed), float(reapproach_distance)
            if not (np.isfinite(self.approach_speed) and self.approach_speed >= 0):
                raise ValueError(f"re-approach speed must be >= 0 m/s, got {approach_speed}")
            if not (np.isfinite(self.reapproach_distance) and self.reapproach_distance >= 0):
                raise ValueError(f"re-approach distance must be >= 0 m, got {reapproach_distance}")
            self.reapproach_time = self.reapproach_distance / self.approach_speed if self.approach_speed > 0 else 0.0
            if not self.integral_limit > 0:
                raise ValueError(f"force integral limit must be > 0 N, got {integral_limit}")
            self._signal = self.DeclareVectorInputPort("force_signal", 3 * m)
            self.rotation_input = bool(rotation_input)
            if self.rotation_input:
                self._rotation = self.DeclareVectorInputPort("constraint_rotation", m * m)
            self.matrices = force_law_matrices(self.E, self.kf, self.ki, self.kd)
            self._bound = integral_bound(self.integral_limit, self.ki)
            self.has_integral = bool(np.any(self.ki != 0.0)) and r > 0
            self.discrete = self.time_step > 0.0
            self.has_modes = self.discrete and self.contact_fraction > 0.0
            self._integral_group = self._mode_group = None
            if self.has_integral and not self.discrete:
                self.DeclareContinuousState(r)
            if self.discrete and self.has_integral:
                self._integral_group = self.DeclareDiscreteState(r)
            if self.has_modes:
                self._mode_group = self.DeclareDiscreteState(2)
            if self.discrete and (self.has_integral or self.has_modes):
                self.DeclarePeriodicDiscreteUpdateEvent(self.time_step, 0.0, self._update)
            self.DeclareVectorOutputPort("force_command", m, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.force_projection, other.kf, other.ki, other.kd, other.time_step,
                            other.integral_limit, other.contact_fraction, other.contact_loss_time,
                            other.rotation_input, other.approach_speed, other.reapproach_distance,
                            converter=converter)

        def law_input(self, context):
            """(u, R): ``force_signal`` in the constraint frame's axes and
            the frame's rotation (None: world axes).  With E⊥ = R E⊥_C,
            E⊥ᵀ v = E⊥_Cᵀ (Rᵀ v): the law's constant matrices act on Rᵀ u
            and its command is rotated back, w = R w_C."""
            u = self._signal.Eval(context)
            if not self.rotation_input:
                return u, None
            R = flat_matrix(self._rotation, context, self.task_size)
            return apply_stacked(R.T, u, 3), R

        def integral(self, context):
            """ξ in ``context`` (zeros without an integrator)."""
            if not self.has_integral:
                return np.zeros(self.num_directions)
            if self.discrete:
                return context.get_discrete_state(self._integral_group).CopyToVector()
            return context.get_continuous_state_vector().CopyToVector()

        def mode(self, context) -> int:
            if not self.has_modes:
                return CONTACT
            return _mode_of(context.get_discrete_state(self._mode_group).GetAtIndex(0))

        def _calc(self, context, output):
            u, R = self.law_input(context)
            mode = self.mode(context)
            if mode == REAPPROACH:
                w = reapproach_command(self.matrices, u, self.approach_speed)
            else:
                w = force_command(self.matrices, u, self.integral(context), mode == LOST)
            output.SetFromVector(w if R is None else R @ w)

        def DoCalcTimeDerivatives(self, context, derivatives):
            if self.has_integral and not self.discrete:
                derivatives.get_mutable_vector().SetFromVector(self.matrices["C_error"] @ self.law_input(context)[0])

        def _update(self, context, discrete_state):
            u = self.law_input(context)[0]
            if self.has_modes:
                mode, without = context.get_discrete_state(self._mode_group).CopyToVector()
                mode = _mode_of(mode)
                fraction = self.contact_fraction
            else:
                mode, without, fraction = CONTACT, 0.0, 0.0
            integral, mode, without = force_law_step(
                self.matrices, self._bound, self.time_step, fraction, self.contact_loss_time,
                u, self.integral(context), mode, without, self.reapproach_time)
            if self.has_integral:
                discrete_state.get_mutable_vector(self._integral_group).SetFromVector(integral)
            if self.has_modes:
                discrete_state.get_mutable_vector(self._mode_group).SetFromVector(
                    np.array([T(float(mode)), T(0.0) + without], dtype=object) if T is not float
                    else np.array([float(mode), float(without)]))


    return Impl


def _mode_of(value) -> int:
    """The contact mode stored in a float or AutoDiffXd state entry."""
    return int(round(value if type(value) is float else (value.value() if hasattr(value, "value") else float(value))))


ForceControlLaw = ForceControlLaw_[None]
