"""One world, everywhere (issue 20, §5): a gains file says the world it was
tuned for — the arm (its name and its file's sha256), task, scheme, force,
friction, contact, period, box — and loading it refuses another arm or
scheme, notes another world, and refuses a format it does not know;
stability-map in contact analyses the task's own wall and force with
simulate's gains."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from hybrid_drake.cli import main
from hybrid_drake.studies import gains_files, tuning
from hybrid_drake.tasks.contact_tasks import make_task, task_gains

REPOSITORY = Path(__file__).resolve().parents[1]
CERTIFICATE = tuning.Certificate("stable", 1e-3, 2, 0.99, 10.0, [0.99, 0.98], [0.0, 0.1])


def _gains_file(path, task, scheme="stable", time_step=1e-3) -> dict:
    result = tuning.TuneResult(task_gains(task.arm), CERTIFICATE, {"omega": 1.0}, [], 0.5)
    return gains_files.write_gains_file(path, task, scheme, result, time_step)


@pytest.fixture
def two_link_file(tmp_path):
    path = tmp_path / "g.json"
    _gains_file(path, make_task("wall-slide", "two-link"))
    return path


def test_a_gains_file_says_the_world_it_was_tuned_for(two_link_file):
    data = json.loads(two_link_file.read_text())
    packaged = REPOSITORY / "models" / "two_link_an_hollerbach.urdf"      # the named robot's own file
    assert data["format"] == "hybrid-drake-gains/2" and data["robot"] == "two-link"
    assert data["robot_sha256"] == hashlib.sha256(packaged.read_bytes()).hexdigest()
    assert (data["task"], data["scheme"], data["time_step"], data["force"]) == ("wall-slide", "stable", 1e-3, 10.0)
    assert data["friction"] == pytest.approx(0.2) and data["contact"] == "point-tamsi" and data["box"] is None
    three = _gains_file(two_link_file.parent / "h.json", make_task("wall-slide", "three-link"))
    assert three["robot_sha256"] != data["robot_sha256"]


def _stability(capsys, *options):
    code = main(["stability", "--scheme", "stable", "--samples", "1", *options])
    return code, capsys.readouterr()


def test_the_world_it_was_tuned_for_is_used_without_a_note(two_link_file, capsys):
    code, out = _stability(capsys, "--gains", str(two_link_file))
    assert code == 0 and "note" not in out.err and f"from {two_link_file}" in out.out


@pytest.mark.parametrize("options, said", [
    (["--force", "12"], "force 10 N (here 12 N)"),
    (["--friction", "0"], "friction 0.2 (here 0)"),
    (["--time-step", "5e-4"], "period 0.001 s (here 0.0005 s)"),
    (["--contact", "point-sap"], "contact point-tamsi (here point-sap)"),
    (["--task", "approach"], "task wall-slide (here approach)"),
])
def test_another_world_is_said_in_one_line(two_link_file, capsys, options, said):
    code, out = _stability(capsys, "--gains", str(two_link_file), *options)
    notes = [line for line in out.err.splitlines() if "was tuned for" in line]
    assert code == 0 and len(notes) == 1 and said in notes[0] and notes[0].startswith("hybrid-drake: note:")


def test_several_differences_in_the_same_line(two_link_file, capsys):
    code, out = _stability(capsys, "--gains", str(two_link_file), "--force", "12", "--friction", "0")
    notes = [line for line in out.err.splitlines() if "was tuned for" in line]
    assert code == 0 and len(notes) == 1 and "force 10 N" in notes[0] and "friction 0.2" in notes[0]


def _refused(capsys, command, message):
    assert main(command) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_another_arm_or_scheme_is_refused(two_link_file, capsys):
    _refused(capsys, ["stability", "--robot", "three-link", "--samples", "1", "--gains", str(two_link_file)],
             "tuned for the robot two-link, not three-link")
    _refused(capsys, ["stability", "--scheme", "generalized", "--samples", "1", "--gains", str(two_link_file)],
             "tuned for scheme stable, not generalized")
    data = json.loads(two_link_file.read_text())
    data["robot_sha256"] = "0" * 64                    # the same name, another file
    two_link_file.write_text(json.dumps(data))
    _refused(capsys, ["simulate", "--duration", "0.01", "--gains", str(two_link_file)],
             "tuned for another description of two-link")
    _refused(capsys, ["stability-map", "--grid", "2", "--scheme", "stable", "--gains", str(two_link_file)],
             "tuned for another description of two-link")


@pytest.mark.parametrize("format_, message", [
    ("hybrid-drake-gains/9", "format 'hybrid-drake-gains/9'"),
    (None, 'no "format"'),
])
def test_an_unknown_or_missing_format_is_refused(two_link_file, capsys, format_, message):
    data = json.loads(two_link_file.read_text())
    if format_ is None:
        del data["format"]
    else:
        data["format"] = format_
    two_link_file.write_text(json.dumps(data))
    _refused(capsys, ["stability", "--samples", "1", "--gains", str(two_link_file)], message)


def test_the_previous_format_is_still_read(two_link_file, capsys):
    """A /1 file (no robot_sha256, contact, box; the wall's own μ): read, its
    arm checked by name, its other settings noted."""
    data = json.loads(two_link_file.read_text())
    for key in ("robot_sha256", "contact", "box"):
        del data[key]
    data.update({"format": "hybrid-drake-gains/1", "friction": 0.2})
    two_link_file.write_text(json.dumps(data))
    code, out = _stability(capsys, "--gains", str(two_link_file))
    assert code == 0 and "note" not in out.err
    code, out = _stability(capsys, "--gains", str(two_link_file), "--force", "12")
    assert code == 0 and "force 10 N (here 12 N)" in out.err
    _refused(capsys, ["stability", "--robot", "three-link", "--samples", "1", "--gains", str(two_link_file)],
             "tuned for the robot two-link, not three-link")


def test_a_tune_file_for_several_schemes_keeps_each_world(tmp_path, capsys):
    task = make_task("wall-slide", "two-link")
    path = tmp_path / "all.json"
    path.write_text(json.dumps({"format": gains_files.GAINS_FORMAT,
                                "schemes": {s: _gains_file(tmp_path / f"{s}.json", task, s)
                                            for s in ("stable", "generalized")}}))
    assert main(["stability", "--scheme", "stable,generalized", "--samples", "1", "--gains", str(path)]) == 0
    assert "note" not in capsys.readouterr().err


# stability-map in contact: the task's own wall and force, simulate's gains.

@pytest.fixture(scope="module")
def panda_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("panda") / "g.json"
    _gains_file(path, make_task("table-circle", "panda"))
    return path


def test_the_map_analyses_the_tasks_own_wall_and_force(panda_file, tmp_path):
    """table-circle presses 15 N (k = 8.16e3 N/m there): the map's JSON says
    the wall stability's JSON says, not 10 N at 6.74e3."""
    mapped, analysed = tmp_path / "m.json", tmp_path / "s.json"
    assert main(["stability-map", "--robot", "panda", "--task", "table-circle", "--scheme", "stable", "--grid", "2",
                 "--joints", "2,4", "--range=-60:-50", "--gains", str(panda_file), "--json", str(mapped)]) == 0
    assert main(["stability", "--robot", "panda", "--task", "table-circle", "--scheme", "stable", "--samples", "1",
                 "--gains", str(panda_file), "--json", str(analysed)]) == 0
    m, s = json.loads(mapped.read_text()), json.loads(analysed.read_text())
    assert m["force"] == s["force"] == pytest.approx(15.0)
    assert m["stiffness_at_force"] == pytest.approx(s["stiffness_at_force"], rel=1e-12)
    assert m["stiffness_at_force"] == pytest.approx(8.16e3, rel=1e-3)
    assert m["friction"] == pytest.approx(s["friction"], rel=1e-12) and m["contact"] == s["contact"]
    assert m["gains"] == s["gains"]


def test_the_map_resolves_the_gains_simulate_resolves(monkeypatch, tmp_path):
    """Without --gains a Panda's gains are tuned for the task (cached by every
    setting of it): the map asks for the very task simulate asks for."""
    asked = []

    def fake(task, scheme, time_step, z_theta="posture", progress=None, workers=1):
        asked.append(gains_files._task_key(task, scheme, time_step, z_theta))
        return task_gains(task.arm), CERTIFICATE, True

    monkeypatch.setattr(gains_files, "default_tuned_gains", fake)
    assert main(["simulate", "--robot", "panda", "--task", "table-circle", "--duration", "0.01",
                 "--json", str(tmp_path / "s.json")]) == 0
    assert main(["stability-map", "--robot", "panda", "--task", "table-circle", "--scheme", "stable", "--grid", "2",
                 "--joints", "2,4", "--range=-60:-50", "--json", str(tmp_path / "m.json")]) == 0
    assert len(asked) == 2 and asked[0] == asked[1]
