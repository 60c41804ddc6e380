"""Structural roots, deflated (not picked by size).

The candidate subspace of joint directions that no feedback of the
controller reaches (free space: N(G) for the position mapping G in the
controller's joint metric, less what the generalized scheme's null-space
term N = I − J⁺_W J drives; in contact also N(S⊥J)) is cut down to its
largest A-invariant part V (``largest_invariant_part``: what the structure
misses — friction at the tool reaching the self-motion's rate, G's change
along the self-motion times Zhang–Paul's non-zero θ_e in contact — leaves V
and its roots stay among the roots, counted in ``deflation_coupled``; an
invariant part whose roots are not at z = 1 (s = 0) is driven too — the
operational-space posture's self-motion modes, decoupled by its dynamically
consistent null space — and is not deflated).  V carries the structural
roots (z = 1 discrete); the roots are the eigenvalues of A restricted to the
complement, Wᵀ A W with [V W] orthonormal: together they are A's
eigenvalues.  The residual ‖AV − V(VᵀAV)‖/max(1, ‖A‖) is reported per
configuration (``deflation_residual``, at round-off); above
``DEFLATION_TOLERANCE`` (a guard) nothing would be deflated and the analysis
would say so (``deflation``, ``deflation_summary``).

The linear algebra is here as functions of matrices; ``StructuralDeflation``
applies it to one closed loop's state layout (``state_layout.StateLayout``)
and controller.
"""

from __future__ import annotations

import numpy as np

from hybrid_drake.blocks.mappings import closed_loop_joint_mapping, joint_metric_factor, null_space_projector
from hybrid_drake.blocks.pseudoinverse import as_policy
from hybrid_drake.analysis.eigenanalysis import DEFLATION_TOLERANCE, Eigenanalysis

SUBSPACE_RCOND = 1e-9
INVARIANCE_TOLERANCE = 1e-10  # relative leak of a direction counted as invariant (largest_invariant_part)
STRUCTURAL_TOLERANCE = 1e-6   # |z − 1| (or |s|/‖A‖) of a root on the undriven subspace


def null_basis(A, rcond: float = SUBSPACE_RCOND) -> np.ndarray:
    """Orthonormal basis (columns) of N(A), from the SVD."""
    return null_and_row_bases(A, rcond)[0]


def null_and_row_bases(A, rcond: float = SUBSPACE_RCOND) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal bases (columns) of N(A) and of its complement, the row
    space of A, from one SVD."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[1]
    if A.size == 0:
        return np.eye(n), np.zeros((n, 0))
    _, s, Vt = np.linalg.svd(A)
    scale = s[0] if s.size and s[0] > 0 else 1.0
    rank = int(np.count_nonzero(s > rcond * scale))
    return Vt[rank:].T, Vt[:rank].T


def deflate(A: np.ndarray, V: np.ndarray, W: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(roots, structural): eigenvalues of A on the complement of the
    invariant subspace span(V) and on span(V).  ``W``: an orthonormal basis
    of the complement, if known (else from a QR)."""
    N = A.shape[0]
    if V.shape[1] == 0:
        return np.linalg.eigvals(A), np.zeros(0, dtype=complex)
    if W is None:
        Q, _ = np.linalg.qr(np.hstack([V, np.eye(N)]))
        k = V.shape[1]
        V, W = Q[:, :k], Q[:, k:N]
    return np.linalg.eigvals(W.T @ A @ W), np.linalg.eigvals(V.T @ A @ V)


def largest_invariant_part(A: np.ndarray, V: np.ndarray, tolerance: float = INVARIANCE_TOLERANCE) -> np.ndarray:
    """An orthonormal basis of the largest subspace of span(V) (V orthonormal
    columns) that A maps into itself, to ``tolerance`` relative to
    max(1, ‖A‖₂): the fixed point of V ← V·(the right singular vectors of
    (I − VVᵀ)AV with singular value ≤ tolerance), the directions of span(V)
    whose image does not leave it (each pass drops at least one direction;
    the unobservable subspace of (A, Wᵀ), Wonham's V* in ker Wᵀ)."""
    scale = max(1.0, float(np.linalg.norm(A, 2)))
    while V.shape[1]:
        leak = A @ V
        leak = leak - V @ (V.T @ leak)
        _, s, Vt = np.linalg.svd(leak)
        kept = Vt.T[:, s <= tolerance * scale]
        if kept.shape[1] == V.shape[1]:
            return V
        V = V @ kept
    return V


def _stacked_null_and_row_bases(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``null_and_row_bases`` of each matrix of a stack (count, r, n): the
    right singular vectors Vᵀ (count, n, n) and each one's rank (the
    first rank rows of Vᵀ span its row space, the others its null space)."""
    count, rows, n = M.shape
    if rows == 0:
        return np.broadcast_to(np.eye(n), (count, n, n)), np.zeros(count, dtype=int)
    _, s, Vt = np.linalg.svd(M)
    scale = np.where(s[:, 0] > 0, s[:, 0], 1.0)
    return Vt, np.count_nonzero(s > SUBSPACE_RCOND * scale[:, None], axis=1)


def _split_bases(Vt: np.ndarray, rank: int) -> tuple[np.ndarray, np.ndarray]:
    """(null bases, row bases) as columns, from a stack of Vᵀ of one rank."""
    return Vt[:, rank:].transpose(0, 2, 1), Vt[:, :rank].transpose(0, 2, 1)


def _deflate_invariant(A: np.ndarray, V: np.ndarray, W: np.ndarray, discrete: bool) -> list:
    """For stacks A (count, k, k), V (count, k, c) orthonormal, W its
    orthonormal complement: (roots, structural, residual) per matrix where
    all of span(V) is A-invariant (``largest_invariant_part`` keeps it
    whole) with structural roots (z = 1, or s = 0; ``STRUCTURAL_TOLERANCE``)
    and a residual within ``DEFLATION_TOLERANCE`` — the roots of ``deflate``
    — and None where any of that fails (the general case decides)."""
    count, c = V.shape[0], V.shape[2]
    if c == 0:
        return [(roots, np.zeros(0, dtype=complex), 0.0) for roots in np.linalg.eigvals(A)]
    scale = np.maximum(1.0, np.linalg.norm(A, 2, axis=(1, 2)))
    Vt = V.transpose(0, 2, 1)
    AV = A @ V
    leak = np.linalg.svd(AV - V @ (Vt @ AV), compute_uv=False)
    VAV = (Vt @ A) @ V
    structural = np.linalg.eigvals(VAV)
    distance = np.abs(structural - 1.0) if discrete else np.abs(structural)
    bound = STRUCTURAL_TOLERANCE if discrete else STRUCTURAL_TOLERANCE * scale[:, None]
    residual = (np.linalg.norm(AV - V @ VAV, axis=(1, 2))
                / np.maximum(1.0, np.linalg.norm(A, axis=(1, 2))))
    ok = (np.all(leak <= INVARIANCE_TOLERANCE * scale[:, None], axis=1) & np.all(distance <= bound, axis=1)
          & (residual <= DEFLATION_TOLERANCE))
    roots = np.linalg.eigvals((W.transpose(0, 2, 1) @ A) @ W) if W.shape[2] else np.zeros((count, 0), complex)
    return [(roots[i], structural[i], float(residual[i])) if ok[i] else None for i in range(count)]

class StructuralDeflation:
    """The deflated eigenanalysis of one closed loop's state matrices (see the
    module doc): its controller (the feedback rows), its state layout (where
    q, v and the force integrator sit among the kept states) and its period
    (``time_step`` 0: continuous)."""

    def __init__(self, closed_loop, layout, time_step: float):
        self.closed_loop = closed_loop
        self.layout = layout
        self.time_step = float(time_step)
        self.discrete = self.time_step > 0
        self._mappings: dict = {}       # {(id J, id S): (J, S, G)} of the last analyses: root_locus's Conditions reuse G

    def candidate_subspace(self, J, S, in_contact: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(V, W): V (kept states x k) spans the joint directions no feedback
        of the controller reaches, as [δq; 0] and [0; δv] columns; W is an
        orthonormal basis of its complement (S in world axes).

        Position feedback: G (the controller's, in its joint metric), in
        contact also S⊥J (the wall's stiffness), and the generalized scheme's
        null-space term N = I − J⁺_W J where its z_θ depends on θ (a posture
        or z_θ = α θ_e drives the self-motion); velocity feedback: G, S⊥J
        where the force law damps (k_d > 0) or in contact, and N where z_θ
        depends on θ̇ (the posture, θ_e's rate, the self-motion damping).
        These are candidates: what else reaches them (friction at the tool,
        G's variation with θ times a non-zero θ_e in contact) is found from A
        (``invariant_subspace``)."""
        position_rows, velocity_rows = self._feedback_rows(J, S, in_contact)
        N_q, R_q = null_and_row_bases(position_rows)
        N_v, R_v = null_and_row_bases(velocity_rows)
        V, W = self._place_subspace(N_q[None], R_q[None], N_v[None], R_v[None])
        return V[0], W[0]

    def _feedback_rows(self, J, S, in_contact: bool) -> tuple[np.ndarray, np.ndarray]:
        """The stacked position and velocity feedback rows of
        ``candidate_subspace`` at J, S (their null spaces are the candidates)."""
        controller = self.closed_loop.controller
        G = self.joint_mapping(J, S)
        law = controller.force_law
        contact_rows = (np.eye(S.shape[0]) - S) @ J
        position_rows, velocity_rows = [G], [G]
        posture = self.closed_loop.extras.get("posture") if controller.null_space_inputs else None
        if posture is not None:
            N = null_space_projector(J, None, as_policy(controller.policy).undamped,
                                     joint_metric_factor(controller.joint_metric))
            velocity_rows.append(N)
            if not getattr(posture, "rates_only", False):      # SelfMotionDamping's z_θ = [0; −θ̇]: rates only
                position_rows.append(N)
        if in_contact:
            position_rows.append(contact_rows)
        if in_contact or bool(np.any(law.kd > 0)):
            velocity_rows.append(contact_rows)
        return np.vstack(position_rows), np.vstack(velocity_rows)

    def _place_subspace(self, N_q, R_q, N_v, R_v) -> tuple[np.ndarray, np.ndarray]:
        """(V, W) stacked over configurations (leading axis) from the joint
        null and row bases of the position and velocity rows, placed at the
        kept states' q and v (W: also every other state)."""
        count, N = N_q.shape[0], self.layout.num_states
        nq, rq, nv, rv = N_q.shape[2], R_q.shape[2], N_v.shape[2], R_v.shape[2]
        V = np.zeros((count, N, nq + nv))
        V[:, self.layout.position_indices, :nq] = N_q
        V[:, self.layout.velocity_indices, nq:] = N_v
        others = self.layout.other_indices
        W = np.zeros((count, N, N - nq - nv))
        W[:, self.layout.position_indices, :rq] = R_q
        W[:, self.layout.velocity_indices, rq:rq + rv] = R_v
        W[:, others, rq + rv:] = np.eye(others.size)
        return V, W

    def joint_mapping(self, J, S) -> np.ndarray:
        """G of θ_es = G θ_e for the controller's position mapping at J, S
        (``closed_loop_joint_mapping``, the controller's policy and joint
        metric); those of the last ``analyse_many`` are kept (by the identity
        of J and S), so the Conditions at the same J and S (``root_locus``)
        reuse the ones the subspaces took."""
        known = self._mappings.get((id(J), id(S)))
        if known is not None and known[0] is J and known[1] is S:
            return known[2]
        controller = self.closed_loop.controller
        G = closed_loop_joint_mapping(controller.position_mapping, J, S, controller.policy, controller.joint_metric)
        self._mappings[(id(J), id(S))] = (J, S, G)
        return G

    def invariant_subspace(self, J, S, in_contact: bool = False, A=None) -> tuple[np.ndarray, np.ndarray | None]:
        """(V, W): the candidate subspace (``candidate_subspace``), or with the
        state matrix ``A`` (over the kept states) its largest A-invariant part
        (``largest_invariant_part``) and W its complement (None when V
        shrank: ``deflate`` completes it)."""
        V, W = self.candidate_subspace(J, S, in_contact)
        if A is None:
            return V, W
        invariant = largest_invariant_part(A, V)
        return (V, W) if invariant.shape[1] == V.shape[1] else (invariant, None)

    def analyse_many(self, matrices, jacobians, S, in_contact: bool, configurations) -> list[Eigenanalysis]:
        """The analyses at each (A, J, q), the linear algebra batched over the
        configurations (numpy's stacked SVDs and eigenvalues: the same LAPACK
        calls per matrix, so the same numbers as one at a time).  The batch
        takes the common case — every candidate direction invariant, its roots
        structural, the residual below the guard; for a moving constraint
        frame (S(θ) per configuration) nothing is batched — and
        ``analyse_one`` the rest.  ``S``: the selection in world axes;
        ``configurations``: joint angles (rad), one per A."""
        controller = self.closed_loop.controller
        count = len(matrices)
        qs = [np.asarray(q, dtype=float) for q in configurations]
        self._mappings = {}             # G per (J, S) of these analyses only
        dampings = [controller.singularity_damping(J, S, q) for J, q in zip(jacobians, qs)]
        if controller.moving_frame or count == 0:
            return [self.analyse_one(A, J, S, in_contact, q, d) for A, J, q, d in zip(matrices, jacobians, qs, dampings)]
        As = np.asarray(matrices, dtype=float).reshape(count, self.layout.num_states, self.layout.num_states)
        rows = [self._feedback_rows(J, S, in_contact) for J in jacobians]
        bases = [_stacked_null_and_row_bases(np.array([r[k] for r in rows])) for k in (0, 1)]
        free_space = not in_contact and self.layout.has_integral
        results: list = [None] * count
        for ranks in sorted(set(zip(bases[0][1].tolist(), bases[1][1].tolist()))):
            group = np.flatnonzero((bases[0][1] == ranks[0]) & (bases[1][1] == ranks[1]))
            (Vq, Wq), (Vv, Wv) = (_split_bases(bases[k][0][group], ranks[k]) for k in (0, 1))
            V, W = self._place_subspace(Vq, Wq, Vv, Wv)
            A = As[group]
            free = np.zeros((group.size, 0), dtype=complex)
            if free_space:
                undriven, keep = self.layout.undriven, self.layout.keep_out_of_contact
                free = np.diagonal(A, axis1=1, axis2=2)[:, undriven].astype(complex)
                off = np.flatnonzero(~np.any(W[:, undriven] != 0.0, axis=(0, 1)))    # W's columns off them
                A, V, W = A[:, keep][:, :, keep], V[:, keep], W[:, keep][:, :, off]
            fast = _deflate_invariant(A, V, W, self.discrete)
            for j, (i, done) in enumerate(zip(group, fast)):
                if done is None:
                    results[i] = self.analyse_one(matrices[i], jacobians[i], S, in_contact, qs[i], dampings[i])
                    continue
                roots, structural, residual = done
                results[i] = Eigenanalysis(roots, np.concatenate([structural, free[j]]), self.time_step,
                                           jacobians[i], residual, False, dampings[i], 0)
        return results

    def analyse_one(self, A: np.ndarray, J, S, in_contact: bool, q, damping: float) -> Eigenanalysis:
        """The analysis at one configuration, every case (candidate directions
        the loop reaches, invariant parts that move, the residual guard)."""
        V, W = self.candidate_subspace(J, S, in_contact)
        free = np.zeros(0, dtype=complex)
        if not in_contact and self.layout.has_integral:
            undriven, keep = self.layout.undriven, self.layout.keep_out_of_contact
            free = np.diag(A)[undriven].astype(complex)
            A, V = A[np.ix_(keep, keep)], V[keep]
            W = W[np.ix_(keep, np.flatnonzero(~np.any(W[undriven] != 0.0, axis=0)))]    # columns off them
        candidates = V.shape[1]
        invariant = largest_invariant_part(A, V)
        if invariant.shape[1] and not self.structural(np.linalg.eigvals(invariant.T @ A @ invariant), A):
            invariant = invariant[:, :0]      # invariant but moving (a null-space posture's own modes): driven
        if invariant.shape[1] < candidates:
            V, W = invariant, None
        residual, skipped = 0.0, False
        if V.shape[1]:
            residual = float(np.linalg.norm(A @ V - V @ (V.T @ A @ V)) / max(1.0, np.linalg.norm(A)))
            if residual > DEFLATION_TOLERANCE:    # (cannot happen after largest_invariant_part; kept as a guard)
                V, W, skipped = V[:, :0], None, True
        roots, structural = deflate(A, V, W)
        return Eigenanalysis(roots, np.concatenate([structural, free]), self.time_step, J, residual, skipped,
                             damping, candidates - invariant.shape[1])

    def structural(self, eigenvalues, A) -> bool:
        """Whether every eigenvalue is a structural root: z = 1 (discrete) or
        s = 0 (continuous), to ``STRUCTURAL_TOLERANCE`` (relative to
        max(1, ‖A‖) for s; a defective pair is exact only to √ε)."""
        if self.discrete:
            return bool(np.all(np.abs(eigenvalues - 1.0) <= STRUCTURAL_TOLERANCE))
        return bool(np.all(np.abs(eigenvalues) <= STRUCTURAL_TOLERANCE * max(1.0, float(np.linalg.norm(A, 2)))))
