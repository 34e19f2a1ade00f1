"""A record row as the report reads it: numbers, names and formatted figures, the quality and cost
axes, grouping rows in one pass, and the plain-data shape of a finding.

Rows are the dicts of :func:`cvcts_eval.records.read_records` (a value may be missing, text, NaN
or of the wrong type: every reader here returns None for what is not a usable number).
Names with a leading underscore are the report package's own, shared by its modules.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from ..records import SOFT_REFERENCE_LIGHT

TIME_COST = "total_draw_gpu_ms_mean"
MEMORY_COST = "memory_theoretical_mb"
GBUFFER = "deferred_rendering_ms"
#: Whole-frame figures: never a per-pass segment.
TOTAL_FIGURES = ("total_draw_gpu_ms", "shadow_method_gpu_ms", "total_draw_cpu_ms")
SOFTWARE_WHY = ("timer queries of a software renderer such as Mesa's llvmpipe are meaningless "
                "(its first one returned 2^32 ns), so its times are never used as cost")
#: What the page's other parts say of software renderers: the why is said once, at the top.
SOFTWARE_SEE = "see the note on software renderers at the top"


def _num(row: Mapping, column: str) -> float | None:
    value = row.get(column)
    if value is None or isinstance(value, bool):
        return None
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            return None
    if isinstance(value, (int, float)) and math.isfinite(value):
        return float(value)
    return None


def _positive(row: Mapping, column: str) -> float | None:
    value = _num(row, column)
    return value if value is not None and value > 0 else None


def timings_meaningful(row: Mapping) -> bool:
    """Whether a record's times may be used as cost: ``timings_meaningful`` (else
    ``software_renderer is False``)."""
    value = row.get("timings_meaningful")
    if isinstance(value, str):
        return value.strip().lower() == "true"
    if value is None:
        return row.get("software_renderer") is False
    return bool(value)


def against_the_light(row: Mapping) -> bool:
    """Whether a record's soft scores are against the light's own soft reference (issue 26),
    not an older one."""
    return row.get("reference.soft_reference") == SOFT_REFERENCE_LIGHT


def soft_reference_of(row: Mapping) -> str | None:
    """Which soft reference a record's soft scores (``metric.mae_soft``) are against, in words:
    the light's own cone (``reference.soft_reference = "light"``: its size from ``light.*``), or
    for records written before that, a cone of CVCTS's aperture then
    (``reference.soft_aperture_deg``). None: no soft score. Soft scores compare only where this
    is the same."""
    if _num(row, "metric.mae_soft") is None:
        return None
    if against_the_light(row):
        size = _num(row, "light.angular_diameter_deg")
        if size is not None:
            return f"the light's {size:g}° disc"
        radius = _num(row, "light.radius")
        return "the light's own size" if radius is None else f"the light's sphere, radius {radius:g}"
    old = _num(row, "reference.soft_aperture_deg")
    return (f"an older reference, a {old:g}° cone of CVCTS's aperture" if old is not None
            else "an older reference of unknown aperture")


def _fmt(value: float | None, digits: int = 3) -> str:
    if value is None:
        return "–"
    if value != 0 and (abs(value) >= 10 ** 6 or abs(value) < 10 ** -3):
        return f"{value:.{digits}g}"
    if abs(value) >= 10 ** digits:
        return f"{value:,.0f}"
    return f"{value:.{digits}g}"


def _fmt_pct(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:.2f}%"


def _fmt_ratio(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}×"


def _ratio(ours: float | None, theirs: float | None) -> float | None:
    if ours is None or theirs is None or theirs == 0:
        return None
    return ours / theirs


def _label(row: Mapping) -> str:
    return str(row.get("method_label") or row.get("method"))


def _scene_name(row: Mapping) -> str:
    """The scene's name in the report (set on the report's own row copies), else its name."""
    return str(row.get("_scene") or row.get("scene"))


def _renderer(row: Mapping) -> str:
    return str(row.get("gl_renderer") or "unknown renderer")


def _ok(rows: Iterable[Mapping]) -> list[Mapping]:
    return [r for r in rows if r.get("status") == "ok"]


def _unique(values: Iterable) -> list:
    """The distinct values in order of first appearance (as ``in`` on a list tells them apart),
    in one pass: a set for hashable values, a list scan only for unhashable ones."""
    out: list = []
    seen: set = set()
    odd: list = []
    for v in values:
        try:
            if v in seen:
                continue
            seen.add(v)
        except TypeError:   # a list or a dict: compared by ==
            if v in odd:
                continue
            odd.append(v)
        out.append(v)
    return out


class _Grouped:
    """Rows by ``key(row)`` in order of first appearance, equal keys together (by ``==``, as a
    list comprehension comparing ``key(r) == k`` would group them), built in one pass."""

    def __init__(self, rows: Iterable[Mapping], key):
        self.keys: list = []
        self.buckets: list[list[Mapping]] = []
        self._index: dict = {}
        self._odd: list[tuple[Any, int]] = []
        for r in rows:
            self._find(key(r), create=True)[1].append(r)

    def _find(self, k: Any, create: bool = False) -> tuple[int | None, list[Mapping]]:
        try:
            i = self._index.get(k)
            if i is None and create:
                i = self._index[k] = len(self.keys)
        except TypeError:   # unhashable
            i = next((j for other, j in self._odd if other == k), None)
            if i is None and create:
                i = len(self.keys)
                self._odd.append((k, i))
        if i is None:
            return None, []
        if i == len(self.keys):
            self.keys.append(k)
            self.buckets.append([])
        return i, self.buckets[i]

    def find(self, k: Any) -> tuple[int | None, list[Mapping]]:
        """(index, rows) of key ``k``; (None, []) when no row has it."""
        return self._find(k)

    def __len__(self) -> int:
        return len(self.keys)

    def items(self) -> list[tuple[Any, list[Mapping]]]:
        return list(zip(self.keys, self.buckets))


def _value_key(value: Any) -> Any:
    """A hashable stand-in for ``json.dumps(value, sort_keys=True, default=str)``: two values
    get equal keys exactly when they get equal texts, without encoding the common scalars."""
    kind = type(value)
    if kind is str or kind is int or kind is bool or value is None:
        return kind, value
    if kind is float:
        return kind, float.__repr__(value)   # json writes a float by its repr (nan: NaN)
    text = json.dumps(value, sort_keys=True, default=str)
    try:
        back = json.loads(text)
    except ValueError:
        return "json", text
    if type(back) in (str, int, bool, float) or back is None:
        return _value_key(back)   # a text that is a scalar's: that scalar's key
    return "json", text


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) \
            and not isinstance(a, bool) and not isinstance(b, bool):
        return float(a) == float(b)
    return a == b


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "_", text).strip("_")[:40] or "x"


def _value_text(value: Any) -> str:
    if isinstance(value, float):
        return _fmt(value)
    if isinstance(value, list):
        return "[" + ", ".join(_value_text(v) for v in value) + "]"
    return str(value)


def _pass_figures(rows: Iterable[Mapping]) -> list[str]:
    """The per-pass figures the rows carry (``F`` of ``F_mean``), G-buffer and totals left out."""
    names = _unique(k[:-len("_mean")] for r in rows for k in r
                    if k.endswith("_ms_mean") and r.get(k) is not None)
    return [n for n in names if n not in TOTAL_FIGURES and n != GBUFFER]


def _finding(kind: str, text: str, scene: str | None = None, **data) -> dict:
    return {"kind": kind, "scene": scene, "text": text, **data}


@dataclass(frozen=True)
class Quality:
    column: str
    label: str
    higher_is_better: bool
    percent: bool

    def fmt(self, value: float | None) -> str:
        if value is None:
            return "–"
        return _fmt_pct(value) if self.percent else f"{value:.3f}"

    @property
    def axis(self) -> str:
        return (f"{self.label} (% of evaluated pixels)" if self.percent
                else f"{self.label} (fraction, higher is better)")


QUALITIES = (Quality("metric.iou", "IoU", True, False),
             Quality("metric.false_lit", "false-lit area", False, True),
             Quality("metric.mismatch_away_from_edges", "mismatch away from edges", False, True))
IOU, FALSE_LIT, MISMATCH_AWAY = QUALITIES


@dataclass(frozen=True)
class Cost:
    column: str
    label: str
    unit: str
    log: bool

    def fmt(self, value: float | None) -> str:
        return f"{_fmt(value, 3)} {self.unit}"


MEMORY = Cost(MEMORY_COST, "memory (theoretical)", "MB", True)
TIME = Cost(TIME_COST, "GPU time per frame (mean)", "ms", False)
