"""root-locus over any joint of any arm: the redundant three-link arm against
an independent numpy Eq. 57, the Panda, the two-link θ2 sweep unchanged by
the general form, and one-line refusals."""

import json

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from hybrid_drake.application import locus
from hybrid_drake.cli import main
from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.models import ROBOTS
from hybrid_drake.tasks.contact_tasks import task_gains


def eq57_roots(plant, q, S, kp, kv):
    """(roots, structural count) of An & Hollerbach's Eq. 57 for G = (SJ)⁺SJ,
    M and J from ``plant`` (the tip's x, y rows), deflated on N(G) × N(G)
    as the linearizer does: the roots are the eigenvalues of Wᵀ A W, W the
    row space of G in position and velocity."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    n = plant.num_positions()
    M = plant.CalcMassMatrix(context)
    frame = plant.GetFrameByName("end_effector")
    J = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, frame, np.zeros(3),
                                                plant.world_frame(), plant.world_frame())[:2]
    SJ = S @ J
    _, sigma, Vt = np.linalg.svd(SJ)
    rank = int(np.sum(sigma > 1e-9 * sigma[0]))
    assert sigma[rank - 1] > 0.1          # away from the singularity policy's damping (ε = 0.1)
    G = np.linalg.pinv(SJ) @ SJ
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ np.diag(kp) @ G, -Minv @ np.diag(kv) @ G]])
    R = Vt[:rank].T
    W = np.block([[R, np.zeros_like(R)], [np.zeros_like(R), R]])
    return np.linalg.eigvals(W.T @ A @ W), 2 * (n - rank)


def _sorted(values):
    values = np.asarray(values, dtype=complex)
    return values[np.lexsort((values.imag, values.real))]


@pytest.mark.parametrize("scheme", ["stable", "generalized"])
def test_three_link_joint_sweep_matches_eq57(scheme, tmp_path, capsys):
    path = tmp_path / "locus.json"
    assert main(["root-locus", "--robot", "three-link", "--scheme", scheme, "--joint", "joint2",
                 "--range=20:140:4", "--at", "30,-40", "--json", str(path)]) == 0
    assert "at joint2 = " in capsys.readouterr().out
    data = json.loads(path.read_text())
    assert data["robot"] == "three-link" and data["joint"] == "joint2" and "theta1_deg" not in data
    np.testing.assert_allclose(data["joint_values_deg"], [20, 60, 100, 140])
    gains = task_gains("three-link")
    plant = MakeArmPlant("three-link")
    S = np.diag([0.0, 1.0])                 # the default for x, y rows: Case 2's
    for configuration, eigenvalues, structural, worst in zip(data["configuration_deg"], data["eigenvalues"],
                                                             data["structural_zeros"], data["max_real_part"]):
        assert configuration[0] == 30 and configuration[2] == -40
        expected, num_structural = eq57_roots(plant, np.radians(configuration), S, gains.kp, gains.kv)
        roots = np.array([complex(*z) for z in eigenvalues[:len(eigenvalues) - len(structural)]])
        # Two defective double zeros (no feedback on N(G)): round-off moves them by about √ε.
        assert len(structural) == num_structural == 4 and np.allclose(np.array(structural), 0.0, atol=1e-6)
        np.testing.assert_allclose(_sorted(roots), _sorted(expected), rtol=1e-8, atol=1e-8)
        assert worst == pytest.approx(np.max(expected.real), rel=1e-8)


def test_panda_joint4_sweep_gives_finite_roots(tmp_path):
    path = tmp_path / "locus.json"
    assert main(["root-locus", "--robot", "panda", "--scheme", "stable", "--joint", "panda_joint4",
                 "--range=-150:-60:3", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert data["robot"] == "panda" and data["joint"] == "panda_joint4"
    start = np.degrees(ROBOTS["panda"].start)
    for value, configuration, eigenvalues, worst in zip(data["joint_values_deg"], data["configuration_deg"],
                                                        data["eigenvalues"], data["max_real_part"]):
        np.testing.assert_allclose(np.delete(configuration, 3), np.delete(start, 3))
        assert configuration[3] == value
        assert len(eigenvalues) == 14 and np.all(np.isfinite(eigenvalues)) and np.isfinite(worst)
        assert worst < 0            # uniform joint gains: (SJ)⁺ stays stable on the Panda


def test_default_selection_leaves_one_row_force_controlled():
    assert locus.default_selection(("x", "y")) == [0.0, 1.0]                  # Case 2
    assert locus.default_selection(ROBOTS["panda"].task_axes) == [1.0, 1.0, 1.0, 1.0, 1.0, 0.0]
    assert locus.default_selection(("x", "z")) == [1.0, 0.0]


def test_theta_sweep_equals_the_joint_sweep_bit_for_bit(tmp_path, capsys):
    theta = tmp_path / "theta.json"
    assert main(["root-locus", "--scheme", "zhang-paul", "--theta1", "10", "--theta2=90:70:3",
                 "--json", str(theta)]) == 0
    theta_out = capsys.readouterr().out
    for at in ("10", "10,-123"):          # the other joint only, or every joint (the swept one's ignored)
        joint = tmp_path / f"joint_{at}.json"
        assert main(["root-locus", "--scheme", "zhang-paul", "--joint", "2", "--range=90:70:3", "--at", at,
                     "--json", str(joint)]) == 0
        assert joint.read_bytes() == theta.read_bytes()
        assert capsys.readouterr().out.replace("joint2", "θ2").replace(str(joint), str(theta)) == theta_out
    data = json.loads(theta.read_text())
    assert data["theta1_deg"] == 10.0 and data["theta2_deg"] == [90.0, 80.0, 70.0]
    assert data["joint"] == "joint2" and data["configuration_deg"][1] == [10.0, 80.0]


REFUSALS = [
    (["--robot", "panda", "--joint", "elbow"],
     "--joint: no joint 'elbow'; the arm's joints are 1..7: panda_joint1, panda_joint2, panda_joint3, "
     "panda_joint4, panda_joint5, panda_joint6, panda_joint7"),
    (["--robot", "three-link", "--joint", "4"], "--joint: no joint '4'; the arm's joints are 1..3: joint1, joint2, joint3"),
    (["--robot", "panda", "--joint", "4", "--at", "0,0,0"],
     "--at has 3 angles but panda has 7 joints: give 6 (the joints other than panda_joint4, in order) or 7 "
     "(every joint; panda_joint4's is ignored)"),
    (["--robot", "panda", "--joint", "4", "--frame-angle", "30"],
     "--frame-angle rotates a planar (2-axis) task frame only; panda's task has 6 rows (rx, ry, rz, x, y, z)"),
    (["--robot", "panda", "--joint", "4", "--selection", "0,1"],
     "--selection is 2x2 but the task space has 6 dimensions"),
    (["--robot", "panda"], "--joint: say which joint of panda to sweep, 1..7 or a name: panda_joint1, "
                           "panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7"),
    (["--robot", "three-link", "--theta2=1:2:3"], "--theta1/--theta2 are the two-link arm's θ2 sweep; for "
                                                  "three-link use --joint NAME --range=START:STOP:STEPS --at DEG,..."),
    (["--joint", "1", "--theta1", "5"], "--theta1/--theta2 are the two-link arm's θ2 sweep; for two-link use "
                                        "--joint NAME --range=START:STOP:STEPS --at DEG,..."),
    (["--at", "5"], "--range and --at go with --joint (the joint swept)"),
    (["--joint", "1", "--range=1:2"], "--range must be START:STOP:STEPS, got '1:2'"),
]


@pytest.mark.parametrize("argv, message", REFUSALS, ids=[m[:40] for _, m in REFUSALS])
def test_refusals_are_one_line(argv, message, capsys, monkeypatch):
    monkeypatch.setattr(locus, "root_locus_sweep", None)   # refused before any sweep
    monkeypatch.setattr(locus, "theta2_sweep", None)
    assert main(["root-locus", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.err == f"hybrid-drake: error: {message}\n" and captured.out == ""


# Where the singularity policy's damping acted (issue 12 §6).

ZP_ARGS = ["root-locus", "--scheme", "zhang-paul", "--theta1", "30", "--theta2", "20:20:1", "--selection", "1,0",
           "--kp", "900,600", "--kv", "60,40"]


def test_damping_is_reported_where_it_changes_the_law_and_damping_0_is_eq57(tmp_path, capsys):
    """Zhang–Paul at θ = (30°, 20°), S = diag(1, 0), Kp = (900, 600), Kv =
    (60, 40): σ_min(J) = 0.0706 < ε = 0.1, so the default damping acts with
    λ² = λ_max²(1 − (σ_min/ε)²) (σ_min from numpy's SVD of Eq. 58) and the
    fast root is −282 where Eq. 57 gives −355; with --damping 0 the roots
    are Eq. 57's and nothing is reported."""
    from hybrid_drake.analysis import an_hollerbach as ah

    theta = np.radians([30.0, 20.0])
    S, kp, kv = np.diag([1.0, 0.0]), [900.0, 600.0], [60.0, 40.0]
    sigma_min = np.linalg.svd(ah.jacobian(*theta), compute_uv=False)[-1]
    expected_lambda = 0.05 * np.sqrt(1.0 - (sigma_min / 0.1) ** 2)
    eq57 = np.sort(ah.eigenvalues(*theta, S, kp, kv).real)

    assert main([*ZP_ARGS, "--json", str(tmp_path / "damped.json")]) == 0
    out = capsys.readouterr().out
    assert (f"damping acted at 1 of 1 configuration (λ up to {expected_lambda:.3g} m/rad); the paper's undamped "
            "law differs there") in out
    damped = json.loads((tmp_path / "damped.json").read_text())
    assert damped["damping_active"] == [True] and damped["damping_lambda_units"] == "m/rad"
    assert damped["damping_lambda"][0] == pytest.approx(expected_lambda, rel=1e-12)
    fast = min(e[0] for e in damped["eigenvalues"][0])
    assert fast == pytest.approx(-282.4, abs=0.1) and eq57[0] == pytest.approx(-354.8, abs=0.1)

    assert main([*ZP_ARGS, "--damping", "0", "--json", str(tmp_path / "exact.json")]) == 0
    assert "damping acted" not in capsys.readouterr().out
    exact = json.loads((tmp_path / "exact.json").read_text())
    assert exact["damping_active"] == [False] and exact["damping_lambda"] == [0.0] and exact["damping_note"] is None
    roots = np.sort([complex(*e) for e in exact["eigenvalues"][0]])
    np.testing.assert_allclose(np.sort(roots.real), eq57, rtol=1e-8, atol=1e-5)     # (the structural pair ≈ ±1e-6)


def test_operational_space_reports_the_damping_of_its_inertia():
    """The operational-space scheme damps only Λ, on the singular values of
    J M^{-1/2} (1/√kg): its reported λ is Λ's policy at σ_min(J M^{-1/2})
    (M, J from Eqs. 58–60, its square root from numpy's eigh)."""
    from hybrid_drake.analysis import an_hollerbach as ah
    from hybrid_drake.analysis.linearization import ClosedLoopLinearizer
    from hybrid_drake.blocks.operational_space import OperationalSpaceOptions
    from hybrid_drake.diagrams import BuildClosedLoop

    linearizer = ClosedLoopLinearizer(BuildClosedLoop("operational-space"))
    options = OperationalSpaceOptions()
    for theta2_deg in (5.0, 90.0):
        q = np.radians([10.0, theta2_deg])
        w, V = np.linalg.eigh(ah.mass_matrix(q[1]))
        sigma_min = np.linalg.svd(ah.jacobian(*q) @ (V / np.sqrt(w)) @ V.T, compute_uv=False)[-1]
        eps = options.inertia_damping_threshold
        expected = options.inertia_damping * np.sqrt(max(0.0, 1.0 - (sigma_min / eps) ** 2))
        analysis = linearizer.eigenanalysis(q)
        assert analysis.damping_lambda == pytest.approx(expected, rel=1e-9, abs=1e-15)
        assert analysis.damping_active == (theta2_deg == 5.0)
    assert linearizer.closed_loop.controller.damping_units == "1/√kg"
