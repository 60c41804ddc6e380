"""Issue 12's goals on the real public arms in tests/data, by the true force
(Drake's contact results): gains tuned for the arm (the default a user gets,
``default_tuned_gains``), certified by the discrete linearization of the loop
that runs, then the task simulated.  The whole arm x task x scheme matrix is
``benchmarks/real_arms.py`` (its figures are in docs/performance.md); these
cases cover every arm, both tasks and the three schemes."""

from pathlib import Path

import numpy as np
import pytest

from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task
from hybrid_drake.studies.gains_files import default_tuned_gains

DATA = Path(__file__).parent / "data"
CASES = [
    (DATA / "iiwa14" / "iiwa14_no_collision.urdf", "iiwa_link_7", "table-circle", "stable"),
    (DATA / "iiwa14" / "iiwa14_no_collision.urdf", "iiwa_link_7", "wall-slide", "operational-space"),
    (DATA / "ur3e" / "ur3e_cylinders_collision.urdf", "ur_tool0", "table-circle", "generalized"),
    (DATA / "ur3e" / "ur3e_cylinders_collision.urdf", "ur_tool0", "wall-slide", "stable"),
    (DATA / "jaco" / "j2s7s300_arm.urdf", "j2s7s300_link_7", "table-circle", "operational-space"),
    (DATA / "jaco" / "j2s7s300_arm.urdf", "j2s7s300_link_7", "wall-slide", "generalized"),
    (DATA / "iiwa7" / "iiwa7_with_box_collision.sdf", "iiwa_link_7", "wall-slide", "generalized"),
    # a light 6-joint arm whose inertia-shaped gains the sampling caps short of the path's need:
    # the inertia-matched family (Kp = ω² M(θ₀)) is searched first
    (DATA / "jaco6" / "j2n6s300_arm.urdf", "j2n6s300_end_effector", "table-circle", "stable"),
]


@pytest.mark.parametrize("model, frame, task_name, scheme", CASES,
                         ids=[f"{m.parent.name}-{t}-{s}" for m, _, t, s in CASES])
def test_a_real_arm_holds_its_task_with_tuned_gains(model, frame, task_name, scheme):
    task = make_task(task_name, robot=str(model), end_effector=frame)
    gains, certificate, _ = default_tuned_gains(task, scheme, 1e-3)
    assert certificate.max_abs_z < 1.0                      # certified along the path, both friction regimes
    run = run_task(build_task_simulation(task, scheme, gains))
    assert not run.diverged and run.touched and run.contact_lost is None     # no contact loss (true force)
    assert run.force_error_steady_rel < 0.02
    assert run.tracking_rms_m <= 1e-3
    assert np.all(np.asarray(run.peak_effort_ratio) <= 1.0)   # no effort limit exceeded
    assert np.all(np.nan_to_num(np.asarray(run.velocity_ratio)) <= 1.0)   # nor a velocity limit
