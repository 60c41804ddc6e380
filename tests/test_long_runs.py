"""Long runs a user can trust: interruption (SIGINT, SIGTERM) keeps what
finished and leaves no process behind; resume keyed by the runs' content;
partial failure with its own exit code; validation and output paths checked
before anything is computed (issue 14, sections 1 and 2)."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import Executor, Future
from pathlib import Path

import pytest

from hybrid_drake.application import locus
from hybrid_drake.cli import main
from hybrid_drake.runs import available_cores, capped_workers
from hybrid_drake.studies.run_description import robot_name
from hybrid_drake.studies import sweeps
from hybrid_drake.studies.sweeps import parse_parameter_range, run_sweep, sweep_points

REPOSITORY = Path(__file__).resolve().parents[1]


# Signals, through a real process.

def _start(argv, tmp_path):
    """``hybrid-drake ARGV`` in a process of its own, SIGINT at its default
    (a test runner may have started us with it ignored)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPOSITORY), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, "-m", "hybrid_drake.cli", *argv], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry))
    return found


def _alive(pids) -> list[int]:
    alive = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.append(pid)
    return alive


def _wait_for(condition, timeout: float, what: str):
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")


@needs_proc
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_a_pooled_sweep_at_once_keeping_its_runs(signum, code, tmp_path):
    """Ctrl-C at a terminal signals the whole process group (workers too);
    SIGTERM (kill PID) the main process only.  Each run takes seconds: an
    exit within 1.5 s did not wait for the runs in flight."""
    out = tmp_path / "out"
    process = _start(["sweep", "--scheme", "stable", "--vary", "friction=0:0.2:8", "--duration", "3",
                      "--workers", "2", "--out", str(out)], tmp_path)
    records = out / "records.jsonl"
    try:
        _wait_for(lambda: records.exists() and records.read_text().count("\n") >= 1, 60, "a first record")
        workers = _children(process.pid)
        assert len(workers) >= 2                       # the pool's processes (and its resource tracker, if any)
        if signum == signal.SIGINT:
            os.killpg(process.pid, signum)             # as a terminal's Ctrl-C
        else:
            process.send_signal(signum)
        stdout, stderr = process.communicate(timeout=20)
    finally:
        process.kill()
    assert process.returncode == code, stderr
    # Responsiveness is bounded by communicate's 20 s (generous for a loaded machine); the figure is a benchmark's.
    assert "Traceback" not in stderr
    kept = [json.loads(line) for line in records.read_text().splitlines()]
    assert 1 <= len(kept) < 8 and all(r["error"] is None and r["key"] for r in kept)
    assert f"sweep stopped: {len(kept)} of 8 runs recorded in {records}" in stderr
    assert stdout.strip() == f"wrote {records}"
    assert sorted(p.name for p in out.iterdir()) == ["records.jsonl"]      # no empty summary, plot placeholders
    _wait_for(lambda: not _alive(workers), 2, "the workers to end")


@needs_proc
def test_ctrl_c_in_simulate_prints_and_writes_the_schemes_finished(tmp_path):
    process = _start(["simulate", "--scheme", "stable,zhang-paul", "--duration", "2", "--json", "runs.json",
                      "--plot", "runs.png"], tmp_path)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(process.stderr), daemon=True)
    reader.start()
    try:
        _wait_for(lambda: any("simulate wall-slide zhang-paul" in line for line in lines), 60, "the second scheme")
        os.killpg(process.pid, signal.SIGINT)
        stdout = process.stdout.read()
        process.wait(timeout=20)
        reader.join(5)
    finally:
        process.kill()
    assert process.returncode == 130
    rows = [line.split()[0] for line in stdout.splitlines() if line.split() and line.split()[0] in
            ("stable", "zhang-paul")]
    assert rows == ["stable"]                          # the finished scheme's table row, not the other's
    data = json.loads((tmp_path / "runs.json").read_text())
    assert [entry["scheme"] for entry in data] == ["stable"] and f"wrote {tmp_path / 'runs.json'}" not in stdout
    assert "wrote runs.json" in stdout
    assert not (tmp_path / "runs.png").exists()         # the plot's empty placeholder is removed
    assert any("stopped after 1 of 2 schemes (stable finished)" in line for line in lines)


class _HandExecutor(Executor):
    """Futures completed by hand: the first ``ready`` at once, the next
    ``late`` by a thread that then interrupts the main thread at once (as
    runs finishing just before Ctrl-C), the rest never."""

    def __init__(self, ready: int, late: int):
        self.ready, self.late, self.futures = ready, late, []

    def submit(self, fn, *args):
        future = Future()
        if len(self.futures) < self.ready:
            future.set_running_or_notify_cancel()
            future.set_result(fn(*args))
        self.futures.append((future, fn, args))
        if len(self.futures) == self.ready + self.late:
            threading.Timer(0.2, self._finish_and_interrupt).start()
        return future

    def _finish_and_interrupt(self):
        for future, fn, args in self.futures[self.ready:self.ready + self.late]:
            future.set_running_or_notify_cancel()
            future.set_result(fn(*args))
        os.kill(os.getpid(), signal.SIGINT)


def fake_run_point(point):
    return {"index": point.index, "key": point.key(), "scheme": point.scheme, "task": point.task,
            "robot": robot_name(point.robot), "seed": point.seed, "duration": point.duration,
            "parameters": dict(point.parameters), "diverged": False, "contact_lost": None,
            "force_error_steady_rel": 0.01, "problems": [], "error": None}


def test_runs_finished_when_the_interrupt_comes_are_all_written(tmp_path, monkeypatch):
    monkeypatch.setattr(sweeps, "run_point", fake_run_point)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    points = sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("friction=0:0.5:10")])
    executor = _HandExecutor(ready=2, late=4)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_sweep(points, tmp_path / "records.jsonl", executor=executor)
    finally:
        signal.signal(signal.SIGINT, previous)
    written = [json.loads(line)["index"] for line in (tmp_path / "records.jsonl").read_text().splitlines()]
    assert sorted(written) == list(range(6))           # the 2 ready and the 4 finished at the interrupt, once each
    assert all(future.cancelled() for future, _, _ in executor.futures[6:])


# Resume keyed by content; records not wiped silently.

def _sweep(tmp_path, *extra):
    return main(["sweep", "--scheme", "stable", "--vary", "friction=0:0.2:3", "--duration", "0.5", "--workers", "1",
                 "--out", str(tmp_path / "out"), *extra])


def test_resume_refusals_and_overwrite(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sweeps, "run_point", fake_run_point)
    monkeypatch.setattr("hybrid_drake.plotting.plot_sweep_summary", lambda summary, path, title: path)
    records = tmp_path / "out" / "records.jsonl"
    assert _sweep(tmp_path) == 0
    first = records.read_text()
    assert first.count("\n") == 3
    capsys.readouterr()
    for extra, message in [
        ((), f"{records} holds 3 runs of an earlier sweep: --resume continues it, --overwrite replaces it"),
        (("--resume", "--duration", "5"), "3 of the 3 runs in {records} were made with other settings (--duration: "
                                          "0.5 recorded, 5 now)"),
        (("--resume", "--vary", "noise=0:1:2"), "(--vary friction recorded, friction, noise now)"),
        (("--resume", "--seed", "1"), "the point's seed"),
        (("--resume", "--overwrite"), "--resume continues the records, --overwrite replaces them: give one"),
    ]:
        code = _sweep(tmp_path, *extra)                # a later --duration replaces the first
        captured = capsys.readouterr()
        assert code == 2 and captured.err.count("\n") == 1, captured.err
        assert message.format(records=records) in captured.err
        assert records.read_text() == first            # nothing lost
    assert main(["sweep", "--scheme", "stable", "--vary", "friction=0:0.2:5", "--duration", "0.5", "--workers", "1",
                 "--resume", "--out", str(tmp_path / "out")]) == 2       # the grid's other values are named
    assert "the --vary values: friction 0.1 recorded, friction 0.05 now" in capsys.readouterr().err
    assert _sweep(tmp_path, "--resume") == 0
    assert "3 runs (0 run now, 3 already recorded)" in capsys.readouterr().out
    assert _sweep(tmp_path, "--overwrite") == 0
    assert "3 runs (3 run now, 0 already recorded)" in capsys.readouterr().out
    assert records.read_text().count("\n") == 3


def test_a_record_key_is_every_setting_of_its_run():
    grid = sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("friction=0:0.2:3")])
    again = sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("friction=0:0.2:3")])
    assert [p.key() for p in grid] == [p.key() for p in again]
    changed = [sweep_points("approach", "two-link", ["stable"], [parse_parameter_range("friction=0:0.2:3")]),
               sweep_points("wall-slide", "three-link", ["stable"], [parse_parameter_range("friction=0:0.2:3")]),
               sweep_points("wall-slide", "two-link", ["zhang-paul"], [parse_parameter_range("friction=0:0.2:3")]),
               sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("friction=0:0.3:3")]),
               sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("friction=0:0.2:3")],
                            seed=1),
               sweep_points("wall-slide", "two-link", ["stable"], [parse_parameter_range("friction=0:0.2:3")],
                            duration=0.5)]
    for other in changed:
        assert other[2].key() != grid[2].key()


def test_records_of_the_earlier_version_keep_their_keys():
    """A resume finds the runs recorded before the maps' settings (contact,
    selection, policy) joined a run's description: these keys were written
    by the version whose sweep points had none of them."""
    ranges = [parse_parameter_range("friction=0:0.2:3"), parse_parameter_range("kp1=10:20:2")]
    points = sweep_points("wall-slide", "two-link", ["stable", "zhang-paul"], ranges, seed=3, duration=0.5)
    assert [points[i].key() for i in (0, 5, 11)] == ["cd1d9d25170a79acd697", "6f877040c68b583c0fd4",
                                                     "2e95810440588c07e3e1"]
    torque = sweep_points("approach", "panda", ["stable"], ranges, samples=2, sensor="joint-torque",
                          gains={"stable": {"kp": [1.0] * 7}})
    assert [p.key() for p in torque] == ["b99b7cfa32564dd12b36", "0ca9add065a9d18beca0"]


# Partial failure: its own exit code; what succeeded is written.

def test_stability_reports_each_scheme_and_writes_those_that_succeed(tmp_path, monkeypatch, capsys):
    import hybrid_drake.analysis.stability as stability
    from hybrid_drake.analysis.equilibrium import NoEquilibriumError

    real = stability.PathWalk.equilibrium

    def fails_for_zhang_paul(walk, i):
        if walk.scheme == "zhang-paul":
            raise NoEquilibriumError("no equilibrium found near the start (residual 3.1e-02)")
        return real(walk, i)

    monkeypatch.setattr(stability.PathWalk, "equilibrium", fails_for_zhang_paul)
    out = tmp_path / "stability.json"
    assert main(["stability", "--scheme", "zhang-paul,stable", "--samples", "1", "--json", str(out)]) == 3
    captured = capsys.readouterr()
    assert "zhang-paul: failed: no equilibrium found near the start (residual 3.1e-02)" in captured.out
    assert "stable: 1 equilibrium in contact" in captured.out and f"wrote {out}" in captured.out
    assert captured.err.strip().splitlines()[-1] == ("hybrid-drake: error: 1 of 2 schemes failed (zhang-paul); "
                                                     "the others' results are above")
    assert [entry["scheme"] for entry in json.loads(out.read_text())] == ["stable"]


def test_a_sweep_whose_runs_fail_exits_3_with_its_records(tmp_path, monkeypatch, capsys):
    def fails_at_one(point):
        record = fake_run_point(point)
        if point.index == 1:
            record["error"] = "RuntimeError: the solver failed"
        return record

    monkeypatch.setattr(sweeps, "run_point", fails_at_one)
    monkeypatch.setattr("hybrid_drake.plotting.plot_sweep_summary", lambda summary, path, title: path)
    assert _sweep(tmp_path) == 3
    captured = capsys.readouterr()
    assert "stable            success  66.7% of 3 runs (1 failed to run)" in captured.out
    assert captured.err.strip().splitlines()[-1] == ("hybrid-drake: error: 1 of 3 runs failed to run (first, run 1: "
                                                     "RuntimeError: the solver failed); their records hold the error")
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["schemes"]["stable"]["failed_to_run"] == 1


# Validation and output paths: refused before anything is computed.

@pytest.fixture
def nothing_runs(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("computed before the input was checked")

    import hybrid_drake.analysis.reproduce
    import hybrid_drake.analysis.stability
    import hybrid_drake.tasks.contact_tasks

    monkeypatch.setattr(sweeps, "run_point", refuse)
    monkeypatch.setattr(hybrid_drake.tasks.contact_tasks, "build_task_simulation", refuse)
    monkeypatch.setattr(hybrid_drake.analysis.stability, "contact_stability", refuse)
    monkeypatch.setattr(locus, "theta2_sweep", refuse)
    monkeypatch.setattr(locus, "root_locus_sweep", refuse)
    monkeypatch.setattr(hybrid_drake.analysis.reproduce, "root_locus_sweep", refuse)


@pytest.mark.parametrize("argv, message", [
    (["sweep", "--robot", "panda", "--task", "stretch", "--vary", "friction=0:0.2:10"],
     "task stretch is for planar arms"),
    (["sweep", "--task", "wall-slide", "--vary", "gap=0:0.05:3"],
     "--vary gap: task wall-slide does not use it (only approach)"),
    (["sweep", "--task", "approach", "--vary", "slide=0:0.1:3"], "--vary slide: task approach does not use it"),
    (["sweep", "--vary", "friction=0:0.1:2", "--out", "/proc/nope"], "cannot write --out /proc/nope"),
    (["simulate", "--z-tau", "effort", "--scheme", "stable"],
     "--z-tau effort: only the generalized scheme has a null-space torque z_τ; --scheme stable has none"),
    (["stability", "--z-theta", "damping", "--scheme", "stable,zhang-paul"],
     "--z-theta damping: only the generalized scheme has a null-space objective z_θ"),
    (["simulate", "--json", "/proc/nope/x.json"], "cannot write --json /proc/nope"),
    (["simulate", "--plot", "/proc/nope/x.png"], "cannot write --plot /proc/nope"),
    (["simulate", "--plot", "x.nope"], "--plot x.nope: format 'nope'; end the name with one of"),
    (["stability", "--plot", "x"], "--plot x: no extension"),
    (["root-locus", "--plot", "/proc/nope/x.png"], "cannot write --plot /proc/nope"),
    (["reproduce", "--out", "/proc/nope"], "cannot write --out /proc/nope"),
])
def test_refused_at_once_before_computing(argv, message, nothing_runs, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 2 and captured.err.count("\n") == 1 and message in captured.err, captured.err
    assert captured.out == ""                  # nothing computed: the nothing_runs fixture counts the events
    assert not any(tmp_path.iterdir())                 # no output, no placeholder left


def test_placeholders_of_a_run_that_ends_early_are_removed(tmp_path, monkeypatch, capsys):
    """The outputs are created before computing (the only sure check, as
    root too); a run that then stops removes the empty files and folders it
    made, and keeps a file that was there."""
    import hybrid_drake.tasks.contact_tasks

    new = tmp_path / "new" / "deeper" / "run.json"
    kept = tmp_path / "old.png"
    kept.write_bytes(b"")
    there = []

    def interrupted(*args, **kwargs):
        there.append((new.exists(), kept.exists()))        # created before the first simulation
        raise KeyboardInterrupt

    monkeypatch.setattr(hybrid_drake.tasks.contact_tasks, "build_task_simulation", interrupted)
    assert main(["simulate", "--json", str(new), "--plot", str(kept)]) == 130
    assert there == [(True, True)]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.png"] and kept.exists()
    assert capsys.readouterr().err.strip().endswith("hybrid-drake: interrupted")


def test_workers_are_capped_at_the_cores(tmp_path, monkeypatch, capsys):
    cores = available_cores()
    assert capped_workers(0) == (cores, None) and capped_workers(1) == (1, None)
    assert capped_workers(10 * cores)[0] == cores
    monkeypatch.setattr(sweeps, "run_point", fake_run_point)
    monkeypatch.setattr("hybrid_drake.plotting.plot_sweep_summary", lambda summary, path, title: path)
    assert main(["sweep", "--scheme", "stable", "--vary", "friction=0:0.2:1", "--workers", "1000",
                 "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert f"hybrid-drake: note: --workers 1000 capped at the {cores} core" in err


def test_the_exit_codes_are_documented(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for code in ("2 ", "3 ", "130", "143"):
        assert f"\n  {code}" in out
    assert "a computation failed" in out
