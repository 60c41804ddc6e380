"""The scalar types of the scalar-convertible (TemplateSystem) blocks.

Double for simulation, AutoDiffXd for linearization.  Symbolic (Expression)
is left out on purpose: the blocks branch on numerical rank, which a symbolic
scalar cannot give; Drake then assumes direct feedthrough where it cannot
prove otherwise.
"""

from __future__ import annotations

from pydrake.autodiffutils import AutoDiffXd

SCALAR_TYPES = [float, AutoDiffXd]
