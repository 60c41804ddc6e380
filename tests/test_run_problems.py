"""A run says what happened: its limit use, the limits it exceeded and its
problems (hybrid_drake/tasks/problems.py) — each detector on synthetic logs
with known answers, then short real runs: a sound one, one whose sample
period the gains cannot take, one whose joints are too weak."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from hybrid_drake.application.tables import task_table
from hybrid_drake.cli import main
from hybrid_drake.tasks import problems
from hybrid_drake.tasks.contact_tasks import TaskResult, build_task_simulation, make_task, run_task, task_gains
from hybrid_drake.tasks.problems import (find_oscillation, limit_use, limits_exceeded, never_moving_joints,
                                         oscillations, phase_windows, run_problems, used_fraction,
                                         chatter_windows)
from hybrid_drake.studies.sweeps import succeeded

WEAK_ARM = Path(__file__).parent / "data" / "weak_arm.urdf"


def kinds(found) -> list[str]:
    return [p["kind"] for p in found]


# The detectors, on synthetic logs.

@pytest.mark.parametrize("time_step, amplitude", [(1e-3, 3.0), (2e-3, 0.7)])
def test_a_torque_alternating_every_step_is_chatter_at_nyquist(time_step, amplitude):
    """τ_k = τ̄ + A (−1)^k: period two steps, so 1/(2h) Hz, amplitude A."""
    t = 2.0 + time_step * np.arange(400)
    torque = 5.0 + amplitude * (-1.0) ** np.arange(t.size)
    found = find_oscillation(t, torque, scale=10.0, name="joint 'a' torque", unit="N·m")
    assert found.kind == "chatter"
    assert found.frequency == pytest.approx(1 / (2 * time_step), rel=1e-9)
    assert found.amplitude == pytest.approx(amplitude, rel=1e-9)
    assert found.period_steps == pytest.approx(2.0)


def test_a_sine_on_a_constant_force_is_a_limit_cycle_at_its_frequency():
    """15 N + 0.9 sin(2π 3.75 t) for 1 s at 1 kHz: a 3.75 Hz limit cycle
    of amplitude 0.9 N, whatever its phase and on a 10 N/s ramp of the
    reference (whose spectrum, not detrended, would hide the tone)."""
    rng = np.random.default_rng(3)
    t = 1.0 + 1e-3 * np.arange(1000)
    force = 15.0 + 0.9 * np.sin(2 * np.pi * 3.75 * t + rng.uniform(0, 2 * np.pi)) + 10.0 * (t - 1.0)
    found = find_oscillation(t, force, scale=15.0, name="normal force", unit="N")
    assert found.kind == "limit-cycle"
    assert found.frequency == pytest.approx(3.75, abs=0.02)
    assert found.amplitude == pytest.approx(0.9, rel=0.01)


def test_a_decaying_transient_noise_and_a_ramp_are_no_oscillation():
    """A 12 Hz ring decaying with τ = 50 ms (an impact), seeded white noise
    (broadband, no tone, though its strongest bin is well above the
    amplitude threshold), a smooth ramp of the reference, and noise on a
    100-unit swing (which, left in, leaks into the lowest frequencies)."""
    rng = np.random.default_rng(7)
    t = 1e-3 * np.arange(1000)
    ring = 15.0 + 5.0 * np.exp(-t / 0.05) * np.sin(2 * np.pi * 12 * t)
    noise = 15.0 + rng.normal(0.0, 10.0, t.size)
    ramp = 15.0 * 0.5 * (1 - np.cos(np.pi * t))
    noisy_swing = 100.0 * 0.5 * (1 - np.cos(np.pi * t)) + rng.normal(0.0, 5.0, t.size)     # not detrended: 2 Hz
    for signal in (ring, noise, ramp, noisy_swing):
        assert find_oscillation(t, signal, scale=15.0) is None


@pytest.mark.parametrize("ratio, sustained", [(0.55, False), (0.85, True), (1.0, True), (1.6, True)])
def test_only_an_oscillation_that_keeps_its_amplitude_is_sustained(ratio, sustained):
    """A 5 Hz wave whose amplitude changes by ``ratio`` from one half of the
    window to the other (e^(−σt), σ = −ln(ratio)/(T/2)): a lightly damped
    ring (ratio below OSCILLATION_SUSTAINED) is a transient; a steady or
    growing one is a limit cycle."""
    t = 1e-3 * np.arange(1000)
    rate = -np.log(ratio) / 0.5
    wave = 2.0 * np.exp(-rate * (t - 0.5)) * np.sin(2 * np.pi * 5 * t)
    found = find_oscillation(t, 15.0 + wave, scale=15.0)
    assert (found is not None) == sustained
    if sustained:
        assert found.kind == "limit-cycle" and found.frequency == pytest.approx(5.0, abs=0.05)


def test_an_oscillation_below_its_share_of_the_scale_is_no_problem():
    """Amplitude just under OSCILLATION_MIN_AMPLITUDE · scale: none; just over: one."""
    t = 1e-3 * np.arange(500)
    wave = (-1.0) ** np.arange(t.size)
    limit = problems.OSCILLATION_MIN_AMPLITUDE * 10.0
    assert find_oscillation(t, 0.99 * limit * wave, scale=10.0) is None
    assert find_oscillation(t, 1.01 * limit * wave, scale=10.0) is not None


def test_a_limit_cycle_is_looked_for_at_the_end_of_each_phase_only():
    """A slow oscillation during a phase's first half (its transient) is not
    reported; the same in its last half is, in that window."""
    t = 1e-3 * np.arange(2000)
    wave = np.sin(2 * np.pi * 40.0 * t)
    early = np.where(t < 0.4, wave, 0.0)
    late = np.where(t > 1.6, wave, 0.0)
    windows = phase_windows([0.0, 1.0], t[-1])
    assert windows == [(0.5, 1.0), (pytest.approx(1.4995), t[-1])]
    signals = [("early", early, 1.0, ""), ("late", late, 1.0, "")]
    found = oscillations(t, signals, windows, chatter_windows([0.0, 1.0], t[-1]))
    assert {(o.signal, o.kind) for o in found} == {("late", "limit-cycle")}


def test_chatter_is_found_wherever_it_is_sustained_but_a_ringing_that_dies_is_not():
    """Chatter (the sign alternating every step) for 0.3 s in mid-phase,
    far from the phase's end, is reported — the Panda's 1 ms gains at 2 ms
    chatter from 1.9 to 3.4 s of a 4 s phase and are smooth at its end; an
    impact's ringing at the same frequency that decays in 20 ms is not."""
    t = 1e-3 * np.arange(4000)
    alternating = (-1.0) ** np.arange(t.size)
    episode = np.where((t > 1.5) & (t < 1.8), alternating, 0.0)
    ringing = np.where(t > 0.2, np.exp(-(t - 0.2) / 0.02), 0.0) * alternating
    phases = [0.0, 0.5]
    np.testing.assert_allclose(chatter_windows(phases, 1.0), [(0.1 * k, 0.1 * (k + 1)) for k in range(10)])
    found = oscillations(t, [("episode", episode, 1.0, "N"), ("ringing", ringing, 1.0, "N")],
                         phase_windows(phases, t[-1]), chatter_windows(phases, t[-1]))
    assert {o.signal for o in found} == {"episode"} and {o.kind for o in found} == {"chatter"}
    assert all(1.4 <= o.start and o.end <= 1.9 for o in found)
    assert oscillations(t, [("episode", episode, 1.0, "N")], phase_windows(phases, t[-1])) == []


def test_a_constant_joint_never_moves():
    t = np.linspace(0.0, 1.0, 101)
    q = np.column_stack([0.3 * np.sin(t), np.full(t.size, 1.2), 0.1 * t])
    assert never_moving_joints(q, ("a", "b", "c")) == ["b"]
    assert never_moving_joints(q[:, [0, 2]], ("a", "c")) == []


def test_used_fractions_and_the_limits_exceeded():
    """Position: a joint limited to [−1, 2] rad at 1.7 rad is at
    (1.7 − 0.5)/1.5 = 0.8 of its half-range; at −1.3 rad, 1.2 (beyond).
    A continuous joint (no limits) has no position fraction."""
    t = np.array([0.0, 0.1, 0.2, 0.3])
    q = np.array([[0.5, 1.7, -1.3, 0.0], [9.0, -9.0, 3.0, 0.0]])       # joint x time
    lower, upper = np.array([-1.0, -np.inf]), np.array([2.0, np.inf])
    position = used_fraction("position", q, lower, upper)
    np.testing.assert_allclose(position[:, 0], [0.0, 0.8, 1.2, 1 / 3])
    assert np.all(np.isnan(position[:, 1]))
    torque = np.array([[1.0, -2.5, 0.5, 3.5], [0.0, 0.0, 0.0, 0.0]])
    effort = used_fraction("effort", torque, -np.array([2.0, 10.0]), np.array([2.0, 10.0]))
    names = {"position": ("j1", "j2"), "effort": ("j1", "j2")}
    use = limit_use(t, {"position": position, "effort": effort}, names)
    assert use == {"position": {"peak": pytest.approx(1.2), "joint": "j1", "time": 0.2},
                   "effort": {"peak": pytest.approx(1.75), "joint": "j1", "time": 0.3}}
    assert "velocity" not in use              # a kind nothing limits is left out
    assert limits_exceeded(t, {"position": position, "effort": effort}, names) == [
        {"joint": "j1", "kind": "position", "first_time": 0.2, "peak": pytest.approx(1.2)},
        {"joint": "j1", "kind": "effort", "first_time": 0.1, "peak": pytest.approx(1.75)}]
    assert problems.effort_saturation(effort) == pytest.approx(0.5)      # two of the four steps
    # A diverged run's last sample, not finite, is no limit's use: the JSON stays finite.
    q[0, -1] = np.inf
    position = used_fraction("position", q, lower, upper)
    assert limit_use(t, {"position": position}, names)["position"]["peak"] == pytest.approx(1.2)
    assert limits_exceeded(t, {"position": position}, names)[0]["peak"] == pytest.approx(1.2)


def clean_inputs(**changes) -> dict:
    inputs = dict(diverged_reason="", touched=True, episodes=[], events=[], force=10.0, peak_force=10.8,
                  force_error=0.004, exceeded=[], saturated=0.0, units={"effort": "N·m"}, limits={}, found=[],
                  still=[], moving=True)
    inputs.update(changes)
    return inputs


def test_a_sound_run_has_no_problems_and_each_fault_names_its_kind():
    assert run_problems(**clean_inputs()) == []
    assert kinds(run_problems(**clean_inputs(touched=False, peak_force=0.0))) == ["never-touched"]
    assert kinds(run_problems(**clean_inputs(episodes=[(1.9, None)]))) == ["contact-lost"]
    # A loss after the task's own event (approach's wall removed) is the task's doing.
    assert run_problems(**clean_inputs(episodes=[(2.41, None)], events=[{"time": 2.4, "event": "wall removed"}])) \
        == []
    assert kinds(run_problems(**clean_inputs(force_error=0.06))) == ["force-error"]
    assert kinds(run_problems(**clean_inputs(still=["j2"]))) == ["never-moves"]
    assert run_problems(**clean_inputs(still=["j2"], moving=False)) == []
    breach = [{"joint": "j1", "kind": "velocity", "first_time": 0.2, "peak": 1.5},
              {"joint": "j2", "kind": "effort", "first_time": 0.1, "peak": 2.0}]
    found = run_problems(**clean_inputs(exceeded=breach, saturated=0.25, limits={"effort": {"j2": 3.0}}))
    assert kinds(found) == ["effort-saturation", "limit-breach"]
    assert "25% of steps" in found[0]["text"] and "'j2'" in found[0]["text"] and "3 N·m" in found[0]["text"]
    assert "velocity" in found[1]["text"] and "'j1'" in found[1]["text"]
    t = 1e-3 * np.arange(400)
    chatter = find_oscillation(t, (-1.0) ** np.arange(t.size), 1.0, "joint 'j1' torque", "N·m")
    found = run_problems(**clean_inputs(found=[chatter]))
    assert kinds(found) == ["chatter"] and "500 Hz" in found[0]["text"] and "±1 N·m" in found[0]["text"]
    assert all("\n" not in p["text"] for p in found)


def test_sweep_success_is_no_problem():
    assert succeeded({"error": None, "problems": []})
    assert not succeeded({"error": None, "problems": [{"kind": "chatter", "text": "chatter: ..."}]})
    assert not succeeded({"error": "RuntimeError: x", "problems": []})
    assert not succeeded({"error": None})          # a record without problems (an older version's)


def test_a_sweep_counts_and_prints_the_problems_of_its_runs(tmp_path, monkeypatch, capsys):
    """A sweep of fake runs, the first of three chattering: success 2 of 3,
    the chatter counted in summary.json and named in the printed line."""
    from hybrid_drake.studies import sweeps

    def fake_run_point(point):
        found = [problems.problem("chatter", "chatter: x")] if point.index == 0 else []
        return {"index": point.index, "key": point.key(), "scheme": point.scheme, "parameters": dict(point.parameters),
                "seed": point.seed, "problems": found, "error": None}

    monkeypatch.setattr(sweeps, "run_point", fake_run_point)
    monkeypatch.setattr("hybrid_drake.plotting.plot_sweep_summary", lambda summary, path, title: path)
    out = tmp_path / "out"
    assert main(["sweep", "--scheme", "stable", "--vary", "friction=0:0.2:3", "--workers", "1", "--out", str(out)]) == 0
    assert "stable            success  66.7% of 3 runs; problems: chatter 1 run" in capsys.readouterr().out
    assert json.loads((out / "summary.json").read_text())["schemes"]["stable"]["problems"] == {"chatter": 1}


def test_the_table_row_says_the_problems_once():
    empty = np.zeros(0)
    result = TaskResult("arm", "stable", "wall-slide", False, "", empty, empty, empty, empty, np.zeros((0, 2)),
                        10.0, 0.0, 0.0, 0.0, 0.0, [], problems=[
                            {"kind": "effort-saturation", "text": "effort saturated on 3% of steps"},
                            {"kind": "chatter", "text": "chatter: x"}])
    row = task_table([result])[1]
    assert row.endswith("problems: effort saturated on 3% of steps; chatter: x")


# Real runs.

def test_the_default_wall_slide_is_sound(tmp_path, capsys):
    """The two-link wall-slide as simulate runs it by default: no problem,
    nothing limited (its joints are continuous, without limits)."""
    path = tmp_path / "run.json"
    assert main(["simulate", "--task", "wall-slide", "--json", str(path)]) == 0
    row = capsys.readouterr().out.splitlines()[2]
    data = json.loads(path.read_text())
    assert data["problems"] == [] and data["limits_exceeded"] == [] and data["limit_use"] == {}
    assert row.startswith("stable") and "problems" not in row


@pytest.fixture(scope="module")
def panda_runs():
    """The Panda's table-circle, stable scheme, with the uniform joint
    gains made for 1 ms (kv h / M_min = 1.9 on the lightest joint), at 1 ms
    and at 2 ms, where that ratio is 3.8 > 2: the lightest direction's
    sampled damping overshoots every step (a pole beyond −1), so the loop
    chatters at Nyquist and the effort limits saturate.  1 s of each."""
    task = make_task("table-circle", "panda", duration=1.0)
    gains = task_gains("panda")
    return {h: run_task(build_task_simulation(task, "stable", gains, time_step=h)) for h in (1e-3, 2e-3)}


def test_the_panda_at_its_gains_step_is_sound(panda_runs):
    result = panda_runs[1e-3]
    assert result.problems == []
    assert set(result.limit_use) == {"position", "velocity", "effort"}
    assert all(use["peak"] < 1 and use["joint"].startswith("panda_joint") for use in result.limit_use.values())


def test_the_panda_at_twice_its_gains_step_chatters_and_saturates(panda_runs):
    """The run names the saturation and the chatter, at the frequency of
    the unstable root of Drake's linearization of the same loop at the
    start (z real and negative: 1/(2h), the run alone says the same)."""
    from hybrid_drake.analysis.stability import contact_stability_regimes

    result = panda_runs[2e-3]
    found = kinds(result.problems)
    assert {"effort-saturation", "chatter"} <= set(found)
    chatter = next(p["text"] for p in result.problems if p["kind"] == "chatter")
    assert "250 Hz (period 2 steps)" in chatter         # 1/(2 · 2 ms)
    regimes = contact_stability_regimes(make_task("table-circle", "panda", duration=1.0), "stable", 1,
                                        task_gains("panda"), slide=0.0, time_step=2e-3)
    z = np.concatenate([np.asarray(r.analyses[0].eigenvalues, dtype=complex) for r in regimes.results])
    unstable = z[np.abs(z) > 1 + 1e-6]
    predicted = np.abs(np.angle(unstable)) / (2 * np.pi * 2e-3)
    detected = float(re.search(r"at ([0-9.]+) Hz", chatter).group(1))
    assert unstable.size and np.min(np.abs(predicted - detected)) < 1.0
    assert result.to_json()["problems"] == result.problems


def test_weak_joints_list_their_breaches():
    """200 N asked of joints limited to 3 N·m: the command exceeds the
    effort limit (the plant applies the limit) and the joints, unable to
    hold the arm, move faster than their 0.05 rad/s (Drake does not
    enforce velocity limits).  The breaches and the saturation are read
    here from the logs directly, independently of the used fractions."""
    task = make_task("wall-slide", str(WEAK_ARM), 200.0, end_effector="tip", duration=0.3)
    simulation = build_task_simulation(task, "stable")
    result = run_task(simulation, chunks=3)
    context = simulation.simulator.get_context()
    command = simulation.loggers["actuation"].FindLog(context).data()
    state = simulation.loggers["state"].FindLog(context)
    speeds = np.abs(state.data()[3:])
    time = state.sample_times()
    exceeded = {(e["joint"], e["kind"]): e for e in result.limits_exceeded}
    for i, joint in enumerate(("yaw", "pitch1", "pitch2")):
        over = np.flatnonzero(speeds[i] > 0.05 * (1 + 1e-6))
        if over.size:
            assert exceeded[joint, "velocity"]["first_time"] == pytest.approx(time[over[0]])
            assert exceeded[joint, "velocity"]["peak"] == pytest.approx(speeds[i].max() / 0.05)
        else:
            assert (joint, "velocity") not in exceeded
        assert ((joint, "effort") in exceeded) == bool(np.any(np.abs(command[i]) > 3.0 * (1 + 1e-6)))
    assert any(kind == "velocity" for _, kind in exceeded)
    saturated = np.mean(np.any(np.abs(command) > 3.0 * (1 + 1e-6), axis=0))
    assert 0 < saturated
    found = {p["kind"]: p["text"] for p in result.problems}
    assert f"{100 * saturated:.3g}% of steps" in found["effort-saturation"]
    assert found["limit-breach"].startswith("velocity limit exceeded: joint ")


def test_a_run_reports_chatter_in_mid_phase():
    """The figures of a run (``metrics._what_happened``, what ``run_task``
    calls) scan each phase whole for chatter: a torque alternating for
    0.2 s in the middle of the two-link wall-slide's slide phase, smooth at
    the phase's end, is named."""
    from hybrid_drake.tasks import metrics

    task = make_task("wall-slide")
    plant = build_task_simulation(task, "stable", task_gains("two-link")).closed_loop.plant
    time = 1e-3 * np.arange(int(round(task.duration / 1e-3)) + 1)
    start, end = task.phases[1], task.phases[2]
    middle = 0.5 * (start + end)
    torque = np.vstack([np.ones_like(time), np.where(np.abs(time - middle) < 0.1, (-1.0) ** np.arange(time.size),
                                                     0.0) + 1.0])
    q = np.vstack([0.3 * np.sin(time), 0.2 * np.cos(time)])
    zeros = np.zeros((2, time.size))
    outcome = dict(diverged_reason="", touched=True, episodes=[], events=[], force_error=0.0)
    _, _, found = metrics._what_happened(task, plant, time, q, torque, np.full(time.size, task.force), zeros,
                                         zeros, outcome, np.column_stack([np.linspace(0.0, 0.1, time.size), 0 * time]))
    assert kinds(found) == ["chatter"] and "250 Hz" not in found[0]["text"] and "500 Hz" in found[0]["text"]
