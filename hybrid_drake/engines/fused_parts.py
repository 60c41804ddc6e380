"""The fused controller's parts (``hybrid_drake.engines.fused``): the packed
input's layout (``InputLayout``), the law's constant arrays for
``kernel.packed_tick`` (``LawConstants``) and one context's kinematics pass,
the value of the controller's cache entry (``Kinematics``).
``FusedHybridController`` is the ``LeafSystem`` that ties them to its
ports and calls the kernel once per tick.
"""

from __future__ import annotations

import numpy as np

from hybrid_drake.blocks.kinematics import task_kinematics
from hybrid_drake.engines import kernel
from hybrid_drake.schemes import LAW_THEN_MAPPING

HELD = ("force_law_integral", "force_law_mode", "sensor_state")
"""The inputs that C++ holds feed from the tick's own output, in its order."""


class InputLayout:
    """The named slices of the controller's one ``inputs`` vector:
    ``entries`` [(name, size)] in order (only the present ones), their
    ``slices``, the total ``size`` and ``held``, the entries that the tick's
    output feeds back through C++ holds (``HELD``)."""

    def __init__(self, entries):
        self.entries = [(name, int(size)) for name, size in entries if size]
        self.sizes = dict(self.entries)
        self.slices, start = {}, 0
        for name, size in self.entries:
            self.slices[name] = slice(start, start + size)
            start += size
        self.size = start
        self.held = [(name, size) for name, size in self.entries if name in HELD]

    @classmethod
    def of(cls, row, n: int, m: int, law, held_law_state: bool, sensing, sensor_size: int) -> "InputLayout":
        """[estimated_state; the position reference; desired_force;
        measured_force (not with ``sensing``); z_θ, z_τ (the row's); the
        force law's held ξ and mode; with ``sensing`` the latched τ_c, the
        noise sample and the sensor's held state]."""
        r = law.num_directions
        held = held_law_state
        return cls([("estimated_state", 2 * n), (row.position_reference, 2 * n if row.reference == "joint" else 2 * m),
                    ("desired_force", m), ("measured_force", 0 if sensing else m),
                    ("z_theta", 2 * n if "z_theta" in row.null_space_inputs else 0),
                    ("z_tau", n if "z_tau" in row.null_space_inputs else 0),
                    ("force_law_integral", r if held and law.has_integral else 0),
                    ("force_law_mode", 2 if held and law.has_modes else 0), ("contact_torques", n if sensing else 0),
                    ("tool_accelerations", 9 if sensing and sensing.wrist else 0),
                    ("sensor_noise", m if sensing and sensing.noise_std > 0 else 0), ("sensor_state", sensor_size)])


class LawConstants:
    """The packed tick's constants (``kernel.pack``) of a
    ``FusedHybridController``: ``floats`` (the law's matrices, gains, the
    arm's tree, the sensor's bias and dropouts, the real settings),
    ``arrays`` (the task axes, the tree's integers) and ``settings`` (the
    row's dispatch and the input layout's flags)."""

    def __init__(self, c):
        n, m, law = c.num_joints, c.task_size, c.force_law
        matrices, r = c._law_matrices, law.num_directions
        chain, sensing = c.chain, c.sensing
        floats = {
            "S": c.selection, "S_perp": law.force_projection, "E": c._E, "W_u": matrices["W_u"],
            "W_xi": matrices["W_xi"], "W_lost": matrices["W_lost"], "E_law": matrices["E"],
            "kd": np.broadcast_to(np.asarray(matrices["kd"], dtype=float), (r,)),
            "C_desired": matrices["C_contact"][r:], "C_velocity": matrices["C_velocity"],
            "metric_inverse": np.eye(n) if c._metric is None else c._metric[1], "kp": c.kp, "kv": c.kv,
            "C_contact": matrices["C_contact"], "C_error": matrices["C_error"],
            "bound": np.broadcast_to(np.asarray(law._bound, dtype=float), (r,)),
            "real": [law.approach_speed, c.policy.rcond, c.policy.damping, c.policy.damping_threshold,
                     law.time_step, law.contact_fraction if law.has_modes else 0.0, law.contact_loss_time,
                     law.reapproach_time, sensing.pole if sensing else 0.0, sensing.noise_std if sensing else 0.0,
                     sensing.rcond if sensing else 0.0, sensing.tool_mass if sensing else 0.0,
                     sensing.lever if sensing else 0.0, _condition_ratio(c._metric)]}
        if sensing is not None:
            floats["sensor_bias"] = np.asarray(sensing.bias, dtype=float)
            if sensing.wrist:
                floats["tool_inertia"] = np.asarray(sensing.tool_inertia, dtype=float).reshape(3, 3)
            if sensing.dropouts:
                floats["dropouts"] = np.asarray(sensing.dropouts, dtype=float).reshape(-1, 2)
        if chain is not None:
            count = len(chain.parent)
            floats.update({"R_PF": chain.R_PF.reshape(count, 9), "p_PF": chain.p_PF,
                           "R_MB": chain.R_MB.reshape(count, 9), "p_MB": chain.p_MB, "axis": chain.axis,
                           "mass": chain.mass, "com": chain.com, "R_BE": chain.R_BE, "p_BE": chain.p_BE,
                           "gravity": chain.gravity})
        if c.joint_damping is not None:
            floats["joint_damping"] = c.joint_damping
        if c._hold_posture is not None:
            floats["posture"] = c._hold_posture
        arrays = {"axes": c.task_axes}
        if chain is not None:
            arrays.update(parent=chain.parent, joint_type=chain.joint_type, coordinate=chain.coordinate)
        sizes, row = c.layout.sizes, c.row
        position_code = kernel.SELECTED_PSEUDOINVERSE if c.osc else kernel.POSITION_CODES[row.position_mapping]
        self.settings = {
            "n": n, "m": m, "reference_size": sizes[row.position_reference], "use_z_theta": c._null_theta,
            "use_z_tau": c._null_tau, "hold_self_motion": c._hold_self_motion,
            "held_integral": "force_law_integral" in sizes, "held_mode": "force_law_mode" in sizes,
            "rotational": c._pose_rows, "joint_reference": row.reference == "joint",
            "select_first": row.select_before_mapping, "force_select_first": row.force_path != LAW_THEN_MAPPING,
            "has_metric": c._metric is not None, "position_code": position_code,
            "force_code": kernel.FORCE_CODES[row.force_mapping], "moving": c.moving,
            "gravity_compensation": c.gravity_compensation, "end_body": 0 if chain is None else chain.end_body,
            "own_kinematics": c._own_kinematics, "has_modes": law.has_modes, "has_integral": law.has_integral,
            "split": c.inverse_dynamics, "law_only": c.osc, "sensing": sensing is not None,
            "sensor_noise": "sensor_noise" in sizes, "delay_steps": sensing.delay_steps if sensing else 0,
            "wrist": bool(sensing and sensing.wrist)}
        self.floats, self.arrays = floats, arrays

    def packed(self, variant):
        """(F, I) as ``variant`` (``kernel.variant``'s namespace) takes them."""
        return variant.prepare(*kernel.pack(self.floats, self.arrays, self.settings))


class Kinematics:
    """One context's kinematics pass (the value of the cache entry), with
    that context's own plant context: ``vector`` = [task_state; J; R_WE;
    gravity compensation] as ``kernel.packed_tick`` reads it, and the
    constraint frame's R, S_W, S⊥_W (``kernel.tool_frame``)."""

    __slots__ = ("plant_context", "vector", "task_state", "J", "compensation", "rotation", "S", "S_perp")

    def __init__(self, plant_context):
        self.plant_context = plant_context
        self.vector = self.task_state = self.J = self.compensation = None
        self.rotation = self.S = self.S_perp = None

    def update(self, c, state) -> None:
        """The pass at ``state`` for controller ``c``: the kernel's tree
        (one call) where it models the arm, else Drake's."""
        n, plant = c.num_joints, c._plant
        if c.chain is not None:                                    # the kernel's kinematics (one call)
            self.task_state, self.J, R_WE, compensation = c.kernel.packed_kinematics(state, *c._pack)
            if c._needs_plant:                                     # Drake's inverse dynamics or M(θ) read the context
                plant.SetPositionsAndVelocities(self.plant_context, state)
        else:
            self.task_state, self.J, R_WE = task_kinematics(plant, self.plant_context, c._frame_E, c._rows, state, n)
            if R_WE is None:
                R_WE = (plant.CalcRelativeRotationMatrix(self.plant_context, plant.world_frame(),
                                                         c._frame_E).matrix().reshape(-1)
                        if c.moving else np.zeros(9))
            compensation = (-plant.CalcGravityGeneralizedForces(self.plant_context) if c.gravity_compensation
                            else np.zeros(n))
            if c.joint_damping is not None:
                compensation = compensation + c.joint_damping * state[n:]
        self.compensation = compensation
        self.vector = np.concatenate([self.task_state, self.J.reshape(-1), R_WE, compensation])
        if c.moving:                         # ToolFrameSelection's S_W = R S_E Rᵀ (the kernel's own)
            self.rotation, self.S, self.S_perp, _ = c.kernel.tool_frame(R_WE, c._axes, c.selection, c._E)
        else:
            self.rotation, self.S, self.S_perp = c._identity, c.selection, c.force_law.force_projection


def _condition_ratio(metric) -> float:
    """σ_min / σ_max of the joint metric R (that of R⁻¹, the same), 1 without
    one: ``kernel.metric_condition``'s ``ratio``."""
    if metric is None:
        return 1.0
    s = np.linalg.svd(np.asarray(metric[1], dtype=float), compute_uv=False)
    return float(s[-1] / s[0]) if s.size and s[0] > 0 else 0.0

