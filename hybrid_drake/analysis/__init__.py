"""Stability by linearization of the very loop that runs: continuous and
discrete closed loops (``linearization``), in contact along a task's path
(``stability``), and the paper's Appendix B in closed form for checking
(``an_hollerbach``)."""

from hybrid_drake.analysis.linearization import (ClosedLoopLinearizer, Eigenanalysis, RootLocus,  # noqa: F401
                                                 instability_onset, kinematic_stability_conditions, root_locus,
                                                 solve_equilibrium, theorem_residuals)
