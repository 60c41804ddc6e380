"""Stability maps: where in the workspace is a scheme stable?

The free-space closed loop of a scheme (as ``root-locus`` builds it: x_d the
tip, at rest, Case 2's meaning of "free space") is linearized on an N × N
grid of two joints, the others held at given angles.  Each cell holds the
largest real part of the roots (continuous loop) or the largest |z|
(discrete loop at ``time_step``); structural roots are deflated as
everywhere (``analysis.linearization``).  The stability boundary is the zero
(unit-circle) contour of the map.

In contact (``task=``), each grid configuration q gets the task's wall moved
so that the tool touches it there (the task's normal, pressing f_d:
``Task.touching_at``); the loop — arm, wall, sensor filter, force law — is
brought to equilibrium by Newton's method and linearized as
``contact_stability`` does at a path point.  The wall's placement is a
parameter of the converted diagram's context, so one build and one
AutoDiffXd conversion per worker serve the whole map.  Where no equilibrium
is found (out of reach, singular) the cell is NaN.
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from hybrid_drake.analysis.linearization import ClosedLoopLinearizer
from hybrid_drake.diagrams import BuildClosedLoop, HybridGains

MAX_GRID = 301


@dataclass
class StabilityMap:
    """One scheme's map: ``values[i, j]`` at joint_a = ``grid_a[i]``,
    joint_b = ``grid_b[j]`` (radians), the other joints at ``at``."""

    robot: str
    scheme: str
    joints: tuple[int, int]                 # 0-based joint indices
    joint_names: tuple[str, str]
    grid_a: np.ndarray
    grid_b: np.ndarray
    at: np.ndarray
    time_step: float
    values: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    task: str | None = None                 # in contact with this task's wall; None: free space
    force: float | None = None              # f_d (N), in contact
    contact: str | None = None              # the contact model's name, in contact
    surface: dict | None = None             # in contact: the wall simulated (ContactScenario.describe)

    @property
    def metric(self) -> str:
        return "max_abs_z" if self.time_step > 0 else "max_real_part"

    @property
    def threshold(self) -> float:
        """The stability boundary's value: 1 for |z|, 0 for Re λ."""
        return 1.0 if self.time_step > 0 else 0.0

    @property
    def stable_fraction(self) -> float:
        """Of the cells with a value (in contact: with an equilibrium)."""
        finite = np.isfinite(self.values)
        return float(np.mean(self.values[finite] < self.threshold)) if finite.any() else float("nan")

    @property
    def missing(self) -> int:
        """Cells without a value: in contact, where no equilibrium was found."""
        return int(np.count_nonzero(~np.isfinite(self.values)))

    def to_json(self) -> dict:
        return {
            "robot": self.robot, "scheme": self.scheme, "joints": list(self.joint_names),
            "joint_a_deg": np.degrees(self.grid_a).tolist(), "joint_b_deg": np.degrees(self.grid_b).tolist(),
            "at_deg": np.degrees(self.at).tolist(), "time_step": self.time_step, "metric": self.metric,
            "values": [[None if not np.isfinite(v) else float(v) for v in row] for row in self.values],
            "stable_fraction": self.stable_fraction,
            **({"task": self.task, "force": self.force, "contact": self.contact, **(self.surface or {}),
                "no_equilibrium": self.missing} if self.task is not None else {}),
        }


@dataclass(frozen=True)
class MapSpec:
    """A picklable description of one scheme's free-space loop, from which a
    worker process builds (and caches) its own diagram: Drake diagrams do
    not pickle."""

    scheme: str
    robot: str
    selection: tuple
    kp: tuple
    kv: tuple
    time_step: float
    policy: object = None

    def build(self) -> ClosedLoopLinearizer:
        gains = HybridGains(kp=self.kp, kv=self.kv)
        return ClosedLoopLinearizer(BuildClosedLoop(self.scheme, np.array(self.selection), gains, robot=self.robot,
                                                    time_step=self.time_step, policy=self.policy))

    def value(self, linearizer: ClosedLoopLinearizer, q) -> float:
        """The map's value at joint angles q."""
        return _metric(linearizer.eigenanalysis(q), self.time_step)


@dataclass(frozen=True)
class ContactMapSpec:
    """A picklable description of one scheme's loop in contact with a task's
    wall (``make_task``'s arguments, the gains as ``HybridGains``' fields in
    order), from which a worker builds and caches its own loop with the wall
    movable."""

    scheme: str
    task: str
    robot: str
    force: float
    stiffness: float | None
    friction: float | None          # None: the material's (make_task's default, as simulated)
    contact: str
    gains: tuple
    time_step: float
    policy: object = None

    def make_task(self):
        from hybrid_drake.tasks.contact_tasks import make_task

        return make_task(self.task, self.robot, self.force, self.stiffness, friction=self.friction,
                         contact=self.contact)

    def build(self):
        from hybrid_drake.analysis.stability import ContactLinearizer

        return ContactLinearizer(self.make_task(), self.scheme, HybridGains(*self.gains), self.time_step,
                                 self.policy, movable=True)

    def value(self, linearizer, q) -> float:
        """The map's value with the wall touching the tool at q; NaN where no
        equilibrium is found there."""
        try:
            linearizer.touch_at(q)
            _, analysis = linearizer.analyse(0.0, linearizer.task.q0)
        except (ValueError, np.linalg.LinAlgError):
            return float("nan")
        return _metric(analysis, self.time_step)


def _metric(analysis, time_step: float) -> float:
    return analysis.max_abs_z if time_step > 0 else analysis.max_real_part


def gains_fields(gains: HybridGains) -> tuple:
    """``gains`` as a hashable tuple of its fields (sequences as tuples)."""
    def hashable(v):
        if np.ndim(v) == 2:
            return tuple(map(tuple, np.asarray(v, dtype=float).tolist()))
        return tuple(np.asarray(v, dtype=float).tolist()) if np.ndim(v) else v

    return tuple(hashable(getattr(gains, f.name)) for f in dataclasses.fields(gains))


_LINEARIZERS: dict = {}


def _linearizer(spec: MapSpec) -> ClosedLoopLinearizer:
    """This process's linearizer for ``spec`` (built once per process)."""
    if spec not in _LINEARIZERS:
        _LINEARIZERS[spec] = spec.build()
    return _LINEARIZERS[spec]


def map_row(spec: MapSpec, joints, at, qa: float, grid_b) -> np.ndarray:
    """One row of the map: joint a at ``qa``, joint b over ``grid_b``."""
    linearizer = _linearizer(spec)
    a, b = joints
    q = np.asarray(at, dtype=float).copy()
    q[a] = qa
    row = np.empty(len(grid_b))
    for j, qb in enumerate(grid_b):
        q[b] = qb
        row[j] = spec.value(linearizer, q)
    return row


def stability_map(scheme: str, joints: Sequence[int], grid_a, grid_b, at, *, robot: str = "two-link",
                  selection=None, gains: HybridGains | None = None, time_step: float = 0.0, policy=None,
                  progress: Callable[[int, int], None] | None = None, workers: int = 1,
                  executor: Executor | None = None, task: str | None = None, force: float = 10.0,
                  stiffness: float | None = None, friction: float | None = None,
                  contact: str | None = None) -> StabilityMap:
    """The map of ``scheme`` over joints ``joints`` (0-based) on the grids
    (radians), the other joints at ``at`` (radians, one per joint; the two
    swept entries are ignored).  Rows run on ``executor`` (any
    ``concurrent.futures.Executor``: a Dask client's, a process pool) if
    given, else on a process pool of ``workers`` processes (1: here); the
    values do not depend on how the rows are spread.

    Free space by default (x_d the tip, at rest; ``selection`` S, default
    Case 2's); with ``task`` (wall-slide, approach, stretch) in contact with
    its wall at every grid point, pressing ``force``, the task's own
    selection and, by default, its gains (``task_gains``); ``stiffness``,
    ``friction`` (default None: the material's, as simulated) and ``contact``
    as for ``make_task``."""
    from hybrid_drake.diagrams import CASE2_SELECTION, MakeArmPlant

    if task is None:
        gains = gains or HybridGains()
        S = CASE2_SELECTION if selection is None else np.asarray(selection, dtype=float)
        spec = MapSpec(scheme, robot, tuple(map(tuple, S)), tuple(np.atleast_1d(np.asarray(gains.kp, dtype=float)).tolist()),
                       tuple(np.atleast_1d(np.asarray(gains.kv, dtype=float)).tolist()), float(time_step), policy)
    else:
        spec = _contact_spec(scheme, robot, selection, gains, time_step, policy, task, force, stiffness, friction,
                             contact)
    names = tuple(_joint_names(MakeArmPlant(robot))[j] for j in joints)
    a, b = (int(j) for j in joints)
    grid_a, grid_b = np.asarray(grid_a, dtype=float), np.asarray(grid_b, dtype=float)
    result = StabilityMap(robot, scheme, (a, b), names, grid_a, grid_b, np.asarray(at, dtype=float), time_step,
                          np.full((grid_a.size, grid_b.size), np.nan))
    if task is not None:
        result.task, result.force, result.contact = spec.task, spec.force, spec.contact
        result.surface = spec.make_task().scenario.describe(spec.force)
    total, done = grid_a.size * grid_b.size, 0
    own = executor is None and workers > 1
    pool = ProcessPoolExecutor(workers) if own else executor
    try:
        if pool is None:
            for i, qa in enumerate(grid_a):
                result.values[i] = map_row(spec, (a, b), result.at, qa, grid_b)
                done += grid_b.size
                if progress is not None:
                    progress(done, total)
        else:
            futures = {pool.submit(map_row, spec, (a, b), result.at, qa, grid_b): i for i, qa in enumerate(grid_a)}
            for future in as_completed(futures):
                result.values[futures[future]] = future.result()
                done += grid_b.size
                if progress is not None:
                    progress(done, total)
    finally:
        if own:
            pool.shutdown()
    return result


def _contact_spec(scheme, robot, selection, gains, time_step, policy, task, force, stiffness, friction,
                  contact) -> ContactMapSpec:
    """The checked description of an in-contact map (ValueError, one line)."""
    from hybrid_drake.tasks.contact_tasks import task_gains
    from hybrid_drake.tasks.scenarios import DEFAULT_CONTACT, check_contact_time_step

    if selection is not None:
        raise ValueError("a map in contact takes the task's selection (force along the wall's normal, position "
                         "along it); give no selection with a task")
    spec = ContactMapSpec(scheme, task, robot, float(force), None if stiffness is None else float(stiffness),
                          None if friction is None else float(friction), contact or DEFAULT_CONTACT, gains_fields(gains or task_gains(robot)),
                          float(time_step), policy)
    nominal = spec.make_task()                 # checks the task, robot, force, stiffness and contact
    check_contact_time_step(nominal.scenario.contact, spec.time_step)
    return dataclasses.replace(spec, contact=nominal.scenario.contact.name)


def default_workers() -> int:
    """All cores."""
    return max(1, os.cpu_count() or 1)


def _joint_names(plant) -> list[str]:
    """The names of the arm's one-degree-of-freedom joints, in state order."""
    joints = [plant.get_joint(index) for index in plant.GetJointIndices() if plant.get_joint(index).num_positions() == 1]
    return [joint.name() for joint in sorted(joints, key=lambda joint: joint.position_start())]
