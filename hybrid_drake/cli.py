"""The ``hybrid-drake`` command line.

    hybrid-drake root-locus --scheme NAME[,NAME...]|all --theta1 DEG --theta2=START:STOP:STEPS ...
    hybrid-drake root-locus --robot NAME|FILE --joint NAME|INDEX --range=START:STOP:STEPS --at DEG,... ...
    hybrid-drake reproduce [--out DIR]
    hybrid-drake simulate --robot two-link --scheme NAME[,NAME...]|all --task wall-slide|approach|stretch ...
    hybrid-drake stability --robot two-link --scheme NAME[,NAME...]|all --task wall-slide --samples N ...
    hybrid-drake stability-map --robot NAME|FILE --scheme all --joints 1,2 --grid N [--gains FILE] ...
    hybrid-drake sweep --robot NAME|FILE --task wall-slide --scheme all --vary NAME=START:STOP[:log]:COUNT ... [--gains FILE]

Bad input — including an output path that cannot be written, and a run
larger than the limits below — ends with one line on stderr and exit status
2, before anything is computed or written.  Every file written is reported
as a ``wrote PATH`` line on stdout as it is written; progress goes to
stderr.  Every command hands all its outputs to one call of
``outputs.reserve`` before computing: two outputs on one path are refused,
the files are created (empty), the one sure test that they can be written,
and an output folder (sweep's, reproduce's) is locked, so a second command
writing into it is refused; a command that ends without writing a file (an
error, an interrupt) removes the empty files and folders it made.

Exit status (``EXIT_CODES``): 0 done; 1 a write failed after the checks
(disk full); 2 bad input; 3 a computation failed (a scheme with no
equilibrium, a sweep's runs or a map's cells that raised) — the rest was
reported and written; 130 interrupted (Ctrl-C), 143 terminated (SIGTERM):
what had finished was written, no worker process is left.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import json
import math
import re
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, SCHEMES, HybridGains
from hybrid_drake.drake_messages import drake_failure, drake_messages
from hybrid_drake.progress import Progress
from hybrid_drake.runs import (EXIT_INTERRUPTED, EXIT_TERMINATED, Terminated, capped_workers, sigterm_raises,
                               start_method)
from hybrid_drake.analysis.linearization import PARALLEL_LOCUS_MIN
from hybrid_drake.analysis.equilibrium import NoEquilibriumError
from hybrid_drake.analysis.eigenanalysis import damping_summary, deflation_summary
from hybrid_drake.analysis.reproduce import root_locus_sweep, sweep_configurations, theta2_sweep
from hybrid_drake.models import robot_label
from hybrid_drake.outputs import Output, release, reserve
from hybrid_drake.text import counted, plural
from hybrid_drake.blocks.selection import selection_matrix, validate_projection

EXIT_BAD_INPUT = 2                # bad input, refused before anything is computed
EXIT_COMPUTATION_FAILED = 3       # a computation failed (a scheme, runs, cells); what succeeded is written

# Size limits: larger runs are refused (memory and time grow with them).
MAX_DURATION = 3600.0           # s simulated
MAX_STEPS = 3_600_000           # simulated time steps (3600 s at 1 ms)
MAX_POINTS = 100_000            # root-locus configurations per scheme
MAX_SAMPLES = 1000              # stability equilibria per scheme
CHECK_INTERVAL = 0.05           # s simulated between divergence checks and progress reports


class InputError(ValueError):
    """Bad command-line input; reported as one line."""


# Argument parsing.

class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends "(default: …)" to every option that has a default to show."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False or action.default == []:
            return action.help
        return super()._get_help_string(action)

    def _split_lines(self, text, width):       # keep zhang-paul, hydroelastic-sap-5mm whole
        return textwrap.wrap(re.sub(r"\s+", " ", text).strip(), width, break_on_hyphens=False)


class _TableEpilogFormatter(_HelpFormatter):
    """Keeps the lines of a text that has them (a table in the epilog);
    wraps a paragraph as usual."""

    def _fill_text(self, text, width, indent):
        if "\n" not in text:
            return super()._fill_text(text, width, indent)
        lines = []
        for line in text.splitlines():
            row = re.match(r"( +\S+ +)", line)           # a table row: continue under its second column
            hang = " " * len(row.group(1)) if row else ""
            lines.append(textwrap.fill(line, width, initial_indent=indent, subsequent_indent=indent + hang))
        return "\n".join(lines)


class _CommandsFormatter(_HelpFormatter):
    """Aligns the list of commands: argparse measures the commands without
    the indent it then prints them with."""

    def add_argument(self, action):
        super().add_argument(action)
        if isinstance(action, argparse._SubParsersAction):
            self._action_max_length += 4


class _CommandsEpilogFormatter(_CommandsFormatter, _TableEpilogFormatter):
    """The commands aligned, the epilog's table kept."""


EXIT_CODES = (
    (0, "done"),
    (1, "a file could not be written after the checks (disk full)"),
    (EXIT_BAD_INPUT, "bad input (one line on stderr), refused before anything is computed or written"),
    (EXIT_COMPUTATION_FAILED, "a computation failed — a scheme with no equilibrium (stability), runs that raised "
                              "(sweep), cells that raised (stability-map), no scheme certified (tune); each is "
                              "named, and what succeeded is printed and written"),
    (EXIT_INTERRUPTED, "interrupted (Ctrl-C): what had finished is printed and written (a sweep's records, "
                       "simulate's schemes), no worker process is left"),
    (EXIT_TERMINATED, "terminated (SIGTERM), likewise"),
)


# Values such as -90:90:11 or -1,1 start like an option; these are values.
_NEGATIVE_VALUE = re.compile(r"^-\.?\d")


class _Parser(argparse.ArgumentParser):
    """One-line errors (no usage dump); an argument that starts with a
    minus and a digit is a value (``--theta2 -90:90:11``, ``--kp -1,1``)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_VALUE

    def error(self, message):
        raise InputError(message)


def package_version() -> str:
    """The installed distribution's version (or the package's own)."""
    try:
        return importlib.metadata.version("hybrid-drake")
    except importlib.metadata.PackageNotFoundError:
        import hybrid_drake

        return getattr(hybrid_drake, "__version__", "unknown")


def parse_numbers(text: str, name: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part.strip() != ""]
    except ValueError:
        raise InputError(f"{name} must be comma-separated numbers, got {text!r}") from None
    if not values:
        raise InputError(f"{name} is empty")
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{name} contains NaN or infinity: {text!r}")
    return values


def parse_range(text: str, name: str = "--theta2", max_steps: int = MAX_POINTS) -> np.ndarray:
    """START:STOP:STEPS (degrees; 1 ≤ STEPS ≤ ``max_steps`` points, ends included)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise InputError(f"{name} must be START:STOP:STEPS, got {text!r}")
    start, stop = parse_numbers(parts[0], f"{name} START")[0], parse_numbers(parts[1], f"{name} STOP")[0]
    try:
        steps = int(parts[2])
    except ValueError:
        raise InputError(f"{name} STEPS must be a whole number, got {parts[2]!r}") from None
    if steps < 1:
        raise InputError(f"{name} STEPS must be at least 1, got {steps}")
    if steps > max_steps:
        raise InputError(f"{name} STEPS must be at most {max_steps}, got {steps}")
    return np.linspace(start, stop, steps)


def parse_selection(text: str, frame_deg: float = 0.0) -> np.ndarray:
    """'0,1' → diag(0, 1) in a task frame rotated by ``frame_deg`` about z;
    'a,b;c,d' → the full matrix in world axes (validated as a projection;
    a frame angle is refused with it, since it would be ignored)."""
    if ";" in text:
        if frame_deg != 0.0:
            raise InputError("--frame-angle rotates a diagonal --selection only; a matrix --selection is "
                             "already in world axes (write R diag(s) Rᵀ)")
        rows = [parse_numbers(row, "--selection row") for row in text.split(";")]
        if len({len(r) for r in rows}) != 1:
            raise InputError("--selection rows have different lengths")
        return validate_projection(np.array(rows), name="--selection")
    axes = parse_numbers(text, "--selection")
    angle = math.radians(frame_deg)
    R = None
    if frame_deg != 0.0:
        if len(axes) != 2:
            raise InputError("--frame-angle rotates a planar (2-axis) task frame only")
        R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    return selection_matrix(axes, R)


def _require_position_axis(selection: np.ndarray) -> None:
    """S = 0 in free space: no feedback at all, every root structural."""
    if not np.any(np.abs(selection) > 1e-12):
        raise InputError("--selection selects no position-controlled axis (S = 0): in free space the loop then "
                         "has no feedback and every eigenvalue is a structural zero; select at least one axis")


def _finite(value: float, name: str) -> float:
    if not math.isfinite(value):
        raise InputError(f"{name} must be finite, got {value}")
    return value


def _time_step(value: float, allow_zero: bool) -> float:
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise InputError(f"--time-step must be {'>= 0' if allow_zero else '> 0'} s, got {value}")
    return float(value)


def _schemes(text: str) -> list[str]:
    """'all', one scheme, or a comma list (duplicates dropped)."""
    from hybrid_drake.diagrams import check_scheme

    if text.strip() == "all":
        return list(SCHEMES)
    names = [name.strip() for name in text.split(",")]
    if not all(names):
        raise InputError(f"--scheme has an empty entry: {text!r}")
    return list(dict.fromkeys(check_scheme(name) for name in names))


def _policy(args):
    from hybrid_drake.blocks.pseudoinverse import SingularityPolicy

    return SingularityPolicy(args.rcond, args.damping, args.damping_threshold)


def json_text(data) -> str:
    """``data`` as JSON text, one line per top-level key (or item), each
    value written by json's C encoder (``indent`` would take its pure-Python
    one: most of a long root locus's write)."""
    if isinstance(data, dict) and data:
        items = (json.dumps({key: value})[1:-1] for key, value in data.items())     # "key": value
        return "{\n " + ",\n ".join(items) + "\n}"
    if isinstance(data, list) and data:
        return "[\n " + ",\n ".join(json.dumps(value) for value in data) + "\n]"
    return json.dumps(data)


def write_json(path, data) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json_text(data))
    return path


def wrote(path) -> None:
    print(f"wrote {path}")


# Numbers a person can read.

def format_fixed(value, digits: int = 3, max_decimals: int = 3) -> str:
    """``value`` to ``digits`` significant digits in fixed-point notation,
    never an exponent (1712.3 → '1712', 17.123 → '17.1', 0.6123 → '0.612'),
    at most ``max_decimals`` decimals ('<0.001' below them); '-' for None
    and NaN."""
    if value is None or not math.isfinite(value):
        return "-"
    if value == 0:
        return "0"
    smallest = 10.0 ** -max_decimals
    if abs(value) < 0.5 * smallest:
        return f"<{smallest:.{max_decimals}f}" if value > 0 else f">-{smallest:.{max_decimals}f}"
    rounded = float(f"{value:.{digits - 1}e}")         # 99.97 → 100: three digits, not four
    magnitude = math.floor(math.log10(abs(rounded)))
    decimals = min(max(0, digits - 1 - magnitude), max_decimals)
    return f"{value:.{decimals}f}"


def format_percent(fraction) -> str:
    """A relative value as a percentage: 17.1 → '1710%', 0.0061 → '0.610%'."""
    if fraction is None or not math.isfinite(fraction):
        return "-"
    return format_fixed(100.0 * fraction) + "%"


def format_contact_loss(lost, regained: bool, touched: bool = True, losses: int = 1) -> str:
    """The table's contact column: 'not touched'; '-' (touched, never
    lost); '1.91 s' (the first loss, the run ending out of contact) or
    '1.91 s, back' (ending in contact again); with several ``losses``
    their count after the first one's time ('1.91 s ×3, back')."""
    if not touched:
        return "not touched"
    if lost is None:
        return "-"
    return f"{lost:.2f} s" + (f" ×{losses}" if losses > 1 else "") + (", back" if regained else "")


# root-locus.

_SCHEME_HELP = f"one of {', '.join(SCHEMES)}; a comma list of them; or all"
_THETA2_DEFAULT = "90:70:201"
JOINT_RANGE_POINTS = 181        # --range's default: the joint's limits (or ±180°) in this many points
JOINT_LIMIT_MARGIN_DEG = 1.0    # default sweeps stop this far short of a joint's limits


def _add_root_locus(subparsers):
    from hybrid_drake.models import ROBOTS

    p = subparsers.add_parser(
        "root-locus", help="closed-loop eigenvalues over a sweep of one joint (free space)",
        description="Builds each scheme's free-space closed loop, linearizes it at equilibria along a sweep of one "
                    "joint, the others held (x_d = the tip, at rest), and reports the eigenvalues.  Defaults are "
                    "An & Hollerbach's Case 2: the two-link arm's θ2 sweep (--theta1, --theta2); any arm's joint "
                    "with --robot, --joint, --range and --at.")
    p.add_argument("--robot", default="two-link",
                   help=f"the arm: {', '.join(ROBOTS)}, or a .urdf/.sdf file of your own (with --end-effector)")
    p.add_argument("--end-effector", metavar="FRAME", default=None,
                   help="the end-effector frame whose task rows are controlled (required with a robot file; "
                        "default: the named robot's own)")
    _add_package_path_argument(p)
    p.add_argument("--scheme", default="zhang-paul",
                   help=_SCHEME_HELP + " (several: --json/--plot write PATH_<scheme>.EXT per scheme)")
    p.add_argument("--theta1", type=float, default=None, metavar="DEG",
                   help="two-link arm: the fixed angle θ1 (degrees) of the θ2 sweep (default: 0)")
    p.add_argument("--theta2", default=None, metavar="START:STOP:STEPS",
                   help=f"two-link arm: θ2 sweep (degrees): STEPS points from START to STOP, ends included, at most "
                        f"{MAX_POINTS}; negative values work (--theta2 -90:90:11) (default: {_THETA2_DEFAULT})")
    p.add_argument("--joint", default=None, metavar="NAME|INDEX",
                   help="the joint swept: its name in the model (e.g. panda_joint4) or its 1-based index; needed "
                        "for every robot but two-link, whose sweep without it is --theta2's")
    p.add_argument("--range", dest="joint_range", default=None, metavar="START:STOP:STEPS",
                   help=f"the --joint sweep (degrees), as --theta2 (default: the joint's limits less "
                        f"{JOINT_LIMIT_MARGIN_DEG:g}° at each end — at a limit the discrete plant's joint-limit "
                        f"constraint acts —, or -180:180 if it has none, in {JOINT_RANGE_POINTS} points)")
    p.add_argument("--at", default=None, metavar="DEG,...",
                   help="with --joint: the other joints' angles (degrees), one per other joint in order, or one "
                        "per joint with the swept one's ignored (default: the robot's start — the Panda's ready "
                        "pose, a robot file's bent start — and zeros for two-link and three-link, which have none)")
    p.add_argument("--selection", default=None,
                   help="S: its diagonal in the robot's task rows (x, y for the planar arms; rx, ry, rz, x, y, z "
                        "for the Panda; 1 position, 0 force controlled) or a whole matrix ('a,b;c,d', world axes); "
                        "at least one position-controlled axis (default: Case 2's 0,1 — x force, y position "
                        "controlled — for x, y rows; otherwise z force controlled and every other row position "
                        "controlled, e.g. 1,1,1,1,1,0 for the Panda)")
    p.add_argument("--frame-angle", type=float, default=0.0, metavar="DEG",
                   help="rotation of the task frame about z (diagonal --selection of a 2-row task only)")
    p.add_argument("--kp", default=None,
                   help="position gains Kp, one per joint or one for all (N·m/rad), non-negative (default: Case "
                        f"2's {','.join(f'{k:g}' for k in CASE2_KP)} for two-link; the contact tasks' gains "
                        "otherwise: hybrid_drake.tasks.contact_tasks.task_gains)")
    p.add_argument("--kv", default=None,
                   help="velocity gains Kv, one per joint or one for all (N·m·s/rad), non-negative (default: Case "
                        f"2's {','.join(f'{k:g}' for k in CASE2_KV)} for two-link; as --kp otherwise)")
    p.add_argument("--time-step", type=float, default=0.0, metavar="H",
                   help="0: the continuous loop (the paper's figures); H > 0: the discrete loop at period H s "
                        "(z-plane eigenvalues, stable iff |z| < 1)")
    _add_policy_arguments(p)
    p.add_argument("--json", metavar="PATH", help="write the eigenvalues and Conditions I/II as JSON")
    p.add_argument("--plot", metavar="PATH", help="write the root locus as an image (PNG, PDF or SVG)")
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="processes for the linearizations (0: all cores; a sweep uses them only from "
                        f"{PARALLEL_LOCUS_MIN} configurations per process)")
    p.set_defaults(run=run_root_locus)


def _add_policy_arguments(p) -> None:
    """The singularity policy of every mapping (hybrid_drake.blocks.pseudoinverse)."""
    from hybrid_drake.blocks.pseudoinverse import DEFAULT_DAMPING, DEFAULT_DAMPING_THRESHOLD, DEFAULT_RCOND

    p.add_argument("--rcond", type=float, default=DEFAULT_RCOND,
                   help="singularity policy: rank threshold of every pseudoinverse (dimensionless): singular "
                        "values below rcond·σ_max(J) are dropped, J the whole task Jacobian whatever rows S "
                        "selects (for the operational-space Λ: σ_max(J M^-1/2))")
    p.add_argument("--damping", type=float, default=DEFAULT_DAMPING, metavar="λ",
                   help="singularity policy: damped least squares λ on the singular values of the matrix "
                        "inverted (J, or SJ's rows), m/rad (rotational rows count 1 rad as 1 m); 0 for none, "
                        "the paper's undamped laws (the operational-space Λ has its own, in 1/√kg)")
    p.add_argument("--damping-threshold", type=float, default=DEFAULT_DAMPING_THRESHOLD, metavar="ε",
                   help="singularity policy: damping grows only where the smallest of those singular values is "
                        "below ε, in the same units as λ (m/rad; rotational rows count 1 rad as 1 m); 0: "
                        "constant damping λ")


def _print_notes(*notes) -> None:
    """The analyses' notes (damping acted, deflation skipped), one line each."""
    for note in notes:
        if note:
            print(f"  {note}")


def _worst(values: np.ndarray) -> int | None:
    """Index of the largest finite value, None if there is none."""
    finite = np.isfinite(values)
    return int(np.argmax(np.where(finite, values, -np.inf))) if finite.any() else None


def verdict_counts(analyses) -> str:
    """' (2 stable, 1 marginal, 1 unstable)' over several analyses, '' for
    one or when they share one verdict."""
    verdicts = [a.verdict for a in analyses]
    if len(set(verdicts)) <= 1:
        return ""
    return " (" + ", ".join(f"{verdicts.count(v)} {v}" for v in ("stable", "marginal", "unstable")
                            if v in verdicts) + ")"


def format_abs_z(value: float) -> str:
    """A largest |z|: '1.028457', or, within MARGINAL_ABS_Z of 1, its
    distance from 1 ('1 + 5.4e-10'), which six decimals would hide."""
    from hybrid_drake.analysis.eigenanalysis import MARGINAL_ABS_Z

    if math.isfinite(value) and 0 < abs(value - 1.0) <= MARGINAL_ABS_Z:
        return f"1 {'+' if value > 1 else '−'} {abs(value - 1.0):.2g}"
    return f"{value:.6f}"


def _locus_summary(scheme: str, locus, theta2: np.ndarray, time_step: float, name: str = "θ2") -> str:
    analyses = locus.analyses
    head = f"{scheme}: {counted(len(theta2), 'configuration')}{verdict_counts(analyses)}"
    worst = _worst(np.array([a.max_abs_z if time_step > 0 else a.max_real_part for a in analyses]))
    if worst is None:
        return f"{head}, no roots besides structural ones"
    verdict = analyses[worst].verdict
    where = f"at {name} = {theta2[worst]:.4g}° ({verdict})"
    if time_step > 0:
        return (f"{head}, {1e3 * time_step:g} ms loop, largest |z| {format_abs_z(analyses[worst].max_abs_z)} "
                f"(ln|z|/h = {analyses[worst].max_real_part:+.4g} 1/s) {where}")
    return f"{head}, largest real part {analyses[worst].max_real_part:+.6g} {where}"


@dataclass
class LocusPlan:
    """What ``root-locus`` sweeps: ``joint`` (0-based, named ``joint_name``)
    of ``robot`` over ``values`` (degrees), every joint at ``at`` (degrees)
    otherwise; ``theta_sweep`` when it is the two-link arm's θ2 sweep given
    by --theta1/--theta2 (or its equivalent), which keeps those JSON fields."""

    robot: object
    robot_label: str
    joint: int
    joint_name: str
    values: np.ndarray
    at: list
    theta_sweep: bool
    theta_mode: bool
    note: str = ""          # said on stderr once the input is checked (the default range)


def _joint_index(text: str, names: Sequence[str]) -> int:
    """A 1-based index or a joint name → 0-based index."""
    text = text.strip()
    if text.isdigit() and 1 <= int(text) <= len(names):
        return int(text) - 1
    if text in names:
        return list(names).index(text)
    raise InputError(f"--joint: no joint {text!r}; the arm's joints are 1..{len(names)}: {', '.join(names)}")


def _at_angles(text: str | None, robot, joint: int, names: Sequence[str]) -> list[float]:
    """--at: one angle per other joint, or one per joint (the swept one's
    ignored); default the robot's start (degrees), zeros without one."""
    n = len(names)
    if text is None:
        return [0.0] * n if robot.start is None else [math.degrees(q) for q in robot.start]
    angles = parse_numbers(text, "--at")
    if len(angles) == n - 1:
        return angles[:joint] + [0.0] + angles[joint:]
    if len(angles) == n:
        return angles
    raise InputError(f"--at has {len(angles)} angles but {robot.name} has {n} joints: give {n - 1} (the joints "
                     f"other than {names[joint]}, in order) or {n} (every joint; {names[joint]}'s is ignored)")


def short_of_limits(lower_deg: float, upper_deg: float) -> tuple[float, float]:
    """A joint's limits (degrees) moved JOINT_LIMIT_MARGIN_DEG inside (at
    most a tenth of the span): at a limit itself a discrete plant's
    joint-limit constraint acts, whose stiff root (|z| ~ 1e4 at 1 ms) is
    the plant's, not the controller's."""
    margin = min(JOINT_LIMIT_MARGIN_DEG, 0.1 * (upper_deg - lower_deg))
    return lower_deg + margin, upper_deg - margin


def _default_joint_range(plant, joint: int, name: str = "") -> np.ndarray:
    """--range's default: the joint's limits, JOINT_LIMIT_MARGIN_DEG inside
    (said on stderr), or ±180° for a joint without limits."""
    lower, upper = plant.GetPositionLowerLimits()[joint], plant.GetPositionUpperLimits()[joint]
    if not (np.isfinite(lower) and np.isfinite(upper)):
        return np.linspace(-180.0, 180.0, JOINT_RANGE_POINTS)
    start, stop = short_of_limits(math.degrees(lower), math.degrees(upper))
    return np.linspace(start, stop, JOINT_RANGE_POINTS)


def _default_range_note(plant, joint: int, name: str) -> str:
    """The stderr line that says the default --range stops short of the limits."""
    lower, upper = np.degrees(plant.GetPositionLowerLimits()[joint]), np.degrees(plant.GetPositionUpperLimits()[joint])
    if not (np.isfinite(lower) and np.isfinite(upper)):
        return f"hybrid-drake: note: --range -180:180:{JOINT_RANGE_POINTS}: {name} has no limits"
    start, stop = short_of_limits(lower, upper)
    return (f"hybrid-drake: note: --range {start:.4g}:{stop:.4g}:{JOINT_RANGE_POINTS}: {name}'s limits "
            f"{lower:.4g}°…{upper:.4g}° less {start - lower:.2g}° at each end (at a limit the plant's joint-limit "
            "constraint acts)")


def _locus_plan(args) -> LocusPlan:
    """The sweep the arguments ask for; InputError for a mixed or
    incomplete one."""
    from hybrid_drake.studies.maps import _joint_names
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.models import get_robot

    robot = get_robot(args.robot, args.end_effector, args.package_path, args.lock)
    theta_given = args.theta1 is not None or args.theta2 is not None
    joint_given = args.joint_range is not None or args.at is not None
    two_link = robot.name == "two-link"
    if args.joint is None and joint_given:
        raise InputError("--range and --at go with --joint (the joint swept)")
    if theta_given and (args.joint is not None or not two_link):
        raise InputError(f"--theta1/--theta2 are the two-link arm's θ2 sweep; for {args.robot} use --joint NAME "
                         "--range=START:STOP:STEPS --at DEG,...")
    plant = MakeArmPlant(robot)
    names = _joint_names(plant)
    if args.joint is None:
        if not two_link:
            raise InputError(f"--joint: say which joint of {args.robot} to sweep, 1..{len(names)} or a name: "
                             f"{', '.join(names)}")
        theta1 = _finite(0.0 if args.theta1 is None else args.theta1, "--theta1")
        return LocusPlan(robot, "two-link", 1, names[1], parse_range(args.theta2 or _THETA2_DEFAULT),
                         [theta1, 0.0], True, True)
    joint = _joint_index(args.joint, names)
    values = (parse_range(args.joint_range, "--range") if args.joint_range is not None
              else _default_joint_range(plant, joint, names[joint]))
    at = _at_angles(args.at, robot, joint, names)
    note = _default_range_note(plant, joint, names[joint]) if args.joint_range is None else ""
    return LocusPlan(robot, args.robot, joint, names[joint], values, at, two_link and joint == 1, False, note)


def _default_selection(task_axes: Sequence[str]) -> list[float]:
    """Every row position controlled but one: z if the task has it, else
    the first translational row (x: Case 2's 0,1 for x, y rows)."""
    force = "z" if "z" in task_axes else next((a for a in task_axes if a in ("x", "y")), None)
    return [0.0 if axis == force else 1.0 for axis in task_axes]


def _locus_selection(args, robot) -> np.ndarray:
    axes = tuple(robot.task_axes)
    _finite(args.frame_angle, "--frame-angle")
    if args.frame_angle != 0.0 and len(axes) != 2:
        raise InputError(f"--frame-angle rotates a planar (2-axis) task frame only; {args.robot}'s task has "
                         f"{len(axes)} rows ({', '.join(axes)})")
    text = args.selection if args.selection is not None else ",".join(f"{s:g}" for s in _default_selection(axes))
    selection = parse_selection(text, args.frame_angle)
    validate_projection(selection, len(axes), "--selection")       # its size (the value is kept as parsed)
    _require_position_axis(selection)
    return selection


def _locus_gains(args, robot) -> tuple[list, list]:
    from hybrid_drake.tasks.contact_tasks import task_gains

    defaults = HybridGains() if robot.name == "two-link" else task_gains(robot)
    kp = parse_numbers(args.kp, "--kp") if args.kp is not None else np.atleast_1d(defaults.kp).tolist()
    kv = parse_numbers(args.kv, "--kv") if args.kv is not None else np.atleast_1d(defaults.kv).tolist()
    return kp, kv


def run_root_locus(args) -> int:
    schemes = _schemes(args.scheme)
    plan = _locus_plan(args)
    selection = _locus_selection(args, plan.robot)
    kp, kv = _locus_gains(args, plan.robot)
    time_step, policy = _time_step(args.time_step, allow_zero=True), _policy(args)
    json_paths, plot_paths = reserve(Output("--json", args.json, schemes),
                                     Output("--plot", args.plot, schemes, image=True))
    configurations = sweep_configurations(plan.joint, plan.values, plan.at)
    workers = _workers(args.workers)
    if plan.note:
        print(plan.note, file=sys.stderr)
    theta = {"theta1_deg": plan.at[0], "theta2_deg": plan.values} if plan.theta_sweep else {}
    name = "θ2" if plan.theta_mode else plan.joint_name
    for i, scheme in enumerate(schemes):
        progress = Progress(f"root-locus {scheme}", enabled=len(plan.values) > 50)
        if plan.theta_mode:
            _, locus = theta2_sweep(scheme, plan.at[0], plan.values, selection, kp, kv, progress, time_step, policy,
                                    workers)
        else:
            _, locus = root_locus_sweep(scheme, plan.robot, plan.joint, plan.values, plan.at, selection, kp, kv,
                                        progress, time_step, policy, workers)
        print(_locus_summary(scheme, locus, plan.values, time_step, name))
        _print_notes(damping_summary(locus.analyses, locus.damping_units), deflation_summary(locus.analyses))
        if json_paths:
            wrote(write_json(json_paths[i], locus.to_json(**theta, robot=plan.robot_label, joint=plan.joint_name,
                                                          joint_values_deg=plan.values,
                                                          configuration_deg=configurations)))
        if plot_paths:
            from hybrid_drake.plotting import plot_root_locus

            loop = f"discrete, h = {1e3 * time_step:g} ms" if time_step > 0 else "continuous"
            if plan.theta_mode:
                wrote(plot_root_locus(locus, plan.values, plot_paths[i],
                                      f"{scheme}: root locus, θ1 = {plan.at[0]:g}° ({loop})"))
            else:
                wrote(plot_root_locus(locus, plan.values, plot_paths[i],
                                      f"{scheme}: root locus of {plan.robot_label} over {plan.joint_name} ({loop})",
                                      parameter_name=f"{plan.joint_name} (deg)", mirror=False))
    return 0


# reproduce.

def _add_reproduce(subparsers):
    p = subparsers.add_parser(
        "reproduce", help="the paper's Figures 5 and 6 (An & Hollerbach Case 2)",
        description="Root loci of the four schemes for An & Hollerbach's Case 2, the paper's Figures 5 and 6, "
                    "a table and JSON.")
    p.add_argument("--out", default="reproduce-output", metavar="DIR",
                   help="folder for figure5.png, figure6.png, figure<N>_<scheme>.json and summary.json")
    p.set_defaults(run=run_reproduce)


def run_reproduce(args) -> int:
    from hybrid_drake.analysis.reproduce import REPRODUCE_PLOTS, REPRODUCE_RUNS, iter_reproduce
    from hybrid_drake.plotting import plot_root_locus

    names = [f"{figure}_{scheme}.json" for scheme, _, figure, _ in REPRODUCE_RUNS]
    names += [f"{figure}.png" for _, figure in REPRODUCE_PLOTS] + ["summary.json"]
    out, = reserve(Output("--out", args.out, names=names))
    results = []
    for result in iter_reproduce(Progress("reproduce")):        # one report over the four loci, each written when done
        results.append(result)
        wrote(write_json(out / f"{result.figure}_{result.scheme}.json", result.locus.to_json(0.0, result.theta2_deg)))
        if result.plot_title is not None:
            wrote(plot_root_locus(result.locus, result.theta2_deg, out / f"{result.figure}.png", result.plot_title,
                                  onset=result.onset))
    print("An & Hollerbach Case 2: S = diag[0, 1], Kp = diag[2500, 400], Kv = diag[300, 30], θ1 = 0°")
    print(f"{'scheme':<14} {'mapping':<20} {'θ2 range':<12} {'max Re λ':>10} {'at θ2':>8}  "
          f"{'unstable from':<14} Conditions I+II met")
    for r in results:
        verdict = (f"θ2 ≤ {r.onset:.3f}°" if r.onset is not None
                   else ("whole range" if r.unstable_somewhere else "never"))
        print(f"{r.scheme:<14} {r.mapping:<20} {r.theta2_range:<12} {r.max_real_part:>+10.4f} {r.at_theta2_deg:>7.2f}°  "
              f"{verdict:<14} {format_percent(r.conditions_met_fraction):>6}")
    wrote(write_json(out / "summary.json", [r.summary() for r in results]))
    return 0


# simulate and stability.

SURFACE_OPTIONS = ("force", "stiffness", "friction", "contact")


def _add_surface_arguments(p, when: str = "") -> None:
    """The wall's options, the same for every command that builds one
    (simulate, stability, stability-map --task): --force, --stiffness,
    --friction, --contact, all defaulting to None (the task's own: what
    ``make_task`` simulates).  ``when`` prefixes each help (e.g. 'with
    --task: ')."""
    from hybrid_drake.tasks.scenarios import DEFAULT_CONTACT, ContactMaterial

    mu = ContactMaterial.from_model().friction
    p.add_argument("--force", type=float, default=None, metavar="N",
                   help=f"{when}desired normal force f_d (N), > 0 (default: 10, the circles 15)")
    p.add_argument("--stiffness", type=float, default=None, metavar="N_PER_M",
                   help=f"{when}contact stiffness at the desired force (N/m), > 0 (default: the material's)")
    p.add_argument("--friction", type=float, default=None, metavar="MU",
                   help=f"{when}the wall's Coulomb friction coefficient, >= 0 (default: the material's, {mu:g}; "
                        "simulate and stability use the same)")
    p.add_argument("--contact", default=None,
                   help=f"{when}contact model: point-SOLVER or hydroelastic-SOLVER-MESHmm, solvers tamsi, sap, "
                        f"lagged (default {DEFAULT_CONTACT}; e.g. hydroelastic-sap-5mm; --time-step 0 needs a "
                        "hydroelastic one)")


def _add_box_arguments(p) -> None:
    """--stiffness-range, --friction-range, --payload-range: a box of worlds."""
    p.add_argument("--stiffness-range", metavar="LO:HI", default=None,
                   help="certify over contact stiffnesses at f_d from LO to HI (N/m, as --stiffness) "
                        "(default: the one stiffness)")
    p.add_argument("--friction-range", metavar="LO:HI", default=None,
                   help="certify over the wall's friction from LO to HI (default: the one friction)")
    p.add_argument("--payload-range", metavar="LO:HI", default=None,
                   help="certify over unknown payloads (kg, at the tool frame's origin, identified before "
                        "contact as --payload's) from LO to HI (default: the one payload); with any range the "
                        "gains are certified at every corner of the box and at seeded points inside it")


def _box(args):
    """The ``WorldBox`` of the range options (None without any); InputError for a bad one."""
    from hybrid_drake.studies.world_box import WorldBox

    ranges = {}
    for name in WorldBox.NAMES:
        text = getattr(args, f"{name}_range", None)
        if text is None:
            continue
        lo, colon, hi = text.partition(":")
        try:
            ranges[name] = (float(lo), float(hi if colon else "x"))
        except ValueError:
            raise InputError(f"--{name}-range {text}: give LO:HI") from None
    if not ranges:
        return None
    try:
        return WorldBox(**ranges)
    except ValueError as error:
        raise InputError(str(error)) from None


def _add_payload_argument(p, when: str = "") -> None:
    """--payload KG[@X,Y,Z]: a mass on the tool the controller is not told of."""
    p.add_argument("--payload", default=None, metavar="KG[@X,Y,Z]",
                   help=f"{when}a mass (kg) fixed to the tool, its centre of mass at X,Y,Z (m, the end-effector "
                        "frame; default 0,0,0), that the controller is not told of: it identifies the mass and "
                        "centre of mass at rest before contact (the wrist reading, or the joint torques) and "
                        "uses them in its gravity term and tare; a load that changes during the task is not "
                        "followed (default: none)")


def _payload(args):
    """--payload's ``Payload`` (None without it); InputError, one line, for a bad one."""
    from hybrid_drake.tasks.scenarios import parse_payload

    if getattr(args, "payload", None) is None:
        return None
    try:
        return parse_payload(args.payload)
    except ValueError as error:
        raise InputError(str(error)) from None


def surface_keywords(args) -> dict:
    """make_task's force, stiffness, friction and contact from the surface
    options (None: the task's defaults); InputError, one line, for a bad
    value."""
    from hybrid_drake.tasks.scenarios import DEFAULT_CONTACT

    for name in ("force", "stiffness"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"--{name} must be > 0, got {value}")
    if args.friction is not None and not (math.isfinite(args.friction) and args.friction >= 0):
        raise InputError(f"--friction must be >= 0, got {args.friction}")
    payload = _payload(args)
    surface = {"force": args.force, "stiffness": args.stiffness, "friction": args.friction,
               "contact": args.contact or DEFAULT_CONTACT}
    return {**surface, "payload": payload} if hasattr(args, "payload") else surface


def surface_header(task, time_step: float) -> str:
    """The one line that says which wall a run or an analysis sees: task,
    robot, f_d, the pair's μ, the stiffness at f_d, the contact model and
    the loop."""
    wall = task.scenario.describe(task.force)
    loop = f"{1e3 * time_step:g} ms step" if time_step > 0 else "continuous loop"
    return (f"{task.name}, {task.robot}, f_d = {task.force:g} N, μ = {wall['friction']:g}, "
            f"k = {wall['stiffness_at_force']:.3g} N/m at f_d, {wall['contact']} contact, {loop}")


def _add_package_path_argument(p) -> None:
    """--package-path DIR (repeatable): where a robot file's package:// URIs resolve."""
    p.add_argument("--package-path", metavar="DIR", action="append", default=None,
                   help="a folder holding the ROS packages a robot file's package:// URIs name (or one package's "
                        "folder, with its package.xml); repeatable, searched before ROS_PACKAGE_PATH")
    p.add_argument("--lock", metavar="JOINT=VALUE", action="append", default=None,
                   help="weld a robot file's joint at a position (rad or m); repeatable. Movable joints off the "
                        "chain to the end effector (a gripper's, a head's) are locked anyway, at their default "
                        "positions unless this says otherwise")


def _add_task_arguments(p, json_help: str, plot_help: str) -> None:
    """The arguments that simulate and stability share."""
    from hybrid_drake.models import ROBOTS
    from hybrid_drake.tasks.contact_tasks import TASKS, Z_THETA_SOURCES

    p.add_argument("--robot", default="two-link",
                   help=f"the arm: {', '.join(ROBOTS)}, or a .urdf/.sdf file of your own (with --end-effector)")
    p.add_argument("--end-effector", metavar="FRAME", default=None,
                   help="the frame the spherical tool is welded to (required with a robot file; default: the "
                        "named robot's own)")
    _add_package_path_argument(p)
    p.add_argument("--start", metavar="DEG,...", default=None,
                   help="start configuration, one angle per joint (deg; default: the task's for the robot, else "
                        "the robot's start)")
    p.add_argument("--scheme", default="stable", help=_SCHEME_HELP)
    p.add_argument("--task", default="wall-slide", help=f"one of {', '.join(TASKS)} (see the README)")
    _add_surface_arguments(p)
    _add_payload_argument(p)
    p.add_argument("--z-theta", default="posture", choices=Z_THETA_SOURCES,
                   help="the generalized scheme's null-space objective z_θ: a posture toward the start, "
                        "Section 5.3.1's z_θ = θ_e (keeps Conditions I and II), the self-motion damped only, or "
                        "none")
    p.add_argument("--constraint-frame", default="world", choices=("world", "end-effector"),
                   help="the task's constraint frame: fixed in the world (the surface's), or moving with the "
                        "tool from where it is at the start (S_W = R_WE S_E R_WEᵀ each step)")
    _add_sensor_argument(p)
    _add_policy_arguments(p)
    _add_gain_arguments(p)
    p.add_argument("--json", metavar="PATH", help=json_help)
    p.add_argument("--plot", metavar="PATH", help=plot_help)


def _add_gain_arguments(p, default: str | None = None) -> None:
    """--gains FILE, --kp, --kv: the gains used (printed in one line and
    written into every JSON); ``default`` says what is used without them."""
    default = default or ("the task's gains for two-link and three-link; gains tuned for the arm, cached, for the "
                          "Panda and a robot file")
    p.add_argument("--gains", metavar="FILE", default=None,
                   help=f"gains from a file `hybrid-drake tune` wrote (default: {default})")
    p.add_argument("--kp", default=None, metavar="K",
                   help="position gains Kp (N·m/rad): one for all joints, one per joint (a,b,...), or a matrix "
                        "('a,b;c,d'); replaces the default's or --gains' Kp")
    p.add_argument("--kv", default=None, metavar="K",
                   help="velocity gains Kv (N·m·s/rad), as --kp")


def parse_gain(text: str, name: str):
    """--kp/--kv: a scalar, a comma list (one per joint) or a matrix with
    rows separated by ';'."""
    if ";" in text:
        rows = [parse_numbers(row, name) for row in text.split(";")]
        if len({len(r) for r in rows}) != 1:
            raise InputError(f"{name}: the matrix rows have different lengths")
        return np.array(rows)
    values = parse_numbers(text, name)
    if any(v < 0 for v in values):
        raise InputError(f"{name} must be non-negative, got {text}")
    return values[0] if len(values) == 1 else tuple(values)


def resolve_gains(args, task, scheme: str, time_step: float, robot=None) -> tuple:
    """(gains, source): the gains of ``scheme``'s loop and where they came
    from (``gains_summary`` prints both in one line).

    --gains FILE (``load_gains_file``, ``scheme``'s, refused for another
    arm, its notes said on stderr); else, for a ``task``,
    the task's gains for the planar arms (and for the continuous loop), and
    for any other arm gains tuned for it at ``time_step``
    (``default_tuned_gains``, cached); without a task (a free-space loop of
    ``robot``, a name or ``Robot``, nothing to tune against) An & Hollerbach's
    Case 2 gains for two-link and the tasks' gains (``task_gains``)
    otherwise (uniform joint gains for all but three-link).  Then --kp/--kv on top, their sizes checked against the arm's
    joints before any tuning."""
    from hybrid_drake.blocks.control_laws import gain_matrix
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.models import get_robot
    from hybrid_drake.tasks.contact_tasks import ROBOT_TASK_GAINS, task_gains
    from hybrid_drake.studies.gains_files import default_tuned_gains, load_gains_file

    arm = task.arm if task is not None else get_robot(robot)
    overrides = {}
    for name in ("kp", "kv"):           # checked before any tuning
        if getattr(args, name, None):
            overrides[name] = parse_gain(getattr(args, name), f"--{name}")
            try:
                gain_matrix(f"--{name}", overrides[name], MakeArmPlant(arm).num_velocities())
            except ValueError as error:
                raise InputError(str(error)) from None
    if getattr(args, "_replay_gains", None) is not None:       # --config: the gains the run ran with
        from hybrid_drake.gains import gains_from_json

        if scheme not in args._replay_gains:
            raise InputError(f"--config {args._replay_path}: no gains for {scheme} in it")
        return gains_from_json(args._replay_gains[scheme]), f"from --config {args._replay_path}"
    if getattr(args, "gains", None):
        gains, notes = load_gains_file(args.gains, scheme, task, time_step if task is not None else None, arm)
        source = f"from {args.gains}"
        for note in notes:
            print(f"hybrid-drake: note: {note}", file=sys.stderr)
    elif task is None:
        gains = HybridGains() if arm.name == "two-link" else task_gains(arm)
        source = ("An & Hollerbach's Case 2" if arm.name == "two-link" else
                  "the task's defaults" if arm.name in ROBOT_TASK_GAINS else "uniform joint gains")
    elif task.arm.name in ROBOT_TASK_GAINS or time_step <= 0:
        gains, source = task_gains(task.arm), "the task's defaults"
    else:
        try:
            gains, certificate, cached = default_tuned_gains(task, scheme, time_step,
                                                             getattr(args, "z_theta", "posture"),
                                                             progress=Progress(f"tuning gains for {scheme}"),
                                                             workers=capped_workers(0)[0])
        except ValueError as error:
            print(f"hybrid-drake: note: no certified gains for {scheme} on this arm ({error}); using the "
                  "uniform joint gains", file=sys.stderr)
            gains, source = task_gains(task.arm), "uniform joint gains (tuning found none certified)"
        else:
            source = "tuned for this arm" + (", cached" if cached else "") + "; hybrid-drake tune searches further"
    for name, value in overrides.items():
        gains = dataclasses.replace(gains, **{name: value})
        source += f", --{name}"
    return gains, source


def _add_simulate(subparsers):
    from hybrid_drake.tasks.contact_tasks import NOMINAL_DURATION, Z_TAU_SOURCES

    p = subparsers.add_parser(
        "simulate", help="simulate a contact task (discrete plant and controller)",
        description="Runs a contact task for each scheme and prints its figures of merit: divergence, when "
                    "contact was lost, the steady force error, the tracking error, the force overshoot and the "
                    "peak joint torque.")
    _add_task_arguments(p, "write the figures of merit and time series as JSON (a list for several schemes)",
                        "write the time histories of every scheme in one image")
    p.add_argument("--z-tau", default="none", choices=Z_TAU_SOURCES,
                   help="the generalized scheme's null-space torque z_τ: none, or effort (steer the self-motion to "
                        "the least effort-limit-weighted torques; use with --z-theta damping)")
    timeline = ", ".join(f"{task} {seconds:g} s" for task, seconds in NOMINAL_DURATION.items())
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help=f"how long to run of the task's timeline (default: all of it: {timeline}); at most "
                        f"{MAX_DURATION:g} s and {MAX_STEPS} time steps")
    p.add_argument("--time-step", type=float, default=1e-3, metavar="S", help="plant and controller period (s)")
    p.add_argument("--html", metavar="PATH", help="write a Meshcat recording as a self-contained HTML page "
                                                  "(several schemes: PATH_<scheme>.html per scheme)")
    p.add_argument("--engine", default="fused", choices=("blocks", "fused"),
                   help="how the controller runs: fused (default; the whole law in one system per tick) or blocks "
                        "(the figure's block diagram, the one stability and root-locus linearize); the same law, "
                        "tested equal")
    p.add_argument("--truth", default="auto", choices=("auto", "contact-results"),
                   help="the true force's route: auto (from the logged joint contact torques where the tool's "
                        "spatial Jacobian has rank 6, else Drake's contact results) or contact-results (read "
                        "every step: the validation path); the JSON's truth names it")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="replay the run a simulate JSON describes (its config: every option that decides the run "
                        "and the gains each scheme ran with); only --json, --plot and --html may be given beside "
                        "it")
    p.set_defaults(run=run_simulate)
    _SIMULATE_DEFAULTS.update({action.dest: action.default for action in p._actions if action.dest != "help"})


def _duration(duration: float | None, task: str, time_step: float) -> float:
    """The simulated time, within MAX_DURATION and MAX_STEPS."""
    from hybrid_drake.tasks.contact_tasks import NOMINAL_DURATION, TASKS

    if task not in NOMINAL_DURATION:
        raise InputError(f"unknown task {task!r}; choose one of {', '.join(TASKS)}")
    duration = NOMINAL_DURATION[task] if duration is None else duration
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration must be > 0 s, got {duration}")
    if duration > MAX_DURATION:
        raise InputError(f"--duration must be at most {MAX_DURATION:g} s, got {duration:g}")
    if time_step >= duration:
        raise InputError(f"--time-step ({time_step:g} s) must be shorter than --duration ({duration:g} s)")
    steps = duration / time_step
    if steps > MAX_STEPS:
        raise InputError(f"--duration / --time-step is {steps:.3g} steps; at most {MAX_STEPS} are allowed")
    return float(duration)


def _add_sensor_argument(p, seed: bool = True) -> None:
    """--sensor wrist|joint-torque and the sensor's faults (--sensor-bias,
    --sensor-noise, --sensor-dropout, --sensor-delay, and --seed unless the
    command has its own), the same for simulate, stability and sweep."""
    from hybrid_drake.blocks.sensing import SENSORS, SensorOptions

    p.add_argument("--sensor", default=SensorOptions().kind, metavar="|".join(SENSORS),
                   help="the force the controller measures: the wrist F/T sensor (the tool's weld reaction, its "
                        "weight tared) or joint-torque sensing (the arm's generalized contact forces mapped to "
                        "the tool, -(J^T)^+ tau_c); both through the same first-order filter (docs/tasks.md)")
    p.add_argument("--sensor-bias", type=float, default=0.0, metavar="N",
                   help="a constant bias (N) added to the measured force along the press direction: the loop "
                        "regulates the measured force, so the arm presses N less")
    p.add_argument("--sensor-noise", type=float, default=0.0, metavar="N",
                   help="Gaussian noise (N, standard deviation) on each measured force row, seeded by --seed")
    p.add_argument("--sensor-dropout", action="append", default=None, metavar="T0:T1",
                   help="the reading held from T0 to T1 (s of the task's timeline); repeatable")
    p.add_argument("--sensor-delay", type=int, default=0, metavar="STEPS",
                   help="the filtered reading reaches the controller STEPS periods late (a shift register of "
                        "STEPS x rows discrete states, which stability analyses)")
    if seed:
        p.add_argument("--seed", type=int, default=0, help="the sensor noise's seed")


def sensor_kind(args) -> str:
    """--sensor checked (InputError, one line, for an unknown sensor)."""
    from hybrid_drake.blocks.sensing import check_sensor

    try:
        return check_sensor(args.sensor)
    except ValueError as error:
        raise InputError(f"--sensor: {error}") from None


def sensor_faults(args):
    """``SensorFaults`` from --sensor-bias, --sensor-noise, --sensor-dropout
    and --sensor-delay, each checked (InputError, one line, naming it)."""
    from hybrid_drake.blocks.sensing import SensorFaults

    if not math.isfinite(args.sensor_bias):
        raise InputError(f"--sensor-bias must be finite, got {args.sensor_bias}")
    if not (math.isfinite(args.sensor_noise) and args.sensor_noise >= 0):
        raise InputError(f"--sensor-noise must be >= 0 N, got {args.sensor_noise}")
    if args.sensor_delay < 0:
        raise InputError(f"--sensor-delay must be >= 0 steps, got {args.sensor_delay}")
    dropouts = []
    for text in args.sensor_dropout or ():
        bounds = parse_numbers(text.replace(":", ","), "--sensor-dropout")
        if len(bounds) != 2 or not 0 <= bounds[0] < bounds[1]:
            raise InputError(f"--sensor-dropout must be T0:T1 with 0 <= T0 < T1 (s), got {text!r}")
        dropouts.append(tuple(bounds))
    return SensorFaults(args.sensor_bias, args.sensor_noise, tuple(dropouts), args.sensor_delay)


def sensor_keywords(args) -> dict:
    """make_task's ``sensor`` from --sensor and --seed (the faults are the
    task's, ``with_sensor_faults``)."""
    from hybrid_drake.blocks.sensing import SensorOptions

    return {"sensor": SensorOptions(kind=sensor_kind(args), seed=getattr(args, "seed", 0))}


def with_sensor_faults(task, faults, time_step: float):
    """``task`` with ``faults`` on its sensor (the bias along its press
    direction); InputError, one line, when a sampled-only fault meets the
    continuous loop."""
    given = [option for option, value in (("--sensor-bias", faults.bias), ("--sensor-noise", faults.noise_std),
                                          ("--sensor-dropout", faults.dropouts), ("--sensor-delay", faults.delay_steps))
             if value]
    if time_step <= 0 and given:
        raise InputError(f"{', '.join(given)}: a sampled sensor's; use --time-step > 0")
    faults.apply(task.scenario.sensor, task.normal)
    return task


def _robot_options(args) -> dict:
    """make_task's end_effector, start_deg and package_paths from
    --end-effector, --start and --package-path."""
    start = parse_numbers(args.start, "--start") if args.start else None
    return {"end_effector": args.end_effector, "start_deg": start, "package_paths": args.package_path,
            "locks": args.lock}


def check_placement(task) -> None:
    """Refuses a task whose path the arm cannot do (``check_task_path``,
    one line) and notes, for a user's arm, where its task was placed."""
    from hybrid_drake.models import ROBOTS
    from hybrid_drake.tasks.placement import check_task_path, describe_placement

    check = task.placement.check if task.placement is not None else check_task_path(task)
    check.require()
    if task.arm.name not in ROBOTS:
        print(f"hybrid-drake: note: {describe_placement(task, check)}", file=sys.stderr)
    if task.timeline_note:
        print(f"hybrid-drake: note: {task.name}: {task.timeline_note}", file=sys.stderr)


def check_null_space_options(args, schemes: Sequence[str]) -> list[str]:
    """--z-tau and --z-theta's joint-error and damping act on the generalized
    scheme's null-space inputs only (``HybridController.null_space_inputs``):
    refused when no scheme chosen has them; the notes to print when some
    do not."""
    notes = []
    z_tau = getattr(args, "z_tau", "none")          # simulate's only
    chosen = [(f"--z-tau {z_tau}", z_tau != "none", "null-space torque z_τ", "has_z_tau"),
              (f"--z-theta {args.z_theta}", args.z_theta in ("joint-error", "damping"), "null-space objective z_θ",
               "has_z_theta")]
    for option, given, what, has in chosen:
        if not given:
            continue
        having = [s for s in SCHEMES if getattr(SCHEMES[s], has)]
        if not any(s in having for s in schemes):
            raise InputError(f"{option}: only the {' and '.join(having)} scheme has a {what}; --scheme "
                             f"{','.join(schemes)} has none (add {having[0]}, or drop the option)")
        others = [s for s in schemes if s not in having]
        if others:
            notes.append(f"hybrid-drake: note: {option} acts on {', '.join(s for s in schemes if s in having)} "
                         f"only, not on {', '.join(others)}")
    return notes


def skipped_schemes_note(path, skipped: dict, kept: Sequence[str]) -> str:
    """One line: the schemes ``simulate --gains FILE`` skips (their gains
    not in the file: ``skipped`` maps each to the error reading them), and
    why where the file says (``tune`` did not certify them: the rule)."""
    from hybrid_drake.studies.gains_files import gains_file_refusals

    refused = gains_file_refusals(path)
    named = [f"{scheme} (not certified by tune: {refused[scheme]})" if scheme in refused else scheme
             for scheme in skipped]
    return (f"hybrid-drake: note: skipped {', '.join(named)}: no gains for {plural(len(skipped), 'it', 'them')} "
            f"in --gains {path}; running {', '.join(kept)}")


# What a simulate JSON's ``config`` leaves out: where the outputs go, not what the run is.
OUTPUT_OPTIONS = ("json", "plot", "html", "config")
CONFIG_FORMAT = "hybrid-drake-run/1"


def run_config(args, gains: dict) -> dict:
    """A simulate run as one value: every option that decides it (not where
    its outputs go) and the gains each scheme ran with (``gains_to_json``);
    ``simulate --config FILE`` replays it."""
    arguments = {name: value for name, value in sorted(vars(args).items())
                 if name not in OUTPUT_OPTIONS and name not in ("run", "command") and not name.startswith("_")}
    return {"format": CONFIG_FORMAT, "command": "simulate", "arguments": arguments, "gains": gains}


def apply_config(args, parser_defaults: dict) -> None:
    """--config FILE: ``args`` set from the config a simulate JSON holds
    (refused in one line: an unreadable file, another format, a run option
    given beside it)."""
    path = args.config
    given = [name for name, value in vars(args).items() if name not in OUTPUT_OPTIONS and name in parser_defaults
             and value != parser_defaults[name]]
    if given:
        raise InputError(f"--config {path}: replays the run it describes; --{given[0].replace('_', '-')} cannot "
                         "change it (only --json, --plot and --html may be given)")
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as error:
        raise InputError(f"--config {path}: cannot read a simulate JSON ({error})") from None
    config = (data[0] if isinstance(data, list) and data else data).get("config") if isinstance(
        data, (list, dict)) else None
    if not isinstance(config, dict) or config.get("format") != CONFIG_FORMAT:
        raise InputError(f"--config {path}: no {CONFIG_FORMAT} config in it (simulate --json writes one)")
    for name, value in config["arguments"].items():
        setattr(args, name, value)
    args._replay_gains = config["gains"]
    args._replay_path = path


def run_simulate(args) -> int:
    from hybrid_drake.tasks.contact_tasks import make_task

    if args.config:
        apply_config(args, _SIMULATE_DEFAULTS)
    schemes = _schemes(args.scheme)
    notes = check_null_space_options(args, schemes)
    time_step = _time_step(args.time_step, allow_zero=False)
    duration = _duration(args.duration, args.task, time_step)
    policy = _policy(args)
    json_paths, plot_paths, html_paths = reserve(Output("--json", args.json), Output("--plot", args.plot, image=True),
                                                 Output("--html", args.html, schemes))
    faults = sensor_faults(args)
    task = make_task(args.task, args.robot, duration=None if args.duration is None else duration,
                     **surface_keywords(args), **_robot_options(args), **sensor_keywords(args))
    with_sensor_faults(task, faults, time_step)
    check_placement(task)
    for note in notes:
        print(note, file=sys.stderr)
    from hybrid_drake.gains import gains_summary, gains_to_json
    from hybrid_drake.studies.tuning import start_check

    requested = schemes
    gains, gain_lines, skipped = {}, [], {}
    for scheme in requested:
        try:
            gains[scheme], source = resolve_gains(args, task, scheme, time_step)
        except InputError:
            raise
        except ValueError as error:     # --gains FILE without this scheme: run the ones it has
            if not args.gains or len(requested) == 1:
                raise
            skipped[scheme] = error
            continue
        gain_lines.append(gains_summary(gains[scheme], scheme, source))
        warning = start_check(task, scheme, gains[scheme], time_step, args.z_theta, policy)
        if warning:
            print(f"hybrid-drake: note: {scheme}: {warning}", file=sys.stderr)
    if skipped:
        if not gains:
            raise next(iter(skipped.values()))
        print(skipped_schemes_note(args.gains, skipped, list(gains)), file=sys.stderr)
        schemes = [scheme for scheme in requested if scheme in gains]
        html_paths = [path for scheme, path in zip(requested, html_paths) if scheme in gains]

    def report(results, plot: bool = True) -> None:
        print(f"{surface_header(task, time_step)}, {task.duration:g} s")
        for line in task_table(results) + [line for scheme, line in zip(schemes, gain_lines)
                                           if scheme in {r.scheme for r in results}]:
            print(line)
        if json_paths:
            config = run_config(args, {scheme: gains_to_json(g) for scheme, g in gains.items()})
            data = [{**r.to_json(), "gains": gains_to_json(gains[r.scheme]),
                     "sensor_faults": {**faults.to_json(), "seed": args.seed}, "config": config} for r in results]
            wrote(write_json(json_paths[0], data[0] if len(requested) == 1 else data))
        if plot_paths and plot:
            from hybrid_drake.plotting import plot_task_results

            wrote(plot_task_results(results, plot_paths[0], f"{args.task}: f_d = {task.force:g} N"))

    results = []
    try:
        _simulate_schemes(task, schemes, time_step, policy, html_paths, args.z_theta, args.constraint_frame,
                          args.z_tau, gains, results=results, engine=args.engine, truth=args.truth)
    except KeyboardInterrupt:           # the schemes finished are shown and written (not the plot: be quick)
        if results:
            print(file=sys.stderr)
            report(results, plot=False)
        print(f"hybrid-drake: stopped after {len(results)} of {len(schemes)} schemes"
              + (f" ({', '.join(r.scheme for r in results)} finished)" if results else ""), file=sys.stderr)
        raise
    report(results)
    return 0


CAMERA_DIRECTION = np.array([-0.35, -0.6, 1.0])     # from above, a little in front and to the side
CAMERA_DISTANCE = 2.2                               # times the distance from the base to the contact


def camera_pose(task) -> tuple[np.ndarray, np.ndarray]:
    """(camera, target) positions (world, m) that frame the arm and its
    surface: the target midway between the base (the world origin) and the
    contact point, the camera CAMERA_DISTANCE times their distance away."""
    contact = np.asarray(task.scenario.surfaces[0].point, dtype=float)
    target = 0.5 * contact
    reach = max(float(np.linalg.norm(contact)), 0.3)
    direction = CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION)
    return target + CAMERA_DISTANCE * reach * direction, target


def _simulate_schemes(task, schemes, time_step: float, policy, html_paths,
                      z_theta: str = "posture", constraint_frame: str = "world",
                      z_tau: str = "none", gains: dict | None = None,
                      results: list | None = None, engine: str = "fused", truth: str = "auto") -> tuple[list, list]:
    """(results, HTML pages written): the task run with each scheme, each
    run recorded to its own page if ``html_paths`` (``wrote PATH`` as each
    is written).  ``results``: the list each result is appended to as it
    finishes (an interrupt leaves there the schemes already run); ``engine``,
    ``truth``: the controller's and the true force's (``build_task_simulation``)."""
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, run_task

    meshcat = None
    if html_paths:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    results = [] if results is None else results
    written = []
    chunks = max(100, math.ceil(task.duration / CHECK_INTERVAL))
    for i, scheme in enumerate(schemes):
        if meshcat is not None:
            meshcat.Delete()
            meshcat.SetCameraPose(*camera_pose(task))
        simulation = build_task_simulation(task, scheme, (gains or {}).get(scheme), time_step=time_step,
                                           meshcat=meshcat, policy=policy,
                                           z_theta=z_theta, constraint_frame=constraint_frame, z_tau=z_tau,
                                           engine=engine, truth=truth)
        progress = Progress(f"simulate {task.name} {scheme}")
        progress.start(task.duration)
        results.append(run_task(simulation, progress=progress, chunks=chunks))
        if meshcat is not None:
            html_paths[i].parent.mkdir(parents=True, exist_ok=True)
            html_paths[i].write_text(meshcat.StaticHtml())
            written.append(html_paths[i])
            wrote(html_paths[i])
    return results, written


def _with_unit(value, unit: str) -> str:
    text = format_fixed(value)
    return text if text == "-" else f"{text} {unit}"


def task_table(results) -> list[str]:
    """The figures of merit, one row per scheme (peak |τ|: the largest over
    the joints)."""
    rows = [f"{'scheme':<17} {'diverged':<9} {'contact lost':<13} {'force err':>9} {'track RMS':>10} "
            f"{'overshoot':>9} {'peak |τ|':>10}  note"]
    for r in results:
        peak = np.asarray(r.peak_torque, dtype=float)
        torque = _with_unit(float(np.max(peak)) if peak.size else None, "N·m")
        lost = _contact_column(r)
        rows.append(f"{r.scheme:<17} {str(r.diverged):<9} {lost:<13} {format_percent(r.force_error_steady_rel):>9} "
                    f"{_with_unit(1e3 * r.tracking_rms_m, 'mm'):>10} {format_percent(r.force_overshoot_rel):>9} "
                    f"{torque:>10}  {_note(r)}")
    return rows


STEADY_CONTACT_ERROR = 0.5      # a steady force error above this (of f_d): no steady contact


def _episodes(result) -> list:
    """The run's contact episodes [(lost, regained or None)]; a result made
    without them (its first loss only) gives that one, regained at an
    unknown time (NaN) if it was."""
    episodes = list(getattr(result, "contact_episodes", []) or [])
    if not episodes and result.contact_lost is not None:
        episodes = [(result.contact_lost, math.nan if result.contact_regained else None)]
    return episodes


def _contact_column(result) -> str:
    episodes = _episodes(result)
    touched = getattr(result, "touched", True)
    ends_in_contact = bool(episodes) and episodes[-1][1] is not None
    return format_contact_loss(episodes[0][0] if episodes else None, ends_in_contact, touched, len(episodes))


# Problems the contact note already says, not repeated in its problems part.
_NOTED_PROBLEMS = ("diverged", "never-touched", "contact-lost")


def _note(result) -> str:
    """The contact note (``_contact_note``), then ``problems: ...``: the
    run's other problems (``TaskResult.problems``), each in a few words."""
    note = _contact_note(result)
    others = [p["text"] for p in getattr(result, "problems", []) if p["kind"] not in _NOTED_PROBLEMS]
    if not others:
        return note
    return (f"{note}; " if note else "") + "problems: " + "; ".join(others)


def _contact_note(result) -> str:
    """Why a run diverged; that it never touched; or each loss of contact
    and when it was regained (by the true force), prefixed by how the run
    ends: out of contact (and after which event), or regained only
    briefly (no steady contact at the end)."""
    if result.reason:
        return result.reason
    if not getattr(result, "touched", True):
        return "never touched"
    episodes = _episodes(result)
    if not episodes:
        return ""
    parts = []
    for lost, back in episodes:
        text = f"lost {lost:.2f} s"
        if back is None:
            removed = [e for e in result.events if e["time"] <= lost + 1e-9]
            text += (f" after '{removed[-1]['event']}' at {removed[-1]['time']:g} s" if removed
                     else " for good")
        else:
            text += ", regained" + (f" {back:.2f} s" if math.isfinite(back) else "")
        parts.append(text)
    listing = "; ".join(parts)
    if episodes[-1][1] is None:
        return f"ends out of contact: {listing}"
    if result.force_error_steady_rel > STEADY_CONTACT_ERROR:
        return f"contact regained only briefly, no steady contact at the end: {listing}"
    return listing


def _add_tune(subparsers):
    from hybrid_drake.models import ROBOTS
    from hybrid_drake.tasks.contact_tasks import TASKS, Z_THETA_SOURCES
    from hybrid_drake.tasks.scenarios import DEFAULT_CONTACT
    from hybrid_drake.studies.tuning import FRICTION_ERROR, MAX_EFFORT_RATIO, MAX_OVERSHOOT, MIN_DECAY

    p = subparsers.add_parser(
        "tune", help="gains for an arm and a task, certified by the discrete linearization of the loop",
        description="Chooses a scheme's position and force gains from the arm's model, the sample period and the "
                    "surface (inertia-shaped joint gains Kp = ω² diag M, Kv = 2ζω diag M, or inertia-matched "
                    "Kp = ω² M, Kv = 2ζω M where the sampling caps the shaped ones short of the path's need, with "
                    "every inverse in the metric W = Kp; the operational-space scheme's task stiffness ω²), then "
                    "certifies them by the "
                    "discrete linearization of the very loop simulate runs, at equilibria along the whole task "
                    "path (largest |z|, slowest decay, the press's overshoot from Drake's contact results, the "
                    "static effort).  Prints the certificate and writes gains and certificate into --out, which "
                    "simulate, stability, sweep and stability-map read with --gains.  A scheme it cannot certify "
                    "is named on stderr in one line with the rule its closest candidate failed (no-equilibrium, "
                    "unstable, min-decay, max-overshoot, press-limits, max-effort), the value measured and the "
                    "bound.  See hybrid_drake.studies.tuning for what is optimised.")
    p.add_argument("--robot", default="panda",
                   help=f"the arm: {', '.join(ROBOTS)}, or a .urdf/.sdf file of your own (with --end-effector)")
    p.add_argument("--end-effector", metavar="FRAME", default=None,
                   help="the frame the spherical tool is welded to (required with a robot file)")
    p.add_argument("--start", metavar="DEG,...", default=None, help="start configuration (deg), as simulate's")
    _add_package_path_argument(p)
    p.add_argument("--task", default="table-circle", help=f"one of {', '.join(TASKS)}")
    p.add_argument("--scheme", default="stable",
                   help=_SCHEME_HELP + " (several: one file with every scheme certified; exit 0 if any is, 3 if "
                                       "none)")
    p.add_argument("--force", type=float, default=None, metavar="N", help="desired normal force f_d (N)")
    p.add_argument("--stiffness", type=float, default=None, metavar="N_PER_M",
                   help="contact stiffness at f_d (N/m; default: the material's)")
    p.add_argument("--contact", default=DEFAULT_CONTACT, help="contact model, as simulate's")
    p.add_argument("--friction", type=float, default=None, metavar="MU",
                   help="the wall's Coulomb friction coefficient, >= 0 (default: the material's, as simulate's)")
    _add_payload_argument(p)
    _add_box_arguments(p)
    p.add_argument("--z-theta", default="posture", choices=Z_THETA_SOURCES,
                   help="the generalized scheme's null-space objective, as simulate's")
    p.add_argument("--time-step", type=float, default=1e-3, metavar="H", help="the loop's sample period (s), > 0")
    p.add_argument("--min-decay", type=float, default=MIN_DECAY, metavar="RATE",
                   help="rule min-decay: the slowest certified mode must decay at least this fast (1/s)")
    p.add_argument("--max-overshoot", type=float, default=MAX_OVERSHOOT, metavar="FRACTION",
                   help="rule max-overshoot: largest overshoot of f_d in the press (of f_d), from Drake's contact "
                        "results")
    p.add_argument("--max-effort", type=float, default=MAX_EFFORT_RATIO, metavar="FRACTION",
                   help="rule max-effort: largest static torque along the path, of each effort limit")
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="processes that screen a bandwidth's candidate gains side by side (0: all cores; the same "
                        "gains either way)")
    p.add_argument("--out", metavar="PATH", default="gains.json",
                   help=f"the gains file to write (the tangential error budget against friction is "
                        f"{1e3 * FRICTION_ERROR:g} mm)")
    p.set_defaults(run=run_tune)


def run_tune(args) -> int:
    from hybrid_drake.tasks.contact_tasks import make_task
    from hybrid_drake.studies.gains_files import GAINS_FORMAT, write_gains_file
    from hybrid_drake.studies.tuning import TuneRefusal, tune
    from hybrid_drake.gains import gains_summary
    from hybrid_drake.studies.world_box import box_cost, tune_box

    schemes = _schemes(args.scheme)
    time_step = _time_step(args.time_step, allow_zero=False)
    for name, value, bounds in (("--min-decay", args.min_decay, (0, math.inf)),
                                ("--max-overshoot", args.max_overshoot, (0, math.inf)),
                                ("--max-effort", args.max_effort, (0, 1))):
        if not (math.isfinite(value) and bounds[0] <= value <= bounds[1]):
            raise InputError(f"{name} must be between {bounds[0]} and {bounds[1]}, got {value}")
    (out,), = reserve(Output("--out", args.out))
    workers = _workers(args.workers)
    if args.friction is not None and not (math.isfinite(args.friction) and args.friction >= 0):
        raise InputError(f"--friction must be >= 0, got {args.friction}")
    box = _box(args)
    payload = _payload(args)

    def make_world(world: dict):
        from hybrid_drake.tasks.scenarios import Payload

        mass = world.get("payload")
        return make_task(args.task, args.robot, args.force, world.get("stiffness", args.stiffness),
                         contact=args.contact, friction=world.get("friction", args.friction),
                         payload=payload if mass is None else (Payload(mass) if mass > 0 else None),
                         **_robot_options(args))

    task = make_world({})
    results, failures = {}, {}
    for scheme in schemes:
        progress = Progress(f"tune {scheme}")
        progress.start(1)
        try:
            if box is None:
                result = tune(task, scheme, time_step, args.z_theta, args.min_decay, args.max_overshoot,
                              args.max_effort, progress=progress, workers=workers)
            else:
                result = tune_box(make_world, task, box, scheme, time_step, args.z_theta, args.min_decay,
                                  args.max_overshoot, args.max_effort, progress=progress, workers=workers)
        except ValueError as refusal:       # this scheme's search (a TuneRefusal names its rule); the others go on
            failures[scheme] = refusal
            print(f"hybrid-drake: not certified: {' '.join(str(refusal).split())}", file=sys.stderr)
            continue
        results[scheme] = result
        print(gains_summary(result.gains, scheme, f"tuned in {result.seconds:.1f} s"))
        print(f"{scheme}: " + result.certificate.summary())
        if box is not None:
            print(f"{scheme}: " + box_cost(result.design))
    if results:
        if len(schemes) == 1:
            write_gains_file(out, task, schemes[0], results[schemes[0]], time_step)
        else:
            import tempfile

            data = {"format": GAINS_FORMAT, "schemes": {}}
            for scheme, result in results.items():
                with tempfile.TemporaryDirectory() as folder:
                    data["schemes"][scheme] = write_gains_file(Path(folder) / "g.json", task, scheme, result,
                                                               time_step)
            if failures:                    # said by simulate --gains when it skips them
                data["not_certified"] = {scheme: refusal.to_json() if isinstance(refusal, TuneRefusal) else
                                         {"reason": str(refusal)} for scheme, refusal in failures.items()}
            write_json(out, data)
        wrote(out)
    if failures and results:
        print(f"hybrid-drake: {len(results)} of {len(schemes)} schemes certified and written to {out} "
              f"({', '.join(results)}); not certified: {', '.join(failures)}", file=sys.stderr)
    if not results:
        print(f"hybrid-drake: error: no scheme certified ({', '.join(failures)}); nothing written", file=sys.stderr)
        return EXIT_COMPUTATION_FAILED
    return 0


def _add_stability(subparsers):
    p = subparsers.add_parser(
        "stability", help="closed-loop eigenvalues in contact along a task's path",
        description="Brings each scheme's closed loop in contact (arm, wall, sensor, force law) to equilibrium "
                    "at points along the task's path and reports its eigenvalues.")
    _add_task_arguments(p, "write the eigenvalues as JSON (a list for several schemes)",
                        "write the in-contact root locus as an image (several schemes: PATH_<scheme>.EXT "
                        "per scheme)")
    p.add_argument("--samples", type=int, default=11, metavar="N",
                   help=f"equilibria along the task's path (wall-slide: 0.2 m; approach: its one contact point); "
                        f"at most {MAX_SAMPLES}")
    _add_box_arguments(p)
    p.add_argument("--time-step", type=float, default=1e-3, metavar="H",
                   help="H > 0: the discrete loop exactly as simulate runs it (z-plane eigenvalues, stable iff "
                        "|z| < 1); 0: the continuous loop (hydroelastic --contact only)")
    p.set_defaults(run=run_stability)


def run_stability(args) -> int:
    from hybrid_drake.analysis.stability import contact_stability_regimes
    from hybrid_drake.tasks.contact_tasks import make_task

    schemes = _schemes(args.scheme)
    notes = check_null_space_options(args, schemes)
    if args.samples < 1:
        raise InputError(f"--samples must be at least 1, got {args.samples}")
    if args.samples > MAX_SAMPLES:
        raise InputError(f"--samples must be at most {MAX_SAMPLES}, got {args.samples}")
    surface = surface_keywords(args)
    time_step, policy = _time_step(args.time_step, allow_zero=True), _policy(args)
    json_paths, plot_paths = reserve(Output("--json", args.json), Output("--plot", args.plot, schemes, image=True))
    faults = sensor_faults(args)
    if faults.noise_std or faults.dropouts:
        notes.append("hybrid-drake: note: --sensor-noise and --sensor-dropout are ignored by the analysis (at rest "
                     "noise has zero mean and a dropout is an event in time); --sensor-bias and --sensor-delay are "
                     "analysed")
        faults = faults.linear()
    task = make_task(args.task, args.robot, **surface, **_robot_options(args), **sensor_keywords(args))
    with_sensor_faults(task, faults, time_step)
    check_placement(task)
    box = _box(args)
    for note in notes:
        print(note, file=sys.stderr)
    from hybrid_drake.gains import gains_summary, gains_to_json

    results, used, sources, gain_lines, failed = [], {}, {}, [], []
    for scheme in schemes:              # every scheme's gains (and refusals) before any analysis
        used[scheme], sources[scheme] = resolve_gains(args, task, scheme, time_step)
    print(surface_header(task, time_step))
    for scheme in schemes:
        source = sources[scheme]
        progress = Progress(f"stability {scheme}", enabled=args.samples > 5)
        progress.start(args.samples)
        try:
            regimes = contact_stability_regimes(task, scheme, args.samples, used[scheme], progress=progress,
                                                time_step=time_step, policy=policy, z_theta=args.z_theta,
                                                constraint_frame=args.constraint_frame)
        except (NoEquilibriumError, RuntimeError) as error:   # this scheme's computation; the others go on
            print(f"{scheme}: failed: {' '.join(str(error).split())}")
            failed.append(scheme)
            continue
        results.append(regimes)
        result = regimes.sticking
        sticking_label = "sticking (at rest, regularized friction)" if regimes.sliding is not None else ""
        print(_stability_summary(result, time_step, sticking_label))
        if regimes.sliding is not None:
            print(_stability_summary(regimes.sliding, time_step, "sliding (friction as a force along the path: "
                                                                 "the frictionless loop)"))
            print(f"{scheme}: verdict {regimes.verdict} (the worse of the two)")
        gain_lines.append(gains_summary(used[scheme], scheme, source))
        _print_notes(damping_summary(result.analyses, result.damping_units), deflation_summary(result.analyses))
        if box is not None:
            regimes.corners = _stability_corners(args, surface, box, scheme, used[scheme], time_step, policy, faults)
    for line in gain_lines:
        print(line)
    if json_paths and results:
        data = [{**r.to_json(), "gains": gains_to_json(used[r.sticking.scheme]), "sensor_faults": faults.to_json(),
                 **({"box": box.to_json(), "corners": r.corners} if box is not None else {})} for r in results]
        wrote(write_json(json_paths[0], data[0] if len(schemes) == 1 else data))
    if plot_paths:
        from hybrid_drake.plotting import plot_root_locus

        loop = f"discrete, h = {1e3 * time_step:g} ms" if time_step > 0 else "continuous"
        for result in [r.worst for r in results]:
            path = plot_paths[schemes.index(result.scheme)]
            wrote(plot_root_locus(result, 1e3 * result.path_positions, path,
                                  f"{result.scheme}: in contact, {args.task}, f_d = {task.force:g} N, "
                                  f"μ = {task.scenario.friction():g} ({loop})",
                                  parameter_name="position along the path (mm)"))
    if failed:
        print(f"hybrid-drake: error: {len(failed)} of {len(schemes)} schemes failed ({', '.join(failed)}); the "
              "others' results are above", file=sys.stderr)
        return EXIT_COMPUTATION_FAILED
    return 0


def _stability_corners(args, surface, box, scheme, gains, time_step, policy, faults) -> list:
    """``stability`` at every corner of the box (--stiffness-range, ...):
    one line each, the same gains; their records for the JSON."""
    from hybrid_drake.analysis.stability import contact_stability_regimes
    from hybrid_drake.tasks.contact_tasks import make_task
    from hybrid_drake.tasks.scenarios import Payload
    from hybrid_drake.studies.world_box import describe_world

    records = []
    for world in box.corners():
        mass = world.get("payload")
        options = {**surface, "stiffness": world.get("stiffness", surface["stiffness"]),
                   "friction": world.get("friction", surface["friction"]),
                   "payload": surface.get("payload") if mass is None else (Payload(mass) if mass > 0 else None)}
        task = make_task(args.task, args.robot, **options, **_robot_options(args), **sensor_keywords(args))
        with_sensor_faults(task, faults, time_step)
        try:
            regimes = contact_stability_regimes(task, scheme, args.samples, gains, time_step=time_step,
                                                policy=policy, z_theta=args.z_theta,
                                                constraint_frame=args.constraint_frame)
        except (NoEquilibriumError, RuntimeError) as error:
            print(f"{scheme} at ({describe_world(world)}): failed: {' '.join(str(error).split())}")
            records.append({"world": world, "verdict": "failed"})
            continue
        worst = regimes.worst
        value = float(np.nanmax(worst.max_abs_z if time_step > 0 else worst.max_real_parts))
        print(f"{scheme} at ({describe_world(world)}): verdict {regimes.verdict}, "
              + (f"largest |z| {value:.6f}" if time_step > 0 else f"largest Re(s) {value:+.3g} 1/s"))
        records.append({"world": world, "verdict": regimes.verdict,
                        ("max_abs_z" if time_step > 0 else "max_real_part"): value})
    return records


def _stability_summary(result, time_step: float, regime: str = "") -> str:
    count = len(result.analyses)
    head = f"{result.scheme}: {counted(count, 'equilibrium')} in contact{verdict_counts(result.analyses)}"
    if regime:
        head += f", {regime}"
    worst = _worst(result.max_abs_z if time_step > 0 else result.max_real_parts)
    if worst is None:
        return f"{head}, no roots besides structural ones"
    analysis = result.analyses[worst]
    where = f"at s = {1e3 * result.path_positions[worst]:.0f} mm ({analysis.verdict})"
    if time_step > 0:
        line = (f"{head}, {1e3 * time_step:g} ms loop, largest |z| {format_abs_z(analysis.max_abs_z)} "
                f"(ln|z|/h = {analysis.max_real_part:+.4g} 1/s) {where}")
    else:
        line = f"{head}, continuous loop, largest real part {analysis.max_real_part:+.4g} 1/s {where}"
    if result.verdict == "unresolved":        # stable at rest, the contact missed while sliding
        line += f"; {result.resolution.describe()}: verdict unresolved"
    from hybrid_drake.studies.tuning import _undriven

    undriven, reason = _undriven(result.task, result.scheme)
    if undriven:        # the verdict excludes them: say what they are and what they do
        line += (f"; besides {counted(2 * undriven, 'root')} at |z| = 1 from {reason}: it does not come back "
                 "after a disturbance and can drift")
    return line


# stability-map.

def _add_stability_map(subparsers):
    from hybrid_drake.studies.maps import MAX_GRID
    from hybrid_drake.models import ROBOTS
    from hybrid_drake.tasks.contact_tasks import TASKS

    p = subparsers.add_parser(
        "stability-map", help="largest root over a grid of two joints (free space or in contact)",
        description="Linearizes each scheme's closed loop on an N x N grid of two joints, the others held, and "
                    "maps the largest real part (continuous) or the largest |z| (discrete); the stability "
                    "boundary is drawn.  Free space (x_d = the tip, at rest) by default; with --task in contact: "
                    "at each grid point the task's wall is moved to touch the tool there (same normal), the loop "
                    "pressing f_d is brought to equilibrium and linearized (cells without an equilibrium are "
                    "NaN, grey in the plot; a cell whose analysis fails with any other error is green, counted "
                    "apart, its message in the JSON, and the command exits 3).")
    p.add_argument("--robot", default="two-link",
                   help=f"the arm: {', '.join(ROBOTS)}, or a .urdf/.sdf file of your own (with --end-effector)")
    p.add_argument("--end-effector", metavar="FRAME", default=None,
                   help="the end-effector frame (with --task: the frame the spherical tool is welded to); required "
                        "with a robot file (default: the named robot's own)")
    _add_package_path_argument(p)
    p.add_argument("--scheme", default="all",
                   help=_SCHEME_HELP + " (several: one heat map each, --json a list)")
    p.add_argument("--joints", default="1,2", metavar="J1,J2",
                   help="the two joints swept: 1-based numbers or names (e.g. joint1,joint2)")
    p.add_argument("--grid", type=int, default=41, metavar="N", help=f"points per joint, at most {MAX_GRID}")
    p.add_argument("--range", dest="sweep_range", default="-180:180", metavar="START:STOP",
                   help=f"sweep of both joints (degrees), clipped to each joint's limits less "
                        f"{JOINT_LIMIT_MARGIN_DEG:g}° at each end")
    p.add_argument("--at", default=None, metavar="DEG,...",
                   help="every joint's angle (degrees) for the joints not swept (default: 0 or mid-range)")
    p.add_argument("--selection", default=None,
                   help="free space: S, its diagonal in the robot's task rows (1 position, 0 force controlled) or "
                        "a whole matrix (default: as root-locus's — Case 2's 0,1 for the planar arms' x, y rows, "
                        "1,1,1,1,1,0 for the Panda's rx, ry, rz, x, y, z); in contact the task sets S")
    _add_gain_arguments(p, "in free space Case 2's for two-link and the tasks' gains otherwise; with --task as "
                           "stability's: the task's gains for two-link and three-link, gains tuned for the arm, "
                           "cached, for the Panda and a robot file.  In free space only the position law's gains are "
                           "used: no wall, no force to feed back")
    p.add_argument("--time-step", type=float, default=None, metavar="H",
                   help="0: the continuous loop (largest Re λ; free-space default); H > 0: the discrete loop "
                        "(largest |z|; default 0.001 in contact)")
    p.add_argument("--task", default=None, help=f"in contact with this task's wall: {', '.join(TASKS)}")
    _add_surface_arguments(p, when="with --task: ")
    _add_policy_arguments(p)
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="processes for the grid's rows (0: all cores for grids of 21 or more, else 1)")
    p.add_argument("--json", metavar="PATH", help="write the maps as JSON")
    p.add_argument("--plot", metavar="PATH", help="write the heat maps as an image")
    p.set_defaults(run=run_stability_map)


def _joint_indices(text: str, names: list[str]) -> tuple[int, int]:
    parts = [part.strip() for part in text.split(",")]
    if len(parts) != 2:
        raise InputError(f"--joints takes two joints, got {text!r}")
    indices = []
    for part in parts:
        if part.isdigit() and 1 <= int(part) <= len(names):
            indices.append(int(part) - 1)
        elif part in names:
            indices.append(names.index(part))
        else:
            raise InputError(f"--joints: no joint {part!r}; the arm has 1..{len(names)}: {', '.join(names)}")
    if indices[0] == indices[1]:
        raise InputError("--joints must name two different joints")
    return indices[0], indices[1]


def run_stability_map(args) -> int:
    from hybrid_drake.studies.maps import (MAX_GRID, _joint_names, default_workers, free_space_gains,
                                            stability_map)
    from hybrid_drake.diagrams import MakeArmPlant
    from hybrid_drake.models import get_robot
    from hybrid_drake.gains import gains_summary

    schemes = _schemes(args.scheme)
    robot = get_robot(args.robot, args.end_effector, args.package_path, args.lock)
    if not 2 <= args.grid <= MAX_GRID:
        raise InputError(f"--grid must be between 2 and {MAX_GRID}, got {args.grid}")
    plant = MakeArmPlant(robot)
    names = _joint_names(plant)
    joints = _joint_indices(args.joints, names)
    bounds = parse_numbers(args.sweep_range.replace(":", ","), "--range")
    if len(bounds) != 2 or bounds[0] >= bounds[1]:
        raise InputError(f"--range must be START:STOP with START < STOP (degrees), got {args.sweep_range!r}")
    n = len(names)
    lower, upper = np.degrees(plant.GetPositionLowerLimits()), np.degrees(plant.GetPositionUpperLimits())
    if args.at is None:
        at = np.where(np.isfinite(lower) & np.isfinite(upper), 0.5 * (np.nan_to_num(lower) + np.nan_to_num(upper)), 0.0)
    else:
        at = np.array(parse_numbers(args.at, "--at"))
        if at.size != n:
            raise InputError(f"--at has {at.size} angles but the arm has {n} joints")
    grids = []
    for j in joints:
        inside = short_of_limits(lower[j], upper[j]) if np.isfinite(lower[j]) and np.isfinite(upper[j]) else (
            lower[j], upper[j])
        start, stop = max(bounds[0], inside[0]), min(bounds[1], inside[1])
        if start >= stop:
            raise InputError(f"--range {args.sweep_range} lies outside {names[j]}'s limits")
        grids.append(np.radians(np.linspace(start, stop, args.grid)))
    contact = _map_contact_arguments(args)
    if contact:
        selection = None
    else:
        text = args.selection or ",".join(f"{s:g}" for s in _default_selection(robot.task_axes))
        selection = parse_selection(text)
        validate_projection(selection, len(robot.task_axes), "--selection")
        _require_position_axis(selection)
    default_step = 1e-3 if contact else 0.0
    time_step = _time_step(default_step if args.time_step is None else args.time_step, allow_zero=True)
    policy = _policy(args)
    if args.workers < 0:
        raise InputError(f"--workers must be >= 0, got {args.workers}")
    workers = _workers(args.workers) if args.workers else (default_workers() if args.grid >= 21 else 1)
    json_paths, plot_paths = reserve(Output("--json", args.json), Output("--plot", args.plot, image=True))
    nominal = None
    if contact:
        from hybrid_drake.tasks.contact_tasks import make_task

        keywords = {key: value for key, value in contact.items() if key != "task"}
        nominal = make_task(contact["task"], robot, **keywords)
    gains, gain_lines = {}, []
    for scheme in schemes:              # every scheme's gains (and refusals) before any map
        gains[scheme], source = resolve_gains(args, nominal, scheme, time_step, robot)
        if not contact:
            gains[scheme], source = free_space_gains(gains[scheme]), source + "; free space: the position law's"
        gain_lines.append(gains_summary(gains[scheme], scheme, source))
    if contact:
        print(surface_header(nominal, time_step))
    maps = []
    for scheme in schemes:
        progress = Progress(f"stability-map {scheme}", enabled=args.grid ** 2 > 200)
        progress.start(args.grid ** 2)
        result = stability_map(scheme, joints, grids[0], grids[1], np.radians(at), robot=robot,
                               selection=selection, gains=gains[scheme], time_step=time_step, policy=policy,
                               progress=progress, workers=workers, **contact)
        maps.append(result)
        worst = float(np.nanmax(result.values)) if np.isfinite(result.values).any() else float("nan")
        missing = f"; no equilibrium at {result.no_equilibrium}" if contact else ""
        failed = f"; error at {result.errors}" if result.errors else ""
        marginal = (f", marginal at {format_percent(result.marginal_fraction)} (on the boundary to round-off)"
                    if result.marginal else "")
        print(f"{scheme}: {args.grid}x{args.grid} configurations of {names[joints[0]]}, {names[joints[1]]}"
              f"{missing}{failed}; stable at {format_percent(result.stable_fraction)}{marginal}; largest "
              + (f"|z| {worst:.6f}" if time_step > 0 else f"Re λ {worst:+.4g}"))
        _print_notes(result.damping_note())
        if result.errors:
            print(f"hybrid-drake: warning: {scheme}: {result.error_note()}", file=sys.stderr)
    for line in gain_lines:
        print(line)
    if json_paths:
        data = [m.to_json() for m in maps]
        wrote(write_json(json_paths[0], data[0] if len(data) == 1 else data))
    if plot_paths:
        from hybrid_drake.plotting import plot_stability_maps

        where = (f"in contact ({args.task}, f_d = {maps[0].force:g} N, μ = {maps[0].surface['friction']:g}, "
                 f"{maps[0].contact})" if contact
                 else "free-space")
        wrote(plot_stability_maps(maps, plot_paths[0], f"{robot_label(robot)}: {where} stability map"))
    return EXIT_COMPUTATION_FAILED if any(m.errors for m in maps) else 0


def _map_contact_arguments(args) -> dict:
    """stability-map's in-contact keywords ({} in free space); the contact
    options without --task, or --selection with it, are refused."""
    from hybrid_drake.tasks.contact_tasks import TASKS

    given = [f"--{name}" for name in SURFACE_OPTIONS if getattr(args, name) is not None]
    if args.task is None:
        if given:
            raise InputError(f"{', '.join(given)}: for a map in contact only; add --task (one of "
                             f"{', '.join(TASKS)})")
        return {}
    if args.selection is not None:
        raise InputError("--selection is for free space: in contact the task sets S (force along the wall's "
                         "normal, position along it)")
    surface = surface_keywords(args)
    return {"task": args.task, **surface}            # None: the task's own, as simulate presses


# sweep.

MAX_SWEEP_POINTS = 100000
SWEEP_TIME_STEP = 1e-3          # s: a sweep's period unless it varies time_step; its default gains are for it


def _add_sweep(subparsers):
    from hybrid_drake.models import ROBOTS
    from hybrid_drake.tasks.contact_tasks import TASKS
    from hybrid_drake.studies.run_description import PARAMETERS

    width = max(len(name) for name in PARAMETERS)
    p = subparsers.add_parser(
        "sweep", help="simulate a task over a grid or Monte-Carlo draws of its parameters",
        formatter_class=_TableEpilogFormatter,
        description="Simulates every combination of the --vary ranges (or --samples seeded random draws within "
                    "them) for each scheme, streams each run's figures of merit to OUT/records.jsonl as it "
                    "completes, and writes a success-rate summary and plot (a run succeeds when it ran and "
                    "found no problem: simulate's problems).",
        epilog="parameters --vary takes (a joint's gain replaces that joint's base gain — --gains, --kp/--kv or "
               "the default —, then the scales multiply; the rest keep the task's defaults):\n"
               + "\n".join(f"  {name:<{width}}  {parameter.description}" for name, parameter in PARAMETERS.items()))
    p.add_argument("--robot", default="two-link",
                   help=f"the arm: {', '.join(ROBOTS)}, or a .urdf/.sdf file of your own (with --end-effector)")
    p.add_argument("--end-effector", metavar="FRAME", default=None,
                   help="the frame the spherical tool is welded to (required with a robot file; default: the "
                        "named robot's own)")
    _add_package_path_argument(p)
    p.add_argument("--task", default="wall-slide", help=f"one of {', '.join(TASKS)}")
    p.add_argument("--scheme", default="all", help=_SCHEME_HELP)
    _add_gain_arguments(p, "as simulate's, for the task with its default parameters at 1 ms, chosen once and "
                           "the base of every run; a varied gain applies on top")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=START:STOP[:log]:COUNT",
                   help="a parameter's range (repeat for several; the names are listed below); e.g. "
                        "stiffness=1e3:1e5:log:9")
    p.add_argument("--samples", type=int, default=None, metavar="K",
                   help="K seeded random draws within the ranges instead of every combination")
    p.add_argument("--seed", type=int, default=0, help="the sweep's seed (each point's derives from it)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds of the task's timeline per run (default: all of it)")
    p.add_argument("--workers", type=int, default=0, metavar="N", help="processes (0: all cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on the Dask distributed cluster at ADDRESS (e.g. tcp://host:8786; needs "
                        "pip install \"hybrid-drake[dask]\") instead of a local process pool")
    p.add_argument("--resume", action="store_true",
                   help="continue OUT/records.jsonl: run only the points not recorded there yet (each record is "
                        "keyed by every setting of its run; records made with other settings are refused)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the records already in OUT (without --resume or --overwrite, a folder holding "
                        "records is refused)")
    p.add_argument("--engine", default="fused", choices=("blocks", "fused"),
                   help="how each run's controller runs, as simulate's (the same law)")
    _add_sensor_argument(p, seed=False)
    _add_payload_argument(p, "every run's: ")
    p.add_argument("--out", default="sweep-output", metavar="DIR",
                   help="records.jsonl, summary.json, success.png and (two or more --vary) pairs.png go here")
    p.set_defaults(run=run_sweep_command)


def _workers(requested: int) -> int:
    """--workers N (0: every core), capped at the cores the run may use
    (more processes than cores only compete for them), said in one line."""
    if requested < 0:
        raise InputError(f"--workers must be >= 0, got {requested}")
    workers, note = capped_workers(requested)
    if note:
        print(f"hybrid-drake: note: {note}", file=sys.stderr)
    return workers


def dask_client(address: str):
    """A Dask distributed client of the cluster at ``address``; one-line
    errors when Dask is missing or the scheduler cannot be reached."""
    try:
        from distributed import Client
    except ImportError:
        raise InputError('--scheduler needs Dask: pip install "hybrid-drake[dask]"') from None
    try:
        return Client(address, timeout=5)
    except (OSError, TimeoutError) as error:
        raise InputError(f"--scheduler: cannot reach {address}: {error}") from None


def run_sweep_command(args) -> int:
    from hybrid_drake.models import get_robot
    from hybrid_drake.tasks.contact_tasks import TASKS, make_task
    from hybrid_drake.studies.run_description import check_parameters, check_task_parameters
    from hybrid_drake.studies.sweeps import (check_records, parse_parameter_range, read_records, run_sweep, summarize,
                                           sweep_points)
    from hybrid_drake.gains import gains_summary, gains_to_json

    schemes = _schemes(args.scheme)
    robot = get_robot(args.robot, args.end_effector, args.package_path, args.lock)
    if args.task not in TASKS:
        raise InputError(f"unknown task {args.task!r}; choose one of {', '.join(TASKS)}")
    if not args.vary:
        raise InputError("--vary: give at least one parameter range, e.g. --vary friction=0:0.5:6")
    ranges = [parse_parameter_range(text) for text in args.vary]
    if len({r.name for r in ranges}) != len(ranges):
        raise InputError("--vary: each parameter at most once")
    check_task_parameters([r.name for r in ranges], args.task)
    check_parameters([r.name for r in ranges], robot)
    if args.samples is not None and args.samples < 1:
        raise InputError(f"--samples must be at least 1, got {args.samples}")
    workers = _workers(args.workers) if args.scheduler is None else 1
    varied = {r.name: r for r in ranges}
    if args.duration is not None or "duration" in varied or "time_step" in varied:   # the longest, finest run
        longest = max(varied["duration"].start, varied["duration"].stop) if "duration" in varied else args.duration
        finest = min(varied["time_step"].start, varied["time_step"].stop) if "time_step" in varied else 1e-3
        _duration(longest, args.task, finest)
    count = len(schemes) * (args.samples or math.prod(r.count for r in ranges))
    if count > MAX_SWEEP_POINTS:
        raise InputError(f"the sweep has {count} runs; at most {MAX_SWEEP_POINTS}")
    # The folder held (its lock) before anything else: a second sweep into it is refused, this one's records
    # are read and written by it alone.
    out, = reserve(Output("--out", args.out, names=("records.jsonl", "summary.json", "success.png", "pairs.png")))
    # The base gains, once per scheme here (a robot file's tuned here, never in the workers): the task with its
    # default parameters and the sweep's 1 ms step.
    sensor, faults, payload = sensor_kind(args), sensor_faults(args), _payload(args)
    nominal = make_task(args.task, robot, duration=args.duration, payload=payload, **sensor_keywords(args))
    with_sensor_faults(nominal, faults, SWEEP_TIME_STEP)
    check_placement(nominal)
    gains, sources = {}, {}
    for scheme in schemes:
        gains[scheme], sources[scheme] = resolve_gains(args, nominal, scheme, SWEEP_TIME_STEP)
    points = sweep_points(args.task, robot, schemes, ranges, args.samples, args.seed, args.duration, gains,
                          args.engine, sensor, faults=faults if faults.present else None, payload=payload)
    check_records(points, out / "records.jsonl", resume=args.resume, overwrite=args.overwrite)
    client = dask_client(args.scheduler) if args.scheduler else None
    progress = Progress(f"sweep {args.task}")
    progress.start(len(points))
    try:
        run = run_sweep(points, out / "records.jsonl", resume=args.resume, overwrite=args.overwrite,
                        workers=workers, executor=client.get_executor() if client is not None else None,
                        progress=progress)
    except KeyboardInterrupt:               # the runs finished are in the records; --resume goes on from them
        kept = len(read_records(out / "records.jsonl"))
        print(f"\nhybrid-drake: sweep stopped: {kept} of {len(points)} runs recorded in {out / 'records.jsonl'}"
              " (--resume continues)", file=sys.stderr)
        if kept:
            wrote(out / "records.jsonl")
        raise
    finally:
        if client is not None:
            client.close()
    summary = summarize(run.records)
    label = robot_label(robot)
    print(f"sweep {args.task}, {label}: {counted(len(points), 'run')} ({run.ran} run now, {run.skipped} "
          "already recorded)")
    for scheme, s in summary.items():
        print(f"{scheme:<17} success {format_percent(s['success_rate']):>6} of {counted(s['runs'], 'run')}"
              + (f" ({s['failed_to_run']} failed to run)" if s["failed_to_run"] else "")
              + ("; problems: " + ", ".join(f"{kind} {counted(runs, 'run')}" for kind, runs in s["problems"].items())
                 if s["problems"] else ""))
    for scheme in schemes:
        print(gains_summary(gains[scheme], scheme, sources[scheme]))
    wrote(out / "records.jsonl")
    wrote(write_json(out / "summary.json", {"robot": robot.name, "task": args.task,
                                            "ranges": [vars(r) for r in ranges], "samples": args.samples,
                                            "seed": args.seed, "sensor_faults": faults.to_json(), "schemes": summary,
                                            "gains": {scheme: gains_to_json(gains[scheme]) for scheme in schemes},
                                            "gains_source": sources}))
    from hybrid_drake.plotting import plot_sweep_summary

    wrote(plot_sweep_summary(summary, out / "success.png", f"{args.task}, {label}: success rate"))
    if any(s["by_pair"] for s in summary.values()):
        from hybrid_drake.plotting import plot_sweep_pairs

        wrote(plot_sweep_pairs(summary, out / "pairs.png", f"{args.task}, {label}: success rate by pair"))
    failed = [r for r in run.records if r.get("error") is not None]
    if failed:
        print(f"hybrid-drake: error: {len(failed)} of {len(run.records)} runs failed to run (first, run "
              f"{failed[0]['index']}: {failed[0]['error']}); their records hold the error", file=sys.stderr)
        return EXIT_COMPUTATION_FAILED
    return 0


# Entry point.

def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="hybrid-drake",
                     description="Hybrid position/force control in Drake (Fisher & Mujtaba 1991).",
                     formatter_class=_CommandsEpilogFormatter,
                     epilog="Run 'hybrid-drake COMMAND --help' for a command's options.\n"
                            "exit status:\n" + "\n".join(f"  {code:<4} {meaning}" for code, meaning in EXIT_CODES))
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}",
                        help="print the installed version and exit")
    subparsers = parser.add_subparsers(dest="command", title="commands", metavar="COMMAND", parser_class=_Parser)
    _add_root_locus(subparsers)
    _add_reproduce(subparsers)
    _add_simulate(subparsers)
    _add_stability(subparsers)
    _add_tune(subparsers)
    _add_stability_map(subparsers)
    _add_sweep(subparsers)
    return parser


_SIMULATE_DEFAULTS: dict = {}       # simulate's options at their defaults (make_parser fills it): what --config refuses


def _run(argv: Sequence[str] | None) -> int:
    parser = make_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:          # --help, --version
        return done.code if isinstance(done.code, int) else 0
    if args.command is None:            # bare hybrid-drake: the list of commands
        parser.print_help()
        return 0
    start_method()                      # a bad $HYBRID_DRAKE_START_METHOD refused before any work
    return args.run(args)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        with drake_messages(), sigterm_raises():     # Drake's warnings, one line each (drake_messages)
            return _run(argv)
    except (InputError, ValueError) as error:
        print(f"hybrid-drake: error: {' '.join(str(error).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RuntimeError as error:       # Drake's C++ stopped a computation: its cause, one line
        print(f"hybrid-drake: error: {drake_failure(error)}", file=sys.stderr)
        return EXIT_COMPUTATION_FAILED
    except OSError as error:            # a write that fails after the checks (disk full, ...)
        print(f"hybrid-drake: error: {error.strerror or error}: {error.filename}", file=sys.stderr)
        return 1
    except Terminated:
        print("hybrid-drake: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("hybrid-drake: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        release()


if __name__ == "__main__":
    sys.exit(main())
