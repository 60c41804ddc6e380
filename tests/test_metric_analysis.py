"""The analysis in the controller's joint metric (Conditions I/II, the
monitor, the null-space conditions, the damping reported) and deflation on
the truly invariant subspace.  References: numpy closed forms (the KKT
weighted inverse W⁻¹Aᵀ(AW⁻¹Aᵀ)⁺, the symmetric square root of W, a
generalized Rayleigh quotient), numpy's eigenvalues of the whole state
matrix, and the physics of the contact (the self-motion drift ∝ θ_e)."""

import numpy as np
import pytest

from hybrid_drake.blocks.stability_monitor import kinematic_stability_conditions
from hybrid_drake.analysis.deflation import largest_invariant_part
from hybrid_drake.analysis.linearization import theorem_residuals
from hybrid_drake.analysis.monitor import KinematicStabilityMonitor, kinematic_margins
from hybrid_drake.blocks.mappings import (closed_loop_joint_mapping, jacobian_inverse, joint_metric_factor,
                                          mapping_damping, range_projector, selected_pseudoinverse)
from hybrid_drake.blocks.null_space import null_space_conditions
from hybrid_drake.blocks.pseudoinverse import DEFAULT_POLICY, SingularityPolicy

UNDAMPED = SingularityPolicy(damping=0.0)


def _case(seed, m=3, n=5, rank_s=2):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(m, n))
    E = np.linalg.qr(rng.normal(size=(m, m)))[0][:, :rank_s]
    W = np.diag(rng.uniform(0.05, 20.0, n))
    return rng, J, E @ E.T, W


def _root(W, power):
    values, vectors = np.linalg.eigh(W)
    return vectors @ np.diag(values ** power) @ vectors.T


def _kkt_inverse(A, W):
    """W⁻¹Aᵀ(AW⁻¹Aᵀ)⁺: the minimum-‖θ‖_W solution of A θ = b."""
    Winv = np.linalg.inv(W)
    return Winv @ A.T @ np.linalg.pinv(A @ Winv @ A.T)


def _rayleigh_min(M, W):
    """min over θ of θᵀ sym(M) θ / θᵀ W θ (generalized symmetric eigenproblem)."""
    Wm = _root(W, -0.5)
    return np.linalg.eigvalsh(Wm @ (0.5 * (M + M.T)) @ Wm).min()


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("mapping", ["selected_pseudoinverse", "zhang_paul"])
def test_conditions_in_the_metric_are_the_w_inner_product_and_norm(seed, mapping):
    """Eq. 46 in W: min θᵀ W P G' θ / θᵀWθ and min θᵀ W (I − P) G' θ / θᵀWθ;
    Eq. 39 in W: max ‖G'θ‖_W / ‖θ‖_W; P = (SJ)⁺_W SJ and N = I − J⁺_W J
    from the KKT formula, G' = G + N Z."""
    rng, J, S, W = _case(100 + seed, n=3 if mapping == "zhang_paul" else 5)
    n = J.shape[1]
    if mapping == "zhang_paul":
        J = J[:, :n]
    Z = 0.5 * np.eye(n) + 0.3 * rng.normal(size=(n, n)) if n > J.shape[0] else None
    G = closed_loop_joint_mapping(mapping, J, S, UNDAMPED, W)
    P = _kkt_inverse(S @ J, W) @ S @ J
    expected_G = P if mapping == "selected_pseudoinverse" else np.linalg.inv(J) @ S @ J
    np.testing.assert_allclose(G, expected_G, atol=1e-9)
    full = G if Z is None else G + (np.eye(n) - _kkt_inverse(J, W) @ J) @ Z
    c = kinematic_stability_conditions(G, J, S, Z, UNDAMPED, joint_metric=W)
    assert c.condition_I_range == pytest.approx(_rayleigh_min(W @ P @ full, W), abs=1e-8)
    assert c.condition_I_null == pytest.approx(_rayleigh_min(W @ (np.eye(n) - P) @ full, W), abs=1e-8)
    Wh = _root(W, 0.5)
    assert c.condition_II_gain == pytest.approx(np.linalg.norm(Wh @ full @ np.linalg.inv(Wh), 2), rel=1e-9)
    euclidean = kinematic_stability_conditions(G, J, S, Z, UNDAMPED)
    assert abs(euclidean.condition_II_gain - c.condition_II_gain) > 1e-3       # the metric is used
    # The monitor's margins are the same numbers.
    if mapping == "selected_pseudoinverse" or Z is None:
        margins = kinematic_margins(mapping, J, S, UNDAMPED, Z, W)
        np.testing.assert_allclose(margins, [c.condition_I_range, c.condition_I_null, 1 - c.condition_II_gain],
                                   atol=1e-12)


def test_conditions_are_the_papers_at_w_equal_identity_and_independent_of_ws_scale():
    _, J, S, W = _case(7)
    G = closed_loop_joint_mapping("selected_pseudoinverse", J, S, UNDAMPED, W)
    a = kinematic_stability_conditions(G, J, S, np.eye(5), UNDAMPED, joint_metric=W)
    b = kinematic_stability_conditions(G, J, S, np.eye(5), UNDAMPED, joint_metric=1e3 * W)
    assert (a.condition_I_range, a.condition_I_null, a.condition_II_gain) == pytest.approx(
        (b.condition_I_range, b.condition_I_null, b.condition_II_gain), abs=1e-10)
    # The stable scheme in its own metric: P_W is a W-orthogonal projector, ‖·‖_W-norm 1, Condition I exact.
    assert a.condition_II_gain == pytest.approx(1.0, abs=1e-9) and a.condition_I_range == pytest.approx(0.0, abs=1e-9)
    G0 = closed_loop_joint_mapping("selected_pseudoinverse", J, S, UNDAMPED)
    identity = kinematic_stability_conditions(G0, J, S, None, UNDAMPED, joint_metric=np.eye(5))
    paper = kinematic_stability_conditions(G0, J, S, None, UNDAMPED)
    assert identity == paper


@pytest.mark.parametrize("seed", range(3))
def test_null_space_conditions_in_the_metric(seed):
    """Eq. 48 and Eq. 52 in W (normalized to det W = 1), from the KKT projectors."""
    rng, J, S, W = _case(200 + seed)
    theta, z = rng.normal(size=5), rng.normal(size=5)
    Wn = W / np.linalg.det(W) ** (1 / 5)
    N = np.eye(5) - _kkt_inverse(J, W) @ J
    complement = np.eye(5) - _kkt_inverse(S @ J, W) @ S @ J

    def w_norm(y):
        return np.sqrt(y @ Wn @ y)

    eq48, eq52 = null_space_conditions(J, S, theta, z, UNDAMPED, joint_metric=W)
    assert eq48 == pytest.approx(theta @ Wn @ N @ z, rel=1e-9)
    assert eq52 == pytest.approx(w_norm(complement @ theta) - w_norm(N @ z), rel=1e-9)
    assert null_space_conditions(J, S, theta, z, UNDAMPED)[0] != pytest.approx(eq48, rel=1e-3)


def test_theorems_hold_in_the_metric():
    _, J, S, W = _case(9, m=3, n=5, rank_s=2)
    residuals = theorem_residuals(S, J, joint_metric=W)
    assert residuals["theorem_III"] is None          # R(J) = R³ ≠ R(S): its hypothesis fails
    assert all(residuals[k] < 1e-10 for k in ("theorem_I", "theorem_II", "projection_pseudoinverse"))
    square = J[:, :3]                                 # R(A) = R(P) for P = I: Theorem III holds in W too
    assert theorem_residuals(np.eye(3), square, joint_metric=W[:3, :3])["theorem_III"] < 1e-10
    np.testing.assert_allclose(range_projector(J, S, UNDAMPED, W), _kkt_inverse(S @ J, W) @ S @ J, atol=1e-10)


def test_damping_reported_is_the_damping_the_metric_mapping_applies():
    """Near a singularity of J R⁻¹ (not of J): the λ mapping_damping reports
    is the one in W⁻¹Jᵀ(J W⁻¹Jᵀ + λ²I)⁻¹ that equals the block's J⁺_W (W
    normalized to det 1), and it is not the Euclidean J's λ."""
    rng = np.random.default_rng(11)
    J = rng.normal(size=(2, 3))
    J[1] = J[0] + 0.04 * rng.normal(size=3)          # σ_min small
    W = np.diag([40.0, 1.0, 0.2])
    lam = mapping_damping("jacobian_inverse", J, np.eye(2), DEFAULT_POLICY, W)
    assert lam > 0 and lam != pytest.approx(mapping_damping("jacobian_inverse", J, np.eye(2), DEFAULT_POLICY), rel=1e-3)
    Wn = W / np.linalg.det(W) ** (1 / 3)
    Winv = np.linalg.inv(Wn)
    damped = Winv @ J.T @ np.linalg.inv(J @ Winv @ J.T + lam ** 2 * np.eye(2))
    np.testing.assert_allclose(jacobian_inverse(J, np.eye(2), DEFAULT_POLICY, joint_metric_factor(W)), damped,
                               atol=1e-10)
    # (SJ)⁺_W: the damping of E ᵀ J R⁻¹.
    S = np.diag([1.0, 0.0])
    lam_s = mapping_damping("selected_pseudoinverse", J, S, SingularityPolicy(damping_threshold=10.0), W)
    a = J[:1]
    expected = Winv @ a.T / (a @ Winv @ a.T + lam_s ** 2)
    np.testing.assert_allclose(selected_pseudoinverse(J, S, SingularityPolicy(damping_threshold=10.0),
                                                      joint_metric_factor(W))[:, :1], expected, atol=1e-10)
    assert lam_s > 0


def test_controller_carries_the_metric_and_the_monitor_reads_it():
    from hybrid_drake.diagrams import HybridGains, MakeArmPlant, MakeHybridController

    plant = MakeArmPlant("three-link")
    S = np.diag([0.0, 1.0])
    gains = HybridGains(kp=(1500.0, 800.0, 50.0), kv=(80.0, 40.0, 3.0), joint_metric="stiffness")
    controller = MakeHybridController(plant, "stable", S, gains)
    np.testing.assert_array_equal(controller.joint_metric, np.diag(gains.kp))
    assert MakeHybridController(plant, "stable", S, HybridGains(kp=gains.kp, kv=gains.kv)).joint_metric is None
    assert MakeHybridController(plant, "operational-space", S, gains).joint_metric is None   # no mapping inverts
    Z = np.diag([1.0, 0.2, 3.0])
    monitor = KinematicStabilityMonitor(controller, Z)
    context = monitor.CreateDefaultContext()
    J = np.random.default_rng(3).normal(size=(2, 3))
    monitor.GetInputPort("jacobian").FixValue(context, J.reshape(-1))
    output = monitor.GetOutputPort("kinematic_margins").Eval(context)
    np.testing.assert_allclose(output, kinematic_margins("selected_pseudoinverse", J, S, controller.policy, Z,
                                                         np.diag(gains.kp)), atol=1e-14)
    assert np.abs(output - kinematic_margins("selected_pseudoinverse", J, S, controller.policy, Z)).max() > 1e-3
    # The damping the controller reports is that of J R⁻¹.
    J_near = np.array([[1.0, 0.5, 0.2], [1.0, 0.5, 0.205]])
    assert controller.singularity_damping(J_near, S) == mapping_damping(
        "selected_pseudoinverse", J_near, S, controller.policy, np.diag(gains.kp))


def test_largest_invariant_part_keeps_exactly_the_invariant_directions():
    rng = np.random.default_rng(5)
    N = 6
    Q = np.linalg.qr(rng.normal(size=(N, N)))[0]
    T = np.triu(rng.normal(size=(N, N)))                   # span(Q[:, :2]) invariant under Q T Qᵀ
    A = Q @ T @ Q.T
    V = np.linalg.qr(np.column_stack([Q[:, 0] + Q[:, 1], Q[:, 0] - Q[:, 1], Q[:, 2] + Q[:, 4]]))[0]
    kept = largest_invariant_part(A, V)
    assert kept.shape[1] == 2
    np.testing.assert_allclose(kept @ kept.T, Q[:, :2] @ Q[:, :2].T, atol=1e-10)
    assert largest_invariant_part(A, Q[:, 3:4]).shape[1] == 0


def _in_contact(robot, task_name, scheme, gains=None, **task_options):
    from hybrid_drake.analysis.equilibrium import solve_equilibrium
    from hybrid_drake.analysis.stability import ContactLinearizer
    from hybrid_drake.tasks.contact_tasks import make_task

    task = make_task(task_name, robot, **task_options)
    analysis = ContactLinearizer(task, scheme, gains)
    inputs = analysis.references(0.0)
    state, A = solve_equilibrium(analysis.linearizer, analysis.initial_guess(0.0, task.q0), inputs, with_matrix=True)
    q = state[analysis.linearizer.position_indices]
    _, J = analysis.linearizer.task_state(q)
    return analysis, A, analysis.linearizer.analyse(A, J, in_contact=True, q=q), inputs, q


@pytest.mark.parametrize("friction", [0.0, None])
@pytest.mark.parametrize("scheme", ["craig-raibert", "zhang-paul", "generalized", "stable", "operational-space"])
def test_three_link_approach_deflates_only_an_invariant_subspace(scheme, friction):
    """stability --robot three-link --task approach (μ = 0 and the simulated
    μ = 0.2): residual ≤ 1e-9, roots and structural roots are numpy's
    eigenvalues of the whole A, the structural ones at z = 1; the generalized
    scheme's posture drives the self-motion (nothing deflated), the wall's
    friction reaches the self-motion's rate (only [δq; 0] deflated) for
    craig-raibert, which leaves it undriven (the stable scheme holds it:
    nothing deflated), and the
    operational-space posture's self-motion modes (invariant under its
    dynamically consistent null space, but at |z| ≈ 0.99) are roots."""
    _, A, result, _, _ = _in_contact("three-link", "approach", scheme, friction=friction)
    assert result.invariant_residual <= 1e-9 and result.deflation != "skipped"
    np.testing.assert_allclose(np.sort_complex(result.eigenvalues), np.sort_complex(np.linalg.eigvals(A)),
                               atol=1e-9)
    np.testing.assert_allclose(result.structural, 1.0, atol=1e-9)
    expected = {"craig-raibert": 2 if friction == 0.0 else 1}.get(scheme, 0)
    assert result.num_structural == expected


def test_zhang_paul_self_motion_is_driven_by_its_joint_error_in_contact():
    """Zhang–Paul in contact: θ_d (on the surface) ≠ θ (pressed f_d/k into it),
    and G(θ) = J⁻¹SJ changes along the self-motion, so Kp ∂G/∂θ θ_e reaches
    it: its root is not structural, and its distance from z = 1 halves when
    the wall's stiffness doubles (θ_e halves)."""
    excess = []
    for stiffness in (6e3, 1.2e4):
        analysis, A, result, inputs, q = _in_contact("three-link", "approach", "zhang-paul", friction=0.0,
                                                     stiffness=stiffness)
        assert result.num_structural == 0 and result.coupled_directions == 2
        theta_e = np.linalg.norm(inputs["desired_joint_state"][:3] - q)
        excess.append((np.max(np.abs(result.roots)) - 1.0, theta_e))      # the self-motion's root, |z| > 1
    assert excess[1][1] == pytest.approx(excess[0][1] / 2, rel=0.02)
    assert excess[1][0] == pytest.approx(excess[0][0] / 2, rel=0.05)


@pytest.mark.parametrize("scheme", ["generalized", "zhang-paul", "stable"])
def test_panda_table_circle_deflation_is_exact(scheme):
    """The Panda's table circle with the task's default gains (no tuning):
    residual ≤ 1e-9 and the eigenvalues are numpy's of the whole A."""
    from hybrid_drake.tasks.contact_tasks import make_task, task_gains

    gains = task_gains(make_task("table-circle", "panda").arm)
    _, A, result, _, _ = _in_contact("panda", "table-circle", scheme, gains)
    assert result.invariant_residual <= 1e-9 and result.deflation != "skipped"
    np.testing.assert_allclose(np.sort_complex(result.eigenvalues), np.sort_complex(np.linalg.eigvals(A)), atol=1e-9)
    np.testing.assert_allclose(result.structural, 1.0, atol=1e-9)
    if scheme == "generalized":
        assert result.num_structural == 0


@pytest.mark.parametrize("metric", [None, "stiffness"])
def test_generalized_free_space_undriven_directions_are_in_the_controllers_metric(metric):
    """Free space, generalized with a posture: the posture's N = I − J⁺_W J
    drives the self-motion, and what stays undriven is the unselected task
    direction's joint motion, N(SJ) ∩ range(J⁺_W J) (one direction: its q and
    v, a defective z = 1 pair) — in the controller's metric W, else that
    subspace is not invariant.  The candidate in contact is empty."""
    from hybrid_drake.analysis.linearization import ClosedLoopLinearizer
    from hybrid_drake.diagrams import BuildClosedLoop, HybridGains

    q = np.radians([20.0, 50.0, 40.0])
    gains = HybridGains(kp=(1500.0, 800.0, 50.0), kv=(80.0, 40.0, 3.0), joint_metric=metric)
    loop = BuildClosedLoop("generalized", np.diag([0.0, 1.0]), gains, robot="three-link", time_step=1e-3,
                           posture=q)           # (an equilibrium: the posture at q)
    linearizer = ClosedLoopLinearizer(loop)
    analysis = linearizer.eigenanalysis(q)
    assert analysis.deflation == "deflated" and analysis.num_structural == 2
    assert analysis.invariant_residual < 1e-12
    state, inputs, J = linearizer.free_space_equilibrium(q)
    A = linearizer.state_matrix(state, inputs)
    np.testing.assert_allclose(np.sort_complex(analysis.eigenvalues), np.sort_complex(np.linalg.eigvals(A)), atol=1e-9)
    assert linearizer.candidate_subspace(J, in_contact=True)[0].shape[1] == 0


def test_joint_metric_factor_accepts_weights_and_refuses_what_is_no_metric():
    """A vector is its diagonal; W/det(W)^(1/n) = RᵀR; one-line refusals."""
    R, R_inverse = joint_metric_factor([4.0, 1.0, 2.0])
    np.testing.assert_allclose(R.T @ R, np.diag([4.0, 1.0, 2.0]) / 2.0, atol=1e-12)
    np.testing.assert_allclose(R @ R_inverse, np.eye(3), atol=1e-12)
    assert joint_metric_factor(None) is None
    np.testing.assert_allclose(joint_metric_factor(np.diag([1, 4]))[0].T @ joint_metric_factor(np.diag([1, 4]))[0],
                               np.diag([0.5, 2.0]), atol=1e-12)
    with pytest.raises(ValueError, match=r"^a joint metric must be a square matrix or a vector of weights, got shape "
                                         r"\(2, 3\)$"):
        joint_metric_factor(np.ones((2, 3)))
    for singular in (np.diag([1.0, 0.0]), np.diag([1.0, -1.0]), np.diag([np.inf, 1.0])):
        with pytest.raises(ValueError, match=r"^a joint metric must be symmetric positive definite$"):
            joint_metric_factor(singular)


def test_zhang_paul_of_a_redundant_arm_takes_the_metric_and_the_policy():
    """J⁺_W S J for a 2 x 3 J: the KKT weighted inverse (undamped) and, with a
    damping policy active everywhere, W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹ S J."""
    rng = np.random.default_rng(21)
    J = rng.normal(size=(2, 3))
    S = np.diag([1.0, 0.0])
    W = np.diag([9.0, 1.0, 0.25])
    Wn = W / np.linalg.det(W) ** (1 / 3)
    G = closed_loop_joint_mapping("zhang_paul", J, S, UNDAMPED, W)
    np.testing.assert_allclose(G, _kkt_inverse(J, W) @ S @ J, atol=1e-10)
    assert np.abs(G - closed_loop_joint_mapping("zhang_paul", J, S, UNDAMPED)).max() > 1e-2
    damped = SingularityPolicy(damping=0.2, damping_threshold=0.0)
    Winv = np.linalg.inv(Wn)
    expected = Winv @ J.T @ np.linalg.inv(J @ Winv @ J.T + 0.04 * np.eye(2)) @ S @ J
    np.testing.assert_allclose(closed_loop_joint_mapping("zhang_paul", J, S, damped, W), expected, atol=1e-10)
