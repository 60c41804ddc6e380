"""Wall-slide: the An & Hollerbach arm presses 10 N on a wall while its tip
slides 0.2 m along it and back, every scheme side by side.

The arm starts at θ = (0°, 75°), where the free-space analysis finds the
original J⁻¹SJ formulation unstable.  Prints each scheme's figures of merit
(contact kept or lost, steady force error, tracking RMS, overshoot, peak
torque: the table of ``hybrid-drake simulate``), writes a plot (normal
force, tangential position, joint angles) and, with ``--json``, JSON.

    python examples/wall_slide.py [--schemes stable,zhang-paul] [--duration 5] [--plot wall_slide.png]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hybrid_drake.application.formatting import wrote
from hybrid_drake.application.tables import task_table
from hybrid_drake.drake_messages import drake_messages
from hybrid_drake.diagrams import SCHEMES
from hybrid_drake.plotting import plot_task_results
from hybrid_drake.progress import Progress
from hybrid_drake.tasks.contact_tasks import TaskSimulation, build_task_simulation, make_task, run_task


def build_wall_slide(scheme: str, force: float = 10.0, duration: float = 5.0, engine: str = "fused",
                     **task_options) -> TaskSimulation:
    """The wall-slide diagram for ``scheme``: handles to the closed loop,
    its simulator and loggers (``engine``: the controller's)."""
    return build_task_simulation(make_task("wall-slide", force=force, duration=duration, **task_options), scheme,
                                 engine=engine)


def main(argv=None) -> list:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--schemes", default=",".join(SCHEMES),
                        help="comma list of schemes (default: %(default)s)")
    parser.add_argument("--duration", type=float, default=5.0,
                        help="seconds of the task's timeline to simulate (default: %(default)s)")
    parser.add_argument("--force", type=float, default=10.0, help="desired normal force f_d, N (default: %(default)s)")
    parser.add_argument("--plot", default="wall_slide.png", metavar="PATH",
                        help="the runs' figure, PNG/PDF/SVG (default: %(default)s)")
    parser.add_argument("--json", default=None, metavar="PATH",
                        help="also write the runs' figures of merit and time series as JSON (default: none)")
    parser.add_argument("--engine", default="fused", choices=("blocks", "fused"),
                        help="the controller's engine: the fused tick or the figure's block diagram, the same law "
                             "(default: %(default)s)")
    args = parser.parse_args(argv)
    results = []
    with drake_messages():
        for scheme in args.schemes.split(","):
            simulation = build_wall_slide(scheme, args.force, args.duration, args.engine)
            results.append(run_task(simulation, progress=Progress(f"wall-slide {scheme}")))
        print("\n".join(task_table(results)))
        wrote(plot_task_results(results, args.plot, f"wall-slide, f_d = {args.force:g} N"))
        if args.json:
            Path(args.json).write_text(json.dumps([r.to_json() for r in results]))
            wrote(args.json)
    return results


if __name__ == "__main__":
    main()
