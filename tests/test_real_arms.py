"""Real public arm descriptions (tests/data) and robot files as users have
them: collision geometry, continuous joints, side branches, SDFormat,
package:// URIs, effort and velocity limits, and the one-line refusals."""

import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import pytest

from hybrid_drake import models
from hybrid_drake.cli import main
from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.models import get_robot
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

DATA = Path(__file__).parent / "data"
UR3E = DATA / "ur3e" / "ur3e_cylinders_collision.urdf"
JACO = DATA / "jaco" / "j2s7s300_arm.urdf"
IIWA7 = DATA / "iiwa7" / "iiwa7_with_box_collision.sdf"
IIWA14 = DATA / "iiwa14" / "iiwa14_no_collision.urdf"
ARMS = [(IIWA14, "iiwa_link_7", 7), (UR3E, "ur_tool0", 6), (JACO, "j2s7s300_link_7", 7), (IIWA7, "iiwa_link_7", 7)]


def file_limits(path: Path) -> dict:
    """Joint name -> (lower, upper, effort, velocity) read from the file itself."""
    root = ElementTree.parse(path).getroot()
    limits = {}
    for joint in root.findall("joint") + root.findall("model/joint"):     # not a transmission's <joint>
        if joint.get("type") == "fixed":
            continue
        if path.suffix == ".urdf":
            limit = joint.find("limit")
            lower, upper = limit.get("lower"), limit.get("upper")
            effort, velocity = limit.get("effort"), limit.get("velocity")
        else:
            limit = joint.find("axis/limit")
            lower, upper, effort, velocity = (limit.find(k).text for k in ("lower", "upper", "effort", "velocity"))
        limits[joint.get("name")] = tuple(float(v) for v in (lower, upper, effort, velocity))
    return limits


@pytest.mark.parametrize("path, frame, joints", ARMS, ids=lambda a: a.parent.name if isinstance(a, Path) else None)
def test_each_real_arm_loads_with_its_limits_and_a_start_inside_them(path, frame, joints):
    robot = get_robot(str(path), frame)
    plant = MakeArmPlant(robot)
    assert plant.num_positions() == plant.num_actuators() == joints
    limits = file_limits(path)
    names = [plant.get_joint_actuator(a).joint().name() for a in plant.GetJointActuatorIndices()]
    np.testing.assert_allclose(plant.GetEffortUpperLimits(), [limits[n][2] for n in names])
    np.testing.assert_allclose(plant.GetVelocityUpperLimits(), [limits[n][3] for n in names])
    start = np.array(robot.start)
    assert np.all(start >= plant.GetPositionLowerLimits()) and np.all(start <= plant.GetPositionUpperLimits())
    assert np.all(np.abs(start) <= np.pi)           # within one turn, continuous joints too


def test_continuous_joints_of_the_jaco_start_within_a_turn():
    # The file keeps Kinova's ±10000° for its continuous joints; a quarter of
    # that half-range would start them 43.6 rad off.
    robot = get_robot(str(JACO), "j2s7s300_link_7")
    np.testing.assert_allclose(np.array(robot.start)[[0, 2, 4, 6]], np.pi / 4)


UR3E_NOTE = ("ur3e_cylinders_collision.urdf: its 13 collision geometries (10 cylinders, 3 spheres) touch neither "
             "each other nor the surfaces, in the simulation and the analysis alike: only the tool touches")


@pytest.mark.parametrize("path, frame, note, loop", [
    (UR3E, "ur_tool0", UR3E_NOTE, []),
    (UR3E, "ur_tool0", UR3E_NOTE, ["--time-step", "0", "--contact", "hydroelastic-sap-5mm"]),     # continuous
    (IIWA7, "iiwa_link_7", "iiwa7_with_box_collision.sdf: its 8 collision geometries (8 boxes) touch neither "
                           "each other nor the surfaces, in the simulation and the analysis alike: only the tool "
                           "touches", []),
])
def test_stability_of_an_arm_with_collision_geometry_ends_without_a_traceback(path, frame, note, loop, capsys,
                                                                              monkeypatch):
    # Drake's AutoDiffXd point contact has no cylinder-cylinder or box-box query.
    monkeypatch.setattr(models, "_ANNOUNCED_FILTERS", set())
    code = main(["stability", "--robot", str(path), "--end-effector", frame, "--task", "table-circle",
                 "--scheme", "stable", "--samples", "1", *loop])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "Traceback" not in out.err
    assert f"hybrid-drake: note: {note}" in out.err.splitlines()
    assert any(line.startswith("stable: 1 equilibrium in contact") for line in out.out.splitlines())


def test_in_simulation_only_the_tool_touches_the_surface():
    """The table is a half-space through the tool: the UR3e's base and lower
    links lie inside it; Drake's contact results must hold the tool only."""
    task = make_task("table-circle", str(UR3E), end_effector="ur_tool0", duration=0.3)
    simulation = build_task_simulation(task, "stable")
    result = run_task(simulation, chunks=3)
    plant = simulation.closed_loop.plant
    contact = plant.get_contact_results_output_port().Eval(simulation.closed_loop.plant.GetMyContextFromRoot(
        simulation.simulator.get_context()))
    tool = simulation.closed_loop.extras["tool_body"].index()
    pairs = [contact.point_pair_contact_info(i) for i in range(contact.num_point_pair_contacts())]
    assert pairs, "the tool presses on the table"
    assert all(tool in (p.bodyA_index(), p.bodyB_index()) for p in pairs)
    assert not result.diverged
    # 15 N pressed, by Drake's contact force (the arm inside the table would add hundreds).
    assert abs(result.normal_force[-1] - 15.0) < 3.0


# Generated arms: a package, continuous joints, side branches, limits.

LINK = """  <link name="{name}">{visual}
    <inertial><origin xyz="0 0 {c}"/><mass value="{m}"/>
      <inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{j}"/></inertial>
  </link>
"""
JOINT = """  <joint name="{name}" type="{kind}">
    <parent link="{parent}"/><child link="{child}"/><origin xyz="0 0 {z}"/><axis xyz="{axis}"/>
    {limit}
  </joint>
"""
LIMIT = '<limit lower="-2.5" upper="2.5" effort="{effort}" velocity="{velocity}"/>'


def arm_text(first="revolute", effort=50.0, velocity=2.0, mesh=None, side=None) -> str:
    """A yaw-pitch-pitch arm with a tip frame 0.3 m past the last joint;
    ``first`` the yaw joint's type (``continuous``: no limit element but
    effort and velocity), ``mesh`` a visual mesh URI on l3, ``side`` a side
    branch on l2: ``fixed`` (a 2 kg link and an extra frame) or a joint type."""
    visual = f'\n    <visual><geometry><mesh filename="{mesh}"/></geometry></visual>' if mesh else ""
    links = "".join(LINK.format(name=n, c=c, m=m, i=i, j=j, visual=visual if n == "l3" else "")
                    for n, c, m, i, j in [("base", 0.05, 2.0, 0.01, 0.01), ("l1", 0.1, 1.5, 0.01, 0.005),
                                          ("l2", 0.2, 1.0, 0.02, 0.002), ("l3", 0.15, 0.6, 0.01, 0.001)])
    limit = LIMIT.format(effort=effort, velocity=velocity)
    joints = "".join(JOINT.format(name=n, kind=k, parent=p, child=c, z=z, axis=a,
                                  limit=(f'<limit effort="{effort}" velocity="{velocity}"/>' if k == "continuous"
                                         else limit))
                     for n, k, p, c, z, a in [("yaw", first, "base", "l1", 0.1, "0 0 1"),
                                              ("pitch1", "revolute", "l1", "l2", 0.2, "0 1 0"),
                                              ("pitch2", "revolute", "l2", "l3", 0.4, "0 1 0")])
    tip = '  <link name="tip"/>\n  <joint name="tip_weld" type="fixed"><parent link="l3"/><child link="tip"/>' \
          '<origin xyz="0 0 0.3"/></joint>\n'
    extra = ""
    if side is not None:
        extra = LINK.format(name="side", c=0.0, m=2.0, i=0.002, j=0.002, visual="") + JOINT.format(
            name="side_mount", kind=side, parent="l2", child="side", z=0.2, axis="1 0 0",
            limit="" if side == "fixed" else limit).replace('<origin xyz="0 0 0.2"/>', '<origin xyz="0.05 0 0.2"/>')
        extra += '  <link name="camera"/>\n  <joint name="camera_mount" type="fixed"><parent link="side"/>' \
                 '<child link="camera"/><origin xyz="0 0.05 0"/></joint>\n'
    return f'<?xml version="1.0"?>\n<robot name="my_arm">\n{links}{joints}{tip}{extra}</robot>\n'


@pytest.fixture
def package(tmp_path):
    """A workspace tmp_path/ws holding the package my_arm (package.xml, its
    URDF naming package://my_arm/meshes/l3.obj, and that mesh)."""
    root = tmp_path / "ws" / "my_arm"
    (root / "urdf").mkdir(parents=True)
    (root / "meshes").mkdir()
    (root / "package.xml").write_text(
        '<?xml version="1.0"?>\n<package format="2"><name>my_arm</name><version>0.0.1</version>'
        '<description>a test arm</description><maintainer email="a@example.com">a</maintainer>'
        '<license>BSD</license></package>\n')
    (root / "meshes" / "l3.obj").write_text("v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nf 1 2 3\n")
    urdf = root / "urdf" / "arm.urdf"
    urdf.write_text(arm_text(mesh="package://my_arm/meshes/l3.obj"))
    return urdf


def _wall_slide(urdf, *extra):
    return main(["simulate", "--robot", str(urdf), "--end-effector", "tip", "--task", "wall-slide", "--duration",
                 "0.3", "--force", "5", *extra])


@pytest.mark.parametrize("where", ["workspace", "package folder", "ROS_PACKAGE_PATH"])
def test_package_uris_resolve_from_package_path_or_ros_package_path(package, where, capsys, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    workspace = package.parent.parent.parent
    if where == "ROS_PACKAGE_PATH":
        monkeypatch.setenv("ROS_PACKAGE_PATH", str(workspace))
        extra = []
    else:
        extra = ["--package-path", str(workspace if where == "workspace" else package.parent.parent)]
    code = _wall_slide(package, *extra)
    out = capsys.readouterr()
    assert code == 0, out.err
    assert [line.split()[1] for line in out.out.splitlines() if line.startswith("stable")] == ["False"]
    robot = get_robot(str(package), "tip", extra[1:])
    assert any(Path(p) == workspace.resolve() or Path(p) == package.parent.parent.resolve()
               for p in robot.package_paths)     # carried by the Robot, for a sweep's workers


def test_an_unknown_package_is_one_line_with_how_to_supply_it(package, capsys, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    assert _wall_slide(package) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "hybrid-drake: error: robot file arm.urdf: package 'my_arm' (package://my_arm/meshes/l3.obj) is unknown; "
        "give --package-path DIR (the folder holding my_arm/package.xml, or the package folder) or set "
        "ROS_PACKAGE_PATH")


def test_a_missing_mesh_of_a_known_package_is_one_line(package, capsys, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    (package.parent.parent / "meshes" / "l3.obj").unlink()
    assert _wall_slide(package, "--package-path", str(package.parent.parent)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("hybrid-drake: error: robot file arm.urdf: Drake cannot load it: ")
    assert "package://my_arm/meshes/l3.obj' resolved to" in err[-1] and "does not exist" in err[-1]


def test_a_continuous_joint_runs_a_wall_slide_without_diverging(tmp_path, capsys):
    path = tmp_path / "continuous.urdf"
    path.write_text(arm_text(first="continuous"))
    plant = MakeArmPlant(get_robot(str(path), "tip"))
    assert np.isinf(plant.GetPositionUpperLimits()[0])          # no position limit
    code = main(["simulate", "--robot", str(path), "--end-effector", "tip", "--task", "wall-slide",
                 "--duration", "1.0", "--force", "5"])
    out = capsys.readouterr()
    assert code == 0, out.err
    row = [line.split() for line in out.out.splitlines() if line.startswith("stable")][0]
    assert row[1] == "False" and float(row[3].rstrip("%")) < 5.0


def test_a_fixed_side_branch_is_part_of_the_arm(tmp_path, capsys):
    path = tmp_path / "side.urdf"
    path.write_text(arm_text(side="fixed"))
    robot = get_robot(str(path), "tip")
    plant = MakeArmPlant(robot)
    assert plant.num_positions() == 3
    # Its 2 kg count in the arm's (and so the controller's) model: 2 + 1.5 + 1 + 0.6 + 2.
    context = plant.CreateDefaultContext()
    assert plant.CalcTotalMass(context) == pytest.approx(7.1)
    code = main(["simulate", "--robot", str(path), "--end-effector", "tip", "--task", "wall-slide",
                 "--duration", "1.0", "--force", "5"])
    out = capsys.readouterr()
    assert code == 0, out.err
    row = [line.split() for line in out.out.splitlines() if line.startswith("stable")][0]
    assert row[1] == "False" and float(row[3].rstrip("%")) < 5.0
    # A frame on the side branch as the end effector: pitch2 then moves nothing it carries, and is locked.
    camera = get_robot(str(path), "camera")
    assert camera.locked == (("pitch2", 0.0),) and MakeArmPlant(camera).num_positions() == 2
    assert "the joint off the chain to 'camera' locked at their default positions: pitch2 = 0" in \
        capsys.readouterr().err


@pytest.mark.parametrize("side, end_effector, message", [
    ("fixed", "hand", "robot file side.urdf: no frame named 'hand'; frames: base, l1, l2, l3, tip, side, camera"),
])
def test_chain_and_frame_errors_name_what_is_wrong(tmp_path, side, end_effector, message, capsys):
    path = tmp_path / "side.urdf"
    path.write_text(arm_text(side=side))
    assert main(["stability", "--robot", str(path), "--end-effector", end_effector, "--task", "wall-slide"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == "hybrid-drake: error: " + message.replace(
        "robot file side.urdf: robot side.urdf", "robot side.urdf")


def test_a_start_beyond_a_joint_limit_is_one_line(tmp_path, capsys):
    path = tmp_path / "arm.urdf"
    path.write_text(arm_text())
    assert main(["simulate", "--robot", str(path), "--end-effector", "tip", "--task", "wall-slide",
                 "--start", "10,150,20"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "hybrid-drake: error: --start: joint 'pitch1' at 150° is outside its limits [-143.2°, 143.2°]")


def test_effort_and_velocity_limits_are_applied_and_reported(tmp_path, capsys):
    """A 200 N press on joints limited to 3 N·m: Drake's own applied
    actuation (net_actuation) never exceeds the limits, while the command
    does and the output says so."""
    path = tmp_path / "weak.urdf"
    path.write_text(arm_text(effort=3.0, velocity=0.05))
    task = make_task("wall-slide", str(path), 200.0, end_effector="tip", duration=0.3)
    simulation = build_task_simulation(task, "stable")
    result = run_task(simulation, chunks=3)
    applied = simulation.loggers["applied_actuation"].FindLog(simulation.simulator.get_context()).data()
    assert np.max(np.abs(applied)) <= 3.0 + 1e-9
    assert np.max(np.abs(applied)) == pytest.approx(3.0)          # it is at the limit, not short of it
    assert np.nanmax(result.peak_effort_ratio) > 1.0
    record = result.to_json()
    assert max(record["peak_applied_torque"]) <= 3.0 + 1e-9
    assert len(record["peak_velocity_ratio"]) == 3 and record["velocity_limits"] == [0.05] * 3
    assert {p["kind"] for p in record["problems"]} >= {"effort-saturation", "limit-breach"}
    code = main(["simulate", "--robot", str(path), "--end-effector", "tip", "--task", "wall-slide",
                 "--duration", "0.3", "--force", "200"])
    out = capsys.readouterr().out.splitlines()
    assert code == 0
    row = next(line for line in out if line.startswith("stable "))
    problems = row.split("problems: ", 1)[1]
    assert problems.startswith("effort saturated on ") and "x its limit (3 N·m)" in problems
    assert "; velocity limit exceeded: joint " in problems and "x its limit (0.05 rad/s) from " in problems


def test_drake_model_warnings_are_shown_once(tmp_path, capsys):
    # An element Drake's parser does not support, on one joint: one warning line, though the file is parsed
    # by every plant of the run.
    text = arm_text().replace('<axis xyz="0 1 0"/>', '<axis xyz="0 1 0"/><safety_controller k_velocity="1"/>', 1)
    assert "safety_controller" in text
    path = tmp_path / "unsupported.urdf"
    path.write_text(text)
    main(["simulate", "--robot", str(path), "--end-effector", "tip", "--task", "wall-slide", "--duration", "0.05"])
    err = capsys.readouterr().err.splitlines()
    shown = [line for line in err if line.startswith("hybrid-drake: drake: ") and "safety_controller" in line]
    assert len(shown) == 1 and "unsupported.urdf" in shown[0]


def test_a_negative_moment_of_inertia_is_refused_naming_the_link(tmp_path, capsys):
    text = arm_text().replace('ixx="0.02"', 'ixx="-0.02"', 1)     # l2: a negative moment of inertia
    path = tmp_path / "bad_inertia.urdf"
    path.write_text(text)
    assert main(["simulate", "--robot", str(path), "--end-effector", "tip", "--task", "wall-slide"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "link 'l2' has an inertia that is not physically valid" in err[0]


def test_limits_flag_a_ratio_just_above_one_and_not_one_below():
    from hybrid_drake.tasks.problems import limits_exceeded

    def exceeded(effort, velocity):
        fractions = {"effort": np.array([[0.2, effort]]), "velocity": np.array([[velocity, 0.1]])}
        return limits_exceeded(np.array([0.5]), fractions, {"effort": ("a", "b"), "velocity": ("a", "b")})

    assert exceeded(0.99, 1.0) == []                 # at the limit is not beyond it
    assert exceeded(1.05, 1.5) == [{"joint": "a", "kind": "velocity", "first_time": 0.5, "peak": 1.5},
                                   {"joint": "b", "kind": "effort", "first_time": 0.5, "peak": 1.05}]
