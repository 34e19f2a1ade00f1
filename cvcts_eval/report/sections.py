"""The sections of the page, as plain data for the templates (plots as :class:`.plots.Plot`):
provenance of every record set, accuracy against cost per scene, per-pass bars, where the error
comes from (the voxel truth's split), the error against the sun's elevation and the thesis's
tables and figures.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .. import methods
from ..records import STATUSES, WORK_PER_SLOT
from . import thesis_tables
from .elevation import _elevation_series
from .findings import pareto_front
from .grouping import COLORS, Palette, PointLabels, SceneGroup, _series
from .load import RecordSet
from .cost_model import figures_of, predicted_cells
from .plots import (MAX_BARS, MAX_PASS_BARS, Plot, _accuracy_plot, _elevation_plot,
                    _headline_plot, _pass_bars, _split_bars, _thesis_plot, pass_bar_rows,
                    pass_labels)
from .rows import (FALSE_LIT, GBUFFER, IOU, MEMORY, MEMORY_COST, MISMATCH_AWAY, SOFTWARE_SEE,
                   TIME, TIME_COST, _fmt, _fmt_pct, _label, _num, _ok, _pass_figures, _positive,
                   _renderer, _scene_name, _slug, _unique, soft_reference_of,
                   timings_meaningful)
from .thesis_tables import (THESIS_EXPERIMENTS, ThesisExperiment, _dragon_ranks, _texture_table,
                            _thesis_table)

def _provenance(sets: Sequence[RecordSet]) -> list[dict]:
    fields_ = (("GL renderer", "gl_renderer"), ("GL vendor", "gl_vendor"),
               ("GL version / driver", "gl_version"), ("software renderer", "software_renderer"),
               ("CPU", "cpu"), ("host", "host"), ("git revision", "git_revision"),
               ("project version", "project_version"), ("Python", "python_version"),
               ("grid", "grid"))
    out = []
    for s in sets:
        values = [(label, "; ".join(str(v) for v in _unique(r.get(k) for r in s.rows)
                                    if v is not None) or "–") for label, k in fields_]
        times = sorted(str(r["utc_time"]) for r in s.rows if r.get("utc_time"))
        counts = {st: sum(r["status"] == st for r in s.rows) for st in STATUSES}
        meaningful = sum(timings_meaningful(r) for r in _ok(s.rows))
        values.append(("UTC time", f"{times[0]} to {times[-1]}" if times else "–"))
        values.append(("timings", f"{meaningful} of {counts['ok']} ok records have meaningful "
                       "GPU timings" + ("" if meaningful == counts["ok"] else
                                        f" (the rest: software renderer; {SOFTWARE_SEE})")))
        problems = [{"status": r["status"], "scene": r.get("scene"), "method": _label(r),
                     "point": r.get("point") or "", "error": r.get("error") or "",
                     "record_id": r.get("record_id")} for r in s.rows if r["status"] != "ok"]
        out.append({"source": str(s.source), "records": len(s.rows), "counts": counts,
                    "fields": values, "problems": problems})
    return out


def _scene_table(group: SceneGroup) -> dict:
    fronts = set()
    for method in _unique(r["method"] for r in group.rows):
        mine = [r for r in group.rows if r["method"] == method]
        fronts |= {id(mine[i]) for i in pareto_front([_positive(r, MEMORY_COST) for r in mine],
                                                     [_num(r, IOU.column) for r in mine])}
    rows = sorted(group.rows, key=lambda r: (r["method"], _num(r, MEMORY_COST) or 0.0))
    # soft scores compare only against one reference: the scene's newest records', the light's
    # own; a score against another is shown with it
    main = next((soft_reference_of(r) for r in sorted(
        group.rows, key=lambda r: str(r.get("utc_time") or ""), reverse=True)
        if soft_reference_of(r) is not None), None)

    def soft(r) -> str:
        ref = soft_reference_of(r)
        text = _fmt(_num(r, "metric.mae_soft"))
        return text if ref == main or ref is None else f"{text} (against {ref}: not comparable)"
    lines = [{"method": _label(r), "point": group.labels.of(r),
              "renderer": _renderer(r), "memory": _fmt(_num(r, MEMORY_COST)),
              "time": _fmt(_num(r, TIME_COST)) if timings_meaningful(r) else "n/a (software)",
              "iou": IOU.fmt(_num(r, IOU.column)),
              "false_lit": FALSE_LIT.fmt(_num(r, FALSE_LIT.column)),
              "mismatch": MISMATCH_AWAY.fmt(_num(r, MISMATCH_AWAY.column)),
              # the unthresholded shadow against the soft reference, the light's own cone
              "mae_soft": soft(r),
              "front": id(r) in fronts} for r in rows]
    return {"renderers": _unique(_renderer(r) for r in rows), "rows": lines,
            "soft_reference": main}


def _scene_sections(groups: Sequence[SceneGroup],
                    palette: Palette) -> tuple[list[dict], list[str]]:
    """A section per scene with two points or more; a line for each of the others."""
    out, singles = [], []
    for group in groups:
        if len(group.rows) < 2:
            r = group.rows[0]
            singles.append(f"{group.heading}: one {_label(r)} point ({group.labels.of(r)}"
                           f", IoU {IOU.fmt(_num(r, IOU.column))}, "
                           f"{MEMORY.fmt(_num(r, MEMORY_COST))}), no front to draw.")
            continue
        timed = [r for r in group.rows if timings_meaningful(r)]
        names = group.names
        memory_plot = _accuracy_plot(group, _series(group.rows, palette), MEMORY,
                                     f"accuracy_memory_{group.slug}.png", names)
        time_plot, time_note = None, ""
        if timed:
            time_plot = _accuracy_plot(group, _series(timed, palette), TIME,
                                       f"accuracy_time_{group.slug}.png", names)
        if len(timed) < len(group.rows):
            time_note = (f"{len(group.rows) - len(timed)} of {len(group.rows)} records of this "
                         f"scene come from a software renderer, so "
                         + ("they are left off the time axis" if timed else
                            "time is not plotted as cost here and memory is the only cost axis")
                         + f"; {SOFTWARE_SEE}.")
        out.append({"heading": group.heading, "slug": group.slug, "memory_plot": memory_plot,
                    "time_plot": time_plot, "time_note": time_note,
                    "table": _scene_table(group)})
    return out, singles


def _headline(groups: Sequence[SceneGroup], palette: Palette) -> Plot | None:
    """The headline figure (:func:`.plots._headline_plot`): IoU against memory for every scene
    of two points or more, and against GPU time where the scene's records hold meaningful
    times; None when no scene has two points."""
    panels = []
    for group in groups:
        if len(group.rows) < 2:
            continue
        names = group.names
        panels.append((f"{group.name}: IoU against memory", _series(group.rows, palette),
                       MEMORY, names))
        timed = [r for r in group.rows if timings_meaningful(r)]
        for renderer in _unique(_renderer(r) for r in timed):
            mine = [r for r in timed if _renderer(r) == renderer]
            panels.append((f"{group.name}: IoU against GPU time ({renderer})",
                           _series(mine, palette), TIME, names))
    return _headline_plot(panels) if panels else None


def _pass_section(ok_rows: Sequence[Mapping], palette: Palette, labels: PointLabels,
                  groups: Sequence[SceneGroup]) -> dict:
    """Per method (and renderer, where several timed it): the per-pass bars of the points that
    matter (:func:`.plots.pass_bar_rows`, named by each scene ``groups``' named points) and
    their table, numbered as the bars."""
    names: dict[int, str] = {}
    for group in groups:
        names.update(group.names)
    timed = [r for r in ok_rows if timings_meaningful(r)]
    renderers = _unique(_renderer(r) for r in timed)
    plots, tables, left_out = [], [], 0
    for method in palette.methods:
        for renderer in renderers:
            mine = [r for r in timed if r["method"] == method and _renderer(r) == renderer]
            if not mine:
                continue
            drawn = pass_bar_rows(mine, names)
            left_out += len(mine) - len(drawn)
            title = _label(mine[0]) + (f" on {renderer}" if len(renderers) > 1 else "")
            slug = _slug(method) + (f"_{_slug(renderer)}" if len(renderers) > 1 else "")
            plot = _pass_bars(drawn, title, COLORS[::-1], names, f"passes_{slug}.png")
            figures = [GBUFFER] + _pass_figures(drawn)
            plots.append(plot)
            tables.append({"title": plot.title, "columns": pass_labels(figures),
                           "lines": [{"n": i, "name": names.get(id(r), ""),
                                      "scene": _scene_name(r), "point": labels.of(r),
                                      "passes": [_fmt(_num(r, f"{f}_mean")) for f in figures],
                                      "total": _fmt(_num(r, TIME_COST)),
                                      "iou": IOU.fmt(_num(r, IOU.column))}
                                     for i, r in enumerate(drawn, 1)]})
    notes = []
    if len(timed) < len(ok_rows):
        notes.append(f"{len(ok_rows) - len(timed)} records from software renderers have no bars:"
                     f" {SOFTWARE_SEE}.")
    if left_out:
        notes.append(f"{left_out} timed points are not drawn: each plot shows its method's named "
                     f"points, its front of IoU against time per scene and the fastest others, "
                     f"at most {MAX_PASS_BARS}; every point is in the scene tables.")
    return {"plots": plots, "tables": tables, "notes": notes}


def _work_section(groups: Sequence[SceneGroup], model=None) -> dict:
    """Per scene, the points that counted their work (``[render] count_work``): each method's
    means (its ``WORK_RATIOS``) and its largest totals, beside GPU time where it is meaningful
    and IoU; with a cost model (:class:`.cost_model.CostModel`), each pass's predicted time,
    labelled as a prediction."""
    scenes = []
    for group in groups:
        rows = [r for r in group.rows if any(k.startswith("work.") for k in r)]
        if not rows:
            continue
        tables = []
        for method in _unique(r["method"] for r in rows):
            mine = [r for r in rows if r["method"] == method]
            ratios = [f"work.{k}" for k in getattr(methods.method_module(method), "WORK_RATIOS",
                                                   {}) if any(_num(r, f"work.{k}") for r in mine)]
            totals = sorted({k for r in mine for k, v in r.items() if k.startswith("work.")
                             and isinstance(v, int) and not WORK_PER_SLOT.search(k)},
                            key=lambda k: -max(_num(r, k) or 0 for r in mine))
            totals = [k for k in totals if any(_num(r, k) for r in mine)][:WORK_TOTALS_SHOWN]
            columns = ratios + totals
            predicted = figures_of(method) if model is not None else []
            tables.append({
                "method": _label(mine[0]),
                "columns": [c.removeprefix(f"work.{method}.").removeprefix("work.")
                            for c in columns],
                "predicted": [f"predicted {f.removesuffix('_ms').replace('_', ' ')} ms"
                              for f in predicted],
                "lines": [{"point": group.labels.of(r),
                           "cells": [_fmt_count(_num(r, c)) for c in columns],
                           "predicted": (predicted_cells(model, r, predicted)
                                         if predicted else []),
                           "time": (_fmt(_num(r, TIME_COST)) if timings_meaningful(r)
                                    else "n/a (software)"),
                           "iou": IOU.fmt(_num(r, IOU.column))} for r in mine]})
        scenes.append({"heading": group.heading, "tables": tables})
    return {"present": bool(scenes), "scenes": scenes,
            "model": model.source if model is not None else None}


#: The largest work totals a method's work table shows (beside its means).
WORK_TOTALS_SHOWN = 6


def _fmt_count(value) -> str:
    if value is None:
        return "–"
    return f"{value:,.0f}" if float(value).is_integer() else f"{value:,.1f}"


SPLIT_COLUMNS = ("metric.representation_iou", "metric.tracing_iou")


def _error_source_rows(ok_rows: Sequence[Mapping]) -> list[Mapping]:
    return [r for r in ok_rows if all(_num(r, c) is not None for c in SPLIT_COLUMNS)]


def _error_sources_section(groups: Sequence[SceneGroup]) -> dict:
    """Per scene, the points with a voxel truth: the error split and the boundary's sign."""
    def pct(r: Mapping, column: str) -> str:
        return _fmt_pct(_num(r, column))

    scenes = []
    for group in groups:
        rows = _error_source_rows(group.rows)
        if not rows:
            continue
        rows = sorted(rows, key=lambda r: -(_num(r, IOU.column) or 0.0))[:MAX_BARS]
        lines = [{"method": _label(r), "point": group.labels.of(r),
                  "iou": _fmt(_num(r, IOU.column)),
                  "representation_iou": _fmt(_num(r, "metric.representation_iou")),
                  "tracing_iou": _fmt(_num(r, "metric.tracing_iou")),
                  "false_lit": pct(r, "metric.false_lit_of_shadow"),
                  "false_shadow": pct(r, "metric.false_shadow_of_shadow"),
                  "signed": _fmt(_num(r, "metric.boundary_signed_median_voxels"), 2),
                  "shift": _fmt(_num(r, "metric.boundary_shift_voxels"), 2),
                  "p95": _fmt(_num(r, "metric.boundary_p95_voxels"), 2)} for r in rows]
        scenes.append({"heading": group.heading, "lines": lines,
                       "plot": _split_bars(rows, group.labels, f"{group.heading}: where the "
                                           "error comes from", f"error_split_{group.slug}.png")})
    return {"present": bool(scenes), "scenes": scenes}


def _elevation_section(ok_rows: Sequence[Mapping]) -> dict:
    """IoU and the false-lit share of the true shadow against the sun's elevation."""
    plots = [_elevation_plot(scene, series)
             for scene, series in _elevation_series(ok_rows).items()]
    return {"present": bool(plots), "plots": plots}


def _thesis_plots(exp: ThesisExperiment, rows: Sequence[Mapping], thesis: Sequence[dict],
                  ranks: Mapping[float, int]) -> tuple[list[Plot], list[str]]:
    """The experiment's thesis figure redrawn, one per scene and renderer with real timings."""
    mine = [r for r in rows if r["thesis_experiment"] == exp.name
            and r["method"] == methods.SUBJECT]
    if exp.figure is None or not mine:
        return [], []
    timed = [r for r in mine if timings_meaningful(r)]
    notes = [] if timed else [f"{exp.figure} is not redrawn: its records come from a software "
                              f"renderer; {SOFTWARE_SEE}."]
    plots = []
    for scene, renderer in _unique((str(r.get("scene")), _renderer(r)) for r in timed):
        part = [r for r in timed if str(r.get("scene")) == scene and _renderer(r) == renderer]
        plots.append(_thesis_plot(exp, part, thesis, ranks, scene, renderer,
                                  f"thesis_{exp.name}_{_slug(scene)}_{len(plots)}.png"))
    return plots, notes


def _thesis_section(ok_rows: Sequence[Mapping]) -> dict:
    experiment_rows = [r for r in ok_rows if r.get("thesis_experiment")]
    if not experiment_rows:
        return {"present": False}
    loaded = thesis_tables._load_thesis()
    if loaded is None:
        return {"present": True, "available": False,
                "note": f"The thesis's tables ({thesis_tables.THESIS_TABLES.name}) are not "
                        "installed with this copy of cvcts_eval (a wheel ships none): the "
                        "comparison is left out. Build the report from a checkout to get it."}
    columns, thesis, texture = loaded
    ranks = _dragon_ranks(experiment_rows)
    tables = []
    for exp in THESIS_EXPERIMENTS:
        table = _thesis_table(exp, experiment_rows, thesis, ranks)
        if table:
            table["plots"], table["notes"] = _thesis_plots(exp, experiment_rows, thesis, ranks)
            tables.append(table)
    return {"present": True, "available": True, "tables": tables, "columns": columns,
            "figures": [p for t in tables for p in t["plots"]],
            "texture": _texture_table(experiment_rows, texture[1]) if texture else None}
