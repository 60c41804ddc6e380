"""A run as one value: every simulate JSON carries its ``config`` (every
option that decides the run and the gains each scheme ran with), and
``simulate --config FILE`` replays it bit for bit."""

import json

import pytest

from hybrid_drake.cli import main


def test_simulate_config_replays_the_run_bit_for_bit(tmp_path, capsys):
    first, again = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["simulate", "--task", "wall-slide", "--scheme", "stable,generalized", "--duration", "0.3",
                 "--kp", "300,200", "--sensor-noise", "0.1", "--seed", "3", "--json", str(first)]) == 0
    data = json.loads(first.read_text())
    config = data[0]["config"]
    assert config["format"] == "hybrid-drake-run/1" and config["arguments"]["seed"] == 3
    assert set(config["gains"]) == {"stable", "generalized"} and config["gains"]["stable"]["kp"] == [300.0, 200.0]
    assert "json" not in config["arguments"] and all(d["config"] == config for d in data)
    capsys.readouterr()
    assert main(["simulate", "--config", str(first), "--json", str(again)]) == 0
    assert "from --config" in capsys.readouterr().out
    assert again.read_bytes() == first.read_bytes()


def test_the_replay_runs_the_recorded_gains_not_a_new_search(tmp_path):
    """The config's gains are what runs: edited in the file, the replay runs
    the edit (so a replay never depends on a cache or a search's version)."""
    first, edited, again = tmp_path / "a.json", tmp_path / "e.json", tmp_path / "b.json"
    assert main(["simulate", "--task", "wall-slide", "--duration", "0.2", "--json", str(first)]) == 0
    data = json.loads(first.read_text())
    data["config"]["gains"]["stable"]["kp"] = [150.0, 100.0]
    edited.write_text(json.dumps(data))
    assert main(["simulate", "--config", str(edited), "--json", str(again)]) == 0
    assert json.loads(again.read_text())["gains"]["kp"] == [150.0, 100.0]


@pytest.mark.parametrize("extra, message", [
    (["--duration", "1"], "--duration cannot change it"),
    (["--scheme", "zhang-paul"], "--scheme cannot change it"),
])
def test_a_run_option_beside_config_is_refused(tmp_path, capsys, extra, message):
    first = tmp_path / "a.json"
    assert main(["simulate", "--task", "wall-slide", "--duration", "0.1", "--json", str(first)]) == 0
    capsys.readouterr()
    assert main(["simulate", "--config", str(first), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_a_file_without_a_config_is_refused(tmp_path, capsys):
    other = tmp_path / "x.json"
    other.write_text(json.dumps({"scheme": "stable"}))
    assert main(["simulate", "--config", str(other)]) == 2
    assert "no hybrid-drake-run/1 config in it" in capsys.readouterr().err
