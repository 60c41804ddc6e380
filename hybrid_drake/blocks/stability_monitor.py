"""Kinematic stability during a run (a block: it observes the controller's
``jacobian``, it feeds nothing back): the margins of the paper's Conditions I
and II (Section 5, Eqs. 44–46 and 39) for the scheme's joint mapping at the
configuration the arm is in.

With θ_es = G θ_e (G = (SJ)⁺SJ for Figures 3–4, J⁻¹SJ for Figures 1–2) and
P = (SJ)⁺(SJ), Condition I holds for every θ_e iff the symmetric parts of
P G and (I − P) G are positive semidefinite, Condition II (Euclidean) iff
‖G‖₂ ≤ 1.  The monitor outputs [min eig sym(P G), min eig sym((I − P) G),
1 − ‖G‖₂]: all three ≥ 0 where both conditions hold (they are sufficient,
not necessary).  In the controller's joint metric W = RᵀR
(``HybridController.joint_metric``) G and P are the controller's
(SJ)⁺_W-based ones and the conditions those of the W inner product and norm:
the same three numbers for R G R⁻¹ and R P R⁻¹
(``kinematic_stability_conditions``).  Figure 3's null-space term enters when z_θ = Z θ_e (the
``JointErrorObjective``, Z = αI): G + [I − J⁺J] Z; any other z_θ (a posture
toward a fixed θ_ref) is not a function of θ_e and is left out.  G is the
controller's (its damping included); P and I − J⁺J take its rank threshold
relative to σ_max(J R⁻¹), undamped, as ``kinematic_stability_conditions`` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import LeafSystem

from hybrid_drake.blocks.mappings import (closed_loop_joint_mapping, joint_metric_factor, null_space_projector,
                                          selected_pseudoinverse)
from hybrid_drake.blocks.pseudoinverse import as_policy
from hybrid_drake.blocks.selection import flat_matrix

ZERO_TOLERANCE = 1e-9      # a condition's margin this close to its bound counts as holding


@dataclass
class KinematicStabilityConditions:
    """The paper's sufficient conditions for a joint mapping θ_es = G θ_e
    (plus an optional null-space term N z_θ with z_θ = Z θ_e), in the
    controller's joint metric W = RᵀR (``kinematic_stability_conditions``;
    W = I: the paper's Euclidean conditions).

    condition_I_range / condition_I_null: the smallest eigenvalue of the
    symmetric part of R P G' R⁻¹ and R (I − P) G' R⁻¹, with P = (SJ)⁺_W (SJ)
    (Eq. 45) and G' the full mapping: Eq. 46 holds for every θ_e iff both
    are ≥ 0 (each is the smallest of θ_eᵀ W P G' θ_e / ‖θ_e‖²_W).
    condition_II_gain: ‖R G' R⁻¹‖₂, so ‖θ_es‖_W ≤ ‖θ_e‖_W for every θ_e iff
    it is ≤ 1 (Eq. 39 in the norm of W).
    """

    condition_I_range: float
    condition_I_null: float
    condition_II_gain: float

    @property
    def condition_I(self) -> bool:
        return min(self.condition_I_range, self.condition_I_null) >= -ZERO_TOLERANCE

    @property
    def condition_II(self) -> bool:
        return self.condition_II_gain <= 1.0 + ZERO_TOLERANCE

    @property
    def satisfied(self) -> bool:
        return self.condition_I and self.condition_II


def _min_symmetric_eigenvalues(A: np.ndarray) -> np.ndarray:
    """The smallest eigenvalue of sym(A) for each matrix of a stack."""
    return np.linalg.eigvalsh(0.5 * (A + A.transpose(0, 2, 1)))[:, 0]


def kinematic_stability_conditions(G, J, S, null_space_gain=None, policy=None,
                                   joint_metric=None) -> KinematicStabilityConditions:
    """Conditions I and II (Eqs. 44–56) for θ_es = G θ_e + [I − J⁺J] Z θ_e,
    in the joint metric W (``joint_metric``: the controller's; None: the
    paper's Euclidean conditions).

    In a metric the paper's inner product and norm are those of W:
    Eq. 37 reads (P v₁)ᵀ W (P v₂) ≥ 0 with P = (SJ)⁺_W SJ the W-orthogonal
    projector (W P = Pᵀ W, so it is v₁ᵀ W P v₂, Eq. 38), and the projectors
    of Eqs. 45 and 35 are the controller's, (SJ)⁺_W SJ and I − J⁺_W J.  With
    y = R θ (W = RᵀR) the conditions are the Euclidean ones of R G' R⁻¹ and
    the orthogonal projector R P R⁻¹ = B⁺B (B = S J R⁻¹): Condition I holds
    iff sym(R P G' R⁻¹) and sym(R (I − P) G' R⁻¹) are positive semidefinite
    (Eqs. 46, 48, 54), Condition II iff ‖R G' R⁻¹‖₂ ≤ 1 (Eqs. 39, 52, 56);
    neither depends on W's scale.  For W = Kp, θ_eᵀ W θ_es = θ_eᵀ Kp θ_es
    is the work the position torque Kp θ_es does along θ_e: Condition I then
    says that torque never pushes against the error.

    The projectors take ``policy``'s rank threshold (the controller's;
    None: ``DEFAULT_POLICY``'s; a number: that rcond) relative to σ_max(J R⁻¹),
    as the controller's mappings do, without damping (they are the paper's
    projectors; G carries the controller's damping).
    (``kinematic_stability_conditions_many`` at one configuration.)"""
    return kinematic_stability_conditions_many([G], [J], S, null_space_gain, policy, joint_metric)[0]


def kinematic_stability_conditions_many(mappings, jacobians, S, null_space_gain=None, policy=None,
                                        joint_metric=None) -> list[KinematicStabilityConditions]:
    """``kinematic_stability_conditions`` at each (G, J) of a sweep with
    one S: the projectors one at a time, the eigenvalues and norms of all
    of them in one stacked call each."""
    S = np.asarray(S, dtype=float)
    exact = as_policy(policy).undamped
    factor = joint_metric_factor(joint_metric)          # (R, R⁻¹) once; None: Euclidean, y = θ
    products, complements, gains = [], [], []
    for G, J in zip(mappings, jacobians):
        G = np.asarray(G, dtype=float)
        J = np.asarray(J, dtype=float)
        P = selected_pseudoinverse(J, S, exact, factor) @ (S @ J)       # range_projector, Eq. 45
        full = G
        if null_space_gain is not None:
            N = null_space_projector(J, None, exact, factor)
            full = full + N @ np.asarray(null_space_gain, dtype=float)
        full_y, P_y = (full, P) if factor is None else (factor[0] @ full @ factor[1], factor[0] @ P @ factor[1])
        products.append(P_y @ full_y)
        complements.append((np.eye(J.shape[1]) - P_y) @ full_y)
        gains.append(full_y)
    if not gains:
        return []
    ranges, nulls = _min_symmetric_eigenvalues(np.array(products)), _min_symmetric_eigenvalues(np.array(complements))
    norms = np.linalg.norm(np.array(gains), 2, axis=(1, 2))
    return [KinematicStabilityConditions(float(a), float(b), float(c)) for a, b, c in zip(ranges, nulls, norms)]


def kinematic_margins(mapping: str, J, S, policy, null_space_gain=None, joint_metric=None) -> np.ndarray:
    """[Condition I on range(P), Condition I on its complement, Condition II]
    margins for the position ``mapping`` at J, with z_θ = Z θ_e
    (``null_space_gain`` Z; None: z_θ = 0), in the controller's
    ``joint_metric`` W (None: Euclidean) (see the module doc)."""
    G = closed_loop_joint_mapping(mapping, J, S, policy, joint_metric)
    conditions = kinematic_stability_conditions(G, J, S, null_space_gain, policy, joint_metric)
    return np.array([conditions.condition_I_range, conditions.condition_I_null, 1.0 - conditions.condition_II_gain])


class KinematicStabilityMonitor(LeafSystem):
    """Observes the controller's ``jacobian`` and outputs the margins of
    Conditions I and II (see the module doc); it feeds nothing back.  For a
    controller whose constraint frame moves with the tool it also reads S_W
    on ``selection`` (the loop's ``selection`` output).

    .. pydrake_system::

        name: KinematicStabilityMonitor
        input_ports:
        - jacobian
        - selection (optional)
        output_ports:
        - kinematic_margins
    """

    def __init__(self, controller, null_space_gain=None):
        super().__init__()
        self.mapping, self.selection, self.policy = controller.position_mapping, controller.selection, controller.policy
        self.joint_metric = controller.joint_metric
        self.null_space_gain = None if null_space_gain is None else np.asarray(null_space_gain, dtype=float)
        self.task_size, self.num_joints = controller.task_size, controller.num_joints
        self._jacobian = self.DeclareVectorInputPort("jacobian", self.task_size * self.num_joints)
        self._selection = (self.DeclareVectorInputPort("selection", self.task_size ** 2)
                           if controller.moving_frame else None)
        self.DeclareVectorOutputPort("kinematic_margins", 3, self._calc)

    def _calc(self, context, output):
        J = self._jacobian.Eval(context).reshape(self.task_size, self.num_joints)
        S = self.selection if self._selection is None else flat_matrix(self._selection, context, self.task_size)
        output.SetFromVector(self.margins([J], [S])[0])

    def margins(self, jacobians, selections) -> np.ndarray:
        """The output at each (J, S_W) of a sequence (rows: samples):
        ``kinematic_margins``, with the eigenvalues and norms of samples
        that share one S computed in one stacked call."""
        out = np.zeros((len(jacobians), 3))
        groups: dict = {}
        for k, S in enumerate(selections):
            groups.setdefault(np.asarray(S, dtype=float).tobytes(), (np.asarray(S, dtype=float), []))[1].append(k)
        for S, samples in groups.values():
            Js = [np.asarray(jacobians[k], dtype=float) for k in samples]
            Gs = [closed_loop_joint_mapping(self.mapping, J, S, self.policy, self.joint_metric) for J in Js]
            conditions = kinematic_stability_conditions_many(Gs, Js, S, self.null_space_gain, self.policy,
                                                             self.joint_metric)
            for k, c in zip(samples, conditions):
                out[k] = (c.condition_I_range, c.condition_I_null, 1.0 - c.condition_II_gain)
        return out
