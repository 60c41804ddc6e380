"""The ``hybrid-drake`` command line.

    hybrid-drake root-locus --scheme NAME --theta1 DEG --theta2=START:STOP:STEPS ...
    hybrid-drake reproduce [--out DIR]
    hybrid-drake simulate --robot two-link --scheme NAME|all --task wall-slide|approach ...
    hybrid-drake stability --robot two-link --scheme NAME|all --task wall-slide --samples N ...

Bad input ends with a one-line message on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, SCHEMES, BuildClosedLoop, HybridGains
from hybrid_drake.progress import Progress
from hybrid_drake.selection import selection_matrix, validate_projection

EXIT_BAD_INPUT = 2


class InputError(ValueError):
    """Bad command-line input; reported as one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise InputError(message)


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


def parse_range(text: str, name: str = "--theta2") -> np.ndarray:
    """START:STOP:STEPS (degrees; STEPS ≥ 1 points, ends included)."""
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
    return np.linspace(start, stop, steps)


def parse_selection(text: str, frame_deg: float = 0.0) -> np.ndarray:
    """'0,1' → diag(0, 1) in a task frame rotated by ``frame_deg`` about z;
    'a,b;c,d' → the full matrix (validated as a projection)."""
    if ";" in text:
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


def write_json(path, data) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1))


def sweep(scheme: str, theta1_deg: float, theta2_deg: Sequence[float], selection, kp, kv, progress=None,
          time_step: float = 0.0, policy=None):
    """Root locus of ``scheme``'s closed loop over θ2 at fixed θ1 (degrees),
    continuous (``time_step`` 0) or the discrete loop at that period."""
    from hybrid_drake.analysis import ClosedLoopLinearizer, root_locus

    linearizer = ClosedLoopLinearizer(BuildClosedLoop(scheme, selection, HybridGains(kp=kp, kv=kv),
                                                      time_step=time_step, policy=policy))
    configurations = [(math.radians(theta1_deg), math.radians(t)) for t in theta2_deg]
    return linearizer, root_locus(linearizer, configurations, progress, conditions=True)


def _add_root_locus(subparsers):
    p = subparsers.add_parser("root-locus", help="closed-loop eigenvalues over a sweep of θ2 (free space)")
    p.add_argument("--scheme", default="zhang-paul", choices=list(SCHEMES))
    p.add_argument("--theta1", type=float, default=0.0, metavar="DEG")
    p.add_argument("--theta2", default="90:70:201", metavar="START:STOP:STEPS")
    p.add_argument("--selection", default="0,1", help="diagonal of S ('0,1') or a matrix ('a,b;c,d')")
    p.add_argument("--frame-angle", type=float, default=0.0, metavar="DEG",
                   help="rotation of the task frame about z (diagonal --selection only)")
    p.add_argument("--kp", default=",".join(str(k) for k in CASE2_KP))
    p.add_argument("--kv", default=",".join(str(k) for k in CASE2_KV))
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--plot", metavar="PATH")
    p.add_argument("--time-step", type=float, default=0.0, metavar="H",
                   help="0: the continuous loop (the paper's figures); H > 0: the discrete loop at period H s "
                        "(z-plane eigenvalues)")
    _add_policy_arguments(p)
    p.set_defaults(run=run_root_locus)


def _add_policy_arguments(p) -> None:
    """The singularity policy of every mapping (hybrid_drake.pseudoinverse)."""
    from hybrid_drake.pseudoinverse import DEFAULT_DAMPING, DEFAULT_DAMPING_THRESHOLD, DEFAULT_RCOND

    p.add_argument("--rcond", type=float, default=DEFAULT_RCOND,
                   help="rank threshold, relative to σ_max(J)")
    p.add_argument("--damping", type=float, default=DEFAULT_DAMPING, metavar="λ",
                   help="damped least squares λ (m/rad); 0 for none")
    p.add_argument("--damping-threshold", type=float, default=DEFAULT_DAMPING_THRESHOLD, metavar="ε",
                   help="damping grows only where σ_min < ε (m/rad); 0: constant damping λ")


def _policy(args):
    from hybrid_drake.pseudoinverse import SingularityPolicy

    return SingularityPolicy(args.rcond, args.damping, args.damping_threshold)


def _time_step(value: float, allow_zero: bool) -> float:
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise InputError(f"--time-step must be {'>= 0' if allow_zero else '> 0'} s, got {value}")
    return float(value)


def run_root_locus(args) -> int:
    theta2 = parse_range(args.theta2)
    if not math.isfinite(args.theta1):
        raise InputError("--theta1 must be finite")
    if not math.isfinite(args.frame_angle):
        raise InputError("--frame-angle must be finite")
    selection = parse_selection(args.selection, args.frame_angle)
    kp, kv = parse_numbers(args.kp, "--kp"), parse_numbers(args.kv, "--kv")
    _, locus = sweep(args.scheme, args.theta1, theta2, selection, kp, kv,
                     Progress(f"root-locus {args.scheme}", enabled=len(theta2) > 50),
                     _time_step(args.time_step, allow_zero=True), _policy(args))
    data = locus.to_json(args.theta1, theta2)
    worst = int(np.nanargmax(locus.max_real_parts))
    print(f"{args.scheme}: {len(theta2)} configurations, largest real part {locus.max_real_parts[worst]:+.6g} "
          f"at θ2 = {theta2[worst]:.4g}° ({'unstable' if locus.max_real_parts[worst] >= 0 else 'stable'})")
    if args.json:
        write_json(args.json, data)
    if args.plot:
        from hybrid_drake.plotting import plot_root_locus

        plot_root_locus(locus, theta2, args.plot, f"{args.scheme}: root locus, θ1 = {args.theta1:g}°")
    return 0


def _add_reproduce(subparsers):
    p = subparsers.add_parser("reproduce", help="the paper's Figures 5 and 6 (An & Hollerbach Case 2)")
    p.add_argument("--out", default="reproduce-output", metavar="DIR")
    p.set_defaults(run=run_reproduce)


def run_reproduce(args) -> int:
    from hybrid_drake.analysis import instability_onset
    from hybrid_drake.plotting import plot_root_locus

    out = Path(args.out)
    S = np.diag([0.0, 1.0])
    figure6 = np.linspace(90.0, 70.0, 201)
    figure5 = np.linspace(-90.0, 90.0, 1801)
    runs = [  # (scheme, mapping, θ2 range, figure)
        ("zhang-paul", "J⁻¹SJ", figure6, "figure6"),
        ("craig-raibert", "J⁻¹S", figure6, "figure6"),
        ("stable", "(SJ)⁺", figure5, "figure5"),
        ("generalized", "(SJ)⁺ + N z, z = 0", figure5, "figure5"),
    ]
    rows = []
    for scheme, mapping, theta2, figure in runs:
        linearizer, locus = sweep(scheme, 0.0, theta2, S, CASE2_KP, CASE2_KV, Progress(f"reproduce {scheme}"))
        stem = f"{figure}_{scheme}"
        write_json(out / f"{stem}.json", locus.to_json(0.0, theta2))
        if (scheme, figure) in {("zhang-paul", "figure6"), ("stable", "figure5")}:
            title = {"figure6": "Figure 6: θ_es = J⁻¹SJ θ_e (An & Hollerbach Case 2), θ2 90°→70°",
                     "figure5": "Figure 5: θ_es = (SJ)⁺ x_e, θ2 −90°→90°"}[figure]
            plot_root_locus(locus, theta2, out / f"{figure}.png", title)
        maxima = locus.max_real_parts
        onset = None
        unstable = np.flatnonzero(maxima >= 0.0)
        if unstable.size and unstable[0] > 0:
            first = unstable[0]
            onset = instability_onset(linearizer, lambda t: np.radians([0.0, t]), theta2[first - 1], theta2[first])
        met = np.mean([c.satisfied for c in locus.conditions])
        rows.append((scheme, mapping, f"{theta2[0]:g}°→{theta2[-1]:g}°", float(np.max(maxima)),
                     theta2[int(np.argmax(maxima))], onset, bool(unstable.size), float(met)))
    print("An & Hollerbach Case 2: S = diag[0, 1], Kp = diag[2500, 400], Kv = diag[300, 30], θ1 = 0°")
    print(f"{'scheme':<14} {'mapping':<20} {'θ2 range':<12} {'max Re λ':>10} {'at θ2':>8}  "
          f"{'unstable from':<14} Conditions I+II met")
    for scheme, mapping, span, worst, at, onset, any_unstable, met in rows:
        verdict = f"θ2 ≤ {onset:.3f}°" if onset is not None else ("whole range" if any_unstable else "never")
        print(f"{scheme:<14} {mapping:<20} {span:<12} {worst:>+10.4f} {at:>7.2f}°  {verdict:<14} {met:6.1%}")
    summary = [{"scheme": r[0], "mapping": r[1], "theta2_range": r[2], "max_real_part": r[3],
                "at_theta2_deg": r[4], "unstable_from_theta2_deg": r[5], "conditions_met_fraction": r[7]}
               for r in rows]
    write_json(out / "summary.json", summary)
    print(f"wrote {out / 'figure5.png'}, {out / 'figure6.png'} and JSON in {out}/")
    return 0


def _add_task_arguments(p) -> None:
    """The arguments that simulate and stability share."""
    from hybrid_drake.models import ROBOTS
    from hybrid_drake.scenarios import DEFAULT_CONTACT
    from hybrid_drake.tasks import TASKS

    p.add_argument("--robot", default="two-link", help=f"one of {', '.join(ROBOTS)}")
    p.add_argument("--scheme", default="stable", help=f"one of {', '.join(SCHEMES)}, or 'all'")
    p.add_argument("--task", default="wall-slide", help=f"one of {', '.join(TASKS)}")
    p.add_argument("--force", type=float, default=10.0, metavar="N")
    p.add_argument("--stiffness", type=float, default=None, metavar="N_PER_M",
                   help="contact stiffness at the desired force (default: the material's)")
    p.add_argument("--contact", default=DEFAULT_CONTACT,
                   help="contact model: point-SOLVER or hydroelastic-SOLVER-MESHmm (solvers tamsi, sap, lagged)")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--plot", metavar="PATH")
    _add_policy_arguments(p)


def _add_simulate(subparsers):
    p = subparsers.add_parser("simulate", help="simulate a contact task (discrete plant, SAP)")
    _add_task_arguments(p)
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="how long to run of the task's timeline (default: all of it)")
    p.add_argument("--time-step", type=float, default=1e-3, metavar="S", help="plant and controller period")
    p.add_argument("--html", metavar="PATH", help="Meshcat recording as a self-contained HTML page")
    p.set_defaults(run=run_simulate)


def _schemes(text: str) -> list[str]:
    from hybrid_drake.diagrams import check_scheme

    return list(SCHEMES) if text == "all" else [check_scheme(s) for s in text.split(",")]


def run_simulate(args) -> int:
    from hybrid_drake.tasks import build_task_simulation, make_task, run_task

    schemes = _schemes(args.scheme)
    task = make_task(args.task, args.robot, args.force, args.stiffness, args.duration, contact=args.contact)
    meshcat = None
    if args.html:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    results = []
    for scheme in schemes:
        if meshcat is not None:
            meshcat.Delete()
            # Look down on the arm's plane from above and a little in front.
            target = np.zeros(3)
            target[: task.origin.size] = 0.5 * task.origin
            meshcat.SetCameraPose(target + np.array([-0.4, -0.6, 1.4]), target)
        simulation = build_task_simulation(task, scheme, time_step=_time_step(args.time_step, allow_zero=False),
                                           meshcat=meshcat, policy=_policy(args))
        result = run_task(simulation, progress=Progress(f"simulate {args.task} {scheme}"))
        results.append(result)
        if meshcat is not None:
            path = Path(args.html) if len(schemes) == 1 else _suffixed(Path(args.html), scheme)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(meshcat.StaticHtml())
    print(f"{args.task}, {args.robot}, f_d = {task.force:g} N, {task.duration:g} s")
    print(f"{'scheme':<14} {'diverged':<9} {'force err':>9} {'track RMS':>10} {'overshoot':>9}  note")
    for r in results:
        def show(x, scale=1.0, unit=""):
            return "-" if not np.isfinite(x) else f"{x * scale:.3g}{unit}"
        print(f"{r.scheme:<14} {str(r.diverged):<9} {show(r.force_error_steady_rel, 100, '%'):>9} "
              f"{show(r.tracking_rms_m, 1e3, ' mm'):>10} {show(r.force_overshoot_rel, 100, '%'):>9}  {r.reason}")
    if args.json:
        data = [r.to_json() for r in results]
        write_json(args.json, data[0] if len(data) == 1 else data)
    if args.plot:
        from hybrid_drake.plotting import plot_task_results

        plot_task_results(results, args.plot, f"{args.task}: f_d = {task.force:g} N")
    return 0


def _add_stability(subparsers):
    p = subparsers.add_parser("stability", help="closed-loop eigenvalues in contact along a task's path")
    _add_task_arguments(p)
    p.add_argument("--samples", type=int, default=11, metavar="N",
                   help="equilibria along the task's path (wall-slide: 0.2 m; approach: its one contact point)")
    p.add_argument("--friction", type=float, default=0.0, metavar="MU",
                   help="wall friction in the analysis (default 0: see the README)")
    p.add_argument("--time-step", type=float, default=1e-3, metavar="H",
                   help="H > 0: the discrete loop exactly as simulate runs it (z-plane eigenvalues); "
                        "0: the continuous loop (hydroelastic contact only)")
    p.set_defaults(run=run_stability)


def run_stability(args) -> int:
    from hybrid_drake.stability import contact_stability
    from hybrid_drake.tasks import make_task

    schemes = _schemes(args.scheme)
    if args.samples < 1:
        raise InputError(f"--samples must be at least 1, got {args.samples}")
    if not (math.isfinite(args.friction) and args.friction >= 0):
        raise InputError(f"--friction must be >= 0, got {args.friction}")
    time_step = _time_step(args.time_step, allow_zero=True)
    task = make_task(args.task, args.robot, args.force, args.stiffness, friction=args.friction, contact=args.contact)
    results = []
    for scheme in schemes:
        result = contact_stability(task, scheme, args.samples,
                                   progress=Progress(f"stability {scheme}", enabled=args.samples > 5),
                                   time_step=time_step, policy=_policy(args))
        results.append(result)
        worst = int(np.argmax(result.max_real_parts))
        where = f"at s = {1e3 * result.path_positions[worst]:.0f} mm"
        verdict = "stable" if result.analyses[worst].stable else "unstable"
        if time_step > 0:
            print(f"{scheme}: {len(result.analyses)} equilibria in contact, {1e3 * time_step:g} ms loop, largest |z| "
                  f"{result.max_abs_z[worst]:.6f} (ln|z|/h = {result.max_real_parts[worst]:+.4g} 1/s) {where} ({verdict})")
        else:
            print(f"{scheme}: {len(result.analyses)} equilibria in contact, continuous loop, largest real part "
                  f"{result.max_real_parts[worst]:+.4g} 1/s {where} ({verdict})")
    if args.json:
        data = [r.to_json() for r in results]
        write_json(args.json, data[0] if len(data) == 1 else data)
    if args.plot:
        from hybrid_drake.plotting import plot_root_locus

        paths = [Path(args.plot)] if len(results) == 1 else [_suffixed(Path(args.plot), r.scheme) for r in results]
        for result, path in zip(results, paths):
            plot_root_locus(result, 1e3 * result.path_positions, path,
                            f"{result.scheme}: in contact, {args.task}, f_d = {task.force:g} N",
                            parameter_name="position along the wall (mm)")
    return 0


def _suffixed(path: Path, scheme: str) -> Path:
    return path.with_name(f"{path.stem}_{scheme}{path.suffix}")


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="hybrid-drake", description="Hybrid position/force control in Drake "
                     "(Fisher & Mujtaba 1991).")
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_root_locus(subparsers)
    _add_reproduce(subparsers)
    _add_simulate(subparsers)
    _add_stability(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = make_parser().parse_args(argv)
        return args.run(args)
    except (InputError, ValueError) as error:
        print(f"hybrid-drake: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as error:            # an output path that cannot be written
        print(f"hybrid-drake: error: {error.strerror or error}: {error.filename}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("hybrid-drake: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
