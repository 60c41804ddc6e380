"""The world a command builds its task in: the wall's options checked
(``surface_keywords``) and said in one line (``surface_header``), a payload,
a box of worlds, the arm's options, the sensor and its faults, and the task
placed (``check_placement``)."""

from __future__ import annotations

import math
import sys

from hybrid_drake.application.inputs import InputError, parse_numbers

# The wall's options, the same for every command that builds one (simulate, stability, stability-map --task).
SURFACE_OPTIONS = ("force", "stiffness", "friction", "contact")


def surface_keywords(force: float | None, stiffness: float | None, friction: float | None,
                     contact: str | None) -> dict:
    """make_task's force, stiffness, friction and contact (None: the task's
    defaults); InputError, one line, for a bad value."""
    from hybrid_drake.tasks.scenarios import DEFAULT_CONTACT

    for name, value in (("force", force), ("stiffness", stiffness)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"--{name} must be > 0, got {value}")
    check_friction(friction)
    return {"force": force, "stiffness": stiffness, "friction": friction, "contact": contact or DEFAULT_CONTACT}


def check_friction(friction: float | None) -> None:
    """--friction: None (the material's) or >= 0."""
    if friction is not None and not (math.isfinite(friction) and friction >= 0):
        raise InputError(f"--friction must be >= 0, got {friction}")


def surface_header(task, time_step: float) -> str:
    """The one line that says which wall a run or an analysis sees: task,
    robot, f_d, the pair's μ, the stiffness at f_d, the contact model and
    the loop."""
    wall = task.scenario.describe(task.force)
    loop = f"{1e3 * time_step:g} ms step" if time_step > 0 else "continuous loop"
    return (f"{task.name}, {task.robot}, f_d = {task.force:g} N, μ = {wall['friction']:g}, "
            f"k = {wall['stiffness_at_force']:.3g} N/m at f_d, {wall['contact']} contact, {loop}")


def payload(text: str | None):
    """--payload KG[@X,Y,Z]'s ``Payload`` (None without it); InputError, one line, for a bad one."""
    from hybrid_drake.tasks.scenarios import parse_payload

    if text is None:
        return None
    try:
        return parse_payload(text)
    except ValueError as error:
        raise InputError(str(error)) from None


def world_box(stiffness: str | None = None, friction: str | None = None, payload: str | None = None):
    """The ``WorldBox`` of --stiffness-range, --friction-range and
    --payload-range (LO:HI texts; None without any); InputError for a bad
    one."""
    from hybrid_drake.studies.world_box import WorldBox

    texts = {"stiffness": stiffness, "friction": friction, "payload": payload}
    ranges = {}
    for name in WorldBox.NAMES:
        text = texts[name]
        if text is None:
            continue
        lo, colon, hi = text.partition(":")
        try:
            ranges[name] = (float(lo), float(hi if colon else "x"))
        except ValueError:
            raise InputError(f"--{name}-range {text}: give LO:HI") from None
    if not ranges:
        return None
    try:
        return WorldBox(**ranges)
    except ValueError as error:
        raise InputError(str(error)) from None


def world_task(task_name: str, robot, keywords: dict, world: dict):
    """``make_task`` in one world of a box (``WorldBox.corners``, a tuning's
    worlds): ``keywords`` with the world's stiffness, friction and payload
    (kg; 0 none) where it has them."""
    from hybrid_drake.tasks.contact_tasks import make_task
    from hybrid_drake.tasks.scenarios import Payload

    mass = world.get("payload")
    options = {**keywords, "stiffness": world.get("stiffness", keywords.get("stiffness")),
               "friction": world.get("friction", keywords.get("friction")),
               "payload": keywords.get("payload") if mass is None else (Payload(mass) if mass > 0 else None)}
    return make_task(task_name, robot, **options)


def robot_options(end_effector: str | None, start: str | None, package_paths, locks) -> dict:
    """make_task's end_effector, start_deg, package_paths and locks (from
    --end-effector, --start DEG,..., --package-path and --lock)."""
    start_deg = parse_numbers(start, "--start") if start else None
    return {"end_effector": end_effector, "start_deg": start_deg, "package_paths": package_paths, "locks": locks}


def sensor_kind(name: str) -> str:
    """--sensor checked (InputError, one line, for an unknown sensor)."""
    from hybrid_drake.blocks.sensing import check_sensor

    try:
        return check_sensor(name)
    except ValueError as error:
        raise InputError(f"--sensor: {error}") from None


def sensor_faults(bias: float, noise: float, dropouts, delay: int):
    """``SensorFaults`` from --sensor-bias, --sensor-noise, --sensor-dropout
    (T0:T1 texts) and --sensor-delay, each checked (InputError, one line,
    naming it)."""
    from hybrid_drake.blocks.sensing import SensorFaults

    if not math.isfinite(bias):
        raise InputError(f"--sensor-bias must be finite, got {bias}")
    if not (math.isfinite(noise) and noise >= 0):
        raise InputError(f"--sensor-noise must be >= 0 N, got {noise}")
    if delay < 0:
        raise InputError(f"--sensor-delay must be >= 0 steps, got {delay}")
    windows = []
    for text in dropouts or ():
        bounds = parse_numbers(text.replace(":", ","), "--sensor-dropout")
        if len(bounds) != 2 or not 0 <= bounds[0] < bounds[1]:
            raise InputError(f"--sensor-dropout must be T0:T1 with 0 <= T0 < T1 (s), got {text!r}")
        windows.append(tuple(bounds))
    return SensorFaults(bias, noise, tuple(windows), delay)


def sensor_keywords(kind: str, seed: int = 0) -> dict:
    """make_task's ``sensor`` (the faults are the task's, ``with_sensor_faults``)."""
    from hybrid_drake.blocks.sensing import SensorOptions

    return {"sensor": SensorOptions(kind=sensor_kind(kind), seed=seed)}


def with_sensor_faults(task, faults, time_step: float):
    """``task`` with ``faults`` on its sensor (the bias along its press
    direction); InputError, one line, when a sampled-only fault meets the
    continuous loop."""
    given = [option for option, value in (("--sensor-bias", faults.bias), ("--sensor-noise", faults.noise_std),
                                          ("--sensor-dropout", faults.dropouts), ("--sensor-delay", faults.delay_steps))
             if value]
    if time_step <= 0 and given:
        raise InputError(f"{', '.join(given)}: a sampled sensor's; use --time-step > 0")
    faults.apply(task.scenario.sensor, task.normal)
    return task


def check_placement(task) -> None:
    """Refuses a task whose path the arm cannot do (``check_task_path``,
    one line) and notes, for a user's arm, where its task was placed."""
    from hybrid_drake.models import ROBOTS
    from hybrid_drake.tasks.placement import check_task_path, describe_placement

    check = task.placement.check if task.placement is not None else check_task_path(task)
    check.require()
    if task.arm.name not in ROBOTS:
        print(f"hybrid-drake: note: {describe_placement(task, check)}", file=sys.stderr)
    if task.timeline_note:
        print(f"hybrid-drake: note: {task.name}: {task.timeline_note}", file=sys.stderr)
