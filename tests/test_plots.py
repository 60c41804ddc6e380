"""Plots a person reads, and reports that say what happened: the figures'
contents (axes, labels, limits, legends) checked on the matplotlib objects
the plotting functions build, and the report lines the CLI prints."""

from __future__ import annotations

import io
import json
from types import SimpleNamespace

import numpy as np
import pytest

from hybrid_drake import plotting
from hybrid_drake.application.locus import locus_summary
from hybrid_drake.application.simulate import camera_pose
from hybrid_drake.application.tables import task_table
from hybrid_drake.analysis.eigenanalysis import MARGINAL_ABS_Z, Eigenanalysis, stability_verdict
from hybrid_drake.studies.maps import StabilityMap
from hybrid_drake.cli import main
from hybrid_drake.progress import Progress
from hybrid_drake.tasks.contact_tasks import TaskResult
from hybrid_drake.text import counted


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


def _circle_result(scheme, joints=2, error=0.0037, margin=0.0, seed=0):
    """A run along a 100 mm circle from the origin (tangent first), the
    actual path ``error`` m outside it; ``joints`` joint angles."""
    time = np.linspace(0.0, 5.0, 501)
    phase = 2 * np.pi * np.clip((time - 1.0) / 3.0, 0.0, 1.0)
    radius = 0.05
    desired = np.column_stack([radius * (1 - np.cos(phase)), radius * np.sin(phase)])
    centre = np.array([radius, 0.0])
    actual = centre + (desired - centre) * (1 + error / radius)
    rng = np.random.default_rng(seed)
    angles = np.cumsum(rng.normal(0.0, 1e-3, (time.size, joints)), axis=0)
    force = np.full(time.size, 15.0)
    return TaskResult("panda" if joints == 7 else "two-link", scheme, "table-circle", False, "", time, force,
                      actual[:, 0], desired[:, 0], angles, 15.0, 0.002, 0.003, 0.01, 0.0, [],
                      margin_time=time[::10], kinematic_margins=np.full((time[::10].size, 3), margin),
                      surface_path=actual, desired_surface_path=desired,
                      path_error=np.linalg.norm(actual - desired, axis=1))


def _panel(figure, ylabel_part):
    return next(ax for ax in figure.axes if ylabel_part in ax.get_ylabel())


# §4: the task plot.

def test_a_circle_is_drawn_in_the_surfaces_plane_with_its_error_against_time(figures):
    results = [_circle_result("stable"), _circle_result("craig-raibert", error=0.008)]
    plotting.plot_task_results(results, "unused.png", "table-circle")
    (figure,) = figures
    path_ax = next(ax for ax in figure.axes if ax.get_xlabel() == "along the tangent (mm)")
    desired = next(line for line in path_ax.get_lines() if line.get_label() == "desired")
    x, y = desired.get_xdata(), desired.get_ydata()
    np.testing.assert_allclose(np.hypot(x - 50.0, y), 50.0, atol=1e-9)          # the 100 mm circle, in mm
    assert np.ptp(y) == pytest.approx(100.0) and path_ax.get_aspect() == 1.0    # seen round, not as 0→100→0
    stable = next(line for line in path_ax.get_lines() if line.get_color() == plotting.scheme_style("stable")["color"])
    np.testing.assert_allclose(np.hypot(stable.get_xdata() - 50.0, stable.get_ydata()), 53.7, atol=1e-9)
    error_ax = _panel(figure, "path error")
    peaks = sorted(float(np.max(line.get_ydata())) for line in error_ax.get_lines() if len(line.get_ydata()) > 2)
    assert peaks == pytest.approx([3.7, 8.0], rel=1e-6)                      # mm, what the table's RMS is of


def test_the_simulated_circle_in_the_surfaces_plane_matches_the_path_error():
    """A real run (the Panda on the table, the circle's first part): the
    in-plane coordinates (along t and n × t) are orthonormal in the surface,
    so their distance is the run's path error (the in-surface part of x − x_d,
    computed from the task rows); the desired path leaves the tangent's line."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

    result = run_task(build_task_simulation(make_task("table-circle", "panda", duration=1.5), "stable"))
    assert not result.diverged and np.ptp(result.desired_surface_path[:, 1]) > 0.01
    np.testing.assert_allclose(np.linalg.norm(result.surface_path - result.desired_surface_path, axis=1),
                               result.path_error, atol=1e-9)
    np.testing.assert_allclose(result.surface_path[:, 0], result.tangential_position)


def test_a_seven_joint_arm_gets_one_joint_panel_per_scheme(figures):
    schemes = ["stable", "zhang-paul", "operational-space"]
    plotting.plot_task_results([_circle_result(s, joints=7, seed=k) for k, s in enumerate(schemes)], "u.png", "t")
    (figure,) = figures
    joint_axes = [ax for ax in figure.axes if ax.get_ylabel().startswith("joint − start")]
    assert len(joint_axes) == 3
    for ax, scheme in zip(joint_axes, schemes):
        assert len(ax.get_lines()) == 7 and scheme in [t.get_text() for t in ax.texts]
    labels = [t.get_text() for ax in figure.axes if not ax.axison and ax.get_legend() is not None
              for t in ax.get_legend().get_texts()]
    labels += [t.get_text() for ax in figure.axes for a in ax.artists if hasattr(a, "get_texts")
               for t in a.get_texts()]
    assert "joint 3 − start" in labels
    assert not any("θ_i" in ax.get_ylabel() for ax in figure.axes)


@pytest.mark.parametrize("schemes", [["stable"], ["stable", "generalized"], ["stable", "zhang-paul", "generalized"]])
def test_the_legends_never_overlap_each_other(figures, schemes):
    """A 7-joint arm's circle with one scheme or several: the schemes', the
    joints' and the Conditions' legends, drawn, have disjoint boxes (one
    scheme once put all three in the same small cell)."""
    results = [_circle_result(s, joints=7, seed=k, margin=0.1) for k, s in enumerate(schemes)]
    for r in results:
        r.kinematic_margins = np.full((5, 3), 0.1)
        r.margin_time = np.linspace(0.0, 5.0, 5)
    plotting.plot_task_results(results, "unused.png", "t")
    (figure,) = figures
    figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    legends = [a for ax in figure.axes for a in ([ax.get_legend()] + list(ax.artists))
               if a is not None and hasattr(a, "get_texts") and not ax.axison]
    legends = list({id(a): a for a in legends}.values())
    titles = {a.get_title().get_text() for a in legends}
    assert {"joint panels, one per scheme", "Conditions I and II"} <= titles
    boxes = [a.get_window_extent(renderer) for a in legends]
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not boxes[i].overlaps(boxes[j]), (legends[i].get_title().get_text(),
                                                     legends[j].get_title().get_text())


def test_a_passing_scheme_sits_clear_of_the_failure_shading(figures):
    results = [_circle_result("stable", margin=0.0), _circle_result("zhang-paul", margin=-1.2)]
    plotting.plot_task_results(results, "unused.png", "t")
    ax = _panel(figures[0], "Conditions I, II")
    shading = next(p for p in ax.patches if "fails" in p.get_label())
    top_of_shading = shading.get_path().vertices[:, 1].max()
    top_of_shading = ax.transData.inverted().transform(
        shading.get_transform().transform([[0.0, top_of_shading]]))[0, 1]
    low, high = ax.get_ylim()
    assert top_of_shading < -0.02 * (high - low)                    # white between zero and the shading
    assert high > 0.2 * (high - low)                                # zero is not the axis' edge
    legend = " ".join(t.get_text() for a in figures[0].axes for t in
                      ([*a.get_legend().get_texts()] if a.get_legend() else []) +
                      [t for art in a.artists if hasattr(art, "get_texts") for t in art.get_texts()])
    assert "stable: met throughout" in legend and "zhang-paul: met 0 % of the run" in legend


# §4: root loci.

def _discrete(worst_abs_z, crowd=False):
    """Discrete analyses whose worst pair has modulus ``worst_abs_z``, with
    (crowd) a far root at z = −0.9."""
    out = []
    for v in worst_abs_z:
        roots = [v * np.exp(0.01j), v * np.exp(-0.01j)] + ([-0.9 + 0j] if crowd else [])
        out.append(Eigenanalysis(np.array(roots), np.zeros(0, dtype=complex), 1e-3))
    return out


def test_round_off_about_the_unit_circle_is_marginal_and_not_shaded(figures):
    values = [1.0 + 1e-9, 1.0 + 1e-6, 1.0 - 1e-7]
    analyses = _discrete(values)
    assert [a.verdict for a in analyses] == ["marginal"] * 3
    assert _discrete([1.0 + 1e-3])[0].verdict == "unstable" and _discrete([0.999])[0].verdict == "stable"
    plotting.plot_root_locus(SimpleNamespace(scheme="zhang-paul", analyses=analyses), [0, 1, 2], "u.png", "t")
    ax_worst = figures[0].axes[1]
    assert ax_worst.get_ylabel() == "largest |z| − 1"
    low, high = ax_worst.get_ylim()
    assert low <= -5 * MARGINAL_ABS_Z and high >= 5 * MARGINAL_ABS_Z          # 1 ± 1e-9 looks flat at 0
    labels = [t.get_text() for t in ax_worst.get_legend().get_texts()]
    assert "unstable" not in labels and any(label.startswith("marginal") for label in labels)
    plotting.plot_root_locus(SimpleNamespace(scheme="zhang-paul", analyses=_discrete([0.99, 1.02])), [0, 1],
                             "u.png", "t")
    assert "unstable" in [t.get_text() for t in figures[1].axes[1].get_legend().get_texts()]


def test_the_z_plane_zooms_on_roots_crowding_at_one():
    analyses = _discrete(np.linspace(0.995, 0.999, 5), crowd=True)
    figure = plotting.root_locus_figure(SimpleNamespace(scheme="stable", analyses=analyses), np.arange(5.0), "t")
    try:
        planes = [ax for ax in figure.axes if ax.get_xlabel() == "Re z"]
        assert len(planes) == 2
        whole, zoom = planes
        assert whole.get_xlim()[0] < -0.9 and np.ptp(zoom.get_xlim()) < 0.05      # the roots near 1, close up
        crowd = np.concatenate([a.roots[:2] for a in analyses])
        assert zoom.get_xlim()[0] < crowd.real.min() and crowd.real.max() < zoom.get_xlim()[1]
        assert zoom.get_ylim()[0] < crowd.imag.min() and crowd.imag.max() < zoom.get_ylim()[1]
    finally:
        plotting.plt.close(figure)


# §3 and §4: maps.

def test_a_map_counts_marginal_cells_apart_and_paints_them(figures):
    values = np.array([[0.9, 1.0 + 1e-7], [1.2, 1.0 - 2e-6], [0.95, np.nan]])
    m = StabilityMap("two-link", "stable", (0, 1), ("joint1", "joint2"), np.radians([0.0, 10.0, 20.0]),
                     np.radians([0.0, 10.0]), np.zeros(2), 1e-3, values)
    assert m.marginal == 2 and m.stable_fraction == pytest.approx(2 / 5) and m.unstable_fraction == pytest.approx(1 / 5)
    data = m.to_json()
    assert data["marginal"] == 2 and data["cell_verdict"][0] == ["stable", "marginal"]
    assert data["cell_verdict"][2][1] == "none"
    plotting.plot_stability_maps([m], "u.png", "map")
    ax = figures[0].axes[0]
    assert "marginal at 2" in ax.get_title()
    assert any("marginal" in t.get_text() for t in ax.get_legend().get_texts())


def test_stability_verdict_continuous_and_discrete():
    assert stability_verdict(1e-7, False) == "marginal" and stability_verdict(-1e-3, False) == "stable"
    assert stability_verdict(1.0 + 2 * MARGINAL_ABS_Z, True) == "unstable"
    assert stability_verdict(float("nan"), True) == "none"


# §4: sweeps.

def _summary(schemes):
    cells = {"0": {"success_rate": 1.0, "runs": 1}, "0.4": {"success_rate": 0.0, "runs": 1}}
    pair = {"friction": [0.0, 0.4], "stiffness": [1e3, 1e4], "success_rate": [[1.0, 0.0], [1.0, None]],
            "runs": [[1, 1], [1, 0]]}
    return {s: {"success_rate": 0.5, "runs": 4, "by_parameter": {"friction": cells, "stiffness": cells},
                "by_pair": {"friction,stiffness": pair}} for s in schemes}


def test_sweep_axes_have_units_and_a_one_scheme_title_fits(figures):
    plotting.plot_sweep_summary(_summary(["stable"]), "u.png", "wall-slide, two-link: success rate")
    labels = [ax.get_xlabel() for ax in figures[0].axes]
    assert any(label.startswith("stiffness (N/m)") for label in labels)
    assert any(label.startswith("friction (–)") for label in labels)
    plotting.plot_sweep_pairs(_summary(["stable"]), "u.png", "wall-slide, two-link: success rate by pair")
    figure = figures[1]
    figure.canvas.draw()
    box = figure._suptitle.get_window_extent()
    assert box.x0 >= 0 and box.x1 <= figure.bbox.width               # the title is not cut off
    assert figure.axes[0].get_xlabel().startswith("friction (–)")


# §3: reports.

def test_the_table_says_each_contact_episode_and_how_the_run_ends():
    result = _circle_result("stable")
    result.contact_lost, result.contact_regained = 1.62, True
    result.contact_episodes = [(1.62, 1.70), (2.10, None)]
    row = task_table([result])[1]
    assert "1.62 s ×2 " in row and ", back" not in row                # the first loss was regained, the run was not
    assert row.rstrip().endswith("ends out of contact: lost 1.62 s, regained 1.70 s; lost 2.10 s for good")
    result.contact_episodes = [(1.62, 1.70)]
    row = task_table([result])[1]
    assert "1.62 s, back" in row and row.rstrip().endswith("lost 1.62 s, regained 1.70 s")
    result.touched, result.contact_episodes, result.contact_lost = False, [], None
    row = task_table([result])[1]
    assert row.split()[2:4] == ["not", "touched"] and row.rstrip().endswith("never touched")   # not "-": never lost


def test_plural_forms():
    assert counted(1, "configuration") == "1 configuration" and counted(3, "configuration") == "3 configurations"
    assert counted(1, "equilibrium") == "1 equilibrium" and counted(0, "equilibrium") == "0 equilibria"
    locus = SimpleNamespace(analyses=_discrete([0.99]))
    assert locus_summary("stable", locus, np.zeros(1), 1e-3).startswith("stable: 1 configuration, ")


def test_root_locus_default_range_stops_short_of_the_joint_limits(tmp_path, capsys):
    """At panda_joint4's upper limit (−4.0°) the discrete plant's joint-limit
    constraint gave |z| ≈ 11433; the default range stops 1° short and says so."""
    path = tmp_path / "locus.json"
    assert main(["root-locus", "--robot", "panda", "--joint", "4", "--time-step", "0.001", "--range=-6:-3.9992454100131463:3",
                 "--json", str(path)]) == 0
    assert max(json.loads(path.read_text())["max_abs_z"]) > 100          # the limit itself: the plant's constraint
    capsys.readouterr()
    assert main(["root-locus", "--robot", "panda", "--joint", "4", "--time-step", "0.001", "--json", str(path)]) == 0
    err = capsys.readouterr().err
    note = [line for line in err.splitlines() if "limits" in line]
    assert len(note) == 1 and "less 1° at each end" in note[0]
    data = json.loads(path.read_text())
    values = np.array(data["joint_values_deg"])
    assert values[0] == pytest.approx(-176.0 + 1.0, abs=0.01) and values[-1] == pytest.approx(-4.0 - 1.0, abs=0.01)
    assert max(data["max_abs_z"]) < 1.1 and len(data["verdicts"]) == values.size


def test_stability_map_on_the_panda_works_by_default(capsys):
    assert main(["stability-map", "--robot", "panda", "--grid", "2", "--scheme", "stable"]) == 0
    assert capsys.readouterr().out.startswith("stable: 2x2 configurations of panda_joint1, panda_joint2")


# §4: progress.

def test_several_runs_report_as_one_progress():
    now = [0.0]
    stream = io.StringIO()
    progress = Progress("reproduce", stream=stream, interval=10.0, clock=lambda: now[0])
    progress.start(400)
    for k in range(4):                                # four loci of 100 points each
        stage = progress.stage(100 * k, 400)
        stage.start(100)
        for i in range(1, 101):
            now[0] += 0.04
            stage(i, 100)
    lines = stream.getvalue().splitlines()
    assert lines[0] == "reproduce:   0% (0.0 s)" and lines[-1].startswith("reproduce: 100% (16.0 s)")
    assert len(lines) == 3                            # 16 s: the start, one at 10 s, the end


def test_progress_on_a_terminal_rewrites_one_line():
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    now = [0.0]
    stream = Terminal()
    progress = Progress("reproduce", stream=stream, clock=lambda: now[0])
    progress.start(10)
    for i in range(1, 11):
        now[0] += 1.0
        progress(i, 10)
    assert stream.getvalue().count("\n") == 1 and stream.getvalue().count("\r") == 11


# §4: the --html recording's scene.

@pytest.mark.parametrize("robot, task", [("panda", "table-circle"), ("two-link", "wall-slide")])
def test_the_surface_patch_is_centred_where_the_tool_presses(robot, task):
    """The drawn patch's centre is the tool's touch point at the start (from
    the plant's kinematics), so the tool presses on the patch, not beside it."""
    from pydrake.geometry import Role

    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task
    from hybrid_drake.tasks.scenarios import SURFACE_PATCH

    the_task = make_task(task, robot)
    loop = build_task_simulation(the_task, "stable").closed_loop
    plant, inspector = loop.plant, loop.scene_graph.model_inspector()
    (visual,) = [g for g in inspector.GetAllGeometryIds(Role.kIllustration) if inspector.GetName(g).endswith("_visual")
                 and "tool" not in inspector.GetName(g)]
    X_WP = inspector.GetPoseInFrame(visual)            # welded to the world
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, the_task.q0)
    tool = plant.GetBodyByName("tool")
    p_WT = plant.EvalBodyPoseInWorld(context, tool).translation()
    wall = the_task.scenario.surfaces[0]
    radius = the_task.scenario.tool.radius
    touch = p_WT - radius * wall.normal                # the sphere's point on the surface
    np.testing.assert_allclose(X_WP.translation(), touch - 0.005 * wall.normal, atol=2e-3)
    offset = X_WP.inverse() @ p_WT                     # the tool in the patch's frame
    assert np.all(np.abs(offset[:2]) < 0.01 * SURFACE_PATCH)


def test_the_camera_frames_the_arm_and_its_contact():
    from hybrid_drake.tasks.contact_tasks import make_task

    task = make_task("table-circle", "panda")
    camera, target = camera_pose(task)
    contact = task.scenario.surfaces[0].point
    # base (origin) and contact both in front of the camera, the target between them
    np.testing.assert_allclose(target, 0.5 * contact)
    for point in (np.zeros(3), contact):
        assert np.dot(point - camera, target - camera) > 0
    assert 1.5 * np.linalg.norm(contact) < np.linalg.norm(camera - target) < 3 * np.linalg.norm(contact)
