"""The corpus of public arms (tests/data/corpus.json) through the CLI, as a
user runs it: per arm x task x scheme, `hybrid-drake simulate ... --json`
with the default gains (tuned for the arm and cached, as simulate does), then
`hybrid-drake stability ... --json` for the certificate, optionally
`hybrid-drake tune` first (--tune).  Each command runs in a process of its
own, one at a time; a refusal or failure is a row with its error line.
Writes a Markdown table (force error, tracking RMS, contact lost, largest
|z|, peak limit use, wall time); progress goes to stderr.

    python benchmarks/corpus.py --arm sawyer --arm z1 --tasks table-circle --schemes stable
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from real_arms import DATA, corpus_arms, peak_limit_ratio

REPOSITORY = Path(__file__).resolve().parent.parent
TASKS = ("table-circle", "wall-slide")
SCHEMES = ("stable", "generalized", "operational-space")


def hybrid_drake(argv: list[str], timeout: float) -> tuple[int, str, float]:
    """Run ``hybrid-drake ARGV`` in its own process (this checkout's package
    first on the path): exit status, stderr and wall time (its CPU time in
    ``LAST_CPU_SECONDS``)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPOSITORY), os.environ.get("PYTHONPATH")) if p)}
    start, cpu = time.perf_counter(), _children_cpu()
    try:
        done = subprocess.run([sys.executable, "-m", "hybrid_drake.cli", *argv], env=env, text=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=timeout)
        code, err = done.returncode, done.stderr
    except subprocess.TimeoutExpired as expired:
        code, err = -1, f"{expired.stderr or ''}\ntimed out after {timeout:g} s"
    LAST_CPU_SECONDS[0] = _children_cpu() - cpu
    return code, err, time.perf_counter() - start


LAST_CPU_SECONDS = [0.0]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def tune_one(arm: dict, task: str, scheme: str, folder: Path, args) -> dict:
    """``hybrid-drake tune`` alone (its default, full search) on a fresh
    gains cache: wall and CPU seconds, the certificate's largest |z| and
    verdict, or the refusal's line."""
    robot = ["--robot", str(DATA / arm["file"]), "--end-effector", arm["end_effector"], "--task", task, "--scheme", scheme]
    out = folder / f"{arm['name']}_{task}_{scheme}_gains.json"
    code, err, seconds = hybrid_drake(["tune", *robot, "--out", str(out)], args.timeout)
    row = {"arm": arm["name"], "maker": arm["maker"], "task": task, "scheme": scheme, "wall_s": seconds,
           "cpu_s": LAST_CPU_SECONDS[0]}
    if code != 0 or not out.is_file():
        row["error"] = error_line(err)
        return row
    data = json.loads(out.read_text())
    entry = data.get(scheme, data) if isinstance(data, dict) else data
    certificate = entry.get("certificate") or {}
    row.update(max_abs_z=largest_abs_z(certificate), verdict=certificate.get("verdict"))
    return row


def tune_markdown(rows: list[dict]) -> str:
    lines = ["| arm | maker | task | scheme | tune CPU s | tune wall s | largest \\|z\\| | note |",
             "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        z = "–" if row.get("max_abs_z") is None else f"{row['max_abs_z']:.6f}"
        note = (row.get("error") or row.get("verdict") or "").replace("|", "/")
        lines.append(f"| {row['arm']} | {row['maker']} | {row['task']} | {row['scheme']} | {row['cpu_s']:.1f} "
                     f"| {row['wall_s']:.1f} | {z} | {note} |")
    return "\n".join(lines) + "\n"


def error_line(stderr: str) -> str:
    """The line a failed command says why in (its last non-warning line)."""
    lines = [line for line in stderr.splitlines() if line.strip() and not line.startswith(("hybrid-drake: drake:", "WARNING:"))
             and "%" not in line]                     # not Drake's parser warnings nor progress lines
    errors = [line for line in lines if "error" in line.lower() or "timed out" in line]
    return (errors or lines or ["(no message)"])[-1].strip()


def largest_abs_z(certificate: dict) -> float | None:
    """The largest |z| of a stability JSON's certificate (lists, per
    regime) or a gains file's (a number)."""
    def listed(value):
        return [] if value is None else list(value) if isinstance(value, (list, tuple)) else [value]
    values = listed(certificate.get("max_abs_z")) + listed((certificate.get("sliding") or {}).get("max_abs_z"))
    values = [v for v in values if v is not None]
    return max(values) if values else None


def run_one(arm: dict, task: str, scheme: str, folder: Path, args) -> dict:
    robot = ["--robot", str(DATA / arm["file"]), "--end-effector", arm["end_effector"], "--task", task, "--scheme", scheme]
    row = {"arm": arm["name"], "maker": arm["maker"], "task": task, "scheme": scheme, "wall_s": 0.0}
    stem = folder / f"{arm['name']}_{task}_{scheme}"
    gains = []
    if args.tune:
        code, err, seconds = hybrid_drake(["tune", *robot, "--out", f"{stem}_gains.json"], args.timeout)
        row["wall_s"] += seconds
        if code == 0:
            gains = ["--gains", f"{stem}_gains.json"]
        else:
            row["tune_error"] = error_line(err)
    duration = ["--duration", str(args.duration)] if args.duration else []
    code, err, seconds = hybrid_drake(["simulate", *robot, *gains, *duration, "--json", f"{stem}_simulate.json"],
                                      args.timeout)
    row["wall_s"] += seconds
    if Path(f"{stem}_simulate.json").is_file():
        run = json.loads(Path(f"{stem}_simulate.json").read_text())
        run = run[0] if isinstance(run, list) else run
        row.update(diverged=run["diverged"], divergence=run.get("divergence_reason"), touched=run.get("touched"),
                   contact_lost=run["contact_lost"], force_error=run["force_error_steady_rel"],
                   tracking_rms_mm=None if run["tracking_rms_m"] is None else 1e3 * run["tracking_rms_m"],
                   peak_limit_ratio=peak_limit_ratio(run["peak_effort_ratio"], run.get("peak_velocity_ratio", ())))
    if code != 0:
        row["error"] = error_line(err)
        return row
    code, err, seconds = hybrid_drake(["stability", *robot, *gains, "--json", f"{stem}_stability.json"], args.timeout)
    row["wall_s"] += seconds
    if Path(f"{stem}_stability.json").is_file():
        certificate = json.loads(Path(f"{stem}_stability.json").read_text())
        certificate = certificate[0] if isinstance(certificate, list) else certificate
        row.update(max_abs_z=largest_abs_z(certificate), verdict=certificate.get("verdict"))
    if code != 0:
        row["stability_error"] = error_line(err)
    return row


def markdown(rows: list[dict]) -> str:
    def number(value, scale=1.0, digits=3):
        return "–" if value is None else f"{scale * value:.{digits}f}"
    lines = ["| arm | maker | task | scheme | force error % | tracking RMS mm | contact lost (s) | largest \\|z\\| "
             "| peak limit % | wall s | note |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        note = row.get("error") or row.get("stability_error") or row.get("tune_error") or ""
        if not note and row.get("diverged"):
            note = f"diverged: {row.get('divergence') or ''}"[:160]
        elif not note and row.get("verdict"):
            note = row["verdict"]
        lost = row.get("contact_lost")
        lost = "not touched" if row.get("touched") is False else "no" if lost is None and "touched" in row \
            else number(lost, digits=2)
        lines.append(f"| {row['arm']} | {row['maker']} | {row['task']} | {row['scheme']} "
                     f"| {number(row.get('force_error'), 100)} | {number(row.get('tracking_rms_mm'))} "
                     f"| {lost} "
                     f"| {number(row.get('max_abs_z'), digits=6)} | {number(row.get('peak_limit_ratio'), 100, 0)} "
                     f"| {row['wall_s']:.0f} | {note.replace('|', '/')} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    arms = corpus_arms()
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--arm", action="append", choices=[arm["name"] for arm in arms], metavar="NAME",
                        help=f"a corpus arm (repeatable; default: all {len(arms)} of tests/data/corpus.json: "
                        f"{', '.join(arm['name'] for arm in arms)})")
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma list (default: %(default)s)")
    parser.add_argument("--schemes", default=",".join(SCHEMES), help="comma list (default: %(default)s)")
    parser.add_argument("--tune", action="store_true", help="run `hybrid-drake tune` first and simulate with its "
                        "gains (default: simulate's own default gains)")
    parser.add_argument("--tune-only", action="store_true", help="time `hybrid-drake tune` alone (CPU and wall "
                        "seconds, each on a fresh gains cache) instead of simulate and stability")
    parser.add_argument("--duration", type=float, default=None, help="seconds of each task to simulate "
                        "(default: the whole task)")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per command (default: %(default)s)")
    parser.add_argument("--out", default="corpus.md", help="the Markdown table (default: %(default)s)")
    parser.add_argument("--json", default=None, help="also write the rows as JSON (default: none)")
    parser.add_argument("--keep", default=None, help="folder for each command's JSON (default: a temporary one)")
    args = parser.parse_args(argv)
    chosen = [arm for arm in arms if not args.arm or arm["name"] in args.arm]
    runs = [(arm, task, scheme) for arm in chosen for task in args.tasks.split(",") for scheme in args.schemes.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(args.keep or scratch)
        folder.mkdir(parents=True, exist_ok=True)
        for count, (arm, task, scheme) in enumerate(runs, 1):
            print(f"[{count}/{len(runs)}] {arm['name']} {task} {scheme} ...", file=sys.stderr, flush=True)
            row = (tune_one if args.tune_only else run_one)(arm, task, scheme, folder, args)
            rows.append(row)
            print(f"[{count}/{len(runs)}] {arm['name']} {task} {scheme}: {row['wall_s']:.0f} s  "
                  f"{row.get('error') or row.get('verdict') or ('diverged' if row.get('diverged') else 'done')}",
                  file=sys.stderr, flush=True)
            Path(args.out).write_text((tune_markdown if args.tune_only else markdown)(rows))          # as it goes: an interrupted run keeps what finished
            if args.json:
                Path(args.json).write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
