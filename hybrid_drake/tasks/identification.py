"""The tool's payload, identified before contact.

A force-controlled arm in the field tares its wrist sensor and estimates
what it carries before it touches anything.  ``identify_payload`` does the
same on the task's own plant: the arm, its tool and the world's payload
(``ContactScenario.payload``, which the controller is not told of) are
held still at the task's start, in free space (the tool's contact with the
surfaces filtered out), by Drake's ``InverseDynamicsController`` on the
controller's model of the arm (which carries the known tool only); once the
arm has settled, the wrench the payload exerts at the tool frame's origin,
[M; F] in world axes, is read

* from the wrist sensor (``sensor.kind == "wrist"``: the sensor's own
  ``wrench`` port, its known tool's weight tared, which reads the load's
  weight as −[M; F], the push the tool would exert), or
* from the generalized forces (``joint-torque``): at rest the actuation
  holds gravity, so τ_applied − (−τ_g,model(θ)) = −J_Eᵀ [M; F] (J_E the
  tool frame's [ω; v] Jacobian), solved by least squares.

F = m g gives the mass, m̂ = F·g/|g|²; M = p × F gives the centre of mass
up to its component along gravity, which one pose cannot see:
p̂ = (F × M)/|F|² (the point of the line of action nearest the tool
frame's origin), in the tool frame.  The estimate goes into the
controller's model of the arm (its gravity term) and into the wrist
sensor's tare (``ContactScenario.payload_estimate``).  A load that changes
during the task is not followed: the identification is done once, before
contact.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from hybrid_drake.blocks.axes import SPATIAL_AXES
from hybrid_drake.blocks.sensing import AddForceSensor, SensorOptions
from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.tasks.scenarios import Payload

HOLD_BANDWIDTH = 20.0     # rad/s: the hold's ω (Kp = ω², Kd = 2ω, through the model's M(θ))
SETTLE_TIME = 1.0         # s the arm is held before the reading (ten time constants of the hold)
IDENTIFICATION_STEP = 1e-3

_CACHE: dict = {}


def held_wrench(task, sensor_kind: str | None = None) -> np.ndarray:
    """[M; F] = [p × m g; m g] (N·m, N; world axes, at the tool frame's
    origin): the weight's wrench of the tool's load beyond the known tool,
    read at rest at the task's start in free space (module doc)."""
    scenario = task.scenario
    kind = scenario.sensor.kind if sensor_kind is None else sensor_kind
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, IDENTIFICATION_STEP)
    plant.set_name("plant")
    plant.SetUseSampledOutputPorts(False)
    unknown = dataclasses.replace(scenario, payload_estimate=None, show_surfaces=False)
    task.arm.add_to(plant)
    extras = unknown.add_geometry(plant, scene_graph)
    plant.Finalize()
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(
        GeometrySet(list(extras["tool_ids"])), GeometrySet(list(extras["surface_ids"].values()))))
    model = MakeArmPlant(task.arm, load=unknown.add_tool_load)
    n = model.num_positions()
    omega = HOLD_BANDWIDTH
    hold = builder.AddSystem(InverseDynamicsController(model, omega**2 * np.ones(n), np.zeros(n),
                                                       2.0 * omega * np.ones(n), False))
    target = builder.AddSystem(ConstantVectorSource(np.concatenate([task.q0, np.zeros(n)])))
    builder.Connect(plant.get_state_output_port(), hold.get_input_port_estimated_state())
    builder.Connect(target.get_output_port(), hold.get_input_port_desired_state())
    builder.Connect(hold.get_output_port_control(), plant.get_actuation_input_port())
    sensor = None
    if kind == "wrist":
        sensor, _ = AddForceSensor(builder, plant, extras["tool_weld"], extras["tool_body"], SPATIAL_AXES,
                                   SensorOptions(), IDENTIFICATION_STEP)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), task.q0)
    simulator.AdvanceTo(SETTLE_TIME)
    if sensor is not None:       # the tool's push on the world: at rest, the load's weight reads as −[p × m g; m g]
        return -np.asarray(sensor.GetOutputPort("wrench").Eval(sensor.GetMyContextFromRoot(context)), dtype=float)
    # Joint torques: at rest the actuation holds the true gravity; the model's holds the known tool only.
    plant_context = plant.GetMyContextFromRoot(context)
    applied = plant.get_net_actuation_output_port().Eval(plant_context)
    model_context = model.CreateDefaultContext()
    model.SetPositions(model_context, plant.GetPositions(plant_context))
    residual = applied + model.CalcGravityGeneralizedForces(model_context)
    frame = model.GetFrameByName(task.arm.end_effector)
    J = model.CalcJacobianSpatialVelocity(model_context, JacobianWrtVariable.kV, frame, np.zeros(3),
                                          model.world_frame(), model.world_frame())
    return np.linalg.lstsq(J.T, -residual, rcond=None)[0]


def payload_from_wrench(wrench: np.ndarray, gravity: np.ndarray, R_WE: np.ndarray) -> Payload:
    """m̂ = F·g/|g|², p̂ = (F × M)/|F|² in the tool frame E (module doc)."""
    moment, force = np.asarray(wrench[:3], dtype=float), np.asarray(wrench[3:], dtype=float)
    g = np.asarray(gravity, dtype=float)
    mass = max(float(force @ g / (g @ g)), 0.0) if g @ g > 0 else 0.0
    f2 = float(force @ force)
    p_W = np.cross(force, moment) / f2 if f2 > 1e-12 else np.zeros(3)
    return Payload(mass, tuple(np.asarray(R_WE, dtype=float).T @ p_W))


def identify_payload(task) -> Payload:
    """The controller's estimate of what the task's tool carries beyond the
    known tool (module doc); cached per arm, start, tool, sensor and payload."""
    scenario = task.scenario
    key = (task.arm, tuple(np.round(task.q0, 12)), repr(scenario.tool), scenario.sensor.kind, scenario.payload)
    if key not in _CACHE:
        wrench = held_wrench(task)
        model = MakeArmPlant(task.arm)
        context = model.CreateDefaultContext()
        model.SetPositions(context, task.q0)
        R_WE = model.GetFrameByName(task.arm.end_effector).CalcPoseInWorld(context).rotation().matrix()
        gravity = np.asarray(model.gravity_field().gravity_vector(), dtype=float)
        _CACHE[key] = payload_from_wrench(wrench, gravity, R_WE)
    return _CACHE[key]


def with_identified_payload(task):
    """``task`` with its scenario's ``payload_estimate`` identified, where
    the world puts a payload on its tool; else ``task`` itself."""
    if task.scenario.payload is None:
        return task
    estimate = identify_payload(task)
    return dataclasses.replace(task, scenario=dataclasses.replace(task.scenario, payload_estimate=estimate))

