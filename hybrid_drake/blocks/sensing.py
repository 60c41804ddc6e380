"""Force sensing from Drake's own ports: a wrist force/torque sensor, or
joint-torque sensing (the arm's external wrench from its joints).

Two sensors (``SensorOptions.kind``), both through the same C++ filter and
with the same faults:

* ``wrist`` (``WristForceTorqueSensor``), below;
* ``joint-torque`` (``JointTorqueForceEstimator``): the plant's generalized
  contact forces τ_c (``get_generalized_contact_forces_output_port``, C++,
  scalar-convertible) mapped to the tool as the Panda and the iiwa estimate
  their external wrench, f = −(Jᵀ)⁺ τ_c with J the controller's task
  Jacobian (see that block).

The tool is its own body C, welded to the arm's end-effector frame; the
weld's reaction wrench (``MultibodyPlant.get_reaction_forces_output_port``,
C++ and scalar-convertible) is what a wrist F/T sensor measures.  Drake
reports it as F_CJc_Jc: the spatial force the parent (the arm) applies to the
*child* body C (the tool), at the weld's child frame Jc, in Jc's axes.  The
sensor block turns it into the wrench the tool exerts on the environment, at
Jc's origin (the tool point) in world axes, [moment; force] (Drake's spatial
order), with the tool's weight tared as an F/T sensor's is.  At rest the
tool's balance, F_joint + F_weight + F_env = 0, gives the wrench on the
environment −F_env = F_joint + F_weight:

    f_E = R_WJc f_CJc_Jc + m g,
    τ_E = R_WJc τ_CJc_Jc + p_JcScm_W × m g,

with g the plant's gravity (``plant.gravity_field().gravity_vector()``, zero
if gravity is disabled for the tool's model instance) and p_JcScm the tool's
centre of mass from Jc, so a tool whose mass is off the sensor point has its
weight's moment tared too.  In motion the sensor also reads the tool's
inertial force, m a_Scm (as a real F/T sensor does).  Its ``task_axes`` rows
(moments for rotational rows, forces for translational ones) feed the
controller.

The sensor's bandwidth is a first-order filter of time constant τ_s, a
Drake ``LinearSystem`` (C++):

* continuous (time_step 0): ḟ_m = (f − f_m)/τ_s.  It is also what keeps the
  continuous loop causal (the reaction force depends directly on the
  actuation).
* discrete, period h: its zero-order-hold form, the one rule every block's
  discrete form follows, f_m ← a f_m + (1 − a) f with a = e^(−h/τ_s).

A sampled sensor can add a constant bias, Gaussian noise (Drake's
``RandomSource``, seeded once through the diagram's random context, see
``seed_sensor_noise``) and dropouts (time intervals during which the filter
holds its last value: the sample is replaced by the filter's own output),
and its reading can reach the controller k periods late (``SensorDelay``: a
shift register after the filter, k·m discrete states the analysis sees;
a dropout then holds what the controller reads, k periods later).
``SensorFaults`` is the plain description of those faults a command sets.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform_
from pydrake.multibody.math import SpatialForce_
from pydrake.systems.framework import DiagramBuilder, LeafSystem_
from pydrake.systems.primitives import LinearSystem, RandomSource
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake.blocks._template import SCALAR_TYPES
from hybrid_drake.blocks.kinematics import task_axis_indices
from hybrid_drake.blocks.pseudoinverse import DEFAULT_RCOND, pseudoinverse


SENSORS = ("wrist", "joint-torque")


def check_sensor(kind: str) -> str:
    """``kind`` if it names a sensor (``SENSORS``), else ValueError (one line)."""
    if kind not in SENSORS:
        raise ValueError(f"unknown sensor {kind!r}; choose one of {', '.join(SENSORS)}")
    return kind


@dataclass
class SensorOptions:
    """Force sensor settings.  kind: ``wrist`` (the weld's reaction) or
    ``joint-torque`` (−(Jᵀ)⁺ τ_c, see the module doc); time_constant (s) > 0; noise_std (N) and bias
    (N, one per task axis or a scalar) need a sampled sensor; dropouts is a
    list of (start, end) times (s) with the output held; seed for the noise;
    delay_steps: the periods the filtered reading takes to reach the
    controller (``SensorDelay``, a sampled sensor's)."""

    time_constant: float = 2e-3
    noise_std: float = 0.0
    bias: float | Sequence[float] = 0.0
    dropouts: Sequence[tuple[float, float]] = field(default_factory=tuple)
    seed: int = 0
    kind: str = "wrist"
    delay_steps: int = 0

    def validate(self, sampled: bool) -> None:
        check_sensor(self.kind)
        if not (np.isfinite(self.time_constant) and self.time_constant > 0):
            raise ValueError(f"sensor time constant must be > 0 s, got {self.time_constant}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f"sensor noise must be >= 0 N, got {self.noise_std}")
        if not np.all(np.isfinite(np.asarray(self.bias, dtype=float))):
            raise ValueError("sensor bias must be finite")
        for start, end in self.dropouts:
            if not (0 <= start <= end):
                raise ValueError(f"sensor dropout ({start}, {end}) is not an interval of times >= 0")
        if not (isinstance(self.delay_steps, (int, np.integer)) and self.delay_steps >= 0):
            raise ValueError(f"sensor delay must be a whole number of periods >= 0, got {self.delay_steps!r}")
        if (self.has_faults or self.delay_steps) and not sampled:
            raise ValueError("sensor noise, bias, dropouts and delay need a sampled sensor (period > 0)")

    @property
    def has_faults(self) -> bool:
        return bool(self.noise_std > 0 or np.any(np.asarray(self.bias, dtype=float) != 0) or len(self.dropouts) > 0)


def filter_pole(period: float, time_constant: float) -> float:
    """a = e^(−h/τ): the zero-order-hold pole of ḟ_m = (f − f_m)/τ."""
    return math.exp(-period / time_constant)


def SensorFilter(size: int, time_constant: float, period: float = 0.0):
    """The first-order sensor filter as a Drake ``LinearSystem``: continuous
    for ``period`` = 0, else its zero-order-hold discretization."""
    I = np.eye(size)
    if period > 0:
        a = filter_pole(period, time_constant)
        system = LinearSystem(a * I, (1.0 - a) * I, I, 0 * I, period)
    else:
        system = LinearSystem(-I / time_constant, I / time_constant, I, 0 * I)
    system.set_name("sensor_filter")
    return system


def SensorDelay(size: int, steps: int, period: float):
    """A delay of ``steps`` periods as a Drake ``LinearSystem`` (C++): a
    shift register of ``steps`` samples of ``size`` values, x = [u(n−k), …,
    u(n−1)], y(n) = u(n−k), x⁺ = [u(n−k+1), …, u(n)]: k·size discrete
    states, each |z| = 0.  (Drake's ``DiscreteTimeDelay`` fed by the filter's
    discrete output at the same period reads it one period late and holds
    (k+1)·size states.)"""
    if steps < 1 or period <= 0:
        raise ValueError(f"a sensor delay needs steps >= 1 and a period > 0, got {steps}, {period}")
    n = steps * size
    A = np.eye(n, k=size)                  # the block shift: x[i] ← x[i+1]
    B = np.zeros((n, size))
    B[n - size:] = np.eye(size)            # the newest sample enters last
    C = np.zeros((size, n))
    C[:, :size] = np.eye(size)             # the oldest leaves
    system = LinearSystem(A, B, C, np.zeros((size, size)), period)
    system.set_name("sensor_delay")
    return system


def AddSensorDelay(builder: DiagramBuilder, source, options: SensorOptions, period: float):
    """(reading port, delay system or None): ``source`` (the filter's
    output port) delayed by ``options.delay_steps`` periods, or ``source``
    itself without a delay.  What the controller reads, and the loop
    exports as ``measured_force``."""
    if not options.delay_steps:
        return source, None
    delay = builder.AddSystem(SensorDelay(source.size(), int(options.delay_steps), period))
    builder.Connect(source, delay.get_input_port())
    return delay.get_output_port(), delay


@dataclass(frozen=True)
class SensorFaults:
    """The sensor's faults as plain data (what the command line sets, what a
    run records): ``bias`` (N) added along the task's press direction n
    (the sensor reads f + bias n, so the arm presses ``bias`` less);
    ``noise_std`` (N) Gaussian noise per task axis; ``dropouts`` ((t0, t1),
    ...) (s) with the reading held; ``delay_steps`` periods late."""

    bias: float = 0.0
    noise_std: float = 0.0
    dropouts: tuple = ()
    delay_steps: int = 0

    @property
    def present(self) -> bool:
        """Any fault at all."""
        return bool(self.bias or self.noise_std or self.dropouts or self.delay_steps)

    def apply(self, options: SensorOptions, normal) -> SensorOptions:
        """``options`` (a task's own: its scenario's) given these faults;
        ``normal`` the task's press direction (task rows)."""
        options.bias = self.bias * np.asarray(normal, dtype=float)
        options.noise_std, options.dropouts = float(self.noise_std), tuple(tuple(d) for d in self.dropouts)
        options.delay_steps = int(self.delay_steps)
        return options

    def linear(self) -> "SensorFaults":
        """The faults a linearization at rest sees: the bias (a constant) and
        the delay (states); noise (zero mean) and dropouts (events in time)
        are not."""
        return dataclasses.replace(self, noise_std=0.0, dropouts=())

    def to_json(self) -> dict:
        return {"bias": self.bias, "noise_std": self.noise_std,
                "dropouts": [list(d) for d in self.dropouts], "delay_steps": self.delay_steps}


def tool_wrench(F_CJc_Jc, R_WJc, weight_W, p_JcScm_Jc) -> np.ndarray:
    """[moment; force] (N·m, N) that the tool exerts on the environment, at
    Jc's origin, world axes, the tool's weight tared (module doc):
    [R_WJc τ + p_JcScm_W × W; R_WJc f + W], p_JcScm_W = R_WJc p_JcScm_Jc.

    F_CJc_Jc: Drake's weld reaction on the child (tool) body at Jc, in Jc;
    R_WJc: Jc's orientation in the world; weight_W: the tool's weight m g
    (N, world; three floats); p_JcScm_Jc: its centre of mass from Jc's
    origin (m, in Jc's axes)."""
    # One product R [τ f p] (p in Jc's axes when p_JcScm_W is None: the
    # sensor's own, constant), then p × W and + W in float arithmetic (each
    # numpy call costs ~1 µs in the 1 kHz loop, np.cross ~10).
    coeffs = F_CJc_Jc.get_coeffs()
    columns = np.empty((3, 3), dtype=coeffs.dtype)          # float, or AutoDiffXd objects
    columns[:, :2] = coeffs.reshape(2, 3).T
    columns[:, 2] = p_JcScm_Jc
    (tx, fx, px), (ty, fy, py), (tz, fz, pz) = (R_WJc @ columns).tolist()
    wx, wy, wz = weight_W
    return np.array([tx + py * wz - pz * wy, ty + pz * wx - px * wz, tz + px * wy - py * wx,
                     fx + wx, fy + wy, fz + wz])


def tool_wrench_floats(F, R, weight_W, p_JcScm_Jc) -> list:
    """``tool_wrench`` in float arithmetic on lists (the 1 kHz loop's form:
    no numpy call): F = [τ; f] of F_CJc_Jc, R = R_WJc as three rows."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    t0, t1, t2, f0, f1, f2 = F
    p0, p1, p2 = p_JcScm_Jc
    wx, wy, wz = weight_W
    px, py, pz = r00 * p0 + r01 * p1 + r02 * p2, r10 * p0 + r11 * p1 + r12 * p2, r20 * p0 + r21 * p1 + r22 * p2
    return [r00 * t0 + r01 * t1 + r02 * t2 + py * wz - pz * wy, r10 * t0 + r11 * t1 + r12 * t2 + pz * wx - px * wz,
            r20 * t0 + r21 * t1 + r22 * t2 + px * wy - py * wx, r00 * f0 + r01 * f1 + r02 * f2 + wx,
            r10 * f0 + r11 * f1 + r12 * f2 + wy, r20 * f0 + r21 * f1 + r22 * f2 + wz]


def tool_weight(plant, tool_body) -> np.ndarray:
    """m g (N, world): the tool's weight in ``plant``'s gravity field, zero
    where gravity is disabled for the tool's model instance."""
    field = plant.gravity_field()
    if not field.is_enabled(tool_body.model_instance()):
        return np.zeros(3)
    return tool_body.default_mass() * np.asarray(field.gravity_vector(), dtype=float).reshape(3)


def faulted_sample(sensor, context):
    """``sensor_sample`` of a sensor block (its ``contact_force`` port's
    reading, its bias, noise and held inputs, its dropouts at the context's
    time): what either sensor's ``sample`` port gives the filter."""
    t = context.get_time()
    dropped = any(start <= t < end for start, end in sensor.options.dropouts)
    noise = sensor._noise.Eval(context) if sensor._noise is not None else None
    held = sensor._held.Eval(context) if sensor._held is not None else None
    return sensor_sample(sensor._force.Eval(context), sensor._bias, sensor.options.noise_std, noise, held, dropped)


def sensor_sample(force, bias, noise_std: float, noise, held, dropped: bool):
    """What the filter receives: the force plus bias and noise, or, during a
    dropout, the filter's own output (so it holds)."""
    if dropped:
        return held
    sample = force + bias
    if noise_std > 0:
        sample = sample + noise_std * noise
    return sample


@TemplateSystem.define("WristForceTorqueSensor_", T_list=SCALAR_TYPES)
def WristForceTorqueSensor_(T):
    class Impl(LeafSystem_[T]):
        """The wrench the tool exerts on the environment, from the weld's
        reaction (see the module doc).

        .. pydrake_system::

            name: WristForceTorqueSensor
            input_ports:
            - reaction_forces
            - body_poses
            - noise (with noise)
            - held_force (with dropouts)
            output_ports:
            - wrench
            - contact_force
            - sample

        ``wrench`` (6) is [moment; force]; ``contact_force`` its task rows
        (the true force, for logging and, without faults, the filter's
        input); ``sample`` (with faults only) what the filter gets.
        """

        def _construct(self, weld_index: int, tool_body_index: int, weight_W=(0.0, 0.0, 0.0),
                       p_CScm_C=(0.0, 0.0, 0.0), R_CJc=None, p_CJc_C=(0.0, 0.0, 0.0), task_axes=("x", "y"),
                       options: SensorOptions | None = None, converter=None):
            """weld_index: the weld's entry in the reaction port (its
            ordinal among the plant's joints); tool_body_index: the tool body C's
            ``BodyIndex`` (its entry in ``body_poses``); weight_W: the
            tool's weight m g (N, world, ``tool_weight``); p_CScm_C: its
            centre of mass in C (m); R_CJc, p_CJc_C: the weld's child frame
            Jc in C (None: Jc = C)."""
            LeafSystem_[T].__init__(self, converter)
            self.weld_index, self.tool_body_index = int(weld_index), int(tool_body_index)
            self.weight_W = np.asarray(weight_W, dtype=float).reshape(3).copy()
            self.p_CScm_C = np.asarray(p_CScm_C, dtype=float).reshape(3).copy()
            self.R_CJc = np.eye(3) if R_CJc is None else np.asarray(R_CJc, dtype=float).reshape(3, 3).copy()
            self.p_CJc_C = np.asarray(p_CJc_C, dtype=float).reshape(3).copy()
            self._p_JcScm_Jc = self.R_CJc.T @ (self.p_CScm_C - self.p_CJc_C)
            self._p_JcScm_list = tuple(float(p) for p in self._p_JcScm_Jc)
            self._Jc_is_C = bool(np.array_equal(self.R_CJc, np.eye(3)))
            self._float = T is float
            self._weight = tuple(float(w) for w in self.weight_W)
            self.task_axes = task_axis_indices(task_axes)
            self.options = options or SensorOptions()
            m = len(self.task_axes)
            self._rows = list(self.task_axes)          # [moment; force] is Drake's spatial order, as the task rows
            self._bias = np.broadcast_to(np.asarray(self.options.bias, dtype=float), (m,)).copy()
            self._reaction = self.DeclareAbstractInputPort("reaction_forces",
                                                           AbstractValue.Make([SpatialForce_[T]()]))
            self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform_[T]()]))
            self._noise = self.DeclareVectorInputPort("noise", m) if self.options.noise_std > 0 else None
            self._held = self.DeclareVectorInputPort("held_force", m) if self.options.dropouts else None
            self._faults = self.options.has_faults
            self._wrench = self.DeclareVectorOutputPort("wrench", 6, self._calc_wrench)
            self._force = self.DeclareVectorOutputPort("contact_force", m, self._calc_force)
            if self._faults:        # without faults the filter reads contact_force itself
                self.DeclareVectorOutputPort("sample", m, self._calc_sample, {self.all_sources_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.weld_index, other.tool_body_index, other.weight_W, other.p_CScm_C,
                            other.R_CJc, other.p_CJc_C, other.task_axes, other.options, converter=converter)

        def wrench(self, context):
            F = self._reaction.Eval(context)[self.weld_index]
            R_WC = self._poses.Eval(context)[self.tool_body_index].rotation().matrix()
            return tool_wrench(F, R_WC if self._Jc_is_C else R_WC @ self.R_CJc, self._weight, self._p_JcScm_Jc)

        def _calc_wrench(self, context, output):
            output.SetFromVector(self.wrench(context))

        def _calc_force(self, context, output):
            # From the inputs, not through the wrench port: one Python calculation per tick.
            if self._float:
                F = self._reaction.Eval(context)[self.weld_index]
                R_WC = self._poses.Eval(context)[self.tool_body_index].rotation().matrix()
                wrench = tool_wrench_floats(F.get_coeffs().tolist(), (R_WC if self._Jc_is_C else R_WC @ self.R_CJc)
                                            .tolist(), self._weight, self._p_JcScm_list)
                output.SetFromVector([wrench[i] for i in self._rows])
                return
            output.SetFromVector(self.wrench(context)[self._rows])

        def _calc_sample(self, context, output):
            output.SetFromVector(faulted_sample(self, context))

    return Impl


WristForceTorqueSensor = WristForceTorqueSensor_[None]


def AddForceSensor(builder: DiagramBuilder, plant, weld, tool_body, task_axes, options: SensorOptions,
                   period: float, extra_load=None):
    """Adds the wrist F/T sensor on ``weld`` (whose child is ``tool_body``),
    its filter and (if asked) its noise source to ``builder``; returns
    (sensor, filter).  The tool's weight is read from ``plant`` (its gravity
    field, the tool's mass and centre of mass), so ``plant`` is finalized or
    at least holds its final gravity and tool inertia.  ``measured_force`` is the
    filter's output, ``contact_force`` the sensor's.  ``extra_load``: (mass
    kg, centre of mass m in the tool body's frame) of what else the tare
    removes (an identified payload), beside the tool body's own mass."""
    options.validate(period > 0)
    if weld.child_body().index() != tool_body.index():
        raise ValueError(f"the force sensor's weld {weld.name()!r} must have the tool {tool_body.name()!r} "
                         f"as its child body")
    X_CJc = weld.frame_on_child().GetFixedPoseInBodyFrame()
    # The reaction port lists the plant's joints in index order; a joint
    # removed before finalizing (a locked one, hybrid_drake.models.weld_joint)
    # leaves a gap in the indices, not in the list.
    ordinal = sorted(int(j) for j in plant.GetJointIndices()).index(int(weld.index()))
    weight, com = tool_weight(plant, tool_body), np.asarray(tool_body.default_com(), dtype=float).reshape(3)
    if extra_load is not None and extra_load[0] > 0:      # the tool and the payload as one body
        mass, extra = float(tool_body.default_mass()), float(extra_load[0])
        com = (mass * com + extra * np.asarray(extra_load[1], dtype=float)) / (mass + extra)
        weight = weight * (mass + extra) / mass
    sensor = builder.AddSystem(WristForceTorqueSensor(
        ordinal, int(tool_body.index()), weight, com, X_CJc.rotation().matrix(), X_CJc.translation(), task_axes,
        options))
    sensor.set_name("force_sensor")
    builder.Connect(plant.get_reaction_forces_output_port(), sensor.GetInputPort("reaction_forces"))
    builder.Connect(plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    return sensor, _add_filter_and_faults(builder, sensor, len(task_axes), options, period)


@TemplateSystem.define("JointTorqueForceEstimator_", T_list=SCALAR_TYPES)
def JointTorqueForceEstimator_(T):
    class Impl(LeafSystem_[T]):
        """Joint-torque force sensing: the force the tool exerts on the
        environment along the task axes, estimated from the generalized
        contact forces τ_c (N·m, the arm's joints) as the Panda and the iiwa
        estimate their external wrench:

            f = −(Jᵀ)⁺ τ_c,

        with J (m x n) the controller's task Jacobian at the measured state
        (the loop's ``jacobian``, world axes, the tool point, [ω; v] rows) and
        (Jᵀ)⁺ the Moore–Penrose pseudoinverse (``pseudoinverse``, undamped,
        AutoDiff-exact).  τ_c = J_Cᵀ F_C sums every contact on the arm's
        bodies (the tool's and any link's); gravity, inertia and the motors
        are not in it, so nothing is tared.  With a single contact on the
        tool whose wrench lies in the task rows the estimate is exact, static
        or moving; a contact moment outside the task rows (friction at the
        sphere's rim) or a contact on a link leaks into f through (Jᵀ)⁺.

        .. pydrake_system::

            name: JointTorqueForceEstimator
            input_ports:
            - generalized_contact_forces
            - jacobian
            - noise (with noise)
            - held_force (with dropouts)
            output_ports:
            - contact_force
            - sample

        ``contact_force`` (m) is the estimate (the filter's input without
        faults); ``sample`` (with faults only) what the filter gets, as the
        wrist sensor's (``sensor_sample``).
        """

        def _construct(self, num_joints: int, task_axes=("x", "y"), options: SensorOptions | None = None,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.num_joints = int(num_joints)
            self.task_axes = task_axis_indices(task_axes)
            self.options = options or SensorOptions(kind="joint-torque")
            m = len(self.task_axes)
            self._bias = np.broadcast_to(np.asarray(self.options.bias, dtype=float), (m,)).copy()
            self._torque = self.DeclareVectorInputPort("generalized_contact_forces", self.num_joints)
            self._jacobian = self.DeclareVectorInputPort("jacobian", m * self.num_joints)
            self._noise = self.DeclareVectorInputPort("noise", m) if self.options.noise_std > 0 else None
            self._held = self.DeclareVectorInputPort("held_force", m) if self.options.dropouts else None
            self._force = self.DeclareVectorOutputPort("contact_force", m, self._calc_force)
            if self.options.has_faults:
                self.DeclareVectorOutputPort("sample", m, self._calc_sample, {self.all_sources_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.num_joints, other.task_axes, other.options, converter=converter)

        def estimate(self, context):
            m = len(self.task_axes)
            J = self._jacobian.Eval(context).reshape(m, self.num_joints)
            return -joint_torque_wrench(J, self._torque.Eval(context))

        def _calc_force(self, context, output):
            output.SetFromVector(self.estimate(context))

        def _calc_sample(self, context, output):
            output.SetFromVector(faulted_sample(self, context))

    return Impl


JointTorqueForceEstimator = JointTorqueForceEstimator_[None]


def joint_torque_wrench(J, tau):
    """(Jᵀ)⁺ τ: the task wrench whose joint torques Jᵀ f best match τ (least
    squares; the Moore–Penrose pseudoinverse's, ``pseudoinverse`` undamped).
    Float, well conditioned (σ_min²/σ_max² of J Jᵀ provably above the
    pseudoinverse's rank threshold, from det(JJᵀ)/tr(JJᵀ)^m, which bounds
    it from below): the normal equations (J Jᵀ) f = J τ, a fifth of the
    SVD's cost in the 1 kHz loop; otherwise, and for AutoDiffXd, the
    pseudoinverse."""
    J = np.asarray(J)
    if J.dtype == np.float64:
        A = J @ J.T
        m = A.shape[0]
        trace = float(np.trace(A))
        if trace > 0 and np.linalg.det(A) > (DEFAULT_RCOND ** 2) * (trace ** m):
            return np.linalg.solve(A, J @ tau)
    return pseudoinverse(J.T) @ tau


def _add_filter_and_faults(builder: DiagramBuilder, sensor, m: int, options: SensorOptions, period: float):
    """The sensor's C++ filter (fed its ``sample`` with faults, else its
    ``contact_force``), its noise source and its dropout hold; the filter."""
    filt = builder.AddSystem(SensorFilter(m, options.time_constant, period))
    builder.Connect(sensor.GetOutputPort("sample" if options.has_faults else "contact_force"), filt.get_input_port())
    if options.noise_std > 0:
        noise = builder.AddSystem(RandomSource(RandomDistribution.kGaussian, m, period))
        noise.set_name("sensor_noise")
        builder.Connect(noise.get_output_port(), sensor.GetInputPort("noise"))
    if options.dropouts:
        builder.Connect(filt.get_output_port(), sensor.GetInputPort("held_force"))
    return filt


def AddJointTorqueSensor(builder: DiagramBuilder, plant, model_instance, jacobian_port, task_axes,
                         options: SensorOptions, period: float):
    """Adds joint-torque sensing (``JointTorqueForceEstimator``) of the arm
    ``model_instance`` of ``plant`` (finalized), reading J from
    ``jacobian_port`` (the controller's ``jacobian``), its filter and faults
    to ``builder``; returns (sensor, filter), named as the wrist sensor's."""
    options.validate(period > 0)
    n = plant.num_velocities(model_instance)
    sensor = builder.AddSystem(JointTorqueForceEstimator(n, task_axes, options))
    sensor.set_name("force_sensor")
    if jacobian_port.size() != len(task_axes) * n:
        raise ValueError(f"the joint-torque sensor needs a {len(task_axes)} x {n} Jacobian, "
                         f"got {jacobian_port.size()} entries")
    builder.Connect(plant.get_generalized_contact_forces_output_port(model_instance),
                    sensor.GetInputPort("generalized_contact_forces"))
    builder.Connect(jacobian_port, sensor.GetInputPort("jacobian"))
    return sensor, _add_filter_and_faults(builder, sensor, len(task_axes), options, period)


def seed_sensor_noise(diagram, context, seed: int) -> None:
    """Seeds every random source of ``diagram`` in ``context`` from one
    generator (the same seed gives the same noise)."""
    diagram.SetRandomContext(context, RandomGenerator(int(seed)))
