"""The command line's parser: its formatters (defaults shown, tables
kept, the commands aligned), one-line errors, the exit statuses, and the
options several commands share (the arm, the wall, the payload, the box of
worlds, the sensor, the singularity policy, the gains), with the values
each group gives the application (``policy_of``, ``gains_of``,
``surface_of``, ``robot_of``, ``sensor_of``, ``faults_of``, ``box_of``)."""

from __future__ import annotations

import argparse
import importlib.metadata
import re
import textwrap

from hybrid_drake.application.gains import GainOptions
from hybrid_drake.application.inputs import InputError
from hybrid_drake.application.world import (payload, robot_options, sensor_faults, sensor_keywords, surface_keywords,
                                            world_box)
from hybrid_drake.runs import EXIT_INTERRUPTED, EXIT_TERMINATED
from hybrid_drake.schemes import SCHEMES

EXIT_BAD_INPUT = 2                # bad input, refused before anything is computed
EXIT_COMPUTATION_FAILED = 3       # a computation failed (a scheme, runs, cells); what succeeded is written


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends "(default: …)" to every option that has a default to show."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False or action.default == []:
            return action.help
        return super()._get_help_string(action)

    def _split_lines(self, text, width):       # keep zhang-paul, hydroelastic-sap-5mm whole
        return textwrap.wrap(re.sub(r"\s+", " ", text).strip(), width, break_on_hyphens=False)


class TableEpilogFormatter(_HelpFormatter):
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


class CommandsEpilogFormatter(_CommandsFormatter, TableEpilogFormatter):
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


class Parser(argparse.ArgumentParser):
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


SCHEME_HELP = f"one of {', '.join(SCHEMES)}; a comma list of them; or all"


def add_scheme_argument(p, default: str, more: str = "") -> None:
    """--scheme NAME[,NAME...]|all (``more``: what several do, said after SCHEME_HELP)."""
    p.add_argument("--scheme", default=default, help=SCHEME_HELP + more)


def add_policy_arguments(p) -> None:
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


def add_surface_arguments(p, when: str = "") -> None:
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


def add_box_arguments(p) -> None:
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


def add_payload_argument(p, when: str = "") -> None:
    """--payload KG[@X,Y,Z]: a mass on the tool the controller is not told of."""
    p.add_argument("--payload", default=None, metavar="KG[@X,Y,Z]",
                   help=f"{when}a mass (kg) fixed to the tool, its centre of mass at X,Y,Z (m, the end-effector "
                        "frame; default 0,0,0), that the controller is not told of: it identifies the mass and "
                        "centre of mass at rest before contact (the wrist reading, or the joint torques) and "
                        "uses them in its gravity term and tare; a load that changes during the task is not "
                        "followed (default: none)")


TOOL_FRAME_HELP = ("the frame the spherical tool is welded to (required with a robot file; default: the named "
                   "robot's own)")


def add_arm_arguments(p, end_effector: str = TOOL_FRAME_HELP, default: str = "two-link") -> None:
    """--robot NAME|FILE and --end-effector FRAME (``end_effector``: what the frame is, its help)."""
    from hybrid_drake.models import ROBOTS

    p.add_argument("--robot", default=default,
                   help=f"the arm: {', '.join(ROBOTS)}, or a .urdf/.sdf file of your own (with --end-effector)")
    p.add_argument("--end-effector", metavar="FRAME", default=None, help=end_effector)


def add_robot_arguments(p, end_effector: str = TOOL_FRAME_HELP) -> None:
    """The arm (``add_arm_arguments``) and where its file's packages resolve (``add_package_path_argument``)."""
    add_arm_arguments(p, end_effector)
    add_package_path_argument(p)


def add_package_path_argument(p) -> None:
    """--package-path DIR (repeatable): where a robot file's package:// URIs resolve."""
    p.add_argument("--package-path", metavar="DIR", action="append", default=None,
                   help="a folder holding the ROS packages a robot file's package:// URIs name (or one package's "
                        "folder, with its package.xml); repeatable, searched before ROS_PACKAGE_PATH")
    p.add_argument("--lock", metavar="JOINT=VALUE", action="append", default=None,
                   help="weld a robot file's joint at a position (rad or m); repeatable. Movable joints off the "
                        "chain to the end effector (a gripper's, a head's) are locked anyway, at their default "
                        "positions unless this says otherwise")


def add_task_arguments(p, json_help: str, plot_help: str) -> None:
    """The arguments that simulate and stability share."""
    from hybrid_drake.tasks.contact_tasks import TASKS, Z_THETA_SOURCES

    add_robot_arguments(p)
    p.add_argument("--start", metavar="DEG,...", default=None,
                   help="start configuration, one angle per joint (deg; default: the task's for the robot, else "
                        "the robot's start)")
    add_scheme_argument(p, "stable")
    p.add_argument("--task", default="wall-slide", help=f"one of {', '.join(TASKS)} (see the README)")
    add_surface_arguments(p)
    add_payload_argument(p)
    p.add_argument("--z-theta", default="posture", choices=Z_THETA_SOURCES,
                   help="the generalized scheme's null-space objective z_θ: a posture toward the start, "
                        "Section 5.3.1's z_θ = θ_e (keeps Conditions I and II), the self-motion damped only, or "
                        "none")
    p.add_argument("--constraint-frame", default="world", choices=("world", "end-effector"),
                   help="the task's constraint frame: fixed in the world (the surface's), or moving with the "
                        "tool from where it is at the start (S_W = R_WE S_E R_WEᵀ each step)")
    add_sensor_argument(p)
    add_policy_arguments(p)
    add_gain_arguments(p)
    p.add_argument("--json", metavar="PATH", help=json_help)
    p.add_argument("--plot", metavar="PATH", help=plot_help)


def add_gain_arguments(p, default: str | None = None) -> None:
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


def add_sensor_argument(p, seed: bool = True) -> None:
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


# The values an option group gives the application.

def policy_of(args):
    """The singularity policy of --rcond, --damping and --damping-threshold."""
    from hybrid_drake.blocks.pseudoinverse import SingularityPolicy

    return SingularityPolicy(args.rcond, args.damping, args.damping_threshold)


def gains_of(args) -> GainOptions:
    """What decides the gains: --gains, --kp, --kv and --z-theta, where the
    command has them."""
    return GainOptions(getattr(args, "gains", None), getattr(args, "kp", None), getattr(args, "kv", None),
                       getattr(args, "z_theta", "posture"))


def surface_of(args) -> dict:
    """make_task's wall (--force, --stiffness, --friction, --contact) and,
    where the command has it, --payload."""
    surface = surface_keywords(args.force, args.stiffness, args.friction, args.contact)
    return {**surface, "payload": payload(args.payload)} if hasattr(args, "payload") else surface


def robot_of(args) -> dict:
    """make_task's arm options: --end-effector, --start, --package-path, --lock."""
    return robot_options(args.end_effector, args.start, args.package_path, args.lock)


def sensor_of(args) -> dict:
    """make_task's ``sensor``: --sensor and --seed."""
    return sensor_keywords(args.sensor, args.seed)


def faults_of(args):
    """The sensor's ``SensorFaults``: --sensor-bias, --sensor-noise, --sensor-dropout, --sensor-delay."""
    return sensor_faults(args.sensor_bias, args.sensor_noise, args.sensor_dropout, args.sensor_delay)


def box_of(args):
    """The ``WorldBox`` of --stiffness-range, --friction-range, --payload-range (None without any)."""
    return world_box(args.stiffness_range, args.friction_range, args.payload_range)
