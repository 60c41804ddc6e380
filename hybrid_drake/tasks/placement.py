"""Task placement: surfaces and paths where the arm can do them, checked by
inverse kinematics before a run.

A contact task (``contact_tasks.make_task``) is a surface through the tool
at a start configuration q0, a press direction n and a path on the surface;
the tool must follow the path with its orientation held.  Whether the arm
can do that is a property of the path, not of q0 alone.

**The check** (``check_task_path``): ``PATH_POINTS`` points along the path
(for ``approach``, its start off the wall first), each solved by inverse
kinematics from the previous one (``blocks.kinematics.inverse_kinematics``:
Newton steps θ ← θ + J⁺e on every task row, so the orientation rows hold
the start's orientation) — the continuation a resolved-rate controller
follows from q0.  At every point:

* reached: the task error left is below ``IK_RESIDUAL`` (m for the
  translational rows, rad for the rotational ones);
* away from the joint limits: every joint with finite limits at least
  ``MIN_LIMIT_MARGIN`` of its range inside them (``continuous`` joints have
  none to keep);
* away from singularities: c = σ_min/σ_max ≥ ``MIN_CONDITIONING``, the
  singular values of the task Jacobian with its translational rows divided
  by the arm's reach L (m, ``arm_reach``), so that rows in rad/rad and
  m/rad weigh alike: the inverse condition number in units of the arm
  (the Panda's ready pose: 0.11; the iiwa14 stretched upright: 0).

The first point that fails is named in one line (``PathCheck.reason``):
which point, which joint and limit, or which conditioning.  The stretch
task leaves the reachable workspace by design; only its start is checked
(``Task.checked_length``).

**The approach axis**: the tool presses along the end-effector frame's +z
axis (``APPROACH_AXIS``), the URDF/SDFormat convention for a flange or tool
frame (the Panda's ``panda_tool``, the iiwa's ``iiwa_link_7``, a UR arm's
``tool0``).  The angle between it and n at the start is
``PathCheck.approach_angle``.

**Placement** (``place_task``), for a user's arm given no ``--start``: the
task placed through the tool at the arm's default start is kept if it
passes the check with the approach axis within ``APPROACH_TOLERANCE`` of n.
Otherwise a start is found by Drake's ``InverseKinematics`` for each of a
few candidate points around the base (``candidate_points``: at fractions
of the reach L from the first joint, level with it, above and below; in
front first, then to the sides and behind while nothing passes; a table
not below the arm's mount; a path spanning more than 2 L is refused at
once): the
tool point at the candidate minus the path's centroid, the approach axis
along n (arms with orientation rows), every joint at least
``START_LIMIT_MARGIN`` of its range inside its limits, and a quadratic cost
toward mid-range (per joint, scaled by its range; ``continuous`` joints
toward 0), from a few initial guesses (the default start, mid-range and
``RANDOM_GUESSES`` draws seeded with ``PLACEMENT_SEED``).  Each solution
places the task anew and is checked along its whole path; the one with
the largest worst-case conditioning among those that pass is chosen.  If
none passes, ValueError says why for the nominal placement and for the
best candidate (a default start whose path passes with the tool pressing
off its axis is kept then, and said so).  A user's ``--start`` is
honoured: checked, never replaced.

**The timeline** (``timeline_scale``): a path the arm can reach may still
be too fast for its joints.  Along the path (``SPEED_POINTS`` points by arc
length s), the joint rates dθ/ds that follow it are resolved in each metric
a scheme inverts J in — the Euclidean J⁺ (Craig–Raibert's, the generalized
scheme's default), the diagonal of the mass matrix (the tuned schemes'
W = K_p ∝ diag M) and M itself (the operational-space scheme's dynamically
consistent inverse J̄ = M⁻¹Jᵀ(JM⁻¹Jᵀ)⁻¹, whose rates differ most on a
redundant arm) — each by its own continuation from the start; times the
timeline's path speed ṡ(t), the worst |θ̇_i|/θ̇_max,i over the path, the
joints and the metrics is the path's speed demand.  Above
``PATH_SPEED_FRACTION`` of the limits (room for the tracking transient
and the self-motion) the task's timeline is stretched by demand /
``PATH_SPEED_FRACTION`` (``make_task``, said in one line): same path, same
force, slower.  Arms without velocity limits are never stretched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.tree import PrismaticJoint
from pydrake.solvers import Solve

from hybrid_drake.blocks.kinematics import (inverse_kinematics, spatial_jacobian_rows, task_axis_indices,
                                            task_error)
from hybrid_drake.blocks.orientation import rotation_vector
from hybrid_drake.models import robot_label

PATH_POINTS = 24                 # points along the path the check solves
IK_RESIDUAL = 1e-6               # m or rad: a point counts as reached below this task error
MIN_LIMIT_MARGIN = 0.05          # of each limited joint's range, kept inside its limits along the path
MIN_CONDITIONING = 0.05          # σ_min/σ_max of the reach-scaled task Jacobian along the path
APPROACH_AXIS = np.array([0.0, 0.0, 1.0])     # the end-effector frame's axis the tool presses along
APPROACH_TOLERANCE = math.radians(25.0)       # a default start presses along it within this angle
START_LIMIT_MARGIN = 0.10        # of each limited joint's range: a start found by IK keeps this much
CANDIDATE_DISTANCES = (0.5, 0.4, 0.6)         # of the reach L, from the first joint, horizontally
CANDIDATE_HEIGHTS = (0.0, 0.2, -0.2)          # of the reach L, above the first joint
CANDIDATE_TURNS_DEG = (0.0, 90.0, -90.0, 180.0)   # about world z: in front first, then the sides and behind
RANDOM_GUESSES = 4               # IK initial guesses drawn per candidate (besides start and mid-range)
PLACEMENT_SEED = 0
SPEED_POINTS = 48                # arc-length points the timeline check resolves the path's joint rates at
PATH_SPEED_FRACTION = 0.8        # of each joint's velocity limit: the most the path's speed demand may use
SPEED_METRICS = ("Euclidean", "diag M", "M")     # the joint metrics the schemes invert J in


@dataclass
class PathCheck:
    """The check of a task's path (see the module doc), one entry per point.

    arc_length: s of each point (m; the approach task's start off the wall
    is at s = −standoff).  joint_angles: the IK solution at each point
    (rad or m).  residual: the task error left (m, rad).  limit_margin: the
    smallest distance to a limit over the limited joints, as a fraction of
    that joint's range (inf without limits); limit_joint: that joint's name.
    conditioning: σ_min/σ_max of the reach-scaled task Jacobian.
    approach_angle: between the tool's approach axis and the press
    direction at the start (rad; nan for an arm without orientation rows).
    reason: why the path fails, one line ("" if it passes).
    """

    arc_length: np.ndarray
    targets: np.ndarray
    joint_angles: np.ndarray
    residual: np.ndarray
    limit_margin: np.ndarray
    limit_joint: list
    limit_margin_value: np.ndarray       # the same margin in the joint's own unit (rad or m)
    conditioning: np.ndarray
    approach_angle: float
    reason: str = ""
    joint_units: list = field(default_factory=list)
    first_failure: int = 0

    @property
    def ok(self) -> bool:
        return not self.reason

    @property
    def failed_at(self) -> int:
        """The index of the first point that fails (the number of points if none does)."""
        return self.first_failure if self.reason else len(self.arc_length)

    @property
    def min_limit_margin(self) -> float:
        return float(np.min(self.limit_margin))

    @property
    def min_conditioning(self) -> float:
        return float(np.min(self.conditioning))

    def summary(self) -> str:
        """'limit margin ≥ 31° (iiwa_joint_6, 9 % of its range), σ_min/σ_max ≥ 0.11' over the path."""
        k = int(np.argmin(self.limit_margin))
        if math.isfinite(self.limit_margin[k]):
            joint = self.limit_joint[k]
            value = _format_joint_value(self.limit_margin_value[k], self.joint_units[k])
            limits = f"limit margin ≥ {value} ({joint}, {100 * self.limit_margin[k]:.0f} % of its range)"
        else:
            limits = "no joint limits"
        return f"{limits}, σ_min/σ_max ≥ {self.min_conditioning:.3f}"

    def require(self) -> "PathCheck":
        """Itself if the path passes, else ValueError with ``reason``."""
        if self.reason:
            raise ValueError(self.reason)
        return self


def _format_joint_value(value: float, unit: str) -> str:
    return f"{math.degrees(value):.1f}°" if unit == "rad" else f"{1e3 * value:.0f} mm"


def joint_table(plant) -> tuple[list[str], list[str]]:
    """(names, units) of the arm's one-degree-of-freedom joints in position
    order: "rad" for revolute, "m" for prismatic."""
    joints = sorted((plant.get_joint(j) for j in plant.GetJointIndices() if plant.get_joint(j).num_positions() == 1),
                    key=lambda joint: joint.position_start())
    return [j.name() for j in joints], ["m" if isinstance(j, PrismaticJoint) else "rad" for j in joints]


def link_points(plant, frame: str) -> np.ndarray:
    """Origins of the joints' child frames and of ``frame`` (world), at the
    zero configuration: the arm's links laid out, whose lengths sum to its
    reach."""
    context = plant.CreateDefaultContext()
    points = []
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_positions() == 1:
            points.append(joint.frame_on_child().CalcPoseInWorld(context).translation())
    points.append(plant.GetFrameByName(frame).CalcPoseInWorld(context).translation())
    return np.array(points)


def arm_reach(plant, frame: str) -> float:
    """L (m): the sum of the link lengths from the first joint to ``frame``."""
    return float(np.sum(np.linalg.norm(np.diff(link_points(plant, frame), axis=0), axis=1)))


def conditioning(J: np.ndarray, axes, reach: float) -> float:
    """σ_min/σ_max of J (task rows ``axes``, spatial indices) with its
    translational rows divided by ``reach`` (m); 0 if J has fewer columns
    than rows' rank needs (σ_min taken over min(m, n) values)."""
    scale = np.array([1.0 if a < 3 else 1.0 / reach for a in axes])
    sigma = np.linalg.svd(scale[:, None] * J, compute_uv=False)
    return float(sigma[-1] / sigma[0]) if sigma[0] > 0 else 0.0


def _pose(plant, context, frame, axes):
    X = plant.CalcRelativeTransform(context, plant.world_frame(), frame)
    R = X.rotation().matrix()
    x = np.concatenate([rotation_vector(R), X.translation()])[list(axes)]
    return R, x, spatial_jacobian_rows(plant, context, frame, axes)


def path_points(task, points: int = PATH_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(s, targets): the arc lengths (m) and the task coordinates the check
    solves, ``points`` of them along the checked part of the path (its whole
    length, or ``task.checked_length``), the start off the wall first."""
    length = task.slide if task.checked_length is None else task.checked_length
    s = np.linspace(0.0, length, points) if length > 0 else np.zeros(1)
    targets = [task.origin + task.path_offset(si)[0] for si in s]
    if task.standoff > 0:
        s = np.concatenate([[-task.standoff], s])
        targets.insert(0, task.origin - task.standoff * task.normal)
    return s, np.array(targets)


def check_task_path(task, plant=None, points: int = PATH_POINTS) -> PathCheck:
    """The check of ``task``'s path from its start (module doc): IK at each
    of ``points`` points, the orientation held, margins to the joint limits
    and the conditioning at each.  Never raises for a path that fails: its
    ``reason`` says why (``PathCheck.require`` raises)."""
    from hybrid_drake.diagrams import MakeArmPlant

    arm = task.arm
    plant = plant or MakeArmPlant(arm)
    axes = list(task_axis_indices(arm.task_axes))
    frame = plant.GetFrameByName(arm.end_effector)
    names, units = joint_table(plant)
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    limited = np.isfinite(lower) & np.isfinite(upper)
    span = np.where(limited, upper - lower, np.inf)
    reach = arm_reach(plant, arm.end_effector)
    s, targets = path_points(task, points)
    solutions = inverse_kinematics(plant, targets, task.q0, arm.end_effector, arm.task_axes, tolerance=1e-12,
                                   strict=False)
    context = plant.CreateDefaultContext()
    residual, margin, margin_value, joint, cond = [], [], [], [], []
    for q, target in zip(solutions, targets):
        plant.SetPositions(context, q)
        R, x, J = _pose(plant, context, frame, axes)
        residual.append(float(np.linalg.norm(task_error(target, x, R, axes))))
        distance = np.where(limited, np.minimum(q - np.where(limited, lower, 0), np.where(limited, upper, 0) - q),
                            np.inf)
        relative = np.where(limited, distance / np.where(limited, span, 1.0), np.inf)
        k = int(np.argmin(relative)) if limited.any() else 0
        margin.append(float(relative[k]) if limited.any() else math.inf)
        margin_value.append(float(distance[k]) if limited.any() else math.inf)
        joint.append(names[k] if limited.any() else "")
        cond.append(conditioning(J, axes, reach))
    check = PathCheck(s, targets, solutions, np.array(residual), np.array(margin), joint, np.array(margin_value),
                      np.array(cond), approach_angle(plant, task.q0, arm.end_effector, task, axes),
                      joint_units=[units[names.index(j)] if j else "" for j in joint])
    check.first_failure, check.reason = _first_failure(task, check, solutions, lower, upper, limited, names, units)
    return check


def approach_angle(plant, q, frame: str, task, axes) -> float:
    """The angle (rad) between the end-effector frame's APPROACH_AXIS at q
    and the task's press direction (world); nan without orientation rows."""
    if min(axes) >= 3:
        return math.nan
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    R = plant.GetFrameByName(frame).CalcPoseInWorld(context).rotation().matrix()
    press = world_translation(task.normal, axes)
    return float(math.acos(np.clip((R @ APPROACH_AXIS) @ press / np.linalg.norm(press), -1.0, 1.0)))


def world_translation(v, axes) -> np.ndarray:
    """The world translation (x, y, z; 0 for rows the task lacks) of a
    vector in the task rows ``axes`` (spatial indices)."""
    w = np.zeros(3)
    for value, axis in zip(v, axes):
        if axis >= 3:
            w[axis - 3] = value
    return w


def _first_failure(task, check, solutions, lower, upper, limited, names, units) -> tuple[int, str]:
    """(index, reason) of the first point that fails, (count, "") if none."""
    where = f"task {task.name} for robot {robot_label(task.arm)}"
    count = len(check.arc_length)
    for k in range(count):
        point = ("the start off the wall" if check.arc_length[k] < 0 else
                 "the touch point" if task.standoff > 0 and task.slide == 0 else
                 "the start" if k == 0 or count == 1 else
                 f"point {k + 1} of {count} (s = {check.arc_length[k]:.3f} m along the path)")
        if not (check.residual[k] <= IK_RESIDUAL):
            return k, (f"{where}: {point} is out of reach with the tool's orientation held "
                       f"(inverse kinematics leaves {check.residual[k]:.2g} m/rad)")
        q = solutions[k]
        for j in np.flatnonzero(limited):
            limit = lower[j] if q[j] - lower[j] < upper[j] - q[j] else upper[j]
            beyond = not (lower[j] <= q[j] <= upper[j])
            if beyond or abs(q[j] - limit) < MIN_LIMIT_MARGIN * (upper[j] - lower[j]):
                side = "beyond" if beyond else f"within {100 * MIN_LIMIT_MARGIN:g} % of its range of"
                return k, (f"{where}: at {point} joint {names[j]} is at {_format_joint_value(q[j], units[j])}, "
                           f"{side} its limit {_format_joint_value(limit, units[j])}")
        if not (check.conditioning[k] >= MIN_CONDITIONING):
            return k, (f"{where}: at {point} the arm is near a singularity (σ_min/σ_max = "
                       f"{check.conditioning[k]:.3f} < {MIN_CONDITIONING:g}, translational rows per reach)")
    return count, ""


# --- Placement -------------------------------------------------------------------------------------------

def candidate_points(plant, frame: str, press_world: np.ndarray, heights: bool = True) -> list[list[np.ndarray]]:
    """Points (world, m) around the base where a placement is tried, in
    stages (one per turn φ, in front first): b + L (ρ R_z(φ) d + h ẑ) with b
    the first joint's origin, L the reach, d the press direction's
    horizontal part (a wall: the tool points at it) or the world x axis (a
    table), ρ in CANDIDATE_DISTANCES, h in CANDIDATE_HEIGHTS (0 only
    without ``heights``), φ in CANDIDATE_TURNS_DEG.  A surface pressed
    downward (a table, an incline) is not placed below the arm's mount
    (``mount_point``)."""
    base = link_points(plant, frame)[0]
    downward = press_world[2] < -0.5
    mount = mount_point(plant)
    reach = arm_reach(plant, frame)
    horizontal = np.array([press_world[0], press_world[1], 0.0])
    d = horizontal / np.linalg.norm(horizontal) if np.linalg.norm(horizontal) > 0.5 else np.array([1.0, 0, 0])
    stages = []
    for turn in CANDIDATE_TURNS_DEG:
        c, s = math.cos(math.radians(turn)), math.sin(math.radians(turn))
        direction = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], 0.0])
        points = [base + reach * (rho * direction + np.array([0.0, 0.0, h]))
                  for h in (CANDIDATE_HEIGHTS if heights else (0.0,)) for rho in CANDIDATE_DISTANCES]
        stages.append([p for p in points if not (downward and p[2] < mount[2])])
    return stages


def mount_point(plant) -> np.ndarray:
    """Where the arm is mounted (world, m): the origin of the body joined to
    the world (the root body ``load_arm`` welds, or the first link)."""
    context = plant.CreateDefaultContext()
    world = plant.world_body().index()
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.parent_body().index() == world:
            return joint.child_body().body_frame().CalcPoseInWorld(context).translation()
    return np.zeros(3)


def start_by_inverse_kinematics(plant, frame: str, point: np.ndarray, axes, press_world: np.ndarray,
                                guesses) -> list[np.ndarray]:
    """Distinct start configurations with the tool point (the frame's
    origin) at ``point`` on the task's translational rows (world, m; free
    along the others), the APPROACH_AXIS along ``press_world`` if the task
    has orientation rows, each limited joint START_LIMIT_MARGIN of its range
    inside its limits, nearest mid-range (Drake's ``InverseKinematics``,
    one solve per initial guess)."""
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    limited = np.isfinite(lower) & np.isfinite(upper)
    low, high = np.where(limited, lower, -math.pi), np.where(limited, upper, math.pi)
    span, middle = high - low, 0.5 * (low + high)
    bounded = [a - 3 for a in axes if a >= 3]
    low = np.full(3, -np.inf)
    high = np.full(3, np.inf)
    low[bounded], high[bounded] = point[bounded], point[bounded]
    E = plant.GetFrameByName(frame)
    solutions = []
    for guess in guesses:
        ik = InverseKinematics(plant, with_joint_limits=False)
        ik.AddPositionConstraint(E, np.zeros(3), plant.world_frame(), low, high)
        if min(axes) < 3:
            ik.AddAngleBetweenVectorsConstraint(plant.world_frame(), press_world, E, APPROACH_AXIS, 0.0, 0.0)
        prog, q = ik.get_mutable_prog(), ik.q()
        prog.AddBoundingBoxConstraint(np.where(limited, lower + START_LIMIT_MARGIN * span, -np.inf),
                                      np.where(limited, upper - START_LIMIT_MARGIN * span, np.inf), q)
        prog.AddQuadraticErrorCost(np.diag(1.0 / span ** 2), middle, q)
        prog.SetInitialGuess(q, guess)
        result = Solve(prog)
        if result.is_success():
            solution = result.GetSolution(q)
            if not any(np.max(np.abs(solution - other)) < 1e-3 for other in solutions):
                solutions.append(solution)
    return solutions


def initial_guesses(plant, default_start) -> list[np.ndarray]:
    """The default start, mid-range and RANDOM_GUESSES uniform draws (seed
    PLACEMENT_SEED) inside each joint's range (±π for a continuous joint)."""
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    limited = np.isfinite(lower) & np.isfinite(upper)
    low, high = np.where(limited, lower, -math.pi), np.where(limited, upper, math.pi)
    rng = np.random.default_rng(PLACEMENT_SEED)
    guesses = [np.asarray(default_start, dtype=float), 0.5 * (low + high)]
    inner = START_LIMIT_MARGIN * (high - low)
    guesses += [rng.uniform(low + inner, high - inner) for _ in range(RANDOM_GUESSES)]
    return guesses


@dataclass
class Placement:
    """How ``place_task`` placed a task: ``how`` ("the robot's start" or
    "inverse kinematics"), the check of its path, how many starts found by
    inverse kinematics were checked, why the default start was not kept
    ("" if it was), and the worst-case conditioning along the path of each
    checked start that passed (the chosen one has the largest)."""

    how: str
    check: PathCheck
    candidates: int = 0
    rejected: str = ""
    passing_conditioning: list = field(default_factory=list)


def place_task(nominal, build: Callable, plant) -> tuple[object, Placement]:
    """(task, placement) for a user's arm with no given start (module doc):
    the nominal task (built at the arm's default start) if it passes the
    check with the approach axis along the press direction, else the best
    placement found by inverse kinematics — or, if none passes, the nominal
    task when only its approach axis is off; ValueError if nothing passes.
    ``build(q)`` is the task placed through the tool at q."""
    arm = nominal.arm
    axes = list(task_axis_indices(arm.task_axes))
    first = check_task_path(nominal, plant)
    oriented = min(axes) < 3
    if first.ok and (not oriented or first.approach_angle <= APPROACH_TOLERANCE):
        return nominal, Placement("the robot's start", first)
    why = first.reason or (f"task {nominal.name} for robot {robot_label(arm)}: at the start the tool's approach "
                           f"axis (+z) is {math.degrees(first.approach_angle):.0f}° from the press direction")
    press = world_translation(nominal.normal, axes)
    _, targets = path_points(nominal)
    points = np.array([world_translation(t, axes) for t in targets])
    extent = float(np.max(np.linalg.norm(points[:, None] - points[None], axis=2)))
    reach = arm_reach(plant, arm.end_effector)
    if extent > 2 * reach:
        raise ValueError(f"{why}; and no placement can pass: the path spans {extent:.3f} m, more than twice the "
                         f"arm's reach ({reach:.3f} m)")
    centroid = np.mean([world_translation(t - targets[0], axes) for t in targets], axis=0)
    guesses = initial_guesses(plant, nominal.arm.start if nominal.arm.start is not None else nominal.q0)
    best, best_check, tried, passing = None, None, 0, []
    for stage in candidate_points(plant, arm.end_effector, press, heights=any(a == 5 for a in axes)):
        for point in stage:
            for q in start_by_inverse_kinematics(plant, arm.end_effector, point - centroid, axes, press, guesses):
                tried += 1
                task = build(q)
                check = check_task_path(task, plant)
                if check.ok:
                    passing.append(check.min_conditioning)
                if best_check is None or _better(check, best_check):
                    best, best_check = task, check
        if best_check is not None and best_check.ok:        # a stage that holds a passing placement ends the search
            break
    if (best_check is None or not best_check.ok) and first.ok:      # only the approach axis is off: keep it
        return nominal, Placement("the robot's start", first, tried, why.split(": ", 1)[-1])
    if best_check is None or not best_check.ok:
        detail = best_check.reason if best_check is not None else "inverse kinematics found no start"
        raise ValueError(f"{why}; no placement of the task passes ({tried} starts tried by inverse kinematics; "
                         f"the best: {detail.split(': ', 1)[-1]})")
    return best, Placement("inverse kinematics", best_check, tried, why.split(": ", 1)[-1], passing)


def _better(check: PathCheck, other: PathCheck) -> bool:
    """Passing beats failing, failing further along the path beats failing
    earlier; then the larger worst-case conditioning."""
    if check.failed_at != other.failed_at:
        return check.failed_at > other.failed_at
    return check.min_conditioning > other.min_conditioning



@dataclass(frozen=True)
class SpeedDemand:
    """The path's joint speed demand at the task's timeline (``timeline_scale``):
    the largest |θ̇_i|/θ̇_max,i, at which joint, in which metric, where on
    the path (s, m) and the path speed there (m/s)."""

    ratio: float
    joint: str = ""
    metric: str = ""
    arc_length: float = 0.0
    path_speed: float = 0.0

    @property
    def scale(self) -> float:
        """How much the timeline must stretch: demand / PATH_SPEED_FRACTION, at least 1."""
        return max(1.0, self.ratio / PATH_SPEED_FRACTION)

    def describe(self, nominal: float) -> str:
        """One line: the timeline stretched, and why."""
        return (f"timeline stretched ×{self.scale:.2f} ({nominal:g} → {self.scale * nominal:.3g} s): at the "
                f"nominal timeline the path needs {100 * self.ratio:.0f} % of joint {self.joint}'s velocity limit "
                f"(resolved in the {self.metric} metric, at s = {self.arc_length:.3f} m, {self.path_speed:.3f} m/s); "
                f"at most {100 * PATH_SPEED_FRACTION:.0f} % is planned")


def _metric(name: str, M: np.ndarray) -> np.ndarray:
    return np.eye(len(M)) if name == "Euclidean" else np.diag(np.diag(M)) if name == "diag M" else M


def path_speed_demand(task, plant=None, points: int = SPEED_POINTS, start=None) -> SpeedDemand:
    """The path's joint speed demand at the task's timeline (module doc):
    for each metric W of ``SPEED_METRICS``, the continuation θ(s) along the
    path (Newton steps θ ← θ + J⁺_W e from the start, J⁺_W =
    W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹) and its rates dθ/ds = J⁺_W dx/ds, then |dθ/ds|(s(t)) |ṡ(t)|
    over the timeline, divided by the limits.  Zero for an arm without
    velocity limits, a task that does not move along its path, or one
    whose path leaves the reachable workspace by design (``checked_length`` 0).
    ``start``: where the path starts (the touching configuration; default
    q0, which it is for a task that starts on its surface)."""
    from hybrid_drake.diagrams import MakeArmPlant

    arm = task.arm
    length = task.slide if task.checked_length is None else task.checked_length
    plant = plant or MakeArmPlant(arm)
    limits = plant.GetVelocityUpperLimits()
    if not (length > 0 and np.any(np.isfinite(limits))):
        return SpeedDemand(0.0)
    times = np.linspace(0.0, task.duration_of_timeline, 50 * points)
    s_t, speed_t = np.array([task.tangential_path(t) for t in times]).T
    axes = list(task_axis_indices(arm.task_axes))
    frame = plant.GetFrameByName(arm.end_effector)
    context = plant.CreateDefaultContext()
    s = np.linspace(0.0, length, points)
    names, _ = joint_table(plant)
    inverse_limits = np.where(np.isfinite(limits) & (limits > 0), 1.0 / np.where(limits > 0, limits, 1.0), 0.0)
    worst = SpeedDemand(0.0)
    for metric in SPEED_METRICS:
        q = np.array(task.q0 if start is None else start, dtype=float)
        rates = []
        for si in s:
            offset, slope = task.path_offset(si)
            target = task.origin + offset
            for _ in range(4):
                plant.SetPositions(context, q)
                R, x, J = _pose(plant, context, frame, axes)
                W_inv = np.linalg.inv(_metric(metric, plant.CalcMassMatrix(context)))
                inverse = W_inv @ J.T @ np.linalg.pinv(J @ W_inv @ J.T)
                error = task_error(target, x, R, axes)
                if np.linalg.norm(error) < 1e-10:
                    break
                q = q + inverse @ error
            rates.append(np.abs(inverse @ slope) * inverse_limits)
        rates = np.array(rates)                           # points x joints, per unit ṡ
        along = np.column_stack([np.interp(np.abs(s_t), s, rates[:, j]) for j in range(rates.shape[1])])
        ratio = along * np.abs(speed_t)[:, None]
        k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[k, j] > worst.ratio:
            worst = SpeedDemand(float(ratio[k, j]), names[j], metric, float(abs(s_t[k])), float(abs(speed_t[k])))
    return worst


def _vector(v) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"


def describe_placement(task, check: PathCheck) -> str:
    """One line: where the task's surface and path are (world, m), the
    tool's approach axis, how the start was chosen, and the check's
    margins."""
    axes = list(task_axis_indices(task.arm.task_axes))
    surface = task.scenario.surfaces[0]
    normal = surface.inward_normal
    if abs(abs(normal[2]) - 1) < 1e-9:
        where = f"{'table' if normal[2] < 0 else 'ceiling'} at z = {surface.point[2]:.3f} m"
    else:
        where = f"surface through {_vector(surface.point)} m, outward normal {_vector(-normal)}"
    _, targets = path_points(task)
    points = np.array([world_translation(t, axes) for t in targets[1 if task.standoff > 0 else 0:]])
    if task.name.endswith("circle"):
        path = f"circle of {task.slide / math.pi:.3f} m diameter centred at {_vector(points.mean(axis=0))}"
    elif task.name == "wall-slide":
        far = points[np.argmax(np.linalg.norm(points - points[0], axis=1))]
        path = f"slide from {_vector(points[0])} to {_vector(far)}"
    else:
        path = f"tool touching at {_vector(points[0])}"
    placement = task.placement
    how = ("through the tool at the given start" if placement is None else
           "through the tool at the robot's default start" if placement.how == "the robot's start" else
           f"by inverse kinematics (the default start is refused: {placement.rejected}; "
           f"{placement.candidates} starts checked)")
    tool = "" if math.isnan(check.approach_angle) else \
        f", tool axis +z {math.degrees(check.approach_angle):.0f}° from the press direction"
    return (f"{robot_label(task.arm)}: {task.name} placed {how}: {where}, {path} (world, m){tool}; "
            f"path checked at {len(check.arc_length)} points by inverse kinematics: {check.summary()}")
