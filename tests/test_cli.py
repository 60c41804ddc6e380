"""The command line: outputs against Eq. 57, and one-line errors on bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from hybrid_drake import an_hollerbach as ah
from hybrid_drake.cli import main
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION


def test_root_locus_json_matches_eq57(tmp_path, capsys):
    path = tmp_path / "locus.json"
    plot = tmp_path / "locus.png"
    assert main(["root-locus", "--scheme", "zhang-paul", "--theta1", "0", "--theta2=90:70:11",
                 "--json", str(path), "--plot", str(plot)]) == 0
    data = json.loads(path.read_text())
    assert data["scheme"] == "zhang-paul" and data["theta1_deg"] == 0.0
    np.testing.assert_allclose(data["theta2_deg"], np.linspace(90, 70, 11))
    for theta2, eigenvalues, worst in zip(data["theta2_deg"], data["eigenvalues"], data["max_real_part"]):
        expected = ah.eigenvalues(0.0, np.radians(theta2), CASE2_SELECTION, CASE2_KP, CASE2_KV)
        expected_roots = expected[np.argsort(np.abs(expected))[2:]]
        assert worst == pytest.approx(np.max(expected_roots.real), rel=1e-8)
        assert len(eigenvalues) == 4 and all(len(z) == 2 for z in eigenvalues)
    assert plot.stat().st_size > 10_000
    assert "unstable" in capsys.readouterr().out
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


def test_reproduce_writes_both_figures_and_the_table(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for name in ("figure5.png", "figure6.png", "figure5_stable.json", "figure6_zhang-paul.json", "summary.json"):
        assert (tmp_path / name).stat().st_size > 0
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
    (["root-locus", "--kp", "2500,400,1"], "joints"),
    (["root-locus", "--kv=-300,30"], "non-negative"),
    (["root-locus", "--theta1", "nan"], "finite"),
    (["root-locus", "--kp", "nan,1"], "NaN"),
    (["root-locus", "--theta2=90:70"], "START:STOP:STEPS"),
    (["root-locus", "--theta2=90:70:0"], "at least 1"),
    (["root-locus", "--theta2=a:70:3"], "numbers"),
    (["root-locus", "--scheme", "raibert"], "invalid choice"),
    (["teleport"], "invalid choice"),
]


@pytest.mark.parametrize("argv, message", BAD_INPUTS)
def test_bad_input_is_one_line_and_nonzero(argv, message, capsys):
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("hybrid-drake: error:")
    assert "Traceback" not in captured.err


def test_console_script_runs_as_a_process(tmp_path):
    result = subprocess.run([sys.executable, "-m", "hybrid_drake.cli", "root-locus", "--selection", "2,0"],
                            capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "Traceback" not in result.stderr


def test_unwritable_output_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["root-locus", "--theta2=90:89:2", "--json", str(blocker / "out.json")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hybrid-drake: error:")
