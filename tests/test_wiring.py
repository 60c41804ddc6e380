"""Each scheme's diagram has the figure's blocks, wired as the figure says."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd

from hybrid_drake import an_hollerbach as ah
from hybrid_drake.diagrams import CASE2_SELECTION, SCHEMES, Connections, HybridGains, MakeHybridController

KIN, LAW_P, LAW_F = "forward_kinematics", "position_control_law", "force_control_law"
FORCE_PATH_FIGURE_1 = {
    (KIN, "task_state", "force_error", "task_state"),
    ("force_error", "force_signal", "S_perp", "cartesian_signal"),
    ("S_perp", "selected_cartesian_signal", "J_transpose", "signal"),
    (KIN, "jacobian", "J_transpose", "jacobian"),
    ("J_transpose", "joint_signal", LAW_F, "selected_joint_force_signal"),
}
TORQUES = {(LAW_P, "torque", "torque_sum", "u0"), (LAW_F, "torque", "torque_sum", "u1")}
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
        ("force_error", "force_signal", "S_perp_J_transpose", "signal"),
        (KIN, "jacobian", "S_perp_J_transpose", "jacobian"),
        ("S_perp_J_transpose", "joint_signal", LAW_F, "selected_joint_force_signal"),
        (KIN, "jacobian", "torque_null_space", "jacobian"),
        ("torque_null_space", "joint_signal", LAW_F, "null_space_term"),
    } | TORQUES,
    "stable": {
        (KIN, "task_state", "position_error", "measured"),
        ("position_error", "error", "SJ_pseudoinverse", "signal"),
        (KIN, "jacobian", "SJ_pseudoinverse", "jacobian"),
        ("SJ_pseudoinverse", "joint_signal", LAW_P, "selected_joint_error"),
    } | FORCE_PATH_FIGURE_1 | TORQUES,
}
INPUTS = {
    "craig-raibert": {"estimated_state": 4, "desired_task_state": 4, "desired_force": 2, "measured_force": 2},
    "zhang-paul": {"estimated_state": 4, "desired_joint_state": 4, "desired_force": 2, "measured_force": 2},
    "generalized": {"estimated_state": 4, "desired_task_state": 4, "desired_force": 2, "measured_force": 2,
                    "z_theta": 4, "z_tau": 2},
    "stable": {"estimated_state": 4, "desired_task_state": 4, "desired_force": 2, "measured_force": 2},
}


@pytest.fixture(scope="module")
def controllers(arm_plant):
    return {scheme: MakeHybridController(arm_plant, scheme, CASE2_SELECTION) for scheme in SCHEMES}


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_blocks_and_connections(controllers, scheme):
    controller = controllers[scheme]
    assert Connections(controller.diagram) == EXPECTED[scheme]
    names = {system.get_name() for system in controller.diagram.GetSystems()}
    assert names == {name for edge in EXPECTED[scheme] for name in (edge[0], edge[2])}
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
    converted = controllers[scheme].diagram.ToAutoDiffXd()
    context = converted.CreateDefaultContext()
    for i in range(converted.num_input_ports()):
        port = converted.get_input_port(i)
        port.FixValue(context, np.array([AutoDiffXd(0.1 * (k + 1)) for k in range(port.size())], dtype=object))
    torque = converted.GetOutputPort("actuation").Eval(context)
    assert torque.shape == (2,) and isinstance(torque[0], AutoDiffXd)


def test_controller_output_matches_hand_computation(arm_plant):
    """Figure 3 at one state, every path active, against numpy."""
    gains_kp, gains_kv = np.array([2500.0, 400.0]), np.array([300.0, 30.0])
    controller = MakeHybridController(arm_plant, "generalized", CASE2_SELECTION,
                                      HybridGains(force_kf=0.7, force_kd=3.0))
    diagram = controller.diagram
    context = diagram.CreateDefaultContext()
    q, v = np.array([0.2, 1.1]), np.array([0.3, -0.4])
    x_d, xdot_d = np.array([0.5, 0.6]), np.array([0.01, 0.02])
    f_d, f = np.array([1.0, -2.0]), np.array([0.5, 0.5])
    z_theta, z_tau = np.array([0.1, 0.2, 0.3, 0.4]), np.array([5.0, -3.0])
    for name, value in {"estimated_state": np.concatenate([q, v]), "desired_task_state": np.concatenate([x_d, xdot_d]),
                        "desired_force": f_d, "measured_force": f, "z_theta": z_theta, "z_tau": z_tau}.items():
        diagram.GetInputPort(name).FixValue(context, value)
    J = ah.jacobian(*q)
    S = CASE2_SELECTION
    S_perp = np.eye(2) - S
    SJ_plus = np.linalg.pinv(S @ J)
    N = np.eye(2) - np.linalg.pinv(J) @ J          # zero here: J is square and regular
    theta_es = SJ_plus @ (x_d - ah.tip_position(*q)) + N @ z_theta[:2]
    theta_dot_es = SJ_plus @ (xdot_d - J @ v) + N @ z_theta[2:]
    tau_position = gains_kp * theta_es + gains_kv * theta_dot_es
    F = (S_perp @ J).T
    tau_force = F @ f_d + 0.7 * (F @ (f_d - f) + N @ z_tau) + 3.0 * (F @ (-J @ v))
    np.testing.assert_allclose(diagram.GetOutputPort("actuation").Eval(context), tau_position + tau_force,
                               rtol=1e-10, atol=1e-10)
