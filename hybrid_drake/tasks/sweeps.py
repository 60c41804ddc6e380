"""Sweeps of simulations: how often does each scheme keep contact and hold the
force when the wall, the sensor and the gains vary?

A sweep is a list of points, each a small picklable ``SweepPoint`` (task,
robot, scheme, the varied parameters by name, its own seed) from which a
worker builds its own diagram (Drake diagrams do not pickle).  Points run
here, on a process pool, or on any ``concurrent.futures.Executor`` (a Dask
client's ``get_executor()``, Ray's, a site's own).  Each finished point is
appended to a JSON Lines file at once (one record a line, flushed), so a
sweep killed at any moment loses at most the points in flight; ``resume``
skips the points already recorded, and a half-written last line is dropped
and redone.  The same seed gives the same records whatever the number of
workers and the order they finish in: a point's seed derives from the sweep
seed and the point's index.  The summary is computed from the records alone.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
import traceback
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

# Parameters a sweep can vary, by name: what they set and their unit.
PARAMETERS = {
    "stiffness": "contact stiffness at f_d (N/m)",
    "friction": "wall friction coefficient",
    "noise": "force sensor noise standard deviation (N)",
    "bias": "force sensor bias along the normal (N)",
    "force": "desired normal force f_d (N)",
    "force_kf": "force law proportional gain (N/N)",
    "force_ki": "force law integral gain (1/s)",
    "force_kd": "force law active damping (N·s/m)",
    "position_gain_scale": "scale of the position gains Kp and Kv",
}
SUCCESS_FORCE_ERROR = 0.05      # a run succeeds: no divergence, contact kept, steady force error ≤ 5 %


@dataclass(frozen=True)
class ParameterRange:
    """``name=START:STOP[:log]:COUNT`` — COUNT values from START to STOP,
    linearly or (``log``) geometrically spaced."""

    name: str
    start: float
    stop: float
    count: int
    log: bool = False

    @property
    def values(self) -> np.ndarray:
        if self.log:
            return np.geomspace(self.start, self.stop, self.count)
        return np.linspace(self.start, self.stop, self.count)

    def draw(self, rng: np.random.Generator) -> float:
        """A random value in the range (log-uniform for ``log``)."""
        if self.log:
            return float(math.exp(rng.uniform(math.log(self.start), math.log(self.stop))))
        return float(rng.uniform(self.start, self.stop))


def parse_parameter_range(text: str) -> ParameterRange:
    """Parses ``name=START:STOP[:log]:COUNT``; raises ValueError (one line)."""
    name, _, spec = text.partition("=")
    name = name.strip()
    if name not in PARAMETERS:
        raise ValueError(f"--vary: unknown parameter {name!r}; choose one of {', '.join(PARAMETERS)}")
    parts = spec.split(":")
    log = len(parts) == 4 and parts[2] == "log"
    if len(parts) not in (3, 4) or (len(parts) == 4 and not log):
        raise ValueError(f"--vary {name}: expected START:STOP[:log]:COUNT, got {spec!r}")
    try:
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[-1])
    except ValueError:
        raise ValueError(f"--vary {name}: START and STOP must be numbers and COUNT a whole number, got {spec!r}") \
            from None
    if not (math.isfinite(start) and math.isfinite(stop)) or count < 1:
        raise ValueError(f"--vary {name}: finite START and STOP and COUNT ≥ 1 needed, got {spec!r}")
    if log and not (start > 0 and stop > 0):
        raise ValueError(f"--vary {name}: a log range needs START and STOP > 0, got {spec!r}")
    return ParameterRange(name, start, stop, count, log)


@dataclass(frozen=True)
class SweepPoint:
    """One simulation of a sweep (picklable)."""

    index: int
    task: str
    robot: str
    scheme: str
    parameters: tuple            # ((name, value), ...)
    seed: int
    duration: float | None = None

    def key(self) -> str:
        return json.dumps([self.scheme, list(self.parameters)], sort_keys=True)


def point_seed(sweep_seed: int, index: int) -> int:
    """The point's own seed: from the sweep seed and the point's index only."""
    return int(np.random.SeedSequence([int(sweep_seed), int(index)]).generate_state(1)[0])


def sweep_points(task: str, robot: str, schemes: Sequence[str], ranges: Sequence[ParameterRange],
                 samples: int | None = None, seed: int = 0, duration: float | None = None) -> list[SweepPoint]:
    """Every combination of the ranges' values (or ``samples`` seeded random
    draws within them), for each scheme."""
    if samples is None:
        combinations = list(itertools.product(*[[(r.name, float(v)) for v in r.values] for r in ranges]))
    else:
        rng = np.random.default_rng(int(seed))
        combinations = [tuple((r.name, r.draw(rng)) for r in ranges) for _ in range(int(samples))]
    points = []
    for scheme in schemes:
        for combination in combinations:
            index = len(points)
            points.append(SweepPoint(index, task, robot, scheme, tuple(combination), point_seed(seed, index),
                                     duration))
    return points


def run_point(point: SweepPoint) -> dict:
    """Simulates one point and returns its record (figures of merit and the
    point); a failure is a record with its one-line error."""
    from hybrid_drake.blocks.sensing import SensorOptions
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task, task_gains

    values = dict(point.parameters)
    record = {"index": point.index, "scheme": point.scheme, "task": point.task, "robot": point.robot,
              "seed": point.seed, "parameters": values}
    start = time.perf_counter()
    try:
        sensor = SensorOptions(noise_std=values.get("noise", 0.0), seed=point.seed % (2 ** 31))
        task = make_task(point.task, point.robot, values.get("force", 10.0), values.get("stiffness"),
                         point.duration, friction=values.get("friction"), sensor=sensor)
        if "bias" in values:
            sensor.bias = values["bias"] * np.abs(task.normal)
        gains = task_gains(point.robot)
        scale = values.get("position_gain_scale", 1.0)
        gains = dataclasses.replace(gains, kp=tuple(scale * k for k in gains.kp), kv=tuple(scale * k for k in gains.kv),
                                    **{k: values[k] for k in ("force_kf", "force_ki", "force_kd") if k in values})
        result = run_task(build_task_simulation(task, point.scheme, gains))
        record.update({
            "diverged": result.diverged, "divergence_reason": result.reason,
            "contact_lost": result.contact_lost, "contact_regained": result.contact_regained,
            "force_error_steady_rel": _clean(result.force_error_steady_rel),
            "tracking_rms_m": _clean(result.tracking_rms_m),
            "force_overshoot_rel": _clean(result.force_overshoot_rel),
            "peak_torque": [_clean(t) for t in result.peak_torque],
            "error": None,
        })
    except Exception as error:            # recorded, and the sweep goes on
        record.update({"error": f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}",
                       "traceback_tail": traceback.format_exc().splitlines()[-1]})
    record["seconds"] = time.perf_counter() - start
    return record


def _clean(x):
    return None if x is None or not math.isfinite(x) else float(x)


def succeeded(record: dict) -> bool:
    """No error, no divergence, contact never lost (after it was made), and the
    steady force error within SUCCESS_FORCE_ERROR."""
    error = record.get("force_error_steady_rel")
    return (record.get("error") is None and not record.get("diverged") and record.get("contact_lost") is None
            and error is not None and error <= SUCCESS_FORCE_ERROR)


def read_records(path: Path) -> list[dict]:
    """The complete records of a JSON Lines file; a half-written last line
    (a sweep killed while writing) is dropped from the file, to be redone."""
    path = Path(path)
    if not path.exists():
        return []
    lines = path.read_text().splitlines(keepends=True)
    records, kept = [], 0
    for line in lines:
        try:
            records.append(json.loads(line))
            kept += len(line)
        except json.JSONDecodeError:
            break
    if kept < sum(len(line) for line in lines):        # truncate the broken tail
        with open(path, "r+") as stream:
            stream.truncate(kept)
    return records


@dataclass
class SweepRun:
    """What ``run_sweep`` did."""

    records: list = field(default_factory=list)
    ran: int = 0
    skipped: int = 0


def run_sweep(points: Sequence[SweepPoint], records_path, *, resume: bool = False, workers: int = 1,
              executor: Executor | None = None, progress: Callable[[int, int], None] | None = None) -> SweepRun:
    """Runs the points not yet recorded in ``records_path`` (JSON Lines; all
    of them unless ``resume``), appending each record as it completes."""
    records_path = Path(records_path)
    records_path.parent.mkdir(parents=True, exist_ok=True)
    done = {r["index"] for r in read_records(records_path)} if resume else set()
    if not resume:
        records_path.write_text("")
    todo = [p for p in points if p.index not in done]
    run = SweepRun(skipped=len(points) - len(todo))
    own = executor is None and workers > 1 and len(todo) > 1
    pool = ProcessPoolExecutor(workers) if own else executor
    total, finished = len(todo), 0
    try:
        with open(records_path, "a") as stream:
            def keep(record):
                nonlocal finished
                stream.write(json.dumps(record) + "\n")
                stream.flush()
                finished += 1
                run.ran += 1
                if progress is not None:
                    progress(finished, total)

            if pool is None:
                for point in todo:
                    keep(run_point(point))
            else:
                futures = [pool.submit(run_point, point) for point in todo]
                for future in as_completed(futures):
                    keep(future.result())
    finally:
        if own:
            pool.shutdown()
    run.records = sorted(read_records(records_path), key=lambda r: r["index"])
    return run


def summarize(records: Sequence[dict]) -> dict:
    """Success rate per scheme, overall and against each varied parameter's
    values (from the records alone)."""
    summary: dict = {}
    for record in records:
        scheme = summary.setdefault(record["scheme"], {"runs": 0, "succeeded": 0, "failed_to_run": 0,
                                                       "by_parameter": {}})
        scheme["runs"] += 1
        scheme["succeeded"] += int(succeeded(record))
        scheme["failed_to_run"] += int(record.get("error") is not None)
        for name, value in record["parameters"].items():
            cell = scheme["by_parameter"].setdefault(name, {}).setdefault(f"{value:.6g}", [0, 0])
            cell[0] += int(succeeded(record))
            cell[1] += 1
    for scheme in summary.values():
        scheme["success_rate"] = scheme["succeeded"] / scheme["runs"] if scheme["runs"] else float("nan")
        scheme["by_parameter"] = {name: {value: {"success_rate": s / n, "runs": n} for value, (s, n) in
                                         sorted(cells.items(), key=lambda kv: float(kv[0]))}
                                  for name, cells in scheme["by_parameter"].items()}
    return summary
