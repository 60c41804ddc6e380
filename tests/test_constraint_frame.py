"""Constraint frames: S = R diag(s) Rᵀ in a frame fixed in the world or
moving with the tool (S_W = R_WE S_E R_WEᵀ each step), each against an
independent computation: hand-built rotations, world-frame controllers built
with that state's S_W, finite differences of the loop, a simulated press."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RotationMatrix

from hybrid_drake.analysis.linearization import ClosedLoopLinearizer
from hybrid_drake.blocks.selection import ToolFrameSelection, constraint_selection
from hybrid_drake.diagrams import SCHEMES, BuildClosedLoop, HybridGains, MakeArmPlant, MakeHybridController
from hybrid_drake.models import ROBOTS, SPATIAL_AXES

GAINS = HybridGains(force_kf=0.7, force_ki=20.0, force_kd=40.0)
PANDA = ROBOTS["panda"]


def rotation(angle, axis):
    return RotationMatrix(AngleAxis(angle, np.asarray(axis, dtype=float) / np.linalg.norm(axis))).matrix()


def rot_z(a):
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


# ------------------------------------------------------------ constraint_selection

def test_six_rows_mix_rotation_and_translation():
    """Force along C's z and torque about C's x, the rest position: S⊥ from
    the frame's axes as vectors, S = I − Σ n nᵀ."""
    R_C = rotation(0.9, [1.0, -2.0, 0.5])
    s = [0, 1, 1, 1, 1, 0]                                  # rx ry rz x y z of C
    normals = [np.concatenate([R_C[:, 0], np.zeros(3)]), np.concatenate([np.zeros(3), R_C[:, 2]])]
    expected = np.eye(6) - sum(np.outer(n, n) for n in normals)
    np.testing.assert_allclose(constraint_selection(SPATIAL_AXES, R_C, s), expected, atol=1e-14)


def test_rows_in_any_order():
    """Rows given as x, y, z, rx, ry, rz: the same S, permuted."""
    R_C = rotation(-0.4, [0.3, 0.2, 1.0])
    s6 = np.array([1, 0, 1, 0, 1, 1])
    order = [3, 4, 5, 0, 1, 2]
    S6 = constraint_selection(SPATIAL_AXES, R_C, s6)
    S = constraint_selection(("x", "y", "z", "rx", "ry", "rz"), R_C, s6[order])
    np.testing.assert_allclose(S, S6[np.ix_(order, order)], atol=1e-14)


def test_planar_rows_and_their_rotation_about_z():
    """Rows rz, x, y with R_C about z: the wall at angle a, by hand."""
    a = 0.7
    c, s = np.cos(a), np.sin(a)
    R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    np.testing.assert_allclose(constraint_selection(("rz", "x", "y"), rot_z(a), [1, 0, 1]),
                               R @ np.diag([1.0, 0.0, 1.0]) @ R.T, atol=1e-14)
    np.testing.assert_allclose(constraint_selection(("x", "y"), rot_z(a), [0, 1]),
                               np.eye(2) - np.outer([c, s], [c, s]), atol=1e-14)


def test_a_frame_that_turns_the_rows_out_of_themselves_is_refused():
    with pytest.raises(ValueError, match="onto themselves"):
        constraint_selection(("x", "y"), rotation(0.3, [1.0, 0.0, 0.0]), [0, 1])
    with pytest.raises(ValueError, match="orthonormal"):
        constraint_selection(("x", "y"), 2 * np.eye(3), [0, 1])


def test_tool_frame_selection_block():
    S_E = constraint_selection(SPATIAL_AXES, np.eye(3), [1, 1, 0, 1, 0, 1])
    R_WE = rotation(1.1, [0.2, 1.0, -0.3])
    block = ToolFrameSelection(SPATIAL_AXES, S_E)
    context = block.CreateDefaultContext()
    block.GetInputPort("orientation").FixValue(context, R_WE.reshape(-1))
    S_W = block.GetOutputPort("selection").Eval(context).reshape(6, 6)
    np.testing.assert_allclose(S_W, constraint_selection(SPATIAL_AXES, R_WE, [1, 1, 0, 1, 0, 1]), atol=1e-14)
    np.testing.assert_allclose(block.GetOutputPort("selection_perp").Eval(context).reshape(6, 6), np.eye(6) - S_W,
                               atol=1e-14)
    np.testing.assert_allclose(block.GetOutputPort("constraint_rotation").Eval(context).reshape(6, 6),
                               np.kron(np.eye(2), R_WE), atol=1e-15)
    planar = ToolFrameSelection(("x", "y"), np.diag([0.0, 1.0]))
    context = planar.CreateDefaultContext()
    planar.GetInputPort("orientation").FixValue(context, rotation(0.2, [1.0, 0.0, 0.0]).reshape(-1))
    with pytest.raises(RuntimeError, match="out of"):
        planar.GetOutputPort("selection").Eval(context)


# ------------------------------------------------------------ the controllers

def _fix_inputs(diagram, context, state, seed):
    rng = np.random.default_rng(seed)
    for i in range(diagram.num_input_ports()):
        port = diagram.get_input_port(i)
        port.FixValue(context, state if port.get_name() == "estimated_state" else rng.normal(size=port.size()))


def _orientation(plant, frame, q):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return plant.GetFrameByName(frame).CalcPoseInWorld(context).rotation().matrix()


def _actuations(robot, scheme, S_E, q, v, xi_C):
    """(moving-frame τ, world-frame τ with S_W = R S_E Rᵀ, S_W) at (q, v),
    the same random references and forces, and the same integral: ξ_C in
    the constraint frame's coordinates, ξ_W = Q ξ_C with Q = E_Wᵀ R E_C in
    the world controller's basis E_W of S⊥_W; also checks the integrators'
    rates, ξ̇_C = Qᵀ ξ̇_W."""
    plant = MakeArmPlant(robot)
    R_WE = _orientation(plant, robot.end_effector, q)
    R = np.kron(np.eye(2), R_WE) if len(robot.task_axes) == 6 else rot_z(np.arctan2(R_WE[1, 0], R_WE[0, 0]))[:2, :2]
    S_W = R @ S_E @ R.T
    kwargs = dict(end_effector_frame=robot.end_effector, task_axes=robot.task_axes, posture=robot.start)
    gains = dataclasses.replace(GAINS, kp=600.0, kv=40.0) if plant.num_velocities() > 2 else GAINS
    moving = MakeHybridController(plant, scheme, S_E, gains, constraint_frame="end_effector", **kwargs)
    world = MakeHybridController(plant, scheme, S_W, gains, **kwargs)
    Q = world.blocks["force_control_law"].E.T @ R @ moving.blocks["force_control_law"].E
    torques, rates = [], []
    for controller, xi in ((moving, xi_C), (world, Q @ xi_C)):
        context = controller.diagram.CreateDefaultContext()
        _fix_inputs(controller.diagram, context, np.concatenate([q, v]), seed=3)
        controller.blocks["force_control_law"].GetMyMutableContextFromRoot(context).SetContinuousState(xi)
        torques.append(controller.diagram.GetOutputPort("actuation").Eval(context))
        rates.append(controller.diagram.EvalTimeDerivatives(context).CopyToVector())
    np.testing.assert_allclose(rates[0], Q.T @ rates[1], atol=1e-12 * np.abs(rates[1]).max())
    return torques[0], torques[1], S_W


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_tool_frame_at_the_world_axes_is_the_world_frame(scheme):
    """Where R_WE = I (two-link, θ1 + θ2 = 0), the moving-frame controller
    is the world-frame one with S = S_E, integrator state included."""
    robot = ROBOTS["two-link"]
    tau_moving, tau_world, S_W = _actuations(robot, scheme, np.diag([0.0, 1.0]), np.array([0.6, -0.6]),
                                             np.array([0.3, -0.8]), np.array([1.7]))
    np.testing.assert_allclose(S_W, np.diag([0.0, 1.0]), atol=1e-15)
    np.testing.assert_allclose(tau_moving, tau_world, rtol=1e-12, atol=1e-12 * np.abs(tau_world).max())


@pytest.mark.parametrize("robot, q, S_E, xi", [
    ("two-link", [0.4, 1.1], np.diag([0.0, 1.0]), [1.7]),
    ("panda", [0.3, -0.5, 0.2, -2.0, 0.4, 1.9, 0.5], np.diag([1.0, 0, 1, 1, 1, 0]), [0.8, -1.3]),
])
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_turned_tool_frame_is_the_world_frame_with_that_states_selection(robot, q, S_E, xi, scheme):
    """With the tool turned, the moving-frame τ equals a world-frame
    controller built with that state's S_W = R S_E Rᵀ (R by hand: the planar
    rotation by θ1 + θ2, or blockdiag(R_WE, R_WE)); for the Panda S_E frees
    the torque about the tool's y and the force along its z."""
    robot = ROBOTS[robot]
    q = np.array(q)
    v = np.linspace(-0.4, 0.5, q.size)
    tau_moving, tau_world, S_W = _actuations(robot, scheme, S_E, q, v, np.array(xi))
    assert np.abs(S_W - S_E).max() > 0.1                  # the frame has turned
    np.testing.assert_allclose(tau_moving, tau_world, rtol=1e-12, atol=1e-12 * np.abs(tau_world).max())


def test_moving_frame_wiring():
    """Every block that uses S gets its selection input from the tool frame."""
    from hybrid_drake.diagrams import Connections

    wired = set()
    for scheme in SCHEMES:
        controller = MakeHybridController(MakeArmPlant("two-link"), scheme, np.diag([0.0, 1.0]),
                                          constraint_frame="end-effector")
        wired |= {(c[1], c[2], c[3]) for c in Connections(controller.diagram) if c[0] == "tool_frame_selection"}
    assert wired == {
        ("selection", "S", "selection"), ("selection_perp", "S_perp", "selection"),
        ("selection", "J_inverse_S_J", "selection"), ("selection", "SJ_pseudoinverse", "selection"),
        ("selection_perp", "S_perp_J_transpose", "selection"), ("selection", "operational_space_law", "selection"),
        ("constraint_rotation", "force_control_law", "constraint_rotation")}
    world = MakeHybridController(MakeArmPlant("two-link"), "stable", np.diag([0.0, 1.0]))
    assert "tool_frame_selection" not in world.blocks and not world.diagram.HasOutputPort("selection")
    with pytest.raises(ValueError, match="constraint frame"):
        MakeHybridController(MakeArmPlant("two-link"), "stable", np.diag([0.0, 1.0]), constraint_frame="table")


def test_monitor_reads_the_moving_selection():
    """Conditions I and II of J⁻¹SJ at S_W from the monitor's input, not S_E."""
    from hybrid_drake.blocks.stability_monitor import KinematicStabilityMonitor, kinematic_margins

    controller = MakeHybridController(MakeArmPlant("two-link"), "zhang-paul", np.diag([0.0, 1.0]),
                                      constraint_frame="end_effector")
    monitor = KinematicStabilityMonitor(controller)
    J = np.array([[-0.5, -0.2], [0.7, 0.3]])
    S_W = constraint_selection(("x", "y"), rot_z(0.8), [0, 1])
    context = monitor.CreateDefaultContext()
    monitor.GetInputPort("jacobian").FixValue(context, J.reshape(-1))
    monitor.GetInputPort("selection").FixValue(context, S_W.reshape(-1))
    expected = kinematic_margins("zhang_paul", J, S_W, controller.policy)
    np.testing.assert_allclose(monitor.get_output_port().Eval(context), expected, atol=1e-12)
    assert np.abs(expected - kinematic_margins("zhang_paul", J, controller.selection, controller.policy)).max() > 0.1


# ------------------------------------------------------------ linearization

LINEARIZED = ("zhang-paul", "stable", "operational-space")


def central_differences(linearizer, state, inputs, h=1e-6):
    """∂ẋ/∂x (continuous) or ∂x⁺/∂x (discrete, every group's update) of
    the float diagram by central differences, over the kept states."""
    diagram, context = linearizer.diagram, linearizer.context
    for name, value in inputs.items():
        diagram.GetInputPort(name).FixValue(context, value)

    def step(x):
        if not linearizer.discrete:
            context.SetContinuousState(x)
            return diagram.EvalTimeDerivatives(context).CopyToVector()
        full, offsets = linearizer.full_state(x), linearizer.layout.group_offsets
        for i in range(len(offsets) - 1):
            context.SetDiscreteState(i, full[offsets[i]:offsets[i + 1]])
        values = diagram.EvalUniquePeriodicDiscreteUpdate(context)
        return np.concatenate([values.get_vector(i).CopyToVector() for i in range(values.num_groups())])[
            linearizer.kept]

    return np.column_stack([(step(state + h * e) - step(state - h * e)) / (2 * h) for e in np.eye(state.size)])


@pytest.fixture(scope="module")
def moving_loops():
    return {scheme: ClosedLoopLinearizer(BuildClosedLoop(scheme, np.diag([0.0, 1.0]), GAINS,
                                                         constraint_frame="end_effector"))
            for scheme in LINEARIZED}


@pytest.mark.parametrize("scheme", LINEARIZED)
def test_moving_frame_linearization(moving_loops, scheme):
    """Drake's A of the moving-frame loop at a free-space equilibrium equals
    central differences of its own ẋ(x), and the A of the world-frame loop
    with S_W = R S_E Rᵀ frozen at that state: S(θ) multiplies only the
    position errors, forces and the integral (S⊥(θ) K_i ξ), all zero at the
    equilibrium, so ∂S/∂θ drops out of A.  Its deflated roots match too (the
    invariant subspace uses S_W there), and differ from S_E frozen."""
    linearizer = moving_loops[scheme]
    q = np.array([0.4, 1.1])
    state, inputs, _ = linearizer.free_space_equilibrium(q)
    A = linearizer.state_matrix(state, inputs)
    np.testing.assert_allclose(A, central_differences(linearizer, state, inputs), rtol=1e-6, atol=1e-4)
    S_W = rot_z(q.sum())[:2, :2] @ np.diag([0.0, 1.0]) @ rot_z(q.sum())[:2, :2].T
    frozen = ClosedLoopLinearizer(BuildClosedLoop(scheme, S_W, GAINS))
    np.testing.assert_allclose(A, frozen.state_matrix(*frozen.free_space_equilibrium(q)[:2]), rtol=1e-10, atol=1e-9)
    roots, expected = linearizer.eigenanalysis(q), frozen.eigenanalysis(q)
    assert roots.num_structural == expected.num_structural
    # (rtol 1e-6: the operational-space law's critically damped double root
    # moves by √(round-off))
    np.testing.assert_allclose(np.sort_complex(roots.roots), np.sort_complex(expected.roots), rtol=1e-6)
    tool = ClosedLoopLinearizer(BuildClosedLoop(scheme, np.diag([0.0, 1.0]), GAINS))
    assert np.abs(A - tool.state_matrix(*tool.free_space_equilibrium(q)[:2])).max() > 1.0


def test_moving_frame_discrete_update_matches_finite_differences():
    """The discrete loop (1 ms): A_d of the moving-frame loop against central
    differences of its own discrete update, the integrator state included,
    and the integrator's step against its formula."""
    linearizer = ClosedLoopLinearizer(BuildClosedLoop("stable", np.diag([0.0, 1.0]), GAINS, time_step=1e-3,
                                                      constraint_frame="end_effector"))
    q = np.array([0.4, 1.1])
    state, inputs, _ = linearizer.free_space_equilibrium(q)
    state = state + 1e-3 * np.arange(state.size)          # off the equilibrium: S(θ)'s derivative acts
    inputs["desired_force"], inputs["measured_force"] = np.array([2.0, -1.0]), np.array([0.5, 1.5])   # touching
    A = linearizer.state_matrix(state, inputs)
    np.testing.assert_allclose(A, central_differences(linearizer, state, inputs), rtol=1e-6, atol=1e-6)
    # The integral's step in the frame's coordinates: h E_Cᵀ Rᵀ (f_d − f).
    integral = np.searchsorted(linearizer.kept, linearizer.layout.markers["integral"])
    R = rot_z(state[linearizer.position_indices].sum())[:2, :2]
    E_C = linearizer.closed_loop.controller.blocks["force_control_law"].E
    f_e = inputs["desired_force"] - inputs["measured_force"]
    np.testing.assert_allclose(linearizer.residual(state, inputs)[integral], 1e-3 * E_C.T @ R.T @ f_e, rtol=1e-12)


# ------------------------------------------------------------ a task

def test_wall_slide_with_the_constraint_frame_on_the_tool():
    """The two-link wall slide with S fixed in the tool (S_E from the start
    pose): as the tip slides the tool turns, S turns with it (the loop's
    S_W is R S_E Rᵀ at the simulated joint angles), and the tip keeps
    pressing: along the turned pressing axis the force is f_d's component
    there (f_d, like f, stays in world axes)."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task, tool_frame_selection

    task = make_task("wall-slide", "two-link", duration=1.4)
    simulation = build_task_simulation(task, "stable", constraint_frame="end_effector")
    result = run_task(simulation, chunks=10)
    assert not result.diverged and result.contact_lost is None
    q = result.joint_angles
    np.testing.assert_allclose(tool_frame_selection(task), rot_z(-q[0].sum())[:2, :2] @ task.selection
                               @ rot_z(-q[0].sum())[:2, :2].T, atol=1e-12)
    context = simulation.loop_context
    plant = simulation.closed_loop.plant
    turned = plant.GetPositions(plant.GetMyContextFromRoot(simulation.simulator.get_context())).sum() - q[0].sum()
    assert abs(np.degrees(turned)) > 1.0
    R = rot_z(turned)[:2, :2]
    S_W = simulation.closed_loop.diagram.GetOutputPort("selection").Eval(context).reshape(2, 2)
    np.testing.assert_allclose(S_W, R @ task.selection @ R.T, atol=1e-9)
    assert np.abs(S_W - task.selection).max() > 0.01
    axis = R @ task.normal
    force = simulation.closed_loop.diagram.GetOutputPort("measured_force").Eval(context)
    assert axis @ force == pytest.approx(axis @ task.desired_force(result.time[-1]), rel=0.02)


def test_stability_command_with_the_constraint_frame_on_the_tool(tmp_path, capsys):
    """``stability --constraint-frame end-effector``: at the start of the
    path the tool has turned only by the press's compliance, so the loop's
    largest |z| is the world frame's to 1e-4; along the slide it differs."""
    import json

    from hybrid_drake.cli import main

    results = {}
    for frame in ("world", "end-effector"):
        path = tmp_path / f"{frame}.json"
        assert main(["stability", "--samples", "2", "--constraint-frame", frame, "--json", str(path)]) == 0
        results[frame] = json.loads(path.read_text())["max_abs_z"]
    assert "stable" in capsys.readouterr().out
    assert results["end-effector"][0] == pytest.approx(results["world"][0], abs=1e-4)
    assert abs(results["end-effector"][1] - results["world"][1]) > 1e-4
    assert main(["stability", "--constraint-frame", "table"]) == 2


def test_selection_refusals_word_for_word():
    """The refusals of the selection builders, as the CLI prints them."""
    from hybrid_drake.blocks.selection import selection_matrix

    R_z = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    tilted = np.array([[1.0, 0.0, 0.0], [0.0, 0.8, -0.6], [0.0, 0.6, 0.8]])
    cases = [
        (lambda: constraint_selection(SPATIAL_AXES, R_z * 1.001, np.ones(6)),
         "constraint frame rotation R_C must be a 3x3 orthonormal matrix"),
        (lambda: constraint_selection(SPATIAL_AXES, np.eye(2), np.ones(6)),
         "constraint frame rotation R_C must be a 3x3 orthonormal matrix"),
        (lambda: constraint_selection(SPATIAL_AXES, [[np.nan] * 3] * 3, np.ones(6)),
         "constraint frame rotation contains NaN or infinity"),
        (lambda: constraint_selection(("x", "y"), tilted, [1.0, 0.0]),
         "R_C does not map the task rows ['x', 'y'] onto themselves, so it gives no selection in them; use all "
         "six rows or a rotation within the rows' axes"),
        (lambda: selection_matrix([]), "selection axes must be a non-empty list of 0/1 values"),
        (lambda: selection_matrix(["a"]), "selection axes must be a numeric matrix"),
        (lambda: selection_matrix([1.0, 0.0], np.array([[1.0, 0.1], [0.0, 1.0]])),
         "task frame rotation is not orthonormal (RᵀR ≠ I)"),
    ]
    for build, message in cases:
        with pytest.raises(ValueError) as error:
            build()
        assert str(error.value) == message
    np.testing.assert_allclose(constraint_selection(("x", "y"), R_z, [1.0, 0.0]), np.diag([0.0, 1.0]), atol=1e-15)
