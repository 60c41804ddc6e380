"""Projection identities, the pseudoinverse, Theorems I–III, Conditions I–II."""

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.blocks.stability_monitor import kinematic_stability_conditions
from hybrid_drake.analysis.linearization import theorem_residuals
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION
from hybrid_drake.blocks.mappings import (closed_loop_joint_mapping, null_space_projector, pseudoinverse,
                                   selected_pseudoinverse)
from hybrid_drake.blocks.pseudoinverse import UNDAMPED
from hybrid_drake.blocks.selection import complement, orthonormal_range, selection_matrix, validate_projection

SEED = 1991


def random_projection(rng, m, rank):
    Q, _ = np.linalg.qr(rng.normal(size=(m, m)))
    return selection_matrix([1.0] * rank + [0.0] * (m - rank), Q)


def random_matrix(rng, m, n, rank):
    return rng.normal(size=(m, rank)) @ rng.normal(size=(rank, n))


def shapes():
    return [(m, n, r) for m in (2, 3, 6) for n in (2, 3, 7) for r in range(0, min(m, n) + 1)]


def test_pseudoinverse_is_moore_penrose_including_rank_deficient():
    rng = np.random.default_rng(SEED)
    for m, n, rank in shapes():
        A = random_matrix(rng, m, n, rank)
        A_plus = pseudoinverse(A)
        np.testing.assert_allclose(A_plus, np.linalg.pinv(A, rcond=1e-10), atol=1e-9)
        # The four Penrose conditions, independently of numpy.
        np.testing.assert_allclose(A @ A_plus @ A, A, atol=1e-9)
        np.testing.assert_allclose(A_plus @ A @ A_plus, A_plus, atol=1e-9)
        np.testing.assert_allclose((A @ A_plus).T, A @ A_plus, atol=1e-9)
        np.testing.assert_allclose((A_plus @ A).T, A_plus @ A, atol=1e-9)


def test_pseudoinverse_under_autodiff_matches_values_and_finite_differences():
    rng = np.random.default_rng(SEED + 1)
    for m, n, rank in [(2, 2, 2), (2, 3, 2), (3, 2, 2), (3, 3, 2), (2, 7, 1), (6, 7, 4)]:
        left, right = rng.normal(size=(m, rank)), rng.normal(size=(rank, n))
        direction = rng.normal(size=(rank, n))

        def along(t):          # a constant-rank curve of matrices
            return left @ (right + t * direction)

        t = InitializeAutoDiff(np.array([0.0]))[0, 0]
        A_ad = left @ (right + t * direction)
        result = pseudoinverse(A_ad)
        values = ExtractValue(result).reshape(n, m)
        np.testing.assert_allclose(values, np.linalg.pinv(along(0.0)), atol=1e-9)
        h = 1e-6
        fd = (np.linalg.pinv(along(h)) - np.linalg.pinv(along(-h))) / (2 * h)
        gradient = ExtractGradient(result.reshape(-1)).reshape(n, m)
        np.testing.assert_allclose(gradient, fd, atol=1e-5 * max(1.0, np.abs(fd).max()))


def test_pseudoinverse_at_exactly_singular_jacobian():
    """θ2 = 0: the arm is straight and J has rank 1 exactly."""
    J = ah.jacobian(0.3, 0.0)
    assert np.linalg.matrix_rank(J) == 1
    J_plus = pseudoinverse(J)
    assert np.all(np.isfinite(J_plus))
    np.testing.assert_allclose(J_plus, np.linalg.pinv(J), atol=1e-12)
    N = null_space_projector(J)
    np.testing.assert_allclose(J @ N, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.trace(N), 1.0, atol=1e-12)   # a one-dimensional null space
    # Nearly singular: the rank threshold keeps the inverse finite and exact
    # (cond(J) ≈ 1e5 here, well inside the threshold).
    J_near = ah.jacobian(0.3, 1e-5)
    np.testing.assert_allclose(pseudoinverse(J_near) @ J_near, np.eye(2), atol=1e-6)


def test_selected_pseudoinverse_equals_pinv_of_SJ():
    rng = np.random.default_rng(SEED + 2)
    for m, n, rank in [(2, 2, 1), (3, 3, 2), (6, 7, 3), (6, 6, 5)]:
        S = random_projection(rng, m, rank)
        J = rng.normal(size=(m, n))
        np.testing.assert_allclose(selected_pseudoinverse(J, S, UNDAMPED), np.linalg.pinv(S @ J), atol=1e-10)


def test_theorems_and_projection_identities():
    rng = np.random.default_rng(SEED + 3)
    checked = {"theorem_II": 0, "theorem_III": 0}
    for m, n, rank_A in shapes():
        for rank_P in range(0, m + 1):
            P = random_projection(rng, m, rank_P)
            A = random_matrix(rng, m, n, rank_A)
            residuals = theorem_residuals(P, A)
            assert residuals["theorem_I"] < 1e-9
            assert residuals["projection_pseudoinverse"] < 1e-9
            # symmetric, idempotent, complement orthogonal
            np.testing.assert_allclose(P @ P, P, atol=1e-12)
            np.testing.assert_allclose(P.T @ complement(P), 0.0, atol=1e-12)
            for key in checked:
                if residuals[key] is not None:
                    assert residuals[key] < 1e-8
                    checked[key] += 1
        # Theorem III's hypothesis R(A) = R(P) holds for P = A A⁺.
        A = random_matrix(rng, m, n, rank_A)
        residuals = theorem_residuals(A @ np.linalg.pinv(A), A)
        assert residuals["theorem_III"] is not None and residuals["theorem_III"] < 1e-8
        checked["theorem_III"] += 1
    assert checked["theorem_II"] > 10 and checked["theorem_III"] > 10


def test_theorem_II_fails_without_its_hypothesis():
    """A case where R(PA) ≠ R(P): (PA)(PA)⁺ ≠ P, so the check must say so."""
    P = np.diag([1.0, 1.0, 0.0])
    A = np.array([[1.0], [0.0], [0.0]])
    assert theorem_residuals(P, A)["theorem_II"] is None
    assert np.linalg.norm(P @ A @ np.linalg.pinv(P @ A) - P) > 0.5


def test_selection_validation():
    with pytest.raises(ValueError, match="symmetric"):
        validate_projection(np.array([[0.0, 1.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="idempotent"):
        validate_projection(np.diag([0.5, 1.0]))
    with pytest.raises(ValueError, match="dimensions"):
        validate_projection(np.eye(3), size=2)
    with pytest.raises(ValueError, match="NaN"):
        validate_projection(np.array([[np.nan, 0.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="0 or 1"):
        selection_matrix([0.5, 1.0])
    with pytest.raises(ValueError, match="orthonormal"):
        selection_matrix([0, 1], np.array([[1.0, 0.1], [0.0, 1.0]]))
    c, s = np.cos(0.4), np.sin(0.4)
    S = selection_matrix([0, 1], np.array([[c, -s], [s, c]]))
    np.testing.assert_allclose(S, np.outer([-s, c], [-s, c]), atol=1e-15)
    E = orthonormal_range(S)
    np.testing.assert_allclose(E @ E.T, S, atol=1e-15)


def test_conditions_met_by_pseudoinverse_and_violated_where_original_is_unstable():
    rng = np.random.default_rng(SEED + 4)
    violated_when_unstable = 0
    for theta1, theta2 in zip(rng.uniform(-np.pi, np.pi, 80), rng.uniform(np.radians(5), np.radians(175), 80)):
        J = ah.jacobian(theta1, theta2)
        stable = kinematic_stability_conditions(
            closed_loop_joint_mapping("selected_pseudoinverse", J, CASE2_SELECTION, UNDAMPED), J, CASE2_SELECTION)
        assert stable.satisfied
        assert stable.condition_II_gain == pytest.approx(1.0)   # a projection: norm one
        original = kinematic_stability_conditions(
            closed_loop_joint_mapping("zhang_paul", J, CASE2_SELECTION, UNDAMPED), J, CASE2_SELECTION)
        if np.max(ah.eigenvalues(theta1, theta2, CASE2_SELECTION, CASE2_KP, CASE2_KV).real) > 1e-9:
            assert not original.satisfied   # sufficiency: unstable ⇒ a condition fails
            violated_when_unstable += 1
    assert violated_when_unstable > 5


def test_null_space_term_breaks_condition_I_only_when_opposed():
    """Eq. 48: z_θ = θ_e keeps Condition I; z_θ = −θ_e violates it (redundant J)."""
    rng = np.random.default_rng(SEED + 5)
    J = rng.normal(size=(2, 3))
    S = np.diag([0.0, 1.0])
    G = closed_loop_joint_mapping("selected_pseudoinverse", J, S)
    assert kinematic_stability_conditions(G, J, S, null_space_gain=np.eye(3)).condition_I
    assert not kinematic_stability_conditions(G, J, S, null_space_gain=-np.eye(3)).condition_I
