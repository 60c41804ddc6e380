"""Null-space terms [I − J⁺J] z of the generalized scheme (Eqs. 35, 36).

N(J) = I − J⁺J projects an arbitrary joint vector z onto the null space of J,
so it moves neither the end effector (J N z = 0) nor the contact force.  It is
non-zero only for redundant arms (or a task with fewer rows than joints) and
at singular configurations.  The position term acts on z_θ (stacked with its
rate, like the errors), the torque term on z_τ, added at the torque sum.
"""

from __future__ import annotations

from hybrid_drake.blocks.mappings import JacobianMapping, null_space_projector
from hybrid_drake.blocks.pseudoinverse import SingularityPolicy

__all__ = ["NullSpaceProjection", "null_space_projector"]


def NullSpaceProjection(num_joints: int, task_size: int, num_stacked: int = 1,
                        policy: SingularityPolicy | None = None) -> JacobianMapping:
    """The block y = [I − J⁺J] z (Eq. 35 with z = z_θ, Eq. 36 with z = z_τ),
    applied to each of ``num_stacked`` stacked joint vectors.  Its ports are
    ``jacobian``, ``signal`` (z) and ``joint_signal``."""
    return JacobianMapping("null_space", num_joints, task_size, None, num_stacked, policy)
