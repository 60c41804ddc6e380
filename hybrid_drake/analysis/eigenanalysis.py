"""A closed loop's eigenvalues at its equilibria, as records: one
``Eigenanalysis`` per configuration (the deflated roots, the structural
ones, the singularity damping there), a ``RootLocus`` over a sweep, the
verdict on the boundary (``stability_verdict``) and their JSON
(``analyses_json``) with its one-line notes (``damping_summary``,
``deflation_summary``).  ``linearization`` computes them; this module only
holds and reports them."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from hybrid_drake.text import counted

DEFLATION_TOLERANCE = 1e-6    # largest relative residual of an invariant subspace that is deflated
MARGINAL_RATE = 1e-6      # 1/s: a largest real part this close to zero is on the boundary
MARGINAL_ABS_Z = 1e-5     # a largest |z| this close to 1 is on the unit circle (eigenvalue round-off near z = 1)


def stability_verdict(value: float, discrete: bool) -> str:
    """``stable``, ``unstable`` or ``marginal`` for a loop's worst root:
    ``value`` its largest |z| (``discrete``) or its largest real part
    (1/s).  Marginal: |value − 1| ≤ MARGINAL_ABS_Z (discrete) or |value| ≤
    MARGINAL_RATE (continuous), a root on the boundary to round-off (e.g.
    an undeflated self-motion of a redundant arm, whose |z| comes out as
    1 ± 1e-6); ``none`` for NaN (no roots but structural ones)."""
    if not np.isfinite(value):
        return "none"
    boundary, tolerance = (1.0, MARGINAL_ABS_Z) if discrete else (0.0, MARGINAL_RATE)
    if abs(value - boundary) <= tolerance:
        return "marginal"
    return "unstable" if value > boundary else "stable"


@dataclass
class Eigenanalysis:
    """Closed-loop eigenvalues at one equilibrium.

    ``roots`` are the eigenvalues of the deflated system, ``structural`` the
    ones on the known invariant subspace (see the module doc).  For a discrete
    loop (``time_step`` h > 0) both are z-plane values; ``s_plane`` gives
    ln(z)/h.  ``max_real_part`` is that of the (s-plane) roots, ``max_abs_z``
    the largest |z| (discrete only).  ``invariant_residual``: the invariant
    subspace's residual (``deflation_residual`` in the JSON);
    ``deflation_skipped``: it exceeded ``DEFLATION_TOLERANCE``, so nothing was
    deflated.  ``damping_lambda``: the λ the controller's damped inverse
    applied at this configuration (0: none; units of the controller's
    ``damping_units``).  ``coupled_directions``: how many candidate
    undriven directions the loop does reach (``deflation_coupled`` in the
    JSON; their roots are among ``roots``).  (An analysis is a record: its
    ``max_real_part`` and ``verdict`` are computed once.)
    """

    roots: np.ndarray
    structural: np.ndarray
    time_step: float = 0.0
    jacobian: np.ndarray | None = None
    invariant_residual: float = 0.0
    deflation_skipped: bool = False
    damping_lambda: float = 0.0
    coupled_directions: int = 0

    @property
    def damping_active(self) -> bool:
        return self.damping_lambda > 0.0

    @property
    def deflation(self) -> str:
        """``deflated`` (every candidate direction), ``partial`` (some
        candidates are reached by the loop: ``coupled_directions``), ``none``
        (nothing to deflate) or ``skipped`` (residual above the tolerance)."""
        if self.deflation_skipped:
            return "skipped"
        if not self.structural.size:
            return "none"
        return "partial" if self.coupled_directions else "deflated"

    @property
    def eigenvalues(self) -> np.ndarray:
        return np.concatenate([self.roots, self.structural])

    @property
    def num_structural(self) -> int:
        return int(self.structural.size)

    @property
    def discrete(self) -> bool:
        return self.time_step > 0

    def to_s_plane(self, z) -> np.ndarray:
        z = np.asarray(z, dtype=complex)
        if not self.discrete:
            return z
        with np.errstate(divide="ignore", invalid="ignore"):      # z = 0 (a delay's roots): −inf
            return np.log(z) / self.time_step

    @property
    def s_plane_roots(self) -> np.ndarray:
        return self.to_s_plane(self.roots)

    @functools.cached_property
    def max_real_part(self) -> float:
        roots = self.s_plane_roots
        return float(np.max(roots.real)) if roots.size else float("nan")

    @property
    def max_abs_z(self) -> float:
        if not self.discrete:
            return float("nan")
        return float(np.max(np.abs(self.roots))) if self.roots.size else float("nan")

    @property
    def stable(self) -> bool:
        """All roots in the open left half plane (inside the unit circle)."""
        if self.discrete:
            return self.max_abs_z < 1.0
        return self.max_real_part < 0.0

    @functools.cached_property
    def verdict(self) -> str:
        """``stable``, ``unstable``, or ``marginal`` when the worst root is on
        the boundary to round-off: the largest real part within
        MARGINAL_RATE of zero, or (discrete) the largest |z| within
        MARGINAL_ABS_Z of 1 (``stability_verdict``)."""
        if abs(self.max_real_part) <= MARGINAL_RATE:
            return "marginal"
        verdict = stability_verdict(self.max_abs_z if self.discrete else self.max_real_part, self.discrete)
        if verdict == "none":           # no roots but structural ones: as ``stable`` says
            return "stable" if self.stable else "unstable"
        return verdict

    def to_json(self) -> dict:
        data = {"eigenvalues": _pairs(self.eigenvalues), "structural_zeros": _pairs(self.structural),
                "max_real_part": self.max_real_part, "deflation": self.deflation,
                "deflation_residual": self.invariant_residual, "deflation_coupled": self.coupled_directions,
                "damping_active": self.damping_active,
                "damping_lambda": self.damping_lambda}
        if self.discrete:
            data["s_plane_eigenvalues"] = _pairs(self.to_s_plane(self.eigenvalues))
            data["max_abs_z"] = self.max_abs_z
        return data


@dataclass
class RootLocus:
    """Eigenvalues of a closed loop over a sweep of configurations."""

    scheme: str
    configurations: np.ndarray            # joint angles, rad, one row each
    analyses: list = field(default_factory=list)
    conditions: list = field(default_factory=list)     # KinematicStabilityConditions, if asked for
    damping_units: str | None = None                   # of each analysis' damping_lambda

    @property
    def max_real_parts(self) -> np.ndarray:
        return np.array([a.max_real_part for a in self.analyses])

    def to_json(self, theta1_deg: float | None = None, theta2_deg: Sequence[float] | None = None, *,
                robot: str | None = None, joint: str | None = None,
                joint_values_deg: Sequence[float] | None = None,
                configuration_deg: Sequence[Sequence[float]] | None = None) -> dict:
        """The JSON of a locus.  ``theta1_deg``, ``theta2_deg``: a two-link
        θ2 sweep's fields (the paper's figures).  ``robot``, ``joint`` (its
        name), ``joint_values_deg``: a sweep of any joint of any arm, with
        ``configuration_deg`` every joint's angle per point (degrees;
        default: ``configurations`` converted).  Both may be given: a
        two-link θ2 sweep then has every field."""
        general = {}
        if robot is not None:
            configuration_deg = np.degrees(self.configurations) if configuration_deg is None else configuration_deg
            general = {"robot": str(robot), "joint": str(joint),
                       "joint_values_deg": np.asarray(joint_values_deg, dtype=float).reshape(-1).tolist(),
                       "configuration_deg": np.asarray(configuration_deg, dtype=float).tolist()}
        theta = {} if theta1_deg is None else {"theta1_deg": float(theta1_deg),
                                               "theta2_deg": np.asarray(theta2_deg, dtype=float).reshape(-1).tolist()}
        return {
            "scheme": self.scheme,
            **general,
            **theta,
            **analyses_json(self.analyses, self.damping_units),
            **({"condition_I": [c.condition_I for c in self.conditions],
                "condition_II": [c.condition_II for c in self.conditions]} if self.conditions else {}),
        }


def _pairs(values) -> list:
    """[[re, im], ...] of complex values as plain floats (one list per
    analysis for a list of equally long arrays), built by numpy in one go."""
    values = np.asarray(values, dtype=complex)
    return np.stack([values.real, values.imag], axis=-1).tolist()


def _pairs_each(arrays) -> list:
    """``_pairs`` of each array: one stacked conversion when they are all
    the same length."""
    if len({a.size for a in arrays}) <= 1:
        return _pairs(np.array(arrays, dtype=complex))
    return [_pairs(a) for a in arrays]


def analyses_json(analyses, damping_units: str | None = None) -> dict:
    """Per-configuration lists of each ``Eigenanalysis.to_json`` key and of
    the verdicts (``verdicts``: ``Eigenanalysis.verdict``), plus
    ``time_step``, the units of ``damping_lambda`` (if given) and the notes
    of ``damping_summary`` and ``deflation_summary`` (null when there is
    nothing to say).  Built column by column (the same values as
    ``to_json`` per analysis)."""
    if not analyses:
        data = {"eigenvalues": [], "structural_zeros": [], "max_real_part": []}
    else:
        eigenvalues = [a.eigenvalues for a in analyses]
        data = {"eigenvalues": _pairs_each(eigenvalues), "structural_zeros": _pairs_each([a.structural for a in analyses]),
                "max_real_part": [a.max_real_part for a in analyses],
                "deflation": [a.deflation for a in analyses],
                "deflation_residual": [a.invariant_residual for a in analyses],
                "deflation_coupled": [a.coupled_directions for a in analyses],
                "damping_active": [a.damping_active for a in analyses],
                "damping_lambda": [a.damping_lambda for a in analyses]}
        if analyses[0].discrete:
            data["s_plane_eigenvalues"] = _pairs_each([a.to_s_plane(e) for a, e in zip(analyses, eigenvalues)])
            data["max_abs_z"] = [a.max_abs_z for a in analyses]
    data["verdicts"] = [a.verdict for a in analyses]      # stable, marginal or unstable per configuration
    data["time_step"] = analyses[0].time_step if analyses else 0.0
    if damping_units is not None:
        data["damping_lambda_units"] = damping_units
    data["damping_note"] = damping_summary(analyses, damping_units)
    data["deflation_note"] = deflation_summary(analyses)
    return data


def damping_summary(analyses, units: str | None = None) -> str | None:
    """One line saying where the singularity policy's damping acted, or None
    where it acted nowhere."""
    lambdas = np.array([a.damping_lambda for a in analyses], dtype=float)
    active = int(np.count_nonzero(lambdas > 0))
    if not active:
        return None
    unit = f" {units}" if units else ""
    return (f"damping acted at {active} of {counted(lambdas.size, 'configuration')} (λ up to {lambdas.max():.3g}{unit}); "
            "the paper's undamped law differs there")


def deflation_summary(analyses) -> str | None:
    """One line saying where candidate undriven directions turned out to be
    reached by the loop (their roots stay among the roots) or deflation was
    skipped, or None."""
    notes = []
    coupled = [a for a in analyses if a.coupled_directions]
    if coupled:
        notes.append(f"at {len(coupled)} of {len(analyses)} configurations {sum(a.coupled_directions for a in coupled)} "
                     "joint directions that no feedback of the controller reaches are still reached by the loop "
                     "(friction at the tool, G(θ)'s change times a non-zero θ_e, a null-space posture's own modes): "
                     "not deflated, their roots are among the roots")
    skipped = [a for a in analyses if a.deflation_skipped]
    if skipped:
        worst = max(a.invariant_residual for a in skipped)
        notes.append(f"deflation skipped at {len(skipped)} of {counted(len(analyses), 'configuration')}: the joint directions "
                     f"no feedback reaches are not invariant under the loop (residual up to {worst:.2g} > "
                     f"{DEFLATION_TOLERANCE:g}), so their structural roots stay among the roots")
    return "; ".join(notes) or None
