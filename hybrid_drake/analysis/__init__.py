"""Stability by linearization of the very loop that runs: continuous and
discrete closed loops (``linearization``), in contact along a task's path
(``stability``), and the paper's Appendix B in closed form for checking
(``an_hollerbach``)."""

from hybrid_drake.analysis.linearization import ClosedLoopLinearizer, instability_onset, root_locus, theorem_residuals  # noqa: F401
from hybrid_drake.analysis.eigenanalysis import Eigenanalysis, RootLocus  # noqa: F401
from hybrid_drake.blocks.stability_monitor import kinematic_stability_conditions  # noqa: F401
from hybrid_drake.analysis.equilibrium import solve_equilibrium  # noqa: F401
