"""A box of worlds, certified: gains that hold for every contact
stiffness, friction and payload in given ranges (``tune --stiffness-range
--friction-range --payload-range``).  ``tune_box`` certifies the box's
corners and seeded points inside it with ``hybrid_drake.studies.tuning``'s
rules and re-tunes at the worst failing world; ``box_cost`` says what the
box cost in bandwidth against the nominal world."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from hybrid_drake.studies import tuning
from hybrid_drake.studies.tuning import MAX_EFFORT_RATIO, MAX_OVERSHOOT, MIN_DECAY, TuneResult
from hybrid_drake.gains import _finite
from hybrid_drake.tasks.contact_tasks import Task

BOX_INTERIOR = 2          # seeded points inside the box certified beside its corners
BOX_ROUNDS = 3            # re-tunes at a failing world before the box is given up
BOX_SEED = 20261223


@dataclass(frozen=True)
class WorldBox:
    """The worlds a set of gains must hold: each given range (lo, hi) of
    the contact stiffness at f_d (N/m), the wall's friction μ and the
    tool's unknown payload (kg, at the tool frame's origin); None: the
    task's own value."""

    stiffness: tuple | None = None
    friction: tuple | None = None
    payload: tuple | None = None

    NAMES = ("stiffness", "friction", "payload")

    def __post_init__(self):
        for name in self.NAMES:
            bounds = getattr(self, name)
            if bounds is None:
                continue
            lo, hi = (float(b) for b in bounds)
            positive = name == "stiffness"
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi and (lo > 0 if positive else lo >= 0)):
                raise ValueError(f"--{name}-range {lo:g}:{hi:g}: give LO:HI with "
                                 f"{'0 < ' if positive else '0 <= '}LO <= HI")
            object.__setattr__(self, name, (lo, hi))

    @property
    def ranges(self) -> dict:
        return {name: getattr(self, name) for name in self.NAMES if getattr(self, name) is not None}

    def corners(self) -> list[dict]:
        """Every corner of the box: one value per given range."""
        import itertools

        ranges = self.ranges
        return [dict(zip(ranges, values)) for values in itertools.product(*ranges.values())]

    def interior(self, count: int = BOX_INTERIOR, seed: int = BOX_SEED) -> list[dict]:
        """``count`` seeded points inside the box (the stiffness log-uniform)."""
        rng = np.random.default_rng(seed)
        points = []
        for _ in range(count):
            point = {}
            for name, (lo, hi) in self.ranges.items():
                point[name] = float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) if name == "stiffness" \
                    else float(rng.uniform(lo, hi))
            points.append(point)
        return points

    def to_json(self) -> dict:
        return {name: list(bounds) for name, bounds in self.ranges.items()}


def describe_world(world: dict) -> str:
    """``2450 N/m, μ 0.8, 2 kg``: a world of a box."""
    parts = {"stiffness": lambda v: f"{v:g} N/m", "friction": lambda v: f"μ {v:g}",
             "payload": lambda v: f"{v:g} kg"}
    return ", ".join(parts[name](value) for name, value in world.items())


def tune_box(make_world: Callable[[dict], Task], nominal: Task, box: WorldBox, scheme: str,
             time_step: float = 1e-3, z_theta: str = "posture", min_decay: float = MIN_DECAY,
             max_overshoot: float = MAX_OVERSHOOT, max_effort_ratio: float = MAX_EFFORT_RATIO,
             progress: Callable | None = None, workers: int = 1, quick: bool = False) -> TuneResult:
    """Gains certified over a box of worlds: ``tune`` on the nominal task,
    then ``certify`` at every corner of ``box`` and at BOX_INTERIOR seeded
    points inside it (``make_world(world)`` builds the task of a world);
    where one fails, tune again at the worst failing world and check the
    whole box again (at most BOX_ROUNDS times).  The result's certificate is
    the worst world's; ``design["box"]`` holds the box, every world's
    largest |z|, the worst world and the bandwidth against the nominal
    world's.  ValueError naming the world that stays uncertified."""
    worlds = box.corners() + box.interior()
    nominal_result = tuning.tune(nominal, scheme, time_step, z_theta, min_decay, max_overshoot, max_effort_ratio,
                          progress, quick, workers)
    result, tuned_at = nominal_result, None
    for _ in range(BOX_ROUNDS):
        checked = []
        for world in worlds:
            c = tuning.certify(make_world(world), scheme, result.gains, time_step, samples=11,
                        z_theta=z_theta).judged(min_decay, max_overshoot, max_effort_ratio)
            checked.append((world, c, c.certified))
        failing = [entry for entry in checked if not entry[2]]
        if not failing:
            break
        world, c, _ = max(failing, key=lambda entry: entry[1].max_abs_z)
        tuned_at = world
        try:
            result = tuning.tune(make_world(world), scheme, time_step, z_theta, min_decay, max_overshoot,
                          max_effort_ratio, progress, quick, workers)
        except ValueError as error:
            raise ValueError(f"the box is not certified for {scheme}: at ({describe_world(world)}) {error}") \
                from None
    else:
        world, c, _ = max(failing, key=lambda entry: entry[1].max_abs_z)
        raise ValueError(f"the box is not certified for {scheme}: at ({describe_world(world)}) "
                         f"{c.summary()}")
    world, worst, _ = max(checked, key=lambda entry: entry[1].max_abs_z)
    omega, nominal_omega = result.design.get("omega"), nominal_result.design.get("omega")
    design = dict(result.design, box={
        "box": box.to_json(), "corners": len(box.corners()), "interior": len(worlds) - len(box.corners()),
        "worst": world, "worst_max_abs_z": _finite(worst.max_abs_z),
        "worlds": [{"world": w, "max_abs_z": _finite(c.max_abs_z), "slowest_decay": _finite(c.slowest_decay)}
                   for w, c, _ in checked],
        "tuned_at": tuned_at, "omega": omega, "nominal_omega": nominal_omega})
    return dataclasses.replace(result, certificate=worst, design=design)


def box_cost(design: dict) -> str:
    """One line: what the box cost in bandwidth against the nominal world."""
    box = design["box"]
    omega, nominal = box["omega"], box["nominal_omega"]
    cost = "" if not (omega and nominal) else (
        f"; bandwidth ω {omega:.1f} rad/s against {nominal:.1f} nominal ({100 * (omega / nominal - 1):+.0f} %)")
    where = "" if box["tuned_at"] is None else f", tuned at ({describe_world(box['tuned_at'])})"
    return (f"box certified at {box['corners']} corners and {box['interior']} points inside{where}: worst "
            f"({describe_world(box['worst'])}), largest |z| {box['worst_max_abs_z']:.6f}{cost}")
