"""The position and force control laws of Figures 1–4, in joint space.

Both laws act on signals already mapped to the joints by the blocks of
``hybrid_drake.mappings``; in the generalized scheme (Figure 3) they also take
the null-space term (Eqs. 35, 36), added to the selected joint error at the
law's input.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake._template import SCALAR_TYPES, input_values, stacked


def gain_vector(name: str, value, size: int) -> np.ndarray:
    """A diagonal gain as a length-``size`` vector (a scalar is broadcast);
    raises ValueError for a wrong size, NaN or a negative entry."""
    try:
        gain = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {value!r}") from None
    if gain.size == 1:
        gain = np.full(size, gain[0])
    if gain.size != size:
        raise ValueError(f"{name} has {gain.size} entries but the arm has {size} joints")
    if not np.all(np.isfinite(gain)):
        raise ValueError(f"{name} contains NaN or infinity")
    if np.any(gain < 0):
        raise ValueError(f"{name} must be non-negative, got {gain.tolist()}")
    return gain


@TemplateSystem.define("PositionControlLaw_", T_list=SCALAR_TYPES)
def PositionControlLaw_(T):
    class Impl(LeafSystem_[T]):
        """PD on the selected joint errors: τ = Kp θ_es + Kv θ̇_es.

        θ̇_es is mapped exactly as θ_es is (the stacked ``selected_joint_error``
        = [θ_es; θ̇_es]), which at an equilibrium gives An & Hollerbach's
        Eq. 57.  With ``null_space_input`` (Figure 3) the stacked
        [I − J⁺J][z_θ; ż_θ] is added first (Eq. 35).

        .. pydrake_system::

            name: PositionControlLaw
            input_ports:
            - selected_joint_error
            - null_space_term (optional)
            output_ports:
            - torque
        """

        def _construct(self, kp, kv, null_space_input: bool = False, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.kp = gain_vector("kp", kp, np.size(kp))
            n = self.kp.size
            self.kv = gain_vector("kv", kv, n)
            self.null_space_input = bool(null_space_input)
            self._error = self.DeclareVectorInputPort("selected_joint_error", 2 * n)
            self._null = self.DeclareVectorInputPort("null_space_term", 2 * n) if null_space_input else None
            self.DeclareVectorOutputPort("torque", n, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.kp, other.kv, other.null_space_input, converter=converter)

        def evaluate(self, inputs: dict, state=None) -> dict:
            e = inputs["selected_joint_error"]
            if self.null_space_input:
                e = e + inputs["null_space_term"]
            theta_es, theta_dot_es = stacked(e, 2, self.kp.size)
            return {"torque": self.kp * theta_es + self.kv * theta_dot_es}

        def _calc(self, context, output):
            output.SetFromVector(self.evaluate(input_values(self, context))["torque"])

    return Impl


# Contact modes of the discrete force law (see ForceControlLaw).
APPROACH, CONTACT, LOST = 0, 1, 2


@TemplateSystem.define("ForceControlLaw_", T_list=SCALAR_TYPES)
def ForceControlLaw_(T):
    class Impl(LeafSystem_[T]):
        """Feedforward plus PI on the selected force error, with active damping:
        τ = τ_d + K_f τ_es + K_i ∫τ_es dt + K_d τ_v.

        The input is the force path after (S⊥J)ᵀ (Eq. 34) or S⊥ then Jᵀ
        (Eqs. 5, 7), stacked: [τ_d; τ_es; τ_v] = (S⊥J)ᵀ [f_d; f_e; −ẋ].  With
        ``null_space_input`` (Figure 3) the term [I − J⁺J] z_τ is added to τ_es
        (Eq. 36).  The integral is a state only when K_i ≠ 0: continuous for
        ``time_step`` = 0 (linearizable), otherwise a discrete state updated
        every ``time_step`` seconds.

        .. pydrake_system::

            name: ForceControlLaw
            input_ports:
            - selected_joint_force_signal
            - null_space_term (optional)
            output_ports:
            - torque

        Gains: ``kf`` (dimensionless), ``ki`` (1/s), ``kd`` (N·s/m: τ_v is
        Jᵀ S⊥ times a velocity); each a scalar or one per joint.
        """

        def _construct(self, num_joints: int, kf=0.0, ki=0.0, kd=0.0, time_step: float = 0.0,
                       null_space_input: bool = False, integral_limit: float = np.inf,
                       contact_fraction: float = 0.0, contact_loss_time: float = 0.05, converter=None):
            LeafSystem_[T].__init__(self, converter)
            n = self.num_joints = int(num_joints)
            self.kf = gain_vector("force kf", kf, n)
            self.ki = gain_vector("force ki", ki, n)
            self.kd = gain_vector("force kd", kd, n)
            self.time_step = float(time_step)
            if not np.isfinite(self.time_step) or self.time_step < 0:
                raise ValueError(f"time_step must be >= 0, got {time_step}")
            self.null_space_input = bool(null_space_input)
            self.integral_limit = float(integral_limit)
            self.contact_fraction = float(contact_fraction)
            self.contact_loss_time = float(contact_loss_time)
            if not (np.isfinite(self.contact_loss_time) and self.contact_loss_time >= 0):
                raise ValueError(f"contact loss time must be >= 0 s, got {contact_loss_time}")
            if not 0.0 <= self.contact_fraction < 1.0:
                raise ValueError(f"force integral contact fraction must be in [0, 1), got {contact_fraction}")
            if not self.integral_limit > 0:
                raise ValueError(f"force integral limit must be > 0 N·m, got {integral_limit}")
            self._signal = self.DeclareVectorInputPort("selected_joint_force_signal", 3 * n)
            self._null = self.DeclareVectorInputPort("null_space_term", n) if null_space_input else None
            self.has_integral = bool(np.any(self.ki != 0.0))
            # Discrete state: [∫τ_es (n); contact mode; time without contact (s)].
            self.discrete = self.time_step > 0.0 and (self.has_integral or self.contact_fraction > 0.0)
            if self.has_integral and self.time_step == 0.0:
                self.DeclareContinuousState(n)
            elif self.discrete:
                self.DeclareDiscreteState(n + 2)
                # Unrestricted, not discrete: the discrete MultibodyPlant's step
                # is applied before discrete updates (seen with drake 1.51), so
                # a discrete update here would see the stepped plant and evaluate
                # the whole controller a second time per step.  As an
                # unrestricted update it integrates the error of the same sample
                # the plant's actuation came from, from the same cached values.
                self.DeclarePeriodicUnrestrictedUpdateEvent(self.time_step, 0.0, self._update)
            self.DeclareVectorOutputPort("torque", n, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.num_joints, other.kf, other.ki, other.kd, other.time_step,
                            other.null_space_input, other.integral_limit, other.contact_fraction,
                            other.contact_loss_time, converter=converter)

        def _parts(self, inputs: dict, null_space: bool = True):
            tau_d, tau_es, tau_v = stacked(inputs["selected_joint_force_signal"], 3, self.num_joints)
            if self.null_space_input and null_space:
                tau_es = tau_es + inputs["null_space_term"]
            return tau_d, tau_es, tau_v

        def state_vector(self, context) -> np.ndarray:
            """This block's state in ``context`` (empty if it has none)."""
            if self.discrete:
                return context.get_discrete_state_vector().CopyToVector()
            if self.has_integral:
                return context.get_continuous_state_vector().CopyToVector()
            return np.zeros(0)

        def _integral(self, state):
            return state[: self.num_joints] if state.size else np.zeros(self.num_joints)

        def _contact_mode(self, state) -> int:
            return int(round(float(state[self.num_joints]))) if self.discrete else CONTACT

        def evaluate(self, inputs: dict, state) -> dict:
            tau_d, tau_es, tau_v = self._parts(inputs)
            if self._contact_mode(state) == LOST:       # contact lost: only damp
                return {"torque": self.kd * tau_v}
            return {"torque": tau_d + self.kf * tau_es + self.ki * self._integral(state) + self.kd * tau_v}

        def update(self, inputs: dict, state) -> np.ndarray:
            """The discrete state after one period."""
            tau_d, tau_es, _ = self._parts(inputs)
            # τ_d − τ_es = (S⊥J)ᵀ f (before the null-space term): the measured
            # force as joint torques; it vanishes out of contact.
            measured = np.linalg.norm(tau_d - self._parts(inputs, null_space=False)[1])
            in_contact = measured > 0.0 and measured >= self.contact_fraction * np.linalg.norm(tau_d)
            mode, without = self._contact_mode(state), state[self.num_joints + 1]
            without = 0.0 if in_contact else without + self.time_step
            if in_contact:
                mode = CONTACT
            elif mode == CONTACT and without >= self.contact_loss_time - 1e-12:
                mode = LOST          # lost for longer than a bounce: stop pushing
            integral = self._integral(state)
            if in_contact:
                integral = integral + self.time_step * tau_es
            elif mode == LOST:
                integral = np.zeros(self.num_joints)
            # Anti-windup: |K_i ∫τ_es| stays within integral_limit (N·m).
            bound = self.integral_limit / np.where(self.ki > 0, self.ki, 1.0)
            return np.concatenate([np.clip(integral, -bound, bound), [mode, without]])

        def DoCalcTimeDerivatives(self, context, derivatives):
            if not (self.has_integral and self.time_step == 0.0):
                return
            derivatives.get_mutable_vector().SetFromVector(self._parts(input_values(self, context))[1])

        def _update(self, context, state):
            state.get_mutable_discrete_state().set_value(
                self.update(input_values(self, context), self.state_vector(context)))

        def _calc(self, context, output):
            output.SetFromVector(self.evaluate(input_values(self, context), self.state_vector(context))["torque"])

    return Impl


PositionControlLaw = PositionControlLaw_[None]
ForceControlLaw = ForceControlLaw_[None]
