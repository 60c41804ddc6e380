"""Torque redistribution in the null space (Eq. 36's z_τ): the redundant
three-link arm presses 10 N on a wall and slides along it, from an elbow-up
posture that loads its weak distal joints.  The generalized scheme runs
twice, its self-motion damped (z_θ = [0; −θ̇]): with z_τ = 0, and with the
effort-redistributing z_τ (``EffortRedistribution``), which steers the
self-motion to where the effort-limit-weighted joint torques are least.
Prints each run's force error, tracking and peak |τ_i|/τ_max,i, and plots
the ratios against time.

    python examples/torque_redistribution.py [--duration 5] [--plot torque_redistribution.png]
"""

from __future__ import annotations

import argparse
import dataclasses
import math

from hybrid_drake.application.formatting import format_percent, wrote
from hybrid_drake.drake_messages import drake_messages

from hybrid_drake.plotting import plot_effort_ratios
from hybrid_drake.progress import Progress
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

START_DEG = (-35.0, 64.0, 108.0)


def main(argv=None) -> list:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=5.0,
                        help="seconds of the wall-slide timeline to simulate (default: %(default)s)")
    parser.add_argument("--plot", default="torque_redistribution.png", metavar="PATH",
                        help="the effort ratios against time, PNG/PDF/SVG (default: %(default)s)")
    parser.add_argument("--engine", default="fused", choices=("blocks", "fused"),
                        help="the controller's engine: the fused tick or the figure's block diagram, the same law "
                             "(default: %(default)s)")
    args = parser.parse_args(argv)
    task = make_task("wall-slide", "three-link", duration=args.duration, start_deg=START_DEG)
    results, labels = [], ["z_τ = 0", "z_τ: effort redistribution"]
    with drake_messages():
        for label, z_tau in zip(labels, ("none", "effort")):
            simulation = build_task_simulation(task, "generalized", z_theta="damping", z_tau=z_tau,
                                               engine=args.engine)
            result = dataclasses.replace(run_task(simulation, progress=Progress(f"wall-slide {label}")),
                                         scheme=f"generalized, {label}")
            tracking = f"{1e3 * result.tracking_rms_m:.2f} mm" if math.isfinite(result.tracking_rms_m) else "–"
            print(f"{label:<27} force error {format_percent(result.force_error_steady_rel)}, tracking {tracking}, "
                  f"peak |τ_i|/τ_max,i {result.peak_effort_ratio.round(3).tolist()}, "
                  f"at the end {result.effort_ratio[-1].round(3).tolist()}")
            results.append(result)
        wrote(plot_effort_ratios(results, labels, args.plot,
                                 "three-link wall-slide: torques against the joints' effort limits"))
    return results


if __name__ == "__main__":
    main()
