"""Gains designed for the arm and certified by the loop (hybrid_drake.tasks.tuning),
and the joint metric that keeps per-joint gains provably stable
(hybrid_drake.blocks.mappings).  References: the weighted Penrose conditions
and a KKT solve (numpy), Drake's discrete linearization, a simulation whose
force is read from Drake's contact results."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hybrid_drake.blocks.mappings import (closed_loop_joint_mapping, joint_metric_factor, null_space_projector,
                                          selected_pseudoinverse)
from hybrid_drake.blocks.pseudoinverse import SingularityPolicy

IIWA = str(Path(__file__).parent / "data" / "iiwa14" / "iiwa14_no_collision.urdf")
UNDAMPED = SingularityPolicy(damping=0.0)


def _random_case(rng, m=6, n=7, rank_s=5):
    J = rng.normal(size=(m, n))
    E = np.linalg.qr(rng.normal(size=(m, m)))[0][:, :rank_s]
    S = E @ E.T
    W = np.diag(rng.uniform(0.01, 100.0, n))
    return J, S, W


@pytest.mark.parametrize("seed", range(5))
def test_weighted_selected_pseudoinverse_is_the_minimum_metric_norm_solution(seed):
    rng = np.random.default_rng(1000 + seed)
    J, S, W = _random_case(rng)
    X = selected_pseudoinverse(J, S, UNDAMPED, joint_metric_factor(W))
    A = S @ J
    # Weighted Penrose conditions (W_x = I on the task side).
    np.testing.assert_allclose(A @ X @ A, A, atol=1e-10)
    np.testing.assert_allclose(X @ A @ X, X, atol=1e-10)
    np.testing.assert_allclose((A @ X).T, A @ X, atol=1e-10)
    np.testing.assert_allclose((W @ X @ A).T, W @ X @ A, atol=1e-8 * np.abs(W).max())
    # KKT: min θᵀWθ subject to (SJ)θ = S b for b in range: θ = W⁻¹Aᵀ(AW⁻¹Aᵀ)⁺ b.
    b = S @ rng.normal(size=6)
    Winv = np.linalg.inv(W)
    theta = Winv @ A.T @ np.linalg.pinv(A @ Winv @ A.T) @ b
    np.testing.assert_allclose(X @ b, theta, atol=1e-10)


@pytest.mark.parametrize("seed", range(5))
def test_stiffness_metric_makes_kp_g_symmetric_where_the_euclidean_does_not(seed):
    rng = np.random.default_rng(2000 + seed)
    J, S, Kp = _random_case(rng)
    G_W = closed_loop_joint_mapping("selected_pseudoinverse", J, S, UNDAMPED, Kp)
    G = closed_loop_joint_mapping("selected_pseudoinverse", J, S, UNDAMPED)
    KG_W, KG = Kp @ G_W, Kp @ G
    np.testing.assert_allclose(KG_W, KG_W.T, atol=1e-9 * np.abs(KG_W).max())
    assert np.linalg.eigvalsh(0.5 * (KG_W + KG_W.T)).min() > -1e-9 * np.abs(KG_W).max()
    assert np.abs(KG - KG.T).max() > 1e-3 * np.abs(KG).max()        # per-joint gains break the Euclidean one
    np.testing.assert_allclose(G_W @ G_W, G_W, atol=1e-9)             # still a projector (W-orthogonal)
    N_W = null_space_projector(J, None, UNDAMPED, joint_metric_factor(Kp))
    np.testing.assert_allclose(J @ N_W, 0, atol=1e-9)
    np.testing.assert_allclose(Kp @ N_W, (Kp @ N_W).T, atol=1e-9 * np.abs(Kp).max())


def test_metric_scale_does_not_change_the_inverse():
    rng = np.random.default_rng(7)
    J, S, W = _random_case(rng)
    a = selected_pseudoinverse(J, S, UNDAMPED, joint_metric_factor(W))
    b = selected_pseudoinverse(J, S, UNDAMPED, joint_metric_factor(1e4 * W))
    np.testing.assert_allclose(a, b, atol=1e-12)
    with pytest.raises(ValueError, match="symmetric positive definite"):
        joint_metric_factor(np.diag([1.0, -1.0]))


@pytest.fixture(scope="module")
def iiwa_task():
    from hybrid_drake.tasks.contact_tasks import make_task

    return make_task("table-circle", robot=IIWA, end_effector="iiwa_link_7")


def test_inertia_shaped_gains_need_the_metric_on_a_real_arm(iiwa_task):
    """Drake's discrete linearization of the simulated loop: the same per-joint
    gains are unstable with the Euclidean (SJ)⁺ and stable in the metric W = Kp."""
    from hybrid_drake.tasks.tuning import certify, designed_gains

    gains = designed_gains(iiwa_task, "stable", 80.0, 1.0, 10.0, 200.0)
    metric = certify(iiwa_task, "stable", gains, samples=3, press=False, effort=False)
    euclidean = certify(iiwa_task, "stable", dataclasses.replace(gains, joint_metric=None), samples=3,
                        press=False, effort=False)
    assert metric.max_abs_z < 1.0 and metric.undriven_roots == 1 and "self-motion" in metric.verdict
    assert euclidean.max_abs_z > 1.01            # +31 1/s measured


def test_tune_certifies_and_the_simulation_agrees(iiwa_task, tmp_path):
    """tune on the iiwa14 table-circle: certified; the simulated task with those
    gains keeps the table, with the figures read from the run."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, run_task
    from hybrid_drake.tasks.tuning import read_gains_file, tune, write_gains_file

    result = tune(iiwa_task, "stable")
    c = result.certificate
    assert c.max_abs_z < 1.0 and c.samples == 11 and c.press_overshoot <= 0.25 and c.effort_ratio < 0.8
    assert result.seconds < 60
    path = tmp_path / "g.json"
    write_gains_file(path, iiwa_task, "stable", result, 1e-3)
    gains = read_gains_file(path, "stable")
    assert gains == result.gains
    assert json.loads(path.read_text())["certificate"]["verdict"].startswith("stable")
    run = run_task(build_task_simulation(iiwa_task, "stable", gains))
    assert not run.diverged and run.contact_lost is None
    assert run.tracking_rms_m < 1e-3 and run.force_error_steady_rel < 0.02


def test_start_check_names_an_unstable_loop(iiwa_task):
    from hybrid_drake.tasks.contact_tasks import task_gains
    from hybrid_drake.tasks.tuning import start_check

    text = start_check(iiwa_task, "stable", task_gains(iiwa_task.arm), 1e-3)
    assert text.startswith("the loop linearized at the start is unstable") and "self-motion" in text


def test_gains_file_errors_are_one_line(tmp_path):
    from hybrid_drake.tasks.tuning import read_gains_file

    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ValueError, match="not JSON"):
        read_gains_file(bad, "stable")
    bad.write_text(json.dumps({"scheme": "generalized", "gains": {}}))
    with pytest.raises(ValueError, match="tuned for scheme generalized, not stable"):
        read_gains_file(bad, "stable")
    bad.write_text(json.dumps({"gains": {"kq": 1}}))
    with pytest.raises(ValueError, match="unknown gain field"):
        read_gains_file(bad, "stable")


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "hybrid_drake.cli", *args], capture_output=True, text=True,
                          cwd=cwd)


def test_cli_tune_then_simulate_with_the_file(tmp_path):
    out = tmp_path / "panda.json"
    tune = _cli("tune", "--robot", "panda", "--task", "table-circle", "--scheme", "stable", "--out", str(out))
    assert tune.returncode == 0, tune.stderr
    assert "certificate: stable" in tune.stdout and f"wrote {out}" in tune.stdout
    sim = _cli("simulate", "--robot", "panda", "--task", "table-circle", "--duration", "0.3", "--gains", str(out),
               "--json", str(tmp_path / "r.json"))
    assert sim.returncode == 0, sim.stderr
    assert f"gains of stable (from {out})" in sim.stdout
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["gains"]["joint_metric"] == "stiffness" and len(data["gains"]["kp"]) == 7
    bad = _cli("simulate", "--robot", "panda", "--task", "table-circle", "--kp", "1,2,3", "--duration", "0.1")
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "kp" in bad.stderr
