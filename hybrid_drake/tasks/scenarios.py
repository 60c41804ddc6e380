"""Contact scenarios: compliant surfaces and a rigid spherical tool tip.

A scenario adds, to a robot's ``MultibodyPlant``, half-space surfaces (a wall
of any pose and normal, a table, an inclined surface), a spherical tool — its
own body, welded to the end-effector frame — and a wrist force/torque sensor
on that weld (``hybrid_drake.blocks.sensing``) that feeds the controller's
``measured_force`` — or, with the fused engine and a joint-torque sensor,
the plant's generalized contact forces that the controller's tick senses
from itself (``ContactScenario.tick_sensing``,
``hybrid_drake.engines.tick_sensing``).  The same description builds both
plants: discrete for simulation and its analysis, continuous for the
continuous analysis.

Contact is chosen by name (``ContactSettings``, ``CONTACT_SETTINGS``): point
contact or hydroelastic (compliant half-space, rigid sphere meshed at a
resolution), under the discrete solvers TAMSI, SAP or lagged.  Point contact
gets the stiffness of the hydroelastic law at the task's force, so every
setting models the same wall.  Only hydroelastic contact converts to
AutoDiffXd in a continuous plant.

Materials come from ``models/contact_environment.sdf`` and can be overridden
by name (``hydroelastic_modulus``, ``slab_thickness``,
``hunt_crossley_dissipation``, ``relaxation_time``, ``friction``).

The contact law of this pair, for a sphere of radius r pressed d into a
half-space of modulus E and slab thickness h (pressure E·depth/h integrated
over the cap): F(d) = π E d² (r − d/3) / h, and its stiffness
k(d) = dF/dd = π E d (2r − d) / h.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.geometry import (AddCompliantHydroelasticPropertiesForHalfSpace, AddContactMaterial,
                              AddRigidHydroelasticProperties, Box, CollisionFilterDeclaration, GeometrySet,
                              HalfSpace, ProximityProperties, Sphere)
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (CalcContactFrictionFromSurfaceProperties, ContactModel, ContactResults,
                                     CoulombFriction, DiscreteContactApproximation, MultibodyPlant)
from pydrake.multibody.tree import FixedOffsetFrame, SpatialInertia
from pydrake.systems.framework import LeafSystem
from pydrake.common import RandomDistribution
from pydrake.systems.primitives import LinearSystem, Multiplexer, RandomSource
from pydrake.systems.sensors import Accelerometer

from hybrid_drake.models import collision_geometries, resolve_url
from hybrid_drake.blocks.kinematics import task_axis_indices
from hybrid_drake.blocks.sensing import AddForceSensor, AddJointTorqueSensor, AddSensorDelay, SensorOptions
from hybrid_drake.engines import kernel
from hybrid_drake.engines.tick_sensing import TickSensing

MATERIALS_URL = "package://hybrid_drake/contact_environment.sdf"
_DRAKE = "{http://drake.mit.edu}"


def _positive(name, value, allow_zero=False):
    value = float(value)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {value}")
    return value


def _read_properties(url: str, collision: str) -> dict:
    root = ElementTree.parse(resolve_url(url)).getroot()
    for element in root.iter("collision"):
        if element.get("name") == collision:
            properties = element.find(f"{_DRAKE}proximity_properties")
            return {child.tag.replace(_DRAKE, ""): (child.text or "").strip() for child in properties}
    raise ValueError(f"no collision named {collision!r} in {url}")


@dataclass(frozen=True)
class ContactMaterial:
    """A compliant surface's material.  Units: Pa, m, s/m, s, and the Coulomb
    coefficient (static = dynamic)."""

    hydroelastic_modulus: float
    slab_thickness: float
    hunt_crossley_dissipation: float
    relaxation_time: float
    friction: float

    def __post_init__(self):
        _positive("hydroelastic modulus", self.hydroelastic_modulus)
        _positive("slab thickness", self.slab_thickness)
        _positive("Hunt-Crossley dissipation", self.hunt_crossley_dissipation, allow_zero=True)
        _positive("relaxation time", self.relaxation_time, allow_zero=True)
        _positive("friction coefficient", self.friction, allow_zero=True)

    @classmethod
    def from_model(cls, url: str = MATERIALS_URL, collision: str = "surface") -> "ContactMaterial":
        """The material of the collision named ``collision`` in an SDFormat file."""
        p = _read_properties(url, collision)
        return cls(float(p["hydroelastic_modulus"]), float(p["hydroelastic_slab_thickness"]),
                   float(p["hunt_crossley_dissipation"]), float(p["relaxation_time"]), float(p["mu_dynamic"]))

    def replace(self, **overrides) -> "ContactMaterial":
        """A copy with the named fields replaced (None leaves a field as is)."""
        return dataclasses.replace(self, **{k: v for k, v in overrides.items() if v is not None})


def sphere_contact_force(depth, material: ContactMaterial, radius: float):
    """F(d) = π E d² (r − d/3)/h: normal force of a rigid sphere pressed d
    into the compliant half-space (valid for 0 ≤ d ≤ r)."""
    d = np.maximum(depth, 0.0)
    return math.pi * material.hydroelastic_modulus * d**2 * (radius - d / 3) / material.slab_thickness


def sphere_contact_stiffness(depth, material: ContactMaterial, radius: float):
    """k(d) = dF/dd = π E d (2r − d)/h."""
    d = np.maximum(depth, 0.0)
    return math.pi * material.hydroelastic_modulus * d * (2 * radius - d) / material.slab_thickness


def sphere_penetration(force: float, material: ContactMaterial, radius: float) -> float:
    """The depth d at which F(d) = force (bisection on the monotone F)."""
    low, high = 0.0, radius
    if sphere_contact_force(high, material, radius) < force:
        raise ValueError(f"{force} N presses the tool tip deeper than its radius; stiffen the surface")
    for _ in range(100):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if sphere_contact_force(middle, material, radius) < force else (low, middle)
    return 0.5 * (low + high)


def modulus_for_stiffness(stiffness: float, force: float, material: ContactMaterial, radius: float) -> float:
    """The hydroelastic modulus E at which the contact stiffness at ``force``
    equals ``stiffness`` (N/m): k/F = d(2r − d)/(d²(r − d/3)) fixes d, then E."""
    _positive("stiffness", stiffness)
    _positive("force", force)
    ratio = stiffness / force

    def g(d):
        return d * (2 * radius - d) / (d**2 * (radius - d / 3)) - ratio

    low, high = 1e-12, radius
    if g(high) > 0:
        raise ValueError(f"a stiffness of {stiffness} N/m at {force} N needs a penetration deeper than the tool tip")
    for _ in range(200):
        middle = math.sqrt(low * high)
        low, high = (middle, high) if g(middle) > 0 else (low, middle)
    d = math.sqrt(low * high)
    unit = dataclasses.replace(material, hydroelastic_modulus=1.0)
    return force / sphere_contact_force(d, unit, radius)


def _default_surface_material() -> ContactMaterial:
    return ContactMaterial.from_model()


@dataclass
class Surface:
    """A compliant half-space.  ``point`` lies on its boundary, ``normal``
    points out of the solid (towards the robot); world frame, metres."""

    name: str
    point: Sequence[float]
    normal: Sequence[float]
    material: ContactMaterial = field(default_factory=_default_surface_material)

    def __post_init__(self):
        self.point = np.asarray(self.point, dtype=float).reshape(3)
        normal = np.asarray(self.normal, dtype=float).reshape(3)
        if not np.all(np.isfinite(self.point)) or not np.all(np.isfinite(normal)) or np.linalg.norm(normal) == 0:
            raise ValueError(f"surface {self.name!r} needs a finite point and a non-zero normal")
        self.normal = normal / np.linalg.norm(normal)

    @property
    def pose(self) -> RigidTransform:
        """X_WH: the half-space frame, its z axis the outward normal."""
        return HalfSpace.MakePose(self.normal, self.point)

    @property
    def inward_normal(self) -> np.ndarray:
        """The direction in which the tool presses on the surface."""
        return -self.normal


def Wall(point, normal, name: str = "wall", **material) -> Surface:
    """A wall through ``point`` whose outward normal is ``normal`` (any pose)."""
    return Surface(name, point, normal, _default_surface_material().replace(**material))


def Table(height: float, name: str = "table", **material) -> Surface:
    """A horizontal table top at z = ``height``."""
    return Surface(name, (0.0, 0.0, height), (0.0, 0.0, 1.0), _default_surface_material().replace(**material))


def InclinedSurface(point, angle_deg: float, axis: str = "y", name: str = "incline", **material) -> Surface:
    """A table top through ``point`` tilted by ``angle_deg`` about the world
    ``axis`` (x or y)."""
    a = math.radians(angle_deg)
    normal = {"y": (math.sin(a), 0.0, math.cos(a)), "x": (0.0, -math.sin(a), math.cos(a))}[axis]
    return Surface(name, point, normal, _default_surface_material().replace(**material))


def _default_tool_properties() -> dict:
    return _read_properties(MATERIALS_URL, "tool_tip")


@dataclass
class ToolTip:
    """The rigid sphere on the end effector, centred on frame ``frame`` (its
    mesh resolution is part of the ``ContactSettings``)."""

    radius: float = 0.02
    friction: float = field(default_factory=lambda: float(_default_tool_properties()["mu_dynamic"]))
    frame: str = "end_effector"

    def __post_init__(self):
        _positive("tool tip radius", self.radius)
        _positive("tool friction", self.friction, allow_zero=True)


@dataclass(frozen=True)
class ContactSettings:
    """How the plant computes contact.  model: ``point`` or ``hydroelastic``;
    solver: the discrete plant's contact approximation (``tamsi``, ``sap``,
    ``lagged``); mesh: the tool sphere's resolution hint (m, hydroelastic)."""

    model: str = "point"
    solver: str = "tamsi"
    mesh: float = 0.005

    def __post_init__(self):
        if self.model not in ("point", "hydroelastic"):
            raise ValueError(f"unknown contact model {self.model!r}; choose point or hydroelastic")
        if self.solver not in _SOLVERS:
            raise ValueError(f"unknown contact solver {self.solver!r}; choose one of {', '.join(_SOLVERS)}")
        _positive("mesh resolution", self.mesh)

    @property
    def name(self) -> str:
        mesh = f"-{self.mesh * 1e3:g}mm" if self.model == "hydroelastic" else ""
        return f"{self.model}-{self.solver}{mesh}"


_SOLVERS = {"tamsi": DiscreteContactApproximation.kTamsi, "sap": DiscreteContactApproximation.kSap,
            "lagged": DiscreteContactApproximation.kLagged}


def parse_contact(name: str) -> ContactSettings:
    """``point-tamsi``, ``hydroelastic-sap-5mm``, ...: model-solver[-mesh]."""
    parts = str(name).split("-")
    try:
        if parts[0] == "point" and len(parts) == 2:
            return ContactSettings("point", parts[1])
        if parts[0] == "hydroelastic" and len(parts) == 3 and parts[2].endswith("mm"):
            return ContactSettings("hydroelastic", parts[1], float(parts[2][:-2]) * 1e-3)
    except ValueError as error:
        raise ValueError(f"contact {name!r}: {error}") from None
    raise ValueError(f"unknown contact {name!r}; use point-SOLVER or hydroelastic-SOLVER-MESHmm "
                     f"(solvers {', '.join(_SOLVERS)}), e.g. {DEFAULT_CONTACT}")


def check_contact_time_step(contact: ContactSettings, time_step: float) -> None:
    """Point contact needs a discrete plant: in a continuous one it does not
    convert to AutoDiffXd (ValueError, one line)."""
    if time_step == 0 and contact.model == "point":
        raise ValueError("a continuous plant (time step 0) needs hydroelastic contact: point contact "
                         "does not convert to AutoDiffXd there; choose a hydroelastic --contact")


# Chosen by the convergence study (benchmarks/contact_convergence.py, README).
DEFAULT_CONTACT = "point-tamsi"

def surface_contact_force(contact_results, tool_ids, surface_ids) -> np.ndarray:
    """The net force (N, world) the tool exerts on the surfaces, from
    Drake's ``ContactResults`` (the plant's ``contact_results`` output): the
    sum, over every point pair and hydroelastic surface between a geometry
    of ``tool_ids`` and one of ``surface_ids``, of the contact force on the
    surface's side.  Point pairs report f_Bc_W on the body of geometry B;
    hydroelastic surfaces F_Ac_W on the body of geometry M (Drake's
    ``PointPairContactInfo``, ``HydroelasticContactInfo``)."""
    tools = tool_ids if isinstance(tool_ids, frozenset) else frozenset(tool_ids)
    surfaces = surface_ids if isinstance(surface_ids, frozenset) else frozenset(surface_ids)
    total = np.zeros(3)
    # Each accessor copies its object into Python (~1 µs, in the 1 kHz loop): read each once.
    for i in range(contact_results.num_point_pair_contacts()):
        info = contact_results.point_pair_contact_info(i)
        pair = info.point_pair()
        id_A, id_B = pair.id_A, pair.id_B
        if id_A in tools and id_B in surfaces:
            total += info.contact_force()                # on B, the surface
        elif id_B in tools and id_A in surfaces:
            total -= info.contact_force()                # on B, the tool
    for i in range(contact_results.num_hydroelastic_contacts()):
        info = contact_results.hydroelastic_contact_info(i)
        surface = info.contact_surface()
        id_M, id_N = surface.id_M(), surface.id_N()
        if id_M in surfaces and id_N in tools:
            total += info.F_Ac_W().translational()       # on M's body, the surface
        elif id_M in tools and id_N in surfaces:
            total -= info.F_Ac_W().translational()       # on M's body, the tool
    return total


class SurfaceContactForce(LeafSystem):
    """The true contact force, for the figures of merit: the force (N,
    world) the tool exerts on the surfaces (``surface_contact_force``),
    from the plant's contact results.  Outside the controller's loop (it
    reads no sensor, and the controller never reads it); double only.

    .. pydrake_system::

        name: SurfaceContactForce
        input_ports:
        - contact_results
        output_ports:
        - surface_force
    """

    def __init__(self, tool_ids, surface_ids):
        super().__init__()
        self.tool_ids, self.surface_ids = tuple(tool_ids), tuple(surface_ids)
        self._tools, self._surfaces = frozenset(self.tool_ids), frozenset(self.surface_ids)
        self._results = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self.DeclareVectorOutputPort("surface_force", 3, self._calc)

    def _calc(self, context, output):
        output.SetFromVector(surface_contact_force(self._results.Eval(context), self._tools, self._surfaces))


TOOL_MASS = 0.05        # kg: the spherical tool's own body, beyond the F/T sensor


@dataclass(frozen=True)
class ToolLoad:
    """``load(plant)`` welds the tool's mass (TOOL_MASS, a solid sphere of
    ``radius`` m) to ``frame`` of a plant not yet finalized, and the payload
    the controller identified (``payload``: its estimate), if any.  A plain
    value, so the loaded arm plant is parsed once per process and reused
    (``MakeArmPlant``'s cache)."""

    frame: str
    radius: float
    payload: "Payload | None" = None

    def __call__(self, plant) -> None:
        frame = plant.GetFrameByName(self.frame)
        body = plant.AddRigidBody("tool_load", frame.body().model_instance(),
                                  SpatialInertia.SolidSphereWithMass(TOOL_MASS, self.radius))
        plant.WeldFrames(frame, body.body_frame())
        if self.payload is not None:
            self.payload.add_to(plant, frame, "payload_load")


PAYLOAD_RADIUS = 0.02    # m: a payload is a small solid sphere (its rotational inertia is not identified)


@dataclass(frozen=True)
class Payload:
    """A mass fixed to the tool: ``mass`` (kg) with its centre of mass at
    ``offset`` (m, in the tool's frame, the end-effector frame).  The world's
    (``ContactScenario.payload``, which the controller is not told of) or the
    controller's estimate of it (``payload_estimate``, ``identification``)."""

    mass: float
    offset: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if not (math.isfinite(self.mass) and self.mass >= 0):
            raise ValueError(f"a payload's mass must be >= 0 kg, got {self.mass:g}")
        offset = tuple(float(x) for x in self.offset)
        if len(offset) != 3 or not all(math.isfinite(x) for x in offset):
            raise ValueError(f"a payload's offset is three finite numbers (m), got {self.offset}")
        object.__setattr__(self, "offset", offset)

    def add_to(self, plant, frame, name: str = "payload"):
        """Welds the payload, as a body ``name`` (a solid sphere of
        PAYLOAD_RADIUS), to ``frame`` of the unfinalized ``plant``."""
        body = plant.AddRigidBody(name, frame.body().model_instance(),
                                  SpatialInertia.SolidSphereWithMass(self.mass, PAYLOAD_RADIUS))
        plant.WeldFrames(frame, body.body_frame(), RigidTransform(np.asarray(self.offset)))
        return body

    def describe(self) -> dict:
        return {"mass": self.mass, "offset": list(self.offset)}


def parse_payload(text: str) -> Payload:
    """``KG`` or ``KG@X,Y,Z`` (kg; m in the tool frame): a ``Payload``;
    ValueError, one line, for anything else."""
    mass, at, offset = str(text).partition("@")
    try:
        values = [float(v) for v in offset.split(",")] if at else [0.0, 0.0, 0.0]
        if len(values) != 3:
            raise ValueError
        return Payload(float(mass), tuple(values))
    except ValueError as error:
        detail = str(error) if str(error).startswith("a payload") else "give KG or KG@X,Y,Z (kg; m, tool frame)"
        raise ValueError(f"--payload {text}: {detail}") from None
SURFACE_PATCH = 0.5     # m: the side of the square drawn for a surface (its half-space is unbounded)


@dataclass
class ContactScenario:
    """Surfaces, a tool and a force sensor, added to a closed loop by
    ``BuildClosedLoop(..., environment=scenario)``.

    ``sensor_period``: None samples the sensor at the plant's time step
    (continuous in a continuous plant).  ``point_stiffness`` (N/m) is the
    surfaces' stiffness under point contact.  ``movable_surfaces``: each
    surface hangs on its own body, welded to a ``FixedOffsetFrame`` of the
    world whose pose is a context parameter (``place_surface``), so one
    diagram (and its AutoDiffXd conversion) serves every placement of the
    wall; otherwise surfaces are anchored to the world as registered (SceneGraph
    keeps an anchored geometry's world pose fixed, even through a context's
    ``ChangeShape``).  ``payload``: a mass fixed to the tool in the plant
    that the controller is not told of; ``payload_estimate``: the
    controller's estimate of it (``hybrid_drake.tasks.identification``),
    in the controller's model of the arm and in the wrist sensor's tare."""

    surfaces: list = field(default_factory=list)
    tool: ToolTip = field(default_factory=ToolTip)
    sensor: SensorOptions = field(default_factory=SensorOptions)
    sensor_period: float | None = None
    show_surfaces: bool = True
    contact: ContactSettings = field(default_factory=lambda: parse_contact(DEFAULT_CONTACT))
    point_stiffness: float = 1e4
    movable_surfaces: bool = False
    payload: Payload | None = None             # on the tool, in the plant only: the controller is not told
    payload_estimate: Payload | None = None    # what the controller identified (its model and its tare)
    sensing_in_tick: bool | None = None        # the fused engine senses inside its tick (None: where it pays)

    def friction(self, surface: int = 0) -> float:
        """μ of the tool on surface ``surface`` as the plant computes it: Drake
        combines the two materials' coefficients as 2 μ_s μ_t / (μ_s + μ_t)
        (``CalcContactFrictionFromSurfaceProperties``), so a frictionless wall
        or tool makes the pair frictionless."""
        wall = self.surfaces[surface].material.friction
        pair = CalcContactFrictionFromSurfaceProperties(CoulombFriction(wall, wall),
                                                        CoulombFriction(self.tool.friction, self.tool.friction))
        return float(pair.dynamic_friction())

    def penetration(self, force: float, surface: int = 0) -> float:
        """The tool's depth (m) in surface ``surface`` when it presses
        ``force`` N on it at rest: f/k under point contact (``point_stiffness``),
        the depth d with F(d) = force under hydroelastic contact."""
        if self.contact.model == "point":
            return float(force) / self.point_stiffness
        return sphere_penetration(force, self.surfaces[surface].material, self.tool.radius)

    def stiffness(self, force: float, surface: int = 0) -> float:
        """The contact stiffness (N/m) at ``force`` N: ``point_stiffness``
        under point contact, k(d) = π E d (2r − d)/h at the depth of
        ``penetration`` under hydroelastic contact."""
        if self.contact.model == "point":
            return float(self.point_stiffness)
        material = self.surfaces[surface].material
        return float(sphere_contact_stiffness(self.penetration(force, surface), material, self.tool.radius))

    def describe(self, force: float) -> dict:
        """The wall the plant simulates, for headers and JSON: the contact
        setting's name, the pair's μ, the stiffness (N/m) and the penetration
        (m) at ``force`` N, on the first surface; with a payload on the tool,
        ``payload``: the true one, the controller's estimate and its errors
        (kg, m)."""
        wall = {"contact": self.contact.name, "friction": self.friction(),
                "stiffness_at_force": self.stiffness(force), "penetration_at_force": self.penetration(force)}
        if self.payload is not None:    # the world's payload, the controller's estimate and its error
            true, estimate = self.payload, self.payload_estimate
            wall["payload"] = {"true": true.describe(), "estimate": None if estimate is None else estimate.describe()}
            if estimate is not None:
                wall["payload"].update(mass_error=estimate.mass - true.mass, offset_error=float(
                    np.linalg.norm(np.subtract(estimate.offset, true.offset))))
        return wall

    def add_geometry(self, plant, scene_graph) -> dict:
        """Registers the surfaces and the tool on ``plant`` (not finalized;
        the arm already parsed into it).  Only the tool touches the
        surfaces: the arm's own collision geometries are filtered against
        the surfaces (half-spaces, unbounded: the arm's base and lower links
        would sit inside any table or wall placed at the tool), against the
        tool and among themselves (a published arm's links, and the links
        welded beside them — a head, a gripper — often overlap at rest, and
        a contact task's arm touches nothing but through its tool).  The
        analysis converts this very plant, so the filter is one.  Returns the
        ids and handles ``add_systems`` and the analysis use, among them
        ``arm_geometry_ids``."""
        point = self.contact.model == "point"
        arm_geometries = collision_geometries(plant)
        check_contact_time_step(self.contact, plant.time_step())
        if plant.time_step() > 0:
            plant.set_discrete_contact_approximation(_SOLVERS[self.contact.solver])
        plant.set_contact_model(ContactModel.kPoint if point else ContactModel.kHydroelasticWithFallback)
        surface_ids, surface_frames = {}, {}
        instance = plant.AddModelInstance("surfaces") if self.movable_surfaces else None
        for surface in self.surfaces:
            m = surface.material
            properties = ProximityProperties()
            if not point:
                AddCompliantHydroelasticPropertiesForHalfSpace(m.slab_thickness, m.hydroelastic_modulus, properties)
            AddContactMaterial(dissipation=m.hunt_crossley_dissipation,
                               point_stiffness=2.0 * self.point_stiffness if point else None,
                               friction=CoulombFriction(m.friction, m.friction), properties=properties)
            properties.AddProperty("material", "relaxation_time", m.relaxation_time)
            body, X_BS = plant.world_body(), surface.pose
            if self.movable_surfaces:
                frame = plant.AddFrame(FixedOffsetFrame(f"{surface.name}_placement", plant.world_frame(),
                                                        surface.pose))
                body = plant.AddRigidBody(f"{surface.name}_body", instance, SpatialInertia.SolidSphereWithMass(1.0, 0.1))
                plant.WeldFrames(frame, body.body_frame())
                surface_frames[surface.name], X_BS = frame, RigidTransform()
            surface_ids[surface.name] = plant.RegisterCollisionGeometry(body, X_BS, HalfSpace(), surface.name,
                                                                        properties)
            if self.show_surfaces:      # the patch centred at the surface's point (the tool's touch), not
                # at the origin's projection, where HalfSpace.MakePose puts the frame
                p_HP = surface.pose.inverse() @ surface.point
                plant.RegisterVisualGeometry(body, X_BS @ RigidTransform([p_HP[0], p_HP[1], -0.005]),
                                             Box(SURFACE_PATCH, SURFACE_PATCH, 0.01), f"{surface.name}_visual",
                                             np.array([0.55, 0.7, 0.55, 0.35]))
        tool = ProximityProperties()
        if not point:
            AddRigidHydroelasticProperties(self.contact.mesh, tool)
        dissipation = max((s.material.hunt_crossley_dissipation for s in self.surfaces), default=0.0)
        relaxation = max((s.material.relaxation_time for s in self.surfaces), default=0.0)
        # Point contact: Drake combines the two stiffnesses in series; the
        # surfaces carry 2k and the tool 2k, so the pair has k.
        AddContactMaterial(dissipation=dissipation, point_stiffness=2.0 * self.point_stiffness if point else None,
                           friction=CoulombFriction(self.tool.friction, self.tool.friction), properties=tool)
        tool.AddProperty("material", "relaxation_time", relaxation)
        frame = plant.GetFrameByName(self.tool.frame)
        instance = frame.body().model_instance()
        body = plant.AddRigidBody("tool", instance,
                                  SpatialInertia.SolidSphereWithMass(TOOL_MASS, self.tool.radius))
        weld = plant.WeldFrames(frame, body.body_frame())
        if self.payload is not None and self.payload.mass > 0:
            self.payload.add_to(plant, body.body_frame())
        tool_id = plant.RegisterCollisionGeometry(body, RigidTransform(), Sphere(self.tool.radius), "tool_tip", tool)
        plant.RegisterVisualGeometry(body, RigidTransform(), Sphere(self.tool.radius), "tool_tip_visual",
                                     np.array([0.2, 0.3, 0.85, 1.0]))
        if arm_geometries:     # one filter, the simulation's and the analysis' (which converts this plant)
            scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(
                GeometrySet(arm_geometries)).ExcludeBetween(
                GeometrySet(arm_geometries), GeometrySet([tool_id, *surface_ids.values()])))
        return {"surface_ids": surface_ids, "surface_frames": surface_frames, "tool_ids": (tool_id,),
                "tool_body": body, "tool_weld": weld, "arm_geometry_ids": tuple(arm_geometries)}

    @property
    def add_tool_load(self) -> ToolLoad:
        """What adds the tool's mass alone (no geometry), welded where
        ``add_geometry`` welds the tool: the load the controller's model of
        the arm carries (``MakeArmPlant(robot, load=...)``)."""
        return ToolLoad(self.tool.frame, self.tool.radius, self.payload_estimate)

    def tick_sensing(self, plant, task_size: int, end_effector: str | None = None):
        """The fused engine's sensing inside its tick for this scenario's
        sensor (``hybrid_drake.engines.tick_sensing``), or None where the
        tick does not model it and the sensor's systems stay: a continuous
        or differently sampled sensor, ``sensing_in_tick`` False, and the
        wrist sensor unless its reading −(J₆ᵀ)⁺ τ_c plus the tool's inertial
        wrench is exact — all six task rows on an arm of six or more joints
        (so J₆ = J determines the contact wrench), the tool welded to the
        controller's ``end_effector`` frame with its centre of mass there, no
        payload (nor an estimate of one in the tare).  ``sensing_in_tick``
        None chooses the wrist's tick only with the compiled kernel (as plain
        Python its inertial terms cost more than the sensor system: Panda
        table circle, plant_rtf / rtf 12.6 against 10.2), True wherever the
        tick models the sensor, False never."""
        if self.sensing_in_tick is False:
            return None
        if self.sensor.kind == "wrist" and self.sensing_in_tick is None and not kernel.COMPILED:
            return None
        period = plant.time_step() if self.sensor_period is None else float(self.sensor_period)
        tool = None
        if (self.sensor.kind == "wrist" and task_size == 6 and plant.num_velocities() >= 6 and self.payload is None
                and self.payload_estimate is None and end_effector == self.tool.frame and plant.HasBodyNamed("tool")):
            body = plant.GetBodyByName("tool")
            if not np.any(body.default_com()):
                tool = (body.default_mass(), body.default_rotational_inertia().CopyToFullMatrix3())
        return TickSensing.of(self.sensor, period, plant.time_step(), task_size, tool)

    def add_systems(self, builder, plant, scene_graph, controller, controller_system, extras) -> dict:
        period = plant.time_step() if self.sensor_period is None else float(self.sensor_period)
        task_axes = task_axis_indices(controller.task_axes)
        if controller_system.HasInputPort("generalized_contact_forces"):     # sensing inside the fused tick
            builder.Connect(plant.get_generalized_contact_forces_output_port(extras["tool_body"].model_instance()),
                            controller_system.GetInputPort("generalized_contact_forces"))
            if controller_system.HasInputPort("tool_accelerations"):        # the wrist: three C++ accelerometers
                tool, lever = extras["tool_body"], controller_system.sensing.lever
                readings = builder.AddSystem(Multiplexer([3, 3, 3]))
                readings.set_name("tool_accelerometers")
                for i, offset in enumerate(((0.0, 0.0, 0.0), (lever, 0.0, 0.0), (0.0, lever, 0.0))):
                    meter = builder.AddSystem(Accelerometer(tool, RigidTransform(np.array(offset)), np.zeros(3)))
                    meter.set_name(f"tool_accelerometer_{i}")
                    builder.Connect(plant.get_body_poses_output_port(), meter.get_body_poses_input_port())
                    builder.Connect(plant.get_body_spatial_velocities_output_port(),
                                    meter.get_body_velocities_input_port())
                    builder.Connect(plant.get_body_spatial_accelerations_output_port(),
                                    meter.get_body_accelerations_input_port())
                    builder.Connect(meter.get_measurement_output_port(), readings.get_input_port(i))
                builder.Connect(readings.get_output_port(), controller_system.GetInputPort("tool_accelerations"))
            if controller_system.HasInputPort("sensor_noise"):               # the same C++ source, seeded alike
                m = len(task_axes)
                # Drake's affine systems draw their random initial state from the
                # diagram's generator (SetRandomContext), so the systems route's
                # filter draws m normals before its noise source takes its seed:
                # a C++ system of m states that does the same (and nothing else:
                # its one update at t = 0) keeps one seed one noise by either route.
                stream = builder.AddSystem(LinearSystem(np.zeros((m, m)), np.zeros((m, 0)), np.zeros((0, m)),
                                                        np.zeros((0, 0)), 1e9))
                stream.set_name("sensor_noise_seed")
                noise = builder.AddSystem(RandomSource(RandomDistribution.kGaussian, m, period))
                noise.set_name("sensor_noise")
                builder.Connect(noise.get_output_port(), controller_system.GetInputPort("sensor_noise"))
            return {"sensing": "tick", "measured_force": controller_system.GetOutputPort("measured_force")}
        if self.sensor.kind == "joint-torque":      # the arm's joints, J from the controller
            sensor, sensor_filter = AddJointTorqueSensor(builder, plant, extras["tool_body"].model_instance(),
                                                         controller_system.GetOutputPort("jacobian"), task_axes,
                                                         self.sensor, period)
        else:
            estimate = self.payload_estimate
            sensor, sensor_filter = AddForceSensor(builder, plant, extras["tool_weld"], extras["tool_body"],
                                                   task_axes, self.sensor, period,
                                                   None if estimate is None else (estimate.mass, estimate.offset))
        reading, delay = AddSensorDelay(builder, sensor_filter.get_output_port(), self.sensor, period)
        builder.Connect(reading, controller_system.GetInputPort("measured_force"))
        return {"force_sensor": sensor, "sensor_filter": sensor_filter, "sensor_delay": delay,
                "measured_force": reading, "sensing": "systems"}

    def place_surface(self, plant, plant_context, surface: Surface) -> None:
        """Moves the movable surface of ``surface``'s name to ``surface``'s
        pose in ``plant_context`` (``plant`` of any scalar type: the
        placement is a parameter of the context)."""
        if not self.movable_surfaces:
            raise ValueError("surfaces anchored to the world do not move; build with movable_surfaces=True")
        pose = surface.pose
        if not isinstance(plant, MultibodyPlant):
            pose = pose.cast[AutoDiffXd]()
        plant.GetFrameByName(f"{surface.name}_placement").SetPoseInParentFrame(plant_context, pose)

    def remove_surface(self, closed_loop, root_context, name: str) -> None:
        """Takes surface ``name`` away in ``root_context`` (the simulator's
        context; contact loss): its contact with the tool is filtered out from
        now on (until ``restore_surface``)."""
        self._filter_surface(closed_loop, root_context, name, exclude=True)

    def restore_surface(self, closed_loop, root_context, name: str) -> None:
        """Puts surface ``name`` back where it was in ``root_context``: its
        contact with the tool counts again (``remove_surface`` undone)."""
        self._filter_surface(closed_loop, root_context, name, exclude=False)

    def _filter_surface(self, closed_loop, root_context, name: str, exclude: bool) -> None:
        ids = closed_loop.extras["surface_ids"]
        if name not in ids:
            raise ValueError(f"no surface named {name!r}; the scenario has {', '.join(ids)}")
        scene_graph_context = closed_loop.scene_graph.GetMyMutableContextFromRoot(root_context)
        manager = closed_loop.scene_graph.collision_filter_manager(scene_graph_context)
        tools, surface = GeometrySet(list(closed_loop.extras["tool_ids"])), GeometrySet([ids[name]])
        declaration = CollisionFilterDeclaration()
        manager.Apply(declaration.ExcludeBetween(tools, surface) if exclude else declaration.AllowBetween(tools, surface))

