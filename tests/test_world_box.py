"""tune over a box of worlds: the corners and seeded inside points, the
re-tune at the worst failing world, the certificate of the worst world."""


import pytest

from hybrid_drake.cli import main
from hybrid_drake.studies import tuning
from hybrid_drake.studies.tuning import Certificate, TuneResult
from hybrid_drake.studies.world_box import WorldBox, box_cost, tune_box


def test_a_box_has_every_corner_and_seeded_points_inside():
    box = WorldBox(stiffness=(2450.0, 24500.0), friction=(0.1, 0.8), payload=(0.0, 2.0))
    corners = box.corners()
    assert len(corners) == 8 and {"stiffness": 2450.0, "friction": 0.8, "payload": 2.0} in corners
    inside = box.interior()
    assert inside == box.interior() and inside != box.interior(seed=1)          # seeded
    for point in inside:
        assert 2450 <= point["stiffness"] <= 24500 and 0.1 <= point["friction"] <= 0.8
        assert 0 <= point["payload"] <= 2
    assert WorldBox(friction=(0.2, 0.5)).corners() == [{"friction": 0.2}, {"friction": 0.5}]


@pytest.mark.parametrize("ranges, message", [
    ({"stiffness": (0.0, 10.0)}, "--stiffness-range 0:10: give LO:HI with 0 < LO <= HI"),
    ({"friction": (0.5, 0.2)}, "--friction-range 0.5:0.2"),
    ({"payload": (-1.0, 1.0)}, "0 <= LO <= HI"),
])
def test_a_bad_range_is_one_line(ranges, message):
    with pytest.raises(ValueError, match=message):
        WorldBox(**ranges)


def _certificate(z):
    return Certificate("stable", 1e-3, 11, z, -1e3 * __import__("math").log(z), [z], [0.0])


def test_the_box_retunes_at_the_worst_failing_world_and_reports_the_worst(monkeypatch):
    """A fake world where gains hold iff they were tuned at least as stiff
    as the world: the nominal gains fail the stiff corners, the re-tune at
    the stiffest failing corner holds them all."""
    box = WorldBox(stiffness=(1e3, 1e4), friction=(0.1, 0.8))
    tuned = []

    def tune(task, scheme, *args, **kwargs):
        tuned.append(task)
        return TuneResult(gains=task, certificate=_certificate(0.99), design={"omega": 10.0 + task["stiffness"] / 1e3})

    def certify(task, scheme, gains, *args, **kwargs):
        return _certificate(0.999 if gains["stiffness"] >= task["stiffness"] else 1.0 + task["stiffness"] * 1e-7)

    monkeypatch.setattr(tuning, "tune", tune)
    monkeypatch.setattr(tuning, "certify", certify)
    nominal = {"stiffness": 5e3, "friction": 0.2}
    result = tune_box(lambda world: {**nominal, **world}, nominal, box, "stable")
    assert [t["stiffness"] for t in tuned] == [5e3, 1e4]
    design = result.design["box"]
    assert design["tuned_at"]["stiffness"] == 1e4 and design["corners"] == 4 and design["interior"] == 2
    assert result.certificate.max_abs_z == 0.999 and len(design["worlds"]) == 6
    assert (design["omega"], design["nominal_omega"]) == (20.0, 15.0)
    assert "bandwidth ω 20.0 rad/s against 15.0 nominal (+33 %)" in box_cost(result.design)


def test_a_box_that_stays_uncertified_names_the_world(monkeypatch):
    monkeypatch.setattr(tuning, "tune", lambda task, *a, **k: TuneResult(task, _certificate(0.9), {"omega": 1.0}))
    monkeypatch.setattr(tuning, "certify", lambda task, *a, **k: _certificate(1.01 if task["friction"] > 0.5
                                                                                 else 0.9))
    with pytest.raises(ValueError, match=r"the box is not certified for stable: at \(μ 0.8\)"):
        tune_box(lambda world: {"friction": 0.2, **world}, {"friction": 0.2}, WorldBox(friction=(0.1, 0.8)),
                 "stable")


def test_tune_refuses_a_malformed_range_before_the_search(capsys, tmp_path):
    assert main(["tune", "--robot", "two-link", "--stiffness-range", "3000", "--out", str(tmp_path / "g.json")]) == 2
    assert capsys.readouterr().err.strip() == "hybrid-drake: error: --stiffness-range 3000: give LO:HI"


def test_stability_reports_each_corner_against_the_one_world_analysis(tmp_path, capsys):
    """Each corner's line equals stability run at that world alone."""
    import json

    out = tmp_path / "box.json"
    assert main(["stability", "--robot", "two-link", "--task", "wall-slide", "--scheme", "stable", "--samples", "1",
                 "--friction-range", "0.1:0.8", "--json", str(out)]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("stable at (")]
    assert [line.split(":")[0] for line in lines] == ["stable at (μ 0.1)", "stable at (μ 0.8)"]
    corners = json.loads(out.read_text())["corners"]
    single = tmp_path / "one.json"
    assert main(["stability", "--robot", "two-link", "--task", "wall-slide", "--scheme", "stable", "--samples", "1",
                 "--friction", "0.8", "--json", str(single)]) == 0
    alone = json.loads(single.read_text())
    worst = max([alone["max_abs_z"]] + ([alone["sliding"]["max_abs_z"]] if "sliding" in alone else []),
                key=lambda z: max(z) if isinstance(z, list) else z)
    worst = max(worst) if isinstance(worst, list) else worst
    assert corners[1]["max_abs_z"] == pytest.approx(worst, rel=1e-12)
