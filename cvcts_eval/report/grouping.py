"""How the report groups its rows: one group per scene content, one colour per method and one
marker per renderer (:class:`Palette`), one plotted series per method (and renderer), and the
label that tells a point from the others of its group (:class:`PointLabels`, computed once per
method and grid, so labelling every row of a group is linear in its size).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from .named import named_points
from .rows import _Grouped, _label, _renderer, _slug, _unique, _value_text
from .settings import _point_overrides, _setting_columns, _varying, method_sections

#: Fixed colour cycle (by method, in order of first appearance) and marker cycle (by renderer).
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
          "#17becf")
MARKERS = ("o", "s", "^", "D", "v", "P", "X")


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

    @functools.cached_property
    def names(self) -> dict[int, str]:
        """The group's named points (:func:`.named.named_points`), found once for every plot."""
        return named_points(self.rows)


#: What tells two contents of one scene name apart in a group's name, in this order: the column
#: and how its value reads (None: the column is missing, as in records older than the setting).
_VARIANT_COLUMNS = (("triangles", lambda v: f"{v} triangles"),
                    ("light.angular_diameter_deg",
                     lambda v: "light of no given size" if v is None else f"light {v:g}°"),
                    ("light.radius",
                     lambda v: "light of no given size" if v is None else f"light radius {v:g}"))


def _variant(rows: Sequence[Mapping], first: Sequence[Mapping]) -> str | None:
    """How ``rows``' scene content reads beside ``first``'s of the same name (the first column
    of :data:`_VARIANT_COLUMNS` that differs), or None."""
    for column, text in _VARIANT_COLUMNS:
        mine, theirs = rows[0].get(column), first[0].get(column)
        if mine != theirs:
            return text(mine)
    return None


def _scene_groups(ok_rows: Sequence[Mapping]) -> list[SceneGroup]:
    """One group per scene content (name and content hash, in order of first appearance). Of
    several contents under one name (e.g. the vertex experiment's dragon counts, or records
    before and after the light had a size) the first keeps the plain name, the others add what
    differs (:data:`_VARIANT_COLUMNS`; else the hash)."""
    grouped = _Grouped(ok_rows, lambda r: (r.get("scene"), r.get("scene_sha256")))
    groups: list[SceneGroup] = []
    names: set[str] = set()
    slugs: set[str] = set()
    first: dict[str, Sequence[Mapping]] = {}
    for key, rows in grouped.items():
        name = str(key[0])
        if name in names:
            variant = _variant(rows, first[name])
            name = f"{key[0]} · {variant}" if variant else name
        else:
            first[name] = rows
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
