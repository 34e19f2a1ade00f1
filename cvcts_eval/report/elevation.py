"""The sun's elevation: a directional light's angle above the ground, and the series of records
equal in everything but the light's direction (three elevations or more) that the page plots
the error against.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence

from .rows import _Grouped, _label, _renderer, _value_text
from .settings import _point_overrides, _settings_key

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
