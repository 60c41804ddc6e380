"""Contact tasks: their references, simulation, and figures of merit.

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
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Multiplexer, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from hybrid_drake.engines import check_engine
from hybrid_drake.diagrams import (CASE2_KP, CASE2_KV, BuildClosedLoop, HybridGains, MakeArmPlant,
                                   check_constraint_frame, check_scheme)
from hybrid_drake.blocks.stability_monitor import KinematicStabilityMonitor
from hybrid_drake.blocks.null_space import EffortRedistribution
from hybrid_drake.blocks.axes import SPATIAL_AXES, TRANSLATIONAL_AXES, task_axis_indices
from hybrid_drake.blocks.kinematics import (forward_kinematics, inverse_kinematics, task_jacobian, task_kinematics,
                                            task_rows)
from hybrid_drake.models import ROBOTS, Robot, get_robot
from hybrid_drake.blocks.pseudoinverse import SingularityPolicy
from hybrid_drake.blocks.selection import task_rotation
from hybrid_drake.tasks.placement import Placement, SpeedDemand, arm_reach, path_speed_demand, place_task
from hybrid_drake.tasks.scenarios import (DEFAULT_CONTACT, ContactScenario, ContactSettings, SurfaceContactForce,
                                    ToolTip, Wall, modulus_for_stiffness, parse_contact, sphere_contact_stiffness,
                                    sphere_penetration)
from hybrid_drake.blocks.sensing import SensorOptions, seed_sensor_noise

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

# Position gains: 4x An & Hollerbach's Case 2 stiffness, 2x its damping (the
# Case 2 gains track the slide to about 1.7 mm against wall friction); force
# law: feedforward, PI and active damping (kd, N·s/m), the integral clamped.
# With these gains the loop sticking at rest against the wall's regularized
# friction (μ = 0.2) is weakly unstable at s = 200 mm (|z| 1.0013, the
# friction force and the force integral oscillating at 3.4 Hz; sliding it is
# stable, 0.99086), and `stability` says so; kd = 300 N·s/m would keep both
# regimes stable (sticking 0.99917, sliding 0.99125) at the cost of the
# press's overshoot (8.3 → 13.8 %), and `hybrid-drake tune` finds certified
# gains.  They stay the paper-derived gains the figures were measured with.
TASK_GAINS = HybridGains(kp=tuple(4 * k for k in CASE2_KP), kv=tuple(2 * k for k in CASE2_KV),
                         force_kf=1.0, force_ki=20.0, force_kd=100.0, force_integral_limit=10.0,
                         force_integral_contact_fraction=0.1)
# The three-link arm: joint gains scaled to its inertias (about 2.4, 0.9 and
# 0.1 kg·m² seen from each joint stretched out), the same force law.
ROBOT_TASK_GAINS = {
    "two-link": TASK_GAINS,
    "three-link": dataclasses.replace(TASK_GAINS, kp=(1500.0, 800.0, 250.0), kv=(80.0, 40.0, 12.0)),
}


# Any other arm (the Panda, a user's): uniform joint gains Kp = k I, Kv = c I.
# They keep the paper's (SJ)⁺ provably stable on any arm: Kp G and Kv G are
# then symmetric positive semidefinite (G = (SJ)⁺SJ an orthogonal
# projector), so with the environment's stiffness JᵀS⊥K_eS⊥J the loop has
# a Lyapunov function (its energy).  Other gains need not: on the Panda
# pressing on the table (table-circle's start), per-joint kp_i = M_ii ω²,
# kv_i = 2 M_ii ω (ω = 2π · 4 Hz) gives +124 1/s (continuous; +122 at 1 ms:
# M⁻¹Kp G is far from normal when the joint inertias span 1.4 to 0.0008
# kg·m²), and a computed-torque law M(θ)(ω² θ_es + 2ω θ̇_es) +45 1/s (the
# Euclidean projector and the inertia metric disagree; the dynamically
# consistent answer is the operational-space scheme).  Uniform gains give
# −0.5 1/s.  c is bounded by what a 1 kHz loop can sample on the lightest
# direction: c h / M_min ≤ 2 (Panda: 0.0008 kg·m²), k by ω_max h ≤ 0.5 there.
UNIFORM_JOINT_DAMPING_LIMIT = 0.95          # of 2 M_min / h
UNIFORM_JOINT_FREQUENCY_LIMIT = 0.5         # of 1 / h, on the lightest joint


def task_gains(robot) -> HybridGains:
    """The tasks' gains for ``robot`` (a name, ``Robot`` or model path):
    position per joint, force per direction (``ROBOT_TASK_GAINS``, else
    uniform joint gains, see above)."""
    robot = get_robot(robot)
    if robot.name in ROBOT_TASK_GAINS:
        return ROBOT_TASK_GAINS[robot.name]
    return dataclasses.replace(TASK_GAINS, **uniform_joint_gains(robot))


def uniform_joint_gains(robot, time_step: float = 1e-3) -> dict:
    """kp, kv (scalars) for ``robot`` at its start: the largest uniform gains
    its lightest joint direction samples at ``time_step`` (see above)."""
    plant = MakeArmPlant(robot)
    context = plant.CreateDefaultContext()
    if robot.start is not None:
        plant.SetPositions(context, np.asarray(robot.start))
    lightest = float(np.linalg.eigvalsh(plant.CalcMassMatrix(context)).min())
    kv = UNIFORM_JOINT_DAMPING_LIMIT * 2 * lightest / time_step
    kp = lightest * (UNIFORM_JOINT_FREQUENCY_LIMIT / time_step) ** 2
    return {"kp": kp, "kv": kv}

# Divergence bounds: beyond these a run counts as diverged.
MAX_JOINT_SPEED = 50.0          # rad/s
MONITOR_PERIOD = 0.02           # s: how often the kinematic stability margins are logged
MAX_FORCE_FACTOR = 20.0         # times f_d (or 200 N, whichever is larger)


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


def _circle(radius, t1, t2):
    """The circle through the origin, centre radius·t1, in the plane (t1, t2),
    by arc length."""
    def geometry(s):
        a = s / radius
        return radius * ((1 - math.cos(a)) * t1 + math.sin(a) * t2), math.sin(a) * t1 + math.cos(a) * t2
    return geometry


def make_task(name: str, robot: str | Robot = "two-link", force: float | None = None,
              stiffness: float | None = None, duration: float | None = None, *, wall_angle_deg: float = 0.0,
              slide: float = 0.2, gap: float = 0.03, friction: float | None = None,
              sensor: SensorOptions | None = None, tool: ToolTip | None = None, start_deg=None,
              contact: str | ContactSettings = DEFAULT_CONTACT, end_effector: str | None = None,
              incline_deg: float = 30.0, circle_diameter: float = 0.10, package_paths=()) -> Task:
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
    (``get_robot``).  friction: the wall's Coulomb coefficient; None keeps
    the material's (``models/contact_environment.sdf``: 0.2), what
    ``simulate`` and ``stability`` use unless told otherwise (the pair's μ
    is Drake's combination with the tool's, ``ContactScenario.friction``).
    """
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")
    robot = get_robot(robot, end_effector, package_paths)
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
        _SPEED_DEMANDS[speed_key] = path_speed_demand(task, plant)
    demand = _SPEED_DEMANDS[speed_key]
    if demand.scale > 1:
        task = dataclasses.replace(build(_touching_start(task), demand.scale),
                                   placement=task.placement, timeline_note=demand.describe(nominal))
    return dataclasses.replace(task, speed_demand=demand)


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

    def pressing(t):
        return force * smooth_step(t / min(0.2, 0.1 * T))[0]

    common = dict(arm=robot, timeline=T)
    if name == "wall-slide":
        def path(t):
            out, out_dot = smooth_step((t - 0.1 * T) / (0.4 * T))
            back, back_dot = smooth_step((t - 0.5 * T) / (0.4 * T))
            return slide * (out - back), slide * (out_dot - back_dot) / (0.4 * T)

        return Task(name, robot.name, scenario, q_start, normal, tangent, origin, force, duration, path, pressing,
                    steady_window=(0.92 * end, end), tracking_window=(0.1 * T, min(0.9 * T, end)), slide=slide,
                    **common)

    if name.endswith("circle"):
        # Press for 0.1 T, once round the circle in 0.8 T (smooth start and stop), hold.
        radius = 0.5 * _positive_length(circle_diameter, "circle diameter")
        length = 2 * math.pi * radius

        def round_path(t):
            u, u_dot = smooth_step((t - 0.1 * T) / (0.8 * T))
            return length * u, length * u_dot / (0.8 * T)

        return Task(name, robot.name, scenario, q_start, normal, tangent, origin, force, duration, round_path,
                    pressing, steady_window=(0.92 * end, end), tracking_window=(0.1 * T, min(0.9 * T, end)),
                    slide=length, path_geometry=_circle(radius, tangent, task_vector(robot, across)), **common)

    if name == "stretch":
        # Out to 5 mm beyond full reach along the wall, in 2.5 s after the press.
        reach = arm_reach(plant, robot.end_effector)
        b = float(tip @ along)
        c = float(tip @ tip) - reach ** 2
        slide = -b + math.sqrt(b * b - c) + STRETCH_BEYOND_REACH

        def stretch_path(t):
            out, out_dot = smooth_step((t - 0.125 * T) / (0.625 * T))
            return slide * out, slide * out_dot / (0.625 * T)

        return Task(name, robot.name, scenario, q_start, normal, tangent, origin, force, duration, stretch_path,
                    pressing, steady_window=(0.8 * end, end), tracking_window=(0.1 * T, min(0.75 * T, end)),
                    slide=slide, checked_length=0.0, **common)

    # approach: start `gap` off the wall, press, lose the wall at 0.6 T.
    q_off = inverse_kinematics(plant, [origin - gap * normal], q_start, robot.end_effector, robot.task_axes)[0]

    def still(t):
        return 0.0, 0.0

    def constant(t):
        return force

    def lose_wall(simulation):
        simulation.task.scenario.remove_surface(simulation.closed_loop, simulation.simulator.get_mutable_context(),
                                                simulation.task.scenario.surfaces[0].name)

    loss = 0.6 * T
    return Task(name, robot.name, scenario, q_off, normal, tangent, origin, force, duration, still, constant,
                steady_window=(min(0.5 * T, 0.9 * end), min(loss, end)), tracking_window=(0.0, min(loss, end)),
                events=[(loss, "wall removed", lose_wall)] if loss < end else [], standoff=gap, **common)




def _positive_length(value, what):
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{what} must be > 0 m, got {value}")
    return float(value)


@dataclass
class TaskSimulation:
    """Handles to a task's simulation diagram (``build_task_simulation``)."""

    task: Task
    scheme: str
    diagram: object
    closed_loop: object
    simulator: Simulator
    loggers: dict
    meshcat: object = None
    true_force: object = None       # the SurfaceContactForce system (N, world, on the surfaces)

    @property
    def loop_context(self):
        return self.closed_loop.diagram.GetMyMutableContextFromRoot(self.simulator.get_mutable_context())

    def true_contact_force(self) -> np.ndarray:
        """The force (N, world) the tool exerts on the surfaces now, from
        Drake's contact results."""
        context = self.true_force.GetMyContextFromRoot(self.simulator.get_context())
        return self.true_force.get_output_port().Eval(context)


def _reference_trajectories(task: Task, joint_reference: bool, step: float = 0.005):
    """(x_d, θ_d or None, f_d) trajectories.  θ_d (Zhang–Paul's reference,
    the joint-error z_θ's) is inverse kinematics of x_d, θ̇_d = J⁺ẋ_d."""
    times = np.arange(0.0, task.duration + 2 * step, step)
    x = np.array([task.desired_position(t)[0] for t in times])
    xdot = np.array([task.desired_position(t)[1] for t in times])
    f = np.array([task.desired_force(t) for t in times])
    force = PiecewisePolynomial.FirstOrderHold(times, f.T)
    position = PiecewisePolynomial.CubicHermite(times, x.T, xdot.T)
    if not joint_reference:
        return position, None, force
    from hybrid_drake.blocks.mappings import pseudoinverse

    arm, plant = task.arm, MakeArmPlant(task.arm)
    q = inverse_kinematics(plant, x, task.q0, arm.end_effector, arm.task_axes, strict=False)   # beyond reach: nearest
    qdot = [pseudoinverse(task_jacobian(plant, qi, arm.end_effector, arm.task_axes)) @ vi for qi, vi in zip(q, xdot)]
    return position, PiecewisePolynomial.CubicHermite(times, q.T, np.array(qdot).T), force


Z_THETA_SOURCES = ("posture", "joint-error", "damping", "none")
Z_TAU_SOURCES = ("none", "effort")


def loop_options(task: Task, z_theta: str = "posture") -> dict:
    """BuildClosedLoop's null-space options for a task: the posture toward
    the start (``posture``), Section 5.3.1's z_θ = θ_e (``joint-error``,
    α = 1), the self-motion damped only (``damping``), or z_θ = 0
    (``none``); only the generalized scheme uses them."""
    if z_theta not in Z_THETA_SOURCES:
        raise ValueError(f"unknown z_theta source {z_theta!r}; choose one of {', '.join(Z_THETA_SOURCES)}")
    return {"posture": task.q0 if z_theta == "posture" else None,
            "joint_error_gain": 1.0 if z_theta == "joint-error" else None,
            "self_motion_damping": z_theta == "damping"}


def tool_frame_selection(task: Task) -> np.ndarray:
    """S_E = Rᵀ S R: the task's selection in the tool frame's axes at the
    start (R = ``task_rotation`` of R_WE(q0)), for a constraint frame that
    moves with the tool from there (``constraint_frame="end_effector"``)."""
    plant = MakeArmPlant(task.arm)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, task.q0)
    R_WE = plant.GetFrameByName(task.arm.end_effector).CalcPoseInWorld(context).rotation().matrix()
    R = task_rotation(task.arm.task_axes, R_WE)
    return R.T @ task.selection @ R


LOGGED = ("state", "measured_force", "contact_force", "actuation", "applied_actuation")


def _add_loop_logger(builder: DiagramBuilder, loop, truth, period: float, arm: Robot) -> dict:
    """One ``VectorLogSink`` every ``period`` s (every step: the overshoot
    and the contact episodes are read from 1 ms samples) of a C++
    ``Multiplexer`` of the loop's ``LOGGED`` outputs and the true force;
    returns each signal's log by name (``LogRows``), with ``task_state``
    computed from the logged state after the run (``TaskStateLog``: the same
    kinematics as the controller's output, without a Python output
    calculation per step)."""
    ports = [(name, loop.diagram.GetOutputPort(name)) for name in LOGGED if loop.diagram.HasOutputPort(name)]
    ports.append(("true_force", truth.get_output_port()))
    signals = builder.AddSystem(Multiplexer([port.size() for _, port in ports]))
    signals.set_name("logged_signals")
    for i, (_, port) in enumerate(ports):
        builder.Connect(port, signals.get_input_port(i))
    logger = LogVectorOutput(signals.get_output_port(), builder, period)
    offsets = np.cumsum([0] + [port.size() for _, port in ports])
    loggers = {name: LogRows(logger, slice(start, end)) for (name, _), start, end in zip(ports, offsets, offsets[1:])}
    loggers["task_state"] = TaskStateLog(loggers["state"], loop.controller.task_axes, arm)
    return loggers


class LogRows:
    """Rows of a ``VectorLogSink``'s log, read as a logger of their own:
    ``FindLog(context)`` gives ``sample_times()`` and ``data()`` (rows x
    samples)."""

    def __init__(self, logger, rows: slice):
        self.logger, self.rows = logger, rows

    def FindLog(self, context) -> "_Log":
        log = self.logger.FindLog(context)
        return _Log(log.sample_times(), log.data()[self.rows])


class TaskStateLog:
    """[x; ẋ] (the controller's ``task_state``: ``task_kinematics`` of the
    arm's end effector) at each sample of a logged state, computed when
    read."""

    def __init__(self, state_log: LogRows, task_axes, robot: Robot):
        self.state_log, self.robot = state_log, robot
        self.rows, self.task_size = task_rows(task_axis_indices(task_axes)), len(task_axes)

    def FindLog(self, context) -> "_Log":
        log = self.state_log.FindLog(context)
        plant = MakeArmPlant(self.robot)
        plant_context, frame = plant.CreateDefaultContext(), plant.GetFrameByName(self.robot.end_effector)
        n = plant.num_velocities()
        data = np.zeros((2 * self.task_size, log.sample_times().size))
        for i, state in enumerate(log.data().T):
            data[:, i] = task_kinematics(plant, plant_context, frame, self.rows, state, n)[0]
        return _Log(log.sample_times(), data)


@dataclass
class _Log:
    times: np.ndarray
    values: np.ndarray

    def sample_times(self) -> np.ndarray:
        return self.times

    def data(self) -> np.ndarray:
        return self.values


def build_task_simulation(task: Task, scheme: str, gains: HybridGains | None = None, time_step: float = 1e-3,
                          meshcat=None, policy: SingularityPolicy | None = None,
                          z_theta: str = "posture", z_tau: str = "none",
                          constraint_frame: str = "world", engine: str = "fused") -> TaskSimulation:
    """The task's closed loop (discrete plant, controller and sensor at
    1/time_step Hz, one discrete update per period: the loop that
    ``stability --time-step`` linearizes) with its reference sources and
    loggers.  z_theta: the generalized scheme's null-space objective
    (``loop_options``); z_tau: its null-space torque, none or ``effort``
    (``EffortRedistribution``: the task's torques redistributed by the
    joints' effort limits).  constraint_frame: ``world`` (the task's S) or
    ``end_effector`` (``tool_frame_selection``: S turns with the tool).
    engine: the controller's engine, ``fused`` (one system per tick: the
    same law as the block diagram, tested equal in tests/test_engines.py)
    or ``blocks`` (the figure's diagram, the one the analyses linearize)."""
    check_scheme(scheme)
    check_engine(engine)
    if z_tau not in Z_TAU_SOURCES:
        raise ValueError(f"unknown z_tau source {z_tau!r}; choose one of {', '.join(Z_TAU_SOURCES)}")
    if not (math.isfinite(time_step) and time_step > 0):
        raise ValueError(f"time step must be > 0 s, got {time_step}")
    options = loop_options(task, z_theta)
    gains = gains or task_gains(task.arm)
    moving = check_constraint_frame(constraint_frame) == "end_effector"
    loop = BuildClosedLoop(scheme, tool_frame_selection(task) if moving else task.selection, gains, robot=task.arm,
                           time_step=time_step, environment=task.scenario, meshcat=meshcat, policy=policy,
                           constraint_frame=constraint_frame, engine=engine, **options)
    builder = DiagramBuilder()
    builder.AddSystem(loop.diagram)
    joint_input = loop.diagram.HasInputPort("desired_joint_state")
    position, joints, force = _reference_trajectories(task, joint_input)
    for name, trajectory in (("desired_task_state", position), ("desired_joint_state", joints)):
        if loop.diagram.HasInputPort(name):
            reference = builder.AddSystem(TrajectorySource(trajectory, output_derivative_order=1))
            reference.set_name("reference" if name == loop.controller.position_reference else "joint_reference")
            builder.Connect(reference.get_output_port(), loop.diagram.GetInputPort(name))
    desired_force = builder.AddSystem(TrajectorySource(force))
    desired_force.set_name("desired_force")
    builder.Connect(desired_force.get_output_port(), loop.diagram.GetInputPort("desired_force"))
    if z_tau == "effort" and loop.diagram.HasInputPort("z_tau"):
        arm = task.arm
        source = builder.AddSystem(EffortRedistribution(MakeArmPlant(arm), arm.end_effector, arm.task_axes, gains.kv))
        source.set_name("effort_redistribution")
        builder.Connect(loop.diagram.GetOutputPort("state"), source.GetInputPort("estimated_state"))
        builder.Connect(desired_force.get_output_port(), source.GetInputPort("desired_force"))
        builder.Connect(source.get_output_port(), loop.diagram.GetInputPort("z_tau"))
    for name in loop.controller.null_space_inputs:          # z_θ from the loop's objective (or 0); z_τ = 0
        if loop.diagram.HasInputPort(name) and not (name == "z_tau" and z_tau == "effort"):
            port = loop.diagram.GetInputPort(name)
            builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(port.size()))).get_output_port(), port)
    # The truth for the figures of merit: the force on the surfaces from
    # Drake's contact results, beside (never instead of) what the controller
    # measured.
    truth = builder.AddSystem(SurfaceContactForce(loop.extras["tool_ids"], loop.extras["surface_ids"].values()))
    truth.set_name("true_contact_force")
    builder.Connect(loop.diagram.GetOutputPort("contact_results"), truth.get_input_port())
    loggers = _add_loop_logger(builder, loop, truth, time_step, task.arm)
    # Conditions I and II along the run (observed every MONITOR_PERIOD s).
    gain = options["joint_error_gain"] if loop.controller.null_space_inputs else None
    monitor = builder.AddSystem(KinematicStabilityMonitor(
        loop.controller, None if gain is None else gain * np.eye(loop.controller.num_joints)))
    monitor.set_name("kinematic_stability_monitor")
    builder.Connect(loop.diagram.GetOutputPort("jacobian"), monitor.GetInputPort("jacobian"))
    if monitor.HasInputPort("selection"):                   # a tool-fixed constraint frame's S_W
        builder.Connect(loop.diagram.GetOutputPort("selection"), monitor.GetInputPort("selection"))
    loggers["kinematic_margins"] = LogVectorOutput(monitor.get_output_port(), builder, max(MONITOR_PERIOD, time_step))
    diagram = builder.Build()
    diagram.set_name(f"{task.name}_{scheme}")
    simulator = Simulator(diagram)
    seed_sensor_noise(diagram, simulator.get_mutable_context(), task.scenario.sensor.seed)
    simulation = TaskSimulation(task, scheme, diagram, loop, simulator, loggers, meshcat, truth)
    loop.plant.SetPositions(loop.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), task.q0)
    return simulation


@dataclass
class TaskResult:
    """Series and figures of merit of one run.  Every force figure is the
    true force, from Drake's contact results (``normal_force``: the force
    on the surfaces along the task's press direction, N); what the
    controller's sensor measured (its filtered output) is
    ``measured_normal_force``, beside it.  ``contact_episodes``: each loss
    of contact after the first touch, (lost, regained or None) times (s),
    by the true force (``contact_episodes``)."""

    robot: str
    scheme: str
    task: str
    diverged: bool
    reason: str
    time: np.ndarray
    normal_force: np.ndarray
    tangential_position: np.ndarray
    desired_tangential_position: np.ndarray
    joint_angles: np.ndarray
    force: float
    force_error_steady_rel: float
    tracking_rms_m: float
    force_overshoot_rel: float
    final_joint_speed: float
    events: list
    peak_torque: np.ndarray = field(default_factory=lambda: np.zeros(0))
    peak_joint_speed: float = float("nan")
    contact_lost: float | None = None           # first loss after contact was made (s)
    contact_regained: bool = False              # whether that first loss was regained
    margin_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kinematic_margins: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))   # Conditions I, I⊥, II
    effort_ratio: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))     # |τ_i(t)|/τ_max,i, time x joint
    peak_applied_torque: np.ndarray = field(default_factory=lambda: np.zeros(0))   # the plant's, N·m (N)
    velocity_ratio: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))   # |θ̇_i(t)|/θ̇_max,i, time x joint
    joint_names: tuple = ()
    effort_limits: np.ndarray = field(default_factory=lambda: np.zeros(0))        # τ_max,i (inf: none)
    velocity_limits: np.ndarray = field(default_factory=lambda: np.zeros(0))      # θ̇_max,i (inf: none)
    surface: dict = field(default_factory=dict)     # the wall simulated: ContactScenario.describe at f_d
    measured_normal_force: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the sensor's, N
    measured_force_error_steady_rel: float = float("nan")
    touched: bool = True
    contact_episodes: list = field(default_factory=list)   # [(lost, regained or None)], s
    # The tool's path in the surface's plane (m): along the tangent and along
    # n × t (time x 2; the second column zero for a planar arm's line), the
    # desired one, and the in-surface distance between them (``tracking_rms_m``'s).
    surface_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    desired_surface_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    path_error: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def ends_in_contact(self) -> bool:
        """Touched, and every loss regained."""
        return self.touched and all(regained is not None for _, regained in self.contact_episodes)

    @property
    def contact_note(self) -> str:
        """'never touched', 'ends out of contact', the episodes, or ''."""
        if not self.touched:
            return "never touched"

        def episode(lost, back):
            return f"lost {lost:.2f} s" + (f", regained {back:.2f} s" if back is not None else "")

        shown = self.contact_episodes
        if len(shown) > MAX_EPISODES_IN_NOTE:      # the first and the last: the table stays readable
            episodes = (f"{len(shown)} losses, first {episode(*shown[0])}; ...; last {episode(*shown[-1])}")
        else:
            episodes = ", ".join(episode(*e) for e in shown)
        if not self.ends_in_contact:
            return f"ends out of contact ({episodes})"
        return episodes

    @property
    def peak_effort_ratio(self) -> np.ndarray:
        """max over the run of |τ_i|/τ_max,i per joint, τ the controller's
        command (above 1: it asked more than the limit, which the plant
        applies instead); NaN for a joint without an effort limit."""
        return _column_peaks(self.effort_ratio)

    @property
    def peak_velocity_ratio(self) -> np.ndarray:
        """max over the run of |θ̇_i|/θ̇_max,i per joint (the file's velocity
        limits; NaN for a joint without one)."""
        return _column_peaks(self.velocity_ratio)

    def limit_notes(self) -> list[str]:
        """One line per kind of limit the run exceeded (effort: the command
        asked more than the limit; velocity: |θ̇_i| beyond it), naming the
        joint with the largest ratio."""
        notes = []
        for kind, peaks, limits, unit, what in (
                ("effort", self.peak_effort_ratio, self.effort_limits, "N·m", "the command asked"),
                ("velocity", self.peak_velocity_ratio, self.velocity_limits, "rad/s", "|θ̇| reached")):
            over = np.flatnonzero(np.nan_to_num(peaks, nan=0.0) > 1.0 + LIMIT_TOLERANCE)
            if over.size:
                worst = int(over[np.argmax(peaks[over])])
                name = self.joint_names[worst] if worst < len(self.joint_names) else f"#{worst + 1}"
                others = f" ({over.size} joints over)" if over.size > 1 else ""
                applied = "; the plant applied the limit" if kind == "effort" else ""
                notes.append(f"{self.scheme}: {kind} limit exceeded: {what} {peaks[worst]:.2f} times the limit of "
                             f"joint {name!r} ({limits[worst]:g} {unit}){others}{applied}")
        return notes

    @property
    def conditions_met_fraction(self) -> float:
        """Share of the monitored samples where Conditions I and II both hold."""
        if not self.kinematic_margins.size:
            return float("nan")
        return float(np.mean(np.all(self.kinematic_margins >= -1e-9, axis=1)))

    def to_json(self) -> dict:
        def clean(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "robot": self.robot, "scheme": self.scheme, "task": self.task,
            "diverged": self.diverged, "divergence_reason": self.reason,
            "force_desired": self.force, **self.surface,
            "force_error_steady_rel": clean(self.force_error_steady_rel),
            "tracking_rms_m": clean(self.tracking_rms_m),
            "force_overshoot_rel": clean(self.force_overshoot_rel),
            "final_joint_speed": clean(self.final_joint_speed),
            "peak_torque": [clean(t) for t in self.peak_torque],
            "peak_effort_ratio": [clean(r) for r in self.peak_effort_ratio],
            "peak_applied_torque": [clean(t) for t in self.peak_applied_torque],
            "peak_velocity_ratio": [clean(r) for r in self.peak_velocity_ratio],
            "effort_limits": [clean(t) for t in self.effort_limits],
            "velocity_limits": [clean(v) for v in self.velocity_limits],
            "peak_joint_speed": clean(self.peak_joint_speed),
            "contact_lost": clean(self.contact_lost),
            "contact_regained": self.contact_regained,
            "touched": self.touched, "ends_in_contact": self.ends_in_contact,
            "contact_episodes": [{"lost": clean(lost), "regained": clean(back)}
                                 for lost, back in self.contact_episodes],
            "measured_force_error_steady_rel": clean(self.measured_force_error_steady_rel),
            "conditions_met_fraction": clean(self.conditions_met_fraction),
            "margin_time": self.margin_time.tolist(),
            "condition_I_margin": np.min(self.kinematic_margins[:, :2], axis=1).tolist()
            if self.kinematic_margins.size else [],
            "condition_II_margin": self.kinematic_margins[:, 2].tolist() if self.kinematic_margins.size else [],
            "events": self.events,
            "time": self.time.tolist(),
            "normal_force": self.normal_force.tolist(),
            "measured_normal_force": self.measured_normal_force.tolist(),
            "tangential_position": self.tangential_position.tolist(),
            "desired_tangential_position": self.desired_tangential_position.tolist(),
            "surface_path_m": np.asarray(self.surface_path).tolist(),
            "desired_surface_path_m": np.asarray(self.desired_surface_path).tolist(),
            "path_error_m": np.asarray(self.path_error).tolist(),
            "joint_angles": self.joint_angles.tolist(),
        }


LIMIT_TOLERANCE = 1e-6     # a ratio up to 1 + this is at the limit, not beyond it


def _column_peaks(ratio: np.ndarray) -> np.ndarray:
    """Each column's maximum (NaN for an all-NaN column), without warnings."""
    if not ratio.size:
        return np.zeros(ratio.shape[1] if ratio.ndim == 2 else 0)
    finite = np.isfinite(ratio)
    peaks = np.max(np.where(finite, ratio, -np.inf), axis=0)
    return np.where(finite.any(axis=0), peaks, np.nan)


def _ratio(values: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """|values| (joint x time) / limits, as time x joint; NaN where a joint
    has no finite, positive limit."""
    limited = np.isfinite(limits) & (limits > 0)
    safe = np.where(limited, limits, 1.0)
    return np.where(limited[:, None], np.abs(values) / safe[:, None], np.nan).T


def _diverged(simulation, bound_force) -> str:
    context = simulation.loop_context
    state = simulation.closed_loop.diagram.GetOutputPort("state").Eval(context)
    force = simulation.true_contact_force()
    n = state.size // 2
    if not (np.all(np.isfinite(state)) and np.all(np.isfinite(force))):
        return "state or force not finite"
    if np.max(np.abs(state[n:])) > MAX_JOINT_SPEED:
        return f"joint speed above {MAX_JOINT_SPEED:g} rad/s"
    if np.linalg.norm(force) > bound_force:
        return f"contact force above {bound_force:g} N"
    return ""


def run_task(simulation: TaskSimulation, duration: float | None = None, progress=None,
             chunks: int = 100) -> TaskResult:
    """Simulates the task (stopping early if it diverges) and evaluates it."""
    task = simulation.task
    duration = task.duration if duration is None else duration
    simulator = simulation.simulator
    simulator.set_target_realtime_rate(0.0)
    simulator.Initialize()
    bound_force = max(MAX_FORCE_FACTOR * task.force, 200.0)
    pending = sorted(task.events, key=lambda e: e[0])
    reason, happened = "", []
    visualizer = simulation.closed_loop.extras.get("visualizer")
    if visualizer is not None:
        visualizer.StartRecording(False)
    for k in range(1, chunks + 1):
        target = duration * k / chunks
        while pending and pending[0][0] <= target:
            when, name, action = pending.pop(0)
            try:
                simulator.AdvanceTo(when)
            except RuntimeError as error:
                reason = f"integrator failed: {str(error).splitlines()[0]}"
                break
            action(simulation)
            happened.append({"time": when, "event": name})
        if reason:
            break
        try:
            simulator.AdvanceTo(target)
        except RuntimeError as error:
            reason = f"integrator failed: {str(error).splitlines()[0]}"
            break
        reason = _diverged(simulation, bound_force)
        if progress is not None:
            progress(target, duration)
        if reason:
            break
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
    return evaluate(simulation, reason, happened)


def evaluate(simulation: TaskSimulation, reason: str = "", events=None) -> TaskResult:
    """Figures of merit from the loggers: forces from Drake's contact
    results (the truth), the measured force beside them."""
    task = simulation.task
    context = simulation.simulator.get_context()
    logs = {name: logger.FindLog(context) for name, logger in simulation.loggers.items()}
    time = logs["state"].sample_times()
    state = logs["state"].data()
    n = state.shape[0] // 2
    m = task.normal.size
    x = logs["task_state"].data()[:m]
    normal_force = world_direction(task.arm, task.normal) @ logs["true_force"].data()
    measured = task.normal @ logs["measured_force"].data()
    tangential = task.tangent @ (x - task.origin[:, None])
    x_d = np.array([task.desired_position(t)[0] for t in time]).T.reshape(m, -1)
    desired = task.tangent @ (x_d - task.origin[:, None])
    # Tracking: the translational error along the surface (normal part and
    # orientation rows left out), whatever the path's shape.
    along = np.array([a >= 3 for a in task_axis_indices(task.arm.task_axes)]) * 1.0
    in_surface = along[:, None] * (x - x_d)
    in_surface -= np.outer(task.normal, task.normal @ in_surface)
    path_error = np.linalg.norm(in_surface, axis=0)
    across = surface_across(task)
    surface_path = np.column_stack([tangential, across @ (x - task.origin[:, None])])
    desired_surface_path = np.column_stack([desired, across @ (x_d - task.origin[:, None])])

    def window(bounds):
        return (time >= bounds[0] - 1e-12) & (time <= bounds[1] + 1e-12)

    if reason:      # keep the record up to where the run left its bounds
        speeds = np.max(np.abs(state[n:]), axis=0) if state.size else np.zeros(0)
        bad = ~np.isfinite(speeds) | (speeds > MAX_JOINT_SPEED)
        end = int(np.argmax(bad)) + 1 if bad.any() else time.size
        time, state, x = time[:end], state[:, :end], x[:, :end]
        normal_force, tangential, measured = normal_force[:end], tangential[:end], measured[:end]
        desired, path_error = desired[:end], path_error[:end]
        surface_path, desired_surface_path = surface_path[:end], desired_surface_path[:end]
    steady = window(task.steady_window)
    tracking = window(task.tracking_window)
    force_error = (abs(np.mean(normal_force[steady]) - task.force) / task.force) if steady.any() else float("nan")
    measured_error = (abs(np.mean(measured[steady]) - task.force) / task.force) if steady.any() else float("nan")
    rms = float(np.sqrt(np.mean(path_error[tracking] ** 2))) if tracking.any() else float("nan")
    overshoot = max(0.0, (np.max(normal_force) - task.force) / task.force) if normal_force.size else float("nan")
    speed = float(np.max(np.abs(state[n:, -1]))) if state.size else float("nan")
    torque = logs["actuation"].data()[:, :time.size]
    peak_torque = np.max(np.abs(torque), axis=1) if torque.size else np.full(n, np.nan)
    plant = simulation.closed_loop.plant
    effort_limits = np.asarray(plant.GetEffortUpperLimits(), dtype=float)
    velocity_limits = np.asarray(plant.GetVelocityUpperLimits(), dtype=float)
    effort_ratio = _ratio(torque, effort_limits)
    applied = logs["applied_actuation"].data()[:, :time.size]
    peak_applied = np.max(np.abs(applied), axis=1) if applied.size else np.full(n, np.nan)
    velocity_ratio = _ratio(state[n:], velocity_limits)
    joint_names = tuple(plant.get_joint_actuator(index).joint().name() for index in plant.GetJointActuatorIndices())
    peak_speed = float(np.max(np.abs(state[n:]))) if state.size else float("nan")
    touched, episodes = contact_episodes(time, normal_force, task.force)
    lost = episodes[0][0] if episodes else None
    regained = bool(episodes) and episodes[0][1] is not None
    margin_log = logs["kinematic_margins"]
    keep = margin_log.sample_times() <= time[-1] + 1e-12 if time.size else np.zeros(0, dtype=bool)
    return TaskResult(task.robot, simulation.scheme, task.name, bool(reason), reason, time, normal_force,
                      tangential, desired, state[:n].T, task.force, float(force_error), rms, float(overshoot),
                      speed, events or [], peak_torque, peak_speed, lost, regained,
                      margin_log.sample_times()[keep], margin_log.data()[:, keep].T, effort_ratio,
                      peak_applied, velocity_ratio, joint_names, effort_limits, velocity_limits,
                      task.scenario.describe(task.force), measured, float(measured_error), touched,
                      episodes, surface_path, desired_surface_path, path_error)


def surface_across(task: Task) -> np.ndarray:
    """The unit vector in the task rows along n × t (the surface's second
    in-plane direction, translational rows only); zeros where the task has
    no third translational row (a planar arm's wall is a line)."""
    rows = task_axis_indices(task.arm.task_axes)
    translational = [k for k, a in enumerate(rows) if a >= 3]
    across = np.zeros(len(rows))
    if len(translational) < 3:
        return across
    n = np.zeros(3)
    t = np.zeros(3)
    for k in translational:
        n[rows[k] - 3], t[rows[k] - 3] = task.normal[k], task.tangent[k]
    c = np.cross(n, t)
    if np.linalg.norm(c) < 1e-12:
        return across
    c /= np.linalg.norm(c)
    for k in translational:
        across[k] = c[rows[k] - 3]
    return across


MAX_EPISODES_IN_NOTE = 2    # contact episodes written out in a note; more: the first and the last
CONTACT_MADE = 0.5          # of f_d: contact is made once the force first reaches this
CONTACT_GONE = 0.05         # of f_d: and lost when it stays below this ...
CONTACT_LOSS_TIME = 0.02    # ... for this long (s), so an impact's bounce is not a loss


def contact_episodes(time, normal_force, force: float) -> tuple[bool, list]:
    """(touched, [(lost, regained or None), ...]): whether contact was ever
    made (the force reaching CONTACT_MADE · f_d, at once), then each time it
    was lost (the force below CONTACT_GONE · f_d for CONTACT_LOSS_TIME, so an
    impact's bounce is no loss) and when it was made again (back above
    CONTACT_MADE · f_d for CONTACT_LOSS_TIME, not a rebound), or None if it
    ends lost."""
    touching = normal_force >= CONTACT_MADE * force
    made = np.flatnonzero(touching)                      # a first touch counts at once
    if made.size == 0:
        return False, []
    episodes, start = [], int(made[0])
    gone = normal_force < CONTACT_GONE * force
    while True:
        lost = _sustained(time, gone, start)
        if lost is None:
            return True, episodes
        back = _sustained(time, touching, lost)
        episodes.append((float(time[lost]), None if back is None else float(time[back])))
        if back is None:
            return True, episodes
        start = back


def contact_loss(time, normal_force, force: float) -> tuple[float | None, bool]:
    """(the first loss of contact after it was made, whether it was made
    again afterwards); (None, False) if it never was lost
    (``contact_episodes``' first episode)."""
    _, episodes = contact_episodes(time, normal_force, force)
    if not episodes:
        return None, False
    return episodes[0][0], episodes[0][1] is not None


def _sustained(time, condition, start: int) -> int | None:
    """The first index from ``start`` where ``condition`` begins and then
    holds for CONTACT_LOSS_TIME."""
    begin = None
    for k in range(start, time.size):
        if condition[k]:
            begin = k if begin is None else begin
            if time[k] - time[begin] >= CONTACT_LOSS_TIME - 1e-12:
                return begin
        else:
            begin = None
    return None
