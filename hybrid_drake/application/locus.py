"""What ``root-locus`` sweeps and how it is said: the plan (``LocusPlan``:
the arm, the joint swept over which angles, the others held), the
selection and gains of the free-space loop, the locus computed
(``sweep_locus``) and its one-line summary (``locus_summary``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from hybrid_drake.analysis.reproduce import root_locus_sweep, theta2_sweep
from hybrid_drake.application.formatting import format_abs_z, verdict_counts, worst
from hybrid_drake.application.inputs import (InputError, finite, parse_numbers, parse_range, parse_selection,
                                             require_position_axis)
from hybrid_drake.blocks.selection import validate_projection
from hybrid_drake.gains import HybridGains
from hybrid_drake.text import counted

THETA2_DEFAULT = "90:70:201"
JOINT_RANGE_POINTS = 181        # --range's default: the joint's limits (or ±180°) in this many points
JOINT_LIMIT_MARGIN_DEG = 1.0    # default sweeps stop this far short of a joint's limits


@dataclass
class LocusPlan:
    """What ``root-locus`` sweeps: ``joint`` (0-based, named ``joint_name``)
    of ``robot`` over ``values`` (degrees), every joint at ``at`` (degrees)
    otherwise; ``theta_sweep`` when it is the two-link arm's θ2 sweep given
    by --theta1/--theta2 (or its equivalent), which keeps those JSON fields."""

    robot: object
    robot_label: str
    joint: int
    joint_name: str
    values: np.ndarray
    at: list
    theta_sweep: bool
    theta_mode: bool
    note: str = ""          # said on stderr once the input is checked (the default range)


def joint_index(text: str, names: Sequence[str]) -> int:
    """A 1-based index or a joint name → 0-based index."""
    text = text.strip()
    if text.isdigit() and 1 <= int(text) <= len(names):
        return int(text) - 1
    if text in names:
        return list(names).index(text)
    raise InputError(f"--joint: no joint {text!r}; the arm's joints are 1..{len(names)}: {', '.join(names)}")


def _at_angles(text: str | None, robot, joint: int, names: Sequence[str]) -> list[float]:
    """--at: one angle per other joint, or one per joint (the swept one's
    ignored); default the robot's start (degrees), zeros without one."""
    n = len(names)
    if text is None:
        return [0.0] * n if robot.start is None else [math.degrees(q) for q in robot.start]
    angles = parse_numbers(text, "--at")
    if len(angles) == n - 1:
        return angles[:joint] + [0.0] + angles[joint:]
    if len(angles) == n:
        return angles
    raise InputError(f"--at has {len(angles)} angles but {robot.name} has {n} joints: give {n - 1} (the joints "
                     f"other than {names[joint]}, in order) or {n} (every joint; {names[joint]}'s is ignored)")


def short_of_limits(lower_deg: float, upper_deg: float) -> tuple[float, float]:
    """A joint's limits (degrees) moved JOINT_LIMIT_MARGIN_DEG inside (at
    most a tenth of the span): at a limit itself a discrete plant's
    joint-limit constraint acts, whose stiff root (|z| ~ 1e4 at 1 ms) is
    the plant's, not the controller's."""
    margin = min(JOINT_LIMIT_MARGIN_DEG, 0.1 * (upper_deg - lower_deg))
    return lower_deg + margin, upper_deg - margin


def _default_joint_range(plant, joint: int) -> np.ndarray:
    """--range's default: the joint's limits, JOINT_LIMIT_MARGIN_DEG inside
    (said on stderr), or ±180° for a joint without limits."""
    lower, upper = plant.GetPositionLowerLimits()[joint], plant.GetPositionUpperLimits()[joint]
    if not (np.isfinite(lower) and np.isfinite(upper)):
        return np.linspace(-180.0, 180.0, JOINT_RANGE_POINTS)
    start, stop = short_of_limits(math.degrees(lower), math.degrees(upper))
    return np.linspace(start, stop, JOINT_RANGE_POINTS)


def _default_range_note(plant, joint: int, name: str) -> str:
    """The stderr line that says the default --range stops short of the limits."""
    lower, upper = np.degrees(plant.GetPositionLowerLimits()[joint]), np.degrees(plant.GetPositionUpperLimits()[joint])
    if not (np.isfinite(lower) and np.isfinite(upper)):
        return f"hybrid-drake: note: --range -180:180:{JOINT_RANGE_POINTS}: {name} has no limits"
    start, stop = short_of_limits(lower, upper)
    return (f"hybrid-drake: note: --range {start:.4g}:{stop:.4g}:{JOINT_RANGE_POINTS}: {name}'s limits "
            f"{lower:.4g}°…{upper:.4g}° less {start - lower:.2g}° at each end (at a limit the plant's joint-limit "
            "constraint acts)")


def locus_plan(robot_name: str, end_effector=None, package_paths=None, locks=None, *, theta1: float | None = None,
               theta2: str | None = None, joint: str | None = None, joint_range: str | None = None,
               at: str | None = None) -> LocusPlan:
    """The sweep asked for: the two-link arm's θ2 sweep (``theta1``
    degrees, ``theta2`` START:STOP:STEPS), or ``joint`` (a name or 1-based
    index) over ``joint_range`` (START:STOP:STEPS; default its limits) with
    the others ``at`` (DEG,...); InputError for a mixed or incomplete one."""
    from hybrid_drake.studies.maps import joint_names
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.models import get_robot

    robot = get_robot(robot_name, end_effector, package_paths, locks)
    theta_given = theta1 is not None or theta2 is not None
    joint_given = joint_range is not None or at is not None
    two_link = robot.name == "two-link"
    if joint is None and joint_given:
        raise InputError("--range and --at go with --joint (the joint swept)")
    if theta_given and (joint is not None or not two_link):
        raise InputError(f"--theta1/--theta2 are the two-link arm's θ2 sweep; for {robot_name} use --joint NAME "
                         "--range=START:STOP:STEPS --at DEG,...")
    plant = MakeArmPlant(robot)
    names = joint_names(plant)
    if joint is None:
        if not two_link:
            raise InputError(f"--joint: say which joint of {robot_name} to sweep, 1..{len(names)} or a name: "
                             f"{', '.join(names)}")
        theta1 = finite(0.0 if theta1 is None else theta1, "--theta1")
        return LocusPlan(robot, "two-link", 1, names[1], parse_range(theta2 or THETA2_DEFAULT),
                         [theta1, 0.0], True, True)
    index = joint_index(joint, names)
    values = parse_range(joint_range, "--range") if joint_range is not None else _default_joint_range(plant, index)
    angles = _at_angles(at, robot, index, names)
    note = _default_range_note(plant, index, names[index]) if joint_range is None else ""
    return LocusPlan(robot, robot_name, index, names[index], values, angles, two_link and index == 1, False, note)


def default_selection(task_axes: Sequence[str]) -> list[float]:
    """Every row position controlled but one: z if the task has it, else
    the first translational row (x: Case 2's 0,1 for x, y rows)."""
    force = "z" if "z" in task_axes else next((a for a in task_axes if a in ("x", "y")), None)
    return [0.0 if axis == force else 1.0 for axis in task_axes]


def free_space_selection(text: str | None, robot, frame_angle: float = 0.0, robot_name: str = "") -> np.ndarray:
    """S of ``robot``'s free-space loop: ``text`` (--selection, its
    diagonal or a matrix; default ``default_selection``) in a task frame
    rotated by ``frame_angle`` degrees (a planar task only), sized to the
    task's rows, with at least one position-controlled axis."""
    axes = tuple(robot.task_axes)
    finite(frame_angle, "--frame-angle")
    if frame_angle != 0.0 and len(axes) != 2:
        raise InputError(f"--frame-angle rotates a planar (2-axis) task frame only; {robot_name}'s task has "
                         f"{len(axes)} rows ({', '.join(axes)})")
    text = text if text is not None else ",".join(f"{s:g}" for s in default_selection(axes))
    selection = parse_selection(text, frame_angle)
    validate_projection(selection, len(axes), "--selection")       # its size (the value is kept as parsed)
    require_position_axis(selection)
    return selection


def locus_gains(robot, kp: str | None, kv: str | None) -> tuple[list, list]:
    """The free-space loop's joint gains: --kp and --kv (texts) or, without
    them, Case 2's for two-link and the tasks' otherwise."""
    from hybrid_drake.tasks.contact_tasks import task_gains

    defaults = HybridGains() if robot.name == "two-link" else task_gains(robot)
    kp = parse_numbers(kp, "--kp") if kp is not None else np.atleast_1d(defaults.kp).tolist()
    kv = parse_numbers(kv, "--kv") if kv is not None else np.atleast_1d(defaults.kv).tolist()
    return kp, kv


def sweep_locus(plan: LocusPlan, scheme: str, selection, kp, kv, progress, time_step: float, policy, workers):
    """``scheme``'s root locus over the plan's sweep (``theta2_sweep`` or
    ``root_locus_sweep``)."""
    if plan.theta_mode:
        _, locus = theta2_sweep(scheme, plan.at[0], plan.values, selection, kp, kv, progress, time_step, policy,
                                workers)
    else:
        _, locus = root_locus_sweep(scheme, plan.robot, plan.joint, plan.values, plan.at, selection, kp, kv,
                                    progress, time_step, policy, workers)
    return locus


def locus_summary(scheme: str, locus, theta2: np.ndarray, time_step: float, name: str = "θ2") -> str:
    """One line: the configurations, their verdicts and the largest root, where."""
    analyses = locus.analyses
    head = f"{scheme}: {counted(len(theta2), 'configuration')}{verdict_counts(analyses)}"
    index = worst(np.array([a.max_abs_z if time_step > 0 else a.max_real_part for a in analyses]))
    if index is None:
        return f"{head}, no roots besides structural ones"
    verdict = analyses[index].verdict
    where = f"at {name} = {theta2[index]:.4g}° ({verdict})"
    if time_step > 0:
        return (f"{head}, {1e3 * time_step:g} ms loop, largest |z| {format_abs_z(analyses[index].max_abs_z)} "
                f"(ln|z|/h = {analyses[index].max_real_part:+.4g} 1/s) {where}")
    return f"{head}, largest real part {analyses[index].max_real_part:+.6g} {where}"
