"""The wrist sensor against physics: what a hanging tool weighs, what a
pressed surface feels (Drake's contact results), whatever the gravity.

None of these tests restates the sensor's formula: the truth is a static
balance Drake computes (the weld's reaction with the arm held still, the
contact solver's force on the surface) or Newton's third law.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, JacobianWrtVariable, PrismaticJoint, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from hybrid_drake.blocks.axes import SPATIAL_AXES
from hybrid_drake.blocks.sensing import AddForceSensor, SensorOptions
from hybrid_drake.tasks.scenarios import ContactScenario, Table, ToolTip, parse_contact, surface_contact_force

IIWA = Path(__file__).parent / "data" / "iiwa14" / "iiwa14_no_collision.urdf"
ALL_ROWS = SPATIAL_AXES
TOOL_MASS = 0.35                          # kg: heavier than the scenarios' tool, so a missed tare shows
TOOL_COM = np.array([0.01, -0.02, 0.06])  # m, in the tool's body frame: off the sensor point
GRAVITIES = [np.array([0.0, 0.0, -9.81]), np.array([3.0, -2.0, -5.0]), np.array([0.0, 9.81, 0.0]),
             np.array([-1.62, 0.0, 0.0])]


def _hanging_iiwa(gravity, X_CJc=RigidTransform()):
    """A continuous iiwa14 whose link 7 carries a tool (mass off the sensor
    point, the weld's child frame Jc at ``X_CJc`` in the tool), its wrist
    sensor and the plant's gravity set to ``gravity``."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    plant.mutable_gravity_field().set_gravity_vector(gravity)
    (instance,) = Parser(plant).AddModels(str(IIWA))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    tool = plant.AddRigidBody("tool", instance,   # a ball centred at TOOL_COM
                              SpatialInertia.SolidSphereWithMass(TOOL_MASS, 0.02).Shift(-TOOL_COM))
    mount = plant.AddFrame(FixedOffsetFrame("tool_mount", tool.body_frame(), X_CJc))
    weld = plant.WeldFrames(plant.GetFrameByName("iiwa_link_7"), mount,
                            RigidTransform(RollPitchYaw(0.2, -0.4, 0.9), [0.0, 0.01, 0.045]))
    plant.Finalize()
    sensor, _ = AddForceSensor(builder, plant, weld, tool, ALL_ROWS, SensorOptions(), 0.0)
    diagram = builder.Build()
    return diagram, plant, sensor, weld


def _held_still(diagram, plant, q):
    """The diagram's context at q, at rest, with the gravity torques applied:
    every acceleration is zero, so every joint's reaction is static."""
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, q)
    plant.get_applied_generalized_force_input_port().FixValue(
        plant_context, -plant.CalcGravityGeneralizedForces(plant_context))
    if plant.num_actuators():
        plant.get_actuation_input_port().FixValue(plant_context, np.zeros(plant.num_actuators()))
    return context, plant_context


@pytest.mark.parametrize("gravity", GRAVITIES, ids=["earth", "tilted", "sideways", "moon-x"])
def test_a_hanging_tool_reads_zero_in_any_pose_and_gravity(gravity):
    diagram, plant, sensor, weld = _hanging_iiwa(gravity, RigidTransform(RollPitchYaw(0.5, 0.1, -0.3),
                                                                          [0.003, 0.0, -0.01]))
    rng = np.random.default_rng(12)                     # seeded poses inside the joint limits
    low, high = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for q in rng.uniform(0.9 * low, 0.9 * high, size=(4, plant.num_positions())):
        context, plant_context = _held_still(diagram, plant, q)
        np.testing.assert_allclose(plant.EvalTimeDerivatives(plant_context).CopyToVector(), 0.0, atol=1e-9)
        raw = plant.get_reaction_forces_output_port().Eval(plant_context)[int(weld.index())]
        # The weld holds the tool up against its weight (and its moment, the
        # mass being off the sensor point): the sensor has something to tare.
        assert np.linalg.norm(raw.translational()) == pytest.approx(TOOL_MASS * np.linalg.norm(gravity), rel=1e-9)
        assert np.linalg.norm(raw.rotational()) > 0.1 * TOOL_MASS * np.linalg.norm(gravity) * 0.02
        wrench = sensor.GetOutputPort("wrench").Eval(sensor.GetMyContextFromRoot(context))
        np.testing.assert_allclose(wrench, 0.0, atol=1e-9)
        # The loop's port (its float form, all six rows here) too.
        np.testing.assert_allclose(sensor.GetOutputPort("contact_force").Eval(sensor.GetMyContextFromRoot(context)),
                                   0.0, atol=1e-9)


def test_a_tool_without_gravity_reads_zero_and_gravity_disabled_is_not_tared():
    diagram, plant, sensor, weld = _hanging_iiwa(np.zeros(3))
    context, _ = _held_still(diagram, plant, np.full(plant.num_positions(), 0.3))
    np.testing.assert_allclose(sensor.GetOutputPort("wrench").Eval(sensor.GetMyContextFromRoot(context)), 0.0,
                               atol=1e-12)
    np.testing.assert_allclose(sensor.weight_W, 0.0)


def test_the_sensor_reads_a_push_on_the_tool_as_its_reaction():
    """Newton's third law: a known external wrench applied to the held tool
    (a spatial force at its centre of mass, the arm's torques holding it)
    reads as the opposite wrench, moved to the sensor point."""
    gravity = np.array([0.0, 0.0, -9.81])
    diagram, plant, sensor, weld = _hanging_iiwa(gravity)
    q = np.array([0.2, 0.6, -0.3, -1.1, 0.4, 0.9, -0.2])
    context, plant_context = _held_still(diagram, plant, q)
    tool = plant.GetBodyByName("tool")
    f_env, tau_env = np.array([2.0, -1.0, 4.0]), np.array([0.05, 0.1, -0.2])    # on the tool, world axes
    push = ExternallyAppliedSpatialForce()
    push.body_index = tool.index()
    push.p_BoBq_B = TOOL_COM
    push.F_Bq_W = SpatialForce(tau_env, f_env)
    plant.get_applied_spatial_force_input_port().FixValue(plant_context, [push])
    # Hold the arm still against gravity and the push: τ = −τ_g − Jᵀ F.
    J = plant.CalcJacobianSpatialVelocity(plant_context, JacobianWrtVariable.kV, tool.body_frame(),
                                          TOOL_COM, plant.world_frame(), plant.world_frame())
    plant.get_applied_generalized_force_input_port().FixValue(
        plant_context, -plant.CalcGravityGeneralizedForces(plant_context) - J.T @ np.concatenate([tau_env, f_env]))
    np.testing.assert_allclose(plant.EvalTimeDerivatives(plant_context).CopyToVector(), 0.0, atol=1e-8)
    wrench = sensor.GetOutputPort("wrench").Eval(sensor.GetMyContextFromRoot(context))
    p_WJ = weld.frame_on_child().CalcPoseInWorld(plant_context).translation()
    p_WScm = tool.body_frame().CalcPoseInWorld(plant_context) @ TOOL_COM
    expected_moment = -(tau_env + np.cross(p_WScm - p_WJ, f_env))      # −F_env moved from Scm to Jc
    np.testing.assert_allclose(wrench, np.concatenate([expected_moment, -f_env]), atol=1e-9)
    np.testing.assert_allclose(sensor.GetOutputPort("contact_force").Eval(sensor.GetMyContextFromRoot(context)),
                               np.concatenate([expected_moment, -f_env]), atol=1e-9)


CARRIAGE_MASS = 1.0       # kg
PUSH = 8.0                # N, down the slide


def _pressed_carriage(gravity, contact: str):
    """A carriage on a vertical slide carrying the scenarios' spherical tool
    (and its wrist sensor) pressed by PUSH N onto a table at z = 0, settled
    for 1 s in a 1 ms discrete plant: its context at rest."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    plant.SetUseSampledOutputPorts(False)         # as the task loops run
    plant.mutable_gravity_field().set_gravity_vector(gravity)
    carriage = plant.AddRigidBody("carriage", SpatialInertia.SolidSphereWithMass(CARRIAGE_MASS, 0.05))
    plant.AddJoint(PrismaticJoint("slide", plant.world_frame(), carriage.body_frame(), [0.0, 0.0, 1.0],
                                  damping=30.0))
    scenario = ContactScenario([Table(0.0)], ToolTip(frame="carriage"), contact=parse_contact(contact),
                               point_stiffness=5e3)
    extras = scenario.add_geometry(plant, scene_graph)
    plant.Finalize()
    sensor, _ = AddForceSensor(builder, plant, extras["tool_weld"], extras["tool_body"], ALL_ROWS,
                               SensorOptions(), 1e-3)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, [scenario.tool.radius])            # just touching
    plant.get_applied_generalized_force_input_port().FixValue(plant_context, [-PUSH])
    simulator.AdvanceTo(1.0)
    return diagram, plant, plant_context, sensor.GetOutputPort("wrench").Eval(sensor.GetMyContextFromRoot(context)), \
        extras


@pytest.mark.parametrize("contact", ["point-tamsi", "point-sap", "hydroelastic-sap-5mm"])
@pytest.mark.parametrize("gravity", [GRAVITIES[0], np.array([2.0, -1.0, -9.5])], ids=["earth", "tilted"])
def test_in_a_static_press_the_sensor_reads_the_force_on_the_surface(gravity, contact):
    """Gravity along the pressed (force-controlled) direction: the sensor
    reads the force on the table, not the force ± the tool's weight."""
    diagram, plant, plant_context, wrench, extras = _pressed_carriage(gravity, contact)
    assert abs(plant.GetVelocities(plant_context)[0]) < 1e-6          # at rest
    results = plant.get_contact_results_output_port().Eval(plant_context)
    on_table = surface_contact_force(results, extras["tool_ids"], extras["surface_ids"].values())
    # The static balance of what rests on the table: the push and the weight
    # of carriage and tool along the slide; the slide takes the rest.
    weight = (CARRIAGE_MASS + extras["tool_body"].default_mass()) * -gravity[2]
    np.testing.assert_allclose(on_table, [0.0, 0.0, -(PUSH + weight)], atol=2e-3 * (PUSH + weight))
    np.testing.assert_allclose(wrench[3:], on_table, atol=1e-6 * (PUSH + weight))
    # Third law, and both orders of a contact pair: the force the table exerts
    # on the tool (the roles swapped, so the other branch of each pair) is
    # the opposite of the force the tool exerts on the table.
    on_tool = surface_contact_force(results, extras["surface_ids"].values(), extras["tool_ids"])
    np.testing.assert_allclose(on_tool, -on_table, atol=1e-12 * (PUSH + weight))


def test_on_the_panda_s_table_the_arm_presses_what_the_sensor_says():
    """Gravity along the force-controlled row in the closed loop: pressing
    15 N down on the table, the true force on the table (Drake's contact
    results) is the measured one, not 15 N ± the tool's weight (0.49 N; with
    the weight tared the wrong way the arm pressed 15.98 N)."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

    result = run_task(build_task_simulation(make_task("table-circle", "panda", duration=0.5), "stable"))
    steady = result.time > 0.4
    true, measured = np.mean(result.normal_force[steady]), np.mean(result.measured_normal_force[steady])
    assert measured == pytest.approx(15.0, abs=0.05)              # still settling at 0.5 s
    assert true == pytest.approx(measured, abs=0.01)
