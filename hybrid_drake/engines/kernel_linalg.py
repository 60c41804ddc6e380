"""The fused engine kernel's linear algebra (``hybrid_drake.engines.kernel``
runs these functions compiled by numba or as plain Python, ``kernel.variant``):
the one-sided Jacobi SVD written for the kernel (``jacobi_svd``), the
products written as loops for numba (``_mm``, ``_mv``, ``_dot``,
``_product``), the pseudoinverse's singular gains, the joint-PD law from
one factorisation of B = J R⁻¹ (``joint_law``) and joint-torque sensing's
P = (Jᵀ)⁺ (``joint_torque_projection``).

Each function calls the others by name; ``svd`` is ``jacobi_svd`` here and
in the compiled variant, numpy's LAPACK SVD in the plain-Python one
(``kernel._NUMPY``).
"""

from __future__ import annotations

import math

import numpy as np

# Position mappings and force mappings the kernel knows, by code.
JACOBIAN_INVERSE, ZHANG_PAUL, SELECTED_PSEUDOINVERSE = 0, 1, 2
POSITION_CODES = {"jacobian_inverse": JACOBIAN_INVERSE, "zhang_paul": ZHANG_PAUL,
                  "selected_pseudoinverse": SELECTED_PSEUDOINVERSE}
NO_FORCE_MAPPING, JACOBIAN_TRANSPOSE, FORCE = 0, 1, 2
FORCE_CODES = {None: NO_FORCE_MAPPING, "jacobian_transpose": JACOBIAN_TRANSPOSE, "force": FORCE}

_SWEEPS = 60


def _jacobi_tall(A):
    """(U, s, V) of a tall or square A (m ≥ n) by one-sided Jacobi rotations
    of its columns: A V = U diag(s), s descending; U's columns of zero
    singular values are zero."""
    m, n = A.shape
    W = A.copy()
    V = np.eye(n)
    tolerance = m * 2.220446049250313e-16      # columns orthogonal to round-off (LAPACK's criterion)
    for _ in range(_SWEEPS):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for i in range(m):
                    alpha += W[i, p] * W[i, p]
                    beta += W[i, q] * W[i, q]
                    gamma += W[i, p] * W[i, q]
                if gamma == 0.0 or abs(gamma) <= tolerance * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(m):
                    wp, wq = W[i, p], W[i, q]
                    W[i, p] = c * wp - s * wq
                    W[i, q] = s * wp + c * wq
                for i in range(n):
                    vp, vq = V[i, p], V[i, q]
                    V[i, p] = c * vp - s * vq
                    V[i, q] = s * vp + c * vq
        if not rotated:
            break
    sigma = np.zeros(n)
    for j in range(n):
        total = 0.0
        for i in range(m):
            total += W[i, j] * W[i, j]
        sigma[j] = math.sqrt(total)
    order = np.argsort(-sigma)
    U = np.zeros((m, n))
    Vs = np.zeros((n, n))
    s = np.zeros(n)
    for k in range(n):
        j = order[k]
        s[k] = sigma[j]
        for i in range(n):
            Vs[i, k] = V[i, j]
        if sigma[j] > 0.0:
            for i in range(m):
                U[i, k] = W[i, j] / sigma[j]
    return U, s, Vs


def jacobi_svd(A):
    """(U, s, Vt), A = U diag(s) Vt, the thin SVD (k = min(m, n)), s
    descending (the kernel's ``svd`` where it is compiled)."""
    m, n = A.shape
    if m >= n:
        U, s, V = _jacobi_tall(A)
        return U, s, V.T.copy()
    U_t, s, V_t = _jacobi_tall(A.T.copy())     # Aᵀ = U_t Σ V_tᵀ, so A = V_t Σ U_tᵀ
    return V_t, s, U_t.T.copy()


svd = jacobi_svd
"""The SVD the functions call (the plain-Python variant's is numpy's)."""



def singular_gains(s, rcond, damping, threshold, scale, damped):
    """g(σ) of ``hybrid_drake.blocks.pseudoinverse.singular_gains`` (its
    ``damping_squared`` at σ_min = s[-1]); ``damped`` False: no damping."""
    k = s.shape[0]
    lam2 = 0.0
    if damped and damping > 0.0 and k > 0:
        sigma_min = s[k - 1]
        if threshold == 0.0:
            lam2 = damping * damping
        elif sigma_min < threshold:
            lam2 = damping * damping * (1.0 - (sigma_min / threshold) ** 2)
    g = np.zeros(k)
    limit = rcond * scale
    for i in range(k):
        if s[i] > limit:
            g[i] = s[i] / (s[i] * s[i] + lam2)
    return g


def _mm(A, B):
    """A @ B by loops (numba's own matmul needs scipy's BLAS)."""
    m, k = A.shape
    n = B.shape[1]
    C = np.zeros((m, n))
    for i in range(m):
        for j in range(n):
            total = 0.0
            for l in range(k):
                total += A[i, l] * B[l, j]
            C[i, j] = total
    return C


def _mv(A, x):
    """A @ x by loops."""
    m, k = A.shape
    y = np.zeros(m)
    for i in range(m):
        total = 0.0
        for l in range(k):
            total += A[i, l] * x[l]
        y[i] = total
    return y


def _dot(a, b):
    """a · b by a loop."""
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * b[i]
    return total


def _product(Vt, g, U):
    """V diag(g) Uᵀ (n x m) from the thin SVD's Vt (k x n), g (k), U (m x k):
    (Vᵀ scaled by g) Uᵀ, each term (V_il g_l) U_jl as ``_mm`` sums it."""
    return _mm(Vt.T * g, U.T)


def factorised(J, metric_inverse, has_metric):
    """(U, s, Vt): the SVD of B = J R⁻¹ (R⁻¹ = ``metric_inverse`` when
    ``has_metric``, else B = J), the one factorisation ``joint_law`` uses."""
    B = _mm(J, metric_inverse) if has_metric else J.copy()
    return svd(B)


def joint_law(J, metric_inverse, has_metric, E, S, S_perp, error, kp, kv, z_theta, use_z_theta, z_tau, use_z_tau,
              w, position_code, force_code, rcond, damping, threshold, U, s, Vt):
    """(a, τ_rest): the joint-PD law's output a = Kp θ_es + Kv θ̇_es (with
    Figure 3's N z_θ added to [θ_es; θ̇_es]) and the rest of the torque, the
    force mapping's Jᵀ w or (S⊥J)ᵀ w plus N z_τ (N·m).  ``error``: the
    position path's stacked error after S where it comes first (task) or
    [θ_e; θ̇_e] (joint); B = J R⁻¹ factorised once (R⁻¹ = ``metric_inverse``
    when ``has_metric``), the policy (rcond, damping λ, threshold ε) as
    ``SingularityPolicy``'s; (U, s, Vt) B's SVD (``factorised``)."""
    m, n = J.shape
    scale = s[0] if s.shape[0] > 0 else 0.0
    if position_code == SELECTED_PSEUDOINVERSE:
        r = E.shape[1]
        G = np.zeros((n, m))
        if r > 0:
            C = _mm(E.T, U) * s                # EᵀB = (EᵀUΣ) Vᵀ
            U2, s2, W2t = svd(C)
            g2 = singular_gains(s2, rcond, damping, threshold, scale, True)
            X = _product(_mm(W2t, Vt), g2, U2)     # (EᵀB)⁺ = (V W2) g2 U2ᵀ
            if has_metric:
                X = _mm(metric_inverse, X)
            G = _mm(X, E.T)
    else:
        g = singular_gains(s, rcond, damping, threshold, scale, True)
        G = _product(Vt, g, U)
        if has_metric:
            G = _mm(metric_inverse, G)
        if position_code == ZHANG_PAUL:
            G = _mm(G, _mm(S, J))
    k = G.shape[1]
    selected = np.empty(2 * n)
    selected[:n] = _mv(G, error[:k])
    selected[n:] = _mv(G, error[k:])
    rest = np.zeros(n)
    if use_z_theta or use_z_tau:
        g0 = singular_gains(s, rcond, damping, threshold, scale, False)
        X0 = _product(Vt, g0, U)
        if has_metric:
            X0 = _mm(metric_inverse, X0)
        N = np.eye(n) - _mm(X0, J)
        if use_z_theta:
            selected[:n] += _mv(N, z_theta[:n])
            selected[n:] += _mv(N, z_theta[n:])
        if use_z_tau:
            rest += _mv(N, z_tau)
    a = _mv(kp, selected[:n]) + _mv(kv, selected[n:])
    if force_code == JACOBIAN_TRANSPOSE:
        rest += _mv(J.T, w)
    elif force_code == FORCE:
        rest += _mv(_mm(S_perp, J).T, w)
    return a, rest


def joint_torque_projection(U, s, Vt, rcond):
    """P = (Jᵀ)⁺ (m x n), the Moore–Penrose pseudoinverse (rank threshold
    ``rcond`` σ_max, undamped): joint-torque sensing's f = −P τ_c
    (``hybrid_drake.blocks.sensing.joint_torque_wrench``), from the SVD
    J = U Σ Vᵀ (``svd(J)``; ``joint_law``'s own where B = J) as U Σ⁺ Vᵀ."""
    scale = s[0] if s.shape[0] > 0 else 0.0
    g = singular_gains(s, rcond, 0.0, 0.0, scale, False)
    return _product(Vt, g, U).T.copy()


def full_rank_projection(J):
    """P = (Jᵀ)⁺ = (J Jᵀ)⁻¹ J (m x n, m ≤ n) for a J of full row rank,
    from the Cholesky factor of J Jᵀ: the pseudoinverse where no singular
    value falls under the rank threshold (``packed_tick`` checks it from
    the joint law's own SVD, ``metric_condition``)."""
    m, n = J.shape
    A = np.empty((m, m))
    for i in range(m):
        for j in range(i + 1):
            total = 0.0
            for l in range(n):
                total += J[i, l] * J[j, l]
            A[i, j] = total
    L = np.zeros((m, m))
    for j in range(m):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, m):
            total = A[i, j]
            for k in range(j):
                total -= L[i, k] * L[j, k]
            L[i, j] = total / L[j, j]
    P = np.empty((m, n))
    y = np.empty(m)
    for c in range(n):                           # L Lᵀ p = J[:, c]
        for i in range(m):
            total = J[i, c]
            for k in range(i):
                total -= L[i, k] * y[k]
            y[i] = total / L[i, i]
        for i in range(m - 1, -1, -1):
            total = y[i]
            for k in range(i + 1, m):
                total -= L[k, i] * P[k, c]
            P[i, c] = total / L[i, i]
    return P


def metric_condition(s, ratio, rcond):
    """Whether J = B R (B = J R⁻¹ with singular values ``s``, descending;
    ``ratio`` = σ_min(R) / σ_max(R)) keeps every singular value above
    ``rcond`` σ_max: σ_min(J) ≥ σ_min(B) σ_min(R) and σ_max(J) ≤
    σ_max(B) σ_max(R), so σ_min(B) ratio > rcond σ_max(B) suffices, and
    then (Jᵀ)⁺ = (J Jᵀ)⁻¹ J (``full_rank_projection``)."""
    k = s.shape[0]
    return k > 0 and s[k - 1] * ratio > rcond * s[0]

