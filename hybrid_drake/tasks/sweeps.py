"""Sweeps of simulations: how often does each scheme keep contact and hold the
force when the wall, the sensor and the gains vary?

A sweep is a list of points, each a small picklable ``SweepPoint`` (task,
robot — a name or a ``Robot``, which carries a robot file's path and package
folders —, scheme, the base gains, the varied parameters by name, its own
seed) from which a worker builds its own diagram (Drake diagrams do not
pickle).  The base gains are resolved once, by the caller (a gains file,
gains tuned for the arm): a worker never tunes; the varied gains apply on
top of them.  Points run
here, on a process pool, or on any ``concurrent.futures.Executor`` (a Dask
client's ``get_executor()``, Ray's, a site's own).  Each finished point is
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

import dataclasses
import hashlib
import itertools
import json
import math
import time
import traceback
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from hybrid_drake.runs import worker_pool


@dataclass(frozen=True)
class Parameter:
    """A parameter a sweep can vary: what it sets (``target``: a keyword of
    ``make_task``, a field of the ``ToolTip``, of the ``SensorOptions`` or of
    the ``HybridGains``, a scale of the position gains, one joint's position
    gain, or the simulation's time step) and the values it takes."""

    name: str
    target: str                  # task, tool, sensor, gains, scale, joint, simulation
    key: str                     # the keyword or field it sets (scale, joint: kp, kv or both)
    unit: str
    help: str
    domain: str = "any"          # any, >= 0 or > 0: START and STOP are checked against it
    joint: int | None = None     # target joint: the joint's index (0-based)
    tasks: tuple | None = None   # the tasks that use it (None: every task)

    @property
    def description(self) -> str:
        return f"{self.help}{f' ({self.unit})' if self.unit else ''}"


def _parameters() -> dict:
    table = [
        Parameter("stiffness", "task", "stiffness", "N/m", "contact stiffness at f_d", "> 0"),
        Parameter("friction", "task", "friction", "", "wall friction coefficient", ">= 0"),
        Parameter("force", "task", "force", "N", "desired normal force f_d", "> 0"),
        Parameter("slide", "task", "slide", "m", "wall-slide: how far the tip slides along the wall",
                  tasks=("wall-slide",)),
        Parameter("gap", "task", "gap", "m", "approach: how far off the wall it starts", ">= 0",
                  tasks=("approach",)),
        Parameter("wall_angle", "task", "wall_angle_deg", "deg", "the wall normal's angle from the x axis "
                  "(wall-slide, approach)", tasks=("wall-slide", "approach")),
        Parameter("duration", "task", "duration", "s", "seconds of the task's timeline simulated", "> 0"),
        Parameter("tool_radius", "tool", "radius", "m", "the spherical tool tip's radius", "> 0"),
        Parameter("tool_friction", "tool", "friction", "", "the tool tip's friction coefficient", ">= 0"),
        Parameter("time_constant", "sensor", "time_constant", "s", "force sensor filter time constant", "> 0"),
        Parameter("noise", "sensor", "noise_std", "N", "force sensor noise standard deviation", ">= 0"),
        Parameter("bias", "sensor", "bias", "N", "force sensor bias along the wall's normal"),
        Parameter("force_kf", "gains", "force_kf", "N/N", "force law proportional gain", ">= 0"),
        Parameter("force_ki", "gains", "force_ki", "1/s", "force law integral gain", ">= 0"),
        Parameter("force_kd", "gains", "force_kd", "N·s/m", "force law active damping", ">= 0"),
        Parameter("force_integral_limit", "gains", "force_integral_limit", "N", "clamp of the force integral",
                  "> 0"),
        Parameter("force_integral_contact_fraction", "gains", "force_integral_contact_fraction", "",
                  "of f_d: the force integrates only above it (below 1)", ">= 0"),
        Parameter("force_contact_loss_time", "gains", "force_contact_loss_time", "s",
                  "contact lost this long: the force law stops pushing", ">= 0"),
        Parameter("position_gain_scale", "scale", "both", "", "scale of the robot's position gains Kp and Kv",
                  ">= 0"),
        Parameter("kp_scale", "scale", "kp", "", "scale of the robot's position gains Kp", ">= 0"),
        Parameter("kv_scale", "scale", "kv", "", "scale of the robot's velocity gains Kv", ">= 0"),
        *(Parameter(f"{key}{j + 1}", "joint", key, unit, f"joint {j + 1}'s {label} (before any scale)", ">= 0", j)
          for key, unit, label in (("kp", "N·m/rad", "Kp"), ("kv", "N·m·s/rad", "Kv")) for j in range(MAX_JOINTS)),
        Parameter("time_step", "simulation", "time_step", "s", "plant and controller period", "> 0"),
    ]
    return {p.name: p for p in table}


MAX_JOINTS = 7                  # kp1..kp7, kv1..kv7: the arms here have at most seven joints
PARAMETERS = _parameters()     # name -> Parameter: everything a sweep can vary, and how it is applied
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
    domain = PARAMETERS[name].domain
    if (domain == "> 0" and min(start, stop) <= 0) or (domain == ">= 0" and min(start, stop) < 0):
        raise ValueError(f"--vary {name}: its values must be {domain}, got {spec!r}")
    return ParameterRange(name, start, stop, count, log)


def _joint_count(robot) -> int:
    from hybrid_drake.diagrams import MakeArmPlant

    return MakeArmPlant(robot).num_velocities()


def _per_joint(gain, joints: int):
    """A gain as one entry per joint (a uniform scalar broadcast), or the
    matrix itself."""
    gain = np.asarray(gain, dtype=float)
    return [float(gain)] * joints if gain.ndim == 0 else gain.tolist() if gain.ndim == 1 else gain


def robot_name(robot) -> str:
    """A robot's name (a robot file's: its path), as records give it."""
    return robot if isinstance(robot, str) else robot.name


def _robot_label(robot) -> str:
    """A robot in a message: its name, or a robot file's file name."""
    from hybrid_drake.models import ROBOTS

    name = robot_name(robot)
    return name if name in ROBOTS else Path(name).name


def check_parameters(names, robot) -> None:
    """The varied parameters apply to ``robot`` (a name or a ``Robot``; a
    joint's gain needs the joint); ValueError, one line."""

    joints = _joint_count(robot)
    for name in names:
        joint = PARAMETERS[name].joint
        if joint is not None and joint >= joints:
            raise ValueError(f"--vary {name}: the {_robot_label(robot)} arm has {joints} joints")


def check_task_parameters(names, task: str) -> None:
    """The varied parameters are ones ``task`` uses (``gap`` moves only the
    approach's start, ``slide`` only the wall-slide's path); ValueError, one
    line."""
    for name in names:
        tasks = PARAMETERS[name].tasks
        if tasks is not None and task not in tasks:
            raise ValueError(f"--vary {name}: task {task} does not use it (only {', '.join(tasks)})")


def point_setup(point: "SweepPoint"):
    """(task, gains, time step) of a point: the task's defaults, the point's
    base gains (``SweepPoint.gains``; without them the robot's task gains)
    and 1 ms, with each varied parameter applied as PARAMETERS says (a
    joint's gain replaces the base's, then the scales multiply)."""
    from hybrid_drake.blocks.sensing import SensorOptions
    from hybrid_drake.tasks.contact_tasks import make_task, task_gains
    from hybrid_drake.tasks.scenarios import ToolTip
    from hybrid_drake.tasks.tuning import gains_from_json

    settings: dict = {target: {} for target in ("task", "tool", "sensor", "gains", "scale", "joint", "simulation")}
    for name, value in point.parameters:
        parameter = PARAMETERS[name]
        settings[parameter.target][(parameter.key, parameter.joint) if parameter.joint is not None
                                   else parameter.key] = value
    bias = settings["sensor"].pop("bias", None)
    sensor = SensorOptions(**settings["sensor"], seed=point.seed % (2 ** 31), kind=point.sensor)
    task = make_task(point.task, point.robot, **{"duration": point.duration, **settings["task"]}, sensor=sensor,
                     tool=ToolTip(**settings["tool"]) if settings["tool"] else None)
    if bias is not None:
        sensor.bias = bias * np.abs(task.normal)
    gains = gains_from_json(point.gains) if point.gains is not None else task_gains(point.robot)
    joints = _joint_count(point.robot)
    position = {"kp": _per_joint(gains.kp, joints), "kv": _per_joint(gains.kv, joints)}
    for (key, joint), value in settings["joint"].items():
        if isinstance(position[key], np.ndarray):
            raise ValueError(f"--vary {key}{joint + 1}: the {_robot_label(point.robot)} arm's {key} is a matrix; "
                             f"vary {key}_scale")
        position[key][joint] = value
    both = settings["scale"].get("both", 1.0)
    for key in position:
        scale = both * settings["scale"].get(key, 1.0)
        position[key] = scale * position[key] if isinstance(position[key], np.ndarray) else \
            tuple(scale * k for k in position[key])
    gains = dataclasses.replace(gains, **position, **settings["gains"])
    return task, gains, settings["simulation"].get("time_step", 1e-3)


@dataclass(frozen=True)
class SweepPoint:
    """One simulation of a sweep (picklable): ``robot`` a name or a
    ``Robot``; ``gains`` the base gains as ``gains_to_json`` gives them (None:
    the robot's task gains), the varied gains applied on top."""

    index: int
    task: str
    robot: object
    scheme: str
    parameters: tuple            # ((name, value), ...)
    seed: int
    duration: float | None = None
    gains: dict | None = None
    engine: str = "fused"        # the controller's (the same law either way: not part of the key)
    sensor: str = "wrist"        # SensorOptions.kind (part of the key, left out at the wrist's: old keys stay)

    def description(self) -> dict:
        """Every setting of the run (all but its place in the sweep's list)."""
        return {name: value for name, value in dataclasses.asdict(self).items()
                if name not in ("index", "engine") and not (name == "sensor" and value == "wrist")}

    def key(self) -> str:
        """A hash of ``description``: the same for the same run, whatever
        sweep it belongs to."""
        text = json.dumps(self.description(), sort_keys=True, default=_jsonable)
        return hashlib.sha256(text.encode()).hexdigest()[:20]


def _jsonable(value):
    """numpy arrays and numbers, tuples' other contents: as JSON can hold them."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return repr(value)


def point_seed(sweep_seed: int, index: int) -> int:
    """The point's own seed: from the sweep seed and the point's index only."""
    return int(np.random.SeedSequence([int(sweep_seed), int(index)]).generate_state(1)[0])


def sweep_points(task: str, robot, schemes: Sequence[str], ranges: Sequence[ParameterRange],
                 samples: int | None = None, seed: int = 0, duration: float | None = None,
                 gains: Mapping | None = None, engine: str = "fused", sensor: str = "wrist") -> list[SweepPoint]:
    """Every combination of the ranges' values (or ``samples`` seeded random
    draws within them), for each scheme; ``gains``: each scheme's base gains
    (scheme → ``HybridGains`` or its ``gains_to_json`` dict; a scheme without
    them, or None: the robot's task gains); ``engine``: the controller's
    (``build_task_simulation``); ``sensor``: the force sensor's kind
    (``SensorOptions.kind``)."""
    from hybrid_drake.tasks.tuning import gains_to_json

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
            points.append(SweepPoint(index, task, robot, scheme, tuple(combination), point_seed(seed, index),
                                     duration, base.get(scheme), engine, sensor))
    return points


def run_point(point: SweepPoint) -> dict:
    """Simulates one point and returns its record (the point, the gains it
    simulated and its figures of merit); a failure is a record with its
    one-line error."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, run_task
    from hybrid_drake.tasks.tuning import gains_to_json

    values = dict(point.parameters)
    record = {"index": point.index, "key": point.key(), "scheme": point.scheme, "task": point.task,
              "robot": robot_name(point.robot), "seed": point.seed, "duration": point.duration, "parameters": values}
    start = time.perf_counter()
    try:
        task, gains, time_step = point_setup(point)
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
            "error": None,
        })
    except Exception as error:            # recorded, and the sweep goes on
        record.update({"error": f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}",
                       "traceback_tail": traceback.format_exc().splitlines()[-1]})
    record["seconds"] = time.perf_counter() - start
    for name, value in _as_json(point.description()).items():     # every setting, for check_records' message
        record.setdefault(name, value)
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


_SETTING_NAMES = {"parameters": "the --vary values", "duration": "--duration", "seed": "the point's seed "
                  "(--seed, or its place in the --vary grid)", "scheme": "--scheme", "task": "--task",
                  "robot": "--robot"}


def _as_json(value):
    return json.loads(json.dumps(value, default=_jsonable))


def _difference(record: dict, point: SweepPoint | None, count: int) -> str:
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
    description = _as_json(point.description())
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


def check_records(points: Sequence[SweepPoint], records_path, *, resume: bool = False,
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


def run_sweep(points: Sequence[SweepPoint], records_path, *, resume: bool = False, overwrite: bool = False,
              workers: int = 1, executor: Executor | None = None,
              progress: Callable[[int, int], None] | None = None) -> SweepRun:
    """Runs the points not yet recorded in ``records_path`` (JSON Lines),
    appending each record as it completes: with ``resume`` the points whose
    key is not there yet, else all (``overwrite`` replaces records already
    there, which are refused otherwise; ``check_records``).  On a pool of
    ``workers`` processes, on ``executor`` if given, else here.  An
    interrupt (KeyboardInterrupt, ``Terminated``) writes every run finished,
    cancels the others, stops the pool's workers and propagates."""
    from hybrid_drake.runs import signals_deferred

    records_path = Path(records_path)
    done = check_records(points, records_path, resume=resume, overwrite=overwrite)
    records_path.parent.mkdir(parents=True, exist_ok=True)
    if not done:
        records_path.write_text("")
    todo = [p for p in points if p.key() not in done]
    run = SweepRun(skipped=len(points) - len(todo))
    total = len(todo)
    with open(records_path, "a") as stream:
        def keep(record):
            stream.write(json.dumps(record) + "\n")
            stream.flush()
            run.ran += 1
            if progress is not None:
                progress(run.ran, total)

        if executor is not None:
            _run_on(executor, todo, keep)
        elif workers > 1 and len(todo) > 1:
            with worker_pool(min(workers, len(todo))) as pool:
                _run_on(pool, todo, keep)
        else:
            for point in todo:
                record = run_point(point)
                with signals_deferred():
                    keep(record)
    run.records = sorted(read_records(records_path), key=lambda r: r["index"])
    return run


def _run_on(executor: Executor, todo: Sequence[SweepPoint], keep: Callable[[dict], None]) -> None:
    """Each point on ``executor``, each record kept as it completes; on an
    interrupt, the runs finished but not yet kept are kept, the rest
    cancelled."""
    from hybrid_drake.runs import signals_deferred

    futures = [executor.submit(run_point, point) for point in todo]
    kept: set = set()
    try:
        for future in as_completed(futures):
            record = future.result()
            with signals_deferred():            # a record is written whole and counted once
                keep(record)
                kept.add(future)
    except KeyboardInterrupt:
        for future in futures:
            future.cancel()
        for future in futures:
            if future not in kept and future.done() and not future.cancelled() and future.exception() is None:
                keep(future.result())
        raise


MAX_PAIR_VALUES = 50           # a parameter with more distinct values (random draws) gets no pair table


def summarize(records: Sequence[dict]) -> dict:
    """Success rate per scheme, overall, against each varied parameter's
    values and, for each pair of varied parameters, on the grid of their
    values (``by_pair``: the two value lists and success-rate and run-count
    matrices, rows the first parameter, null where no run; only parameters
    with at most MAX_PAIR_VALUES distinct values, as a grid sweep has) —
    from the records alone."""
    summary: dict = {}
    for record in records:
        scheme = summary.setdefault(record["scheme"], {"runs": 0, "succeeded": 0, "failed_to_run": 0,
                                                       "by_parameter": {}, "by_pair": {}})
        scheme["runs"] += 1
        scheme["succeeded"] += int(succeeded(record))
        scheme["failed_to_run"] += int(record.get("error") is not None)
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
