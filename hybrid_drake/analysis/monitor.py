"""Kinematic stability during a run: the margins of the paper's Conditions I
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

import numpy as np
from pydrake.systems.framework import LeafSystem

from hybrid_drake.analysis.linearization import kinematic_stability_conditions
from hybrid_drake.blocks.mappings import closed_loop_joint_mapping
from hybrid_drake.blocks.selection import flat_matrix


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
        output.SetFromVector(kinematic_margins(self.mapping, J, S, self.policy, self.null_space_gain,
                                               self.joint_metric))
