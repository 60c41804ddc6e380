"""Wall-slide: the An & Hollerbach arm presses 10 N on a wall while its tip
slides 0.2 m along it and back, every scheme side by side.

The arm starts at θ = (0°, 75°), where the free-space analysis finds the
original J⁻¹SJ formulation unstable.  Writes a plot (normal force, tangential
position, joint angles) and JSON with the figures of merit.

    python examples/wall_slide.py [--schemes stable,zhang-paul] [--duration 5] [--plot wall_slide.png]
"""

from __future__ import annotations

import argparse
import json

from hybrid_drake.cli import format_percent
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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--schemes", default=",".join(SCHEMES))
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--force", type=float, default=10.0)
    parser.add_argument("--plot", default="wall_slide.png")
    parser.add_argument("--json", default=None)
    parser.add_argument("--engine", default="fused", choices=("blocks", "fused"),
                        help="the controller's engine (the same law; blocks is the figure's diagram)")
    args = parser.parse_args(argv)
    results = []
    for scheme in args.schemes.split(","):
        simulation = build_wall_slide(scheme, args.force, args.duration, args.engine)
        result = run_task(simulation, progress=Progress(f"wall-slide {scheme}"))
        lost = "-" if result.contact_lost is None else f"{result.contact_lost:.2f} s"
        print(f"{scheme:<14} diverged={result.diverged} contact lost {lost} force error "
              f"{format_percent(result.force_error_steady_rel)} tracking RMS {1e3 * result.tracking_rms_m:.3g} mm "
              f"overshoot {format_percent(result.force_overshoot_rel)}")
        results.append(result)
    plot_task_results(results, args.plot, f"wall-slide, f_d = {args.force:g} N")
    if args.json:
        with open(args.json, "w") as stream:
            json.dump([r.to_json() for r in results], stream)
    return results


if __name__ == "__main__":
    main()
