"""Sweeps: their points, seeds, streaming, resume and summary."""

import json

import numpy as np
import pytest

from hybrid_drake.cli import main
from hybrid_drake.studies import run_description, sweeps
from hybrid_drake.studies.sweeps import (ParameterRange, parse_parameter_range, point_seed, read_records, run_sweep,
                                       succeeded, summarize, sweep_points)


def test_parameter_ranges():
    r = parse_parameter_range("stiffness=1e3:1e5:log:3")
    assert r == ParameterRange("stiffness", 1e3, 1e5, 3, True)
    np.testing.assert_allclose(r.values, [1e3, 1e4, 1e5])
    np.testing.assert_allclose(parse_parameter_range("friction=0:0.5:6").values, np.linspace(0, 0.5, 6))
    with pytest.raises(ValueError, match="unknown parameter 'stifness'; choose one of stiffness, friction"):
        parse_parameter_range("stifness=1:2:3")
    with pytest.raises(ValueError, match="log range needs START and STOP > 0"):
        parse_parameter_range("friction=0:1:log:3")
    with pytest.raises(ValueError, match="START:STOP"):
        parse_parameter_range("friction=0:1")


def test_points_grid_draws_and_seeds():
    ranges = [parse_parameter_range("friction=0:0.5:3"), parse_parameter_range("noise=0:1:2")]
    grid = sweep_points("wall-slide", "two-link", ["stable", "zhang-paul"], ranges)
    assert len(grid) == 2 * 3 * 2 and [p.index for p in grid] == list(range(12))
    assert {p.parameters for p in grid[:6]} == {(("friction", f), ("noise", n)) for f in (0, 0.25, 0.5) for n in (0, 1)}
    draws = sweep_points("wall-slide", "two-link", ["stable"], ranges, samples=4, seed=5)
    again = sweep_points("wall-slide", "two-link", ["stable"], ranges, samples=4, seed=5)
    assert draws == again and len({p.parameters for p in draws}) == 4
    assert all(0 <= dict(p.parameters)["friction"] <= 0.5 for p in draws)
    # A point's seed is a function of the sweep seed and its index alone.
    assert [p.seed for p in draws] == [point_seed(5, i) for i in range(4)]
    assert point_seed(5, 0) != point_seed(6, 0) != point_seed(5, 1)


def fake_run_point(point):
    friction = dict(point.parameters)["friction"]
    return {"index": point.index, "key": point.key(), "scheme": point.scheme, "parameters": dict(point.parameters),
            "seed": point.seed,
            "diverged": friction > 0.4, "contact_lost": None, "force_error_steady_rel": 0.01, "error": None,
            "problems": [{"kind": "diverged", "text": "diverged: joint speed above 50 rad/s"}] if friction > 0.4
            else []}


def test_stream_resume_and_a_half_written_line(tmp_path, monkeypatch):
    monkeypatch.setattr(sweeps, "run_point", fake_run_point)
    points = sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("friction=0:0.5:6")])
    path = tmp_path / "records.jsonl"
    run_sweep(points[:3], path)
    with open(path, "a") as stream:                    # killed while writing point 3
        stream.write(json.dumps(fake_run_point(points[3]))[:25])
    assert [r["index"] for r in read_records(path)] == [0, 1, 2]        # the broken tail is dropped
    calls = []
    run = run_sweep(points, path, resume=True, progress=lambda done, total: calls.append((done, total)))
    assert (run.ran, run.skipped) == (3, 3) and calls == [(1, 3), (2, 3), (3, 3)]     # the runs made now
    assert [r["index"] for r in run.records] == list(range(6))
    assert path.read_text().count("\n") == 6
    fresh = run_sweep(points, path, overwrite=True)    # without resume: from scratch
    assert fresh.ran == 6 and [r["index"] for r in fresh.records] == list(range(6))


def test_summary_from_the_records():
    records = [fake_run_point(p) for p in sweep_points("wall-slide", "two-link", ["stable"],
                                                         [parse_parameter_range("friction=0:0.5:6")])]
    records.append({"index": 6, "scheme": "stable", "parameters": {"friction": 0.1}, "error": "RuntimeError: x"})
    summary = summarize(records)["stable"]
    assert summary["runs"] == 7 and summary["failed_to_run"] == 1
    assert summary["success_rate"] == pytest.approx(5 / 7)      # friction 0.5 diverges, one failed to run
    assert summary["problems"] == {"diverged": 1}
    cells = summary["by_parameter"]["friction"]
    assert cells["0.5"]["success_rate"] == 0.0 and cells["0.1"] == {"success_rate": 0.5, "runs": 2}
    assert not succeeded({"error": None, "problems": [{"kind": "contact-lost", "text": "contact lost at 1.9 s"}]})


def test_real_points_are_the_same_on_one_or_two_workers(tmp_path):
    points = sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("noise=0:0.5:2")],
                          duration=0.3, seed=3)
    serial = run_sweep(points, tmp_path / "a.jsonl").records
    pooled = run_sweep(points, tmp_path / "b.jsonl", workers=2).records
    for a, b in zip(serial, pooled):
        a.pop("seconds"), b.pop("seconds")
        assert a == b
    assert serial[1]["parameters"] == {"noise": 0.5} and serial[1]["error"] is None


@pytest.mark.parametrize("argv, message", [
    ([], "--vary: give at least one parameter range"),
    (["--vary", "gravity=0:1:2"], "unknown parameter 'gravity'"),
    (["--vary", "friction=0:1:2", "--vary", "friction=0:1:3"], "each parameter at most once"),
    (["--vary", "friction=0:1:2", "--samples", "0"], "--samples must be at least 1"),
    (["--vary", "friction=0:1:1000", "--vary", "noise=0:1:1000"], "at most 100000"),
])
def test_sweep_bad_input(argv, message, capsys, tmp_path):
    assert main(["sweep", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_a_dask_cluster_runs_the_same_records(tmp_path):
    """With the [dask] extra: a local Dask cluster's executor gives the
    records a serial run gives."""
    distributed = pytest.importorskip("distributed")
    points = sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("friction=0:0.2:2")],
                          duration=0.3, seed=1)
    serial = run_sweep(points, tmp_path / "a.jsonl").records
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_dask = run_sweep(points, tmp_path / "b.jsonl", executor=client.get_executor()).records
    for a, b in zip(serial, on_dask):
        a.pop("seconds"), b.pop("seconds")
        assert a == b


def test_scheduler_that_cannot_be_reached_is_one_line(capsys, tmp_path):
    pytest.importorskip("distributed")
    assert main(["sweep", "--out", str(tmp_path), "--vary", "friction=0:0.1:1", "--duration", "0.2",
                 "--scheduler", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert "cannot reach tcp://127.0.0.1:1" in err and err.count("\n") == 1


# Every parameter by name: where the table says it goes, it goes.

def _setup(name, value, robot="two-link", task="wall-slide"):
    from hybrid_drake.studies.run_description import RunDescription

    return RunDescription(0, task, robot, "stable", ((name, value),), seed=5).setup()


def _normal_deg(task):
    return float(np.degrees(np.arctan2(task.normal[1], task.normal[0])))


PROBES = {  # name -> (value, what the built task, gains and time step show of it)
    "stiffness": (3e4, lambda t, g, h: t.scenario.point_stiffness),
    "friction": (0.3, lambda t, g, h: t.scenario.surfaces[0].material.friction),
    "payload": (1.5, lambda t, g, h: 0.0 if t.scenario.payload is None else t.scenario.payload.mass),
    "force": (7.0, lambda t, g, h: t.force),
    "slide": (0.05, lambda t, g, h: t.slide),
    "gap": (0.02, lambda t, g, h: None),                 # approach only: below
    "wall_angle": (30.0, lambda t, g, h: _normal_deg(t)),
    "duration": (0.7, lambda t, g, h: t.duration),
    "tool_radius": (0.015, lambda t, g, h: t.scenario.tool.radius),
    "tool_friction": (0.4, lambda t, g, h: t.scenario.tool.friction),
    "time_constant": (5e-3, lambda t, g, h: t.scenario.sensor.time_constant),
    "noise": (0.2, lambda t, g, h: t.scenario.sensor.noise_std),
    "bias": (0.5, lambda t, g, h: np.broadcast_to(t.scenario.sensor.bias, t.normal.shape) @ np.abs(t.normal)),
    "force_kf": (2.0, lambda t, g, h: g.force_kf),
    "force_ki": (7.0, lambda t, g, h: g.force_ki),
    "force_kd": (30.0, lambda t, g, h: g.force_kd),
    "force_integral_limit": (4.0, lambda t, g, h: g.force_integral_limit),
    "force_integral_contact_fraction": (0.2, lambda t, g, h: g.force_integral_contact_fraction),
    "force_contact_loss_time": (0.1, lambda t, g, h: g.force_contact_loss_time),
    "position_gain_scale": (0.5, lambda t, g, h: (g.kp[0] / 10000.0, g.kv[1] / 60.0)),
    "kp_scale": (0.5, lambda t, g, h: (g.kp[1] / 1600.0, g.kv[1] / 60.0)),
    "kv_scale": (0.5, lambda t, g, h: (g.kp[1] / 1600.0, g.kv[0] / 600.0)),
    "kp1": (123.0, lambda t, g, h: (g.kp[0], g.kp[1])),
    "kp2": (123.0, lambda t, g, h: (g.kp[1], g.kp[0])),
    "kv1": (12.0, lambda t, g, h: (g.kv[0], g.kv[1])),
    "kv2": (12.0, lambda t, g, h: (g.kv[1], g.kv[0])),
    "time_step": (2e-3, lambda t, g, h: h),
}
EXPECTED = {"stiffness": 3e4, "position_gain_scale": (0.5, 0.5), "kp_scale": (0.5, 1.0), "kv_scale": (1.0, 0.5),
            "kp1": (123.0, 1600.0), "kp2": (123.0, 10000.0), "kv1": (12.0, 60.0), "kv2": (12.0, 600.0)}


@pytest.mark.parametrize("name", [n for n in run_description.PARAMETERS
                                  if n not in {f"k{g}{j}" for g in "pv" for j in range(3, run_description.MAX_JOINTS + 1)}])
def test_each_parameter_reaches_what_it_sets(name):
    value, probe = PROBES[name]
    if name == "gap":
        from hybrid_drake.blocks.kinematics import forward_kinematics
        from hybrid_drake.diagrams import MakeArmPlant
        from hybrid_drake.models import ROBOTS

        task, _, _ = _setup(name, value, task="approach")
        start = forward_kinematics(MakeArmPlant(ROBOTS["two-link"]), task.q0)
        assert task.normal @ (task.origin - start) == pytest.approx(value) and task.standoff == value
        return
    assert probe(*_setup(name, value)) == pytest.approx(EXPECTED.get(name, value))
    assert probe(*_setup("noise", 0.0)) != pytest.approx(EXPECTED.get(name, value))      # not the default already


def test_three_link_joint_gains_and_a_joint_the_arm_lacks(capsys, tmp_path):
    _, gains, _ = _setup("kv3", 5.0, robot="three-link")
    assert gains.kv == (80.0, 40.0, 5.0)
    with pytest.raises(ValueError, match="--vary kp3: the two-link arm has 2 joints"):
        run_description.check_parameters(["force", "kp3"], "two-link")
    assert main(["sweep", "--out", str(tmp_path), "--vary", "kv3=1:2:2"]) == 2
    assert capsys.readouterr().err == "hybrid-drake: error: --vary kv3: the two-link arm has 2 joints\n"


def test_a_varied_gain_reaches_the_built_controller():
    """The gains of a point are those of the diagram it simulates."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation
    from hybrid_drake.studies.run_description import RunDescription

    point = RunDescription(0, "wall-slide", "two-link", "stable",
                       (("force_ki", 7.0), ("force_kd", 30.0), ("kp2", 500.0), ("kv_scale", 2.0)), seed=1)
    task, gains, time_step = point.setup()
    for engine in ("fused", "blocks"):          # the one simulated (fused), and the figure's diagram
        controller = build_task_simulation(task, point.scheme, gains, time_step, engine=engine).closed_loop.controller
        law = controller.force_law
        position = controller.diagram if engine == "fused" else controller.blocks["position_control_law"]
        np.testing.assert_array_equal(law.ki, [7.0])
        np.testing.assert_array_equal(law.kd, [30.0])
        np.testing.assert_array_equal(position.kp, np.diag([10000.0, 500.0]))
        np.testing.assert_array_equal(position.kv, np.diag([1200.0, 120.0]))


def test_a_varied_gain_runs_as_a_direct_run_with_it():
    """A sweep point with force_ki = 0 (no integral action) gives the record
    a direct simulation with that gain gives, and not the default's."""
    import dataclasses

    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task, task_gains

    point = sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("force_ki=0:0:1")],
                         duration=0.4)[0]
    record = sweeps.run_point(point)
    task = make_task("wall-slide", "two-link", duration=0.4)
    direct = run_task(build_task_simulation(task, "stable", dataclasses.replace(task_gains("two-link"), force_ki=0.0)))
    default = run_task(build_task_simulation(task, "stable"))
    assert record["parameters"] == {"force_ki": 0.0} and record["error"] is None
    assert record["force_error_steady_rel"] == direct.force_error_steady_rel
    assert abs(record["force_error_steady_rel"] - default.force_error_steady_rel) > 1e-4


@pytest.mark.parametrize("argv, message", [
    (["--vary", "duration=1:4000:2"], "--duration must be at most 3600 s, got 4000"),
    (["--vary", "time_step=1e-4:1e-3:2", "--duration", "3600"], "steps; at most 3600000 are allowed"),
    (["--vary", "time_step=1e-4:1e-3:2", "--vary", "duration=1:3600:2"], "steps; at most 3600000 are allowed"),
])
def test_a_varied_duration_or_time_step_stays_within_the_limits(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(sweeps, "run_sweep", lambda *args, **kwargs: pytest.fail("the sweep ran"))
    assert main(["sweep", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not (tmp_path / "records.jsonl").exists()


def test_summary_by_pair_and_its_plot(tmp_path):
    from hybrid_drake.plotting import plot_sweep_pairs

    ranges = [parse_parameter_range("friction=0:0.5:3"), parse_parameter_range("noise=0:1:2")]
    records = [fake_run_point(p) for p in sweep_points("wall-slide", "two-link", ["stable"], ranges)][:-1]
    records[0]["problems"] = [{"kind": "contact-lost", "text": "contact lost at 1 s, for good"}]   # friction 0, noise 0 fails
    table = summarize(records)["stable"]["by_pair"]["friction,noise"]
    assert table["friction"] == [0.0, 0.25, 0.5] and table["noise"] == [0.0, 1.0]
    assert table["runs"] == [[1, 1], [1, 1], [1, 0]]
    assert table["success_rate"] == [[0.0, 1.0], [1.0, 1.0], [0.0, None]]     # friction 0.5 diverges
    draws = [fake_run_point(p) for p in sweep_points("wall-slide", "two-link", ["stable"], ranges, samples=60)]
    assert summarize(draws)["stable"]["by_pair"] == {}       # random draws: too many values for a grid
    path = plot_sweep_pairs(summarize(records), tmp_path / "pairs.png", "test")
    assert path.stat().st_size > 10_000


def test_a_joint_gain_of_the_panda_over_its_uniform_gains():
    """The Panda's uniform gains become per-joint entries, one replaced."""
    from hybrid_drake.tasks.contact_tasks import task_gains
    from hybrid_drake.studies.run_description import RunDescription

    point = RunDescription(0, "table-circle", "panda", "stable", (("kp5", 50.0), ("kv_scale", 2.0)), seed=1)
    _, gains, _ = point.setup()
    uniform = task_gains("panda")
    assert gains.kp == (uniform.kp,) * 4 + (50.0,) + (uniform.kp,) * 2
    assert gains.kv == (2 * uniform.kv,) * 7
