"""Stability maps over two joints, against the analytic Eq. 57."""

import json

import numpy as np
import pytest

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.studies import maps
from hybrid_drake.studies.maps import stability_map
from hybrid_drake.cli import main
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION


def eq57_max_real_part(q, stable):
    eig = ah.eigenvalues(*q, CASE2_SELECTION, CASE2_KP, CASE2_KV, stable)
    return np.max(eig[np.argsort(np.abs(eig))[2:]].real)


@pytest.mark.parametrize("scheme, stable", [("zhang-paul", False), ("stable", True)])
def test_map_values_equal_eq57(scheme, stable):
    theta1 = np.radians(np.linspace(-120, 120, 5))
    theta2 = np.radians(np.linspace(30, 150, 5))            # away from θ2 = 0, 180°: exact mappings
    m = stability_map(scheme, (0, 1), theta1, theta2, np.zeros(2))
    expected = np.array([[eq57_max_real_part((a, b), stable) for b in theta2] for a in theta1])
    np.testing.assert_allclose(m.values, expected, rtol=1e-8, atol=1e-9)
    assert m.stable_fraction == pytest.approx(np.mean(expected < 0))


def test_case2_boundary_on_the_map():
    """At θ1 = 0 the J⁻¹SJ map changes sign between θ2 = 79.6° and 79.8°
    (Case 2's onset, 79.677°), the discrete 1 ms map crosses |z| = 1 there too."""
    theta2 = np.radians([79.6, 79.8])
    for time_step, threshold in ((0.0, 0.0), (1e-3, 1.0)):
        m = stability_map("zhang-paul", (0, 1), np.zeros(1), theta2, np.zeros(2), time_step=time_step)
        assert m.values[0, 0] > threshold > m.values[0, 1]
        assert m.metric == ("max_abs_z" if time_step else "max_real_part")


def test_stability_map_cli(tmp_path, capsys):
    out = tmp_path / "map.json"
    plot = tmp_path / "map.png"
    assert main(["stability-map", "--scheme", "zhang-paul,stable", "--grid", "5", "--range=-90:90",
                 "--json", str(out), "--plot", str(plot)]) == 0
    data = json.loads(out.read_text())
    assert [d["scheme"] for d in data] == ["zhang-paul", "stable"]
    assert data[0]["joints"] == ["joint1", "joint2"] and np.array(data[0]["values"]).shape == (5, 5)
    assert data[1]["stable_fraction"] == 1.0 and data[0]["stable_fraction"] < 1.0
    assert plot.stat().st_size > 10_000
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--joints", "1"], "--joints takes two joints"),
    (["--joints", "1,7"], "no joint '7'"),
    (["--joints", "2,2"], "two different joints"),
    (["--grid", "1"], "--grid must be between 2"),
    (["--at", "0,0,0"], "--at has 3 angles but the arm has 2 joints"),
    (["--range", "10:-10"], "START < STOP"),
    (["--robot", "scara"], "unknown robot"),
])
def test_stability_map_bad_input(argv, message, capsys):
    assert main(["stability-map", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_rows_on_a_process_pool_give_the_same_map():
    """Drake diagrams do not pickle: each worker builds its own from the
    picklable RunDescription; the map does not depend on the spread of rows."""
    from concurrent.futures import ProcessPoolExecutor

    grid = np.radians(np.linspace(-150, 150, 4))
    serial = stability_map("zhang-paul", (0, 1), grid, grid, np.zeros(2))
    with ProcessPoolExecutor(2) as pool:
        pooled = stability_map("zhang-paul", (0, 1), grid, grid, np.zeros(2), executor=pool)
    np.testing.assert_array_equal(pooled.values, serial.values)


def test_progress_counts_cells_as_the_rows_finish():
    """The pool loop reports rows kept; the map counts them in cells, serial
    and on a pool alike, ending with every cell."""
    from concurrent.futures import ProcessPoolExecutor

    grid_a, grid_b = np.radians([-30.0, 0.0, 30.0]), np.radians([20.0, 60.0])
    for executor in (None, ProcessPoolExecutor(2)):
        calls = []
        stability_map("zhang-paul", (0, 1), grid_a, grid_b, np.zeros(2), executor=executor,
                      progress=lambda done, total: calls.append((done, total)))
        assert calls == [(2, 6), (4, 6), (6, 6)]
        if executor is not None:
            executor.shutdown()


# In contact: the task's wall moved to touch the tool at each grid point.

@pytest.mark.parametrize("robot, task, scheme, q_deg, contact", [
    ("two-link", "wall-slide", "zhang-paul", (10.0, 60.0), None),
    ("three-link", "approach", "generalized", (-20.0, 60.0, 50.0), "point-sap"),     # a standoff and a posture θ_ref
])
def test_contact_map_value_is_contact_stability_of_the_task_started_there(robot, task, scheme, q_deg, contact):
    """Independent path: the task built to start at q (its wall through the
    tool there) and analysed by contact_stability at s = 0 — with the wall's
    friction by default on both sides (the material's μ, as simulated), and
    frictionless when asked; the contact model the map is asked for."""
    from hybrid_drake.analysis.stability import contact_stability
    from hybrid_drake.tasks.contact_tasks import make_task
    from hybrid_drake.tasks.scenarios import DEFAULT_CONTACT

    q = np.radians(q_deg)
    for friction in (None, 0.0):
        m = stability_map(scheme, (0, 1), q[:1], q[1:2], q, robot=robot, task=task, time_step=1e-3,
                          friction=friction, contact=contact)
        reference = contact_stability(make_task(task, robot, friction=friction, start_deg=q_deg,
                                                contact=contact or DEFAULT_CONTACT), scheme, samples=1)
        assert m.values.shape == (1, 1) and m.metric == "max_abs_z" and m.task == task
        assert m.contact == (contact or DEFAULT_CONTACT)
        assert m.values[0, 0] == pytest.approx(reference.max_abs_z[0], rel=1e-12, abs=1e-12)
        assert m.surface["friction"] == pytest.approx(0.2 if friction is None else 0.0, abs=1e-12)


def test_contact_map_rows_on_a_process_pool_give_the_same_map():
    """Pooled == serial, NaN cells (no equilibrium: the arm stretched out,
    θ2 = 0, pressing along itself) included."""
    from concurrent.futures import ProcessPoolExecutor

    grid_a, grid_b = np.radians([-60.0, 0.0, 60.0]), np.radians([-90.0, 0.0, 90.0])
    serial = stability_map("stable", (0, 1), grid_a, grid_b, np.zeros(2), task="wall-slide", time_step=1e-3)
    maps._LINEARIZERS.clear()                  # each worker builds its own loop, not a forked copy of this one
    with ProcessPoolExecutor(2) as pool:
        pooled = stability_map("stable", (0, 1), grid_a, grid_b, np.zeros(2), task="wall-slide", time_step=1e-3,
                               executor=pool)
    np.testing.assert_array_equal(pooled.values, serial.values)
    assert np.isnan(serial.values[:, 1]).all() and np.isfinite(serial.values[:, [0, 2]]).all()
    assert serial.missing == 3 and serial.stable_fraction == pytest.approx(np.mean(serial.values[:, [0, 2]] < 1))


def test_contact_map_cli(tmp_path, capsys):
    out, plot = tmp_path / "map.json", tmp_path / "map.png"
    assert main(["stability-map", "--task", "wall-slide", "--scheme", "stable", "--grid", "3", "--range=-90:90",
                 "--force", "12", "--json", str(out), "--plot", str(plot)]) == 0
    data = json.loads(out.read_text())
    assert (data["task"], data["force"], data["contact"], data["time_step"]) == ("wall-slide", 12.0, "point-tamsi",
                                                                                  1e-3)
    assert data["no_equilibrium"] == 3 and data["metric"] == "max_abs_z"
    assert [row[1] for row in data["values"]] == [None] * 3 and data["joint_b_deg"] == [-90.0, 0.0, 90.0]
    grid = np.radians([-90.0, 0.0, 90.0])          # the tasks' gains, the 1 ms loop: as from Python
    direct = stability_map("stable", (0, 1), grid, grid, np.zeros(2), task="wall-slide", force=12.0, time_step=1e-3)
    np.testing.assert_array_equal(np.array(data["values"], dtype=float), direct.values)
    assert plot.stat().st_size > 10_000
    assert "no equilibrium at 3; stable at" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--task", "wall-slide", "--time-step", "0"],
     "a continuous plant (time step 0) needs hydroelastic contact: point contact does not convert to AutoDiffXd "
     "there; choose a hydroelastic --contact"),
    (["--force", "5", "--contact", "point-sap"],
     "--force, --contact: for a map in contact only; add --task (one of wall-slide, approach, stretch, table-circle, incline-circle)"),
    (["--task", "wall-slide", "--selection", "0,1"], "--selection is for free space: in contact the task sets S"),
    (["--task", "sliding"], "unknown task 'sliding'; choose one of wall-slide, approach, stretch"),
    (["--task", "wall-slide", "--force", "-1"], "--force must be > 0, got -1.0"),
    (["--task", "wall-slide", "--contact", "rigid"], "unknown contact 'rigid'"),
])
def test_contact_map_bad_input(argv, message, capsys, tmp_path):
    assert main(["stability-map", "--grid", "2", "--json", str(tmp_path / "m.json"), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "m.json").exists()


def test_a_bad_contact_map_is_refused_before_any_row_is_sent():
    class Refusing:
        def submit(self, *args, **kwargs):
            raise AssertionError("a row was sent")

    with pytest.raises(ValueError, match="needs hydroelastic contact"):
        stability_map("stable", (0, 1), np.zeros(2), np.ones(2), np.zeros(2), task="wall-slide", time_step=0.0,
                      executor=Refusing())
    with pytest.raises(ValueError, match="give no selection with a task"):
        stability_map("stable", (0, 1), np.zeros(2), np.ones(2), np.zeros(2), task="wall-slide",
                      selection=np.diag([0.0, 1.0]), executor=Refusing())


def test_cells_without_an_equilibrium_are_grey_in_the_heat_map(tmp_path):
    import matplotlib.image

    from hybrid_drake.studies.maps import StabilityMap
    from hybrid_drake.plotting import MISSING_COLOUR, plot_stability_maps

    grid = np.radians([0.0, 90.0])
    m = StabilityMap("two-link", "stable", (0, 1), ("joint1", "joint2"), grid, grid, np.zeros(2), 1e-3,
                     np.array([[0.99, np.nan], [1.01, 0.98]]), task="wall-slide", force=10.0, contact="point-tamsi")
    path = plot_stability_maps([m], tmp_path / "m.png", "test")
    pixels = matplotlib.image.imread(path)[..., :3]
    grey = float(MISSING_COLOUR)
    assert np.count_nonzero(np.all(np.abs(pixels - grey) < 0.01, axis=-1)) > 2000      # a whole cell's worth


# No equilibrium is not an error; where damping acted (issue 12 §6).

def test_free_space_map_records_the_damping_per_cell():
    """λ per cell from the policy's rule at σ_min(J) (Eq. 58, numpy's SVD):
    active at θ2 = ±20° (σ_min 0.071 < ε = 0.1), not at 60°."""
    theta1, theta2 = np.radians([0.0, 45.0]), np.radians([-20.0, 20.0, 60.0])
    m = stability_map("zhang-paul", (0, 1), theta1, theta2, np.zeros(2))
    sigma = np.array([[np.linalg.svd(ah.jacobian(a, b), compute_uv=False)[-1] for b in theta2] for a in theta1])
    expected = 0.05 * np.sqrt(np.clip(1.0 - (sigma / 0.1) ** 2, 0.0, None))
    np.testing.assert_allclose(m.damping, expected, rtol=1e-12)
    data = m.to_json()
    assert data["damping_active"] == [[True, True, False]] * 2 and data["damping_lambda_units"] == "m/rad"
    assert data["damping_note"].startswith("damping acted at 4 of 6 configurations (λ up to 0.0354 m/rad)")
    assert data["errors"] == 0 and data["cell_status"] == [["ok"] * 3] * 2


def test_an_error_in_a_cell_is_counted_apart_from_no_equilibrium(tmp_path, capsys, monkeypatch):
    """The stretched column θ2 = 0 has no equilibrium (the pressed tip out of
    reach); a bug raised at one other cell must not be painted as one: it is
    counted as an error with its message, green in the plot, and the command
    warns in one line and exits 1 after writing its files."""
    import matplotlib.image

    from hybrid_drake.analysis.stability import ContactLinearizer
    from hybrid_drake.plotting import ERROR_COLOUR

    touch_at = ContactLinearizer.touch_at

    def broken(self, q):
        if q[0] > 1.0 and q[1] > 1.0:                          # the cell (90°, 90°)
            raise ValueError("a bug, not an absent equilibrium")
        return touch_at(self, q)

    monkeypatch.setattr(ContactLinearizer, "touch_at", broken)
    maps._LINEARIZERS.clear()
    out, plot = tmp_path / "map.json", tmp_path / "map.png"
    assert main(["stability-map", "--task", "wall-slide", "--scheme", "stable", "--grid", "3", "--range=-90:90",
                 "--workers", "1", "--json", str(out), "--plot", str(plot)]) == 3
    captured = capsys.readouterr()
    assert "no equilibrium at 3; error at 1; stable at" in captured.out
    assert captured.err == ("hybrid-drake: warning: stable: error at 1 of 9 cells, not an equilibrium's absence "
                            "(first at joint1 = 90°, joint2 = 90°: ValueError: a bug, not an absent equilibrium)\n")
    data = json.loads(out.read_text())
    assert data["no_equilibrium"] == 3 and data["errors"] == 1
    assert data["cell_status"][2] == ["ok", "no_equilibrium", "error"]
    assert [row[1] for row in data["cell_status"]] == ["no_equilibrium"] * 3
    assert data["error_messages"] == [{"message": "ValueError: a bug, not an absent equilibrium",
                                       "cells_deg": [[90.0, 90.0]]}]
    assert data["values"][2][2] is None and data["damping_lambda"][2][2] is None
    pixels = matplotlib.image.imread(plot)[..., :3]
    green = np.array([int(ERROR_COLOUR[i:i + 2], 16) / 255 for i in (1, 3, 5)])
    assert np.count_nonzero(np.all(np.abs(pixels - green) < 0.01, axis=-1)) > 2000       # a whole cell's worth
    maps._LINEARIZERS.clear()
