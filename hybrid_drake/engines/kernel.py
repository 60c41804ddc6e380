"""The fused engine's law: one source, compiled by numba where it is installed.

The functions live in three modules: this one (the force law, joint-torque
sensing, the packed tick and the variants), ``kernel_linalg`` (the SVD,
the products, the singular gains, the joint-PD law) and
``kernel_kinematics`` (rotations, the tool frame, the arm's tree); this
module imports them all, and ``variant`` binds every one of them into one
namespace, so each calls the others by name in either variant.

Every fused controller ticks through ``packed_tick``: the arm's kinematics
from its tree (``chain_kinematics``) or the caller's (Drake's), the pose
error, the force law's command and its step (``law_terms``,
``force_law_step``), and ``joint_law``: the position mapping, the
null-space projector, the PD law and the force mapping, from one
factorisation of B = J R⁻¹ — one call per tick from one input vector and
two constant arrays (``pack``).  The functions exist once and run two ways
(``variant``):

* ``NUMBA``: compiled by numba (``pip install .[fast]``), on first use
  (``cache=True``: later processes load it from numba's cache); the SVD is
  a one-sided (Hestenes) Jacobi SVD written for the kernel
  (``jacobi_svd``): for the small matrices of a Jacobian (m ≤ 6 rows) it
  costs a few µs compiled, against ~10–20 µs for a LAPACK call through
  numba, and it is accurate to round-off relative to σ_max (small singular
  values included);
* ``PYTHON``: the same functions as plain Python, where the loops written
  for numba (``jacobi_svd``, the products ``_mm``, ``_mv``, ``_dot``,
  ``_product``) are numpy's equivalents, and the pack's fields are unpacked
  once (``prepare``): the same results to round-off, slower.

``COMPILED`` says which the module's own names (and the fused engine, by
default) use: numba where it is importable, unless the environment sets
``HYBRID_DRAKE_NUMBA=0`` (then ``PYTHON``, even where numba is installed:
how the tests and benchmarks run the plain path).  Both give the block
diagram's law (tests/test_engines.py, each case with each variant).
"""

from __future__ import annotations

import hashlib
import math
import os
import types
from pathlib import Path

import numpy as np

from hybrid_drake.engines.kernel_kinematics import (  # noqa: F401  (the kernel's functions, one namespace)
    PRISMATIC, REVOLUTE, WELD, _axis_rotation, _compose, chain_kinematics, rotation_matrix, rotation_vector,
    task_state_of, tool_frame)
from hybrid_drake.engines.kernel_linalg import (  # noqa: F401
    _SWEEPS, FORCE, FORCE_CODES, JACOBIAN_INVERSE, JACOBIAN_TRANSPOSE, NO_FORCE_MAPPING, POSITION_CODES,
    SELECTED_PSEUDOINVERSE, ZHANG_PAUL, _dot, _jacobi_tall, _mm, _mv, _product, factorised, full_rank_projection,
    jacobi_svd, joint_law, joint_torque_projection, metric_condition, singular_gains)

NO_NUMBA = None
"""Why the kernel is not compiled (None where it is)."""
try:
    if os.environ.get("HYBRID_DRAKE_NUMBA", "1") == "0":
        raise ImportError("numba disabled by HYBRID_DRAKE_NUMBA=0")
    import numba
except ImportError as error:          # the optional [fast] extra is not installed
    numba = None
    NO_NUMBA = str(error)

COMPILED = numba is not None
"""Whether the kernel is compiled (numba importable and not disabled)."""



def task_error(reference, task_state, R_WE, axes, rotational):
    """[x_e; ẋ_e] = desired − measured, the rotational rows of x_e the
    rotation vector of R_d R_WEᵀ (``hybrid_drake.blocks.junctions.pose_error``);
    ``rotational``: whether any task row is rotational."""
    error = reference - task_state
    if rotational:
        m = axes.shape[0]
        count = 0
        for i in range(m):
            if axes[i] < 3:
                count += 1
        R = R_WE.reshape(3, 3)
        r_d = np.zeros(3) if count == 3 else rotation_vector(R)
        for i in range(m):
            if axes[i] < 3:
                r_d[axes[i]] = reference[i]
        e = rotation_vector(_mm(rotation_matrix(r_d), R.T))
        for i in range(m):
            if axes[i] < 3:
                error[i] = e[axes[i]]
    return error


def force_command(u, integral, mode, W_u, W_xi, W_lost, E, kd, C_desired, C_velocity, speed):
    """w of ``hybrid_drake.blocks.control_laws``: ``force_command`` in
    contact or before it (W_u u + W_ξ ξ), only the damping once lost
    (W_lost u), ``reapproach_command`` while re-approaching (modes 2, 3)."""
    if mode == 3:
        desired = _mv(C_desired, u)
        norm = math.sqrt(_dot(desired, desired))
        d = desired / norm if norm > 0 else 0.0 * desired
        return _mv(E, kd * (speed * d + _mv(C_velocity, u)))
    if mode == 2:
        return _mv(W_lost, u)
    return _mv(W_u, u) + _mv(W_xi, integral)


def law_input(task_state, f_d, f, S_perp, rotation, moving, force_select_first):
    """The force law's input u = [f_d; f_d − f; −ẋ] (``ForceErrorJunction``),
    after S⊥ where the force path selects first, in the constraint frame's
    axes (Rᵀ u) for a moving frame (``ForceControlLaw.law_input``)."""
    m = S_perp.shape[0]
    u = np.empty(3 * m)
    u[:m] = f_d
    u[m:2 * m] = f_d - f
    u[2 * m:] = -task_state[m:2 * m]
    if force_select_first:
        for k in range(3):
            u[k * m:(k + 1) * m] = _mv(S_perp, u[k * m:(k + 1) * m])
    if moving:
        for k in range(3):
            u[k * m:(k + 1) * m] = _mv(rotation.T, u[k * m:(k + 1) * m])
    return u


def force_law_step(u, integral, mode, without, C_contact, C_error, bound, h, fraction, loss_time,
                   reapproach_time):
    """(ξ, mode, time without contact) after one period:
    ``hybrid_drake.blocks.control_laws.force_law_step`` (and its
    ``in_contact``), the same operations."""
    if fraction <= 0.0:
        xi = integral + h * _mv(C_error, u)
        return np.minimum(np.maximum(xi, -bound), bound), 1, 0.0
    forces = _mv(C_contact, u)
    r = forces.shape[0] // 2
    measured, desired = forces[:r], forces[r:]
    desired2 = _dot(desired, desired)
    if desired2 == 0.0:
        touching = _dot(measured, measured) > 0.0
    else:
        along = _dot(measured, desired)
        touching = along > 0.0 and along >= fraction * desired2
    without = 0.0 if touching else without + h
    if touching:
        mode = 1
    elif (mode == 1 or mode == 3) and without >= loss_time - 1e-12:
        mode = 2 if without >= loss_time + reapproach_time - 1e-12 else 3
    xi = integral.copy()
    if touching:
        xi = integral + h * _mv(C_error, u)
    elif mode == 2 or mode == 3:
        xi = 0.0 * integral
    return np.minimum(np.maximum(xi, -bound), bound), mode, without


def law_terms(task_state, R_WE, reference, state, f_d, f, integral, mode, rotation, moving, S, S_perp, axes,
              rotational, joint_reference, select_first, force_select_first, W_u, W_xi, W_lost, E_law, kd, C_desired,
              C_velocity, speed):
    """(error, u, w) of one tick: the position path's error (after S where
    it comes first), the force law's input u = [f_d; f_d − f; −ẋ] (after
    S⊥ where the row selects first; in the constraint frame's axes for a
    moving frame: Rᵀ u) and its command w (rotated back)."""
    m = S.shape[0]
    if joint_reference:
        error = reference - state
    else:
        error = task_error(reference, task_state, R_WE, axes, rotational)
        if select_first:
            error[:m] = _mv(S, error[:m])
            error[m:] = _mv(S, error[m:])
    u = law_input(task_state, f_d, f, S_perp, rotation, moving, force_select_first)
    w = force_command(u, integral, mode, W_u, W_xi, W_lost, E_law, kd, C_desired, C_velocity, speed)
    if moving:
        w = _mv(rotation, w)
    return error, u, w




# The packed tick: the fused engine's whole tick from one input vector and two
# constant arrays (``pack``; ``fused_parts.LawConstants`` fills them), so a
# tick is one call with three arguments instead of forty-odd (numba checks the
# type of every argument of every call: ~60 ns each).  F holds the float
# constants, each field a matrix at F[o:o + rows·cols]; I holds each field's
# (o, rows, cols), then the integer arrays' (o, size) and the integer
# settings, at the indices below.
F_FIELDS = ("S", "S_perp", "E", "W_u", "W_xi", "W_lost", "E_law", "kd", "C_desired", "C_velocity",
            "metric_inverse", "kp", "kv", "C_contact", "C_error", "bound", "R_PF", "p_PF", "R_MB", "p_MB",
            "axis", "mass", "com", "R_BE", "p_BE", "gravity", "joint_damping", "posture", "real", "sensor_bias",
            "dropouts", "tool_inertia")
I_ARRAYS = ("axes", "parent", "joint_type", "coordinate")
I_SETTINGS = ("n", "m", "reference_size", "use_z_theta", "use_z_tau", "hold_self_motion", "held_integral", "held_mode", "rotational",
              "joint_reference", "select_first", "force_select_first", "has_metric", "position_code",
              "force_code", "moving", "gravity_compensation", "end_body", "own_kinematics", "has_modes",
              "has_integral", "split", "law_only", "sensing", "sensor_noise", "delay_steps", "wrist")
_F = {name: i for i, name in enumerate(F_FIELDS)}
_A = {name: 3 * len(F_FIELDS) + 2 * i for i, name in enumerate(I_ARRAYS)}
_S = {name: 3 * len(F_FIELDS) + 2 * len(I_ARRAYS) + i for i, name in enumerate(I_SETTINGS)}
I_HEADER = 3 * len(F_FIELDS) + 2 * len(I_ARRAYS) + len(I_SETTINGS)
# The real settings, in F's ``real`` field.
REALS = ("speed", "rcond", "damping", "threshold", "h", "fraction", "loss_time", "reapproach_time", "pole",
         "noise_std", "sensor_rcond", "tool_mass", "lever", "metric_ratio")
(_SPEED, _RCOND, _DAMPING, _THRESHOLD, _H, _FRACTION, _LOSS_TIME, _REAPPROACH_TIME, _POLE, _NOISE_STD,
 _SENSOR_RCOND, _TOOL_MASS, _LEVER, _METRIC_RATIO) = range(len(REALS))
(_FS, _FS_PERP, _FE, _FW_U, _FW_XI, _FW_LOST, _FE_LAW, _FKD, _FC_DESIRED, _FC_VELOCITY, _FMETRIC, _FKP, _FKV,
 _FC_CONTACT, _FC_ERROR, _FBOUND, _FR_PF, _FP_PF, _FR_MB, _FP_MB, _FAXIS, _FMASS, _FCOM, _FR_BE, _FP_BE,
 _FGRAVITY, _FJOINT_DAMPING, _FPOSTURE, _FREAL, _FSENSOR_BIAS, _FDROPOUTS, _FTOOL_INERTIA) = range(len(F_FIELDS))
_IAXES, _IPARENT, _ITYPE, _ICOORDINATE = (3 * len(F_FIELDS) + 2 * i for i in range(len(I_ARRAYS)))
(_N, _M, _REFERENCE_SIZE, _USE_Z_THETA, _USE_Z_TAU, _HOLD_SELF_MOTION, _HELD_INTEGRAL, _HELD_MODE, _ROTATIONAL,
 _JOINT_REFERENCE, _SELECT_FIRST, _FORCE_SELECT_FIRST, _HAS_METRIC, _POSITION_CODE, _FORCE_CODE, _MOVING, _GRAVITY_COMPENSATION,
 _END_BODY, _OWN_KINEMATICS, _HAS_MODES, _HAS_INTEGRAL, _SPLIT, _LAW_ONLY, _SENSING, _SENSOR_NOISE,
 _DELAY_STEPS, _WRIST) = (3 * len(F_FIELDS) + 2 * len(I_ARRAYS) + i
                                                             for i in range(len(I_SETTINGS)))


def pack(floats: dict, arrays: dict, settings: dict):
    """(F, I) of ``packed_tick``: each of ``F_FIELDS`` from ``floats`` (a
    vector is one row; absent fields are empty), each of ``I_ARRAYS`` from
    ``arrays``, each of ``I_SETTINGS`` (ints or bools) from ``settings``."""
    unknown = (set(floats) - set(F_FIELDS)) | (set(arrays) - set(I_ARRAYS)) | (set(settings) ^ set(I_SETTINGS))
    if unknown:
        raise ValueError(f"packed tick: unknown or missing fields {sorted(unknown)}")
    parts, header = [], np.zeros(I_HEADER, dtype=np.int64)
    offset = 0
    for k, name in enumerate(F_FIELDS):
        value = np.asarray(floats.get(name, np.zeros((0, 0))), dtype=float)
        value = value.reshape(1, -1) if value.ndim < 2 else value
        header[3 * k:3 * k + 3] = offset, value.shape[0], value.shape[1]
        parts.append(value.reshape(-1))
        offset += value.size
    tail, position = [], I_HEADER
    for name in I_ARRAYS:
        value = np.asarray(arrays.get(name, ()), dtype=np.int64).reshape(-1)
        header[_A[name]:_A[name] + 2] = position, value.size
        tail.append(value)
        position += value.size
    for name in I_SETTINGS:
        header[_S[name]] = int(settings[name])
    return np.concatenate(parts) if parts else np.zeros(0), np.concatenate([header, *tail])


def _field(F, I, k):
    """F's field k as a (rows x cols) matrix view."""
    o = I[3 * k]
    return F[o:o + I[3 * k + 1] * I[3 * k + 2]].reshape((I[3 * k + 1], I[3 * k + 2]))


def _stack(F, I, k, rows, cols):
    """F's field k as a (count x rows x cols) stack (count = its rows)."""
    o = I[3 * k]
    return F[o:o + I[3 * k + 1] * I[3 * k + 2]].reshape((I[3 * k + 1], rows, cols))


def _ints(I, k):
    o = I[k]
    return I[o:o + I[k + 1]]


def packed_kinematics(state, F, I):
    """(task_state, J, R_WE (9), the model's compensation −τ_g + D θ̇ (n))
    at ``state`` from the packed tree (``chain_kinematics``,
    ``task_state_of``); D the joints' viscous damping where the pack holds
    it (``joint_damping``)."""
    n = I[_N]
    q = state[:n]
    R_WE, p_WE, J6, tau_g = chain_kinematics(
        q, _ints(I, _IPARENT), _ints(I, _ITYPE), _ints(I, _ICOORDINATE), _stack(F, I, _FR_PF, 3, 3),
        _field(F, I, _FP_PF), _stack(F, I, _FR_MB, 3, 3), _field(F, I, _FP_MB), _field(F, I, _FAXIS),
        _field(F, I, _FMASS)[0], _field(F, I, _FCOM), I[_END_BODY], _field(F, I, _FR_BE),
        _field(F, I, _FP_BE)[0], _field(F, I, _FGRAVITY)[0], n)
    task_state, J = task_state_of(R_WE, p_WE, J6, state[n:], _ints(I, _IAXES), I[_ROTATIONAL] == 1)
    compensation = -tau_g
    if I[3 * _FJOINT_DAMPING + 2] == n:              # the joints' viscous damping, cancelled: + D θ̇
        compensation = compensation + _field(F, I, _FJOINT_DAMPING)[0] * state[n:2 * n]
    return task_state, J, R_WE.copy().reshape(9), compensation




def sensor_size(m, n, delay, wrist):
    """The length of the sensing's held state: ``sensor_tick``'s, then
    the wrist reading's R_WC and ω_C (``wrist_inertial``)."""
    return m * n + (delay if delay > 0 else 1) * m + 2 + (12 if wrist else 0)


def _cross(a, b):
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def wrist_inertial(accelerations, R, omega, axes, mass, inertia, lever):
    """The tool's inertial wrench in the wrist sensor's task rows (world
    axes, at the tool's centre of mass C): [R (I α + ω × I ω); m R a_C],
    from three C++ accelerometers on the tool (gravity zero: a_S in C's
    axes) at C, C + L x̂ and C + L ŷ, latched with τ_c, and the tool's R_WC
    and ω (C's axes) at that instant: a_i − a_0 = α × r_i + ω × (ω × r_i)
    gives α."""
    a0 = accelerations[0:3]
    d1 = accelerations[3:6] - a0
    d2 = accelerations[6:9] - a0
    r1 = np.zeros(3)
    r1[0] = lever
    r2 = np.zeros(3)
    r2[1] = lever
    c1 = _cross(omega, _cross(omega, r1))
    c2 = _cross(omega, _cross(omega, r2))
    alpha = np.empty(3)
    alpha[0] = (d2[2] - c2[2]) / lever
    alpha[1] = -(d1[2] - c1[2]) / lever
    alpha[2] = (d1[1] - c1[1]) / lever
    moment = _mv(R, _mv(inertia, alpha) + _cross(omega, _mv(inertia, omega)))
    force = mass * _mv(R, a0)
    m = axes.shape[0]
    out = np.empty(m)
    for i in range(m):
        out[i] = moment[axes[i]] if axes[i] < 3 else force[axes[i] - 3]
    return out


def sensor_tick(held, tau_c, noise, projection, inertial, time, pole, bias, noise_std, dropouts, delay):
    """(f, held⁺): joint-torque sensing inside the tick at time t_k, the
    same discrete systems as ``hybrid_drake.blocks.sensing``'s estimator,
    filter, faults and delay.  ``held`` = [P; x_{k−q}, …, x_{k−1}; started;
    dropped] as this function gave it at t_{k−1} (q = max(d, 1) filter
    outputs, d = ``delay``), ``tau_c`` and ``noise`` the generalized contact
    forces and the noise sample latched at t_{k−1}: the sample at t_{k−1}
    u = −P τ_c + bias + σ noise (the filter's own output x_{k−1} during a
    dropout), the filter x_k = a x_{k−1} + (1 − a) u (x_0 = 0), the reading
    f = x_k, or x_{k−d} with a delay; held⁺ with P = (J(q_k)ᵀ)⁺, the
    register shifted, and whether t_k lies in a dropout [start, end);
    ``projection`` is P(q_k) (``joint_torque_projection``); ``inertial``
    the wrist reading's inertial terms at t_{k−1} (``wrist_inertial``; zero
    for joint-torque sensing)."""
    m, n = projection.shape
    q = delay if delay > 0 else 1
    o = m * n
    P = held[:o].copy().reshape((m, n))
    last = held[o + (q - 1) * m:o + q * m].copy()
    x = last
    if held[o + q * m] > 0.5:                    # started: a sample was latched at t_{k−1}
        if held[o + q * m + 1] > 0.5:            # a dropout then: the filter holds
            sample = last
        else:
            sample = -_mv(P, tau_c) + inertial + bias
            if noise_std > 0.0:
                sample = sample + noise_std * noise
        x = pole * last + (1.0 - pole) * sample
    out = np.empty(o + q * m + 2)
    out[:o] = projection.reshape(o)
    if delay > 0:
        f = held[o:o + m].copy()
        out[o:o + (q - 1) * m] = held[o + m:o + q * m]
    else:
        f = x.copy()
    out[o + (q - 1) * m:o + q * m] = x
    out[o + q * m] = 1.0
    dropped = 0.0
    for i in range(dropouts.shape[0]):
        if dropouts[i, 0] <= time < dropouts[i, 1]:
            dropped = 1.0
    out[o + q * m + 1] = dropped
    return f, out


def packed_tick(inputs, kinematics, law_state, time, F, I):
    """One tick of a scheme from the packed inputs [θ; θ̇, the reference,
    f_d, f_m, (z_θ), (z_τ), (ξ), (mode, time without contact)]:
    [τ; (ξ⁺); (mode⁺, time without contact⁺)] (ξ⁺ where the law has an
    integral, the mode where it has contact modes), the fused engine's
    ``actuation_and_law_state``; with ``split`` (Drake's inverse dynamics
    to follow) [a; τ_rest; ...] instead of τ; with ``law_only`` (the
    operational-space law to follow) [x_e; ẋ_e; w; ...] instead of τ.  The
    kinematics come from the packed tree (``packed_kinematics``) with
    ``own_kinematics``, else from ``kinematics`` = [task_state; J; R_WE;
    gravity compensation] (the caller's: the packed tree's or Drake's).
    The law's state comes from the inputs where they hold it, else from
    ``law_state`` = [ξ; mode; time without contact] (the system's own
    state).  A moving constraint frame: ``tool_frame``.  With ``sensing``
    the inputs hold, instead of f_m, the latched generalized contact forces
    τ_c, (the noise sample) and the sensor's held state after the law's
    state, and f_m is ``sensor_tick``'s reading at ``time``; the output then
    ends [...; the sensor's held state⁺; f_m]."""
    n, m = I[_N], I[_M]
    state = inputs[:2 * n]
    if I[_OWN_KINEMATICS] == 1:
        task_state, J, R_WE, gravity = packed_kinematics(state, F, I)
    else:
        task_state = kinematics[:2 * m].copy()
        J = kinematics[2 * m:2 * m + m * n].copy().reshape((m, n))
        R_WE = kinematics[2 * m + m * n:2 * m + m * n + 9].copy()
        gravity = kinematics[2 * m + m * n + 9:].copy()
    o = 2 * n
    reference = inputs[o:o + I[_REFERENCE_SIZE]]
    o += I[_REFERENCE_SIZE]
    sensing = I[_SENSING] == 1
    f_d = inputs[o:o + m].copy()
    f = inputs[o + m:o + 2 * m].copy()
    held_sensor = np.zeros(0)
    o += m if sensing else 2 * m
    z_theta = np.zeros(2 * n)
    if I[_USE_Z_THETA] == 1:
        z_theta = inputs[o:o + 2 * n]
        o += 2 * n
    elif I[_HOLD_SELF_MOTION] == 1:           # the row's self-motion hold: z_θ = [θ_ref − θ; −θ̇]
        if I[3 * _FPOSTURE + 2] == n:
            z_theta[:n] = _field(F, I, _FPOSTURE)[0] - state[:n]
        z_theta[n:] = -state[n:]
    use_z_theta = I[_USE_Z_THETA] == 1 or I[_HOLD_SELF_MOTION] == 1
    z_tau = np.zeros(n)
    if I[_USE_Z_TAU] == 1:
        z_tau = inputs[o:o + n]
        o += n
    r = I[3 * _FC_ERROR + 1]
    integral = np.zeros(r)
    mode, without = 1, 0.0
    if I[_HELD_INTEGRAL] == 1:
        integral = inputs[o:o + r].copy()
        o += r
    elif I[_HAS_INTEGRAL] == 1:
        integral = law_state[:r].copy()
    if I[_HELD_MODE] == 1:
        mode, without = int(inputs[o] + 0.5), inputs[o + 1]
        o += 2
    elif I[_HAS_MODES] == 1:
        mode, without = int(law_state[r] + 0.5), law_state[r + 1]
    real = _field(F, I, _FREAL)[0]
    law_only, split = I[_LAW_ONLY] == 1, I[_SPLIT] == 1
    has_metric = I[_HAS_METRIC] == 1
    U, s, Vt = np.zeros((0, 0)), np.zeros(0), np.zeros((0, 0))
    if not law_only:                             # B = J R⁻¹'s one SVD: the joint law's (the sensor's where B = J)
        U, s, Vt = factorised(J, _field(F, I, _FMETRIC), has_metric)
    if sensing:                                  # joint-torque sensing inside the tick (``sensor_tick``)
        tau_c = inputs[o:o + n]
        o += n
        wrist = I[_WRIST] == 1
        accelerations = np.zeros(9)
        if wrist:
            accelerations = inputs[o:o + 9].copy()
            o += 9
        noise = np.zeros(m)
        if I[_SENSOR_NOISE] == 1:
            noise = inputs[o:o + m]
            o += m
        size = sensor_size(m, n, I[_DELAY_STEPS], False)
        axes = _ints(I, _IAXES)
        inertial = np.zeros(m)
        if wrist:                                # the tool's inertia, from the held R_WC, ω_C
            held_R = inputs[o + size:o + size + 9].copy().reshape((3, 3))
            inertial = wrist_inertial(accelerations, held_R, inputs[o + size + 9:o + size + 12].copy(), axes,
                                      real[_TOOL_MASS], _field(F, I, _FTOOL_INERTIA), real[_LEVER])
        if not law_only and not has_metric:      # P from the joint law's SVD, B = J
            P = joint_torque_projection(U, s, Vt, real[_SENSOR_RCOND])
        elif not law_only and J.shape[0] <= n and metric_condition(s, real[_METRIC_RATIO], real[_SENSOR_RCOND]):
            P = full_rank_projection(J)          # B = J R⁻¹'s SVD says J has full rank: no second SVD
        else:                                    # P from J's own SVD
            U_J, s_J, Vt_J = factorised(J, _field(F, I, _FMETRIC), False)
            P = joint_torque_projection(U_J, s_J, Vt_J, real[_SENSOR_RCOND])
        f, held_sensor = sensor_tick(inputs[o:o + size], tau_c, noise, P, inertial, time,
                                     real[_POLE], _field(F, I, _FSENSOR_BIAS)[0], real[_NOISE_STD],
                                     _field(F, I, _FDROPOUTS), I[_DELAY_STEPS])
        if wrist:                                # R_WC = R_WE and ω_C = R_WCᵀ ω (J's rotational rows) now
            omega_W = np.zeros(3)
            Jv = _mv(J, state[n:2 * n])
            for i in range(m):
                if axes[i] < 3:
                    omega_W[axes[i]] = Jv[i]
            R_now = R_WE.reshape((3, 3))
            extra = np.empty(held_sensor.shape[0] + 12)
            extra[:held_sensor.shape[0]] = held_sensor
            extra[held_sensor.shape[0]:held_sensor.shape[0] + 9] = R_WE
            extra[held_sensor.shape[0] + 9:] = _mv(R_now.T, omega_W)
            held_sensor = extra
    fraction = real[_FRACTION] if I[_HAS_MODES] == 1 else 0.0
    S, S_perp, E = _field(F, I, _FS), _field(F, I, _FS_PERP), _field(F, I, _FE)
    rotation = np.eye(m)
    moving = I[_MOVING] == 1
    axes = _ints(I, _IAXES)
    if moving:                                   # S and E are then the tool frame's S_E, E_E
        rotation, S, S_perp, E = tool_frame(R_WE, axes, S, E)
    error, u, w = law_terms(task_state, R_WE, reference, state, f_d, f, integral, mode, rotation, moving, S, S_perp,
                            axes, I[_ROTATIONAL] == 1, I[_JOINT_REFERENCE] == 1, I[_SELECT_FIRST] == 1,
                            I[_FORCE_SELECT_FIRST] == 1, _field(F, I, _FW_U), _field(F, I, _FW_XI),
                            _field(F, I, _FW_LOST), _field(F, I, _FE_LAW), _field(F, I, _FKD)[0],
                            _field(F, I, _FC_DESIRED), _field(F, I, _FC_VELOCITY), real[_SPEED])
    xi, mode_next, without_next = force_law_step(u, integral, mode, without, _field(F, I, _FC_CONTACT),
                                                 _field(F, I, _FC_ERROR), _field(F, I, _FBOUND)[0], real[_H],
                                                 fraction, real[_LOSS_TIME], real[_REAPPROACH_TIME])
    o = 3 * m if law_only else (2 * n if split else n)
    extra = 0
    if sensing:                                  # the sensor's held state and its reading
        extra = held_sensor.shape[0] + m
    out = np.empty(o + (r if I[_HAS_INTEGRAL] == 1 else 0) + (2 if I[_HAS_MODES] == 1 else 0) + extra)
    if law_only:
        out[:2 * m] = error
        out[2 * m:3 * m] = w
    else:
        a, rest = joint_law(J, _field(F, I, _FMETRIC), has_metric, E, S, S_perp, error, _field(F, I, _FKP),
                            _field(F, I, _FKV), z_theta, use_z_theta, z_tau, I[_USE_Z_TAU] == 1, w,
                            I[_POSITION_CODE], I[_FORCE_CODE], real[_RCOND], real[_DAMPING], real[_THRESHOLD],
                            U, s, Vt)
        if split:
            out[:n] = a
            out[n:2 * n] = rest
        else:
            out[:n] = a + rest
            if I[_GRAVITY_COMPENSATION] == 1:     # (inverse dynamics holds gravity itself)
                out[:n] += gravity
    if I[_HAS_INTEGRAL] == 1:
        out[o:o + r] = xi
        o += r
    if I[_HAS_MODES] == 1:
        out[o] = float(mode_next)
        out[o + 1] = without_next
        o += 2
    if sensing:
        out[o:o + held_sensor.shape[0]] = held_sensor
        out[o + held_sensor.shape[0]:] = f
    return out


# Plain Python's equivalents of the loops written for numba (numba's own
# matmul and SVD need scipy's BLAS and LAPACK): the same products and
# factorisation to round-off, at numpy's speed instead of the interpreter's;
# and the pack's fields unpacked once per pack instead of once per tick
# (``_Ints``: the integer array as a Python list, whose scalar reads are
# several times cheaper than an array's, with its unpacked fields).
def _numpy_svd(A):
    if A.shape[0] == 1:                  # one row a: U = [1], σ = ‖a‖, Vᵀ = a/‖a‖ (LAPACK's call costs more)
        norm = math.hypot(*A[0])
        return np.ones((1, 1)), np.array([norm]), A / norm if norm > 0 else np.eye(1, A.shape[1])
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    return U, s, Vt


def _numpy_product(Vt, g, U):
    return (Vt.T * g) @ U.T


class _Ints(list):
    """The pack's I for the plain-Python kernel: a list of its entries,
    and (``fields``) each field of F and each integer array unpacked once,
    keyed as ``_field``, ``_stack`` and ``_ints`` read them."""

    __slots__ = ("fields",)

    def __init__(self, F, I, unpack):
        super().__init__(int(i) for i in I)
        self.fields = {("f", k): unpack["_field"](F, I, k) for k in range(len(F_FIELDS))}
        self.fields.update({("s", k): unpack["_stack"](F, I, k, 3, 3) for k in (_FR_PF, _FR_MB)})
        self.fields.update({("i", k): unpack["_ints"](I, k) for k in _A.values()})


def _unpacked(kind, unpack):
    """``unpack`` (``_field``, ``_stack`` or ``_ints``) read from a prepared
    pack's ``fields`` (``_Ints``), or computed where I is a plain array."""
    def read(*args):
        I = args[0] if kind == "i" else args[1]
        try:
            return I.fields[(kind, args[1] if kind == "i" else args[2])]
        except AttributeError:
            return unpack(*args)
    return read


_NUMPY = {"svd": _numpy_svd, "_mm": np.dot, "_mv": np.dot, "_dot": np.dot, "_product": _numpy_product,
          "full_rank_projection": lambda J: np.linalg.solve(J @ J.T, J)}
# The kernel's functions: each calls the others by these names.
_FUNCTIONS = ("_jacobi_tall", "jacobi_svd", "svd", "singular_gains", "_mm", "_mv", "_dot", "_product", "joint_law",
              "rotation_matrix", "rotation_vector", "task_error", "force_command", "law_input", "force_law_step",
              "law_terms", "tool_frame", "_axis_rotation", "_compose", "chain_kinematics", "task_state_of", "_field",
              "_stack", "_ints", "packed_kinematics", "factorised", "joint_torque_projection", "full_rank_projection",
              "metric_condition", "sensor_size", "_cross", "wrist_inertial", "sensor_tick",
              "packed_tick")


SOURCE_STAMP = hashlib.sha256(b"".join(
    (Path(__file__).parent / name).read_bytes() for name in ("kernel.py", "kernel_linalg.py", "kernel_kinematics.py")
)).hexdigest()[:12]
"""A hash of every kernel source file, in each compiled function's name:
numba's on-disk cache keys a function on its own file's time stamp only, so
``packed_tick`` (here) would keep machine code that inlined an older
``kernel_linalg`` function; with the stamp in the name, any edit to any of
the three files compiles afresh."""


def _variant(compiled: bool):
    """The kernel's functions as one namespace, each calling the others in
    it: compiled by numba (``cache=True``) or plain Python, where ``svd``,
    ``_mm``, ``_mv``, ``_dot`` and ``_product`` are numpy's (``jacobi_svd`` stays the
    kernel's own, for its tests); ``prepare(F, I)``: the pack as the
    variant's ``packed_tick`` and ``packed_kinematics`` take it."""
    space = dict(globals())
    functions = {}
    for name in _FUNCTIONS:
        original = jacobi_svd if name == "svd" else globals()[name]
        copy = types.FunctionType(original.__code__, space, original.__name__, original.__defaults__,
                                  original.__closure__)
        copy.__doc__ = original.__doc__
        copy.__qualname__ = f"{original.__qualname__}_{SOURCE_STAMP}" if compiled else original.__qualname__
        functions[name] = numba.njit(cache=True)(copy) if compiled else copy
    if compiled:
        def prepare(F, I):
            return F, I
    else:
        functions.update(_NUMPY)
        unpack = {name: functions[name] for name in ("_field", "_stack", "_ints")}

        def prepare(F, I):
            return F, _Ints(F, I, unpack)

        for kind, name in (("f", "_field"), ("s", "_stack"), ("i", "_ints")):
            functions[name] = _unpacked(kind, functions[name])
    space.update(functions)
    return types.SimpleNamespace(compiled=compiled, prepare=prepare, **functions)


PYTHON = _variant(False)
"""The kernel as plain Python (numpy's SVD and products)."""
NUMBA = _variant(True) if numba is not None else None
"""The kernel compiled by numba (None without it)."""


def variant(compiled: bool):
    """The kernel's namespace: ``NUMBA`` (compiled) or ``PYTHON``;
    ValueError for ``compiled`` without numba."""
    if compiled and NUMBA is None:
        raise ValueError(f"the compiled kernel needs numba ({NO_NUMBA}); pip install '.[fast]'")
    return NUMBA if compiled else PYTHON


# The module's own names: the default variant's (compiled where numba is).
globals().update({name: getattr(variant(COMPILED), name) for name in _FUNCTIONS})
