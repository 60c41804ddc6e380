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
