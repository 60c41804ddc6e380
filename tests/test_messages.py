"""Bad input is refused with a message a user can act on: each refusal of the
block modules and of a sweep's parameters, word for word (the CLI prints
these lines as they are)."""

import numpy as np
import pytest

from hybrid_drake.blocks.control_laws import ForceControlLaw, PositionControlLaw, gain_vector
from hybrid_drake.blocks.junctions import ErrorJunction, ForceErrorJunction
from hybrid_drake.blocks.linear_blocks import LinearBlock, block_matrix
from hybrid_drake.blocks.pseudoinverse import SingularityPolicy, pseudoinverse
from hybrid_drake.blocks.selection import SelectionProjection, selection_matrix, validate_projection
from hybrid_drake.blocks.sensing import SensorOptions
from hybrid_drake.studies.run_description import check_parameters
from hybrid_drake.studies.sweeps import parse_parameter_range

SKEW = np.array([[1.0, 0.1], [0.0, 0.0]])
REFUSALS = [  # (what is refused, its message)
    (lambda: selection_matrix("ab"), "selection axes must be a numeric matrix"),
    (lambda: selection_matrix([np.nan, 1.0]), "selection axes contains NaN or infinity"),
    (lambda: selection_matrix([]), "selection axes must be a non-empty list of 0/1 values"),
    (lambda: selection_matrix([[1.0, 0.0]]), "selection axes must be a non-empty list of 0/1 values"),
    (lambda: selection_matrix([0.5, 1.0]), "selection axes must each be 0 or 1, got [0.5, 1.0]"),
    (lambda: selection_matrix([1, 0], np.eye(3)),
     "task frame rotation must be 2x2 to match 2 selection axes, got (3, 3)"),
    (lambda: selection_matrix([1, 0], [[1.0, 0.5], [0.0, 1.0]]), "task frame rotation is not orthonormal (RᵀR ≠ I)"),
    (lambda: selection_matrix([1, 0], [["a", 0], [0, 1]]), "task frame rotation must be a numeric matrix"),
    (lambda: validate_projection(np.ones(3)), "S must be a square matrix, got shape (3,)"),
    (lambda: validate_projection(np.eye(2), 3), "S is 2x2 but the task space has 3 dimensions"),
    (lambda: validate_projection(SKEW, name="--selection"),
     "--selection is not symmetric, so it is not an orthogonal projection"),
    (lambda: validate_projection(2 * np.eye(2)), "S is not idempotent (S·S ≠ S), so it is not a projection"),
    (lambda: gain_vector("kp", "x", 2), "kp must be numbers, got 'x'"),
    (lambda: gain_vector("kp", [1, 2, 3], 2), "kp has 3 entries but there are 2 joints"),
    (lambda: gain_vector("kv", [1, np.inf], 2), "kv contains NaN or infinity"),
    (lambda: gain_vector("kv", [1, -2], 2), "kv must be non-negative, got [1.0, -2.0]"),
    (lambda: PositionControlLaw([1.0, -1.0], [1.0, 1.0]), "kp must be non-negative, got [1.0, -1.0]"),
    (lambda: PositionControlLaw([1.0, 1.0], [1.0, 1.0, 1.0]), "kv has 3 entries but there are 2 joints"),
    (lambda: ForceControlLaw(np.diag([1.0, 0.0]), kf=[1.0, 2.0]),
     "force kf has 2 entries but there are 1 force-controlled directions"),
    (lambda: ForceControlLaw(np.diag([1.0, 0.0]), ki=-1.0), "force ki must be non-negative, got [-1.0]"),
    (lambda: ForceControlLaw(np.diag([1.0, 0.0]), kd=np.nan), "force kd contains NaN or infinity"),
    (lambda: ForceControlLaw(np.diag([1.0, 0.0]), time_step=-1.0), "time_step must be >= 0, got -1.0"),
    (lambda: ForceControlLaw(np.diag([1.0, 0.0]), contact_loss_time=-0.5),
     "contact loss time must be >= 0 s, got -0.5"),
    (lambda: ForceControlLaw(np.diag([1.0, 0.0]), contact_fraction=1.0),
     "force integral contact fraction must be in [0, 1), got 1.0"),
    (lambda: ForceControlLaw(np.diag([1.0, 0.0]), integral_limit=0.0), "force integral limit must be > 0 N, got 0.0"),
    (lambda: ForceControlLaw(SKEW), "S⊥ is not symmetric, so it is not an orthogonal projection"),
    (lambda: SingularityPolicy(rcond=-1.0), "rcond must be a finite number >= 0, got -1.0"),
    (lambda: SingularityPolicy(damping=np.inf), "damping must be a finite number >= 0, got inf"),
    (lambda: SingularityPolicy(damping_threshold="x"), "damping threshold must be a finite number >= 0, got 'x'"),
    (lambda: SingularityPolicy(rcond=1.0), "rcond must be < 1, got 1.0"),
    (lambda: pseudoinverse(np.ones(3)), "pseudoinverse needs a matrix, got shape (3,)"),
    (lambda: SensorOptions(time_constant=0.0).validate(True), "sensor time constant must be > 0 s, got 0.0"),
    (lambda: SensorOptions(noise_std=-1.0).validate(True), "sensor noise must be >= 0 N, got -1.0"),
    (lambda: SensorOptions(bias=np.nan).validate(True), "sensor bias must be finite"),
    (lambda: SensorOptions(dropouts=[(0.5, 0.1)]).validate(True),
     "sensor dropout (0.5, 0.1) is not an interval of times >= 0"),
    (lambda: SensorOptions(noise_std=1.0).validate(False),
     "sensor noise, bias, dropouts and delay need a sampled sensor (period > 0)"),
    (lambda: LinearBlock("gain", [("u", 2)], "y", np.eye(3)),
     "gain: matrix has 3 columns for inputs of total size 2"),
    (lambda: block_matrix(_relay()), "relay is not a LinearBlock"),
    (lambda: parse_parameter_range("gravity=0:1:2"),
     "--vary: unknown parameter 'gravity'; choose one of stiffness, friction, payload, force, slide, gap, wall_angle, "
     "duration, tool_radius, tool_friction, time_constant, noise, bias, force_kf, force_ki, force_kd, "
     "force_integral_limit, force_integral_contact_fraction, force_contact_loss_time, position_gain_scale, "
     "kp_scale, kv_scale, kp1, kp2, kp3, kp4, kp5, kp6, kp7, kv1, kv2, kv3, kv4, kv5, kv6, kv7, time_step"),
    (lambda: parse_parameter_range("force=-1:1:2"), "--vary force: its values must be > 0, got '-1:1:2'"),
    (lambda: parse_parameter_range("noise=-0.1:1:2"), "--vary noise: its values must be >= 0, got '-0.1:1:2'"),
    (lambda: check_parameters(["force", "kp3"], "two-link"), "--vary kp3: the two-link arm has 2 joints"),
]


def _relay():
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import PassThrough

    builder = DiagramBuilder()
    builder.ExportInput(builder.AddSystem(PassThrough(2)).get_input_port(), "u")
    diagram = builder.Build()
    diagram.set_name("relay")
    return diagram


@pytest.mark.parametrize("refuse, message", REFUSALS, ids=[m[:40] for _, m in REFUSALS])
def test_refusal_message(refuse, message):
    with pytest.raises(ValueError) as refused:
        refuse()
    assert str(refused.value) == message


def test_default_block_names():
    """Blocks built on their own carry their figure's default names."""
    assert SelectionProjection(np.diag([1.0, 0.0])).get_name() == "selection"
    assert ErrorJunction(2).get_name() == "error_junction"
    assert ForceErrorJunction(2).get_name() == "force_error"
    assert PositionControlLaw([1.0], [1.0]).get_name() == "position_control_law"
    names = {system.get_name() for system in ForceErrorJunction(2).GetSystems()}
    assert names == {"force_error_stack", "force_error_matrix"}


def test_sensor_systems_are_named_for_what_they_are():
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from hybrid_drake.blocks.sensing import AddForceSensor, SensorFilter
    from hybrid_drake.models import ROBOTS
    from hybrid_drake.tasks.contact_tasks import make_task

    assert SensorFilter(2, 2e-3).get_name() == "sensor_filter"
    task = make_task("wall-slide")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    ROBOTS["two-link"].add_to(plant)
    extras = task.scenario.add_geometry(plant, scene_graph)
    plant.Finalize()
    sensor, sensor_filter = AddForceSensor(builder, plant, extras["tool_weld"], extras["tool_body"], ("x", "y"),
                                           SensorOptions(noise_std=0.1, dropouts=[(0.1, 0.2)]), 1e-3)
    assert (sensor.get_name(), sensor_filter.get_name()) == ("force_sensor", "sensor_filter")
    assert "sensor_noise" in {system.get_name() for system in builder.GetSystems()}


def test_no_equilibrium_is_one_line_that_says_so(capsys):
    """A wall slide started where the pressed tip is out of reach: one line
    naming the absence of an equilibrium and why (NoEquilibriumError, which
    maps count as "no equilibrium", not as an error)."""
    from hybrid_drake.analysis.equilibrium import NoEquilibriumError
    from hybrid_drake.analysis.stability import contact_stability
    from hybrid_drake.cli import main
    from hybrid_drake.tasks.contact_tasks import make_task

    # From the command line the path check refuses this start first (one line too).
    assert main(["stability", "--task", "wall-slide", "--scheme", "zhang-paul", "--start=10,20", "--samples", "3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hybrid-drake: error: task wall-slide for robot two-link: at point ") and \
        "near a singularity" in err and err.count("\n") == 1
    with pytest.raises(NoEquilibriumError):
        contact_stability(make_task("wall-slide", "two-link", start_deg=(10.0, 20.0)), "zhang-paul", samples=3)
