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
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import PackageMap, Parser
from pydrake.multibody.tree import BodyIndex

PACKAGE_NAME = "hybrid_drake"
TWO_LINK_URL = "package://hybrid_drake/two_link_an_hollerbach.urdf"
THREE_LINK_URL = "package://hybrid_drake/three_link_planar.urdf"
PANDA_URL = "package://hybrid_drake/panda_arm.urdf"     # 7 joints, end effector panda_tool

PLANAR_AXES = ("x", "y")
SPATIAL_AXES = ("rx", "ry", "rz", "x", "y", "z")


@dataclass(frozen=True)
class Robot:
    """An arm the tasks and the command line can use.

    model: a ``package://`` URL or a URDF/SDFormat file path; end_effector:
    the frame the tool is welded to (its sphere centred there); task_axes:
    the task rows (``hybrid_drake.blocks.kinematics.task_axis_indices``);
    start: the default start configuration (rad) of tasks that do not set
    their own.  Picklable (a sweep's workers rebuild their diagrams from it).
    """

    name: str
    model: str
    end_effector: str
    task_axes: tuple = PLANAR_AXES
    start: tuple | None = None

    def add_to(self, plant) -> list:
        """Parses the arm into ``plant`` (not finalized) as ``load_arm`` does."""
        return load_arm(plant, self.model)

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


def get_robot(robot, end_effector: str | None = None) -> Robot:
    """A ``Robot`` by name (``ROBOTS``), or a user's arm from a URDF/SDFormat
    file path with its ``end_effector`` frame (required then).

    The file's arm must be ``ROBOT_REQUIREMENTS``; joints without an
    actuator get one (effort limit from the file).  Its task rows are all
    six [ω; v] for six or more joints, else the translational rows its
    end effector moves in at the start; its start is each joint a quarter of
    its half-range off mid-range, alternately up and down (π for a
    half-range where a joint is unlimited), a bent pose for the usual arms.
    """
    if isinstance(robot, Robot):
        return robot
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
    return _user_robot(str(path.resolve()), end_effector)


@functools.lru_cache(maxsize=16)
def _user_robot(path: str, end_effector: str) -> Robot:
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    name = Path(path).name
    try:
        load_arm(plant, path, announce=True)
        plant.Finalize()
    except RuntimeError as error:
        raise ValueError(f"robot file {name}: Drake cannot load it: {str(error).splitlines()[0]}") from None
    if not plant.HasFrameNamed(end_effector):
        raise ValueError(f"robot file {name}: no frame named {end_effector!r}")
    check_serial_chain(plant, end_effector, name)
    n = plant.num_positions()
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    finite = np.isfinite(lower) & np.isfinite(upper)
    middle = np.where(finite, 0.5 * (lower + upper), 0.0)
    half = np.where(finite, 0.5 * (upper - lower), np.pi)
    start = middle + 0.25 * half * np.array([(-1.0) ** i for i in range(n)])
    if n >= 6:
        axes = SPATIAL_AXES
    else:
        from hybrid_drake.blocks.kinematics import task_jacobian

        J = task_jacobian(plant, start, end_effector, ("x", "y", "z"))
        moves = np.linalg.norm(J, axis=1) > 1e-9 * max(np.linalg.norm(J), 1e-300)
        axes = tuple(a for a, m in zip(("x", "y", "z"), moves) if m)
    return Robot(path, path, end_effector, axes, tuple(float(q) for q in start))


def load_arm(plant, model: str, announce: bool = False) -> list:
    """Parses ``model`` (a ``package://`` URL or a file) into ``plant``: a root
    body the file leaves free is welded to the world (said on stderr when
    ``announce``), and every joint without an actuator gets one."""
    from pydrake.multibody.tree import JointActuatorIndex

    parser = make_parser(plant)
    instances = parser.AddModels(url=model) if model.startswith("package://") else parser.AddModels(file_name=model)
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
                plant.AddJointActuator(f"{joint.name()}_actuator", joint)
    return instances


def check_serial_chain(plant, end_effector: str, name: str) -> None:
    """Raises ValueError unless every degree of freedom of the finalized
    ``plant`` is a one-DOF joint on the path from the world to
    ``end_effector`` (``ROBOT_REQUIREMENTS``)."""
    from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, WeldJoint

    parent_joint = {int(plant.get_joint(j).child_body().index()): plant.get_joint(j)
                    for j in plant.GetJointIndices()}
    for j in plant.GetJointIndices():
        joint = plant.get_joint(j)
        if not isinstance(joint, (RevoluteJoint, PrismaticJoint, WeldJoint)):
            raise ValueError(f"robot {name}: joint {joint.name()!r} is a {joint.type_name()} joint; "
                             f"it must be {ROBOT_REQUIREMENTS}")
    on_path, body = 0, plant.GetFrameByName(end_effector).body()
    while int(body.index()) != int(plant.world_body().index()):
        joint = parent_joint.get(int(body.index()))
        if joint is None:
            raise ValueError(f"robot {name}: {end_effector!r} is not connected to the world; "
                             f"it must be {ROBOT_REQUIREMENTS}")
        on_path += joint.num_velocities()
        body = joint.parent_body()
    if on_path != plant.num_velocities() or plant.num_positions() != plant.num_velocities():
        raise ValueError(f"robot {name}: {plant.num_velocities() - on_path} joint(s) are not on the chain to "
                         f"{end_effector!r}; it must be {ROBOT_REQUIREMENTS}")
    if plant.num_velocities() == 0:
        raise ValueError(f"robot {name}: no joints; it must be {ROBOT_REQUIREMENTS}")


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


def make_parser(plant) -> Parser:
    """A ``Parser`` for ``plant`` that resolves ``package://hybrid_drake/``."""
    parser = Parser(plant)
    add_package(parser.package_map())
    return parser


def resolve_url(url: str) -> str:
    """The file a ``package://`` URL names (for tools that need a filename)."""
    package_map = PackageMap()
    add_package(package_map)
    return package_map.ResolveUrl(url)
