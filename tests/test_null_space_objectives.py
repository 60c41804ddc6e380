"""Section 5.3.1: a z_θ that keeps Figure 3 kinematically stable
(z_θ = α θ_e, 0 ≤ α ≤ 1, Eqs. 48 and 52), against direct numpy evaluations
of the paper's inequalities, and the monitor that includes it."""

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder

from hybrid_drake.blocks.stability_monitor import kinematic_stability_conditions
from hybrid_drake.blocks.stability_monitor import kinematic_margins
from hybrid_drake.blocks.null_space import JointErrorObjective, null_space_conditions
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task


def redundant_case(rng, m=2, n=4):
    J = rng.normal(size=(m, n))
    a = rng.uniform(0, np.pi)
    e = np.array([np.cos(a), np.sin(a)])
    S = np.outer(e, e)                         # one position-controlled direction
    return J, S, rng.normal(size=n)


def paper_inequalities(J, S, theta_e, z):
    """Eq. 48 (second line) and Eq. 52, straight from numpy's pinv."""
    n = J.shape[1]
    N = np.eye(n) - np.linalg.pinv(J) @ J
    SJ = S @ J
    complement = np.eye(n) - np.linalg.pinv(SJ) @ SJ
    return theta_e @ N @ z, np.linalg.norm(complement @ theta_e) - np.linalg.norm(N @ z)


@pytest.mark.parametrize("alpha", [0.0, 0.3, 1.0])
def test_joint_error_z_theta_satisfies_eqs_48_and_52(alpha, rng):
    for _ in range(20):
        J, S, theta_e = redundant_case(rng)
        eq48, eq52 = paper_inequalities(J, S, theta_e, alpha * theta_e)
        assert eq48 >= -1e-12 and eq52 >= -1e-12
        np.testing.assert_allclose(null_space_conditions(J, S, theta_e, alpha * theta_e), (eq48, eq52), atol=1e-10)


def test_arbitrary_z_theta_breaks_them(rng):
    broken_48 = broken_52 = 0
    for _ in range(20):
        J, S, theta_e = redundant_case(rng)
        eq48, _ = paper_inequalities(J, S, theta_e, -theta_e)
        _, eq52 = paper_inequalities(J, S, theta_e, 3.0 * theta_e)
        broken_48 += eq48 < 0
        broken_52 += eq52 < 0
    assert broken_48 == 20          # N θ_e ≠ 0 for a generic redundant J: −θ_e always fails Eq. 48
    assert broken_52 > 0


def test_joint_error_objective_block_is_alpha_times_the_joint_error(rng):
    block = JointErrorObjective(3, 0.4)
    context = block.CreateDefaultContext()
    desired, measured = rng.normal(size=6), rng.normal(size=6)
    block.GetInputPort("desired_joint_state").FixValue(context, desired)
    block.GetInputPort("estimated_state").FixValue(context, measured)
    np.testing.assert_allclose(block.GetOutputPort("z_theta").Eval(context), 0.4 * (desired - measured), atol=1e-15)
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match=r"in \[0, 1\] \(Eqs. 48 and 52\)"):
            JointErrorObjective(3, bad)
    DiagramBuilder().AddSystem(block)


@pytest.mark.parametrize("alpha, holds", [(0.0, True), (0.7, True), (1.0, True), (1.5, False)])
def test_monitor_with_z_theta_matches_the_conditions(alpha, holds, rng):
    """Margins of G + αN (numpy) = the monitor's; all ≥ 0 for α ≤ 1, Condition
    II fails beyond (‖P + αN‖₂ = α)."""
    from hybrid_drake.blocks.pseudoinverse import UNDAMPED

    for _ in range(10):
        J, S, _ = redundant_case(rng)
        margins = kinematic_margins("selected_pseudoinverse", J, S, UNDAMPED, alpha * np.eye(4))
        SJ = S @ J
        G = np.linalg.pinv(SJ) @ SJ
        conditions = kinematic_stability_conditions(G, J, S, alpha * np.eye(4))
        np.testing.assert_allclose(margins, [conditions.condition_I_range, conditions.condition_I_null,
                                             1 - conditions.condition_II_gain], atol=1e-10)
        full = G + (np.eye(4) - np.linalg.pinv(J) @ J) * alpha
        np.testing.assert_allclose(1 - margins[2], np.linalg.norm(full, 2), atol=1e-10)
        assert (margins.min() >= -1e-9) == holds


def test_three_link_wall_slide_with_joint_error_z_theta_keeps_the_wall_and_the_conditions():
    task = make_task("wall-slide", robot="three-link", duration=3.0)
    simulation = build_task_simulation(task, "generalized", z_theta="joint-error")
    assert "joint_error_objective" in [s.get_name() for s in simulation.closed_loop.diagram.GetSystems()]
    result = run_task(simulation)
    assert not result.diverged and result.contact_lost is None
    assert result.tracking_rms_m < 2e-3
    assert result.conditions_met_fraction == 1.0
    # (Without any z_θ the same task drifts in the null space and loses the
    # wall at 2.4 s: tests/test_three_link.py, the stable scheme.)


def three_link_case(rng):
    from hybrid_drake.blocks.null_space import EffortRedistribution
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.models import ROBOTS

    arm = ROBOTS["three-link"]
    plant = MakeArmPlant(arm)
    source = EffortRedistribution(plant, arm.end_effector, arm.task_axes, (80.0, 40.0, 12.0))
    q = np.radians([-35.0, 64.0, 108.0]) + rng.uniform(-0.2, 0.2, 3)
    return plant, arm, source, q, np.array([10.0, -3.0])


def test_effort_gradient_is_finite_differences_of_the_weighted_static_torques(rng):
    """c(θ) = ½ Σ (τ_i/τ_max,i)², τ = Jᵀf − τ_g (here τ_g = 0, planar), from
    the plant directly; its gradient at a 100× larger step."""
    plant, arm, source, q, f = three_link_case(rng)
    limits = np.array([150.0, 100.0, 50.0])                      # the URDF's effort limits
    context = plant.CreateDefaultContext()

    def cost(qi):
        plant.SetPositions(context, qi)
        J = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kQDot,
                                                    plant.GetFrameByName("end_effector"), np.zeros(3),
                                                    plant.world_frame(), plant.world_frame())[:2]
        return 0.5 * np.sum((J.T @ f / limits) ** 2)

    h = 1e-4
    numeric = np.array([(cost(q + h * e) - cost(q - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(source.gradient(q, f), numeric, rtol=1e-6)


def test_effort_z_tau_commands_no_static_tip_force_and_descends_the_cost(rng):
    """N z_τ: (Jᵀ)⁺ N z_τ = 0 (no tip force at rest, Eq. 36's claim), and the
    self-motion it drives lowers c to first order."""
    plant, arm, source, q, f = three_link_case(rng)
    from hybrid_drake.blocks.kinematics import task_jacobian

    J = task_jacobian(plant, q, arm.end_effector, arm.task_axes)
    N = np.eye(3) - np.linalg.pinv(J) @ J
    z = source.command(q, f)
    np.testing.assert_allclose(np.linalg.pinv(J.T) @ (N @ z), 0.0, atol=1e-12)
    speed = np.linalg.solve(np.diag([80.0, 40.0, 12.0]), z)                   # v_s = Kv⁻¹ z_τ
    assert source.gradient(q, f) @ speed < 0
    assert np.linalg.norm(speed) <= source.max_speed + 1e-12


def test_posture_reference_is_the_middle_of_asymmetric_limits():
    from hybrid_drake.blocks.null_space import posture_reference
    from hybrid_drake.diagrams import MakeArmPlant

    panda = MakeArmPlant("panda")            # limits from the URDF, e.g. joint 4 [−3.0718, −0.0698]
    lower = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    upper = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
    np.testing.assert_allclose(posture_reference(panda, np.full(7, 9.0)), 0.5 * (lower + upper), atol=1e-12)


def test_posture_matrices_and_block(rng):
    from hybrid_drake.blocks.null_space import PostureObjective, posture_matrices

    reference = rng.normal(size=3)
    D, y0 = posture_matrices(reference)
    np.testing.assert_array_equal(D, -np.eye(6))
    np.testing.assert_array_equal(y0, np.r_[reference, np.zeros(3)])
    block = PostureObjective(reference)
    context = block.CreateDefaultContext()
    state = rng.normal(size=6)
    block.GetInputPort("estimated_state").FixValue(context, state)
    np.testing.assert_allclose(block.GetOutputPort("z_theta").Eval(context),
                               np.r_[reference - state[:3], -state[3:]], atol=1e-15)
    np.testing.assert_array_equal(block.reference, reference)


def test_self_motion_damping_block_is_zero_and_minus_the_velocity(rng):
    from hybrid_drake.blocks.null_space import SelfMotionDamping

    block = SelfMotionDamping(3)
    context = block.CreateDefaultContext()
    state = rng.normal(size=6)
    block.GetInputPort("estimated_state").FixValue(context, state)
    np.testing.assert_array_equal(block.GetOutputPort("z_theta").Eval(context), np.r_[np.zeros(3), -state[3:]])


def test_null_space_conditions_near_a_singularity_are_undamped(rng):
    """With a singular value below the damping threshold the conditions use
    the undamped projectors (numpy's pinv), not the damped policy."""
    U, _ = np.linalg.qr(rng.normal(size=(2, 2)))
    V, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    J = U @ np.diag([1.0, 0.01]) @ V[:2]
    S = np.diag([1.0, 0.0])
    theta_e, z = rng.normal(size=4), rng.normal(size=4)
    np.testing.assert_allclose(null_space_conditions(J, S, theta_e, z), paper_inequalities(J, S, theta_e, z),
                               rtol=1e-9, atol=1e-12)


def test_effort_redistribution_as_a_block(rng):
    """Its ports, its 50 Hz zero-order hold of command(θ, f), its weights
    from the effort limits, and its refusals."""
    from pydrake.systems.analysis import Simulator

    from hybrid_drake.blocks.null_space import EffortRedistribution, effort_weights

    plant, arm, source, q, f = three_link_case(rng)
    np.testing.assert_allclose(source.weights, 1.0 / np.array([150.0, 100.0, 50.0]) ** 2)
    np.testing.assert_allclose(effort_weights(plant), source.weights)
    assert (source.GetInputPort("estimated_state").size(), source.GetInputPort("desired_force").size(),
            source.GetOutputPort("z_tau").size()) == (6, 2, 3)
    simulator = Simulator(source)
    context = simulator.get_mutable_context()
    source.GetInputPort("estimated_state").FixValue(context, np.r_[q, np.zeros(3)])
    source.GetInputPort("desired_force").FixValue(context, f)
    simulator.AdvanceTo(0.001)                          # the update at t = 0 has run, the next is at 0.02 s
    expected = source.command(q, f)
    np.testing.assert_allclose(source.GetOutputPort("z_tau").Eval(context), expected, rtol=1e-12)
    source.GetInputPort("estimated_state").FixValue(context, np.r_[q + 0.1, np.zeros(3)])
    simulator.AdvanceTo(0.019)
    np.testing.assert_allclose(source.GetOutputPort("z_tau").Eval(context), expected, rtol=1e-12)    # held
    simulator.AdvanceTo(0.021)
    np.testing.assert_allclose(source.GetOutputPort("z_tau").Eval(context), source.command(q + 0.1, f), rtol=1e-12)
    assert source.rate == 100.0 and source.max_speed == 0.3
    np.testing.assert_array_equal(source.damping, np.diag([80.0, 40.0, 12.0]))
    assert EffortRedistribution(plant, arm.end_effector, arm.task_axes, 1.0, rate=0.0).rate == 0.0    # z_τ = 0
    for bad in ({"rate": -1.0}, {"max_speed": 0.0}, {"period": 0.0}):
        with pytest.raises(ValueError, match="rate >= 0, max_speed > 0 and period > 0"):
            EffortRedistribution(plant, arm.end_effector, arm.task_axes, 1.0, **bad)


def test_static_torque_includes_gravity_on_the_panda():
    """τ_s = Jᵀf − τ_g: at rest with f = 0 it is the gravity compensation
    Drake's inverse dynamics gives (an independent C++ path)."""
    from pydrake.systems.controllers import InverseDynamics

    from hybrid_drake.blocks.null_space import static_torque
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.models import ROBOTS

    arm = ROBOTS["panda"]
    plant = MakeArmPlant(arm)
    q = np.array(arm.start) + 0.2
    tau = static_torque(plant, plant.CreateDefaultContext(), plant.GetFrameByName(arm.end_effector), arm.task_axes,
                        q, np.zeros(6))
    gravity = InverseDynamics(plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation)
    context = gravity.CreateDefaultContext()
    gravity.get_input_port_estimated_state().FixValue(context, np.r_[q, np.zeros(7)])
    np.testing.assert_allclose(tau, gravity.get_output_port_generalized_force().Eval(context), atol=1e-10)


def test_effort_command_unsaturated_is_minus_rate_times_the_projected_gradient(rng):
    from hybrid_drake.blocks.kinematics import task_jacobian

    plant, arm, source, q, f = three_link_case(rng)
    small = 1e-3 * f                                        # a tiny force: v_s well below max_speed
    J = task_jacobian(plant, q, arm.end_effector, arm.task_axes)
    N = np.eye(3) - np.linalg.pinv(J) @ J
    speed = -source.rate * (N @ source.gradient(q, small))
    assert np.linalg.norm(speed) < 0.1 * source.max_speed
    np.testing.assert_allclose(source.command(q, small), np.diag([80.0, 40.0, 12.0]) @ speed, rtol=1e-9)
    big = source.command(q, 1e3 * f)                         # saturated: exactly max_speed
    np.testing.assert_allclose(np.linalg.norm(np.linalg.solve(np.diag([80.0, 40.0, 12.0]), big)), source.max_speed)


def test_effort_weights_fill_missing_limits():
    from hybrid_drake.blocks.null_space import effort_weights

    class Limits:
        def __init__(self, limits):
            self.limits = limits

        def GetEffortUpperLimits(self):
            return self.limits

    np.testing.assert_allclose(effort_weights(Limits([np.inf, 50.0, 0.0, 20.0])), 1.0 / np.array([50.0] * 3 + [20.0]) ** 2)
    np.testing.assert_allclose(effort_weights(Limits([np.inf, 0.5])), [4.0, 4.0])
    np.testing.assert_allclose(effort_weights(Limits([np.inf, np.inf])), [1.0, 1.0])


def test_joint_error_objective_default_and_zero_gains(rng):
    block = JointErrorObjective(2)
    assert block.gain == 1.0
    context = block.CreateDefaultContext()
    desired, measured = rng.normal(size=4), rng.normal(size=4)
    block.GetInputPort("desired_joint_state").FixValue(context, desired)
    block.GetInputPort("estimated_state").FixValue(context, measured)
    np.testing.assert_allclose(block.GetOutputPort("z_theta").Eval(context), desired - measured, atol=1e-15)
    assert JointErrorObjective(2, 0.0).gain == 0.0
