"""The command line: outputs against Eq. 57, one-line errors on bad input
(before anything is computed), readable tables, and its figures."""

import argparse
import importlib.metadata
import io
import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.colors import to_hex

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake import cli, outputs, plotting
from hybrid_drake.application import locus
from hybrid_drake.application.formatting import format_contact_loss, format_fixed, format_percent
from hybrid_drake.application.tables import task_table
from hybrid_drake.analysis.eigenanalysis import Eigenanalysis
from hybrid_drake.cli import main
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION, SCHEMES
from hybrid_drake.progress import Progress
from hybrid_drake.tasks.contact_tasks import TaskResult


def wrote_paths(out: str) -> list[str]:
    return [line[len("wrote "):] for line in out.splitlines() if line.startswith("wrote ")]


def test_root_locus_json_matches_eq57(tmp_path, capsys):
    path = tmp_path / "locus.json"
    plot = tmp_path / "locus.png"
    assert main(["root-locus", "--scheme", "zhang-paul", "--theta1", "0", "--theta2=90:70:11",
                 "--json", str(path), "--plot", str(plot)]) == 0
    data = json.loads(path.read_text())
    assert data["scheme"] == "zhang-paul" and data["theta1_deg"] == 0.0 and data["time_step"] == 0.0
    np.testing.assert_allclose(data["theta2_deg"], np.linspace(90, 70, 11))
    for theta2, eigenvalues, worst in zip(data["theta2_deg"], data["eigenvalues"], data["max_real_part"]):
        expected = ah.eigenvalues(0.0, np.radians(theta2), CASE2_SELECTION, CASE2_KP, CASE2_KV)
        expected_roots = expected[np.argsort(np.abs(expected))[2:]]
        assert worst == pytest.approx(np.max(expected_roots.real), rel=1e-8)
        assert len(eigenvalues) == 4 and all(len(z) == 2 for z in eigenvalues)
    assert plot.stat().st_size > 10_000
    out = capsys.readouterr().out
    assert "unstable" in out and wrote_paths(out) == [str(path), str(plot)]
    # Sufficiency (Section 5): where J⁻¹SJ is unstable, a condition fails.
    for worst, one, two in zip(data["max_real_part"], data["condition_I"], data["condition_II"]):
        assert worst < 0 or not (one and two)


def test_root_locus_with_rotated_frame_and_other_gains(tmp_path):
    path = tmp_path / "locus.json"
    assert main(["root-locus", "--scheme", "stable", "--theta2=-60:60:5", "--selection", "1,0",
                 "--frame-angle", "30", "--kp", "900,100", "--kv", "90,10", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    R = np.array([[c, -s], [s, c]])
    S = R @ np.diag([1.0, 0.0]) @ R.T
    for theta2, worst in zip(data["theta2_deg"], data["max_real_part"]):
        expected = ah.eigenvalues(0.0, np.radians(theta2), S, (900, 100), (90, 10), stable=True)
        roots = expected[np.argsort(np.abs(expected))[2:]]
        assert worst == pytest.approx(np.max(roots.real), rel=1e-8)


def test_negative_values_after_a_space_are_values(tmp_path, capsys):
    path = tmp_path / "locus.json"
    assert main(["root-locus", "--scheme", "stable", "--theta2", "-60:60:3", "--theta1", "-10",
                 "--kv", "300,30", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert data["theta2_deg"] == [-60.0, 0.0, 60.0] and data["theta1_deg"] == -10.0
    capsys.readouterr()
    # A negative gain now reaches the gain check, which refuses it in one line.
    assert main(["root-locus", "--kp", "-1,1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "non-negative" in err[0] and "expected one argument" not in err[0]


def test_root_locus_scheme_list_writes_one_file_per_scheme(tmp_path, capsys):
    json_path, plot_path = tmp_path / "out" / "locus.json", tmp_path / "out" / "locus.png"
    assert main(["root-locus", "--scheme", "stable,zhang-paul", "--theta2=90:80:3",
                 "--json", str(json_path), "--plot", str(plot_path)]) == 0
    out = capsys.readouterr().out
    expected = []
    for scheme in ("stable", "zhang-paul"):
        data = json.loads((tmp_path / "out" / f"locus_{scheme}.json").read_text())
        assert data["scheme"] == scheme and len(data["max_real_part"]) == 3
        assert (tmp_path / "out" / f"locus_{scheme}.png").stat().st_size > 10_000
        expected += [str(tmp_path / "out" / f"locus_{scheme}.{ext}") for ext in ("json", "png")]
    assert not json_path.exists() and not plot_path.exists()
    assert wrote_paths(out) == expected
    assert out.count("stable: 3 configurations") == 1 and out.count("zhang-paul: 3 configurations") == 1


def test_root_locus_all_schemes_discrete(tmp_path, capsys):
    path = tmp_path / "locus.json"
    assert main(["root-locus", "--scheme", "all", "--theta2=90:70:2", "--time-step", "1e-3",
                 "--json", str(path)]) == 0
    out = capsys.readouterr().out
    for scheme in SCHEMES:
        data = json.loads((tmp_path / f"locus_{scheme}.json").read_text())
        assert data["time_step"] == 1e-3 and len(data["max_abs_z"]) == 2
        assert len(data["s_plane_eigenvalues"]) == 2
    # J⁻¹SJ at 70° is unstable: outside the unit circle.
    zhang = json.loads((tmp_path / "locus_zhang-paul.json").read_text())
    assert zhang["max_abs_z"][1] > 1 > zhang["max_abs_z"][0]
    assert "largest |z|" in out and len(wrote_paths(out)) == len(SCHEMES)


def test_reproduce_writes_both_figures_and_the_table(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    names = ("figure5.png", "figure6.png", "figure5_stable.json", "figure5_generalized.json",
             "figure6_zhang-paul.json", "figure6_craig-raibert.json", "summary.json")
    for name in names:
        assert (tmp_path / name).stat().st_size > 0
    assert sorted(wrote_paths(out)) == sorted(str(tmp_path / name) for name in names)
    summary = {row["scheme"]: row for row in json.loads((tmp_path / "summary.json").read_text())}
    assert summary["stable"]["max_real_part"] < 0 and summary["stable"]["unstable_from_theta2_deg"] is None
    assert summary["stable"]["conditions_met_fraction"] == 1.0          # (SJ)⁺: always met
    assert summary["zhang-paul"]["conditions_met_fraction"] < 1.0      # J⁻¹SJ: not
    onset = summary["zhang-paul"]["unstable_from_theta2_deg"]
    assert 70 < onset < 90 and "unstable from" in out
    # The onset is where Eq. 57's largest real root crosses zero.
    def largest(theta2_deg):      # Eq. 57, without its structural double zero
        eigenvalues = ah.eigenvalues(0.0, np.radians(theta2_deg), CASE2_SELECTION, CASE2_KP, CASE2_KV)
        return np.max(eigenvalues[np.argsort(np.abs(eigenvalues))[2:]].real)
    assert largest(onset + 1e-3) < 0 < largest(onset - 1e-3)
    figure5 = json.loads((tmp_path / "figure5_stable.json").read_text())
    assert len(figure5["theta2_deg"]) == 1801 and max(figure5["max_real_part"]) < 0


BAD_INPUTS = [
    (["root-locus", "--selection", "0.5,1"], "0 or 1"),
    (["root-locus", "--selection", "0,1;1,0"], "idempotent"),
    (["root-locus", "--selection", "0,1,1"], "dimensions"),
    (["root-locus", "--selection", "0,0"], "no position-controlled axis"),
    (["root-locus", "--selection", "0,0;0,0"], "no position-controlled axis"),
    (["root-locus", "--selection", "1,0;0,0", "--frame-angle", "30"], "diagonal --selection only"),
    (["root-locus", "--kp", "2500,400,1"], "joints"),
    (["root-locus", "--kv=-300,30"], "non-negative"),
    (["root-locus", "--theta1", "nan"], "finite"),
    (["root-locus", "--kp", "nan,1"], "NaN"),
    (["root-locus", "--theta2=90:70"], "START:STOP:STEPS"),
    (["root-locus", "--theta2=90:70:0"], "at least 1"),
    (["root-locus", "--theta2=90:70:100000001"], "at most 100000"),
    (["root-locus", "--theta2=a:70:3"], "numbers"),
    (["root-locus", "--scheme", "raibert"], "unknown scheme"),
    (["root-locus", "--scheme", "stable,"], "empty entry"),
    (["root-locus", "--time-step", "-1"], "--time-step"),
    (["root-locus", "--damping", "-1"], "damping"),
    (["simulate", "--duration", "1e9"], "at most 3600 s"),
    (["simulate", "--duration", "1e5"], "at most 3600 s"),
    (["simulate", "--duration", "100", "--time-step", "1e-5"], "at most 3600000"),
    (["simulate", "--duration", "0"], "> 0"),
    (["simulate", "--time-step", "10"], "shorter than --duration"),
    (["simulate", "--task", "teleport"], "unknown task"),
    (["simulate", "--scheme", "all,stable"], "unknown scheme"),
    (["stability", "--samples", "5000"], "at most 1000"),
    (["stability", "--samples", "0"], "at least 1"),
    (["teleport"], "invalid choice"),
]


@pytest.mark.parametrize("argv, message", BAD_INPUTS)
def test_bad_input_is_one_line_and_nonzero(argv, message, capsys):
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("hybrid-drake: error:")
    assert "Traceback" not in captured.err and captured.out == ""


def test_console_script_runs_as_a_process(tmp_path):
    result = subprocess.run([sys.executable, "-m", "hybrid_drake.cli", "root-locus", "--selection", "2,0"],
                            capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "Traceback" not in result.stderr


@pytest.fixture
def no_computation(monkeypatch):
    """Every command's expensive first step fails the test if reached."""
    def refuse(*args, **kwargs):
        raise AssertionError("computed before checking the output paths")

    import hybrid_drake.analysis.reproduce
    import hybrid_drake.analysis.stability
    import hybrid_drake.tasks.contact_tasks

    monkeypatch.setattr(locus, "theta2_sweep", refuse)
    monkeypatch.setattr(locus, "root_locus_sweep", refuse)
    monkeypatch.setattr(hybrid_drake.analysis.reproduce, "root_locus_sweep", refuse)
    monkeypatch.setattr(hybrid_drake.tasks.contact_tasks, "make_task", refuse)
    monkeypatch.setattr(hybrid_drake.analysis.stability, "contact_stability", refuse)


@pytest.mark.parametrize("command", [
    ["root-locus", "--json", "{blocked}/out.json"],
    ["root-locus", "--scheme", "all", "--plot", "{blocked}/deeper/out.png"],
    ["root-locus", "--json", "{directory}"],
    ["reproduce", "--out", "{blocked}"],
    ["simulate", "--json", "{blocked}/out.json"],
    ["simulate", "--plot", "{blocked}/out.png"],
    ["simulate", "--scheme", "stable,zhang-paul", "--html", "{blocked}/run.html"],
    ["stability", "--plot", "{blocked}/out.png"],
    ["stability", "--json", "{directory}"],
])
def test_unwritable_output_fails_first(command, tmp_path, capsys, no_computation):
    blocked = tmp_path / "file"            # a file where a folder would have to be
    blocked.write_text("")
    directory = tmp_path / "folder"        # a folder where the file would be
    directory.mkdir()
    argv = [a.format(blocked=blocked, directory=directory) for a in command]
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hybrid-drake: error: cannot write")
    assert captured.out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "folder"] and not any(directory.iterdir())


def test_check_writable_accepts_new_folders_and_creates_nothing(tmp_path):
    target = tmp_path / "a" / "b" / "out.json"
    assert outputs.check_writable(target, "--json") == target
    assert not (tmp_path / "a").exists()


def test_version_and_bare_command(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"hybrid-drake {importlib.metadata.version('hybrid-drake')}"
    assert main([]) == 0
    out = capsys.readouterr().out
    for command in ("root-locus", "reproduce", "simulate", "stability"):
        assert f"    {command}" in out


def _subcommands():
    parser = cli.make_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


@pytest.mark.parametrize("command", ["root-locus", "reproduce", "simulate", "stability"])
def test_help_describes_every_option_with_its_default(command, capsys):
    subparser = _subcommands()[command]
    options = [a for a in subparser._actions if a.option_strings and a.dest != "help"]
    assert options and all(a.help for a in options)
    assert main([command, "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for action in options:
        assert action.option_strings[-1] in text
        if action.default is not None:
            assert f"(default: {action.default})" in text


def test_help_states_the_size_limits(capsys):
    main(["root-locus", "--help"])
    main(["simulate", "--help"])
    main(["stability", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "at most 100000" in text and "at most 3600 s" in text and "at most 1000" in text


@pytest.mark.parametrize("fraction, text", [
    (17.1, "1710%"), (17.123, "1712%"), (0.171, "17.1%"), (0.0061, "0.610%"), (0.99997, "100%"),
    (0.0, "0%"), (1e-9, "<0.001%"), (float("nan"), "-"), (None, "-"), (-0.25, "-25.0%"),
])
def test_percentages_read_as_numbers(fraction, text):
    assert format_percent(fraction) == text


def test_fixed_notation_never_has_an_exponent():
    for k in range(-6, 10):
        for mantissa in (1.0, 2.345, 9.9996):
            text = format_fixed(mantissa * 10.0 ** k)
            assert "e" not in text and "E" not in text
            if k >= 0:
                assert float(text) == pytest.approx(mantissa * 10.0 ** k, rel=6e-3)


def test_contact_loss_column():
    assert format_contact_loss(None, False) == "-"
    assert format_contact_loss(1.907, False) == "1.91 s"
    assert format_contact_loss(1.907, True) == "1.91 s, back"


def _result(scheme, lost=None, regained=False, error=0.005, overshoot=0.08, torque=(20.5, 3.0), diverged=False,
            events=(), force=10.0, peak_force=None):
    time = np.linspace(0.0, 3.0, 301)
    normal = np.full(time.size, force)
    if peak_force is not None:
        normal[150] = peak_force
    if lost is not None:
        normal[time >= lost] = 0.0
    return TaskResult("two-link", scheme, "wall-slide", diverged, "joint speed above 50 rad/s" if diverged else "",
                      time, normal, 1e-3 * time, 1e-3 * time, np.column_stack([0 * time, 1 + 0 * time]), force,
                      error, 4e-4, overshoot, 0.0, list(events), np.array(torque), 3.0, lost, regained)


def test_task_table_shows_contact_loss_and_peak_torque():
    rows = task_table([
        _result("craig-raibert", lost=1.907, regained=True, error=1.0, overshoot=46.51, torque=(4788.2, 12.0)),
        _result("zhang-paul", lost=1.907, error=0.99, overshoot=17.1),
        _result("stable", error=0.00465, overshoot=0.0822),
        _result("generalized", lost=2.4, events=[{"time": 2.4, "event": "wall removed"}]),
    ])
    header, craig, zhang, stable, generalized = rows
    assert "contact lost" in header and "peak |τ|" in header
    assert "1.91 s, back" in craig and "4651%" in craig and "4788 N·m" in craig and "briefly" in craig
    assert "1.91 s " in zhang and "back" not in zhang and "1710%" in zhang and "for good" in zhang
    assert " - " in stable and "0.465%" in stable and "8.22%" in stable and "20.5 N·m" in stable
    assert "wall removed" in generalized and "2.40 s" in generalized
    assert not any("e+" in row or "e-" in row for row in rows)


def test_simulate_prints_the_table_and_what_it_wrote(tmp_path, capsys):
    json_path, plot_path = tmp_path / "run.json", tmp_path / "run.png"
    assert main(["simulate", "--scheme", "stable", "--task", "wall-slide", "--duration", "0.05",
                 "--json", str(json_path), "--plot", str(plot_path)]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert "contact lost" in lines[1] and lines[2].startswith("stable")
    assert wrote_paths(captured.out) == [str(json_path), str(plot_path)]
    data = json.loads(json_path.read_text())
    assert {"peak_torque", "peak_joint_speed", "contact_lost", "contact_regained"} <= data.keys()
    assert len(data["time"]) == 51 and plot_path.stat().st_size > 10_000
    assert "simulate wall-slide stable:   0%" in captured.err.splitlines()[0]      # progress from the start


def test_html_per_scheme_and_drake_messages_silenced(tmp_path):
    html = tmp_path / "run.html"
    result = subprocess.run([sys.executable, "-m", "hybrid_drake.cli", "simulate", "--scheme", "stable,generalized",
                             "--duration", "0.01", "--contact", "hydroelastic-sap-5mm", "--html", str(html)],
                            capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    expected = [str(tmp_path / "run_stable.html"), str(tmp_path / "run_generalized.html")]
    assert wrote_paths(result.stdout) == expected and not html.exists()
    assert all((tmp_path / name).stat().st_size > 1000 for name in ("run_stable.html", "run_generalized.html"))
    assert "Meshcat" not in result.stderr and "half spaces" not in result.stderr


def test_progress_speaks_at_the_start_and_at_least_every_interval():
    now = [0.0]
    stream = io.StringIO()
    progress = Progress("job", stream=stream, interval=10.0, clock=lambda: now[0])
    progress.start(100.0)
    assert stream.getvalue() == "job:   0% (0.0 s)\n"
    now[0] = 5.0
    progress(30.0, 100.0)                         # too soon, even three tenths on: quiet (a log stays sparse)
    now[0] = 12.0
    progress(32.0, 100.0)                         # 12 s without a word
    now[0] = 13.0
    progress(60.0, 100.0)                         # quiet again
    progress(100.0, 100.0)                        # the end, always
    lines = stream.getvalue().splitlines()
    assert len(lines) == 3 and lines[1].startswith("job:  32% (12.0 s, about 26 s left")
    assert lines[2].startswith("job: 100%")
    silent = io.StringIO()
    Progress("job", stream=silent, enabled=False).start(10)
    assert silent.getvalue() == ""


# Figures.

@pytest.fixture
def figures(monkeypatch):
    """The figures the plotting functions make, kept open."""
    made = []

    def keep(figure, path):
        made.append(figure)
        return path

    monkeypatch.setattr(plotting, "_save", keep)
    yield made
    for figure in made:
        plotting.plt.close(figure)


def test_a_scheme_has_one_style_and_generalized_shows_over_stable():
    colours = {plotting.scheme_style(s)["color"] for s in SCHEMES}
    assert len(colours) == len(SCHEMES)
    stable, generalized = plotting.scheme_style("stable"), plotting.scheme_style("generalized")
    assert generalized["ls"] == "--" and generalized["zorder"] > stable["zorder"] and stable["lw"] > generalized["lw"]


def test_task_plot_colours_events_and_clipping(figures):
    results = [_result("stable"), _result("zhang-paul", peak_force=412.0),
               _result("generalized", lost=2.4, events=[{"time": 2.4, "event": "wall removed"}])]
    plotting.plot_task_results(results, "unused.png", "test")
    (figure,) = figures
    panels = [ax for ax in figure.axes if ax.axison]
    legend_ax = next(ax for ax in figure.axes if not ax.axison)  # the legends' column, beside the panels
    force_ax, *others = panels
    assert len(others) == 3                                    # position, θ1, θ2
    schemes = {to_hex(plotting.scheme_style(r.scheme)["color"]) for r in results}
    for ax in panels:                                          # each scheme's colour in every panel
        assert schemes <= {to_hex(line.get_color()) for line in ax.get_lines()}
    labels = [t.get_text() for t in legend_ax.get_legend().get_texts()]
    assert "wall removed (2.4 s)" in labels and "generalized: contact lost" in labels
    clipped = " ".join(label for label in labels if "beyond the axis" in label)
    assert "zhang-paul: peak 412 N" in clipped and force_ax.get_ylim()[1] == pytest.approx(30.0)
    assert force_ax.get_legend() is None                       # no legend over the traces


def _analyses(values, discrete=False):
    """Eigenanalyses with a conjugate pair whose real part (s) or modulus (z) is each value."""
    h = 1e-3 if discrete else 0.0
    out = []
    for v in values:
        roots = np.array([v + 2j, v - 2j]) if not discrete else v * np.exp(np.array([0.05j, -0.05j]))
        out.append(Eigenanalysis(roots, np.array([1.0 + 0j]) if discrete else np.zeros(1, dtype=complex), h))
    return out


def test_root_locus_plot_marks_the_onset_and_the_unstable_half_plane(figures):
    theta2 = np.linspace(90, 70, 5)
    locus = SimpleNamespace(scheme="zhang-paul", analyses=_analyses([-2.0, -1.0, 1.0, 2.0, 3.0]))
    plotting.plot_root_locus(locus, theta2, "unused.png", "Figure 6", onset=79.68)
    ax_roots, ax_worst = figures[0].axes[:2]
    assert "79.68" in " ".join(t.get_text() for t in ax_worst.get_legend().get_texts())
    assert any(line.get_xdata()[0] == pytest.approx(79.68) for line in ax_worst.get_lines())
    legend = " ".join(t.get_text() for t in ax_roots.get_legend().get_texts())
    assert "unstable: Re λ > 0" in legend and "79.68" in legend


def test_signed_sweep_draws_both_signs(figures):
    theta2 = np.linspace(-90, 90, 7)
    locus = SimpleNamespace(scheme="stable", analyses=_analyses(-5.0 - np.abs(theta2) / 90))
    plotting.plot_root_locus(locus, theta2, "unused.png", "Figure 5")
    ax_roots = figures[0].axes[0]
    rings, dots = ax_roots.collections[:2]
    assert len(rings.get_offsets()) == 6 and len(dots.get_offsets()) == 8      # 3 negative, 4 non-negative θ2
    assert np.all(rings.get_facecolors()[:, 3] == 0)                          # hollow: the dots show inside


def test_discrete_plot_has_the_unit_circle_and_max_abs_z(figures):
    analyses = _analyses([0.98, 0.995, 1.01], discrete=True)
    locus = SimpleNamespace(scheme="zhang-paul", analyses=analyses)
    plotting.plot_root_locus(locus, [0.0, 100.0, 200.0], "unused.png", "in contact",
                             parameter_name="position along the wall (mm)")
    ax_roots, ax_worst = figures[0].axes[:2]
    circle = [p for p in ax_roots.patches if np.allclose(np.hypot(*p.get_xy().T), 1.0)]     # the unit circle
    assert circle and ax_roots.get_xlabel() == "Re z" and ax_worst.get_ylabel() == "largest |z| − 1"
    worst = ax_worst.get_lines()[0]
    np.testing.assert_allclose(worst.get_ydata(), [-0.02, -0.005, 0.01], atol=1e-12)
    assert any(np.allclose(line.get_ydata(), 0.0) for line in ax_worst.get_lines()[1:])
    assert "|z| > 1" in " ".join(t.get_text() for t in ax_roots.get_legend().get_texts())


def test_one_sample_plot_has_no_empty_panel(figures):
    locus = SimpleNamespace(scheme="stable", analyses=_analyses([0.99], discrete=True))
    plotting.plot_root_locus(locus, [0.0], "unused.png", "approach", parameter_name="position along the wall (mm)")
    ax_roots, ax_worst = figures[0].axes[:2]
    worst = ax_worst.get_lines()[0]
    assert worst.get_marker() == "o" and len(worst.get_ydata()) == 1
    assert ax_worst.texts and "0.99" in ax_worst.texts[0].get_text()
