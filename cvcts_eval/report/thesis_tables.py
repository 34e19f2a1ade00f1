"""The thesis's tables beside this run's rows of the thesis experiments: which thesis row a record
matches, the side-by-side tables (ours, thesis, ratio), the voxel-texture table and
``thesis_comparison.csv``'s rows. The experiments are the subject method's
(:data:`cvcts_eval.methods.SUBJECT`): their swept settings are keys of its section.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import methods
from .rows import (MEMORY_COST, _fmt, _fmt_ratio, _num, _ok, _ratio, _renderer, _unique,
                   timings_meaningful)
from .settings import _point_overrides

#: The thesis's published tables (a checkout has them; an installed wheel may not).
THESIS_TABLES = Path(__file__).resolve().parents[2] / "reference" / "thesis_tables.csv"
THESIS_TEXTURE_TABLE = THESIS_TABLES.with_name("thesis_voxel_texture_size.csv")


@dataclass(frozen=True)
class ThesisExperiment:
    name: str
    thesis_rows: str        # the thesis CSV's ``experiment`` it is matched against
    key: str | None         # our swept setting, a key of the subject's section (None: matched
                            # otherwise)
    setting: str            # the thesis CSV's ``setting`` word
    title: str
    tables: str
    figure: str | None
    log_x: bool = False

    @property
    def column(self) -> str | None:
        """The record column of the swept setting (``<section>.<key>``), or None."""
        return None if self.key is None else _subject_column(self.key)


THESIS_EXPERIMENTS = (
    ThesisExperiment("cascade_count", "cascade_count", "cascade_count", "count",
                     "Cascade count", "Tables 4.1 (memory) and 4.2 (times)", "Figure 4.2"),
    ThesisExperiment("cascade_size", "cascade_size", "cascade_size", "size",
                     "Cascade size (side of Cascade_1)", "Table 4.3", "Figure 4.4", True),
    ThesisExperiment("cascade_resolution", "cascade_resolution", "cascade_resolution",
                     "resolution", "Cascade resolution", "Tables 4.4 (memory) and 4.5 (times)",
                     "Figure 4.6", True),
    ThesisExperiment("vertices", "vertices", None, "vertices", "Vertices in the scene",
                     "Table 4.6", "Figure 4.8"),
    ThesisExperiment("defaults", "cascade_count", None, "defaults",
                     "The thesis's default setting (3 cascades of side 32 at 512³)",
                     "Table 4.2, its last row", None),
)
THESIS_FIGURES = ("total_draw_gpu_ms", "voxelization_ms", "deferred_rendering_ms",
                  "cone_tracing_ms", "total_draw_cpu_ms")
THESIS_VERTICES_PER_DRAGON = 50000
#: The subject's settings a thesis row names (keys of its section).
THESIS_SETTINGS = ("cascade_count", "cascade_size", "cascade_resolution")


def _subject_column(key: str) -> str:
    """The record column of the subject method's setting ``key``."""
    return f"{methods.method_section(methods.SUBJECT)}.{key}"


def _load_thesis() -> tuple[list[str], list[dict], tuple[list[str], list[dict]] | None] | None:
    """The thesis's table (its columns and rows) and its voxel-texture table (or None); None
    when the tables are not at hand (:data:`THESIS_TABLES`)."""
    loaded = _read_csv(THESIS_TABLES)
    if loaded is None:
        return None
    return loaded[0], loaded[1], _read_csv(THESIS_TEXTURE_TABLE)


def _read_csv(path: Path) -> tuple[list[str], list[dict]] | None:
    if not path.is_file():
        return None
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def _dragon_ranks(rows: Sequence[Mapping]) -> dict[float, int]:
    """Triangle count -> dragon count by order (the fewest triangles is one dragon)."""
    counts = sorted({_num(r, "triangles") for r in rows if r.get("thesis_experiment") == "vertices"
                     and _num(r, "triangles") is not None})
    return {t: i + 1 for i, t in enumerate(counts)}


def _dragons(row: Mapping, ranks: Mapping[float, int]) -> int | None:
    """The dragon count of a vertex-experiment record: its ``objects.0.copies`` override, else
    the order of its triangle count among the experiment's records."""
    copies = _point_overrides(row).get("objects.0.copies")
    if isinstance(copies, int) and not isinstance(copies, bool) and copies > 0:
        return copies
    return ranks.get(_num(row, "triangles"))


def _ours_settings(row: Mapping) -> dict[str, float | None]:
    return {k: _num(row, _subject_column(k)) for k in THESIS_SETTINGS}


def _thesis_match(row: Mapping, exp: ThesisExperiment, thesis: Sequence[dict],
                  ranks: Mapping[float, int]) -> dict | None:
    candidates = [t for t in thesis if t["experiment"] == exp.thesis_rows]
    ours = _ours_settings(row)
    if exp.column is not None:
        value = _num(row, exp.column)
        return next((t for t in candidates if float(t["value"]) == value), None)
    if exp.name == "vertices":
        rank = _dragons(row, ranks)
        return next((t for t in candidates if rank is not None
                     and float(t["vertices"]) == rank * THESIS_VERTICES_PER_DRAGON), None)
    same = [t for t in candidates if all(float(t[k]) == ours[k] for k in THESIS_SETTINGS)]
    return same[0] if same else next((t for t in candidates if float(t["value"]) == 3), None)


def _swept_value(row: Mapping, exp: ThesisExperiment) -> Any:
    if exp.column is not None:
        return row.get(exp.column)
    if exp.name == "vertices":
        return row.get("vertices")
    return ""


def thesis_comparison_rows(rows: Iterable[Mapping], columns: Sequence[str]) -> list[dict]:
    """The subject method's records of the thesis experiments in the thesis CSV's ``columns``
    (plus ``renderer``, ``triangles``, ``preset``, ``point_name``): one row per record, our
    figures in its places (``value`` is the swept value: count, size, resolution, or our vertex
    count)."""
    ok_rows = [r for r in _ok(rows) if r.get("thesis_experiment")
               and r.get("method") == methods.SUBJECT]
    by_name = {e.name: e for e in THESIS_EXPERIMENTS}
    out = []
    for r in ok_rows:
        name = r["thesis_experiment"]
        exp = by_name.get(name)
        setting = exp.setting if exp else "texture_resolution" if name == "texture_size" else name
        value = _swept_value(r, exp) if exp else r.get(_subject_column("cascade_resolution"))
        ours = {"experiment": name, "setting": setting, "value": value}
        ours |= {k: r.get(_subject_column(k)) for k in THESIS_SETTINGS}
        ours |= {"vertices": r.get("vertices"), "memory_mb": r.get(MEMORY_COST)}
        ours |= {f: r.get(f"{f}_mean") for f in THESIS_FIGURES}
        line = {c: ours.get(c) for c in columns}
        line |= {"renderer": r.get("gl_renderer"), "triangles": r.get("triangles"),
                 "preset": r.get("preset"), "point_name": r.get("point_name")}
        out.append(line)
    return out


def _thesis_line(r: Mapping, exp: ThesisExperiment, thesis: Sequence[dict],
                 ranks: Mapping[float, int]) -> dict:
    match = _thesis_match(r, exp, thesis, ranks)
    meaningful = timings_meaningful(r)
    cells = []
    for f in THESIS_FIGURES + ("memory_mb",):
        ours = _num(r, MEMORY_COST if f == "memory_mb" else f"{f}_mean")
        theirs = float(match[f]) if match and match.get(f) not in (None, "") else None
        ratio = _ratio(ours, theirs) if meaningful or f == "memory_mb" else None
        cells.append({"ours": _fmt(ours, 4), "thesis": _fmt(theirs, 4),
                      "ratio": _fmt_ratio(ratio), "dim": not meaningful and f != "memory_mb"})
    ours_set = _ours_settings(r)
    note = ("no thesis row" if match is None else "differs from the thesis row"
            if any(float(match[k]) != ours_set[k] for k in THESIS_SETTINGS) else "")
    return {"value": _table_value(r, exp, ranks), "note": note, "cells": cells,
            "settings": "{} × {} at {}³".format(*[_fmt(ours_set[k]) for k in THESIS_SETTINGS])}


def _thesis_table(exp: ThesisExperiment, rows: Sequence[Mapping], thesis: Sequence[dict],
                  ranks: Mapping[float, int]) -> dict | None:
    """Our rows of one experiment beside the thesis's, one block per scene and renderer."""
    mine = [r for r in rows if r.get("thesis_experiment") == exp.name
            and r.get("method") == methods.SUBJECT]
    if not mine:
        return None
    blocks = []
    for scene, renderer in _unique((str(r.get("scene")), _renderer(r)) for r in mine):
        part = sorted((r for r in mine if str(r.get("scene")) == scene
                       and _renderer(r) == renderer), key=lambda r: _sort_value(r, exp))
        blocks.append({"scene": scene, "renderer": renderer,
                       "software": not timings_meaningful(part[0]),
                       "lines": [_thesis_line(r, exp, thesis, ranks) for r in part]})
    return {"title": exp.title, "tables": exp.tables, "figure": exp.figure,
            "figures": [f.removesuffix("_ms").replace("_", " ") + " (ms)" for f in THESIS_FIGURES]
            + ["memory (MB)"],
            "blocks": blocks, "vertices": exp.name == "vertices"}


def _sort_value(row: Mapping, exp: ThesisExperiment) -> float:
    return (_num(row, exp.column if exp.column else "triangles")) or 0.0


def _table_value(row: Mapping, exp: ThesisExperiment, ranks: Mapping[float, int]) -> str:
    if exp.name == "vertices":
        rank = _dragons(row, ranks)
        return (f"{rank} dragon{'s' if rank != 1 else ''}: {row.get('vertices')} vertices, "
                f"{row.get('triangles')} triangles")
    if exp.column is None:
        return "defaults"
    return _fmt(_num(row, exp.column))


def _texture_table(rows: Sequence[Mapping], table: Sequence[dict]) -> dict | None:
    mine = [r for r in rows if r.get("thesis_experiment") == "texture_size"]
    if not mine:
        return None
    lines = []
    for r in mine:
        res = _num(r, _subject_column("cascade_resolution"))
        size = _num(r, _subject_column("cascade_size"))
        match = next((t for t in table if float(t["texture_resolution"]) == res
                      and float(t["cascade_size"]) == size), None)
        ours = _num(r, "voxelization_ms_mean")
        theirs = float(match["voxelization_ms"]) if match else None
        meaningful = timings_meaningful(r)
        lines.append({"scene": r.get("scene"), "renderer": _renderer(r), "software": not meaningful,
                      "resolution": _fmt(res), "size": _fmt(size), "ours": _fmt(ours, 4),
                      "thesis": _fmt(theirs, 4),
                      "ratio": _fmt_ratio(_ratio(ours, theirs) if meaningful else None)})
    return {"lines": lines}


def _thesis_x(row: Mapping, exp: ThesisExperiment, ranks: Mapping[float, int]) -> float | None:
    if exp.name == "vertices":
        rank = _dragons(row, ranks)
        return None if rank is None else float(rank)
    return _num(row, exp.column)
