"""The files ``tune`` writes and ``--gains`` reads, and the default gains a
user's arm gets without one.

A gains file (``GAINS_FORMAT``) holds the gains (``hybrid_drake.gains``'s
JSON form), their certificate, how they were found and the world they were
certified for (``tuned_world``: the arm — name, end effector, the sha256 of
its file — the task, scheme, period, force, friction, contact, the box);
``load_gains_file`` refuses a file for another scheme or another arm in one
line and notes each setting of the world that differs.  Without ``--gains``,
a user's arm gets ``tune(quick=True)``'s gains (``default_tuned_gains``),
cached on disk by a key of everything that decides the search
(``run_description.content_key``, the hash runs are resumed by).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from hybrid_drake.gains import HybridGains, gains_from_json, gains_to_json
from hybrid_drake.tasks.contact_tasks import Task
from hybrid_drake.studies.run_description import content_key
from hybrid_drake.studies import tuning
from hybrid_drake.studies.tuning import SEARCH_VERSION, Certificate, TuneResult

GAINS_FORMAT = "hybrid-drake-gains/2"      # /2 adds robot_sha256, contact and box (the world it was tuned for)
GAINS_FORMATS = ("hybrid-drake-gains/1", GAINS_FORMAT)     # the formats read_gains_file reads


# ---------------------------------------------------------------- gains files
# (HybridGains and its JSON form: hybrid_drake.gains; here, the file a tune writes)

def model_sha256(robot) -> str:
    """sha256 of the bytes of ``robot``'s description file (a named robot's:
    its packaged file): what a gains file says its arm is."""
    from hybrid_drake.models import resolve_url

    model = robot.model
    try:
        return hashlib.sha256(Path(resolve_url(model) if model.startswith("package://") else model)
                              .read_bytes()).hexdigest()
    except (OSError, RuntimeError):      # a URL or file that cannot be read: its name stands for it
        return hashlib.sha256(model.encode()).hexdigest()


def tuned_world(task: Task, scheme: str, time_step: float, box=None) -> dict:
    """The world gains were tuned and certified for, as a gains file holds
    it: the arm (name, end effector, ``model_sha256``), task, scheme, period
    (``time_step``, s), force (N), friction, contact model and the box of
    configurations certified (None: the task's path only)."""
    return {"format": GAINS_FORMAT, "robot": task.arm.name, "robot_sha256": model_sha256(task.arm),
            "end_effector": task.arm.end_effector, "task": task.name, "scheme": scheme, "time_step": time_step,
            "force": task.force, "friction": task.scenario.friction(), "contact": task.scenario.contact.name,
            "box": box}


def write_gains_file(path, task: Task, scheme: str, result: TuneResult, time_step: float) -> dict:
    box = result.design.get("box")        # tune_box's: the box and its worst world
    data = {**tuned_world(task, scheme, time_step, None if box is None else
                          {"ranges": box["box"], "worst": box["worst"]}),
            "gains": gains_to_json(result.gains), "certificate": result.certificate.to_json(),
            "design": result.design, "tune_seconds": result.seconds}
    Path(path).write_text(json.dumps(data, indent=1) + "\n")
    return data


def read_gains_file(path, scheme: str | None = None, task: Task | None = None, time_step: float | None = None,
                    robot=None) -> HybridGains:
    """``load_gains_file``'s gains (its notes dropped)."""
    return load_gains_file(path, scheme, task, time_step, robot)[0]


def load_gains_file(path, scheme: str | None = None, task: Task | None = None, time_step: float | None = None,
                    robot=None) -> tuple[HybridGains, list[str]]:
    """(gains, notes): the gains in a file ``tune`` wrote (a ``format`` of
    GAINS_FORMATS; a file for several schemes, {"schemes": {name: {...}}},
    gives ``scheme``'s).  ValueError (one line) for a file of another or no
    format, or tuned for another scheme or another arm (``robot``, or
    ``task``'s arm: its name, end effector or file's sha256); a note (one
    line) for each other setting of the world it was tuned for that
    ``task`` and ``time_step`` differ from (task, force, friction, contact,
    period)."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as error:
        raise ValueError(f"--gains {path}: cannot read it ({error.strerror})") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"--gains {path}: not JSON ({error.msg}, line {error.lineno})") from None
    if not isinstance(data, dict):
        raise ValueError(f"--gains {path}: expected a JSON object")
    if data.get("format") not in GAINS_FORMATS:
        found = f"format {data['format']!r}" if "format" in data else "no \"format\""
        raise ValueError(f"--gains {path}: {found}; this version reads {', '.join(GAINS_FORMATS)} (files "
                         "hybrid-drake tune writes)")
    if "schemes" in data:
        if scheme not in data["schemes"]:
            raise ValueError(f"--gains {path}: no gains for scheme {scheme}; it has {', '.join(data['schemes'])}")
        data = {"format": data["format"], **data["schemes"][scheme]}
    if data.get("scheme") not in (None, scheme) and scheme is not None:
        raise ValueError(f"--gains {path}: tuned for scheme {data['scheme']}, not {scheme}")
    arm = task.arm if task is not None else robot
    if arm is not None:
        _check_arm(path, data, arm)
    notes = [] if task is None else _world_notes(path, data, task, time_step)
    try:
        bare = {key: value for key, value in data.items() if key != "format"}      # a /1 file of gains alone
        return gains_from_json(data["gains"] if "gains" in data else bare), notes
    except (TypeError, ValueError) as error:
        raise ValueError(f"--gains {path}: {error}") from None


def _check_arm(path, data: dict, arm) -> None:
    """ValueError unless the file's arm is ``arm``: the same name (a file's
    by its file name), end effector and, from format /2, file content."""
    name = data.get("robot")
    if name is not None and Path(name).name != Path(arm.name).name:
        raise ValueError(f"--gains {path}: tuned for the robot {name}, not {arm.name}")
    if data.get("end_effector") not in (None, arm.end_effector):
        raise ValueError(f"--gains {path}: tuned for the end effector {data['end_effector']!r} of {name}, not "
                         f"{arm.end_effector!r}")
    digest = data.get("robot_sha256")
    if data["format"] != "hybrid-drake-gains/1" and digest != model_sha256(arm):
        raise ValueError(f"--gains {path}: tuned for another description of {name} (its file's sha256 "
                         f"{str(digest)[:12]}…, this one's {model_sha256(arm)[:12]}…)")


def _world_notes(path, data: dict, task: Task, time_step: float | None) -> list[str]:
    """One line naming what of the world differs from the file's (task,
    force, friction, contact, period), or none."""
    used = {"task": task.name, "force": task.force, "friction": task.scenario.friction(),
            "contact": task.scenario.contact.name, "time_step": time_step}
    if data["format"] == "hybrid-drake-gains/1":          # it held the wall material's μ, not the pair's
        used["friction"] = task.scenario.surfaces[0].material.friction
    units = {"force": " N", "time_step": " s"}
    differ = []
    for key, value in used.items():
        tuned = data.get(key)
        if tuned is None or value is None:
            continue
        same = (math.isclose(float(tuned), float(value), rel_tol=1e-9, abs_tol=1e-12)
                if isinstance(value, (int, float)) else tuned == value)
        if not same:
            label = "period" if key == "time_step" else key
            differ.append(f"{label} {tuned:g}{units.get(key, '')} (here {value:g}{units.get(key, '')})"
                          if isinstance(value, (int, float)) else f"{label} {tuned} (here {value})")
    if not differ:
        return []
    return [f"--gains {path} was tuned for {data.get('scheme') or 'its scheme'} with {', '.join(differ)}: used "
            "for a world it was not certified for"]


def gains_file_refusals(path) -> dict:
    """{scheme: why tune did not certify it} from a several-scheme gains
    file's ``not_certified`` (the closest candidate's ``refusal``); {} when
    the file says nothing of it (or cannot be read: ``read_gains_file`` says
    why)."""
    try:
        data = json.loads(Path(path).read_text())
        return {scheme: str(entry.get("refusal") or entry["reason"])
                for scheme, entry in data.get("not_certified", {}).items()}
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return {}


# ---------------------------------------------------------------- the default for a user's arm

def cache_directory() -> Path:
    root = os.environ.get("HYBRID_DRAKE_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "hybrid_drake")
    return Path(root)


def _task_key(task: Task, scheme: str, time_step: float, z_theta: str) -> str:
    """``content_key`` of everything that decides a search's result: the
    model's content, its end effector and locked joints, the task's path,
    force, surface and timeline, the scheme, period, z_θ and the search's
    version."""
    surface = task.scenario.surfaces[0]
    return content_key({
        "model": model_sha256(task.arm), "ee": task.arm.end_effector, "locked": task.arm.locked,
        "task": task.name,
        "scheme": scheme, "h": time_step, "z_theta": z_theta, "force": task.force,
        "q0": np.round(task.q0, 9).tolist(), "normal": np.round(task.normal, 9).tolist(),
        "slide": task.slide, "friction": surface.material.friction,
        "modulus": surface.material.hydroelastic_modulus, "contact": task.scenario.contact.name,
        "timeline": task.duration_of_timeline, "version": SEARCH_VERSION})


class _CachedRefusal(Exception):
    """A cached search that certified nothing."""


def default_tuned_gains(task: Task, scheme: str, time_step: float, z_theta: str = "posture",
                        progress=None, workers: int = 1) -> tuple[HybridGains, Certificate, bool]:
    """Tuned gains for a user's arm (``tune(quick=True)``, on ``workers``
    processes), cached on disk by the model's content and every setting of
    the task; (gains, certificate, whether it came from the cache).  A
    search that certified nothing is cached too: the same ValueError again,
    at once."""
    key = _task_key(task, scheme, time_step, z_theta)
    path = cache_directory() / f"gains-{key}.json"
    if path.is_file():
        try:
            data = json.loads(path.read_text())
            if "refused" in data:
                raise _CachedRefusal(data["refused"])
            return gains_from_json(data["gains"]), Certificate.from_json(data["certificate"]), True
        except _CachedRefusal as refusal:
            raise ValueError(str(refusal)) from None
        except (OSError, ValueError, KeyError, TypeError):
            pass
    try:
        result = tuning.tune(task, scheme, time_step, z_theta, quick=True, progress=progress, workers=workers)
    except ValueError as error:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps({"format": GAINS_FORMAT, "scheme": scheme, "refused": str(error)}) + "\n")
        except OSError:
            pass
        raise
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_gains_file(path, task, scheme, result, time_step)
    except OSError:
        pass
    return result.gains, result.certificate, False


