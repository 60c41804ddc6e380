"""Root loci as library calls: a sweep of one joint of any arm
(``root_locus_sweep``), the two-link arm's θ2 sweep (``theta2_sweep``) and
the paper's Figures 5 and 6 for An & Hollerbach's Case 2 (``reproduce``).

The command line (``hybrid-drake root-locus``, ``hybrid-drake reproduce``)
parses its arguments, calls these and prints or writes what they return;
everything they compute is here, so a script gets the same loci without the
CLI.  Each locus is the eigenanalysis of the free-space closed-loop diagram
(``ClosedLoopLinearizer``) at each configuration, with the paper's
Conditions I and II (Eqs. 44–56) there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np

from hybrid_drake.analysis.linearization import ClosedLoopLinearizer, instability_onset, root_locus
from hybrid_drake.analysis.eigenanalysis import RootLocus
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION, BuildClosedLoop, HybridGains


def sweep_configurations(joint: int, values_deg: Sequence[float], at_deg: Sequence[float]) -> list[list[float]]:
    """Every joint's angle (degrees) per point: ``at_deg`` with ``joint``
    (0-based) set to each of ``values_deg``."""
    rows = []
    for value in values_deg:
        row = [float(a) for a in at_deg]
        row[joint] = float(value)
        rows.append(row)
    return rows


@dataclass(frozen=True, eq=False)
class FreeSpaceLoop:
    """A free-space loop as a picklable value (``BuildClosedLoop``'s
    arguments): what a root locus's worker processes build their own
    linearizer from (``root_locus``'s ``rebuild``), under any start method."""

    scheme: str
    selection: np.ndarray
    gains: HybridGains
    robot: object
    time_step: float
    policy: object

    def linearizer(self) -> ClosedLoopLinearizer:
        return ClosedLoopLinearizer(BuildClosedLoop(self.scheme, self.selection, self.gains, robot=self.robot,
                                                    time_step=self.time_step, policy=self.policy))


def root_locus_sweep(scheme: str, robot, joint: int, values_deg: Sequence[float], at_deg: Sequence[float],
                     selection, kp, kv, progress=None, time_step: float = 0.0,
                     policy=None, workers: int = 1) -> tuple[ClosedLoopLinearizer, RootLocus]:
    """(linearizer, locus): the root locus of ``scheme``'s free-space loop
    around ``robot`` (a name or ``Robot``; its own task rows) over joint
    ``joint`` (0-based) at ``values_deg``, every other joint at ``at_deg``
    (degrees, one per joint; the swept entry is ignored), with Conditions I
    and II at each point.  ``selection``: S in the task rows (world axes);
    ``kp``, ``kv``: joint gains (N·m/rad, N·m·s/rad); ``time_step`` 0: the
    continuous loop, H > 0: the discrete loop at period H s; ``progress``: an
    object with ``start(total)`` and ``(done, total)`` calls
    (``hybrid_drake.progress.Progress``), or None; ``workers``: processes
    for a long sweep's linearizations (``root_locus``)."""
    loop = FreeSpaceLoop(scheme, selection, HybridGains(kp=kp, kv=kv), robot, time_step, policy)
    linearizer = loop.linearizer()
    configurations = [[math.radians(a) for a in row] for row in sweep_configurations(joint, values_deg, at_deg)]
    if progress is not None:
        progress.start(len(configurations))
    return linearizer, root_locus(linearizer, configurations, progress, conditions=True, workers=workers,
                                  rebuild=loop)


def theta2_sweep(scheme: str, theta1_deg: float, theta2_deg: Sequence[float], selection, kp, kv, progress=None,
                 time_step: float = 0.0, policy=None, workers: int = 1) -> tuple[ClosedLoopLinearizer, RootLocus]:
    """Root locus of ``scheme``'s closed loop over θ2 at fixed θ1 (degrees),
    continuous (``time_step`` 0) or the discrete loop at that period: the
    two-link arm's ``root_locus_sweep`` of its second joint."""
    return root_locus_sweep(scheme, "two-link", 1, theta2_deg, (theta1_deg, 0.0), selection, kp, kv, progress,
                            time_step, policy, workers)


FIGURE6_SPAN = (90.0, 70.0, 201)          # θ2 from, to (degrees), points: Figure 6
FIGURE5_SPAN = (-90.0, 90.0, 1801)        # Figure 5
REPRODUCE_RUNS = (  # (scheme, mapping, figure, θ2 span)
    ("zhang-paul", "J⁻¹SJ", "figure6", FIGURE6_SPAN),
    ("craig-raibert", "J⁻¹S", "figure6", FIGURE6_SPAN),
    ("stable", "(SJ)⁺", "figure5", FIGURE5_SPAN),
    ("generalized", "(SJ)⁺ + N z, z = 0", "figure5", FIGURE5_SPAN),
)
REPRODUCE_PLOTS = {
    ("zhang-paul", "figure6"): "Figure 6: θ_es = J⁻¹SJ θ_e (An & Hollerbach Case 2), θ2 90°→70°",
    ("stable", "figure5"): "Figure 5: θ_es = (SJ)⁺ x_e, θ2 −90°→90°",
}


@dataclass
class ReproducedLocus:
    """One scheme's locus of the paper's Figures 5–6 (Case 2, θ1 = 0).

    ``onset``: the θ2 (degrees) where the largest real part first crosses
    zero along the sweep, bisected (None if the sweep starts unstable or
    never is); ``plot_title``: the figure it is drawn as, or None."""

    scheme: str
    mapping: str
    figure: str
    theta2_deg: np.ndarray
    locus: RootLocus
    onset: float | None
    plot_title: str | None

    @property
    def max_real_part(self) -> float:
        return float(np.max(self.locus.max_real_parts))

    @property
    def at_theta2_deg(self) -> float:
        return float(self.theta2_deg[int(np.argmax(self.locus.max_real_parts))])

    @property
    def unstable_somewhere(self) -> bool:
        return bool(np.any(self.locus.max_real_parts >= 0.0))

    @property
    def conditions_met_fraction(self) -> float:
        return float(np.mean([c.satisfied for c in self.locus.conditions]))

    @property
    def theta2_range(self) -> str:
        return f"{self.theta2_deg[0]:g}°→{self.theta2_deg[-1]:g}°"

    def summary(self) -> dict:
        """The row of ``summary.json``."""
        return {"scheme": self.scheme, "mapping": self.mapping, "theta2_range": self.theta2_range,
                "max_real_part": self.max_real_part, "at_theta2_deg": self.at_theta2_deg,
                "unstable_from_theta2_deg": self.onset, "conditions_met_fraction": self.conditions_met_fraction}


def reproduce_total() -> int:
    """How many configurations ``reproduce`` linearizes (for a progress bar)."""
    return sum(span[2] for *_, span in REPRODUCE_RUNS)


def iter_reproduce(progress=None) -> Iterator[ReproducedLocus]:
    """The root loci of the paper's Figures 5 and 6, one scheme at a time as
    each is done (so a caller can write each before the next is computed):
    the four schemes on An & Hollerbach's Case 2 (S = diag[0, 1], Kp =
    diag[2500, 400], Kv = diag[300, 30], θ1 = 0), continuous loop.
    ``progress``: one report over the four loci (``Progress``, whose
    ``stage`` gives each its part), or None."""
    total, done = reproduce_total(), 0
    if progress is not None:
        progress.start(total)
    for scheme, mapping, figure, span in REPRODUCE_RUNS:
        theta2 = np.linspace(*span)
        stage = None if progress is None else progress.stage(done, total)
        linearizer, locus = theta2_sweep(scheme, 0.0, theta2, CASE2_SELECTION, CASE2_KP, CASE2_KV, stage)
        done += span[2]
        onset = None
        unstable = np.flatnonzero(locus.max_real_parts >= 0.0)
        if unstable.size and unstable[0] > 0:
            first = unstable[0]
            onset = instability_onset(linearizer, lambda t: np.radians([0.0, t]), theta2[first - 1], theta2[first])
        yield ReproducedLocus(scheme, mapping, figure, theta2, locus, onset, REPRODUCE_PLOTS.get((scheme, figure)))


def reproduce(progress=None) -> list[ReproducedLocus]:
    """Every locus of ``iter_reproduce``, in its order (zhang-paul,
    craig-raibert: Figure 6; stable, generalized: Figure 5)."""
    return list(iter_reproduce(progress))
