"""Names of the task rows: Drake's spatial-velocity order [ω; v].

The bottom floor of ``hybrid_drake.blocks``: selection, the junctions,
kinematics and the null-space blocks all name task rows the same way, so the
names live here and import nothing of the package.  A task row is one of
``rx ry rz x y z`` (or its index 0…5): rotation about, then translation
along, the world axes, in the order of ``CalcJacobianSpatialVelocity``.
"""

from __future__ import annotations

from typing import Sequence

SPATIAL_AXES = ("rx", "ry", "rz", "x", "y", "z")
TRANSLATIONAL_AXES = SPATIAL_AXES[3:]
_AXIS_INDEX = {name: index for index, name in enumerate(SPATIAL_AXES)}


def task_axis_indices(task_axes: Sequence) -> tuple[int, ...]:
    """Spatial row indices (0…5 = rx, ry, rz, x, y, z: Drake's [ω; v] order,
    world axes) of the task space, in the order given."""
    indices = []
    for axis in task_axes:
        index = _AXIS_INDEX.get(axis, axis) if isinstance(axis, str) else axis
        if isinstance(index, str) or int(index) != index or not 0 <= int(index) <= 5:
            raise ValueError(f"task axis {axis!r} is not one of {', '.join(SPATIAL_AXES)} (0…5)")
        indices.append(int(index))
    if len(set(indices)) != len(indices) or not indices:
        raise ValueError(f"task axes must be distinct and non-empty, got {list(task_axes)}")
    return tuple(indices)


def rotational_rows(task_axes: Sequence) -> list[int]:
    """Positions, within the task rows, of the rotational ones."""
    return [i for i, axis in enumerate(task_axis_indices(task_axes)) if axis < 3]
