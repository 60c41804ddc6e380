"""A sweep's checks before it runs (its ranges against the task and the
arm, its size and its longest, finest run) and the Dask cluster it may run
on (``dask_client``)."""

from __future__ import annotations

import math

from hybrid_drake.application.inputs import InputError, duration

MAX_SWEEP_POINTS = 100000
SWEEP_TIME_STEP = 1e-3          # s: a sweep's period unless it varies time_step; its default gains are for it


def sweep_ranges(vary, task: str, robot, samples: int | None) -> list:
    """The ``ParameterRange`` of each --vary text, checked: a known task, at
    least one range, each parameter once and one the task and the arm have;
    ``samples`` (random draws) at least 1."""
    from hybrid_drake.tasks.contact_tasks import TASKS
    from hybrid_drake.studies.run_description import check_parameters, check_task_parameters
    from hybrid_drake.studies.sweeps import parse_parameter_range

    if task not in TASKS:
        raise InputError(f"unknown task {task!r}; choose one of {', '.join(TASKS)}")
    if not vary:
        raise InputError("--vary: give at least one parameter range, e.g. --vary friction=0:0.5:6")
    ranges = [parse_parameter_range(text) for text in vary]
    if len({r.name for r in ranges}) != len(ranges):
        raise InputError("--vary: each parameter at most once")
    check_task_parameters([r.name for r in ranges], task)
    check_parameters([r.name for r in ranges], robot)
    if samples is not None and samples < 1:
        raise InputError(f"--samples must be at least 1, got {samples}")
    return ranges


def check_sweep_size(ranges, schemes: int, samples: int | None, seconds: float | None, task: str) -> None:
    """Refuses a sweep whose longest, finest run is too long (``duration``)
    or that has more than MAX_SWEEP_POINTS runs over its ``schemes``."""
    varied = {r.name: r for r in ranges}
    if seconds is not None or "duration" in varied or "time_step" in varied:   # the longest, finest run
        longest = max(varied["duration"].start, varied["duration"].stop) if "duration" in varied else seconds
        finest = min(varied["time_step"].start, varied["time_step"].stop) if "time_step" in varied else SWEEP_TIME_STEP
        duration(longest, task, finest)
    count = schemes * (samples or math.prod(r.count for r in ranges))
    if count > MAX_SWEEP_POINTS:
        raise InputError(f"the sweep has {count} runs; at most {MAX_SWEEP_POINTS}")


def dask_client(address: str):
    """A Dask distributed client of the cluster at ``address``; one-line
    errors when Dask is missing or the scheduler cannot be reached."""
    try:
        from distributed import Client
    except ImportError:
        raise InputError('--scheduler needs Dask: pip install "hybrid-drake[dask]"') from None
    try:
        return Client(address, timeout=5)
    except (OSError, TimeoutError) as error:
        raise InputError(f"--scheduler: cannot reach {address}: {error}") from None
