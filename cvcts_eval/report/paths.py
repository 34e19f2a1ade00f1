"""The two paths: the thesis's passes against the optimized ones. Records of one point measured on
both paths (``render.preset`` thesis and optimized) are paired, and each figure's ratio
(thesis / optimized) makes the speed-up table and one finding per pair.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from .. import methods
from .rows import (IOU, SOFTWARE_SEE, _finding, _fmt, _fmt_ratio, _label, _num, _ok,
                   _pass_figures, _ratio, _renderer, _same, _scene_name, _unique, _value_text,
                   timings_meaningful)
from .settings import _point_overrides, _settings_key

PATHS = ("thesis", "optimized")
PATH_TOTALS = ("total_draw_gpu_ms", "shadow_method_gpu_ms")


def path_pairs(rows: Iterable[Mapping]) -> list[tuple[Mapping, Mapping]]:
    """``(thesis record, optimized record)`` pairs of one point measured on both paths: the same
    scene content, size, method, renderer, driver and host (one machine: times from two
    machines of one model are not paired), equal in every setting outside the keys the
    presets set (:func:`cvcts_eval.methods.preset_keys`), and each record's preset keys at its
    path's values (:func:`cvcts_eval.methods.path_settings`: a record with a skip switched off
    by hand is on neither path). The first optimized record of a point is its partner."""
    ok_rows = _ok(rows)
    pairs = []
    for method in [m for m in _unique(r.get("method") for r in ok_rows) if m in methods.REGISTRY]:
        mine = [r for r in ok_rows if r["method"] == method]
        keys = methods.preset_keys(method)
        on = {p: methods.path_settings(method, p) for p in PATHS}

        leave_out = frozenset(keys)

        def ident(r: Mapping) -> tuple:
            return (r.get("scene_sha256"), _renderer(r), r.get("gl_version"), r.get("host"),
                    r.get("width_px"), r.get("height_px"), _settings_key(r, leave_out))

        def is_on(r: Mapping, path: str) -> bool:
            return all(_same(r.get(k), v) for k, v in on[path].items())

        optimized: dict[tuple, Mapping] = {}
        for r in mine:
            if is_on(r, "optimized"):
                optimized.setdefault(ident(r), r)
        for r in mine:
            partner = optimized.get(ident(r)) if is_on(r, "thesis") else None
            if partner is not None:
                pairs.append((r, partner))
    return pairs


def _paths_section(ok_rows: Sequence[Mapping]) -> dict:
    """The speed-up table: per pair of :func:`path_pairs`, each figure on both paths and their
    ratio (thesis / optimized: above 1, the optimized path is faster)."""
    pairs = path_pairs(ok_rows)
    timed = [(t, o) for t, o in pairs if timings_meaningful(t) and timings_meaningful(o)]
    figures = list(PATH_TOTALS) + _pass_figures([r for pair in timed for r in pair])
    lines = []
    for thesis, optimized in timed:
        keys = methods.preset_keys(thesis["method"])
        own = {k: v for k, v in _point_overrides(thesis).items() if k not in keys}
        cells = []
        for figure in figures:
            a, b = _num(thesis, f"{figure}_mean"), _num(optimized, f"{figure}_mean")
            cells.append({"thesis": _fmt(a), "optimized": _fmt(b),
                          "ratio": _fmt_ratio(_ratio(a, b)), "value": _ratio(a, b)})
        lines.append({"scene": _scene_name(thesis), "renderer": _renderer(thesis),
                      "method": _label(thesis),
                      "point": ", ".join(f"{k}={_value_text(v)}" for k, v in own.items())
                      or "scene settings",
                      "cells": cells, "iou_thesis": _fmt(_num(thesis, IOU.column)),
                      "iou_optimized": _fmt(_num(optimized, IOU.column))})
    notes = []
    if len(timed) < len(pairs):
        notes.append(f"{len(pairs) - len(timed)} pairs from software renderers are left out: "
                     f"{SOFTWARE_SEE}.")
    return {"present": bool(pairs), "figures": [f.replace("_ms", "").replace("_", " ")
                                                for f in figures],
            "lines": lines, "notes": notes}


def _path_findings(ok_rows: Sequence[Mapping]) -> list[dict]:
    """One sentence per pair of paths: how much faster the optimized frame is."""
    out = []
    for line in _paths_section(ok_rows)["lines"]:
        total = line["cells"][0]
        if total["value"] is None:
            continue
        out.append(_finding(
            "paths", f"{line['scene']}, {line['method']} ({line['point']}) on {line['renderer']}:"
            f" the optimized path's frame takes {total['optimized']} ms against the thesis "
            f"path's {total['thesis']} ms ({total['ratio']}; IoU {line['iou_optimized']} "
            f"against {line['iou_thesis']}).", line["scene"], ratio=total["value"]))
    return out
