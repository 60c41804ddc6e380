"""The analysis sees the wall that is simulated: friction by default, and the
stiffness at which the discrete contact stops resolving a sliding tool.

Independent checks: Drake's own contact results (the depth the geometry
finds at each step), the simulation's outcome, and the nonlinear loop
stepped by Drake's simulator against the linearization's |z|."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hybrid_drake.analysis.state_layout import stacked_state
from hybrid_drake.analysis.stability import ContactLinearizer, contact_stability, one_step_drift
from hybrid_drake.blocks.kinematics import task_jacobian
from hybrid_drake.cli import main
from hybrid_drake.tasks.contact_tasks import TASK_GAINS, build_task_simulation, make_task, run_task


def test_stability_and_simulate_see_the_same_friction_by_default(tmp_path, capsys):
    """No --friction: both commands use the material's μ = 0.2 and say so
    (header and JSON); --friction 0 reaches both the same way."""
    for friction in ([], ["--friction", "0"]):
        analysed, simulated = tmp_path / "a.json", tmp_path / "s.json"
        assert main(["stability", "--samples", "1", *friction, "--json", str(analysed)]) == 0
        assert main(["simulate", "--duration", "0.05", *friction, "--json", str(simulated)]) == 0
        a, s = json.loads(analysed.read_text()), json.loads(simulated.read_text())
        mu = 0.0 if friction else 0.2
        assert a["friction"] == pytest.approx(mu) and s["friction"] == pytest.approx(mu)
        assert a["contact"] == s["contact"] == "point-tamsi"
        assert a["stiffness_at_force"] == pytest.approx(s["stiffness_at_force"])
        out = capsys.readouterr().out
        assert out.count(f"μ = {mu:g},") == 2


def test_one_step_drift_is_the_depth_drake_finds():
    """While sliding on a stiff wall (k = 1e9 N/m, frictionless), the depth
    Drake's geometry finds at step k + 1 is the depth TAMSI's force kept,
    f_k/k, plus the second-order drift δ(q_k, v_k+1): the quantity the
    analysis compares with f_d/k."""
    k = 1e9
    task = make_task("wall-slide", stiffness=k, friction=0.0, duration=0.9)
    simulation = build_task_simulation(task, "stable")
    plant, simulator = simulation.closed_loop.plant, simulation.simulator
    simulator.Initialize()
    simulator.AdvanceTo(0.8)
    records = []
    for step in range(6):
        context = plant.GetMyContextFromRoot(simulator.get_context())
        results = plant.get_contact_results_output_port().Eval(context)
        assert results.num_point_pair_contacts() == 1
        info = results.point_pair_contact_info(0)
        records.append((plant.GetPositions(context).copy(), plant.GetVelocities(context).copy(),
                        info.point_pair().depth, np.linalg.norm(info.contact_force())))
        simulator.AdvanceTo(0.8 + 1e-3 * (step + 1))
    press = task.scenario.surfaces[0].inward_normal
    frame, axes = task.arm.end_effector, task.arm.task_axes
    checked = 0
    for (q, _, _, force), (_, v_next, depth_next, _) in zip(records, records[1:]):
        delta = one_step_drift(plant, frame, axes, q, task_jacobian(plant, q, frame, axes) @ v_next, press, 1e-3)
        assert delta < -0.5 * force / k                    # out of the wall, and large against f/k
        assert depth_next == pytest.approx(force / k + delta, abs=0.01 * abs(delta))
        checked += 1
    assert checked == 5


# Frictionless: the verdict is the stiffness's alone; with the default μ = 0.2
# two points (at 1e3 and 1e4 N/m the at-rest friction mode is weakly unstable,
# +1 1/s, which a 2 s run does not show; see test_rest_friction_mode...).
SWEEP = [(k, 0.0) for k in (1e3, 1e5, 1e7, 1e8, 1e9, 1e10, 1e12)] + [(1e6, 0.2), (1e10, 0.2)]


@pytest.mark.parametrize("stiffness, friction", SWEEP)
def test_stiffness_sweep_verdict_matches_the_simulation(stiffness, friction):
    """Two-link wall-slide, stable scheme, 1 ms, point-tamsi, 2 s (past the
    slide's peak speed at 1.5 s): 'stable' exactly where the run keeps
    contact without diverging; above k ≈ 3e8 N/m the verdict is
    'unresolved' and the run loses the wall."""
    task = make_task("wall-slide", stiffness=stiffness, friction=friction, duration=2.0)
    analysis = contact_stability(task, "stable", samples=5)
    result = run_task(build_task_simulation(task, "stable"))
    held = not result.diverged and result.contact_lost is None
    assert analysis.verdict in ("stable", "unresolved")
    assert (analysis.verdict == "stable") == held, (analysis.verdict, result.reason, result.contact_lost)
    assert analysis.resolution.stiffness_limit == pytest.approx(3.0e8, rel=0.1)


def test_rest_friction_mode_grows_as_analysed():
    """The at-rest friction mode (two-link wall-slide held at s = 200 mm, μ =
    0.2, stable scheme, 1 ms): Drake's nonlinear loop, stepped from the
    equilibrium plus a small push along the unstable eigenvector, grows as
    the linearization's |z|^N.  With the force law's k_i = 20 1/s
    (TASK_GAINS: the two-link's shipped k_i, 10 1/s, keeps this mode inside
    the unit circle, tests/test_shipped_gains.py)."""
    task = make_task("wall-slide", friction=0.2)
    analysis = ContactLinearizer(task, "stable", TASK_GAINS)
    linearizer = analysis.linearizer
    inputs = analysis.references(0.2)
    state, A = analysis.analyse(0.2, task.q0)[0], None
    A = linearizer.state_matrix(state, inputs)
    z, V = np.linalg.eig(A)
    worst = int(np.argmax(np.abs(z)))
    assert abs(z[worst]) == pytest.approx(1.0013, abs=2e-4)
    push = 1e-3 * np.real(V[:, worst]) / np.max(np.abs(V[:, worst]))     # N of filtered force, tiny slips
    diagram = analysis.loop.diagram
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    for name, value in inputs.items():
        diagram.GetInputPort(name).FixValue(context, value)
    full = linearizer.full_state(state + push)
    offsets = np.cumsum([0] + [context.get_discrete_state().get_vector(i).size()
                               for i in range(context.num_discrete_state_groups())])
    for i in range(context.num_discrete_state_groups()):
        context.SetDiscreteState(i, full[offsets[i]:offsets[i + 1]])
    steps = 1500
    simulator.AdvanceTo(steps * 1e-3)
    deviation = stacked_state(context, True)[linearizer.kept] - state
    predicted = np.linalg.matrix_power(A, steps) @ push
    assert np.linalg.norm(predicted) > 5 * np.linalg.norm(push)          # it grows: |z|^1500 ≈ 7
    assert np.linalg.norm(deviation - predicted) < 0.05 * np.linalg.norm(predicted)
