"""Assembling and writing the report folder: the page's context (every section, from the
records), the two pages rendered from ``templates/`` (HTML with everything embedded, its
Markdown twin), the plots and gallery images as files, ``findings.json`` and, when the thesis's
tables are at hand, ``thesis_comparison.csv``; all written whole or not at all through
:func:`cvcts_eval.files.write_folder`.
"""

from __future__ import annotations

import csv
import datetime
import json
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jinja2

from .. import files, methods
from ..errors import one_line
from ..records import STATUSES
from .cost_model import load_cost_model
from .findings import compute_findings
from .gallery import _gallery
from .gpu_report import _gpu_report
from .grouping import Palette, PointLabels, _scene_groups
from .load import RecordSet, load_record_sets
from .paths import _paths_section
from .plots import Plot
from .rows import _ok, _renderer, _unique
from .sections import (_elevation_section, _error_sources_section, _headline, _pass_section,
                       _provenance, _scene_sections, _thesis_section, _work_section)
from .settings import _parsed_point
from .thesis_tables import thesis_comparison_rows

#: The findings the page shows at its top, not under "Findings".
TOP_KINDS = ("verdict", "software", "gpu_report")


def _environment(markdown: bool) -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.PackageLoader("cvcts_eval.report", "templates"),
                             autoescape=not markdown, undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)
    env.filters["md"] = _md
    return env


def _md(value: Any) -> str:
    """User text for a Markdown table cell: no markup, no HTML, no cell breaks."""
    text = one_line(value, limit=None)
    text = re.sub(r"([\\`*_\[\]|#])", r"\\\1", text)
    return text.replace("<", "&lt;").replace(">", "&gt;")


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping]) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns))
        writer.writeheader()
        for r in rows:
            writer.writerow({c: "" if r.get(c) is None else r.get(c) for c in columns})


def _top(findings: list[dict], out: Path | None) -> dict:
    """The top of the page: the verdict sentences and the one note on software renderers,
    with the newest GPU report linked (added to ``findings``, so findings.json holds it)."""
    software = next((f for f in findings if f["kind"] == "software"), None)
    gpu = _gpu_report(out) if software is not None else None
    if gpu is not None:
        findings.insert(findings.index(software) + 1, gpu)
    return {"verdicts": [f for f in findings if f["kind"] == "verdict"], "software": software,
            "gpu_report": gpu}


def _context(sets: Sequence[RecordSet], title: str | None, out: Path | None = None,
             cost_model=None) -> dict:
    rows = [r for s in sets for r in s.rows]
    ok_rows = _ok(rows)
    palette = Palette(ok_rows)
    labels = PointLabels(ok_rows)
    groups = _scene_groups(ok_rows)
    for group in groups:
        for r in group.rows:
            r["_scene"] = group.name     # the report's own copies of the rows
    findings = compute_findings(ok_rows)
    top = _top(findings, out)
    listed = [f for f in findings if f["kind"] not in TOP_KINDS]
    scenes, singles = _scene_sections(groups, palette)
    return {
        "title": title or "Shadow accuracy against cost: " + ", ".join(
            _unique(str(r.get("scene")) for r in ok_rows)),
        "generated": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "counts": {st: sum(r["status"] == st for r in rows) for st in STATUSES},
        "records": len(rows),
        "renderers": _unique(_renderer(r) for r in ok_rows),
        "findings": findings,
        "top": top,
        "headline": _headline(groups, palette),
        "finding_groups": [(scene or "Pass-time scaling (all scenes)",
                            [f for f in listed if f["scene"] == scene])
                           for scene in _unique(f["scene"] for f in listed)],
        "provenance": _provenance(sets),
        "scenes": scenes,
        "single_scenes": singles,
        "passes": _pass_section(ok_rows, palette, labels, groups),
        "paths": _paths_section(ok_rows),
        "thesis": _thesis_section(ok_rows),
        "error_sources": _error_sources_section(groups),
        "work": _work_section(groups, cost_model),
        "elevation": _elevation_section(ok_rows),
        "gallery": _gallery(ok_rows, labels),
        "subject": methods.method_label(methods.SUBJECT),
        "baseline": methods.method_label(methods.BASELINE),
    }


def _plots(ctx: Mapping) -> list[Plot]:
    plots = [ctx["headline"]] if ctx["headline"] else []
    plots += [p for s in ctx["scenes"] for p in (s["memory_plot"], s["time_plot"]) if p]
    plots += ctx["passes"]["plots"]
    plots += ctx["thesis"].get("figures", [])
    plots += [sc["plot"] for sc in ctx["error_sources"]["scenes"]]
    plots += ctx["elevation"]["plots"]
    return plots


def _writers(ctx: Mapping) -> dict[str, Any]:
    """The report's files, name -> ``write(path)`` (names under ``gallery/ID/``), in the order
    they are written: plots, gallery images, the two pages, the findings, the thesis CSV."""
    out: dict[str, Any] = {}

    def data(blob: bytes):
        return lambda path: path.write_bytes(blob)

    for plot in _plots(ctx):
        out[plot.name] = data(plot.data)
    for image in ctx["gallery"]["images"]:
        out[image["path"]] = data(image["data"])

    def page(template: str, markdown: bool):
        return lambda path: path.write_text(_environment(markdown).get_template(template)
                                            .render(**ctx), encoding="utf-8")

    out["index.html"] = page("report.html.j2", False)
    out["index.md"] = page("report.md.j2", True)
    out["findings.json"] = lambda path: path.write_text(
        json.dumps(ctx["findings"], indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    thesis = ctx["thesis"]
    if thesis.get("available"):
        columns = thesis["columns"] + ["renderer", "triangles", "preset", "point_name"]
        out["thesis_comparison.csv"] = lambda path: _write_csv(
            path, columns, thesis_comparison_rows(ctx["_rows"], thesis["columns"]))
    return out


def build_report(inputs: str | os.PathLike | Sequence[str | os.PathLike], out: str | os.PathLike,
                 *, title: str | None = None, cost_model=None) -> Path:
    """Build the report of the record files (or sweep folders) ``inputs`` into the folder ``out``
    (written whole or not at all, through :func:`cvcts_eval.files.write_folder`) and return the
    path of its ``index.html``. ``cost_model``: a model file (:func:`.cost_model.
    load_cost_model`) whose predictions the work section shows beside the counts.

    ``out`` is claimed first (:func:`cvcts_eval.files.claim_output`), before a record is read:
    an ``out`` that is or holds an input, the current directory, a folder cvcts-eval did not
    make or one another kind of command made is refused with one :class:`CvctsError`, and
    nothing is touched."""
    items = [inputs] if isinstance(inputs, (str, os.PathLike)) else list(inputs)
    out = files.claim_output(out, "report", items)
    try:
        sets = load_record_sets(items)
        model = load_cost_model(cost_model) if cost_model is not None else None
        ctx = _context(sets, title, out, model)
        ctx["_rows"] = [r for s in sets for r in s.rows]
        files.write_folder(out, _writers(ctx), "report", items)
    finally:
        _parsed_point.cache_clear()
    return out / "index.html"
