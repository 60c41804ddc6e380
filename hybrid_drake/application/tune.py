"""A tuning's rules checked, one scheme's gains searched (in one world or
over a box of worlds, ``tune_scheme``) and the gains file written for one
scheme or several (``write_tune_file``, with the schemes not certified and
why)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

from hybrid_drake.application.formatting import write_json
from hybrid_drake.application.inputs import InputError


def check_rules(min_decay: float, max_overshoot: float, max_effort: float) -> None:
    """--min-decay and --max-overshoot >= 0, --max-effort between 0 and 1."""
    for name, value, bounds in (("--min-decay", min_decay, (0, math.inf)),
                                ("--max-overshoot", max_overshoot, (0, math.inf)),
                                ("--max-effort", max_effort, (0, 1))):
        if not (math.isfinite(value) and bounds[0] <= value <= bounds[1]):
            raise InputError(f"{name} must be between {bounds[0]} and {bounds[1]}, got {value}")


def tune_scheme(make_world, task, box, scheme: str, time_step: float, z_theta: str, min_decay: float,
                max_overshoot: float, max_effort: float, progress, workers: int):
    """``scheme``'s ``TuneResult`` for ``task`` (``tune``), or over ``box``
    (``tune_box``, its worlds made by ``make_world``); a ``ValueError``
    (``TuneRefusal``: the rule) when none is certified."""
    from hybrid_drake.studies.tuning import tune
    from hybrid_drake.studies.world_box import tune_box

    if box is None:
        return tune(task, scheme, time_step, z_theta, min_decay, max_overshoot, max_effort, progress=progress,
                    workers=workers)
    return tune_box(make_world, task, box, scheme, time_step, z_theta, min_decay, max_overshoot, max_effort,
                    progress=progress, workers=workers)


def write_tune_file(out: Path, task, schemes, results: dict, failures: dict, time_step: float) -> None:
    """The gains file at ``out``: one scheme's (``write_gains_file``), or
    for several every certified scheme's and the refusals of the others
    (said by simulate --gains when it skips them)."""
    from hybrid_drake.studies.gains_files import GAINS_FORMAT, write_gains_file
    from hybrid_drake.studies.tuning import TuneRefusal

    if len(schemes) == 1:
        write_gains_file(out, task, schemes[0], results[schemes[0]], time_step)
        return
    data = {"format": GAINS_FORMAT, "schemes": {}}
    for scheme, result in results.items():
        with tempfile.TemporaryDirectory() as folder:
            data["schemes"][scheme] = write_gains_file(Path(folder) / "g.json", task, scheme, result, time_step)
    if failures:
        data["not_certified"] = {scheme: refusal.to_json() if isinstance(refusal, TuneRefusal) else
                                 {"reason": str(refusal)} for scheme, refusal in failures.items()}
    write_json(out, data)
