"""Approach: free-space approach under force control, impact, force
regulation, then the wall is taken away (contact loss).

The stable scheme stays bounded and comes to rest: after the wall is taken
away its force law re-approaches at 0.05 m/s for 0.05 m, then gives up and
only damps.  Prints each scheme's figures of merit (the table of
``hybrid-drake simulate``) and final joint speed, and writes a plot.

    python examples/approach.py [--schemes stable] [--duration 4] [--plot approach.png]
"""

from __future__ import annotations

import argparse

from hybrid_drake.application.formatting import wrote
from hybrid_drake.application.tables import task_table
from hybrid_drake.drake_messages import drake_messages

from hybrid_drake.plotting import plot_task_results
from hybrid_drake.progress import Progress
from hybrid_drake.tasks.contact_tasks import TaskSimulation, build_task_simulation, make_task, run_task


def build_approach(scheme: str, force: float = 10.0, duration: float = 4.0, gap: float = 0.03,
                   engine: str = "fused") -> TaskSimulation:
    """The approach diagram for ``scheme`` (the wall is removed at 0.6 of
    the duration by the task's event; ``engine``: the controller's)."""
    return build_task_simulation(make_task("approach", force=force, duration=duration, gap=gap), scheme,
                                 engine=engine)


def main(argv=None) -> list:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--schemes", default="stable,zhang-paul", help="comma list of schemes (default: %(default)s)")
    parser.add_argument("--duration", type=float, default=4.0,
                        help="seconds of the task's timeline to simulate; the wall goes at 0.6 of it "
                             "(default: %(default)s)")
    parser.add_argument("--force", type=float, default=10.0, help="desired normal force f_d, N (default: %(default)s)")
    parser.add_argument("--gap", type=float, default=0.03, help="start distance from the wall, m (default: %(default)s)")
    parser.add_argument("--plot", default="approach.png", metavar="PATH",
                        help="the runs' figure, PNG/PDF/SVG (default: %(default)s)")
    parser.add_argument("--engine", default="fused", choices=("blocks", "fused"),
                        help="the controller's engine: the fused tick or the figure's block diagram, the same law "
                             "(default: %(default)s)")
    args = parser.parse_args(argv)
    results = []
    with drake_messages():
        for scheme in args.schemes.split(","):
            results.append(run_task(build_approach(scheme, args.force, args.duration, args.gap, args.engine),
                                    progress=Progress(f"approach {scheme}")))
        print("\n".join(task_table(results)))
        for result in results:
            print(f"{result.scheme}: final joint speed {result.final_joint_speed:.3g} rad/s")
        wrote(plot_task_results(results, args.plot, f"approach and contact loss, f_d = {args.force:g} N"))
    return results


if __name__ == "__main__":
    main()
