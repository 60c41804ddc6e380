"""Benchmark: an 1801-point root locus of the full closed-loop diagram.

Per-configuration cost of Drake's linearization (diagram converted to
AutoDiffXd once per sweep) as a ratio to evaluating the analytic Eq. 57
eigenvalues with numpy, both measured in this run.  Goal: ≤ 6×.

With ``--cli`` it measures the command line's path end to end instead:
``hybrid-drake root-locus --theta2=-90:90:POINTS --json PATH`` (the build,
the AutoDiffXd conversion, the linearization, Conditions I and II, the JSON
and the summary) run in this process by ``hybrid_drake.cli.main``, and the
same command as a fresh process (interpreter start and imports included),
each per configuration against the analytic Eq. 57 (``an_hollerbach``),
interleaved so all see the same machine load.

    python benchmarks/root_locus.py [--scheme stable] [--points 1801] [--repeats 3] [--cli]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.analysis.linearization import ClosedLoopLinearizer, root_locus
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION, SCHEMES, BuildClosedLoop

GOAL = 6.0      # × the analytic Eq. 57 per configuration


def analytic_time(configurations, stable: bool) -> float:
    """Seconds per configuration of the analytic Eq. 57 eigenvalues."""
    start = time.perf_counter()
    for q in configurations:
        if stable or abs(np.sin(q[1])) > 1e-12:
            ah.eigenvalues(q[0], q[1], CASE2_SELECTION, CASE2_KP, CASE2_KV, stable)
    return (time.perf_counter() - start) / len(configurations)


def cli_arguments(scheme: str, points: int, json_path: Path) -> list[str]:
    return ["root-locus", "--scheme", scheme, f"--theta2=-90:90:{points}", "--json", str(json_path)]


def in_process_time(arguments: list[str], points: int) -> float:
    """Seconds per configuration of ``hybrid_drake.cli.main(arguments)`` (its output swallowed)."""
    from hybrid_drake.cli import main as cli_main

    start = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = cli_main(arguments)
    elapsed = time.perf_counter() - start
    if code != 0:
        raise SystemExit(f"root-locus exited {code}")
    return elapsed / points


def process_time(arguments: list[str], points: int) -> float:
    """Seconds per configuration of ``python -m hybrid_drake.cli`` as a new process."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "hybrid_drake.cli", *arguments], check=True, env=dict(os.environ),
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return (time.perf_counter() - start) / points


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scheme", default="stable", choices=list(SCHEMES))
    parser.add_argument("--points", type=int, default=1801)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cli", action="store_true",
                        help="measure hybrid-drake root-locus end to end (in this process and as a new one)")
    args = parser.parse_args(argv)

    theta2 = np.radians(np.linspace(-90.0, 90.0, args.points))
    configurations = [(0.0, t) for t in theta2]
    stable = SCHEMES[args.scheme].position_mapping == "selected_pseudoinverse"

    if args.cli:
        with tempfile.TemporaryDirectory() as folder:
            arguments = cli_arguments(args.scheme, args.points, Path(folder) / "locus.json")
            in_process, fresh, numpy_times = [], [], []
            for _ in range(args.repeats):      # interleaved, so all see the same machine load
                in_process.append(in_process_time(arguments, args.points))
                fresh.append(process_time(arguments, args.points))
                numpy_times.append(analytic_time(configurations, stable))
        cli, new_process, analytic = min(in_process), min(fresh), min(numpy_times)
        print(f"scheme {args.scheme}, {args.points} configurations, best of {args.repeats}")
        print(f"root-locus CLI (in process) per configuration: {cli * 1e6:8.1f} µs")
        print(f"root-locus CLI (new process) per configuration: {new_process * 1e6:7.1f} µs")
        print(f"numpy Eq. 57 per configuration:               {analytic * 1e6:8.1f} µs")
        print(f"ratio, CLI in process: {cli / analytic:.2f}x; as a new process: {new_process / analytic:.2f}x "
              f"(goal ≤ {GOAL:g}x)")
        return

    start = time.perf_counter()
    linearizer = ClosedLoopLinearizer(BuildClosedLoop(args.scheme))
    setup = time.perf_counter() - start

    drake_times, numpy_times = [], []
    for _ in range(args.repeats):      # interleaved, so both see the same machine load
        start = time.perf_counter()
        root_locus(linearizer, configurations)
        drake_times.append((time.perf_counter() - start) / args.points)
        numpy_times.append(analytic_time(configurations, stable))

    drake, analytic = min(drake_times), min(numpy_times)
    print(f"scheme {args.scheme}, {args.points} configurations, best of {args.repeats}")
    print(f"build + AutoDiffXd conversion (once): {setup * 1e3:8.1f} ms")
    print(f"Drake linearization per configuration: {drake * 1e6:8.1f} µs")
    print(f"numpy Eq. 57 per configuration:        {analytic * 1e6:8.1f} µs")
    print(f"ratio: {drake / analytic:.2f}x (goal ≤ {GOAL:g}x)")


if __name__ == "__main__":
    main()
