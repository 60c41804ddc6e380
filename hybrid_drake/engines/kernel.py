"""The fused engine's numeric core, compiled by numba when it is installed.

``pip install .[fast]`` adds numba; then ``joint_law`` — the position
mapping, the null-space projector, the PD law and the force mapping of the
joint-PD schemes, from one factorisation of J — is compiled on first use
(``cache=True``: later processes load it from numba's cache).  Without
numba the same functions run as plain Python (slow: the engine then uses
numpy's SVD instead, ``hybrid_drake.engines.fused.JacobianFactorization``);
both give the block diagram's law (tests/test_engines.py).

The SVD is a one-sided (Hestenes) Jacobi SVD written for the kernel: for the
small matrices of a Jacobian (m ≤ 6 rows) it costs a few µs compiled,
against ~10–20 µs for a LAPACK call through numba, and it is accurate to
round-off relative to σ_max (small singular values included).  Set
``HYBRID_DRAKE_NUMBA=0`` to keep numba out even where it is installed.
"""

from __future__ import annotations

import math
import os

import numpy as np

try:
    if os.environ.get("HYBRID_DRAKE_NUMBA", "1") == "0":
        raise ImportError("numba disabled by HYBRID_DRAKE_NUMBA=0")
    import numba
except ImportError:          # the optional [fast] extra is not installed
    numba = None

COMPILED = numba is not None
"""Whether the kernel is compiled (numba importable and not disabled)."""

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


def svd(A):
    """(U, s, Vt), A = U diag(s) Vt, the thin SVD (k = min(m, n)), s descending."""
    m, n = A.shape
    if m >= n:
        U, s, V = _jacobi_tall(A)
        return U, s, V.T.copy()
    U_t, s, V_t = _jacobi_tall(A.T.copy())     # Aᵀ = U_t Σ V_tᵀ, so A = V_t Σ U_tᵀ
    return V_t, s, U_t.T.copy()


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


def _product(Vt, g, U):
    """V diag(g) Uᵀ (n x m) from the thin SVD's Vt (k x n), g (k), U (m x k)."""
    k, n = Vt.shape
    m = U.shape[0]
    P = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            total = 0.0
            for l in range(k):
                total += Vt[l, i] * g[l] * U[j, l]
            P[i, j] = total
    return P


def joint_law(J, metric_inverse, has_metric, E, S, S_perp, error, kp, kv, z_theta, use_z_theta, z_tau, use_z_tau,
              w, position_code, force_code, rcond, damping, threshold):
    """(a, τ_rest): the joint-PD law's output a = Kp θ_es + Kv θ̇_es (with
    Figure 3's N z_θ added to [θ_es; θ̇_es]) and the rest of the torque, the
    force mapping's Jᵀ w or (S⊥J)ᵀ w plus N z_τ (N·m).  ``error``: the
    position path's stacked error after S where it comes first (task) or
    [θ_e; θ̇_e] (joint); B = J R⁻¹ factorised once (R⁻¹ = ``metric_inverse``
    when ``has_metric``), the policy (rcond, damping λ, threshold ε) as
    ``SingularityPolicy``'s."""
    m, n = J.shape
    B = _mm(J, metric_inverse) if has_metric else J.copy()
    U, s, Vt = svd(B)
    scale = s[0] if s.shape[0] > 0 else 0.0
    if position_code == SELECTED_PSEUDOINVERSE:
        r = E.shape[1]
        G = np.zeros((n, m))
        if r > 0:
            C = _mm(E.T, U)                    # EᵀB = (EᵀUΣ) Vᵀ
            for j in range(C.shape[1]):
                for i in range(r):
                    C[i, j] *= s[j]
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


def rotation_matrix(r):
    """exp([r]×), Rodrigues' formula in ``hybrid_drake.blocks.orientation``'s
    float form (the same operations, the same round-off)."""
    x, y, z = r[0], r[1], r[2]
    theta2 = x * x + y * y + z * z
    if theta2 < 1e-8:
        a, b = 1 - theta2 / 6, 0.5
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1 - math.cos(theta)) / theta2
    xx, yy, zz, xy, xz, yz = b * x * x, b * y * y, b * z * z, b * x * y, b * x * z, b * y * z
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1 - yy - zz, xy - a * z, xz + a * y
    R[1, 0], R[1, 1], R[1, 2] = xy + a * z, 1 - xx - zz, yz - a * x
    R[2, 0], R[2, 1], R[2, 2] = xz - a * y, yz + a * x, 1 - xx - yy
    return R


def rotation_vector(R):
    """log(R) as θ a, θ ∈ [0, π] (``hybrid_drake.blocks.orientation``'s float form)."""
    v0, v1, v2 = 0.5 * (R[2, 1] - R[1, 2]), 0.5 * (R[0, 2] - R[2, 0]), 0.5 * (R[1, 0] - R[0, 1])
    cosine = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1)
    s2 = v0 * v0 + v1 * v1 + v2 * v2
    out = np.empty(3)
    if cosine > 0:
        f = 1 + s2 / 6 if s2 < 1e-8 else math.asin(math.sqrt(s2)) / math.sqrt(s2)
    elif s2 < 1e-24:                            # θ = π: the axis from R + I = 2 a aᵀ
        k = 0
        for i in range(1, 3):
            if R[i, i] > R[k, k]:
                k = i
        scale = math.pi / math.sqrt(2 * (R[k, k] + 1))
        for i in range(3):
            out[i] = scale * (R[i, k] + (1.0 if i == k else 0.0))
        return out
    else:
        sq = math.sqrt(s2)
        f = math.atan2(sq, cosine) / sq
    out[0], out[1], out[2] = f * v0, f * v1, f * v2
    return out


def task_error(reference, task_state, R_WE, axes, rotational):
    """[x_e; ẋ_e] = desired − measured, the rotational rows of x_e the
    rotation vector of R_d R_WEᵀ (``hybrid_drake.blocks.junctions.pose_error``);
    ``rotational``: whether any task row is rotational."""
    error = reference - task_state
    if rotational:
        m = axes.shape[0]
        count = 0
        for i in range(m):
            if axes[i] < 3:
                count += 1
        R = R_WE.reshape(3, 3)
        r_d = np.zeros(3) if count == 3 else rotation_vector(R)
        for i in range(m):
            if axes[i] < 3:
                r_d[axes[i]] = reference[i]
        e = rotation_vector(_mm(rotation_matrix(r_d), R.T))
        for i in range(m):
            if axes[i] < 3:
                error[i] = e[axes[i]]
    return error


def force_command(u, integral, mode, W_u, W_xi, W_lost, E, kd, C_desired, C_velocity, speed):
    """w of ``hybrid_drake.blocks.control_laws``: ``force_command`` in
    contact or before it (W_u u + W_ξ ξ), only the damping once lost
    (W_lost u), ``reapproach_command`` while re-approaching (modes 2, 3)."""
    if mode == 3:
        desired = _mv(C_desired, u)
        norm = math.sqrt(np.sum(desired * desired))
        d = desired / norm if norm > 0 else 0.0 * desired
        return _mv(E, kd * (speed * d + _mv(C_velocity, u)))
    if mode == 2:
        return _mv(W_lost, u)
    return _mv(W_u, u) + _mv(W_xi, integral)


def law_input(task_state, f_d, f, S_perp, rotation, moving, force_select_first):
    """The force law's input u = [f_d; f_d − f; −ẋ] (``ForceErrorJunction``),
    after S⊥ where the force path selects first, in the constraint frame's
    axes (Rᵀ u) for a moving frame (``ForceControlLaw.law_input``)."""
    m = S_perp.shape[0]
    u = np.empty(3 * m)
    for i in range(m):
        u[i] = f_d[i]
        u[m + i] = f_d[i] - f[i]
        u[2 * m + i] = -task_state[m + i]
    if force_select_first:
        for k in range(3):
            u[k * m:(k + 1) * m] = _mv(S_perp, u[k * m:(k + 1) * m])
    if moving:
        for k in range(3):
            u[k * m:(k + 1) * m] = _mv(rotation.T, u[k * m:(k + 1) * m])
    return u


def force_law_step(u, integral, mode, without, C_contact, C_error, bound, h, fraction, loss_time,
                   reapproach_time):
    """(ξ, mode, time without contact) after one period:
    ``hybrid_drake.blocks.control_laws.force_law_step`` (and its
    ``in_contact``), the same operations."""
    if fraction <= 0.0:
        xi = integral + h * _mv(C_error, u)
        return np.minimum(np.maximum(xi, -bound), bound), 1, 0.0
    forces = _mv(C_contact, u)
    r = forces.shape[0] // 2
    measured, desired = forces[:r], forces[r:]
    desired2 = np.sum(desired * desired)
    if desired2 == 0.0:
        touching = np.sum(measured * measured) > 0.0
    else:
        along = np.sum(measured * desired)
        touching = along > 0.0 and along >= fraction * desired2
    without = 0.0 if touching else without + h
    if touching:
        mode = 1
    elif (mode == 1 or mode == 3) and without >= loss_time - 1e-12:
        mode = 2 if without >= loss_time + reapproach_time - 1e-12 else 3
    xi = integral.copy()
    if touching:
        xi = integral + h * _mv(C_error, u)
    elif mode == 2 or mode == 3:
        xi = 0.0 * integral
    return np.minimum(np.maximum(xi, -bound), bound), mode, without


def joint_tick(J, task_state, R_WE, reference, state, f_d, f, z_theta, use_z_theta, z_tau, use_z_tau,
               integral, mode, rotation, moving, S, S_perp, E, axes, rotational, joint_reference,
               select_first, force_select_first, W_u, W_xi, W_lost, E_law, kd, C_desired, C_velocity, speed,
               metric_inverse, has_metric, kp, kv, position_code, force_code, rcond, damping, threshold):
    """(a, τ_rest, u) of one tick of a joint-PD scheme: the position error,
    S where it comes first, the force law's input u = [f_d; f_d − f; −ẋ]
    (after S⊥ where the row selects first; in the constraint frame's axes
    for a moving frame: Rᵀ u) and its command w (rotated back), then
    ``joint_law``; u for the force law's discrete update."""
    m = S.shape[0]
    if joint_reference:
        error = reference - state
    else:
        error = task_error(reference, task_state, R_WE, axes, rotational)
        if select_first:
            error[:m] = _mv(S, error[:m])
            error[m:] = _mv(S, error[m:])
    u = law_input(task_state, f_d, f, S_perp, rotation, moving, force_select_first)
    w = force_command(u, integral, mode, W_u, W_xi, W_lost, E_law, kd, C_desired, C_velocity, speed)
    if moving:
        w = _mv(rotation, w)
    a, rest = joint_law(J, metric_inverse, has_metric, E, S, S_perp, error, kp, kv, z_theta, use_z_theta,
                        z_tau, use_z_tau, w, position_code, force_code, rcond, damping, threshold)
    return a, rest, u



def joint_tick_step(J, task_state, R_WE, reference, state, f_d, f, z_theta, use_z_theta, z_tau, use_z_tau,
                    integral, mode, rotation, moving, S, S_perp, E, axes, rotational, joint_reference,
                    select_first, force_select_first, W_u, W_xi, W_lost, E_law, kd, C_desired, C_velocity, speed,
                    metric_inverse, has_metric, kp, kv, position_code, force_code, rcond, damping, threshold,
                    without, C_contact, C_error, bound, h, fraction, loss_time, reapproach_time):
    """(a, τ_rest, ξ⁺, mode⁺, time without contact⁺): ``joint_tick`` and
    the force law's ``force_law_step`` from its u, in one call (the fused
    engine's tick with its law state held outside)."""
    a, rest, u = joint_tick(J, task_state, R_WE, reference, state, f_d, f, z_theta, use_z_theta, z_tau, use_z_tau,
                            integral, mode, rotation, moving, S, S_perp, E, axes, rotational, joint_reference,
                            select_first, force_select_first, W_u, W_xi, W_lost, E_law, kd, C_desired, C_velocity,
                            speed, metric_inverse, has_metric, kp, kv, position_code, force_code, rcond, damping,
                            threshold)
    xi, mode_next, without_next = force_law_step(u, integral, mode, without, C_contact, C_error, bound, h, fraction,
                                                 loss_time, reapproach_time)
    return a, rest, xi, mode_next, without_next


if COMPILED:
    _jit = numba.njit(cache=True)
    _jacobi_tall = _jit(_jacobi_tall)
    svd = _jit(svd)
    singular_gains = _jit(singular_gains)
    _mm = _jit(_mm)
    _mv = _jit(_mv)
    _product = _jit(_product)
    joint_law = _jit(joint_law)
    rotation_matrix = _jit(rotation_matrix)
    rotation_vector = _jit(rotation_vector)
    task_error = _jit(task_error)
    force_command = _jit(force_command)
    law_input = _jit(law_input)
    force_law_step = _jit(force_law_step)
    joint_tick = _jit(joint_tick)
    joint_tick_step = _jit(joint_tick_step)
