"""Cartesian → joint mappings of hybrid control, and the block that applies them.

Every mapping of the paper is a matrix built from the task Jacobian J and a
projection (S or S⊥), applied to a stacked signal:

========================  =================  =======  ==============
mapping                   matrix             acts on  paper
========================  =================  =======  ==============
``jacobian_inverse``      J⁻¹                task     Eq. 4, Fig. 1
``zhang_paul``            J⁻¹ S J            joint    Eq. 8, Fig. 2
``selected_pseudoinverse`` (S J)⁺            task     Eq. 33, Figs. 3–4
``jacobian_transpose``    Jᵀ                 task     Eq. 7, Fig. 1
``force``                 (S⊥ J)ᵀ            task     Eq. 34, Fig. 3
``null_space``            I − J⁺ J           joint    Eqs. 35–36
========================  =================  =======  ==============

All of them run on float and AutoDiffXd arrays (no ``np.linalg.inv``/``pinv``
on AutoDiff), so Drake's linearization differentiates through them.

Pseudoinverse near singularities: a **rank threshold** (no damping).  Singular
values below ``rcond`` times the largest are treated as zero; the rank-r
pseudoinverse is then formed exactly from a rank factorisation A ≈ C R (C: r
independent columns of A chosen by pivoted Gram–Schmidt on the values), as
A⁺ = Rᵀ(R Rᵀ)⁻¹(CᵀC)⁻¹Cᵀ.  It equals the Moore–Penrose pseudoinverse of
every matrix whose rank is r, and its derivative is that of the rank-r
pseudoinverse.  A square full-rank J uses ``inv`` directly, so J⁻¹ of
Craig–Raibert is the true inverse away from singularities and the
rank-truncated pseudoinverse at them (it never divides by zero).
"""

from __future__ import annotations

import functools

import numpy as np
import pydrake.math
from pydrake.autodiffutils import ExtractValue
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake._template import SCALAR_TYPES, input_values, jacobian_matrix, stacked, unstacked
from hybrid_drake.selection import orthonormal_range, validate_projection

DEFAULT_RCOND = 1e-6


def values_of(A) -> np.ndarray:
    """The float values of a float or AutoDiffXd array."""
    A = np.asarray(A)
    if A.dtype != object:
        return A.astype(float)
    return np.asarray(ExtractValue(A), dtype=float).reshape(A.shape)


def inverse(A):
    """A⁻¹ for float (numpy) or AutoDiffXd (``pydrake.math.inv``) arrays."""
    A = np.asarray(A)
    if A.dtype != object:
        return np.linalg.inv(A)
    return pydrake.math.inv(A)


@functools.lru_cache(maxsize=64)
def _range_basis_cached(key: bytes, size: int) -> np.ndarray:
    return orthonormal_range(np.frombuffer(key).reshape(size, size))


def _range_basis(P) -> np.ndarray:
    """E with orthonormal columns, P = E Eᵀ, for a projection P (cached)."""
    P = np.ascontiguousarray(P, dtype=float)
    return _range_basis_cached(P.tobytes(), P.shape[0])


def numerical_rank(A, rcond: float = DEFAULT_RCOND) -> int:
    """Number of singular values of A above ``rcond`` times the largest."""
    values = values_of(A)
    if min(values.shape) == 1:          # a single singular value: the norm
        return int(np.any(values != 0.0))
    s = np.linalg.svd(values, compute_uv=False)
    if s.size == 0 or s[0] == 0.0:
        return 0
    return int(np.count_nonzero(s > rcond * s[0]))


def _independent_columns(values: np.ndarray, rank: int) -> list[int]:
    residual = values.copy()
    chosen: list[int] = []
    for _ in range(rank):
        norms = np.linalg.norm(residual, axis=0)
        norms[chosen] = -1.0
        j = int(np.argmax(norms))
        chosen.append(j)
        q = residual[:, j] / norms[j]
        residual = residual - np.outer(q, q @ residual)
    return sorted(chosen)


def pseudoinverse(A, rcond: float = DEFAULT_RCOND):
    """Moore–Penrose pseudoinverse A⁺ with a rank threshold (see module doc)."""
    A = np.asarray(A)
    m, n = A.shape
    rank = numerical_rank(A, rcond)
    if rank == 0:
        return A.T * 0.0
    if rank == m == 1:                  # a single row: a⁺ = aᵀ/(a·aᵀ)
        return A.T / (A @ A.T)[0, 0]
    if rank == m == n:
        return inverse(A)
    if rank == n:
        return inverse(A.T @ A) @ A.T
    if rank == m:
        return A.T @ inverse(A @ A.T)
    C = A[:, _independent_columns(values_of(A), rank)]
    CtC_inverse = inverse(C.T @ C)
    R = CtC_inverse @ (C.T @ A)
    return R.T @ inverse(R @ R.T) @ CtC_inverse @ C.T


# The mapping matrices.  Each takes J (m x n) and a projection P (m x m).

def jacobian_inverse(J, P, rcond=DEFAULT_RCOND):
    """J⁻¹, applied after S to the selected Cartesian errors (Eq. 4)."""
    return pseudoinverse(J, rcond)


def zhang_paul(J, P, rcond=DEFAULT_RCOND):
    """J⁻¹ S J, applied to joint errors θ_e (Eq. 8)."""
    return pseudoinverse(J, rcond) @ (P @ J)


def selected_pseudoinverse(J, P, rcond=DEFAULT_RCOND):
    """(S J)⁺, applied to the Cartesian errors x_e (Eq. 33; S is implicit by
    Theorem I, (SJ)⁺S = (SJ)⁺).

    Computed as (EᵀJ)⁺Eᵀ with S = E Eᵀ, E orthonormal columns ((E B)⁺ = B⁺Eᵀ
    for such E): EᵀJ is only rank S rows, full row rank away from
    singularities, so its pseudoinverse is (EᵀJ)ᵀ((EᵀJ)(EᵀJ)ᵀ)⁻¹."""
    E = _range_basis(P)
    return pseudoinverse(E.T @ J, rcond) @ E.T


def jacobian_transpose(J, P, rcond=DEFAULT_RCOND):
    """Jᵀ, applied after S⊥ to the selected Cartesian forces (Eq. 7)."""
    return J.T


def force_mapping(J, P, rcond=DEFAULT_RCOND):
    """(S⊥ J)ᵀ = Jᵀ S⊥, applied to the Cartesian force signals (Eq. 34); here
    P is S⊥."""
    return (P @ J).T


def null_space_projector(J, P=None, rcond=DEFAULT_RCOND):
    """I − J⁺ J, the projector onto the null space of J (Eqs. 35, 36)."""
    n = J.shape[1]
    return np.eye(n) - pseudoinverse(J, rcond) @ J


# name -> (matrix function, whether it acts on a task-space signal).
MAPPINGS = {
    "jacobian_inverse": (jacobian_inverse, True),
    "zhang_paul": (zhang_paul, False),
    "selected_pseudoinverse": (selected_pseudoinverse, True),
    "jacobian_transpose": (jacobian_transpose, True),
    "force": (force_mapping, True),
    "null_space": (null_space_projector, False),
}

# The joint-error mapping θ_es = G θ_e that each position scheme produces at
# equilibrium (Eq. 57 uses G = J⁻¹SJ; the stable scheme gives (SJ)⁺(SJ)).
def closed_loop_joint_mapping(mapping: str, J, S, rcond=DEFAULT_RCOND):
    """G such that θ_es = G θ_e to first order, for a position mapping."""
    function, acts_on_task = MAPPINGS[mapping]
    G = function(J, S, rcond)
    return G @ (S @ J) if mapping == "jacobian_inverse" else (G @ J if acts_on_task else G)


@TemplateSystem.define("JacobianMapping_", T_list=SCALAR_TYPES)
def JacobianMapping_(T):
    class Impl(LeafSystem_[T]):
        """Applies the mapping matrix G(J, P) named ``mapping`` (see the module
        table) to each part of a stacked signal u = [u_1; ...; u_k]:
        y = [G u_1; ...; G u_k].  G is computed once per evaluation.

        .. pydrake_system::

            name: JacobianMapping
            input_ports:
            - jacobian
            - signal
            output_ports:
            - joint_signal

        ``signal`` is k task-space vectors (size k·m) for the mappings that act
        on Cartesian quantities, or k joint-space vectors (size k·n) for
        ``zhang_paul`` and ``null_space``.  ``joint_signal`` has size k·n.
        """

        def _construct(self, mapping: str, num_joints: int, task_size: int, projection=None,
                       num_stacked: int = 1, rcond: float = DEFAULT_RCOND, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if mapping not in MAPPINGS:
                raise ValueError(f"unknown mapping {mapping!r}; choose one of {', '.join(MAPPINGS)}")
            self.mapping = mapping
            self.num_joints, self.task_size = int(num_joints), int(task_size)
            self.projection = (np.eye(self.task_size) if projection is None
                               else validate_projection(projection, self.task_size))
            self.num_stacked = int(num_stacked)
            self.rcond = float(rcond)
            self._function, acts_on_task = MAPPINGS[mapping]
            self._input_size = self.task_size if acts_on_task else self.num_joints
            self._jacobian = self.DeclareVectorInputPort("jacobian", self.task_size * self.num_joints)
            self._signal = self.DeclareVectorInputPort("signal", self.num_stacked * self._input_size)
            self.DeclareVectorOutputPort("joint_signal", self.num_stacked * self.num_joints, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.mapping, other.num_joints, other.task_size, other.projection,
                            other.num_stacked, other.rcond, converter=converter)

        def matrix(self, J):
            """G(J, P) for this block's mapping."""
            return self._function(J, self.projection, self.rcond)

        def evaluate(self, inputs: dict, state=None) -> dict:
            J = jacobian_matrix(inputs["jacobian"], self.task_size, self.num_joints)
            u = stacked(inputs["signal"], self.num_stacked, self._input_size)
            return {"joint_signal": unstacked(u @ self.matrix(J).T)}

        def _calc(self, context, output):
            output.SetFromVector(self.evaluate(input_values(self, context))["joint_signal"])

    return Impl


JacobianMapping = JacobianMapping_[None]
