"""What went wrong in a run, read from its logs alone: how much of each
joint limit it used (``limit_use``), the limits it exceeded
(``limits_exceeded``) and its ``problems`` — effort saturation, chatter or a
limit cycle, joints that never move, a tool that never touches, contact
lost, a limit breach, divergence, a steady force error.

Each problem is a small dict ``{"kind": KIND, "text": one line}`` (kinds:
``PROBLEM_KINDS``); a sound run has none.  Everything here works on plain
arrays (time, joint series, the contact episodes), so each detector is
tested on synthetic logs with known answers (tests/test_run_problems.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from hybrid_drake.text import counted

LIMIT_KINDS = ("position", "velocity", "effort")
LIMIT_TOLERANCE = 1e-6     # a used fraction up to 1 + this is at the limit, not beyond it

PROBLEM_KINDS = ("diverged", "never-touched", "contact-lost", "force-error", "effort-saturation", "limit-breach",
                 "chatter", "limit-cycle", "never-moves")

FORCE_ERROR_LIMIT = 0.05           # a steady force error above this (of f_d) is a problem

# Oscillation (chatter, limit cycle) detection, per task phase and signal.
OSCILLATION_WINDOW_FRACTION = 0.5  # the last half of each phase (its transient left out) ...
OSCILLATION_WINDOW_MAX = 1.0       # ... but at most its last 1 s
OSCILLATION_MIN_SAMPLES = 20       # a shorter window is not examined
OSCILLATION_MIN_CYCLES = 2.0       # a frequency must fit this many periods in the window (slower: the trend)
OSCILLATION_MIN_AMPLITUDE = 0.05   # the oscillation's amplitude must reach this fraction of the signal's scale ...
OSCILLATION_MIN_TONE = 0.5         # ... one sinusoid must explain this share of the detrended signal's variance ...
OSCILLATION_SUSTAINED = 0.7        # ... and its amplitude in the window's second half be at least this of the first's
CHATTER_PERIOD_STEPS = 4.0         # a period of at most this many steps is chatter; longer, a limit cycle
CHATTER_WINDOW = 0.1               # s: every phase is also scanned whole, in windows this long, for chatter alone
#                                    (an episode in mid-phase; a decaying ringing fails OSCILLATION_SUSTAINED)
TORQUE_SCALE_FLOOR = 0.1           # a joint's torque scale: its RMS, at least this of the largest joint's

# Joints that never move: a joint whose range over the run is at most this
# fraction of the largest joint's range, while the task's path moves.
NEVER_MOVES_FRACTION = 1e-3
MOTION_COMMANDED = 1e-3            # m: the desired path moves at least this far over the run


def problem(kind: str, text: str) -> dict:
    """One problem: its kind (``PROBLEM_KINDS``) and one line saying it."""
    if kind not in PROBLEM_KINDS:
        raise ValueError(f"unknown problem kind {kind!r}; choose one of {', '.join(PROBLEM_KINDS)}")
    return {"kind": kind, "text": text}


# Limits.

def used_fraction(kind: str, values: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The used fraction of each joint's ``kind`` limit at each sample, time
    x joint (``values`` is joint x time): position |θ − centre| / half-range
    (1: at a limit; a joint needs both limits finite), velocity and effort
    |v| / the upper limit (finite, > 0).  NaN for a joint without the limit."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if kind == "position":
        limited = np.isfinite(lower) & np.isfinite(upper) & (upper > lower)
        low, high = np.where(limited, lower, -1.0), np.where(limited, upper, 1.0)
        centre, half = 0.5 * (low + high), 0.5 * (high - low)
        used = np.abs(values - centre[:, None]) / half[:, None]
    elif kind in ("velocity", "effort"):
        limited = np.isfinite(upper) & (upper > 0)
        used = np.abs(values) / np.where(limited, upper, 1.0)[:, None]
    else:
        raise ValueError(f"unknown limit kind {kind!r}; choose one of {', '.join(LIMIT_KINDS)}")
    return np.where(limited[:, None], used, np.nan).T


def _finite(used) -> np.ndarray:
    """A used-fraction array (time x joint) with its non-finite samples (a
    diverged run's last state) as NaN: not a limit's use."""
    used = np.asarray(used if used is not None else np.zeros((0, 0)), dtype=float)
    return np.where(np.isfinite(used), used, np.nan)


def limit_use(time: np.ndarray, fractions: Mapping[str, np.ndarray], names: Mapping[str, Sequence[str]]) -> dict:
    """``{kind: {"peak": f, "joint": name, "time": s}}``: the largest used
    fraction of each kind over the run (finite samples), the joint and the
    time where it peaks; a kind no joint is limited in (all NaN) is left
    out."""
    use = {}
    for kind in LIMIT_KINDS:
        used = _finite(fractions.get(kind))
        if not used.size or not np.isfinite(used).any():
            continue
        k, joint = np.unravel_index(np.nanargmax(used), used.shape)
        use[kind] = {"peak": float(used[k, joint]), "joint": names[kind][joint], "time": float(time[k])}
    return use


def limits_exceeded(time: np.ndarray, fractions: Mapping[str, np.ndarray],
                    names: Mapping[str, Sequence[str]]) -> list[dict]:
    """``[{"joint", "kind", "first_time", "peak"}]``: every (joint, kind)
    whose used fraction went beyond 1 + LIMIT_TOLERANCE, when it first did
    (s) and its peak; in LIMIT_KINDS order, then by joint."""
    exceeded = []
    for kind in LIMIT_KINDS:
        used = _finite(fractions.get(kind))
        if not used.size:
            continue
        over = np.nan_to_num(used, nan=0.0) > 1.0 + LIMIT_TOLERANCE
        for joint in np.flatnonzero(over.any(axis=0)):
            exceeded.append({"joint": names[kind][joint], "kind": kind,
                             "first_time": float(time[np.argmax(over[:, joint])]),
                             "peak": float(np.nanmax(used[:, joint]))})
    return exceeded


def effort_saturation(effort_fraction: np.ndarray) -> float:
    """The share of the samples on which some joint's command exceeded its
    effort limit (the plant applied the limit instead); 0 without limits."""
    used = np.asarray(effort_fraction, dtype=float)
    if not used.size:
        return 0.0
    return float(np.mean(np.any(np.nan_to_num(used, nan=0.0) > 1.0 + LIMIT_TOLERANCE, axis=1)))


def _limit_problems(exceeded: list[dict], saturated: float, units: Mapping[str, str],
                    limits: Mapping[str, Mapping[str, float]]) -> list[dict]:
    """Effort saturation (from the share of steps) and one limit breach per
    kind of position or velocity limit exceeded, naming the worst joint."""
    found = []
    for kind in LIMIT_KINDS:
        entries = [e for e in exceeded if e["kind"] == kind]
        if not entries:
            continue
        worst = max(entries, key=lambda e: e["peak"])
        others = f", {len(entries)} joints over" if len(entries) > 1 else ""
        limit = limits.get(kind, {}).get(worst["joint"])
        of = f"{worst['peak']:.2f}x " + ("its half-range off centre" if kind == "position" else "its limit") \
            + (f" ({limit:g} {units[kind]})" if limit is not None and units.get(kind) else "")
        if kind == "effort":
            found.append(problem("effort-saturation", f"effort saturated on {100 * saturated:.3g}% of steps: joint "
                                 f"{worst['joint']!r} asked {of}{others}"))
        else:
            found.append(problem("limit-breach", f"{kind} limit exceeded: joint {worst['joint']!r} at {of} from "
                                 f"{worst['first_time']:.3g} s{others}"))
    return found


# Oscillations: chatter and limit cycles.

@dataclass(frozen=True)
class Oscillation:
    """A sustained oscillation of one signal in one window: its amplitude
    (the signal's unit; a sinusoid's half peak-to-peak), frequency (Hz),
    the window (s), the signal's sampling step (s) and its amplitude over
    the signal's scale."""

    signal: str
    amplitude: float
    frequency: float
    start: float
    end: float
    time_step: float
    relative: float
    unit: str = ""

    @property
    def period_steps(self) -> float:
        return 1.0 / (self.frequency * self.time_step)

    @property
    def kind(self) -> str:
        """``chatter`` (a period of at most CHATTER_PERIOD_STEPS steps, at
        Nyquist: the sign alternating every step) or ``limit-cycle``."""
        return "chatter" if self.period_steps <= CHATTER_PERIOD_STEPS + 1e-9 else "limit-cycle"

    def describe(self) -> str:
        period = f" (period {self.period_steps:.3g} steps)" if self.kind == "chatter" else ""
        unit = f" {self.unit}" if self.unit else ""
        return (f"{self.signal} ±{self.amplitude:.3g}{unit} at {self.frequency:.3g} Hz{period}, "
                f"{self.start:.3g}-{self.end:.3g} s")


def _sinusoid_amplitude(t: np.ndarray, y: np.ndarray, frequency: float) -> tuple[float, np.ndarray]:
    """The sinusoid at ``frequency`` in y(t), fitted by least squares
    together with a quadratic trend: its amplitude and the residual (at
    Nyquist the sine column vanishes on the samples and lstsq keeps the
    cosine alone)."""
    s = (t - t[0]) / max(float(t[-1] - t[0]), 1e-300) - 0.5
    basis = np.column_stack([np.ones_like(s), s, s * s, np.cos(2 * np.pi * frequency * t),
                             np.sin(2 * np.pi * frequency * t)])
    coefficients = np.linalg.lstsq(basis, y, rcond=1e-9)[0]
    return float(np.hypot(*coefficients[3:])), y - basis @ coefficients


def _peak_frequency(spectrum: np.ndarray, frequencies: np.ndarray, allowed: np.ndarray) -> float:
    """The frequency of the spectrum's largest allowed bin, refined by the
    parabola through it and its neighbours (log magnitudes)."""
    k = int(np.flatnonzero(allowed)[np.argmax(spectrum[allowed])])
    if 0 < k < spectrum.size - 1 and allowed[k - 1] and np.all(spectrum[k - 1:k + 2] > 0):
        a, b, c = np.log(spectrum[k - 1:k + 2])
        denominator = a - 2 * b + c
        if denominator < 0:
            return float(frequencies[k] + 0.5 * (a - c) / denominator * (frequencies[1] - frequencies[0]))
    return float(frequencies[k])


def find_oscillation(time: np.ndarray, signal: np.ndarray, scale: float, name: str = "signal",
                     unit: str = "") -> Oscillation | None:
    """The sustained oscillation of ``signal`` (sampled at ``time``, one
    window) if there is one, else None.

    The signal is detrended (its least-squares quadratic in time over the
    window, so a reference that ramps or bends is not taken for an
    oscillation), then its spectrum (Hann window, zero padded) gives the
    strongest frequency with at least OSCILLATION_MIN_CYCLES periods in the
    window, up to Nyquist (1/(2h): the sign alternating every step).  The
    least-squares sinusoid at that frequency is an oscillation when its
    amplitude is at least OSCILLATION_MIN_AMPLITUDE · ``scale``, it explains
    at least OSCILLATION_MIN_TONE of the detrended variance (a tone, not
    broadband noise), and its amplitude over the second half of the window
    is at least OSCILLATION_SUSTAINED of that over the first (sustained,
    not a decaying transient)."""
    t, y = np.asarray(time, dtype=float), np.asarray(signal, dtype=float)
    if t.size < OSCILLATION_MIN_SAMPLES or not np.all(np.isfinite(y)) or not (scale > 0):
        return None
    step = float(np.median(np.diff(t)))
    span = float(t[-1] - t[0]) + step
    s = (t - t[0]) / span - 0.5
    trend = np.polynomial.polynomial.polyval(s, np.polynomial.polynomial.polyfit(s, y, 2))
    r = y - trend
    variance = float(np.mean(r ** 2))
    if variance <= (1e-12 * scale) ** 2:
        return None
    n = t.size
    padded = 8 * (1 << int(math.ceil(math.log2(n))))
    window = np.hanning(n)
    spectrum = np.abs(np.fft.rfft(r * window, padded))
    frequencies = np.fft.rfftfreq(padded, step)
    allowed = frequencies >= OSCILLATION_MIN_CYCLES / span
    if not allowed.any():
        return None
    frequency = _peak_frequency(spectrum, frequencies, allowed)
    amplitude, residual = _sinusoid_amplitude(t, y, frequency)
    if amplitude < OSCILLATION_MIN_AMPLITUDE * scale:
        return None
    if 1.0 - np.mean(residual ** 2) / variance < OSCILLATION_MIN_TONE:
        return None
    half = n // 2
    first = _sinusoid_amplitude(t[:half], y[:half], frequency)[0]
    second = _sinusoid_amplitude(t[half:], y[half:], frequency)[0]
    if second < OSCILLATION_SUSTAINED * first:
        return None
    return Oscillation(name, amplitude, frequency, float(t[0]), float(t[-1]), step, float(amplitude / scale), unit)


def phase_windows(phase_starts: Sequence[float], end: float) -> list[tuple[float, float]]:
    """The windows oscillations are looked for in: the last
    OSCILLATION_WINDOW_FRACTION (at most OSCILLATION_WINDOW_MAX s) of each
    phase of the task (phases start at ``phase_starts``, s; the last runs to
    the run's ``end``), so each phase's transient — the approach, the
    impact, a start of motion — is left out."""
    starts = sorted(s for s in phase_starts if s < end) or [0.0]
    bounds = list(zip(starts, starts[1:] + [end]))
    return [(b - min(OSCILLATION_WINDOW_FRACTION * (b - a), OSCILLATION_WINDOW_MAX), b) for a, b in bounds if b > a]


def chatter_windows(phase_starts: Sequence[float], end: float) -> list[tuple[float, float]]:
    """Each phase tiled whole by windows of CHATTER_WINDOW s (the last one
    of a phase ends with it): chatter — the command's sign alternating
    every step or two — is a problem wherever it is sustained, in a
    transient too, where a limit cycle is judged at the phase's end only."""
    starts = sorted(s for s in phase_starts if s < end) or [0.0]
    windows = []
    for a, b in zip(starts, starts[1:] + [end]):
        count = max(1, int(math.floor((b - a) / CHATTER_WINDOW + 1e-9)))
        edges = np.linspace(a, b, count + 1)
        windows += [(float(lo), float(hi)) for lo, hi in zip(edges[:-1], edges[1:])]
    return windows


def oscillations(time: np.ndarray, signals: Sequence[tuple[str, np.ndarray, float, str]],
                 windows: Sequence[tuple[float, float]], chatter: Sequence[tuple[float, float]] = ()
                 ) -> list[Oscillation]:
    """Every sustained oscillation (``find_oscillation``) of each signal
    (name, values over ``time``, scale, unit) in each window (start, end, s),
    and every chatter in the ``chatter`` windows (``chatter_windows``)."""
    found = []
    for kinds, spans in ((None, windows), ("chatter", chatter)):
        for start, end in spans:
            inside = (time >= start - 1e-12) & (time <= end + 1e-12)
            for name, values, scale, unit in signals:
                oscillation = find_oscillation(time[inside], np.asarray(values)[inside], scale, name, unit)
                if oscillation is not None and kinds in (None, oscillation.kind):
                    found.append(oscillation)
    return found


def torque_scales(torque: np.ndarray) -> np.ndarray:
    """Each joint's torque scale (torque joint x time): its RMS, at least
    TORQUE_SCALE_FLOOR of the largest joint's (a joint carrying almost
    nothing is not judged by its own tiny torques)."""
    rms = np.sqrt(np.mean(np.asarray(torque, dtype=float) ** 2, axis=1)) if np.size(torque) else np.zeros(0)
    return np.maximum(rms, TORQUE_SCALE_FLOOR * (np.max(rms) if rms.size else 0.0))


def _oscillation_problems(found: Sequence[Oscillation]) -> list[dict]:
    """One problem per kind (chatter, limit cycle): the largest oscillation
    relative to its scale, and how many more signals or phases had one."""
    problems = []
    for kind, label in (("chatter", "chatter"), ("limit-cycle", "limit cycle")):
        of_kind = [o for o in found if o.kind == kind]
        if of_kind:
            worst = max(of_kind, key=lambda o: o.relative)
            signals = len({o.signal for o in of_kind})
            more = f" ({counted(signals, 'signal')}, {counted(len(of_kind), 'window')} in all)" if len(of_kind) > 1 else ""
            problems.append(problem(kind, f"{label}: {worst.describe()}{more}"))
    return problems


# Motion.

def never_moving_joints(joint_angles: np.ndarray, names: Sequence[str]) -> list[str]:
    """The joints (joint_angles time x joint) whose range over the run is at
    most NEVER_MOVES_FRACTION of the largest joint's (none if no joint moves
    at all: the task may not command motion)."""
    q = np.asarray(joint_angles, dtype=float)
    if q.shape[0] < 2:
        return []
    ranges = np.ptp(q, axis=0)
    largest = float(np.max(ranges)) if ranges.size else 0.0
    if not largest > 0:
        return list(names)
    return [names[i] for i in np.flatnonzero(ranges <= NEVER_MOVES_FRACTION * largest)]


def motion_commanded(desired_path: np.ndarray) -> bool:
    """Whether the desired path (time x coordinates, m) moves at least
    MOTION_COMMANDED from its start over the run."""
    path = np.asarray(desired_path, dtype=float)
    if path.shape[0] < 2:
        return False
    return bool(np.max(np.linalg.norm(path - path[0], axis=1)) >= MOTION_COMMANDED)


# The run's problems.

def contact_problems(touched: bool, episodes: Sequence[tuple], events: Sequence[Mapping], force: float,
                     peak_force: float) -> list[dict]:
    """Never touched (the true force never reached contact); or each loss of
    contact not caused by the task itself (a loss after a task event, as
    approach's 'wall removed', is the task's doing), as one problem."""
    if not touched:
        return [problem("never-touched", f"never touched: the true force peaked at {peak_force:.3g} N "
                                         f"(f_d {force:g} N)")]
    first_event = min((e["time"] for e in events), default=math.inf)
    losses = [(lost, back) for lost, back in episodes if lost < first_event - 1e-9]
    if not losses:
        return []
    lost, back = losses[0]
    how = "for good" if back is None else f"regained {back:.3g} s"
    more = f" ({len(losses)} losses)" if len(losses) > 1 else ""
    return [problem("contact-lost", f"contact lost at {lost:.3g} s, {how}{more}")]


def run_problems(*, diverged_reason: str, touched: bool, episodes, events, force: float, peak_force: float,
                 force_error: float, exceeded: list[dict], saturated: float, units: Mapping[str, str],
                 limits: Mapping[str, Mapping[str, float]], found: Sequence[Oscillation],
                 still: Sequence[str], moving: bool) -> list[dict]:
    """The run's problems, in PROBLEM_KINDS order; [] for a sound run."""
    problems = []
    if diverged_reason:
        problems.append(problem("diverged", f"diverged: {diverged_reason}"))
    problems += contact_problems(touched, episodes, events, force, peak_force)
    if touched and not diverged_reason and math.isfinite(force_error) and force_error > FORCE_ERROR_LIMIT:
        problems.append(problem("force-error", f"steady force error {100 * force_error:.3g}% of f_d "
                                               f"(above {100 * FORCE_ERROR_LIMIT:g}%)"))
    problems += _limit_problems(exceeded, saturated, units, limits)
    problems += _oscillation_problems(found)
    if moving and still:
        problems.append(problem("never-moves", f"joint{'s' if len(still) > 1 else ''} "
                                               f"{', '.join(repr(n) for n in still)} never moved while the path did"))
    order = {kind: i for i, kind in enumerate(PROBLEM_KINDS)}
    return sorted(problems, key=lambda p: order[p["kind"]])
