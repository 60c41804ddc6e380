"""``hybrid-drake root-locus`` and ``hybrid-drake reproduce``: their
parsers, and the loci said and written (the plan, selection and gains are
``hybrid_drake.application.locus``'s)."""

from __future__ import annotations

import sys

from hybrid_drake.analysis.linearization import PARALLEL_LOCUS_MIN
from hybrid_drake.analysis.eigenanalysis import damping_summary, deflation_summary
from hybrid_drake.analysis.reproduce import sweep_configurations
from hybrid_drake.application.formatting import format_percent, print_notes, write_json, wrote
from hybrid_drake.application.inputs import MAX_POINTS, schemes, time_step, workers
from hybrid_drake.application.locus import (JOINT_LIMIT_MARGIN_DEG, JOINT_RANGE_POINTS, THETA2_DEFAULT,
                                            free_space_selection, locus_gains, locus_plan, locus_summary,
                                            sweep_locus)
from hybrid_drake.cli.parser import add_policy_arguments, add_robot_arguments, add_scheme_argument, policy_of
from hybrid_drake.gains import CASE2_KP, CASE2_KV
from hybrid_drake.outputs import Output, reserve
from hybrid_drake.progress import Progress


def add_root_locus(subparsers):
    p = subparsers.add_parser(
        "root-locus", help="closed-loop eigenvalues over a sweep of one joint (free space)",
        description="Builds each scheme's free-space closed loop, linearizes it at equilibria along a sweep of one "
                    "joint, the others held (x_d = the tip, at rest), and reports the eigenvalues.  Defaults are "
                    "An & Hollerbach's Case 2: the two-link arm's θ2 sweep (--theta1, --theta2); any arm's joint "
                    "with --robot, --joint, --range and --at.")
    add_robot_arguments(p, "the end-effector frame whose task rows are controlled (required with a robot file; "
                           "default: the named robot's own)")
    add_scheme_argument(p, "zhang-paul", " (several: --json/--plot write PATH_<scheme>.EXT per scheme)")
    p.add_argument("--theta1", type=float, default=None, metavar="DEG",
                   help="two-link arm: the fixed angle θ1 (degrees) of the θ2 sweep (default: 0)")
    p.add_argument("--theta2", default=None, metavar="START:STOP:STEPS",
                   help=f"two-link arm: θ2 sweep (degrees): STEPS points from START to STOP, ends included, at most "
                        f"{MAX_POINTS}; negative values work (--theta2 -90:90:11) (default: {THETA2_DEFAULT})")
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
    add_policy_arguments(p)
    p.add_argument("--json", metavar="PATH", help="write the eigenvalues and Conditions I/II as JSON")
    p.add_argument("--plot", metavar="PATH", help="write the root locus as an image (PNG, PDF or SVG)")
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="processes for the linearizations (0: all cores; a sweep uses them only from "
                        f"{PARALLEL_LOCUS_MIN} configurations per process)")
    p.set_defaults(run=run_root_locus)


def run_root_locus(args) -> int:
    names = schemes(args.scheme)
    plan = locus_plan(args.robot, args.end_effector, args.package_path, args.lock, theta1=args.theta1,
                      theta2=args.theta2, joint=args.joint, joint_range=args.joint_range, at=args.at)
    selection = free_space_selection(args.selection, plan.robot, args.frame_angle, args.robot)
    kp, kv = locus_gains(plan.robot, args.kp, args.kv)
    step, policy = time_step(args.time_step, allow_zero=True), policy_of(args)
    json_paths, plot_paths = reserve(Output("--json", args.json, names),
                                     Output("--plot", args.plot, names, image=True))
    configurations = sweep_configurations(plan.joint, plan.values, plan.at)
    processes = workers(args.workers)
    if plan.note:
        print(plan.note, file=sys.stderr)
    theta = {"theta1_deg": plan.at[0], "theta2_deg": plan.values} if plan.theta_sweep else {}
    name = "θ2" if plan.theta_mode else plan.joint_name
    for i, scheme in enumerate(names):
        progress = Progress(f"root-locus {scheme}", enabled=len(plan.values) > 50)
        locus = sweep_locus(plan, scheme, selection, kp, kv, progress, step, policy, processes)
        print(locus_summary(scheme, locus, plan.values, step, name))
        print_notes(damping_summary(locus.analyses, locus.damping_units), deflation_summary(locus.analyses))
        if json_paths:
            wrote(write_json(json_paths[i], locus.to_json(**theta, robot=plan.robot_label, joint=plan.joint_name,
                                                          joint_values_deg=plan.values,
                                                          configuration_deg=configurations)))
        if plot_paths:
            from hybrid_drake.plotting import plot_root_locus

            loop = f"discrete, h = {1e3 * step:g} ms" if step > 0 else "continuous"
            if plan.theta_mode:
                wrote(plot_root_locus(locus, plan.values, plot_paths[i],
                                      f"{scheme}: root locus, θ1 = {plan.at[0]:g}° ({loop})"))
            else:
                wrote(plot_root_locus(locus, plan.values, plot_paths[i],
                                      f"{scheme}: root locus of {plan.robot_label} over {plan.joint_name} ({loop})",
                                      parameter_name=f"{plan.joint_name} (deg)", mirror=False))
    return 0


def add_reproduce(subparsers):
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
