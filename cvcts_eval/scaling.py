"""How a sweep scales over GPUs (issue 11): ``cvcts-eval scaling FOLDER... --out DIR``.

Each FOLDER is one sweep's output (``sweep --executor dask --gpus N --out FOLDER``): its
``sweep_runs.jsonl`` (one line a run: wall time, points, workers, devices, time to the first
record) and its ``records.jsonl``. Nothing is measured here; the figures come from those files:

- points per hour (points measured / wall seconds of its runs x 3600), per GPU, and the scaling
  efficiency: points per hour per GPU over that of the baseline (the first folder with one
  worker; with two such folders, the second is a repeat that measures the run-to-run noise);
- the time to the first record;
- the Embree reference: how many points traced theirs on their worker's CPU and how many read it
  from the cache (``reference.hard_traced``), and the wall seconds of the hard and soft
  references summed over the records;
- whether a point's GPU timings depend on how many GPUs ran at once: for every record id also in
  the baseline, the ratio of ``total_draw_gpu_ms_mean`` (and each method's pass) to the
  baseline's, as the median and the largest deviation from 1; the repeat baseline gives the same
  figures for one GPU against itself (the noise they are to be read against).

Writes ``DIR/scaling.json`` (every figure), ``DIR/scaling.png`` and ``DIR/index.md``, whole or not
at all.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path

from .errors import CvctsError

__all__ = ["TIMING_KEYS", "folder_summary", "scaling_rows", "run_scaling",
           "scaling_markdown"]

#: The per-point timings compared across GPU counts (``<key>_mean`` columns of a record).
TIMING_KEYS = ("total_draw_gpu_ms", "shadow_method_gpu_ms", "deferred_rendering_ms")


def _lines(path: Path, what: str) -> list[dict]:
    if not path.is_file():
        raise CvctsError(path.parent, what, f"no {path.name}: not a sweep folder (made by "
                                            f"cvcts-eval sweep)")
    rows = []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise CvctsError(path, f"line {n}", f"not JSON: {exc.msg}") from None
    return rows


def folder_summary(folder) -> dict:
    """One sweep folder's figures (see the module docstring); ``records`` holds its ok rows."""
    from .records import read_records
    from .sweep import RUNS_FILE

    folder = Path(folder)
    runs = _lines(folder / RUNS_FILE, "sweep_runs.jsonl")
    if not runs:
        raise CvctsError(folder / RUNS_FILE, "-", "holds no run")
    if not (folder / "records.jsonl").is_file():
        raise CvctsError(folder, "records.jsonl", "no records.jsonl: not a sweep folder (made "
                                                  "by cvcts-eval sweep)")
    # read_records: a last line cut short by a kill is not a record, as everywhere else
    records = [r for r in read_records(folder / "records.jsonl") if r.get("status") == "ok"]
    workers = {int(r.get("workers") or 1) for r in runs}
    if len(workers) > 1:
        raise CvctsError(folder / RUNS_FILE, "workers", f"runs with {sorted(workers)} workers "
                         "in one folder: give each GPU count its own --out")
    seconds = sum(float(r["seconds"]) for r in runs)
    done = sum(int(r["done"]) for r in runs)
    ref = [(r.get("reference.hard_seconds") or 0.0) + (r.get("reference.soft_seconds") or 0.0)
           for r in records if r.get("reference.hard_seconds") is not None]
    traced = [bool(r.get("reference.hard_traced") or r.get("reference.soft_traced"))
              for r in records if r.get("reference.hard_traced") is not None]
    devices = [d for r in runs for d in r.get("devices") or []]
    return {
        "folder": str(folder), "workers": workers.pop(), "runs": len(runs),
        "points": done, "seconds": seconds,
        "points_per_hour": done / seconds * 3600.0 if seconds > 0 else None,
        "first_record_seconds": runs[0].get("first_record_seconds"),
        "renderers": sorted({d.get("renderer") for d in devices if d.get("renderer")}
                            or {r.get("gl_renderer") for r in records if r.get("gl_renderer")}),
        "drivers": sorted({r.get("gl_version") for r in records if r.get("gl_version")}),
        "device_indices": sorted({d.get("device_index") for d in devices},
                                 key=lambda v: (v is None, v)),
        "software_renderer": any(r.get("software_renderer") for r in records),
        "reference_seconds": sum(ref), "references_traced": sum(traced),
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
        ax.plot(*zip(*pts), "o", label="measured")
        most = max(r["workers"] for r in rows)
        ax.plot([1, most], [base["points_per_hour"], base["points_per_hour"] * most], "--",
                color="grey", label="ideal (1-GPU rate x GPUs)")
        ax.set_xlabel("GPUs (one Dask worker each)")
        ax.set_ylabel("points per hour")
        ax.legend(fontsize=8)
        return fig
    return draw


def run_scaling(folders: Sequence, out) -> list[dict]:
    """Build ``out`` from ``folders`` (see the module docstring); return the rows."""
    from .render import check_out_folder, json_writer, write_outputs_atomically
    from .stress_report import save_figure

    out = check_out_folder(out)
    rows = scaling_rows([Path(f) for f in folders])
    writers = {"scaling.json": json_writer({"rows": rows}),
               "scaling.png": lambda p: save_figure(_draw(rows), p),
               "index.md": lambda p: p.write_text(scaling_markdown(rows))}
    write_outputs_atomically(Path(out), writers)
    return rows
