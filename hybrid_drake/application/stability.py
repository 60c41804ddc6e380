"""The in-contact stability analysis said in lines: a scheme's equilibria
along the path in one line (``stability_summary``) and the same gains
analysed at every corner of a box of worlds (``stability_corners``)."""

from __future__ import annotations

import numpy as np

from hybrid_drake.analysis.equilibrium import NoEquilibriumError
from hybrid_drake.application.formatting import format_abs_z, verdict_counts, worst
from hybrid_drake.application.world import with_sensor_faults
from hybrid_drake.text import counted


def stability_corners(make_world, box, scheme: str, gains, samples: int, time_step: float, policy, faults,
                      z_theta: str, constraint_frame: str) -> list:
    """``stability`` at every corner of the box (--stiffness-range, ...):
    the task in each corner's world (``make_world``, e.g. ``world_task``),
    the same gains; one line each, their records for the JSON."""
    from hybrid_drake.analysis.stability import contact_stability_regimes
    from hybrid_drake.studies.world_box import describe_world

    records = []
    for world in box.corners():
        task = make_world(world)
        with_sensor_faults(task, faults, time_step)
        try:
            regimes = contact_stability_regimes(task, scheme, samples, gains, time_step=time_step,
                                                policy=policy, z_theta=z_theta, constraint_frame=constraint_frame)
        except (NoEquilibriumError, RuntimeError) as error:
            print(f"{scheme} at ({describe_world(world)}): failed: {' '.join(str(error).split())}")
            records.append({"world": world, "verdict": "failed"})
            continue
        result = regimes.worst
        value = float(np.nanmax(result.max_abs_z if time_step > 0 else result.max_real_parts))
        print(f"{scheme} at ({describe_world(world)}): verdict {regimes.verdict}, "
              + (f"largest |z| {value:.6f}" if time_step > 0 else f"largest Re(s) {value:+.3g} 1/s"))
        records.append({"world": world, "verdict": regimes.verdict,
                        ("max_abs_z" if time_step > 0 else "max_real_part"): value})
    return records


def stability_summary(result, time_step: float, regime: str = "") -> str:
    """One line: a scheme's equilibria in contact, their verdicts, the
    largest root and where; the roots the verdict leaves out, said."""
    count = len(result.analyses)
    head = f"{result.scheme}: {counted(count, 'equilibrium')} in contact{verdict_counts(result.analyses)}"
    if regime:
        head += f", {regime}"
    index = worst(result.max_abs_z if time_step > 0 else result.max_real_parts)
    if index is None:
        return f"{head}, no roots besides structural ones"
    analysis = result.analyses[index]
    where = f"at s = {1e3 * result.path_positions[index]:.0f} mm ({analysis.verdict})"
    if time_step > 0:
        line = (f"{head}, {1e3 * time_step:g} ms loop, largest |z| {format_abs_z(analysis.max_abs_z)} "
                f"(ln|z|/h = {analysis.max_real_part:+.4g} 1/s) {where}")
    else:
        line = f"{head}, continuous loop, largest real part {analysis.max_real_part:+.4g} 1/s {where}"
    if result.verdict == "unresolved":        # stable at rest, the contact missed while sliding
        line += f"; {result.resolution.describe()}: verdict unresolved"
    from hybrid_drake.studies.tuning import undriven_directions

    undriven, reason = undriven_directions(result.task, result.scheme)
    if undriven:        # the verdict excludes them: say what they are and what they do
        line += (f"; besides {counted(2 * undriven, 'root')} at |z| = 1 from {reason}: it does not come back "
                 "after a disturbance and can drift")
    return line
