"""The paper's block diagrams (Figures 1–4) as Drake diagrams.

One call, ``MakeHybridController``, builds the controller of any scheme for any
arm, wired from the scheme's row of ``hybrid_drake.schemes.SCHEMES`` (or, with
``engine="fused"``, the same law in one system, ``hybrid_drake.engines.fused``);
``AddHybridController`` wires it to a ``MultibodyPlant`` in a builder and
``BuildClosedLoop`` makes the whole closed loop with its references exported.
Subsystems are named after the figures' blocks:

* ``craig-raibert`` (Figure 1): position_error → S → J_inverse →
  position_control_law; force_error → S_perp → force_control_law →
  J_transpose; torque_sum.
* ``zhang-paul`` (Figure 2): joint_error (θ_d − θ) → J_inverse_S_J (Eq. 8) →
  position_control_law; the force path of Figure 1.
* ``generalized`` (Figure 3): position_error → SJ_pseudoinverse (Eq. 33), plus
  position_null_space [I − J⁺J] z_θ (Eq. 35) → position_control_law;
  force_error → force_control_law → S_perp_J_transpose (Eq. 34), plus
  torque_null_space [I − J⁺J] z_τ (Eq. 36) at the torque sum.
* ``stable`` (Figure 4): Figure 1 with S → J⁻¹ replaced by SJ_pseudoinverse.
* ``operational-space`` (no figure; Khatib 1987): position_error and the
  force path of Figure 4 (S_perp → force_control_law) into
  operational_space_law, τ = Jᵀ(Λ S (K x_e + D ẋ_e) + S⊥ w) + N_dᵀ τ_posture
  (``hybrid_drake.blocks.operational_space``; options in
  ``HybridGains.operational_space``).

Beyond the figures, every scheme adds gravity_compensation (Drake's
``InverseDynamics`` in gravity-compensation mode) at the torque sum wherever
gravity acts on the joints; task rows with orientation ([ω; v], any subset)
make position_error a ``PoseErrorJunction`` fed by the kinematics'
orientation; a tool-fixed constraint frame adds the block that turns S.

Every scheme shares forward_kinematics (x, ẋ, J from the estimated state),
the force path's force_error junction and torque_sum.  Signals are stacked as
Drake stacks states: the position path carries [error; error rate], the force
path [f_d; f_e; −ẋ] (see ``ForceErrorJunction``).  The force law works in
the force-controlled task directions, before the force mapping (see
``hybrid_drake.blocks.control_laws``), so (S⊥J)ᵀ = JᵀS⊥ is the last thing the force
path does and its torque stays in that range.  The linear blocks (junctions,
S, S⊥, the PD law, the torque sum) are Drake C++ primitives behind named
ports; the blocks that need J are Python ``LeafSystem`` blocks.

Discrete loops (``time_step`` > 0) are built so that one periodic discrete
update of the whole diagram is one control period: the plant without sampled
output ports, every controller and sensor state a periodic *discrete* update
at the plant's period.  ``EvalUniquePeriodicDiscreteUpdate`` of that diagram
is exactly the step the simulator takes, which is what
``hybrid_drake.analysis.linearization`` linearizes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.primitives import Adder, MatrixGain

from hybrid_drake.blocks.control_laws import (ForceControlLaw, PositionControlLaw,
                                              gain_matrix)
from hybrid_drake.blocks.junctions import ErrorJunction, ForceErrorJunction, PoseErrorJunction
from hybrid_drake.blocks.kinematics import TaskKinematics, rotational_rows
from hybrid_drake.blocks.mappings import JacobianMapping, mapping_damping
from hybrid_drake.models import (ROBOTS as ROBOT_NAMES, Robot, get_robot, gravity_acts_on, joint_damping,  # noqa: F401
                                 load_arm, note_arm_collisions)
from hybrid_drake.blocks.null_space import JointErrorObjective, PostureObjective, SelfMotionDamping
from hybrid_drake.blocks.operational_space import OperationalSpaceControlLaw, OperationalSpaceOptions, inertia_damping
from hybrid_drake.blocks.pseudoinverse import DEFAULT_POLICY, SingularityPolicy, as_policy
from hybrid_drake.blocks.selection import (SelectionProjection, ToolFrameSelection, complement, task_rotation,
                                           validate_projection)
from hybrid_drake.engines import check_engine
from hybrid_drake.gains import CASE2_KP, CASE2_KV, HybridGains  # noqa: F401  (their home: hybrid_drake.gains)
from hybrid_drake.schemes import (CONSTRAINT_FRAMES, LAW_THEN_MAPPING, SCHEMES, Scheme,  # noqa: F401
                                  check_constraint_frame, check_scheme)

# An & Hollerbach's Case 2 (paper Appendix B): its selection; its gains are hybrid_drake.gains'.
CASE2_SELECTION = np.diag([0.0, 1.0])


@dataclass
class HybridController:
    """Handles to a controller diagram built by ``MakeHybridController``."""

    diagram: Diagram
    scheme: str
    selection: np.ndarray
    num_joints: int
    task_size: int
    blocks: dict = field(default_factory=dict)
    policy: SingularityPolicy = DEFAULT_POLICY
    constraint_frame: str = "world"
    task_axes: tuple = ("x", "y")
    joint_metric: np.ndarray | None = None     # W of every inverse (n x n; None: Euclidean), as the blocks use it
    engine: str = "blocks"

    @property
    def force_law(self):
        """The ``ForceControlLaw`` whose gains, E⊥ and modes the controller
        runs (the block, or the one the fused engine evaluates)."""
        return self.blocks["force_control_law"] if self.engine == "blocks" else self.diagram.force_law

    @property
    def forward_kinematics(self):
        """The forward-kinematics block (x, ẋ, J from the estimated state):
        the blocks engine's; the fused engine has none (its kinematics are
        inside its one tick), so what reads the block — the linearizer —
        needs the blocks engine."""
        if self.engine != "blocks":
            raise ValueError(f"the {self.engine} engine has no forward_kinematics block; build the blocks engine")
        return self.blocks["forward_kinematics"]

    def get_input_port_estimated_state(self):
        """[θ; θ̇], the arm's state."""
        return self.diagram.GetInputPort("estimated_state")

    def get_input_port_position_reference(self):
        """``desired_task_state`` [x_d; ẋ_d], or ``desired_joint_state`` for a joint reference."""
        return self.diagram.GetInputPort(self.position_reference)

    def get_input_port_desired_force(self):
        return self.diagram.GetInputPort("desired_force")

    def get_input_port_measured_force(self):
        return self.diagram.GetInputPort("measured_force")

    def get_output_port_actuation(self):
        """τ, the joint torques the controller commands."""
        return self.diagram.GetOutputPort("actuation")

    def get_output_port_task_state(self):
        """[x; ẋ] of the tool in the task rows."""
        return self.diagram.GetOutputPort("task_state")

    @property
    def operational_space_law(self):
        """The system whose ``mass_matrix``, ``options`` and
        ``inertia_policy`` are the operational-space law's (the block, or
        the fused engine itself)."""
        return self.blocks["operational_space_law"] if self.engine == "blocks" else self.diagram.operational_space_law

    @property
    def moving_frame(self) -> bool:
        """Whether S moves with the tool (``selection`` is then S_E)."""
        return self.constraint_frame == "end_effector"

    def world_selection(self, orientation=None) -> np.ndarray:
        """S in world axes: ``selection``, or R S_E Rᵀ at the tool
        orientation R_WE (3 x 3 or row-major 9) for a tool-fixed frame."""
        if not self.moving_frame:
            return self.selection
        R = task_rotation(self.task_axes, np.asarray(orientation, dtype=float))
        return R @ self.selection @ R.T

    @property
    def row(self) -> Scheme:
        """The scheme's row of ``hybrid_drake.schemes.SCHEMES``."""
        return SCHEMES[self.scheme]

    @property
    def position_reference(self) -> str:
        """``desired_joint_state`` for a joint reference (Zhang–Paul), else ``desired_task_state``."""
        return self.row.position_reference

    @property
    def position_mapping(self) -> str:
        return self.row.position_mapping

    @property
    def null_space_inputs(self) -> tuple[str, ...]:
        return self.row.null_space_inputs

    def singularity_damping(self, J, S=None, q=None) -> float:
        """λ of the damped least squares the controller applies at the task
        Jacobian J (S: S in world axes, default ``selection``; q: joint
        angles, for the operational-space Λ's M(q)); 0 where the paper's
        undamped law runs.  In ``damping_units``."""
        if self.row.operational_space:
            law = self.operational_space_law
            if not law.options.inertial_decoupling:
                return 0.0
            return inertia_damping(J, law.mass_matrix(np.asarray(q, dtype=float)), law.inertia_policy)
        return mapping_damping(self.position_mapping, J, self.selection if S is None else S, self.policy,
                               self.joint_metric)

    @property
    def damping_units(self) -> str:
        """The units of ``singularity_damping`` (``damping_units``)."""
        return damping_units(self.scheme, self.task_axes)


def damping_units(scheme: str, task_axes: Sequence) -> str:
    """The units of the λ a scheme's damped inverse applies: those of the
    singular values it damps — J's (m/rad; with rotational rows 1 rad counts
    as 1 m, ``hybrid_drake.blocks.pseudoinverse``), or J M^{-1/2}'s for the
    operational-space Λ (1/√kg)."""
    if SCHEMES[scheme].operational_space:
        return "1/√kg"
    return "m/rad, 1 rad counted as 1 m" if rotational_rows(task_axes) else "m/rad"


def MakeHybridController(plant: MultibodyPlant, scheme: str, selection,
                         gains: HybridGains | None = None, *,
                         end_effector_frame: str = "end_effector",
                         task_axes: Sequence = ("x", "y"),
                         time_step: float = 0.0,
                         policy: SingularityPolicy | None = None,
                         gravity_compensation: bool | None = None,
                         posture: Sequence[float] | None = None,
                         constraint_frame: str = "world", engine: str = "blocks",
                         sensing=None) -> HybridController:
    """Builds the controller diagram of ``scheme`` for ``plant`` (the arm alone,
    finalized; the controller keeps its own model of it).

    Input ports: ``estimated_state`` [θ; θ̇]; ``desired_task_state`` [x_d; ẋ_d]
    (``desired_joint_state`` [θ_d; θ̇_d] for zhang-paul); ``desired_force`` f_d
    and ``measured_force`` f (task axes, force on the environment);
    ``z_theta`` (2n, [z_θ; ż_θ]) and ``z_tau`` (n) for generalized.  Output
    ports: ``actuation`` τ, ``task_state`` [x; ẋ] and ``jacobian`` J (for
    observers such as ``KinematicStabilityMonitor``).

    Args:
        selection: S (m x m orthogonal projection) of the position-controlled
            directions; S⊥ = I − S are force controlled.
        time_step: 0 for a continuous controller (for linearization), or the
            period of the force law's discrete integrator and modes.
        policy: how every mapping inverts J near singularities
            (``hybrid_drake.blocks.pseudoinverse``; default ``DEFAULT_POLICY``).
        gravity_compensation: add τ_g(θ) from Drake's ``InverseDynamics``
            (gravity-compensation mode, C++) at the torque sum, as the robots'
            own firmware does; the paper's figures omit it.  None (default):
            only where gravity acts on the arm's joints (not for the planar
            arms, whose joints are parallel to gravity) or the file declares
            joint damping.  With it comes the damping the file declares,
            cancelled (the paper's dynamics term, Eq. 36's h(θ, θ̇)):
            ``damping_compensation`` τ = D θ̇, a C++ ``MatrixGain`` on the
            state (``hybrid_drake.models.joint_damping``; inverse dynamics
            holds it already).
        posture: θ_ref of the operational-space scheme's null-space posture
            unless its options set one (the other schemes ignore it).
        constraint_frame: ``world`` (S constant, in world axes) or
            ``end_effector``: ``selection`` is S_E in the tool frame's axes
            and a ``tool_frame_selection`` block (``ToolFrameSelection``)
            feeds S_W = R S_E Rᵀ (R from R_WE) to the ``selection`` input of
            every block that uses S (S and S_perp, the mappings with S or
            S⊥, the operational-space law) and R to the force law's
            ``constraint_rotation``; the diagram then also outputs
            ``selection`` S_W.
        engine: ``blocks`` (the figure's block diagram, which the analysis
            linearizes) or ``fused`` (``hybrid_drake.engines.fused``: the
            same law in one float system, for simulation; its handle's
            ``diagram`` is that system, ``blocks`` is empty).
    """
    check_scheme(scheme)
    gains = gains or HybridGains()
    policy = as_policy(policy)
    n = plant.num_velocities()
    m = len(task_axes)
    S = validate_projection(selection, m)
    S_perp = complement(S)
    moving = check_constraint_frame(constraint_frame) == "end_effector"
    if sensing is not None and check_engine(engine) != "fused":
        raise ValueError("sensing inside the tick is the fused engine's; the blocks engine wires the sensor's systems")
    if check_engine(engine) == "fused":
        from hybrid_drake.engines.fused import FusedController

        fused = FusedController(plant, scheme, S, gains, end_effector_frame=end_effector_frame,
                                task_axes=task_axes, time_step=time_step, policy=policy,
                                gravity_compensation=gravity_compensation, posture=posture,
                                constraint_frame=constraint_frame, sensing=sensing)
        fused.set_name(f"{scheme}_controller")
        return HybridController(fused, scheme, S, n, m, {}, policy, "end_effector" if moving else "world",
                                tuple(task_axes), None if SCHEMES[scheme].operational_space
                                else gains.metric_matrix(n), engine="fused")
    kp = gain_matrix("kp", gains.kp, n)
    kv = gain_matrix("kv", gains.kv, n)
    joint_metric = gains.metric_matrix(n)

    builder = DiagramBuilder()
    blocks: dict = {}

    def add(name, system):
        system.set_name(name)
        blocks[name] = builder.AddSystem(system)
        return system

    kinematics = add("forward_kinematics", TaskKinematics(plant, end_effector_frame, task_axes))
    builder.ExportInput(kinematics.GetInputPort("estimated_state"), "estimated_state")
    jacobian = kinematics.GetOutputPort("jacobian")
    task_state = kinematics.GetOutputPort("task_state")
    frame = add("tool_frame_selection", ToolFrameSelection(task_axes, S)) if moving else None
    if moving:
        builder.Connect(kinematics.GetOutputPort("orientation"), frame.GetInputPort("orientation"))

    def select_from(block, output="selection"):
        """Connects the moving frame's ``output`` to ``block``'s input."""
        port = "constraint_rotation" if output == "constraint_rotation" else "selection"
        if moving:
            builder.Connect(frame.GetOutputPort(output), block.GetInputPort(port))
        return block

    row = SCHEMES[scheme]
    osc = row.operational_space
    if osc:
        options = (gains.operational_space or OperationalSpaceOptions()).with_posture(posture)
        position_law = select_from(add("operational_space_law",
                                       OperationalSpaceControlLaw(plant, S, options, policy, moving)))
        builder.ConnectInput("estimated_state", position_law.GetInputPort("estimated_state"))
        builder.Connect(jacobian, position_law.GetInputPort("jacobian"))
    else:
        hold = row.holds_self_motion(n, m, posture)
        position_law = add("position_control_law",
                           PositionControlLaw(kp, kv, null_space_input="z_theta" in row.null_space_inputs or hold))
    force_law = add("force_control_law", ForceControlLaw(S_perp, gains.force_kf, gains.force_ki, gains.force_kd,
                                                         time_step, gains.force_integral_limit,
                                                         gains.force_integral_contact_fraction,
                                                         gains.force_contact_loss_time, moving,
                                                         gains.force_approach_speed,
                                                         gains.force_reapproach_distance))
    select_from(force_law, "constraint_rotation")

    def mapping_block(name, mapping, num_stacked, signal_source):
        """A ``JacobianMapping`` block; its projection (S for the position
        mappings that use it, S⊥ for the force mapping) follows the moving
        frame when there is one."""
        projection, selection = {"zhang_paul": (S, "selection"), "selected_pseudoinverse": (S, "selection"),
                                 "force": (S_perp, "selection_perp")}.get(mapping, (None, None))
        block = add(name, JacobianMapping(mapping, n, m, projection, num_stacked, policy,
                                          moving and selection is not None, joint_metric))
        if selection is not None:
            select_from(block, selection)
        builder.Connect(jacobian, block.GetInputPort("jacobian"))
        if isinstance(signal_source, str):
            builder.ExportInput(block.GetInputPort("signal"), signal_source)
        else:
            builder.Connect(signal_source, block.GetInputPort("signal"))
        return block.GetOutputPort("joint_signal")

    # Position path: the error (joint or task), S if it comes first, the mapping.
    if row.reference == "joint":
        joint_error = add("joint_error", ErrorJunction(2 * n))
        builder.ExportInput(joint_error.GetInputPort("desired"), "desired_joint_state")
        builder.ConnectInput("estimated_state", joint_error.GetInputPort("measured"))
        error = joint_error.GetOutputPort("error")
    else:
        if rotational_rows(task_axes):      # orientation error: the rotation vector of R_d R_WEᵀ
            position_error = add("position_error", PoseErrorJunction(task_axes))
            builder.Connect(kinematics.GetOutputPort("orientation"), position_error.GetInputPort("orientation"))
        else:
            position_error = add("position_error", ErrorJunction(2 * m))
        builder.ExportInput(position_error.GetInputPort("desired"), "desired_task_state")
        builder.Connect(task_state, position_error.GetInputPort("measured"))
        error = position_error.GetOutputPort("error")
    if row.select_before_mapping:
        select = select_from(add("S", SelectionProjection(S, 2, selection_input=moving)))
        builder.Connect(error, select.GetInputPort("cartesian_signal"))
        error = select.GetOutputPort("selected_cartesian_signal")
    if osc:                                 # Khatib's law takes the task error itself
        builder.Connect(error, position_law.GetInputPort("position_error"))
    else:
        builder.Connect(mapping_block(row.position_block, row.position_mapping, 2, error),
                        position_law.GetInputPort("selected_joint_error"))

    # Force path: the law in the force-controlled directions, then the mapping.
    force_error = add("force_error", ForceErrorJunction(m))
    builder.ExportInput(force_error.GetInputPort("desired_force"), "desired_force")
    builder.ExportInput(force_error.GetInputPort("measured_force"), "measured_force")
    builder.Connect(task_state, force_error.GetInputPort("task_state"))
    torques = [position_law.GetOutputPort("torque")]
    force_signal = force_error.GetOutputPort("force_signal")
    if row.force_path != LAW_THEN_MAPPING:
        select = select_from(add("S_perp", SelectionProjection(S_perp, 3, selection_input=moving)), "selection_perp")
        builder.Connect(force_signal, select.GetInputPort("cartesian_signal"))
        force_signal = select.GetOutputPort("selected_cartesian_signal")
    builder.Connect(force_signal, force_law.GetInputPort("force_signal"))
    if row.force_mapping is None:           # the torque model maps the force command itself
        builder.Connect(force_law.GetOutputPort("force_command"), position_law.GetInputPort("force_command"))
    else:
        torques.append(mapping_block(row.force_block, row.force_mapping, 1, force_law.GetOutputPort("force_command")))
    if "z_theta" in row.null_space_inputs:
        builder.Connect(mapping_block("position_null_space", "null_space", 2, "z_theta"),
                        position_law.GetInputPort("null_space_term"))
    elif not osc and hold:     # the row's self-motion hold: z_θ = [θ_ref − θ; −θ̇] through [I − J⁺J]
        self_motion = add("self_motion_hold", PostureObjective(posture, "self_motion_hold"))
        builder.ConnectInput("estimated_state", self_motion.GetInputPort("estimated_state"))
        builder.Connect(mapping_block("position_null_space", "null_space", 2, self_motion.GetOutputPort("z_theta")),
                        position_law.GetInputPort("null_space_term"))
    if "z_tau" in row.null_space_inputs:
        torques.append(mapping_block("torque_null_space", "null_space", 1, "z_tau"))

    if gains.inverse_dynamics and not osc:     # (the operational-space law has its own inertia)
        # Computed torque: τ = M(θ) a + C(θ, θ̇)θ̇ − τ_g(θ), a = the position law's output.
        inverse_dynamics = add("inverse_dynamics",
                               InverseDynamics(plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
        builder.ConnectInput("estimated_state", inverse_dynamics.get_input_port_estimated_state())
        builder.Connect(torques[0], inverse_dynamics.get_input_port_desired_acceleration())
        torques[0] = inverse_dynamics.get_output_port_generalized_force()
        gravity_compensation = False             # inverse dynamics includes it
    damping = joint_damping(plant)
    damped = bool(np.any(damping > 0)) and not (gains.inverse_dynamics and not osc)   # (inverse dynamics: in it)
    if gravity_compensation is None:
        gravity_compensation = gravity_acts_on(plant) or damped
    if gravity_compensation:
        gravity = add("gravity_compensation",
                      InverseDynamics(plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        builder.ConnectInput("estimated_state", gravity.get_input_port_estimated_state())
        torques.append(gravity.get_output_port_generalized_force())
        if damped:      # the dynamics term of the file's joint damping: τ += D θ̇ cancels the plant's −D θ̇
            damping_compensation = add("damping_compensation",
                                       MatrixGain(np.hstack([np.zeros((n, plant.num_positions())), np.diag(damping)])))
            builder.ConnectInput("estimated_state", damping_compensation.get_input_port())
            torques.append(damping_compensation.get_output_port())

    torque_sum = add("torque_sum", Adder(len(torques), n))
    for i, torque in enumerate(torques):
        builder.Connect(torque, torque_sum.get_input_port(i))
    builder.ExportOutput(torque_sum.get_output_port(), "actuation")
    builder.ExportOutput(task_state, "task_state")
    builder.ExportOutput(jacobian, "jacobian")
    if moving:
        builder.ExportOutput(frame.GetOutputPort("selection"), "selection")

    diagram = builder.Build()
    diagram.set_name(f"{scheme}_controller")
    return HybridController(diagram, scheme, S, n, m, blocks, policy, "end_effector" if moving else "world",
                            tuple(task_axes), None if osc else joint_metric)


def MakeArmPlant(robot, time_step: float = 0.0, load=None) -> MultibodyPlant:
    """A finalized plant holding only the arm (the controller's model of the
    robot): a ``Robot``, a robot's name, or a model URL / file path.
    ``load(plant)``, if given, adds what the arm carries (the tool's mass, as
    a robot's firmware is told its end-effector load) before finalizing; a
    load that hashes (``ToolLoad``) shares the cache of the unloaded plant."""
    if (isinstance(robot, Robot) or robot in ROBOT_NAMES) and _hashable(load):
        return _arm_plant(get_robot(robot), float(time_step), load)
    plant = MultibodyPlant(time_step)
    if isinstance(robot, Robot) or robot in ROBOT_NAMES:
        get_robot(robot).add_to(plant)
    else:
        load_arm(plant, str(robot))
    if load is not None:
        load(plant)
    plant.Finalize()
    return plant


def _hashable(value) -> bool:
    try:
        hash(value)
    except TypeError:
        return False
    return True


@functools.lru_cache(maxsize=16)
def _arm_plant(robot: Robot, time_step: float, load=None) -> MultibodyPlant:
    """The finalized arm-only plant of ``robot`` (with ``load``, if given),
    parsed once per process and shared: a finalized plant's topology and
    parameters do not change (each user keeps its own context), so every
    controller, kinematics pass and analysis of a run reads the same model.
    (A ``Robot`` stays a plain, picklable description; the cache is per
    process.)"""
    plant = MultibodyPlant(time_step)
    robot.add_to(plant)
    if load is not None:
        load(plant)
    plant.Finalize()
    return plant


def AddHybridController(builder: DiagramBuilder, plant: MultibodyPlant, controller: HybridController):
    """Adds ``controller`` to ``builder`` and closes the loop with ``plant``:
    plant state → estimated_state, actuation → plant actuation.  Returns the
    controller's system in the builder."""
    system = builder.AddSystem(controller.diagram)
    builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())
    builder.Connect(controller.get_output_port_actuation(), plant.get_actuation_input_port())
    return system


@dataclass
class ClosedLoop:
    """Handles to a closed loop built by ``BuildClosedLoop``.

    The diagram exports the controller's reference inputs under the same
    names (``desired_task_state`` or ``desired_joint_state``,
    ``desired_force``, ``measured_force`` unless a sensor drives it, and the
    null-space inputs) and outputs ``state``, ``task_state``, ``actuation``
    (the controller's command τ) and ``applied_actuation`` (the plant's net
    actuation: τ clamped to the actuators' effort limits, as Drake's
    MultibodyPlant applies it); with an environment also the sensor's
    ``measured_force``, ``contact_force`` and ``wrench`` and the plant's
    ``contact_results`` (the truth).
    """

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: object
    controller: HybridController
    controller_system: object
    robot: str
    extras: dict = field(default_factory=dict)


def BuildClosedLoop(scheme: str, selection=CASE2_SELECTION, gains: HybridGains | None = None, *,
                    robot: str | Robot = "two-link", time_step: float = 0.0,
                    policy: SingularityPolicy | None = None,
                    task_axes: Sequence | None = None, environment=None, meshcat=None,
                    posture: Sequence[float] | None = None,
                    joint_error_gain: float | None = None, self_motion_damping: bool = False,
                    constraint_frame: str = "world", engine: str = "blocks") -> ClosedLoop:
    """The closed loop of ``scheme`` around a ``MultibodyPlant`` of ``robot``.

    Args:
        robot: a ``hybrid_drake.models.Robot`` or a robot's name.
        task_axes: the task rows; None takes the robot's.
        time_step: 0 for a continuous plant and controller, or the discrete
            plant's step, also the controller's and the sensor's period.
        policy: the singularity policy of every mapping.
        environment: optional ``hybrid_drake.tasks.scenarios.ContactScenario`` (or
            any object with its ``add_geometry``/``add_systems`` methods): it
            adds contact geometry and the tool before the plant is finalized,
            and the ``force_sensor`` that drives the controller's
            measured_force.
        posture: for the generalized scheme, θ_ref of a ``PostureObjective``
            that drives z_θ from the plant's state (inside the loop, so the
            analysis sees it); None exports ``z_theta`` instead.  For
            operational-space, θ_ref of its null-space posture.
        joint_error_gain: for the generalized scheme, α of a
            ``JointErrorObjective`` z_θ = α θ_e (Eqs. 48, 52) in place of the
            posture; the loop then exports ``desired_joint_state`` θ_d.
        self_motion_damping: for the generalized scheme, z_θ = [0; −θ̇]
            (``SelfMotionDamping``): the self-motion damped, not held.
        constraint_frame: ``world`` or ``end_effector`` (``selection`` is
            then S_E, in the tool's axes; see ``MakeHybridController``); the
            loop then also outputs ``selection`` S_W.
        engine: the controller's engine, ``blocks`` (default: what every
            linearization needs) or ``fused`` (``MakeHybridController``).
        meshcat: optional ``pydrake.geometry.Meshcat``; adds a
            ``MeshcatVisualizer`` (extras["visualizer"]).  Keep it out of
            diagrams meant for ``Linearize``.
    """
    robot = get_robot(robot)
    task_axes = robot.task_axes if task_axes is None else task_axes
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    plant.set_name("plant")
    if time_step > 0:
        plant.SetUseSampledOutputPorts(False)     # one discrete update = one period
    robot.add_to(plant)
    extras = environment.add_geometry(plant, scene_graph) if environment is not None else {}
    if extras.get("arm_geometry_ids"):
        note_arm_collisions(robot.name, scene_graph, extras["arm_geometry_ids"])
    plant.Finalize()
    # The controller's model carries the tool's mass (gravity compensation,
    # the operational-space inertia), as the robot's firmware is told its load.
    load = getattr(environment, "add_tool_load", None)
    # The fused engine senses inside its tick where the environment's sensor allows it (``tick_sensing``).
    sensing = environment.tick_sensing(plant, len(task_axes), robot.end_effector) if engine == "fused" and hasattr(
        environment, "tick_sensing") else None
    controller = MakeHybridController(MakeArmPlant(robot, load=load), scheme, selection, gains,
                                      end_effector_frame=robot.end_effector,
                                      task_axes=task_axes, time_step=time_step, policy=policy, posture=posture,
                                      constraint_frame=constraint_frame, engine=engine, sensing=sensing)
    system = AddHybridController(builder, plant, controller)
    if environment is not None:
        extras.update(environment.add_systems(builder, plant, scene_graph, controller, system, extras))
    exported = [controller.position_reference, "desired_force", *controller.null_space_inputs]
    # Figure 3's z_θ from an objective on the measured state, inside the loop (so the analysis sees it):
    # Section 5.3.1's z_θ = α θ_e (keeps Conditions I and II), the self-motion damped, or a posture.
    objective = None
    if "z_theta" in controller.null_space_inputs:
        if joint_error_gain is not None:
            objective = JointErrorObjective(controller.num_joints, joint_error_gain)
        elif self_motion_damping:
            objective = SelfMotionDamping(controller.num_joints)
        elif posture is not None:
            objective = PostureObjective(posture)
    if objective is not None:
        extras["posture"] = builder.AddSystem(objective)
        builder.Connect(plant.get_state_output_port(), objective.GetInputPort("estimated_state"))
        builder.Connect(objective.GetOutputPort("z_theta"), system.GetInputPort("z_theta"))
        if objective.HasInputPort("desired_joint_state"):
            builder.ExportInput(objective.GetInputPort("desired_joint_state"), "desired_joint_state")
        exported.remove("z_theta")
    for name in exported:
        builder.ExportInput(system.GetInputPort(name), name)
    if "measured_force" not in extras:
        builder.ExportInput(controller.get_input_port_measured_force(), "measured_force")
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        extras["visualizer"] = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    if "measured_force" in extras:
        builder.ExportOutput(extras["measured_force"], "measured_force")    # what the controller reads (after any delay)
        for name in ("contact_force", "wrench"):       # the joint-torque sensor has no full wrench
            if extras.get("force_sensor") is not None and extras["force_sensor"].HasOutputPort(name):
                builder.ExportOutput(extras["force_sensor"].GetOutputPort(name), name)
    if environment is not None:       # the truth the figures of merit read (ContactResults)
        builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
        if "tool_body" in extras:     # τ_c of the tool's model instance (the truth from the joints, n ≥ 6)
            builder.ExportOutput(plant.get_generalized_contact_forces_output_port(
                extras["tool_body"].model_instance()), "generalized_contact_forces")
    builder.ExportOutput(plant.get_state_output_port(), "state")
    builder.ExportOutput(controller.get_output_port_task_state(), "task_state")
    builder.ExportOutput(controller.get_output_port_actuation(), "actuation")
    # What the plant applies: the command clamped to the actuators' effort limits.
    builder.ExportOutput(plant.get_net_actuation_output_port(), "applied_actuation")
    builder.ExportOutput(system.GetOutputPort("jacobian"), "jacobian")
    if controller.moving_frame:
        builder.ExportOutput(system.GetOutputPort("selection"), "selection")
    diagram = builder.Build()
    diagram.set_name(f"{scheme}_closed_loop")
    return ClosedLoop(diagram, plant, scene_graph, controller, system, robot.name, extras)


def Connections(diagram: Diagram) -> set[tuple[str, str, str, str]]:
    """The internal wiring of ``diagram`` as (source block, output port,
    destination block, input port) names, for checking a figure's wiring."""
    return {(source.get_name(), source.get_output_port(o).get_name(),
             destination.get_name(), destination.get_input_port(i).get_name())
            for (destination, i), (source, o) in diagram.connection_map().items()}
