"""An & Hollerbach's Case 2 in free space: Drake's linearization of the
closed loop of each scheme over θ2, and the θ2 where J⁻¹SJ turns unstable.

    python examples/case2_root_locus.py [--points 201] [--plot case2.png]
"""

from __future__ import annotations

import argparse

import numpy as np

from hybrid_drake.analysis.linearization import ClosedLoopLinearizer, instability_onset, root_locus
from hybrid_drake.diagrams import CASE2_SELECTION, BuildClosedLoop, HybridGains
from hybrid_drake.plotting import plot_root_locus


def build_case2(scheme: str) -> ClosedLoopLinearizer:
    """The free-space closed loop of ``scheme`` with Case 2's S and gains,
    converted to AutoDiffXd once."""
    return ClosedLoopLinearizer(BuildClosedLoop(scheme, CASE2_SELECTION, HybridGains()))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=201)
    parser.add_argument("--plot", default="case2.png")
    args = parser.parse_args(argv)
    theta2 = np.linspace(90.0, 70.0, args.points)
    worst = {}
    for scheme in ("zhang-paul", "stable"):
        linearizer = build_case2(scheme)
        locus = root_locus(linearizer, [np.radians([0.0, t]) for t in theta2])
        worst[scheme] = float(np.max(locus.max_real_parts))
        print(f"{scheme:<12} largest real part over θ2 ∈ [70°, 90°]: {worst[scheme]:+.4f} 1/s")
        if scheme == "zhang-paul":
            onset = instability_onset(linearizer, lambda t: np.radians([0.0, t]), 90.0, 70.0)
            print(f"J⁻¹SJ turns unstable at θ2 = {onset:.3f}°")
            worst["onset_deg"] = onset
            plot_root_locus(locus, theta2, args.plot, "J⁻¹SJ, θ2 90°→70° (Drake linearization)")
    return worst


if __name__ == "__main__":
    main()
