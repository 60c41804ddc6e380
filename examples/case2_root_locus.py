"""An & Hollerbach's Case 2 in free space: Drake's linearization of the
closed loop of each scheme over θ2, and the θ2 where J⁻¹SJ turns unstable.

The two-link arm of the paper's Appendix B, θ1 = 0, x force controlled and
y position controlled (S = diag(0, 1)), Kp = (2500, 400), Kv = (300, 30).
For J⁻¹SJ (Zhang–Paul, Figure 2) and (SJ)⁺ (the stable scheme, Figure 4)
prints the largest real part of the closed-loop roots over θ2 from 90° to
70°, and the θ2 at which J⁻¹SJ's root crosses into the right half plane
(bisected on the linearization: 79.68°); plots J⁻¹SJ's root locus.

    python examples/case2_root_locus.py [--points 201] [--plot case2.png]
"""

from __future__ import annotations

import argparse

import numpy as np

from hybrid_drake.application.formatting import wrote
from hybrid_drake.drake_messages import drake_messages
from hybrid_drake.analysis.linearization import ClosedLoopLinearizer, instability_onset, root_locus
from hybrid_drake.diagrams import CASE2_SELECTION, BuildClosedLoop, HybridGains
from hybrid_drake.plotting import plot_root_locus


def build_case2(scheme: str) -> ClosedLoopLinearizer:
    """The free-space closed loop of ``scheme`` with Case 2's S and gains,
    converted to AutoDiffXd once."""
    return ClosedLoopLinearizer(BuildClosedLoop(scheme, CASE2_SELECTION, HybridGains()))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=201,
                        help="θ2 samples from 90° to 70°, ends included (default: %(default)s)")
    parser.add_argument("--plot", default="case2.png", metavar="PATH",
                        help="the J⁻¹SJ root locus, PNG/PDF/SVG (default: %(default)s)")
    args = parser.parse_args(argv)
    theta2 = np.linspace(90.0, 70.0, args.points)
    worst = {}
    with drake_messages():
        for scheme in ("zhang-paul", "stable"):
            linearizer = build_case2(scheme)
            locus = root_locus(linearizer, [np.radians([0.0, t]) for t in theta2])
            worst[scheme] = float(np.max(locus.max_real_parts))
            print(f"{scheme:<12} largest real part over θ2 ∈ [70°, 90°]: {worst[scheme]:+.4f} 1/s")
            if scheme == "zhang-paul":
                onset = instability_onset(linearizer, lambda t: np.radians([0.0, t]), 90.0, 70.0)
                print(f"J⁻¹SJ turns unstable at θ2 = {onset:.3f}°")
                worst["onset_deg"] = onset
                zhang_paul = locus
        wrote(plot_root_locus(zhang_paul, theta2, args.plot, "J⁻¹SJ, θ2 90°→70° (Drake linearization)",
                              onset=worst["onset_deg"]))
    return worst


if __name__ == "__main__":
    main()
