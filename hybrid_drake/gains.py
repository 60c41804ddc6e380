"""The gains, in one place: ``HybridGains`` (the two control laws'),
An & Hollerbach's Case 2 defaults, their JSON form (``gains_to_json``,
``gains_from_json``: what a gains file and every run's JSON hold) and the
one line that says them (``gains_summary``).  The defaults of the tasks'
arms are ``hybrid_drake.tasks.gains``; the gains file (a certificate, the
arm's hash, the world) is ``hybrid_drake.studies.tuning``'s."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from hybrid_drake.blocks.control_laws import APPROACH_SPEED, REAPPROACH_DISTANCE, gain_matrix
from hybrid_drake.blocks.operational_space import OperationalSpaceOptions
from hybrid_drake.schemes import SCHEMES

# An & Hollerbach's Case 2 (paper Appendix B): the two-link arm's joint gains.
CASE2_KP = (2500.0, 400.0)
CASE2_KV = (300.0, 30.0)


@dataclass
class HybridGains:
    """Gains of the two control laws.

    kp, kv: position law, N·m/rad and N·m·s/rad, one per joint (diagonal) or
    symmetric positive semidefinite n x n matrices.  force_kf,
    force_ki, force_kd: force law's proportional (N/N), integral (1/s) and
    active damping (N·s/m) gains in the force-controlled task directions;
    scalars or one per direction.  force_integral_limit (N) clamps the
    discrete force integrator (anti-windup), and with
    force_integral_contact_fraction > 0 it integrates only in contact, and
    once contact has been lost for force_contact_loss_time (s) it
    re-approaches at force_approach_speed (m/s) along f_d for at most
    force_reapproach_distance (m), then stops pushing (``ForceControlLaw``).
    inverse_dynamics: the position law's output is a joint acceleration
    (kp, kv in 1/s², 1/s) that Drake's ``InverseDynamics`` turns into
    τ = M(θ)(Kp θ_es + Kv θ̇_es) + C(θ, θ̇)θ̇ − τ_g(θ) (computed torque; it
    includes the gravity compensation).  At an equilibrium Eq. 57 becomes
    [[0, I], [−Kp G, −Kv G]]: the same G, joint gains that need not know the
    arm's inertias.
    operational_space: the operational-space scheme's options (task-space
    gains, decoupling, null-space posture; None: the defaults); kp and kv
    are not used by that scheme.
    joint_metric: the joint metric W of every inverse in the mappings
    ((SJ)⁺_W, J⁺_W, I − J⁺_W J; ``hybrid_drake.blocks.mappings``): None for
    the paper's Euclidean inverse, ``"stiffness"`` for W = Kp (which keeps
    Kp G symmetric for per-joint gains), or a symmetric positive definite
    n x n matrix (a vector: its diagonal).
    """

    kp: Sequence[float] = CASE2_KP
    kv: Sequence[float] = CASE2_KV
    force_kf: float | Sequence[float] = 0.0
    force_ki: float | Sequence[float] = 0.0
    force_kd: float | Sequence[float] = 0.0
    force_integral_limit: float = float("inf")
    force_integral_contact_fraction: float = 0.0
    force_contact_loss_time: float = 0.05
    force_approach_speed: float = APPROACH_SPEED
    force_reapproach_distance: float = REAPPROACH_DISTANCE
    inverse_dynamics: bool = False
    operational_space: OperationalSpaceOptions | None = None
    joint_metric: str | Sequence[float] | None = None

    def metric_matrix(self, num_joints: int):
        """W as an n x n matrix (None: Euclidean)."""
        if self.joint_metric is None:
            return None
        if isinstance(self.joint_metric, str):
            if self.joint_metric != "stiffness":
                raise ValueError(f"unknown joint metric {self.joint_metric!r}; choose stiffness, a matrix or None")
            return gain_matrix("kp", self.kp, num_joints)
        return gain_matrix("joint_metric", self.joint_metric, num_joints)


def gains_to_json(gains: HybridGains) -> dict:
    """A JSON-able description of ``gains`` (``gains_from_json`` inverts it)."""
    data = {}
    for f in dataclasses.fields(HybridGains):
        value = getattr(gains, f.name)
        if f.name == "operational_space":
            value = None if value is None else {k: _listify(v) for k, v in dataclasses.asdict(value).items()}
        data[f.name] = _listify(value)
    return _finite(data)


def _listify(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return [_listify(v) for v in value]
    return value


def gains_from_json(data: dict) -> HybridGains:
    """``HybridGains`` from ``gains_to_json``'s dict; ValueError on unknown
    fields."""
    names = {f.name for f in dataclasses.fields(HybridGains)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"unknown gain field(s) {', '.join(sorted(unknown))}")
    values = dict(data)
    if values.get("force_integral_limit") is None and "force_integral_limit" in values:
        values["force_integral_limit"] = float("inf")
    for name, value in values.items():
        if isinstance(value, list):
            values[name] = np.array(value, dtype=float) if value and isinstance(value[0], list) else tuple(value)
    if values.get("operational_space") is not None:
        options = {k: tuple(v) if isinstance(v, list) else v for k, v in values["operational_space"].items()}
        values["operational_space"] = OperationalSpaceOptions(**options)
    return HybridGains(**values)


def gains_summary(gains: HybridGains, scheme: str, source: str) -> str:
    """One line: the gains used and where they came from."""
    def fmt(v):
        a = np.atleast_1d(np.asarray(v, dtype=float))
        if a.ndim > 1:
            return f"{a.shape[0]}x{a.shape[1]} matrix, diagonal " + "/".join(f"{x:.4g}" for x in np.diag(a))
        return "/".join(f"{x:.4g}" for x in a)

    force = f"force k_f {fmt(gains.force_kf)}, k_i {fmt(gains.force_ki)} 1/s, k_d {fmt(gains.force_kd)} N·s/m"
    if SCHEMES[scheme].operational_space:
        o = gains.operational_space or OperationalSpaceOptions()
        position = f"K_x {fmt(o.stiffness)} 1/s², ζ {o.damping_ratio:g}"
    else:
        position = f"kp {fmt(gains.kp)} N·m/rad, kv {fmt(gains.kv)} N·m·s/rad"
        if gains.joint_metric is not None:
            position += f", joint metric {gains.joint_metric if isinstance(gains.joint_metric, str) else 'given'}"
    return f"gains of {scheme} ({source}): {position}; {force}"


def _finite(x):
    """``x`` with every non-finite float as None (JSON has no inf)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
