"""The fused engine: a scheme's whole control law in one ``LeafSystem`` tick.

``MakeHybridController`` wires a scheme's row (``hybrid_drake.schemes``) as
the paper's block diagram: one block per box, the form the analysis
linearizes and the wiring tests check.  A simulation does not need the
boxes, only the law: ``FusedHybridController`` evaluates the same row with
the blocks' own functions (``hybrid_drake.blocks``: the error junctions,
the pseudoinverse's gains g(σ), the force law's matrices and step, Khatib's
torque) in one Python system (float only), so each 1 ms step pays one
output calculation instead of one per block (``FusedController``: the
force law's next state comes out of the same calculation as τ and C++
zero-order holds keep it, so no Python discrete update runs).

Per tick:

* with numba, one call (``kernel.packed_tick``): the inputs arrive as one
  vector (``FusedController`` multiplexes the named ports in C++), the
  constants sit in two arrays, and the kinematics (x, ẋ, J, R_WE, the
  gravity torque) come from the kernel's walk of the arm's tree
  (``hybrid_drake.engines.chain``, tested against Drake's); without a tree
  the kernel model supports, or without numba:
* one kinematics pass on the controller's own arm model (x, ẋ, J, R_WE and
  the gravity torque from one ``SetPositionsAndVelocities``), cached per
  context — the plant context lives in that cache entry, so every context
  of the system has its own;
* one factorisation of B = J R⁻¹ (R from the joint metric W = RᵀR; R = I
  without one): its SVD B = U Σ Vᵀ gives σ_max(B) (every rank threshold's
  scale), J⁺_W = R⁻¹ V g(Σ) Uᵀ and N_W = I − J⁺_W J (undamped), and the
  selected (SJ)⁺_W = R⁻¹ (EᵀB)⁺ Eᵀ (S = EEᵀ) comes from the small SVD of
  EᵀUΣ, since EᵀB = (EᵀUΣ) Vᵀ;
* the force law (``ForceControlLaw``'s matrices, modes and zero-order-hold
  step) with the same discrete state groups.

Ports are the controller diagram's (``FusedController``; the system
itself reads them as slices of its one ``inputs`` port, plus
``estimated_state`` for its kinematics outputs): ``estimated_state``,
``desired_task_state`` or ``desired_joint_state``, ``desired_force``,
``measured_force``, the row's null-space inputs; ``actuation``,
``task_state``, ``jacobian`` (and ``selection`` for a tool-fixed frame).
``tests/test_engines.py`` checks it equals the block diagram per tick and
over closed-loop runs; that equality is what lets the analysis of the
diagram certify the fused loop.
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
from hybrid_drake.blocks.control_laws import (CONTACT, LOST, REAPPROACH, ForceControlLaw, force_command, force_law_step,
                                              gain_matrix, reapproach_command, _mode_of)
from hybrid_drake.blocks.junctions import pose_error
from hybrid_drake.blocks.kinematics import rotational_rows, task_axis_indices, task_kinematics, task_rows
from hybrid_drake.blocks.mappings import joint_metric_factor
from hybrid_drake.blocks.operational_space import OperationalSpaceControlLaw, OperationalSpaceOptions, \
    operational_space_torque
from hybrid_drake.blocks.pseudoinverse import (SingularityPolicy, as_policy, largest_singular_value, pseudoinverse,
                                               singular_gains)
from hybrid_drake.blocks.selection import apply_stacked, complement, orthonormal_range, task_rotation, \
    validate_projection
from hybrid_drake.models import gravity_acts_on, joint_damping
from hybrid_drake.schemes import LAW_THEN_MAPPING, SCHEMES, check_constraint_frame, check_scheme


class _InputSlice:
    """One named input of ``FusedHybridController``: rows [start, start +
    size) of its ``inputs`` port, read as a port (``Eval``, ``size``,
    ``get_name``).  Inside one of the system's calculations the port is
    read once (``FusedHybridController._reading``), however many inputs the
    law reads."""

    __slots__ = ("system", "name", "start", "stop")

    def __init__(self, system, name: str, start: int, size: int):
        self.system, self.name, self.start, self.stop = system, name, start, start + size

    def Eval(self, context) -> np.ndarray:
        reading = self.system._reading
        values = reading[1] if reading is not None and reading[0] is context else \
            self.system._inputs.Eval(context)
        return values[self.start:self.stop]

    def size(self) -> int:
        return self.stop - self.start

    def get_name(self) -> str:
        return self.name


class _Kinematics:
    """One context's kinematics pass (the value of the cache entry), with
    that context's own plant context."""

    __slots__ = ("plant_context", "task_state", "J", "R_WE", "gravity", "rotation", "S", "S_perp", "E")

    def __init__(self, plant_context):
        self.plant_context = plant_context
        self.task_state = self.J = self.R_WE = self.gravity = None
        self.rotation = self.S = self.S_perp = self.E = None


class JacobianFactorization:
    """The factorisation of B = J R⁻¹ (R⁻¹: the joint metric's, or None)
    shared by every mapping of a tick (see the module doc), computed once,
    on first need: σ_max(B) (closed form for one or two rows, as
    ``largest_singular_value``), the SVD B = U Σ Vᵀ for J⁺_W and N_W."""

    __slots__ = ("J", "B", "metric_inverse", "_svd", "_scale")

    def __init__(self, J, metric_inverse=None):
        self.J, self.metric_inverse = J, metric_inverse
        self.B = J if metric_inverse is None else J @ metric_inverse
        self._svd = self._scale = None

    @property
    def svd(self):
        if self._svd is None:
            self._svd = np.linalg.svd(self.B, full_matrices=False)
        return self._svd

    @property
    def scale(self) -> float:
        """σ_max(B): every rank threshold's scale."""
        if self._scale is None:
            if self.B.shape[0] <= 2 and self._svd is None:
                self._scale = largest_singular_value(self.B)
            else:
                s = self.svd[1]
                self._scale = float(s[0]) if s.size else 0.0
        return self._scale

    def _from_metric(self, X):
        return X if self.metric_inverse is None else self.metric_inverse @ X

    def inverse(self, policy: SingularityPolicy):
        """J⁺_W under ``policy`` (``jacobian_inverse``, Eq. 4)."""
        U, s, Vt = self.svd
        g = singular_gains(s, policy, self.scale)[0]
        return self._from_metric((Vt.T * g) @ U.T)

    def null_space(self, policy: SingularityPolicy):
        """I − J⁺_W J with ``policy``'s threshold, undamped (Eqs. 35, 36)."""
        U, s, Vt = self.svd
        g = singular_gains(s, policy.undamped, self.scale)[0]
        return np.eye(self.J.shape[1]) - self._from_metric((Vt.T * g) @ U.T) @ self.J

    def selected_inverse(self, E, policy: SingularityPolicy):
        """(SJ)⁺_W = R⁻¹ (EᵀB)⁺ Eᵀ, S = EEᵀ (Eq. 33): the block's own
        ``pseudoinverse`` of EᵀB (closed form for one row), threshold
        relative to σ_max(B)."""
        if E.shape[1] == 0:
            return np.zeros((self.J.shape[1], E.shape[0]))
        return self._from_metric(pseudoinverse(E.T @ self.B, policy, self.scale)) @ E.T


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
    ``hybrid_drake.diagrams.HybridGains``), and ``compiled``: run
    the joint-PD schemes' numeric core through ``hybrid_drake.engines.kernel``
    (None: where numba is installed, ``kernel.COMPILED``; True without numba:
    the kernel as plain Python, slow, for tests; False: numpy's SVD,
    ``JacobianFactorization``).  The operational-space law always runs on
    numpy (``operational_space_torque``).  ``held_law_state``: a discrete
    force law's state (ξ; mode and time without contact) is read from the
    inputs ``force_law_integral`` / ``force_law_mode`` instead of this
    system's discrete state, and ``actuation_and_law_state`` gives
    [τ; its next value] from one evaluation (``FusedController`` holds it).
    """

    def __init__(self, plant, scheme: str, selection, gains, *, end_effector_frame: str = "end_effector",
                 task_axes: Sequence = ("x", "y"), time_step: float = 0.0,
                 policy: SingularityPolicy | None = None, gravity_compensation: bool | None = None,
                 posture: Sequence[float] | None = None, constraint_frame: str = "world",
                 compiled: bool | None = None, held_law_state: bool = False):
        super().__init__()
        self.row = SCHEMES[check_scheme(scheme)]
        self.policy = as_policy(policy)
        self._plant = plant
        n, m = plant.num_velocities(), len(task_axes)
        self.num_joints, self.task_size = n, m
        self.task_axes = task_axis_indices(task_axes)
        self.selection = validate_projection(selection, m)
        self.moving = check_constraint_frame(constraint_frame) == "end_effector"
        S_perp = complement(self.selection)
        self.kp, self.kv = gain_matrix("kp", gains.kp, n), gain_matrix("kv", gains.kv, n)
        self._metric = joint_metric_factor(gains.metric_matrix(n))
        self._metric_inverse = None if self._metric is None else self._metric[1]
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
        self.compiled = (kernel.COMPILED if compiled is None else bool(compiled)) and not self.osc
        if self.compiled:
            self._zeros = np.zeros(2 * n)
            self._no_rotation = np.zeros(9)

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
        reference_size = 2 * n if self.row.reference == "joint" else 2 * m
        held = self.held_law_state
        layout = [("estimated_state", 2 * n), (self.row.position_reference, reference_size), ("desired_force", m),
                  ("measured_force", m), ("z_theta", 2 * n if self._null_theta else 0),
                  ("z_tau", n if self._null_tau else 0), ("force_law_integral", r if held and law.has_integral else 0),
                  ("force_law_mode", 2 if held and law.has_modes else 0)]
        self.input_layout = [(name, size) for name, size in layout if size]
        self._inputs = self.DeclareVectorInputPort("inputs", sum(size for _, size in self.input_layout))
        self._reading = None            # (context, the inputs' values) during one calculation
        slices, start = {}, 0
        for name, size in self.input_layout:
            slices[name] = _InputSlice(self, name, start, size)
            start += size
        # The state also on its own port: the kinematics (task_state, jacobian)
        # depend on it alone, as the block diagram's do.
        self._state_port = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._state, self._reference = self._state_port, slices[self.row.position_reference]
        self._desired_force, self._measured_force = slices["desired_force"], slices["measured_force"]
        self._z_theta, self._z_tau = slices.get("z_theta"), slices.get("z_tau")
        self._held_integral, self._held_mode = slices.get("force_law_integral"), slices.get("force_law_mode")
        # The arm's tree for the kernel's kinematics (None: Drake's, per tick).
        self.chain = chain_model(plant, self._frame_E) if self.compiled else None
        # The compiled tick's constants (``kernel.packed_tick``); the common
        # case — the kernel's own kinematics, the law's state held outside,
        # no inverse dynamics — reads nothing else.
        self._pack = self._tick_pack() if self.compiled else None
        self._kernel_only = (self.compiled and self.chain is not None and not self.inverse_dynamics
                             and (self.held_law_state or not (law.has_integral or law.has_modes)))
        self._empty = np.zeros(0)

        self._kinematics = self.DeclareCacheEntry(
            "kinematics", ValueProducer(allocate=lambda: AbstractValue.Make(_Kinematics(plant.CreateDefaultContext())),
                                        calc=self._calc_kinematics),
            {self._state_port.ticket()})
        self.DeclareVectorOutputPort("actuation", n, self._calc_actuation)
        if self.held_law_state:
            self.law_state_sizes = [size for size, held in ((r, self._held_integral), (2, self._held_mode))
                                    if held is not None]
            self.DeclareVectorOutputPort("actuation_and_law_state", n + sum(self.law_state_sizes),
                                         self._calc_actuation_and_law_state)
        self.DeclareVectorOutputPort("task_state", 2 * m, self._calc_task_state, {self._kinematics.ticket()})
        self.DeclareVectorOutputPort("jacobian", m * n, self._calc_jacobian, {self._kinematics.ticket()})
        if self.moving:
            self.DeclareVectorOutputPort("selection", m * m, self._calc_selection, {self._kinematics.ticket()})

    def _tick_pack(self):
        """(F, I): the packed tick's constants (``kernel.packed_tick``): the
        kernel's arguments, the arm's tree (``chain``) and the input layout."""
        n, m, law = self.num_joints, self.task_size, self.force_law
        matrices, r = self._law_matrices, law.num_directions
        chain = self.chain
        floats = {
            "S": self.selection, "S_perp": law.force_projection, "E": self._E, "W_u": matrices["W_u"],
            "W_xi": matrices["W_xi"], "W_lost": matrices["W_lost"], "E_law": matrices["E"],
            "kd": np.broadcast_to(np.asarray(matrices["kd"], dtype=float), (r,)),
            "C_desired": matrices["C_contact"][r:], "C_velocity": matrices["C_velocity"],
            "metric_inverse": np.eye(n) if self._metric is None else self._metric[1], "kp": self.kp, "kv": self.kv,
            "C_contact": matrices["C_contact"], "C_error": matrices["C_error"],
            "bound": np.broadcast_to(np.asarray(law._bound, dtype=float), (r,)),
            "real": [law.approach_speed, self.policy.rcond, self.policy.damping, self.policy.damping_threshold,
                     law.time_step, law.contact_fraction if law.has_modes else 0.0, law.contact_loss_time,
                     law.reapproach_time]}
        if chain is not None:
            count = len(chain.parent)
            floats.update({"R_PF": chain.R_PF.reshape(count, 9), "p_PF": chain.p_PF,
                           "R_MB": chain.R_MB.reshape(count, 9), "p_MB": chain.p_MB, "axis": chain.axis,
                           "mass": chain.mass, "com": chain.com, "R_BE": chain.R_BE, "p_BE": chain.p_BE,
                           "gravity": chain.gravity})
        if self.joint_damping is not None:
            floats["joint_damping"] = self.joint_damping
        if self._hold_posture is not None:
            floats["posture"] = self._hold_posture
        arrays = {"axes": self.task_axes}
        if chain is not None:
            arrays.update(parent=chain.parent, joint_type=chain.joint_type, coordinate=chain.coordinate)
        sizes = dict(self.input_layout)
        settings = {
            "n": n, "m": m, "reference_size": sizes[self.row.position_reference], "use_z_theta": self._null_theta,
            "use_z_tau": self._null_tau, "hold_self_motion": self._hold_self_motion, "held_integral": "force_law_integral" in sizes,
            "held_mode": "force_law_mode" in sizes, "rotational": self._pose_rows,
            "joint_reference": self.row.reference == "joint", "select_first": self.row.select_before_mapping,
            "force_select_first": self.row.force_path != LAW_THEN_MAPPING, "has_metric": self._metric is not None,
            "position_code": kernel.POSITION_CODES[self.row.position_mapping],
            "force_code": kernel.FORCE_CODES[self.row.force_mapping], "moving": self.moving,
            "gravity_compensation": self.gravity_compensation, "end_body": 0 if chain is None else chain.end_body,
            "has_chain": chain is not None, "has_modes": law.has_modes, "has_integral": law.has_integral,
            "split": self.inverse_dynamics}
        return kernel.pack(floats, arrays, settings)

    # One kinematics pass per context and state.
    def _calc_kinematics(self, context, value):
        k = value.get_mutable_value()
        state = self._state.Eval(context)
        if self.chain is not None:                                 # the kernel's kinematics (one call)
            k.task_state, k.J, R_WE, gravity = kernel.packed_kinematics(state, *self._pack)
            k.R_WE = R_WE if (self._pose_rows or self.moving) else None
            k.gravity = gravity if self.gravity_compensation else None
            if self.inverse_dynamics:                              # Drake's inverse dynamics reads the context
                self._plant.SetPositionsAndVelocities(k.plant_context, state)
        else:
            k.task_state, k.J, R_WE = task_kinematics(self._plant, k.plant_context, self._frame_E, self._rows,
                                                      state, self.num_joints)
            if R_WE is None and self.moving:
                R_WE = self._plant.CalcRelativeRotationMatrix(k.plant_context, self._plant.world_frame(),
                                                              self._frame_E).matrix().reshape(-1)
            k.R_WE = R_WE
            k.gravity = (-self._plant.CalcGravityGeneralizedForces(k.plant_context) if self.gravity_compensation
                         else None)
            if self.joint_damping is not None:
                k.gravity = k.gravity + self.joint_damping * state[self.num_joints:]
        if self.moving:                      # ToolFrameSelection's S_W = R S_E Rᵀ, E_W = R E_E
            R = task_rotation(self.task_axes, R_WE)
            if np.max(np.abs(R.T @ R - self._identity)) > 1e-6:
                raise RuntimeError(f"the tool frame turns the task rows {list(self.task_axes)} out of "
                                   "themselves; a tool-fixed constraint frame needs rows it maps onto themselves")
            k.rotation, k.S = R, R @ self.selection @ R.T
            k.S_perp, k.E = self._identity - k.S, R @ self._E
        else:
            k.rotation, k.S, k.S_perp, k.E = None, self.selection, self.force_law.force_projection, self._E

    def _calc_task_state(self, context, output):
        output.SetFromVector(self._kinematics.Eval(context).task_state)

    def _calc_jacobian(self, context, output):
        output.SetFromVector(self._kinematics.Eval(context).J.reshape(-1))

    def _calc_selection(self, context, output):
        output.SetFromVector(self._kinematics.Eval(context).S.reshape(-1))

    # The force law.
    def _law_input(self, context, k):
        """The force law's input [f_d; f_e; ẋ_e] (after S⊥ where the row's
        force path selects first), in the constraint frame's axes."""
        f_d = self._desired_force.Eval(context)
        m = self.task_size
        u = np.concatenate([f_d, f_d - self._measured_force.Eval(context), -k.task_state[m:]])
        if self.row.force_path != LAW_THEN_MAPPING:
            u = apply_stacked(k.S_perp, u, 3)
        return u if k.rotation is None else apply_stacked(k.rotation.T, u, 3)

    def integral(self, context) -> np.ndarray:
        law = self.force_law
        if not law.has_integral:
            return np.zeros(law.num_directions)
        if self._held_integral is not None:
            return self._held_integral.Eval(context)
        if law.discrete:
            return context.get_discrete_state(self._integral_group).CopyToVector()
        return context.get_continuous_state_vector().CopyToVector()

    def _mode_state(self, context):
        """[mode, time without contact (s)] of the force law."""
        if self._held_mode is not None:
            return self._held_mode.Eval(context)
        return context.get_discrete_state(self._mode_group).CopyToVector()

    def mode(self, context) -> int:
        if not self.force_law.has_modes:
            return CONTACT
        return _mode_of(self._mode_state(context)[0])

    def _force_command(self, context, k, u):
        mode = self.mode(context)
        if mode == REAPPROACH:
            w = reapproach_command(self._law_matrices, u, self.force_law.approach_speed)
        else:
            w = force_command(self._law_matrices, u, self.integral(context), mode == LOST)
        return w if k.rotation is None else k.rotation @ w

    def _step_mode(self, context):
        """(mode, time without contact, contact fraction) the law's step
        starts from (CONTACT, 0, 0 without contact modes)."""
        if not self.force_law.has_modes:
            return CONTACT, 0.0, 0.0
        mode, without = self._mode_state(context)
        return _mode_of(mode), without, self.force_law.contact_fraction

    def next_law_state(self, context, u=None):
        """(ξ, mode, time without contact) one period on: the force law's
        zero-order-hold step (``force_law_step``) from ``context``; u: the
        law's input if already computed (the compiled tick computes it
        itself)."""
        law = self.force_law
        if self.compiled:
            return self._compiled(context)[1:]
        mode, without, fraction = self._step_mode(context)
        if u is None:
            u = self._law_input(context, self._kinematics.Eval(context))
        return force_law_step(self._law_matrices, law._bound, law.time_step, fraction, law.contact_loss_time, u,
                              self.integral(context), mode, without, law.reapproach_time)

    def _update(self, context, discrete_state):
        law = self.force_law
        integral, mode, without = self.next_law_state(context)
        if law.has_integral:
            discrete_state.get_mutable_vector(self._integral_group).SetFromVector(integral)
        if law.has_modes:
            discrete_state.get_mutable_vector(self._mode_group).SetFromVector([float(mode), float(without)])

    def DoCalcTimeDerivatives(self, context, derivatives):
        if self.force_law.has_integral and not self.force_law.discrete:
            u = self._law_input(context, self._kinematics.Eval(context))
            derivatives.get_mutable_vector().SetFromVector(self._law_matrices["C_error"] @ u)

    # The whole law.
    def _position_error(self, context, k):
        reference = self._reference.Eval(context)
        if self.row.reference == "joint":
            return reference - self._state.Eval(context)
        if self._pose_rows:
            return pose_error(reference, k.task_state, k.R_WE, self.task_axes)
        return reference - k.task_state

    def torque(self, context) -> np.ndarray:
        """τ: the scheme's law at ``context`` (N·m; the ``actuation`` output)."""
        return self.torque_and_law_input(context)[0]

    def torque_and_law_input(self, context):
        """(τ, u): the scheme's law at ``context`` and the force law's input
        u (``_law_input``), which its discrete step reads."""
        if self.compiled:
            return self._compiled(context)[0], None
        k = self._kinematics.Eval(context)
        n, J, row = self.num_joints, k.J, self.row
        error = self._position_error(context, k)
        if row.select_before_mapping:
            error = apply_stacked(k.S, error, 2)
        u = self._law_input(context, k)
        w = self._force_command(context, k, u)
        if self.osc:
            law = self.operational_space_law
            state = self._state.Eval(context)
            M = self._plant.CalcMassMatrix(k.plant_context)
            tau = operational_space_torque(M, J, k.S, law.K, law.D, error, w,
                                           decoupling=law.options.inertial_decoupling, policy=law.inertia_policy,
                                           posture=law.posture, state=state, posture_gains=law.posture_gains)
        else:
            factors = JacobianFactorization(J, self._metric_inverse)
            mapping = row.position_mapping
            if mapping == "selected_pseudoinverse":
                G = factors.selected_inverse(k.E, self.policy)
            elif mapping == "jacobian_inverse":
                G = factors.inverse(self.policy)
            elif mapping == "zhang_paul":
                G = factors.inverse(self.policy) @ (k.S @ J)
            else:
                raise NotImplementedError(f"the fused engine has no position mapping {mapping!r}")
            selected = apply_stacked(G, error, 2)
            N = (factors.null_space(self.policy) if (self._null_theta or self._null_tau or self._hold_self_motion)
                 else None)
            if self._null_theta:
                selected = selected + apply_stacked(N, self._z_theta.Eval(context), 2)
            elif self._hold_self_motion:
                state = self._state.Eval(context)
                q, v = state[:self.num_joints], state[self.num_joints:]
                hold = np.zeros_like(q) if self._hold_posture is None else self._hold_posture - q
                selected = selected + apply_stacked(N, np.concatenate([hold, -v]), 2)
            tau = self._inverse_dynamics(k, self.kp @ selected[:n] + self.kv @ selected[n:])
            if row.force_mapping == "jacobian_transpose":
                tau = tau + J.T @ w
            elif row.force_mapping == "force":
                tau = tau + (k.S_perp @ J).T @ w
            if self._null_tau:
                tau = tau + N @ self._z_tau.Eval(context)
        if k.gravity is not None:
            tau = tau + k.gravity
        return tau, u

    def _compiled(self, context):
        """(τ, ξ⁺, mode⁺, time without contact⁺) through ``_packed_tick``
        (Drake's inverse dynamics applied to its a where the gains ask for
        it); ξ⁺ zeros without an integral, the mode CONTACT without modes."""
        out, n, law = self._packed_tick(context), self.num_joints, self.force_law
        if self.inverse_dynamics:
            tau, out = self._inverse_dynamics(self._kinematics.Eval(context), out[:n]) + out[n:2 * n], out[2 * n:]
        else:
            tau, out = out[:n], out[n:]
        r = law.num_directions if law.has_integral else 0
        integral = out[:r] if law.has_integral else np.zeros(law.num_directions)
        mode, without = (_mode_of(out[r]), float(out[r + 1])) if law.has_modes else (CONTACT, 0.0)
        return tau, integral, mode, without

    def _inverse_dynamics(self, k, a):
        """τ = M(θ) a + C(θ, θ̇)θ̇ − τ_g(θ) (Drake's ``InverseDynamics``) with
        inverse dynamics, else a itself (the position law's torque)."""
        if not self.inverse_dynamics:
            return a
        forces = MultibodyForces(self._plant)
        self._plant.CalcForceElementsContribution(k.plant_context, forces)
        return self._plant.CalcInverseDynamics(k.plant_context, a, forces)

    def _packed_tick(self, context) -> np.ndarray:
        """``kernel.packed_tick`` at ``context``: [τ (or a, τ_rest); the law's
        next state]; the kinematics the kernel's own (``chain``) or else
        Drake's, from the cache entry; the law's state from the held inputs
        or else from this system's own state."""
        if self._kernel_only:
            return kernel.packed_tick(self._inputs.Eval(context), self._empty, self._empty, *self._pack)
        if self.chain is None:
            k = self._kinematics.Eval(context)
            kinematics = np.concatenate([k.task_state, k.J.reshape(-1),
                                         self._no_rotation if k.R_WE is None else k.R_WE,
                                         self._zeros[:self.num_joints] if k.gravity is None else k.gravity])
        else:
            kinematics = self._empty
        law = self.force_law
        if self.held_law_state or not (law.has_integral or law.has_modes):
            law_state = self._empty
        else:
            law_state = np.concatenate([self.integral(context),
                                        self._mode_state(context) if law.has_modes else (0.0, 0.0)])
        return kernel.packed_tick(self._inputs.Eval(context), kinematics, law_state, *self._pack)

    def _calc_actuation(self, context, output):
        if self._kernel_only and not self.held_law_state:          # a stateless law: the call gives τ alone
            output.SetFromVector(self._packed_tick(context))
            return
        if self.compiled:
            output.SetFromVector(self._compiled(context)[0])
            return
        self._reading = (context, self._inputs.Eval(context))
        try:
            output.SetFromVector(self.torque(context))
        finally:
            self._reading = None

    def _calc_actuation_and_law_state(self, context, output):
        """[τ; ξ⁺; mode⁺, time without contact⁺]: τ at ``context`` and the
        force law's state one period on (``next_law_state``), from one
        evaluation of the law."""
        if self.compiled and not self.inverse_dynamics:   # one kernel call: τ and the law's next state
            output.SetFromVector(self._packed_tick(context))
            return
        self._reading = (context, self._inputs.Eval(context))
        try:
            self._calc_law_outputs(context, output)
        finally:
            self._reading = None

    def _calc_law_outputs(self, context, output):
        """``actuation_and_law_state`` through numpy (or the kernel with
        Drake's inverse dynamics), the inputs read once."""
        if self.compiled:           # one kernel call, then Drake's inverse dynamics
            tau, integral, mode, without = self._compiled(context)
        else:
            tau, u = self.torque_and_law_input(context)
            integral, mode, without = self.next_law_state(context, u)
        parts = [tau]
        if self._held_integral is not None:
            parts.append(integral)
        if self._held_mode is not None:
            parts.append((float(mode), float(without)))
        output.SetFromVector(np.concatenate(parts))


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
        if controller.held_law_state:
            n = controller.num_joints
            split = builder.AddSystem(Demultiplexer([n, *controller.law_state_sizes]))
            split.set_name("law_state_split")
            builder.Connect(controller.GetOutputPort("actuation_and_law_state"), split.get_input_port())
            held = [name for name in ("force_law_integral", "force_law_mode") if name in port_of]
            for i, name in enumerate(held):
                hold = builder.AddSystem(ZeroOrderHold(controller.force_law.time_step, port_of[name].size()))
                hold.set_name(f"{name}_hold")
                builder.Connect(split.get_output_port(i + 1), hold.get_input_port())
                builder.Connect(hold.get_output_port(), port_of[name])
                self._holds.append(hold)
            builder.ExportOutput(split.get_output_port(0), "actuation")
        else:
            builder.ExportOutput(controller.GetOutputPort("actuation"), "actuation")
        for name, port in port_of.items():
            if name not in ("force_law_integral", "force_law_mode"):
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
