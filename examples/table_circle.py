"""Table circle: the 7-joint Franka Panda presses 15 N down on a table
while its spherical tool traces a circle of 10 cm diameter, orientation
held — 6-DOF task rows [ω; v], force along the table's normal, every other
row position controlled.  ``--task incline-circle`` does the same on a
surface tilted 30° about the world y axis.

Each scheme is simulated at 1 kHz and its in-contact loop linearized, as
simulated, at points around the circle (largest |z|).  Writes a plot of the
runs.

    python examples/table_circle.py [--task table-circle] [--schemes stable,generalized,operational-space]
        [--duration 5] [--samples 5] [--plot table_circle.png]
"""

from __future__ import annotations

import argparse

from hybrid_drake.analysis.stability import contact_stability
from hybrid_drake.application.formatting import wrote
from hybrid_drake.application.tables import task_table
from hybrid_drake.drake_messages import drake_messages
from hybrid_drake.plotting import plot_task_results
from hybrid_drake.progress import Progress
from hybrid_drake.text import counted
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task


def main(argv=None) -> tuple[list, list]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="table-circle", choices=("table-circle", "incline-circle"),
                        help="the flat table or the surface tilted 30° about y (default: %(default)s)")
    parser.add_argument("--schemes", default="stable,generalized,operational-space",
                        help="comma list of schemes (default: %(default)s)")
    parser.add_argument("--duration", type=float, default=5.0,
                        help="seconds of the task's timeline to simulate (default: %(default)s)")
    parser.add_argument("--samples", type=int, default=5,
                        help="equilibria around the circle for the analysis (default: %(default)s)")
    parser.add_argument("--plot", default="table_circle.png", metavar="PATH",
                        help="the runs' figure, PNG/PDF/SVG (default: %(default)s)")
    parser.add_argument("--engine", default="fused", choices=("blocks", "fused"),
                        help="the controller's engine: the fused tick or the figure's block diagram, the same law "
                             "(default: %(default)s)")
    args = parser.parse_args(argv)
    task = make_task(args.task, "panda", duration=args.duration)
    analysis_task = make_task(args.task, "panda", friction=0.0)        # the analysis is frictionless (docs/tasks.md)
    results, analyses = [], []
    with drake_messages():
        for scheme in args.schemes.split(","):
            results.append(run_task(build_task_simulation(task, scheme, engine=args.engine),
                                    progress=Progress(f"{args.task} {scheme}")))
            analyses.append(contact_stability(analysis_task, scheme, samples=args.samples))
        print("\n".join(task_table(results)))
        for scheme, stability in zip(args.schemes.split(","), analyses):
            print(f"{scheme}: 1 ms loop in contact, largest |z| {stability.max_abs_z.max():.6f} "
                  f"at {counted(args.samples, 'point')} around the circle")
        wrote(plot_task_results(results, args.plot, f"{args.task}, Panda, f_d = {task.force:g} N"))
    return results, analyses


if __name__ == "__main__":
    main()
