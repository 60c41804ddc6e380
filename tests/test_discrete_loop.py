"""The discrete loop that is simulated is the loop that is analysed."""

import numpy as np
import pytest

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.analysis.linearization import ClosedLoopLinearizer
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION, BuildClosedLoop
from hybrid_drake.analysis.stability import ContactLinearizer, contact_stability
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task


@pytest.mark.parametrize("scheme", ["stable", "zhang-paul"])
def test_discrete_eigenvalues_approach_the_continuous_ones(scheme):
    """ln(z)/H → λ as H → 0 (free space, Case 2 at θ2 = 75°), at first order
    in H; both against the analytic Eq. 57."""
    q = np.radians([0.0, 75.0])
    exact = ah.eigenvalues(*q, CASE2_SELECTION, CASE2_KP, CASE2_KV, stable=scheme == "stable")
    exact = np.sort_complex(exact[np.argsort(np.abs(exact))[2:]])
    errors = []
    for H in (1e-3, 1e-4):
        analysis = ClosedLoopLinearizer(BuildClosedLoop(scheme, time_step=H)).eigenanalysis(q)
        assert analysis.discrete and analysis.num_structural == 2
        np.testing.assert_allclose(analysis.structural, 1.0, atol=1e-6)      # z = 1: s = 0
        errors.append(np.max(np.abs(np.sort_complex(analysis.s_plane_roots) - exact) / np.abs(exact)))
    assert errors[1] < 0.2 * errors[0] and errors[1] < 2e-3


def test_a_perturbed_equilibrium_decays_at_the_rate_of_the_largest_z():
    """Simulate the 1 ms loop from its in-contact equilibrium plus a small
    push along the slowest mode: the mode's amplitude, read with its left
    eigenvector off the simulated states, shrinks by |z| per step."""
    task = make_task("wall-slide", friction=0.0, duration=1.0)
    analysis = ContactLinearizer(task, "stable", time_step=1e-3)
    linearizer = analysis.linearizer
    inputs = analysis.references(0.0)
    from hybrid_drake.analysis.equilibrium import solve_equilibrium

    x_star = solve_equilibrium(linearizer, analysis.initial_guess(0.0, task.q0), inputs)
    A = linearizer.state_matrix(x_star, inputs)
    z, right = np.linalg.eig(A)
    k = int(np.argmax(np.abs(z)))
    left = np.linalg.inv(right)[k]
    push = 1e-6 * np.real(right[:, k]) / np.max(np.abs(np.real(right[:, k])))
    # The same loop, stepped by its own discrete update with the references held.
    diagram, context = linearizer.diagram, linearizer.diagram.CreateDefaultContext()
    for name, value in inputs.items():
        diagram.GetInputPort(name).FixValue(context, value)
    x = linearizer.full_state(x_star + push)
    amplitudes = []
    for step in range(400):
        groups = context.get_discrete_state()
        offset = 0
        for i in range(groups.num_groups()):
            size = groups.get_vector(i).size()
            context.SetDiscreteState(i, x[offset:offset + size])
            offset += size
        amplitudes.append(abs(left @ (x[linearizer.kept] - x_star)))
        values = diagram.EvalUniquePeriodicDiscreteUpdate(context)
        x = np.concatenate([values.get_vector(i).CopyToVector() for i in range(values.num_groups())])
    rate = (amplitudes[-1] / amplitudes[100]) ** (1.0 / (len(amplitudes) - 101))
    assert np.log(rate) == pytest.approx(np.log(abs(z[k])), rel=0.05)
    # And the simulator takes exactly that step: one simulated period.
    simulation = build_task_simulation(task, "stable")
    assert simulation.closed_loop.plant.time_step() == linearizer.time_step


@pytest.mark.parametrize("scheme", ["zhang-paul", "craig-raibert"])
def test_the_schemes_that_lose_the_wall_are_unstable_where_they_lose_it(scheme):
    """The J⁻¹SJ schemes lose the wall in the 1 ms simulation; the 1 ms
    analysis has |z| > 1 at the path position where they do (and stable
    before it, at the start of the slide)."""
    task = make_task("wall-slide", friction=0.0, duration=2.5)
    result = run_task(build_task_simulation(task, scheme))
    assert result.contact_lost is not None
    lost_at = float(task.tangential_path(result.contact_lost)[0])
    analysis = contact_stability(task, scheme, samples=2, slide=lost_at)   # s = 0 and s = lost_at
    assert analysis.max_abs_z[0] < 1.0 < analysis.max_abs_z[-1]


def test_the_stable_scheme_keeps_the_wall_and_is_stable_all_along():
    task = make_task("wall-slide", friction=0.0, duration=2.5)
    assert np.all(contact_stability(task, "stable", samples=5).max_abs_z < 1.0)
    stable = run_task(build_task_simulation(task, "stable"))
    assert stable.contact_lost is None and not stable.diverged


@pytest.mark.parametrize("robot, task_name, scheme, options", [
    ("three-link", "wall-slide", "generalized", {"z_theta": "joint-error"}),
    ("panda", "table-circle", "generalized", {"constraint_frame": "end_effector"}),
    ("panda", "table-circle", "stable", {"engine": "blocks"})])
def test_the_margins_log_is_the_monitor_blocks_output_in_the_loop(robot, task_name, scheme, options):
    """The run's margins (computed when read, from the logged state) are
    what the KinematicStabilityMonitor block outputs when wired to the
    loop's own jacobian (and selection) at those states; with a null-space
    gain (z_θ = θ_e) and with a tool-fixed constraint frame."""
    from hybrid_drake.blocks.stability_monitor import KinematicStabilityMonitor
    from hybrid_drake.tasks.simulation import MONITOR_PERIOD

    task = make_task(task_name, robot, duration=0.1)
    simulation = build_task_simulation(task, scheme, **options)
    simulation.simulator.AdvanceTo(0.1)
    log = simulation.loggers["kinematic_margins"].FindLog(simulation.simulator.get_context())
    np.testing.assert_allclose(log.sample_times(), np.arange(6) * MONITOR_PERIOD, atol=1e-12)
    states = simulation.loggers["state"].FindLog(simulation.simulator.get_context())
    loop = simulation.closed_loop
    gain = 1.0 * np.eye(loop.controller.num_joints) if options.get("z_theta") == "joint-error" else None
    monitor = KinematicStabilityMonitor(loop.controller, gain)
    monitor_context, loop_context = monitor.CreateDefaultContext(), loop.diagram.CreateDefaultContext()
    for t, margins in zip(log.sample_times(), log.data().T):
        state = states.data()[:, int(np.argmin(np.abs(states.sample_times() - t)))]
        loop.plant.SetPositionsAndVelocities(loop.diagram.GetMutableSubsystemContext(loop.plant, loop_context), state)
        for name in ("jacobian", "selection"):
            if monitor.HasInputPort(name):
                monitor.GetInputPort(name).FixValue(monitor_context, loop.diagram.GetOutputPort(name).Eval(loop_context))
        np.testing.assert_array_equal(margins, monitor.get_output_port().Eval(monitor_context))


def test_kinematic_stability_monitor_along_the_run():
    """The monitor's margins at the logged configurations equal Conditions I
    and II computed here from Eq. 58's Jacobian; (SJ)⁺ meets both all along
    wall-slide, J⁻¹SJ fails Condition I on (SJ)⁺(SJ)'s complement."""
    from hybrid_drake.analysis import an_hollerbach as ah

    task = make_task("wall-slide", duration=1.0)
    for scheme, met in (("stable", 1.0), ("zhang-paul", 0.0)):
        result = run_task(build_task_simulation(task, scheme))
        assert result.conditions_met_fraction == met
        S = task.selection
        for k in (0, result.margin_time.size // 2, result.margin_time.size - 1):
            i = int(np.argmin(np.abs(result.time - result.margin_time[k])))
            J = ah.jacobian(*result.joint_angles[i])
            G = np.linalg.pinv(S @ J) @ S @ J if scheme == "stable" else np.linalg.solve(J, S @ J)
            P = np.linalg.pinv(S @ J) @ S @ J
            expected = [np.min(np.linalg.eigvalsh(0.5 * (A + A.T))) for A in (P @ G, (np.eye(2) - P) @ G)]
            expected.append(1.0 - np.linalg.norm(G, 2))
            np.testing.assert_allclose(result.kinematic_margins[k], expected, atol=1e-9)
