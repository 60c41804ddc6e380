"""Benchmark: an 1801-point root locus of the full closed-loop diagram.

Per-configuration cost of Drake's linearization (diagram converted to
AutoDiffXd once per sweep) as a ratio to evaluating the analytic Eq. 57
eigenvalues with numpy, both measured in this run.  Goal: ≤ 10×.

    python benchmarks/root_locus.py [--scheme stable] [--points 1801] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.analysis.linearization import ClosedLoopLinearizer, root_locus
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION, SCHEMES, BuildClosedLoop


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scheme", default="stable", choices=list(SCHEMES))
    parser.add_argument("--points", type=int, default=1801)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    theta2 = np.radians(np.linspace(-90.0, 90.0, args.points))
    configurations = [(0.0, t) for t in theta2]
    stable = SCHEMES[args.scheme].position_mapping == "selected_pseudoinverse"

    start = time.perf_counter()
    linearizer = ClosedLoopLinearizer(BuildClosedLoop(args.scheme))
    setup = time.perf_counter() - start

    drake_times, numpy_times = [], []
    for _ in range(args.repeats):      # interleaved, so both see the same machine load
        start = time.perf_counter()
        root_locus(linearizer, configurations)
        drake_times.append((time.perf_counter() - start) / args.points)
        start = time.perf_counter()
        for q in configurations:
            if stable or abs(np.sin(q[1])) > 1e-12:
                ah.eigenvalues(q[0], q[1], CASE2_SELECTION, CASE2_KP, CASE2_KV, stable)
        numpy_times.append((time.perf_counter() - start) / args.points)

    drake, analytic = min(drake_times), min(numpy_times)
    print(f"scheme {args.scheme}, {args.points} configurations, best of {args.repeats}")
    print(f"build + AutoDiffXd conversion (once): {setup * 1e3:8.1f} ms")
    print(f"Drake linearization per configuration: {drake * 1e6:8.1f} µs")
    print(f"numpy Eq. 57 per configuration:        {analytic * 1e6:8.1f} µs")
    print(f"ratio: {drake / analytic:.2f}x (goal ≤ 6x)")


if __name__ == "__main__":
    main()
