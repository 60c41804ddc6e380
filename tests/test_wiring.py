"""Each scheme's diagram has the figure's blocks, wired as the figure says."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.diagrams import CASE2_SELECTION, SCHEMES, Connections, HybridGains, MakeHybridController

KIN, LAW_P, LAW_F = "forward_kinematics", "position_control_law", "force_control_law"
FORCE_PATH_FIGURE_1 = {
    (KIN, "task_state", "force_error", "task_state"),
    ("force_error", "force_signal", "S_perp", "cartesian_signal"),
    ("S_perp", "selected_cartesian_signal", LAW_F, "force_signal"),
    (LAW_F, "force_command", "J_transpose", "signal"),
    (KIN, "jacobian", "J_transpose", "jacobian"),
    ("J_transpose", "joint_signal", "torque_sum", "u1"),
}
TORQUES = {(LAW_P, "torque", "torque_sum", "u0")}
GRAVITY = {"craig-raibert": "u2", "zhang-paul": "u2", "stable": "u2", "generalized": "u3", "operational-space": "u1"}
OSC = "operational_space_law"
EXPECTED = {
    "craig-raibert": {
        (KIN, "task_state", "position_error", "measured"),
        ("position_error", "error", "S", "cartesian_signal"),
        ("S", "selected_cartesian_signal", "J_inverse", "signal"),
        (KIN, "jacobian", "J_inverse", "jacobian"),
        ("J_inverse", "joint_signal", LAW_P, "selected_joint_error"),
    } | FORCE_PATH_FIGURE_1 | TORQUES,
    "zhang-paul": {
        ("joint_error", "error", "J_inverse_S_J", "signal"),
        (KIN, "jacobian", "J_inverse_S_J", "jacobian"),
        ("J_inverse_S_J", "joint_signal", LAW_P, "selected_joint_error"),
    } | FORCE_PATH_FIGURE_1 | TORQUES,
    "generalized": {
        (KIN, "task_state", "position_error", "measured"),
        ("position_error", "error", "SJ_pseudoinverse", "signal"),
        (KIN, "jacobian", "SJ_pseudoinverse", "jacobian"),
        ("SJ_pseudoinverse", "joint_signal", LAW_P, "selected_joint_error"),
        (KIN, "jacobian", "position_null_space", "jacobian"),
        ("position_null_space", "joint_signal", LAW_P, "null_space_term"),
        (KIN, "task_state", "force_error", "task_state"),
        ("force_error", "force_signal", LAW_F, "force_signal"),
        (LAW_F, "force_command", "S_perp_J_transpose", "signal"),
        (KIN, "jacobian", "S_perp_J_transpose", "jacobian"),
        ("S_perp_J_transpose", "joint_signal", "torque_sum", "u1"),
        (KIN, "jacobian", "torque_null_space", "jacobian"),
        ("torque_null_space", "joint_signal", "torque_sum", "u2"),
    } | TORQUES,
    "stable": {
        (KIN, "task_state", "position_error", "measured"),
        ("position_error", "error", "SJ_pseudoinverse", "signal"),
        (KIN, "jacobian", "SJ_pseudoinverse", "jacobian"),
        ("SJ_pseudoinverse", "joint_signal", LAW_P, "selected_joint_error"),
    } | FORCE_PATH_FIGURE_1 | TORQUES,
    # Khatib's law takes the task error, J, the state (for M(θ)) and the force
    # command of Figure 4's force path; it is the only torque (no Jᵀ block).
    "operational-space": {
        (KIN, "task_state", "position_error", "measured"),
        ("position_error", "error", OSC, "position_error"),
        (KIN, "jacobian", OSC, "jacobian"),
        (KIN, "task_state", "force_error", "task_state"),
        ("force_error", "force_signal", "S_perp", "cartesian_signal"),
        ("S_perp", "selected_cartesian_signal", LAW_F, "force_signal"),
        (LAW_F, "force_command", OSC, "force_command"),
        (OSC, "torque", "torque_sum", "u0"),
    },
}
INPUTS = {
    "craig-raibert": {"estimated_state": 4, "desired_task_state": 4, "desired_force": 2, "measured_force": 2},
    "zhang-paul": {"estimated_state": 4, "desired_joint_state": 4, "desired_force": 2, "measured_force": 2},
    "generalized": {"estimated_state": 4, "desired_task_state": 4, "desired_force": 2, "measured_force": 2,
                    "z_theta": 4, "z_tau": 2},
    "stable": {"estimated_state": 4, "desired_task_state": 4, "desired_force": 2, "measured_force": 2},
    "operational-space": {"estimated_state": 4, "desired_task_state": 4, "desired_force": 2, "measured_force": 2},
}


@pytest.fixture(scope="module")
def controllers(arm_plant):
    return {scheme: MakeHybridController(arm_plant, scheme, CASE2_SELECTION) for scheme in SCHEMES}


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_blocks_and_connections(controllers, scheme):
    controller = controllers[scheme]
    expected = EXPECTED[scheme]          # gravity does no work on the planar arm: no compensation block
    assert Connections(controller.diagram) == expected
    with_gravity = MakeHybridController(controller.blocks["forward_kinematics"].source_plant, scheme,
                                        CASE2_SELECTION, gravity_compensation=True)
    assert Connections(with_gravity.diagram) == expected | {
        ("gravity_compensation", "generalized_force", "torque_sum", GRAVITY[scheme])}
    names = {system.get_name() for system in controller.diagram.GetSystems()}
    assert names == {name for edge in expected for name in (edge[0], edge[2])}
    assert set(controller.blocks) == names


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_exported_ports_and_sizes(controllers, scheme):
    diagram = controllers[scheme].diagram
    inputs = {diagram.get_input_port(i).get_name(): diagram.get_input_port(i).size()
              for i in range(diagram.num_input_ports())}
    assert inputs == INPUTS[scheme]
    assert diagram.GetOutputPort("actuation").size() == 2
    assert diagram.GetOutputPort("task_state").size() == 4


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_every_block_converts_to_autodiff(controllers, scheme):
    for system in controllers[scheme].diagram.GetSystems():
        converted = system.ToAutoDiffXd()
        assert converted.num_input_ports() == system.num_input_ports()
        for i in range(system.num_output_ports()):
            assert converted.get_output_port(i).size() == system.get_output_port(i).size()
    diagram = controllers[scheme].diagram
    converted = diagram.ToAutoDiffXd()
    context, context_ad = diagram.CreateDefaultContext(), converted.CreateDefaultContext()
    for i in range(converted.num_input_ports()):
        values = np.array([0.1 * (k + 1) + 0.05 * i for k in range(converted.get_input_port(i).size())])
        diagram.get_input_port(i).FixValue(context, values)
        converted.get_input_port(i).FixValue(context_ad, np.array([AutoDiffXd(v) for v in values], dtype=object))
    torque_ad = converted.GetOutputPort("actuation").Eval(context_ad)
    assert torque_ad.shape == (2,) and isinstance(torque_ad[0], AutoDiffXd)
    np.testing.assert_allclose([t.value() for t in torque_ad], diagram.GetOutputPort("actuation").Eval(context),
                               rtol=1e-12, atol=1e-12)


def _fix(diagram, context, values):
    for name, value in values.items():
        diagram.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))


def test_controller_output_matches_hand_computation(arm_plant):
    """Figure 3 at one state, every path active, against numpy: the force law
    in the force-controlled direction (S⊥ = diag(1, 0): x), then (S⊥J)ᵀ."""
    gains_kp, gains_kv = np.array([2500.0, 400.0]), np.array([300.0, 30.0])
    controller = MakeHybridController(arm_plant, "generalized", CASE2_SELECTION,
                                      HybridGains(force_kf=0.7, force_kd=3.0))
    diagram = controller.diagram
    context = diagram.CreateDefaultContext()
    q, v = np.array([0.2, 1.1]), np.array([0.3, -0.4])
    x_d, xdot_d = np.array([0.5, 0.6]), np.array([0.01, 0.02])
    f_d, f = np.array([1.0, -2.0]), np.array([0.5, 0.5])
    _fix(diagram, context, {"estimated_state": np.concatenate([q, v]), "desired_task_state": np.concatenate([x_d, xdot_d]),
                            "desired_force": f_d, "measured_force": f, "z_theta": [0.1, 0.2, 0.3, 0.4],
                            "z_tau": [5.0, -3.0]})
    J = ah.jacobian(*q)
    S = CASE2_SELECTION
    S_perp = np.eye(2) - S
    SJ_plus = np.linalg.pinv(S @ J)
    theta_es = SJ_plus @ (x_d - ah.tip_position(*q))      # N = 0: J is square and regular
    theta_dot_es = SJ_plus @ (xdot_d - J @ v)
    tau_position = gains_kp * theta_es + gains_kv * theta_dot_es
    e = np.array([1.0, 0.0])
    w = e * (e @ f_d + 0.7 * (e @ (f_d - f)) + 3.0 * (e @ (-J @ v)))
    tau_force = (S_perp @ J).T @ w
    np.testing.assert_allclose(diagram.GetOutputPort("actuation").Eval(context), tau_position + tau_force,
                               rtol=1e-10, atol=1e-10)


def test_null_space_terms_of_a_redundant_task(arm_plant):
    """A one-axis task (x only) makes the two-link arm redundant, so
    N = I − J⁺J ≠ 0: z_θ enters the position law through N (Eq. 35) and z_τ
    the torque sum through N, unintegrated (Eq. 36)."""
    kp, kv = np.array([2500.0, 400.0]), np.array([300.0, 30.0])
    controller = MakeHybridController(arm_plant, "generalized", [[1.0]], HybridGains(kp=kp, kv=kv),
                                      task_axes=("x",), time_step=0.01)
    diagram = controller.diagram
    context = diagram.CreateDefaultContext()
    q, v = np.array([0.2, 1.1]), np.array([0.3, -0.4])
    z_theta, z_tau = np.array([0.1, -0.2, 0.3, 0.4]), np.array([5.0, -3.0])
    x_d = np.array([0.5, 0.01])
    _fix(diagram, context, {"estimated_state": np.concatenate([q, v]), "desired_task_state": x_d,
                            "desired_force": [0.0], "measured_force": [0.0], "z_theta": z_theta, "z_tau": z_tau})
    J = ah.jacobian(*q)[:1]
    J_plus = np.linalg.pinv(J)
    N = np.eye(2) - J_plus @ J
    assert np.linalg.norm(N) > 0.5
    theta_es = J_plus @ (x_d[:1] - ah.tip_position(*q)[:1]) + N @ z_theta[:2]
    theta_dot_es = J_plus @ (x_d[1:] - J @ v) + N @ z_theta[2:]
    expected = kp * theta_es + kv * theta_dot_es + N @ z_tau
    np.testing.assert_allclose(diagram.GetOutputPort("actuation").Eval(context), expected, rtol=1e-10, atol=1e-10)
    # The null-space terms move no task coordinate: J N z = 0.
    np.testing.assert_allclose(J @ (N @ z_tau), 0.0, atol=1e-12)
    # z_τ is added after the law, not integrated: the torque does not ramp.
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.5)
    np.testing.assert_allclose(diagram.GetOutputPort("actuation").Eval(context), expected, rtol=1e-10, atol=1e-10)


def test_gravity_compensation_holds_the_panda_against_gravity():
    """The torque sum's gravity term is −τ_g(θ) of the controller's own arm
    model: on the Panda it equals the plant's gravity forces negated; with
    every other path at zero (references at the current pose, at rest) it is
    the whole actuation.  Zero for the planar arms."""
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.models import PANDA_URL

    panda = MakeArmPlant(PANDA_URL)
    controller = MakeHybridController(panda, "stable", np.diag([1.0, 1.0, 1.0]), task_axes=("x", "y", "z"),
                                      end_effector_frame="panda_tool",
                                      gains=HybridGains(kp=[100.0] * 7, kv=[10.0] * 7))
    diagram = controller.diagram
    context = diagram.CreateDefaultContext()
    q = np.array([0.1, -0.4, 0.2, -2.0, 0.3, 1.6, 0.5])
    plant_context = panda.CreateDefaultContext()
    panda.SetPositions(plant_context, q)
    tip = panda.GetFrameByName("panda_tool").CalcPoseInWorld(plant_context).translation()
    _fix(diagram, context, {"estimated_state": np.concatenate([q, np.zeros(7)]),
                            "desired_task_state": np.concatenate([tip, np.zeros(3)]),
                            "desired_force": np.zeros(3), "measured_force": np.zeros(3)})
    gravity = panda.CalcGravityGeneralizedForces(plant_context)
    assert np.linalg.norm(gravity) > 10.0
    np.testing.assert_allclose(diagram.GetOutputPort("actuation").Eval(context), -gravity, atol=1e-9)
    off = MakeHybridController(panda, "stable", np.eye(3), task_axes=("x", "y", "z"), end_effector_frame="panda_tool",
                               gains=HybridGains(kp=[100.0] * 7, kv=[10.0] * 7), gravity_compensation=False)
    assert "gravity_compensation" not in off.blocks
    assert "gravity_compensation" in controller.blocks                  # chosen by default: gravity acts


def test_the_controller_handle_names_its_blocks_and_ports_as_drake_does():
    """``HybridController``'s typed handles: the ports are the controller
    diagram's own (same system, same index as by name), the kinematics block
    is the one the linearizer reads, and the fused engine, which has none,
    says so in one line."""
    from hybrid_drake.diagrams import BuildClosedLoop

    loop = BuildClosedLoop("stable")
    controller = loop.controller
    diagram = controller.diagram
    for port, name in ((controller.get_input_port_estimated_state(), "estimated_state"),
                       (controller.get_input_port_position_reference(), "desired_task_state"),
                       (controller.get_input_port_desired_force(), "desired_force"),
                       (controller.get_input_port_measured_force(), "measured_force")):
        assert port.get_system() is diagram and port.get_index() == diagram.GetInputPort(name).get_index()
    assert controller.get_output_port_actuation().get_index() == diagram.GetOutputPort("actuation").get_index()
    assert controller.get_output_port_task_state().get_index() == diagram.GetOutputPort("task_state").get_index()
    assert controller.forward_kinematics is controller.blocks["forward_kinematics"]
    assert BuildClosedLoop("zhang-paul").controller.get_input_port_position_reference().get_name() == \
        "desired_joint_state"
    fused = BuildClosedLoop("stable", engine="fused").controller
    with pytest.raises(ValueError, match="the fused engine has no forward_kinematics block; build the blocks engine"):
        fused.forward_kinematics
