"""Every example runs, for a short fixed duration, and its numbers hold."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _eq57_max_root(theta2_deg):
    eig = ah.eigenvalues(0.0, np.radians(theta2_deg), CASE2_SELECTION, CASE2_KP, CASE2_KV)
    return np.max(eig[np.argsort(np.abs(eig))[2:]].real)


def test_case2_root_locus(tmp_path, capsys):
    """The onset bisected on Drake's linearization brackets Eq. 57's crossing
    from both sides, for J⁻¹SJ (Zhang–Paul); (SJ)⁺ is stable throughout."""
    worst = load("case2_root_locus").main(["--points", "11", "--plot", str(tmp_path / "c.png")])
    assert capsys.readouterr().out.endswith(f"wrote {tmp_path / 'c.png'}\n")
    onset = worst["onset_deg"]
    assert _eq57_max_root(onset - 1e-3) > 0 > _eq57_max_root(onset + 1e-3)
    assert onset == pytest.approx(79.677, abs=1e-3)
    assert worst["zhang-paul"] > 0 > worst["stable"]


def test_wall_slide(tmp_path, capfd, caplog):
    """Both schemes press the wall; the example prints the simulate table,
    one `wrote PATH` per file as it is written, and none of Drake's
    messages (the rigid half-space warning every scene with a wall logs)."""
    results = load("wall_slide").main(["--schemes", "stable,zhang-paul", "--duration", "0.4",
                                       "--plot", str(tmp_path / "w.png"), "--json", str(tmp_path / "w.json")])
    out, err = capfd.readouterr()
    lines = out.splitlines()
    assert lines[0].startswith("scheme ") and lines[1].startswith("stable ") and lines[2].startswith("zhang-paul ")
    assert lines[-2:] == [f"wrote {tmp_path / 'w.png'}", f"wrote {tmp_path / 'w.json'}"]
    assert "drake" not in err.lower() and "half spaces" not in out + err
    assert not [r for r in caplog.records if r.name.startswith("drake")]     # none reached Python's logging
    assert [r["scheme"] for r in json.loads((tmp_path / "w.json").read_text())] == ["stable", "zhang-paul"]
    assert [r.scheme for r in results] == ["stable", "zhang-paul"]
    assert not results[0].diverged and results[0].normal_force.max() > 5.0
    assert (tmp_path / "w.png").stat().st_size > 10_000


def test_approach(tmp_path):
    results = load("approach").main(["--schemes", "stable", "--duration", "0.5", "--plot", str(tmp_path / "a.png")])
    assert not results[0].diverged and results[0].normal_force.max() > 5.0   # it reached the wall


def test_stretch_damping_keeps_the_stable_scheme_bounded(tmp_path):
    """Through the stretched singularity: undamped (rank threshold only) the
    stable scheme leaves its bounds, with the default damping it neither
    diverges nor exceeds 5 rad/s."""
    undamped, damped = load("stretch").main(["--plot", str(tmp_path / "s.png")])
    assert undamped.diverged
    assert not damped.diverged and damped.peak_joint_speed < 5.0
    assert damped.contact_lost is None
    assert (tmp_path / "s.png").stat().st_size > 10_000


def test_torque_redistribution_lowers_the_effort_ratios_and_keeps_the_task(tmp_path):
    """z_τ (effort) against z_τ = 0 on the three-link wall-slide: the largest
    |τ_i|/τ_max,i at the end at least 15 % lower, the force within 5 % and
    the tracking within 3 mm, no contact lost."""
    without, with_z_tau = load("torque_redistribution").main(["--duration", "3.0", "--plot", str(tmp_path / "t.png")])
    for result in (without, with_z_tau):
        assert not result.diverged and result.contact_lost is None
        assert result.force_error_steady_rel < 0.05 and result.tracking_rms_m < 3e-3
    assert with_z_tau.effort_ratio[-1].max() < 0.85 * without.effort_ratio[-1].max()
    assert (tmp_path / "t.png").stat().st_size > 10_000


def test_table_circle_on_the_panda(tmp_path):
    """The Panda presses on the table, all three schemes keep contact near
    15 N, and their 1 ms loops in contact are stable where analysed."""
    results, analyses = load("table_circle").main(["--duration", "0.8", "--samples", "2",
                                                   "--plot", str(tmp_path / "c.png")])
    for result, stability in zip(results, analyses):
        assert not result.diverged and result.contact_lost is None
        assert abs(result.normal_force[-1] - 15.0) < 1.5
        assert stability.max_abs_z.max() < 1.0
    assert (tmp_path / "c.png").stat().st_size > 10_000


@pytest.mark.parametrize("name", sorted(p.stem for p in EXAMPLES.glob("*.py")))
def test_help_describes_the_example_and_every_option(name, capsys):
    """``--help`` shows the module's whole docstring (not its first line
    only) and a description with its default for every option."""
    module = load(name)
    with pytest.raises(SystemExit) as done:
        module.main(["--help"])
    assert done.value.code == 0
    help_text = capsys.readouterr().out
    paragraphs = [" ".join(p.split()) for p in module.__doc__.split("\n\n") if p.strip()]
    flat = " ".join(help_text.split())
    assert len(paragraphs) >= 2 and all(p in flat for p in paragraphs)
    options = help_text.split("options:", 1)[1]
    entries = [e for e in options.split("\n  -") if e.strip()][1:]          # less -h, --help
    assert entries
    for entry in entries:
        words = " ".join(entry.split())
        assert "(default:" in words, words
