"""The fused engine computes the block diagram's law: per tick and over runs.

The block diagram (``MakeHybridController``, engine ``blocks``) is what the
analysis linearizes and the wiring tests check; the fused engine
(``hybrid_drake.engines.fused``) is what simulations run.  These tests are
what lets the first certify the second: every output and every discrete
update equal, over seeded random states (singular ones included), for every
scheme, arm, constraint frame, null-space objective and joint metric; and
whole closed-loop contact runs equal.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from hybrid_drake.engines import kernel
from hybrid_drake.diagrams import SCHEMES, BuildClosedLoop, HybridGains, MakeArmPlant, MakeHybridController
from hybrid_drake.models import ROBOTS, get_robot
from hybrid_drake.schemes import Scheme

IIWA14 = Path(__file__).parent / "data" / "iiwa14" / "iiwa14_no_collision.urdf"
ARMS = ("two-link", "three-link", "panda", "iiwa14")
FRAMES = ("world", "end_effector")
TOLERANCE = 1e-12          # relative, per output vector (‖Δ‖ / ‖y‖), ...
ROUND_OFF = 10 * np.finfo(float).eps   # ... or this times κ where the inverses are ill conditioned (see below)


def arm(name):
    return get_robot(str(IIWA14), "iiwa_link_7") if name == "iiwa14" else ROBOTS[name]


def gains(robot, metric=None, **options) -> HybridGains:
    """Gains that exercise every term: per-joint Kp, Kv, the force law's
    feedforward, PI and damping with its contact modes (a discrete state)."""
    n = MakeArmPlant(robot).num_velocities()
    values = dict(kp=np.linspace(400.0, 150.0, n), kv=np.linspace(40.0, 15.0, n), force_kf=0.4, force_ki=3.0,
                  force_kd=5.0, force_integral_limit=20.0, force_integral_contact_fraction=0.2, joint_metric=metric)
    return HybridGains(**{**values, **options})


def selection(m: int) -> np.ndarray:
    """The last task row force controlled, the others position controlled."""
    return np.diag([1.0] * (m - 1) + [0.0])


def random_states(plant, rng, count: int) -> list[np.ndarray]:
    """[q; v] within the joint limits (π where unlimited); the first is
    singular: every joint at zero (a stretched arm: J loses rank)."""
    n = plant.num_positions()
    lower = np.where(np.isfinite(plant.GetPositionLowerLimits()), plant.GetPositionLowerLimits(), -np.pi)
    upper = np.where(np.isfinite(plant.GetPositionUpperLimits()), plant.GetPositionUpperLimits(), np.pi)
    states = [np.r_[np.zeros(n), rng.standard_normal(n)]]
    for _ in range(count - 1):
        states.append(np.r_[rng.uniform(lower, upper), rng.standard_normal(n)])
    return states


def relative(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(a), 1e-300))


def discrete_state(values) -> np.ndarray:
    """All groups of ``DiscreteValues``, concatenated."""
    return np.concatenate([values.get_vector(i).CopyToVector() for i in range(values.num_groups())])


def allowed(J, metric_inverse, rcond: float = 1e-6) -> float:
    """The tolerance at J: 1e-12, or 10 ε κ with κ = σ_max/σ_min of the
    singular values of J R⁻¹ the inverses retain (rank threshold rcond
    σ_max).  Near a singularity an undamped inverse (the null-space
    projector's) amplifies round-off by κ in *any* implementation: two
    SVDs (LAPACK's, the kernel's Jacobi) then agree to ε κ, no better."""
    s = np.linalg.svd(J if metric_inverse is None else J @ metric_inverse, compute_uv=False)
    retained = s[s > rcond * s[0]]
    return max(TOLERANCE, ROUND_OFF * retained[0] / retained[-1])


def compare_loops(robot, scheme: str, frame: str, metric, seed: int, states: int = 8, gain_options=None,
                  **loop_options) -> float:
    """The largest difference between the two engines' closed loops (the
    arm at random states with random references, forces and null-space
    inputs, random force-law states) — the controller's outputs and one
    periodic discrete update of the whole loop — relative to each output
    and to what the conditioning there allows (``allowed``): < 1 passes."""
    from hybrid_drake.blocks.mappings import joint_metric_factor
    rng = np.random.default_rng(seed)
    loops = [BuildClosedLoop(scheme, selection(len(robot.task_axes)), gains(robot, metric, **(gain_options or {})),
                             robot=robot,
                             time_step=1e-3, constraint_frame=frame, engine=engine, **loop_options)
             for engine in ("blocks", "fused")]
    contexts = [loop.diagram.CreateDefaultContext() for loop in loops]
    factor = joint_metric_factor(gains(robot, metric).metric_matrix(loops[0].controller.num_joints))
    metric_inverse = None if factor is None else factor[1]
    worst = 0.0
    for state in random_states(loops[0].plant, rng, states):
        inputs = {loops[0].diagram.get_input_port(i).get_name(): rng.standard_normal(
            loops[0].diagram.get_input_port(i).size()) for i in range(loops[0].diagram.num_input_ports())}
        law_state = rng.standard_normal(16)
        law_state[-2] = rng.integers(0, 4)                     # the contact mode, then the time without contact
        law_state[-1] = abs(law_state[-1]) * 0.02
        outputs = []
        for loop, context in zip(loops, contexts):
            loop.plant.SetPositionsAndVelocities(loop.plant.GetMyMutableContextFromRoot(context), state)
            for name, value in inputs.items():
                loop.diagram.GetInputPort(name).FixValue(context, value)
            controller = loop.controller_system.GetMyMutableContextFromRoot(context)
            # Through SetDiscreteState (which invalidates what depends on it: the
            # fused engine's zero-order holds cache their output); a stateless
            # law has none.
            last = controller.num_discrete_state_groups() - 1
            if last >= 0:
                controller.SetDiscreteState(0, law_state[:controller.get_discrete_state(0).size()])   # ξ
                controller.SetDiscreteState(last, law_state[-2:])            # [mode, time without contact]
            outputs.append([loop.diagram.GetOutputPort(name).Eval(context)
                            for name in ("actuation", "task_state", "jacobian")]
                           + [discrete_state(loop.diagram.EvalUniquePeriodicDiscreteUpdate(context))])
        J = outputs[0][2].reshape(loops[0].controller.task_size, -1)
        worst = max([worst] + [relative(a, b) / allowed(J, metric_inverse) for a, b in zip(*outputs)])
    return worst


# Every scheme × arm × constraint frame, the joint metric alternating with the
# frame, and every scheme × arm in the world frame with the stiffness metric.
CASES = [(a, s, f, None if f == "world" else "stiffness") for a, s, f in itertools.product(ARMS, SCHEMES, FRAMES)]
CASES += [(a, s, "world", "stiffness") for a, s in itertools.product(ARMS, SCHEMES)]


# The fused engine's law is the kernel's, in either variant: compiled by
# numba, or the same functions as plain Python (numpy's SVD and products).
KERNELS = ("python", "numba")
CORES = [(core, case) for core in KERNELS for case in CASES]


def use_kernel(monkeypatch, variant: str) -> str:
    """The fused engine's kernel for what follows: ``FusedHybridController``
    reads ``kernel.COMPILED``; the numba variant is skipped, with the reason,
    where numba is absent or disabled (HYBRID_DRAKE_NUMBA=0)."""
    if variant == "numba" and kernel.NUMBA is None:
        pytest.skip(f"the numba kernel: {kernel.NO_NUMBA}")
    monkeypatch.setattr(kernel, "COMPILED", variant == "numba")
    return variant


@pytest.fixture
def core(request, monkeypatch):
    """Selects the fused engine's kernel (``use_kernel``)."""
    return use_kernel(monkeypatch, request.param)


@pytest.mark.parametrize("core, case", CORES, indirect=["core"], ids=[f"{c}-{'-'.join(map(str, k))}" for c, k in CORES])
def test_fused_tick_equals_the_block_diagram(core, case):
    arm_name, scheme, frame, metric = case
    robot = arm(arm_name)
    seed = 20261217 + CASES.index(case)
    assert compare_loops(robot, scheme, frame, metric, seed) < 1.0


Z_THETA = {"posture": {"posture": "start"}, "joint-error": {"joint_error_gain": 0.7},
           "damping": {"self_motion_damping": True}, "none": {}}


@pytest.mark.parametrize("core", KERNELS, indirect=True)
@pytest.mark.parametrize("arm_name, z_theta", list(itertools.product(ARMS, Z_THETA)))
def test_fused_tick_equals_the_block_diagram_for_each_null_space_objective(arm_name, z_theta, core):
    robot = arm(arm_name)
    posture = 0.3 * np.ones(MakeArmPlant(robot).num_positions())
    options = {k: (posture if v == "start" else v) for k, v in Z_THETA[z_theta].items()}
    seed = 7 + ARMS.index(arm_name) * 10 + list(Z_THETA).index(z_theta)
    assert compare_loops(robot, "generalized", "world", "stiffness", seed, **options) < 1.0


@pytest.mark.parametrize("core", KERNELS, indirect=True)
@pytest.mark.parametrize("arm_name, posture", [("panda", True), ("three-link", True), ("three-link", False)])
def test_fused_tick_equals_the_block_diagram_for_the_stable_schemes_self_motion_hold(arm_name, posture, core):
    """The stable scheme's own hold of a redundant arm's self-motion toward
    a posture (given), and Figure 4 as published (none)."""
    robot = arm(arm_name)
    options = {"posture": 0.3 * np.ones(MakeArmPlant(robot).num_positions())} if posture else {}
    seed = 31 + ARMS.index(arm_name) * 10 + posture
    assert compare_loops(robot, "stable", "world", "stiffness", seed, **options) < 1.0


@pytest.mark.parametrize("core", KERNELS, indirect=True)
@pytest.mark.parametrize("arm_name, scheme", [("panda", "stable"), ("iiwa14", "generalized"),
                                              ("three-link", "zhang-paul")])
def test_fused_tick_equals_the_block_diagram_with_inverse_dynamics(arm_name, scheme, core):
    """Computed torque: τ = M(θ) a + C(θ, θ̇)θ̇ − τ_g(θ), a the PD law's output."""
    assert compare_loops(arm(arm_name), scheme, "world", None, 99, gain_options={"inverse_dynamics": True}) < 1.0


@pytest.mark.parametrize("core", KERNELS, indirect=True)
@pytest.mark.parametrize("arm_name, scheme", [("panda", "stable"), ("two-link", "generalized"),
                                              ("three-link", "craig-raibert")])
def test_fused_tick_equals_the_block_diagram_with_a_stateless_force_law(arm_name, scheme, core):
    """A force law without integral or contact modes (no law state to hold:
    the controller's actuation straight from the call)."""
    stateless = {"force_ki": 0.0, "force_integral_contact_fraction": 0.0}
    assert compare_loops(arm(arm_name), scheme, "world", None, 5, gain_options=stateless) < 1.0


@pytest.mark.parametrize("core", KERNELS, indirect=True)
def test_the_comparison_sees_a_changed_law(core):
    """The check can fail: a fused law whose Kp differs by 1e-9 relative is
    caught (so the equality above is not a tautology)."""
    import dataclasses

    robot = ROBOTS["panda"]
    plant = MakeArmPlant("panda")
    exact = gains(robot)
    changed = dataclasses.replace(exact, kp=np.asarray(exact.kp) * (1 + 1e-9))
    controllers = [MakeHybridController(plant, "stable", selection(6), g, engine=engine,
                                        end_effector_frame=robot.end_effector, task_axes=robot.task_axes,
                                        time_step=1e-3)
                   for engine, g in (("blocks", exact), ("fused", changed))]
    rng = np.random.default_rng(3)
    contexts = [c.diagram.CreateDefaultContext() for c in controllers]
    state = random_states(plant, rng, 2)[1]
    values = {"estimated_state": state, "desired_task_state": rng.standard_normal(12),
              "desired_force": rng.standard_normal(6), "measured_force": rng.standard_normal(6)}
    torques = []
    for controller, context in zip(controllers, contexts):
        for name, value in values.items():
            controller.diagram.GetInputPort(name).FixValue(context, value)
        torques.append(controller.diagram.GetOutputPort("actuation").Eval(context))
    assert relative(*torques) > 10 * TOLERANCE


def test_every_scheme_is_one_row_the_handles_read():
    for name, row in SCHEMES.items():
        assert isinstance(row, Scheme) and row.name == name
    controller = MakeHybridController(MakeArmPlant("two-link"), "zhang-paul", np.diag([0.0, 1.0]))
    assert controller.position_reference == "desired_joint_state" == SCHEMES["zhang-paul"].position_reference
    assert controller.diagram.HasInputPort("desired_joint_state")
    generalized = MakeHybridController(MakeArmPlant("two-link"), "generalized", np.diag([0.0, 1.0]), engine="fused")
    assert generalized.null_space_inputs == ("z_theta", "z_tau")
    assert all(generalized.diagram.HasInputPort(name) for name in generalized.null_space_inputs)


def test_an_unknown_engine_is_refused():
    with pytest.raises(ValueError, match="unknown engine 'turbo'; choose blocks or fused"):
        MakeHybridController(MakeArmPlant("two-link"), "stable", np.diag([0.0, 1.0]), engine="turbo")


ENGINE_RUNS = ["blocks", "fused-python", "fused-numba"]


@pytest.fixture(scope="module")
def runs():
    """Closed-loop contact runs of each engine: the two-link wall slide
    (1 s) and the Panda's table circle (0.5 s), stable scheme; the fused
    engine with the plain-Python kernel, and with the compiled one where
    numba is installed."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

    results = {}
    for robot, task_name, duration in (("two-link", "wall-slide", 1.0), ("panda", "table-circle", 0.5)):
        for engine in ENGINE_RUNS:
            if engine == "fused-numba" and kernel.NUMBA is None:
                continue
            with pytest.MonkeyPatch.context() as patch:
                patch.setattr(kernel, "COMPILED", engine == "fused-numba")
                task = make_task(task_name, robot, duration=duration)
                results[robot, engine] = run_task(build_task_simulation(task, "stable", engine=engine.split("-")[0]))
    return results


@pytest.mark.parametrize("engine", ENGINE_RUNS[1:])
@pytest.mark.parametrize("robot", ["two-link", "panda"])
def test_closed_loop_runs_are_equal(runs, robot, engine, monkeypatch):
    use_kernel(monkeypatch, engine.split("-")[1])
    blocks, fused = runs[robot, "blocks"], runs[robot, engine]
    assert blocks.time.shape == fused.time.shape
    assert np.max(np.abs(blocks.joint_angles - fused.joint_angles)) < 1e-9          # rad
    # The true contact force (Drake's contact results), N: equal to 1e-9 of f_d.
    assert np.max(np.abs(blocks.normal_force - fused.normal_force)) < 1e-9 * blocks.force
    assert np.max(np.abs(blocks.normal_force)) > 0.5 * blocks.force                 # the runs did press


def test_simulate_runs_either_engine_with_the_same_figures(tmp_path):
    """``simulate --engine blocks|fused``: the same figures of merit (JSON)."""
    import json

    from hybrid_drake.cli import main

    figures = {}
    for engine in ("blocks", "fused"):
        path = tmp_path / f"{engine}.json"
        assert main(["simulate", "--duration", "0.3", "--engine", engine, "--json", str(path)]) == 0
        result = json.loads(path.read_text())
        result = result[0] if isinstance(result, list) else result
        figures[engine] = {k: v for k, v in result.items() if isinstance(v, float)}
    assert figures["blocks"].keys() == figures["fused"].keys() and figures["blocks"]
    for name, value in figures["blocks"].items():
        assert figures["fused"][name] == pytest.approx(value, rel=1e-9, abs=1e-12), name


def test_an_unknown_engine_at_the_command_line_is_one_line(capsys):
    from hybrid_drake.cli import main

    assert main(["simulate", "--engine", "turbo"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hybrid-drake: error: argument --engine: invalid choice: 'turbo'")
    assert captured.out == ""


@pytest.mark.parametrize("core", KERNELS, indirect=True)
def test_a_continuous_force_integrator_has_the_blocks_derivative(core):
    """time_step = 0: the force law's integral is continuous state in both
    engines, with the same ξ̇ = E⊥ᵀ f_e and the same torque."""
    robot = ROBOTS["three-link"]
    plant = MakeArmPlant("three-link")
    rng = np.random.default_rng(11)
    controllers = [MakeHybridController(plant, "stable", selection(2), gains(robot), engine=engine,
                                        end_effector_frame=robot.end_effector, task_axes=robot.task_axes,
                                        time_step=0.0) for engine in ("blocks", "fused")]
    values = {"estimated_state": random_states(plant, rng, 2)[1], "desired_task_state": rng.standard_normal(4),
              "desired_force": rng.standard_normal(2), "measured_force": rng.standard_normal(2)}
    xi = rng.standard_normal(1)
    results = []
    for controller in controllers:
        context = controller.diagram.CreateDefaultContext()
        context.SetContinuousState(xi)
        for name, value in values.items():
            controller.diagram.GetInputPort(name).FixValue(context, value)
        results.append((controller.diagram.EvalTimeDerivatives(context).CopyToVector(),
                        controller.diagram.GetOutputPort("actuation").Eval(context)))
    (d_blocks, tau_blocks), (d_fused, tau_fused) = results
    assert d_blocks.size == 1 and abs(d_blocks[0]) > 0.01
    assert relative(d_blocks, d_fused) < TOLERANCE and relative(tau_blocks, tau_fused) < TOLERANCE


def test_a_sweep_point_gives_the_same_record_with_either_engine():
    from hybrid_drake.studies import sweeps

    ranges = [sweeps.parse_parameter_range("force_ki=5:5:1")]
    records = {engine: sweeps.run_point(sweeps.sweep_points("wall-slide", "two-link", ["stable"], ranges,
                                                            duration=0.3, engine=engine)[0])
               for engine in ("blocks", "fused")}
    numbers = {engine: {k: v for k, v in record.items() if isinstance(v, float) and k != "seconds"}
               for engine, record in records.items()}
    assert numbers["blocks"] and numbers["blocks"].keys() == numbers["fused"].keys()
    for name, value in numbers["blocks"].items():
        assert numbers["fused"][name] == pytest.approx(value, rel=1e-9, abs=1e-12), name


@pytest.mark.parametrize("core", KERNELS, indirect=True)
@pytest.mark.parametrize("arm_name, scheme", [("panda", "stable"), ("three-link", "generalized"),
                                              ("panda", "operational-space")])
def test_the_fused_system_alone_updates_its_own_law_state_as_the_blocks(arm_name, scheme, core):
    """``FusedHybridController`` without ``FusedController``'s holds keeps
    the force law's ξ and mode as its own discrete state: its periodic
    update and τ equal the block diagram's from the same law state, in
    every contact mode."""
    from hybrid_drake.engines.fused import FusedHybridController

    robot = arm(arm_name)
    plant = MakeArmPlant(robot)
    m = len(robot.task_axes)
    options = dict(end_effector_frame=robot.end_effector, task_axes=robot.task_axes, time_step=1e-3)
    blocks = MakeHybridController(plant, scheme, selection(m), gains(robot), engine="blocks", **options).diagram
    fused = FusedHybridController(plant, scheme, selection(m), gains(robot), **options)
    assert fused.num_discrete_state_groups() == 2 and not fused.HasOutputPort("actuation_and_law_state")
    rng = np.random.default_rng(23 + len(scheme))
    contexts = [system.CreateDefaultContext() for system in (blocks, fused)]
    for mode in range(4):
        state = random_states(plant, rng, 2)[1]
        values = {name: rng.standard_normal(blocks.GetInputPort(name).size())
                  for name in [blocks.get_input_port(i).get_name() for i in range(blocks.num_input_ports())]}
        values["estimated_state"] = state
        xi, held = rng.standard_normal(1), [float(mode), 0.013]
        results = []
        for system, context in zip((blocks, fused), contexts):
            context.SetDiscreteState(0, xi)
            context.SetDiscreteState(context.num_discrete_state_groups() - 1, held)
            if system is fused:
                inputs = np.concatenate([values[name] for name, _ in fused.input_layout])
                fused.GetInputPort("inputs").FixValue(context, inputs)
                fused.GetInputPort("estimated_state").FixValue(context, state)
            else:
                for name, value in values.items():
                    blocks.GetInputPort(name).FixValue(context, value)
            results.append((system.GetOutputPort("actuation").Eval(context),
                            discrete_state(system.EvalUniquePeriodicDiscreteUpdate(context))))
        (tau_b, next_b), (tau_f, next_f) = results
        assert relative(tau_b, tau_f) < 1e-10 and relative(next_b, next_f) < 1e-12, mode
        assert np.linalg.norm(next_f - np.r_[xi, held]) > 1e-6                # the update did something


@pytest.mark.parametrize("core", KERNELS, indirect=True)
def test_runs_through_contact_loss_and_reapproach_are_equal(core):
    """The force law's modes and ξ, held by the fused engine's zero-order
    holds (from their initial value zero, the discrete state's default),
    follow the block's discrete update through every mode: the approach,
    contact, the loss when the wall steps back 40 mm, the re-approach and
    contact again."""
    import dataclasses

    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task

    def step_back(simulation):
        scenario, plant = simulation.task.scenario, simulation.closed_loop.plant
        wall = scenario.surfaces[0]
        moved = dataclasses.replace(wall, point=wall.point + 0.04 * wall.inward_normal)
        scenario.place_surface(plant, plant.GetMyMutableContextFromRoot(simulation.simulator.get_mutable_context()),
                               moved)

    results = {}
    for engine in ("blocks", "fused"):
        task = make_task("wall-slide", duration=1.6)
        task.scenario = dataclasses.replace(task.scenario, movable_surfaces=True)
        task.events = [(0.6, "wall steps back 40 mm", step_back)]
        simulation = build_task_simulation(task, "stable", engine=engine)
        results[engine] = run_task(simulation)
    blocks, fused = results["blocks"], results["fused"]
    assert len(blocks.contact_episodes) == 1 and blocks.contact_episodes[0][1] is not None    # lost and regained
    assert fused.contact_episodes == blocks.contact_episodes
    assert np.max(np.abs(blocks.joint_angles - fused.joint_angles)) < 1e-9                    # rad
    assert np.max(np.abs(blocks.normal_force - fused.normal_force)) < 1e-9 * blocks.force     # N


# The kernel's own kinematics (hybrid_drake.engines.chain): against Drake's.
PRISMATIC_ARM = """<?xml version="1.0"?>
<robot name="slider">
  <link name="base"><inertial><mass value="2.0"/><origin xyz="0.01 0 0.02"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="carriage"><inertial><mass value="1.3"/><origin xyz="0.03 -0.02 0.05" rpy="0.1 0.2 0.3"/>
    <inertia ixx="0.02" iyy="0.03" izz="0.02" ixy="0.001" ixz="0" iyz="0"/></inertial></link>
  <link name="arm"><inertial><mass value="0.9"/><origin xyz="0.2 0.01 0"/>
    <inertia ixx="0.01" iyy="0.02" izz="0.02" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="fore"><inertial><mass value="0.6"/><origin xyz="0.15 0 0.01"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="camera"><inertial><mass value="0.4"/><origin xyz="0 0.05 0"/>
    <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="rail" type="prismatic"><parent link="base"/><child link="carriage"/>
    <origin xyz="0.1 0.2 0.3" rpy="0.3 -0.2 0.5"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-0.5" upper="0.5" effort="100" velocity="1"/></joint>
  <joint name="shoulder" type="revolute"><parent link="carriage"/><child link="arm"/>
    <origin xyz="0 0.05 0.1" rpy="-0.4 0.1 0.2"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-2" upper="2" effort="50" velocity="2"/></joint>
  <joint name="elbow" type="revolute"><parent link="arm"/><child link="fore"/>
    <origin xyz="0.4 0 0" rpy="0 0.3 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="50" velocity="2"/></joint>
  <joint name="mount" type="fixed"><parent link="arm"/><child link="camera"/>
    <origin xyz="0.1 0.1 0" rpy="0.5 0 0"/></joint>
</robot>
"""


def kinematics_error(plant, frame, rng, samples: int = 20, compiled: bool | None = None) -> float:
    """The largest difference, over seeded configurations, between the
    kernel's (R_WE, p_WE, J, τ_g) and Drake's (``CalcPoseInWorld``,
    ``CalcJacobianSpatialVelocity``, ``CalcGravityGeneralizedForces``),
    τ_g relative to its size."""
    from pydrake.multibody.tree import JacobianWrtVariable

    from hybrid_drake.engines.chain import chain_model

    model = chain_model(plant, frame)
    assert model is not None
    context, n = plant.CreateDefaultContext(), plant.num_positions()
    world, worst = plant.world_frame(), 0.0
    for _ in range(samples):
        q = rng.uniform(-2.0, 2.0, n)
        plant.SetPositions(context, q)
        R, p, J, tau = model.kinematics(q, n, compiled)
        X = frame.CalcPoseInWorld(context)
        J_drake = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world)
        tau_drake = plant.CalcGravityGeneralizedForces(context)
        worst = max(worst, np.abs(R - X.rotation().matrix()).max(), np.abs(p - X.translation()).max(),
                    np.abs(J - J_drake).max(), np.abs(tau - tau_drake).max() / max(1.0, np.abs(tau_drake).max()))
    return worst


@pytest.mark.parametrize("core", KERNELS, indirect=True)
@pytest.mark.parametrize("arm_name", ARMS + ("jaco6", "ur3e"))
def test_the_kernels_kinematics_are_drakes(arm_name, core):
    """Pose, Jacobian and gravity torque of the end effector, with the
    tool's load, at random configurations: round-off apart."""
    from hybrid_drake.tasks.scenarios import ToolLoad

    data = Path(__file__).parent / "data"
    files = {"jaco6": (data / "jaco6" / "j2n6s300_arm.urdf", "j2n6s300_end_effector"),
             "ur3e": (data / "ur3e" / "ur3e_cylinders_collision.urdf", "ur_tool0")}
    robot = get_robot(str(files[arm_name][0]), files[arm_name][1]) if arm_name in files else arm(arm_name)
    plant = MakeArmPlant(robot, load=ToolLoad(robot.end_effector, 0.02))
    assert kinematics_error(plant, plant.GetFrameByName(robot.end_effector), np.random.default_rng(11),
                            compiled=core == "numba") < 1e-12


@pytest.mark.parametrize("core", KERNELS, indirect=True)
def test_the_kernels_kinematics_with_a_prismatic_joint_offsets_and_a_side_branch(tmp_path, core):
    """A rail (prismatic, oblique axis), two revolute joints with rotated
    frames, a welded side branch carrying mass and an offset end-effector
    frame: every kind of body the kernel walks."""
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import FixedOffsetFrame

    path = tmp_path / "slider.urdf"
    path.write_text(PRISMATIC_ARM)
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(path))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"), RigidTransform([0.0, 0.0, 0.5]))
    tip = plant.AddFrame(FixedOffsetFrame("tip", plant.GetFrameByName("fore"),
                                          RigidTransform(RollPitchYaw(0.2, -0.1, 0.4), [0.3, 0.02, -0.01])))
    plant.Finalize()
    assert kinematics_error(plant, tip, np.random.default_rng(5), compiled=core == "numba") < 1e-12


@pytest.mark.parametrize("core", KERNELS, indirect=True)
def test_an_arm_the_kernel_does_not_model_falls_back_to_drakes_kinematics(monkeypatch, core):
    """Without a tree (``chain_model`` None) the packed tick takes Drake's
    kinematics from the cache entry, and still equals the block diagram."""
    import hybrid_drake.engines.fused as fused

    monkeypatch.setattr(fused, "chain_model", lambda plant, frame: None)
    assert compare_loops(ROBOTS["panda"], "generalized", "end_effector", "stiffness", 41) < 1.0
    assert compare_loops(ROBOTS["two-link"], "stable", "world", None, 42) < 1.0


@pytest.mark.parametrize("core", KERNELS, indirect=True)
@pytest.mark.parametrize("scheme, options", [("stable", {}), ("generalized", {}), ("operational-space", {}),
                                             ("stable", {"inverse_dynamics": True})])
def test_the_fused_tick_is_one_packed_kernel_call(monkeypatch, core, scheme, options):
    """The fused controller's actuation is one call of the kernel's
    ``packed_tick`` (the law's one source: breaking it breaks τ), and the
    compiled kernel, on an arm its tree models, reads no Drake kinematics
    (the plain-Python kernel takes Drake's, faster than the tree's loops)."""
    import hybrid_drake.engines.fused_parts as fused_parts

    robot = ROBOTS["panda"]
    loop = BuildClosedLoop(scheme, selection(6), gains(robot, **options), robot=robot, time_step=1e-3,
                           engine="fused")
    controller = loop.controller_system.controller
    own = scheme != "operational-space" and not options
    assert controller._kernel_only == (own and core == "numba")
    assert (controller.chain is not None) == (core == "numba" and scheme != "operational-space")
    assert [name for name, _ in controller.input_layout][:4] == ["estimated_state", "desired_task_state",
                                                                 "desired_force", "measured_force"]
    calls, tick = [], controller.kernel.packed_tick

    def counted(*args):
        calls.append(args)
        return tick(*args)

    if controller._kernel_only:
        def refused(*args, **kwargs):
            raise AssertionError("the packed tick called Drake's kinematics")

        monkeypatch.setattr(fused_parts, "task_kinematics", refused)
    def torque():
        context = loop.diagram.CreateDefaultContext()
        loop.plant.SetPositions(loop.plant.GetMyMutableContextFromRoot(context), robot.start)
        for i in range(loop.diagram.num_input_ports()):
            port = loop.diagram.get_input_port(i)
            port.FixValue(context, np.ones(port.size()))
        return loop.controller_system.GetOutputPort("actuation").Eval(
            loop.controller_system.GetMyContextFromRoot(context))

    monkeypatch.setattr(controller.kernel, "packed_tick", counted)
    tau = torque()
    assert tau.shape == (7,) and np.all(np.isfinite(tau)) and np.linalg.norm(tau) > 0 and len(calls) == 1
    monkeypatch.setattr(controller.kernel, "packed_tick", lambda *args: 2 * tick(*args))
    assert relative(tau, torque()) > 1e-3


@pytest.mark.parametrize("variant", KERNELS)
def test_the_kernels_jacobi_svd_is_lapacks(variant, monkeypatch):
    """``jacobi_svd`` (the compiled kernel's SVD; numpy's stands for it in
    plain Python) against LAPACK's: tall, wide, square, rank-deficient and
    graded matrices, σ to round-off relative to σ_max and U Σ Vᵀ = A."""
    use_kernel(monkeypatch, variant)
    jacobi = kernel.variant(variant == "numba").jacobi_svd
    rng = np.random.default_rng(17)
    matrices = [rng.standard_normal(shape) for shape in ((6, 7), (7, 6), (3, 3), (1, 4), (2, 7))]
    matrices.append(rng.standard_normal((6, 3)) @ rng.standard_normal((3, 7)))          # rank 3
    matrices.append(rng.standard_normal((5, 7)) * np.logspace(0, -9, 7))                # graded columns
    matrices.append(np.zeros((2, 3)))
    for A in matrices:
        U, s, Vt = jacobi(A)
        expected = np.linalg.svd(A, compute_uv=False)
        scale = max(expected[0], 1e-300)
        assert np.all(np.diff(s) <= 0) and np.max(np.abs(s - expected)) < 1e-14 * max(scale, 1.0)
        assert np.max(np.abs((U * s) @ Vt - A)) < 1e-14 * max(scale, 1.0)
        retained = s > 1e-12 * scale
        assert np.allclose(U[:, retained].T @ U[:, retained], np.eye(retained.sum()), atol=1e-12)


def test_without_numba_the_kernel_is_plain_python_and_the_compiled_one_is_refused_in_one_line(monkeypatch):
    """``HYBRID_DRAKE_NUMBA=0`` keeps numba out (a fresh interpreter: the
    module decides at import); asking for the compiled kernel without it is
    one line naming the reason and the extra."""
    import os
    import subprocess
    import sys

    probe = ("from hybrid_drake.engines import kernel; "
             "print(kernel.COMPILED, kernel.NUMBA is None, kernel.packed_tick is kernel.PYTHON.packed_tick, "
             "kernel.NO_NUMBA)")
    out = subprocess.run([sys.executable, "-c", probe], env={**os.environ, "HYBRID_DRAKE_NUMBA": "0"},
                         capture_output=True, text=True, timeout=120, check=True).stdout.strip()
    assert out == "False True True numba disabled by HYBRID_DRAKE_NUMBA=0"
    from hybrid_drake.engines.fused import FusedHybridController

    monkeypatch.setattr(kernel, "NUMBA", None)
    monkeypatch.setattr(kernel, "NO_NUMBA", "No module named 'numba'")
    with pytest.raises(ValueError) as refused:
        FusedHybridController(MakeArmPlant("two-link"), "stable", np.diag([1.0, 0.0]), HybridGains(), compiled=True)
    assert str(refused.value) == ("the compiled kernel needs numba (No module named 'numba'); "
                                  "pip install '.[fast]'")


def test_the_compiled_kernels_cache_follows_every_kernel_source():
    """numba's cache keys a function on its own file only: each compiled
    function carries a hash of all three kernel files in its name, so an
    edit to ``kernel_linalg`` recompiles ``packed_tick`` too (a stale
    ``full_rank_projection`` once survived a mutation that way)."""
    import hashlib
    from pathlib import Path

    from hybrid_drake.engines import kernel

    folder = Path(kernel.__file__).parent
    stamp = hashlib.sha256(b"".join((folder / name).read_bytes() for name in
                                    ("kernel.py", "kernel_linalg.py", "kernel_kinematics.py"))).hexdigest()[:12]
    assert kernel.SOURCE_STAMP == stamp
    assert all(getattr(kernel.PYTHON, name).__qualname__.endswith(stamp) is False for name in ("packed_tick", "svd"))
    if kernel.NUMBA is None:
        pytest.skip(f"the numba kernel: {kernel.NO_NUMBA}")
    for name in ("packed_tick", "full_rank_projection", "chain_kinematics"):
        assert getattr(kernel.NUMBA, name).py_func.__qualname__ == f"{name}_{stamp}"
