"""Stability maps: where in the workspace is a scheme stable?

The free-space closed loop of a scheme (as ``root-locus`` builds it: x_d the
tip, at rest, Case 2's meaning of "free space") is linearized on an N × N
grid of two joints, the others held at given angles.  Each cell holds the
largest real part of the roots (continuous loop) or the largest |z|
(discrete loop at ``time_step``); structural roots are deflated as
everywhere (``analysis.linearization``).  The stability boundary is the zero
(unit-circle) contour of the map; a cell whose worst root is on it to
round-off (``stability_verdict``) is ``marginal``, counted apart from the
stable and the unstable ones.

In contact (``task=``), each grid configuration q gets the task's wall moved
so that the tool touches it there (the task's normal, pressing f_d:
``Task.touching_at``); the loop — arm, wall, sensor filter, force law — is
brought to equilibrium by Newton's method and linearized as
``contact_stability`` does at a path point.  The wall's placement is a
parameter of the converted diagram's context, so one build and one
AutoDiffXd conversion per worker serve the whole map: a worker builds (and
caches, by its key) its loop from the map's ``RunDescription``, the one
picklable description of a run that sweeps use too, and the rows run
through the same pool loop (``runs.run_all``).  Where no equilibrium
is found (``NoEquilibriumError``: Newton's method fails, or the pressed tip
is out of reach) the cell is NaN and counted as ``no_equilibrium``; any
other error in a cell (a bug, a numerical failure) is not painted as one:
the cell is NaN, counted as ``errors`` with its message, drawn in its own
colour, and the command says so.  Each cell also records the λ with which
the controller's singularity policy damped its inverse there
(``damping_lambda``, 0: the paper's undamped law).
"""

from __future__ import annotations

import functools
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from hybrid_drake.analysis.linearization import ClosedLoopLinearizer
from hybrid_drake.analysis.equilibrium import NoEquilibriumError
from hybrid_drake.analysis.eigenanalysis import damping_summary, stability_verdict
from hybrid_drake.analysis.stability import ContactLinearizer
from hybrid_drake.text import counted
from hybrid_drake.diagrams import CASE2_SELECTION, BuildClosedLoop, HybridGains, MakeArmPlant, damping_units
from hybrid_drake.models import get_robot
from hybrid_drake.runs import available_cores, one_line_error, run_all
from hybrid_drake.tasks.contact_tasks import task_gains
from hybrid_drake.studies.run_description import RunDescription
from hybrid_drake.tasks.scenarios import check_contact_time_step
from hybrid_drake.gains import gains_to_json

MAX_GRID = 301

# A cell's status.
OK, NO_EQUILIBRIUM, ERROR = "ok", "no_equilibrium", "error"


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
    damping: np.ndarray | None = None       # λ per cell (0: undamped; NaN: no analysis)
    status: np.ndarray | None = None        # OK, NO_EQUILIBRIUM or ERROR per cell
    error_messages: dict = field(default_factory=dict)     # (i, j) -> message, for ERROR cells
    damping_units: str | None = None
    gains: dict | None = None               # the gains the loop was built with (``gains_to_json``)

    def __post_init__(self):
        shape = self.values.shape
        if self.damping is None:
            self.damping = np.where(np.isfinite(self.values), 0.0, np.nan)
        if self.status is None:
            absent = NO_EQUILIBRIUM if self.task is not None else OK     # (free space: NaN, no roots)
            self.status = np.where(np.isfinite(self.values), OK, absent).astype(object).reshape(shape)

    @property
    def metric(self) -> str:
        return "max_abs_z" if self.time_step > 0 else "max_real_part"

    @property
    def threshold(self) -> float:
        """The stability boundary's value: 1 for |z|, 0 for Re λ."""
        return 1.0 if self.time_step > 0 else 0.0

    @property
    def verdicts(self) -> np.ndarray:
        """Per cell: ``stable``, ``marginal`` (on the boundary to round-off,
        ``stability_verdict``), ``unstable``, or ``none`` (no value)."""
        discrete = self.time_step > 0
        return np.array([[stability_verdict(float(v), discrete) for v in row] for row in self.values],
                        dtype=object).reshape(self.values.shape)

    def _fraction(self, verdict: str) -> float:
        finite = np.isfinite(self.values)
        return float(np.mean(self.verdicts[finite] == verdict)) if finite.any() else float("nan")

    @property
    def stable_fraction(self) -> float:
        """Of the cells with a value (in contact: with an equilibrium), those
        stable beyond round-off (marginal cells are counted apart)."""
        return self._fraction("stable")

    @property
    def marginal_fraction(self) -> float:
        """Of the cells with a value, those on the boundary to round-off."""
        return self._fraction("marginal")

    @property
    def unstable_fraction(self) -> float:
        return self._fraction("unstable")

    @property
    def marginal(self) -> int:
        """Cells whose worst root is on the boundary to round-off."""
        return int(np.count_nonzero(self.verdicts == "marginal"))

    @property
    def missing(self) -> int:
        """Cells without a value (no equilibrium, or an error)."""
        return int(np.count_nonzero(~np.isfinite(self.values)))

    @property
    def no_equilibrium(self) -> int:
        """Cells where no equilibrium was found (in contact)."""
        return int(np.count_nonzero(self.status == NO_EQUILIBRIUM))

    @property
    def errors(self) -> int:
        """Cells whose analysis failed with an error other than no equilibrium."""
        return int(np.count_nonzero(self.status == ERROR))

    @property
    def damping_active(self) -> np.ndarray:
        return np.nan_to_num(self.damping, nan=0.0) > 0.0

    def damping_note(self) -> str | None:
        """``damping_summary``'s line over the cells with an analysis."""
        analysed = self.status == OK
        return damping_summary([_Damped(float(v)) for v in self.damping[analysed]], self.damping_units)

    def error_note(self) -> str | None:
        """One line on the cells that failed with an error, or None."""
        if not self.errors:
            return None
        (i, j), message = next(iter(sorted(self.error_messages.items())))
        return (f"error at {self.errors} of {counted(self.values.size, 'cell')}, not an equilibrium's absence (first at "
                f"{self.joint_names[0]} = {np.degrees(self.grid_a[i]):.4g}°, {self.joint_names[1]} = "
                f"{np.degrees(self.grid_b[j]):.4g}°: {message})")

    def to_json(self) -> dict:
        def grid(values, convert):
            return [[convert(v) for v in row] for row in values]

        messages: dict = {}
        for (i, j), message in sorted(self.error_messages.items()):
            messages.setdefault(message, []).append([float(np.degrees(self.grid_a[i])),
                                                     float(np.degrees(self.grid_b[j]))])
        return {
            "robot": self.robot, "scheme": self.scheme, "joints": list(self.joint_names),
            "joint_a_deg": np.degrees(self.grid_a).tolist(), "joint_b_deg": np.degrees(self.grid_b).tolist(),
            "at_deg": np.degrees(self.at).tolist(), "time_step": self.time_step, "metric": self.metric,
            "values": grid(self.values, lambda v: None if not np.isfinite(v) else float(v)),
            "stable_fraction": self.stable_fraction,
            "marginal_fraction": self.marginal_fraction, "unstable_fraction": self.unstable_fraction,
            "marginal": self.marginal,
            "cell_verdict": grid(self.verdicts, str),
            "cell_status": grid(self.status, str),
            "damping_active": grid(self.damping_active, bool),
            "damping_lambda": grid(self.damping, lambda v: None if not np.isfinite(v) else float(v)),
            "damping_lambda_units": self.damping_units,
            "damping_note": self.damping_note(),
            "errors": self.errors,
            "error_messages": [{"message": message, "cells_deg": cells} for message, cells in messages.items()],
            **({"task": self.task, "force": self.force, "contact": self.contact, **(self.surface or {}),
                "no_equilibrium": self.no_equilibrium} if self.task is not None else {}),
            "gains": self.gains,
        }


@dataclass
class _Damped:
    """A cell's damping, as ``damping_summary`` reads an analysis."""

    damping_lambda: float


def free_space_gains(gains: HybridGains) -> HybridGains:
    """The gains a free-space loop is built with: the position law's (Kp, Kv,
    the joint metric, computed torque, the operational-space options), the
    force law's left at their zero defaults — in free space (x_d the tip, at
    rest, no wall) there is no force to feed back, as in Case 2 and
    ``root-locus``."""
    position = ("kp", "kv", "inverse_dynamics", "operational_space", "joint_metric")
    return HybridGains(**{name: getattr(gains, name) for name in position})


def _metric(analysis) -> float:
    return analysis.max_abs_z if analysis.time_step > 0 else analysis.max_real_part


_LINEARIZERS: dict = {}


def _linearizer(run: RunDescription):
    """This process's linearizer for ``run`` (built once per process, kept by
    the run's key): in free space the loop of ``root-locus``, in contact the
    task's with its wall movable (``ContactLinearizer.touch_at``)."""
    key = run.key()
    if key not in _LINEARIZERS:
        task, gains, time_step = run.setup()
        _LINEARIZERS[key] = (ClosedLoopLinearizer(BuildClosedLoop(
            run.scheme, np.array(run.selection), gains, robot=run.robot, time_step=time_step, policy=run.policy))
            if task is None else ContactLinearizer(task, run.scheme, gains, time_step, run.policy, movable=True))
    return _LINEARIZERS[key]


def _analysis(linearizer, q):
    """The eigenanalysis at joint angles q; in contact with the wall touching
    the tool there, ``NoEquilibriumError`` where no equilibrium is found."""
    if isinstance(linearizer, ClosedLoopLinearizer):
        return linearizer.eigenanalysis(q)
    linearizer.touch_at(q)
    return linearizer.analyse(0.0, linearizer.task.q0)[1]


@dataclass
class MapRow:
    """One row of a map: values, λ, status per cell, and the error messages
    by column."""

    values: np.ndarray
    damping: np.ndarray
    status: list
    errors: dict


def map_row(run: RunDescription, joints, at, grid_b, qa: float) -> MapRow:
    """One row of the map: joint a at ``qa``, joint b over ``grid_b``.  A cell
    without an equilibrium (``NoEquilibriumError``) and a cell whose
    analysis raised any other error are told apart (see the module doc)."""
    linearizer = _linearizer(run)
    a, b = joints
    q = np.asarray(at, dtype=float).copy()
    q[a] = qa
    row = MapRow(np.full(len(grid_b), np.nan), np.full(len(grid_b), np.nan), [OK] * len(grid_b), {})
    for j, qb in enumerate(grid_b):
        q[b] = qb
        try:
            analysis = _analysis(linearizer, q)
        except NoEquilibriumError:
            row.status[j] = NO_EQUILIBRIUM
            continue
        except Exception as error:          # noqa: BLE001 — counted and reported, never painted as no equilibrium
            row.status[j] = ERROR
            row.errors[j] = one_line_error(error)
            continue
        row.values[j] = _metric(analysis)
        row.damping[j] = analysis.damping_lambda
    return row


def stability_map(scheme: str, joints: Sequence[int], grid_a, grid_b, at, *, robot="two-link",
                  selection=None, gains: HybridGains | None = None, time_step: float = 0.0, policy=None,
                  progress: Callable[[int, int], None] | None = None, workers: int = 1,
                  executor: Executor | None = None, task: str | None = None, force: float | None = None,
                  stiffness: float | None = None, friction: float | None = None,
                  contact: str | None = None) -> StabilityMap:
    """The map of ``scheme`` over joints ``joints`` (0-based) on the grids
    (radians), the other joints at ``at`` (radians, one per joint; the two
    swept entries are ignored).  Rows run on ``executor`` (any
    ``concurrent.futures.Executor``: a Dask client's, a process pool) if
    given, else on a process pool of ``workers`` processes (1: here); the
    values do not depend on how the rows are spread.

    ``robot``: a name or a ``Robot`` (``get_robot``; a user's arm from its
    file).  Free space by default (x_d the tip, at rest; ``selection`` S,
    default Case 2's; ``gains`` default Case 2's, of which the position
    law's are used: ``free_space_gains``); with ``task`` (wall-slide,
    approach, stretch) in contact with its wall at every grid point,
    pressing ``force`` (None: the task's own f_d, what simulate presses), the task's own selection and, by
    default, its gains
    (``task_gains``); ``stiffness``, ``friction`` (default None: the
    material's, as simulated) and ``contact`` as for ``make_task``.  The
    map's ``gains`` are those its loop was built with."""
    robot = get_robot(robot)
    if task is not None and selection is not None:
        raise ValueError("a map in contact takes the task's selection (force along the wall's normal, position "
                         "along it); give no selection with a task")
    settings = {"force": force, "stiffness": stiffness, "friction": friction} if task is not None else {}
    parameters = tuple((name, float(value)) for name, value in {**settings, "time_step": time_step}.items()
                       if value is not None)
    S = CASE2_SELECTION if selection is None else np.asarray(selection, dtype=float)
    run = RunDescription(0, task, robot, scheme, parameters, contact=contact, policy=policy,
                         gains=gains_to_json(gains or task_gains(robot) if task is not None
                                             else free_space_gains(gains or HybridGains())),
                         selection=tuple(map(tuple, S.tolist())) if task is None else None)
    nominal = run.setup()[0]                    # checks the task, robot, force, stiffness and contact
    names = tuple(joint_names(MakeArmPlant(robot))[j] for j in joints)
    a, b = (int(j) for j in joints)
    grid_a, grid_b = np.asarray(grid_a, dtype=float), np.asarray(grid_b, dtype=float)
    result = StabilityMap(robot.name, scheme, (a, b), names, grid_a, grid_b, np.asarray(at, dtype=float), time_step,
                          np.full((grid_a.size, grid_b.size), np.nan),
                          damping_units=damping_units(scheme, robot.task_axes), gains=run.gains)
    if nominal is not None:
        check_contact_time_step(nominal.scenario.contact, time_step)
        result.task, result.force, result.contact = task, nominal.force, nominal.scenario.contact.name
        result.surface = nominal.scenario.describe(nominal.force)

    def keep(i: int, row: MapRow) -> None:
        result.values[i], result.damping[i], result.status[i] = row.values, row.damping, row.status
        result.error_messages.update({(i, j): message for j, message in row.errors.items()})

    def cells(rows: int, total: int) -> None:
        progress(rows * grid_b.size, total * grid_b.size)

    run_all(functools.partial(map_row, run, (a, b), result.at, grid_b), list(grid_a), keep, workers=workers,
            executor=executor, progress=cells if progress is not None else None)
    return result


def default_workers() -> int:
    """All cores (this process may use)."""
    return available_cores()


def joint_names(plant) -> list[str]:
    """The names of the arm's one-degree-of-freedom joints, in state order."""
    joints = [plant.get_joint(index) for index in plant.GetJointIndices() if plant.get_joint(index).num_positions() == 1]
    return [joint.name() for joint in sorted(joints, key=lambda joint: joint.position_start())]
