"""``cvcts-eval bench``: time settings by the thesis's protocol and write run records.

Benchmarks are not tests: this measures and writes figures into files (``runs.jsonl``, one
record per setting, and ``summary.csv``); reports are built from those files. Each record holds
the scene, the method, the resolved settings, the five per-pass figures, memory, the GL renderer
and the git revision.
"""

from __future__ import annotations

import csv
import itertools
import json
from collections.abc import Sequence
from pathlib import Path

from .config import as_dict
from .errors import ConfigError
from .render import _git_revision, _json_default, run_protocol

__all__ = ["parse_sweep", "sweep_settings", "run_bench", "THESIS_PROTOCOL"]

#: Thesis section 4: 110 frames, the first 10 dropped, three repetitions.
THESIS_PROTOCOL = ("timing.frames=100", "timing.warmup=10", "timing.repeats=3")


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
    """Render every combination of ``sweeps`` with ``method`` ("cvcts" or "csm") and write
    ``runs.jsonl`` and ``summary.csv``."""
    from tqdm import tqdm

    from .scene import load_scene

    if method == "csm":
        from .gl.csm import CsmRenderer as Renderer
    else:
        from .gl.pipeline import CvctsRenderer as Renderer

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = list(THESIS_PROTOCOL if thesis_protocol else ()) + list(overrides)
    combos = sweep_settings(sweeps) or [[]]
    scenes = [load_scene(scene_path, base + combo) for combo in combos]  # validate all first
    records = []
    revision = _git_revision()
    with open(out / "runs.jsonl", "a") as log:
        for combo, scene in zip(tqdm(combos, desc="settings", disable=not progress), scenes):
            renderer = Renderer(scene)
            try:
                timings = run_protocol(renderer, scene.config.timing)
                memory = renderer.memory()
            finally:
                renderer.release()
            record = {"scene": scene.config.name, "method": method, "sweep": combo,
                      "renderer": renderer.info["renderer"],
                      "timings_meaningful": not renderer.info["software_renderer"],
                      "git_revision": revision, "triangles": scene.triangle_count,
                      **timings["means"], "rejected_results": timings["rejected_results"],
                      "repeat_means": timings["repeat_means"], "memory": memory,
                      "settings": as_dict(scene.config)}
            log.write(json.dumps(record, default=_json_default) + "\n")
            log.flush()
            records.append(record)
    keys = sorted({k.split("=", 1)[0] for combo in combos for k in combo})
    figures = figure_names(records)
    with open(out / "summary.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["renderer", "method", *keys, *figures, "memory_mb"])
        for r in records:
            values = dict(item.split("=", 1) for item in r["sweep"])
            writer.writerow([r["renderer"], r["method"], *[values.get(k, "") for k in keys],
                             *[_fmt(r.get(f)) for f in figures],
                             r["memory"]["total_mb_theoretical"]])
    return records


def _fmt(value):
    return "" if value is None else f"{value:.4f}"


def figure_names(records: list[dict]) -> list[str]:
    """The per-frame figures (``*_ms``) of the records, totals first, in a stable order."""
    names = ["total_draw_gpu_ms"]
    for r in records:
        names += [k for k in r if k.endswith("_ms") and k not in names and k != "total_draw_cpu_ms"]
    return names + ["total_draw_cpu_ms"]


def format_table(records: list[dict]) -> str:
    """A short fixed-width table of the per-pass means (ms)."""
    figures = figure_names(records)
    short = [f.removesuffix("_ms").replace("total_draw_", "")[:9] for f in figures]
    head = f"{'setting':<44} " + " ".join(f"{s:>9}" for s in short)
    lines = [head, "-" * len(head)]
    for r in records:
        name = " ".join(s.split(".", 1)[-1] for s in r["sweep"]) or "(defaults)"
        vals = [r.get(f) for f in figures]
        lines.append(f"{name[:44]:<44} " + " ".join(f"{v:9.3f}" if v is not None else f"{'-':>9}"
                                                   for v in vals))
    return "\n".join(lines)
