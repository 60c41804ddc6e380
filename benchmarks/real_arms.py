"""Every real arm in tests/data: tune, then simulate, per task and scheme.

Prints one line per arm x task x scheme: the tuning time, the certificate
(largest |z| along the path, undriven roots named), and the simulated
figures of merit (force from Drake's contact results).  The README's
per-arm table comes from this script.

    python benchmarks/real_arms.py [--tasks table-circle,wall-slide] [--schemes stable,generalized,operational-space]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from hybrid_drake.runs import capped_workers
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task
from hybrid_drake.studies.tuning import tune

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"


def corpus_arms() -> list[dict]:
    """tests/data/corpus.json's arms: name, file (under tests/data), end_effector, maker, chain_joints, off_chain."""
    return json.loads((DATA / "corpus.json").read_text())["arms"]


# The arms this script runs: the first five of the corpus (their chains have
# no movable joints off them) and the built-in Panda.
_CORPUS = {arm["name"]: arm for arm in corpus_arms()}
ARMS = {name: (DATA / _CORPUS[name]["file"], _CORPUS[name]["end_effector"])
        for name in ("iiwa14", "ur3e", "jaco", "iiwa7", "jaco6")}
ARMS["panda"] = ("panda", None)


def peak_limit_ratio(effort_ratios, velocity_ratios=()) -> float:
    """The largest fraction of a joint's effort or velocity limit a run used."""
    return float(max(np.max(np.asarray(effort_ratios, dtype=float), initial=0.0),
                     np.max(np.asarray(velocity_ratios, dtype=float), initial=0.0)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--arms", default=",".join(ARMS))
    parser.add_argument("--tasks", default="table-circle,wall-slide")
    parser.add_argument("--schemes", default="stable,generalized,operational-space")
    parser.add_argument("--json", default=None, help="write the rows as JSON")
    parser.add_argument("--workers", type=int, default=0, help="tune's screening processes (0: all cores, as the CLI)")
    args = parser.parse_args()
    rows = []
    for arm in args.arms.split(","):
        model, frame = ARMS[arm]
        for task_name in args.tasks.split(","):
            try:
                task = make_task(task_name, robot=str(model), end_effector=frame)
            except ValueError as error:
                print(f"{arm:7} {task_name:13} task refused: {error}")
                continue
            for scheme in args.schemes.split(","):
                start = time.perf_counter()
                try:
                    result = tune(task, scheme, workers=capped_workers(args.workers)[0])
                except ValueError as error:
                    print(f"{arm:7} {task_name:13} {scheme:17} not certified: {error}")
                    rows.append({"arm": arm, "task": task_name, "scheme": scheme, "error": str(error)})
                    continue
                seconds = time.perf_counter() - start
                run = run_task(build_task_simulation(task, scheme, result.gains))
                c = result.certificate
                limit = peak_limit_ratio(run.peak_effort_ratio, getattr(run, "peak_velocity_ratio", ()))
                row = {"arm": arm, "task": task_name, "scheme": scheme, "tune_s": seconds, "max_abs_z": c.max_abs_z,
                       "undriven": c.undriven_roots, "diverged": run.diverged, "contact_lost": run.contact_lost,
                       "force_error": run.force_error_steady_rel, "tracking_rms_mm": 1e3 * run.tracking_rms_m,
                       "overshoot": run.force_overshoot_rel, "peak_limit_ratio": float(limit)}
                rows.append(row)
                print(f"{arm:7} {task_name:13} {scheme:17} tune {seconds:5.1f} s  |z| {c.max_abs_z:.6f}"
                      f"{' +self-motion' if c.undriven_roots else '':13}  force err {100 * run.force_error_steady_rel:6.3f}%"
                      f"  track {1e3 * run.tracking_rms_m:6.3f} mm  overshoot {100 * run.force_overshoot_rel:5.1f}%"
                      f"  lost {run.contact_lost}  limits {100 * limit:4.0f}%", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
