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
