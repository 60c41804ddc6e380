"""The pseudoinverse of hybrid control, one policy for every mapping.

Every mapping that inverts a Jacobian — J⁻¹ (Eq. 4), J⁻¹SJ (Eq. 8), (SJ)⁺
(Eq. 33), the null-space projector I − J⁺J (Eqs. 35, 36), the projector
P = (SJ)⁺SJ of Conditions I and II (Eq. 45) and of the monitor, the
operational-space Λ = (J M⁻¹ Jᵀ)⁻¹ — goes through
``pseudoinverse(A, policy, scale)``.  With A = U diag(σ) Vᵀ:

    A⁺ = V diag(g(σ)) Uᵀ,   g(σ) = σ / (σ² + λ²)  if σ > rcond·scale,  else 0.

* **One scale.**  ``scale`` is σ_max of the whole task Jacobian in the joint
  metric of the inverse — σ_max(J) for every kinematic mapping and condition
  (A = J, or A = EᵀJ with S = EEᵀ), σ_max(J M^{-1/2}) for Λ (A = J M^{-1/2};
  with a joint metric W = RᵀR, σ_max(J R⁻¹)) — never σ_max of the rows that S
  selects.  Why: it is a property of the arm at this configuration, so the
  same threshold decides whether a direction is lost for J⁺, for (SJ)⁺ and
  for the conditions that judge them, and a single selected row is truncated
  when the arm is near a singularity, not only when that row vanishes
  (σ_max(SJ) of one row is the row's own norm: a relative threshold on it
  never truncates).  It must be σ_max in the inverse's own metric because
  ``rcond`` is relative: the threshold rcond·scale must carry the units of
  A's singular values (J M^{-1/2}'s are J's divided by √kg·m).
* **Rank threshold** ``rcond`` (dimensionless): singular values below
  rcond·scale are treated as zero.  Without damping A⁺ is then bounded by
  1/(rcond·scale) however close the arm is to a singularity (it still jumps
  to zero there).
* **Damped least squares** ``damping`` = λ: g(σ) = σ/(σ² + λ²) is continuous
  through σ = 0 and bounded by 1/(2λ).  With ``damping_threshold`` = ε > 0
  the damping grows only near the singularity: λ² = λ_max²(1 − (σ_min/ε)²)
  while σ_min(A) < ε, else 0, so away from it A⁺ is the exact Moore–Penrose
  pseudoinverse (σ_min of the matrix inverted: EᵀJ for (SJ)⁺).
* **Units of λ and ε**: those of A's singular values.  For translational
  task rows (x, y, z) J is in m/rad and so are λ and ε.  For rotational rows
  (rx, ry, rz) J is in rad/rad = 1, and a task of mixed [ω; v] rows has
  singular values that mix both: λ and ε (the same numbers for every row)
  then read 1 rad of tool rotation as 1 m of travel — a characteristic
  length of 1 m, implicit; the rows are not rescaled.  For a tool whose
  length scale L differs much from 1 m, scale λ and ε by L if the rotational
  rows are to be damped as much as the translational ones.  For Λ
  (``OperationalSpaceOptions.inertia_damping``) they are in 1/√kg for
  translational rows.
* **Float**: from the SVD (one row: aᵀ g(‖a‖)/‖a‖, exact; a square 2×2 with no
  damping active: its adjugate), never from normal equations, so it is as
  accurate as the SVD (the condition number is not squared).
* **AutoDiffXd**: the value as in float, and the exact derivative of the map
  A ↦ V g(Σ) Uᵀ (rotation of the singular subspaces included, the damping's
  dependence on σ_min too), computed from the SVD on value and gradient
  arrays; valid wherever the set of retained singular values does not change.

**None means the default policy, everywhere** (``as_policy(None)`` is
``DEFAULT_POLICY``: every block, mapping, condition and analysis that takes a
``policy``, and ``pseudoinverse(A, None)``).  A function's own default is
spelled out in its signature: the controller's mappings default to
``DEFAULT_POLICY``; the plain linear algebra (``pseudoinverse(A)``, the
weighted inverses) to ``UNDAMPED``, the Moore–Penrose pseudoinverse with the
default rank threshold.  A number r given as a policy is a rank threshold
without damping, as ``numpy.linalg.pinv(rcond=r)``.

The default policy, ``DEFAULT_POLICY``, is the rank threshold 1e-6 and damping
that grows only near the singularity (λ_max = 0.05, ε = 0.1 m/rad; chosen on
the stretch task, where it keeps the stable scheme bounded through the
stretched singularity): away from singular configurations every mapping is
the exact pseudoinverse of the paper.  Where it acts (σ_min < ε: for J of
An & Hollerbach's two-link arm, |θ2| < 28.5°), the analysed law is not the paper's
undamped one; the analyses report where (``damping_at``; ``damping_active``
and ``damping_lambda`` in their JSON).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pydrake.math
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

DEFAULT_RCOND = 1e-6
DEFAULT_DAMPING = 0.05
DEFAULT_DAMPING_THRESHOLD = 0.1


@dataclass(frozen=True)
class SingularityPolicy:
    """How every mapping inverts a Jacobian near singular configurations
    (see the module doc).  ``rcond`` ≥ 0, dimensionless, relative to σ_max of
    the whole Jacobian (J; J M^{-1/2} for Λ); ``damping`` λ ≥ 0 and
    ``damping_threshold`` ε ≥ 0 in units of the singular values of the
    matrix inverted (m/rad for translational rows; mixed [ω; v] rows count
    1 rad as 1 m) (ε = 0: constant damping λ)."""

    rcond: float = DEFAULT_RCOND
    damping: float = DEFAULT_DAMPING
    damping_threshold: float = DEFAULT_DAMPING_THRESHOLD

    def __post_init__(self):
        for name in ("rcond", "damping", "damping_threshold"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name.replace('_', ' ')} must be a finite number >= 0, got {value!r}")
        if self.rcond >= 1:
            raise ValueError(f"rcond must be < 1, got {self.rcond}")

    def replace(self, **changes) -> "SingularityPolicy":
        """This policy with the fields given changed; a field given as None
        is not changed (an option not given), never a policy's None."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})

    @property
    def undamped(self) -> "SingularityPolicy":
        """The same threshold without damping (for the null-space projector,
        which must stay a projector)."""
        return dataclasses.replace(self, damping=0.0, damping_threshold=0.0)

    def damping_squared(self, sigma_min: float) -> tuple[float, float]:
        """λ² at the smallest singular value σ_min, and dλ²/dσ_min."""
        lam2 = self.damping ** 2
        if lam2 == 0.0:
            return 0.0, 0.0
        eps = self.damping_threshold
        if eps == 0.0:
            return lam2, 0.0
        if sigma_min >= eps:
            return 0.0, 0.0
        return lam2 * (1.0 - (sigma_min / eps) ** 2), -2.0 * lam2 * sigma_min / eps ** 2

    def damping_at(self, A) -> float:
        """λ this policy applies when inverting A (float or AutoDiffXd; its
        values): √λ²(σ_min(A)), 0 where damping is not active (σ_min ≥ ε, or
        no damping)."""
        if self.damping == 0.0:
            return 0.0
        values = values_of(A)
        if values.size == 0:
            return 0.0
        s = np.linalg.svd(np.atleast_2d(values), compute_uv=False)
        return math.sqrt(self.damping_squared(float(s[-1]))[0])


UNDAMPED = SingularityPolicy(damping=0.0, damping_threshold=0.0)
DEFAULT_POLICY = SingularityPolicy()


def as_policy(policy) -> SingularityPolicy:
    """``policy`` itself; ``DEFAULT_POLICY`` for None (the one meaning of
    None, see the module doc); a number: that rcond without damping."""
    if policy is None:
        return DEFAULT_POLICY
    if isinstance(policy, SingularityPolicy):
        return policy
    return SingularityPolicy(rcond=float(policy), damping=0.0, damping_threshold=0.0)


def values_of(A) -> np.ndarray:
    """The float values of a float or AutoDiffXd array."""
    A = np.asarray(A)
    if A.dtype == np.float64:
        return A
    if A.dtype != object:
        return A.astype(float)
    return np.asarray(ExtractValue(A), dtype=float).reshape(A.shape)


def _value_and_gradient(A: np.ndarray):
    """(value (m, n), derivative (m, n, k) or None) of a 2-D float or AutoDiffXd array."""
    if A.dtype != object:
        return A, None
    gradient = ExtractGradient(A)
    m, n = A.shape
    return values_of(A), gradient.reshape(n, m, -1).transpose(1, 0, 2)


def product(A, B):
    """A B for 2-D float or AutoDiffXd arrays, the AutoDiffXd case by the
    product rule on the values and the stacked derivatives,
    d(AB) = dA B + A dB, in float numpy (one conversion each way instead of
    one AutoDiffXd operation per scalar product: ~7× faster on 6 x 7 by 7 x 7
    with 30 derivatives).  Float in, float out."""
    A, B = np.asarray(A), np.asarray(B)
    if A.dtype != object and B.dtype != object:
        return A @ B
    (a, da), (b, db) = _value_and_gradient(A), _value_and_gradient(B)
    terms = [np.einsum("ijk,jl->ilk", da, b)] if da is not None else []
    if db is not None:
        terms.append(np.einsum("ij,jlk->ilk", a, db))
    if len(terms) == 2 and terms[0].shape[2] != terms[1].shape[2]:      # one side without derivatives
        terms = [t for t in terms if t.shape[2]]
    derivative = sum(terms[1:], terms[0])
    value = a @ b
    return InitializeAutoDiff(value, derivative.transpose(1, 0, 2).reshape(value.size, -1))


def identity_minus(X):
    """I − X for a square float or AutoDiffXd array (its derivatives negated)."""
    X = np.asarray(X)
    if X.dtype != object:
        return np.eye(X.shape[0]) - X
    value, derivative = _value_and_gradient(X)
    return InitializeAutoDiff(np.eye(X.shape[0]) - value, -derivative.transpose(1, 0, 2).reshape(value.size, -1))


def inverse(A):
    """A⁻¹ for float (numpy) or AutoDiffXd (``pydrake.math.inv``) arrays."""
    A = np.asarray(A)
    if A.dtype != object:
        return np.linalg.inv(A)
    return pydrake.math.inv(A)


def largest_singular_value(A) -> float:
    """σ_max of a float array (closed form for one or two rows)."""
    if A.dtype == object:
        A = values_of(A)
    m = A.shape[0]
    if m == 1:
        row = A[0]
        return math.sqrt(float(row @ row))
    if m == 2 and A.shape[1] == 2:
        (p, q), (r, s) = A.tolist()
        a, b, c = p * p + q * q, p * r + q * s, r * r + s * s
        return math.sqrt(0.5 * (a + c) + math.hypot(0.5 * (a - c), b))
    if m == 2:
        r0, r1 = A[0], A[1]
        a, b, c = float(r0 @ r0), float(r0 @ r1), float(r1 @ r1)
        return math.sqrt(0.5 * (a + c) + math.hypot(0.5 * (a - c), b))
    return float(np.linalg.svd(A, compute_uv=False)[0])


def _gain(sigma: float, policy: "SingularityPolicy", scale: float) -> float:
    """g(σ) of a matrix whose only singular value is σ."""
    if not sigma > policy.rcond * scale:
        return 0.0
    lam2 = policy.damping_squared(sigma)[0]
    return sigma / (sigma * sigma + lam2)


def singular_gains(s: np.ndarray, policy: SingularityPolicy, scale: float):
    """g(σ) for the singular values s (descending), the retained mask, λ² and
    dλ²/dσ_min."""
    retained = s > policy.rcond * scale
    sigma_min = float(s[-1]) if s.size else 0.0
    lam2, dlam2 = policy.damping_squared(sigma_min)
    denominator = s * s + lam2
    g = np.where(retained, s / np.where(denominator > 0, denominator, 1.0), 0.0)
    return g, retained, lam2, dlam2


def _pseudoinverse_values(A: np.ndarray, policy: SingularityPolicy, scale: float) -> np.ndarray:
    m, n = A.shape
    if m == 1:                                  # one row: σ = ‖a‖, A⁺ = aᵀ g(σ)/σ
        sigma = math.sqrt(float(A[0] @ A[0]))
        g = _gain(sigma, policy, scale)
        return A.T * (g / sigma) if g != 0.0 else np.zeros((n, 1))
    if m == n == 2 and policy.damping == 0.0:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        smax = largest_singular_value(A)
        if smax > 0 and abs(det) / smax > policy.rcond * scale:   # σ_min = |det|/σ_max retained
            return np.array([[A[1, 1], -A[0, 1]], [-A[1, 0], A[0, 0]]]) / det
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    g = singular_gains(s, policy, scale)[0]
    return (Vt.T * g) @ U.T


def _one_row_autodiff(A: np.ndarray, policy: SingularityPolicy, scale: float) -> np.ndarray:
    """A single row a: a⁺ = aᵀ g(σ)/σ = aᵀ/(σ² + λ²(σ)), σ² = a·aᵀ, in
    AutoDiffXd arithmetic (exact derivative, the damping's included)."""
    s2 = (A @ A.T)[0, 0]
    sigma = float(np.sqrt(s2.value()))
    if not sigma > policy.rcond * scale:
        return A.T * 0.0
    lam2 = policy.damping ** 2
    if lam2 and policy.damping_threshold:
        eps2 = policy.damping_threshold ** 2
        lam2 = lam2 * (1.0 - s2 / eps2) if sigma < policy.damping_threshold else 0.0
    return A.T * (1.0 / (s2 + lam2))


def _pseudoinverse_autodiff(A: np.ndarray, policy: SingularityPolicy, scale: float) -> np.ndarray:
    """Value and exact derivative of A ↦ V g(Σ) Uᵀ (see the module doc)."""
    m, n = A.shape
    if m == 1:
        return _one_row_autodiff(A, policy, scale)
    value = values_of(A)
    gradient = ExtractGradient(A)                               # (m·n, k), column-major
    k = gradient.shape[1]
    result_value = _pseudoinverse_values(value, policy, scale)
    if k == 0:
        return InitializeAutoDiff(result_value, np.zeros((n * m, 0)))
    dA = gradient.reshape(n, m, k).transpose(1, 0, 2)           # dA[a, b, :]
    U, s, Vt = np.linalg.svd(value, full_matrices=True)
    V = Vt.T
    p = min(m, n)
    g, retained, lam2, dlam2 = singular_gains(s, policy, scale)
    P = np.einsum("ai,abk,bj->ijk", U, dA, V)                   # Uᵀ dA V, (m, n, k)
    C = np.zeros((n, m, k))
    h = np.where(retained, 1.0 / np.where(s * s + lam2 > 0, s * s + lam2, 1.0), 0.0)
    Ppp, PppT = P[:p, :p], P[:p, :p].transpose(1, 0, 2)
    both = np.outer(retained, retained)
    alpha = np.where(both, -np.outer(s * h, s * h), 0.0)
    beta = np.where(both, lam2 * np.outer(h, h), 0.0)
    one = np.logical_xor.outer(retained, retained)              # exactly one of i, j retained
    if one.any():
        gi, gj = np.meshgrid(g, g, indexing="ij")
        si, sj = np.meshgrid(s, s, indexing="ij")
        gk = np.where(retained[:, None], gi, gj)                # the retained one's g
        sk = np.where(retained[:, None], si, sj)
        so = np.where(retained[:, None], sj, si)
        difference = sk * sk - so * so
        safe = np.where(one & (difference != 0), difference, 1.0)
        alpha = np.where(one, gk * so / safe, alpha)
        beta = np.where(one, gk * sk / safe, beta)
    C[:p, :p] = alpha[:, :, None] * Ppp + beta[:, :, None] * PppT
    if dlam2 != 0.0:                                            # damping follows σ_min
        dsigma_min = P[p - 1, p - 1]
        dg_dlam2 = np.where(retained, -s * h * h, 0.0)
        C[np.arange(p), np.arange(p)] += dg_dlam2[:, None] * dlam2 * dsigma_min[None, :]
    if n > m:                                                   # wide: V's extra columns
        C[m:, :m] = h[None, :, None] * P[:m, m:].transpose(1, 0, 2)
    elif m > n:                                                 # tall: U's extra columns
        C[:n, n:] = h[:, None, None] * P[n:, :n].transpose(1, 0, 2)
    dB = np.einsum("ai,ijk,bj->abk", V, C, U)                   # (n, m, k)
    return InitializeAutoDiff(result_value, dB.transpose(1, 0, 2).reshape(n * m, k))


def pseudoinverse(A, policy=UNDAMPED, scale: float | None = None):
    """A⁺ under ``policy`` (a ``SingularityPolicy``; by default ``UNDAMPED``,
    the Moore–Penrose pseudoinverse with the default rank threshold; None:
    ``DEFAULT_POLICY``, as everywhere; a number: that rcond without damping),
    the threshold relative to ``scale`` (σ_max of the whole Jacobian in the
    inverse's metric, see the module doc; default σ_max(A)).  Float or
    AutoDiffXd."""
    if type(policy) is not SingularityPolicy:
        policy = as_policy(policy)
    A = np.asarray(A)
    if A.ndim != 2:
        raise ValueError(f"pseudoinverse needs a matrix, got shape {A.shape}")
    scale = largest_singular_value(A) if scale is None else float(scale)
    if A.dtype == object:
        return _pseudoinverse_autodiff(A, policy, scale)
    return _pseudoinverse_values(A if A.dtype == np.float64 else A.astype(float), policy, scale)


def numerical_rank(A, rcond: float = DEFAULT_RCOND, scale: float | None = None) -> int:
    """Singular values of A above ``rcond`` times ``scale`` (default σ_max(A))."""
    values = values_of(A)
    if values.size == 0:
        return 0
    s = np.linalg.svd(values, compute_uv=False)
    reference = s[0] if scale is None else scale
    if reference == 0.0:
        return 0
    return int(np.count_nonzero(s > rcond * reference))
