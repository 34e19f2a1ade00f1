"""The suite driver: the rows of one case (:func:`run_case`), and every case into one folder
(:func:`run_stress`): ``stress.json``, a figure a case, ``index.md``."""

from __future__ import annotations

from collections.abc import Sequence

from tqdm import tqdm

from ..errors import CvctsError
from ..files import claim_output, write_folder
from ..reference.cache import cache_dir, check_cache_dir
from ..render import json_writer
from ..resources import scene_dir
from .cases import CASES
from .jobs import FULL, QUICK
from .page import figure_writers, index_markdown

__all__ = ["run_case", "run_stress", "check_cases"]


def check_cases(names: list[str]) -> list[str]:
    """``names`` if each is one of :data:`~cvcts_eval.stress.cases.CASES`, else a CvctsError."""
    for n in names:
        if n not in CASES:
            raise CvctsError("--case", n, f"unknown stress case; known: {', '.join(CASES)}")
    return names


def run_case(name: str, size: Sequence[str] = QUICK, *, progress: bool = False, **kw) -> list[dict]:
    """The rows of case ``name`` at ``size`` (:data:`QUICK` or :data:`FULL` overrides); ``kw``
    goes to the case's job builder (e.g. fewer thicknesses or elevations)."""
    check_cases([name])
    rows = []
    for job in tqdm(CASES[name].run(size, **kw), desc=name, disable=not progress, leave=False):
        rows += [{"case": name, **r} for r in job.run()]
    return rows


def run_stress(out, cases: Sequence[str] = (), *, full: bool = False,
               progress: bool = True) -> list[dict]:
    """Every case (or ``cases``) into ``out``: ``stress.json``, a figure a case, ``index.md``;
    the folder is written whole or not at all."""
    names = check_cases(list(cases) or list(CASES))
    inputs = [scene_dir(), cache_dir()]
    out = claim_output(out, "stress", inputs)   # before any work
    check_cache_dir()
    size = FULL if full else QUICK
    rows = []
    for n in names:
        rows += run_case(n, size, progress=progress)
    renderers = sorted({r["renderer"] for r in rows if r.get("renderer")})
    document = {"size": "full" if full else "quick", "overrides": list(size),
                "renderer": ", ".join(renderers) or None, "rows": rows}
    writers = {"stress.json": json_writer(document), **figure_writers(rows),
               "index.md": lambda p: p.write_text(index_markdown(document))}
    write_folder(out, writers, "stress", inputs)
    return rows
