"""Stability of a contact task: closed-loop eigenvalues in contact.

For ``samples`` points along the task's path, the closed loop (the
environment's compliance, the sensor filter and the force integrator in it)
is brought to equilibrium by Newton's method on Drake's own linearization and
linearized there.  With ``time_step`` h > 0 (the default, 1 ms) it is the
discrete loop exactly as ``simulate`` builds and steps it — same plant,
contact, sensor and controller diagram, same delays — and the eigenvalues are
z-plane values (stable: |z| < 1); with h = 0 the continuous loop (hydroelastic
contact only).  The wall is the one simulated: the task's friction (by
default the material's, μ = 0.2), contact model and stiffness.

Where the linear verdict does not reach (``ContactResolution``): an
equilibrium is at rest, and there a discrete step resolves any contact, however
stiff.  While the tool slides, the contact solvers (TAMSI, lagged, SAP)
predict the next depth to first order, φ₀ + h J_n v⁺, while the arm's joints
move it along a curve: the depth the geometry finds at the next step differs
by the second-order term δ = n·[p(q + h v) − p(q) − h J_p v] ≈ ½ h² vᵀ∇²p v.
The normal force keeps the predicted depth at f_d/k, so the true depth at the
start of a step settles near f_d/k + δ.  Where the drift out of the wall, −δ,
exceeds the penetration f_d/k, the step starts with the tool outside the wall:
the contact is not in that step's problem at all, the arm is thrown against the
wall the next step, and contact is lost or the force diverges, whatever the
eigenvalues at rest say.  Measured (two-link wall-slide, stable scheme,
point-tamsi, 1 ms): at k = 1e9 N/m the depth 1e-8 m is used up at 0.094 m/s
(−δ/(h²v²) ≈ 1.1 1/m there), and contact goes at 0.91 s; at 1e12 just after the
slide starts (0.61 s); up to k ≈ 3e8 it holds.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hybrid_drake.analysis.linearization import ClosedLoopLinearizer
from hybrid_drake.analysis.eigenanalysis import Eigenanalysis, analyses_json
from hybrid_drake.analysis.equilibrium import NoEquilibriumError, solve_equilibrium
from hybrid_drake.diagrams import BuildClosedLoop, HybridGains, MakeArmPlant, check_constraint_frame
from hybrid_drake.blocks.axes import TRANSLATIONAL_AXES
from hybrid_drake.blocks.kinematics import (UnreachableError, forward_kinematics, inverse_kinematics, task_pose_and_jacobian)
from hybrid_drake.blocks.mappings import pseudoinverse
from hybrid_drake.blocks.null_space import posture_matrices
from hybrid_drake.blocks.pseudoinverse import SingularityPolicy
from hybrid_drake.tasks.contact_tasks import Task, loop_options, task_gains, tool_frame_selection


# How many instants of the task's timeline the drift check visits.
RESOLUTION_INSTANTS = 200
GUESS_REACH = 1e-2           # rad: an equilibrium found from a guess is its own only this close to it


@dataclass
class ContactResolution:
    """Whether a discrete contact step still finds the wall while the tool
    follows the task's path (module doc).  ``penetration``: the depth at f_d
    (m); ``drift``: the largest one-step drift of the tool out of the wall
    along the path, −δ (m; ≤ 0 when the steps only press it deeper);
    ``speed`` (m/s), ``path_position`` (m) and ``time`` (s) where it is
    largest."""

    penetration: float
    drift: float
    speed: float = 0.0
    path_position: float = 0.0
    time: float = 0.0
    force: float = 0.0
    time_step: float = 0.0

    @property
    def resolved(self) -> bool:
        """The drift stays within the penetration: each step starts in contact."""
        return self.drift < self.penetration

    @property
    def stiffness_limit(self) -> float:
        """The contact stiffness (N/m) above which f_d/k falls below the drift
        (point contact's f_d/k law; inf where nothing drifts out)."""
        return self.force / self.drift if self.drift > 0 else float("inf")

    def to_json(self) -> dict:
        return {"resolved": self.resolved, "penetration_m": self.penetration, "drift_m": self.drift,
                "speed_m_per_s": self.speed, "path_position_m": self.path_position, "time_s": self.time,
                "stiffness_limit_n_per_m": None if math.isinf(self.stiffness_limit) else self.stiffness_limit}

    def describe(self) -> str:
        """One clause for the text output ('' when resolved)."""
        if self.resolved:
            return ""
        return (f"but not while sliding: at {self.speed:.3g} m/s (t = {self.time:.2f} s) each "
                f"{1e3 * self.time_step:g} ms step drifts the tool {self.drift:.2g} m out of the wall, more "
                f"than its depth at f_d ({self.penetration:.2g} m), so the contact solver misses the wall "
                f"(point contact: above k = {self.stiffness_limit:.2g} N/m)")


def one_step_drift(plant, frame: str, task_axes, q, task_velocity, press, time_step: float,
                   context=None) -> float:
    """δ (m): how much deeper along ``press`` (the world direction into the
    wall) the tool centre is after one step q + h v of the joints, v = J⁺ẋ
    for the task velocity ``task_velocity``, than the first-order prediction
    h J_p v the contact solver uses (module doc); negative: out of the wall.
    ``context``: a context of ``plant`` to evaluate in (default: a new one)."""
    context = plant.CreateDefaultContext() if context is None else context
    q = np.asarray(q, dtype=float)
    v = pseudoinverse(task_pose_and_jacobian(plant, context, q, frame, task_axes)[1]) @ np.asarray(task_velocity,
                                                                                                   dtype=float)
    p, J_p = task_pose_and_jacobian(plant, context, q, frame, TRANSLATIONAL_AXES)
    p_next = task_pose_and_jacobian(plant, context, q + time_step * v, frame, TRANSLATIONAL_AXES)[0]
    return float(np.asarray(press) @ (p_next - p - time_step * J_p @ v))


def contact_resolution(task: Task, path_positions, configurations, time_step: float, plant=None,
                       instants: int = RESOLUTION_INSTANTS) -> ContactResolution:
    """The drift check along ``task``'s timeline (its ``duration``): at
    ``instants`` times, the configuration interpolated between the
    equilibria (``configurations`` at ``path_positions``, m) at the path's
    arc length s(t), the task velocity ṡ(t) dx/ds there.  A continuous loop
    (``time_step`` 0) has no step: resolved."""
    penetration = task.scenario.penetration(task.force)
    worst = ContactResolution(penetration, -math.inf, force=task.force, time_step=time_step)
    if time_step <= 0:
        return dataclasses.replace(worst, drift=0.0)
    plant = plant or MakeArmPlant(task.arm)
    positions = np.asarray(path_positions, dtype=float)
    Q = np.asarray(configurations, dtype=float).reshape(positions.size, -1)
    press = task.scenario.surfaces[0].inward_normal
    context = plant.CreateDefaultContext()
    for t in np.linspace(0.0, task.duration, instants):
        s, s_dot = task.tangential_path(t)
        if s_dot == 0.0:
            continue
        q = np.array([np.interp(s, positions, Q[:, j]) for j in range(Q.shape[1])]) if positions.size > 1 else Q[0]
        drift = -one_step_drift(plant, task.arm.end_effector, task.arm.task_axes, q, s_dot * task.path_offset(s)[1],
                                press, time_step, context)
        if drift > worst.drift:
            speed = abs(s_dot) * float(np.linalg.norm(task.path_offset(s)[1]))
            worst = dataclasses.replace(worst, drift=drift, speed=speed, path_position=float(s), time=float(t))
    return worst if math.isfinite(worst.drift) else dataclasses.replace(worst, drift=0.0)


@dataclass
class ContactStability:
    """In-contact eigenanalysis along a task's path."""

    task: Task
    scheme: str
    path_positions: np.ndarray            # tangential offsets s (m)
    configurations: list = field(default_factory=list)   # joint angles (rad)
    states: list = field(default_factory=list)           # full equilibrium states
    analyses: list = field(default_factory=list)
    damping_units: str | None = None       # of each analysis' damping_lambda
    time_step: float = 0.0
    stopped: bool = False                  # the walk along the path ended early (``contact_stability``'s stop)
    resolve: Callable | None = field(default=None, repr=False, compare=False)   # gives ``resolution``, when asked
    _resolution: ContactResolution | None = field(default=None, repr=False)

    @property
    def resolution(self) -> ContactResolution | None:
        """The drift check along the path (``contact_resolution``), made when
        first asked for (a search that only reads the roots never asks)."""
        if self._resolution is None and self.resolve is not None:
            self._resolution, self.resolve = self.resolve(), None
        return self._resolution

    @property
    def verdict(self) -> str:
        """The worst equilibrium's verdict (``Eigenanalysis.verdict``), or
        ``unresolved`` when it is stable at rest but the discrete contact
        is missed along the path (``ContactResolution``)."""
        values = self.max_abs_z if self.time_step > 0 else self.max_real_parts
        finite = np.isfinite(values)
        if not finite.any():
            return "stable"
        verdict = self.analyses[int(np.argmax(np.where(finite, values, -np.inf)))].verdict
        if verdict == "stable" and self.resolution is not None and not self.resolution.resolved:
            return "unresolved"
        return verdict

    @property
    def max_real_parts(self) -> np.ndarray:
        return np.array([a.max_real_part for a in self.analyses])

    @property
    def max_abs_z(self) -> np.ndarray:
        return np.array([a.max_abs_z for a in self.analyses])

    def to_json(self) -> dict:
        return {
            "robot": self.task.robot, "scheme": self.scheme, "task": self.task.name,
            "force": self.task.force, **self.task.scenario.describe(self.task.force),
            "verdict": self.verdict,
            "contact_resolution": None if self.resolution is None else self.resolution.to_json(),
            "path_position_m": self.path_positions.tolist(),
            "configurations": [np.asarray(q).tolist() for q in self.configurations],
            **analyses_json(self.analyses, self.damping_units),
        }


def sliding_counterpart(task: Task) -> Task:
    """The task with a frictionless pair: how the analysis sees the surface
    while the tool slides (see ``contact_stability_regimes``)."""
    surfaces = [dataclasses.replace(w, material=w.material.replace(friction=0.0)) for w in task.scenario.surfaces]
    return dataclasses.replace(task, scenario=dataclasses.replace(task.scenario, surfaces=surfaces))


def slides(task: Task) -> bool:
    """Whether the tool slides on a surface with friction during the task."""
    return task.slide > 0 and task.scenario.friction() > 0


@dataclass
class RegimeStability:
    """A task's in-contact analysis in the two friction regimes a sliding
    task goes through (``contact_stability_regimes``): ``sticking`` (at rest,
    Drake's regularized friction: a stiff viscous damper, ~2 μ f_n / v_s) and
    ``sliding`` (None when the task does not slide on a surface with friction).
    Its verdict is the worse of the two."""

    sticking: ContactStability
    sliding: ContactStability | None = None

    @property
    def results(self) -> list:
        return [r for r in (self.sticking, self.sliding) if r is not None]

    @property
    def worst(self) -> ContactStability:
        key = (lambda r: np.nanmax(r.max_abs_z)) if self.sticking.time_step > 0 else \
            (lambda r: np.nanmax(r.max_real_parts))
        return max(self.results, key=lambda r: key(r) if np.isfinite(key(r)) else -np.inf)

    @property
    def verdict(self) -> str:
        order = ["stable", "marginal", "unresolved", "unstable"]
        verdicts = [r.verdict for r in self.results]
        return max(verdicts, key=lambda v: order.index(v) if v in order else len(order))

    def to_json(self) -> dict:
        data = self.sticking.to_json()
        data["regime"] = "sticking"
        data["verdict"] = self.verdict
        if self.sliding is not None:
            data["sliding"] = {**self.sliding.to_json(), "regime": "sliding"}
        return data


class ContactLinearizer:
    """A task's closed loop in contact (continuous, or discrete at
    ``time_step`` as simulated), converted once.  With ``movable``, the wall's
    placement is a parameter of the converted diagram's context, so
    ``touch_at`` moves it to any configuration without building again."""

    def __init__(self, task: Task, scheme: str, gains: HybridGains | None = None, time_step: float = 1e-3,
                 policy: SingularityPolicy | None = None, movable: bool = False, z_theta: str = "posture",
                 constraint_frame: str = "world"):
        self.task = self.nominal = task
        self.scenario = dataclasses.replace(task.scenario, movable_surfaces=True) if movable else task.scenario
        moving = check_constraint_frame(constraint_frame) == "end_effector"
        self.loop = BuildClosedLoop(scheme, tool_frame_selection(task) if moving else task.selection,
                                    gains or task_gains(task.arm), robot=task.arm,
                                    time_step=time_step, environment=self.scenario, policy=policy,
                                    constraint_frame=constraint_frame, **loop_options(task, z_theta))
        self.linearizer = ClosedLoopLinearizer(self.loop)
        self.frame, self.axes = task.arm.end_effector, task.arm.task_axes
        self.arm = MakeArmPlant(task.arm)
        self.step = None            # m: the longest continuation step known to work along the path (None: any)

    def touch_at(self, q) -> None:
        """Moves the task's wall so that the tool touches it at joint angles
        q (``Task.touching_at``: same normal and force), in the converted
        diagram's context, and the generalized scheme's posture θ_ref to the
        task's start there."""
        self.task = self.nominal.touching_at(q, self.arm, self.frame)
        diagram_ad, context_ad = self.linearizer.diagram_ad, self.linearizer.context_ad
        plant_ad = diagram_ad.GetSubsystemByName(self.loop.plant.get_name())
        self.scenario.place_surface(plant_ad, plant_ad.GetMyMutableContextFromRoot(context_ad),
                                                   self.task.scenario.surfaces[0])
        if "posture" in self.loop.extras:
            affine = diagram_ad.GetSubsystemByName("posture").GetSubsystemByName("posture_affine")
            D, y0 = posture_matrices(self.task.q0)
            affine.UpdateCoefficients(affine.A(), affine.B(), affine.f0(), affine.C(), D, y0)

    def references(self, s: float) -> dict:
        """Constant references at arc length s along the task's path: x_d on
        the surface, zero velocity, f_d along the normal."""
        controller = self.loop.controller
        x_d = self.task.origin + self.task.path_offset(s)[0]
        m = x_d.size
        inputs = {"desired_force": self.task.force * self.task.normal}
        if self.loop.diagram.HasInputPort("desired_joint_state"):      # Zhang–Paul's, or z_θ = θ_e's
            q_d = inverse_kinematics(self.arm, [x_d], self.task.q0, self.frame, self.axes)[0]
            inputs["desired_joint_state"] = np.concatenate([q_d, np.zeros(q_d.size)])
        if self.loop.diagram.HasInputPort("desired_task_state"):
            inputs["desired_task_state"] = np.concatenate([x_d, np.zeros(m)])
        for name in controller.null_space_inputs:
            if self.loop.diagram.HasInputPort(name):
                inputs[name] = np.zeros(self.loop.diagram.GetInputPort(name).size())
        return inputs

    def _fix(self, inputs: dict) -> None:
        self.linearizer._fix_inputs(inputs)

    def _continue(self, previous, s: float, depth: int):
        """Newton at s from the equilibrium ``previous`` = (s₀, state) (see
        ``analyse``), halving the step where it fails; a step longer than
        one that failed before along this path (``step``) is halved at once
        (the same equilibria, without the failed Newton runs)."""
        s0, state0 = previous
        if depth > 0 and self.step is not None and abs(s - s0) > 1.001 * self.step:
            middle = 0.5 * (s0 + s)
            state_mid, _ = self._continue(previous, middle, depth - 1)
            return self._continue((middle, state_mid), s, depth - 1)
        guess = self.continued_guess(s, s0, state0)
        try:
            return solve_equilibrium(self.linearizer, guess, self.references(s), with_matrix=True)
        except NoEquilibriumError:
            if depth == 0:
                raise
        self.step = 0.5 * abs(s - s0) if self.step is None else min(self.step, 0.5 * abs(s - s0))
        middle = 0.5 * (s0 + s)
        state_mid, _ = self._continue(previous, middle, depth - 1)
        return self._continue((middle, state_mid), s, depth - 1)

    def continued_guess(self, s: float, s0: float, state) -> np.ndarray:
        """``state``, the equilibrium at s₀, with its joints moved by inverse
        kinematics so that the tip presses at s as deep as it pressed at s₀."""
        lin = self.linearizer
        q0 = state[lin.position_indices]
        x0 = forward_kinematics(self.arm, q0, self.frame, self.axes)
        press = float(self.task.normal @ (x0 - self.task.origin - self.task.path_offset(s0)[0]))
        target = self.task.origin + self.task.path_offset(s)[0] + press * self.task.normal
        guess = np.array(state, dtype=float)
        guess[lin.position_indices] = inverse_kinematics(self.arm, [target], q0, self.frame, self.axes)[0]
        return guess

    def initial_guess(self, s: float, q_start) -> np.ndarray:
        """The tip pressed to the depth at which the contact law gives f_d,
        at rest, the sensor reading f_d, the integrals zero (kept states)."""
        depth = self.task.scenario.penetration(self.task.force)
        target = self.task.origin + self.task.path_offset(s)[0] + depth * self.task.normal
        q = inverse_kinematics(self.arm, [target], q_start, self.frame, self.axes)[0]
        linearizer = self.linearizer
        context = self.loop.diagram.CreateDefaultContext()
        plant = self.loop.plant
        plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), np.concatenate([q, 0 * q]))
        sensor_filter = self.loop.extras["sensor_filter"]
        f = self.task.force * self.task.normal
        filter_context = sensor_filter.GetMyMutableContextFromRoot(context)
        if linearizer.discrete:
            filter_context.SetDiscreteState(f)
            delay = self.loop.extras.get("sensor_delay")
            if delay is not None:           # the delayed readings too: k samples of f
                delay.GetMyMutableContextFromRoot(context).SetDiscreteState(
                    np.tile(f, delay.A().shape[0] // f.size))
        else:
            filter_context.SetContinuousState(f)
        from hybrid_drake.analysis.state_layout import stacked_state

        return stacked_state(context, linearizer.discrete)[linearizer.kept]

    def analyse(self, s: float, q_start, previous=None, guess=None) -> tuple[np.ndarray, Eigenanalysis]:
        """(equilibrium state, eigenanalysis) at arc length s, Newton's method
        started from the pressed pose nearest ``q_start``.  With ``previous``
        = (s₀, equilibrium state at s₀), a continuation: Newton starts from
        that state with its joints moved by inverse kinematics to s (the force
        integral, the sensor and a redundant arm's self-motion kept, which the
        pressed-pose guess resets), and where it fails the step from s₀ is
        halved (up to three times).  ``guess``: a state to start Newton from
        first (the other friction regime's equilibrium there:
        ``contact_stability_regimes``), the above where it fails or the
        joints end more than ``GUESS_REACH`` from the guess's.  Raises
        ``NoEquilibriumError`` where there is none: Newton's method fails, or
        the pressed tip (or x_d) is out of the arm's reach."""
        try:
            inputs = self.references(s)
            state = None
            if guess is not None:           # an equilibrium of the same path known another way
                try:
                    state, A = solve_equilibrium(self.linearizer, guess, inputs, with_matrix=True)
                except NoEquilibriumError:
                    state = None
                q = self.linearizer.position_indices
                if state is not None and np.max(np.abs(state[q] - np.asarray(guess)[q])) > GUESS_REACH:
                    state = None            # Newton went elsewhere (another branch): not the guess's equilibrium
            if state is None and previous is None:
                state, A = solve_equilibrium(self.linearizer, self.initial_guess(s, q_start), inputs, with_matrix=True)
            elif state is None:
                state, A = self._continue(previous, s, depth=3)
        except UnreachableError as error:
            raise NoEquilibriumError(f"no equilibrium: the pressed tip is out of reach ({error})") from error
        self._fix(inputs)
        q = state[self.linearizer.position_indices]
        _, J = self.linearizer.task_state(q)
        return state, self.linearizer.analyse(A, J, in_contact=True, q=q)


def contact_stability_regimes(task: Task, scheme: str, samples: int = 11, gains: HybridGains | None = None,
                              **options) -> RegimeStability:
    """``contact_stability`` in both friction regimes of a sliding task.

    At an equilibrium the tool is at rest, and Drake's regularized friction
    there is a viscous damper of about 2 μ f_n / v_s (v_s its stiction
    speed, 1e-4 m/s): it damps what a sliding contact does not, so an
    analysis at rest alone calls stable a loop that oscillates as it slides
    (Zhang–Paul on the two-link wall-slide), and may call unstable one that
    only the sticking contact upsets.  While the tool slides, Coulomb
    friction is μ f_n against the sliding velocity: to first order no
    damping along the path (and μ f_n/|v| across it), plus μ δf_n along
    the path, which this analysis leaves out — the frictionless loop.  A task
    that slides on a surface with friction is analysed both ways: sticking
    (the task's friction) and sliding (frictionless), and passes only if both
    do.  ``options``: ``contact_stability``'s (with ``stop``, a sticking
    analysis that stopped skips the sliding one).

    Both regimes have the same equilibria — at rest the regularized friction
    force is zero; only its damping differs (measured: the Panda's
    table-circle states agree to Newton's tolerance, 2e-9) — so the smooth
    frictionless walk is the one continued along the path, and each sticking
    equilibrium starts from it (one evaluation where it is already one; the
    sticking walk's own continuation where not).  The sliding results are the
    ones the frictionless walk alone gives."""
    progress, stop = options.pop("progress", None), options.pop("stop", None)
    reached = [0]

    def forward(done, total):           # a second walk reports only past where the first one got
        if progress is not None and done > reached[0]:
            reached[0] = done
            progress(done, total)

    try:
        return RegimeWalks(task, scheme, samples, gains, **options).result(forward, stop)
    except NoEquilibriumError as error:
        failure = error
    # Stiff gains can lose Newton along the path where softer ones of the same shape do not, with the
    # same equilibria (``path_equilibria``): walk with those and start there.
    gains = gains or task_gains(task.arm)
    for scale in SOFTER_GAINS:
        reference = path_equilibria(task, scheme, softened(gains, scale), samples, **options)
        if reference is not None:
            try:
                return RegimeWalks(task, scheme, samples, gains, guesses=reference.__getitem__,
                                   **options).result(forward, stop)
            except NoEquilibriumError:
                pass
    raise failure


SOFTER_GAINS = (0.5, 0.25)      # the bandwidths (of the given gains') whose walks start a stiff loop's Newton


def softened(gains: HybridGains, scale: float) -> HybridGains:
    """``gains`` with their position bandwidth times ``scale``: Kp × scale²,
    Kv × scale (the same shape, so the same equilibria at rest)."""
    def times(value, factor):
        value_array = np.asarray(value, dtype=float) * factor
        return tuple(value_array.tolist()) if isinstance(value, (tuple, list)) else \
            value_array if isinstance(value, np.ndarray) else float(value_array)

    return dataclasses.replace(gains, kp=times(gains.kp, scale ** 2), kv=times(gains.kv, scale))


def path_equilibria(task: Task, scheme: str, gains: HybridGains | None = None, samples: int = 11,
                    **options) -> list | None:
    """The equilibrium states of the walk ``RegimeWalks`` continues along the
    path (the frictionless one of a sliding task), one per sample, with
    ``gains``; None where it finds none.  They hold for other gains of the
    scheme too — at rest the tool presses f_d at the reference, whatever the
    gains (measured: the Panda's table-circle, three gain sets, 1e-10) — so
    ``tune`` walks the path once and starts every candidate's Newton there."""
    try:
        walks = RegimeWalks(task, scheme, samples, gains, **options)
        walk = walks.sliding or walks.sticking
        return [walk.state(i) for i in range(walk.positions.size)]
    except (ValueError, RuntimeError):      # no equilibrium (NoEquilibriumError), or no loop: each candidate says
        return None


class RegimeWalks:
    """The walks along a task's path in its friction regimes
    (``contact_stability_regimes``): ``sliding`` the frictionless one (None
    where the task does not slide on a surface with friction), ``sticking``
    the task's own, each of its equilibria started from the sliding one's.
    ``guesses(i)``: states to start the first walk's Newton from (another
    loop's equilibria of the same path: ``path_equilibria``).  ``options``:
    ``PathWalk``'s."""

    def __init__(self, task: Task, scheme: str, samples: int = 11, gains: HybridGains | None = None,
                 guesses: Callable | None = None, **options):
        self.sliding = (PathWalk(sliding_counterpart(task), scheme, samples, gains, guesses=guesses, **options)
                        if slides(task) else None)
        self.sticking = PathWalk(task, scheme, samples, gains, **options,
                                 guesses=guesses if self.sliding is None else self.sliding.state)

    def at(self, i: int) -> list[Eigenanalysis]:
        """The eigenanalyses at sample i, one per regime (sticking first)."""
        return [walk.equilibrium(i)[1] for walk in (self.sticking, self.sliding) if walk is not None]

    def result(self, progress=None, stop: Callable | None = None) -> RegimeStability:
        """Both walks as a ``RegimeStability`` (``PathWalk.result``; a sticking
        walk that stopped skips the sliding one)."""
        sticking = self.sticking.result(progress, stop)
        sliding = None if self.sliding is None or sticking.stopped else self.sliding.result(None, stop)
        return RegimeStability(sticking, sliding)


def contact_stability(task: Task, scheme: str, samples: int = 11, gains: HybridGains | None = None,
                      slide: float | None = None, progress=None, time_step: float = 1e-3,
                      policy: SingularityPolicy | None = None, z_theta: str = "posture",
                      constraint_frame: str = "world", stop: Callable | None = None) -> ContactStability:
    """Eigenvalues at ``samples`` equilibria spread over ``slide`` metres of
    the wall (default: the task's own path; a task that holds one point, as
    approach does, has one equilibrium), of the loop at ``time_step``, with
    the task's constraint frame fixed in the world or moving with the tool
    (``constraint_frame``, as ``build_task_simulation``).  ``stop(analysis)``
    True ends the walk along the path at that equilibrium (``stopped``: a
    search that only needs to know the path fails somewhere)."""
    walk = PathWalk(task, scheme, samples, gains, slide, time_step, policy, z_theta, constraint_frame)
    return walk.result(progress, stop)


class PathWalk:
    """The equilibria along a task's path, found one after the other
    (``ContactLinearizer.analyse``: the first from the pressed pose, each next
    one continued from the one before) and kept, as far as they were asked
    for (``equilibrium``).  ``guesses(i)``: a state Newton starts from first
    at sample i (an exception there: the continuation alone)."""

    def __init__(self, task: Task, scheme: str, samples: int = 11, gains: HybridGains | None = None,
                 slide: float | None = None, time_step: float = 1e-3, policy: SingularityPolicy | None = None,
                 z_theta: str = "posture", constraint_frame: str = "world", guesses: Callable | None = None):
        if samples < 1:
            raise ValueError(f"--samples must be at least 1, got {samples}")
        self.task, self.scheme, self.time_step, self.guesses = task, scheme, time_step, guesses
        self.analysis = ContactLinearizer(task, scheme, gains, time_step, policy, z_theta=z_theta,
                                          constraint_frame=constraint_frame)
        slide = task.slide if slide is None else slide
        self.positions = np.linspace(0.0, slide, samples) if slide > 0 else np.zeros(1)
        self.found: list = []           # (state, eigenanalysis) per sample, in order
        self.failure: NoEquilibriumError | None = None      # where the walk ended, raised again past it

    def equilibrium(self, i: int) -> tuple[np.ndarray, Eigenanalysis]:
        """(state, eigenanalysis) at sample i (and every one before it)."""
        indices = self.analysis.linearizer.position_indices
        while len(self.found) <= i:
            if self.failure is not None:
                raise self.failure
            k = len(self.found)
            previous = (self.positions[k - 1], self.found[-1][0]) if k else None
            q = self.found[-1][0][indices] if k else self.task.q0
            guess = None
            if self.guesses is not None:
                try:
                    guess = self.guesses(k)
                except (NoEquilibriumError, ValueError, RuntimeError, IndexError):
                    guess = None
                if guess is not None and np.shape(guess) != (self.analysis.linearizer.num_states,):
                    guess = None        # another loop's state layout
            try:
                self.found.append(self.analysis.analyse(self.positions[k], q, previous, guess))
            except NoEquilibriumError as error:
                self.failure = error
                raise
        return self.found[i]

    def state(self, i: int) -> np.ndarray:
        return self.equilibrium(i)[0]

    def result(self, progress=None, stop: Callable | None = None) -> ContactStability:
        """The walk as a ``ContactStability``: ``progress(done, samples)``
        after each equilibrium, ``stop(analysis)`` True ends it there."""
        positions = self.positions
        samples = positions.size
        result = ContactStability(self.task, self.scheme, positions, time_step=self.time_step,
                                  damping_units=self.analysis.loop.controller.damping_units)
        for i in range(samples):
            state, eigen = self.equilibrium(i)
            result.configurations.append(state[self.analysis.linearizer.position_indices].copy())
            result.states.append(state)
            result.analyses.append(eigen)
            if progress is not None:
                progress(i + 1, samples)
            if stop is not None and i + 1 < samples and stop(eigen):
                result.stopped = True
                result.path_positions = positions = positions[:i + 1]
                break
        result.resolve = functools.partial(contact_resolution, self.task, positions, result.configurations,
                                           self.time_step, self.analysis.arm)
        return result
