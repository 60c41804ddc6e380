"""A contact task's closed loop as simulated: the loop, its reference
sources, the one logger and the true force (``build_task_simulation``).

The true force (the force the tool exerts on the surfaces, N, world) comes
by one of three routes (``truth_route``; a run's JSON names it, ``truth``):

* ``contact-results``: Drake's contact results, read every step by a
  Python system (``SurfaceContactForce``) — the validation path, and the
  route wherever neither other is exact;
* ``joint-torques`` (arms whose tool Jacobian J₆ has rank 6 at the start:
  n ≥ 6 joints moving the tool in space): from the logged generalized
  contact forces of the tool's model instance (a C++ vector port, no
  Python per step), after the run: τ_c = J₆ᵀ F with J₆ the tool's spatial
  Jacobian, so the force on the surfaces is f = −[(J₆ᵀ)⁺ τ_c]_v
  (``JointTorqueTruthLog``), exact for any contact on the tool (the arm's
  own links are filtered out of contact with the tool and the surfaces,
  ``ContactScenario.add_geometry``) where J₆ keeps rank 6 (a run through a
  singular configuration would lose the force's component along the lost
  direction there: use ``contact-results``);
* ``contact-point`` (point contact with one surface, any arm whose tool
  point moves along the surface's normal: the planar arms, the arms of
  fewer than 6 joints): from the same logged τ_c and Drake's contact point
  C, found after the run at each logged state by SceneGraph's penetration
  query and placed as the plant places it (p_WC = w_A p_WCa + w_B p_WCb,
  w_A = k_A / (k_A + k_B), the pair's point stiffnesses): one point force
  gives τ_c = J_Cᵀ f_C, so f = −(J_Cᵀ)⁺ τ_c with J_C the translational
  Jacobian of the tool's point at C (``ContactPointJacobians``): exact
  where the force lies in J_C's range — always with 3 independent
  directions, in a planar arm's plane otherwise (the surface's normal and
  the friction, along the point's velocity, both are).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Multiplexer, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from hybrid_drake.engines import check_engine
from hybrid_drake.diagrams import BuildClosedLoop, HybridGains, MakeArmPlant, check_constraint_frame, check_scheme
from hybrid_drake.blocks.stability_monitor import KinematicStabilityMonitor
from hybrid_drake.blocks.null_space import EffortRedistribution
from hybrid_drake.blocks.axes import task_axis_indices
from hybrid_drake.blocks.kinematics import inverse_kinematics, task_jacobian, task_kinematics, task_rows
from hybrid_drake.models import Robot
from hybrid_drake.blocks.pseudoinverse import SingularityPolicy
from hybrid_drake.blocks.selection import task_rotation
from hybrid_drake.tasks.scenarios import SurfaceContactForce
from hybrid_drake.blocks.sensing import seed_sensor_noise
from hybrid_drake.tasks.definitions import Task
from hybrid_drake.tasks.gains import task_gains

TRUTHS = ("auto", "contact-results")
"""``build_task_simulation``'s ``truth``: the route chosen by the arm, or
Drake's contact results every step (``truth_route``)."""

NORMAL_IN_RANGE = 1e-9
"""The contact-point route needs the surface's normal in the range of the
tool point's translational Jacobian at the start: at most this much of the
unit normal may lie outside it (``contact_point_exact``)."""


def truth_route(truth: str, spatial_rank: int, contact_point: bool = False) -> str:
    """``truth`` auto: ``joint-torques`` where the tool's spatial Jacobian
    J₆ has rank 6 (``spatial_rank``, at the task's start: an arm of ≥ 6
    joints that moves the tool in space), else ``contact-point`` where that
    route is exact (``contact_point``: ``contact_point_exact``), else
    ``contact-results`` (module doc); ``contact-results`` for
    ``contact-results``; ValueError (one line) for another ``truth``."""
    if truth not in TRUTHS:
        raise ValueError(f"unknown truth {truth!r}; choose {' or '.join(TRUTHS)}")
    if truth != "auto":
        return "contact-results"
    return "joint-torques" if spatial_rank == 6 else "contact-point" if contact_point else "contact-results"


def spatial_rank(task: Task) -> int:
    """The rank of the tool frame's spatial Jacobian J₆ at the task's start
    (rank threshold 1e-9 σ_max)."""
    return _rank(_tool_jacobian(task))


def contact_point_exact(task: Task) -> bool:
    """Whether the ``contact-point`` route is exact for ``task``: point
    contact, one surface (one contact point on the tool sphere), and the
    surface's normal in the range of the tool point's translational
    Jacobian at the start (to NORMAL_IN_RANGE), so that the normal force
    and the friction (along the point's velocity, always in that range)
    are both determined by τ_c."""
    scenario = task.scenario
    if scenario.contact.model != "point" or len(scenario.surfaces) != 1:
        return False
    Jv = _tool_jacobian(task)[3:]
    rank = _rank(Jv)
    if rank == 0:
        return False
    U = np.linalg.svd(Jv)[0][:, :rank]
    normal = np.asarray(scenario.surfaces[0].normal, dtype=float)
    return bool(np.linalg.norm(normal - U @ (U.T @ normal)) <= NORMAL_IN_RANGE)


def _tool_jacobian(task: Task) -> np.ndarray:
    from pydrake.multibody.tree import JacobianWrtVariable

    plant = MakeArmPlant(task.arm)
    context, world = plant.CreateDefaultContext(), plant.world_frame()
    plant.SetPositions(context, task.q0)
    return plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, plant.GetFrameByName(task.scenario.tool.frame),
                                             np.zeros(3), world, world)


def _rank(J: np.ndarray) -> int:
    s = np.linalg.svd(J, compute_uv=False)
    return int(np.sum(s > 1e-9 * s[0])) if s.size and s[0] > 0 else 0


PSEUDOINVERSE_RCOND = 1e-12
"""(Jᵀ)⁺'s cut-off, relative to its largest singular value."""


def forces_from_joint_torques(jacobians: np.ndarray, torques: np.ndarray) -> np.ndarray:
    """f = −[(Jᵀ)⁺ τ_c] of each sample, the last three rows (the force;
    J₆'s are [ω; v]): ``jacobians`` (samples × rows × n) and ``torques``
    (samples × n) to forces (samples × 3), one batched pseudoinverse."""
    inverse = np.linalg.pinv(np.transpose(jacobians, (0, 2, 1)), rcond=PSEUDOINVERSE_RCOND)
    return -np.einsum("kij,kj->ki", inverse, torques)[:, -3:]


class ToolFrameJacobians:
    """The ``joint-torques`` route's J₆: the tool frame's spatial Jacobian
    ([ω; v], world) at positions q, on the arm's own plant (module doc)."""

    def __init__(self, robot: Robot, tool_frame: str):
        self.plant = MakeArmPlant(robot)
        self.context, self.frame = self.plant.CreateDefaultContext(), self.plant.GetFrameByName(tool_frame)
        self.num_positions = self.plant.num_positions()

    def __call__(self, q: np.ndarray, time: float) -> np.ndarray:
        from pydrake.multibody.tree import JacobianWrtVariable

        self.plant.SetPositions(self.context, q[:self.num_positions])
        world = self.plant.world_frame()
        return self.plant.CalcJacobianSpatialVelocity(self.context, JacobianWrtVariable.kV, self.frame, np.zeros(3),
                                                      world, world)


class ContactPointJacobians:
    """The ``contact-point`` route's J_C: the translational Jacobian (world)
    of the tool's point at Drake's contact point C, at positions q, on the
    loop's own plant and SceneGraph in a context of the world as built
    (module doc): C from the penetration query, p_WC = w_A p_WCa +
    w_B p_WCb with w_A = k_A / (k_A + k_B) (½ each where both are 0), the
    columns of the tool's model instance (τ_c's)."""

    def __init__(self, loop):
        from pydrake.multibody.tree import JacobianWrtVariable

        self.kV = JacobianWrtVariable.kV
        self.plant, scene_graph, diagram = loop.plant, loop.scene_graph, loop.diagram
        self._root = diagram.CreateDefaultContext()
        self.context = diagram.GetMutableSubsystemContext(self.plant, self._root)
        self._query, self._query_context = scene_graph.get_query_output_port(), diagram.GetSubsystemContext(
            scene_graph, self._root)
        self.tools, self.surfaces = frozenset(loop.extras["tool_ids"]), frozenset(loop.extras["surface_ids"].values())
        inspector = scene_graph.model_inspector()
        self.stiffness = {g: inspector.GetProximityProperties(g).GetPropertyOrDefault(
            "material", "point_contact_stiffness", 0.0) for g in self.tools | self.surfaces}
        self.body = loop.extras["tool_body"]
        nv = self.plant.num_velocities()
        self.columns = self.plant.GetVelocitiesFromArray(self.body.model_instance(), np.arange(nv, dtype=float)
                                                         ).astype(int)
        self.num_positions = self.plant.num_positions()

    def contact_point(self, q: np.ndarray, time: float) -> np.ndarray:
        """p_WC (m, world) of the one tool–surface point pair at q;
        RuntimeError (one line) where there is not exactly one."""
        self.plant.SetPositions(self.context, q[:self.num_positions])
        pairs = [pair for pair in self._query.Eval(self._query_context).ComputePointPairPenetration()
                 if (pair.id_A in self.tools and pair.id_B in self.surfaces)
                 or (pair.id_B in self.tools and pair.id_A in self.surfaces)]
        if len(pairs) != 1:
            raise RuntimeError(f"the contact-point truth found {len(pairs)} tool contacts at t = {time:.4f} s where "
                               "the joints felt one; run with --truth contact-results")
        pair = pairs[0]
        k_A, k_B = self.stiffness[pair.id_A], self.stiffness[pair.id_B]
        w_A = 0.5 if k_A + k_B == 0 else k_A / (k_A + k_B)
        return w_A * pair.p_WCa + (1.0 - w_A) * pair.p_WCb

    def __call__(self, q: np.ndarray, time: float) -> np.ndarray:
        p_WC = self.contact_point(q, time)
        p_BC = self.plant.EvalBodyPoseInWorld(self.context, self.body).inverse() @ p_WC
        world = self.plant.world_frame()
        J = self.plant.CalcJacobianTranslationalVelocity(self.context, self.kV, self.body.body_frame(), p_BC,
                                                          world, world)
        return J[:, self.columns]


# Divergence bounds: beyond these a run counts as diverged.
MAX_JOINT_SPEED = 50.0          # rad/s
MONITOR_PERIOD = 0.02           # s: how often the kinematic stability margins are logged
MAX_FORCE_FACTOR = 20.0         # times f_d (or 200 N, whichever is larger)


@dataclass
class TaskSimulation:
    """Handles to a task's simulation diagram (``build_task_simulation``)."""

    task: Task
    scheme: str
    diagram: object
    closed_loop: object
    simulator: Simulator
    loggers: dict
    meshcat: object = None
    true_force: object = None       # the SurfaceContactForce system (N, world, on the surfaces), or None
    truth: str = "contact-results"  # the true force's route (``truth_route``)

    @property
    def sensing(self) -> str:
        """The force sensor's route: ``tick`` (joint-torque sensing inside
        the fused engine's tick, ``hybrid_drake.engines.tick_sensing``) or
        ``systems`` (the sensor's Drake systems)."""
        return self.closed_loop.extras.get("sensing", "systems")

    @property
    def loop_context(self):
        return self.closed_loop.diagram.GetMyMutableContextFromRoot(self.simulator.get_mutable_context())

    def true_contact_force(self) -> np.ndarray:
        """The force (N, world) the tool exerts on the surfaces now, by the
        run's route (``truth``)."""
        if self.truth in ("joint-torques", "contact-point"):
            loop = self.closed_loop
            q = loop.plant.GetPositions(loop.plant.GetMyContextFromRoot(self.simulator.get_context()))
            tau_c = loop.diagram.GetOutputPort("generalized_contact_forces").Eval(self.loop_context)
            if not np.any(tau_c):
                return np.zeros(3)
            jacobians = self.loggers["true_force"].jacobians
            return forces_from_joint_torques(jacobians(q, self.simulator.get_context().get_time())[None],
                                             tau_c[None])[0]
        context = self.true_force.GetMyContextFromRoot(self.simulator.get_context())
        return self.true_force.get_output_port().Eval(context)


def _reference_trajectories(task: Task, joint_reference: bool, step: float = 0.005):
    """(x_d, θ_d or None, f_d) trajectories.  θ_d (Zhang–Paul's reference,
    the joint-error z_θ's) is inverse kinematics of x_d, θ̇_d = J⁺ẋ_d."""
    times = np.arange(0.0, task.duration + 2 * step, step)
    x = np.array([task.desired_position(t)[0] for t in times])
    xdot = np.array([task.desired_position(t)[1] for t in times])
    f = np.array([task.desired_force(t) for t in times])
    force = PiecewisePolynomial.FirstOrderHold(times, f.T)
    position = PiecewisePolynomial.CubicHermite(times, x.T, xdot.T)
    if not joint_reference:
        return position, None, force
    from hybrid_drake.blocks.mappings import pseudoinverse

    arm, plant = task.arm, MakeArmPlant(task.arm)
    q = inverse_kinematics(plant, x, task.q0, arm.end_effector, arm.task_axes, strict=False)   # beyond reach: nearest
    qdot = [pseudoinverse(task_jacobian(plant, qi, arm.end_effector, arm.task_axes)) @ vi for qi, vi in zip(q, xdot)]
    return position, PiecewisePolynomial.CubicHermite(times, q.T, np.array(qdot).T), force


Z_THETA_SOURCES = ("posture", "joint-error", "damping", "none")
Z_TAU_SOURCES = ("none", "effort")


def loop_options(task: Task, z_theta: str = "posture") -> dict:
    """BuildClosedLoop's null-space options for a task: the posture toward
    the start (``posture``), Section 5.3.1's z_θ = θ_e (``joint-error``,
    α = 1), the self-motion damped only (``damping``), or z_θ = 0
    (``none``); only the generalized scheme uses them."""
    if z_theta not in Z_THETA_SOURCES:
        raise ValueError(f"unknown z_theta source {z_theta!r}; choose one of {', '.join(Z_THETA_SOURCES)}")
    return {"posture": task.q0 if z_theta == "posture" else None,
            "joint_error_gain": 1.0 if z_theta == "joint-error" else None,
            "self_motion_damping": z_theta == "damping"}


def tool_frame_selection(task: Task) -> np.ndarray:
    """S_E = Rᵀ S R: the task's selection in the tool frame's axes at the
    start (R = ``task_rotation`` of R_WE(q0)), for a constraint frame that
    moves with the tool from there (``constraint_frame="end_effector"``)."""
    plant = MakeArmPlant(task.arm)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, task.q0)
    R_WE = plant.GetFrameByName(task.arm.end_effector).CalcPoseInWorld(context).rotation().matrix()
    R = task_rotation(task.arm.task_axes, R_WE)
    return R.T @ task.selection @ R


LOGGED = ("state", "measured_force", "contact_force", "actuation", "applied_actuation")


def _add_loop_logger(builder: DiagramBuilder, loop, truth, period: float, arm: Robot, tool_frame: str,
                     route: str = "joint-torques") -> dict:
    """One ``VectorLogSink`` every ``period`` s (every step: the overshoot
    and the contact episodes are read from 1 ms samples) of a C++
    ``Multiplexer`` of the loop's ``LOGGED`` outputs and the true force
    (``truth``'s output), or without ``truth`` the tool's generalized
    contact forces; returns each signal's log by name (``LogRows``), with
    ``task_state`` computed from the logged state after the run
    (``TaskStateLog``: the same kinematics as the controller's output,
    without a Python output calculation per step) and so, without
    ``truth``, ``true_force`` (``JointTorqueTruthLog``, by ``route``)."""
    ports = [(name, loop.diagram.GetOutputPort(name)) for name in LOGGED if loop.diagram.HasOutputPort(name)]
    tick = loop.extras.get("sensing") == "tick"
    if truth is not None:
        ports.append(("true_force", truth.get_output_port()))
    if truth is None or tick:
        ports.append(("contact_torques", loop.diagram.GetOutputPort("generalized_contact_forces")))
    signals = builder.AddSystem(Multiplexer([port.size() for _, port in ports]))
    signals.set_name("logged_signals")
    for i, (_, port) in enumerate(ports):
        builder.Connect(port, signals.get_input_port(i))
    logger = LogVectorOutput(signals.get_output_port(), builder, period)
    offsets = np.cumsum([0] + [port.size() for _, port in ports])
    loggers = {name: LogRows(logger, slice(start, end)) for (name, _), start, end in zip(ports, offsets, offsets[1:])}
    loggers["task_state"] = TaskStateLog(loggers["state"], loop.controller.task_axes, arm)
    if truth is None:
        jacobians = ContactPointJacobians(loop) if route == "contact-point" else ToolFrameJacobians(arm, tool_frame)
        loggers["true_force"] = JointTorqueTruthLog(loggers["state"], loggers["contact_torques"], jacobians)
    if tick and not loop.controller_system.sensing.wrist:     # the unfiltered estimate, formed a step later
        loggers["contact_force"] = JointTorqueEstimateLog(loggers["state"], loggers["contact_torques"],
                                                          loop.controller.task_axes, arm)
    return loggers


class LogRows:
    """Rows of a ``VectorLogSink``'s log, read as a logger of their own:
    ``FindLog(context)`` gives ``sample_times()`` and ``data()`` (rows x
    samples)."""

    def __init__(self, logger, rows: slice):
        self.logger, self.rows = logger, rows

    def FindLog(self, context) -> "_Log":
        log = self.logger.FindLog(context)
        return _Log(log.sample_times(), log.data()[self.rows])


class TaskStateLog:
    """[x; ẋ] (the controller's ``task_state``: ``task_kinematics`` of the
    arm's end effector) at each sample of a logged state, computed when
    read."""

    def __init__(self, state_log: LogRows, task_axes, robot: Robot):
        self.state_log, self.robot = state_log, robot
        self.rows, self.task_size = task_rows(task_axis_indices(task_axes)), len(task_axes)

    def FindLog(self, context) -> "_Log":
        log = self.state_log.FindLog(context)
        plant = MakeArmPlant(self.robot)
        plant_context, frame = plant.CreateDefaultContext(), plant.GetFrameByName(self.robot.end_effector)
        n = plant.num_velocities()
        data = np.zeros((2 * self.task_size, log.sample_times().size))
        for i, state in enumerate(log.data().T):
            data[:, i] = task_kinematics(plant, plant_context, frame, self.rows, state, n)[0]
        return _Log(log.sample_times(), data)


class JointTorqueTruthLog:
    """The true force (N, world, on the surfaces) at each sample of the
    logged state and generalized contact forces, computed when read:
    f = −[(Jᵀ)⁺ τ_c] with J = ``jacobians(q, t)`` (``ToolFrameJacobians``
    for the ``joint-torques`` route, ``ContactPointJacobians`` for
    ``contact-point``), zero where τ_c is; read once per log length."""

    def __init__(self, state_log: LogRows, torque_log: LogRows, jacobians):
        self.state_log, self.torque_log, self.jacobians = state_log, torque_log, jacobians
        self._read = (None, None)

    def FindLog(self, context) -> "_Log":
        states, torques = self.state_log.FindLog(context), self.torque_log.FindLog(context)
        times = states.sample_times()
        key = (times.size, float(times[-1]) if times.size else None)
        if self._read[0] == key:
            return self._read[1]
        data = np.zeros((3, times.size))
        pressed = np.flatnonzero(np.any(torques.data() != 0, axis=0))
        if pressed.size:
            jacobians = np.array([self.jacobians(states.data()[:, i], times[i]) for i in pressed])
            data[:, pressed] = forces_from_joint_torques(jacobians, torques.data()[:, pressed].T).T
        self._read = (key, _Log(times, data))
        return self._read[1]


class JointTorqueEstimateLog:
    """Joint-torque sensing's estimate f = −(J(q)ᵀ)⁺ τ_c (the task rows,
    the ``JointTorqueForceEstimator``'s ``contact_force``, before the
    filter) at each sample of the logged state and generalized contact
    forces, computed when read with Drake's task Jacobian: the log of a
    loop whose fused tick senses itself (its ``contact_force`` output
    would cost a Python calculation per step)."""

    def __init__(self, state_log: LogRows, torque_log: LogRows, task_axes, robot: Robot):
        self.state_log, self.torque_log, self.task_axes, self.robot = state_log, torque_log, task_axes, robot

    def FindLog(self, context) -> "_Log":
        from hybrid_drake.blocks.sensing import joint_torque_wrench

        states, torques = self.state_log.FindLog(context), self.torque_log.FindLog(context)
        plant = MakeArmPlant(self.robot)
        n = plant.num_positions()
        data = np.zeros((len(self.task_axes), states.sample_times().size))
        for i, (state, tau_c) in enumerate(zip(states.data().T, torques.data().T)):
            J = task_jacobian(plant, state[:n], self.robot.end_effector, self.task_axes)
            data[:, i] = -joint_torque_wrench(J, tau_c)
        return _Log(states.sample_times(), data)


class MarginLog:
    """The ``KinematicStabilityMonitor``'s output — the margins of
    Conditions I and II — every ``period`` s of a logged state, computed
    when read: J (and a tool-fixed frame's S_W) from the controller's own
    ``jacobian`` (``selection``) outputs at each sampled state, in a context
    of the controller alone, then the monitor's ``margins`` (the numbers
    the monitor block outputs at those states, without a Python calculation
    in the 1 kHz loop)."""

    def __init__(self, state_log: LogRows, monitor, controller_system, period: float):
        self.state_log, self.monitor, self.controller, self.period = state_log, monitor, controller_system, period

    def FindLog(self, context) -> "_Log":
        log = self.state_log.FindLog(context)
        times = log.sample_times()
        k = np.round(times / self.period)
        on_grid = np.flatnonzero(np.abs(times - k * self.period) <= 1e-9)
        keep = on_grid[np.unique(k[on_grid], return_index=True)[1]]      # the first sample at each multiple
        system = self.controller
        own = system.CreateDefaultContext()
        state_port = system.GetInputPort("estimated_state")
        moving = system.HasOutputPort("selection")
        m, n = self.monitor.task_size, self.monitor.num_joints
        jacobians, selections = [], []
        for state in log.data()[:, keep].T:
            state_port.FixValue(own, state)
            jacobians.append(system.GetOutputPort("jacobian").Eval(own).reshape(m, n))
            selections.append(system.GetOutputPort("selection").Eval(own).reshape(m, m) if moving
                              else self.monitor.selection)
        margins = self.monitor.margins(jacobians, selections) if keep.size else np.zeros((0, 3))
        return _Log(times[keep], margins.T)


@dataclass
class _Log:
    times: np.ndarray
    values: np.ndarray

    def sample_times(self) -> np.ndarray:
        return self.times

    def data(self) -> np.ndarray:
        return self.values


def build_task_simulation(task: Task, scheme: str, gains: HybridGains | None = None, time_step: float = 1e-3,
                          meshcat=None, policy: SingularityPolicy | None = None,
                          z_theta: str = "posture", z_tau: str = "none",
                          constraint_frame: str = "world", engine: str = "fused",
                          truth: str = "auto") -> TaskSimulation:
    """The task's closed loop (discrete plant, controller and sensor at
    1/time_step Hz, one discrete update per period: the loop that
    ``stability --time-step`` linearizes) with its reference sources and
    loggers.  z_theta: the generalized scheme's null-space objective
    (``loop_options``); z_tau: its null-space torque, none or ``effort``
    (``EffortRedistribution``: the task's torques redistributed by the
    joints' effort limits).  constraint_frame: ``world`` (the task's S) or
    ``end_effector`` (``tool_frame_selection``: S turns with the tool).
    engine: the controller's engine, ``fused`` (one system per tick: the
    same law as the block diagram, tested equal in tests/test_engines.py)
    or ``blocks`` (the figure's diagram, the one the analyses linearize).
    truth: the true force's route (``truth_route``: ``auto``, or
    ``contact-results`` to read Drake's contact results every step)."""
    check_scheme(scheme)
    check_engine(engine)
    truth_route(truth, 0)                                 # a bad truth refused before anything is built
    if z_tau not in Z_TAU_SOURCES:
        raise ValueError(f"unknown z_tau source {z_tau!r}; choose one of {', '.join(Z_TAU_SOURCES)}")
    if not (math.isfinite(time_step) and time_step > 0):
        raise ValueError(f"time step must be > 0 s, got {time_step}")
    options = loop_options(task, z_theta)
    gains = gains or task_gains(task.arm)
    moving = check_constraint_frame(constraint_frame) == "end_effector"
    loop = BuildClosedLoop(scheme, tool_frame_selection(task) if moving else task.selection, gains, robot=task.arm,
                           time_step=time_step, environment=task.scenario, meshcat=meshcat, policy=policy,
                           constraint_frame=constraint_frame, engine=engine, **options)
    builder = DiagramBuilder()
    builder.AddSystem(loop.diagram)
    joint_input = loop.diagram.HasInputPort("desired_joint_state")
    position, joints, force = _reference_trajectories(task, joint_input)
    for name, trajectory in (("desired_task_state", position), ("desired_joint_state", joints)):
        if loop.diagram.HasInputPort(name):
            reference = builder.AddSystem(TrajectorySource(trajectory, output_derivative_order=1))
            reference.set_name("reference" if name == loop.controller.position_reference else "joint_reference")
            builder.Connect(reference.get_output_port(), loop.diagram.GetInputPort(name))
    desired_force = builder.AddSystem(TrajectorySource(force))
    desired_force.set_name("desired_force")
    builder.Connect(desired_force.get_output_port(), loop.diagram.GetInputPort("desired_force"))
    if z_tau == "effort" and loop.diagram.HasInputPort("z_tau"):
        arm = task.arm
        source = builder.AddSystem(EffortRedistribution(MakeArmPlant(arm), arm.end_effector, arm.task_axes, gains.kv))
        source.set_name("effort_redistribution")
        builder.Connect(loop.diagram.GetOutputPort("state"), source.GetInputPort("estimated_state"))
        builder.Connect(desired_force.get_output_port(), source.GetInputPort("desired_force"))
        builder.Connect(source.get_output_port(), loop.diagram.GetInputPort("z_tau"))
    for name in loop.controller.null_space_inputs:          # z_θ from the loop's objective (or 0); z_τ = 0
        if loop.diagram.HasInputPort(name) and not (name == "z_tau" and z_tau == "effort"):
            port = loop.diagram.GetInputPort(name)
            builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(port.size()))).get_output_port(), port)
    # The truth for the figures of merit: the force on the surfaces, beside
    # (never instead of) what the controller measured — from Drake's contact
    # results every step, or from the logged τ_c after the run (``truth_route``).
    rank = spatial_rank(task) if truth == "auto" else 0
    route = truth_route(truth, rank, truth == "auto" and rank < 6 and contact_point_exact(task))
    truth = None
    if route == "contact-results":
        truth = builder.AddSystem(SurfaceContactForce(loop.extras["tool_ids"], loop.extras["surface_ids"].values()))
        truth.set_name("true_contact_force")
        builder.Connect(loop.diagram.GetOutputPort("contact_results"), truth.get_input_port())
    loggers = _add_loop_logger(builder, loop, truth, time_step, task.arm, task.scenario.tool.frame, route)
    # Conditions I and II along the run, every MONITOR_PERIOD s: the monitor
    # block's output at the logged state, computed when read.
    gain = options["joint_error_gain"] if loop.controller.null_space_inputs else None
    monitor = KinematicStabilityMonitor(loop.controller,
                                        None if gain is None else gain * np.eye(loop.controller.num_joints))
    loggers["kinematic_margins"] = MarginLog(loggers["state"], monitor, loop.controller_system,
                                             max(MONITOR_PERIOD, time_step))
    diagram = builder.Build()
    diagram.set_name(f"{task.name}_{scheme}")
    simulator = Simulator(diagram)
    seed_sensor_noise(diagram, simulator.get_mutable_context(), task.scenario.sensor.seed)
    simulation = TaskSimulation(task, scheme, diagram, loop, simulator, loggers, meshcat, truth, route)
    loop.plant.SetPositions(loop.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), task.q0)
    return simulation
