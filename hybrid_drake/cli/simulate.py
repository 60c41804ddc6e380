"""``hybrid-drake simulate``: its parser, and the runs said (the wall,
the table of figures of merit, the gains) and written (JSON with the
run's config, the plot, the recordings); ``--config`` replays a run."""

from __future__ import annotations

import dataclasses
import sys

from hybrid_drake.application.formatting import write_json, wrote
from hybrid_drake.application.inputs import MAX_DURATION, MAX_STEPS, duration, schemes, time_step
from hybrid_drake.application.simulate import (check_null_space_options, load_config, run_config, simulate_gains,
                                               simulate_schemes)
from hybrid_drake.application.tables import task_table
from hybrid_drake.application.world import check_placement, surface_header, with_sensor_faults
from hybrid_drake.cli.parser import (add_task_arguments, faults_of, gains_of, policy_of, robot_of, sensor_of,
                                     surface_of)
from hybrid_drake.outputs import Output, reserve

SENSING_ROUTES = {"auto": None, "tick": True, "systems": False}
"""``--sensing``: the scenario's ``sensing_in_tick``."""
SIMULATE_DEFAULTS: dict = {}        # simulate's options at their defaults (make_parser fills it): what --config refuses


def add_simulate(subparsers):
    from hybrid_drake.tasks.contact_tasks import NOMINAL_DURATION, Z_TAU_SOURCES

    p = subparsers.add_parser(
        "simulate", help="simulate a contact task (discrete plant and controller)",
        description="Runs a contact task for each scheme and prints its figures of merit: divergence, when "
                    "contact was lost, the steady force error, the tracking error, the force overshoot and the "
                    "peak joint torque.")
    add_task_arguments(p, "write the figures of merit and time series as JSON (a list for several schemes)",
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
                   help="the true force's route: auto (from the logged joint contact torques after the run: at the "
                        "tool frame where its spatial Jacobian has rank 6, else at Drake's contact point under "
                        "point contact with one surface, else Drake's contact results) or contact-results (read "
                        "every step: the validation path); the JSON's truth names it")
    p.add_argument("--sensing", default="auto", choices=SENSING_ROUTES,
                   help="where the fused engine senses the force: auto (inside its one call per tick where the "
                        "kernel models the sensor and it pays: joint torques, and the wrist of an arm with six task "
                        "rows with numba), tick (there also without numba) or systems (the sensor's Drake systems, "
                        "as the blocks engine); the same readings; the JSON's sensing names the route and why")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="replay the run a simulate JSON describes (its config: every option that decides the run "
                        "and the gains each scheme ran with); only --json, --plot and --html may be given beside "
                        "it")
    p.set_defaults(run=run_simulate)
    SIMULATE_DEFAULTS.update({action.dest: action.default for action in p._actions if action.dest != "help"})


def run_simulate(args) -> int:
    from hybrid_drake.tasks.contact_tasks import make_task

    replay = None
    if args.config:
        replay = load_config(args.config, vars(args), SIMULATE_DEFAULTS)
        for name, value in replay["arguments"].items():
            setattr(args, name, value)
    requested = schemes(args.scheme)
    notes = check_null_space_options(requested, args.z_theta, args.z_tau)
    step = time_step(args.time_step, allow_zero=False)
    seconds = duration(args.duration, args.task, step)
    policy = policy_of(args)
    json_paths, plot_paths, html_paths = reserve(Output("--json", args.json), Output("--plot", args.plot, image=True),
                                                 Output("--html", args.html, requested))
    faults = faults_of(args)
    task = make_task(args.task, args.robot, duration=None if args.duration is None else seconds,
                     **surface_of(args), **robot_of(args), **sensor_of(args))
    with_sensor_faults(task, faults, step)
    task.scenario.sensing_in_tick = SENSING_ROUTES[args.sensing]
    check_placement(task)
    for note in notes:
        print(note, file=sys.stderr)
    from hybrid_drake.gains import gains_to_json

    options = gains_of(args)
    if replay is not None:
        options = dataclasses.replace(options, replay=replay["gains"], replay_path=args.config)
    gains, gain_lines = simulate_gains(options, task, requested, step, policy)
    names = [scheme for scheme in requested if scheme in gains]
    html_paths = [path for scheme, path in zip(requested, html_paths) if scheme in gains]

    def report(results, plot: bool = True) -> None:
        print(f"{surface_header(task, step)}, {task.duration:g} s")
        finished = {r.scheme for r in results}
        for line in task_table(results) + [gain_lines[scheme] for scheme in names if scheme in finished]:
            print(line)
        if json_paths:
            config = run_config(vars(args), {scheme: gains_to_json(g) for scheme, g in gains.items()})
            data = [{**r.to_json(), "gains": gains_to_json(gains[r.scheme]),
                     "sensor_faults": {**faults.to_json(), "seed": args.seed}, "config": config} for r in results]
            wrote(write_json(json_paths[0], data[0] if len(requested) == 1 else data))
        if plot_paths and plot:
            from hybrid_drake.plotting import plot_task_results

            wrote(plot_task_results(results, plot_paths[0], f"{args.task}: f_d = {task.force:g} N"))

    results = []
    try:
        simulate_schemes(task, names, step, policy, html_paths, args.z_theta, args.constraint_frame, args.z_tau,
                         gains, results=results, engine=args.engine, truth=args.truth)
    except KeyboardInterrupt:           # the schemes finished are shown and written (not the plot: be quick)
        if results:
            print(file=sys.stderr)
            report(results, plot=False)
        print(f"hybrid-drake: stopped after {len(results)} of {len(names)} schemes"
              + (f" ({', '.join(r.scheme for r in results)} finished)" if results else ""), file=sys.stderr)
        raise
    report(results)
    return 0
