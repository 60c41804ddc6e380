"""The true force by each route (``hybrid_drake.tasks.simulation.truth_route``):
from the logged joint contact torques after the run (at the tool frame, or
at Drake's contact point), equal to Drake's contact results read every
step."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task


@pytest.fixture(scope="module")
def panda_runs():
    """The Panda's table circle (0.4 s, stable scheme), the truth chosen by
    the arm and forced to Drake's contact results."""
    results = {}
    for truth in ("auto", "contact-results"):
        simulation = build_task_simulation(make_task("table-circle", "panda", duration=0.4), "stable", truth=truth)
        results[truth] = (simulation, run_task(simulation))
    return results


def test_an_arm_of_six_or_more_joints_takes_the_truth_from_its_joints(panda_runs):
    (auto, run), (validation, checked) = panda_runs["auto"], panda_runs["contact-results"]
    assert auto.truth == run.truth == run.to_json()["truth"] == "joint-torques" and auto.true_force is None
    assert validation.truth == checked.truth == checked.to_json()["truth"] == "contact-results"
    assert not auto.diagram.HasSubsystemNamed("true_contact_force")


def test_the_truth_from_the_joints_is_drakes_contact_results(panda_runs):
    """f = −[(J₆ᵀ)⁺ τ_c]_v from the logged τ_c, sample by sample and at the
    end of the run, against the contact results of the same loop (the
    route changes no step of the run: the joint angles are bit for bit)."""
    (auto, run), (validation, checked) = panda_runs["auto"], panda_runs["contact-results"]
    assert np.array_equal(run.joint_angles, checked.joint_angles)
    f = auto.loggers["true_force"].FindLog(auto.simulator.get_context()).data()
    truth = validation.loggers["true_force"].FindLog(validation.simulator.get_context()).data()
    assert f.shape == truth.shape and np.max(np.abs(truth)) > 0.5 * checked.force      # it pressed
    assert np.max(np.abs(f - truth)) < 1e-9                                              # N
    assert np.max(np.abs(run.normal_force - checked.normal_force)) < 1e-9
    assert np.max(np.abs(auto.true_contact_force() - validation.true_contact_force())) < 1e-9
    figures = {k: v for k, v in run.to_json().items() if isinstance(v, float)}
    for name, value in figures.items():
        assert checked.to_json()[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name


def test_the_route_follows_the_arm_and_a_bad_truth_is_one_line():
    """The route follows the rank of the tool's J₆ (τ_c determines the
    wrench only where it is 6), then whether the contact point determines
    the force (point contact, one surface, its normal in the range of the
    tool point's Jacobian), not the number of joints."""
    import dataclasses

    from hybrid_drake.tasks.scenarios import ContactSettings, Table
    from hybrid_drake.tasks.simulation import (
        contact_point_exact,
        spatial_rank,
        truth_route,
    )

    tasks = [make_task(t, r, duration=0.1) for r, t in
             (("panda", "table-circle"), ("three-link", "wall-slide"), ("two-link", "wall-slide"))]
    assert [spatial_rank(task) for task in tasks] == [6, 3, 2]
    assert [contact_point_exact(task) for task in tasks] == [True, True, True]
    planar = tasks[2]
    hydro = make_task("wall-slide", "two-link", duration=0.1, contact=ContactSettings(model="hydroelastic"))
    out_of_plane = dataclasses.replace(planar, scenario=dataclasses.replace(planar.scenario, surfaces=(Table(0.0),)))
    assert not contact_point_exact(hydro) and not contact_point_exact(out_of_plane)
    assert truth_route("auto", 5) == truth_route("contact-results", 6) == "contact-results"
    assert truth_route("auto", 6) == truth_route("auto", 6, True) == "joint-torques"
    assert truth_route("auto", 2, True) == "contact-point" and truth_route("contact-results", 2, True) == \
        "contact-results"
    simulation = build_task_simulation(hydro, "stable")
    assert simulation.truth == "contact-results" and simulation.true_force is not None
    with pytest.raises(ValueError) as refused:
        build_task_simulation(make_task("wall-slide", "two-link", duration=0.1), "stable", truth="psychic")
    assert str(refused.value) == "unknown truth 'psychic'; choose auto or contact-results"


@pytest.mark.parametrize("robot, task", [("two-link", "wall-slide"), ("three-link", "wall-slide"),
                                         ("two-link", "approach")])
def test_the_truth_at_drakes_contact_point_is_drakes_contact_results(robot, task):
    """The planar arms (J₆ of rank 2 and 3): f = −(J_Cᵀ)⁺ τ_c at Drake's
    contact point C, from the logged τ_c and the penetration query after the
    run, against the contact results of the same loop read every step —
    pressing and sliding with friction (whose moment about the joints
    depends on where along the normal C sits), and through the approach's
    contact lost when its wall is taken away."""
    runs = {}
    for truth in ("auto", "contact-results"):
        simulation = build_task_simulation(make_task(task, robot, duration=0.8), "stable", truth=truth)
        runs[truth] = (simulation, run_task(simulation))
    (auto, run), (validation, checked) = runs["auto"], runs["contact-results"]
    assert auto.truth == run.to_json()["truth"] == "contact-point" and auto.true_force is None
    assert not auto.diagram.HasSubsystemNamed("true_contact_force")
    assert np.array_equal(run.joint_angles, checked.joint_angles)
    f = auto.loggers["true_force"].FindLog(auto.simulator.get_context()).data()
    truth = validation.loggers["true_force"].FindLog(validation.simulator.get_context()).data()
    assert np.max(np.abs(truth)) > 5.0                                                   # N: it pressed
    assert np.max(np.abs(f - truth)) < 1e-9
    assert np.max(np.abs(auto.true_contact_force() - validation.true_contact_force())) < 1e-9
    figures = {k: v for k, v in run.to_json().items() if isinstance(v, float)}
    for name, value in figures.items():
        assert checked.to_json()[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name


def test_the_contact_point_is_drakes_weighted_point():
    """Drake's point of a point pair, p_WC = w_A p_WCa + w_B p_WCb: at a
    pressing state, placing C at either witness point instead moves the
    force by far more than round-off (the friction's moment), so the
    comparison above would see a wrong point."""
    from hybrid_drake.tasks.simulation import forces_from_joint_torques

    simulation = build_task_simulation(make_task("wall-slide", "two-link", duration=0.6), "stable")
    run_task(simulation)
    context = simulation.simulator.get_context()
    jacobians = simulation.loggers["true_force"].jacobians
    q = simulation.loggers["state"].FindLog(context).data()[:, -1]
    tau = simulation.loggers["contact_torques"].FindLog(context).data()[:, -1]
    C = jacobians.contact_point(q, 0.6)
    right = forces_from_joint_torques(jacobians(q, 0.6)[None], tau[None])[0]
    plant, body = jacobians.plant, jacobians.body
    for shift in (-1e-3, 1e-3):                        # m along the wall's normal
        X = plant.EvalBodyPoseInWorld(jacobians.context, body)
        p = X.inverse() @ (C + shift * simulation.task.scenario.surfaces[0].normal)
        J = plant.CalcJacobianTranslationalVelocity(jacobians.context, jacobians.kV, body.body_frame(), p,
                                                    plant.world_frame(), plant.world_frame())
        wrong = forces_from_joint_torques(J[None], tau[None])[0]
        assert np.max(np.abs(wrong - right)) > 1e-6
    assert np.linalg.norm(right) > 5.0


def test_simulate_names_the_route_and_forces_the_validation_path(tmp_path, capsys):
    """``simulate --truth``: the JSON's ``truth`` names the route (the
    command's own scheme loop, ``simulate_schemes``, on the Panda: the same
    figures of merit either way; the command line on the two-link forced to
    the contact results); a bad route is one line."""
    import json

    from hybrid_drake.application.simulate import simulate_schemes
    from hybrid_drake.cli import main

    records = {}
    task = make_task("table-circle", "panda", duration=0.2)
    for truth in ("auto", "contact-results"):
        records[truth] = simulate_schemes(task, ["stable"], 1e-3, None, [], truth=truth)[0][0].to_json()
    assert records["auto"]["truth"] == "joint-torques" and records["contact-results"]["truth"] == "contact-results"
    numbers = {k: v for k, v in records["contact-results"].items() if isinstance(v, float)}
    assert numbers
    for name, value in numbers.items():
        assert records["auto"][name] == pytest.approx(value, rel=1e-9, abs=1e-12), name
    assert np.max(np.abs(np.subtract(records["auto"]["normal_force"], records["contact-results"]["normal_force"]))) \
        < 1e-9
    path = tmp_path / "run.json"
    assert main(["simulate", "--duration", "0.1", "--truth", "contact-results", "--json", str(path)]) == 0
    result = json.loads(path.read_text())
    assert (result[0] if isinstance(result, list) else result)["truth"] == "contact-results"
    capsys.readouterr()
    assert main(["simulate", "--truth", "psychic"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "argument --truth: invalid choice: 'psychic'" in lines[0]
