"""An unknown tool: a payload the controller is not told of, identified at
rest before contact (the wrist reading, or the joint torques), checked
against the payload the plant carries and against Drake's contact results."""

import dataclasses

import numpy as np
import pytest

from hybrid_drake.blocks.sensing import SensorOptions
from hybrid_drake.cli import main
from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task
from hybrid_drake.tasks.scenarios import Payload, parse_payload

PAYLOAD = Payload(2.0, (0.01, 0.02, 0.05))


def visible_offset(task, offset):
    """The part of ``offset`` (tool frame) one pose can see: its component
    perpendicular to gravity at the task's start, in the tool frame."""
    plant = MakeArmPlant(task.arm)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, task.q0)
    R = plant.GetFrameByName(task.arm.end_effector).CalcPoseInWorld(context).rotation().matrix()
    g = np.asarray(plant.gravity_field().gravity_vector()) / np.linalg.norm(plant.gravity_field().gravity_vector())
    p = R @ np.asarray(offset)
    return R.T @ (p - g * (g @ p))


@pytest.mark.parametrize("sensor", ["wrist", "joint-torque"])
def test_the_payload_is_identified_at_rest(sensor):
    task = make_task("table-circle", "panda", payload=PAYLOAD, sensor=SensorOptions(kind=sensor))
    estimate = task.scenario.payload_estimate
    assert estimate.mass == pytest.approx(PAYLOAD.mass, rel=0.01)
    # The centre of mass up to its component along gravity (one pose sees no more), to 2 mm.
    np.testing.assert_allclose(estimate.offset, visible_offset(task, PAYLOAD.offset), atol=2e-3)
    described = task.scenario.describe(task.force)["payload"]
    assert described["true"] == {"mass": 2.0, "offset": [0.01, 0.02, 0.05]}
    assert described["mass_error"] == pytest.approx(estimate.mass - 2.0)


def test_the_identified_payload_keeps_the_force_and_the_unknown_one_does_not():
    """Drake's contact results: with the estimate in the gravity term and the
    tare, the press holds 15 N; the same payload left unknown does not."""
    task = make_task("table-circle", "panda", payload=PAYLOAD, duration=2.0)
    unknown = dataclasses.replace(task, scenario=dataclasses.replace(task.scenario, payload_estimate=None))
    identified = run_task(build_task_simulation(task, "generalized"))
    blind = run_task(build_task_simulation(unknown, "generalized"))
    assert not identified.diverged and abs(identified.normal_force[-1] - 15.0) < 0.3
    assert abs(blind.normal_force[-1] - 15.0) > 1.5


@pytest.mark.parametrize("text, message", [
    ("2@0,0", "give KG or KG@X,Y,Z"), ("heavy", "give KG or KG@X,Y,Z"),
    ("-1", "a payload's mass must be >= 0 kg, got -1"), ("1@0,0,nan", "three finite numbers"),
])
def test_a_bad_payload_is_one_line(text, message, capsys):
    with pytest.raises(ValueError, match=message):
        parse_payload(text)
    assert main(["simulate", "--payload", text]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_parse_payload():
    assert parse_payload("1.5") == Payload(1.5)
    assert parse_payload("2@0.01,0.02,0.05") == PAYLOAD


def test_a_sweep_varies_the_payload_and_zero_is_none():
    from hybrid_drake.studies.run_description import PARAMETERS, RunDescription

    assert PARAMETERS["payload"].unit == "kg"
    task, _, _ = RunDescription(0, "table-circle", "panda", "stable", (("payload", 2.0),), duration=0.1).setup()
    assert task.scenario.payload == Payload(2.0) and task.scenario.payload_estimate.mass == pytest.approx(2.0, rel=0.01)
    bare, _, _ = RunDescription(0, "table-circle", "panda", "stable", (("payload", 0.0),), duration=0.1).setup()
    assert bare.scenario.payload is None and bare.scenario.payload_estimate is None


def test_a_sweep_carries_a_base_payload_and_a_varied_mass_keeps_its_offset(tmp_path):
    """``sweep --payload 2@X,Y,Z``: every run's tool carries it (identified
    at rest as in simulate), a varied ``payload`` mass replaces its mass at
    the same offset, and runs with and without a payload have other keys."""
    import json

    from hybrid_drake.studies.run_description import RunDescription

    two_link = make_task("wall-slide", "two-link")
    offset = (0.01, 0.0, 0.0)
    based = RunDescription(0, "wall-slide", "two-link", "stable", (), payload=Payload(0.5, offset), duration=0.1)
    task, _, _ = based.setup()
    assert task.scenario.payload == Payload(0.5, offset)
    assert task.scenario.payload_estimate.mass == pytest.approx(0.5, rel=0.01)
    varied = dataclasses.replace(based, parameters=(("payload", 0.2),))
    assert varied.setup()[0].scenario.payload == Payload(0.2, offset)
    assert len({based.key(), varied.key(), dataclasses.replace(based, payload=None).key()}) == 3
    assert RunDescription(0, "wall-slide", "two-link", "stable", ()).key() == \
        RunDescription(0, "wall-slide", "two-link", "stable", (), payload=None).key()
    out = tmp_path / "sweep"
    assert main(["sweep", "--task", "wall-slide", "--scheme", "stable", "--vary", "payload=0.1:0.3:2",
                 "--payload", "0.5@0.01,0,0", "--duration", "0.3", "--workers", "1", "--out", str(out)]) == 0
    records = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
    assert sorted(r["parameters"]["payload"] for r in records) == [0.1, 0.3]
    assert all(r["payload"] == {"mass": 0.5, "offset": [0.01, 0.0, 0.0]} for r in records)
    assert two_link.scenario.payload is None
