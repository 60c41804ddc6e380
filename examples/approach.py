"""Approach: free-space approach under force control, impact, force
regulation, then the wall is taken away (contact loss).

The stable scheme stays bounded and comes to rest.

    python examples/approach.py [--schemes stable] [--duration 4] [--plot approach.png]
"""

from __future__ import annotations

import argparse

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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--schemes", default="stable,zhang-paul")
    parser.add_argument("--duration", type=float, default=4.0)
    parser.add_argument("--force", type=float, default=10.0)
    parser.add_argument("--gap", type=float, default=0.03, help="start distance from the wall (m)")
    parser.add_argument("--plot", default="approach.png")
    parser.add_argument("--engine", default="fused", choices=("blocks", "fused"),
                        help="the controller's engine (the same law; blocks is the figure's diagram)")
    args = parser.parse_args(argv)
    results = []
    for scheme in args.schemes.split(","):
        result = run_task(build_approach(scheme, args.force, args.duration, args.gap, args.engine),
                          progress=Progress(f"approach {scheme}"))
        print(f"{scheme:<14} diverged={result.diverged} {result.reason} overshoot "
              f"{100 * result.force_overshoot_rel:.3g}% final joint speed {result.final_joint_speed:.3g} rad/s")
        results.append(result)
    plot_task_results(results, args.plot, f"approach and contact loss, f_d = {args.force:g} N")
    return results


if __name__ == "__main__":
    main()
