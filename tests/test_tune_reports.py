"""What ``tune`` says when it refuses: the rule a candidate fails, with the
value measured against its bound (hybrid_drake.studies.tuning: RULES,
Certificate.judged, TuneRefusal); a progress that only moves forward
(hybrid_drake.progress); ``tune --scheme LIST`` writing the schemes it
certified and ``simulate --gains`` skipping, in one line, those it has not.
References: numpy's eigenvalues of Drake's discrete linearization of the
loop (``_independent_abs_z`` of test_tuning) and the search's own trials."""

import io
import json
import math

import numpy as np
import pytest

from test_tuning import _independent_abs_z


@pytest.fixture(scope="module")
def three_link_task():
    from hybrid_drake.tasks.contact_tasks import make_task

    return make_task("wall-slide", robot="three-link")


def _largest_certified(z, undriven):
    """The largest |z| without the undriven pair(s) at |z| = 1."""
    from hybrid_drake.studies.tuning import UNDRIVEN_TOLERANCE

    return np.delete(z, np.flatnonzero(np.abs(z - 1.0) <= UNDRIVEN_TOLERANCE)[:2 * undriven]).max()


# ---------------------------------------------------------------- the rules, on certify

@pytest.fixture(scope="module")
def unstable_certificate(three_link_task):
    """The three-link task's craig-raibert gains: unstable at the first contact point (+17 1/s)."""
    from hybrid_drake.tasks.contact_tasks import task_gains
    from hybrid_drake.studies.tuning import certify

    return certify(three_link_task, "craig-raibert", task_gains(three_link_task.arm), samples=2, press=False,
                   effort=False)


def test_an_unstable_loop_fails_the_unstable_rule_with_its_growth_rate(three_link_task, unstable_certificate):
    from hybrid_drake.tasks.contact_tasks import task_gains

    c = unstable_certificate
    z = _largest_certified(_independent_abs_z(three_link_task, "craig-raibert", task_gains(three_link_task.arm),
                                              [0.0])[0], 1)
    rate = math.log(z) / 1e-3
    assert 10.0 < rate < 30.0                       # the known +17 1/s
    assert (c.failed_rule, c.bound) == ("unstable", 1.0) and c.measured == pytest.approx(z, rel=1e-12)
    assert not c.certified and c.verdict == "unstable"
    assert c.refusal() == f"fails rule unstable: largest |z| {z:.6f} ≥ 1 (grows at {rate:+.3g} 1/s)"
    assert c.summary().endswith(f"; not certified: {c.refusal()}")
    data = json.loads(json.dumps(c.to_json()))
    assert (data["failed_rule"], data["bound"], data["certified"]) == ("unstable", 1.0, False)
    assert data["measured"] == pytest.approx(z, rel=1e-12) and data["refusal"] == c.refusal()
    assert data["verdict"] == "unstable" and data["max_abs_z"] == data["measured"]     # the old fields stay


@pytest.fixture(scope="module")
def stable_gains_and_certificate(three_link_task):
    """Gains the search certifies on the three-link task (the stable scheme at
    the bandwidth the path needs), judged by a --min-decay above their decay."""
    from hybrid_drake.studies.tuning import certify, designed_gains, needed_bandwidth

    gains = designed_gains(three_link_task, "stable", needed_bandwidth(three_link_task), 1.0, 10.0, 400.0)
    return gains, certify(three_link_task, "stable", gains, press=False, effort=False, min_decay=1.0)


def test_a_slow_decay_fails_the_min_decay_rule_and_passes_a_lower_bound(three_link_task,
                                                                        stable_gains_and_certificate):
    gains, c = stable_gains_and_certificate
    z = max(_largest_certified(z, 0) for z in _independent_abs_z(three_link_task, "stable", gains,
                                                                  c.path_positions))
    decay = -math.log(z) / 1e-3
    assert 0.0 < decay < 1.0 and c.max_abs_z < 1.0 and c.verdict == "stable"
    assert (c.failed_rule, c.bound) == ("min-decay", 1.0) and c.measured == pytest.approx(decay, rel=1e-6)
    assert not c.certified
    assert c.refusal() == f"fails rule min-decay: slowest decay {decay:+.3g} 1/s < 1 1/s (--min-decay)"
    assert json.loads(json.dumps(c.to_json()))["failed_rule"] == "min-decay"
    below = c.judged(min_decay=0.5 * decay)         # the same loop against a bound it meets
    assert below.certified and below.failed_rule is None and below.measured is None and below.refusal() == ""
    assert "not certified" not in below.summary()


def test_a_path_walked_in_steps_too_long_fails_the_no_equilibrium_rule_with_newtons_residual(
        three_link_task, stable_gains_and_certificate):
    """The same gains walked along the wall in one 0.2 m step (two samples):
    Newton's continuation finds no equilibrium at the far end, and the
    certificate carries the residual it stopped at."""
    from hybrid_drake.studies.tuning import certify

    gains, _ = stable_gains_and_certificate
    c = certify(three_link_task, "stable", gains, samples=2, press=False, effort=False)
    assert c.verdict == "no equilibrium" and (c.failed_rule, c.bound) == ("no-equilibrium", None)
    assert c.measured > 1.0 and c.detail == f"no equilibrium found near the start (residual {c.measured:.2e})"
    assert c.refusal() == f"fails rule no-equilibrium: {c.detail}"
    assert json.loads(json.dumps(c.to_json()))["measured"] == c.measured


def test_each_rule_in_order_with_its_measured_value_and_bound():
    """The press and effort rules (and their order) on certificates whose
    figures are given: the first rule failed is the one named."""
    from hybrid_drake.studies.tuning import RULES, Certificate, closeness

    base = Certificate("stable", 1e-3, 1, 0.999, 1.0005, [0.999], [0.0], press_overshoot=0.3, effort_ratio=0.9,
                       press_limit_ratio=1.2)
    c = base.judged(min_decay=0.1, max_overshoot=0.25, max_effort_ratio=0.8)
    assert (c.failed_rule, c.measured, c.bound) == ("max-overshoot", 0.3, 0.25)
    assert c.refusal() == "fails rule max-overshoot: press overshoot 30.0% of f_d > 25% (--max-overshoot 0.25)"
    c = base.judged(min_decay=0.1, max_overshoot=0.5, max_effort_ratio=0.8)
    assert (c.failed_rule, c.measured, c.bound) == ("press-limits", 1.2, 1.0)
    assert c.refusal() == "fails rule press-limits: the press asks 120% of a joint's torque or speed limit (> 100%)"
    fine_press = Certificate("stable", 1e-3, 1, 0.999, 1.0005, [0.999], [0.0], press_overshoot=0.3,
                             effort_ratio=0.9, press_limit_ratio=0.5)
    c = fine_press.judged(min_decay=0.1, max_overshoot=0.5, max_effort_ratio=0.8)
    assert (c.failed_rule, c.measured, c.bound) == ("max-effort", 0.9, 0.8)
    assert c.refusal() == "fails rule max-effort: static torque 90% of an effort limit > 80% (--max-effort 0.8)"
    assert fine_press.judged(min_decay=0.1, max_overshoot=0.5, max_effort_ratio=0.95).certified
    assert base.judged(min_decay=2.0).failed_rule == "min-decay"      # before any press rule
    # Nearer: a later rule; within a rule, less excess (a decay: faster).
    slow = base.judged(min_decay=2.0)
    faster = Certificate("stable", 1e-3, 1, 0.9985, 1.5, [0.9985], [0.0]).judged(min_decay=2.0)
    unstable = Certificate("stable", 1e-3, 1, 1.01, -9.95, [1.01], [0.0]).judged()
    assert closeness(unstable) < closeness(slow) < closeness(faster) < closeness(c)
    assert list(RULES) == ["no-equilibrium", "unstable", "min-decay", "max-overshoot", "press-limits", "max-effort"]


# ---------------------------------------------------------------- progress forward

def test_progress_never_prints_a_lower_percentage():
    from hybrid_drake.progress import Progress

    stream = io.StringIO()
    progress = Progress("tune", stream=stream, interval=0.0)
    progress.start(6)
    progress(5, 6)
    progress(3, 6)                                  # a total that grew: the bar holds at 83 %
    assert [line.split()[1] for line in stream.getvalue().splitlines()] == ["0%", "83%", "83%"]
    progress.start(2)                               # a new run starts from 0
    assert stream.getvalue().splitlines()[-1].split()[1] == "0%"


def test_forward_progress_shares_what_is_left_among_the_steps_added():
    from hybrid_drake.progress import ForwardProgress

    values = []
    bar = ForwardProgress(lambda done, total: values.append(done / total), steps=4)
    for _ in range(3):
        bar.step()
    assert values == pytest.approx([0.2, 0.4, 0.6])             # k / (N + 1)
    bar.extend(8)                                               # the search adds candidates
    bar.step()
    assert values[-1] == pytest.approx(0.6 + 0.4 / 10)          # forward, by its share of the 40 % left
    for _ in range(20):                                         # more steps than announced: it holds
        bar.step()
    assert values[-1] < 1.0 and np.all(np.diff(values) >= 0)
    bar.finish()
    assert values[-1] == 1.0 and values.count(1.0) == 1


@pytest.fixture(scope="module")
def quick_tune(three_link_task):
    """A real quick search on the three-link task (stable), its progress recorded."""
    from hybrid_drake.studies.tuning import tune

    values = []
    result = tune(three_link_task, "stable", quick=True, progress=lambda done, total: values.append(done / total))
    return result, values


def test_a_real_search_reports_progress_forward_to_100_percent(quick_tune):
    result, values = quick_tune
    screened = len(result.trials)
    assert result.certificate.certified and screened >= 2
    assert len(values) == screened + 2                  # each screening, the certification, the end
    assert np.all(np.diff(values) > 0) and values[0] > 0
    assert values[-1] == 1.0 and values.count(1.0) == 1


def test_a_refused_search_names_the_closest_candidates_rule(three_link_task, monkeypatch):
    """Every candidate decays slower than --min-decay: the refusal counts them
    all under min-decay and names the fastest as the closest; its progress
    runs through both families forward and ends at 100 %."""
    import hybrid_drake.studies.tuning as tuning

    monkeypatch.setattr(tuning, "QUICK_BANDWIDTH_RATIOS", (1.0,))    # one bandwidth, two force gains a family
    grid = ((10.0, 100.0), (2.0, 400.0))
    monkeypatch.setattr(tuning, "SCREEN_FORCE_GRID", grid)
    monkeypatch.setattr(tuning, "FORCE_GRID", grid)                  # (nothing more to refine a passing one with)
    values = []
    with pytest.raises(tuning.TuneRefusal) as refused:
        tuning.tune(three_link_task, "stable", quick=True, min_decay=5.0,
                    progress=lambda done, total: values.append(done / total))
    error = refused.value
    assert error.counts == {"min-decay": 4}
    family, omega, ki, kd = error.candidate
    again = tuning.certify(three_link_task, "stable", tuning.designed_gains(three_link_task, "stable", omega, 1.0,
                                                                            ki, kd, family),
                           samples=tuning.SCREEN_SAMPLES, press=False, effort=False, min_decay=5.0)
    assert (again.failed_rule, again.bound) == ("min-decay", 5.0)
    assert error.closest.measured == pytest.approx(again.measured, rel=1e-9) and error.closest.measured < 5.0
    assert len(error.trials) == 4 and {t["family"] for t in error.trials} == {"shaped", "matched"}
    assert error.closest.measured == max(t["slowest_decay"] for t in error.trials)     # the fastest of the four
    text = str(error)
    assert text.startswith("no gains certified for stable on this task (4 candidates: 4 min-decay); the closest (")
    assert text.endswith(f"{error.closest.refusal()}; lower --min-decay") and "\n" not in text
    # Both families' screenings announced at once: an even step each, then the end.
    assert values == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0], abs=1e-12) and values[-1] == 1.0
    data = error.to_json()
    assert (data["failed_rule"], data["bound"], data["counts"]) == ("min-decay", 5.0, {"min-decay": 4})


# ---------------------------------------------------------------- the command line

def _main(capsys, *argv):
    from hybrid_drake.cli import main

    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_tune_writes_the_certified_schemes_and_simulate_skips_the_others(three_link_task, quick_tune,
                                                                          unstable_certificate, tmp_path,
                                                                          monkeypatch, capsys):
    """tune --scheme stable,craig-raibert with a search that certifies stable
    (the real quick search's result) and refuses craig-raibert (its real
    unstable certificate): the file has stable only and says why not
    craig-raibert; simulate --gains runs stable and skips craig-raibert in
    one line; with neither certified tune exits 3 and writes nothing."""
    import hybrid_drake.studies.gains_files as gains_files
    import hybrid_drake.studies.tuning as tuning

    result, _ = quick_tune
    refusal = tuning.TuneRefusal("craig-raibert", unstable_certificate, ("shaped", 73.1, 10.0, 200.0),
                                 {"unstable": 1})

    def search(task, scheme, *args, **kwargs):
        if scheme == "stable":
            return result
        raise refusal

    monkeypatch.setattr(tuning, "tune", search)
    out = tmp_path / "gains" / "both.json"                  # a folder to make
    code, stdout, stderr = _main(capsys, "tune", "--robot", "three-link", "--task", "wall-slide", "--scheme",
                                 "stable,craig-raibert", "--out", str(out))
    assert code == 0, stderr
    lines = stderr.strip().splitlines()
    assert f"hybrid-drake: not certified: {refusal}" in lines
    assert str(refusal).startswith("no gains certified for craig-raibert on this task (1 candidate: 1 unstable); "
                                   "the closest (inertia-shaped, ω = 73.1 rad/s, k_i = 10 1/s, k_d = 200 N·s/m) "
                                   "fails rule unstable: largest |z| ")
    assert str(refusal).endswith("1/s); try a smaller --time-step")
    assert (f"hybrid-drake: 1 of 2 schemes certified and written to {out} (stable); not certified: craig-raibert"
            in lines)
    assert "stable: certificate: stable" in stdout and f"wrote {out}" in stdout
    data = json.loads(out.read_text())
    assert list(data["schemes"]) == ["stable"]
    assert data["not_certified"]["craig-raibert"]["failed_rule"] == "unstable"
    assert data["not_certified"]["craig-raibert"]["refusal"] == unstable_certificate.refusal()

    code, stdout, stderr = _main(capsys, "simulate", "--robot", "three-link", "--task", "wall-slide", "--scheme",
                                 "stable,craig-raibert", "--gains", str(out), "--duration", "0.02", "--json",
                                 str(tmp_path / "run.json"))
    assert code == 0, stderr
    skip = [line for line in stderr.splitlines() if "skipped" in line]
    assert skip == [f"hybrid-drake: note: skipped craig-raibert (not certified by tune: "
                    f"{unstable_certificate.refusal()}): no gains for it in --gains {out}; running stable"]
    assert f"gains of stable (from {out})" in stdout and "craig-raibert" not in stdout
    runs = json.loads((tmp_path / "run.json").read_text())
    assert [r["scheme"] for r in runs] == ["stable"]             # a list, as for the two schemes asked

    code, _, stderr = _main(capsys, "simulate", "--robot", "three-link", "--task", "wall-slide", "--scheme",
                            "craig-raibert", "--gains", str(out), "--duration", "0.02")
    assert code == 2 and "no gains for scheme craig-raibert" in stderr      # nothing to run: refused

    one = tmp_path / "new" / "one.json"                       # one scheme, into a folder to make
    code, _, stderr = _main(capsys, "tune", "--robot", "three-link", "--task", "wall-slide", "--scheme", "stable",
                            "--out", str(one))
    assert code == 0 and stderr.count("not certified") == 0
    assert gains_files.read_gains_file(one, "stable") == result.gains

    def plain(task, scheme, *args, **kwargs):      # a search that refuses with a bare ValueError
        if scheme == "stable":
            return result
        raise ValueError("the box is not certified for craig-raibert: at (1e3 N/m) unstable")

    monkeypatch.setattr(tuning, "tune", plain)
    other = tmp_path / "other.json"
    code, _, stderr = _main(capsys, "tune", "--robot", "three-link", "--task", "wall-slide", "--scheme",
                            "stable,craig-raibert", "--out", str(other))
    assert code == 0 and "hybrid-drake: not certified: the box is not certified for craig-raibert" in stderr
    assert gains_files.gains_file_refusals(other) == {
        "craig-raibert": "the box is not certified for craig-raibert: at (1e3 N/m) unstable"}
    monkeypatch.setattr(tuning, "tune", search)

    none = tmp_path / "none.json"
    code, _, stderr = _main(capsys, "tune", "--robot", "three-link", "--task", "wall-slide", "--scheme",
                            "craig-raibert", "--out", str(none))
    assert code == 3 and not none.exists()
    assert stderr.strip().splitlines()[-1] == "hybrid-drake: error: no scheme certified (craig-raibert); nothing written"
