"""Sweeps of simulations: how often does each scheme keep contact and hold the
force when the wall, the sensor and the gains vary?

A sweep is a list of points, each a run's picklable ``RunDescription``
(task, robot, scheme, the base gains, the varied parameters by name, its own
seed) from which a worker builds its own diagram (Drake diagrams do not
pickle).  The base gains are resolved once, by the caller (a gains file,
gains tuned for the arm): a worker never tunes; the varied gains apply on
top of them.  Points run
here, on a process pool, or on any ``concurrent.futures.Executor`` (a Dask
client's ``get_executor()``, Ray's, a site's own: ``runs.run_all``).  Each finished point is
appended to a JSON Lines file at once (one record a line, flushed), so a
sweep killed at any moment loses at most the points in flight; ``resume``
skips the points already recorded, and a half-written last line is dropped
and redone.  The same seed gives the same records whatever the number of
workers and the order they finish in: a point's seed derives from the sweep
seed and the point's index.  The summary is computed from the records alone.

A record carries its point's ``key``, a hash of the point's whole
description (task, robot, scheme, every varied value, seed, duration), so a
resume skips exactly the runs already made with the same settings, and
refuses records made with others (``check_records``).  Interrupted (Ctrl-C,
or SIGTERM under ``hybrid_drake.runs.sigterm_raises``), a sweep writes every
run finished, cancels the rest and ends its pool's workers at once.
"""

from __future__ import annotations

import itertools
import json
import math
import time
import traceback
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from hybrid_drake.runs import one_line_error, run_all
from hybrid_drake.tasks.contact_tasks import build_task_simulation, run_task
from hybrid_drake.studies.run_description import PARAMETERS, RunDescription, as_json, robot_name
from hybrid_drake.gains import gains_to_json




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
    domain = PARAMETERS[name].domain
    if (domain == "> 0" and min(start, stop) <= 0) or (domain == ">= 0" and min(start, stop) < 0):
        raise ValueError(f"--vary {name}: its values must be {domain}, got {spec!r}")
    return ParameterRange(name, start, stop, count, log)


def point_seed(sweep_seed: int, index: int) -> int:
    """The point's own seed: from the sweep seed and the point's index only."""
    return int(np.random.SeedSequence([int(sweep_seed), int(index)]).generate_state(1)[0])


def sweep_points(task: str, robot, schemes: Sequence[str], ranges: Sequence[ParameterRange],
                 samples: int | None = None, seed: int = 0, duration: float | None = None,
                 gains: Mapping | None = None, engine: str = "fused", sensor: str = "wrist",
                 faults=None, payload=None) -> list[RunDescription]:
    """Every combination of the ranges' values (or ``samples`` seeded random
    draws within them), for each scheme; ``gains``: each scheme's base gains
    (scheme → ``HybridGains`` or its ``gains_to_json`` dict; a scheme without
    them, or None: the robot's task gains); ``engine``: the controller's
    (``build_task_simulation``); ``sensor``: the force sensor's kind
    (``SensorOptions.kind``); ``faults``: its ``SensorFaults`` (None: none);
    ``payload``: the ``Payload`` on the tool of every run (None: none)."""
    base = {scheme: g if isinstance(g, dict) or g is None else gains_to_json(g) for scheme, g in (gains or {}).items()}
    if samples is None:
        combinations = list(itertools.product(*[[(r.name, float(v)) for v in r.values] for r in ranges]))
    else:
        rng = np.random.default_rng(int(seed))
        combinations = [tuple((r.name, r.draw(rng)) for r in ranges) for _ in range(int(samples))]
    points = []
    for scheme in schemes:
        for combination in combinations:
            index = len(points)
            points.append(RunDescription(index, task, robot, scheme, tuple(combination), point_seed(seed, index),
                                     duration, base.get(scheme), engine, sensor, faults=faults,
                                     payload=payload))
    return points


def run_point(point: RunDescription) -> dict:
    """Simulates one point and returns its record (the point, the gains it
    simulated and its figures of merit); a failure is a record with its
    one-line error."""
    values = dict(point.parameters)
    record = {"index": point.index, "key": point.key(), "scheme": point.scheme, "task": point.task,
              "robot": robot_name(point.robot), "seed": point.seed, "duration": point.duration, "parameters": values}
    if point.payload is not None:       # the base payload (a varied mass is among the parameters)
        record["payload"] = {"mass": point.payload.mass, "offset": list(point.payload.offset)}
    start = time.perf_counter()
    try:
        task, gains, time_step = point.setup()
        record["gains"] = gains_to_json(gains)          # as simulated: the base with the varied gains applied
        result = run_task(build_task_simulation(task, point.scheme, gains, time_step, engine=point.engine))
        record.update({
            "diverged": result.diverged, "divergence_reason": result.reason,
            "contact_lost": result.contact_lost, "contact_regained": result.contact_regained,
            "touched": result.touched, "ends_in_contact": result.ends_in_contact,
            "contact_episodes": [{"lost": lost, "regained": back} for lost, back in result.contact_episodes],
            "force_error_steady_rel": _clean(result.force_error_steady_rel),
            "measured_force_error_steady_rel": _clean(result.measured_force_error_steady_rel),
            "tracking_rms_m": _clean(result.tracking_rms_m),
            "force_overshoot_rel": _clean(result.force_overshoot_rel),
            "peak_torque": [_clean(t) for t in result.peak_torque],
            "limit_use": result.limit_use, "limits_exceeded": result.limits_exceeded,
            "problems": result.problems,
            "error": None,
        })
    except Exception as error:            # recorded, and the sweep goes on
        record.update({"error": one_line_error(error),
                       "traceback_tail": traceback.format_exc().splitlines()[-1]})
    record["seconds"] = time.perf_counter() - start
    for name, value in as_json(point.description()).items():     # every setting, for check_records' message
        record.setdefault(name, value)
    return record


def _clean(x):
    return None if x is None or not math.isfinite(x) else float(x)


def succeeded(record: dict) -> bool:
    """The run ran and found no problem (``problems == []``: no divergence,
    contact made and kept, the steady force error within
    ``problems.FORCE_ERROR_LIMIT``, no saturation, limit breach, chatter,
    limit cycle or still joint; ``hybrid_drake.tasks.problems``)."""
    return record.get("error") is None and record.get("problems") == []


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


_SETTING_NAMES = {"parameters": "the --vary values", "duration": "--duration", "seed": "the point's seed "
                  "(--seed, or its place in the --vary grid)", "scheme": "--scheme", "task": "--task",
                  "robot": "--robot"}


def _difference(record: dict, point: RunDescription | None, count: int) -> str:
    """The first setting in which a record differs from the sweep's point
    of the same index, in a few words."""
    if point is None:
        return f"run {record.get('index')} recorded, the sweep has {count} runs now"
    recorded, now = dict(record.get("parameters") or {}), dict(point.parameters)
    if set(recorded) != set(now):
        return f"--vary {', '.join(sorted(recorded)) or 'nothing'} recorded, {', '.join(sorted(now))} now"
    changed = {name: value for name, value in now.items() if recorded[name] != value}
    if changed:
        return (f"the --vary values: {_brief({name: recorded[name] for name in changed})} recorded, "
                f"{_brief(changed)} now")
    description = as_json(point.description())
    description["robot"] = robot_name(point.robot)          # the record names the arm; its model is in the key
    for name in [n for n in description if n not in ("parameters", "seed", "gains")] + ["seed"]:
        if record.get(name) != description[name]:
            return f"{_SETTING_NAMES.get(name, name)}: {_brief(record.get(name))} recorded, " \
                   f"{_brief(description[name])} now"
    return "the arm's model or the base gains (--robot file, --gains, --kp, --kv)"


def _brief(value) -> str:
    if isinstance(value, dict):
        return ", ".join(f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}" for k, v in value.items())
    return "all of the task" if value is None else f"{value:g}" if isinstance(value, float) else str(value)


def check_records(points: Sequence[RunDescription], records_path, *, resume: bool = False,
                  overwrite: bool = False) -> set:
    """The keys of the runs ``records_path`` already holds that a resume
    skips.  ValueError (one line): records there without ``resume`` or
    ``overwrite`` (nothing is wiped silently); a resume whose records were
    made with other settings than ``points``' (any record whose key no point
    has: its first differing setting is named); both flags."""
    records_path = Path(records_path)
    if resume and overwrite:
        raise ValueError("--resume continues the records, --overwrite replaces them: give one")
    records = read_records(records_path)
    if not records or overwrite:
        return set()
    if not resume:
        raise ValueError(f"{records_path} holds {len(records)} runs of an earlier sweep: --resume continues it, "
                         f"--overwrite replaces it, or choose another --out")
    keys = {point.key() for point in points}
    foreign = [record for record in records if record.get("key") not in keys]
    if foreign:
        by_index = {point.index: point for point in points}
        first = foreign[0]
        why = (_difference(first, by_index.get(first.get("index")), len(points)) if "key" in first
               else "they were made by an earlier version, without run keys")
        raise ValueError(f"--resume: {len(foreign)} of the {len(records)} runs in {records_path} were made with "
                         f"other settings ({why}); resume with the same options, or --overwrite")
    return {record["key"] for record in records}


def run_sweep(points: Sequence[RunDescription], records_path, *, resume: bool = False, overwrite: bool = False,
              workers: int = 1, executor: Executor | None = None,
              progress: Callable[[int, int], None] | None = None) -> SweepRun:
    """Runs the points not yet recorded in ``records_path`` (JSON Lines),
    appending each record as it completes: with ``resume`` the points whose
    key is not there yet, else all (``overwrite`` replaces records already
    there, which are refused otherwise; ``check_records``).  On a pool of
    ``workers`` processes, on ``executor`` if given, else here.  An
    interrupt (KeyboardInterrupt, ``Terminated``) writes every run finished,
    cancels the others, stops the pool's workers and propagates."""
    records_path = Path(records_path)
    done = check_records(points, records_path, resume=resume, overwrite=overwrite)
    records_path.parent.mkdir(parents=True, exist_ok=True)
    if not done:
        records_path.write_text("")
    todo = [p for p in points if p.key() not in done]
    run = SweepRun(skipped=len(points) - len(todo))
    with open(records_path, "a") as stream:
        def keep(index, record):
            stream.write(json.dumps(record) + "\n")
            stream.flush()
            run.ran += 1

        run_all(run_point, todo, keep, workers=workers, executor=executor, progress=progress)
    run.records = sorted(read_records(records_path), key=lambda r: r["index"])
    return run


MAX_PAIR_VALUES = 50           # a parameter with more distinct values (random draws) gets no pair table


def summarize(records: Sequence[dict]) -> dict:
    """Success rate per scheme (``succeeded``: no problem), how many runs
    had each kind of problem (``problems``: kind → runs), overall, against
    each varied parameter's values and, for each pair of varied parameters, on the grid of their
    values (``by_pair``: the two value lists and success-rate and run-count
    matrices, rows the first parameter, null where no run; only parameters
    with at most MAX_PAIR_VALUES distinct values, as a grid sweep has) —
    from the records alone."""
    summary: dict = {}
    for record in records:
        scheme = summary.setdefault(record["scheme"], {"runs": 0, "succeeded": 0, "failed_to_run": 0,
                                                       "problems": {}, "by_parameter": {}, "by_pair": {}})
        scheme["runs"] += 1
        scheme["succeeded"] += int(succeeded(record))
        scheme["failed_to_run"] += int(record.get("error") is not None)
        for kind in dict.fromkeys(p["kind"] for p in record.get("problems") or []):
            scheme["problems"][kind] = scheme["problems"].get(kind, 0) + 1
        for name, value in record["parameters"].items():
            cell = scheme["by_parameter"].setdefault(name, {}).setdefault(f"{value:.6g}", [0, 0])
            cell[0] += int(succeeded(record))
            cell[1] += 1
        for (a, u), (b, v) in itertools.combinations(record["parameters"].items(), 2):
            cell = scheme["by_pair"].setdefault((a, b), {}).setdefault((f"{u:.6g}", f"{v:.6g}"), [0, 0])
            cell[0] += int(succeeded(record))
            cell[1] += 1
    for scheme in summary.values():
        scheme["success_rate"] = scheme["succeeded"] / scheme["runs"] if scheme["runs"] else float("nan")
        values = {name: sorted(cells, key=float) for name, cells in scheme["by_parameter"].items()}
        scheme["by_parameter"] = {name: {value: {"success_rate": s / n, "runs": n} for value, (s, n) in
                                         sorted(cells.items(), key=lambda kv: float(kv[0]))}
                                  for name, cells in scheme["by_parameter"].items()}
        scheme["by_pair"] = {f"{a},{b}": _pair_table(a, b, values[a], values[b], cells)
                             for (a, b), cells in scheme["by_pair"].items()
                             if len(values[a]) <= MAX_PAIR_VALUES and len(values[b]) <= MAX_PAIR_VALUES}
    return summary


def _pair_table(a: str, b: str, values_a, values_b, cells: dict) -> dict:
    runs = [[cells.get((u, v), [0, 0])[1] for v in values_b] for u in values_a]
    rates = [[cells[u, v][0] / cells[u, v][1] if (u, v) in cells else None for v in values_b] for u in values_a]
    return {a: [float(u) for u in values_a], b: [float(v) for v in values_b], "success_rate": rates, "runs": runs}
