"""The sensor's faults as options (issue 20, §4): --sensor-bias,
--sensor-noise (seeded by --seed), --sensor-dropout and --sensor-delay on
simulate, stability and sweep, checked against Drake's contact results (the
true force) and the analysis' own state count."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hybrid_drake.analysis.stability import ContactLinearizer, contact_stability
from hybrid_drake.blocks.sensing import SensorFaults, SensorOptions
from hybrid_drake.cli import main
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

STEADY = 200                  # the last samples (1 ms each): the steady press


def _simulate(tmp_path, name, *options, duration="1.0"):
    path = tmp_path / f"{name}.json"
    assert main(["simulate", "--scheme", "stable", "--friction", "0", "--duration", duration, *options,
                 "--json", str(path)]) == 0
    return json.loads(path.read_text())


def test_a_bias_shifts_the_true_force_by_minus_the_bias(tmp_path):
    """The loop regulates the measured force f + b n to f_d, so Drake's
    contact force settles b lower, and the sensor reads the true force plus
    b; the faults are in the JSON."""
    bias = 0.8
    clean, biased = _simulate(tmp_path, "clean"), _simulate(tmp_path, "biased", "--sensor-bias", str(bias))
    true_clean = np.mean(clean["normal_force"][-STEADY:])
    true_biased = np.mean(biased["normal_force"][-STEADY:])
    assert true_clean == pytest.approx(10.0, abs=0.05)
    assert true_biased - true_clean == pytest.approx(-bias, abs=0.05)
    reading = np.array(biased["measured_normal_force"][-STEADY:]) - np.array(biased["normal_force"][-STEADY:])
    assert np.median(reading) == pytest.approx(bias, abs=0.05)
    assert biased["sensor_faults"] == {"bias": bias, "noise_std": 0.0, "dropouts": [], "delay_steps": 0, "seed": 0}


def test_the_bias_is_along_the_press_direction_whatever_its_signs():
    """A wall whose press direction has negative components (normal at
    150°): the arm still presses b less (a bias on |n| would press more)."""
    forces = []
    for bias in (0.0, 0.6):
        task = make_task("wall-slide", duration=1.0, friction=0.0, wall_angle_deg=150.0)
        assert np.any(task.normal < -0.1)
        SensorFaults(bias=bias).apply(task.scenario.sensor, task.normal)
        forces.append(np.mean(run_task(build_task_simulation(task, "stable")).normal_force[-STEADY:]))
    assert forces[1] - forces[0] == pytest.approx(-0.6, abs=0.05)


def test_noise_is_seeded(tmp_path):
    """The same --seed gives the same noisy reading; another seed another."""
    runs = [_simulate(tmp_path, f"n{i}", "--sensor-noise", "0.3", "--seed", seed, duration="0.3")
            for i, seed in enumerate(("4", "4", "5"))]
    a, b, c = (np.array(r["measured_normal_force"]) for r in runs)
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 0.01
    assert runs[2]["sensor_faults"]["seed"] == 5 and runs[2]["sensor_faults"]["noise_std"] == 0.3


@pytest.mark.parametrize("delay", [0, 3])
def test_a_dropout_holds_the_reading(tmp_path, delay):
    """Over a dropout the controller's reading is constant (the filter holds),
    k periods later with a delay of k; the true force moves meanwhile (the
    slide goes on)."""
    run = _simulate(tmp_path, "d", "--sensor-noise", "0.3", "--sensor-dropout", "0.60:0.65",
                    "--sensor-delay", str(delay), duration="0.8")
    t = np.array(run["time"])
    measured, true = np.array(run["measured_normal_force"]), np.array(run["normal_force"])
    held = (t >= 0.60 + delay * 1e-3 + 1e-9) & (t < 0.65 + delay * 1e-3 - 1e-9)
    assert held.sum() >= 45
    assert np.ptp(measured[held]) == 0.0 and np.ptp(true[held]) > 1e-3
    after = (t > 0.66 + delay * 1e-3) & (t < 0.70)
    assert np.ptp(measured[after]) > 0.01                  # the reading moves again after it
    assert run["sensor_faults"]["dropouts"] == [[0.6, 0.65]]


def test_a_delay_is_k_times_m_discrete_states_and_costs_margin():
    """k periods of delay add k·m states (m = 2 task rows), and the largest
    |z| of the sticking press grows with k."""
    counts, largest = [], []
    for k in (0, 1, 3, 6):
        task = make_task("wall-slide", sensor=SensorOptions(delay_steps=k))
        counts.append(ContactLinearizer(task, "stable").linearizer.num_states)
        largest.append(float(np.max(contact_stability(task, "stable", samples=1, slide=0.2).max_abs_z)))
    m = 2
    assert [c - counts[0] for c in counts] == [0, m, 3 * m, 6 * m]
    assert largest[0] < largest[1] < largest[2] < largest[3]


@pytest.mark.parametrize("k", [0, 4])
def test_the_delay_delays_the_reading_by_k_periods(k):
    """What the controller reads is the sensor's own reading (its
    ``contact_force`` log) through the filter's zero-order-hold recursion
    f_m ← a f_m + (1 − a) f, computed here, exactly k samples late."""
    from hybrid_drake.blocks.sensing import filter_pole

    task = make_task("wall-slide", duration=0.3, friction=0.0, sensor=SensorOptions(delay_steps=k))
    simulation = build_task_simulation(task, "stable")
    simulation.simulator.AdvanceTo(0.3)
    context = simulation.simulator.get_context()
    measured = simulation.loggers["measured_force"].FindLog(context).data()
    force = simulation.loggers["contact_force"].FindLog(context).data()
    a = filter_pole(1e-3, task.scenario.sensor.time_constant)
    filtered = np.zeros_like(force)
    for n in range(force.shape[1] - 1):
        filtered[:, n + 1] = a * filtered[:, n] + (1 - a) * force[:, n]
    assert np.max(np.abs(filtered[:, 10:250])) > 1.0                  # the press is in the window
    np.testing.assert_allclose(measured[:, 10 + k:250], filtered[:, 10:250 - k], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(measured[:, :k], 0.0)


def test_stability_sees_the_delay_and_says_what_it_ignores(tmp_path, capsys):
    path = tmp_path / "s.json"
    assert main(["stability", "--scheme", "stable", "--samples", "1", "--sensor-delay", "3",
                 "--sensor-noise", "0.5", "--sensor-dropout", "1:2", "--json", str(path)]) == 0
    err = capsys.readouterr().err
    note = [line for line in err.splitlines() if "ignored by the analysis" in line]
    assert len(note) == 1 and "--sensor-noise" in note[0] and "--sensor-dropout" in note[0]
    data = json.loads(path.read_text())
    assert data["sensor_faults"] == {"bias": 0.0, "noise_std": 0.0, "dropouts": [], "delay_steps": 3}


@pytest.mark.parametrize("options, message", [
    (["--sensor-noise", "-1"], "--sensor-noise must be >= 0"),
    (["--sensor-delay", "-2"], "--sensor-delay must be >= 0"),
    (["--sensor-dropout", "2:1"], "--sensor-dropout must be T0:T1"),
    (["--sensor-dropout", "1"], "--sensor-dropout must be T0:T1"),
    (["--sensor-bias", "nan"], "--sensor-bias must be finite"),
])
def test_bad_faults_are_one_line_exit_2(options, message, capsys):
    assert main(["simulate", "--duration", "0.01", *options]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


def test_the_continuous_loop_refuses_a_sampled_fault(capsys):
    assert main(["stability", "--time-step", "0", "--contact", "hydroelastic-sap-5mm", "--sensor-delay", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--sensor-delay" in err and "--time-step > 0" in err


@pytest.mark.parametrize("command", ["simulate", "stability", "sweep"])
def test_every_command_has_the_same_fault_options_with_defaults(command, capsys):
    assert main([command, "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for option in ("--sensor-bias N", "--sensor-noise N", "--sensor-dropout T0:T1", "--sensor-delay STEPS",
                   "--seed"):
        assert option in text
    assert text.count("(default: 0") >= 4          # bias, noise, delay, seed


def test_a_sweep_records_its_faults(tmp_path):
    from hybrid_drake.studies.sweeps import sweep_points

    faults = SensorFaults(bias=0.5, delay_steps=2)
    points = sweep_points("wall-slide", "two-link", ["stable"], [], None, 0, 0.05, faults=faults)
    task, _, _ = points[0].setup()
    assert task.scenario.sensor.delay_steps == 2
    np.testing.assert_allclose(task.scenario.sensor.bias, 0.5 * task.normal)
    plain = sweep_points("wall-slide", "two-link", ["stable"], [], None, 0, 0.05)
    assert points[0].key() != plain[0].key()


def test_a_sweep_command_passes_its_faults_to_every_run(tmp_path):
    """sweep --sensor-bias: every run presses the bias less (Drake's contact
    force against the unbiased sweep's), and summary.json says the faults."""
    def sweep(name, *options):
        out = tmp_path / name
        assert main(["sweep", "--scheme", "stable", "--vary", "friction=0:0:1", "--duration", "1.0",
                     "--workers", "1", "--out", str(out), *options]) == 0
        records = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
        return records, json.loads((out / "summary.json").read_text())

    (clean,), _ = sweep("clean")
    (biased,), summary = sweep("biased", "--sensor-bias", "0.8", "--sensor-delay", "1")
    assert summary["sensor_faults"] == {"bias": 0.8, "noise_std": 0.0, "dropouts": [], "delay_steps": 1}
    assert biased["key"] != clean["key"] and biased["faults"]["bias"] == 0.8
    # the steady force error is |f − f_d| / f_d of the true force: 0.8 N of 10 N
    assert biased["force_error_steady_rel"] == pytest.approx(0.08, abs=0.005)
    assert clean["force_error_steady_rel"] < 0.005
