"""Weighted generalized inverses: a pseudoinverse with a metric on each side.

The Euclidean (S J)⁺ of the paper minimizes ‖x‖² over the task rows and ‖θ‖²
over the joints.  For rows of mixed units ([ω; v]: rad/s and m/s) those
norms depend on the length unit and on the point the twist is referred to
(Duffy 1990, "The fallacy of modern hybrid control theory that is based on
'orthogonal complements' of twist and wrench spaces"): a Moore–Penrose inverse
is not unit consistent.  A metric on each side fixes that:

    A⁺_W = R_q⁻¹ (R_x A R_q⁻¹)⁺ R_x,   W_x = R_xᵀ R_x,  W_q = R_qᵀ R_q,

with R = Lᵀ from the Cholesky factor W = L Lᵀ.  This equals
W_q^{-1/2} (W_x^{1/2} A W_q^{-1/2})⁺ W_x^{1/2} with symmetric roots (the
weighted inverse is unique; any factor R with W = RᵀR gives it, and the
singular values of R_x A R_q⁻¹ do not depend on the factor, so neither does
a damped one).  X = A⁺_W is the matrix for which θ = X b minimizes
‖A θ − b‖_{W_x} (‖y‖²_W = yᵀ W y) and, among the minimizers, ‖θ‖_{W_q}; it
satisfies the weighted Penrose conditions

    A X A = A,  X A X = X,  (W_x A X)ᵀ = W_x A X,  (W_q X A)ᵀ = W_q X A.

Under a change of task coordinates b' = T b (T = diag(1, 1000, 1000) for
m → mm on [φ; x; y]; T = [[1, 0], [−[r]×, I]] for the origin moved by r),
A' = T A, and a metric that transforms as a metric, W_x' = T⁻ᵀ W_x T⁻¹, the
weighted matrix R_x' A' R_q⁻¹ is unchanged, so θ = A'⁺_W b' = A⁺_W b is too;
the Euclidean A⁺ is not (unless A has full row rank: then both solve A θ = b
exactly and only the joint metric matters).

``dynamically_consistent_inverse(J, M)`` is Khatib's (1987, Sec. VI, his
Eqs. 51–52: Λ = (J M⁻¹ Jᵀ)⁻¹, J̄ = M⁻¹ Jᵀ Λ; equation numbers as secondary
summaries give them) J̄ = J⁺ with W_q = M, the kinetic-energy metric of the
joints (unit consistent), for any task metric (J of full row rank).

Every inverse goes through ``pseudoinverse`` of the weighted matrix
B = R_x A R_q⁻¹ with its ``SingularityPolicy`` (rank threshold relative to
``scale``, default σ_max(B); damping λ, ε in units of B's singular values —
unit consistent themselves, since B is).  Float and AutoDiffXd: the Cholesky
factor is computed in the scalar type (AutoDiffXd arithmetic, exact
derivative), and B⁺ by the existing pseudoinverse with its exact derivative.
"""

from __future__ import annotations

import numpy as np

from hybrid_drake.blocks.pseudoinverse import UNDAMPED, inverse, pseudoinverse, values_of

SYMMETRY_TOLERANCE = 1e-9


def cholesky(W):
    """L, lower triangular with W = L Lᵀ, for a symmetric positive definite W
    (float: numpy; AutoDiffXd: the Cholesky–Banachiewicz loop in AutoDiffXd
    arithmetic).  Raises ValueError otherwise."""
    W = np.asarray(W)
    values = values_of(W)
    n = values.shape[0]
    if values.ndim != 2 or values.shape != (n, n):
        raise ValueError(f"a metric must be a square matrix, got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("a metric contains NaN or infinity")
    if not np.allclose(values, values.T, rtol=0.0, atol=SYMMETRY_TOLERANCE * max(1.0, float(np.max(np.abs(values))))):
        raise ValueError("a metric must be symmetric")
    try:
        L_values = np.linalg.cholesky(values)
    except np.linalg.LinAlgError:
        raise ValueError("a metric must be positive definite") from None
    if W.dtype != object:
        return L_values
    L = np.zeros((n, n), dtype=object)
    for i in range(n):
        for j in range(i + 1):
            s = W[i, j] - sum((L[i, k] * L[j, k] for k in range(j)), 0.0 * W[i, j])
            L[i, j] = np.sqrt(s) if i == j else s / L[j, j]
        for j in range(i + 1, n):
            L[i, j] = 0.0 * W[i, i]
    return L


def metric_factor(W) -> tuple[np.ndarray, np.ndarray]:
    """(R, R⁻¹) with W = Rᵀ R, R = Lᵀ upper triangular (see ``cholesky``)."""
    R = cholesky(W).T
    return R, inverse(R)


def weighted_pseudoinverse(A, W_task=None, W_joint=None, policy=UNDAMPED, scale: float | None = None):
    """A⁺_W = R_q⁻¹ (R_x A R_q⁻¹)⁺ R_x (see the module doc) for the task metric
    ``W_task`` = W_x (m x m) and the joint metric ``W_joint`` = W_q (n x n),
    symmetric positive definite; None is the identity (both None: the
    Euclidean A⁺).  ``policy`` and ``scale`` as in ``pseudoinverse`` (default
    ``UNDAMPED``; None: ``DEFAULT_POLICY``), acting on the weighted matrix.  Float or AutoDiffXd (A and the metrics may be
    either)."""
    A = np.asarray(A)
    if A.ndim != 2:
        raise ValueError(f"weighted_pseudoinverse needs a matrix, got shape {A.shape}")
    B = A
    if W_task is not None:
        R_x, _ = metric_factor(W_task)
        B = R_x @ B
    if W_joint is not None:
        _, R_q_inverse = metric_factor(W_joint)
        B = B @ R_q_inverse
    X = pseudoinverse(B, policy, scale)
    if W_joint is not None:
        X = R_q_inverse @ X
    if W_task is not None:
        X = X @ R_x
    return X


def dynamically_consistent_inverse(J, M, policy=UNDAMPED, scale: float | None = None):
    """J̄ = M⁻¹Jᵀ(J M⁻¹ Jᵀ)⁻¹ (Khatib 1987, Eq. 52): the M-weighted
    pseudoinverse L⁻ᵀ (J L⁻ᵀ)⁺, M = L Lᵀ.  At a rank-deficient J (or with
    damping) the policy acts on the singular values of J L⁻ᵀ, which are those
    of (J M⁻¹ Jᵀ)^{1/2}."""
    return weighted_pseudoinverse(J, None, M, policy, scale)
