"""Stretch: the tip presses 10 N on a wall through the base's axis while its
reference slides radially outward to 5 mm beyond full reach, so (SJ)⁺ meets
the stretched singularity in the position-controlled direction.

The stable scheme runs twice, side by side in one plot: with the rank
threshold alone (no damping) and with the default policy (damping that grows
only near the singularity).  Prints each run's peak joint speed and torque.

    python examples/stretch.py [--duration 4] [--plot stretch.png]
"""

from __future__ import annotations

import argparse
import dataclasses

from hybrid_drake.application.formatting import wrote
from hybrid_drake.application.tables import task_table
from hybrid_drake.drake_messages import drake_messages

from hybrid_drake.plotting import plot_task_results
from hybrid_drake.progress import Progress
from hybrid_drake.blocks.pseudoinverse import DEFAULT_POLICY, UNDAMPED, SingularityPolicy
from hybrid_drake.tasks.contact_tasks import TaskSimulation, build_task_simulation, make_task, run_task


def build_stretch(policy: SingularityPolicy, force: float = 10.0, duration: float = 4.0,
                  engine: str = "fused") -> TaskSimulation:
    """The stretch diagram of the stable scheme under ``policy`` (``engine``: the controller's)."""
    return build_task_simulation(make_task("stretch", force=force, duration=duration), "stable", policy=policy,
                                 engine=engine)


def main(argv=None) -> list:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=4.0,
                        help="seconds of the task's timeline to simulate (default: %(default)s)")
    parser.add_argument("--force", type=float, default=10.0, help="desired normal force f_d, N (default: %(default)s)")
    parser.add_argument("--plot", default="stretch.png", metavar="PATH",
                        help="both runs' figure, PNG/PDF/SVG (default: %(default)s)")
    parser.add_argument("--engine", default="fused", choices=("blocks", "fused"),
                        help="the controller's engine: the fused tick or the figure's block diagram, the same law "
                             "(default: %(default)s)")
    args = parser.parse_args(argv)
    results = []
    with drake_messages():
        for label, policy in (("undamped", UNDAMPED), ("damped", DEFAULT_POLICY)):   # damped: the default policy
            result = run_task(build_stretch(policy, args.force, args.duration, args.engine),
                              progress=Progress(f"stretch {label}"))
            results.append(dataclasses.replace(result, scheme=f"stable {label}"))
        print("\n".join(task_table(results)))
        for result in results:
            print(f"{result.scheme}: peak joint speed {result.peak_joint_speed:.2f} rad/s")
        wrote(plot_task_results(results, args.plot, f"stretch to 5 mm beyond reach, f_d = {args.force:g} N"))
    return results


if __name__ == "__main__":
    main()
