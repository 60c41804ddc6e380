"""Gains designed for the arm and certified by the loop (hybrid_drake.studies.tuning),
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


def test_inertia_shaped_gains_hold_with_and_without_the_metric_on_a_real_arm(iiwa_task):
    """Drake's discrete linearization of the simulated loop: the stable
    scheme's own self-motion hold (the row's ``held``) leaves no undriven root,
    and the same per-joint gains are stable with the Euclidean (SJ)⁺ and in
    the metric W = Kp (with the self-motion undriven, the Euclidean one grew
    at +31 1/s)."""
    from hybrid_drake.studies.tuning import certify, designed_gains

    gains = designed_gains(iiwa_task, "stable", 80.0, 1.0, 10.0, 200.0)
    metric = certify(iiwa_task, "stable", gains, samples=3, press=False, effort=False)
    euclidean = certify(iiwa_task, "stable", dataclasses.replace(gains, joint_metric=None), samples=3,
                        press=False, effort=False)
    assert metric.max_abs_z < 1.0 and metric.undriven_roots == 0 and "self-motion" not in metric.verdict
    assert euclidean.max_abs_z < 1.0 and euclidean.undriven_roots == 0


def test_tune_certifies_and_the_simulation_agrees(iiwa_task, tmp_path):
    """tune on the iiwa14 table-circle: certified; the simulated task with those
    gains keeps the table, with the figures read from the run."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, run_task
    from hybrid_drake.studies.gains_files import read_gains_file, write_gains_file
    from hybrid_drake.studies.tuning import tune

    result = tune(iiwa_task, "stable")
    c = result.certificate
    assert c.max_abs_z < 1.0 and c.samples == 11 and c.press_overshoot <= 0.25 and c.effort_ratio < 0.8
    path = tmp_path / "g.json"
    write_gains_file(path, iiwa_task, "stable", result, 1e-3)
    gains = read_gains_file(path, "stable")
    assert gains == result.gains
    assert json.loads(path.read_text())["certificate"]["verdict"].startswith("stable")
    run = run_task(build_task_simulation(iiwa_task, "stable", gains))
    assert not run.diverged and run.contact_lost is None
    assert run.tracking_rms_m < 1e-3 and run.force_error_steady_rel < 0.02


def test_start_check_names_an_unstable_loop(three_link_task):
    from hybrid_drake.tasks.contact_tasks import task_gains
    from hybrid_drake.studies.tuning import start_check

    text = start_check(three_link_task, "craig-raibert", task_gains(three_link_task.arm), 1e-3)
    assert text.startswith("the loop linearized at the start is unstable") and "self-motion" in text


def test_gains_file_errors_are_one_line(tmp_path):
    from hybrid_drake.studies.gains_files import read_gains_file

    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ValueError, match="not JSON"):
        read_gains_file(bad, "stable")
    bad.write_text(json.dumps({"format": "hybrid-drake-gains/1", "scheme": "generalized", "gains": {}}))
    with pytest.raises(ValueError, match="tuned for scheme generalized, not stable"):
        read_gains_file(bad, "stable")
    bad.write_text(json.dumps({"format": "hybrid-drake-gains/1", "gains": {"kq": 1}}))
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


# ---------------------------------------------------------------- the gain family and the certificate's pieces
# (fast: each against an independent computation — Drake's inverse dynamics,
# numpy's roots and generalized eigenvalues, a Jacobian's numerical rank)

@pytest.fixture(scope="module")
def three_link_task():
    from hybrid_drake.tasks.contact_tasks import make_task

    return make_task("wall-slide", robot="three-link")


def _mass_matrix_by_inverse_dynamics(task):
    """M column by column: τ(q, v = 0, a = e_i) − τ(q, 0, 0), Drake's inverse dynamics."""
    from pydrake.multibody.tree import MultibodyForces

    from hybrid_drake.diagrams import MakeArmPlant

    plant = MakeArmPlant(task.arm, load=task.scenario.add_tool_load)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, task.q0)
    forces = MultibodyForces(plant)
    n = plant.num_velocities()
    bias = plant.CalcInverseDynamics(context, np.zeros(n), forces)
    return np.column_stack([plant.CalcInverseDynamics(context, e, forces) - bias for e in np.eye(n)])


def test_joint_inertias_are_the_arm_and_tools_mass_matrix(three_link_task):
    from hybrid_drake.studies.tuning import joint_inertias

    D, M = joint_inertias(three_link_task)
    expected = _mass_matrix_by_inverse_dynamics(three_link_task)
    np.testing.assert_allclose(M, expected, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(D, np.diag(expected), rtol=1e-10)


def test_sampling_limit_puts_the_fastest_inertia_shaped_mode_at_the_fraction(three_link_task):
    """ω h max √eig(M⁻¹Kp), Kp = ω² D, is the fraction at the limit (numpy's
    generalized eigenvalues), unless capped at MAX_BANDWIDTH."""
    from hybrid_drake.studies.tuning import MAX_BANDWIDTH, SAMPLING_FRACTION, sampling_limit

    M = _mass_matrix_by_inverse_dynamics(three_link_task)
    D = np.diag(np.diag(M))
    h = 0.02
    omega = sampling_limit(three_link_task, h)
    assert omega < MAX_BANDWIDTH
    fastest = np.sqrt(np.max(np.linalg.eigvals(np.linalg.solve(M, omega ** 2 * D)).real))
    assert fastest * h == pytest.approx(SAMPLING_FRACTION, rel=1e-9)
    assert sampling_limit(three_link_task, h, 0.25) == pytest.approx(omega / 2, rel=1e-12)
    assert sampling_limit(three_link_task, 1e-6) == MAX_BANDWIDTH


def test_needed_bandwidth_holds_the_friction_force_to_the_friction_error(three_link_task):
    """At ω_needed the tip's selected-direction deflection under μ f_d with
    Kp = ω² D, x = J Kp⁻¹ Jᵀ f (a static spring), is FRICTION_ERROR in the
    worst selected direction; frictionless walls count μ = 0.05."""
    import dataclasses as dc

    from hybrid_drake.blocks.kinematics import task_jacobian
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.studies.tuning import FRICTION_ERROR, needed_bandwidth

    task = three_link_task
    omega = needed_bandwidth(task)
    M = _mass_matrix_by_inverse_dynamics(task)
    Kp = omega ** 2 * np.diag(np.diag(M))
    J = task_jacobian(MakeArmPlant(task.arm), task.q0, task.arm.end_effector, task.arm.task_axes)
    compliance = J @ np.linalg.solve(Kp, J.T)
    S = task.selection
    mu = task.scenario.surfaces[0].material.friction
    values, vectors = np.linalg.eigh(S @ compliance @ S)
    worst = vectors[:, -1]
    deflection = worst @ compliance @ (mu * task.force * worst)
    assert deflection == pytest.approx(FRICTION_ERROR, rel=1e-9)
    assert needed_bandwidth(task, 4 * FRICTION_ERROR) == pytest.approx(omega / 2, rel=1e-12)
    surface = dc.replace(task.scenario.surfaces[0], material=dc.replace(task.scenario.surfaces[0].material,
                                                                         friction=0.0))
    frictionless = dc.replace(task, scenario=dc.replace(task.scenario, surfaces=[surface]))
    assert needed_bandwidth(frictionless) == pytest.approx(omega * np.sqrt(0.05 / mu), rel=1e-12)


@pytest.mark.parametrize("zeta", [0.4, 1.0])
def test_designed_gains_give_each_joint_the_bandwidth_and_damping_ratio(three_link_task, zeta):
    """Each joint's own mode D_i s² + kv_i s + kp_i = 0 (numpy's roots): |s| = ω,
    and ζ = −Re s/|s| when underdamped; the metric is W = Kp; the force gains as given."""
    from hybrid_drake.studies.tuning import designed_gains, joint_inertias

    D, _ = joint_inertias(three_link_task)
    gains = designed_gains(three_link_task, "stable", 30.0, zeta, 7.0, 70.0)
    for d, kp, kv in zip(D, gains.kp, gains.kv):
        s = np.roots([d, kv, kp])
        np.testing.assert_allclose(np.abs(s), 30.0, rtol=1e-6)
        if zeta < 1:
            np.testing.assert_allclose(-s.real / np.abs(s), zeta, rtol=1e-9)
    assert gains.joint_metric == "stiffness" and gains.metric_matrix(3) == pytest.approx(np.diag(gains.kp))
    assert (gains.force_kf, gains.force_ki, gains.force_kd) == (1.0, 7.0, 70.0)
    osc = designed_gains(three_link_task, "operational-space", 30.0, zeta, 7.0, 70.0)
    assert osc.operational_space.damping_ratio == zeta
    assert designed_gains(three_link_task, "operational-space", 40.0).operational_space.stiffness == pytest.approx(1600.0)
    assert osc.operational_space.damping is None and osc.joint_metric is None
    assert (osc.force_kf, osc.force_ki, osc.force_kd) == (1.0, 7.0, 70.0)


def test_undriven_directions_are_the_self_motion_of_the_schemes_without_a_null_space_term(three_link_task):
    """n − rank J (numpy's rank of Drake's Jacobian) for craig-raibert, whose row leaves the self-motion
    undriven; 0 for the others (the stable scheme holds it, generalized drives it by z_θ)."""
    from hybrid_drake.blocks.kinematics import task_jacobian
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.tasks.contact_tasks import make_task
    from hybrid_drake.studies.tuning import undriven_directions

    task = three_link_task
    J = task_jacobian(MakeArmPlant(task.arm), task.q0, task.arm.end_effector, task.arm.task_axes)
    extra = J.shape[1] - np.linalg.matrix_rank(J)
    assert extra == 1
    count, reason = undriven_directions(task, "craig-raibert")
    assert count == extra and reason == "the arm's self-motion (1 direction), which the craig-raibert scheme does not drive"
    for scheme in ("stable", "generalized", "zhang-paul", "operational-space"):
        assert undriven_directions(task, scheme) == (0, "")
    assert undriven_directions(make_task("wall-slide", robot="two-link"), "stable") == (0, "")


def test_certificate_verdicts_margins_and_json():
    from hybrid_drake.studies.tuning import Certificate

    stable = Certificate("stable", 1e-3, 3, 0.999, 1.0005, [0.99, 0.999, 0.998], [0.0, 0.1, 0.2], 1, "the self-motion",
                         press_overshoot=0.125, effort_ratio=0.9)
    assert stable.verdict == "stable (and 1 undriven root at |z| = 1: the self-motion)"
    assert stable.margin == pytest.approx(1e-3, rel=1e-9)
    assert stable.summary() == ("certificate: stable (and 1 undriven root at |z| = 1: the self-motion); largest |z| "
                                "0.999000 along 3 equilibria (slowest decay +1.00 1/s, margin 1.00e-03), press "
                                "overshoot 12.5%, static effort 90% of the limits")
    assert stable.to_json()["margin"] == pytest.approx(1e-3, rel=1e-9)
    assert Certificate("stable", 1e-3, 1, 0.9, 105.0, [0.9], [0.0]).verdict == "stable"
    assert Certificate("stable", 1e-3, 1, 1.0, 0.0, [1.0], [0.0]).verdict == "marginal"        # on the circle
    assert Certificate("stable", 1e-3, 1, 1.01, -9.9, [1.01], [0.0]).verdict == "unstable"
    lost = Certificate("stable", 1e-3, 1, float("inf"), float("-inf"), [], [])
    assert lost.verdict == "no equilibrium" and lost.summary().startswith("certificate: no equilibrium;")
    data = lost.to_json()
    assert data["max_abs_z"] is None and data["slowest_decay"] is None and data["margin"] is None
    assert data["verdict"] == "no equilibrium" and data["undriven_roots"] == 0
    assert json.loads(json.dumps(stable.to_json()))["abs_z_along_path"] == [0.99, 0.999, 0.998]


def test_gains_round_trip_through_json_with_matrices_options_and_infinities():
    from hybrid_drake.blocks.operational_space import OperationalSpaceOptions
    from hybrid_drake.diagrams import HybridGains
    from hybrid_drake.gains import gains_from_json, gains_summary, gains_to_json

    kp = np.array([[4.0, 1.0], [1.0, 3.0]])
    gains = HybridGains(kp=kp, kv=(2.0, 1.0), force_ki=(3.0, 4.0), force_integral_limit=12.5,
                        joint_metric=(2.0, 5.0),
                        operational_space=OperationalSpaceOptions(stiffness=(100.0, 200.0), damping_ratio=0.7))
    data = json.loads(json.dumps(gains_to_json(gains)))
    assert data["force_integral_limit"] == 12.5 and data["kp"] == kp.tolist()
    back = gains_from_json(data)
    assert isinstance(back.kp, np.ndarray)
    np.testing.assert_array_equal(back.kp, kp)
    assert back.kv == (2.0, 1.0) and back.force_ki == (3.0, 4.0) and back.joint_metric == (2.0, 5.0)
    assert back.force_integral_limit == 12.5
    assert gains_to_json(HybridGains())["force_integral_limit"] is None
    assert gains_from_json(gains_to_json(HybridGains())).force_integral_limit == float("inf")
    assert back.operational_space == gains.operational_space
    assert gains_from_json(gains_to_json(HybridGains())) == HybridGains()
    with pytest.raises(ValueError, match=r"unknown gain field\(s\) a, b"):
        gains_from_json({"b": 1, "a": 2})
    line = gains_summary(gains, "stable", "from f.json")
    assert line == ("gains of stable (from f.json): kp 2x2 matrix, diagonal 4/3 N·m/rad, kv 2/1 N·m·s/rad, joint metric given; "
                    "force k_f 0, k_i 3/4 1/s, k_d 0 N·s/m")
    assert gains_summary(HybridGains(joint_metric="stiffness"), "stable", "s").endswith(
        "joint metric stiffness; force k_f 0, k_i 0 1/s, k_d 0 N·s/m")
    assert gains_summary(gains, "operational-space", "x") == ("gains of operational-space (x): K_x 100/200 1/s², "
                                                               "ζ 0.7; force k_f 0, k_i 3/4 1/s, k_d 0 N·s/m")


def test_gains_file_with_several_schemes(tmp_path):
    from hybrid_drake.diagrams import HybridGains
    from hybrid_drake.gains import gains_to_json
    from hybrid_drake.studies.gains_files import read_gains_file

    path = tmp_path / "all.json"
    path.write_text(json.dumps({"format": "hybrid-drake-gains/1", "schemes": {name: {
        "scheme": name, "gains": gains_to_json(HybridGains(kp=(1.0, 2.0)))} for name in ("stable", "zhang-paul")}}))
    assert read_gains_file(path, "stable").kp == (1.0, 2.0)
    with pytest.raises(ValueError, match=rf"--gains {path}: no gains for scheme generalized; it has stable, zhang-paul$"):
        read_gains_file(path, "generalized")
    path.write_text(json.dumps({"format": "hybrid-drake-gains/1", "kv": [3.0, 4.0]}))      # bare gains, /1
    assert read_gains_file(path, None).kv == (3.0, 4.0)
    path.write_text("[1]")
    with pytest.raises(ValueError, match="expected a JSON object"):
        read_gains_file(path, "stable")
    with pytest.raises(ValueError, match="cannot read it"):
        read_gains_file(tmp_path / "missing.json", "stable")


def test_the_default_gains_come_from_a_cache_keyed_by_every_setting(three_link_task, tmp_path, monkeypatch):
    import dataclasses as dc

    from hybrid_drake.diagrams import HybridGains
    from hybrid_drake.studies import gains_files, tuning

    monkeypatch.setenv("HYBRID_DRAKE_CACHE", str(tmp_path))
    assert gains_files.cache_directory() == tmp_path
    key = gains_files._task_key(three_link_task, "stable", 1e-3, "posture")
    assert key == gains_files._task_key(three_link_task, "stable", 1e-3, "posture") and len(key) == 20
    others = {gains_files._task_key(three_link_task, "generalized", 1e-3, "posture"),
              gains_files._task_key(three_link_task, "stable", 2e-3, "posture"),
              gains_files._task_key(three_link_task, "stable", 1e-3, "none"),
              gains_files._task_key(dc.replace(three_link_task, force=11.0), "stable", 1e-3, "posture")}
    assert key not in others and len(others) == 4
    certificate = tuning.Certificate("stable", 1e-3, 2, 0.99, 10.0, [0.99, 0.98], [0.0, 0.1])
    result = tuning.TuneResult(HybridGains(kp=(9.0, 8.0, 7.0)), certificate, {})
    gains_files.write_gains_file(tmp_path / f"gains-{key}.json", three_link_task, "stable", result, 1e-3)
    gains, cached, from_cache = gains_files.default_tuned_gains(three_link_task, "stable", 1e-3)
    assert from_cache and gains.kp == (9.0, 8.0, 7.0) and cached == certificate


def test_needed_bandwidth_on_a_spatial_arm_takes_the_selected_translational_rows():
    """The iiwa14's wall slide (rows rx, ry, rz, x, y, z; y and z selected):
    the same static-spring deflection, from the translational rows only."""
    from hybrid_drake.blocks.kinematics import task_jacobian
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.tasks.contact_tasks import make_task
    from hybrid_drake.studies.tuning import FRICTION_ERROR, needed_bandwidth

    task = make_task("wall-slide", robot=IIWA, end_effector="iiwa_link_7")
    omega = needed_bandwidth(task)
    M = _mass_matrix_by_inverse_dynamics(task)
    J = task_jacobian(MakeArmPlant(task.arm), task.q0, task.arm.end_effector, task.arm.task_axes)[3:]
    compliance = J @ np.linalg.solve(omega ** 2 * np.diag(np.diag(M)), J.T)
    S = np.diag([0.0, 1.0, 1.0])
    values, vectors = np.linalg.eigh(S @ compliance @ S)
    worst = vectors[:, -1]
    mu = task.scenario.surfaces[0].material.friction
    assert worst @ compliance @ (mu * task.force * worst) == pytest.approx(FRICTION_ERROR, rel=1e-9)
    # The x/y swap: a wall whose normal is y selects x.
    from hybrid_drake.tasks.contact_tasks import make_task as make

    turned = make("wall-slide", robot="three-link", wall_angle_deg=90.0)
    M = _mass_matrix_by_inverse_dynamics(turned)
    J = task_jacobian(MakeArmPlant(turned.arm), turned.q0, turned.arm.end_effector, turned.arm.task_axes)
    w = needed_bandwidth(turned)
    c = (J @ np.linalg.solve(w ** 2 * np.diag(np.diag(M)), J.T))[0, 0]
    assert c * turned.scenario.surfaces[0].material.friction * turned.force == pytest.approx(FRICTION_ERROR, rel=1e-6)


def _independent_abs_z(task, scheme, gains, positions, time_step=1e-3):
    """|z| of numpy's eigenvalues of Drake's discrete A at each equilibrium
    (Newton from the pressed pose, as simulate's loop), largest first."""
    from hybrid_drake.analysis.equilibrium import solve_equilibrium
    from hybrid_drake.analysis.stability import ContactLinearizer

    analysis = ContactLinearizer(task, scheme, gains, time_step)
    q, out = task.q0, []
    for s in positions:
        state, A = solve_equilibrium(analysis.linearizer, analysis.initial_guess(s, q), analysis.references(s),
                                     with_matrix=True)
        q = state[analysis.linearizer.position_indices]
        out.append(np.sort(np.abs(np.linalg.eigvals(A)))[::-1])
    return out


def test_certify_reports_the_loops_eigenvalues_along_the_path(three_link_task):
    """certify's |z| along the path are numpy's of the linearized loop, with the
    self-motion's undriven pair (|z| = 1 to 1e-7) left out; decay −ln|z|/h."""
    from hybrid_drake.tasks.contact_tasks import task_gains
    from hybrid_drake.studies.tuning import UNDRIVEN_TOLERANCE, certify

    task = three_link_task
    gains = task_gains(task.arm)
    c = certify(task, "craig-raibert", gains, samples=2, press=False, effort=False)
    # These gains are unstable at the first contact point (sticking, +17 1/s): certify refuses them there,
    # without walking the path (one sample, s = 0).
    positions = np.zeros(1)
    expected = []
    for z in _independent_abs_z(task, "craig-raibert", gains, positions):
        on_circle = np.flatnonzero(np.abs(z - 1.0) <= UNDRIVEN_TOLERANCE)[:2]
        expected.append(np.delete(z, on_circle).max())
    assert max(expected) > 1.0
    np.testing.assert_allclose(c.abs_z_along_path, expected, rtol=1e-12)
    assert c.max_abs_z == pytest.approx(max(expected), rel=1e-12) and c.samples == 1 and c.scheme == "craig-raibert" and c.time_step == 1e-3
    assert c.slowest_decay == pytest.approx(-np.log(max(expected)) / 1e-3, rel=1e-12)
    np.testing.assert_allclose(c.path_positions, positions)
    assert c.undriven_roots == 1 and "self-motion" in c.undriven_reason
    assert c.press_overshoot is None and c.effort_ratio is None and c.seconds > 0
    slow = certify(task, "craig-raibert", gains, 2e-3, samples=1, press=False, effort=False)
    z = _independent_abs_z(task, "craig-raibert", gains, [0.0], 2e-3)[0]
    assert slow.max_abs_z == pytest.approx(np.delete(z, np.flatnonzero(np.abs(z - 1.0) <= UNDRIVEN_TOLERANCE)[:2]).max(),
                                           rel=1e-12) and slow.time_step == 2e-3


def test_certify_without_an_equilibrium_says_so(three_link_task, monkeypatch):
    from hybrid_drake.analysis import stability
    from hybrid_drake.tasks.contact_tasks import task_gains
    from hybrid_drake.studies.tuning import Certificate, certify

    from hybrid_drake.analysis.equilibrium import NoEquilibriumError

    def refuse(*args, **kwargs):
        raise NoEquilibriumError("no equilibrium found near the start (residual 1.07e+06)", residual=1.07e6)

    monkeypatch.setattr(stability.PathWalk, "equilibrium", refuse)
    c = certify(three_link_task, "craig-raibert", task_gains(three_link_task.arm), 2e-3, samples=4)
    expected = Certificate("craig-raibert", 2e-3, 4, float("inf"), float("-inf"), [], [], 1,
                           "the arm's self-motion (1 direction), which the craig-raibert scheme does not drive",
                           failed_rule="no-equilibrium", measured=1.07e6,
                           detail="no equilibrium found near the start (residual 1.07e+06)")
    assert dataclasses.replace(c, seconds=0.0) == expected and c.seconds >= 0
    assert c.verdict == "no equilibrium" and not c.certified
    assert c.refusal() == "fails rule no-equilibrium: no equilibrium found near the start (residual 1.07e+06)"
    data = c.to_json()
    assert (data["failed_rule"], data["measured"], data["bound"]) == ("no-equilibrium", 1.07e6, None)
    assert Certificate.from_json(json.loads(json.dumps(data))) == c


def test_start_check_texts_from_the_loops_eigenvalues(three_link_task, monkeypatch):
    """start_check's line against numpy's |z| of the loop at the first contact
    point: unstable (three-link, the task's gains, μ = 0.2), stable with the
    undriven pair named (the same loop frictionless), and its refusals."""
    import math

    from hybrid_drake.analysis import stability
    from hybrid_drake.tasks.contact_tasks import make_task, task_gains
    from hybrid_drake.studies.tuning import UNDRIVEN_TOLERANCE, start_check

    gains = task_gains(three_link_task.arm)
    z = _independent_abs_z(three_link_task, "craig-raibert", gains, [0.0])[0]
    named = np.flatnonzero(np.abs(z - 1.0) <= UNDRIVEN_TOLERANCE)[:2]
    worst = np.delete(z, named).max()
    text = start_check(three_link_task, "craig-raibert", gains, 1e-3)
    assert worst > 1.0 and named.size == 1           # friction damps the self-motion's rate: one root at 1
    assert text == (f"the loop linearized at the start is unstable (sticking or sliding): largest |z| {worst:.6f} "
                    f"(ln|z|/h = {math.log(worst) / 1e-3:+.3g} 1/s); 1 root at |z| = 1 is the arm's self-motion "
                    "(1 direction), which the craig-raibert scheme does not drive; try hybrid-drake tune")
    frictionless = make_task("wall-slide", robot="three-link", friction=0.0)
    z = _independent_abs_z(frictionless, "craig-raibert", gains, [0.0])[0]
    assert np.delete(z, np.flatnonzero(np.abs(z - 1.0) <= UNDRIVEN_TOLERANCE)[:2]).max() < 1.0
    assert start_check(frictionless, "craig-raibert", gains, 1e-3) == (
        "the loop is stable at the start; 2 roots at |z| = 1 are the arm's self-motion (1 direction), which the "
        "craig-raibert scheme does not drive")
    assert start_check(frictionless, "generalized", gains, 1e-3) == ""
    # The gains and the period given are the ones linearized (softer gains, a 2 ms loop).
    soft = dataclasses.replace(gains, kp=tuple(k / 4 for k in gains.kp), kv=tuple(k / 2 for k in gains.kv))
    z = _independent_abs_z(three_link_task, "craig-raibert", soft, [0.0], 2e-3)[0]
    worst = np.delete(z, np.flatnonzero(np.abs(z - 1.0) <= UNDRIVEN_TOLERANCE)[:2]).max()
    assert worst > 1.0 and f"largest |z| {worst:.6f}" in start_check(three_link_task, "craig-raibert", soft, 2e-3)
    assert start_check(frictionless, "craig-raibert", gains, 0.0) == ""

    def refuse(*args, **kwargs):
        raise RuntimeError("first line\nsecond line")

    monkeypatch.setattr(stability.PathWalk, "equilibrium", refuse)
    assert start_check(frictionless, "stable", gains, 1e-3) == (
        "the loop could not be linearized at the start (first line)")


def test_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    from pathlib import Path as P

    from hybrid_drake.studies.gains_files import cache_directory

    monkeypatch.delenv("HYBRID_DRAKE_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_directory() == tmp_path / "hybrid_drake"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_directory() == tmp_path / "home" / ".cache" / "hybrid_drake"
    monkeypatch.setenv("HYBRID_DRAKE_CACHE", str(tmp_path / "c"))
    assert cache_directory() == P(tmp_path / "c")


def test_default_gains_tune_once_then_read_the_cache(three_link_task, tmp_path, monkeypatch):
    """A cache miss tunes (quick) and writes the file; the next call reads it;
    a corrupt file is tuned again; an unwritable cache still returns gains."""
    from hybrid_drake.diagrams import HybridGains
    from hybrid_drake.studies import gains_files, tuning

    calls = []
    certificate = tuning.Certificate("stable", 1e-3, 2, 0.99, 10.0, [0.99, 0.98], [0.0, 0.1])

    def fake_tune(task, scheme, time_step, z_theta, quick=False, progress=None, workers=1):
        calls.append((scheme, time_step, z_theta, quick))
        return tuning.TuneResult(HybridGains(kp=(5.0, 4.0, 3.0)), certificate, {"omega": 1.0}, [], 0.5)

    monkeypatch.setattr(tuning, "tune", fake_tune)
    monkeypatch.setenv("HYBRID_DRAKE_CACHE", str(tmp_path))
    gains, cert, cached = gains_files.default_tuned_gains(three_link_task, "stable", 1e-3, "none")
    assert calls == [("stable", 1e-3, "none", True)] and not cached and gains.kp == (5.0, 4.0, 3.0)
    path = tmp_path / f"gains-{gains_files._task_key(three_link_task, 'stable', 1e-3, 'none')}.json"
    data = json.loads(path.read_text())
    assert data["format"] == gains_files.GAINS_FORMAT and data["scheme"] == "stable" and data["task"] == "wall-slide"
    assert data["robot"] == "three-link" and data["end_effector"] == three_link_task.arm.end_effector
    assert data["time_step"] == 1e-3 and data["force"] == three_link_task.force and data["tune_seconds"] == 0.5
    assert data["friction"] == pytest.approx(three_link_task.scenario.friction()) and data["box"] is None
    assert data["design"] == {"omega": 1.0} and data["certificate"]["verdict"] == "stable"
    gains, cert, cached = gains_files.default_tuned_gains(three_link_task, "stable", 1e-3, "none")
    assert cached and len(calls) == 1 and gains.kp == (5.0, 4.0, 3.0) and cert == certificate
    path.write_text("{")
    assert not gains_files.default_tuned_gains(three_link_task, "stable", 1e-3, "none")[2] and len(calls) == 2
    blocked = tmp_path / "file"
    blocked.write_text("")
    monkeypatch.setenv("HYBRID_DRAKE_CACHE", str(blocked / "sub"))
    assert gains_files.default_tuned_gains(three_link_task, "stable", 1e-3, "none")[0].kp == (5.0, 4.0, 3.0)


def test_a_refused_search_is_cached_too(monkeypatch, tmp_path):
    """default_tuned_gains caches a search that certified nothing: the same
    one-line refusal again without searching."""
    from hybrid_drake.studies import gains_files, tuning
    from hybrid_drake.tasks.contact_tasks import make_task

    monkeypatch.setenv("HYBRID_DRAKE_CACHE", str(tmp_path))
    calls = []

    def refuse(*args, **kwargs):
        calls.append(1)
        raise ValueError("no gains certified for zhang-paul on this task: best largest |z| 1.2")

    monkeypatch.setattr(tuning, "tune", refuse)
    task = make_task("wall-slide", robot="two-link", duration=0.1)
    for _ in range(2):
        with pytest.raises(ValueError, match="no gains certified for zhang-paul"):
            gains_files.default_tuned_gains(task, "zhang-paul", 1e-3)
    assert calls == [1]


def test_screening_on_two_processes_gives_the_same_search(three_link_task):
    """The candidates a bandwidth screens are independent: forked workers
    give the same trials, gains and certificate as one process, in order."""
    from hybrid_drake.studies.tuning import tune

    one = tune(three_link_task, "stable", quick=True, workers=1)
    two = tune(three_link_task, "stable", quick=True, workers=2)
    assert two.trials == one.trials and two.gains == one.gains
    assert two.certificate.max_abs_z == one.certificate.max_abs_z
    import hybrid_drake.studies.tuning as tuning

    assert not hasattr(tuning, "_SCREENING")    # the task reaches the workers as a value, not a global


JACO6 = str(Path(__file__).parent / "data" / "jaco6" / "j2n6s300_arm.urdf")


@pytest.fixture(scope="module")
def jaco6_task():
    from hybrid_drake.tasks.contact_tasks import make_task

    return make_task("table-circle", robot=JACO6, end_effector="j2n6s300_end_effector")


def test_matched_gains_put_every_joint_mode_at_the_bandwidth(jaco6_task):
    """Kp = ω² M(θ₀), Kv = 2ζω M(θ₀) with M from Drake's inverse dynamics:
    M⁻¹Kp = ω² I (every mode of the arm at θ₀ at ω, so the sampling limit is
    ω h ≤ the fraction, where the shaped family's is √λ_max(M⁻¹D) times
    lower), M⁻¹Kv = 2ζω I, and Kp G_W (W = Kp) symmetric positive
    semidefinite: the paper's energy argument for (SJ)⁺ with these gains."""
    from hybrid_drake.blocks.kinematics import task_jacobian
    from hybrid_drake.blocks.mappings import range_projector
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.studies.tuning import (MAX_BANDWIDTH, SAMPLING_FRACTION, designed_gains, family_order,
                                           sampling_limit)

    M = _mass_matrix_by_inverse_dynamics(jaco6_task)
    gains = designed_gains(jaco6_task, "stable", 150.0, 0.7, 10.0, 200.0, family="matched")
    Kp, Kv = np.asarray(gains.kp), np.asarray(gains.kv)
    np.testing.assert_allclose(np.linalg.solve(M, Kp), 150.0 ** 2 * np.eye(6), atol=1e-6 * 150.0 ** 2)
    np.testing.assert_allclose(np.linalg.solve(M, Kv), 2 * 0.7 * 150.0 * np.eye(6), atol=1e-6 * 210.0)
    h = 1e-3
    assert sampling_limit(jaco6_task, h, family="matched") == pytest.approx(min(MAX_BANDWIDTH, SAMPLING_FRACTION / h))
    assert sampling_limit(jaco6_task, h) < 0.8 * sampling_limit(jaco6_task, h, family="matched")
    assert family_order(jaco6_task, "stable", h) == ["matched", "shaped"]
    assert family_order(jaco6_task, "operational-space", h) == ["shaped"]
    plant = MakeArmPlant(jaco6_task.arm)
    J = task_jacobian(plant, jaco6_task.q0, jaco6_task.arm.end_effector, jaco6_task.arm.task_axes)
    G = range_projector(J, jaco6_task.selection, joint_metric=Kp)
    KG = Kp @ G
    np.testing.assert_allclose(KG, KG.T, atol=1e-9 * np.abs(KG).max())
    assert np.linalg.eigvalsh(0.5 * (KG + KG.T)).min() > -1e-9 * np.abs(KG).max()


def test_an_arm_that_reaches_its_bandwidth_keeps_the_shaped_family(iiwa_task):
    from hybrid_drake.studies.tuning import family_order

    assert family_order(iiwa_task, "stable", 1e-3) == ["shaped", "matched"]


def test_the_quick_search_keeps_0_7_of_the_need_when_the_sampling_limit_caps_the_top():
    """Gen3 table-circle: need 189.7 rad/s, sampling limit 200: 1.4× and 2×
    the need both cap at 200; the quick search still tries 0.7 and 0.5 of
    the need (where the full search certifies that arm), not 0.5 and 0.35."""
    from hybrid_drake.studies.tuning import bandwidths

    assert bandwidths(189.7, 200.0, quick=True) == pytest.approx([189.7, 200.0, 0.7 * 189.7, 0.5 * 189.7])
    full = bandwidths(189.7, 200.0)
    assert full[:3] == pytest.approx([189.7, 200.0, 0.7 * 189.7]) and len(full) == 7
    assert bandwidths(50.0, 200.0, quick=True) == pytest.approx([50.0, 70.0, 35.0, 25.0])


@pytest.mark.parametrize("time_step", [2e-3, 4e-3])
def test_tune_certifies_at_the_period_the_arm_runs_at(time_step, monkeypatch):
    """``tune --time-step H`` at 2 and 4 ms (the search cut to two force
    gains and two bandwidths, so the test is short): the certificate is the
    loop sampled at H — Drake's linearization of that loop, analysed apart
    from tune, gives the same largest |z|, and at 1 ms a different one — and
    the run at H with the gains is sound, with Drake's contact results."""
    from hybrid_drake.analysis.stability import contact_stability_regimes
    from hybrid_drake.studies import tuning
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

    grid = ((20.0, 400.0), (20.0, 100.0))
    monkeypatch.setattr(tuning, "FORCE_GRID", grid)
    monkeypatch.setattr(tuning, "SCREEN_FORCE_GRID", grid)
    monkeypatch.setattr(tuning, "BANDWIDTH_RATIOS", (1.0, 0.7))
    task = make_task("wall-slide", "two-link")
    result = tuning.tune(task, "stable", time_step)
    assert result.certificate.time_step == time_step and result.certificate.max_abs_z < 1.0

    def largest(h):
        regimes = contact_stability_regimes(task, "stable", 11, result.gains, time_step=h)
        return max(float(np.max(r.max_abs_z)) for r in regimes.results)

    assert largest(time_step) == pytest.approx(result.certificate.max_abs_z, abs=1e-9)
    assert abs(largest(1e-3) - result.certificate.max_abs_z) > 1e-5
    run = run_task(build_task_simulation(task, "stable", result.gains, time_step=time_step))
    assert run.problems == [] and not run.diverged


def test_the_quick_search_refines_a_passing_bandwidths_force_gains(monkeypatch):
    """Screened certificates (stand-ins for the loop's) where every screened
    force gain is stable but too slow and only k_i 20, k_d 400 — outside the
    screening grid — decays fast enough: the quick search, like the full
    one, tries the rest of the grid at that bandwidth and certifies it (the
    Gen3's table-circle case); without the refinement it would refuse."""
    import math

    from hybrid_drake.studies import tuning
    from hybrid_drake.tasks.contact_tasks import make_task

    def certificate(ki, kd):
        decay = 0.5 if (ki, kd) == (20.0, 400.0) else 0.01
        z = math.exp(-decay * 1e-3)
        return tuning.Certificate("stable", 1e-3, 11, z, decay, [z], [0.0], effort_ratio=0.1, press_overshoot=0.1,
                                  press_limit_ratio=0.1)

    assert (20.0, 400.0) not in tuning.SCREEN_FORCE_GRID and (20.0, 400.0) in tuning.FORCE_GRID
    monkeypatch.setattr(tuning, "_screen_all", lambda screening, candidates, workers, done:
                        [done() or certificate(ki, kd) for _, ki, kd, _ in candidates])
    monkeypatch.setattr(tuning, "certify", lambda task, scheme, gains, *a, **k:
                        certificate(float(gains.force_ki), float(gains.force_kd)).judged(
                            **{key: k[key] for key in ("min_decay", "max_overshoot", "max_effort_ratio")}))
    result = tuning.tune(make_task("wall-slide", "three-link"), "stable", quick=True)
    assert (result.design["force_ki"], result.design["force_kd"]) == (20.0, 400.0)


def _stand_in_search(monkeypatch, decay_of):
    """``tuning.tune`` on stand-in certificates: ``decay_of(order, ki, kd)``
    the slowest decay of force gains (ki, kd) at the ``order``-th bandwidth
    the search screens (0 first); (result or refusal, the bandwidths seen,
    the number of screenings)."""
    import math
    import types

    from hybrid_drake.analysis import stability
    from hybrid_drake.studies import tuning
    from hybrid_drake.tasks.contact_tasks import make_task

    seen, screened = [], []

    def certificate(omega, ki, kd):
        if omega not in seen:
            seen.append(omega)
        decay = decay_of(seen.index(omega), ki, kd)
        z = math.exp(-decay * 1e-3)
        return tuning.Certificate("stable", 1e-3, 11, z, decay, [z], [0.0], effort_ratio=0.1, press_overshoot=0.1,
                                  press_limit_ratio=0.1)

    def screen_all(screening, candidates, workers, done):
        screened.extend(candidates)
        return [done() or certificate(omega, ki, kd) for omega, ki, kd, _ in candidates]

    monkeypatch.setattr(stability, "path_equilibria", lambda *a, **k: None)
    monkeypatch.setattr(tuning, "designed_gains", lambda task, scheme, omega, zeta, ki, kd, family="shaped":
                        types.SimpleNamespace(omega=omega, force_ki=ki, force_kd=kd))
    monkeypatch.setattr(tuning, "_screen_all", screen_all)
    monkeypatch.setattr(tuning, "certify", lambda task, scheme, gains, *a, **k:
                        certificate(gains.omega, gains.force_ki, gains.force_kd).judged(
                            **{key: k[key] for key in ("min_decay", "max_overshoot", "max_effort_ratio")}))
    try:
        result = tuning.tune(make_task("wall-slide", "three-link"), "stable")
    except tuning.TuneRefusal as refusal:
        result = refusal
    return result, seen, len(screened)


def test_a_later_bandwidth_gets_the_whole_force_grid_where_the_force_gains_move_its_slowest_mode(monkeypatch):
    """Stand-in certificates: stable but too slow everywhere, except k_i 20,
    k_d 400 (outside the screening grid) at the second bandwidth screened,
    whose screened force gains move the slowest mode (their decays differ):
    the search refines that bandwidth too and certifies it there (the
    two-link at 4 ms, whose first refined bandwidth certified nothing);
    refining only the first passing bandwidth would refuse."""
    from hybrid_drake.studies import tuning

    def decay(order, ki, kd):
        if order == 1:
            return 0.5 if (ki, kd) == (20.0, 400.0) else 0.004 * ki + 1e-5 * kd
        return 0.01

    result, seen, _ = _stand_in_search(monkeypatch, decay)
    assert isinstance(result, tuning.TuneResult) and len(seen) >= 2 and result.design["omega"] == seen[1]
    assert (result.design["force_ki"], result.design["force_kd"]) == (20.0, 400.0)


def test_a_later_bandwidth_whose_slow_mode_the_force_gains_do_not_move_is_not_refined(monkeypatch):
    """The Sawyer's table-circle: at every bandwidth the eleven force gains
    give one slowest decay, too slow (a joint mode): after each family's
    first bandwidth's refinement the search screens only the screening grid —
    and refuses, naming min-decay, as it would with the whole grid."""
    from hybrid_drake.studies import tuning

    result, seen, count = _stand_in_search(monkeypatch, lambda order, ki, kd: 0.01)
    assert isinstance(result, tuning.TuneRefusal) and result.closest.failed_rule == "min-decay"
    refined = len(tuning.FORCE_GRID) - len(tuning.SCREEN_FORCE_GRID)      # at each family's first bandwidth
    assert count == len(seen) * len(tuning.SCREEN_FORCE_GRID) + len(tuning.FAMILIES) * refined
    assert tuning.force_gains_idle([0.01, 0.01], 0.05) and not tuning.force_gains_idle([0.01], 0.05)
    assert not tuning.force_gains_idle([0.01, 0.02], 0.05) and not tuning.force_gains_idle([0.06, 0.06], 0.05)


def test_the_matched_family_goes_first_where_it_reaches_the_need_the_shaped_one_cannot(monkeypatch):
    """``family_order`` from the families' sampling limits and needs: the
    Sawyer's table circle (shaped capped at 187.6 short of its 193 rad/s,
    matched reaching its 178 within 200) searches the matched family first,
    where the shaped one's 57 screenings certified nothing; neither reaching
    and matched < 1.1× further keeps the shaped family first; a shaped
    family that reaches its need (the Gen3) keeps it first."""
    from hybrid_drake.studies import tuning

    def order(shaped_limit, shaped_need, matched_limit, matched_need):
        monkeypatch.setattr(tuning, "sampling_limit", lambda task, h, *a, family="shaped", **k:
                            shaped_limit if family == "shaped" else matched_limit)
        monkeypatch.setattr(tuning, "needed_bandwidth", lambda task, *a, family="shaped", **k:
                            shaped_need if family == "shaped" else matched_need)
        return tuning.family_order(None, "stable", 1e-3)

    assert order(187.6, 193.0, 200.0, 178.2) == ["matched", "shaped"]
    assert order(187.6, 193.0, 200.0, 205.0) == ["shaped", "matched"]
    assert order(100.0, 193.0, 200.0, 250.0) == ["matched", "shaped"]
    assert order(200.0, 189.7, 200.0, 175.0) == ["shaped", "matched"]
