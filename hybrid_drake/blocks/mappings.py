"""Cartesian → joint mappings of hybrid control, and the block that applies them.

Every mapping of the paper is a matrix built from the task Jacobian J and a
projection (S or S⊥), applied to a stacked signal:

==========================  =================  =======  ==============
mapping                     matrix             acts on  paper
==========================  =================  =======  ==============
``jacobian_inverse``        J⁻¹                task     Eq. 4, Fig. 1
``zhang_paul``              J⁻¹ S J            joint    Eq. 8, Fig. 2
``selected_pseudoinverse``  (S J)⁺             task     Eq. 33, Figs. 3–4
``jacobian_transpose``      Jᵀ                 task     Eq. 7, Fig. 1
``force``                   (S⊥ J)ᵀ            task     Eq. 34, Fig. 3
``null_space``              I − J⁺ J           joint    Eqs. 35–36
==========================  =================  =======  ==============

All of them run on float and AutoDiffXd arrays, so Drake's linearization
differentiates through them.  Every inverse (J⁻¹ included: for a square J it
is the pseudoinverse, equal to the inverse away from singularities) follows
one ``SingularityPolicy`` (``hybrid_drake.blocks.pseudoinverse``): a rank threshold
relative to σ_max(J) — the whole Jacobian's, whatever rows S selects — and
optional damped least squares (λ, ε in m/rad for translational rows); None
is ``DEFAULT_POLICY``.  The null-space projector uses the same threshold
without damping, so it stays a projector.  ``mapping_damping`` says which λ a
mapping applies at J (0: the paper's undamped mapping).

**Joint metric.**  Every inverse may be taken in a constant joint metric W
(symmetric positive definite, n x n; ``joint_metric``): with W = RᵀR,

    (S J)⁺_W = R⁻¹ (S J R⁻¹)⁺,   J⁺_W = R⁻¹ (J R⁻¹)⁺,   N_W = I − J⁺_W J,

the minimum-‖θ‖_W solutions (``hybrid_drake.blocks.weighted_inverse``).  W = I
is the paper's Euclidean inverse.  Why it matters: the stable scheme's
closed loop at an equilibrium is M θ̈ = −Kv G θ̇ − (Kp G + K_env) θ (Eq. 57
with the environment), G = (SJ)⁺SJ.  With the Euclidean inverse G is an
orthogonal projector, so Kp G is symmetric only when Kp commutes with G —
uniform gains Kp = k I.  In the metric W = Kp, G_W = (SJ)⁺_W SJ is a
W-orthogonal projector and Kp G_W = Rᵀ (B⁺B) R (B = S J R⁻¹) is symmetric
positive semidefinite for *any* positive definite Kp; with Kv = c Kp so is
Kv G_W, and the loop keeps its energy (Lyapunov) function: per-joint gains
matched to each joint's inertia, with the paper's stability argument intact.
The metric is normalized to det W = 1 (the inverse does not depend on W's
scale), so the policy's rank threshold and damping keep their units.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake.blocks._template import SCALAR_TYPES
from hybrid_drake.blocks.pseudoinverse import (DEFAULT_POLICY, DEFAULT_RCOND, SingularityPolicy, as_policy,  # noqa: F401
                                        identity_minus, inverse, largest_singular_value, numerical_rank,
                                        product, pseudoinverse, values_of)
from hybrid_drake.blocks.weighted_inverse import metric_factor
from hybrid_drake.blocks.selection import apply_stacked, flat_matrix, validate_projection


@functools.lru_cache(maxsize=64)
def _range_basis_cached(key: bytes, size: int) -> np.ndarray:
    eigenvalues, vectors = np.linalg.eigh(np.frombuffer(key).reshape(size, size))   # (validated by the block)
    return vectors[:, eigenvalues > 0.5]            # (any orthonormal basis: (EᵀJ)⁺Eᵀ does not depend on it)


def _range_basis(P) -> np.ndarray:
    """E with orthonormal columns, P = E Eᵀ, for a projection P (cached by
    its values, so a P changed in place gets its own basis).

    For an AutoDiffXd P (a moving constraint frame's S(θ)), E = P E₀ with E₀
    the basis of P's values: it spans range P to first order, and
    E₀ᵀ dP E₀ = 0 (P idempotent) keeps EᵀE = I to first order, so (EᵀJ)⁺Eᵀ
    has the exact value and derivative of (PJ)⁺."""
    if np.asarray(P).dtype == object:
        return P @ _range_basis(values_of(P))
    P = np.ascontiguousarray(P, dtype=float)
    return _range_basis_cached(P.tobytes(), P.shape[0])


def joint_metric_factor(W) -> tuple[np.ndarray, np.ndarray] | None:
    """(R, R⁻¹) with W/det(W)^(1/n) = RᵀR for a constant joint metric W (a
    vector is its diagonal); None for None (the Euclidean inverse)."""
    if W is None:
        return None
    W = np.asarray(W, dtype=float)
    W = np.diag(W) if W.ndim == 1 else W
    if W.ndim != 2 or W.shape[0] != W.shape[1]:
        raise ValueError(f"a joint metric must be a square matrix or a vector of weights, got shape {W.shape}")
    sign, log_det = np.linalg.slogdet(W)
    if not (np.all(np.isfinite(W)) and sign > 0):
        raise ValueError("a joint metric must be symmetric positive definite")
    return metric_factor(W / math.exp(log_det / W.shape[0]))


def _in_metric(J, metric):
    """J R⁻¹ (J itself without a metric)."""
    return J if metric is None else product(J, metric[1])


def _from_metric(X, metric):
    """R⁻¹ X (X itself without a metric)."""
    return X if metric is None else product(metric[1], X)


def arm_scale(J) -> float:
    """σ_max(J): the scale of every rank threshold (a property of the arm at
    this configuration, not of the rows S selects)."""
    return largest_singular_value(J)


# The mapping matrices.  Each takes J (m x n), a projection P (m x m) and the
# singularity policy.

def jacobian_inverse(J, P, policy=DEFAULT_POLICY, metric=None):
    """J⁻¹, applied after S to the selected Cartesian errors (Eq. 4)."""
    B = _in_metric(J, metric)
    return _from_metric(pseudoinverse(B, policy, arm_scale(B)), metric)


def zhang_paul(J, P, policy=DEFAULT_POLICY, metric=None):
    """J⁻¹ S J, applied to joint errors θ_e (Eq. 8)."""
    return jacobian_inverse(J, P, policy, metric) @ (P @ J)


def selected_pseudoinverse(J, P, policy=DEFAULT_POLICY, metric=None):
    """(S J)⁺, applied to the Cartesian errors x_e (Eq. 33; S is implicit by
    Theorem I, (SJ)⁺S = (SJ)⁺).

    Computed as (EᵀJ)⁺Eᵀ with S = E Eᵀ, E orthonormal columns ((E B)⁺ = B⁺Eᵀ
    for such E): EᵀJ has only rank S rows.  Its rank threshold is relative to
    σ_max(J), so a single selected row is truncated near a singularity too.
    With a joint ``metric`` (R, R⁻¹): R⁻¹ (EᵀJR⁻¹)⁺Eᵀ, threshold relative to
    σ_max(JR⁻¹)."""
    E = _range_basis(P)
    B = _in_metric(J, metric)
    return product(_from_metric(pseudoinverse(product(E.T, B), policy, arm_scale(B)), metric), E.T)


def jacobian_transpose(J, P, policy=DEFAULT_POLICY, metric=None):
    """Jᵀ, applied after S⊥ to the selected Cartesian forces (Eq. 7)."""
    return J.T


def force_mapping(J, P, policy=DEFAULT_POLICY, metric=None):
    """(S⊥ J)ᵀ = Jᵀ S⊥, applied to the Cartesian force signals (Eq. 34); here
    P is S⊥."""
    return product(P, J).T


def null_space_projector(J, P=None, policy=DEFAULT_POLICY, metric=None):
    """I − J⁺ J, the projector onto the null space of J (Eqs. 35, 36), with
    the policy's rank threshold and no damping (with a joint ``metric``,
    I − J⁺_W J, W-orthogonal)."""
    B = _in_metric(J, metric)
    return identity_minus(product(_from_metric(pseudoinverse(B, as_policy(policy).undamped, arm_scale(B)), metric), J))


def mapping_damping(mapping: str, J, P, policy=DEFAULT_POLICY, joint_metric=None) -> float:
    """λ the ``mapping``'s inverse applies at J (``SingularityPolicy.damping_at``
    of the matrix it inverts: J R⁻¹, or EᵀJ R⁻¹ for (SJ)⁺, with W = RᵀR the
    controller's ``joint_metric`` normalized as the blocks normalize it, R = I
    without one); 0 where damping is not active or the mapping inverts
    nothing."""
    policy = as_policy(policy)
    B = _in_metric(values_of(J), joint_metric_factor(joint_metric))
    if mapping in ("jacobian_inverse", "zhang_paul"):
        return policy.damping_at(B)
    if mapping == "selected_pseudoinverse":
        return policy.damping_at(_range_basis(values_of(P)).T @ B)
    return 0.0


def range_projector(J, S, policy=DEFAULT_POLICY, joint_metric=None):
    """P = (SJ)⁺SJ (Eq. 45) with the policy's rank threshold and no damping;
    with a ``joint_metric`` W, (SJ)⁺_W SJ, the W-orthogonal projector onto the
    complement of N(SJ) (W P = Pᵀ W)."""
    SJ = S @ J
    return selected_pseudoinverse(J, S, as_policy(policy).undamped, joint_metric_factor(joint_metric)) @ SJ


# name -> (matrix function, whether it acts on a task-space signal).
MAPPINGS = {
    "jacobian_inverse": (jacobian_inverse, True),
    "zhang_paul": (zhang_paul, False),
    "selected_pseudoinverse": (selected_pseudoinverse, True),
    "jacobian_transpose": (jacobian_transpose, True),
    "force": (force_mapping, True),
    "null_space": (null_space_projector, False),
}


def closed_loop_joint_mapping(mapping: str, J, S, policy=DEFAULT_POLICY, joint_metric=None):
    """G such that θ_es = G θ_e to first order, for a position mapping (Eq. 57
    uses G = J⁻¹SJ; the stable scheme gives (SJ)⁺(SJ)); ``joint_metric`` W
    as the controller's (None: Euclidean)."""
    function, acts_on_task = MAPPINGS[mapping]
    G = function(J, S, as_policy(policy), joint_metric_factor(joint_metric))
    return G @ (S @ J) if mapping == "jacobian_inverse" else (G @ J if acts_on_task else G)


def apply_mapping(G, signal, num_stacked: int):
    """[G u_1; ...; G u_k] for the stacked signal [u_1; ...; u_k]."""
    if num_stacked == 1:
        return np.asarray(product(G, np.reshape(signal, (-1, 1)))).reshape(-1)
    return apply_stacked(G, signal, num_stacked)


@TemplateSystem.define("JacobianMapping_", T_list=SCALAR_TYPES)
def JacobianMapping_(T):
    class Impl(LeafSystem_[T]):
        """Applies the mapping matrix G(J, P) named ``mapping`` (see the module
        table) to each part of a stacked signal u = [u_1; ...; u_k]:
        y = [G u_1; ...; G u_k].  G is computed once per evaluation.  The block
        has no state; its discrete form (zero-order hold) is itself.  With
        ``selection_input`` P comes each step from the input ``selection``
        (m x m, row-major: S, or S⊥ for ``force``, of a moving constraint
        frame) instead of the constant ``projection``.  ``joint_metric`` W: every
        inverse in that constant joint metric (see the module doc; None: the
        paper's Euclidean inverse).

        .. pydrake_system::

            name: JacobianMapping
            input_ports:
            - jacobian
            - signal
            - selection (optional)
            output_ports:
            - joint_signal

        ``signal`` is k task-space vectors (size k·m) for the mappings that act
        on Cartesian quantities, or k joint-space vectors (size k·n) for
        ``zhang_paul`` and ``null_space``.  ``joint_signal`` has size k·n.
        """

        def _construct(self, mapping: str, num_joints: int, task_size: int, projection=None,
                       num_stacked: int = 1, policy: SingularityPolicy | None = None,
                       selection_input: bool = False, joint_metric=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if mapping not in MAPPINGS:
                raise ValueError(f"unknown mapping {mapping!r}; choose one of {', '.join(MAPPINGS)}")
            self.mapping = mapping
            self.num_joints, self.task_size = int(num_joints), int(task_size)
            self.projection = (np.eye(self.task_size) if projection is None
                               else validate_projection(projection, self.task_size))
            self.num_stacked = int(num_stacked)
            self.policy = as_policy(policy)
            self.joint_metric = None if joint_metric is None else np.array(joint_metric, dtype=float)
            self._metric = joint_metric_factor(self.joint_metric)
            self._function, acts_on_task = MAPPINGS[mapping]
            self._input_size = self.task_size if acts_on_task else self.num_joints
            self._jacobian = self.DeclareVectorInputPort("jacobian", self.task_size * self.num_joints)
            self._signal = self.DeclareVectorInputPort("signal", self.num_stacked * self._input_size)
            self.selection_input = bool(selection_input)
            if self.selection_input:
                self._selection = self.DeclareVectorInputPort("selection", self.task_size ** 2)
            self.DeclareVectorOutputPort("joint_signal", self.num_stacked * self.num_joints, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.mapping, other.num_joints, other.task_size, other.projection,
                            other.num_stacked, other.policy, other.selection_input, other.joint_metric,
                            converter=converter)

        def matrix(self, J, projection=None):
            """G(J, P) for this block's mapping (P: ``projection`` if given)."""
            return self._function(J, self.projection if projection is None else projection, self.policy, self._metric)

        def evaluate(self, inputs: dict, state=None) -> dict:
            J = np.asarray(inputs["jacobian"]).reshape(self.task_size, self.num_joints)
            P = np.reshape(inputs["selection"], (self.task_size,) * 2) if self.selection_input else None
            return {"joint_signal": apply_mapping(self.matrix(J, P), inputs["signal"], self.num_stacked)}

        def _calc(self, context, output):
            J = self._jacobian.Eval(context).reshape(self.task_size, self.num_joints)
            P = flat_matrix(self._selection, context, self.task_size) if self.selection_input else None
            output.SetFromVector(apply_mapping(self.matrix(J, P), self._signal.Eval(context), self.num_stacked))

    return Impl


JacobianMapping = JacobianMapping_[None]
