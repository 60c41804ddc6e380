"""An arm as its file is published: movable joints off the chain (a head,
a gripper) locked as welds, their mass kept; physically invalid inertias
refused; the file's joint damping compensated by the law."""

import numpy as np
import pytest

from hybrid_drake.cli import main
from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.models import get_robot
from test_user_robot import JOINT, LINK, spatial_arm


def with_side_joints(head_kind: str = "revolute", head_angle: float | None = None) -> str:
    """spatial_arm plus a heavy head on a joint off the chain (hung on l2,
    its centre of mass off the axis) and a two-finger gripper on the tip.
    head_kind ``fixed`` with ``head_angle``: the same head welded at that
    angle, an independent description of the locked arm."""
    text = spatial_arm()
    head_link = LINK.format(name="head", c=0.0, m=3.0, i=0.02, j=0.01).replace(
        '<origin xyz="0 0 0.0"/>', '<origin xyz="0 0.2 0"/>')
    if head_kind == "fixed":
        head_joint = (f'  <joint name="head_pan" type="fixed"><parent link="l2"/><child link="head"/>'
                      f'<origin xyz="0 0.1 0.15" rpy="{head_angle} 0 0"/></joint>\n')
    else:
        head_joint = JOINT.format(name="head_pan", kind="revolute", parent="l2", child="head", z=0.15,
                                  axis="1 0 0").replace('<origin xyz="0 0 0.15"/>', '<origin xyz="0 0.1 0.15"/>')
    fingers = "".join(LINK.format(name=f, c=0.02, m=0.1, i=1e-5, j=1e-5) for f in ("finger_l", "finger_r"))
    fingers += "".join(
        f'  <joint name="{f}_joint" type="prismatic"><parent link="tip"/><child link="{f}"/>'
        f'<axis xyz="0 {s} 0"/><limit lower="0" upper="0.04" effort="20" velocity="0.2"/></joint>\n'
        for f, s in (("finger_l", 1), ("finger_r", -1)))
    return text.replace("</robot>", head_link + head_joint + fingers + "</robot>")


@pytest.fixture
def side_file(tmp_path):
    path = tmp_path / "arm_with_head.urdf"
    path.write_text(with_side_joints())
    return path


def gravity_torque(robot, q):
    plant = MakeArmPlant(robot)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return plant.CalcGravityGeneralizedForces(context)


def test_joints_off_the_chain_are_welded_and_their_mass_kept(side_file, tmp_path, capsys):
    robot = get_robot(str(side_file), "tip", locks=["head_pan=0.7"])
    err = capsys.readouterr().err
    assert "locked at their default positions: finger_l_joint = 0, finger_r_joint = 0" in err
    assert "locked as --lock says: head_pan = 0.7" in err
    plant = MakeArmPlant(robot)
    assert (plant.num_positions(), plant.num_actuators()) == (3, 3)
    # The same arm with the head welded at 0.7 rad by its own file: the
    # same gravity torques (the head's mass, off its axis, kept where the
    # lock puts it); a head at another angle gives others.
    fixed = tmp_path / "fixed.urdf"
    fixed.write_text(with_side_joints("fixed", 0.7).replace(
        '<joint name="finger_l_joint" type="prismatic">', '<joint name="finger_l_joint" type="fixed">').replace(
        '<joint name="finger_r_joint" type="prismatic">', '<joint name="finger_r_joint" type="fixed">'))
    reference = get_robot(str(fixed), "tip")
    for q in ([0.3, -0.4, 0.9], [1.2, 0.5, -0.7]):
        np.testing.assert_allclose(gravity_torque(robot, q), gravity_torque(reference, q), rtol=0, atol=1e-12)
    other = get_robot(str(side_file), "tip", locks=["head_pan=-0.7"])
    assert np.max(np.abs(gravity_torque(other, [0.3, -0.4, 0.9]) - gravity_torque(robot, [0.3, -0.4, 0.9]))) > 1e-3


@pytest.mark.parametrize("lock, message", [
    ("head_pan", "give JOINT=VALUE"),
    ("head_pan=abc", "give JOINT=VALUE"),
    ("neck=0", "has no joint named 'neck'; its movable joints: yaw, pitch1, pitch2, head_pan"),
    ("head_pan=3", "outside the joint's limits [-2.5, 2.5]"),
])
def test_a_bad_lock_is_one_line(side_file, lock, message):
    with pytest.raises(ValueError) as error:
        get_robot(str(side_file), "tip", locks=[lock])
    assert message in str(error.value) and "\n" not in str(error.value)


def test_cli_simulates_an_arm_with_a_head_and_a_gripper(side_file, capsys):
    code = main(["simulate", "--robot", str(side_file), "--end-effector", "tip", "--task", "wall-slide",
                 "--duration", "1.0", "--force", "5", "--lock", "head_pan=0.3"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "head_pan = 0.3" in out.err


@pytest.mark.parametrize("inertial, message", [
    ('<mass value="-1.5"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/>',
     "link 'l1' has mass -1.5 kg"),
    ('<mass value="1.5"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"/>',
     "link 'l1' has an inertia that is not physically valid"),
])
def test_a_physically_invalid_link_is_refused_naming_it(tmp_path, inertial, message):
    text = spatial_arm().replace(
        '<mass value="1.5"/>\n      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/>', inertial)
    assert inertial in text
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(ValueError) as error:
        get_robot(str(path), "tip")
    assert message in str(error.value) and "\n" not in str(error.value)


def test_links_that_overlap_at_rest_never_touch_in_the_simulation(tmp_path):
    """A head hung on l2 whose sphere sits inside l3's sphere at the start
    (as the Sawyer's head and right_l1_2 do): Drake's contact results hold
    the tool alone, and every joint moves."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

    text = with_side_joints()
    sphere = '<collision><origin xyz="0 0 {z}"/><geometry><sphere radius="{r}"/></geometry></collision>'
    text = text.replace('<link name="head">', '<link name="head">' + sphere.format(z=0.0, r=0.2))
    text = text.replace('<link name="l3">', '<link name="l3">' + sphere.format(z=0.0, r=0.2))
    text = text.replace('<link name="l1">', '<link name="l1">' + sphere.format(z=0.1, r=0.15))
    path = tmp_path / "overlapping.urdf"
    path.write_text(text)
    task = make_task("wall-slide", str(path), end_effector="tip", force=5.0, duration=0.6)
    simulation = build_task_simulation(task, "stable")
    loop = simulation.closed_loop
    inspector = loop.scene_graph.model_inspector()
    arm = loop.extras["arm_geometry_ids"]
    assert len(arm) == 3
    assert all(inspector.CollisionFiltered(a, b) for a in arm for b in arm if a != b)
    result = run_task(simulation, chunks=3)
    contact = loop.plant.get_contact_results_output_port().Eval(
        loop.plant.GetMyContextFromRoot(simulation.simulator.get_context()))
    tool = loop.extras["tool_body"].index()
    pairs = [contact.point_pair_contact_info(i) for i in range(contact.num_point_pair_contacts())]
    assert pairs and all(tool in (p.bodyA_index(), p.bodyB_index()) for p in pairs)
    assert not result.diverged


def damped(text: str, damping: float) -> str:
    """The arm's last joint (pitch2) with viscous damping ``damping`` (N·m·s/rad)."""
    head, joint, tail = text.partition('<joint name="pitch2"')
    tail = tail.replace('<limit lower="-2.5"', f'<dynamics damping="{damping}"/><limit lower="-2.5"', 1)
    return head + joint + tail


@pytest.mark.parametrize("engine", ["fused", "blocks"])
def test_the_files_joint_damping_is_cancelled_by_the_law(tmp_path, engine):
    """Heavy joint damping (h·d/M ≫ 2 on the last joint: TAMSI's explicit
    damping alone would diverge in a few steps) and none: the law's
    compensation D θ̇ cancels the plant's −D θ̇, so the damped arm's run is
    the undamped arm's (Drake's contact results) to round-off."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

    runs = {}
    for d in (0.0, 100.0):
        path = tmp_path / f"arm_d{d:g}.urdf"
        path.write_text(damped(spatial_arm(), d))
        task = make_task("wall-slide", str(path), end_effector="tip", force=5.0, duration=0.4)
        simulation = build_task_simulation(task, "stable", engine=engine)
        if d:
            plant = simulation.closed_loop.plant
            M = plant.CalcMassMatrix(plant.CreateDefaultContext())
            assert 1e-3 * d / M[2, 2] > 2                  # explicit damping alone: |1 − h d/M| > 1
        runs[d] = run_task(simulation, chunks=2)
    assert not runs[100.0].diverged
    np.testing.assert_allclose(runs[100.0].normal_force, runs[0.0].normal_force, rtol=0, atol=1e-6)


@pytest.mark.parametrize("raw, line", [
    ("Failure at bazel-out/k8-opt/bin/multibody/plant/_virtual_includes/multibody_plant_core/drake/multibody/"
     "plant/multibody_plant.h:2826 in SetPositionsAndVelocities(): condition 'AllFinite(q_v)' failed.",
     "the state is no longer finite: the loop diverged (Drake's SetPositionsAndVelocities)"),
    ("Failure at a/b.cc:12 in Foo(): condition 'x > 0' failed.", "condition 'x > 0' failed (Drake's Foo)"),
    ("something at multibody/tree/x.cc:33 went wrong\nmore", "something at went wrong"),
])
def test_drakes_cpp_failures_read_as_their_cause(raw, line):
    from hybrid_drake.drake_messages import drake_failure

    assert drake_failure(RuntimeError(raw)) == line


def test_a_drake_failure_reaching_the_command_line_is_one_line(monkeypatch, capsys):
    import hybrid_drake.cli as cli

    def fail(argv):
        raise RuntimeError("Failure at x/multibody_plant.h:2826 in SetPositionsAndVelocities(): "
                           "condition 'AllFinite(q_v)' failed.")

    monkeypatch.setattr(cli, "_run", fail)
    assert cli.main(["simulate"]) == cli.EXIT_COMPUTATION_FAILED
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["hybrid-drake: error: the state is no longer finite: the loop diverged "
                   "(Drake's SetPositionsAndVelocities)"]


def test_a_gripper_whose_finger_mimics_the_other_is_locked_whole(tmp_path):
    """Drake makes a coupler constraint of a <mimic>; locking the fingers
    releases it (a joint under a constraint cannot be removed)."""
    text = with_side_joints().replace(
        '<joint name="finger_r_joint" type="prismatic"><parent link="tip"/><child link="finger_r"/>',
        '<joint name="finger_r_joint" type="prismatic"><parent link="tip"/><child link="finger_r"/>'
        '<mimic joint="finger_l_joint" multiplier="1"/>')
    assert "<mimic" in text
    path = tmp_path / "mimic.urdf"
    path.write_text(text)
    plant = MakeArmPlant(get_robot(str(path), "tip"))
    assert (plant.num_positions(), plant.num_constraints()) == (3, 0)
    chained = spatial_arm().replace('<joint name="pitch2" type="revolute">',
                                    '<joint name="pitch2" type="revolute"><mimic joint="pitch1"/>')
    path = tmp_path / "chained.urdf"
    path.write_text(chained.replace("</robot>", with_side_joints()[with_side_joints().index('  <link name="head">'):]))
    with pytest.raises(ValueError, match="joint 'pitch2' mimics 'pitch1', both on the chain"):
        get_robot(str(path), "tip")


def test_a_negligible_placeholder_inertia_is_said_and_kept(tmp_path, capsys):
    """A 1e-8 kg link whose products equal its moments (the Sawyer's
    right_hand): invalid by 3e-8 kg·m², nothing against the arm's."""
    from hybrid_drake.models import check_inertias

    text = spatial_arm().replace('<link name="tip"/>', '<link name="tip"><inertial><mass value="1e-8"/>'
                                 '<inertia ixx="1e-8" ixy="1e-8" ixz="1e-8" iyy="1e-8" iyz="1e-8" izz="1e-8"/>'
                                 '</inertial></link>')
    path = tmp_path / "placeholder.urdf"
    path.write_text(text)
    check_inertias(str(path))
    err = capsys.readouterr().err
    assert "'tip': an inertia not physically valid by at most 3e-08 kg·m², negligible" in err
