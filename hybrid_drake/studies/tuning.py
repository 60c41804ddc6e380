"""Gains designed for the arm and certified by the loop that runs.

``tune(task, scheme)`` chooses the position and force gains of a scheme for
an arm, a task (its surface and path) and a sample period h, then
*certifies* them: the discrete linearization of the very loop that
``simulate`` steps (``hybrid_drake.analysis.stability.contact_stability``:
same plant, contact, friction, sensor, controller, period) at equilibria
along the whole task path.

The gain family
---------------
Joint-space schemes (craig-raibert, zhang-paul, generalized, stable) get
inertia-shaped per-joint gains in one bandwidth ω and damping ratio ζ,

    Kp = ω² D,   Kv = 2 ζ ω D,   D = diag M(θ₀)  (the controller's model),

and every inverse of the controller taken in the joint metric W = Kp
(``HybridGains.joint_metric = "stiffness"``, ``hybrid_drake.blocks.mappings``).
That metric is what keeps the paper's argument for (SJ)⁺ with per-joint
gains: Kp G_W and Kv G_W are symmetric positive semidefinite, so the loop
with the environment's stiffness has an energy (Lyapunov) function.  With
the Euclidean (SJ)⁺ only uniform gains Kp = k I have that property, and
uniform gains are capped by the arm's lightest direction (the Panda's and
the iiwa's last joint, ~1e-3 kg·m²): measured on the iiwa14 table-circle,
uniform gains track to 9.9 mm; inertia-shaped gains with the Euclidean
inverse are unstable (+31 1/s at ω = 80 rad/s), in the metric W = Kp they
are stable and track to 0.3–0.5 mm.  The operational-space scheme gets its
task-space stiffness ω² (1/s², inertially decoupled) and ratio ζ.

A second joint family, *inertia-matched*, shapes the gains by the whole
mass matrix at the start, Kp = ω² M(θ₀), Kv = 2ζω M(θ₀) (W = Kp again, so
the energy argument holds: Kp G_W is symmetric PSD for any SPD Kp): every
mode of the arm at θ₀ is at ω, so the sampling limit is ω h ≤ 0.5 where the
shaped family's is √λ_max(M⁻¹D) times lower — on a light arm whose wrist
inertias are far from the diagonal (the 6-joint JACO2 of tests/data:
λ_max(M⁻¹D) = 12.6) the shaped family cannot reach the bandwidth the path
needs (its certified candidates track to 2.6 mm) and the matched one can
(0.39 mm).  ``family_order``: the shaped family first unless it falls short
of the need and the matched one samples ``MATCHED_ADVANTAGE`` times
faster; the other family after, if the first certifies nothing.

The force law (feedforward k_f = 1, integral k_i, active damping k_d) is
chosen with the position gains.

What is optimised
-----------------
Lexicographic, in this order:

1. certified: the largest |z| along the path below 1 with a margin, in both
   friction regimes of a sliding task (sticking at rest and sliding:
   ``hybrid_drake.analysis.stability.contact_stability_regimes``) — the
   slowest decay rate σ = −max ln|z| / h at least ``min_decay`` (1/s);
   roots of an undriven direction (a redundant arm's self-motion, which no
   feedback of the stable scheme reaches: an exact |z| = 1, a family of
   equilibria) are excluded from the maximum and *named* in the certificate;
2. the position bandwidth ω closest to the one the path needs: the tip's
   tangential stiffness ω² (J D⁻¹ Jᵀ)⁻¹ must hold the surface's friction
   μ f_d to ``friction_error`` (0.2 mm) — stiff enough, not stiffer, so the
   loop keeps a margin to model errors and effort limits — within the
   sampling limit ω h √λ_max(M⁻¹D) ≤ 0.5 (the fastest inertia-shaped
   mode sampled at h); then stiffer, then softer, until one is certified;
3. for that ω, the force gains with the fastest slowest decay (within 10 %:
   the larger integral gain, which settles f_d sooner), whose press
   (a short simulation of the task's first phase, force read from Drake's
   contact results) overshoots f_d by at most ``max_overshoot`` — the
   contact is unilateral: a press that overshoots rebounds and can lift off
   — and asks no joint for more torque or speed than its limits in it, and
   whose static torques along the path (Jᵀf − τ_g, read from the
   equilibria) stay within ``max_effort_ratio`` of the effort limits.

The certificate (largest |z| along the path, slowest decay, margins, the
undriven roots, the press overshoot, the effort ratio) is printed by the
command line and written with the gains into the gains file.

What was refused, and why
-------------------------
Each of the tests above is a rule (``RULES``: no-equilibrium, unstable,
min-decay, max-overshoot, press-limits, max-effort, checked in that order);
``Certificate.judged`` names the first one a candidate fails with the value
measured and its bound (``failed_rule``, ``measured``, ``bound``), and a
search that certifies nothing raises ``TuneRefusal``: the candidates per
rule, and the closest candidate (``closeness``: the furthest down the rules,
then the nearest its bound) with the rule that bound it.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hybrid_drake.blocks.axes import TRANSLATIONAL_AXES
from hybrid_drake.blocks.kinematics import task_jacobian
from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.gains import (HybridGains, _finite, gains_from_json, gains_summary,  # noqa: F401  (home: gains)
                                gains_to_json)
from hybrid_drake.schemes import SCHEMES
from hybrid_drake.blocks.operational_space import OperationalSpaceOptions
from hybrid_drake.progress import ForwardProgress
from hybrid_drake.tasks.contact_tasks import Task, task_gains
from hybrid_drake.analysis.eigenanalysis import stability_verdict
from hybrid_drake.text import counted, plural

SAMPLING_FRACTION = 0.5          # ω_max h on the arm's fastest inertia-shaped mode
BANDWIDTH_RATIOS = (1.0, 1.4, 2.0, 0.7, 0.5, 0.35, 0.25, 0.18)     # of the needed bandwidth, tried in order
QUICK_BANDWIDTH_RATIOS = (1.0, 1.4, 0.7, 0.5)   # the quick search's (chosen before bandwidths capped at the
#                                                 sampling limit merge, so a cap does not drop 0.7 of the need)
FRICTION_ERROR = 2e-4            # m: the tangential error the surface's friction may cause at rest
MIN_BANDWIDTH = 5.0              # rad/s
FORCE_GRID = ((5.0, 50.0), (5.0, 100.0), (5.0, 200.0), (10.0, 100.0), (10.0, 200.0), (10.0, 400.0),
              (20.0, 100.0), (20.0, 200.0), (20.0, 400.0), (2.0, 200.0), (2.0, 400.0))   # (k_i 1/s, k_d N·s/m)
MIN_DECAY = 0.05                 # 1/s: the slowest certified mode decays at least this fast (see below)
MAX_OVERSHOOT = 0.25             # of f_d, in the press
MAX_EFFORT_RATIO = 0.8           # of each effort limit, static torque along the path
UNDRIVEN_TOLERANCE = 1e-5        # |1 − |z|| of an undriven root: the marginal band (MARGINAL_ABS_Z), so a self-motion
#   damped only by the joints' own friction (|z| = 1 − h b / M_n) is named, not certified
MAX_BANDWIDTH = 200.0            # rad/s: no need to go stiffer than this
SCREEN_SAMPLES = 11              # equilibria per candidate: as many as the certificate's (the continuation along
#                                  the path converges at once from short steps, where long ones need halving)


def joint_inertias(task: Task) -> np.ndarray:
    """D = diag M(θ₀) of the controller's model of the arm (kg·m², or kg for
    prismatic joints)."""
    plant = MakeArmPlant(task.arm, load=task.scenario.add_tool_load)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, task.q0)
    return np.diag(plant.CalcMassMatrix(context)).copy(), plant.CalcMassMatrix(context)


FAMILIES = ("shaped", "matched")   # the joint gains' shape: D = diag M(θ₀), or M(θ₀) itself
SEARCH_VERSION = 5                 # of the search (the cache of default gains keys on it): 2 = two gain families,
#                                   3 = the law cancels joint damping and damps Figure 4's self-motion,
#                                   4 = the quick search refines a passing bandwidth's force gains as the full one,
#                                   5 = every bandwidth where a screened force gain passes gets the whole grid
#                                       (after the first, where the force gains move its slowest mode), and the
#                                       matched family first where it reaches the need the shaped one cannot
MATCHED_ADVANTAGE = 1.1            # the matched family goes first where it samples this much faster, and is needed


def family_inertia(task: Task, family: str = "shaped") -> np.ndarray:
    """The matrix the joint gains are shaped by: diag M(θ₀) (``shaped``) or
    M(θ₀) (``matched``)."""
    if family not in FAMILIES:
        raise ValueError(f"unknown gain family {family!r}; choose one of {', '.join(FAMILIES)}")
    D, M = joint_inertias(task)
    return np.diag(D) if family == "shaped" else M


def sampling_limit(task: Task, time_step: float, fraction: float = SAMPLING_FRACTION, family: str = "shaped") -> float:
    """The largest ω (rad/s) with ω h √λ_max(M⁻¹K) ≤ ``fraction``: the fastest
    mode of Kp = ω² K on the arm's inertia M, sampled at h (K =
    ``family_inertia``: λ_max(M⁻¹D) ≥ 1 for D = diag M, exactly 1 for K = M)."""
    _, M = joint_inertias(task)
    lam = float(np.max(np.linalg.eigvals(np.linalg.solve(M, family_inertia(task, family))).real))
    return min(MAX_BANDWIDTH, fraction / (time_step * math.sqrt(lam)))


def needed_bandwidth(task: Task, friction_error: float = FRICTION_ERROR, family: str = "shaped") -> float:
    """ω (rad/s) at which the tip's tangential stiffness ω² (J K⁻¹ Jᵀ)⁻¹
    (translational rows along the surface; K = ``family_inertia``) holds
    μ f_d to ``friction_error``."""
    K = family_inertia(task, family)
    plant = MakeArmPlant(task.arm)
    J = task_jacobian(plant, task.q0, task.arm.end_effector, task.arm.task_axes)
    compliance = J @ np.linalg.solve(K, J.T)          # per unit ω²: (stiffness)⁻¹ ω²
    rows = [i for i, a in enumerate(task.arm.task_axes) if a in TRANSLATIONAL_AXES]
    S = task.selection[np.ix_(rows, rows)]
    c = float(np.max(np.linalg.eigvalsh(S @ compliance[np.ix_(rows, rows)] @ S)))
    mu = max(task.scenario.surfaces[0].material.friction, 0.05)
    return math.sqrt(mu * task.force * c / friction_error)


def designed_gains(task: Task, scheme: str, omega: float, zeta: float = 1.0, force_ki: float = 10.0,
                   force_kd: float = 200.0, family: str = "shaped") -> HybridGains:
    """The gain family (see the module doc) at bandwidth ``omega`` (rad/s),
    damping ratio ``zeta`` and force gains k_i (1/s), k_d (N·s/m); joint
    gains Kp = ω² K, Kv = 2ζω K with K = ``family_inertia`` (a vector for
    ``shaped``, a matrix for ``matched``), every inverse in W = Kp."""
    base = task_gains(task.arm)
    force = dict(force_kf=1.0, force_ki=float(force_ki), force_kd=float(force_kd))
    if SCHEMES[scheme].operational_space:
        options = dataclasses.replace(base.operational_space or OperationalSpaceOptions(),
                                      stiffness=float(omega) ** 2, damping_ratio=float(zeta), damping=None)
        return dataclasses.replace(base, operational_space=options, **force)
    if family == "shaped":
        D, _ = joint_inertias(task)
        return dataclasses.replace(base, kp=tuple(float(v) for v in omega ** 2 * D),
                                   kv=tuple(float(v) for v in 2 * zeta * omega * D), joint_metric="stiffness",
                                   **force)
    K = family_inertia(task, family)
    K = 0.5 * (K + K.T)
    return dataclasses.replace(base, kp=omega ** 2 * K, kv=2 * zeta * omega * K, joint_metric="stiffness", **force)


@dataclass
class Certificate:
    """What the discrete linearization of the simulated loop says of a set
    of gains along a task's path (see the module doc)."""

    scheme: str
    time_step: float
    samples: int
    max_abs_z: float                      # certified roots (undriven excluded)
    slowest_decay: float                  # −max ln|z|/h, 1/s
    abs_z_along_path: list
    path_positions: list
    undriven_roots: int = 0               # per equilibrium, |z| = 1 exactly (named, excluded)
    undriven_reason: str = ""
    press_overshoot: float | None = None  # of f_d, from contact results in a press simulation
    effort_ratio: float | None = None     # max static |τ_i|/τ_max,i along the path
    seconds: float = 0.0
    press_limit_ratio: float | None = None  # max |τ_i|/τ_max,i and |θ̇_i|/θ̇_max,i in the press simulation
    failed_rule: str | None = None        # the first of RULES it fails (``judged``), None when certified
    measured: float | None = None         # that rule's measured value (see RULES for its units)
    bound: float | None = None            # and its bound
    detail: str = ""                      # no-equilibrium: what Newton's method (or the kinematics) said

    @property
    def verdict(self) -> str:
        if not math.isfinite(self.max_abs_z):
            return "no equilibrium"
        if self.max_abs_z >= 1.0:           # never certified; on the circle to round-off it says so
            return "marginal" if stability_verdict(self.max_abs_z, True) == "marginal" else "unstable"
        return "stable" + (f" (and {self.undriven_roots} undriven {plural(self.undriven_roots, 'root')} at |z| = 1: "
                           f"{self.undriven_reason})"
                           if self.undriven_roots else "")

    @property
    def margin(self) -> float:
        """1 − max |z|."""
        return 1.0 - self.max_abs_z

    @property
    def certified(self) -> bool:
        """Stable and passing every rule it was ``judged`` by."""
        return self.failed_rule is None and self.max_abs_z < 1.0

    def judged(self, min_decay: float = MIN_DECAY, max_overshoot: float = MAX_OVERSHOOT,
               max_effort_ratio: float = MAX_EFFORT_RATIO) -> "Certificate":
        """This certificate with the first of ``RULES`` it fails, its
        measured value and bound (``failed_rule``, ``measured``, ``bound``;
        all None when it passes them all).  A figure not computed (the press
        of a screening certificate) passes its rule."""
        rule, measured, bound = None, None, None
        if not math.isfinite(self.max_abs_z):
            rule = "no-equilibrium"
            measured = self.measured if self.failed_rule == "no-equilibrium" else None     # Newton's residual
        elif self.max_abs_z >= 1.0:
            rule, measured, bound = "unstable", self.max_abs_z, 1.0
        elif not self.slowest_decay >= min_decay:
            rule, measured, bound = "min-decay", self.slowest_decay, min_decay
        elif self.press_overshoot is not None and not self.press_overshoot <= max_overshoot:
            rule, measured, bound = "max-overshoot", self.press_overshoot, max_overshoot
        elif self.press_limit_ratio is not None and self.press_limit_ratio > 1.0:
            rule, measured, bound = "press-limits", self.press_limit_ratio, 1.0
        elif self.effort_ratio is not None and self.effort_ratio > max_effort_ratio:
            rule, measured, bound = "max-effort", self.effort_ratio, max_effort_ratio
        return dataclasses.replace(self, failed_rule=rule, measured=measured, bound=bound)

    def refusal(self) -> str:
        """``fails rule NAME: measured against bound``, one line ('' when no
        rule failed)."""
        if self.failed_rule is None:
            return ""
        return f"fails rule {self.failed_rule}: {self._failure()}"

    def _failure(self) -> str:
        m, b = self.measured, self.bound
        if self.failed_rule == "no-equilibrium":
            found = self.detail or "Newton's method found no equilibrium in contact"
            return found + ("" if m is None or "residual" in found else f" (residual {m:.2e})")
        if self.failed_rule == "unstable":
            rate = math.log(m) / self.time_step
            grows = f"grows at {rate:+.3g} 1/s" if rate > 1e-6 else "marginal, on the unit circle"
            return f"largest |z| {m:.6f} ≥ 1 ({grows})"
        if self.failed_rule == "min-decay":
            return f"slowest decay {m:+.3g} 1/s < {b:g} 1/s (--min-decay)"
        if self.failed_rule == "max-overshoot":
            measured = (f"{100 * m:.1f}% of f_d" if m is not None and math.isfinite(m) else
                        "unbounded (the press diverged or never touched)")
            return f"press overshoot {measured} > {100 * b:g}% (--max-overshoot {b:g})"
        if self.failed_rule == "press-limits":
            return f"the press asks {100 * m:.0f}% of a joint's torque or speed limit (> 100%)"
        return f"static torque {100 * m:.0f}% of an effort limit > {100 * b:g}% (--max-effort {b:g})"

    def summary(self) -> str:
        text = (f"certificate: {self.verdict}; largest |z| {self.max_abs_z:.6f} along {counted(self.samples, 'equilibrium')} "
                f"(slowest decay {self.slowest_decay:+.2f} 1/s, margin {self.margin:.2e})")
        if self.press_overshoot is not None:
            text += f", press overshoot {100 * self.press_overshoot:.1f}%"
        if self.effort_ratio is not None:
            text += f", static effort {100 * self.effort_ratio:.0f}% of the limits"
        if self.press_limit_ratio is not None:
            text += f", {100 * self.press_limit_ratio:.0f}% of a limit in the press"
        if self.failed_rule is not None:
            text += f"; not certified: {self.refusal()}"
        return text

    def to_json(self) -> dict:
        data = dataclasses.asdict(self)
        data["verdict"] = self.verdict
        data["margin"] = self.margin
        data["certified"] = self.certified
        data["refusal"] = self.refusal()
        return _finite(data)

    @classmethod
    def from_json(cls, data: dict) -> "Certificate":
        """``to_json``'s certificate (derived keys dropped; a file from
        before the rules' fields reads with none failed)."""
        names = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in data.items() if k in names}
        for name in ("max_abs_z", "slowest_decay"):         # JSON's null for ±inf
            if values.get(name) is None and name in values:
                values[name] = float("inf") if name == "max_abs_z" else float("-inf")
        return cls(**values)


# The rules a certificate is judged by (``Certificate.judged``), in the order
# they are checked: a candidate that fails a later one came closer.  Each is
# named, with its measured value and bound, wherever a candidate fails it.
RULES = {
    "no-equilibrium": "Newton's method finds an equilibrium in contact along the path (measured: its residual)",
    "unstable": "largest |z| < 1 along the path (measured: the largest |z|; bound 1)",
    "min-decay": "slowest decay −ln max|z| / h ≥ --min-decay (1/s)",
    "max-overshoot": "press overshoot of f_d ≤ --max-overshoot (fraction of f_d)",
    "press-limits": "the press asks no joint for more than its torque or speed limit (fraction of the limit; bound 1)",
    "max-effort": "static torque Jᵀf − τ_g along the path ≤ --max-effort of each effort limit (fraction)",
}
RULE_HINTS = {"no-equilibrium": "check that the task is within reach (hybrid-drake stability)",
              "unstable": "try a smaller --time-step", "min-decay": "lower --min-decay",
              "max-overshoot": "raise --max-overshoot", "press-limits": "lower --force",
              "max-effort": "lower --force or move the task"}


def closeness(certificate: Certificate) -> tuple:
    """How near a judged certificate came to certified (larger is nearer):
    the later its failed rule in ``RULES``, then the smaller its excess over
    the bound (a decay: the faster)."""
    order = list(RULES)
    if certificate.failed_rule is None:
        return (len(order), 0.0)
    m = certificate.measured
    excess = math.inf if m is None or not math.isfinite(m) else (-m if certificate.failed_rule == "min-decay" else m)
    return (order.index(certificate.failed_rule), -excess)


def undriven_directions(task: Task, scheme: str) -> tuple[int, str]:
    """How many roots at |z| = 1 the scheme leaves undriven on this arm: the
    self-motion (n − rows) of a redundant arm in a scheme whose row leaves
    it ``undriven`` (``Scheme.self_motion``)."""
    n = MakeArmPlant(task.arm).num_velocities()
    extra = n - len(task.arm.task_axes)
    if extra > 0 and SCHEMES[scheme].self_motion == "undriven":
        return extra, f"the arm's self-motion ({extra} direction{'s' if extra > 1 else ''}), which the {scheme} " \
                      "scheme does not drive"
    return 0, ""


def certify(task: Task, scheme: str, gains: HybridGains, time_step: float = 1e-3, samples: int = 11,
            z_theta: str = "posture", press: bool = True, effort: bool = True, min_decay: float = MIN_DECAY,
            max_overshoot: float = MAX_OVERSHOOT, max_effort_ratio: float = MAX_EFFORT_RATIO,
            guesses=None) -> Certificate:
    """The certificate of ``gains`` on ``task`` (see the module doc),
    ``judged`` by ``min_decay`` (1/s), ``max_overshoot`` (of f_d) and
    ``max_effort_ratio`` (of each effort limit): its ``failed_rule``, if any,
    with the value measured and the bound.  ``guesses``: equilibrium states
    along the path, one per sample, Newton starts from (``path_equilibria``:
    the same for any gains of a scheme; the walk's own continuation where
    they are not one)."""
    from hybrid_drake.analysis.stability import RegimeWalks

    start = _time.perf_counter()
    undriven, reason = undriven_directions(task, scheme)

    def worst_along(regimes) -> list:
        """Per equilibrium, the worse of the friction regimes (sticking, sliding)."""
        return [max(_certified_abs_z(a, undriven, time_step) for a in analyses)
                for analyses in zip(*(r.analyses for r in regimes.results))]

    try:
        walks = RegimeWalks(task, scheme, samples, gains, time_step=time_step, z_theta=z_theta,
                            guesses=None if guesses is None else guesses.__getitem__)
        # The first contact point alone first: a candidate unstable there is refused without walking the path.
        first = max(_certified_abs_z(a, undriven, time_step) for a in walks.at(0))
        if first >= 1.0:
            return Certificate(scheme, time_step, 1, first, -math.log(first) / time_step, [first], [0.0],
                               undriven, reason, seconds=_time.perf_counter() - start).judged()
        # Along the path, a candidate is refused at the first equilibrium where it is not stable
        # (its certificate then holds the equilibria up to there).
        regimes = walks.result(stop=lambda a: _certified_abs_z(a, undriven, time_step) >= 1.0)
    except (ValueError, RuntimeError) as error:
        return Certificate(scheme, time_step, samples, float("inf"), float("-inf"), [], [], undriven, reason,
                           seconds=_time.perf_counter() - start, failed_rule="no-equilibrium",
                           measured=getattr(error, "residual", None),
                           detail=(str(error).strip().splitlines() or [type(error).__name__])[0])
    result = regimes.sticking
    along = worst_along(regimes)
    worst = max(along)
    decay = -math.log(worst) / time_step if time_step > 0 and worst > 0 else float("nan")
    certificate = Certificate(scheme, time_step, len(along), worst, decay, along,
                              [float(s) for s in result.path_positions], undriven, reason)
    if effort:
        certificate.effort_ratio = static_effort_ratio(task, result)
    if press and worst < 1.0:
        certificate.press_overshoot, certificate.press_limit_ratio = press_response(task, scheme, gains, time_step,
                                                                                    z_theta)
    certificate.seconds = _time.perf_counter() - start
    return certificate.judged(min_decay, max_overshoot, max_effort_ratio)


def _certified_abs_z(analysis, undriven: int, time_step: float) -> float:
    """The largest |z| of an equilibrium's roots without the undriven ones
    (which sit at |z| = 1 to round-off: as many as the undriven directions'
    positions and velocities are dropped)."""
    z = np.abs(np.asarray(analysis.eigenvalues if time_step > 0 else np.exp(analysis.eigenvalues), dtype=complex))
    z = np.sort(z)[::-1]
    if undriven:
        z = np.delete(z, np.flatnonzero(np.abs(z - 1.0) <= UNDRIVEN_TOLERANCE)[:2 * undriven])
    return float(z.max()) if z.size else 0.0


def static_effort_ratio(task: Task, result) -> float | None:
    """max over the equilibria of |τ_i|/τ_max,i with τ = Jᵀ f − τ_g, the
    torque the motors hold there (None without effort limits)."""
    plant = MakeArmPlant(task.arm, load=task.scenario.add_tool_load)
    limits = np.array([plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()])
    if not limits.size or not np.all(np.isfinite(limits)) or np.any(limits <= 0):
        return None
    context = plant.CreateDefaultContext()
    worst = 0.0
    for q in result.configurations:
        plant.SetPositions(context, q)
        J = task_jacobian(plant, q, task.arm.end_effector, task.arm.task_axes)
        tau = J.T @ (task.force * task.normal) - plant.CalcGravityGeneralizedForces(context)
        worst = max(worst, float(np.max(np.abs(tau) / limits)))
    return worst


def press_overshoot(task: Task, scheme: str, gains: HybridGains, time_step: float, z_theta: str) -> float:
    """The true normal force's overshoot of f_d (relative) while the task
    presses (``press_response``)."""
    return press_response(task, scheme, gains, time_step, z_theta)[0]


def press_response(task: Task, scheme: str, gains: HybridGains, time_step: float,
                   z_theta: str) -> tuple[float, float | None]:
    """(the true normal force's overshoot of f_d, relative; the largest
    ratio of a joint's commanded torque or speed to its limit, None without
    limits) while the task presses (its first 0.1 of the timeline, until the
    path starts), from a simulation of the loop with Drake's contact results."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, run_task

    press_time = task.tracking_window[0] if task.tracking_window[0] > 0 else 0.5
    short = dataclasses.replace(task, duration=press_time, events=[])
    result = run_task(build_task_simulation(short, scheme, gains, time_step, z_theta=z_theta))
    if result.diverged or not result.normal_force.size:
        return float("inf"), None
    ratios = [float(np.nanmax(r)) for r in (result.peak_effort_ratio, result.peak_velocity_ratio)
              if np.size(r) and np.any(np.isfinite(r))]
    return (float(max(0.0, (np.max(result.normal_force) - task.force) / task.force)),
            max(ratios) if ratios else None)


@dataclass
class TuneResult:
    """The gains ``tune`` chose, their certificate and how they were found."""

    gains: HybridGains
    certificate: Certificate
    design: dict
    trials: list = field(default_factory=list)
    seconds: float = 0.0


def _screen(screening: tuple, candidate) -> Certificate:
    """The screening certificate of one (ω, k_i, k_d, family) on the
    (task, scheme, time step, z_θ, the path's equilibria) of ``screening``."""
    task, scheme, time_step, z_theta, guesses = screening
    omega, ki, kd, family = candidate
    return certify(task, scheme, designed_gains(task, scheme, omega, 1.0, ki, kd, family), time_step,
                   samples=SCREEN_SAMPLES, z_theta=z_theta, press=False, effort=False, guesses=guesses)


def _screen_all(screening: tuple, candidates, workers: int, done: Callable[[], None]) -> list:
    """The screening certificates of ``candidates``, in order, on ``workers``
    processes (``runs.run_all``: ``screening``, the task among it, sent to
    each worker as a value, under any start method; each certificate is
    independent of the others': the same ones either way); ``done()``
    after each."""
    from hybrid_drake.runs import run_all

    certificates = [None] * len(candidates)

    def keep(index, certificate):
        certificates[index] = certificate
        done()

    run_all(_screen, candidates, keep, workers=workers, shared=screening)
    return certificates


def tune(task: Task, scheme: str, time_step: float = 1e-3, z_theta: str = "posture",
         min_decay: float = MIN_DECAY, max_overshoot: float = MAX_OVERSHOOT,
         max_effort_ratio: float = MAX_EFFORT_RATIO, progress: Callable | None = None,
         quick: bool = False, workers: int = 1) -> TuneResult:
    """Gains for ``scheme`` on ``task`` at ``time_step`` (see the module doc).
    ``quick``: fewer bandwidths (the default for a user's arm when no gains
    are given); a bandwidth whose screening passes gets the whole force-gain
    grid in both.  ``workers``: processes that screen a
    bandwidth's candidates side by side (the same result as one).
    Raises ValueError when no candidate is certified."""
    if time_step <= 0:
        raise ValueError("tune needs the sampled loop: --time-step must be > 0")
    return _tune(task, scheme, time_step, z_theta, min_decay, max_overshoot, max_effort_ratio, progress, quick,
                 workers)


def family_order(task: Task, scheme: str, time_step: float) -> list[str]:
    """The joint gain families in the order ``tune`` searches them: the
    shaped family (D = diag M) first, unless its sampling limit falls short
    of the bandwidth the path needs and the matched family (K = M:
    λ_max(M⁻¹K) = 1, so it samples √λ_max(M⁻¹D) times faster) reaches its
    own need or at least ``MATCHED_ADVANTAGE`` times further; the other one
    after, if the first certifies nothing.  The operational-space scheme has one family
    (its task stiffness)."""
    if SCHEMES[scheme].operational_space:
        return ["shaped"]
    limit = sampling_limit(task, time_step)
    matched_limit = sampling_limit(task, time_step, family="matched")
    matched_first = needed_bandwidth(task) > limit and (
        needed_bandwidth(task, family="matched") <= matched_limit or matched_limit > MATCHED_ADVANTAGE * limit)
    return list(reversed(FAMILIES)) if matched_first else list(FAMILIES)


class TuneRefusal(ValueError):
    """``tune`` certified no candidate.  ``closest``: the judged certificate
    that came nearest (``closeness``), its ``failed_rule`` the rule that
    bound the search; ``candidate``: its (family, ω rad/s, k_i 1/s, k_d
    N·s/m); ``counts``: candidates per failed rule, in ``RULES``' order;
    ``trials``: the search's record (as ``TuneResult.trials``)."""

    def __init__(self, scheme: str, closest: Certificate, candidate: tuple, counts: dict, trials: list = ()):
        self.scheme, self.closest, self.candidate, self.counts = scheme, closest, candidate, counts
        self.trials = list(trials)
        family, omega, ki, kd = candidate
        name = _family_name(scheme, family)
        tally = ", ".join(f"{n} {rule}" for rule, n in counts.items())
        super().__init__(f"no gains certified for {scheme} on this task ({counted(sum(counts.values()), 'candidate')}: "
                         f"{tally}); the closest ({name}, ω = {omega:.1f} rad/s, k_i = {ki:g} 1/s, k_d = {kd:g} "
                         f"N·s/m) {closest.refusal()}; {RULE_HINTS[closest.failed_rule]}")

    def to_json(self) -> dict:
        """What a gains file says of a scheme it has no gains for."""
        family, omega, ki, kd = self.candidate
        c = self.closest
        return _finite({"reason": str(self), "refusal": c.refusal(), "failed_rule": c.failed_rule,
                        "measured": c.measured, "bound": c.bound,
                        "closest": {"family": _family_name(self.scheme, family), "omega": omega, "force_ki": ki,
                                    "force_kd": kd}, "counts": dict(self.counts)})


def _family_name(scheme: str, family: str) -> str:
    return ("operational-space" if SCHEMES[scheme].operational_space else
            "inertia-shaped" if family == "shaped" else "inertia-matched")


SCREEN_FORCE_GRID = FORCE_GRID[3:6] + FORCE_GRID[-2:]   # every bandwidth is screened with these force gains; the
#                                                         full search adds the rest where one of them passes


def bandwidths(omega_needed: float, omega_max: float, quick: bool = False) -> list[float]:
    """The bandwidths a family is searched at, in order: ``BANDWIDTH_RATIOS``
    (quick: ``QUICK_BANDWIDTH_RATIOS``) of the path's need, each capped at
    the sampling limit, the same one once."""
    ratios = QUICK_BANDWIDTH_RATIOS if quick else BANDWIDTH_RATIOS
    return list(dict.fromkeys(min(omega_max, r * omega_needed) for r in ratios))


IDLE_SPREAD = 1e-3               # relative: screened slowest decays this close are one mode the force gains do not move


def force_gains_idle(decays, min_decay: float) -> bool:
    """Whether a bandwidth's screened force gains all leave its slowest mode
    where it is, and too slow: two or more passing decays, every one below
    ``min_decay`` and within IDLE_SPREAD of each other (a joint mode — the
    tip's creep — that no force gain moves, so the rest of the force grid
    cannot pass there)."""
    return len(decays) >= 2 and max(decays) < min_decay and max(decays) - min(decays) <= IDLE_SPREAD * abs(
        max(decays))


def _tune(task, scheme, time_step, z_theta, min_decay, max_overshoot, max_effort_ratio, progress, quick,
          workers) -> TuneResult:
    start = _time.perf_counter()
    screen = list(SCREEN_FORCE_GRID)
    trials = []
    bar = ForwardProgress(progress)         # the search adds work as it goes: reported forward, never back
    judge = dict(min_decay=min_decay, max_overshoot=max_overshoot, max_effort_ratio=max_effort_ratio)
    failed = {}                             # (family, ω, k_i, k_d) -> the rule its latest certificate failed
    closest = None                          # (closeness, certificate, candidate)

    def judged(candidate, certificate):
        nonlocal closest
        failed[candidate] = certificate.failed_rule
        if closest is None or closeness(certificate) > closest[0]:
            closest = (closeness(certificate), certificate, candidate)

    def refusal():
        counts = {}
        for rule in failed.values():
            counts[rule] = counts.get(rule, 0) + 1
        bar.finish()
        return TuneRefusal(scheme, closest[1], closest[2],
                           {rule: counts[rule] for rule in RULES if rule in counts}, trials)

    # Every family's bandwidths are announced at once (a search that certifies in the first family jumps
    # forward to 100 %); the full certifications are added as the screening finds their candidates.
    plans = []
    for family in family_order(task, scheme, time_step):
        omega_max = sampling_limit(task, time_step, family=family)
        omega_needed = min(max(needed_bandwidth(task, family=family), MIN_BANDWIDTH), omega_max)
        plans.append((family, omega_max, omega_needed, bandwidths(omega_needed, omega_max, quick)))
    full_grid = [g for g in FORCE_GRID if g not in screen]
    # The path's equilibria, walked once (with the softest candidate's gains, whose Newton converges
    # soonest): every candidate starts there.
    from hybrid_drake.analysis.stability import path_equilibria

    family, _, _, steps = plans[0]
    guesses = path_equilibria(task, scheme, designed_gains(task, scheme, min(steps), 1.0, *screen[0], family),
                              SCREEN_SAMPLES, time_step=time_step, z_theta=z_theta)
    bar.extend(sum(len(steps) * len(screen) + len(full_grid) for *_, steps in plans))
    for family, omega_max, omega_needed, steps in plans:
        refined = False
        for omega in steps:
            candidates = []
            grid, refine = list(screen), list(full_grid)
            while grid:
                batch, grid = grid, []
                certificates = _screen_all((task, scheme, time_step, z_theta, guesses),
                                           [(omega, ki, kd, family) for ki, kd in batch], workers, bar.step)
                for (ki, kd), c in zip(batch, certificates):
                    c = c.judged(**judge)
                    judged((family, omega, ki, kd), c)
                    trials.append({"family": family, "omega": omega, "force_ki": ki, "force_kd": kd,
                                   "max_abs_z": _finite(c.max_abs_z), "slowest_decay": _finite(c.slowest_decay),
                                   "failed_rule": c.failed_rule})
                    if c.max_abs_z < 1.0:
                        candidates.append((c.slowest_decay, ki, kd))
                # This bandwidth works: try every force gain of the full grid here — at the first such
                # bandwidth always, at a later one where the force gains move its slowest mode.
                if refine and candidates and not (refined and force_gains_idle([d for d, *_ in candidates],
                                                                                min_decay)):
                    if refined:         # (the plan announced one bandwidth's)
                        bar.extend(len(refine))
                    grid.extend(refine)
                    refine, refined = [], True
            # Fastest slowest decay first; decays within 10 % of each other (the
            # slowest mode is often the tip's creep, which the force gains do not
            # move) go by the larger k_i: the force integral settles f_d sooner.
            ranked = sorted(candidates, key=lambda c: (round(math.log(max(c[0], 1e-12)) / math.log(1.1)), c[1],
                                                       c[2]), reverse=True)
            ranked = [(decay, ki, kd) for decay, ki, kd in ranked if decay >= min_decay]
            bar.extend(len(ranked))
            for decay, ki, kd in ranked:
                gains = designed_gains(task, scheme, omega, 1.0, ki, kd, family)
                c = certify(task, scheme, gains, time_step, samples=SCREEN_SAMPLES, z_theta=z_theta, guesses=guesses,
                            **judge)
                bar.step()
                judged((family, omega, ki, kd), c)
                trial = next(t for t in reversed(trials) if (t["family"], t["omega"], t["force_ki"],
                                                              t["force_kd"]) == (family, omega, ki, kd))
                trial.update(checked=True, failed_rule=c.failed_rule)
                if c.failed_rule == "max-effort":     # the static torque: the same for any gains
                    raise refusal()
                if c.failed_rule is not None:
                    continue
                design = {"family": _family_name(scheme, family), "omega": omega, "omega_sampling_limit": omega_max,
                          "omega_needed": omega_needed, "zeta": 1.0, "force_ki": ki, "force_kd": kd,
                          "min_decay": min_decay, "max_overshoot": max_overshoot,
                          "max_effort_ratio": max_effort_ratio}
                bar.finish()
                return TuneResult(gains, c, design, trials, _time.perf_counter() - start)
    raise refusal()


def start_check(task: Task, scheme: str, gains: HybridGains, time_step: float, z_theta: str = "posture",
                policy=None) -> str:
    """One line when the loop linearized at the task's first contact point is
    unstable or marginal ('' when stable): what ``simulate`` says before it
    runs (one equilibrium, a few milliseconds after the loop is built)."""
    if time_step <= 0:
        return ""
    from hybrid_drake.analysis.stability import contact_stability_regimes

    try:
        regimes = contact_stability_regimes(task, scheme, 1, gains, slide=0.0, time_step=time_step, policy=policy,
                                            z_theta=z_theta)
    except (ValueError, RuntimeError) as error:
        return f"the loop could not be linearized at the start ({str(error).splitlines()[0]})"
    undriven, reason = undriven_directions(task, scheme)
    worst = max(_certified_abs_z(r.analyses[0], undriven, time_step) for r in regimes.results)
    z = np.abs(np.asarray(regimes.sticking.analyses[0].eigenvalues, dtype=complex))
    on_circle = int(min(np.count_nonzero(np.abs(z - 1.0) <= UNDRIVEN_TOLERANCE), 2 * undriven))
    named = (f"; {counted(on_circle, 'root')} at |z| = 1 {'is' if on_circle == 1 else 'are'} {reason}"
             if on_circle else "")
    regime = " (sticking or sliding)" if regimes.sliding is not None else ""
    rate = math.log(worst) / time_step if worst > 0 else float("-inf")
    if worst > 1.0 and rate > 1e-6:
        return (f"the loop linearized at the start is unstable{regime}: largest |z| {worst:.6f} "
                f"(ln|z|/h = {rate:+.3g} 1/s){named}; try hybrid-drake tune")
    if rate > -1e-6:
        return f"the loop linearized at the start is marginal: largest |z| {worst:.9f}{named}"
    return f"the loop is stable at the start{named}" if named else ""
