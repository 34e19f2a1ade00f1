"""The report: ``cvcts-eval report RECORDS... --out reports/NAME``.

Built from run-record files only (it never renders anything, and imports no GL and no Embree):
one self-contained HTML page (plots and gallery images embedded as ``data:`` URIs), its Markdown
twin ``index.md`` (plots beside it as PNG files, gallery images under ``gallery/``),
``findings.json`` (the findings as plain data) and, when the thesis's tables are at hand,
``thesis_comparison.csv``. The output folder is written whole or not at all.

What the page holds, all derived from the records (nothing typed by hand):

- provenance of every record set (one set per records file): GL renderer, driver, CPU, host,
  revisions, UTC time range, record counts, and the failed / not-applicable points with errors;
- accuracy versus cost per scene: IoU, false-lit area and mismatch away from edges against
  memory (``memory_theoretical_mb``, log axis) and against GPU time (``total_draw_gpu_ms_mean``),
  one series per method with its Pareto front as a step line. Timings of software renderers
  (``timings_meaningful`` false: llvmpipe's timer queries are meaningless) are never plotted as
  cost; the page says so where it leaves the time axis out;
- the thesis's tables side by side with this run's rows of the thesis experiments (ratios
  ours / thesis) and its Figures 4.2, 4.4, 4.6 and 4.8 redrawn with the thesis's values overlaid;
- per-pass stacked bars for each method (the shared G-buffer as its own segment);
- an image gallery: per scene, the truth beside each method's defaults and best point;
- the verdict at the top (:mod:`.verdict`): one sentence per scene and budget kind naming both
  methods' defaults (:mod:`.defaults`) and their figures; where the records hold no meaningful
  GPU time, one note saying why, with the newest GPU report of the checkout linked
  (:mod:`.gpu_report`: its card, revision, date and whether its defaults are today's);
- findings: sentences generated from the numbers (:func:`compute_findings`).

The report is linear in the number of records: what a label, a series key or a budget needs of
a group of rows is computed once per group (:class:`PointLabels`), never per row.

One module a part, each importing only those above it:

- :mod:`.rows`: a row's numbers, names and formats; the quality and cost axes;
- :mod:`.settings`: a row's setting columns and its ``point`` overrides;
- :mod:`.load`: reading record files and sweep folders;
- :mod:`.grouping`: scenes, colours and markers, series, point labels;
- :mod:`.paths`, :mod:`.pass_scaling`, :mod:`.defaults`, :mod:`.verdict`, :mod:`.findings`: the
  computed verdicts; :mod:`.gpu_report`: the newest GPU report of the checkout;
- :mod:`.thesis_tables`, :mod:`.elevation`: the thesis's tables matched; the sun's elevation;
- :mod:`.plots` (matplotlib, loaded late), :mod:`.sections`, :mod:`.gallery`: the page's parts;
- :mod:`.write`: the context, the templates (``templates/``) and the folder;
- :mod:`.command`: the ``report`` subcommand.

Names with a leading underscore are the package's own (shared by its modules, not an API).
"""

from __future__ import annotations

from ..lazy import lazy_exports

#: name -> the module of this package that defines it, imported when the name is first asked
#: for (see :mod:`cvcts_eval.lazy`: the command line builds its parser from ``.command`` without
#: loading the engines).
_EXPORTS = {
    "add_report_parser": "command",
    "sun_elevation_deg": "elevation",
    "compute_findings": "findings",
    "default_point": "defaults",
    "pareto_front": "findings",
    "PointLabels": "grouping",
    "RecordSet": "load",
    "load_record_sets": "load",
    "path_pairs": "paths",
    "timings_meaningful": "rows",
    "method_sections": "settings",
    "THESIS_TABLES": "thesis_tables",
    "THESIS_TEXTURE_TABLE": "thesis_tables",
    "thesis_comparison_rows": "thesis_tables",
    "build_report": "write",
}
__all__ = ["build_report", "add_report_parser", "load_record_sets", "RecordSet",
           "pareto_front", "compute_findings", "thesis_comparison_rows", "timings_meaningful",
           "default_point", "method_sections", "path_pairs", "sun_elevation_deg", "PointLabels",
           "THESIS_TABLES", "THESIS_TEXTURE_TABLE"]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
