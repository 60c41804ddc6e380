"""sweep and stability-map on a user's arm (a generated URDF file) with the
gains of a file, --kp/--kv and tuned defaults (issue 12 §2): the gains reach
the loop that is analysed or simulated, are printed in one line and written
into the JSON; a sweep's record is a direct simulate of its point, bit for
bit; bad gains are one-line refusals.  References: a direct simulate,
contact_stability of the task started at the cell, and the free-space
linearization in closed form."""

import dataclasses
import json

import numpy as np
import pytest

from hybrid_drake.cli import main
from hybrid_drake.diagrams import HybridGains
from hybrid_drake.gains import gains_to_json
from hybrid_drake.studies.gains_files import read_gains_file
from test_user_robot import spatial_arm

# Inertia-shaped per-joint gains in the metric W = Kp, as tune designs them
# for this arm (its tuned ones, rounded): a file written by hand.
FILE_GAINS = HybridGains(kp=(1400.0, 5800.0, 620.0), kv=(19.0, 78.0, 8.4), force_kf=1.0, force_ki=2.0,
                         force_kd=200.0, force_integral_limit=10.0, force_integral_contact_fraction=0.1,
                         joint_metric="stiffness")


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    """(robot file, gains file): the 3-joint spatial arm of test_user_robot."""
    folder = tmp_path_factory.mktemp("arm")
    robot = folder / "user_arm.urdf"
    robot.write_text(spatial_arm())
    gains = folder / "gains.json"
    gains.write_text(json.dumps({"format": "hybrid-drake-gains/1", "scheme": "stable",          # the previous format
                                 "gains": gains_to_json(FILE_GAINS)}))
    return str(robot), str(gains)


def _robot(path):
    from hybrid_drake.models import get_robot

    return get_robot(path, "tip")


# sweep.

FIGURES = ("diverged", "contact_lost", "force_error_steady_rel", "tracking_rms_m", "force_overshoot_rel",
           "peak_torque", "limit_use", "limits_exceeded", "problems")


def test_a_sweep_of_a_user_arm_with_a_gains_file_is_simulate_of_each_point(arm, tmp_path, capsys):
    robot, gains = arm
    out = tmp_path / "sweep"
    assert main(["sweep", "--robot", robot, "--end-effector", "tip", "--scheme", "stable", "--vary", "force=4:6:2",
                 "--duration", "0.6", "--workers", "1", "--gains", gains, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"gains of stable (from {gains}): kp 1400/5800/620 N·m/rad, kv 19/78/8.4 N·m·s/rad, joint metric " \
           "stiffness; force k_f 1, k_i 2 1/s, k_d 200 N·s/m" in printed
    records = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["gains"] == {"stable": gains_to_json(FILE_GAINS)} and summary["robot"] == _robot(robot).name
    assert summary["schemes"]["stable"]["runs"] == 2
    for record in records:
        assert record["error"] is None and record["gains"] == gains_to_json(FILE_GAINS)
    # The same point through simulate: the same figures, bit for bit.
    assert main(["simulate", "--robot", robot, "--end-effector", "tip", "--scheme", "stable", "--force", "6",
                 "--duration", "0.6", "--gains", gains, "--json", str(tmp_path / "r.json")]) == 0
    direct = json.loads((tmp_path / "r.json").read_text())
    assert records[1]["parameters"] == {"force": 6.0} and direct["gains"] == records[1]["gains"]
    assert {k: records[1][k] for k in FIGURES} == {k: direct[k] for k in FIGURES}
    assert direct["tracking_rms_m"] is not None and direct["peak_torque"][1] > 0
    assert records[0]["force_error_steady_rel"] != records[1]["force_error_steady_rel"]


def test_a_varied_gain_applies_on_top_of_the_file_gains(arm):
    """kp2 replaces the file's joint-2 Kp, kv_scale multiplies its Kv; the
    rest of the file (the metric, the force law) is kept, and the built
    controller has those gains."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation
    from hybrid_drake.studies.sweeps import sweep_points, parse_parameter_range

    ranges = [parse_parameter_range("kp2=300:300:1"), parse_parameter_range("kv_scale=2:2:1")]
    point = sweep_points("wall-slide", _robot(arm[0]), ["stable"], ranges, duration=0.2,
                         gains={"stable": read_gains_file(arm[1], "stable")})[0]
    task, gains, _ = point.setup()
    assert gains == dataclasses.replace(FILE_GAINS, kp=(1400.0, 300.0, 620.0), kv=(38.0, 156.0, 16.8))
    blocks = build_task_simulation(task, "stable", gains, engine="blocks").closed_loop.controller.blocks
    np.testing.assert_array_equal(blocks["position_control_law"].kp, np.diag([1400.0, 300.0, 620.0]))
    np.testing.assert_array_equal(blocks["force_control_law"].ki, [2.0])
    fused = build_task_simulation(task, "stable", gains).closed_loop.controller      # the one simulated
    np.testing.assert_array_equal(fused.force_law.ki, [2.0])


def test_pooled_points_of_a_user_arm_equal_serial_ones(arm, tmp_path):
    """The Robot and the base gains reach a worker process in the point."""
    from hybrid_drake.studies.sweeps import parse_parameter_range, run_sweep, sweep_points

    points = sweep_points("wall-slide", _robot(arm[0]), ["stable"], [parse_parameter_range("kp3=300:900:2")],
                          duration=0.3, seed=2, gains={"stable": FILE_GAINS})
    serial = run_sweep(points, tmp_path / "a.jsonl").records
    pooled = run_sweep(points, tmp_path / "b.jsonl", workers=2).records
    for a, b in zip(serial, pooled):
        a.pop("seconds"), b.pop("seconds")
        assert a == b and a["error"] is None
    assert [r["gains"]["kp"][2] for r in serial] == [300.0, 900.0]
    assert serial[0]["force_error_steady_rel"] != serial[1]["force_error_steady_rel"]


def test_a_robot_file_without_gains_is_tuned_once_in_the_parent(arm, tmp_path, capsys, monkeypatch):
    """Tuned gains (default_tuned_gains) once per scheme, before the points
    run; every point simulates them, --kp on top."""
    from hybrid_drake.studies import gains_files

    calls = []

    def tuned(task, scheme, time_step, z_theta="posture", progress=None, workers=1):
        calls.append((scheme, time_step))
        return dataclasses.replace(FILE_GAINS, force_ki=len(calls)), None, False      # each scheme its own

    monkeypatch.setattr(gains_files, "default_tuned_gains", tuned)
    out = tmp_path / "sweep"
    assert main(["sweep", "--robot", arm[0], "--end-effector", "tip", "--scheme", "stable,generalized",
                 "--vary", "force=4:6:2", "--duration", "0.2", "--workers", "1", "--kp", "900", "--out",
                 str(out)]) == 0
    assert calls == [("stable", 1e-3), ("generalized", 1e-3)]
    printed = capsys.readouterr().out
    assert "gains of generalized (tuned for this arm; hybrid-drake tune searches further, --kp): kp 900 N·m/rad" \
        in printed
    records = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
    assert len(records) == 4
    # (a sweep gives a uniform gain per joint, so that a joint's can be varied)
    for record in records:
        ki = 1 if record["scheme"] == "stable" else 2
        assert record["gains"] == gains_to_json(dataclasses.replace(FILE_GAINS, kp=(900.0,) * 3, force_ki=ki))


def test_a_sweep_of_a_package_arm_runs_on_worker_processes(arm, tmp_path, monkeypatch):
    """A URDF naming package://my_arm/... resolved from --package-path alone
    (no ROS_PACKAGE_PATH): the Robot in each point carries the folder to the
    worker processes, whose records are the serial run's."""
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    package = tmp_path / "ws" / "my_arm"
    (package / "meshes").mkdir(parents=True)
    (package / "package.xml").write_text(
        '<?xml version="1.0"?>\n<package format="2"><name>my_arm</name><version>0.0.1</version>'
        '<description>a test arm</description><maintainer email="a@example.com">a</maintainer>'
        '<license>BSD</license></package>\n')
    (package / "meshes" / "l3.obj").write_text("v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nf 1 2 3\n")
    urdf = package / "arm.urdf"
    urdf.write_text(spatial_arm().replace('<link name="l3">', '<link name="l3">\n    <visual><geometry><mesh '
                                          'filename="package://my_arm/meshes/l3.obj"/></geometry></visual>'))
    records = {}
    for workers in ("1", "2"):
        out = tmp_path / f"sweep{workers}"
        assert main(["sweep", "--robot", str(urdf), "--end-effector", "tip", "--package-path", str(tmp_path / "ws"),
                     "--scheme", "stable", "--gains", arm[1], "--vary", "force=4:6:2", "--duration", "0.2",
                     "--workers", workers, "--out", str(out)]) == 0
        records[workers] = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
        for record in records[workers]:
            assert record.pop("seconds") > 0 and record["error"] is None
    assert sorted(records["2"], key=lambda r: r["index"]) == records["1"]


@pytest.mark.parametrize("argv, message", [
    (["--kp", "1,2,3"], "--kp has 3 entries but there are 2 joints"),
    (["--kv", "1;2"], "--kv is a 2x1 matrix but there are 2 joints"),
    (["--kp", "-5"], "--kp must be non-negative, got -5"),
    (["--gains", "no/such/gains.json"], "--gains no/such/gains.json: cannot read it"),
    (["--robot", "arm.urdf"], "say which frame is the end effector (--end-effector FRAME)"),
])
def test_sweep_bad_gains_are_one_line(argv, message, capsys, tmp_path, monkeypatch):
    from hybrid_drake.studies import sweeps

    monkeypatch.setattr(sweeps, "run_sweep", lambda *args, **kwargs: pytest.fail("the sweep ran"))
    (tmp_path / "arm.urdf").write_text(spatial_arm())
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", "--out", "out", "--vary", "force=4:6:2", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


def test_a_gains_file_of_another_scheme_is_refused(arm, capsys, tmp_path):
    assert main(["sweep", "--robot", arm[0], "--end-effector", "tip", "--scheme", "all", "--vary", "force=4:6:2",
                 "--gains", arm[1], "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1] == f"hybrid-drake: error: --gains {arm[1]}: tuned for scheme stable, not craig-raibert"
    assert not (tmp_path / "out" / "records.jsonl").exists()


# stability-map.

def test_a_contact_map_of_a_user_arm_uses_the_file_gains(arm, tmp_path, capsys):
    """Every cell is contact_stability of the task started there with the
    file's gains; the map JSON carries them."""
    from hybrid_drake.analysis.stability import contact_stability
    from hybrid_drake.tasks.contact_tasks import make_task

    robot, gains = arm
    out = tmp_path / "map.json"
    assert main(["stability-map", "--robot", robot, "--end-effector", "tip", "--task", "wall-slide", "--scheme",
                 "stable", "--grid", "3", "--joints", "1,3", "--range=20:50", "--at", "0,-35,0", "--gains", gains,
                 "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"gains of stable (from {gains}): kp 1400/5800/620" in printed
    data = json.loads(out.read_text())
    assert data["gains"] == gains_to_json(FILE_GAINS) and data["no_equilibrium"] == 0
    assert data["joints"] == ["yaw", "pitch2"] and data["robot"] == _robot(robot).name
    for i, j in ((0, 0), (2, 1), (1, 2)):
        q_deg = [data["joint_a_deg"][i], -35.0, data["joint_b_deg"][j]]
        reference = contact_stability(make_task("wall-slide", _robot(robot), start_deg=q_deg), "stable", samples=1,
                                      gains=FILE_GAINS)
        assert data["values"][i][j] == pytest.approx(reference.max_abs_z[0], rel=1e-12, abs=1e-12)
    assert max(max(row) for row in data["values"]) < 1.0


def _free_space_max_real_part(robot, q, kp, kv, metric: bool) -> float:
    """Re λ of M θ̈ = −Kp G θ − Kv G θ̇ (gravity compensated exactly), G =
    (SJ)⁺_W SJ with W = Kp (or the Euclidean inverse), S = diag(1, 1, 0):
    numpy, less the two structural zeros of the force-controlled row."""
    from hybrid_drake.blocks.kinematics import task_jacobian
    from hybrid_drake.diagrams import MakeArmPlant

    plant = MakeArmPlant(robot)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    M = plant.CalcMassMatrix(context)
    A = np.diag([1.0, 1.0, 0.0]) @ task_jacobian(plant, q, "tip", robot.task_axes)
    W_inv = np.linalg.inv(kp) if metric else np.eye(3)
    G = W_inv @ A.T @ np.linalg.pinv(A @ W_inv @ A.T) @ A
    closed = np.block([[np.zeros((3, 3)), np.eye(3)], [-np.linalg.solve(M, kp @ G), -np.linalg.solve(M, kv @ G)]])
    eig = np.linalg.eigvals(closed)
    return float(np.max(eig[np.argsort(np.abs(eig))[2:]].real))


def test_a_free_space_map_of_a_user_arm_uses_the_file_position_gains(arm, tmp_path, capsys):
    """Free space: the file's Kp, Kv and metric W = Kp, its force law not
    (nothing to feed back); the values are the closed form's with W = Kp,
    not the Euclidean inverse's."""
    robot, gains = arm
    out = tmp_path / "map.json"
    assert main(["stability-map", "--robot", robot, "--end-effector", "tip", "--scheme", "stable", "--grid", "2",
                 "--joints", "1,3", "--range=20:50", "--at", "0,-35,0", "--gains", gains, "--damping", "0",
                 "--json", str(out)]) == 0
    assert f"gains of stable (from {gains}; free space: the position law's): kp 1400/5800/620" \
        in capsys.readouterr().out
    data = json.loads(out.read_text())
    free = dataclasses.replace(HybridGains(), kp=FILE_GAINS.kp, kv=FILE_GAINS.kv, joint_metric="stiffness")
    assert data["gains"] == gains_to_json(free)
    kp, kv = np.diag(FILE_GAINS.kp), np.diag(FILE_GAINS.kv)
    for i, a in enumerate(data["joint_a_deg"]):
        for j, b in enumerate(data["joint_b_deg"]):
            q = np.radians([a, -35.0, b])
            expected = _free_space_max_real_part(_robot(robot), q, kp, kv, metric=True)
            assert data["values"][i][j] == pytest.approx(expected, rel=1e-8)
            assert abs(_free_space_max_real_part(_robot(robot), q, kp, kv, metric=False) - expected) > 1.0


@pytest.mark.parametrize("argv, message", [
    (["--kp", "1,2,3"], "--kp has 3 entries but there are 2 joints"),
    (["--task", "wall-slide", "--kv", "1,2,3"], "--kv has 3 entries but there are 2 joints"),
    (["--kp", "1,2;3"], "--kp: the matrix rows have different lengths"),
    (["--gains", "no/such/gains.json"], "--gains no/such/gains.json: cannot read it"),
    (["--robot", "arm.urdf", "--end-effector", "tip", "--kv", "1,2"], "--kv has 2 entries but there are 3 joints"),
    (["--robot", "arm.urdf", "--end-effector", "hand"], "no frame named 'hand'"),
])
def test_stability_map_bad_gains_are_one_line(argv, message, capsys, tmp_path, monkeypatch):
    (tmp_path / "arm.urdf").write_text(spatial_arm())
    monkeypatch.chdir(tmp_path)
    assert main(["stability-map", "--grid", "2", "--json", "m.json", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.strip().splitlines()[-1].startswith("hybrid-drake: error:"), err
    assert err.count("hybrid-drake: error") == 1 and not (tmp_path / "m.json").exists()
