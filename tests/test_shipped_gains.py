"""Our own defaults are certified (issue 20, "Our own defaults"): the
two-link wall-slide's shipped gains keep every scheme meant to be stable
(stable, generalized, operational-space) stable in both friction regimes —
sticking at rest against the regularized friction, and sliding —, in the
continuous loop (hydroelastic contact) and in the 1 ms loop simulate runs.
The paper's J⁻¹S and J⁻¹SJ formulations (craig-raibert, zhang-paul) are not
"fixed" by them: they stay unstable while sliding, in both loops."""

import dataclasses

import numpy as np
import pytest

from hybrid_drake.analysis.stability import contact_stability_regimes
from hybrid_drake.tasks.contact_tasks import make_task, task_gains

MEANT_STABLE = ("stable", "generalized", "operational-space")
LOOPS = ((1e-3, "point-tamsi"), (0.0, "hydroelastic-sap-5mm"))


def _largest(result, time_step):
    return float(np.nanmax(result.max_abs_z if time_step > 0 else result.max_real_parts))


@pytest.mark.parametrize("time_step, contact", LOOPS)
@pytest.mark.parametrize("scheme", MEANT_STABLE)
def test_the_shipped_two_link_gains_are_certified_in_both_regimes(scheme, time_step, contact):
    task = make_task("wall-slide", "two-link", contact=contact)
    regimes = contact_stability_regimes(task, scheme, 11, task_gains("two-link"), time_step=time_step)
    assert regimes.sliding is not None                 # μ = 0.2: both regimes analysed
    assert regimes.sticking.verdict == "stable" and regimes.sliding.verdict == "stable"
    assert regimes.verdict == "stable"
    bound = 1.0 if time_step > 0 else 0.0
    assert _largest(regimes.sticking, time_step) < bound and _largest(regimes.sliding, time_step) < bound


def test_the_former_integral_gain_was_not_certified_sticking():
    """The check above can fail: with the former k_i = 20 1/s the stable
    scheme sticking at s = 200 mm has |z| 1.0013 at 1 ms."""
    task = make_task("wall-slide", "two-link")
    gains = dataclasses.replace(task_gains("two-link"), force_ki=20.0)
    regimes = contact_stability_regimes(task, "stable", 11, gains, time_step=1e-3)
    assert regimes.sticking.verdict == "unstable" and regimes.sliding.verdict == "stable"
    assert _largest(regimes.sticking, 1e-3) == pytest.approx(1.001317, abs=2e-6)


@pytest.mark.parametrize("time_step, contact", LOOPS)
def test_the_papers_unstable_formulations_stay_unstable_sliding(time_step, contact):
    task = make_task("wall-slide", "two-link", contact=contact)
    for scheme in ("craig-raibert", "zhang-paul"):
        regimes = contact_stability_regimes(task, scheme, 11, task_gains("two-link"), time_step=time_step)
        assert regimes.sliding.verdict == "unstable", (scheme, time_step)
