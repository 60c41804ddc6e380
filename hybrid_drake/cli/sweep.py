"""``hybrid-drake sweep``: its parser, and the sweep's runs said (the
success rate of each scheme, the gains) and written (records, summary,
plots); the runs are ``hybrid_drake.studies.sweeps``'s."""

from __future__ import annotations

import sys

from hybrid_drake.application.formatting import format_percent, write_json, wrote
from hybrid_drake.application.gains import resolve_gains
from hybrid_drake.application.inputs import schemes, workers
from hybrid_drake.application.sweep import SWEEP_TIME_STEP, check_sweep_size, dask_client, sweep_ranges
from hybrid_drake.application.world import check_placement, payload, sensor_kind, with_sensor_faults
from hybrid_drake.cli.parser import (EXIT_COMPUTATION_FAILED, TableEpilogFormatter, add_gain_arguments,
                                     add_payload_argument, add_robot_arguments, add_scheme_argument,
                                     add_sensor_argument, faults_of, gains_of, sensor_of)
from hybrid_drake.models import robot_label
from hybrid_drake.outputs import Output, reserve
from hybrid_drake.progress import Progress
from hybrid_drake.text import counted


def add_sweep(subparsers):
    from hybrid_drake.tasks.contact_tasks import TASKS
    from hybrid_drake.studies.run_description import PARAMETERS

    width = max(len(name) for name in PARAMETERS)
    p = subparsers.add_parser(
        "sweep", help="simulate a task over a grid or Monte-Carlo draws of its parameters",
        formatter_class=TableEpilogFormatter,
        description="Simulates every combination of the --vary ranges (or --samples seeded random draws within "
                    "them) for each scheme, streams each run's figures of merit to OUT/records.jsonl as it "
                    "completes, and writes a success-rate summary and plot (a run succeeds when it ran and "
                    "found no problem: simulate's problems).",
        epilog="parameters --vary takes (a joint's gain replaces that joint's base gain — --gains, --kp/--kv or "
               "the default —, then the scales multiply; the rest keep the task's defaults):\n"
               + "\n".join(f"  {name:<{width}}  {parameter.description}" for name, parameter in PARAMETERS.items()))
    add_robot_arguments(p)
    p.add_argument("--task", default="wall-slide", help=f"one of {', '.join(TASKS)}")
    add_scheme_argument(p, "all")
    add_gain_arguments(p, "as simulate's, for the task with its default parameters at 1 ms, chosen once and "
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
    add_sensor_argument(p, seed=False)
    add_payload_argument(p, "every run's: ")
    p.add_argument("--out", default="sweep-output", metavar="DIR",
                   help="records.jsonl, summary.json, success.png and (two or more --vary) pairs.png go here")
    p.set_defaults(run=run_sweep_command)


def run_sweep_command(args) -> int:
    from hybrid_drake.models import get_robot
    from hybrid_drake.tasks.contact_tasks import make_task
    from hybrid_drake.studies.sweeps import check_records, read_records, run_sweep, summarize, sweep_points
    from hybrid_drake.gains import gains_summary, gains_to_json

    names = schemes(args.scheme)
    robot = get_robot(args.robot, args.end_effector, args.package_path, args.lock)
    ranges = sweep_ranges(args.vary, args.task, robot, args.samples)
    processes = workers(args.workers) if args.scheduler is None else 1
    check_sweep_size(ranges, len(names), args.samples, args.duration, args.task)
    # The folder held (its lock) before anything else: a second sweep into it is refused, this one's records
    # are read and written by it alone.
    out, = reserve(Output("--out", args.out, names=("records.jsonl", "summary.json", "success.png", "pairs.png")))
    # The base gains, once per scheme here (a robot file's tuned here, never in the workers): the task with its
    # default parameters and the sweep's 1 ms step.
    sensor, faults, load = sensor_kind(args.sensor), faults_of(args), payload(args.payload)
    nominal = make_task(args.task, robot, duration=args.duration, payload=load, **sensor_of(args))
    with_sensor_faults(nominal, faults, SWEEP_TIME_STEP)
    check_placement(nominal)
    gains, sources = {}, {}
    for scheme in names:
        gains[scheme], sources[scheme] = resolve_gains(gains_of(args), nominal, scheme, SWEEP_TIME_STEP)
    points = sweep_points(args.task, robot, names, ranges, args.samples, args.seed, args.duration, gains,
                          args.engine, sensor, faults=faults if faults.present else None, payload=load)
    check_records(points, out / "records.jsonl", resume=args.resume, overwrite=args.overwrite)
    client = dask_client(args.scheduler) if args.scheduler else None
    progress = Progress(f"sweep {args.task}")
    progress.start(len(points))
    try:
        run = run_sweep(points, out / "records.jsonl", resume=args.resume, overwrite=args.overwrite,
                        workers=processes, executor=client.get_executor() if client is not None else None,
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
    for scheme in names:
        print(gains_summary(gains[scheme], scheme, sources[scheme]))
    wrote(out / "records.jsonl")
    wrote(write_json(out / "summary.json", {"robot": robot.name, "task": args.task,
                                            "ranges": [vars(r) for r in ranges], "samples": args.samples,
                                            "seed": args.seed, "sensor_faults": faults.to_json(), "schemes": summary,
                                            "gains": {scheme: gains_to_json(gains[scheme]) for scheme in names},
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
