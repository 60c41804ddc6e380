"""Task placement (hybrid_drake.tasks.placement): a user's arm gets its
surface and path where it can do them, the whole path is checked by
inverse kinematics, and a path it cannot do is refused in one line.

The checks here are independent of the placement code: forward kinematics
from Drake's frames, a finite-difference Jacobian, the joint limits read
from the plant, and the shipped tasks as they were built before placement
existed."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from hybrid_drake.application.world import check_placement
from hybrid_drake.cli import main
from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.models import ROBOTS
from hybrid_drake.tasks.contact_tasks import make_task
from hybrid_drake.tasks.placement import (IK_RESIDUAL, MIN_CONDITIONING, MIN_LIMIT_MARGIN, PATH_POINTS,
                                          check_task_path, world_translation)

IIWA = str(Path(__file__).parent / "data" / "iiwa14" / "iiwa14_no_collision.urdf")
IIWA_TOOL = "iiwa_link_7"


def pose(plant, q, frame):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    X = plant.GetFrameByName(frame).CalcPoseInWorld(context)
    return X.rotation().matrix(), X.translation()


@pytest.fixture(scope="module")
def iiwa_circle():
    return make_task("table-circle", IIWA, end_effector=IIWA_TOOL)


def test_the_iiwa14_table_circle_is_placed_where_the_arm_presses_down_with_margins(iiwa_circle):
    task = iiwa_circle
    plant = MakeArmPlant(task.arm)
    # Its default start (a bent pose, tool pointing up) is refused; IK found another.
    assert task.placement.how == "inverse kinematics"
    assert "singularity" in task.placement.rejected
    R0, p0 = pose(plant, task.q0, IIWA_TOOL)
    # The tool's z axis presses straight down on a horizontal table just below the tool.
    assert R0[:, 2] @ np.array([0.0, 0.0, -1.0]) == pytest.approx(1.0, abs=1e-6)
    table = task.scenario.surfaces[0]
    assert table.inward_normal == pytest.approx([0.0, 0.0, -1.0])
    assert table.point[2] == pytest.approx(p0[2] - task.scenario.tool.radius, abs=1e-9)
    assert table.point[2] >= 0.0                        # not below the arm's mount
    # Every point of the path: joints inside their limits by the margin, well conditioned.
    check = check_task_path(task)
    assert check.ok, check.reason
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    span = upper - lower
    q = check.joint_angles
    assert q.shape == (PATH_POINTS, 7)
    assert np.all(q - lower >= MIN_LIMIT_MARGIN * span) and np.all(upper - q >= MIN_LIMIT_MARGIN * span)
    assert check.min_limit_margin == pytest.approx(np.min(np.minimum(q - lower, upper - q) / span))
    assert check.min_conditioning >= MIN_CONDITIONING
    # Of the starts the search checked and found passing, the best conditioned.
    scores = task.placement.passing_conditioning
    assert len(scores) >= 2 and check.min_conditioning == max(scores) > min(scores)


def test_the_check_holds_the_orientation_and_follows_the_path_by_forward_kinematics(iiwa_circle):
    task = iiwa_circle
    plant = MakeArmPlant(task.arm)
    check = check_task_path(task)
    R0, _ = pose(plant, task.q0, IIWA_TOOL)
    for s, q in zip(check.arc_length, check.joint_angles):
        R, p = pose(plant, q, IIWA_TOOL)
        np.testing.assert_allclose(R, R0, atol=1e-9)                       # orientation held
        expected = world_translation(task.origin + task.path_offset(s)[0], list(range(6)))
        np.testing.assert_allclose(p, expected, atol=1e-9)                  # on the circle
    # The circle: 23 points evenly round (the 24th closes it) at 5 cm from
    # their centroid, in a horizontal plane.
    points = np.array([pose(plant, q, IIWA_TOOL)[1] for q in check.joint_angles])
    np.testing.assert_allclose(points[-1], points[0], atol=1e-9)
    centre = points[:-1].mean(axis=0)
    np.testing.assert_allclose(np.linalg.norm(points[:-1] - centre, axis=1), 0.05, atol=1e-9)
    assert np.ptp(points[:, 2]) < 1e-9
    assert np.all(check.residual <= IK_RESIDUAL)


def test_conditioning_matches_a_finite_difference_jacobian(iiwa_circle):
    task = iiwa_circle
    plant = MakeArmPlant(task.arm)
    check = check_task_path(task)
    q = check.joint_angles[5]
    R0, p0 = pose(plant, q, IIWA_TOOL)
    h = 1e-6
    columns = []
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        R1, p1 = pose(plant, q + dq, IIWA_TOOL)
        W = (R1 - R0) @ R0.T / h                          # [ω]× to first order
        columns.append(np.concatenate([[W[2, 1], W[0, 2], W[1, 0]], (p1 - p0) / h]))
    J = np.array(columns).T
    J[3:] /= check_reach(task)                  # m/rad rows per reach: rad/rad like the rotational rows
    sigma = np.linalg.svd(J, compute_uv=False)
    assert sigma[-1] / sigma[0] == pytest.approx(check.conditioning[5], rel=1e-4)
    # A known singularity: the iiwa stretched upright (all joints at 0).
    upright = make_task("table-circle", IIWA, end_effector=IIWA_TOOL, start_deg=[0.0] * 7)
    assert check_task_path(upright).conditioning[0] < 1e-9


def check_reach(task) -> float:
    """The iiwa's reach from its link lengths (the URDF's joint origins)."""
    plant = MakeArmPlant(task.arm)
    context = plant.CreateDefaultContext()
    points = [plant.GetFrameByName(f"iiwa_link_{i}").CalcPoseInWorld(context).translation() for i in range(1, 8)]
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def test_a_path_out_of_reach_is_refused_in_one_line(iiwa_circle):
    reach = check_reach(iiwa_circle)
    with pytest.raises(ValueError) as error:
        make_task("table-circle", IIWA, end_effector=IIWA_TOOL, circle_diameter=3.0)
    message = str(error.value)
    assert "\n" not in message
    span = re.search(r"and no placement can pass: the path spans ([0-9.]+) m, more than twice the arm's reach "
                     r"\(([0-9.]+) m\)$", message)
    assert 2.95 < float(span.group(1)) <= 3.0 and float(span.group(2)) == pytest.approx(reach, abs=1e-3)
    # Within twice the reach but not with the tool pointing down: every candidate tried, the best named.
    with pytest.raises(ValueError) as error:
        make_task("table-circle", IIWA, end_effector=IIWA_TOOL, circle_diameter=1.2)
    message = str(error.value)
    assert "\n" not in message and "no placement of the task passes (" in message and "; the best: " in message
    # A shipped arm keeps its start; the check names the first point it cannot reach.
    check = check_task_path(make_task("table-circle", "panda", circle_diameter=3.0))
    assert not check.ok and "\n" not in check.reason
    assert check.reason.startswith("task table-circle for robot panda: point ")
    assert "is out of reach with the tool's orientation held" in check.reason


@pytest.mark.parametrize("start, message", [
    ("0,0,0,0,0,0,0", "at the start the arm is near a singularity (σ_min/σ_max = 0.000 < 0.05, translational "
                      "rows per reach)"),
    ("0,30,0,-119,0,60,0", "at the start joint iiwa_joint_4 is at -119.0°, within 5 % of its range of its limit "
                           "-120.0°"),
    # Beyond a limit: refused by make_task's --start check before any placement.
    ("0,30,0,-125,0,60,0", "--start: joint 'iiwa_joint_4' at -125° is outside its limits [-120°, 120°]"),
])
def test_cli_refuses_a_start_it_cannot_run_from_in_one_line(start, message, capsys):
    assert main(["simulate", "--robot", IIWA, "--end-effector", IIWA_TOOL, "--task", "table-circle",
                 "--start", start]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    prefix = "" if message.startswith("--start") else "task table-circle for robot iiwa14_no_collision.urdf: "
    assert errors == [f"hybrid-drake: error: {prefix}{message}"]


def test_a_given_start_is_honoured_not_replaced():
    start = [10.0, 40.0, 0.0, -80.0, 0.0, 60.0, 0.0]
    task = make_task("table-circle", IIWA, end_effector=IIWA_TOOL, start_deg=start)
    np.testing.assert_allclose(task.q0, np.radians(start))
    assert task.placement is None
    assert check_task_path(task).ok


def test_the_cli_notes_a_user_arms_placement_in_one_line(iiwa_circle, capsys):
    check_placement(iiwa_circle)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("hybrid-drake: note: iiwa14_no_collision.urdf: table-circle placed "
                                               "by inverse kinematics")
    table_z = iiwa_circle.scenario.surfaces[0].point[2]
    assert f"table at z = {table_z:.3f} m" in err[0]
    assert "tool axis +z 0° from the press direction" in err[0]
    assert "path checked at 24 points" in err[0] and "σ_min/σ_max ≥ " in err[0]


@pytest.mark.parametrize("name", ["table-circle", "incline-circle", "wall-slide", "approach"])
def test_the_panda_tasks_are_unchanged_and_pass(name, capsys):
    plant = MakeArmPlant(ROBOTS["panda"])
    task = make_task(name, "panda")
    assert task.placement is None
    _, tip = pose(plant, np.array(ROBOTS["panda"].start), "panda_tool")
    np.testing.assert_allclose(task.origin[3:], tip, atol=1e-12)      # touching at the ready pose
    if task.standoff == 0:
        np.testing.assert_allclose(task.q0, ROBOTS["panda"].start)
    surface = task.scenario.surfaces[0]
    np.testing.assert_allclose(surface.point, tip + task.scenario.tool.radius * surface.inward_normal, atol=1e-12)
    check_placement(task)                     # passes, and a shipped arm gets no note
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("robot, name", [("two-link", "wall-slide"), ("two-link", "approach"),
                                         ("three-link", "wall-slide"), ("three-link", "approach"),
                                         ("two-link", "stretch"), ("three-link", "stretch")])
def test_the_planar_tasks_pass_and_stretch_is_checked_at_its_start_only(robot, name):
    task = make_task(name, robot)
    check = check_task_path(task)
    assert check.ok, check.reason
    if name == "stretch":          # it goes beyond full reach by design
        assert check.arc_length.tolist() == [0.0]
    elif name == "approach":       # from off the wall to the touch point
        assert check.arc_length.tolist() == [-task.standoff, 0.0]
    else:
        assert check.arc_length[-1] == pytest.approx(task.slide)


LINK = """  <link name="{name}">
    <inertial><origin xyz="0 0 {c}"/><mass value="{m}"/>
      <inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{j}"/></inertial>
  </link>
"""
JOINT = """  <joint name="{name}" type="continuous">
    <parent link="{parent}"/><child link="{child}"/><origin xyz="0 0 {z}"/><axis xyz="{axis}"/>
    <limit effort="50" velocity="2"/>
  </joint>
"""


def continuous_arm() -> str:
    """A 6-joint spatial arm (yaw, pitch, pitch, roll, pitch, roll), every
    joint continuous, its end-effector frame ``flange`` with z out of the
    last link."""
    names = ["base", "l1", "l2", "l3", "l4", "l5", "l6"]
    links = "".join(LINK.format(name=n, c=0.05, m=m, i=0.01, j=0.005)
                    for n, m in zip(names, [2.0, 1.5, 1.2, 1.0, 0.6, 0.4, 0.2]))
    joints = "".join(JOINT.format(name=f"j{k + 1}", parent=names[k], child=names[k + 1], z=z, axis=a)
                     for k, (z, a) in enumerate([(0.1, "0 0 1"), (0.2, "0 1 0"), (0.4, "0 1 0"),
                                                 (0.15, "0 0 1"), (0.25, "0 1 0"), (0.1, "0 0 1")]))
    flange = ('  <link name="flange"/>\n  <joint name="flange_weld" type="fixed"><parent link="l6"/>'
              '<child link="flange"/><origin xyz="0 0 0.08"/></joint>\n')
    return f'<?xml version="1.0"?>\n<robot name="continuous_arm">\n{links}{joints}{flange}</robot>\n'


def test_a_continuous_joint_arm_is_placed_without_joint_limits(tmp_path):
    path = tmp_path / "continuous_arm.urdf"
    path.write_text(continuous_arm())
    task = make_task("table-circle", str(path), end_effector="flange")
    plant = MakeArmPlant(task.arm)
    assert np.all(np.isinf(plant.GetPositionLowerLimits()))
    check = check_task_path(task)
    assert check.ok, check.reason
    assert np.all(np.isinf(check.limit_margin)) and check.summary().startswith("no joint limits")
    R0, _ = pose(plant, task.q0, "flange")
    assert R0[:, 2] @ np.array([0.0, 0.0, -1.0]) == pytest.approx(1.0, abs=1e-6)
    assert check.min_conditioning >= MIN_CONDITIONING
    assert not math.isnan(check.approach_angle) and check.approach_angle < 1e-3


def test_a_default_start_whose_path_passes_is_kept_when_no_placement_presses_along_the_tool_axis(tmp_path,
                                                                                                 monkeypatch):
    import hybrid_drake.tasks.placement as placement

    path = tmp_path / "continuous_arm.urdf"
    path.write_text(continuous_arm())
    monkeypatch.setattr(placement, "candidate_points", lambda *args, **kwargs: [[]])
    task = make_task("wall-slide", str(path), end_effector="flange")
    plant = MakeArmPlant(task.arm)
    np.testing.assert_allclose(task.q0, task.arm.start)           # (45°, −45°, ...): kept
    assert task.placement.how == "the robot's start"
    R0, _ = pose(plant, task.q0, "flange")
    angle = math.degrees(math.acos(R0[:, 2] @ np.array([1.0, 0.0, 0.0])))      # the wall is pressed along +x
    assert task.placement.rejected == (f"at the start the tool's approach axis (+z) is {angle:.0f}° from the press "
                                       "direction")
    assert task.placement.check.ok


# The timeline: a path the arm reaches may still be too fast for its joints.

JACO = str(Path(__file__).parent / "data" / "jaco" / "j2s7s300_arm.urdf")
JACO_TOOL = "j2s7s300_link_7"


def resolved_rate_run(task, metric: str, step: float = 0.01):
    """A second method for the speed demand: the joint path in time, each
    sample solved by Newton steps in metric W from the previous one, its
    speed by central finite differences of θ(t) (not J⁺_W ẋ), divided by the
    limits: the largest ratio and its joint index."""
    plant = MakeArmPlant(task.arm)
    context = plant.CreateDefaultContext()
    frame = plant.GetFrameByName(task.arm.end_effector)
    from hybrid_drake.blocks.kinematics import spatial_jacobian_rows, task_axis_indices, task_error
    from hybrid_drake.blocks.orientation import rotation_vector

    axes = list(task_axis_indices(task.arm.task_axes))
    q = task.q0.copy()
    path = []
    for t in np.arange(0.0, task.duration_of_timeline, step):
        target = task.desired_position(t)[0]
        for _ in range(20):
            plant.SetPositions(context, q)
            X = frame.CalcPoseInWorld(context)
            x = np.concatenate([rotation_vector(X.rotation().matrix()), X.translation()])[axes]
            error = task_error(target, x, X.rotation().matrix(), axes)
            if np.linalg.norm(error) < 1e-12:
                break
            J = spatial_jacobian_rows(plant, context, frame, axes)
            M = plant.CalcMassMatrix(context)
            W = {"Euclidean": np.eye(len(q)), "diag M": np.diag(np.diag(M)), "M": M}[metric]
            q = q + np.linalg.solve(W, J.T) @ np.linalg.solve(J @ np.linalg.solve(W, J.T), error)
        path.append(q.copy())
    speeds = np.abs(np.gradient(np.array(path), step, axis=0)) / plant.GetVelocityUpperLimits()
    return float(speeds.max()), int(np.unravel_index(np.argmax(speeds), speeds.shape)[1])


@pytest.fixture(scope="module")
def jaco_slide():
    return make_task("wall-slide", JACO, end_effector=JACO_TOOL)


def test_the_path_speed_demand_matches_finite_differences_of_the_resolved_rate_path(jaco_slide):
    """The JACO2's wall-slide: its timeline was stretched, so the demand at
    the stretched timeline is exactly PATH_SPEED_FRACTION; the worst metric
    is the mass matrix (the operational-space scheme's), and a time-domain
    continuation differentiated numerically finds the same peak and joint."""
    from hybrid_drake.tasks.placement import PATH_SPEED_FRACTION, path_speed_demand

    demand = path_speed_demand(jaco_slide)
    assert demand.ratio == pytest.approx(PATH_SPEED_FRACTION, rel=1e-9)
    assert demand.metric == "M" and demand.joint == "j2s7s300_joint_3"
    peak, joint = resolved_rate_run(jaco_slide, "M")
    assert joint == 2 and peak == pytest.approx(demand.ratio, rel=0.03)
    euclidean, _ = resolved_rate_run(jaco_slide, "Euclidean")
    assert euclidean < 0.6 * peak            # J⁺'s own path is far slower: the metric matters


def test_a_path_too_fast_for_the_joints_stretches_the_timeline_and_says_so(jaco_slide, capsys):
    from hybrid_drake.tasks.contact_tasks import NOMINAL_DURATION

    nominal = NOMINAL_DURATION["wall-slide"]
    scale = jaco_slide.speed_demand.scale
    assert scale > 1.1
    assert jaco_slide.duration_of_timeline == pytest.approx(scale * nominal)
    assert jaco_slide.duration == pytest.approx(scale * nominal)             # the default runs all of it
    # the same path, slower: the reference at t·scale is the nominal one at t
    def peak_speed(task):
        T = task.duration_of_timeline
        return max(abs(task.tangential_path(t)[1]) for t in np.linspace(0, T, 4001))

    assert peak_speed(jaco_slide) == pytest.approx(peak_speed(make_task("wall-slide", "two-link")) / scale, rel=1e-4)
    assert jaco_slide.tangential_path(0.5 * scale * nominal)[0] == pytest.approx(0.2)
    check_placement(jaco_slide)
    notes = [line for line in capsys.readouterr().err.splitlines() if "timeline" in line]
    assert len(notes) == 1 and "timeline stretched ×" in notes[0] and "j2s7s300_joint_3" in notes[0]
    shorter = make_task("wall-slide", JACO, end_effector=JACO_TOOL, duration=2.0)     # --duration: that much of it
    assert shorter.duration == 2.0 and shorter.duration_of_timeline == pytest.approx(scale * nominal)


@pytest.mark.parametrize("robot, name", [("panda", "table-circle"), ("panda", "wall-slide"),
                                         ("two-link", "wall-slide")])
def test_the_shipped_tasks_keep_their_timeline(robot, name):
    task = make_task(name, robot)
    assert task.speed_demand.scale == 1.0 and task.timeline_note == ""
    assert task.duration_of_timeline == 5.0
    if robot == "two-link":                   # no velocity limits: nothing to demand
        assert task.speed_demand.ratio == 0.0
    else:
        peak, _ = resolved_rate_run(task, task.speed_demand.metric, step=0.02)
        assert peak == pytest.approx(task.speed_demand.ratio, rel=0.05)
