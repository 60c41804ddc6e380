"""What ``stability-map`` maps: the two joints, their grids (within each
joint's limits), the other joints' angles (``map_grids``) and, in contact,
the task and its wall (``map_contact_keywords``)."""

from __future__ import annotations

import numpy as np

from hybrid_drake.application.inputs import InputError, parse_numbers
from hybrid_drake.application.locus import short_of_limits
from hybrid_drake.application.world import surface_keywords


def joint_indices(text: str, names: list[str]) -> tuple[int, int]:
    """--joints J1,J2: two different joints, 1-based numbers or names → 0-based indices."""
    parts = [part.strip() for part in text.split(",")]
    if len(parts) != 2:
        raise InputError(f"--joints takes two joints, got {text!r}")
    indices = []
    for part in parts:
        if part.isdigit() and 1 <= int(part) <= len(names):
            indices.append(int(part) - 1)
        elif part in names:
            indices.append(names.index(part))
        else:
            raise InputError(f"--joints: no joint {part!r}; the arm has 1..{len(names)}: {', '.join(names)}")
    if indices[0] == indices[1]:
        raise InputError("--joints must name two different joints")
    return indices[0], indices[1]


def map_grids(robot, joints: str, sweep_range: str, grid: int, at: str | None) -> tuple:
    """(names, joints, at, grids): ``robot``'s joint names, the two joints
    ``joints`` names (0-based), every joint's angle (degrees; ``at``
    DEG,... or each joint's mid-range, 0 without limits) and the two joints'
    ``grid`` angles (radians) over ``sweep_range`` START:STOP (degrees)
    clipped to each joint's limits less the margin (``short_of_limits``)."""
    from hybrid_drake.studies.maps import MAX_GRID, joint_names
    from hybrid_drake.diagrams import MakeArmPlant

    if not 2 <= grid <= MAX_GRID:
        raise InputError(f"--grid must be between 2 and {MAX_GRID}, got {grid}")
    plant = MakeArmPlant(robot)
    names = joint_names(plant)
    swept = joint_indices(joints, names)
    bounds = parse_numbers(sweep_range.replace(":", ","), "--range")
    if len(bounds) != 2 or bounds[0] >= bounds[1]:
        raise InputError(f"--range must be START:STOP with START < STOP (degrees), got {sweep_range!r}")
    n = len(names)
    lower, upper = np.degrees(plant.GetPositionLowerLimits()), np.degrees(plant.GetPositionUpperLimits())
    if at is None:
        angles = np.where(np.isfinite(lower) & np.isfinite(upper), 0.5 * (np.nan_to_num(lower) + np.nan_to_num(upper)),
                          0.0)
    else:
        angles = np.array(parse_numbers(at, "--at"))
        if angles.size != n:
            raise InputError(f"--at has {angles.size} angles but the arm has {n} joints")
    grids = []
    for j in swept:
        inside = short_of_limits(lower[j], upper[j]) if np.isfinite(lower[j]) and np.isfinite(upper[j]) else (
            lower[j], upper[j])
        start, stop = max(bounds[0], inside[0]), min(bounds[1], inside[1])
        if start >= stop:
            raise InputError(f"--range {sweep_range} lies outside {names[j]}'s limits")
        grids.append(np.radians(np.linspace(start, stop, grid)))
    return names, swept, angles, grids


def map_contact_keywords(task: str | None, selection: str | None, surface: dict) -> dict:
    """stability-map's in-contact keywords ({} in free space): the task and
    its wall (``surface``: force, stiffness, friction and contact, None the
    task's own, as simulate presses); the wall's options without a task,
    or a selection with it, are refused."""
    from hybrid_drake.tasks.contact_tasks import TASKS

    given = [f"--{name}" for name, value in surface.items() if value is not None]
    if task is None:
        if given:
            raise InputError(f"{', '.join(given)}: for a map in contact only; add --task (one of "
                             f"{', '.join(TASKS)})")
        return {}
    if selection is not None:
        raise InputError("--selection is for free space: in contact the task sets S (force along the wall's "
                         "normal, position along it)")
    return {"task": task, **surface_keywords(**surface)}
