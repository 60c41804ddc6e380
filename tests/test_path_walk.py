"""The walks along a task's path that the certificate's equilibria come from.

Two facts of the physics make one walk serve many: at rest Drake's
regularized friction force is zero, so the sticking and the frictionless
(sliding) loops have the same equilibria; and at rest the tool presses f_d
at the reference whatever the gains, so every candidate of a search has the
equilibria of any other.  Checked here against walks that do not use them,
and by counting the linearizations a walk that does use them makes."""

import numpy as np
import pytest

from hybrid_drake.analysis import stability
from hybrid_drake.analysis.linearization import ClosedLoopLinearizer
from hybrid_drake.tasks.contact_tasks import make_task
from hybrid_drake.studies import tuning


@pytest.fixture(scope="module")
def task():
    return make_task("wall-slide", robot="two-link")


def _gains(task, ratio=1.0, ki=10.0, kd=100.0):
    return tuning.designed_gains(task, "stable", ratio * tuning.needed_bandwidth(task), 1.0, ki, kd, "shaped")


@pytest.fixture
def evaluations(monkeypatch):
    """The AutoDiffXd evaluations (state matrices) made, counted."""
    count = [0]
    real = ClosedLoopLinearizer._evaluate

    def counted(self):
        count[0] += 1
        return real(self)

    monkeypatch.setattr(ClosedLoopLinearizer, "_evaluate", counted)
    return count


def test_sticking_and_sliding_have_the_same_equilibria(task):
    """The two regimes' walks, each continued on its own: the same states."""
    assert stability.slides(task)
    gains = _gains(task)
    sticking = stability.contact_stability(task, "stable", 5, gains)
    sliding = stability.contact_stability(stability.sliding_counterpart(task), "stable", 5, gains)
    for a, b in zip(sticking.states, sliding.states):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-8)


def test_the_regimes_walk_gives_each_regimes_own_result(task, evaluations):
    """contact_stability_regimes (sticking started from the sliding walk)
    against each regime walked alone: the same roots (sticking to Newton's
    tolerance, sliding bit for bit); and the sticking walk costs one
    evaluation per sample, its Newton starting at an equilibrium."""
    gains = _gains(task)
    alone = [stability.contact_stability(t, "stable", 5, gains)
             for t in (task, stability.sliding_counterpart(task))]
    walks = stability.RegimeWalks(task, "stable", 5, gains)
    sliding = walks.sliding.result()
    before = evaluations[0]
    sticking = walks.sticking.result()
    assert evaluations[0] - before == 5
    regimes = stability.contact_stability_regimes(task, "stable", 5, gains)
    for result in (sticking, regimes.sticking):
        np.testing.assert_allclose(result.max_abs_z, alone[0].max_abs_z, rtol=0, atol=1e-9)
    for result in (sliding, regimes.sliding):
        assert result.max_abs_z.tolist() == alone[1].max_abs_z.tolist()
    assert regimes.verdict == stability.RegimeStability(*alone).verdict


def test_one_walk_serves_every_candidate(task, evaluations):
    """The equilibria with other gains are the ones ``path_equilibria``
    walked; started there, a candidate's certificate is the one it gets on its
    own (its largest |z| to 1e-9) for about one evaluation per equilibrium
    and regime (a Newton step more at a few), fewer than its own walk's."""
    guesses = stability.path_equilibria(task, "stable", _gains(task), 11)
    assert len(guesses) == 11
    for ratio, ki, kd in ((0.7, 5.0, 200.0), (1.4, 10.0, 400.0)):
        gains = _gains(task, ratio, ki, kd)
        before = evaluations[0]
        alone = tuning.certify(task, "stable", gains, samples=11, press=False, effort=False)
        before, own = evaluations[0], evaluations[0] - before
        started = tuning.certify(task, "stable", gains, samples=11, press=False, effort=False, guesses=guesses)
        assert evaluations[0] - before <= min(2 * started.samples + 4, own)
        assert started.max_abs_z == pytest.approx(alone.max_abs_z, rel=0, abs=1e-9)
        np.testing.assert_allclose(started.abs_z_along_path, alone.abs_z_along_path, rtol=0, atol=1e-9)
        assert started.failed_rule == alone.failed_rule


def test_started_at_its_own_equilibria_a_walk_evaluates_once_each(task, evaluations):
    """Newton started at an equilibrium evaluates the state matrix there and
    stops: one evaluation per equilibrium and regime, where the walk on its
    own continues from the pressed pose along the path."""
    gains = _gains(task, 0.7, 5.0, 200.0)
    own = stability.path_equilibria(task, "stable", gains, 11)
    before = evaluations[0]
    tuning.certify(task, "stable", gains, samples=11, press=False, effort=False)
    alone = evaluations[0] - before
    before = evaluations[0]
    tuning.certify(task, "stable", gains, samples=11, press=False, effort=False, guesses=own)
    assert evaluations[0] - before <= 2 * 11 + 2 < alone     # (a Newton step more where its tolerance was looser)


def test_a_guess_that_is_no_equilibrium_falls_back_to_the_continuation(task):
    """Guesses far from the path (and of another layout) are tried, then the
    walk continues on its own: the same result as without them."""
    gains = _gains(task)
    alone = stability.contact_stability(stability.sliding_counterpart(task), "stable", 3, gains)
    far = [state + 10.0 for state in alone.states]
    for guesses in (far, [np.zeros(2)] * 3, []):
        walk = stability.PathWalk(stability.sliding_counterpart(task), "stable", 3, gains,
                                  guesses=guesses.__getitem__)
        np.testing.assert_allclose(walk.result().max_abs_z, alone.max_abs_z, rtol=0, atol=1e-9)


def test_softened_gains_keep_their_shape():
    from hybrid_drake.gains import HybridGains

    gains = HybridGains(kp=(400.0, 100.0), kv=(40.0, 20.0), force_ki=7.0)
    soft = stability.softened(gains, 0.5)
    assert soft.kp == (100.0, 25.0) and soft.kv == (20.0, 10.0) and soft.force_ki == 7.0
    matrix = stability.softened(HybridGains(kp=np.diag([4.0, 1.0]), kv=np.eye(2)), 0.25)
    np.testing.assert_array_equal(matrix.kp, np.diag([0.25, 0.0625]))
    np.testing.assert_array_equal(matrix.kv, 0.25 * np.eye(2))


def test_a_loop_whose_own_walk_fails_starts_from_its_softened_walk(task, monkeypatch):
    """Newton lost along the path for the given gains (made to fail here
    past the first point wherever it starts from anything but a guess): the
    walk of the same gains at half their bandwidth gives the starting
    points, and the roots are the ones the loop's own walk gives where it
    does not fail."""
    gains = _gains(task)
    own = stability.contact_stability_regimes(task, "stable", 4, gains)
    real_init, real_analyse = stability.ContactLinearizer.__init__, stability.ContactLinearizer.analyse

    def init(self, task, scheme, walked=None, *args, **kwargs):
        real_init(self, task, scheme, walked, *args, **kwargs)
        self.stiff = walked is not None and walked.kp == gains.kp

    def lost_unless_guessed(self, s, q_start, previous=None, guess=None):
        if self.stiff and guess is None and s > 0:
            raise stability.NoEquilibriumError("lost along the path")
        return real_analyse(self, s, q_start, previous, guess)

    monkeypatch.setattr(stability.ContactLinearizer, "__init__", init)
    monkeypatch.setattr(stability.ContactLinearizer, "analyse", lost_unless_guessed)
    with pytest.raises(stability.NoEquilibriumError):
        stability.RegimeWalks(task, "stable", 4, gains).result()
    rescued = stability.contact_stability_regimes(task, "stable", 4, gains)
    np.testing.assert_allclose(rescued.sticking.max_abs_z, own.sticking.max_abs_z, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rescued.sliding.max_abs_z, own.sliding.max_abs_z, rtol=0, atol=1e-9)
