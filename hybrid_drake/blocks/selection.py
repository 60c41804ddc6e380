"""Selection matrices S and S⊥ = I − S (Eqs. 1, 5, 25) and their block.

S is an orthogonal projection of the task space: the axes selected for
position control in a task (constraint) frame R, ``S = R diag(s) Rᵀ`` with
``s ∈ {0, 1}``.  Its complement ``S⊥ = I − S`` selects the force-controlled
axes.  Anything that is not a symmetric, idempotent matrix of the right size is
refused with a ``ValueError``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from hybrid_drake.blocks.linear_blocks import LinearBlock

PROJECTION_TOLERANCE = 1e-9


def _finite_matrix(name: str, value) -> np.ndarray:
    try:
        matrix = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric matrix") from None
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name} contains NaN or infinity")
    return matrix


def selection_matrix(axes: Sequence[float], frame_rotation=None) -> np.ndarray:
    """S = R diag(s) Rᵀ: the position-controlled ``axes`` (0 or 1 each) of the
    task frame whose orientation in the world is ``frame_rotation`` (R, m x m
    orthonormal; identity by default)."""
    s = _finite_matrix("selection axes", axes)
    if s.ndim != 1 or s.size == 0:
        raise ValueError("selection axes must be a non-empty list of 0/1 values")
    if not np.all((s == 0.0) | (s == 1.0)):
        raise ValueError(f"selection axes must each be 0 or 1, got {s.tolist()}")
    m = s.size
    R = np.eye(m) if frame_rotation is None else _finite_matrix("task frame rotation", frame_rotation)
    if R.shape != (m, m):
        raise ValueError(f"task frame rotation must be {m}x{m} to match {m} selection axes, got {R.shape}")
    if not np.allclose(R.T @ R, np.eye(m), atol=1e-9):
        raise ValueError("task frame rotation is not orthonormal (RᵀR ≠ I)")
    return R @ np.diag(s) @ R.T


def validate_projection(S, size: int | None = None, name: str = "S") -> np.ndarray:
    """Returns S as a float array if it is an orthogonal projection (square,
    symmetric, idempotent, finite, of ``size`` if given); raises ValueError."""
    S = _finite_matrix(name, S)
    if S.ndim != 2 or S.shape[0] != S.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {S.shape}")
    if size is not None and S.shape[0] != size:
        raise ValueError(f"{name} is {S.shape[0]}x{S.shape[0]} but the task space has {size} dimensions")
    if not np.allclose(S, S.T, atol=PROJECTION_TOLERANCE):
        raise ValueError(f"{name} is not symmetric, so it is not an orthogonal projection")
    if not np.allclose(S @ S, S, atol=PROJECTION_TOLERANCE):
        raise ValueError(f"{name} is not idempotent (S·S ≠ S), so it is not a projection")
    return 0.5 * (S + S.T)


def complement(S) -> np.ndarray:
    """S⊥ = I − S (Eq. 5)."""
    S = validate_projection(S)
    return np.eye(S.shape[0]) - S


def orthonormal_range(S) -> np.ndarray:
    """E with orthonormal columns such that S = E Eᵀ (m x rank S)."""
    S = validate_projection(S)
    eigenvalues, vectors = np.linalg.eigh(S)
    E = vectors[:, eigenvalues > 0.5]
    # A definite sign: each column's largest entry positive.
    signs = np.sign(E[np.argmax(np.abs(E), axis=0), np.arange(E.shape[1])]) if E.size else np.ones(0)
    return E * np.where(signs == 0, 1.0, signs)


def stacked_projection(projection, num_stacked: int) -> np.ndarray:
    """blockdiag(P, ..., P): P applied to each of ``num_stacked`` stacked
    m-vectors."""
    return np.kron(np.eye(int(num_stacked)), validate_projection(projection))


def SelectionProjection(projection, num_stacked: int = 1, name: str = "selection"):
    """Applies a projection P (S for position, S⊥ for force) to each part of a
    stacked Cartesian signal: u = [u_1; ...; u_k] ↦ [P u_1; ...; P u_k]
    (Eq. 1, x_es = S x_e; Eq. 5, f_es = S⊥ f_e).  A ``LinearBlock`` (C++);
    ``projection`` is validated by ``validate_projection``.

    .. pydrake_system::

        name: SelectionProjection
        input_ports:
        - cartesian_signal
        output_ports:
        - selected_cartesian_signal
    """
    P = validate_projection(projection)
    block = LinearBlock(name, [("cartesian_signal", P.shape[0] * int(num_stacked))],
                        "selected_cartesian_signal", stacked_projection(P, num_stacked))
    block.projection = P
    return block
