"""Equilibria of a closed loop: Newton's method on the residual the
linearizer evaluates (``solve_equilibrium``), and the error that says there
is none near the start (``NoEquilibriumError``)."""

from __future__ import annotations

import numpy as np

class NoEquilibriumError(ValueError):
    """Newton's method found no equilibrium (``solve_equilibrium``): a
    property of the loop at that configuration (out of reach, singular), not
    a bug or bad input, which raise other errors.  ``residual``: the largest
    |r(x)| where Newton stopped (None where it did not run: out of reach)."""

    def __init__(self, message: str, residual: float | None = None):
        super().__init__(message)
        self.residual = residual



DIVERGED_RESIDUAL = 1e6      # of the first residual: Newton has left the equilibrium's basin


def solve_equilibrium(linearizer, state, inputs: dict, tolerance: float = 1e-9,
                      max_iterations: int = 40, with_matrix: bool = False):
    """Newton's method on the residual r(x) = ẋ (continuous) or x⁺ − x
    (discrete) from ``state``, each step the minimum-norm solution of
    (∂r/∂x) δx = −r with the Jacobian from the AutoDiffXd linearization (so a
    manifold of equilibria keeps the starting value along it).  Raises
    ``NoEquilibriumError`` (a ValueError) if it does not converge.  ``with_matrix``: returns (x, A),
    A the state matrix at x (``state_matrix``), from the last evaluation."""
    x = np.asarray(state, dtype=float).copy()
    linearizer._fix_inputs(inputs)
    scale = None
    identity = np.eye(linearizer.num_states) if linearizer.discrete else 0.0
    for _ in range(max_iterations):
        linearizer._set_state(x)
        residual, A = linearizer._evaluate()
        scale = scale or max(1.0, np.max(np.abs(residual)))
        if np.max(np.abs(residual)) < tolerance * scale:
            return (x, A) if with_matrix else x
        if np.max(np.abs(residual)) > DIVERGED_RESIDUAL * scale:
            break                                   # Newton is running away: no equilibrium near here
        if not np.all(np.isfinite(residual)) or not np.all(np.isfinite(A)):
            break                                   # diverged: Newton left the region the loop is defined in
        try:
            x = x - np.linalg.lstsq(A - identity, residual, rcond=1e-12)[0]
        except np.linalg.LinAlgError:               # (the SVD of a non-finite step)
            break
    largest = float(np.max(np.abs(residual)))
    raise NoEquilibriumError(f"no equilibrium found near the start (residual {largest:.2e})", residual=largest)