"""How a sweep scales over GPUs (issue 11): ``cvcts-eval scaling FOLDER... --out DIR``.

Each FOLDER is one sweep's output (``sweep --executor dask --gpus N --out FOLDER``): its
``sweep_runs.jsonl`` (one line a run: wall time, points, workers, devices, time to the first
record) and its ``records.jsonl``. Nothing is measured here; the figures come from those files:

- points per hour (points measured / wall seconds of its runs x 3600), per GPU, and the scaling
  efficiency: points per hour per GPU over that of the baseline (the first folder with one
  worker; with two such folders, the second is a repeat that measures the run-to-run noise);
- the time to the first record;
- the Embree reference: how many points traced theirs on their worker's CPU and how many read it
  from the cache or shared the one of the point before (``reference.hard_traced``), and the wall seconds of the hard and soft
  references summed over the records;
- whether a point's GPU timings depend on how many GPUs ran at once: for every record id also in
  the baseline, the ratio of ``total_draw_gpu_ms_mean`` (and each method's pass) to the
  baseline's, as the median and the largest deviation from 1; the repeat baseline gives the same
  figures for one GPU against itself (the noise they are to be read against).

Writes ``DIR/scaling.json`` (every figure; never NaN or Infinity: null), ``DIR/scaling.png`` and
``DIR/index.md``, whole or not at all (:func:`~cvcts_eval.files.write_folder`), into a ``DIR``
claimed before anything is read (:func:`~cvcts_eval.files.claim_output`). Every line of a run
log is checked (:func:`read_runs`): a bad one is one error naming the file, line and key.
"""

from __future__ import annotations

import json
import math
import os
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path

from . import files
from .errors import CvctsError
from .files import LIMITS, read_bytes
from .images import save_figure
from .records import read_records
from .sweep.folder import RUNS_FILE

__all__ = ["TIMING_KEYS", "RUN_KEYS", "read_runs", "folder_summary", "scaling_rows",
           "run_scaling", "scaling_markdown"]

#: The per-point timings compared across GPU counts (``<key>_mean`` columns of a record).
TIMING_KEYS = ("total_draw_gpu_ms", "shadow_method_gpu_ms", "deferred_rendering_ms")


#: The keys every line of ``sweep_runs.jsonl`` has (``sweep.run_log.log_run`` has written them all
#: from the start); the others are optional, each checked where present.
RUN_KEYS = ("workers", "seconds", "done")
#: The largest number a run line may hold (seconds, counts): sums and rates stay finite.
NUMBER_LIMIT = 1e12


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _kind(v) -> str:
    return "null" if v is None else {dict: "an object", list: "an array", str: "a string",
                                     bool: "a boolean", int: "a number",
                                     float: "a number"}.get(type(v), f"a {type(v).__name__}")


def _show(v) -> str:
    """A number as a reason quotes it: short, whatever its size."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10**15:
        return f"an integer of {len(str(abs(v)))} digits"
    return json.dumps(v)[:40] if _is_number(v) else _kind(v)


def _run_problem(run: dict) -> tuple[str, str] | None:
    """(key, reason) for the first bad value of one run line, or None."""
    for key in RUN_KEYS:
        if key not in run:
            return key, "is missing: every run line has workers, seconds and done"
    checks = {
        "workers": ("a positive integer (the GPU count)", "int", 1),
        "gpus": ("a positive integer or null", "int?", 1),
        "seconds": ("a finite number of seconds >= 0", "num", 0),
        "first_record_seconds": ("a finite number of seconds >= 0, or null", "num?", 0),
        "done": ("a count (an integer >= 0)", "int", 0),
        "points": ("a count (an integer >= 0)", "int?", 0),
        "failed": ("a count (an integer >= 0)", "int?", 0),
        "skipped": ("a count (an integer >= 0)", "int?", 0),
    }
    for key, (expected, kind, least) in checks.items():
        if key not in run:
            continue
        v = run[key]
        if v is None and kind.endswith("?"):
            continue
        ok = _is_int(v) if kind.startswith("int") else _is_number(v)
        if ok and not (isinstance(v, int) or math.isfinite(v)):
            ok = False
        if not ok or v < least:
            return key, f"is {_show(v)}: expected {expected}"
        if v > NUMBER_LIMIT:
            return key, f"is {_show(v)}: out of range (at most {NUMBER_LIMIT:.0e})"
    for key in ("utc_time", "grid", "executor"):
        if run.get(key) is not None and not isinstance(run[key], str):
            return key, f"is {_kind(run[key])}: expected a string or null"
    if run.get("interrupted") is not None and not isinstance(run["interrupted"], bool):
        return "interrupted", f"is {_kind(run['interrupted'])}: expected true, false or null"
    renderers = run.get("renderers")
    if renderers is not None and not (isinstance(renderers, list)
                                      and all(isinstance(r, str) for r in renderers)):
        what = "an array holding a non-string" if isinstance(renderers, list) else _kind(renderers)
        return "renderers", f"is {what}: expected an array of renderer names"
    devices = run.get("devices")
    if devices is None:
        return None
    if not isinstance(devices, list):
        return "devices", f"is {_kind(devices)}: expected an array of device objects"
    for i, d in enumerate(devices):
        if not isinstance(d, dict):
            return f"devices[{i}]", f"is {_kind(d)}: expected a device object"
        index = d.get("device_index")
        if index is not None and not (_is_int(index) and index >= 0):
            return (f"devices[{i}].device_index",
                    f"is {_kind(index) if not _is_int(index) else index}: expected an EGL "
                    "device index (an integer >= 0) or null")
        for key in ("renderer", "host", "address", "device_uuid"):
            if d.get(key) is not None and not isinstance(d[key], str):
                return f"devices[{i}].{key}", f"is {_kind(d[key])}: expected a string or null"
    return None


def read_runs(path) -> list[dict]:
    """The runs of a ``sweep_runs.jsonl``, each line checked (:func:`_run_problem`).

    The file must be a regular file (a link to one is followed) of at most
    ``files.LIMITS["run_log"]`` bytes. A last line without its newline that is not JSON is a
    line cut short by a kill (``sweep`` appends one line a run) and is no run; any other bad
    line is one :class:`CvctsError` naming the file, the line and the key."""

    path = Path(path)
    data = read_bytes(path, limit=LIMITS["run_log"], what="run log")
    lines = data.split(b"\n")
    runs = []
    for number, line in enumerate(lines, 1):
        last = number == len(lines)
        if not line.strip():
            continue
        try:
            run = json.loads(line.decode("utf-8"))
        except RecursionError:
            raise CvctsError(path, f"line {number}", "not a run: nested too deeply") from None
        except UnicodeDecodeError as exc:
            if last:
                break   # cut short by a kill while it was written: no run
            raise CvctsError(path, f"line {number}", f"not UTF-8 text (byte {exc.start})") \
                from None
        except ValueError as exc:
            if last:
                break   # cut short by a kill while it was written: no run
            raise CvctsError(path, f"line {number}",
                             f"not JSON: {getattr(exc, 'msg', exc)}") from None
        if not isinstance(run, dict):
            raise CvctsError(path, f"line {number}", f"is {_kind(run)}: a run line is a JSON "
                                                     "object")
        problem = _run_problem(run)
        if problem is not None:
            raise CvctsError(path, f"line {number}: {problem[0]}", problem[1])
        runs.append(run)
    return runs


def _record_number(path: Path, record: Mapping, key: str):
    """A record's ``key``: a number >= 0 or None; anything else is one :class:`CvctsError`."""
    v = record.get(key)
    if v is None:
        return None
    if not _is_number(v) or not (isinstance(v, int) or math.isfinite(v)) or v < 0:
        raise CvctsError(path, f"{record.get('record_id')}: {key}",
                         f"is {_show(v)}: expected a number >= 0 or null")
    return v


def _checked_records(path: Path, records: list[dict]) -> list[dict]:
    """The ok records whose figures scaling reads are numbers where numbers are read."""
    keys = [f"{k}_mean" for k in TIMING_KEYS] + ["reference.hard_seconds",
                                                 "reference.soft_seconds"]
    for r in records:
        for key in keys:
            _record_number(path, r, key)
    return records


def folder_summary(folder) -> dict:
    """One sweep folder's figures (see the module docstring); ``records`` holds its ok rows."""


    folder = Path(folder)
    runs_path, records_path = folder / RUNS_FILE, folder / "records.jsonl"
    if not os.path.lexists(runs_path):
        raise CvctsError(folder, RUNS_FILE, f"no {RUNS_FILE}: not a sweep folder (made by "
                                            f"cvcts-eval sweep)")
    runs = read_runs(runs_path)
    if not runs:
        raise CvctsError(runs_path, "-", "holds no run")
    if not os.path.lexists(records_path):
        raise CvctsError(folder, "records.jsonl", "no records.jsonl: not a sweep folder (made "
                                                  "by cvcts-eval sweep)")
    # read_records: a last line cut short by a kill is not a record, as everywhere else
    records = _checked_records(records_path, [r for r in read_records(records_path)
                                              if r.get("status") == "ok"])
    workers = {r["workers"] for r in runs}
    if len(workers) > 1:
        raise CvctsError(runs_path, "workers", f"runs with {sorted(workers)} workers "
                         "in one folder: give each GPU count its own --out")
    seconds = math.fsum(float(r["seconds"]) for r in runs)
    done = sum(r["done"] for r in runs)
    ref = [(r.get("reference.hard_seconds") or 0.0) + (r.get("reference.soft_seconds") or 0.0)
           for r in records if r.get("reference.hard_seconds") is not None]
    traced = [bool(r.get("reference.hard_traced") or r.get("reference.soft_traced"))
              for r in records if r.get("reference.hard_traced") is not None]
    devices = [d for r in runs for d in r.get("devices") or []]
    pph = done / seconds * 3600.0 if seconds > 0 else None
    return {
        "folder": str(folder), "workers": workers.pop(), "runs": len(runs),
        "points": done, "seconds": seconds,
        "points_per_hour": pph if pph is None or math.isfinite(pph) else None,
        "first_record_seconds": runs[0].get("first_record_seconds"),
        "renderers": sorted({d.get("renderer") for d in devices if d.get("renderer")}
                            or {r.get("gl_renderer") for r in records
                                if isinstance(r.get("gl_renderer"), str) and r["gl_renderer"]}),
        "drivers": sorted({r.get("gl_version") for r in records
                           if isinstance(r.get("gl_version"), str) and r["gl_version"]}),
        "device_indices": sorted({d.get("device_index") for d in devices},
                                 key=lambda v: (v is None, v or 0)),
        "software_renderer": any(r.get("software_renderer") for r in records),
        "reference_seconds": math.fsum(ref), "references_traced": sum(traced),
        "references_cached": len(traced) - sum(traced),
        "records": records,
    }


def _timing_ratios(rows: Sequence[Mapping], baseline: Sequence[Mapping]) -> dict:
    base = {r["record_id"]: r for r in baseline}
    out = {}
    for key in TIMING_KEYS:
        ratios = [r[f"{key}_mean"] / base[r["record_id"]][f"{key}_mean"] for r in rows
                  if r["record_id"] in base and r.get(f"{key}_mean")
                  and base[r["record_id"]].get(f"{key}_mean")]
        out[key] = ({"points": len(ratios), "median_ratio": statistics.median(ratios),
                     "max_deviation": max(abs(x - 1.0) for x in ratios)} if ratios else None)
    return out


def scaling_rows(folders: Sequence) -> list[dict]:
    """A row a folder, in the order given, with ``efficiency`` and ``timing_vs_baseline``
    against the first one-worker folder (the baseline); a later one-worker folder is the
    repeat (``role = "repeat"``)."""
    summaries = [folder_summary(f) for f in folders]
    ones = [s for s in summaries if s["workers"] == 1]
    if not ones:
        raise CvctsError(folders[0], "-", "no one-GPU run among the folders: the baseline "
                                          "(sweep --gpus 1) is needed")
    baseline = ones[0]
    per_gpu = (baseline["points_per_hour"] or 0.0) / 1.0
    rows = []
    for s in summaries:
        pph = s["points_per_hour"]
        rows.append({**{k: v for k, v in s.items() if k != "records"},
                     "role": "baseline" if s is baseline else "repeat" if s["workers"] == 1
                     else "scaled",
                     "points_per_hour_per_gpu": None if pph is None else pph / s["workers"],
                     "efficiency": (None if pph is None or not per_gpu
                                    else pph / s["workers"] / per_gpu),
                     "timing_vs_baseline": (None if s is baseline else
                                            _timing_ratios(s["records"], baseline["records"]))})
    return rows


def _fmt(v, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def scaling_markdown(rows: Sequence[Mapping]) -> str:
    """The page: the scaling table, the timing check, the references, the devices."""
    lines = ["# Sweep scaling over GPUs", "",
             "Made by `cvcts-eval scaling` from the sweep folders' `sweep_runs.jsonl` and "
             "`records.jsonl` (nothing measured here). Efficiency: points per hour per GPU over "
             "the one-GPU baseline's.", ""]
    if any(r["software_renderer"] for r in rows):
        lines += ["**Software renderer (llvmpipe)**: these runs check the machinery; their "
                  "times say nothing about GPUs.", ""]
    lines += ["![points per hour](scaling.png)", "",
              "| folder | role | GPUs | points | wall (s) | points/hour | per GPU | efficiency | "
              "first record (s) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {Path(r['folder']).name} | {r['role']} | {r['workers']} | {r['points']} | "
                     f"{_fmt(r['seconds'], '.0f')} | {_fmt(r['points_per_hour'], '.1f')} | "
                     f"{_fmt(r['points_per_hour_per_gpu'], '.1f')} | "
                     f"{_fmt(r['efficiency'], '.3f')} | {_fmt(r['first_record_seconds'], '.1f')} |")
    lines += ["", "## Per-point GPU timings against the baseline", "",
              "Median ratio of each point's mean to the baseline's, and the largest deviation "
              "from 1, over the points both measured. The repeat row is one GPU against itself: "
              "the run-to-run noise.", "",
              "| folder | GPUs | timing | points | median ratio | largest deviation |",
              "|---|---|---|---|---|---|"]
    for r in rows:
        for key, t in (r["timing_vs_baseline"] or {}).items():
            if t:
                lines.append(f"| {Path(r['folder']).name} | {r['workers']} | {key} | "
                             f"{t['points']} | {t['median_ratio']:.4f} | "
                             f"{t['max_deviation']:.4f} |")
    lines += ["", "## Embree references", "",
              "Traced: the point's worker traced its reference (hard or soft) on its CPU; from "
              "cache: both were read from the reference cache (`CVCTS_CACHE_DIR`).", "",
              "| folder | traced | from cache | seconds (sum) |", "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {Path(r['folder']).name} | {r['references_traced']} | "
                     f"{r['references_cached']} | {r['reference_seconds']:.1f} |")
    lines += ["", "## Devices", ""]
    for r in rows:
        lines.append(f"- {Path(r['folder']).name}: EGL devices "
                     f"{', '.join(str(d) for d in r['device_indices']) or '-'}; "
                     f"{'; '.join(r['renderers']) or '-'}; driver "
                     f"{'; '.join(r['drivers']) or '-'}")
    return "\n".join(lines) + "\n"


def _draw(rows):
    def draw(plt):
        fig, ax = plt.subplots(figsize=(5.5, 3.6))
        base = next(r for r in rows if r["role"] == "baseline")
        pts = sorted((r["workers"], r["points_per_hour"]) for r in rows
                     if r["points_per_hour"] is not None)
        if pts:
            ax.plot(*zip(*pts), "o", label="measured")
        most = max(r["workers"] for r in rows)
        if base["points_per_hour"] is not None:
            ax.plot([1, most], [base["points_per_hour"], base["points_per_hour"] * most], "--",
                    color="grey", label="ideal (1-GPU rate x GPUs)")
        ax.set_xlabel("GPUs (one Dask worker each)")
        ax.set_ylabel("points per hour")
        if pts or base["points_per_hour"] is not None:
            ax.legend(fontsize=8)
        return fig
    return draw


def _finite(value):
    """``value`` with every float that is not finite replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def run_scaling(folders: Sequence, out) -> list[dict]:
    """Build ``out`` from ``folders`` (see the module docstring); return the rows.

    ``out`` is claimed (:func:`~cvcts_eval.files.claim_output`) before anything is read, and
    written whole (:func:`~cvcts_eval.files.write_folder`); ``scaling.json`` never holds NaN
    or Infinity (null instead)."""

    folders = [Path(f) for f in folders]
    out = files.claim_output(out, "scaling", folders)
    rows = scaling_rows(folders)
    text = json.dumps(_finite({"rows": rows}), indent=2, allow_nan=False) + "\n"
    page = scaling_markdown(rows)
    writers = {"scaling.json": lambda p: p.write_text(text, encoding="utf-8"),
               "scaling.png": lambda p: save_figure(_draw(rows), p),
               "index.md": lambda p: p.write_text(page, encoding="utf-8")}
    files.write_folder(out, writers, "scaling", folders)
    return rows
