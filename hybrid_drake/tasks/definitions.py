"""Contact tasks: what each task is — surface, path, timeline, references.

* ``wall-slide``: press ``force`` N normal to a wall while the tip slides
  ``slide`` m along it and back.  The two-link arm starts at θ = (0°, 75°),
  where the free-space analysis finds J⁻¹SJ unstable (θ2 ≤ 79.7°).
* ``approach``: start ``gap`` m off the wall, approach under force control,
  impact, regulate the force, then the wall is taken away (contact loss).
* ``stretch``: the wall's surface contains the base's joint axis, so sliding
  along it is radial; the tip presses ``force`` N while its reference slides
  outward to 5 mm beyond full reach, so (SJ)⁺ meets the stretched singularity
  in the position-controlled direction (start θ = (0°, 60°)); planar arms.
* ``table-circle``: press 15 N down on a table while the tool traces a
  circle of 10 cm diameter on it, orientation held (6-DOF task rows);
  ``incline-circle``: the same on a surface tilted 30° about the world y axis.

One task description serves every arm (``hybrid_drake.models.Robot``): a
surface placed through the tool at the start configuration (for a user's
arm given no start, one ``placement.place_task`` finds where the arm can do
the task; ``placement.check_task_path`` checks any task's path), a press
direction and a path on the surface, expressed in the robot's task rows
(x, y for the planar arms; [ω; v] for spatial ones).  The selection follows
the surface: S = I − n nᵀ (n its normal in the task rows), so the normal is
force controlled and every other row — tangents and orientation — position
controlled, in a constraint frame of any orientation.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.blocks.axes import SPATIAL_AXES, TRANSLATIONAL_AXES, task_axis_indices
from hybrid_drake.blocks.kinematics import forward_kinematics, inverse_kinematics
from hybrid_drake.models import ROBOTS, Robot, get_robot
from hybrid_drake.tasks.placement import Placement, SpeedDemand, arm_reach, path_speed_demand, place_task
from hybrid_drake.tasks.scenarios import (DEFAULT_CONTACT, ContactScenario, ContactSettings, Payload, ToolTip, Wall,
                                          modulus_for_stiffness, parse_contact, parse_payload,
                                          sphere_contact_stiffness, sphere_penetration)
from hybrid_drake.blocks.sensing import SensorOptions

TASKS = ("wall-slide", "approach", "stretch", "table-circle", "incline-circle")
# Each task's timeline (s): wall-slide presses for 0.5 s, slides out in 2 s,
# back in 2 s and holds 0.5 s; approach loses its wall at 2.4 s; the circles
# press for 0.5 s, go round in 4 s and hold 0.5 s.  A shorter or longer
# --duration runs less or more of the same timeline.
NOMINAL_DURATION = {"wall-slide": 5.0, "approach": 4.0, "stretch": 4.0, "table-circle": 5.0,
                    "incline-circle": 5.0}
START_DEGREES = {"wall-slide": {"two-link": (0.0, 75.0), "three-link": (-30.0, 70.0, 40.0)},
                 "approach": {"two-link": (0.0, 75.0), "three-link": (-30.0, 70.0, 40.0)},
                 "stretch": {"two-link": (0.0, 60.0), "three-link": (-20.0, 50.0, 30.0)}}
STRETCH_BEYOND_REACH = 0.005     # m

def smooth_step(s):
    """0 → 1 with zero slope at both ends (cosine), and its derivative."""
    s = np.clip(s, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * s), 0.5 * np.pi * np.sin(np.pi * s)


@dataclass
class Task:
    """A contact task: scenario, start, references and metric windows.

    Vectors are in the task rows (``Robot.task_axes``): ``normal`` the
    direction the tool presses, ``tangent`` the first sliding direction,
    ``origin`` the task coordinates at first touch (orientation rows: the
    start's rotation vector, held).  The path is a curve on the surface,
    ``path_geometry(s)`` → (offset from ``origin``, its derivative), with s
    its arc length (m), run by the timing law ``tangential_path(t)`` → (s, ṡ).
    """

    name: str
    robot: str
    scenario: ContactScenario
    q0: np.ndarray
    normal: np.ndarray               # unit, task rows: the direction the tool presses
    tangent: np.ndarray              # unit, task rows: the (first) sliding direction
    origin: np.ndarray               # task coordinates at first touch
    force: float
    duration: float
    tangential_path: Callable        # t -> (s, ṡ): arc length along the path
    force_profile: Callable          # t -> f_d magnitude
    steady_window: tuple
    tracking_window: tuple
    events: list = field(default_factory=list)     # (time, name, callable(simulation))
    slide: float = 0.0               # the path's length (m)
    standoff: float = 0.0            # how far off the wall the task starts (m): approach's gap
    arm: Robot | None = None
    path_geometry: Callable | None = None    # s -> (offset, d offset/ds); None: the straight line s·tangent
    checked_length: float | None = None      # how much of the path check_task_path covers (m); None: all of it
    placement: Placement | None = None       # how make_task placed a user's arm's task (module placement)
    timeline: float | None = None            # T (s): the timeline the path and force run on; None: duration
    speed_demand: SpeedDemand | None = None  # the path's joint speed demand at T (placement.timeline_scale)
    timeline_note: str = ""                  # one line when T was stretched for the joints' velocity limits
    phases: tuple = (0.0,)                   # when each phase of the timeline starts (s): press, slide, hold, ...

    def __post_init__(self):
        self.arm = get_robot(self.robot) if self.arm is None else self.arm

    @property
    def duration_of_timeline(self) -> float:
        """T (s): the whole timeline (``duration`` runs part of it, or beyond)."""
        return self.duration if self.timeline is None else self.timeline

    @property
    def selection(self) -> np.ndarray:
        """S = I − n nᵀ: force along the surface normal, position in every
        other task row (the tangents and any orientation rows)."""
        return np.eye(self.normal.size) - np.outer(self.normal, self.normal)

    def path_offset(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        if self.path_geometry is None:
            return s * self.tangent, self.tangent
        return self.path_geometry(s)

    def desired_position(self, t):
        s, s_dot = self.tangential_path(t)
        offset, slope = self.path_offset(s)
        return self.origin + offset, s_dot * slope

    def desired_force(self, t):
        return self.force_profile(t) * self.normal

    def touching_at(self, q, plant, frame: str) -> "Task":
        """This task with its wall moved so that the tool touches it at joint
        angles q: the same normal, tangent, force and timeline; the origin
        the tip at q, the wall one tool radius beyond it, the start q (or,
        with a standoff, as far off the wall as the task starts).  For
        wall-slide and approach, the task ``make_task`` builds from q."""
        q = np.asarray(q, dtype=float)
        axes = self.arm.task_axes
        origin = forward_kinematics(plant, q, frame, axes)
        start = q if self.standoff == 0 else inverse_kinematics(plant, [origin - self.standoff * self.normal], q,
                                                                frame, axes)[0]
        wall, *others = self.scenario.surfaces
        point = forward_kinematics(plant, q, frame, TRANSLATIONAL_AXES) + self.scenario.tool.radius * wall.inward_normal
        scenario = dataclasses.replace(self.scenario, surfaces=[dataclasses.replace(wall, point=point), *others])
        return dataclasses.replace(self, scenario=scenario, q0=start, origin=origin)


def _check_task_arguments(force, stiffness, duration):
    if not (math.isfinite(force) and force > 0):
        raise ValueError(f"--force must be > 0 N, got {force}")
    if stiffness is not None and not (math.isfinite(stiffness) and stiffness > 0):
        raise ValueError(f"--stiffness must be > 0 N/m, got {stiffness}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"--duration must be > 0 s, got {duration}")


def _wall_scenario(tip, press, force, stiffness, tool, sensor, friction, contact, show=True):
    """A compliant surface the tool (centred at ``tip``, world, m) just
    touches, pressed along the unit world direction ``press``."""
    point = tip + tool.radius * press        # the sphere just touches the surface
    wall = Wall(point, -press, friction=friction)
    if stiffness is not None:
        wall = Wall(point, -press, friction=friction,
                    hydroelastic_modulus=modulus_for_stiffness(stiffness, force, wall.material, tool.radius))
    # Point contact gets the hydroelastic law's stiffness at f_d: the same wall.
    k = sphere_contact_stiffness(sphere_penetration(force, wall.material, tool.radius), wall.material, tool.radius)
    return ContactScenario([wall], tool, sensor or SensorOptions(), show_surfaces=show, contact=contact,
                           point_stiffness=float(k))


def _stretch_wall(tip, tool_radius):
    """Press direction n and tangent t of a wall through the base's axis (the
    origin) with the tool centre at ``tip`` one radius off it, t outward."""
    distance = float(np.linalg.norm(tip))
    alpha = math.atan2(tip[1], tip[0])
    beta = alpha - math.acos(tool_radius / distance)          # angle of the wall's outward normal
    normal = -np.array([math.cos(beta), math.sin(beta), 0.0])
    tangent = np.array([-normal[1], normal[0], 0.0])
    return normal, (tangent if tangent[:2] @ tip[:2] > 0 else -tangent)


def task_vector(robot: Robot, world_direction, what: str = "") -> np.ndarray:
    """A world translation direction in ``robot``'s task rows (zero in the
    rotational rows); ValueError if the rows cannot represent it."""
    axes = task_axis_indices(robot.task_axes)
    v = np.array([world_direction[a - 3] if a >= 3 else 0.0 for a in axes])
    if abs(np.linalg.norm(v) - np.linalg.norm(world_direction)) > 1e-9:
        raise ValueError(f"{what or 'this task'} needs task rows along {np.round(world_direction, 3).tolist()}; "
                         f"robot {robot.name}'s task rows are {', '.join(SPATIAL_AXES[a] for a in axes)}")
    return v


def world_direction(robot: Robot, task_direction) -> np.ndarray:
    """The world translation (3) of a vector in ``robot``'s task rows: its
    translational rows (x, y, z) in place, its rotational rows left out;
    ``task_vector``'s inverse."""
    world = np.zeros(3)
    for value, axis in zip(np.asarray(task_direction, dtype=float), task_axis_indices(robot.task_axes)):
        if axis >= 3:
            world[axis - 3] = value
    return world


def _start(name: str, robot: Robot, start_deg, n: int) -> np.ndarray:
    if start_deg is not None:
        q = np.radians(np.asarray(start_deg, dtype=float))
    elif robot.name in START_DEGREES.get(name, {}):
        q = np.radians(START_DEGREES[name][robot.name])
    elif robot.start is not None:
        q = np.asarray(robot.start, dtype=float)
    else:
        raise ValueError(f"task {name} has no start configuration for robot {robot.name}; give --start")
    if q.size != n:
        raise ValueError(f"--start needs {n} joint angles for robot {robot.name}, got {q.size}")
    return q


def check_joint_limits(plant, q, what: str = "--start") -> None:
    """ValueError (one line) naming the first joint whose value in q (rad)
    lies outside its position limits, with its value and limits (degrees
    for revolute joints, metres for prismatic ones)."""
    from pydrake.multibody.tree import PrismaticJoint

    q = np.asarray(q, dtype=float)
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_positions() != 1:
            continue
        i = joint.position_start()
        lower, upper = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
        if lower - 1e-12 <= q[i] <= upper + 1e-12:
            continue
        if isinstance(joint, PrismaticJoint):
            value, low, high, unit = q[i], lower, upper, " m"
        else:
            value, low, high, unit = np.degrees(q[i]), np.degrees(lower), np.degrees(upper), "°"
        raise ValueError(f"{what}: joint {joint.name()!r} at {value:.4g}{unit} is outside its limits "
                         f"[{low:.4g}{unit}, {high:.4g}{unit}]")


# A task's timing laws and path shapes are small picklable values (not
# closures), so a task travels to a worker process under any start method.

@dataclass(frozen=True, eq=False)
class _Circle:
    """The circle through the origin, centre radius·t1, in the plane (t1, t2),
    by arc length: s -> (offset, d offset/ds)."""

    radius: float
    t1: np.ndarray
    t2: np.ndarray

    def __call__(self, s):
        radius, t1, t2 = self.radius, self.t1, self.t2
        a = s / radius
        return radius * ((1 - math.cos(a)) * t1 + math.sin(a) * t2), math.sin(a) * t1 + math.cos(a) * t2


@dataclass(frozen=True, eq=False)
class _Pressing:
    """f_d(t): ``force`` reached smoothly over min(0.2 s, 0.1 T)."""

    force: float
    T: float

    def __call__(self, t):
        return self.force * smooth_step(t / min(0.2, 0.1 * self.T))[0]


@dataclass(frozen=True, eq=False)
class _Constant:
    """f_d(t) = ``force``."""

    force: float

    def __call__(self, t):
        return self.force


def _still(t):
    return 0.0, 0.0


@dataclass(frozen=True, eq=False)
class _OutAndBack:
    """wall-slide's s(t): out ``slide`` m from 0.1 T to 0.5 T, back by 0.9 T."""

    slide: float
    T: float

    def __call__(self, t):
        T = self.T
        out, out_dot = smooth_step((t - 0.1 * T) / (0.4 * T))
        back, back_dot = smooth_step((t - 0.5 * T) / (0.4 * T))
        return self.slide * (out - back), self.slide * (out_dot - back_dot) / (0.4 * T)


@dataclass(frozen=True, eq=False)
class _Once:
    """s(t): 0 → ``length`` smoothly from ``begin`` T over ``span`` T (the
    circles: once round; stretch: out beyond reach)."""

    length: float
    T: float
    begin: float
    span: float

    def __call__(self, t):
        u, u_dot = smooth_step((t - self.begin * self.T) / (self.span * self.T))
        return self.length * u, self.length * u_dot / (self.span * self.T)


def _lose_wall(simulation):
    """approach's event: the wall taken away."""
    simulation.task.scenario.remove_surface(simulation.closed_loop, simulation.simulator.get_mutable_context(),
                                            simulation.task.scenario.surfaces[0].name)


def make_task(name: str, robot: str | Robot = "two-link", force: float | None = None,
              stiffness: float | None = None, duration: float | None = None, *, wall_angle_deg: float = 0.0,
              slide: float = 0.2, gap: float = 0.03, friction: float | None = None,
              sensor: SensorOptions | None = None, tool: ToolTip | None = None, start_deg=None,
              contact: str | ContactSettings = DEFAULT_CONTACT, end_effector: str | None = None,
              incline_deg: float = 30.0, circle_diameter: float = 0.10, package_paths=(), locks=(),
              payload=None) -> Task:
    """Builds task ``name`` (``TASKS``) for ``robot`` (a name, a ``Robot`` or
    a URDF/SDFormat path with ``end_effector``; ``hybrid_drake.models.get_robot``).

    force: f_d (N; default 10, 15 for the circles).  stiffness: contact
    stiffness at f_d (N/m); None keeps the material's modulus.  duration:
    how long to run (s) of the task's timeline (NOMINAL_DURATION, stretched
    when the path is too fast for the arm's joints: ``placement.path_speed_demand``,
    ``Task.timeline_note``; the default runs all of it).
    wall_angle_deg: the wall normal's angle from the world x axis in the
    horizontal plane (the constraint frame's orientation).  The surface is
    placed from the arm's own reach: through the tool at the start
    configuration (``start_deg``, else START_DEGREES, else the robot's
    start; checked against the joint limits).  For a user's arm (a model file) given no ``start_deg``, the
    task is placed where the arm can do it (``placement.place_task``: the
    default start if its path passes the check, else a start found by
    inverse kinematics; ``Task.placement`` says which), ValueError if no
    placement passes.  A given start is kept; ``placement.check_task_path``
    checks it.  contact: the contact model by name (``parse_contact``).
    package_paths: where a robot file's ``package://`` URIs resolve
    (``get_robot``); locks: a robot file's joints welded at positions
    (``get_robot``).  payload: a ``Payload`` (or ``KG[@X,Y,Z]``) fixed to
    the tool in the plant, which the controller is not told of: it
    identifies it before contact (``identification.identify_payload``) and
    uses its estimate in its model and its tare.  friction: the wall's Coulomb coefficient; None keeps
    the material's (``models/contact_environment.sdf``: 0.2), what
    ``simulate`` and ``stability`` use unless told otherwise (the pair's μ
    is Drake's combination with the tool's, ``ContactScenario.friction``).
    """
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")
    robot = get_robot(robot, end_effector, package_paths, locks)
    nominal = NOMINAL_DURATION[name]
    given_duration = duration
    duration = nominal if duration is None else duration
    force = (15.0 if name.endswith("circle") else 10.0) if force is None else force
    _check_task_arguments(force, stiffness, duration)
    tool = tool or ToolTip()
    tool = dataclasses.replace(tool, frame=robot.end_effector)
    if name.endswith("circle") and robot.is_planar:
        raise ValueError(f"task {name} presses down on a surface: it needs an arm whose task rows include z; "
                         f"robot {robot.name}'s are {', '.join(robot.task_axes)}")
    plant = MakeArmPlant(robot)
    contact = contact if isinstance(contact, ContactSettings) else parse_contact(contact)
    q_given = _start(name, robot, start_deg, plant.num_positions())
    check_joint_limits(plant, q_given, "--start" if start_deg is not None else f"robot {robot.name}'s start")

    def build(q_start, scale=1.0):
        timeline = scale * nominal
        return _placed_task(name, robot, plant, q_start, force, stiffness,
                            timeline if given_duration is None else given_duration, timeline, wall_angle_deg, slide,
                            gap, friction, sensor, tool, contact, incline_deg, circle_diameter)

    task = build(q_given)
    if start_deg is None and robot.name not in ROBOTS and name != "stretch":
        key = (robot, name, wall_angle_deg, slide, gap, incline_deg, circle_diameter)
        if key not in _PLACEMENTS:
            try:
                placed, placement = place_task(task, build, plant)
                _PLACEMENTS[key] = (_touching_start(placed), placement)
            except ValueError as error:
                _PLACEMENTS[key] = error
        cached = _PLACEMENTS[key]
        if isinstance(cached, ValueError):
            raise ValueError(str(cached))
        task = dataclasses.replace(build(cached[0]), placement=cached[1])
    speed_key = (robot, name, wall_angle_deg, slide, gap, incline_deg, circle_diameter, tuple(task.q0))
    if speed_key not in _SPEED_DEMANDS:
        _SPEED_DEMANDS[speed_key] = path_speed_demand(task, plant, start=_touching_start(task))
    demand = _SPEED_DEMANDS[speed_key]
    if demand.scale > 1:
        task = dataclasses.replace(build(_touching_start(task), demand.scale),
                                   placement=task.placement, timeline_note=demand.describe(nominal))
    task = dataclasses.replace(task, speed_demand=demand)
    if isinstance(payload, (int, float)) and payload == 0:
        payload = None                          # no mass on the tool beyond the known one
    if payload is not None:
        from hybrid_drake.tasks.identification import with_identified_payload

        payload = (payload if isinstance(payload, Payload) else Payload(float(payload))
                   if isinstance(payload, (int, float)) else parse_payload(payload))
        task = with_identified_payload(dataclasses.replace(task, scenario=dataclasses.replace(task.scenario,
                                                                                              payload=payload)))
    return task


# A user's arm's placements (module placement), by robot, task and path: a
# sweep's or a map's many make_task calls search once.
_PLACEMENTS: dict = {}
_SPEED_DEMANDS: dict = {}      # and their paths' joint speed demands, by start


def _touching_start(task: Task) -> np.ndarray:
    """The configuration at which the task's tool touches its surface: q0,
    or for a task starting off the wall, the IK of its origin from q0."""
    if task.standoff == 0:
        return task.q0
    return inverse_kinematics(MakeArmPlant(task.arm), [task.origin], task.q0, task.arm.end_effector,
                              task.arm.task_axes)[0]


def _placed_task(name, robot, plant, q_start, force, stiffness, duration, nominal, wall_angle_deg, slide, gap,
                 friction, sensor, tool, contact, incline_deg, circle_diameter) -> Task:
    """The task ``name`` placed through the tool at q_start (make_task's
    arguments)."""
    tip = forward_kinematics(plant, q_start, robot.end_effector, TRANSLATIONAL_AXES)
    origin = forward_kinematics(plant, q_start, robot.end_effector, robot.task_axes)
    a = math.radians(wall_angle_deg)
    press = np.array([math.cos(a), math.sin(a), 0.0])
    along = np.array([-math.sin(a), math.cos(a), 0.0])
    across = None
    if name == "stretch":
        if not robot.is_planar:
            raise ValueError(f"task stretch is for planar arms (task rows x, y); robot {robot.name} is not")
        press, along = _stretch_wall(tip, tool.radius)
    elif name.endswith("circle"):
        tilt = math.radians(incline_deg if name == "incline-circle" else 0.0)
        press = -np.array([math.sin(tilt), 0.0, math.cos(tilt)])     # into a table tilted about y
        along, across = np.array([math.cos(tilt), 0.0, -math.sin(tilt)]), np.array([0.0, 1.0, 0.0])
    normal, tangent = task_vector(robot, press, f"task {name}"), task_vector(robot, along, f"task {name}")
    scenario = _wall_scenario(tip, press, force, stiffness, tool, sensor, friction, contact)
    T = nominal          # the task's timeline; ``duration`` only sets how long to run
    end = duration

    pressing = _Pressing(force, T)
    common = dict(arm=robot, timeline=T)
    if name == "wall-slide":
        return Task(name, robot.name, scenario, q_start, normal, tangent, origin, force, duration,
                    _OutAndBack(slide, T), pressing,
                    steady_window=(0.92 * end, end), tracking_window=(0.1 * T, min(0.9 * T, end)), slide=slide,
                    phases=(0.0, 0.1 * T, 0.5 * T, 0.9 * T), **common)

    if name.endswith("circle"):
        # Press for 0.1 T, once round the circle in 0.8 T (smooth start and stop), hold.
        radius = 0.5 * _positive_length(circle_diameter, "circle diameter")
        length = 2 * math.pi * radius
        return Task(name, robot.name, scenario, q_start, normal, tangent, origin, force, duration,
                    _Once(length, T, 0.1, 0.8), pressing, steady_window=(0.92 * end, end),
                    tracking_window=(0.1 * T, min(0.9 * T, end)),
                    slide=length, path_geometry=_Circle(radius, tangent, task_vector(robot, across)),
                    phases=(0.0, 0.1 * T, 0.9 * T), **common)

    if name == "stretch":
        # Out to 5 mm beyond full reach along the wall, in 2.5 s after the press.
        reach = arm_reach(plant, robot.end_effector)
        b = float(tip @ along)
        c = float(tip @ tip) - reach ** 2
        slide = -b + math.sqrt(b * b - c) + STRETCH_BEYOND_REACH
        return Task(name, robot.name, scenario, q_start, normal, tangent, origin, force, duration,
                    _Once(slide, T, 0.125, 0.625), pressing, steady_window=(0.8 * end, end),
                    tracking_window=(0.1 * T, min(0.75 * T, end)),
                    slide=slide, checked_length=0.0, phases=(0.0, 0.125 * T, 0.75 * T), **common)

    # approach: start `gap` off the wall, press, lose the wall at 0.6 T.
    q_off = inverse_kinematics(plant, [origin - gap * normal], q_start, robot.end_effector, robot.task_axes)[0]
    loss = 0.6 * T
    return Task(name, robot.name, scenario, q_off, normal, tangent, origin, force, duration, _still, _Constant(force),
                steady_window=(min(0.5 * T, 0.9 * end), min(loss, end)), tracking_window=(0.0, min(loss, end)),
                events=[(loss, "wall removed", _lose_wall)] if loss < end else [], standoff=gap,
                phases=(0.0, loss), **common)


def _positive_length(value, what):
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{what} must be > 0 m, got {value}")
    return float(value)
