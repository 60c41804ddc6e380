"""The gains a command runs with: --kp/--kv read (``parse_gain``), and the
gains of a scheme's loop resolved from a gains file, a replayed run's
config, the task's defaults or a tuning, with where they came from
(``resolve_gains``).  ``GainOptions`` holds the options that decide them."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass

import numpy as np

from hybrid_drake.application.inputs import InputError, parse_numbers
from hybrid_drake.gains import HybridGains
from hybrid_drake.progress import Progress
from hybrid_drake.runs import capped_workers


@dataclass(frozen=True)
class GainOptions:
    """What decides the gains: --gains FILE, --kp, --kv (texts, None
    without them), the null-space objective z_θ a tuning is for, and a
    replayed run's gains (``replay``: scheme → their JSON, read from the
    config at ``replay_path``)."""

    gains: str | None = None
    kp: str | None = None
    kv: str | None = None
    z_theta: str = "posture"
    replay: dict | None = None
    replay_path: str | None = None


def parse_gain(text: str, name: str):
    """--kp/--kv: a scalar, a comma list (one per joint) or a matrix with
    rows separated by ';'."""
    if ";" in text:
        rows = [parse_numbers(row, name) for row in text.split(";")]
        if len({len(r) for r in rows}) != 1:
            raise InputError(f"{name}: the matrix rows have different lengths")
        return np.array(rows)
    values = parse_numbers(text, name)
    if any(v < 0 for v in values):
        raise InputError(f"{name} must be non-negative, got {text}")
    return values[0] if len(values) == 1 else tuple(values)


def resolve_gains(options: GainOptions, task, scheme: str, time_step: float, robot=None) -> tuple:
    """(gains, source): the gains of ``scheme``'s loop and where they came
    from (``gains_summary`` prints both in one line).

    A replayed run's (``options.replay``); else --gains FILE
    (``load_gains_file``, ``scheme``'s, refused for another arm, its notes
    said on stderr); else, for a ``task``, the task's gains for the planar
    arms (and for the continuous loop), and for any other arm gains tuned
    for it at ``time_step`` (``default_tuned_gains``, cached); without a
    task (a free-space loop of ``robot``, a name or ``Robot``, nothing to
    tune against) An & Hollerbach's Case 2 gains for two-link and the
    tasks' gains (``task_gains``) otherwise (uniform joint gains for all but
    three-link).  Then --kp/--kv on top, their sizes checked against the
    arm's joints before any tuning."""
    from hybrid_drake.blocks.control_laws import gain_matrix
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.models import get_robot
    from hybrid_drake.tasks.contact_tasks import ROBOT_TASK_GAINS, task_gains
    from hybrid_drake.studies.gains_files import default_tuned_gains, load_gains_file

    arm = task.arm if task is not None else get_robot(robot)
    overrides = {}
    for name in ("kp", "kv"):           # checked before any tuning
        if getattr(options, name):
            overrides[name] = parse_gain(getattr(options, name), f"--{name}")
            try:
                gain_matrix(f"--{name}", overrides[name], MakeArmPlant(arm).num_velocities())
            except ValueError as error:
                raise InputError(str(error)) from None
    if options.replay is not None:      # --config: the gains the run ran with
        from hybrid_drake.gains import gains_from_json

        if scheme not in options.replay:
            raise InputError(f"--config {options.replay_path}: no gains for {scheme} in it")
        return gains_from_json(options.replay[scheme]), f"from --config {options.replay_path}"
    if options.gains:
        gains, notes = load_gains_file(options.gains, scheme, task, time_step if task is not None else None, arm)
        source = f"from {options.gains}"
        for note in notes:
            print(f"hybrid-drake: note: {note}", file=sys.stderr)
    elif task is None:
        gains = HybridGains() if arm.name == "two-link" else task_gains(arm)
        source = ("An & Hollerbach's Case 2" if arm.name == "two-link" else
                  "the task's defaults" if arm.name in ROBOT_TASK_GAINS else "uniform joint gains")
    elif task.arm.name in ROBOT_TASK_GAINS or time_step <= 0:
        gains, source = task_gains(task.arm), "the task's defaults"
    else:
        try:
            gains, certificate, cached = default_tuned_gains(task, scheme, time_step, options.z_theta,
                                                             progress=Progress(f"tuning gains for {scheme}"),
                                                             workers=capped_workers(0)[0])
        except ValueError as error:
            print(f"hybrid-drake: note: no certified gains for {scheme} on this arm ({error}); using the "
                  "uniform joint gains", file=sys.stderr)
            gains, source = task_gains(task.arm), "uniform joint gains (tuning found none certified)"
        else:
            source = "tuned for this arm" + (", cached" if cached else "") + "; hybrid-drake tune searches further"
    for name, value in overrides.items():
        gains = dataclasses.replace(gains, **{name: value})
        source += f", --{name}"
    return gains, source
