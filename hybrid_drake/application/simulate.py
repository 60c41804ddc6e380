"""A contact task run with each scheme: the null-space options checked
against the schemes, each scheme's gains (a gains file's missing ones
skipped, said in one line), the run's config (what ``simulate --config``
replays), the camera that frames a recording and the runs themselves
(``simulate_schemes``)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from hybrid_drake.application.formatting import wrote
from hybrid_drake.application.gains import GainOptions, resolve_gains
from hybrid_drake.application.inputs import InputError
from hybrid_drake.progress import Progress
from hybrid_drake.schemes import SCHEMES
from hybrid_drake.text import plural

CHECK_INTERVAL = 0.05           # s simulated between divergence checks and progress reports


def check_null_space_options(schemes: Sequence[str], z_theta: str, z_tau: str = "none") -> list[str]:
    """--z-tau and --z-theta's joint-error and damping act on the generalized
    scheme's null-space inputs only (``HybridController.null_space_inputs``):
    refused when no scheme chosen has them; the notes to print when some
    do not."""
    notes = []
    chosen = [(f"--z-tau {z_tau}", z_tau != "none", "null-space torque z_τ", "has_z_tau"),
              (f"--z-theta {z_theta}", z_theta in ("joint-error", "damping"), "null-space objective z_θ",
               "has_z_theta")]
    for option, given, what, has in chosen:
        if not given:
            continue
        having = [s for s in SCHEMES if getattr(SCHEMES[s], has)]
        if not any(s in having for s in schemes):
            raise InputError(f"{option}: only the {' and '.join(having)} scheme has a {what}; --scheme "
                             f"{','.join(schemes)} has none (add {having[0]}, or drop the option)")
        others = [s for s in schemes if s not in having]
        if others:
            notes.append(f"hybrid-drake: note: {option} acts on {', '.join(s for s in schemes if s in having)} "
                         f"only, not on {', '.join(others)}")
    return notes


def skipped_schemes_note(path, skipped: dict, kept: Sequence[str]) -> str:
    """One line: the schemes ``simulate --gains FILE`` skips (their gains
    not in the file: ``skipped`` maps each to the error reading them), and
    why where the file says (``tune`` did not certify them: the rule)."""
    from hybrid_drake.studies.gains_files import gains_file_refusals

    refused = gains_file_refusals(path)
    named = [f"{scheme} (not certified by tune: {refused[scheme]})" if scheme in refused else scheme
             for scheme in skipped]
    return (f"hybrid-drake: note: skipped {', '.join(named)}: no gains for {plural(len(skipped), 'it', 'them')} "
            f"in --gains {path}; running {', '.join(kept)}")


def simulate_gains(options: GainOptions, task, schemes: Sequence[str], time_step: float,
                   policy) -> tuple[dict, dict]:
    """(gains, lines): each scheme's gains (``resolve_gains``) and their
    ``gains_summary`` line, a note on stderr where the loop does not start
    well (``start_check``).  With --gains FILE and several schemes, those
    the file has no gains for are skipped (``skipped_schemes_note``, on
    stderr); refused when it has none of them."""
    from hybrid_drake.gains import gains_summary
    from hybrid_drake.studies.tuning import start_check

    gains, lines, skipped = {}, {}, {}
    for scheme in schemes:
        try:
            gains[scheme], source = resolve_gains(options, task, scheme, time_step)
        except InputError:
            raise
        except ValueError as error:     # --gains FILE without this scheme: run the ones it has
            if not options.gains or len(schemes) == 1:
                raise
            skipped[scheme] = error
            continue
        lines[scheme] = gains_summary(gains[scheme], scheme, source)
        warning = start_check(task, scheme, gains[scheme], time_step, options.z_theta, policy)
        if warning:
            print(f"hybrid-drake: note: {scheme}: {warning}", file=sys.stderr)
    if skipped:
        if not gains:
            raise next(iter(skipped.values()))
        print(skipped_schemes_note(options.gains, skipped, list(gains)), file=sys.stderr)
    return gains, lines


# What a simulate JSON's ``config`` leaves out: where the outputs go, not what the run is.
OUTPUT_OPTIONS = ("json", "plot", "html", "config")
CONFIG_FORMAT = "hybrid-drake-run/1"


def run_config(options: dict, gains: dict) -> dict:
    """A simulate run as one value: every option that decides it (of
    ``options``, the parsed arguments by name; not where its outputs go)
    and the gains each scheme ran with (``gains_to_json``); ``simulate
    --config FILE`` replays it."""
    arguments = {name: value for name, value in sorted(options.items())
                 if name not in OUTPUT_OPTIONS and name not in ("run", "command") and not name.startswith("_")}
    return {"format": CONFIG_FORMAT, "command": "simulate", "arguments": arguments, "gains": gains}


def load_config(path, options: dict, defaults: dict) -> dict:
    """The config a simulate JSON at ``path`` holds (its ``arguments`` and
    ``gains``); refused in one line: an unreadable file, another format, a
    run option of ``options`` given beside it (not at its ``defaults``)."""
    given = [name for name, value in options.items() if name not in OUTPUT_OPTIONS and name in defaults
             and value != defaults[name]]
    if given:
        raise InputError(f"--config {path}: replays the run it describes; --{given[0].replace('_', '-')} cannot "
                         "change it (only --json, --plot and --html may be given)")
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as error:
        raise InputError(f"--config {path}: cannot read a simulate JSON ({error})") from None
    config = (data[0] if isinstance(data, list) and data else data).get("config") if isinstance(
        data, (list, dict)) else None
    if not isinstance(config, dict) or config.get("format") != CONFIG_FORMAT:
        raise InputError(f"--config {path}: no {CONFIG_FORMAT} config in it (simulate --json writes one)")
    return config


CAMERA_DIRECTION = np.array([-0.35, -0.6, 1.0])     # from above, a little in front and to the side
CAMERA_DISTANCE = 2.2                               # times the distance from the base to the contact


def camera_pose(task) -> tuple[np.ndarray, np.ndarray]:
    """(camera, target) positions (world, m) that frame the arm and its
    surface: the target midway between the base (the world origin) and the
    contact point, the camera CAMERA_DISTANCE times their distance away."""
    contact = np.asarray(task.scenario.surfaces[0].point, dtype=float)
    target = 0.5 * contact
    reach = max(float(np.linalg.norm(contact)), 0.3)
    direction = CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION)
    return target + CAMERA_DISTANCE * reach * direction, target


def simulate_schemes(task, schemes, time_step: float, policy, html_paths,
                     z_theta: str = "posture", constraint_frame: str = "world",
                     z_tau: str = "none", gains: dict | None = None,
                     results: list | None = None, engine: str = "fused", truth: str = "auto") -> tuple[list, list]:
    """(results, HTML pages written): the task run with each scheme, each
    run recorded to its own page if ``html_paths`` (``wrote PATH`` as each
    is written).  ``results``: the list each result is appended to as it
    finishes (an interrupt leaves there the schemes already run); ``engine``,
    ``truth``: the controller's and the true force's (``build_task_simulation``)."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, run_task

    meshcat = None
    if html_paths:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    results = [] if results is None else results
    written = []
    chunks = max(100, math.ceil(task.duration / CHECK_INTERVAL))
    for i, scheme in enumerate(schemes):
        if meshcat is not None:
            meshcat.Delete()
            meshcat.SetCameraPose(*camera_pose(task))
        simulation = build_task_simulation(task, scheme, (gains or {}).get(scheme), time_step=time_step,
                                           meshcat=meshcat, policy=policy,
                                           z_theta=z_theta, constraint_frame=constraint_frame, z_tau=z_tau,
                                           engine=engine, truth=truth)
        progress = Progress(f"simulate {task.name} {scheme}")
        progress.start(task.duration)
        results.append(run_task(simulation, progress=progress, chunks=chunks))
        if meshcat is not None:
            html_paths[i].parent.mkdir(parents=True, exist_ok=True)
            html_paths[i].write_text(meshcat.StaticHtml())
            written.append(html_paths[i])
            wrote(html_paths[i])
    return results, written
