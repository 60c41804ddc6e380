"""The singularity policy of every mapping: threshold relative to σ_max(J),
damped least squares, SVD accuracy, exact AutoDiff derivatives."""

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.blocks.mappings import jacobian_inverse, null_space_projector, selected_pseudoinverse
from hybrid_drake.blocks.pseudoinverse import (DEFAULT_POLICY, UNDAMPED, SingularityPolicy, largest_singular_value,
                                        pseudoinverse)

S_X = np.diag([1.0, 0.0])          # position-control x only: a one-row EᵀJ
ANGLES = [1e-3, 1e-4, 1e-6, 1e-8, 1e-10, 1e-12, 0.0]


def test_threshold_is_relative_to_the_arm_so_one_selected_row_is_bounded():
    """θ = (0, θ2 → 0): the x row of J vanishes like L2 θ2, the arm's σ_max
    does not.  Undamped: bounded by 1/(rcond σ_max(J)) all the way down."""
    policy = UNDAMPED
    for theta2 in ANGLES:
        J = ah.jacobian(0.0, theta2)
        bound = 1.0 / (policy.rcond * np.linalg.norm(J, 2))
        assert np.max(np.abs(selected_pseudoinverse(J, S_X, policy))) <= bound
    # A relative-to-itself threshold would have returned 1/(√2 L2 θ2) ≈ 1.6e9 here.
    assert np.max(np.abs(selected_pseudoinverse(ah.jacobian(0.0, 1e-9), S_X, policy))) == 0.0
    # Above the threshold it is the exact pseudoinverse.
    J = ah.jacobian(0.0, 1e-3)
    np.testing.assert_allclose(selected_pseudoinverse(J, S_X, policy), np.linalg.pinv(S_X @ J), rtol=1e-9)


def test_damping_is_continuous_through_the_singularity():
    """Damped (default policy): (SJ)⁺ → 0 continuously as θ2 → 0, bounded by
    1/(2λ), and equal to the exact pseudoinverse where σ ≥ ε."""
    previous = None
    for theta2 in ANGLES:
        B = selected_pseudoinverse(ah.jacobian(0.0, theta2), S_X, DEFAULT_POLICY)
        size = np.max(np.abs(B))
        assert size <= 1.0 / (2.0 * DEFAULT_POLICY.damping) + 1e-12
        assert size <= 2.0 * ah.L2 * max(theta2, 1e-300) / DEFAULT_POLICY.damping ** 2 + 1e-300
        if previous is not None:
            assert size <= previous
        previous = size
    J = ah.jacobian(0.0, 1.0)                                   # σ ≈ 0.53 > ε
    np.testing.assert_allclose(selected_pseudoinverse(J, S_X, DEFAULT_POLICY), np.linalg.pinv(S_X @ J), rtol=1e-12)
    sigma = DEFAULT_POLICY.damping_threshold
    lam2_at_eps = DEFAULT_POLICY.damping_squared(sigma)[0]
    assert lam2_at_eps == 0.0 and DEFAULT_POLICY.damping_squared(0.0)[0] == DEFAULT_POLICY.damping ** 2


def test_penrose_conditions_where_the_rank_is_clear():
    rng = np.random.default_rng(20261213)
    for m, n, r in [(2, 2, 2), (2, 3, 2), (3, 2, 2), (3, 3, 2), (6, 7, 4), (1, 4, 1)]:
        A = rng.normal(size=(m, r)) @ rng.normal(size=(r, n))
        B = pseudoinverse(A)
        for residual in (A @ B @ A - A, B @ A @ B - B, (A @ B).T - A @ B, (B @ A).T - B @ A):
            assert np.max(np.abs(residual)) < 1e-10


def test_svd_accuracy_does_not_square_the_condition_number():
    """A 2 x 2 with singular values 1 and 2e-6: the inverse to 1e-10, where
    the normal equations (JᵀJ)⁻¹Jᵀ lose about six digits."""
    U = np.linalg.qr(np.array([[1.0, 2.0], [3.0, -1.0]]))[0]
    V = np.linalg.qr(np.array([[2.0, -1.0], [1.0, 1.0]]))[0]
    A = U @ np.diag([1.0, 2e-6]) @ V.T
    exact = V @ np.diag([1.0, 5e5]) @ U.T
    for B in (pseudoinverse(A), pseudoinverse(np.vstack([A, np.zeros((1, 2))]))[:, :2]):
        assert np.max(np.abs(B - exact)) / np.max(np.abs(exact)) < 1e-9


@pytest.mark.parametrize("policy", [UNDAMPED, DEFAULT_POLICY, SingularityPolicy(damping=0.3, damping_threshold=0.0),
                                    SingularityPolicy(damping=0.3, damping_threshold=2.0)])
@pytest.mark.parametrize("shape", [(1, 3), (2, 2), (2, 3), (3, 2), (3, 4)])
def test_autodiff_derivative_equals_finite_differences(policy, shape):
    rng = np.random.default_rng(hash(shape) % 1000)
    m, n = shape
    A = rng.normal(size=shape) * 0.5
    scale = largest_singular_value(A)
    seeded = InitializeAutoDiff(A.reshape(-1, 1)).reshape(m, n)
    gradient = ExtractGradient(pseudoinverse(seeded, policy, scale))     # rows: column-major B
    step = 1e-7
    for k in range(m * n):
        E = np.zeros(m * n)
        E[k] = step
        E = E.reshape(m, n)
        fd = (pseudoinverse(A + E, policy, scale) - pseudoinverse(A - E, policy, scale)) / (2 * step)
        np.testing.assert_allclose(gradient[:, k], fd.T.reshape(-1), atol=2e-6 * max(1.0, np.abs(fd).max()))


def test_every_mapping_follows_the_policy():
    J = ah.jacobian(0.3, 0.02)                                   # near the stretched singularity
    damped, exact = jacobian_inverse(J, None, DEFAULT_POLICY), jacobian_inverse(J, None, UNDAMPED)
    assert np.max(np.abs(damped)) < 0.1 * np.max(np.abs(exact))
    np.testing.assert_allclose(exact, np.linalg.inv(J), rtol=1e-9)
    # The null-space projector stays a projector (no damping) whatever the policy.
    N = null_space_projector(ah.jacobian(0.3, 0.0), None, DEFAULT_POLICY)
    np.testing.assert_allclose(N @ N, N, atol=1e-12)
    np.testing.assert_allclose(np.trace(N), 1.0, atol=1e-12)
    with pytest.raises(ValueError, match="damping"):
        SingularityPolicy(damping=-1.0)


# One meaning of None, one scale (issue 12 §6).

def test_none_is_the_default_policy_everywhere():
    """None given as a policy is DEFAULT_POLICY in every function that takes
    one; a function's own default is in its signature (the plain
    pseudoinverse: Moore–Penrose, numpy's)."""
    from hybrid_drake.blocks.stability_monitor import kinematic_stability_conditions
    from hybrid_drake.blocks.mappings import JacobianMapping, closed_loop_joint_mapping, zhang_paul
    from hybrid_drake.blocks.operational_space import OperationalSpaceControlLaw, OperationalSpaceOptions
    from hybrid_drake.blocks.pseudoinverse import as_policy
    from hybrid_drake.blocks.weighted_inverse import weighted_pseudoinverse
    from hybrid_drake.diagrams import MakeArmPlant, MakeHybridController
    from hybrid_drake.models import TWO_LINK_URL

    J = ah.jacobian(0.3, np.radians(10.0))                # σ_min(J) 0.035 < ε: damping acts
    damped = pseudoinverse(J, DEFAULT_POLICY)
    assert not np.allclose(damped, np.linalg.inv(J))
    assert as_policy(None) is DEFAULT_POLICY
    np.testing.assert_array_equal(pseudoinverse(J, None), damped)
    np.testing.assert_array_equal(weighted_pseudoinverse(J, None, None, None), damped)
    np.testing.assert_allclose(pseudoinverse(J), np.linalg.pinv(J), rtol=1e-12)       # the default: exact
    np.testing.assert_allclose(weighted_pseudoinverse(J), np.linalg.pinv(J), rtol=1e-12)
    np.testing.assert_array_equal(zhang_paul(J, S_X, None), zhang_paul(J, S_X, DEFAULT_POLICY))
    np.testing.assert_array_equal(closed_loop_joint_mapping("zhang_paul", J, S_X, None),
                                  closed_loop_joint_mapping("zhang_paul", J, S_X))
    G = closed_loop_joint_mapping("zhang_paul", J, S_X)
    assert (kinematic_stability_conditions(G, J, S_X, policy=None)
            == kinematic_stability_conditions(G, J, S_X, policy=DEFAULT_POLICY))
    assert JacobianMapping("zhang_paul", 2, 2, S_X, 1, None).policy is DEFAULT_POLICY
    plant = MakeArmPlant(TWO_LINK_URL)
    assert MakeHybridController(plant, "stable", S_X, policy=None).policy is DEFAULT_POLICY
    law = OperationalSpaceControlLaw(plant, S_X, None, None)
    assert law.policy is DEFAULT_POLICY
    assert law.inertia_policy == OperationalSpaceOptions().inertia_policy(DEFAULT_POLICY)


@pytest.mark.parametrize("rcond, theta2", [(1e-6, 5e-7), (1e-2, 5e-3)])
def test_conditions_and_monitor_drop_the_direction_the_controller_drops(rcond, theta2):
    """θ = (0, θ2 → 0), S = diag(1, 0): the selected x row (norm ≈ L2 θ2) is
    below rcond·σ_max(J), so the controller's own (SJ)⁺ block drops it.  The
    projector P = (SJ)⁺SJ of Conditions I/II and of the monitor must drop it
    too (a threshold relative to σ_max(SJ), the row's own norm, never would).
    With G = I, Condition I's margins are then min eig sym(P) = 0 and
    min eig sym(I − P) = 1 (P = 0), where a kept direction gives 0, 0."""
    from hybrid_drake.blocks.stability_monitor import kinematic_stability_conditions
    from hybrid_drake.blocks.stability_monitor import kinematic_margins
    from hybrid_drake.blocks.mappings import JacobianMapping

    J = ah.jacobian(0.0, theta2)
    policy = SingularityPolicy(rcond=rcond, damping=0.0, damping_threshold=0.0)
    assert rcond * np.linalg.norm(S_X @ J, 2) < np.linalg.norm(S_X @ J, 2) < rcond * np.linalg.norm(J, 2)
    block = JacobianMapping("selected_pseudoinverse", 2, 2, S_X, 1, policy)     # the controller's block
    P_controller = block.matrix(J) @ S_X @ J
    np.testing.assert_array_equal(P_controller, np.zeros((2, 2)))
    G = np.eye(2)
    expected = (np.min(np.linalg.eigvalsh(P_controller)), np.min(np.linalg.eigvalsh(np.eye(2) - P_controller)))
    conditions = kinematic_stability_conditions(G, J, S_X, policy=policy)
    assert (conditions.condition_I_range, conditions.condition_I_null) == pytest.approx(expected, abs=1e-15)
    assert expected == (0.0, 1.0)
    # The monitor: G of the stable scheme is the controller's P = 0 there, so
    # Condition I holds on both parts (margins 0) and ‖G‖ = 0 (margin 1).
    np.testing.assert_allclose(kinematic_margins("selected_pseudoinverse", J, S_X, policy), [0.0, 0.0, 1.0],
                               atol=1e-15)


def test_damping_at_is_the_lambda_the_mapping_applies():
    """λ from the policy's rule at σ_min of the matrix inverted, checked
    against the inverse itself: V diag(σ/(σ² + λ²)) Uᵀ (numpy's SVD)."""
    from hybrid_drake.blocks.mappings import mapping_damping, zhang_paul

    for theta2_deg, active in ((20.0, True), (60.0, False)):
        J = ah.jacobian(np.radians(30.0), np.radians(theta2_deg))
        lam = mapping_damping("zhang_paul", J, S_X, DEFAULT_POLICY)
        assert (lam > 0) == active
        U, s, Vt = np.linalg.svd(J)
        np.testing.assert_allclose(zhang_paul(J, S_X, DEFAULT_POLICY), (Vt.T * (s / (s**2 + lam**2))) @ U.T @ S_X @ J,
                                   rtol=1e-12, atol=1e-14)
    J = ah.jacobian(0.0, np.radians(20.0))
    row = (S_X @ J)[0]                                    # (SJ)⁺ inverts the selected row: σ = ‖row‖ > ε here
    assert np.linalg.norm(row) > DEFAULT_POLICY.damping_threshold
    assert mapping_damping("selected_pseudoinverse", J, S_X) == 0.0
    assert mapping_damping("jacobian_transpose", J, S_X) == 0.0
    assert UNDAMPED.damping_at(J) == 0.0


def test_policy_help_states_one_scale_and_the_units(capsys):
    from hybrid_drake.cli import main

    for command in ("root-locus", "simulate", "stability", "stability-map"):
        assert main([command, "--help"]) == 0
        text = " ".join(capsys.readouterr().out.split())
        assert "rcond·σ_max(J)" in text and "whatever rows S selects" in text, command
        assert text.count("rotational rows count 1 rad as 1 m") == 2, command


def test_null_space_conditions_use_the_controllers_projectors_near_a_singularity(rng):
    """Eqs. 48, 52 at θ = (0, 5e-7), S = diag(1, 0): the controller's blocks
    drop the selected row (P = (SJ)⁺SJ = 0) and J's smallest direction; the
    conditions must use those projectors (seeded θ_e, z_θ)."""
    from hybrid_drake.blocks.mappings import JacobianMapping
    from hybrid_drake.blocks.null_space import null_space_conditions

    J = ah.jacobian(0.0, 5e-7)
    P = JacobianMapping("selected_pseudoinverse", 2, 2, S_X, 1, DEFAULT_POLICY).matrix(J) @ S_X @ J
    N = JacobianMapping("null_space", 2, 2, None, 1, DEFAULT_POLICY).matrix(J)
    assert np.count_nonzero(P) == 0 and np.linalg.matrix_rank(N) == 1
    theta_e, z = rng.normal(size=2), rng.normal(size=2)
    expected = (theta_e @ N @ z, np.linalg.norm((np.eye(2) - P) @ theta_e) - np.linalg.norm(N @ z))
    np.testing.assert_allclose(null_space_conditions(J, S_X, theta_e, z), expected, rtol=1e-12)


def test_the_autodiff_product_equals_scalar_autodiff_arithmetic():
    """``product`` and ``identity_minus`` (value and stacked derivatives in
    float numpy) against numpy's object-array arithmetic on AutoDiffXd
    scalars, every combination of float and AutoDiffXd operands, seeded."""
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    from hybrid_drake.blocks.pseudoinverse import identity_minus, product, values_of

    rng = np.random.default_rng(7)
    A = InitializeAutoDiff(rng.standard_normal((3, 4)), rng.standard_normal((12, 5)))
    B = InitializeAutoDiff(rng.standard_normal((4, 2)), rng.standard_normal((8, 5)))
    a, b = rng.standard_normal((3, 4)), rng.standard_normal((4, 2))
    for left, right in ((A, B), (A, b), (a, B)):
        expected, got = left @ right, product(left, right)
        np.testing.assert_allclose(values_of(got), values_of(expected), atol=1e-14)
        np.testing.assert_allclose(ExtractGradient(got), ExtractGradient(expected), atol=1e-13)
    np.testing.assert_array_equal(product(a, b), a @ b)
    X = product(A, A.T)
    np.testing.assert_allclose(ExtractGradient(identity_minus(X)), ExtractGradient(np.eye(3) - X), atol=1e-14)
    np.testing.assert_allclose(values_of(identity_minus(X)), np.eye(3) - values_of(X), atol=1e-14)
