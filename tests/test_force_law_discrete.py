"""The discrete force law against its continuous form, through Drake's own
system interface: one period of the discrete integrator is h times the
continuous derivative (the zero-order hold of ξ̇ = E⊥ᵀf_e), in and out of
contact, and contact means a force along the desired one."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_drake.blocks.control_laws import APPROACH, CONTACT, LOST, REAPPROACH, ForceControlLaw

H = 1e-3
N = np.array([0.6, 0.8])                  # the force-controlled direction (unit), two task rows
S_PERP = np.outer(N, N)
GAINS = dict(kf=0.5, ki=20.0, kd=40.0)


def _signal(f_d, f, xdot_e=(0.0, 0.0)):
    """force_signal = [f_d; f_e; ẋ_e] for a desired and a measured force."""
    f_d, f = np.asarray(f_d, float), np.asarray(f, float)
    return np.concatenate([f_d, f_d - f, np.asarray(xdot_e, float)])


def _continuous_derivative(u):
    law = ForceControlLaw(S_PERP, time_step=0.0, **GAINS)
    context = law.CreateDefaultContext()
    law.GetInputPort("force_signal").FixValue(context, u)
    return law.EvalTimeDerivatives(context).CopyToVector()


def _discrete_step(u, fraction, xi0=0.0, mode=None):
    """Δξ and the mode after one period of the discrete law (Drake's forced
    discrete update), from ξ0 (and a mode, with the contact modes)."""
    law = ForceControlLaw(S_PERP, time_step=H, contact_fraction=fraction, **GAINS)
    context = law.CreateDefaultContext()
    law.GetInputPort("force_signal").FixValue(context, u)
    context.get_mutable_discrete_state(0).SetFromVector([xi0])
    if mode is not None:
        context.get_mutable_discrete_state(1).SetFromVector([float(mode), 0.0])
    after = law.EvalUniquePeriodicDiscreteUpdate(context)
    modes = after.get_vector(1).CopyToVector() if law.has_modes else [CONTACT]
    return after.get_vector(0).CopyToVector() - xi0, int(modes[0])


@pytest.mark.parametrize("measured", [0.0, 4.0, 10.0, 13.0], ids=["free", "light", "at-f_d", "hard"])
def test_without_contact_modes_one_step_is_h_times_the_continuous_derivative(measured):
    """contact_fraction = 0: ξ ← ξ + h E⊥ᵀf_e whatever the force, also with
    none measured (continuous ξ̇ = 10, so Δξ = 10 h, not 0)."""
    u = _signal(10.0 * N, measured * N, (0.02, -0.01))
    derivative = _continuous_derivative(u)
    step, _ = _discrete_step(u, 0.0, xi0=0.01)
    assert derivative[0] == pytest.approx(10.0 - measured, abs=1e-12)
    np.testing.assert_allclose(step, H * derivative, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("measured", [2.0, 10.0, 13.0])
def test_in_contact_the_moded_law_steps_as_the_continuous_one(measured):
    u = _signal(10.0 * N, measured * N)
    step, mode = _discrete_step(u, 0.1, xi0=0.01, mode=CONTACT)
    assert mode == CONTACT
    np.testing.assert_allclose(step, H * _continuous_derivative(u), rtol=1e-12)


@pytest.mark.parametrize("mode", [APPROACH, CONTACT, REAPPROACH])
def test_out_of_contact_the_moded_law_does_not_integrate(mode):
    """The documented departure: with contact modes, no force along f_d
    (none, or a pull) does not wind the integrator up (and while
    re-approaching it stays reset)."""
    for measured in (0.0, -5.0):
        step, after = _discrete_step(_signal(10.0 * N, measured * N), 0.1, xi0=0.01, mode=mode)
        assert after == mode
        assert step[0] == (-0.01 if mode == REAPPROACH else 0.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_contact_needs_the_force_along_the_desired_one(sign):
    """−5 N measured for f_d = +10 N is a pull, not contact, and likewise
    with both signs reversed; +5 N (along f_d, above 10 %) is contact."""
    f_d = sign * 10.0 * N
    _, mode = _discrete_step(_signal(f_d, -sign * 5.0 * N), 0.1, mode=APPROACH)
    assert mode == APPROACH
    _, mode = _discrete_step(_signal(f_d, sign * 5.0 * N), 0.1, mode=APPROACH)
    assert mode == CONTACT
    _, mode = _discrete_step(_signal(f_d, sign * 0.5 * N), 0.1, mode=APPROACH)     # 5 % of f_d: not yet
    assert mode == APPROACH


def test_the_reapproach_servo_brings_a_free_mass_to_the_approach_speed():
    """A unit mass driven by the re-approach command alone along N comes to
    the approach speed along f_d (the speed is the law's, not the gains')."""
    law = ForceControlLaw(S_PERP, time_step=H, contact_fraction=0.1, approach_speed=0.03, **GAINS)
    context = law.CreateDefaultContext()
    context.get_mutable_discrete_state(1).SetFromVector([float(REAPPROACH), 0.06])
    port, out = law.GetInputPort("force_signal"), law.GetOutputPort("force_command")
    velocity, mass = np.zeros(2), 1.0
    for _ in range(500):                                # 0.5 s, semi-implicit Euler, ẋ_d = 0
        port.FixValue(context, _signal(-7.0 * N, np.zeros(2), -velocity))
        velocity = velocity + H * out.Eval(context) / mass
    np.testing.assert_allclose(velocity, -0.03 * N, atol=1e-9)


def test_the_search_gives_up_after_its_distance():
    law = ForceControlLaw(S_PERP, time_step=H, contact_fraction=0.1, contact_loss_time=0.05, approach_speed=0.05,
                          reapproach_distance=0.01, **GAINS)
    context = law.CreateDefaultContext()
    context.get_mutable_discrete_state(1).SetFromVector([float(CONTACT), 0.0])
    law.GetInputPort("force_signal").FixValue(context, _signal(10.0 * N, np.zeros(2)))
    modes = []
    for _ in range(300):
        context.SetDiscreteState(law.EvalUniquePeriodicDiscreteUpdate(context))
        modes.append(law.mode(context))
    modes = np.array(modes)
    # CONTACT for 0.05 s, REAPPROACH for 0.01 m / 0.05 m/s = 0.2 s, then LOST
    assert np.flatnonzero(modes == REAPPROACH)[[0, -1]].tolist() == [49, 248]
    assert np.all(modes[249:] == LOST) and np.all(modes[:49] == CONTACT)
