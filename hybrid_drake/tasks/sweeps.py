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

    @property
    def description(self) -> str:
        return f"{self.help}{f' ({self.unit})' if self.unit else ''}"


def _parameters() -> dict:
    table = [
        Parameter("stiffness", "task", "stiffness", "N/m", "contact stiffness at f_d", "> 0"),
        Parameter("friction", "task", "friction", "", "wall friction coefficient", ">= 0"),
        Parameter("force", "task", "force", "N", "desired normal force f_d", "> 0"),
        Parameter("slide", "task", "slide", "m", "wall-slide: how far the tip slides along the wall"),
        Parameter("gap", "task", "gap", "m", "approach: how far off the wall it starts", ">= 0"),
        Parameter("wall_angle", "task", "wall_angle_deg", "deg", "the wall normal's angle from the x axis "
                  "(wall-slide, approach)"),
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


def check_parameters(names, robot: str) -> None:
    """The varied parameters apply to ``robot`` (a joint's gain needs the
    joint); ValueError, one line."""

    joints = _joint_count(robot)
    for name in names:
        joint = PARAMETERS[name].joint
        if joint is not None and joint >= joints:
            raise ValueError(f"--vary {name}: the {robot} arm has {joints} joints")


def point_setup(point: "SweepPoint"):
    """(task, gains, time step) of a point: the task's defaults, the robot's
    task gains and 1 ms, with each varied parameter applied as PARAMETERS
    says (a joint's gain replaces the robot's, then the scales multiply)."""
    from hybrid_drake.blocks.sensing import SensorOptions
    from hybrid_drake.tasks.contact_tasks import make_task, task_gains
    from hybrid_drake.tasks.scenarios import ToolTip

    settings: dict = {target: {} for target in ("task", "tool", "sensor", "gains", "scale", "joint", "simulation")}
    for name, value in point.parameters:
        parameter = PARAMETERS[name]
        settings[parameter.target][(parameter.key, parameter.joint) if parameter.joint is not None
                                   else parameter.key] = value
    bias = settings["sensor"].pop("bias", None)
    sensor = SensorOptions(**settings["sensor"], seed=point.seed % (2 ** 31))
    task = make_task(point.task, point.robot, **{"duration": point.duration, **settings["task"]}, sensor=sensor,
                     tool=ToolTip(**settings["tool"]) if settings["tool"] else None)
    if bias is not None:
        sensor.bias = bias * np.abs(task.normal)
    gains = task_gains(point.robot)
    joints = _joint_count(point.robot)
    position = {"kp": _per_joint(gains.kp, joints), "kv": _per_joint(gains.kv, joints)}
    for (key, joint), value in settings["joint"].items():
        if isinstance(position[key], np.ndarray):
            raise ValueError(f"--vary {key}{joint + 1}: the {point.robot} arm's {key} is a matrix; vary {key}_scale")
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
    """One simulation of a sweep (picklable)."""

    index: int
    task: str
    robot: str
    scheme: str
    parameters: tuple            # ((name, value), ...)
    seed: int
    duration: float | None = None
    engine: str = "fused"        # the controller's (the same law either way: not part of the key)

    def key(self) -> str:
        return json.dumps([self.scheme, list(self.parameters)], sort_keys=True)


def point_seed(sweep_seed: int, index: int) -> int:
    """The point's own seed: from the sweep seed and the point's index only."""
    return int(np.random.SeedSequence([int(sweep_seed), int(index)]).generate_state(1)[0])


def sweep_points(task: str, robot: str, schemes: Sequence[str], ranges: Sequence[ParameterRange],
                 samples: int | None = None, seed: int = 0, duration: float | None = None,
                 engine: str = "fused") -> list[SweepPoint]:
    """Every combination of the ranges' values (or ``samples`` seeded random
    draws within them), for each scheme; ``engine``: the controller's
    (``build_task_simulation``)."""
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
                                     duration, engine))
    return points


def run_point(point: SweepPoint) -> dict:
    """Simulates one point and returns its record (figures of merit and the
    point); a failure is a record with its one-line error."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, run_task

    values = dict(point.parameters)
    record = {"index": point.index, "scheme": point.scheme, "task": point.task, "robot": point.robot,
              "seed": point.seed, "parameters": values}
    start = time.perf_counter()
    try:
        task, gains, time_step = point_setup(point)
        result = run_task(build_task_simulation(task, point.scheme, gains, time_step, engine=point.engine))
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
