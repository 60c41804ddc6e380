"""Each block's outputs against the equation it cites (float and AutoDiffXd)."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue

from hybrid_drake.blocks.control_laws import ForceControlLaw, PositionControlLaw
from hybrid_drake.blocks.junctions import ErrorJunction, ForceErrorJunction
from hybrid_drake.blocks.mappings import JacobianMapping
from hybrid_drake.blocks.null_space import NullSpaceProjection
from hybrid_drake.blocks.selection import SelectionProjection, selection_matrix

SEED = 7


def evaluate(system, inputs, output="joint_signal", autodiff=False, seed="signal"):
    """Evaluates ``output``; under AutoDiffXd the input named ``seed`` carries
    the identity as derivatives, the others are constants."""
    if autodiff:
        system = system.ToAutoDiffXd()
    context = system.CreateDefaultContext()
    for name, value in inputs.items():
        value = np.asarray(value, dtype=float)
        if autodiff:
            basis = np.eye(value.size) if name == seed else np.zeros((value.size, 0))
            value = np.array([AutoDiffXd(v, basis[k]) for k, v in enumerate(value)], dtype=object)
        system.GetInputPort(name).FixValue(context, value)
    return system.GetOutputPort(output).Eval(context)


@pytest.mark.parametrize("autodiff", [False, True])
def test_mapping_blocks(autodiff):
    rng = np.random.default_rng(SEED)
    m, n = 3, 4
    J = rng.normal(size=(m, n))
    S = selection_matrix([1, 0, 1], np.linalg.qr(rng.normal(size=(m, m)))[0])
    S_perp = np.eye(m) - S
    task, joint = rng.normal(size=2 * m), rng.normal(size=2 * n)
    expected = {
        "jacobian_inverse": (np.linalg.pinv(J), task),
        "selected_pseudoinverse": (np.linalg.pinv(S @ J), task),
        "jacobian_transpose": (J.T, task),
        "force": ((S_perp @ J).T, task),
        "zhang_paul": (np.linalg.pinv(J) @ S @ J, joint),
        "null_space": (np.eye(n) - np.linalg.pinv(J) @ J, joint),
    }
    for mapping, (G, signal) in expected.items():
        P = S_perp if mapping == "force" else S
        block = JacobianMapping(mapping, n, m, P, 2)
        y = evaluate(block, {"jacobian": J.reshape(-1), "signal": signal}, autodiff=autodiff)
        values = ExtractValue(y).reshape(-1) if autodiff else y
        np.testing.assert_allclose(values, (signal.reshape(2, -1) @ G.T).reshape(-1), atol=1e-10, err_msg=mapping)
        if autodiff and mapping in ("force", "jacobian_transpose"):
            # Linear in the signal: d y / d signal = blockdiag(G, G).
            gradient = ExtractGradient(y)
            np.testing.assert_allclose(gradient, np.kron(np.eye(2), G), atol=1e-12)


@pytest.mark.parametrize("mapping", ["jacobian_inverse", "selected_pseudoinverse", "zhang_paul", "force",
                                     "null_space", "jacobian_transpose"])
def test_mapping_derivative_with_respect_to_the_jacobian(mapping):
    """Seed J (not the signal): d y/d J from AutoDiffXd equals central
    differences of the float block, for every mapping."""
    from hybrid_drake.blocks.pseudoinverse import UNDAMPED

    rng = np.random.default_rng(SEED + 3)
    m, n = 2, 3
    J = rng.normal(size=(m, n))
    S = selection_matrix([1, 0], np.linalg.qr(rng.normal(size=(m, m)))[0])
    P = np.eye(m) - S if mapping == "force" else S
    block = JacobianMapping(mapping, n, m, P, 1, UNDAMPED)
    signal = rng.normal(size=n if mapping in ("zhang_paul", "null_space") else m)
    y = evaluate(block, {"jacobian": J.reshape(-1), "signal": signal}, autodiff=True, seed="jacobian")
    gradient = ExtractGradient(y)
    step = 1e-6
    for k in range(m * n):
        e = np.zeros(m * n)
        e[k] = step
        plus = evaluate(block, {"jacobian": J.reshape(-1) + e, "signal": signal})
        minus = evaluate(block, {"jacobian": J.reshape(-1) - e, "signal": signal})
        np.testing.assert_allclose(gradient[:, k], (plus - minus) / (2 * step), atol=1e-6, err_msg=mapping)


def test_null_space_block_annihilates_task_motion():
    rng = np.random.default_rng(SEED + 1)
    J = rng.normal(size=(2, 3))
    z = rng.normal(size=3)
    y = evaluate(NullSpaceProjection(3, 2), {"jacobian": J.reshape(-1), "signal": z})
    np.testing.assert_allclose(J @ y, 0.0, atol=1e-12)
    np.testing.assert_allclose(y, z - np.linalg.pinv(J) @ (J @ z), atol=1e-12)


def test_selection_and_junctions():
    S = selection_matrix([0, 1])
    y = evaluate(SelectionProjection(S, 3), {"cartesian_signal": [1, 2, 3, 4, 5, 6]}, "selected_cartesian_signal")
    np.testing.assert_allclose(y, [0, 2, 0, 4, 0, 6])
    e = evaluate(ErrorJunction(2), {"desired": [1.0, 2.0], "measured": [0.5, 3.0]}, "error")
    np.testing.assert_allclose(e, [0.5, -1.0])
    f = evaluate(ForceErrorJunction(2), {"desired_force": [0, 10], "measured_force": [1, 7],
                                         "task_state": [0.1, 0.2, 0.3, -0.4]}, "force_signal")
    np.testing.assert_allclose(f, [0, 10, -1, 3, -0.3, 0.4])


def test_position_law_is_pd():
    law = PositionControlLaw([2500, 400], [300, 30])
    tau = evaluate(law, {"selected_joint_error": [0.01, -0.02, 0.1, 0.2]}, "torque")
    np.testing.assert_allclose(tau, [2500 * 0.01 + 300 * 0.1, 400 * -0.02 + 30 * 0.2])
    with_null = PositionControlLaw([2500, 400], [300, 30], null_space_input=True)
    tau = evaluate(with_null, {"selected_joint_error": [0.01, -0.02, 0.1, 0.2],
                               "null_space_term": [0.003, 0.004, -0.05, 0.07]}, "torque")
    np.testing.assert_allclose(tau, [2500 * 0.013 + 300 * 0.05, 400 * -0.016 + 30 * 0.27])


def _rank1_force_projection(angle=0.4):
    """S⊥ = n nᵀ, and n as the law's own basis E⊥ orients it (largest entry
    positive, here n itself)."""
    n = np.array([np.cos(angle), np.sin(angle)])
    return np.outer(n, n), n


def test_force_law_feedforward_pi_and_damping():
    """Continuous law, one force-controlled direction n: w = n(n·f_d + K_f n·f_e
    + K_i ξ + K_d n·ẋ_e), ξ̇ = n·f_e."""
    S_perp, n = _rank1_force_projection()
    law = ForceControlLaw(S_perp, kf=0.5, ki=4.0, kd=2.0)
    context = law.CreateDefaultContext()
    f_d, f_e, xdot_e = np.array([1.0, 2.0]), np.array([0.1, 0.2]), np.array([-0.3, 0.4])
    law.GetInputPort("force_signal").FixValue(context, np.concatenate([f_d, f_e, xdot_e]))
    assert context.num_continuous_states() == 1              # one integrator per force direction
    context.SetContinuousState([0.05])
    w = law.GetOutputPort("force_command").Eval(context)
    expected = n * (n @ f_d + 0.5 * (n @ f_e) + 4.0 * 0.05 + 2.0 * (n @ xdot_e))
    np.testing.assert_allclose(w, expected, rtol=1e-12)
    np.testing.assert_allclose(law.EvalTimeDerivatives(context).CopyToVector(), [n @ f_e], rtol=1e-12)


def test_force_law_gains_act_per_direction_and_output_stays_in_range():
    """Non-uniform gains along two force directions of a 3-D task: each
    direction gets its own gain, and w stays in the range of S⊥ (so the
    torque (S⊥J)ᵀw is in the range of (S⊥J)ᵀ)."""
    rng = np.random.default_rng(SEED + 5)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    S = selection_matrix([1, 0, 0], R)                    # R's 2nd and 3rd axes force controlled
    S_perp = np.eye(3) - S
    law = ForceControlLaw(S_perp, kf=[1.0, 7.0], kd=[3.0, 0.5])
    E = law.E
    np.testing.assert_allclose(E @ E.T, S_perp, atol=1e-12)
    f_d, f_e, xdot_e = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    w = evaluate(law, {"force_signal": np.concatenate([f_d, f_e, xdot_e])}, "force_command")
    np.testing.assert_allclose(S @ w, 0.0, atol=1e-12)
    expected = E @ (E.T @ f_d + np.array([1.0, 7.0]) * (E.T @ f_e) + np.array([3.0, 0.5]) * (E.T @ xdot_e))
    np.testing.assert_allclose(w, expected, rtol=1e-12)
    J = rng.normal(size=(3, 4))
    tau = (S_perp @ J).T @ w
    coefficients = np.linalg.lstsq((S_perp @ J).T, tau, rcond=None)[0]
    np.testing.assert_allclose((S_perp @ J).T @ coefficients, tau, atol=1e-12)


def test_discrete_force_law_integrates_each_period():
    """Zero-order hold of ξ̇ = n·f_e: ξ += h n·f_e at each of the 11 updates
    t = 0, 0.01, ..., 0.1."""
    from pydrake.systems.analysis import Simulator

    S_perp, n = _rank1_force_projection()
    law = ForceControlLaw(S_perp, ki=1.0, time_step=0.01)
    simulator = Simulator(law)
    context = simulator.get_mutable_context()
    f_d, f_e = 3.0 * n, np.array([2.0, -1.0])
    law.GetInputPort("force_signal").FixValue(context, np.concatenate([f_d, f_e, [0, 0]]))
    simulator.AdvanceTo(0.1 + 1e-9)
    np.testing.assert_allclose(law.integral(context), [11 * 0.01 * (n @ f_e)], rtol=1e-12)


def test_discrete_force_law_contact_modes_clamp_and_release():
    """Pushes on approach, integrates (clamped) in contact, re-approaches at
    its speed once the contact is lost, and after its search distance only
    damps."""
    from pydrake.systems.analysis import Simulator
    from hybrid_drake.blocks.control_laws import APPROACH, CONTACT, LOST, REAPPROACH

    S_perp, n = _rank1_force_projection()
    law = ForceControlLaw(S_perp, kf=0.5, ki=10.0, kd=2.0, time_step=0.01, integral_limit=0.05,
                          contact_fraction=0.1, contact_loss_time=0.05, approach_speed=0.1,
                          reapproach_distance=0.01)
    simulator = Simulator(law)
    context = simulator.get_mutable_context()
    port = law.GetInputPort("force_signal")
    f_d, xdot_e = 2.0 * n, np.array([0.3, -0.1])

    def run(f, until):                                   # f: the measured force
        port.FixValue(context, np.concatenate([f_d, f_d - f, xdot_e]))
        simulator.AdvanceTo(until)
        return law.integral(context)[0], law.mode(context), law.GetOutputPort("force_command").Eval(context)

    integral, mode, w = run(np.zeros(2), 0.05)           # no force measured
    assert mode == APPROACH and integral == 0.0
    np.testing.assert_allclose(w, n * (2.0 + 0.5 * 2.0 + 2.0 * (n @ xdot_e)), rtol=1e-12)
    integral, mode, w = run(0.1 * n, 0.095)              # a force below 10 % of f_d: still approaching
    assert mode == APPROACH and integral == 0.0
    integral, mode, w = run(1.5 * n, 1.0)                # in contact: integrates up to the clamp
    assert mode == CONTACT
    np.testing.assert_allclose(integral, 0.005)          # |K_i ξ| ≤ 0.05 N
    np.testing.assert_allclose(w, n * (2.0 + 0.5 * 0.5 + 10.0 * 0.005 + 2.0 * (n @ xdot_e)), rtol=1e-12)
    integral, mode, w = run(5.0 * n, 1.2)                # pressing too hard: the lower clamp holds too
    assert mode == CONTACT and np.isclose(integral, -0.005)
    integral, mode, w = run(np.zeros(2), 1.23)           # the force is gone: a bounce so far
    assert mode == CONTACT and np.isclose(integral, -0.005)
    integral, mode, w = run(np.zeros(2), 1.28)           # gone for longer than 0.05 s: search again
    assert mode == REAPPROACH and integral == 0.0
    np.testing.assert_allclose(w, 2.0 * n * (0.1 + n @ xdot_e), rtol=1e-12)   # K_d (v_a + n·ẋ_e) along f_d
    integral, mode, w = run(np.zeros(2), 1.38)           # searched 0.01 m at 0.1 m/s: give up
    assert mode == LOST and integral == 0.0
    np.testing.assert_allclose(w, 2.0 * n * (n @ xdot_e), rtol=1e-12)


def test_force_law_defaults_and_copy_keep_every_setting():
    S_perp, _ = _rank1_force_projection()
    law = ForceControlLaw(S_perp, kf=0.5, ki=10.0, kd=2.0, time_step=0.01, integral_limit=0.05,
                          contact_fraction=0.1, contact_loss_time=0.07)
    copy = law.ToAutoDiffXd()
    for name in ("kf", "ki", "kd", "time_step", "integral_limit", "contact_fraction", "contact_loss_time"):
        np.testing.assert_array_equal(getattr(copy, name), getattr(law, name), err_msg=name)
    plain = ForceControlLaw(S_perp)
    assert plain.contact_loss_time == 0.05 and plain.contact_fraction == 0.0 and not plain.has_integral
    assert np.isinf(plain.integral_limit)


@pytest.mark.parametrize("bad", [{"kp": [1, -1], "kv": [1, 1]}, {"kp": [1, 1, 1], "kv": [1, 1]},
                                 {"kp": [np.nan, 1], "kv": [1, 1]}])
def test_bad_gains_are_refused(bad):
    with pytest.raises(ValueError):
        PositionControlLaw(bad["kp"], bad["kv"]) if len(bad["kp"]) == 2 else PositionControlLaw([1, 1], bad["kp"])


def test_unknown_mapping_is_refused():
    with pytest.raises(ValueError, match="unknown mapping"):
        JacobianMapping("J_inverse_transpose", 2, 2)


