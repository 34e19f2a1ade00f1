"""The newest GPU report of this checkout, for a page whose records hold no meaningful GPU time.

A report folder (``reports/<name>/<folder>/`` holding ``index.md`` and ``findings.json``) names
its record files in its Markdown twin ("Record set N: PATH", a path from the project root or
absolute). Those records that have meaningful GPU timings tell its card (``gl_renderer``), its
revision (``git_revision``) and its date (``utc_time``); the newest by date wins. Its defaults
are compared with today's (:func:`cvcts_eval.methods.default_point`) through a point of each
method there that overrides nothing of the method's own section (what that revision ran by
default), else a point there at today's defaults. Nothing here is typed by hand: without a
``reports/`` folder (an installed wheel) or a GPU report in it, there is nothing to link.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

from .. import methods
from ..errors import CvctsError
from ..records import added_settings, read_records
from .defaults import _at_settings, _plain, _setting, _settings_text
from .rows import _finding, _ok, _renderer, _same, _unique, timings_meaningful

__all__: list[str] = []

#: The project root of this checkout (``reports/`` lies under it).
ROOT = Path(__file__).resolve().parents[2]
_SOURCE = re.compile(r"^### Record set \d+: (.+?)\s*$", re.MULTILINE)


def _unescape(text: str) -> str:
    """A Markdown-escaped path (the report's ``md`` filter) as it was."""
    return re.sub(r"\\(.)", r"\1", text.replace("&lt;", "<").replace("&gt;", ">"))


def _report_rows(index: Path, root: Path, read: dict[Path, list[dict]]) -> list[dict]:
    """The ok records a report's ``index.md`` names (what cannot be read is left out); ``read``
    holds the record files read so far (several reports may name one), by resolved path."""
    try:
        text = index.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return []
    rows: list[dict] = []
    for source in _unique(_unescape(m) for m in _SOURCE.findall(text)):
        path = Path(source) if os.path.isabs(source) else root / source
        key = path.resolve()
        if key not in read:
            try:
                read[key] = _ok(read_records(path))
            except (CvctsError, OSError, ValueError):
                read[key] = []
        rows += read[key]
    return rows


def _candidates(root: Path, out: Path | None) -> list[tuple[Path, list[dict]]]:
    folder = root / "reports"
    if not folder.is_dir():
        return []
    found, read = [], {}
    for index in sorted(folder.glob("*/*/index.md")) + sorted(folder.glob("*/index.md")):
        if not (index.parent / "findings.json").is_file():
            continue
        if out is not None and index.parent.resolve() == out.resolve():
            continue   # the report being built: replaced by this one
        timed = [r for r in _report_rows(index, root, read) if timings_meaningful(r)]
        if timed:
            found.append((index.parent, timed))
    return found


def _compare_defaults(rows: Sequence[Mapping], method: str) -> dict:
    """Whether ``method``'s defaults there are today's: ``same`` True/False/None and the
    settings that differ (``key: [there, here]``)."""
    label, wanted = methods.method_label(method), methods.default_point(method)
    mine = [r for r in rows if r.get("method") == method]
    plain = _plain(mine)
    added = added_settings()
    if plain:
        there = plain[0]
        differ = {k.split(".", 1)[1]: [_setting(there, k, added), v] for k, v in wanted.items()
                  if not _same(_setting(there, k, added), v)}
        text = (f"{label}'s defaults are the same" if not differ else
                f"{label}'s defaults differ (" + "; ".join(
                    f"{k} {a} there, {b} here" for k, (a, b) in differ.items()) + ")")
        return {"method": method, "same": not differ, "differ": differ, "text": text}
    if any(_at_settings(r, wanted, added) for r in mine):
        return {"method": method, "same": True, "differ": {},
                "text": f"{label}'s defaults of today ({_settings_text(wanted)}) are measured "
                        "there"}
    return {"method": method, "same": None, "differ": {},
            "text": f"whether {label}'s defaults are the same is not known (no {label} point "
                    "there ran them)"}


def _gpu_report(out: Path | None = None, root: Path | None = None) -> dict | None:
    """The newest GPU report under ``root/reports`` as a finding (kind ``gpu_report``) with its
    path from ``root``, a link from the folder ``out``, its card, revisions, date and how its
    defaults compare with today's; None when there is none. ``root``: this checkout (looked up
    when called, so a test can point it elsewhere)."""
    root = ROOT if root is None else root
    found = _candidates(root, out)
    if not found:
        return None
    folder, rows = max(found, key=lambda c: max(str(r.get("utc_time") or "") for r in c[1]))
    times = sorted(str(r["utc_time"]) for r in rows if r.get("utc_time"))
    cards = _unique(_renderer(r) for r in rows)
    revisions = _unique(str(r.get("git_revision")) for r in rows if r.get("git_revision"))
    dates = _unique(t[:10] for t in times)
    date = "–" if not dates else dates[0] if len(dates) == 1 else f"{dates[0]} to {dates[-1]}"
    page = folder / "index.html"
    shown = page.relative_to(root).as_posix() if page.is_relative_to(root) else str(page)
    link = os.path.relpath(page, out) if out is not None else str(page)
    compared = [_compare_defaults(rows, m) for m in (methods.SUBJECT, methods.BASELINE)]
    text = (f"For GPU time see the newest GPU report in this checkout, {shown}: "
            f"{'; '.join(cards)}, revision {', '.join(revisions) or 'not recorded'}, measured "
            f"{date}; " + "; ".join(c["text"] for c in compared) + ".")
    return _finding("gpu_report", text, None, path=shown, link=Path(link).as_posix(),
                    cards=cards, revisions=revisions, date=date, defaults=compared)
