"""``cvcts-eval bench``: time settings by the thesis's protocol and write run records.

Benchmarks are not tests: this measures and writes figures into files. Each setting's
:class:`~cvcts_eval.records.RunRecord` is appended to ``DIR/records.jsonl`` as soon as it is
measured; ``DIR/records.csv`` and ``DIR/summary.csv`` (the thesis's figures, one row per record)
are derived from the whole record file after every invocation, never from one invocation alone.
``bench`` times only; ``sweep`` times and scores every point against Embree.

Before any work: the settings are counted from the ``--sweep`` lists (at most
:data:`MAX_SETTINGS`, refused with the count before the product is made), ``--out`` is claimed
(:func:`cvcts_eval.files.claim_output`: not the scene's or a mesh's folder, not a folder this tool
did not make, not another command's) and its own files (:data:`OWN_FILES`) must be regular files
of it (a link, FIFO or directory there is one line). Every setting is validated (its scene loaded)
before the first is timed, one at a time: memory holds one scene, not one a setting.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

from tqdm import tqdm

from . import files
from .config import scene_files
from .errors import ConfigError
from .methods import SUBJECT, applies, method_module
from .records import append_record, read_records, write_csv
from .runs.frames import run_methods
from .runs.record import run_record
from .scene import load_scene
from .sweep import THESIS_PROTOCOL

__all__ = ["parse_sweep", "sweep_settings", "run_bench", "THESIS_PROTOCOL", "MAX_SETTINGS",
           "OWN_FILES", "format_table", "write_summary"]

#: The most settings one bench times (the product of its ``--sweep`` lists): each is 330 frames
#: by the thesis's protocol and a scene load to validate it; more is a sweep's job, split up.
MAX_SETTINGS = 1_000
#: The files bench keeps in its folder; each must be a regular file of it, or absent.
OWN_FILES = {"records.jsonl": "record file", "records.csv": "record table",
             "summary.csv": "summary table"}


def parse_sweep(text: str) -> tuple[str, list[str]]:
    """``section.key=v1,v2,...`` to ``(key, [values])`` (values stay text: --set parses them)."""
    if "=" not in text:
        raise ConfigError("--sweep", text, "expected section.key=value1,value2,...")
    key, values = text.split("=", 1)
    items = [v.strip() for v in values.split(",") if v.strip()]
    if not items:
        raise ConfigError("--sweep", key, "no values")
    return key.strip(), items


def count_settings(sweeps: Sequence[str]) -> int:
    """The settings the sweeps make, counted from their lists' lengths (nothing expanded); more
    than :data:`MAX_SETTINGS` is one :class:`ConfigError` naming the count."""
    if len(sweeps) > MAX_SETTINGS:
        raise ConfigError("--sweep", "-", f"given {len(sweeps):,} times: over the limit of "
                                          f"{MAX_SETTINGS:,} settings a bench")
    parsed = [parse_sweep(s) for s in sweeps]
    count = math.prod(len(values) for _, values in parsed)
    if count > MAX_SETTINGS:
        lengths = " x ".join(f"{len(v):,}" for _, v in parsed)
        raise ConfigError("--sweep", "-", f"the product of the --sweep lists is {lengths} = "
                          f"{count:,} settings: over the limit of {MAX_SETTINGS:,} settings a "
                          f"bench; split it (or use sweep, up to its own limit)")
    return count


def sweep_settings(sweeps: Sequence[str]) -> list[list[str]]:
    """The cartesian product of the sweeps, as lists of ``key=value`` overrides; counted first
    (:func:`count_settings`), so a product over :data:`MAX_SETTINGS` is never made."""
    count_settings(sweeps)
    parsed = [parse_sweep(s) for s in sweeps]
    return [[f"{k}={v}" for (k, _), v in zip(parsed, combo)]
            for combo in itertools.product(*[values for _, values in parsed])]


def run_bench(scene_path, out, *, overrides: Sequence[str] = (), sweeps: Sequence[str] = (),
              thesis_protocol: bool = True, progress: bool = True,
              method: str = SUBJECT) -> list[dict]:
    """Time every combination of ``sweeps`` with ``method`` (a registry name); append one
    record per combination to ``DIR/records.jsonl`` and rewrite the derived tables."""
    method_module(method)
    base = list(THESIS_PROTOCOL if thesis_protocol else ()) + list(overrides)
    combos = sweep_settings(sweeps) or [[]]   # counted before the product is made
    out = files.claim_output(out, "bench", scene_files(
        scene_path, [[*base, *combo] for combo in combos]))
    files.check_own_files(out, OWN_FILES, "bench")
    for combo in combos:   # validate all first, holding one scene at a time
        scene = load_scene(scene_path, base + combo)
        ok, why = applies(method, scene)
        if not ok:
            raise ConfigError(scene.config.source, method, f"does not apply: {why}")
        del scene
    files.make_folder(out)
    files.stamp(out, "bench")
    rows = []
    for combo in tqdm(combos, desc="settings", disable=not progress):
        scene = load_scene(scene_path, base + combo)
        result = run_methods(scene, [method])
        row = run_record(scene, result.runs[method], result.info, method=method,
                         command="bench", extras={"point": " ".join(combo)}).row()
        append_record(out / "records.jsonl", row)
        rows.append(row)
    every = read_records(out / "records.jsonl")
    write_csv(every, out / "records.csv")
    write_summary(every, out / "summary.csv")
    return rows


def figure_names(rows: list[dict]) -> list[str]:
    """The mean per-pass figures of the rows (``*_ms_mean``), totals first, in a stable order."""
    names = ["total_draw_gpu_ms_mean", "shadow_method_gpu_ms_mean"]
    for r in rows:
        names += [k for k in r if k.endswith("_ms_mean") and k not in names
                  and k != "total_draw_cpu_ms_mean"]
    return names + ["total_draw_cpu_ms_mean"]


def write_summary(rows: list[dict], path) -> None:
    """The thesis's figures, one row per record (all records of the file)."""
    figures = figure_names(rows)
    keep = ["utc_time", "gl_renderer", "timings_meaningful", "scene", "method", "point",
            "triangles", *figures, "memory_theoretical_mb"]
    write_csv([{k: r.get(k) for k in keep} for r in rows], path)


def format_table(rows: list[dict]) -> str:
    """A short fixed-width table of the per-pass means (ms)."""
    figures = figure_names(rows)
    short = [f.removesuffix("_ms_mean").replace("total_draw_", "").replace("shadow_method_",
                                                                            "method_")[:9]
             for f in figures]
    head = f"{'setting':<44} " + " ".join(f"{s:>9}" for s in short)
    lines = [head, "-" * len(head)]
    for r in rows:
        combo = (r.get("point") or "").split()   # the sweep's form: path=value path=value
        name = " ".join(s.split(".", 1)[-1] for s in combo) or "(defaults)"
        vals = [r.get(f) for f in figures]
        lines.append(f"{name[:44]:<44} " + " ".join(f"{v:9.3f}" if v is not None else f"{'-':>9}"
                                                   for v in vals))
    return "\n".join(lines)
