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
- an image gallery of the points whose records name an ``images_dir``;
- findings: sentences generated from the numbers (:func:`compute_findings`).

The baseline "default point" of a method (the CSM point that CVCTS points are held against) is,
in this order: a record whose ``point_name`` (a grid's named point) is ``default``/``defaults``;
else a record whose settings equal the method module's ``DEFAULT_POINT`` (for ``[csm]``:
resolution 2048, 4 cascades, pcf3), the one with the fewest overrides first; else a record whose
``point`` overrides nothing of the method's own section. When none qualifies the finding says so.

The report is linear in the number of records: what a label, a series key or a budget needs of
a group of rows is computed once per group (:class:`PointLabels`), never per row.
"""

from __future__ import annotations

import base64
import bisect
import csv
import datetime
import functools
import io
import json
import math
import os
import re
import stat
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import files
from .errors import CvctsError
from .records import STATUSES, latest_rows, read_records

__all__ = ["build_report", "add_report_parser", "load_record_sets", "RecordSet",
           "pareto_front", "compute_findings", "thesis_comparison_rows", "timings_meaningful",
           "default_point", "method_sections", "THESIS_TABLES",
           "THESIS_TEXTURE_TABLE"]

#: The thesis's published tables (a checkout has them; an installed wheel may not).
THESIS_TABLES = Path(__file__).resolve().parents[1] / "reference" / "thesis_tables.csv"
THESIS_TEXTURE_TABLE = THESIS_TABLES.with_name("thesis_voxel_texture_size.csv")

#: Fixed colour cycle (by method, in order of first appearance) and marker cycle (by renderer).
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
          "#17becf")
MARKERS = ("o", "s", "^", "D", "v", "P", "X")

TIME_COST = "total_draw_gpu_ms_mean"
MEMORY_COST = "memory_theoretical_mb"
GBUFFER = "deferred_rendering_ms"
#: Whole-frame figures: never a per-pass segment.
TOTAL_FIGURES = ("total_draw_gpu_ms", "shadow_method_gpu_ms", "total_draw_cpu_ms")
COMMON_SECTIONS = frozenset({"camera", "light", "render", "timing"})
NOT_SETTINGS = frozenset({"metric", "reference"})
DEFAULT_PRESETS = ("default", "defaults")


def _registry():
    from . import methods   # no GL: method modules import moderngl only inside their methods

    return methods


def _method_defaults(method: str) -> dict[str, Any]:
    """The settings that make a point ``method``'s default (its module's ``DEFAULT_POINT``)."""
    reg = _registry()
    return reg.default_point(method) if method in reg.REGISTRY else {}


def _scaling_powers() -> dict[str, tuple[int, str]]:
    """Setting column -> (power, how it reads), from each method's ``SCALING``."""
    reg = _registry()
    out = {}
    for name in reg.method_names():
        found = reg.scaling(name)
        if found is not None:
            out[found[0]] = (found[1], found[2])
    return out


SCALING_KEYS = ("resolution", "cascade_count", "cascade_size")
MAX_GALLERY_BYTES = 48 * 2**20
MAX_BARS = 60
SOFTWARE_WHY = ("timer queries of a software renderer such as Mesa's llvmpipe are meaningless "
                "(its first one returned 2^32 ns), so its times are never used as cost")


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


# ---------------------------------------------------------------------------------------------
# Reading records


@dataclass
class RecordSet:
    """The records of one file; ``rows`` carry ``_set`` (index) and ``_dir`` (the file's folder,
    which ``images_dir`` is relative to)."""

    source: Path
    rows: list[dict] = field(default_factory=list)


def _stat(path: Path, key: str, missing: str) -> os.stat_result:
    try:
        return os.stat(path)
    except FileNotFoundError:
        raise CvctsError(path, key, missing) from None
    except (OSError, ValueError) as exc:   # a link loop, no permission, a NUL byte
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise CvctsError(path, key, f"cannot read: {reason}") from None


def _records_file(path: Path) -> Path:
    """The records file an input names: a regular file, or a folder's ``records.jsonl`` (a
    regular file). Anything else (missing, a FIFO, a device, a directory where the records file
    should be) is one :class:`CvctsError`, checked before anything is opened."""
    st = _stat(path, "-", "no such file or folder")
    if stat.S_ISDIR(st.st_mode):
        inner = path / "records.jsonl"
        if not os.path.lexists(inner):
            raise CvctsError(path, "records.jsonl", "folder holds no records.jsonl")
        inner_st = _stat(inner, "-", "is a link to nothing (no such file)")
        if not stat.S_ISREG(inner_st.st_mode):
            raise CvctsError(inner, "-", f"is {files.mode_name(inner_st.st_mode)}, expected a "
                                         "records file (a regular file)")
        return inner
    if not stat.S_ISREG(st.st_mode):
        raise CvctsError(path, "-", f"is {files.mode_name(st.st_mode)}, expected a records "
                                    "file or a sweep folder")
    return path


def _check_row(path: Path, row: dict) -> None:
    where = f"record {row.get('record_id')}"
    if row.get("status") not in STATUSES:
        raise CvctsError(path, where, f"status must be one of {', '.join(STATUSES)}, "
                                      f"got {row.get('status')!r}")
    for key in ("method", "scene"):
        if row["status"] == "ok" and not isinstance(row.get(key), str):
            raise CvctsError(path, where, f"an ok record needs a text {key!r}")


def load_record_sets(inputs: str | os.PathLike | Sequence[str | os.PathLike]) -> list[RecordSet]:
    """Record files (or sweep folders holding ``records.jsonl``), each read once, one row per
    record id (:func:`latest_rows`). No ok record at all is an error."""
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    inputs = list(inputs)
    if not inputs:
        raise CvctsError("RECORDS", "-", "no record files given")
    sets: list[RecordSet] = []
    seen: set[Path] = set()
    for item in inputs:
        path = _records_file(Path(item))
        if path.resolve() in seen:
            continue
        seen.add(path.resolve())
        rows = read_records(path)
        for row in rows:
            _check_row(path, row)
        index = len(sets)
        sets.append(RecordSet(path, [dict(r, _set=index, _dir=str(path.parent))
                                     for r in latest_rows(rows)]))
    if not any(r["status"] == "ok" for s in sets for r in s.rows):
        raise CvctsError(", ".join(str(i) for i in inputs), "status", "no record with status ok")
    return sets


# ---------------------------------------------------------------------------------------------
# Small helpers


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


def _setting_columns(rows: Iterable[Mapping]) -> list[str]:
    """The ``section.key`` columns of ``rows`` in order of first appearance (rows of one file
    share their columns: each distinct column list is looked at once)."""
    shapes = _unique(tuple(r) for r in rows)
    return _unique(c for shape in shapes for c in _shape_columns(shape))


@functools.lru_cache(maxsize=1024)
def _shape_columns(shape: tuple) -> tuple[str, ...]:
    """The setting columns among one row's column names ``shape``, in its order."""
    return tuple(k for k in shape if "." in k and not k.startswith("_")
                 and k.split(".", 1)[0] not in NOT_SETTINGS)


@functools.lru_cache(maxsize=1024)
def _sorted_columns(shape: tuple, leave_out: frozenset) -> tuple[str, ...]:
    """:func:`_shape_columns` of ``shape`` without ``leave_out``, sorted."""
    return tuple(sorted(c for c in _shape_columns(shape) if c not in leave_out))


def _settings_key(row: Mapping, leave_out: frozenset = frozenset()) -> tuple:
    """``row``'s setting columns but ``leave_out`` with their values, sorted by column: equal
    exactly for rows equal in those settings (values compared as their JSON texts)."""
    return tuple((c, _value_key(row.get(c))) for c in _sorted_columns(tuple(row), leave_out))


def _varying(rows: Sequence[Mapping], columns: Iterable[str]) -> list[str]:
    return [c for c in columns if len({_value_key(r.get(c)) for r in rows}) > 1]


def method_sections(rows: Iterable[Mapping]) -> set[str]:
    """The setting sections a method's rows carry beyond the common ones (its own section)."""
    return {c.split(".", 1)[0] for c in _setting_columns(rows)} - COMMON_SECTIONS


_OVERRIDE_KEY = re.compile(r"(?:^|(?<=\s))([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z0-9_]+)*)=")


def _point_overrides(row: Mapping) -> dict:
    """A record's ``point`` column as ``{dotted path: value}``: JSON text, or the sweep's
    ``path=value path=value`` (values in TOML: ``cvcts.cascade_resolution=256``)."""
    text = row.get("point")
    if isinstance(text, dict):
        return dict(text)
    if not isinstance(text, str) or not text.strip():
        return {}
    if len(text) <= _POINT_CACHE_TEXT:
        return dict(_parsed_point(text))
    return _parse_point(text)


#: Point texts up to this length are parsed once (every section of the report reads them).
_POINT_CACHE_TEXT = 4096


@functools.lru_cache(maxsize=1 << 15)
def _parsed_point(text: str) -> dict:
    return _parse_point(text)


def _parse_point(text: str) -> dict:
    try:
        value = json.loads(text)
        return value if isinstance(value, dict) else {}
    except ValueError:
        pass
    import tomllib

    keys = list(_OVERRIDE_KEY.finditer(text))
    out = {}
    for match, after in zip(keys, keys[1:] + [None]):
        raw = text[match.end():after.start() if after else len(text)].strip()
        try:
            out[match.group(1)] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            out[match.group(1)] = raw
    return out


# ---------------------------------------------------------------------------------------------
# Grouping: scenes, methods, series


@dataclass
class SceneGroup:
    key: tuple
    name: str
    heading: str
    slug: str
    rows: list[Mapping]

    @functools.cached_property
    def labels(self) -> "PointLabels":
        """The point labels of the group's rows (:func:`_point_label` against ``rows``)."""
        return PointLabels(self.rows)


def _scene_groups(ok_rows: Sequence[Mapping]) -> list[SceneGroup]:
    """One group per scene content (name and content hash, in order of first appearance). Of
    several contents under one name (e.g. the vertex experiment's dragon counts) the first keeps
    the plain name, the others add their triangle count (or hash)."""
    grouped = _Grouped(ok_rows, lambda r: (r.get("scene"), r.get("scene_sha256")))
    groups: list[SceneGroup] = []
    names: set[str] = set()
    slugs: set[str] = set()
    for key, rows in grouped.items():
        name = str(key[0])
        if name in names:
            name = f"{key[0]} · {rows[0].get('triangles')} triangles"
        if name in names:
            name = f"{key[0]} [{str(key[1])[:8]}]"
        names.add(name)
        slug = _slug(name)
        while slug in slugs:
            slug += "_"
        slugs.add(slug)
        size = f"{rows[0].get('width_px')}×{rows[0].get('height_px')} px"
        groups.append(SceneGroup(key, name, f"{name} ({size}, {rows[0].get('triangles')} "
                                 f"triangles)", slug, rows))
    return groups


class Palette:
    """Colours by method (first appearance), markers by renderer."""

    def __init__(self, rows: Iterable[Mapping]):
        rows = list(rows)
        self.methods = _unique(r["method"] for r in rows)
        self.renderers = _unique(_renderer(r) for r in rows)

    def color(self, method: str) -> str:
        return COLORS[self.methods.index(method) % len(COLORS)]

    def marker(self, renderer: str) -> str:
        return MARKERS[self.renderers.index(renderer) % len(MARKERS)]


@dataclass
class Series:
    label: str
    color: str
    marker: str
    rows: list[Mapping]


def _series(rows: Sequence[Mapping], palette: Palette) -> list[Series]:
    """One series per method, split by renderer when the rows come from several."""
    split = len({_renderer(r) for r in rows}) > 1
    out = []
    for method in palette.methods:
        mine = [r for r in rows if r["method"] == method]
        if not mine:
            continue
        for renderer in _unique(_renderer(r) for r in mine) if split else [None]:
            part = [r for r in mine if renderer is None or _renderer(r) == renderer]
            label = _label(part[0]) + (f" · {renderer}" if renderer else "")
            out.append(Series(label, palette.color(method),
                              palette.marker(renderer) if renderer else MARKERS[0], part))
    return out


def _value_text(value: Any) -> str:
    if isinstance(value, float):
        return _fmt(value)
    if isinstance(value, list):
        return "[" + ", ".join(_value_text(v) for v in value) + "]"
    return str(value)


def _point_label(row: Mapping, group: Sequence[Mapping]) -> str:
    """What tells ``row`` from the other points of its method in ``group``: its own overrides
    (the ``point`` column, without the method's section prefix); for records without one, the
    settings that vary among its method's rows of its grid. The grid's name leads when
    ``group`` holds several grids of the method.

    One label costs a pass over ``group``; to label many rows of one group, use one
    :class:`PointLabels` (what this computes per method and grid, computed once)."""
    return PointLabels(group).of(row)


@dataclass
class _GridLabels:
    rows: list[Mapping]
    own: set[str]
    varying: list[str] | None = None   # computed when first needed


@dataclass
class _MethodLabels:
    has_point: bool
    grids: _Grouped
    several_grids: bool
    by_grid: dict[int, _GridLabels] = field(default_factory=dict)


class PointLabels:
    """:func:`_point_label` of any row against one group of rows: the group is split by method
    and grid once, and each method's sections, whether it has ``point`` texts and the settings
    that vary within each grid are computed once, so labelling every row of the group is linear
    in its size."""

    def __init__(self, group: Sequence[Mapping]):
        self._methods = _Grouped(group, lambda r: r.get("method"))
        self._info: dict[int, _MethodLabels] = {}

    def _method(self, method: Any) -> _MethodLabels | None:
        index, same_method = self._methods.find(method)
        if index is None:
            return None
        info = self._info.get(index)
        if info is None:
            grids = _Grouped(same_method, lambda r: r.get("grid"))
            info = self._info[index] = _MethodLabels(
                any(r.get("point") for r in same_method), grids, len(grids) > 1)
        return info

    def _grid(self, info: _MethodLabels, grid: Any) -> _GridLabels | None:
        index, mine = info.grids.find(grid)
        if index is None:
            return None
        found = info.by_grid.get(index)
        if found is None:
            found = info.by_grid[index] = _GridLabels(mine, method_sections(mine))
        return found

    def of(self, row: Mapping) -> str:
        """The label of ``row`` (see :func:`_point_label`)."""
        info = self._method(row.get("method"))
        grid = self._grid(info, row.get("grid")) if info is not None else None
        if grid is None:   # a row of a method or grid the group does not hold: alone
            grid = _GridLabels([row], method_sections([row]), [])
        own = grid.own | {str(row.get("method"))}
        if info is not None and info.has_point:
            items = list(_point_overrides(row).items())
            empty = "scene settings"
        else:
            if grid.varying is None:
                grid.varying = _varying(grid.rows, _setting_columns(grid.rows))
            items = [(c, row.get(c)) for c in grid.varying]
            empty = "its one point" if len(grid.rows) == 1 else "common settings"
        parts = []
        for path, value in items:
            section, _, key = path.partition(".")
            parts.append(f"{key if section in own and key else path}={_value_text(value)}")
        text = ", ".join(parts)
        if row.get("point_name"):
            text = f"point {row['point_name']}" + (f", {text}" if text else "")
        if info is not None and info.several_grids and row.get("grid"):
            text = f"{row['grid']}" + (f": {text}" if text else "")
        return text or empty


# ---------------------------------------------------------------------------------------------
# Pareto fronts and findings


def pareto_front(costs: Sequence[float | None], values: Sequence[float | None], *,
                 maximize: bool = True) -> list[int]:
    """Indices of the points that no cheaper-or-equal point beats, in increasing cost.

    A point is on the front when its value is strictly better than that of every point of lower
    or equal cost (of equal cost and value, only the first is kept). Points with a missing or
    non-finite cost or value are left out.
    """
    points = [(float(c), float(v), i) for i, (c, v) in enumerate(zip(costs, values))
              if c is not None and v is not None and math.isfinite(c) and math.isfinite(v)]
    sign = -1.0 if maximize else 1.0
    points.sort(key=lambda p: (p[0], sign * p[1], p[2]))
    front: list[int] = []
    best = None
    for _, value, index in points:
        if best is None or (value > best if maximize else value < best):
            front.append(index)
            best = value
    return front


def _finding(kind: str, text: str, scene: str | None = None, **data) -> dict:
    return {"kind": kind, "scene": scene, "text": text, **data}


def _best(rows: Sequence[Mapping], quality: Quality) -> Mapping | None:
    scored = [r for r in rows if _num(r, quality.column) is not None]
    if not scored:
        return None
    key = (lambda r: _num(r, quality.column))
    return max(scored, key=key) if quality.higher_is_better else min(scored, key=key)


def _budget_findings(group: SceneGroup, rows: Sequence[Mapping], cost: Cost, kind: str,
                     where: str = "") -> list[dict]:
    """Walk the budgets of the IoU front of all methods together: who wins at each budget."""
    rows = [r for r in rows if _positive(r, cost.column) is not None
            and _num(r, IOU.column) is not None]
    if not rows:
        return []
    front = [rows[i] for i in pareto_front([_num(r, cost.column) for r in rows],
                                           [_num(r, IOU.column) for r in rows])]
    by_method = _Grouped(rows, lambda r: r["method"])
    methods = by_method.keys
    within = {i: _BestWithin(mine, cost.column) for i, mine in enumerate(by_method.buckets)}
    labels = group.labels
    details = []
    for point in front:
        budget = _num(point, cost.column)
        others = []
        for i, method in enumerate(methods):
            if method == point["method"]:
                continue
            best = within[i].best(budget)
            others.append(f"no {_label(by_method.buckets[i][0])} point fits" if best is None else
                          f"the best {_label(best)} point reaches "
                          f"{IOU.fmt(_num(best, IOU.column))} ({labels.of(best)}"
                          f", {cost.fmt(_num(best, cost.column))})")
        text = (f"{group.name}{where}: at ≤ {cost.fmt(budget)} the best IoU is {_label(point)}'s "
                f"{IOU.fmt(_num(point, IOU.column))} ({labels.of(point)})"
                + (f"; {'; '.join(others)}" if others else "") + ".")
        details.append(_finding(kind, text, group.name, method=point["method"],
                                budget=budget, unit=cost.unit, iou=_num(point, IOU.column)))
    return [_budget_summary(group, front, cost, kind, where)] + details


class _BestWithin:
    """The best-IoU row among ``rows`` whose cost is at most a budget (as :func:`_best` of
    those rows: of equal IoU, the first in ``rows``), for many budgets: the rows sorted by cost
    once, with the best of every prefix."""

    def __init__(self, rows: Sequence[Mapping], column: str):
        order = sorted(range(len(rows)), key=lambda i: _num(rows[i], column))
        self.costs = [_num(rows[i], column) for i in order]
        self.prefix: list[Mapping] = []
        best, best_i, best_v = None, -1, -math.inf
        for i in order:
            value = _num(rows[i], IOU.column)
            if best is None or value > best_v or (value == best_v and i < best_i):
                best, best_i, best_v = rows[i], i, value
            self.prefix.append(best)

    def best(self, budget: float) -> Mapping | None:
        n = bisect.bisect_right(self.costs, budget)
        return self.prefix[n - 1] if n else None


def _label_of(rows: Sequence[Mapping], method: str) -> str:
    return next(_label(r) for r in rows if r["method"] == method)


def _budget_summary(group: SceneGroup, front: Sequence[Mapping], cost: Cost, kind: str,
                    where: str) -> dict:
    runs: list[tuple[str, str, float, float]] = []   # method, label, first and last budget
    for point in front:
        budget = _num(point, cost.column)
        if runs and runs[-1][0] == point["method"]:
            runs[-1] = runs[-1][:3] + (budget,)
        else:
            runs.append((point["method"], _label(point), budget, budget))
    parts = []
    for i, (_, label, first, last) in enumerate(runs):
        span = (f"from {cost.fmt(first)} on" if i == len(runs) - 1
                else cost.fmt(first) if first == last
                else f"{cost.fmt(first)} to {cost.fmt(last)}")
        parts.append(f"{label} ({span})")
    text = (f"{group.name}{where}, by {cost.label}: the best IoU within a budget comes from "
            + ", then ".join(parts) + f"; below {cost.fmt(runs[0][2])} no point fits.")
    return _finding(kind + "_summary", text, group.name,
                    winners=[{"method": m, "from": a, "to": b} for m, _, a, b in runs])


def default_point(rows: Sequence[Mapping], method: str) -> tuple[Mapping | None, str]:
    """The default point of ``method`` among ``rows`` (see the module notes) and the rule that
    chose it; (None, reason) when there is none."""
    mine = [r for r in _ok(rows) if r.get("method") == method
            and _num(r, IOU.column) is not None and _num(r, MISMATCH_AWAY.column) is not None]
    if not mine:
        return None, f"no scored {method} point"
    by_name = [r for r in mine if str(r.get("point_name") or "").lower() in DEFAULT_PRESETS]
    if by_name:
        return by_name[0], f"point {by_name[0]['point_name']!r}"
    defaults = _method_defaults(method)
    from .records import ADDED_SETTINGS

    # a record from before a setting was added ran at the setting's earlier behaviour
    equal = [r for r in mine if defaults
             and all(_same(r.get(k, ADDED_SETTINGS.get(k)), v) for k, v in defaults.items())]
    if equal:
        best = min(equal, key=lambda r: len(_point_overrides(r)))
        return best, ", ".join(f"{k.split('.', 1)[1]}={v}" for k, v in defaults.items())
    own = method_sections(mine)
    plain = [r for r in mine
             if not any(k.split(".", 1)[0] in own for k in _point_overrides(r))]
    if plain:
        return plain[0], "no override of its own settings"
    wanted = ", ".join(f"{k.split('.', 1)[1]}={v}" for k, v in defaults.items())
    return None, (f"no {method} point is a default point (none is named 'default'"
                  + (f", the default settings {wanted}" if wanted else "")
                  + " or no override of its own settings)")


def _default_match_findings(group: SceneGroup) -> list[dict]:
    """The cheapest point of each other method that matches or beats the baseline's default."""
    baseline_method = _registry().BASELINE
    baseline, rule = default_point(group.rows, baseline_method)
    others = [m for m in _unique(r["method"] for r in group.rows) if m != baseline_method]
    if baseline is None:
        if not others or not any(r["method"] == baseline_method for r in group.rows):
            return []
        label = _label_of(group.rows, baseline_method)
        text = (f"{group.name}: {rule.replace(baseline_method, label, 1)}, so no other "
                f"method's point is held against {label}'s default.")
        return [_finding("default_match", text, group.name, method=None, match=None)]
    b_iou, b_mis = _num(baseline, IOU.column), _num(baseline, MISMATCH_AWAY.column)
    ref = (f"{_label(baseline)}'s default point ({rule}: IoU {IOU.fmt(b_iou)}, mismatch away "
           f"from edges {MISMATCH_AWAY.fmt(b_mis)}, {MEMORY.fmt(_num(baseline, MEMORY_COST))})")
    out = []
    for method in others:
        mine = [r for r in group.rows if r["method"] == method
                and _num(r, IOU.column) is not None and _num(r, MISMATCH_AWAY.column) is not None]
        if not mine:
            continue
        label = _label(mine[0])
        good = [r for r in mine if _num(r, IOU.column) >= b_iou
                and _num(r, MISMATCH_AWAY.column) <= b_mis]
        if not good:
            out.append(_no_match_finding(group, mine, label, ref, method))
            continue
        cheapest = min(good, key=lambda r: (_positive(r, MEMORY_COST) or math.inf,
                                            -_num(r, IOU.column)))
        text = (f"{group.name}: the cheapest {label} point that matches or beats {ref} is "
                f"{group.labels.of(cheapest)} at {MEMORY.fmt(_num(cheapest, MEMORY_COST))}"
                f" (IoU {IOU.fmt(_num(cheapest, IOU.column))}, mismatch away from edges "
                f"{MISMATCH_AWAY.fmt(_num(cheapest, MISMATCH_AWAY.column))})"
                + _fastest_match(good, baseline) + f"; {len(good)} of {len(mine)} {label} "
                f"points match.")
        out.append(_finding("default_match", text, group.name, method=method,
                            match=cheapest.get("record_id"),
                            memory_mb=_num(cheapest, MEMORY_COST)))
    return out


def _no_match_finding(group: SceneGroup, mine: Sequence[Mapping], label: str, ref: str,
                      method: str) -> dict:
    best, lowest = _best(mine, IOU), _best(mine, MISMATCH_AWAY)
    text = (f"{group.name}: no {label} point matches or beats {ref}; the best {label} IoU is "
            f"{IOU.fmt(_num(best, IOU.column))} ({group.labels.of(best)}), its lowest "
            f"mismatch away from edges {MISMATCH_AWAY.fmt(_num(lowest, MISMATCH_AWAY.column))}.")
    return _finding("default_match", text, group.name, method=method, match=None)


def _fastest_match(good: Sequence[Mapping], baseline: Mapping) -> str:
    if not timings_meaningful(baseline) or _positive(baseline, TIME_COST) is None:
        return ""
    timed = [r for r in good if timings_meaningful(r) and _renderer(r) == _renderer(baseline)
             and _positive(r, TIME_COST) is not None]
    if not timed:
        return ""
    fastest = min(timed, key=lambda r: _num(r, TIME_COST))
    return (f"; the fastest such point on {_renderer(baseline)} takes "
            f"{TIME.fmt(_num(fastest, TIME_COST))} against the default's "
            f"{TIME.fmt(_num(baseline, TIME_COST))}")


def _pass_figures(rows: Iterable[Mapping]) -> list[str]:
    """The per-pass figures the rows carry (``F`` of ``F_mean``), G-buffer and totals left out."""
    names = _unique(k[:-len("_mean")] for r in rows for k in r
                    if k.endswith("_ms_mean") and r.get(k) is not None)
    return [n for n in names if n not in TOTAL_FIGURES and n != GBUFFER]


def _mean(values: list[float]) -> float:
    """``np.mean`` of ``values`` as a float (one value: itself, exactly, without numpy)."""
    import numpy as np

    return float(values[0]) if len(values) == 1 else float(np.mean(values))


def _loglog_slope(rows: Sequence[Mapping], x_col: str, y_col: str,
                  series_key) -> tuple[float, int, list[float]] | None:
    """A common log-log slope of ``y`` against ``x`` over series of rows of equal
    ``series_key(row)`` (a within-series fit: each series keeps its own intercept); None below
    two distinct x in any series."""
    import numpy as np

    groups: dict[str, dict[float, list[float]]] = {}
    for r in rows:
        x, y = _positive(r, x_col), _positive(r, y_col)
        if x is None or y is None:
            continue
        groups.setdefault(series_key(r), {}).setdefault(x, []).append(y)
    dx, dy, xs, used = [], [], set(), 0
    for points in groups.values():
        if len(points) < 2:
            continue
        lx = np.log([x for x in points])
        ly = np.log([_mean(v) for v in points.values()])
        dx += list(lx - lx.mean())
        dy += list(ly - ly.mean())
        xs |= set(points)
        used += 1
    den = float(np.dot(dx, dx)) if dx else 0.0
    if den <= 0:
        return None
    return float(np.dot(dx, dy)) / den, used, sorted(xs)


def _linear_slope(rows: Sequence[Mapping], x_col: str, y_col: str,
                  series_key) -> tuple[float, float] | None:
    """A common straight-line slope of ``y`` against ``x`` over series as in
    :func:`_loglog_slope` (each series its own intercept), and the fit's R² over the series'
    deviations from their means. Series with fewer than two distinct x are left out; None when
    no series has two."""
    import numpy as np

    groups: dict[str, dict[float, list[float]]] = {}
    for r in rows:
        x, y = _positive(r, x_col), _positive(r, y_col)
        if x is not None and y is not None:
            groups.setdefault(series_key(r), {}).setdefault(x, []).append(y)
    dx, dy = [], []
    for points in groups.values():
        if len(points) < 2:
            continue
        xs = np.array(list(points), np.float64)
        ys = np.array([_mean(v) for v in points.values()])
        dx += list(xs - xs.mean())
        dy += list(ys - ys.mean())
    dx, dy = np.asarray(dx), np.asarray(dy)
    den = float(np.dot(dx, dx)) if len(dx) else 0.0
    if den <= 0:
        return None
    slope = float(np.dot(dx, dy)) / den
    total = float(np.dot(dy, dy))
    r2 = 1.0 - float(np.sum((dy - slope * dx) ** 2)) / total if total > 0 else 1.0
    return slope, r2


def _series_key(row: Mapping, x_col: str, rows: Sequence[Mapping], *,
                has_point: bool | None = None, columns: Sequence[str] | None = None) -> str:
    """What must be equal for two points to lie on one scaling series against ``x_col``: the
    grid, render size and the point's own overrides other than ``x_col`` (from ``point``; for
    records without one, every setting column other than ``x_col``), and the scene's content
    unless ``x_col`` is ``triangles`` (whose points differ by scene or object copies).

    ``has_point`` (whether any of ``rows`` has a ``point``) and ``columns``
    (``_setting_columns(rows)``) are what the key needs of ``rows``: pass them when keying every
    row of ``rows``, so that is not a pass over ``rows`` per row."""
    if has_point is None:
        has_point = any(r.get("point") for r in rows)
    if has_point:
        own = {k: v for k, v in _point_overrides(row).items() if k != x_col
               and not (x_col == "triangles" and k.startswith("objects."))}
        key: list = [row.get("grid"), row.get("width_px"), row.get("height_px"), own]
    else:
        columns = _setting_columns(rows) if columns is None else columns
        key = [row.get(c) for c in columns if c != x_col
               and not (x_col == "triangles" and c.startswith(("camera.", "light.")))]
    if x_col != "triangles":
        key += [row.get("scene"), row.get("scene_sha256")]
    return json.dumps(key, sort_keys=True, default=str)


def _scaling_sentence(label: str, renderer: str, figure: str, x_col: str,
                      fit: tuple[float, int, list[float]]) -> str:
    slope, groups, xs = fit
    power, reads = _scaling_powers().get(x_col, (1, x_col.split(".", 1)[-1]))
    name = x_col.split(".", 1)[-1]
    shown = round(slope / power, 2) + 0.0   # + 0.0: never "-0.00"
    trend = "is flat in" if abs(shown) < 0.05 else "grows with" if shown > 0 else "falls with"
    return (f"On {renderer}, {label} {figure.removesuffix('_ms').replace('_', ' ')} time {trend} "
            f"{reads}: log-log slope {shown:.2f} ({len(xs)} values from {_fmt(xs[0])} to "
            f"{_fmt(xs[-1])}, {groups} series of otherwise equal settings); doubling {name} "
            f"multiplies it by {2 ** slope:.2f}.")


def _scaling_findings(ok_rows: Sequence[Mapping]) -> list[dict]:
    timed = [r for r in ok_rows if timings_meaningful(r)]
    if not timed:
        return [_finding("note", "Pass-time scaling is omitted: every record comes from a "
                         f"software renderer; {SOFTWARE_WHY}.")]
    out = []
    for renderer in _unique(_renderer(r) for r in timed):
        for method in _unique(r["method"] for r in timed):
            rows = [r for r in timed if _renderer(r) == renderer and r["method"] == method]
            settings = _setting_columns(rows)
            variables = [c for c in _varying(rows, settings)
                         if c.split(".", 1)[-1].endswith(SCALING_KEYS)
                         and all(_num(r, c) is not None for r in rows)] + ["triangles"]
            has_point = any(r.get("point") for r in rows)
            pass_figures = _pass_figures(rows)
            for x_col in variables:
                figures = pass_figures + ([GBUFFER] if x_col == "triangles" else [])
                keys = {id(r): _series_key(r, x_col, rows, has_point=has_point, columns=settings)
                        for r in rows} if figures else {}
                series_key = (lambda r, keys=keys: keys[id(r)])
                for figure in figures:
                    fit = _loglog_slope(rows, x_col, f"{figure}_mean", series_key)
                    if fit is None:
                        continue
                    text = _scaling_sentence(_label(rows[0]), renderer, figure, x_col, fit)
                    extra = {}
                    line = (_linear_slope(rows, x_col, f"{figure}_mean", series_key)
                            if x_col == "triangles" else None)
                    if line is not None:
                        per_million = line[0] * 1e6
                        text += (f" A straight line through the same points: {per_million:.3g} "
                                 f"ms per million triangles (R² {line[1]:.3f}).")
                        extra = {"ms_per_million_triangles": per_million, "linear_r2": line[1]}
                    out.append(_finding(
                        "scaling", text, method=method, renderer=renderer, figure=figure,
                        variable=x_col, slope=fit[0] / _scaling_powers().get(x_col, (1,))[0],
                        **extra))
    if len(timed) < len(ok_rows):
        out.append(_finding("note", f"{len(ok_rows) - len(timed)} records from software renderers"
                            f" are left out of the scaling sentences; {SOFTWARE_WHY}."))
    return out


def compute_findings(rows: Iterable[Mapping]) -> list[dict]:
    """Every finding of the report, as plain data: ``kind``, ``scene`` (or None), ``text`` (a
    sentence generated from the numbers) and the figures behind it."""
    ok_rows = _ok(rows)
    out: list[dict] = []
    for group in _scene_groups(ok_rows):
        if len({r["method"] for r in group.rows}) < 2:
            continue    # nothing to compare: who dominates needs two methods
        out += _budget_findings(group, group.rows, MEMORY, "memory_budget")
        timed = [r for r in group.rows if timings_meaningful(r)]
        for renderer in _unique(_renderer(r) for r in timed):
            out += _budget_findings(group, [r for r in timed if _renderer(r) == renderer], TIME,
                                    "time_budget", f" on {renderer}")
        if len(timed) < len(group.rows):
            out.append(_finding("note", f"{group.name}: time budgets leave out "
                                f"{len(group.rows) - len(timed)} records from software renderers;"
                                f" {SOFTWARE_WHY}.", group.name))
        out += _default_match_findings(group)
    return out + _path_findings(ok_rows) + _scaling_findings(ok_rows)


# ---------------------------------------------------------------------------------------------
# The two paths: the thesis's passes against the optimized ones

PATHS = ("thesis", "optimized")
PATH_TOTALS = ("total_draw_gpu_ms", "shadow_method_gpu_ms")


def path_pairs(rows: Iterable[Mapping]) -> list[tuple[Mapping, Mapping]]:
    """``(thesis record, optimized record)`` pairs of one point measured on both paths: the same
    scene content, size, method, renderer, driver and host (one machine: times from two
    machines of one model are not paired), equal in every setting outside the keys the
    presets set (:func:`cvcts_eval.methods.preset_keys`), and each record's preset keys at its
    path's values (:func:`cvcts_eval.methods.path_settings`: a record with a skip switched off
    by hand is on neither path). The first optimized record of a point is its partner."""
    from .methods import REGISTRY, path_settings, preset_keys

    ok_rows = _ok(rows)
    pairs = []
    for method in [m for m in _unique(r.get("method") for r in ok_rows) if m in REGISTRY]:
        mine = [r for r in ok_rows if r["method"] == method]
        keys = preset_keys(method)
        on = {p: path_settings(method, p) for p in PATHS}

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
    from .methods import preset_keys

    pairs = path_pairs(ok_rows)
    timed = [(t, o) for t, o in pairs if timings_meaningful(t) and timings_meaningful(o)]
    figures = list(PATH_TOTALS) + _pass_figures([r for pair in timed for r in pair])
    lines = []
    for thesis, optimized in timed:
        keys = preset_keys(thesis["method"])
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
                     f"{SOFTWARE_WHY}.")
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


# ---------------------------------------------------------------------------------------------
# The thesis's tables


@dataclass(frozen=True)
class ThesisExperiment:
    name: str
    thesis_rows: str        # the thesis CSV's ``experiment`` it is matched against
    column: str | None      # our swept setting (None: matched otherwise)
    setting: str            # the thesis CSV's ``setting`` word
    title: str
    tables: str
    figure: str | None
    log_x: bool = False


THESIS_EXPERIMENTS = (
    ThesisExperiment("cascade_count", "cascade_count", "cvcts.cascade_count", "count",
                     "Cascade count", "Tables 4.1 (memory) and 4.2 (times)", "Figure 4.2"),
    ThesisExperiment("cascade_size", "cascade_size", "cvcts.cascade_size", "size",
                     "Cascade size (side of Cascade_1)", "Table 4.3", "Figure 4.4", True),
    ThesisExperiment("cascade_resolution", "cascade_resolution", "cvcts.cascade_resolution",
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
THESIS_CVCTS = ("cascade_count", "cascade_size", "cascade_resolution")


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
    return {k: _num(row, f"cvcts.{k}") for k in THESIS_CVCTS}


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
    same = [t for t in candidates if all(float(t[k]) == ours[k] for k in THESIS_CVCTS)]
    return same[0] if same else next((t for t in candidates if float(t["value"]) == 3), None)


def _swept_value(row: Mapping, exp: ThesisExperiment) -> Any:
    if exp.column is not None:
        return row.get(exp.column)
    if exp.name == "vertices":
        return row.get("vertices")
    return ""


def thesis_comparison_rows(rows: Iterable[Mapping], columns: Sequence[str]) -> list[dict]:
    """Our CVCTS records of the thesis experiments in the thesis CSV's ``columns`` (plus
    ``renderer``, ``triangles``, ``preset``, ``point_name``): one row per record, our figures in
    its places (``value`` is the swept value: count, size, resolution, or our vertex count)."""
    ok_rows = [r for r in _ok(rows) if r.get("thesis_experiment")
               and r.get("method") == _registry().SUBJECT]
    by_name = {e.name: e for e in THESIS_EXPERIMENTS}
    out = []
    for r in ok_rows:
        name = r["thesis_experiment"]
        exp = by_name.get(name)
        setting = exp.setting if exp else "texture_resolution" if name == "texture_size" else name
        value = _swept_value(r, exp) if exp else r.get("cvcts.cascade_resolution")
        ours = {"experiment": name, "setting": setting, "value": value,
                "cascade_count": r.get("cvcts.cascade_count"),
                "cascade_size": r.get("cvcts.cascade_size"),
                "cascade_resolution": r.get("cvcts.cascade_resolution"),
                "vertices": r.get("vertices"), "memory_mb": r.get(MEMORY_COST)}
        ours |= {f: r.get(f"{f}_mean") for f in THESIS_FIGURES}
        line = {c: ours.get(c) for c in columns}
        line |= {"renderer": r.get("gl_renderer"), "triangles": r.get("triangles"),
                 "preset": r.get("preset"), "point_name": r.get("point_name")}
        out.append(line)
    return out


def _ratio(ours: float | None, theirs: float | None) -> float | None:
    if ours is None or theirs is None or theirs == 0:
        return None
    return ours / theirs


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
            if any(float(match[k]) != ours_set[k] for k in THESIS_CVCTS) else "")
    return {"value": _table_value(r, exp, ranks), "note": note, "cells": cells,
            "settings": "{} × {} at {}³".format(*[_fmt(ours_set[k]) for k in THESIS_CVCTS])}


def _thesis_table(exp: ThesisExperiment, rows: Sequence[Mapping], thesis: Sequence[dict],
                  ranks: Mapping[float, int]) -> dict | None:
    """Our rows of one experiment beside the thesis's, one block per scene and renderer."""
    mine = [r for r in rows if r.get("thesis_experiment") == exp.name
            and r.get("method") == _registry().SUBJECT]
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
        res, size = _num(r, "cvcts.cascade_resolution"), _num(r, "cvcts.cascade_size")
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


# ---------------------------------------------------------------------------------------------
# Plots


@dataclass
class Plot:
    name: str       # file name in the report folder
    title: str
    data: bytes = field(repr=False)

    @property
    def uri(self) -> str:
        return "data:image/png;base64," + base64.b64encode(self.data).decode("ascii")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _mpl(text: Any) -> str:
    """User text for matplotlib: no mathtext."""
    return str(text).replace("$", r"\$")


def _save(fig, name: str, title: str) -> Plot:
    plt = _pyplot()
    buf = io.BytesIO()
    try:
        with warnings.catch_warnings():   # a layout that does not fit is still a plot
            # (matplotlib names the caller as the warning's module, hence no module filter)
            warnings.filterwarnings("ignore", category=UserWarning)
            fig.savefig(buf, format="png", dpi=96)
    finally:
        plt.close(fig)
    return Plot(name, title, buf.getvalue())


def _plain_log_ticks(axis) -> None:
    """Log-axis ticks as plain numbers (0.75, 16, 384), not powers of ten."""
    from matplotlib.ticker import FuncFormatter

    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(FuncFormatter(lambda v, _: ""))


def _accuracy_plot(group: SceneGroup, series: Sequence[Series], cost: Cost, name: str) -> Plot:
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(QUALITIES), figsize=(5.0 * len(QUALITIES), 4.2),
                             squeeze=False, layout="constrained")
    for ax, quality in zip(axes[0], QUALITIES):
        scale = 100.0 if quality.percent else 1.0
        for s in series:
            pts = [(_positive(r, cost.column), _num(r, quality.column)) for r in s.rows]
            pts = [(c, v * scale) for c, v in pts if c is not None and v is not None]
            if not pts:
                continue
            ax.scatter([p[0] for p in pts], [p[1] for p in pts], color=s.color, marker=s.marker,
                       alpha=0.75, label=_mpl(s.label), zorder=3)
            front = [pts[i] for i in pareto_front([p[0] for p in pts], [p[1] for p in pts],
                                                  maximize=quality.higher_is_better)]
            ax.step([p[0] for p in front], [p[1] for p in front], where="post", color=s.color,
                    linewidth=1.5, zorder=2)
        if cost.log:
            ax.set_xscale("log")
            _plain_log_ticks(ax.xaxis)
        if quality.percent:
            # errors span 0.01% to tens of % (a start bias that self-shadows): linear below 0.1%,
            # logarithmic above, so one outlier does not flatten every other point
            ax.set_yscale("symlog", linthresh=0.1, linscale=0.5)
            ax.set_ylim(bottom=0)
        ax.set_xlabel(f"{cost.label} ({cost.unit})")
        ax.set_ylabel(quality.axis)
        ax.set_title(f"{quality.label} against {cost.label.split(' (')[0]}", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(labels)),
                   frameon=False)
    fig.suptitle(_mpl(f"{group.name}: accuracy against {cost.label}; step lines are each "
                      f"series' Pareto front"), fontsize=11)
    return _save(fig, name, f"{group.name}: accuracy against {cost.label}")


def _pass_bars(rows: Sequence[Mapping], method_label: str, color_cycle: Sequence[str],
               labels: PointLabels, name: str) -> Plot:
    plt = _pyplot()
    rows = sorted(rows, key=lambda r: _num(r, TIME_COST) or 0.0)[:MAX_BARS]
    figures = [GBUFFER] + _pass_figures(rows)
    split = len({_renderer(r) for r in rows}) > 1
    texts = [_mpl(f"{_scene_name(r)} · {labels.of(r)}"
                  + (f" · {_renderer(r)}" if split else "")) for r in rows]
    fig, ax = plt.subplots(figsize=(10.0, 1.6 + 0.3 * len(rows)), layout="constrained")
    left = [0.0] * len(rows)
    for i, figure in enumerate(figures):
        widths = [_num(r, f"{figure}_mean") or 0.0 for r in rows]
        text = "G-buffer (deferred rendering)" if figure == GBUFFER else \
            figure.removesuffix("_ms").replace("_", " ")
        ax.barh(range(len(rows)), widths, left=left, color=color_cycle[i % len(color_cycle)],
                label=text)
        left = [a + b for a, b in zip(left, widths)]
    ax.set_yticks(range(len(rows)), texts, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("GPU time per frame, mean (ms)")
    fig.suptitle(_mpl(f"{method_label}: mean GPU time per pass"), fontsize=11)
    fig.legend(loc="outside lower center", ncol=len(figures), fontsize=8, frameon=False)
    ax.grid(True, axis="x", alpha=0.3)
    return _save(fig, name, f"{method_label}: mean GPU time per pass")


# ---------------------------------------------------------------------------------------------
# Where the error comes from: the voxel truth's split, the boundary's sign

SPLIT_COLUMNS = ("metric.representation_iou", "metric.tracing_iou")


def _error_source_rows(ok_rows: Sequence[Mapping]) -> list[Mapping]:
    return [r for r in ok_rows if all(_num(r, c) is not None for c in SPLIT_COLUMNS)]


def _split_bars(rows: Sequence[Mapping], point_labels: PointLabels, title: str,
                name: str) -> Plot:
    """Per point: 1 - IoU against the mesh, split into the voxels' part (the voxel truth against
    the mesh) and the tracer's (CVCTS against the voxel truth)."""
    plt = _pyplot()
    labels = [point_labels.of(r) for r in rows]
    labels = [_mpl(t if len(t) <= 64 else t[:61] + "...") for t in labels]   # the table: whole
    y = range(len(rows))
    fig, ax = plt.subplots(figsize=(11.0, 1.8 + 0.32 * len(rows)), layout="constrained")
    h = 0.27
    series = (("metric.iou", "CVCTS against the mesh truth (1 - IoU)", "#555555"),
              ("metric.representation_iou", "voxels: voxel truth against the mesh", COLORS[0]),
              ("metric.tracing_iou", "tracer: CVCTS against the voxel truth", COLORS[3]))
    for i, (column, text, color) in enumerate(series):
        ax.barh([v + (i - 1) * h for v in y], [1.0 - (_num(r, column) or 0.0) for r in rows],
                height=h, color=color, label=text)
    ax.set_yticks(list(y), labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("1 - IoU (lower is better)")
    fig.suptitle(_mpl(title), fontsize=11)
    fig.legend(loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    ax.grid(True, axis="x", alpha=0.3)
    return _save(fig, name, title)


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


LIGHT_DIRECTION = "light.direction"


def sun_elevation_deg(row: Mapping) -> float | None:
    """The directional light's elevation above the ground (y up), degrees; None otherwise."""
    d = row.get(LIGHT_DIRECTION)
    if isinstance(d, str):   # records hold vectors as JSON text
        try:
            d = json.loads(d)
        except ValueError:
            return None
    if row.get("light.type") != "directional" or not isinstance(d, (list, tuple)) or len(d) != 3:
        return None
    try:
        x, y, z = (float(c) for c in d)
    except (TypeError, ValueError):
        return None
    length = math.sqrt(x * x + y * y + z * z)
    return math.degrees(math.asin(max(-1.0, min(1.0, y / length)))) if length > 0 else None


def _elevation_series(ok_rows: Sequence[Mapping]) -> dict[str, list[list[Mapping]]]:
    """Per scene name, the series of records equal in everything but the sun's direction, with
    three elevations or more, each sorted by elevation."""
    out: dict[str, list[list[Mapping]]] = {}
    for scene, rows in _Grouped(ok_rows, lambda r: r.get("scene")).items():
        rows = [r for r in rows if sun_elevation_deg(r) is not None]
        series: dict[tuple, list[Mapping]] = {}
        for r in rows:
            key = (r.get("method"), _renderer(r), r.get("triangles"),
                   _settings_key(r, frozenset({LIGHT_DIRECTION})))
            series.setdefault(key, []).append(r)
        kept = [sorted(v, key=sun_elevation_deg) for v in series.values()
                if len({round(sun_elevation_deg(r), 6) for r in v}) >= 3]
        if kept:
            out[str(scene)] = kept
    return out


def _series_text(row: Mapping) -> str:
    own = {k: v for k, v in _point_overrides(row).items() if k != LIGHT_DIRECTION}
    return _label(row) + (": " + ", ".join(f"{k.split('.', 1)[-1]}={_value_text(v)}"
                                           for k, v in own.items()) if own else "")


def _elevation_section(ok_rows: Sequence[Mapping]) -> dict:
    """IoU and the false-lit share of the true shadow against the sun's elevation."""
    plt = _pyplot()
    plots = []
    for scene, series in _elevation_series(ok_rows).items():
        fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.2), layout="constrained")
        for i, rows in enumerate(series):
            x = [sun_elevation_deg(r) for r in rows]
            style = dict(color=COLORS[i % len(COLORS)], marker=MARKERS[i % len(MARKERS)])
            axes[0].plot(x, [_num(r, IOU.column) for r in rows], "-", label=_mpl(
                _series_text(rows[0])), **style)
            if any(_num(r, "metric.representation_iou") is not None for r in rows):
                axes[0].plot(x, [_num(r, "metric.representation_iou") for r in rows], ":",
                             alpha=0.7, **style)
            axes[1].plot(x, [100.0 * (_num(r, "metric.false_lit_of_shadow") or 0.0)
                             for r in rows], "-", **style)
        axes[0].set_ylabel("IoU against Embree (dotted: the voxel truth's)")
        axes[1].set_ylabel("false-lit (% of the true shadow's area)")
        for ax in axes:
            ax.set_xlabel("sun elevation (degrees above the ground)")
            ax.grid(True, alpha=0.3)
        fig.legend(loc="outside lower center", ncol=min(3, len(series)), fontsize=8,
                   frameon=False)
        title = f"{scene}: error against the sun's elevation"
        fig.suptitle(_mpl(title), fontsize=11)
        plots.append(_save(fig, f"sun_elevation_{_slug(scene)}.png", title))
    return {"present": bool(plots), "plots": plots}


def _thesis_x(row: Mapping, exp: ThesisExperiment, ranks: Mapping[float, int]) -> float | None:
    if exp.name == "vertices":
        rank = _dragons(row, ranks)
        return None if rank is None else float(rank)
    return _num(row, exp.column)


def _thesis_plot(exp: ThesisExperiment, rows: Sequence[Mapping], thesis: Sequence[dict],
                 ranks: Mapping[float, int], scene: str, renderer: str, name: str) -> Plot:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(11.0, 5.0), layout="constrained")
    theirs = [t for t in thesis if t["experiment"] == exp.thesis_rows]
    ticks: set[float] = set()
    for i, figure in enumerate(THESIS_FIGURES):
        color = COLORS[i % len(COLORS)]
        xy: dict[float, list[float]] = {}
        for r in rows:
            x, y = _thesis_x(r, exp, ranks), _num(r, f"{figure}_mean")
            if x is not None and y is not None:
                xy.setdefault(x, []).append(y)
        xs = sorted(xy)
        text = figure.removesuffix("_ms").replace("_", " ")
        ax.plot(xs, [sum(xy[x]) / len(xy[x]) for x in xs], "-o", color=color,
                label=f"{text}: this run")
        tx = [float(t["value"]) / (THESIS_VERTICES_PER_DRAGON if exp.name == "vertices" else 1)
              for t in theirs]
        ax.plot(tx, [float(t[figure]) for t in theirs], "--", marker="o", mfc="none",
                color=color, alpha=0.8, label=f"{text}: thesis")
        ticks |= set(xs) | set(tx)
    if exp.log_x:
        ax.set_xscale("log", base=2)
        _plain_log_ticks(ax.xaxis)
    ax.set_xticks(sorted(ticks))
    unit = ("dragons (thesis: 50,000 vertices each)" if exp.name == "vertices" else
            "cascade resolution (voxels per side)" if exp.name == "cascade_resolution" else
            "side of Cascade_1 (world units)" if exp.name == "cascade_size" else "cascades")
    ax.set_xlabel(unit)
    ax.set_ylabel("GPU time per frame, mean (ms)")
    fig.suptitle(_mpl(f"{exp.figure} redrawn: {scene} on {renderer}. Solid: this run; "
                      "dashed, hollow: the thesis (GTX 750 Ti)"), fontsize=10)
    fig.legend(fontsize=8, loc="outside right upper", frameon=False)
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, name, f"{exp.figure} redrawn: {scene} on {renderer}")


# ---------------------------------------------------------------------------------------------
# Sections of the page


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
                                        f" (the rest: software renderer; {SOFTWARE_WHY})")))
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
    lines = [{"method": _label(r), "point": group.labels.of(r),
              "renderer": _renderer(r), "memory": _fmt(_num(r, MEMORY_COST)),
              "time": _fmt(_num(r, TIME_COST)) if timings_meaningful(r) else "n/a (software)",
              "iou": IOU.fmt(_num(r, IOU.column)),
              "false_lit": FALSE_LIT.fmt(_num(r, FALSE_LIT.column)),
              "mismatch": MISMATCH_AWAY.fmt(_num(r, MISMATCH_AWAY.column)),
              # the unthresholded shadow against the soft reference of the same cone
              "mae_soft": _fmt(_num(r, "metric.mae_soft")),
              "front": id(r) in fronts} for r in rows]
    return {"renderers": _unique(_renderer(r) for r in rows), "rows": lines}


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
        memory_plot = _accuracy_plot(group, _series(group.rows, palette), MEMORY,
                                     f"accuracy_memory_{group.slug}.png")
        time_plot, time_note = None, ""
        if timed:
            time_plot = _accuracy_plot(group, _series(timed, palette), TIME,
                                       f"accuracy_time_{group.slug}.png")
        if len(timed) < len(group.rows):
            time_note = (f"{len(group.rows) - len(timed)} of {len(group.rows)} records of this "
                         f"scene come from a software renderer, so "
                         + ("they are left off the time axis" if timed else
                            "time is not plotted as cost here and memory is the only cost axis")
                         + f": {SOFTWARE_WHY}.")
        out.append({"heading": group.heading, "slug": group.slug, "memory_plot": memory_plot,
                    "time_plot": time_plot, "time_note": time_note,
                    "table": _scene_table(group)})
    return out, singles


def _pass_section(ok_rows: Sequence[Mapping], palette: Palette,
                  labels: PointLabels | None = None) -> dict:
    labels = labels or PointLabels(ok_rows)
    timed = [r for r in ok_rows if timings_meaningful(r)]
    plots = []
    for method in palette.methods:
        mine = [r for r in timed if r["method"] == method]
        if mine:
            plots.append(_pass_bars(mine, _label(mine[0]), COLORS[::-1], labels,
                                    f"passes_{_slug(method)}.png"))
    notes = []
    if len(timed) < len(ok_rows):
        notes.append(f"{len(ok_rows) - len(timed)} records from software renderers have no bars:"
                     f" {SOFTWARE_WHY}.")
    if any(len([r for r in timed if r["method"] == m]) > MAX_BARS for m in palette.methods):
        notes.append(f"Only the {MAX_BARS} fastest points of a method are drawn.")
    return {"plots": plots, "notes": notes}


def _thesis_plots(exp: ThesisExperiment, rows: Sequence[Mapping], thesis: Sequence[dict],
                  ranks: Mapping[float, int]) -> tuple[list[Plot], list[str]]:
    """The experiment's thesis figure redrawn, one per scene and renderer with real timings."""
    mine = [r for r in rows if r["thesis_experiment"] == exp.name
            and r["method"] == _registry().SUBJECT]
    if exp.figure is None or not mine:
        return [], []
    timed = [r for r in mine if timings_meaningful(r)]
    notes = [] if timed else [f"{exp.figure} is not redrawn: its records come from a software "
                              f"renderer; {SOFTWARE_WHY}."]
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
    loaded = _read_csv(THESIS_TABLES)
    if loaded is None:
        return {"present": True, "available": False,
                "note": f"The thesis's tables ({THESIS_TABLES.name}) are not installed with this "
                        "copy of cvcts_eval (a wheel ships none): the comparison is left out. "
                        "Build the report from a checkout to get it."}
    columns, thesis = loaded
    texture = _read_csv(THESIS_TEXTURE_TABLE)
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


def _gallery_files(folder: Path, method: str, label: str) -> list[tuple[str, str]]:
    names = {p.name for p in folder.glob("*.png") if p.is_file()}

    def who(part: str) -> str:
        return "Embree reference" if part == "reference" else label if part == method else part

    order = [f"image_{method}.png", "image_reference.png"]
    order += sorted(n for n in names if n.startswith("image_") and n not in order)
    order += [f"shadow_{method}.png", "shadow_reference.png"]
    order += sorted(n for n in names if n.startswith("shadow_") and n not in order)
    order += [f"diff_{method}.png", "diff_legend.png"]
    order += sorted(n for n in names if n.startswith("diff_") and n not in order)
    order += ["cascade_samples.png", "ray_distance.png"]
    captions = {"diff_legend.png": "diff legend",
                f"diff_voxel_truth_{method}.png": "difference: the voxel truth (these voxels "
                                                   "traced exactly) vs reference: the voxels' "
                                                   "error",
                "cascade_samples.png": "samples per cascade (RGB: cascades 1-3; thesis Fig. 5.1)",
                "ray_distance.png": "shadow-ray distance (thesis Fig. 5.2)"}
    out = []
    for n in _unique(order):
        if n not in names:
            continue
        stem = n.removesuffix(".png")
        kind, _, part = stem.partition("_")
        caption = captions.get(n) or {"image": f"shaded: {who(part)}",
                                      "shadow": f"shadow buffer: {who(part)}",
                                      "diff": f"difference: {who(part)} vs reference"}[kind]
        out.append((n, caption))
    return out


def _is_png(data: bytes) -> bool:
    from PIL import Image

    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        return False
    try:
        with Image.open(io.BytesIO(data)) as im:
            im.verify()
        return True
    except Exception:   # noqa: BLE001 - any decoding failure means "not an image we can show"
        return False


def _gallery_bytes(path: Path, room: int) -> bytes | None:
    """The bytes of a gallery image, read only when it is a regular file that fits in the
    ``room`` the gallery has left (None: it does not fit). A file that cannot be read is
    ``b""`` (not a PNG: the gallery says so and leaves it out)."""
    try:
        size = os.stat(path).st_size
    except (OSError, ValueError):
        return b""
    if size > room:
        return None
    try:
        return files.read_bytes(path, limit=room, what="gallery image")
    except CvctsError:   # gone, not a regular file any more, or grew past the room
        return b""


def _images_folder(row: Mapping) -> Path | None:
    """``images_dir`` relative to the records' folder (or absolute); a sweep folder that was
    moved since is looked in at ``images/<record_id>``."""
    base = Path(row.get("_dir", "."))
    for folder in (base / str(row["images_dir"]), base / "images" / str(row.get("record_id"))):
        if folder.is_dir():
            return folder
    return None


def _gallery(ok_rows: Sequence[Mapping], labels: PointLabels | None = None) -> dict:
    labels = labels or PointLabels(ok_rows)
    points, notes, total, missing, skipped = [], [], 0, 0, 0
    rows = sorted((r for r in ok_rows if r.get("images_dir")),
                  key=lambda r: (str(r.get("scene")), r["method"]))
    for r in rows:
        folder = _images_folder(r)
        if folder is None:
            missing += 1
            continue
        images = []
        for name, caption in _gallery_files(folder, r["method"], _label(r)):
            data = _gallery_bytes(folder / name, MAX_GALLERY_BYTES - total)
            if data is None:
                skipped += 1
                break
            if not _is_png(data):
                notes.append(f"{folder / name} is not a readable PNG and is left out.")
                continue
            if total + len(data) > MAX_GALLERY_BYTES:
                skipped += 1
                break
            total += len(data)
            images.append({"name": name, "caption": caption, "data": data,
                           "legend": name == "diff_legend.png",
                           "uri": "data:image/png;base64," + base64.b64encode(data).decode()})
        if images:
            points.append({"heading": f"{_scene_name(r)} · {_label(r)} · "
                                      f"{labels.of(r)}",
                           "iou": IOU.fmt(_num(r, IOU.column)), "id": _slug(str(r["record_id"])),
                           "images": images})
    if missing:
        notes.append(f"The image folders of {missing} points are missing.")
    if skipped:
        notes.append(f"The gallery stops at {MAX_GALLERY_BYTES // 2**20} MB of embedded images.")
    return {"points": points, "notes": notes}


# ---------------------------------------------------------------------------------------------
# Writing


def _environment(markdown: bool):
    import jinja2

    env = jinja2.Environment(loader=jinja2.PackageLoader("cvcts_eval", "templates"),
                             autoescape=not markdown, undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)
    env.filters["md"] = _md
    return env


def _md(value: Any) -> str:
    """User text for a Markdown table cell: no markup, no HTML, no cell breaks."""
    text = " ".join(str(value).split())
    text = re.sub(r"([\\`*_\[\]|#])", r"\\\1", text)
    return text.replace("<", "&lt;").replace(">", "&gt;")


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping]) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns))
        writer.writeheader()
        for r in rows:
            writer.writerow({c: "" if r.get(c) is None else r.get(c) for c in columns})


def _context(sets: Sequence[RecordSet], title: str | None) -> dict:
    rows = [r for s in sets for r in s.rows]
    ok_rows = _ok(rows)
    palette = Palette(ok_rows)
    labels = PointLabels(ok_rows)
    groups = _scene_groups(ok_rows)
    for group in groups:
        for r in group.rows:
            r["_scene"] = group.name     # the report's own copies of the rows
    findings = compute_findings(ok_rows)
    scenes, singles = _scene_sections(groups, palette)
    return {
        "title": title or "Shadow accuracy against cost: " + ", ".join(
            _unique(str(r.get("scene")) for r in ok_rows)),
        "generated": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "counts": {st: sum(r["status"] == st for r in rows) for st in STATUSES},
        "records": len(rows),
        "renderers": _unique(_renderer(r) for r in ok_rows),
        "findings": findings,
        "finding_groups": [(scene or "Pass-time scaling (all scenes)",
                            [f for f in findings if f["scene"] == scene])
                           for scene in _unique(f["scene"] for f in findings)],
        "provenance": _provenance(sets),
        "scenes": scenes,
        "single_scenes": singles,
        "passes": _pass_section(ok_rows, palette, labels),
        "paths": _paths_section(ok_rows),
        "thesis": _thesis_section(ok_rows),
        "error_sources": _error_sources_section(groups),
        "elevation": _elevation_section(ok_rows),
        "gallery": _gallery(ok_rows, labels),
        "software_why": SOFTWARE_WHY,
    }


def _plots(ctx: Mapping) -> list[Plot]:
    plots = [p for s in ctx["scenes"] for p in (s["memory_plot"], s["time_plot"]) if p]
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
    for point in ctx["gallery"]["points"]:
        for image in point["images"]:
            out[f"gallery/{point['id']}/{image['name']}"] = data(image["data"])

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
                 *, title: str | None = None) -> Path:
    """Build the report of the record files (or sweep folders) ``inputs`` into the folder ``out``
    (written whole or not at all, through :func:`cvcts_eval.files.write_folder`) and return the
    path of its ``index.html``.

    ``out`` is claimed first (:func:`cvcts_eval.files.claim_output`), before a record is read:
    an ``out`` that is or holds an input, the current directory, a folder cvcts-eval did not
    make or one another kind of command made is refused with one :class:`CvctsError`, and
    nothing is touched."""
    items = [inputs] if isinstance(inputs, (str, os.PathLike)) else list(inputs)
    out = files.claim_output(out, "report", items)
    try:
        sets = load_record_sets(items)
        ctx = _context(sets, title)
        ctx["_rows"] = [r for s in sets for r in s.rows]
        files.write_folder(out, _writers(ctx), "report", items)
    finally:
        _parsed_point.cache_clear()
    return out / "index.html"


# ---------------------------------------------------------------------------------------------
# Command line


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
    p.set_defaults(func=_cmd_report)
    return p


def _cmd_report(args) -> int:
    print(build_report(args.records, args.out, title=args.title))
    return 0
