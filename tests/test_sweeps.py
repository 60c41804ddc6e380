"""Sweeps: their points, seeds, streaming, resume and summary."""

import json

import numpy as np
import pytest

from hybrid_drake.cli import main
from hybrid_drake.tasks import sweeps
from hybrid_drake.tasks.sweeps import (ParameterRange, parse_parameter_range, point_seed, read_records, run_sweep,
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
    return {"index": point.index, "scheme": point.scheme, "parameters": dict(point.parameters), "seed": point.seed,
            "diverged": friction > 0.4, "contact_lost": None, "force_error_steady_rel": 0.01, "error": None}


def test_stream_resume_and_a_half_written_line(tmp_path, monkeypatch):
    monkeypatch.setattr(sweeps, "run_point", fake_run_point)
    points = sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("friction=0:0.5:6")])
    path = tmp_path / "records.jsonl"
    run_sweep(points[:3], path)
    with open(path, "a") as stream:                    # killed while writing point 3
        stream.write(json.dumps(fake_run_point(points[3]))[:25])
    assert [r["index"] for r in read_records(path)] == [0, 1, 2]        # the broken tail is dropped
    run = run_sweep(points, path, resume=True)
    assert (run.ran, run.skipped) == (3, 3)
    assert [r["index"] for r in run.records] == list(range(6))
    assert path.read_text().count("\n") == 6
    fresh = run_sweep(points, path)                    # without resume: from scratch
    assert fresh.ran == 6 and [r["index"] for r in fresh.records] == list(range(6))


def test_summary_from_the_records():
    records = [fake_run_point(p) for p in sweep_points("wall-slide", "two-link", ["stable"],
                                                         [parse_parameter_range("friction=0:0.5:6")])]
    records.append({"index": 6, "scheme": "stable", "parameters": {"friction": 0.1}, "error": "RuntimeError: x"})
    summary = summarize(records)["stable"]
    assert summary["runs"] == 7 and summary["failed_to_run"] == 1
    assert summary["success_rate"] == pytest.approx(5 / 7)      # friction 0.5 diverges, one failed to run
    cells = summary["by_parameter"]["friction"]
    assert cells["0.5"]["success_rate"] == 0.0 and cells["0.1"] == {"success_rate": 0.5, "runs": 2}
    assert not succeeded({"error": None, "diverged": False, "contact_lost": 1.9, "force_error_steady_rel": 0.0})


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
