"""Values read from text and checked: numbers, ranges, selections, the
schemes, the time step, the duration and the workers; the size limits a run
must keep; ``InputError``, the one-line refusal of bad input."""

from __future__ import annotations

import math
import sys

import numpy as np

from hybrid_drake.blocks.selection import selection_matrix, validate_projection
from hybrid_drake.runs import capped_workers
from hybrid_drake.schemes import SCHEMES, check_scheme

# Size limits: larger runs are refused (memory and time grow with them).
MAX_DURATION = 3600.0           # s simulated
MAX_STEPS = 3_600_000           # simulated time steps (3600 s at 1 ms)
MAX_POINTS = 100_000            # root-locus configurations per scheme
MAX_SAMPLES = 1000              # stability equilibria per scheme


class InputError(ValueError):
    """Bad command-line input; reported as one line."""


def parse_numbers(text: str, name: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part.strip() != ""]
    except ValueError:
        raise InputError(f"{name} must be comma-separated numbers, got {text!r}") from None
    if not values:
        raise InputError(f"{name} is empty")
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{name} contains NaN or infinity: {text!r}")
    return values


def parse_range(text: str, name: str = "--theta2", max_steps: int = MAX_POINTS) -> np.ndarray:
    """START:STOP:STEPS (degrees; 1 ≤ STEPS ≤ ``max_steps`` points, ends included)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise InputError(f"{name} must be START:STOP:STEPS, got {text!r}")
    start, stop = parse_numbers(parts[0], f"{name} START")[0], parse_numbers(parts[1], f"{name} STOP")[0]
    try:
        steps = int(parts[2])
    except ValueError:
        raise InputError(f"{name} STEPS must be a whole number, got {parts[2]!r}") from None
    if steps < 1:
        raise InputError(f"{name} STEPS must be at least 1, got {steps}")
    if steps > max_steps:
        raise InputError(f"{name} STEPS must be at most {max_steps}, got {steps}")
    return np.linspace(start, stop, steps)


def parse_selection(text: str, frame_deg: float = 0.0) -> np.ndarray:
    """'0,1' → diag(0, 1) in a task frame rotated by ``frame_deg`` about z;
    'a,b;c,d' → the full matrix in world axes (validated as a projection;
    a frame angle is refused with it, since it would be ignored)."""
    if ";" in text:
        if frame_deg != 0.0:
            raise InputError("--frame-angle rotates a diagonal --selection only; a matrix --selection is "
                             "already in world axes (write R diag(s) Rᵀ)")
        rows = [parse_numbers(row, "--selection row") for row in text.split(";")]
        if len({len(r) for r in rows}) != 1:
            raise InputError("--selection rows have different lengths")
        return validate_projection(np.array(rows), name="--selection")
    axes = parse_numbers(text, "--selection")
    angle = math.radians(frame_deg)
    R = None
    if frame_deg != 0.0:
        if len(axes) != 2:
            raise InputError("--frame-angle rotates a planar (2-axis) task frame only")
        R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    return selection_matrix(axes, R)


def require_position_axis(selection: np.ndarray) -> None:
    """S = 0 in free space: no feedback at all, every root structural."""
    if not np.any(np.abs(selection) > 1e-12):
        raise InputError("--selection selects no position-controlled axis (S = 0): in free space the loop then "
                         "has no feedback and every eigenvalue is a structural zero; select at least one axis")


def finite(value: float, name: str) -> float:
    if not math.isfinite(value):
        raise InputError(f"{name} must be finite, got {value}")
    return value


def time_step(value: float, allow_zero: bool) -> float:
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise InputError(f"--time-step must be {'>= 0' if allow_zero else '> 0'} s, got {value}")
    return float(value)


def schemes(text: str) -> list[str]:
    """'all', one scheme, or a comma list (duplicates dropped)."""
    if text.strip() == "all":
        return list(SCHEMES)
    names = [name.strip() for name in text.split(",")]
    if not all(names):
        raise InputError(f"--scheme has an empty entry: {text!r}")
    return list(dict.fromkeys(check_scheme(name) for name in names))


def workers(requested: int) -> int:
    """--workers N (0: every core), capped at the cores the run may use
    (more processes than cores only compete for them), said in one line."""
    if requested < 0:
        raise InputError(f"--workers must be >= 0, got {requested}")
    count, note = capped_workers(requested)
    if note:
        print(f"hybrid-drake: note: {note}", file=sys.stderr)
    return count


def duration(seconds: float | None, task: str, step: float) -> float:
    """The simulated time (the task's whole timeline for None), within
    MAX_DURATION and MAX_STEPS."""
    from hybrid_drake.tasks.contact_tasks import NOMINAL_DURATION, TASKS

    if task not in NOMINAL_DURATION:
        raise InputError(f"unknown task {task!r}; choose one of {', '.join(TASKS)}")
    seconds = NOMINAL_DURATION[task] if seconds is None else seconds
    if not (math.isfinite(seconds) and seconds > 0):
        raise InputError(f"--duration must be > 0 s, got {seconds}")
    if seconds > MAX_DURATION:
        raise InputError(f"--duration must be at most {MAX_DURATION:g} s, got {seconds:g}")
    if step >= seconds:
        raise InputError(f"--time-step ({step:g} s) must be shorter than --duration ({seconds:g} s)")
    steps = seconds / step
    if steps > MAX_STEPS:
        raise InputError(f"--duration / --time-step is {steps:.3g} steps; at most {MAX_STEPS} are allowed")
    return float(seconds)
