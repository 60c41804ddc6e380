"""``hybrid-drake stability`` and ``hybrid-drake stability-map``: their
parsers, and the analyses said (a line per scheme, its regimes, a box's
corners, the gains) and written (JSON, the loci, the heat maps)."""

from __future__ import annotations

import sys

import numpy as np

from hybrid_drake.analysis.equilibrium import NoEquilibriumError
from hybrid_drake.analysis.eigenanalysis import damping_summary, deflation_summary
from hybrid_drake.application.formatting import format_percent, print_notes, write_json, wrote
from hybrid_drake.application.gains import resolve_gains
from hybrid_drake.application.inputs import InputError, MAX_SAMPLES, schemes, time_step, workers
from hybrid_drake.application.locus import JOINT_LIMIT_MARGIN_DEG, free_space_selection
from hybrid_drake.application.maps import map_contact_keywords, map_grids
from hybrid_drake.application.simulate import check_null_space_options
from hybrid_drake.application.stability import stability_corners, stability_summary
from hybrid_drake.application.world import (SURFACE_OPTIONS, check_placement, surface_header, with_sensor_faults,
                                            world_task)
from hybrid_drake.cli.parser import (EXIT_COMPUTATION_FAILED, add_box_arguments, add_gain_arguments,
                                     add_policy_arguments, add_robot_arguments, add_scheme_argument,
                                     add_surface_arguments, add_task_arguments, box_of, faults_of, gains_of, policy_of,
                                     robot_of, sensor_of, surface_of)
from hybrid_drake.models import robot_label
from hybrid_drake.outputs import Output, reserve
from hybrid_drake.progress import Progress


def add_stability(subparsers):
    p = subparsers.add_parser(
        "stability", help="closed-loop eigenvalues in contact along a task's path",
        description="Brings each scheme's closed loop in contact (arm, wall, sensor, force law) to equilibrium "
                    "at points along the task's path and reports its eigenvalues.")
    add_task_arguments(p, "write the eigenvalues as JSON (a list for several schemes)",
                        "write the in-contact root locus as an image (several schemes: PATH_<scheme>.EXT "
                        "per scheme)")
    p.add_argument("--samples", type=int, default=11, metavar="N",
                   help=f"equilibria along the task's path (wall-slide: 0.2 m; approach: its one contact point); "
                        f"at most {MAX_SAMPLES}")
    add_box_arguments(p)
    p.add_argument("--time-step", type=float, default=1e-3, metavar="H",
                   help="H > 0: the discrete loop exactly as simulate runs it (z-plane eigenvalues, stable iff "
                        "|z| < 1); 0: the continuous loop (hydroelastic --contact only)")
    p.set_defaults(run=run_stability)


def run_stability(args) -> int:
    from hybrid_drake.analysis.stability import contact_stability_regimes

    names = schemes(args.scheme)
    notes = check_null_space_options(names, args.z_theta)
    if args.samples < 1:
        raise InputError(f"--samples must be at least 1, got {args.samples}")
    if args.samples > MAX_SAMPLES:
        raise InputError(f"--samples must be at most {MAX_SAMPLES}, got {args.samples}")
    surface = surface_of(args)
    step, policy = time_step(args.time_step, allow_zero=True), policy_of(args)
    json_paths, plot_paths = reserve(Output("--json", args.json), Output("--plot", args.plot, names, image=True))
    faults = faults_of(args)
    if faults.noise_std or faults.dropouts:
        notes.append("hybrid-drake: note: --sensor-noise and --sensor-dropout are ignored by the analysis (at rest "
                     "noise has zero mean and a dropout is an event in time); --sensor-bias and --sensor-delay are "
                     "analysed")
        faults = faults.linear()

    def make_world(world: dict):        # the task in one world of the box ({}: the one the options give)
        return world_task(args.task, args.robot, {**surface, **robot_of(args), **sensor_of(args)}, world)

    task = make_world({})
    with_sensor_faults(task, faults, step)
    check_placement(task)
    box = box_of(args)
    for note in notes:
        print(note, file=sys.stderr)
    from hybrid_drake.gains import gains_summary, gains_to_json

    results, used, sources, gain_lines, failed = [], {}, {}, [], []
    for scheme in names:                # every scheme's gains (and refusals) before any analysis
        used[scheme], sources[scheme] = resolve_gains(gains_of(args), task, scheme, step)
    print(surface_header(task, step))
    for scheme in names:
        source = sources[scheme]
        progress = Progress(f"stability {scheme}", enabled=args.samples > 5)
        progress.start(args.samples)
        try:
            regimes = contact_stability_regimes(task, scheme, args.samples, used[scheme], progress=progress,
                                                time_step=step, policy=policy, z_theta=args.z_theta,
                                                constraint_frame=args.constraint_frame)
        except (NoEquilibriumError, RuntimeError) as error:   # this scheme's computation; the others go on
            print(f"{scheme}: failed: {' '.join(str(error).split())}")
            failed.append(scheme)
            continue
        results.append(regimes)
        result = regimes.sticking
        sticking_label = "sticking (at rest, regularized friction)" if regimes.sliding is not None else ""
        print(stability_summary(result, step, sticking_label))
        if regimes.sliding is not None:
            print(stability_summary(regimes.sliding, step, "sliding (friction as a force along the path: "
                                                           "the frictionless loop)"))
            print(f"{scheme}: verdict {regimes.verdict} (the worse of the two)")
        gain_lines.append(gains_summary(used[scheme], scheme, source))
        print_notes(damping_summary(result.analyses, result.damping_units), deflation_summary(result.analyses))
        if box is not None:
            regimes.corners = stability_corners(make_world, box, scheme, used[scheme], args.samples, step, policy,
                                                faults, args.z_theta, args.constraint_frame)
    for line in gain_lines:
        print(line)
    if json_paths and results:
        data = [{**r.to_json(), "gains": gains_to_json(used[r.sticking.scheme]), "sensor_faults": faults.to_json(),
                 **({"box": box.to_json(), "corners": r.corners} if box is not None else {})} for r in results]
        wrote(write_json(json_paths[0], data[0] if len(names) == 1 else data))
    if plot_paths:
        from hybrid_drake.plotting import plot_root_locus

        loop = f"discrete, h = {1e3 * step:g} ms" if step > 0 else "continuous"
        for result in [r.worst for r in results]:
            path = plot_paths[names.index(result.scheme)]
            wrote(plot_root_locus(result, 1e3 * result.path_positions, path,
                                  f"{result.scheme}: in contact, {args.task}, f_d = {task.force:g} N, "
                                  f"μ = {task.scenario.friction():g} ({loop})",
                                  parameter_name="position along the path (mm)"))
    if failed:
        print(f"hybrid-drake: error: {len(failed)} of {len(names)} schemes failed ({', '.join(failed)}); the "
              "others' results are above", file=sys.stderr)
        return EXIT_COMPUTATION_FAILED
    return 0


def add_stability_map(subparsers):
    from hybrid_drake.studies.maps import MAX_GRID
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
    add_robot_arguments(p, "the end-effector frame (with --task: the frame the spherical tool is welded to); "
                           "required with a robot file (default: the named robot's own)")
    add_scheme_argument(p, "all", " (several: one heat map each, --json a list)")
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
    add_gain_arguments(p, "in free space Case 2's for two-link and the tasks' gains otherwise; with --task as "
                           "stability's: the task's gains for two-link and three-link, gains tuned for the arm, "
                           "cached, for the Panda and a robot file.  In free space only the position law's gains are "
                           "used: no wall, no force to feed back")
    p.add_argument("--time-step", type=float, default=None, metavar="H",
                   help="0: the continuous loop (largest Re λ; free-space default); H > 0: the discrete loop "
                        "(largest |z|; default 0.001 in contact)")
    p.add_argument("--task", default=None, help=f"in contact with this task's wall: {', '.join(TASKS)}")
    add_surface_arguments(p, when="with --task: ")
    add_policy_arguments(p)
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="processes for the grid's rows (0: all cores for grids of 21 or more, else 1)")
    p.add_argument("--json", metavar="PATH", help="write the maps as JSON")
    p.add_argument("--plot", metavar="PATH", help="write the heat maps as an image")
    p.set_defaults(run=run_stability_map)


def run_stability_map(args) -> int:
    from hybrid_drake.studies.maps import default_workers, free_space_gains, stability_map
    from hybrid_drake.models import get_robot
    from hybrid_drake.gains import gains_summary

    names = schemes(args.scheme)
    robot = get_robot(args.robot, args.end_effector, args.package_path, args.lock)
    joint_names, joints, at, grids = map_grids(robot, args.joints, args.sweep_range, args.grid, args.at)
    contact = map_contact_keywords(args.task, args.selection, {name: getattr(args, name) for name in SURFACE_OPTIONS})
    selection = None if contact else free_space_selection(args.selection or None, robot)
    default_step = 1e-3 if contact else 0.0
    step = time_step(default_step if args.time_step is None else args.time_step, allow_zero=True)
    policy = policy_of(args)
    if args.workers < 0:
        raise InputError(f"--workers must be >= 0, got {args.workers}")
    processes = workers(args.workers) if args.workers else (default_workers() if args.grid >= 21 else 1)
    json_paths, plot_paths = reserve(Output("--json", args.json), Output("--plot", args.plot, image=True))
    nominal = None
    if contact:
        from hybrid_drake.tasks.contact_tasks import make_task

        keywords = {key: value for key, value in contact.items() if key != "task"}
        nominal = make_task(contact["task"], robot, **keywords)
    gains, gain_lines = {}, []
    for scheme in names:                # every scheme's gains (and refusals) before any map
        gains[scheme], source = resolve_gains(gains_of(args), nominal, scheme, step, robot)
        if not contact:
            gains[scheme], source = free_space_gains(gains[scheme]), source + "; free space: the position law's"
        gain_lines.append(gains_summary(gains[scheme], scheme, source))
    if contact:
        print(surface_header(nominal, step))
    maps = []
    for scheme in names:
        progress = Progress(f"stability-map {scheme}", enabled=args.grid ** 2 > 200)
        progress.start(args.grid ** 2)
        result = stability_map(scheme, joints, grids[0], grids[1], np.radians(at), robot=robot,
                               selection=selection, gains=gains[scheme], time_step=step, policy=policy,
                               progress=progress, workers=processes, **contact)
        maps.append(result)
        worst = float(np.nanmax(result.values)) if np.isfinite(result.values).any() else float("nan")
        missing = f"; no equilibrium at {result.no_equilibrium}" if contact else ""
        failed = f"; error at {result.errors}" if result.errors else ""
        marginal = (f", marginal at {format_percent(result.marginal_fraction)} (on the boundary to round-off)"
                    if result.marginal else "")
        print(f"{scheme}: {args.grid}x{args.grid} configurations of {joint_names[joints[0]]}, "
              f"{joint_names[joints[1]]}{missing}{failed}; stable at {format_percent(result.stable_fraction)}"
              f"{marginal}; largest " + (f"|z| {worst:.6f}" if step > 0 else f"Re λ {worst:+.4g}"))
        print_notes(result.damping_note())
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
