"""How long ``cvcts-eval report`` takes against the number of records (issue 22).

Builds synthetic record files from the 300 committed real records
(``reports/h100_2026-12-13_5b674f4``, ``reports/llvmpipe`` and ``reports/accuracy`` as they were:
21 sweep folders, three scenes in 16 scene
contents, two renderers, two methods, 13 grids), replicated as a week of sweeps would have them:
copy ``k`` of a record gets its own ``record_id``, its own value of one setting of its method's
own section (``cvcts.step_factor`` or ``csm.split_lambda``, added to its ``point`` as a sweep
writes it), scores and times perturbed (so the Pareto fronts and the findings change with the
copies), and lands in a sweep folder of its own (10 copies a folder). Only the committed records
keep an ``images_dir``. Then it times ``python -m cvcts_eval report FOLDERS... --out OUT`` in a
fresh interpreter and writes the seconds into ``timings.csv`` beside this file: one row per label
and size, the fastest of ``--repeat`` runs (the machine may be shared: the labels take turns at
each size, and each run's 1-minute load average is written beside it). A rerun replaces the rows
of the labels it times.

Benchmarks are not tests: run it by hand, on 2 cores as the README says::

    taskset -c 0,1 .venv/bin/python reports/report_scale/bench.py \\
        --code before=/tmp/head --code after=.

``--code LABEL=DIR`` times the ``cvcts_eval`` package of the tree DIR (for the code before a
change: ``git archive HEAD cvcts_eval reference | tar -x -C /tmp/head``). A run over
``--timeout`` seconds is written as ``timeout``, and that label's larger sizes are skipped.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cvcts_eval.records import cpu_name

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
#: The record sets it was measured on (the H100 run of 2026-12-13, moved from reports/h100 when
#: the run of 2026-12-22 took that folder; reports/accuracy has grown since).
SOURCES = ("reports/h100_2026-12-13_5b674f4/sweeps", "reports/llvmpipe/sweeps",
           "reports/accuracy/sweeps")
SIZES = (500, 1000, 2000, 5000, 20000)
#: The setting of each method's own section that a copy changes (in no committed point).
KNOBS = {"cvcts": "cvcts.step_factor", "csm": "csm.split_lambda"}
COPIES_PER_FOLDER = 10
COLUMNS = ("label", "records", "files", "seconds", "status", "runs", "load_before", "nproc",
           "affinity", "cpu", "git_revision", "python", "utc_time")


def base_records(root: Path = ROOT) -> list[tuple[str, dict]]:
    """(sweep folder name, record) of every committed record, in file order."""
    out = []
    for source in SOURCES:
        for path in sorted((root / source).glob("*/records.jsonl")):
            prefix = source.split("/")[1]
            for line in path.read_text(encoding="utf-8").splitlines():
                if line.strip():
                    out.append((f"{prefix}-{path.parent.name}", json.loads(line)))
    return out


def _vary(row: dict, k: int, rng: random.Random) -> dict:
    row = dict(row)
    row["record_id"] = hashlib.sha256(f"{row['record_id']}/{k}".encode()).hexdigest()[:20]
    row["images_dir"] = ""
    knob = KNOBS.get(str(row.get("method")))
    if knob is not None and isinstance(row.get(knob), (int, float)):
        value = round(float(row[knob]) * (1.0 + 0.013 * k), 6)
        row[knob] = value
        point = str(row.get("point") or "")
        row["point"] = (point + " " if point else "") + f"{knob}={value!r}"
    for key, value in list(row.items()):
        if isinstance(value, bool) or not isinstance(value, float):
            continue
        if key == "metric.iou":
            row[key] = min(1.0, value * rng.uniform(0.97, 1.015))
        elif key.startswith("metric.") and ("mismatch" in key or "false_" in key):
            row[key] = value * rng.uniform(0.9, 1.15)
        elif key.endswith(("_ms_mean", "_ms_median", "_ms_p95")):
            row[key] = value * rng.uniform(0.9, 1.2)
    return row


def synthetic_records(n: int, seed: int = 22) -> list[tuple[str, dict]]:
    """``n`` records as (sweep folder name, record): the committed ones first, then copies."""
    bases = base_records()
    rng = random.Random(seed)
    out = []
    for i in range(n):
        folder, row = bases[i % len(bases)]
        k = i // len(bases)
        if k == 0:
            out.append((folder, row))
        else:
            out.append((f"{folder}-day{k // COPIES_PER_FOLDER}", _vary(row, k, rng)))
    return out


def write_sweeps(records: list[tuple[str, dict]], base: Path) -> list[Path]:
    """One folder per sweep name holding its records.jsonl; the folders, in order."""
    files: dict[str, list[str]] = {}
    for folder, row in records:
        files.setdefault(folder, []).append(json.dumps(row))
    out = []
    for folder, lines in files.items():
        path = base / folder
        path.mkdir(parents=True)
        (path / "records.jsonl").write_text("\n".join(lines) + "\n", encoding="utf-8")
        out.append(path)
    return out


def _git_revision(tree: Path) -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                             capture_output=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "cvcts_eval"], cwd=ROOT,
                               text=True, capture_output=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if tree.resolve() != ROOT:
        return f"the tree {tree} (HEAD of this checkout: {rev})"
    return rev + ("-dirty (working tree)" if dirty else "")


def time_report(folders: list[Path], out: Path, tree: Path, timeout: float) -> float | None:
    env = dict(os.environ, PYTHONPATH=str(tree))
    start = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, "-m", "cvcts_eval", "report", *map(str, folders),
                               "--out", str(out)], cwd=tree, env=env, capture_output=True,
                              text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"report failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
    return seconds


def _code(text: str) -> tuple[str, Path]:
    label, sep, folder = text.partition("=")
    if not sep or not label or not folder:
        raise argparse.ArgumentTypeError(f"expected LABEL=DIR, got {text!r}")
    return label, Path(folder).resolve()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--code", type=_code, action="append", metavar="LABEL=DIR",
                   help="time the cvcts_eval of tree DIR under LABEL (repeatable; the labels "
                        "take turns at each size; default: after=this checkout)")
    p.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    p.add_argument("--repeat", type=int, default=2,
                   help="runs per label and size, the fastest kept (default 2; a run over "
                        "--single seconds is not repeated)")
    p.add_argument("--single", type=float, default=90.0)
    p.add_argument("--timeout", type=float, default=600.0, help="seconds a run may take")
    p.add_argument("--csv", type=Path, default=HERE / "timings.csv")
    p.add_argument("--keep", type=Path, default=None, help="keep the records and reports here")
    args = p.parse_args(argv)
    codes = dict(args.code or [("after", ROOT)])
    common = {"nproc": os.cpu_count(), "affinity": len(os.sched_getaffinity(0)), "cpu": cpu_name(),
              "python": sys.version.split()[0]}
    rows = []
    stopped: set[str] = set()
    work = Path(tempfile.mkdtemp(prefix="report_scale-"))
    try:
        for n in sorted(args.sizes):
            base = (args.keep or work) / f"n{n}"
            if base.exists():
                shutil.rmtree(base)
            folders = write_sweeps(synthetic_records(n), base / "sweeps")
            runs: dict[str, list[float | None]] = {label: [] for label in codes}
            loads: dict[str, list[float]] = {label: [] for label in codes}
            for _ in range(args.repeat):
                for label, tree in codes.items():
                    done = runs[label]
                    if label in stopped or (done and (done[-1] is None
                                                      or done[-1] > args.single)):
                        continue
                    loads[label].append(os.getloadavg()[0])
                    seconds = time_report(folders, base / f"report_{label}", tree,
                                          args.timeout)
                    done.append(seconds)
                    print(f"{label}: {n} records in {len(folders)} files: "
                          + (f"{seconds:.1f} s" if seconds is not None else "timeout"),
                          flush=True)
            for label, tree in codes.items():
                if not runs[label]:
                    continue
                timed = [s for s in runs[label] if s is not None]
                status = "ok" if timed else f"timeout (over {args.timeout:g} s)"
                rows.append(common | {
                    "label": label, "records": n, "files": len(folders), "status": status,
                    "seconds": f"{min(timed):.1f}" if timed else "",
                    "runs": " ".join("timeout" if s is None else f"{s:.1f}"
                                     for s in runs[label]),
                    "load_before": " ".join(f"{v:.2f}" for v in loads[label]),
                    "git_revision": _git_revision(tree),
                    "utc_time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
                if not timed:
                    stopped.add(label)   # a larger size would only take longer
            if args.keep is None:
                shutil.rmtree(base, ignore_errors=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    kept = []
    if args.csv.is_file():
        with open(args.csv, newline="") as fh:
            kept = [r for r in csv.DictReader(fh) if r.get("label") not in codes]
    with open(args.csv, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for r in sorted(kept + rows, key=lambda r: (r["label"] != "before", r["label"],
                                                    int(r["records"]))):
            writer.writerow(r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
