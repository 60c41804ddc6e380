"""One run, described: what a worker process needs to rebuild it.

Drake diagrams do not pickle, so a run that goes to another process (a sweep's
simulation, a map's row of linearizations) travels as a small picklable
``RunDescription`` — robot (a name, or a ``Robot``, which carries a robot
file's path, package folders and end effector), task (None: free space),
scheme, base gains, the settings it varies by name (``PARAMETERS``), seed,
contact model, free space's selection, singularity policy — and the worker
rebuilds its task, gains and time step from it (``RunDescription.setup``).  Its
``key`` is a hash of that content: the same run has the same key in any
sweep, which is what a resume skips, and what a worker's cache of built
loops is keyed by.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

import numpy as np

from hybrid_drake.blocks.sensing import SensorFaults, SensorOptions
from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.gains import HybridGains, gains_from_json
from hybrid_drake.models import robot_label
from hybrid_drake.tasks.contact_tasks import make_task, task_gains
from hybrid_drake.tasks.scenarios import Payload, ToolTip


@dataclass(frozen=True)
class Parameter:
    """A parameter a run can set: what it sets (``target``: a keyword of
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
        Parameter("payload", "task", "payload", "kg", "a mass on the tool (at its frame's origin) the controller "
                  "is not told of, identified before contact", ">= 0"),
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
        Parameter("bias", "sensor", "bias", "N", "force sensor bias along the press direction (the arm presses that much less)"),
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
PARAMETERS = _parameters()     # name -> Parameter: everything a run can set by name, and how it is applied
DEFAULT_TIME_STEP = 1e-3        # s: a run's plant and controller period unless it sets ``time_step``

# Settings left out of a run's key at these values, so that the keys of
# records made before the setting existed stay valid.
_KEYED_UNLESS = {"sensor": "wrist", "contact": None, "selection": None, "policy": None, "faults": None,
                 "payload": None}


@dataclass(frozen=True)
class RunDescription:
    """One run (picklable): ``robot`` a name or a ``Robot``; ``task`` one of
    ``make_task``'s (None: free space, x_d the tip, at rest); ``parameters``
    the settings it sets by name, ((name, value), ...) of ``PARAMETERS``;
    ``gains`` the base gains as ``gains_to_json`` gives them (None: the
    robot's task gains), the parameters' gains applied on top; ``seed`` the
    sensor noise's; ``engine`` the controller's for a simulation (the same
    law either way: not part of the key); ``sensor`` ``SensorOptions.kind``;
    ``contact`` the contact model (None: ``make_task``'s); ``selection`` S
    in free space (rows); ``policy`` the singularity policy (None: the
    default); ``faults`` the sensor's ``SensorFaults`` (None: none; a
    varied noise or bias replaces its own); ``payload`` the ``Payload`` on
    the tool (None: none; a varied ``payload`` mass replaces its mass, at
    its offset); ``index`` its place in a sweep's list (not part of the
    key)."""

    index: int
    task: str | None
    robot: object
    scheme: str
    parameters: tuple = ()       # ((name, value), ...)
    seed: int = 0
    duration: float | None = None
    gains: dict | None = None
    engine: str = "fused"
    sensor: str = "wrist"
    contact: str | None = None
    selection: tuple | None = None
    policy: object = None
    faults: SensorFaults | None = None
    payload: Payload | None = None

    def description(self) -> dict:
        """Every setting of the run (all but its place in a sweep's list)."""
        return {name: value for name, value in dataclasses.asdict(self).items()
                if name not in ("index", "engine") and not (name in _KEYED_UNLESS and value == _KEYED_UNLESS[name])}

    def key(self) -> str:
        """A hash of ``description``: the same for the same run, whatever
        sweep or map it belongs to."""
        return content_key(self.description())

    def setup(self):
        """(task, gains, time step): the task with its defaults (None in free
        space), the base gains (without them the robot's task gains in
        contact, Case 2's in free space) and DEFAULT_TIME_STEP, with each
        parameter applied as PARAMETERS says (a joint's gain replaces the
        base's, then the scales multiply)."""
        settings: dict = {target: {} for target in ("task", "tool", "sensor", "gains", "scale", "joint", "simulation")}
        for name, value in self.parameters:
            parameter = PARAMETERS[name]
            settings[parameter.target][(parameter.key, parameter.joint) if parameter.joint is not None
                                       else parameter.key] = value
        task = None
        if self.task is not None:
            bias = settings["sensor"].pop("bias", None)
            sensor = SensorOptions(**settings["sensor"], seed=self.seed % (2 ** 31), kind=self.sensor)
            contact = {} if self.contact is None else {"contact": self.contact}
            if self.payload is not None:    # the base payload; a varied mass keeps its offset
                mass = settings["task"].get("payload", self.payload.mass)
                settings["task"]["payload"] = Payload(float(mass), self.payload.offset)
            task = make_task(self.task, self.robot, **{"duration": self.duration, **settings["task"]}, sensor=sensor,
                             tool=ToolTip(**settings["tool"]) if settings["tool"] else None, **contact)
            if self.faults is not None:     # then what the run varies on top
                self.faults.apply(sensor, task.normal)
                for key, value in settings["sensor"].items():
                    setattr(sensor, key, value)
            if bias is not None:            # along the press direction, as SensorFaults.bias
                sensor.bias = bias * np.asarray(task.normal, dtype=float)
        gains = (gains_from_json(self.gains) if self.gains is not None
                 else task_gains(self.robot) if task is not None else HybridGains())
        joints = joint_count(self.robot)
        position = {"kp": _per_joint(gains.kp, joints), "kv": _per_joint(gains.kv, joints)}
        for (key, joint), value in settings["joint"].items():
            if isinstance(position[key], np.ndarray):
                raise ValueError(f"--vary {key}{joint + 1}: the {robot_label(self.robot)} arm's {key} is a matrix; "
                                 f"vary {key}_scale")
            position[key][joint] = value
        both = settings["scale"].get("both", 1.0)
        for key in position:
            scale = both * settings["scale"].get(key, 1.0)
            position[key] = scale * position[key] if isinstance(position[key], np.ndarray) else \
                tuple(scale * k for k in position[key])
        gains = dataclasses.replace(gains, **position, **settings["gains"])
        return task, gains, settings["simulation"].get("time_step", DEFAULT_TIME_STEP)


def content_key(description: dict) -> str:
    """The hash a run's description is known by (20 hex digits of the
    sha256 of its sorted JSON): what a sweep resumes by, a worker's cache of
    built loops and the cache of default gains are keyed by."""
    text = json.dumps(description, sort_keys=True, default=_jsonable)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _jsonable(value):
    """numpy arrays and numbers, tuples' other contents: as JSON can hold them."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return repr(value)


def as_json(value):
    """``value`` as JSON reads it back (tuples as lists, arrays as lists)."""
    return json.loads(json.dumps(value, default=_jsonable))


def joint_count(robot) -> int:
    """The arm's degrees of freedom (``MakeArmPlant``'s parse, cached)."""
    return MakeArmPlant(robot).num_velocities()


def _per_joint(gain, joints: int):
    """A gain as one entry per joint (a uniform scalar broadcast), or the
    matrix itself."""
    gain = np.asarray(gain, dtype=float)
    return [float(gain)] * joints if gain.ndim == 0 else gain.tolist() if gain.ndim == 1 else gain


def robot_name(robot) -> str:
    """A robot's name (a robot file's: its path), as records give it."""
    return robot if isinstance(robot, str) else robot.name


def check_parameters(names, robot) -> None:
    """The parameters apply to ``robot`` (a name or a ``Robot``; a joint's
    gain needs the joint); ValueError, one line."""
    joints = joint_count(robot)
    for name in names:
        joint = PARAMETERS[name].joint
        if joint is not None and joint >= joints:
            raise ValueError(f"--vary {name}: the {robot_label(robot)} arm has {joints} joints")


def check_task_parameters(names, task: str) -> None:
    """The parameters are ones ``task`` uses (``gap`` moves only the
    approach's start, ``slide`` only the wall-slide's path); ValueError, one
    line."""
    for name in names:
        tasks = PARAMETERS[name].tasks
        if tasks is not None and task not in tasks:
            raise ValueError(f"--vary {name}: task {task} does not use it (only {', '.join(tasks)})")
