"""The fused engine: a scheme's whole control law in one ``LeafSystem`` tick.

``MakeHybridController`` wires a scheme's row (``hybrid_drake.schemes``) as
the paper's block diagram: one block per box, the form the analysis
linearizes and the wiring tests check.  A simulation does not need the
boxes, only the law: ``FusedHybridController`` evaluates the same row in
one Python system (float only), so each 1 ms step pays one output
calculation instead of one per block (``FusedController``: the force law's
next state comes out of the same calculation as τ and C++ zero-order holds
keep it, so no Python discrete update runs).

The law has one numeric source, ``hybrid_drake.engines.kernel``: each tick
is one call of ``kernel.packed_tick`` — compiled by numba where it is
installed, else the same functions as plain Python (``kernel.variant``) —
from one input vector (``FusedController`` multiplexes the named ports in
C++) and two constant arrays (``kernel.pack``).  It computes the pose
error, the force law's command and its zero-order-hold step (with the
block's matrices, ``ForceControlLaw.matrices``), and the joint-PD law from
one factorisation of B = J R⁻¹ (R from the joint metric W = RᵀR; R = I
without one): its SVD B = U Σ Vᵀ gives σ_max(B) (every rank threshold's
scale), J⁺_W = R⁻¹ V g(Σ) Uᵀ and N_W = I − J⁺_W J (undamped), and the
selected (SJ)⁺_W = R⁻¹ (EᵀB)⁺ Eᵀ (S = EEᵀ) from the small SVD of EᵀUΣ,
since EᵀB = (EᵀUΣ) Vᵀ.

The kinematics (x, ẋ, J, R_WE and the gravity torque) come from the
kernel's walk of the arm's tree (``hybrid_drake.engines.chain``, tested
against Drake's) inside the same call where the kernel is compiled and
models the arm; otherwise — an arm the tree does not model (``chain_model``
None: another joint kind, q̇ ≠ v), the plain-Python kernel (for which
Drake's C++ is faster than the tree's Python loops), the operational-space
law (whose Λ = (J M⁻¹ Jᵀ)⁻¹ inverts J with Drake's M(θ)) — from one pass
on the controller's own arm model (Drake's; the tree's where only Drake's
inverse dynamics need the plant context), cached per context and passed
into the same ``packed_tick``.  What the kernel does not compute is Drake's, from that
pass's plant context: inverse dynamics (the kernel gives a and the rest of
τ) and the operational-space law's M(θ) (the kernel gives [x_e; ẋ_e] and w,
then the block's own ``operational_space_torque``).

Ports are the controller diagram's (``FusedController``; the system
itself reads them as slices of its one ``inputs`` port, plus
``estimated_state`` for its kinematics outputs): ``estimated_state``,
``desired_task_state`` or ``desired_joint_state``, ``desired_force``,
``measured_force``, the row's null-space inputs; ``actuation``,
``task_state``, ``jacobian`` (and ``selection`` for a tool-fixed frame).
With ``sensing`` (``hybrid_drake.engines.tick_sensing``: a sampled
joint-torque sensor, or the wrist sensor where τ_c determines its
reading, with the tool's ``tool_accelerations``) the tick also senses: ``measured_force`` is then no
input but the tick's own reading (an output), from the plant's
``generalized_contact_forces`` (and ``sensor_noise``) latched by C++ holds
and the sensor's state held beside the force law's (``kernel.sensor_tick``;
tests/test_tick_sensing.py checks the loop equals the sensor's systems').
``tests/test_engines.py`` checks it equals the block diagram per tick and
over closed-loop runs, with either variant of the kernel; that equality is
what lets the analysis of the diagram certify the fused loop.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import MultibodyForces
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.primitives import Demultiplexer, Multiplexer, ZeroOrderHold

from hybrid_drake.engines import kernel
from hybrid_drake.engines.chain import chain_model
from hybrid_drake.engines.fused_parts import InputLayout, Kinematics, LawConstants
from hybrid_drake.engines.tick_sensing import TickSensing
from hybrid_drake.blocks.control_laws import ForceControlLaw, gain_matrix
from hybrid_drake.blocks.kinematics import rotational_rows, task_axis_indices, task_rows
from hybrid_drake.blocks.mappings import joint_metric_factor
from hybrid_drake.blocks.operational_space import OperationalSpaceControlLaw, OperationalSpaceOptions, \
    operational_space_torque
from hybrid_drake.blocks.pseudoinverse import SingularityPolicy, as_policy
from hybrid_drake.blocks.selection import complement, orthonormal_range, validate_projection
from hybrid_drake.models import gravity_acts_on, joint_damping
from hybrid_drake.schemes import LAW_THEN_MAPPING, SCHEMES, check_constraint_frame, check_scheme


class FusedHybridController(LeafSystem):
    """A scheme's controller (``hybrid_drake.schemes``) as one system; the
    same law as ``MakeHybridController``'s diagram (see the module doc).

    .. pydrake_system::

        name: FusedHybridController
        input_ports:
        - inputs
        - estimated_state
        output_ports:
        - actuation
        - task_state
        - jacobian
        - selection (tool-fixed constraint frame)
        - actuation_and_law_state (held_law_state)

    ``inputs`` is [estimated_state; desired_task_state (or
    desired_joint_state); desired_force; measured_force; z_theta, z_tau
    (generalized); force_law_integral, force_law_mode (held_law_state, with
    an integral / contact modes)] (``input_layout``: names and sizes;
    ``FusedController`` multiplexes the named ports into it);
    ``estimated_state`` again on its own port, which alone the kinematics
    outputs depend on.

    The arguments are ``MakeHybridController``'s (``gains`` a
    ``hybrid_drake.diagrams.HybridGains``), and ``compiled``: the kernel
    compiled by numba (True; ValueError without it) or as plain Python
    (False); None: ``kernel.COMPILED``.  ``held_law_state``: a discrete
    force law's state (ξ; mode and time without contact) is read from the
    inputs ``force_law_integral`` / ``force_law_mode`` instead of this
    system's discrete state, and ``actuation_and_law_state`` gives
    [τ; its next value] from one evaluation (``FusedController`` holds it).
    """

    def __init__(self, plant, scheme: str, selection, gains, *, end_effector_frame: str = "end_effector",
                 task_axes: Sequence = ("x", "y"), time_step: float = 0.0,
                 policy: SingularityPolicy | None = None, gravity_compensation: bool | None = None,
                 posture: Sequence[float] | None = None, constraint_frame: str = "world",
                 compiled: bool | None = None, held_law_state: bool = False, sensing: TickSensing | None = None):
        super().__init__()
        self.row = SCHEMES[check_scheme(scheme)]
        self.policy = as_policy(policy)
        self._plant = plant
        n, m = plant.num_velocities(), len(task_axes)
        self.num_joints, self.task_size = n, m
        self.task_axes = task_axis_indices(task_axes)
        self._axes = np.asarray(self.task_axes, dtype=np.int64)
        self.selection = validate_projection(selection, m)
        self.moving = check_constraint_frame(constraint_frame) == "end_effector"
        S_perp = complement(self.selection)
        self.kp, self.kv = gain_matrix("kp", gains.kp, n), gain_matrix("kv", gains.kv, n)
        self._metric = joint_metric_factor(gains.metric_matrix(n))
        self._frame_E = plant.GetFrameByName(end_effector_frame)
        self._rows = task_rows(self.task_axes)
        self._pose_rows = bool(rotational_rows(self.task_axes))
        self._E = orthonormal_range(self.selection)           # S = E Eᵀ ((EᵀJ)⁺Eᵀ: any such E)
        self._identity = np.eye(m)
        # The force law's parameters, validated and derived by the block itself (never added to a diagram).
        self.force_law = ForceControlLaw(S_perp, gains.force_kf, gains.force_ki, gains.force_kd, time_step,
                                         gains.force_integral_limit, gains.force_integral_contact_fraction,
                                         gains.force_contact_loss_time, self.moving, gains.force_approach_speed,
                                         gains.force_reapproach_distance)
        self._law_matrices = self.force_law.matrices
        self.osc = self.row.operational_space
        if self.osc:
            options = (gains.operational_space or OperationalSpaceOptions()).with_posture(posture)
            self.operational_space_law = OperationalSpaceControlLaw(plant, self.selection, options, self.policy,
                                                                    self.moving)
            self.options, self.inertia_policy = options, self.operational_space_law.inertia_policy
            self.mass_matrix = self.operational_space_law.mass_matrix
        self.inverse_dynamics = bool(gains.inverse_dynamics) and not self.osc
        damping = joint_damping(plant)
        if self.inverse_dynamics:
            gravity_compensation = False                      # inverse dynamics includes it (and the damping)
        elif gravity_compensation is None:
            gravity_compensation = gravity_acts_on(plant) or bool(np.any(damping > 0))
        self.gravity_compensation = bool(gravity_compensation)
        # The file's joint damping, cancelled with gravity (MakeHybridController's damping_compensation).
        self.joint_damping = damping if self.gravity_compensation and np.any(damping > 0) else None
        self._null_theta = "z_theta" in self.row.null_space_inputs
        # The row's self-motion hold (Figure 4 given a posture): z_θ = [θ_ref − θ; −θ̇] from the state.
        self._hold_self_motion = not self.osc and self.row.holds_self_motion(n, m, posture)
        self._hold_posture = np.asarray(posture, dtype=float).reshape(n) if self._hold_self_motion else None
        self._null_tau = "z_tau" in self.row.null_space_inputs
        self.compiled = kernel.COMPILED if compiled is None else bool(compiled)
        self.kernel = kernel.variant(self.compiled)

        law = self.force_law
        self._integral_group = self._mode_group = None
        r = law.num_directions
        self.discrete = law.discrete
        # With held_law_state the force law's state comes in through inputs
        # (``FusedController``'s zero-order holds) and its next value goes out
        # beside τ, so a tick is one Python calculation instead of an output
        # calculation and a discrete update.
        self.held_law_state = bool(held_law_state) and law.discrete and (law.has_integral or law.has_modes)
        if law.has_integral and not law.discrete:
            self.DeclareContinuousState(r)
        if not self.held_law_state:
            if law.discrete and law.has_integral:
                self._integral_group = self.DeclareDiscreteState(r)
            if law.has_modes:
                self._mode_group = self.DeclareDiscreteState(2)
            if law.discrete and (law.has_integral or law.has_modes):
                self.DeclarePeriodicDiscreteUpdateEvent(law.time_step, 0.0, self._update)
        # Every input is a slice of one vector port, ``inputs`` (FusedController
        # multiplexes the named ports into it in C++): one evaluation per tick.
        # Joint-torque sensing inside the tick (``tick_sensing``): τ_c, the
        # noise sample and the sensor's state come in held instead of f_m.
        if sensing is not None and not time_step > 0:
            raise ValueError("sensing inside the tick needs a sampled controller (time_step > 0)")
        self.sensing = sensing
        # Every input is a slice of one vector port, ``inputs`` (FusedController
        # multiplexes the named ports into it in C++): one evaluation per tick.
        self.layout = InputLayout.of(self.row, n, m, law, self.held_law_state, sensing,
                                     self.kernel.sensor_size(m, n, sensing.delay_steps, sensing.wrist) if sensing else 0)
        self.input_layout, self._slices = self.layout.entries, self.layout.slices
        self._inputs = self.DeclareVectorInputPort("inputs", self.layout.size)
        # The state also on its own port: the kinematics (task_state, jacobian)
        # depend on it alone, as the block diagram's do.
        self._state_port = self.DeclareVectorInputPort("estimated_state", 2 * n)
        # The arm's tree for the kernel's kinematics (None: Drake's, in the
        # cache entry).  The operational-space law takes Drake's, as its M(θ):
        # Λ = (J M⁻¹ Jᵀ)⁻¹ would amplify the tree's round-off in J by κ(Λ).
        self.chain = chain_model(plant, self._frame_E) if self.compiled and not self.osc else None
        # Drake's plant context is needed for inverse dynamics and the
        # operational-space law's M(θ): then the cache entry's kinematics feed
        # the tick (computed once per state), else the kernel's own.
        self._needs_plant = self.inverse_dynamics or self.osc
        self._own_kinematics = self.chain is not None and not self._needs_plant
        # The tick's constants (``kernel.packed_tick``) and the length of its
        # output's head (τ; a and τ_rest; or [x_e; ẋ_e; w]) before the law's state.
        self._pack = LawConstants(self).packed(self.kernel)
        self._head = 3 * m if self.osc else (2 * n if self.inverse_dynamics else n)
        # The common case — the kernel's own kinematics, the law's state held
        # outside (or none), τ straight from the call — reads nothing else.
        self._kernel_only = (self._own_kinematics and (self.held_law_state or not (law.has_integral or law.has_modes)))
        self._empty = np.zeros(0)

        self._kinematics = self.DeclareCacheEntry(
            "kinematics", ValueProducer(allocate=lambda: AbstractValue.Make(Kinematics(plant.CreateDefaultContext())),
                                        calc=lambda context, value: value.get_mutable_value().update(
                                            self, self._state_port.Eval(context))),
            {self._state_port.ticket()})
        self.DeclareVectorOutputPort("actuation", n, self._calc_actuation)
        # The held states, in the order the tick gives them after τ (then f_m, with sensing).
        self.held_sizes = self.layout.held
        if self.held_sizes:
            self.DeclareVectorOutputPort("actuation_and_law_state",
                                         n + sum(size for _, size in self.held_sizes) + (m if sensing else 0),
                                         self._calc_actuation_and_law_state)
        self.DeclareVectorOutputPort("task_state", 2 * m, self._calc_task_state, {self._kinematics.ticket()})
        self.DeclareVectorOutputPort("jacobian", m * n, self._calc_jacobian, {self._kinematics.ticket()})
        if self.moving:
            self.DeclareVectorOutputPort("selection", m * m, self._calc_selection, {self._kinematics.ticket()})

    def _calc_task_state(self, context, output):
        output.SetFromVector(self._kinematics.Eval(context).task_state)

    def _calc_jacobian(self, context, output):
        output.SetFromVector(self._kinematics.Eval(context).J.reshape(-1))

    def _calc_selection(self, context, output):
        output.SetFromVector(self._kinematics.Eval(context).S.reshape(-1))

    # The force law's own state, where this system holds it.
    def _law_state(self, context) -> np.ndarray:
        """[ξ; mode; time without contact] for ``kernel.packed_tick`` (empty
        where the inputs hold it or the law has none)."""
        law = self.force_law
        if self.held_law_state or not (law.has_integral or law.has_modes):
            return self._empty
        if not law.has_integral:
            integral = np.zeros(law.num_directions)
        elif law.discrete:
            integral = context.get_discrete_state(self._integral_group).CopyToVector()
        else:
            integral = context.get_continuous_state_vector().CopyToVector()
        mode = context.get_discrete_state(self._mode_group).CopyToVector() if law.has_modes else (0.0, 0.0)
        return np.concatenate([integral, mode])

    def _update(self, context, discrete_state):
        law, out = self.force_law, self._packed_tick(context)[self._head:]
        r = law.num_directions if law.has_integral else 0
        if law.has_integral:
            discrete_state.get_mutable_vector(self._integral_group).SetFromVector(out[:r])
        if law.has_modes:
            discrete_state.get_mutable_vector(self._mode_group).SetFromVector(out[r:r + 2])

    def DoCalcTimeDerivatives(self, context, derivatives):
        """ξ̇ = C_error u, u the kernel's ``law_input`` (a continuous force integral)."""
        if self.force_law.has_integral and not self.force_law.discrete:
            k, inputs = self._kinematics.Eval(context), self._inputs.Eval(context)
            u = self.kernel.law_input(k.task_state, inputs[self._slices["desired_force"]],
                                      inputs[self._slices["measured_force"]], k.S_perp, k.rotation, self.moving,
                                      self.row.force_path != LAW_THEN_MAPPING)
            derivatives.get_mutable_vector().SetFromVector(self._law_matrices["C_error"] @ u)

    # The whole law: one kernel call (then Drake's inverse dynamics or M(θ) where the row asks for them).
    def _packed_tick(self, context) -> np.ndarray:
        """``kernel.packed_tick`` at ``context``: [head; the law's next
        state], the head τ, [a; τ_rest] (inverse dynamics) or [x_e; ẋ_e; w]
        (operational space); the kinematics the kernel's own or the cache
        entry's; the law's state from the held inputs or this system's."""
        if self._kernel_only:
            return self.kernel.packed_tick(self._inputs.Eval(context), self._empty, self._empty, context.get_time(),
                                           *self._pack)
        kinematics = self._empty if self._own_kinematics else self._kinematics.Eval(context).vector
        return self.kernel.packed_tick(self._inputs.Eval(context), kinematics, self._law_state(context),
                                       context.get_time(), *self._pack)

    def _torque(self, context, out) -> np.ndarray:
        """τ from the tick's head: itself, Drake's inverse dynamics
        τ = M(θ) a + C(θ, θ̇)θ̇ − τ_g(θ) plus τ_rest, or the block's
        operational-space law (plus the gravity compensation)."""
        n = self.num_joints
        if not (self.inverse_dynamics or self.osc):
            return out[:n]
        k = self._kinematics.Eval(context)
        if self.inverse_dynamics:
            forces = MultibodyForces(self._plant)
            self._plant.CalcForceElementsContribution(k.plant_context, forces)
            return self._plant.CalcInverseDynamics(k.plant_context, out[:n], forces) + out[n:2 * n]
        m, law = self.task_size, self.operational_space_law
        M = self._plant.CalcMassMatrix(k.plant_context)
        tau = operational_space_torque(M, k.J, k.S, law.K, law.D, out[:2 * m], out[2 * m:3 * m],
                                       decoupling=law.options.inertial_decoupling, policy=law.inertia_policy,
                                       posture=law.posture, state=self._state_port.Eval(context),
                                       posture_gains=law.posture_gains)
        return tau + k.compensation if self.gravity_compensation else tau

    def torque(self, context) -> np.ndarray:
        """τ: the scheme's law at ``context`` (N·m; the ``actuation`` output)."""
        return self._torque(context, self._packed_tick(context))

    def _calc_actuation(self, context, output):
        output.SetFromVector(self.torque(context))

    def _calc_actuation_and_law_state(self, context, output):
        """[τ; ξ⁺; mode⁺, time without contact⁺]: τ at ``context`` and the
        force law's state one period on, from one kernel call."""
        out = self._packed_tick(context)
        if self.inverse_dynamics or self.osc:
            out = np.concatenate([self._torque(context, out), out[self._head:]])
        output.SetFromVector(out)


class FusedController(Diagram):
    """``FusedHybridController`` with its force-law state held by C++
    zero-order holds: the controller's diagram for the fused engine.  Its
    ports are ``FusedHybridController``'s, less the law-state ones
    (``force_law_integral``, ``force_law_mode``, ``actuation_and_law_state``).

    With a discrete force law that has state (ξ, contact modes), the
    controller's ``actuation_and_law_state`` [τ; ξ⁺; mode⁺, t⁺] is split by a
    ``Demultiplexer``: τ is ``actuation``, the law's next state feeds a
    ``ZeroOrderHold`` per state group (period h, initial value zero, the
    discrete state's default), whose output is the controller's
    ``force_law_integral`` / ``force_law_mode`` input.  A zero-order hold
    latches at t_n what its input is at t_n, and Drake updates every discrete
    state of a step from the same context, so this is the system's own
    periodic discrete update, computed in the same Python call as τ (one
    call per tick instead of two; ``tests/test_engines.py`` checks the runs
    equal the blocks').  Without such state the controller is wrapped as it
    is.  Attributes not found here are the controller's (``force_law``,
    ``kp``, ``integral`` ...).
    """

    def __init__(self, *args, **kwargs):
        super().__init__()
        builder = DiagramBuilder()
        controller = builder.AddSystem(FusedHybridController(*args, held_law_state=True, **kwargs))
        controller.set_name("fused_controller")
        self._controller = controller
        self._holds = []
        inputs = builder.AddSystem(Multiplexer([size for _, size in controller.input_layout]))
        inputs.set_name("inputs")
        builder.Connect(inputs.get_output_port(), controller.GetInputPort("inputs"))
        port_of = {name: inputs.get_input_port(i) for i, (name, _) in enumerate(controller.input_layout)}
        h, sensing = controller.force_law.time_step, controller.sensing
        if controller.held_sizes:
            n = controller.num_joints
            sizes = [n, *(size for _, size in controller.held_sizes)] + ([controller.task_size] if sensing else [])
            split = builder.AddSystem(Demultiplexer(sizes))
            split.set_name("law_state_split")
            builder.Connect(controller.GetOutputPort("actuation_and_law_state"), split.get_input_port())
            for i, (name, size) in enumerate(controller.held_sizes):
                hold = builder.AddSystem(ZeroOrderHold(h, size))
                hold.set_name(f"{name}_hold")
                builder.Connect(split.get_output_port(i + 1), hold.get_input_port())
                builder.Connect(hold.get_output_port(), port_of[name])
                self._holds.append(hold)
            builder.ExportOutput(split.get_output_port(0), "actuation")
            if sensing:                       # the tick's reading f_m: what the controller read
                builder.ExportOutput(split.get_output_port(len(sizes) - 1), "measured_force")
        else:
            builder.ExportOutput(controller.GetOutputPort("actuation"), "actuation")
        # Joint-torque sensing's inputs, latched at each tick by C++ holds (read by the next tick).
        for name, exported in (("contact_torques", "generalized_contact_forces"), ("tool_accelerations",
                               "tool_accelerations"), ("sensor_noise", "sensor_noise")):
            if name in port_of:
                hold = builder.AddSystem(ZeroOrderHold(h, port_of[name].size()))
                hold.set_name(f"{name}_hold")
                builder.Connect(hold.get_output_port(), port_of.pop(name))
                builder.ExportInput(hold.get_input_port(), exported)
                self._holds.append(hold)
        for name, port in port_of.items():
            if name not in ("force_law_integral", "force_law_mode", "sensor_state"):
                builder.ExportInput(port, name)
        builder.ConnectInput("estimated_state", controller.GetInputPort("estimated_state"))
        for name in ("task_state", "jacobian", "selection"):
            if controller.HasOutputPort(name):
                builder.ExportOutput(controller.GetOutputPort(name), name)
        builder.BuildInto(self)

    @property
    def controller(self) -> FusedHybridController:
        """The fused law itself."""
        return self._controller

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._controller, name)
