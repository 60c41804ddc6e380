"""Each block's outputs against the equation it cites (float and AutoDiffXd)."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue

from hybrid_drake.control_laws import ForceControlLaw, PositionControlLaw
from hybrid_drake.junctions import ErrorJunction, ForceErrorJunction
from hybrid_drake.mappings import JacobianMapping
from hybrid_drake.null_space import NullSpaceProjection
from hybrid_drake.selection import SelectionProjection, selection_matrix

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


def test_force_law_feedforward_pi_and_damping():
    law = ForceControlLaw(2, kf=0.5, ki=4.0, kd=2.0)
    context = law.CreateDefaultContext()
    law.GetInputPort("selected_joint_force_signal").FixValue(context, [1, 2, 0.1, 0.2, -0.3, 0.4])
    context.SetContinuousState([0.05, -0.05])
    tau = law.GetOutputPort("torque").Eval(context)
    np.testing.assert_allclose(tau, np.array([1, 2]) + 0.5 * np.array([0.1, 0.2]) + 4.0 * np.array([0.05, -0.05])
                               + 2.0 * np.array([-0.3, 0.4]))
    np.testing.assert_allclose(law.EvalTimeDerivatives(context).CopyToVector(), [0.1, 0.2])


def test_discrete_force_law_integrates_each_period():
    from pydrake.systems.analysis import Simulator

    law = ForceControlLaw(2, ki=1.0, time_step=0.01)
    simulator = Simulator(law)
    context = simulator.get_mutable_context()
    law.GetInputPort("selected_joint_force_signal").FixValue(context, [0, 0, 2.0, -1.0, 0, 0])
    simulator.AdvanceTo(0.1 + 1e-9)
    # 11 updates (t = 0, 0.01, ..., 0.1) of x += h·τ_es; the last entry is the
    # contact mode (1: in contact, a force is measured: τ_d − τ_es ≠ 0).
    np.testing.assert_allclose(context.get_discrete_state_vector().CopyToVector(), [0.22, -0.11, 1.0, 0.0],
                               rtol=1e-12)


def test_discrete_force_law_contact_modes_clamp_and_release():
    """Pushes on approach, integrates (clamped) in contact, only damps once the
    contact is lost."""
    from pydrake.systems.analysis import Simulator
    from hybrid_drake.control_laws import APPROACH, CONTACT, LOST

    law = ForceControlLaw(2, kf=0.5, ki=10.0, kd=2.0, time_step=0.01, integral_limit=0.05, contact_fraction=0.1,
                          contact_loss_time=0.05)
    simulator = Simulator(law)
    context = simulator.get_mutable_context()
    port = law.GetInputPort("selected_joint_force_signal")
    tau_d, tau_v = np.array([1.0, 2.0]), np.array([0.3, -0.1])

    def run(tau_es, until):
        port.FixValue(context, np.concatenate([tau_d, tau_es, tau_v]))
        simulator.AdvanceTo(until)
        state = context.get_discrete_state_vector().CopyToVector()
        return state[:2], int(state[2]), law.GetOutputPort("torque").Eval(context)

    integral, mode, tau = run(tau_d, 0.05)           # no force measured: τ_es = τ_d
    assert mode == APPROACH and np.all(integral == 0)
    np.testing.assert_allclose(tau, tau_d + 0.5 * tau_d + 2.0 * tau_v)
    integral, mode, tau = run(np.array([0.5, 0.5]), 1.0)    # in contact: integrates up to the clamp
    assert mode == CONTACT
    np.testing.assert_allclose(integral, [0.005, 0.005])    # |K_i ∫| ≤ 0.05 N·m
    np.testing.assert_allclose(tau, tau_d + 0.5 * 0.5 + 10.0 * 0.005 + 2.0 * tau_v)
    integral, mode, tau = run(tau_d, 1.03)           # the force is gone: a bounce so far
    assert mode == CONTACT and np.allclose(integral, [0.005, 0.005])
    integral, mode, tau = run(tau_d, 1.08)           # gone for longer than 0.05 s: lost
    assert mode == LOST and np.all(integral == 0)
    np.testing.assert_allclose(tau, 2.0 * tau_v)


@pytest.mark.parametrize("bad", [{"kp": [1, -1], "kv": [1, 1]}, {"kp": [1, 1, 1], "kv": [1, 1]},
                                 {"kp": [np.nan, 1], "kv": [1, 1]}])
def test_bad_gains_are_refused(bad):
    with pytest.raises(ValueError):
        PositionControlLaw(bad["kp"], bad["kv"]) if len(bad["kp"]) == 2 else PositionControlLaw([1, 1], bad["kp"])


def test_unknown_mapping_is_refused():
    with pytest.raises(ValueError, match="unknown mapping"):
        JacobianMapping("J_inverse_transpose", 2, 2)


def test_force_law_contact_detection_ignores_the_null_space_torque():
    from hybrid_drake.control_laws import APPROACH, CONTACT

    law = ForceControlLaw(2, ki=1.0, time_step=0.01, null_space_input=True, contact_fraction=0.1)
    signal = np.array([1.0, 2.0, 1.0, 2.0, 0.0, 0.0])         # τ_es = τ_d: no force measured
    state = np.zeros(4)
    assert law.update({"selected_joint_force_signal": signal, "null_space_term": np.array([3.0, -3.0])},
                      state)[2] == APPROACH
    signal[2:4] = [0.5, 1.0]                                   # a force is measured
    assert law.update({"selected_joint_force_signal": signal, "null_space_term": np.zeros(2)}, state)[2] == CONTACT
