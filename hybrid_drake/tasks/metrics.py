"""Running a task's simulation to its figures of merit: ``run_task``, and
``evaluate`` of the logs — forces from Drake's contact results (the truth),
the measured force beside them, tracking, limits, contact episodes, and
what went wrong (``problems``: the detectors of
``hybrid_drake.tasks.problems``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.tree import PrismaticJoint

from hybrid_drake.blocks.axes import task_axis_indices
from hybrid_drake.drake_messages import drake_failure
from hybrid_drake.tasks import problems as run_checks
from hybrid_drake.tasks.definitions import Task, world_direction
from hybrid_drake.tasks.problems import LIMIT_TOLERANCE  # noqa: F401  (re-exported: contact_tasks gathers it)
from hybrid_drake.tasks.simulation import MAX_FORCE_FACTOR, MAX_JOINT_SPEED, TaskSimulation

@dataclass
class TaskResult:
    """Series and figures of merit of one run.  Every force figure is the
    true force, from Drake's contact results or, equal to them to round-off,
    from the logged joint contact torques (``truth``, the route;
    ``normal_force``: the force on the surfaces along the task's press
    direction, N); what the
    controller's sensor measured (its filtered output) is
    ``measured_normal_force``, beside it.  ``contact_episodes``: each loss
    of contact after the first touch, (lost, regained or None) times (s),
    by the true force (``contact_episodes``).  ``limit_use``,
    ``limits_exceeded`` and ``problems``: how much of each joint limit the
    run used, which it exceeded, and every problem found
    (``hybrid_drake.tasks.problems``; [] for a sound run)."""

    robot: str
    scheme: str
    task: str
    diverged: bool
    reason: str
    time: np.ndarray
    normal_force: np.ndarray
    tangential_position: np.ndarray
    desired_tangential_position: np.ndarray
    joint_angles: np.ndarray
    force: float
    force_error_steady_rel: float
    tracking_rms_m: float
    force_overshoot_rel: float
    final_joint_speed: float
    events: list
    peak_torque: np.ndarray = field(default_factory=lambda: np.zeros(0))
    peak_joint_speed: float = float("nan")
    contact_lost: float | None = None           # first loss after contact was made (s)
    contact_regained: bool = False              # whether that first loss was regained
    margin_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kinematic_margins: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))   # Conditions I, I⊥, II
    effort_ratio: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))     # |τ_i(t)|/τ_max,i, time x joint
    peak_applied_torque: np.ndarray = field(default_factory=lambda: np.zeros(0))   # the plant's, N·m (N)
    velocity_ratio: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))   # |θ̇_i(t)|/θ̇_max,i, time x joint
    joint_names: tuple = ()
    effort_limits: np.ndarray = field(default_factory=lambda: np.zeros(0))        # τ_max,i (inf: none)
    velocity_limits: np.ndarray = field(default_factory=lambda: np.zeros(0))      # θ̇_max,i (inf: none)
    surface: dict = field(default_factory=dict)     # the wall simulated: ContactScenario.describe at f_d
    measured_normal_force: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the sensor's, N
    measured_force_error_steady_rel: float = float("nan")
    touched: bool = True
    contact_episodes: list = field(default_factory=list)   # [(lost, regained or None)], s
    # The tool's path in the surface's plane (m): along the tangent and along
    # n × t (time x 2; the second column zero for a planar arm's line), the
    # desired one, and the in-surface distance between them (``tracking_rms_m``'s).
    surface_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    desired_surface_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    path_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    limit_use: dict = field(default_factory=dict)        # {kind: {"peak", "joint", "time"}}
    limits_exceeded: list = field(default_factory=list)  # [{"joint", "kind", "first_time", "peak"}]
    problems: list = field(default_factory=list)         # [{"kind", "text"}]
    truth: str = "contact-results"     # the true force's route (``hybrid_drake.tasks.simulation.truth_route``)
    sensing: str = "systems"           # the force sensor's route: Drake systems, or inside the fused tick

    @property
    def ends_in_contact(self) -> bool:
        """Touched, and every loss regained."""
        return self.touched and all(regained is not None for _, regained in self.contact_episodes)

    @property
    def contact_note(self) -> str:
        """'never touched', 'ends out of contact', the episodes, or ''."""
        if not self.touched:
            return "never touched"

        def episode(lost, back):
            return f"lost {lost:.2f} s" + (f", regained {back:.2f} s" if back is not None else "")

        shown = self.contact_episodes
        if len(shown) > MAX_EPISODES_IN_NOTE:      # the first and the last: the table stays readable
            episodes = (f"{len(shown)} losses, first {episode(*shown[0])}; ...; last {episode(*shown[-1])}")
        else:
            episodes = ", ".join(episode(*e) for e in shown)
        if not self.ends_in_contact:
            return f"ends out of contact ({episodes})"
        return episodes

    @property
    def peak_effort_ratio(self) -> np.ndarray:
        """max over the run of |τ_i|/τ_max,i per joint, τ the controller's
        command (above 1: it asked more than the limit, which the plant
        applies instead); NaN for a joint without an effort limit."""
        return _column_peaks(self.effort_ratio)

    @property
    def peak_velocity_ratio(self) -> np.ndarray:
        """max over the run of |θ̇_i|/θ̇_max,i per joint (the file's velocity
        limits; NaN for a joint without one)."""
        return _column_peaks(self.velocity_ratio)

    @property
    def conditions_met_fraction(self) -> float:
        """Share of the monitored samples where Conditions I and II both hold."""
        if not self.kinematic_margins.size:
            return float("nan")
        return float(np.mean(np.all(self.kinematic_margins >= -1e-9, axis=1)))

    def to_json(self) -> dict:
        def clean(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "robot": self.robot, "scheme": self.scheme, "task": self.task, "truth": self.truth,
            "sensing": self.sensing,
            "diverged": self.diverged, "divergence_reason": self.reason,
            "force_desired": self.force, **self.surface,
            "force_error_steady_rel": clean(self.force_error_steady_rel),
            "tracking_rms_m": clean(self.tracking_rms_m),
            "force_overshoot_rel": clean(self.force_overshoot_rel),
            "final_joint_speed": clean(self.final_joint_speed),
            "peak_torque": [clean(t) for t in self.peak_torque],
            "peak_effort_ratio": [clean(r) for r in self.peak_effort_ratio],
            "peak_applied_torque": [clean(t) for t in self.peak_applied_torque],
            "peak_velocity_ratio": [clean(r) for r in self.peak_velocity_ratio],
            "effort_limits": [clean(t) for t in self.effort_limits],
            "velocity_limits": [clean(v) for v in self.velocity_limits],
            "peak_joint_speed": clean(self.peak_joint_speed),
            "limit_use": self.limit_use, "limits_exceeded": self.limits_exceeded, "problems": self.problems,
            "contact_lost": clean(self.contact_lost),
            "contact_regained": self.contact_regained,
            "touched": self.touched, "ends_in_contact": self.ends_in_contact,
            "contact_episodes": [{"lost": clean(lost), "regained": clean(back)}
                                 for lost, back in self.contact_episodes],
            "measured_force_error_steady_rel": clean(self.measured_force_error_steady_rel),
            "conditions_met_fraction": clean(self.conditions_met_fraction),
            "margin_time": self.margin_time.tolist(),
            "condition_I_margin": np.min(self.kinematic_margins[:, :2], axis=1).tolist()
            if self.kinematic_margins.size else [],
            "condition_II_margin": self.kinematic_margins[:, 2].tolist() if self.kinematic_margins.size else [],
            "events": self.events,
            "time": self.time.tolist(),
            "normal_force": self.normal_force.tolist(),
            "measured_normal_force": self.measured_normal_force.tolist(),
            "tangential_position": self.tangential_position.tolist(),
            "desired_tangential_position": self.desired_tangential_position.tolist(),
            "surface_path_m": np.asarray(self.surface_path).tolist(),
            "desired_surface_path_m": np.asarray(self.desired_surface_path).tolist(),
            "path_error_m": np.asarray(self.path_error).tolist(),
            "joint_angles": self.joint_angles.tolist(),
        }


def _column_peaks(ratio: np.ndarray) -> np.ndarray:
    """Each column's maximum (NaN for an all-NaN column), without warnings."""
    if not ratio.size:
        return np.zeros(ratio.shape[1] if ratio.ndim == 2 else 0)
    finite = np.isfinite(ratio)
    peaks = np.max(np.where(finite, ratio, -np.inf), axis=0)
    return np.where(finite.any(axis=0), peaks, np.nan)


def _diverged(simulation, bound_force) -> str:
    context = simulation.loop_context
    state = simulation.closed_loop.diagram.GetOutputPort("state").Eval(context)
    force = simulation.true_contact_force()
    n = state.size // 2
    if not (np.all(np.isfinite(state)) and np.all(np.isfinite(force))):
        return "state or force not finite"
    if np.max(np.abs(state[n:])) > MAX_JOINT_SPEED:
        return f"joint speed above {MAX_JOINT_SPEED:g} rad/s"
    if np.linalg.norm(force) > bound_force:
        return f"contact force above {bound_force:g} N"
    return ""


def run_task(simulation: TaskSimulation, duration: float | None = None, progress=None,
             chunks: int = 100) -> TaskResult:
    """Simulates the task (stopping early if it diverges) and evaluates it."""
    task = simulation.task
    duration = task.duration if duration is None else duration
    simulator = simulation.simulator
    simulator.set_target_realtime_rate(0.0)
    simulator.Initialize()
    bound_force = max(MAX_FORCE_FACTOR * task.force, 200.0)
    pending = sorted(task.events, key=lambda e: e[0])
    reason, happened = "", []
    visualizer = simulation.closed_loop.extras.get("visualizer")
    if visualizer is not None:
        visualizer.StartRecording(False)
    for k in range(1, chunks + 1):
        target = duration * k / chunks
        while pending and pending[0][0] <= target:
            when, name, action = pending.pop(0)
            try:
                simulator.AdvanceTo(when)
            except RuntimeError as error:
                reason = f"Drake stopped the run: {drake_failure(error)}"
                break
            action(simulation)
            happened.append({"time": when, "event": name})
        if reason:
            break
        try:
            simulator.AdvanceTo(target)
        except RuntimeError as error:
            reason = f"Drake stopped the run: {drake_failure(error)}"
            break
        reason = _diverged(simulation, bound_force)
        if progress is not None:
            progress(target, duration)
        if reason:
            break
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
    return evaluate(simulation, reason, happened)


def evaluate(simulation: TaskSimulation, reason: str = "", events=None) -> TaskResult:
    """Figures of merit from the loggers: the true forces (by the run's
    route, ``simulation.truth``), the measured force beside them."""
    task = simulation.task
    context = simulation.simulator.get_context()
    logs = {name: logger.FindLog(context) for name, logger in simulation.loggers.items()}
    time = logs["state"].sample_times()
    state = logs["state"].data()
    n = state.shape[0] // 2
    m = task.normal.size
    x = logs["task_state"].data()[:m]
    normal_force = world_direction(task.arm, task.normal) @ logs["true_force"].data()
    measured = task.normal @ logs["measured_force"].data()
    tangential = task.tangent @ (x - task.origin[:, None])
    x_d = np.array([task.desired_position(t)[0] for t in time]).T.reshape(m, -1)
    desired = task.tangent @ (x_d - task.origin[:, None])
    # Tracking: the translational error along the surface (normal part and
    # orientation rows left out), whatever the path's shape.
    along = np.array([a >= 3 for a in task_axis_indices(task.arm.task_axes)]) * 1.0
    in_surface = along[:, None] * (x - x_d)
    in_surface -= np.outer(task.normal, task.normal @ in_surface)
    path_error = np.linalg.norm(in_surface, axis=0)
    across = surface_across(task)
    surface_path = np.column_stack([tangential, across @ (x - task.origin[:, None])])
    desired_surface_path = np.column_stack([desired, across @ (x_d - task.origin[:, None])])

    def window(bounds):
        return (time >= bounds[0] - 1e-12) & (time <= bounds[1] + 1e-12)

    if reason:      # keep the record up to where the run left its bounds
        speeds = np.max(np.abs(state[n:]), axis=0) if state.size else np.zeros(0)
        bad = ~np.isfinite(speeds) | (speeds > MAX_JOINT_SPEED)
        end = int(np.argmax(bad)) + 1 if bad.any() else time.size
        time, state, x = time[:end], state[:, :end], x[:, :end]
        normal_force, tangential, measured = normal_force[:end], tangential[:end], measured[:end]
        desired, path_error = desired[:end], path_error[:end]
        surface_path, desired_surface_path = surface_path[:end], desired_surface_path[:end]
    steady = window(task.steady_window)
    tracking = window(task.tracking_window)
    force_error = (abs(np.mean(normal_force[steady]) - task.force) / task.force) if steady.any() else float("nan")
    measured_error = (abs(np.mean(measured[steady]) - task.force) / task.force) if steady.any() else float("nan")
    rms = float(np.sqrt(np.mean(path_error[tracking] ** 2))) if tracking.any() else float("nan")
    overshoot = max(0.0, (np.max(normal_force) - task.force) / task.force) if normal_force.size else float("nan")
    speed = float(np.max(np.abs(state[n:, -1]))) if state.size else float("nan")
    torque = logs["actuation"].data()[:, :time.size]
    peak_torque = np.max(np.abs(torque), axis=1) if torque.size else np.full(n, np.nan)
    plant = simulation.closed_loop.plant
    effort_limits = np.asarray(plant.GetEffortUpperLimits(), dtype=float)
    velocity_limits = np.asarray(plant.GetVelocityUpperLimits(), dtype=float)
    effort_ratio = run_checks.used_fraction("effort", torque, -effort_limits, effort_limits)
    applied = logs["applied_actuation"].data()[:, :time.size]
    peak_applied = np.max(np.abs(applied), axis=1) if applied.size else np.full(n, np.nan)
    velocity_ratio = run_checks.used_fraction("velocity", state[n:], -velocity_limits, velocity_limits)
    joint_names = _actuated_joint_names(plant)
    peak_speed = float(np.max(np.abs(state[n:]))) if state.size else float("nan")
    touched, episodes = contact_episodes(time, normal_force, task.force)
    lost = episodes[0][0] if episodes else None
    regained = bool(episodes) and episodes[0][1] is not None
    margin_log = logs["kinematic_margins"]
    keep = margin_log.sample_times() <= time[-1] + 1e-12 if time.size else np.zeros(0, dtype=bool)
    limit_use, exceeded, problems = _what_happened(
        task, plant, time, state[:n], torque, normal_force, effort_ratio, velocity_ratio,
        dict(diverged_reason=reason, touched=touched, episodes=episodes, events=events or [],
             force_error=float(force_error)), desired_surface_path)
    return TaskResult(task.robot, simulation.scheme, task.name, bool(reason), reason, time, normal_force,
                      tangential, desired, state[:n].T, task.force, float(force_error), rms, float(overshoot),
                      speed, events or [], peak_torque, peak_speed, lost, regained,
                      margin_log.sample_times()[keep], margin_log.data()[:, keep].T, effort_ratio,
                      peak_applied, velocity_ratio, joint_names, effort_limits, velocity_limits,
                      task.scenario.describe(task.force), measured, float(measured_error), touched,
                      episodes, surface_path, desired_surface_path, path_error, limit_use, exceeded, problems,
                      truth=simulation.truth, sensing=simulation.sensing)


def _what_happened(task: Task, plant, time: np.ndarray, q: np.ndarray, torque: np.ndarray, normal_force: np.ndarray,
                   effort_ratio: np.ndarray, velocity_ratio: np.ndarray, outcome: dict,
                   desired_surface_path: np.ndarray) -> tuple[dict, list, list]:
    """(limit_use, limits_exceeded, problems) of a run: q (joint x time,
    rad or m) and the commanded torque (actuator x time) against the
    plant's limits, the true normal force and each torque searched for
    oscillations at the end of each phase of the task, and ``outcome``
    (divergence, contact, force error: ``run_checks.run_problems``'
    keywords)."""
    joint_names = _actuated_joint_names(plant)
    position_names, velocity_names = _coordinate_names(plant)
    fractions = {"position": run_checks.used_fraction("position", q, plant.GetPositionLowerLimits(),
                                                      plant.GetPositionUpperLimits()),
                 "velocity": velocity_ratio, "effort": effort_ratio}
    names = {"position": position_names, "velocity": velocity_names, "effort": joint_names}
    exceeded = run_checks.limits_exceeded(time, fractions, names)
    scales = run_checks.torque_scales(torque)
    signals = [("normal force", normal_force, task.force, "N")] + [
        (f"joint {name!r} torque", torque[i], scales[i], _effort_unit(plant, index))
        for i, (name, index) in enumerate(zip(joint_names, plant.GetJointActuatorIndices()))]
    found = run_checks.oscillations(time, signals, run_checks.phase_windows(task.phases, time[-1]),
                                    run_checks.chatter_windows(task.phases, time[-1])) if time.size else []
    limits = {"velocity": dict(zip(velocity_names, plant.GetVelocityUpperLimits())),
              "effort": dict(zip(joint_names, plant.GetEffortUpperLimits()))}
    problems = run_checks.run_problems(
        **outcome, force=task.force, peak_force=float(np.max(normal_force)) if normal_force.size else 0.0,
        exceeded=exceeded, saturated=run_checks.effort_saturation(effort_ratio),
        units={"velocity": "rad/s", "effort": "N·m"}, limits=limits, found=found,
        still=run_checks.never_moving_joints(q.T, position_names),
        moving=run_checks.motion_commanded(desired_surface_path))
    return run_checks.limit_use(time, fractions, names), exceeded, problems


def _actuated_joint_names(plant) -> tuple:
    """The joint each actuator drives, in actuation order."""
    return tuple(plant.get_joint_actuator(index).joint().name() for index in plant.GetJointActuatorIndices())

def _coordinate_names(plant) -> tuple[tuple, tuple]:
    """The name of the joint each position and each velocity belongs to
    (a joint with several: its name and the coordinate's index)."""
    positions = [f"#{i + 1}" for i in range(plant.num_positions())]
    velocities = [f"#{i + 1}" for i in range(plant.num_velocities())]
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        for names, start, count in ((positions, joint.position_start(), joint.num_positions()),
                                    (velocities, joint.velocity_start(), joint.num_velocities())):
            for k in range(count):
                names[start + k] = joint.name() if count == 1 else f"{joint.name()}[{k}]"
    return tuple(positions), tuple(velocities)


def _effort_unit(plant, actuator_index) -> str:
    """N for a prismatic joint's actuator, N·m otherwise."""
    return "N" if isinstance(plant.get_joint_actuator(actuator_index).joint(), PrismaticJoint) else "N·m"


def surface_across(task: Task) -> np.ndarray:
    """The unit vector in the task rows along n × t (the surface's second
    in-plane direction, translational rows only); zeros where the task has
    no third translational row (a planar arm's wall is a line)."""
    rows = task_axis_indices(task.arm.task_axes)
    translational = [k for k, a in enumerate(rows) if a >= 3]
    across = np.zeros(len(rows))
    if len(translational) < 3:
        return across
    n = np.zeros(3)
    t = np.zeros(3)
    for k in translational:
        n[rows[k] - 3], t[rows[k] - 3] = task.normal[k], task.tangent[k]
    c = np.cross(n, t)
    if np.linalg.norm(c) < 1e-12:
        return across
    c /= np.linalg.norm(c)
    for k in translational:
        across[k] = c[rows[k] - 3]
    return across


MAX_EPISODES_IN_NOTE = 2    # contact episodes written out in a note; more: the first and the last
CONTACT_MADE = 0.5          # of f_d: contact is made once the force first reaches this
CONTACT_GONE = 0.05         # of f_d: and lost when it stays below this ...
CONTACT_LOSS_TIME = 0.02    # ... for this long (s), so an impact's bounce is not a loss


def contact_episodes(time, normal_force, force: float) -> tuple[bool, list]:
    """(touched, [(lost, regained or None), ...]): whether contact was ever
    made (the force reaching CONTACT_MADE · f_d, at once), then each time it
    was lost (the force below CONTACT_GONE · f_d for CONTACT_LOSS_TIME, so an
    impact's bounce is no loss) and when it was made again (back above
    CONTACT_MADE · f_d for CONTACT_LOSS_TIME, not a rebound), or None if it
    ends lost."""
    touching = normal_force >= CONTACT_MADE * force
    made = np.flatnonzero(touching)                      # a first touch counts at once
    if made.size == 0:
        return False, []
    episodes, start = [], int(made[0])
    gone = normal_force < CONTACT_GONE * force
    while True:
        lost = _sustained(time, gone, start)
        if lost is None:
            return True, episodes
        back = _sustained(time, touching, lost)
        episodes.append((float(time[lost]), None if back is None else float(time[back])))
        if back is None:
            return True, episodes
        start = back


def contact_loss(time, normal_force, force: float) -> tuple[float | None, bool]:
    """(the first loss of contact after it was made, whether it was made
    again afterwards); (None, False) if it never was lost
    (``contact_episodes``' first episode)."""
    _, episodes = contact_episodes(time, normal_force, force)
    if not episodes:
        return None, False
    return episodes[0][0], episodes[0][1] is not None


def _sustained(time, condition, start: int) -> int | None:
    """The first index from ``start`` where ``condition`` begins and then
    holds for CONTACT_LOSS_TIME."""
    begin = None
    for k in range(start, time.size):
        if condition[k]:
            begin = k if begin is None else begin
            if time[k] - time[begin] >= CONTACT_LOSS_TIME - 1e-12:
                return begin
        else:
            begin = None
    return None
