"""Contact: the force sensor against the contact law, in-contact stability,
and robustness to contact loss, sensor noise and dropouts."""

import json
import math

import numpy as np
import pytest

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.cli import main
from hybrid_drake.tasks.scenarios import (ContactMaterial, modulus_for_stiffness, sphere_contact_force,
                                    sphere_contact_stiffness, sphere_penetration)
from hybrid_drake.blocks.sensing import SensorOptions
from hybrid_drake.analysis.stability import ContactLinearizer, contact_stability
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task


def test_contact_law_functions_are_consistent():
    material = ContactMaterial.from_model()
    r = 0.02
    for d in (1e-4, 1e-3, 3e-3, 1e-2):
        h = 1e-7
        fd = (sphere_contact_force(d + h, material, r) - sphere_contact_force(d - h, material, r)) / (2 * h)
        assert sphere_contact_stiffness(d, material, r) == pytest.approx(fd, rel=1e-6)
        assert sphere_penetration(sphere_contact_force(d, material, r), material, r) == pytest.approx(d, rel=1e-9)
    E = modulus_for_stiffness(5000.0, 10.0, material, r)
    stiff = material.replace(hydroelastic_modulus=E)
    assert sphere_contact_stiffness(sphere_penetration(10.0, stiff, r), stiff, r) == pytest.approx(5000.0, rel=1e-6)


def test_materials_are_read_from_the_model_file():
    material = ContactMaterial.from_model()
    assert material.hydroelastic_modulus == 1.0e6 and material.slab_thickness == 0.05
    assert material.friction == 0.2 and material.relaxation_time == 1e-3
    with pytest.raises(ValueError, match="modulus"):
        material.replace(hydroelastic_modulus=-1.0)


@pytest.fixture(scope="module")
def fine_task():
    """wall-slide with a finely meshed tool tip (Drake's hydroelastic force
    within about 0.6% of the exact sphere law)."""
    return make_task("wall-slide", friction=0.0, contact="hydroelastic-sap-1mm")


def test_equilibrium_force_matches_contact_law_and_desired_force(fine_task):
    analysis = ContactLinearizer(fine_task, "stable", time_step=0.0)
    state, eigen = analysis.analyse(0.0, fine_task.q0)
    context = analysis.linearizer.context
    analysis.linearizer.context.SetContinuousState(state)
    loop = analysis.loop
    for name, value in analysis.references(0.0).items():
        loop.diagram.GetInputPort(name).FixValue(context, value)
    measured = loop.diagram.GetOutputPort("measured_force").Eval(context)
    contact = loop.diagram.GetOutputPort("contact_force").Eval(context)
    np.testing.assert_allclose(measured, fine_task.force * fine_task.normal, atol=1e-7)
    np.testing.assert_allclose(contact, measured, atol=1e-7)          # at rest the filter has settled
    # Independent: the penetration from the arm's closed-form kinematics and the sphere law.
    q = state[analysis.linearizer.position_indices]
    depth = fine_task.normal @ (ah.tip_position(*q) - fine_task.origin)
    law = sphere_contact_force(depth, fine_task.scenario.surfaces[0].material, fine_task.scenario.tool.radius)
    assert fine_task.normal @ contact == pytest.approx(law, rel=0.01)
    assert eigen.stable


def test_stable_scheme_is_stable_in_contact_along_the_slide(fine_task):
    for task, time_step in ((fine_task, 0.0), (make_task("wall-slide", friction=0.0), 1e-3)):   # continuous, and as simulated
        result = contact_stability(task, "stable", samples=5, time_step=time_step)
        assert np.all(result.max_real_parts < 0) and all(a.stable for a in result.analyses)
        # One integrator per force direction: none is undriven, nothing to deflate.
        assert all(a.num_structural == 0 for a in result.analyses)


def test_simulated_contact_force_matches_law_at_rest():
    task = make_task("wall-slide", duration=0.6, friction=0.0, contact="hydroelastic-sap-2mm")
    task.tangential_path = lambda t: (0.0, 0.0)              # press and hold
    simulation = build_task_simulation(task, "stable")
    result = run_task(simulation)
    assert not result.diverged
    assert result.force_error_steady_rel < 0.02
    q = result.joint_angles[-1]
    depth = task.normal @ (ah.tip_position(*q) - task.origin)
    law = sphere_contact_force(depth, task.scenario.surfaces[0].material, task.scenario.tool.radius)
    # 2 mm mesh: Drake's force is within a few percent below the exact sphere law.
    assert result.normal_force[-1] == pytest.approx(law, rel=0.04)
    assert result.normal_force[-1] < law


def test_sensor_noise_and_dropout_keep_stable_scheme_bounded():
    sensor = SensorOptions(noise_std=0.5, bias=0.2, dropouts=[(0.3, 0.4)], seed=3)
    task = make_task("wall-slide", duration=1.0, sensor=sensor)
    result = run_task(build_task_simulation(task, "stable"))
    assert not result.diverged
    assert abs(np.mean(result.normal_force[-200:]) - task.force) < 1.0   # bias 0.2 N, noise averaged


@pytest.mark.parametrize("bias", [-0.8, 0.6])
def test_sensor_bias_shifts_the_true_force_by_minus_the_bias(bias):
    """The law regulates the measured force f + b to f_d, so the true force
    settles at f_d − b (in the normal direction; the tangential bias is
    position controlled away)."""
    def steady(b):
        task = make_task("wall-slide", duration=1.0, friction=0.0, sensor=SensorOptions(bias=b))
        task.tangential_path = lambda t: (0.0, 0.0)
        result = run_task(build_task_simulation(task, "stable"))
        return np.mean(result.normal_force[-100:]), task

    unbiased, task = steady(0.0)
    biased, _ = steady(bias * np.abs(task.normal))
    assert unbiased == pytest.approx(task.force, abs=0.05)
    assert biased - unbiased == pytest.approx(-bias, abs=0.05)


def test_sampled_sensor_holds_on_dropout_and_is_seeded():
    def run(options):
        task = make_task("wall-slide", duration=1.0, sensor=options)
        simulation = build_task_simulation(task, "stable")
        run_task(simulation, duration=0.2)
        log = simulation.loggers["measured_force"].FindLog(simulation.simulator.get_context())
        return log.sample_times(), log.data()

    options = SensorOptions(noise_std=0.3, dropouts=[(0.1, 0.15)], seed=11)
    t, a = run(options)
    _, b = run(options)
    np.testing.assert_array_equal(a, b)                        # seeded: the same noise twice
    held = (t > 0.102) & (t < 0.149)
    assert np.ptp(a[:, held], axis=1).max() == 0.0             # held constant during the dropout
    assert np.ptp(a[:, (t > 0.16) & (t < 0.2)], axis=1).max() > 0.1   # noisy again afterwards


def test_sensor_options_validation():
    with pytest.raises(ValueError, match="sampled"):
        SensorOptions(noise_std=1.0).validate(sampled=False)
    with pytest.raises(ValueError, match="time constant"):
        SensorOptions(time_constant=0.0).validate(sampled=True)
    with pytest.raises(ValueError, match="dropout"):
        SensorOptions(dropouts=[(0.5, 0.1)]).validate(sampled=True)


def test_simulate_cli_json_plot_and_html(tmp_path, capsys):
    paths = {k: tmp_path / f"run.{k}" for k in ("json", "png", "html")}
    assert main(["simulate", "--robot", "two-link", "--scheme", "stable", "--task", "wall-slide",
                 "--duration", "0.3", "--json", str(paths["json"]), "--plot", str(paths["png"]),
                 "--html", str(paths["html"])]) == 0
    data = json.loads(paths["json"].read_text())
    for key in ("robot", "scheme", "task", "diverged", "force_error_steady_rel", "tracking_rms_m",
                "force_overshoot_rel", "time", "normal_force", "tangential_position"):
        assert key in data
    assert data["robot"] == "two-link" and data["diverged"] is False
    assert len(data["time"]) == len(data["normal_force"]) == len(data["tangential_position"]) > 250
    assert paths["png"].stat().st_size > 10_000
    html = paths["html"].read_text()
    assert "<script" in html and "meshcat" in html.lower() and len(html) > 100_000
    assert "src=\"http" not in html                            # self-contained: nothing fetched
    assert "stable" in capsys.readouterr().out


def test_stability_cli_json(tmp_path):
    path = tmp_path / "stability.json"
    assert main(["stability", "--robot", "two-link", "--scheme", "zhang-paul", "--task", "wall-slide",
                 "--samples", "3", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    for key in ("robot", "scheme", "task", "configurations", "eigenvalues", "max_real_part"):
        assert key in data
    assert len(data["configurations"]) == len(data["eigenvalues"]) == len(data["max_real_part"]) == 3
    assert data["max_real_part"][-1] > 0      # frictionless sliding: J⁻¹SJ unstable at the slide's end


BAD_TASK_INPUTS = [
    (["simulate", "--task", "polish"], "unknown task"),
    (["simulate", "--robot", "puma"], "unknown robot"),
    (["simulate", "--force=-5"], "--force"),
    (["simulate", "--stiffness=-100"], "--stiffness"),
    (["simulate", "--duration", "0"], "--duration"),
    (["simulate", "--scheme", "raibert"], "unknown scheme"),
    (["stability", "--samples", "0"], "--samples"),
    (["stability", "--friction=-1"], "--friction"),
]


@pytest.mark.parametrize("argv, message", BAD_TASK_INPUTS)
def test_bad_task_input_is_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_wall_in_a_rotated_constraint_frame():
    """A wall whose normal is 30° from x: S = I − n nᵀ is no longer diagonal,
    and the stable scheme still regulates the force and is stable in contact."""
    task = make_task("wall-slide", wall_angle_deg=30.0, duration=1.0)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    np.testing.assert_allclose(task.selection, np.outer([-s, c], [-s, c]), atol=1e-15)
    frictionless = make_task("wall-slide", wall_angle_deg=30.0, duration=1.0, friction=0.0)
    assert np.all(contact_stability(frictionless, "stable", samples=2, slide=0.05).max_real_parts < 0)
    result = run_task(build_task_simulation(task, "stable"))
    assert not result.diverged
    assert abs(result.normal_force[-1] - task.force) < 0.2
    assert result.tracking_rms_m < 1e-3


def test_table_and_incline_geometry():
    from hybrid_drake.tasks.scenarios import InclinedSurface, Table

    table = Table(0.1)
    np.testing.assert_allclose(table.normal, [0, 0, 1])
    np.testing.assert_allclose(table.pose.translation(), [0, 0, 0.1])
    incline = InclinedSurface((0.5, 0.0, 0.0), 20.0, friction=0.4)
    np.testing.assert_allclose(incline.normal, [math.sin(math.radians(20)), 0, math.cos(math.radians(20))])
    np.testing.assert_allclose(incline.pose.rotation().matrix()[:, 2], incline.normal, atol=1e-15)
    assert incline.material.friction == 0.4
    with pytest.raises(ValueError, match="non-zero normal"):
        Table(0.1).__class__("bad", (0, 0, 0), (0, 0, 0))


def test_contact_loss_needs_a_sustained_loss_and_a_sustained_return():
    from hybrid_drake.tasks.contact_tasks import CONTACT_LOSS_TIME, contact_loss

    t = np.arange(0.0, 1.0, 1e-3)
    pressed = np.where(t < 0.3, 10.0, 0.0)
    assert contact_loss(t, pressed, 10.0) == (pytest.approx(0.3), False)
    bounce = pressed.copy()
    bounce[(t > 0.5) & (t < 0.5 + 0.5 * CONTACT_LOSS_TIME)] = 10.0      # a rebound: not regained
    assert contact_loss(t, bounce, 10.0) == (pytest.approx(0.3), False)
    back = pressed.copy()
    back[t > 0.6] = 10.0
    assert contact_loss(t, back, 10.0) == (pytest.approx(0.3), True)
    blip = np.full_like(t, 10.0)
    blip[(t >= 0.3) & (t < 0.3 + 0.5 * CONTACT_LOSS_TIME)] = 0.0           # shorter than a loss
    assert contact_loss(t, blip, 10.0) == (None, False)
    assert contact_loss(t, np.zeros_like(t), 10.0) == (None, False)     # never touched
