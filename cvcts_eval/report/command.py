"""The command line: ``cvcts-eval report RECORDS... --out DIR [--title T]``."""

from __future__ import annotations

__all__ = ["add_report_parser"]


def add_report_parser(subparsers):
    """Add ``report RECORDS... --out DIR [--title T]`` to ``subparsers``; returns the parser."""
    p = subparsers.add_parser(
        "report", help="build the HTML/Markdown report of record files",
        description="Build one self-contained HTML page (and its Markdown twin, findings.json "
                    "and the plots as PNG files) from run-record files: accuracy against memory "
                    "and GPU time with Pareto fronts, the thesis's tables side by side, per-pass "
                    "bars, an image gallery and findings computed from the data. Renders nothing.")
    p.add_argument("records", nargs="+", metavar="RECORDS",
                   help="records.jsonl files, or sweep folders holding one")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="report folder, e.g. reports/NAME (replaced whole when ready)")
    p.add_argument("--title", default=None, help="page title (default: from the scenes)")
    p.add_argument("--cost-model", default=None, metavar="FILE",
                   help="a cost model (reports/work/cost_model.json): the work section shows "
                        "each counted point's predicted GPU time per pass, labelled as a "
                        "prediction")
    p.set_defaults(func=_cmd_report)
    return p


def _cmd_report(args) -> int:
    from .write import build_report   # numpy and jinja2 load when the command runs

    print(build_report(args.records, args.out, title=args.title, cost_model=args.cost_model))
    return 0
