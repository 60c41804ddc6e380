"""Every example runs, for a short fixed duration, and its numbers hold."""

import importlib.util
from pathlib import Path

import numpy as np

from hybrid_drake import an_hollerbach as ah
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_case2_root_locus(tmp_path):
    worst = load("case2_root_locus").main(["--points", "11", "--plot", str(tmp_path / "c.png")])
    onset = worst["onset_deg"]
    eig = ah.eigenvalues(0.0, np.radians(onset - 0.01), CASE2_SELECTION, CASE2_KP, CASE2_KV)
    assert np.max(eig[np.argsort(np.abs(eig))[2:]].real) > 0 > worst["stable"]


def test_wall_slide(tmp_path):
    results = load("wall_slide").main(["--schemes", "stable,zhang-paul", "--duration", "0.4",
                                       "--plot", str(tmp_path / "w.png")])
    assert [r.scheme for r in results] == ["stable", "zhang-paul"]
    assert not results[0].diverged and results[0].normal_force.max() > 5.0
    assert (tmp_path / "w.png").stat().st_size > 10_000


def test_approach(tmp_path):
    results = load("approach").main(["--schemes", "stable", "--duration", "0.5", "--plot", str(tmp_path / "a.png")])
    assert not results[0].diverged and results[0].normal_force.max() > 5.0   # it reached the wall
