"""Outputs in one place (issue 22, item 6) and pools under every start method
(item 2): every command's outputs checked and created before any work by
one call (``hybrid_drake.outputs.reserve``); two outputs on one path
refused; a sweep's folder held by a lock; a pool's workers gone with the
process that started them; the same results under fork and spawn."""

import functools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hybrid_drake import outputs
from hybrid_drake.cli import main
from hybrid_drake.runs import START_METHOD_VARIABLE
from hybrid_drake.studies import sweeps
from test_long_runs import _alive, _children, fake_run_point

REPOSITORY = Path(__file__).resolve().parents[1]
needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
WAIT = 120          # s: a generous bound on waiting for an event (a loaded machine), never a speed asserted


def _command(argv, cwd, method=None):
    """``hybrid-drake ARGV`` in a process of its own (under start method ``method``)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPOSITORY), os.environ.get("PYTHONPATH", "")])}
    if method is not None:
        env[START_METHOD_VARIABLE] = method
    return subprocess.Popen([sys.executable, "-m", "hybrid_drake.cli", *argv], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _wait_for(condition, what: str, timeout: float = WAIT):
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _records(path: Path) -> list:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def _one_line_refusal(capsys, code) -> str:
    captured = capsys.readouterr()
    assert code == 2 and captured.err.count("\n") == 1, captured.err
    assert captured.out == ""
    return captured.err


# tune --out: refused before the search.

@pytest.fixture
def no_search(monkeypatch):
    """tune's search, replaced by one that says it ran."""
    from hybrid_drake.studies import tuning

    searches = []

    def search(*args, **kwargs):
        searches.append(args)
        raise AssertionError("searched before --out was checked")

    monkeypatch.setattr(tuning, "tune", search)
    return searches


@pytest.mark.parametrize("out", ["{file}/g.json", "{folder}", *(["/proc/g.json"] if Path("/proc/self").exists()
                                                               else [])])
def test_tune_to_an_unwritable_out_is_refused_before_the_search(out, tmp_path, no_search, capsys):
    (tmp_path / "file").write_text("")
    (tmp_path / "folder").mkdir()
    out = out.format(file=tmp_path / "file", folder=tmp_path / "folder")
    code = main(["tune", "--robot", "two-link", "--task", "wall-slide", "--out", out])
    err = _one_line_refusal(capsys, code)
    assert err.startswith(f"hybrid-drake: error: cannot write --out {out}")
    assert no_search == [] and "tune stable" not in err          # no search, no progress line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "folder"]


# Two outputs on one path.

@pytest.fixture
def nothing_computed(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("computed before the outputs were checked")

    import hybrid_drake.analysis.stability
    import hybrid_drake.tasks.contact_tasks

    monkeypatch.setattr(hybrid_drake.tasks.contact_tasks, "make_task", refuse)
    monkeypatch.setattr(hybrid_drake.analysis.stability, "contact_stability", refuse)


@pytest.mark.parametrize("argv, first, second", [
    (["simulate", "--plot", "same.png", "--json", "same.png"], "--json same.png", "--plot same.png"),
    (["simulate", "--plot", "same.png", "--json", "./sub/../same.png"], "--json sub/../same.png", "--plot same.png"),
    (["stability", "--scheme", "stable,zhang-paul", "--plot", "r.png", "--json", "r_zhang-paul.png"],
     "--json r_zhang-paul.png", "--plot r_zhang-paul.png"),
    (["simulate", "--scheme", "stable,zhang-paul", "--html", "run.html", "--json", "run_stable.html"],
     "--json run_stable.html", "--html run_stable.html"),
])
def test_two_outputs_on_one_path_are_refused(argv, first, second, tmp_path, monkeypatch, capsys, nothing_computed):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    err = _one_line_refusal(capsys, main(argv))
    assert f"{first} and {second} are the same file" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sub"]          # nothing created


def test_reserve_checks_every_output_before_creating_any(tmp_path):
    """One refused output (the last) leaves the others uncreated."""
    (tmp_path / "file").write_text("")
    with pytest.raises(outputs.OutputError, match="cannot write --plot"):
        outputs.reserve(outputs.Output("--json", tmp_path / "new" / "a.json"),
                        outputs.Output("--out", tmp_path / "folder", names=("records.jsonl",)),
                        outputs.Output("--plot", tmp_path / "file" / "b.png", image=True))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    outputs.release()


# A sweep's folder: one writer.

def _fake_sweep(out, *extra):
    return main(["sweep", "--scheme", "stable", "--vary", "friction=0:0.2:3", "--duration", "0.5", "--workers", "1",
                 "--out", str(out), *extra])


@pytest.fixture
def fake_runs(monkeypatch):
    monkeypatch.setattr(sweeps, "run_point", fake_run_point)
    monkeypatch.setattr("hybrid_drake.plotting.plot_sweep_summary", lambda summary, path, title: path)


@needs_proc
def test_a_second_sweep_into_a_busy_folder_is_refused_and_the_first_goes_on(tmp_path, capsys, fake_runs):
    """A sweep is stopped (SIGSTOP) with its folder locked; a second sweep
    into the folder — even one that would --overwrite it — is refused in one
    line and changes nothing; the first, continued, writes all its records,
    once each."""
    out = tmp_path / "out"
    first = _command(["sweep", "--scheme", "stable", "--vary", "friction=0:0.2:6", "--duration", "0.3",
                      "--workers", "1", "--out", str(out)], tmp_path)
    records = out / "records.jsonl"
    try:
        _wait_for(lambda: len(_records(records)) >= 1, "the first sweep's first record")
        first.send_signal(signal.SIGSTOP)
        before = records.read_text()
        for extra in ((), ("--overwrite",), ("--resume",)):
            err = _one_line_refusal(capsys, _fake_sweep(out, *extra))
            assert (f"cannot write --out {out}: another hybrid-drake command (pid {first.pid}) is writing there"
                    in err)
            assert records.read_text() == before
        first.send_signal(signal.SIGCONT)
        stdout, stderr = first.communicate(timeout=WAIT)
    finally:
        first.kill()
    assert first.returncode == 0, stderr
    kept = _records(records)
    assert len(kept) == 6 and len({r["key"] for r in kept}) == 6
    assert json.loads((out / "summary.json").read_text())["schemes"]["stable"]["runs"] == 6
    assert outputs.FOLDER_LOCK not in {p.name for p in out.iterdir()}      # released, its file removed
    assert _fake_sweep(out, "--overwrite") == 0                              # and free for the next


def test_a_lock_left_by_a_dead_process_is_taken(tmp_path, fake_runs, capsys):
    """A killed sweep leaves its lock file (with its pid), never its lock:
    the OS released it with the process."""
    out = tmp_path / "out"
    out.mkdir()
    (out / outputs.FOLDER_LOCK).write_text("999999\n")
    assert _fake_sweep(out) == 0
    assert len(_records(out / "records.jsonl")) == 3


def test_a_folder_is_locked_against_another_open_of_it(tmp_path):
    """The lock is the OS's (flock): another holder is refused while it is
    held, and takes it once released."""
    folder = tmp_path / "out"
    folder.mkdir()
    outputs.reserve(outputs.Output("--out", folder, names=("records.jsonl",)))
    holder = outputs._LOCKS[0]
    with pytest.raises(outputs.OutputError, match=f"another hybrid-drake command \\(pid {os.getpid()}\\)"):
        outputs.lock_folder(folder, "--out")
    assert outputs._LOCKS == [holder]
    outputs.release()
    assert outputs._LOCKS == [] and not (folder / outputs.FOLDER_LOCK).exists()
    outputs.lock_folder(folder, "--out")
    outputs.release()


# Workers end with their parent.

def _descendants(root: int) -> list[int]:
    """Every process below ``root`` (a fork server's children too)."""
    found, todo = [], [root]
    while todo:
        for child in _children(todo.pop()):
            found.append(child)
            todo.append(child)
    return found


@needs_proc
@pytest.mark.parametrize("method", ["fork", "forkserver", "spawn"])
def test_the_workers_of_a_killed_sweep_end(method, tmp_path, fake_runs):
    """SIGKILL of a pooled sweep (no handler runs): its workers, and any
    process its pool started (a fork server, a resource tracker), end on
    their own; the folder's lock went with it."""
    out = tmp_path / "out"
    sweep = _command(["sweep", "--scheme", "stable", "--vary", "friction=0:0.2:8", "--duration", "1",
                      "--workers", "2", "--out", str(out)], tmp_path, method)
    try:
        _wait_for(lambda: len(_records(out / "records.jsonl")) >= 1, "a first record")
        started = _descendants(sweep.pid)
        assert len(started) >= 2
    finally:
        sweep.kill()
        sweep.communicate(timeout=WAIT)
    _wait_for(lambda: not _alive(started), "the workers to end")         # they would sleep on (issue 22)
    assert _fake_sweep(out, "--overwrite") == 0                          # no stale lock


# The same results under fork and spawn.

@pytest.mark.parametrize("name, robot", [("wall-slide", "two-link"), ("approach", "two-link"),
                                         ("stretch", "two-link"), ("table-circle", "panda")])
def test_a_task_pickles_whole(name, robot):
    """A task reaches a spawned worker as a value: its references along the
    whole timeline and its events, bit for bit, after a round trip."""
    import pickle

    import numpy as np

    from hybrid_drake.tasks.contact_tasks import make_task

    task = make_task(name, robot)
    copy = pickle.loads(pickle.dumps(task))
    for t in np.linspace(0.0, task.duration, 201):
        for a, b in zip(task.desired_position(t), copy.desired_position(t)):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(task.desired_force(t), copy.desired_force(t))
    assert [event[:2] for event in copy.events] == [event[:2] for event in task.events]


@pytest.fixture
def quick_tune(monkeypatch):
    """tune's search, its quick form (a few seconds): what the workers get is the same."""
    from hybrid_drake.studies import tuning

    monkeypatch.setattr(tuning, "tune", functools.partial(tuning.tune, quick=True))


def _timeless(data):
    """A gains file without the seconds it took."""
    if isinstance(data, dict):
        return {key: _timeless(value) for key, value in data.items() if "seconds" not in key}
    if isinstance(data, list):
        return [_timeless(value) for value in data]
    return data


def test_tune_on_two_workers_writes_the_same_file_under_fork_and_spawn(tmp_path, monkeypatch, capsys, quick_tune):
    files = {}
    for method in ("fork", "spawn"):
        monkeypatch.setenv(START_METHOD_VARIABLE, method)
        files[method] = tmp_path / f"{method}.json"
        assert main(["tune", "--robot", "two-link", "--task", "wall-slide", "--workers", "2",
                     "--out", str(files[method])]) == 0, capsys.readouterr().err
    fork, spawn = (json.loads(files[m].read_text()) for m in ("fork", "spawn"))
    assert _timeless(fork) == _timeless(spawn) and fork["gains"]["kp"]
    assert len(fork["design"]) > 0 and fork["certificate"]["max_abs_z"] < 1.0


def test_a_bad_start_method_is_refused_before_any_work(monkeypatch, capsys, nothing_computed):
    monkeypatch.setenv(START_METHOD_VARIABLE, "thread")
    err = _one_line_refusal(capsys, main(["simulate", "--duration", "0.1"]))
    assert f"{START_METHOD_VARIABLE}=thread: choose one of fork" in err
