"""The points a reader looks for in every plot: each method's defaults (the verdict's rule,
:func:`.defaults._verdict_default`) and a grid's named points (``point_name``), labelled by a short
name, and the short labels of the per-pass bars (:func:`short_labels`: only the settings that tell
the drawn points apart, their keys abbreviated).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .. import methods
from .defaults import DEFAULT_PRESETS, _verdict_default
from .rows import _label, _value_text
from .settings import _point_overrides, _setting_columns, _varying

__all__: list[str] = []

#: Short names of the settings in bar labels (the key after the section; others stay whole).
SHORT_KEYS = {"cascade_resolution": "res", "cone_aperture_deg": "cone°", "voxelization": "vox",
              "voxel_format": "fmt", "start_bias_voxels": "start", "light_bias_voxels": "light",
              "light_bias_max_voxels": "light max", "occlusion_gain": "gain",
              "nearest_voxels": "nearest", "cascade_count": "cascades", "resolution": "res",
              "brick_capacity": "slots", "cone_trace_shader": "shader", "depth_pass": "depth",
              "gbuffer": "G-buffer", "empty_skip": "skip", "preset": "preset",
              "motion": "motion", "cascade_size": "size", "cone_lod": "lod"}


def named_points(rows: Sequence[Mapping]) -> dict[int, str]:
    """``{id(row): name}`` of ``rows`` (one scene's): each method's defaults ("CVCTS defaults")
    and every row with a ``point_name`` (after the method's label, without the method's prefix:
    ``cvcts_thesis`` is "CVCTS thesis"). A row that is both is named as the defaults. A point
    several grids name alike (one point: one ``record_id``) is named once, at its first row (the
    H100 run's four grids drew "CSM default" three times a panel); rows of one name but other
    points each keep it, after their grid ("CVCTS thesis (soft)": the soft grid's thesis is the preset's
    fragment path, cvcts-vs-csm's its storage on the optimized path). A grid's ``default``
    point gives way to the method's defaults where those were found."""
    names: dict[int, str] = {}
    defaults = {}
    for method in dict.fromkeys(r.get("method") for r in rows):
        if method in methods.REGISTRY:
            row, _ = _verdict_default(rows, method)
            if row is not None:
                defaults[method] = row
    by_name: dict[str, dict[object, Mapping]] = {}
    for r in rows:
        if not r.get("point_name"):
            continue
        name = str(r["point_name"]).removeprefix(f"{r.get('method')}_").replace("_", " ")
        if r.get("method") in defaults and name.lower() in DEFAULT_PRESETS:
            continue
        by_name.setdefault(f"{_label(r)} {name}", {}).setdefault(r.get("record_id") or id(r), r)
    for name, points in by_name.items():
        for r in points.values():
            names[id(r)] = name if len(points) == 1 else f"{name} ({r.get('grid') or '?'})"
    for row in defaults.values():
        names[id(row)] = f"{_label(row)} defaults"
    return names


def short_labels(rows: Sequence[Mapping], names: Mapping[int, str], *,
                 limit: int = 40) -> list[str]:
    """One short label per row: its name (:func:`named_points`) or the settings that vary among
    ``rows`` (``res=512, cone°=3``), cut to ``limit`` characters; the scene's name leads when the
    rows come from several scenes."""
    columns = _varying(rows, _setting_columns(rows))
    scenes = len({r.get("_scene") or r.get("scene") for r in rows}) > 1
    out = []
    for r in rows:
        own = _point_overrides(r)
        shown = [c for c in columns if c in own] or columns
        text = names.get(id(r)) or ", ".join(
            f"{SHORT_KEYS.get(c.split('.', 1)[-1], c.split('.', 1)[-1])}={_value_text(r.get(c))}"
            for c in shown) or "its one point"
        if scenes:
            text = f"{r.get('_scene') or r.get('scene')}: {text}"
        out.append(text if len(text) <= limit else text[:limit - 1] + "…")
    return out
