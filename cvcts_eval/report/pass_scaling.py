"""How pass times scale: per renderer and method, a common log-log slope of each pass's time
against each swept size setting (and against the triangle count, with a straight-line fit too),
over series of points equal in everything else. Software renderers' times are left out.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

import numpy as np

from .. import methods
from .rows import (GBUFFER, SOFTWARE_SEE, _finding, _fmt, _label, _num, _pass_figures,
                   _positive, _renderer, _unique, timings_meaningful)
from .settings import _point_overrides, _setting_columns, _varying

SCALING_KEYS = ("resolution", "cascade_count", "cascade_size")


def _scaling_powers() -> dict[str, tuple[int, str]]:
    """Setting column -> (power, how it reads), from each method's ``SCALING``."""
    out = {}
    for name in methods.method_names():
        found = methods.scaling(name)
        if found is not None:
            out[found[0]] = (found[1], found[2])
    return out


def _mean(values: list[float]) -> float:
    """``np.mean`` of ``values`` as a float (one value: itself, exactly, without numpy)."""
    return float(values[0]) if len(values) == 1 else float(np.mean(values))


def _loglog_slope(rows: Sequence[Mapping], x_col: str, y_col: str,
                  series_key) -> tuple[float, int, list[float]] | None:
    """A common log-log slope of ``y`` against ``x`` over series of rows of equal
    ``series_key(row)`` (a within-series fit: each series keeps its own intercept); None below
    two distinct x in any series."""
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
                         f"software renderer; {SOFTWARE_SEE}.")]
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
                            f" are left out of the scaling sentences; {SOFTWARE_SEE}."))
    return out
