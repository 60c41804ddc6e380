"""``hybrid-drake tune``: its parser, and each scheme's certified gains
said and written to one file (the search is
``hybrid_drake.studies.tuning``'s)."""

from __future__ import annotations

import sys

from hybrid_drake.application.formatting import wrote
from hybrid_drake.application.inputs import schemes, time_step, workers
from hybrid_drake.application.tune import check_rules, tune_scheme, write_tune_file
from hybrid_drake.application.world import check_friction, payload, world_task
from hybrid_drake.cli.parser import (EXIT_COMPUTATION_FAILED, add_arm_arguments, add_box_arguments,
                                     add_package_path_argument, add_payload_argument, add_scheme_argument, box_of,
                                     robot_of)
from hybrid_drake.outputs import Output, reserve
from hybrid_drake.progress import Progress


def add_tune(subparsers):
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
    add_arm_arguments(p, "the frame the spherical tool is welded to (required with a robot file)", "panda")
    p.add_argument("--start", metavar="DEG,...", default=None, help="start configuration (deg), as simulate's")
    add_package_path_argument(p)
    p.add_argument("--task", default="table-circle", help=f"one of {', '.join(TASKS)}")
    add_scheme_argument(p, "stable", " (several: one file with every scheme certified; exit 0 if any is, 3 if "
                                     "none)")
    p.add_argument("--force", type=float, default=None, metavar="N", help="desired normal force f_d (N)")
    p.add_argument("--stiffness", type=float, default=None, metavar="N_PER_M",
                   help="contact stiffness at f_d (N/m; default: the material's)")
    p.add_argument("--contact", default=DEFAULT_CONTACT, help="contact model, as simulate's")
    p.add_argument("--friction", type=float, default=None, metavar="MU",
                   help="the wall's Coulomb friction coefficient, >= 0 (default: the material's, as simulate's)")
    add_payload_argument(p)
    add_box_arguments(p)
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
    from hybrid_drake.gains import gains_summary
    from hybrid_drake.studies.world_box import box_cost

    names = schemes(args.scheme)
    step = time_step(args.time_step, allow_zero=False)
    check_rules(args.min_decay, args.max_overshoot, args.max_effort)
    (out,), = reserve(Output("--out", args.out))
    processes = workers(args.workers)
    check_friction(args.friction)
    box = box_of(args)
    load = payload(args.payload)

    def make_world(world: dict):        # the task in one world of the box ({}: the one the options give)
        return world_task(args.task, args.robot, {"force": args.force, "stiffness": args.stiffness,
                                                  "contact": args.contact, "friction": args.friction,
                                                  "payload": load, **robot_of(args)}, world)

    task = make_world({})
    results, failures = {}, {}
    for scheme in names:
        progress = Progress(f"tune {scheme}")
        progress.start(1)
        try:
            result = tune_scheme(make_world, task, box, scheme, step, args.z_theta, args.min_decay,
                                 args.max_overshoot, args.max_effort, progress, processes)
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
        write_tune_file(out, task, names, results, failures, step)
        wrote(out)
    if failures and results:
        print(f"hybrid-drake: {len(results)} of {len(names)} schemes certified and written to {out} "
              f"({', '.join(results)}); not certified: {', '.join(failures)}", file=sys.stderr)
    if not results:
        print(f"hybrid-drake: error: no scheme certified ({', '.join(failures)}); nothing written", file=sys.stderr)
        return EXIT_COMPUTATION_FAILED
    return 0
