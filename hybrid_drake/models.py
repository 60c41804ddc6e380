"""Models shipped with hybrid_drake, found through ``package://hybrid_drake/``.

The ``models/`` folder of the source tree is installed inside the package as
``hybrid_drake/models`` (see ``pyproject.toml``); a source checkout uses the
folder beside the package.  Either way it is registered with Drake's
``PackageMap`` through its ``package.xml``, so URLs never depend on the working
directory.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
import sys
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import PackageMap, Parser
from pydrake.multibody.tree import BodyIndex, FrameIndex

from hybrid_drake.blocks.axes import SPATIAL_AXES, TRANSLATIONAL_AXES  # noqa: F401  (re-exported)

PACKAGE_NAME = "hybrid_drake"
TWO_LINK_URL = "package://hybrid_drake/two_link_an_hollerbach.urdf"
THREE_LINK_URL = "package://hybrid_drake/three_link_planar.urdf"
PANDA_URL = "package://hybrid_drake/panda_arm.urdf"     # 7 joints, end effector panda_tool

PLANAR_AXES = ("x", "y")


@dataclass(frozen=True)
class Robot:
    """An arm the tasks and the command line can use.

    model: a ``package://`` URL or a URDF/SDFormat file path; end_effector:
    the frame the tool is welded to (its sphere centred there); task_axes:
    the task rows (``hybrid_drake.blocks.kinematics.task_axis_indices``);
    start: the default start configuration (rad) of tasks that do not set
    their own; package_paths: the folders its ``package://`` URIs are
    resolved from (``make_parser``: ``--package-path`` and then
    ``ROS_PACKAGE_PATH`` as they were when it was loaded); locked: the
    movable joints the file has off the chain (a gripper's, a head's), as
    (joint name, position) pairs, each welded at its position in every
    plant of the arm (``load_arm``), the simulation's and the controller's
    alike.  Picklable (a sweep's workers rebuild their diagrams from it).
    """

    name: str
    model: str
    end_effector: str
    task_axes: tuple = PLANAR_AXES
    start: tuple | None = None
    package_paths: tuple = ()
    locked: tuple = ()

    def add_to(self, plant) -> list:
        """Parses the arm into ``plant`` (not finalized) as ``load_arm`` does,
        its ``locked`` joints welded."""
        return load_arm(plant, self.model, package_paths=self.package_paths, locked=self.locked)

    @property
    def is_planar(self) -> bool:
        return not any(axis in ("z", "rx", "ry") for axis in self.task_axes)


# Robots known by name: two planar arms (the paper's and a redundant one) and
# the 7-joint Franka Panda, whose start is its "ready" pose (tool pointing
# down, in front of the base).
ROBOTS = {
    "two-link": Robot("two-link", TWO_LINK_URL, "end_effector"),
    "three-link": Robot("three-link", THREE_LINK_URL, "end_effector"),
    "panda": Robot("panda", PANDA_URL, "panda_tool", SPATIAL_AXES,
                   (0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398)),
}

ROBOT_REQUIREMENTS = (
    "a serial chain of revolute or prismatic joints from the world (or from a root body the file "
    "leaves free, which is welded to the world) to the end-effector frame")

MAX_LISTED = 12         # names a message lists before it says "and N more"


def robot_label(robot) -> str:
    """A robot in a message, a title or a table: a named robot's name (a
    ``Robot`` or its name), a robot file's file name."""
    name = robot if isinstance(robot, str) else robot.name
    return name if name in ROBOTS else Path(name).name


def name_list(names, limit: int = MAX_LISTED) -> str:
    """``a, b, c`` (``..., and N more`` beyond ``limit`` names)."""
    names = list(names)
    if len(names) <= limit:
        return ", ".join(names)
    return ", ".join(names[:limit]) + f", and {len(names) - limit} more"


def ros_package_path() -> tuple:
    """The folders of the ``ROS_PACKAGE_PATH`` environment variable."""
    return tuple(p for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p)


def get_robot(robot, end_effector: str | None = None, package_paths=(), locks=()) -> Robot:
    """A ``Robot`` by name (``ROBOTS``), or a user's arm from a URDF/SDFormat
    file path with its ``end_effector`` frame (required then).

    The file's arm must be ``ROBOT_REQUIREMENTS``; fixed side branches
    (extra frames, welded links) may hang off the chain.  Joints without an
    actuator get one, its effort limit the file's ``<limit effort>``.
    ``package://`` URIs resolve from ``package_paths`` (folders holding
    packages, or package folders), then ``ROS_PACKAGE_PATH``.  Its task rows
    are all six [ω; v] for six or more joints, else the translational rows
    its end effector moves in at the start; its start is each joint a
    quarter of its half-range off mid-range, alternately up and down, a
    bent pose for the usual arms; a half-range is at most π (a joint that
    turns more than once — a ``continuous`` joint, limited or not — counts
    one turn centred on 0).

    Movable joints off the chain (a gripper's fingers, a head, a torso lift
    beside the arm) are locked: welded at the position ``locks`` gives
    (``JOINT=VALUE`` strings or (name, value) pairs, rad or m), else at
    their default position (inside their limits), said in one line on
    stderr; their links' mass stays on the arm.  A lock may also name a
    joint on the chain, which then is no degree of freedom of the arm.
    """
    locks = parse_locks(locks)
    if isinstance(robot, Robot):
        return robot
    if locks and robot in ROBOTS:
        raise ValueError(f"--lock: robot {robot} has no joints off its chain; --lock is for a robot file's")
    if robot in ROBOTS:
        return ROBOTS[robot] if end_effector in (None, ROBOTS[robot].end_effector) else \
            dataclasses.replace(ROBOTS[robot], end_effector=end_effector)
    path = Path(str(robot))
    if path.suffix.lower() not in (".urdf", ".sdf"):
        raise ValueError(f"unknown robot {robot!r}; choose one of {', '.join(ROBOTS)} or a .urdf/.sdf file")
    if not path.is_file():
        raise ValueError(f"robot file {robot} does not exist")
    if not end_effector:
        raise ValueError(f"robot file {robot}: say which frame is the end effector (--end-effector FRAME)")
    folders = []
    for folder in package_paths or ():
        if not Path(folder).is_dir():
            raise ValueError(f"--package-path {folder}: no such folder")
        folders.append(str(Path(folder).resolve()))
    return _user_robot(str(path.resolve()), end_effector, tuple(folders) + ros_package_path(), locks)


def parse_locks(locks) -> tuple:
    """(name, value) pairs from ``JOINT=VALUE`` strings (``--lock``) or
    pairs; ValueError (one line) for a malformed one or a joint named twice."""
    pairs = []
    for lock in locks or ():
        if isinstance(lock, str):
            name, equals, value = lock.partition("=")
            try:
                value = float(value) if equals and name.strip() else None
            except ValueError:
                value = None
            if value is None or not math.isfinite(value):
                raise ValueError(f"--lock {lock}: give JOINT=VALUE (a joint's name and its position, rad or m)")
            lock = (name.strip(), value)
        name, value = str(lock[0]), float(lock[1])
        if name in (p[0] for p in pairs):
            raise ValueError(f"--lock: joint {name!r} is locked twice")
        pairs.append((name, value))
    return tuple(pairs)


def _load_checked(path: str, package_paths: tuple, locked: tuple = (), announce: bool = False):
    """A finalized plant (with a SceneGraph, so that the geometry — a mesh
    file that does not exist, say — is checked here, once, as every loop
    will parse it) of the file at ``path``; Drake's failures as one line."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    plant, _ = AddMultibodyPlantSceneGraph(DiagramBuilder(), 0.0)
    try:
        load_arm(plant, path, announce=announce, package_paths=package_paths, locked=locked)
        plant.Finalize()
    except RuntimeError as error:
        raise ValueError(f"robot file {Path(path).name}: Drake cannot load it: "
                         f"{str(error).splitlines()[0]}") from None
    return plant


@functools.lru_cache(maxsize=16)
def _user_robot(path: str, end_effector: str, package_paths: tuple = (), locks: tuple = ()) -> Robot:
    name = Path(path).name
    check_inertias(path)
    plant = _load_checked(path, package_paths, announce=True)
    if not plant.HasFrameNamed(end_effector):
        # The frames a user can name: the links' and the file's own frames, not
        # the world's nor the frames Drake makes for each joint.
        joint_frames = {int(f.index()) for j in plant.GetJointIndices()
                        for f in (plant.get_joint(j).frame_on_parent(), plant.get_joint(j).frame_on_child())
                        if f.index() != f.body().body_frame().index()}
        frames = [plant.get_frame(FrameIndex(i)) for i in range(plant.num_frames())]
        frames = [f.name() for f in frames if int(f.index()) not in joint_frames
                  and f.body().index() != plant.world_body().index() and not f.name().startswith("__")]
        frames = list(dict.fromkeys(frames))
        raise ValueError(f"robot file {name}: no frame named {end_effector!r}; frames: {name_list(frames)}")
    off_chain = check_serial_chain(plant, end_effector, name)
    locked = resolve_locks(plant, locks, off_chain, name)
    if locked:
        plant = _load_checked(path, package_paths, locked)
        check_serial_chain(plant, end_effector, name)
        defaulted = [(j, v) for j, v in locked if j not in dict(locks)]
        told = [(j, v) for j, v in locked if j in dict(locks)]
        parts = []
        if defaulted:
            parts.append(f"{'the joint' if len(defaulted) == 1 else 'the joints'} off the chain to "
                         f"{end_effector!r} locked at their default positions: "
                         + name_list(f"{j} = {v:g}" for j, v in defaulted))
        if told:
            parts.append("locked as --lock says: " + name_list(f"{j} = {v:g}" for j, v in told))
        print(f"hybrid-drake: note: {name}: {'; '.join(parts)} (welded in the simulation and the analysis alike; "
              "their links' mass stays on the arm; --lock JOINT=VALUE sets a position)", file=sys.stderr)
    n = plant.num_positions()
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    finite = np.isfinite(lower) & np.isfinite(upper)
    low, high = np.where(finite, lower, -np.pi), np.where(finite, upper, np.pi)
    half = np.minimum(0.5 * (high - low), np.pi)
    # A joint that turns more than once (continuous) is centred on 0.
    middle = np.where(half < np.pi, 0.5 * (low + high), 0.0)
    start = middle + 0.25 * half * np.array([(-1.0) ** i for i in range(n)])
    if n >= 6:
        axes = SPATIAL_AXES
    else:
        from hybrid_drake.blocks.kinematics import task_jacobian

        J = task_jacobian(plant, start, end_effector, TRANSLATIONAL_AXES)
        moves = np.linalg.norm(J, axis=1) > 1e-9 * max(np.linalg.norm(J), 1e-300)
        axes = tuple(a for a, m in zip(TRANSLATIONAL_AXES, moves) if m)
    return Robot(path, path, end_effector, axes, tuple(float(q) for q in start), package_paths, locked)


def resolve_locks(plant, locks: tuple, off_chain: list, name: str) -> tuple:
    """The (joint, position) pairs to weld: every joint of ``off_chain`` (its
    position from ``locks``, else its default clamped to its limits) and any
    other joint ``locks`` names.  ValueError (one line) for a joint the file
    does not have, a joint that is not one-DOF, or a position outside the
    joint's limits."""
    given = dict(locks)
    for joint_name in given:
        if not plant.HasJointNamed(joint_name):
            movable = [plant.get_joint(j).name() for j in plant.GetJointIndices()
                       if plant.get_joint(j).num_velocities() == 1]
            raise ValueError(f"--lock {joint_name}: robot file {name} has no joint named {joint_name!r}; "
                             f"its movable joints: {name_list(movable)}")
        if plant.GetJointByName(joint_name).num_velocities() != 1:
            raise ValueError(f"--lock {joint_name}: not a one-DOF joint of robot file {name}")
    locked = []
    for joint_name in list(off_chain) + [j for j in given if j not in off_chain]:
        joint = plant.GetJointByName(joint_name)
        low, high = float(joint.position_lower_limits()[0]), float(joint.position_upper_limits()[0])
        if joint_name in given:
            value = given[joint_name]
            if not low - 1e-12 <= value <= high + 1e-12:
                raise ValueError(f"--lock {joint_name}={value:g}: outside the joint's limits [{low:g}, {high:g}]")
        else:
            value = min(max(float(joint.default_positions()[0]), low), high)
        locked.append((joint_name, value))
    return tuple(locked)


NEGLIGIBLE_INERTIA = 1e-4   # an invalid inertia within this of the arm's largest moment is a placeholder's


def check_inertias(model: str) -> None:
    """ValueError (one line, naming the link) for a link of the URDF or
    SDFormat file ``model`` whose mass is negative or not finite, or whose
    inertia about its centre of mass is not physically valid: a negative
    principal moment, or one larger than the sum of the other two (the
    triangle inequality).  Read from the file, since Drake's parser replaces
    such an inertia with a valid one and only warns.  A violation within
    NEGLIGIBLE_INERTIA of the file's largest principal moment (a placeholder
    link of 1e-8 kg, as published arms carry) is said in one line and kept."""
    try:
        root = ElementTree.parse(model).getroot()
    except (ElementTree.ParseError, OSError):
        return                                    # Drake's parser says what is wrong
    name = Path(model).name

    def number(element, key):
        if element is None:
            return None
        text = element.get(key)
        if text is None:
            child = element.find(key)
            text = child.text if child is not None else None
        try:
            return float(text) if text is not None else None
        except ValueError:
            return None

    invalid, largest = [], 0.0
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass_element = inertial.find("mass")
        mass = number(mass_element, "value") if mass_element is not None and mass_element.get("value") is not None \
            else (float(mass_element.text) if mass_element is not None and mass_element.text else None)
        if mass is not None and not (math.isfinite(mass) and mass >= 0):
            raise ValueError(f"robot file {name}: link {link.get('name')!r} has mass {mass:g} kg; a mass must be "
                             "finite and not negative")
        inertia = inertial.find("inertia")
        values = [number(inertia, k) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")]
        if inertia is None or any(v is None for v in values) or not mass:
            continue
        ixx, ixy, ixz, iyy, iyz, izz = values
        moments = np.linalg.eigvalsh(np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))
        largest = max(largest, float(np.max(np.abs(moments))))
        violation = max(-moments[0], moments[2] - moments[0] - moments[1])
        if violation > 1e-9 * max(float(np.max(np.abs(moments))), 1e-300):
            invalid.append((link.get("name"), moments, violation))
    for link_name, moments, violation in invalid:
        if violation > NEGLIGIBLE_INERTIA * largest:
            raise ValueError(f"robot file {name}: link {link_name!r} has an inertia that is not physically "
                             f"valid (principal moments {', '.join(f'{m:.3g}' for m in moments)} kg·m² about its "
                             "centre of mass: each must be ≥ 0 and none larger than the sum of the other two)")
    if invalid:
        print(f"hybrid-drake: note: {name}: {name_list(repr(n) for n, _, _ in invalid)}: an inertia not "
              f"physically valid by at most {max(v for _, _, v in invalid):.2g} kg·m², negligible against the "
              f"arm's (largest principal moment {largest:.3g} kg·m²); kept as Drake repairs it", file=sys.stderr)


_PACKAGE_URI = re.compile(r"package://([^/\s\"'<>]+)(/[^\s\"'<>]*)?")


def check_packages(model: str, package_map: PackageMap) -> None:
    """ValueError (one line) naming the first ``package://`` package the file
    ``model`` names that ``package_map`` does not know, and how to supply it."""
    if model.startswith("package://"):
        return
    text = Path(model).read_text(errors="replace")
    for match in _PACKAGE_URI.finditer(text):
        package = match.group(1)
        if not package_map.Contains(package):
            raise ValueError(f"robot file {Path(model).name}: package {package!r} ({match.group(0)}) is unknown; "
                             f"give --package-path DIR (the folder holding {package}/package.xml, or the package "
                             f"folder) or set ROS_PACKAGE_PATH")


def file_effort_limits(model: str) -> dict:
    """Joint name → the effort limit (N·m, or N for a prismatic joint) of
    its ``<limit effort>`` in a URDF file.  Drake's URDF parser makes an
    actuator, with that limit, only for a joint with a ``<transmission>``;
    for SDFormat it makes them itself."""
    if model.startswith("package://") or Path(model).suffix.lower() != ".urdf":
        return {}
    try:
        root = ElementTree.parse(model).getroot()
    except ElementTree.ParseError:
        return {}
    limits = {}
    for joint in root.findall("joint"):          # the robot's joints, not a transmission's <joint>
        limit = joint.find("limit")
        try:
            effort = float(limit.get("effort")) if limit is not None else math.nan
        except (TypeError, ValueError):
            continue
        if math.isfinite(effort) and effort > 0:
            limits[joint.get("name")] = effort
    return limits


def load_arm(plant, model: str, announce: bool = False, package_paths=(), locked=()) -> list:
    """Parses ``model`` (a ``package://`` URL or a file) into ``plant``: a root
    body the file leaves free is welded to the world (said on stderr when
    ``announce``), and every joint without an actuator gets one, with the
    effort limit of the file's ``<limit effort>`` (``file_effort_limits``;
    none: unlimited).  ``package_paths``: see ``make_parser``; a package the
    file names that is not found is a ValueError (``check_packages``).
    ``locked``: (joint name, position) pairs, each joint replaced by a weld
    of its two frames at that position (``weld_joint``)."""
    from pydrake.multibody.tree import JointActuatorIndex

    parser = make_parser(plant, package_paths)
    check_packages(model, parser.package_map())
    instances = parser.AddModels(url=model) if model.startswith("package://") else parser.AddModels(file_name=model)
    efforts = file_effort_limits(model)
    for instance in instances:
        bodies = [plant.get_body(b) for b in plant.GetBodyIndices(instance)]
        children = {int(plant.get_joint(j).child_body().index()) for j in plant.GetJointIndices(instance)}
        roots = [b for b in bodies if int(b.index()) not in children]
        if len(roots) > 1:
            raise ValueError(f"robot {Path(model).name}: {len(roots)} unconnected root bodies "
                             f"({', '.join(b.name() for b in roots)}); it must be {ROBOT_REQUIREMENTS}")
        for root in roots:
            plant.WeldFrames(plant.world_frame(), root.body_frame())
            if announce:
                print(f"hybrid-drake: note: {Path(model).name}: its root body {root.name()!r} is free; "
                      "welded to the world", file=sys.stderr)
        actuated = {int(plant.get_joint_actuator(JointActuatorIndex(a)).joint().index())
                    for a in range(plant.num_actuators())}
        for j in plant.GetJointIndices(instance):
            joint = plant.get_joint(j)
            if joint.num_velocities() == 1 and int(j) not in actuated:
                plant.AddJointActuator(f"{joint.name()}_actuator", joint, efforts.get(joint.name(), math.inf))
    if locked and plant.num_constraints():
        release_mimics(plant, model, {name for name, _ in locked})
    for joint_name, position in locked:
        weld_joint(plant, plant.GetJointByName(joint_name), position)
    return instances


def file_mimics(model: str) -> list:
    """(joint, the joint it mimics) of every ``<mimic>`` in a URDF file."""
    if model.startswith("package://") or Path(model).suffix.lower() != ".urdf":
        return []
    try:
        root = ElementTree.parse(model).getroot()
    except ElementTree.ParseError:
        return []
    return [(joint.get("name"), joint.find("mimic").get("joint")) for joint in root.findall("joint")
            if joint.find("mimic") is not None]


def release_mimics(plant, model: str, locked: set) -> None:
    """Removes the coupler constraints Drake's parser made of the file's
    ``<mimic>`` joints (a gripper's second finger follows the first), which
    must go before a joint they couple is removed: every one of them couples
    a joint that is being locked, so the lock holds both.  ValueError (one
    line) if a mimic couples joints that both stay movable, or the plant
    holds constraints the file's mimics do not explain."""
    mimics = file_mimics(model)
    free = [(a, b) for a, b in mimics if a not in locked and b not in locked]
    if free or len(mimics) != plant.num_constraints():
        what = (f"joint {free[0][0]!r} mimics {free[0][1]!r}, both on the chain" if free else
                f"{plant.num_constraints()} constraints that are not the file's mimic joints")
        raise ValueError(f"robot file {Path(model).name}: {what}; the arm's joints must be independent")
    for constraint in list(plant.GetConstraintIds()):
        plant.RemoveConstraint(constraint)


def weld_joint(plant, joint, position: float):
    """Replaces the one-DOF ``joint`` of the unfinalized ``plant`` (and its
    actuators) by a weld of its frames at ``position`` (rad or m): X_FM is
    the revolute joint's rotation about its axis, the prismatic joint's
    translation along it, so the child sits where the joint at that
    position puts it.  Returns the weld."""
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.common.eigen_geometry import AngleAxis
    from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint

    if isinstance(joint, RevoluteJoint):
        X_FM = RigidTransform(RotationMatrix(AngleAxis(position, joint.revolute_axis())), np.zeros(3))
    elif isinstance(joint, PrismaticJoint):
        X_FM = RigidTransform(position * np.asarray(joint.translation_axis()))
    else:
        raise ValueError(f"joint {joint.name()!r} is a {joint.type_name()} joint; only revolute and prismatic "
                         "joints can be locked")
    for index in [a for a in plant.GetJointActuatorIndices()
                  if plant.get_joint_actuator(a).joint().index() == joint.index()]:
        plant.RemoveJointActuator(plant.get_joint_actuator(index))
    parent, child = joint.frame_on_parent(), joint.frame_on_child()
    plant.RemoveJoint(joint)
    return plant.WeldFrames(parent, child, X_FM)


def check_serial_chain(plant, end_effector: str, name: str) -> list:
    """Raises ValueError unless every joint of the finalized ``plant`` is a
    revolute, prismatic or weld joint and ``end_effector`` hangs from the
    world on a chain of them (``ROBOT_REQUIREMENTS``).  Returns the names of
    the movable joints off that chain (``get_robot`` locks them).  Welded
    side branches have no degree of freedom, and their mass is the chain
    link's they hang on."""
    from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, WeldJoint

    parent_joint = {int(plant.get_joint(j).child_body().index()): plant.get_joint(j)
                    for j in plant.GetJointIndices()}
    for j in plant.GetJointIndices():
        joint = plant.get_joint(j)
        if not isinstance(joint, (RevoluteJoint, PrismaticJoint, WeldJoint)):
            raise ValueError(f"robot {name}: joint {joint.name()!r} is a {joint.type_name()} joint; "
                             f"it must be {ROBOT_REQUIREMENTS}")
    chain, body = set(), plant.GetFrameByName(end_effector).body()
    while int(body.index()) != int(plant.world_body().index()):
        joint = parent_joint.get(int(body.index()))
        if joint is None:
            raise ValueError(f"robot {name}: {end_effector!r} is not connected to the world; "
                             f"it must be {ROBOT_REQUIREMENTS}")
        chain.add(int(joint.index()))
        body = joint.parent_body()
    off = [plant.get_joint(j).name() for j in plant.GetJointIndices()
           if plant.get_joint(j).num_velocities() > 0 and int(j) not in chain]
    if plant.num_velocities() - sum(plant.get_joint(j).num_velocities() for j in plant.GetJointIndices()
                                    if plant.get_joint(j).name() in off) == 0:
        raise ValueError(f"robot {name}: no joints on the chain to {end_effector!r}; it must be {ROBOT_REQUIREMENTS}")
    return off


def collision_geometries(plant, exclude=()) -> list:
    """The collision geometries registered so far on ``plant``'s bodies
    (finalized or not), less the GeometryIds in ``exclude``."""
    skip = {g.get_value() for g in exclude}
    return [geometry for i in range(plant.num_bodies())
            for geometry in plant.GetCollisionGeometriesForBody(plant.get_body(BodyIndex(i)))
            if geometry.get_value() not in skip]


def describe_shapes(inspector, geometries) -> str:
    """``10 cylinders, 3 spheres``: the shapes of ``geometries`` by kind."""
    counts: dict = {}
    for geometry in geometries:
        kind = inspector.GetShape(geometry).__class__.__name__.lower()
        counts[kind] = counts.get(kind, 0) + 1
    plural = {"box": "boxes", "mesh": "meshes", "convex": "convex meshes"}
    return ", ".join(f"{n} {plural.get(k, k + 's') if n != 1 else k}" for k, n in sorted(counts.items()))


def models_directory() -> Path:
    """The folder that holds ``package.xml`` and the model files."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "models", here.parent / "models"):
        if (candidate / "package.xml").is_file():
            return candidate
    raise FileNotFoundError("hybrid_drake's models folder (package.xml) is missing from the installation")


def add_package(package_map: PackageMap) -> None:
    """Registers ``package://hybrid_drake`` with ``package_map`` (idempotent)."""
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(models_directory() / "package.xml"))


def add_package_paths(package_map: PackageMap, package_paths=()) -> None:
    """Registers the packages of ``package_paths`` with ``package_map``: a
    folder with a ``package.xml`` is that package, any other folder is
    searched for packages (``PackageMap.PopulateFromFolder``); a package
    already known keeps its first folder."""
    for folder in package_paths:
        found = PackageMap.MakeEmpty()
        manifest = Path(folder) / "package.xml"
        if manifest.is_file():
            found.AddPackageXml(str(manifest))
        elif Path(folder).is_dir():
            found.PopulateFromFolder(str(folder))
        for package in found.GetPackageNames():
            if not package_map.Contains(package):
                package_map.Add(package, found.GetPath(package))


def make_parser(plant, package_paths=()) -> Parser:
    """A ``Parser`` for ``plant`` that resolves ``package://hybrid_drake/``
    and the packages of ``package_paths`` (``add_package_paths``)."""
    parser = Parser(plant)
    add_package(parser.package_map())
    add_package_paths(parser.package_map(), package_paths)
    return parser


def resolve_url(url: str) -> str:
    """The file a ``package://`` URL names (for tools that need a filename)."""
    package_map = PackageMap()
    add_package(package_map)
    return package_map.ResolveUrl(url)


def gravity_acts_on(plant, samples: int = 5) -> bool:
    """Whether gravity exerts joint torques on the arm anywhere: τ_g(θ) at a
    few seeded configurations within its limits (π where unlimited)."""
    context = plant.CreateDefaultContext()
    lower = np.where(np.isfinite(plant.GetPositionLowerLimits()), plant.GetPositionLowerLimits(), -np.pi)
    upper = np.where(np.isfinite(plant.GetPositionUpperLimits()), plant.GetPositionUpperLimits(), np.pi)
    for q in np.random.default_rng(0).uniform(lower, upper, size=(samples, plant.num_positions())):
        plant.SetPositions(context, q)
        if np.max(np.abs(plant.CalcGravityGeneralizedForces(context))) > 1e-9:
            return True
    return False


def joint_damping(plant) -> np.ndarray:
    """D (n): the viscous damping of each of the finalized ``plant``'s
    one-DOF joints, by velocity index (N·m·s/rad or N·s/m; the file's
    ``<dynamics damping>``), which Drake's plant applies as τ = −D θ̇."""
    damping = np.zeros(plant.num_velocities())
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities() == 1 and hasattr(joint, "default_damping"):
            damping[joint.velocity_start()] = float(joint.default_damping())
    return damping


_ANNOUNCED_FILTERS: set = set()


def note_arm_collisions(robot_name: str, scene_graph, geometries) -> None:
    """Says once per process and robot, on stderr, that the arm's own
    collision ``geometries`` touch nothing (the contact scenario filters
    them: ``hybrid_drake.tasks.scenarios.ContactScenario.add_geometry``)."""
    key = (robot_name, len(geometries))
    if not geometries or key in _ANNOUNCED_FILTERS:
        return
    _ANNOUNCED_FILTERS.add(key)
    print(f"hybrid-drake: note: {Path(robot_name).name}: its {len(geometries)} collision geometries "
          f"({describe_shapes(scene_graph.model_inspector(), geometries)}) touch neither each other nor the "
          "surfaces, in the simulation and the analysis alike: only the tool touches", file=sys.stderr)
