"""``cvcts-eval bench``: time settings by the thesis's protocol and write run records.

Benchmarks are not tests: this measures and writes figures into files. Each setting's
:class:`~cvcts_eval.records.RunRecord` is appended to ``DIR/records.jsonl`` as soon as it is
measured; ``DIR/records.csv`` and ``DIR/summary.csv`` (the thesis's figures, one row per record)
are derived from the whole record file after every invocation, never from one invocation alone.
``bench`` times only; ``sweep`` times and scores every point against Embree.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path

from .errors import ConfigError
from .sweep import THESIS_PROTOCOL

__all__ = ["parse_sweep", "sweep_settings", "run_bench", "THESIS_PROTOCOL",
           "format_table", "write_summary"]



def parse_sweep(text: str) -> tuple[str, list[str]]:
    """``section.key=v1,v2,...`` to ``(key, [values])`` (values stay text: --set parses them)."""
    if "=" not in text:
        raise ConfigError("--sweep", text, "expected section.key=value1,value2,...")
    key, values = text.split("=", 1)
    items = [v.strip() for v in values.split(",") if v.strip()]
    if not items:
        raise ConfigError("--sweep", key, "no values")
    return key.strip(), items


def sweep_settings(sweeps: Sequence[str]) -> list[list[str]]:
    """The cartesian product of the sweeps, as lists of ``key=value`` overrides."""
    parsed = [parse_sweep(s) for s in sweeps]
    return [[f"{k}={v}" for (k, _), v in zip(parsed, combo)]
            for combo in itertools.product(*[values for _, values in parsed])]


def run_bench(scene_path, out, *, overrides: Sequence[str] = (), sweeps: Sequence[str] = (),
              thesis_protocol: bool = True, progress: bool = True,
              method: str = "cvcts") -> list[dict]:
    """Time every combination of ``sweeps`` with ``method`` (a registry name); append one
    record per combination to ``DIR/records.jsonl`` and rewrite the derived tables."""
    from tqdm import tqdm

    from .methods import applies, method_module
    from .records import append_record, read_records, write_csv
    from .render import check_out_folder, run_methods, run_record
    from .scene import load_scene

    method_module(method)
    out = check_out_folder(out)   # before any work: a file there is refused
    base = list(THESIS_PROTOCOL if thesis_protocol else ()) + list(overrides)
    combos = sweep_settings(sweeps) or [[]]
    scenes = [load_scene(scene_path, base + combo) for combo in combos]  # validate all first
    for scene in scenes:
        ok, why = applies(method, scene)
        if not ok:
            raise ConfigError(scene.config.source, method, f"does not apply: {why}")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for combo, scene in zip(tqdm(combos, desc="settings", disable=not progress), scenes):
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
    from .records import write_csv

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
