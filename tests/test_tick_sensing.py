"""Force sensing inside the fused engine's tick
(``hybrid_drake.engines.tick_sensing``): joint-torque sensing, and the
Panda's wrist F/T reading from τ_c and three C++ accelerometers, the same
closed loop as the blocks engine's sensor systems (estimator or wrist
sensor, filter, bias, noise, dropouts, delay), one Python calculation per
step, and the sensor's systems kept where the tick does not model them.

The reference is never the tick's formula: it is the blocks engine's loop,
whose sensor is a Drake system reading the plant's τ_c and the
controller's J (joint torques) or the weld's reaction wrench (wrist),
filtered by a C++ ``LinearSystem``, and Drake's contact results (the true
force).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.framework import LeafSystem

from hybrid_drake.blocks.sensing import SensorOptions, filter_pole
from hybrid_drake.engines import kernel
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

FAULTS = {"noise_std": 0.3, "bias": 0.5, "dropouts": ((0.1, 0.15),), "delay_steps": 2}
CASES = [("two-link", "wall-slide", 0.4, {}, "joint-torque"), ("two-link", "wall-slide", 0.4, FAULTS, "joint-torque"),
         ("panda", "table-circle", 0.25, {}, "joint-torque"), ("panda", "table-circle", 0.25, FAULTS, "joint-torque"),
         ("panda", "table-circle", 0.25, {}, "wrist"), ("panda", "table-circle", 0.25, FAULTS, "wrist")]


def simulate(robot, task_name, duration, faults, engine, in_tick=True, kind="joint-torque"):
    task = make_task(task_name, robot, duration=duration, sensor=SensorOptions(kind=kind, seed=7, **faults))
    task.scenario.sensing_in_tick = in_tick         # True: also the wrist's with the plain-Python kernel
    simulation = build_task_simulation(task, "stable", engine=engine)
    return simulation, run_task(simulation)


def logged(simulation, name):
    return simulation.loggers[name].FindLog(simulation.simulator.get_context()).data()


@pytest.fixture(scope="module", params=CASES, ids=[f"{r}-{k}-{'faults' if f else 'clean'}" for r, _, _, f, k in CASES])
def pair(request):
    robot, task_name, duration, faults, kind = request.param
    return {engine: simulate(robot, task_name, duration, faults, engine, kind=kind) for engine in ("blocks", "fused")}


def test_the_tick_senses_as_the_sensor_systems(pair):
    """Joint angles (rad), the true force from Drake's contact results (N),
    what the controller read (N) and the unfiltered estimate, over the run."""
    (blocks, b), (fused, f) = pair["blocks"], pair["fused"]
    assert (blocks.sensing, fused.sensing, f.to_json()["sensing"]) == ("systems", "tick", "tick")
    assert not fused.closed_loop.diagram.HasSubsystemNamed("force_sensor")
    assert b.time.shape == f.time.shape
    assert np.max(np.abs(b.joint_angles - f.joint_angles)) < 1e-9
    assert np.max(np.abs(b.normal_force - f.normal_force)) < 1e-9
    assert np.max(np.abs(b.normal_force)) > 0.5 * b.force                       # it pressed
    measured = logged(blocks, "measured_force")
    assert np.max(np.abs(measured - logged(fused, "measured_force"))) < 1e-9
    if "contact_force" in fused.loggers:                  # joint torques: the estimate, from the logged τ_c
        assert np.max(np.abs(logged(blocks, "contact_force") - logged(fused, "contact_force"))) < 1e-9
    figures = {k: v for k, v in b.to_json().items() if isinstance(v, float)}
    for name, value in figures.items():
        assert f.to_json()[name] == pytest.approx(value, rel=1e-9, abs=1e-9), name


def test_the_faults_reach_the_tick(pair):
    """With faults the reading is not the clean filter's: the noise is
    there (and the same draws as the systems'), the dropout holds it, the
    delay shifts it."""
    (blocks, _), (fused, _) = pair["blocks"], pair["fused"]
    options = fused.task.scenario.sensor
    measured, force = logged(fused, "measured_force"), logged(blocks, "contact_force")     # the sensor system's
    a, d = filter_pole(1e-3, options.time_constant), options.delay_steps
    clean = np.zeros_like(force)
    for k in range(force.shape[1] - 1):
        clean[:, k + 1] = a * clean[:, k] + (1 - a) * force[:, k]
    if not options.has_faults:
        assert np.max(np.abs(measured - clean)) < 1e-9
        return
    times = fused.loggers["measured_force"].FindLog(fused.simulator.get_context()).sample_times()
    held = np.flatnonzero((times > 0.1 + (d + 1.5) * 1e-3) & (times < 0.15 + (d - 0.5) * 1e-3))
    assert np.max(np.abs(np.diff(measured[:, held], axis=1))) == 0.0            # the dropout holds
    assert np.max(np.abs(measured[:, d + 5:] - clean[:, 5:clean.shape[1] - d])) > 0.05
    np.testing.assert_array_equal(measured[:, :d + 1], 0.0)


def _python_systems(diagram):
    """The leaf systems of ``diagram`` written in Python (not Drake's C++)."""
    found = []
    for system in diagram.GetSystems():
        if hasattr(system, "GetSystems"):
            found += _python_systems(system)
        elif isinstance(system, LeafSystem) and not type(system).__module__.startswith("pydrake"):
            found.append(system)
    return found


@pytest.mark.parametrize("kind", ["joint-torque", "wrist"])
@pytest.mark.parametrize("variant", ["python", "numba"])
def test_one_python_calculation_per_step(monkeypatch, variant, kind):
    """The Panda with either sensor (its truth from the logged τ_c): the
    controller is the diagram's only Python system, and its kernel runs
    once per step."""
    if variant == "numba" and kernel.NUMBA is None:
        pytest.skip(f"the numba kernel: {kernel.NO_NUMBA}")
    monkeypatch.setattr(kernel, "COMPILED", variant == "numba")
    task = make_task("table-circle", "panda", duration=0.05, sensor=SensorOptions(kind=kind))
    task.scenario.sensing_in_tick = True
    simulation = build_task_simulation(task, "stable", engine="fused")
    assert (simulation.sensing, simulation.truth) == ("tick", "joint-torques")
    controller = simulation.closed_loop.controller_system.controller
    assert [type(s).__name__ for s in _python_systems(simulation.diagram)] == ["FusedHybridController"]
    calls, tick = [], controller.kernel.packed_tick

    def counted(*args):
        calls.append(args[3])
        return tick(*args)

    monkeypatch.setattr(controller.kernel, "packed_tick", counted)
    simulation.simulator.AdvanceTo(0.05)
    steps = round(0.05 / 1e-3)
    assert len(calls) in (steps, steps + 1) and len(set(calls)) == len(calls)


def test_where_the_tick_does_not_model_the_sensor_the_systems_stay():
    """The wrist sensor of a planar arm (τ_c does not determine the
    contact's moment there) or with a payload, the blocks engine, a sensor
    sampled at another period, or ``sensing_in_tick`` off: the sensor's
    systems, said so."""
    from hybrid_drake.tasks.scenarios import Payload

    wrist = build_task_simulation(make_task("wall-slide", duration=0.1), "stable", engine="fused")
    assert wrist.sensing == "systems" and wrist.closed_loop.diagram.HasSubsystemNamed("force_sensor")
    loaded = make_task("table-circle", "panda", duration=0.1)
    loaded.scenario.payload, loaded.scenario.sensing_in_tick = Payload(0.2, (0.0, 0.0, 0.01)), True
    assert build_task_simulation(loaded, "stable", engine="fused").sensing == "systems"
    # By default the wrist's tick is the compiled kernel's (as plain Python it costs more than the system).
    assert build_task_simulation(make_task("table-circle", "panda", duration=0.1), "stable",
                                 engine="fused").sensing == ("tick" if kernel.COMPILED else "systems")
    task = make_task("wall-slide", duration=0.1, sensor=SensorOptions(kind="joint-torque"))
    task.scenario.sensor_period = 2e-3
    assert build_task_simulation(task, "stable", engine="fused").sensing == "systems"
    off, _ = simulate("two-link", "wall-slide", 0.1, {}, "fused", in_tick=False)
    assert off.sensing == "systems"
    assert simulate("two-link", "wall-slide", 0.1, {}, "blocks")[0].sensing == "systems"


def test_simulate_chooses_the_sensing_route(tmp_path, capsys):
    """``simulate --sensing``: auto and tick sense inside the tick (joint
    torques on the two-link: the kernel models them with or without numba),
    systems keeps the sensor's Drake systems; the JSON names the route, the
    figures agree to round-off, the replayed config keeps the route, and a
    bad route is one line."""
    import json

    from hybrid_drake.cli import main

    records = {}
    for route in ("auto", "tick", "systems"):
        path = tmp_path / f"{route}.json"
        assert main(["simulate", "--duration", "0.2", "--sensor", "joint-torque", "--sensing", route,
                     "--json", str(path)]) == 0
        records[route] = json.loads(path.read_text())
    assert [records[r]["sensing"] for r in ("auto", "tick", "systems")] == ["tick", "tick", "systems"]
    for name, value in records["systems"].items():
        if isinstance(value, float):
            assert records["auto"][name] == pytest.approx(value, rel=1e-8, abs=1e-10), name
    replay = tmp_path / "replay.json"
    assert main(["simulate", "--config", str(tmp_path / "systems.json"), "--json", str(replay)]) == 0
    assert json.loads(replay.read_text())["sensing"] == "systems"
    capsys.readouterr()
    assert main(["simulate", "--sensing", "telepathy"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "argument --sensing: invalid choice: 'telepathy'" in lines[0]


@pytest.mark.parametrize("compiled", [True, False], ids=["numba", "python"])
def test_with_a_joint_metric_the_tick_senses_as_the_sensor_systems(compiled, monkeypatch):
    """Inertia-shaped gains (every inverse in the metric W = Kp): the tick's
    P = (Jᵀ)⁺ then comes from J itself (``full_rank_projection`` where the
    joint law's SVD of B = J R⁻¹ bounds J's rank, ``metric_condition``),
    not from B's SVD; the readings and the run equal the sensor systems'."""
    if compiled and not kernel.COMPILED:
        pytest.skip(f"the numba kernel: {kernel.NO_NUMBA or 'disabled'}")
    from hybrid_drake.studies.tuning import designed_gains

    monkeypatch.setattr(kernel, "COMPILED", compiled)
    runs = {}
    for engine in ("blocks", "fused"):
        task = make_task("table-circle", "panda", duration=0.2, sensor=SensorOptions(kind="joint-torque"))
        gains = designed_gains(task, "stable", 60.0, 1.0, 10.0, 200.0, "shaped")
        simulation = build_task_simulation(task, "stable", gains, engine=engine)
        runs[engine] = (simulation, run_task(simulation))
    (blocks, b), (ticked, f) = runs["blocks"], runs["fused"]
    controller = ticked.closed_loop.controller_system.controller
    assert ticked.sensing == "tick" and controller._metric is not None and controller.compiled == compiled
    assert np.max(np.abs(b.joint_angles - f.joint_angles)) < 1e-9
    assert np.max(np.abs(logged(blocks, "measured_force") - logged(ticked, "measured_force"))) < 1e-9
    assert np.max(np.abs(b.normal_force)) > 0.5 * b.force


@pytest.mark.parametrize("compiled", [True, False], ids=["numba", "python"])
def test_the_full_rank_projection_is_the_pseudoinverse_where_the_bound_says_so(compiled):
    """(J Jᵀ)⁻¹ J against numpy's pinv(Jᵀ) for seeded wide Jacobians, and
    ``metric_condition``'s bound against J's own singular values: where it
    says full rank, σ_min(J) > rcond σ_max(J) (a metric of condition 3)."""
    if compiled and not kernel.COMPILED:
        pytest.skip(f"the numba kernel: {kernel.NO_NUMBA or 'disabled'}")
    k = kernel.variant(compiled)
    rng = np.random.default_rng(3)
    said = 0
    for _ in range(200):
        J = rng.standard_normal((6, 7)) * rng.uniform(0.3, 1.0, size=(6, 1))
        assert np.max(np.abs(k.full_rank_projection(J) - np.linalg.pinv(J.T))) < 1e-8 * np.linalg.cond(J) ** 2
        R = np.diag(np.geomspace(1.0, 3.0, 7))
        B = J @ np.linalg.inv(R)
        s_B, s_J = np.linalg.svd(B, compute_uv=False), np.linalg.svd(J, compute_uv=False)
        rcond = 0.02
        if k.metric_condition(s_B, 1.0 / 3.0, rcond):
            said += 1
            assert s_J[-1] > rcond * s_J[0]
    assert 0 < said < 200
