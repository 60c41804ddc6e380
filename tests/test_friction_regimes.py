"""A sliding task is analysed in both friction regimes (sticking at rest,
sliding = frictionless): the sliding result is the frictionless task's own
analysis, and the verdict is the worse of the two.  Zhang–Paul on the
two-link wall-slide shows why: stable at rest against the regularized
friction's damper, unstable while sliding — as its simulation, which loses
the wall (tests/test_discrete_loop.py)."""

import numpy as np

from hybrid_drake.analysis.stability import contact_stability, contact_stability_regimes, slides
from hybrid_drake.tasks.contact_tasks import make_task


def test_zhang_paul_is_stable_sticking_and_unstable_sliding():
    task = make_task("wall-slide", "two-link")
    assert slides(task) and not slides(make_task("wall-slide", "two-link", friction=0.0))
    regimes = contact_stability_regimes(task, "zhang-paul", 3)
    frictionless = contact_stability(make_task("wall-slide", "two-link", friction=0.0), "zhang-paul", 3)
    np.testing.assert_allclose(regimes.sliding.max_abs_z, frictionless.max_abs_z, rtol=1e-12)
    assert np.nanmax(regimes.sticking.max_abs_z) < 1.0 < np.nanmax(regimes.sliding.max_abs_z)
    assert regimes.verdict == "unstable" and regimes.worst is regimes.sliding
    data = regimes.to_json()
    assert data["regime"] == "sticking" and data["sliding"]["regime"] == "sliding" and data["verdict"] == "unstable"


def test_a_frictionless_task_has_one_regime():
    regimes = contact_stability_regimes(make_task("wall-slide", "two-link", friction=0.0), "stable", 2)
    assert regimes.sliding is None and regimes.results == [regimes.sticking]


def test_a_walk_stopped_along_the_path_keeps_the_equilibria_up_to_there():
    """``stop`` ends the walk at the equilibrium it says so: the analyses up
    to there are those of the whole walk (the same continuation), the
    result is marked stopped, and a stopped sticking walk skips sliding."""
    task = make_task("wall-slide", "two-link")
    whole = contact_stability(task, "stable", 5)
    seen = []

    def third(analysis):
        seen.append(analysis)
        return len(seen) == 3

    stopped = contact_stability_regimes(task, "stable", 5, stop=third)
    assert stopped.sticking.stopped and stopped.sliding is None
    assert len(stopped.sticking.analyses) == 3 and len(stopped.sticking.path_positions) == 3
    for a, b in zip(stopped.sticking.analyses, whole.analyses[:3]):
        np.testing.assert_allclose(np.sort_complex(a.eigenvalues), np.sort_complex(b.eigenvalues), rtol=1e-9)
    assert not whole.stopped
