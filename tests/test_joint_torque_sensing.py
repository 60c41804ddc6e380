"""Joint-torque force sensing against physics: a pressed iiwa's estimate
−(Jᵀ)⁺ τ_c is the force Drake's contact results put on the table, its faults
behave as the wrist sensor's, the stability analysis converts it, and the
CLI offers it.

The truth is never the estimate's formula: it is the contact solver's force
on the surface (``surface_contact_force``) at rest.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput

from hybrid_drake.blocks.sensing import (JointTorqueForceEstimator, SensorOptions, joint_torque_wrench,
                                         seed_sensor_noise, _add_filter_and_faults)
from hybrid_drake.blocks.pseudoinverse import pseudoinverse
from hybrid_drake.cli import main
from hybrid_drake.tasks.scenarios import ContactScenario, Table, ToolTip, parse_contact, surface_contact_force

IIWA = Path(__file__).parent / "data" / "iiwa14" / "iiwa14_no_collision.urdf"
ALL_ROWS = ("rx", "ry", "rz", "x", "y", "z")
Q_PRESS = np.array([0.1, 0.6, -0.1, -1.3, 0.05, 1.2, 0.0])     # rad: link 7 pointing down, in front
PUSH = 12.0                                                     # N, down on the table
DAMPING = 5.0                                                   # N·m·s/rad, so the press settles


def _iiwa(time_step, scenario=None):
    """The iiwa14 in a discrete plant, its joints damped (``DAMPING``, which
    the plant's solver treats implicitly), with ``scenario``'s geometry."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    plant.SetUseSampledOutputPorts(False)
    (instance,) = Parser(plant).AddModels(str(IIWA))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    for index in plant.GetJointIndices(instance):
        joint = plant.get_mutable_joint(index)
        if joint.num_velocities() == 1:
            joint.set_default_damping(DAMPING)
    extras = scenario.add_geometry(plant, scene_graph) if scenario is not None else {}
    plant.Finalize()
    return builder, plant, extras


def _tool_jacobian(plant, context, rows=ALL_ROWS):
    """The task rows of link 7's spatial Jacobian at its origin (the tool's centre), world axes."""
    index = [ALL_ROWS.index(r) for r in rows]
    return plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, plant.GetFrameByName("iiwa_link_7"),
                                             np.zeros(3), plant.world_frame(), plant.world_frame())[index, :]


@pytest.fixture(scope="module")
def pressed_iiwa():
    """The iiwa's tool pressed PUSH N onto a table (gravity along the press),
    the arm's own gravity compensated but not the tool's: the table carries
    PUSH plus the tool's weight.  Settled for 1.5 s in a 1 ms plant."""
    _, bare, _ = _iiwa(1e-3)
    bare_context = bare.CreateDefaultContext()
    bare.SetPositions(bare_context, Q_PRESS)
    p_WT = bare.GetFrameByName("iiwa_link_7").CalcPoseInWorld(bare_context).translation()
    tool = ToolTip(frame="iiwa_link_7")
    scenario = ContactScenario([Table(p_WT[2] - tool.radius)], tool, contact=parse_contact("point-sap"),
                               point_stiffness=5e3)
    builder, plant, extras = _iiwa(1e-3, scenario)
    # The arm's own gravity compensated at every q (C++ InverseDynamics on the arm without the tool), plus
    # the push J(q_press)ᵀ f: the table carries PUSH and the tool's weight.
    gravity = builder.AddSystem(InverseDynamics(bare, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    push = _tool_jacobian(bare, bare_context, ("x", "y", "z")).T @ np.array([0.0, 0.0, -PUSH])
    total = builder.AddSystem(Adder(2, plant.num_velocities()))
    builder.Connect(plant.get_state_output_port(), gravity.get_input_port_estimated_state())
    builder.Connect(gravity.get_output_port_generalized_force(), total.get_input_port(0))
    builder.Connect(builder.AddSystem(ConstantVectorSource(push)).get_output_port(), total.get_input_port(1))
    builder.Connect(total.get_output_port(), plant.get_actuation_input_port())
    simulator = Simulator(builder.Build())
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(plant_context, Q_PRESS)
    simulator.AdvanceTo(1.5)
    return plant, plant_context, extras


def _estimate(plant, plant_context, extras, rows):
    estimator = JointTorqueForceEstimator(plant.num_velocities(), rows, SensorOptions(kind="joint-torque"))
    context = estimator.CreateDefaultContext()
    tau_c = plant.get_generalized_contact_forces_output_port(extras["tool_body"].model_instance()).Eval(plant_context)
    estimator.GetInputPort("generalized_contact_forces").FixValue(context, tau_c)
    estimator.GetInputPort("jacobian").FixValue(context, _tool_jacobian(plant, plant_context, rows).reshape(-1))
    return estimator.GetOutputPort("contact_force").Eval(context)


def _table_force(plant, plant_context, extras):
    """(force on the table, N, world; its point of application, m, world) from Drake's contact results."""
    results = plant.get_contact_results_output_port().Eval(plant_context)
    assert results.num_point_pair_contacts() == 1
    point = results.point_pair_contact_info(0).contact_point()
    return surface_contact_force(results, extras["tool_ids"], extras["surface_ids"].values()), point


def test_in_a_static_press_the_estimate_is_the_wrench_on_the_table(pressed_iiwa):
    """The tool's weight along the press: the table carries PUSH + m g, and
    the joint estimate (all six rows) reads that force, and the moment about
    the tool's centre of the force at the contact point (the friction at the
    sphere's rim), to 1e-6: nothing to tare, τ_c holds contact only."""
    plant, plant_context, extras = pressed_iiwa
    assert np.linalg.norm(plant.GetVelocities(plant_context)) < 5e-3             # settled (a slow self-motion creep)
    on_table, p_WC = _table_force(plant, plant_context, extras)
    weight = extras["tool_body"].default_mass() * 9.81
    # The statics, to the push's drift (Jᵀ f fixed at q_press as the arm sinks in): the weight is on the table.
    np.testing.assert_allclose(on_table, [0.0, 0.0, -(PUSH + weight)], atol=0.3 * weight)
    estimate = _estimate(plant, plant_context, extras, ALL_ROWS)
    size = np.linalg.norm(on_table)
    np.testing.assert_allclose(estimate[3:], on_table, rtol=0, atol=1e-6 * size)
    p_WT = plant.GetFrameByName("iiwa_link_7").CalcPoseInWorld(plant_context).translation()
    np.testing.assert_allclose(estimate[:3], np.cross(p_WC - p_WT, on_table), rtol=0, atol=1e-6 * size * 0.02)


def test_with_force_rows_only_the_rim_moment_leaks_into_the_estimate(pressed_iiwa):
    """x, y, z rows on a 7-joint arm: (Jᵀ)⁺ is a least-squares fit, so the
    friction moment at the rim (outside the rows) shifts the estimate, by
    little here (< 1e-4 relative), yet more than the six-row estimate's error."""
    plant, plant_context, extras = pressed_iiwa
    on_table, _ = _table_force(plant, plant_context, extras)
    error = np.linalg.norm(_estimate(plant, plant_context, extras, ("x", "y", "z")) - on_table)
    assert 1e-6 * np.linalg.norm(on_table) < error < 1e-4 * np.linalg.norm(on_table)


def test_the_estimate_is_the_least_squares_wrench_near_and_at_a_singularity():
    """(Jᵀ)⁺ τ from the normal equations where J is well conditioned, the
    SVD's pseudoinverse elsewhere: both equal numpy's least squares (a second
    method), a rank-deficient J included (seeded)."""
    rng = np.random.default_rng(20261217)
    for m, n in ((2, 2), (3, 7), (6, 7)):
        J = rng.standard_normal((m, n))
        tau = rng.standard_normal(n)
        np.testing.assert_allclose(joint_torque_wrench(J, tau), np.linalg.lstsq(J.T, tau, rcond=None)[0],
                                   rtol=1e-10, atol=1e-12)
        J[-1] = J[0]                                       # two equal rows: rank m - 1
        np.testing.assert_allclose(joint_torque_wrench(J, tau), pseudoinverse(J.T) @ tau, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(joint_torque_wrench(J, tau), np.linalg.lstsq(J.T, tau, rcond=1e-6)[0],
                                   rtol=1e-8, atol=1e-10)


def _faulty_estimator(options, period=1e-3, duration=0.3):
    """The estimator on constant inputs (τ_c, J: f = [3, −4] N) through its
    filter and faults; (times, measured, estimate) logged every period."""
    builder = DiagramBuilder()
    J = np.array([[0.3, -0.2], [0.1, 0.5]])
    f = np.array([3.0, -4.0])
    estimator = builder.AddSystem(JointTorqueForceEstimator(2, ("x", "y"), options))
    for name, value in (("generalized_contact_forces", -J.T @ f), ("jacobian", J.reshape(-1))):
        builder.Connect(builder.AddSystem(ConstantVectorSource(value)).get_output_port(),
                        estimator.GetInputPort(name))
    filt = _add_filter_and_faults(builder, estimator, 2, options, period)
    measured = LogVectorOutput(filt.get_output_port(), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    seed_sensor_noise(diagram, simulator.get_mutable_context(), options.seed)
    simulator.AdvanceTo(duration)
    log = measured.FindLog(simulator.get_context())
    return log.sample_times(), log.data(), f


def test_bias_noise_and_dropouts_behave_as_the_wrist_sensor_s():
    # Bias: the filter settles on f + b.
    bias = np.array([0.5, -0.25])
    t, measured, f = _faulty_estimator(SensorOptions(kind="joint-torque", bias=bias))
    np.testing.assert_allclose(measured[:, -1], f + bias, atol=1e-9)
    # Noise: seeded (the same seed, the same series; another seed, another), its spread filtered down.
    noisy = SensorOptions(kind="joint-torque", noise_std=2.0, seed=7)
    _, a, _ = _faulty_estimator(noisy)
    _, b, _ = _faulty_estimator(noisy)
    _, c, _ = _faulty_estimator(SensorOptions(kind="joint-torque", noise_std=2.0, seed=8))
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 0.1
    late = t > 0.05
    spread = np.std(a[:, late] - f[:, None])
    assert 0.1 < spread < 2.0                                  # noisy, but filtered (σ = 2 N unfiltered)
    # Dropouts: the output holds through (0.1, 0.2) s while the input jumps from 0 to f at once.
    t, held, f = _faulty_estimator(SensorOptions(kind="joint-torque", dropouts=[(0.0, 0.1)]))
    assert np.all(held[:, t < 0.1] == 0.0)                     # held at its initial 0
    np.testing.assert_allclose(held[:, -1], f, atol=1e-9)      # then tracks f


def test_the_stability_analysis_converts_the_joint_torque_loop():
    """The loop with joint-torque sensing linearizes (AutoDiffXd through the
    generalized contact forces port and the estimator): at the wall-slide's
    start, at rest, the same verdict as the wrist sensor's and its largest
    |z| within 1e-3 (the two see the same statics; the friction moment
    outside the x, y rows is what differs)."""
    from hybrid_drake.analysis.stability import contact_stability
    from hybrid_drake.tasks.contact_tasks import make_task

    largest = {}
    for kind in ("wrist", "joint-torque"):
        task = make_task("wall-slide", "two-link", sensor=SensorOptions(kind=kind))
        result = contact_stability(task, "stable", samples=1, time_step=1e-3)
        roots = result.analyses[0].roots
        assert roots.size > 0 and np.all(np.isfinite(roots))
        largest[kind] = float(np.max(np.abs(roots)))
    assert largest["wrist"] < 1.0 and largest["joint-torque"] < 1.0
    assert largest["joint-torque"] == pytest.approx(largest["wrist"], abs=1e-3)
    assert largest["joint-torque"] != largest["wrist"]          # the estimator is in the loop analysed


def test_cli_offers_the_sensor_and_refuses_an_unknown_one_in_one_line(capsys):
    for command in (["simulate"], ["stability"], ["sweep", "--vary", "friction=0:0.5:2"]):
        assert main([*command, "--sensor", "strain-gauge"]) == 2
        err = capsys.readouterr().err.strip()
        assert err == "hybrid-drake: error: --sensor: unknown sensor 'strain-gauge'; choose one of wrist, joint-torque"
