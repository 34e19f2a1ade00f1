"""The ``seams`` case: a fence's shadow running across the cascade boundaries
(``scenes/stress/seams.toml``), for each method that blends across them (its module's
``SEAM_BLEND``: the setting, its values, the unit of the distance), e.g. a cascade blend of 0,
0.05 and 0.1: each method's IoU and mismatch in bins of the signed distance to the nearest
boundary (:func:`seam_distance` in voxels of nested boxes; :func:`depth_seam_distance` in texels
of view-depth splits), and the step across it (:func:`seam_jump`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..compare import compare_scene
from ..methods import SUBJECT, method_label, method_module
from ..scene import load_scene
from .jobs import (ONE_FRAME, SEAMS, Case, and_list, is_quick, masks, methods_with, setting,
                   settings_of)

__all__ = ["SEAM_BINS", "seam_distance", "depth_seam_distance", "seam_blends", "SeamJob",
           "seam_jump", "CASE"]

#: Bin edges of the signed distance to a cascade boundary, in voxels (or texels) of the finer
#: cascade (negative: inside it).
SEAM_BINS = (-48.0, -32.0, -24.0, -16.0, -12.0, -8.0, -4.0, 0.0, 4.0, 8.0, 16.0, 32.0, 48.0)


def seam_distance(position, cascades):
    """(H, W) signed distance of each pixel's world position to the nearest boundary between two
    of ``cascades`` (their ``summary()`` dicts), in voxels of the finer of the two: negative
    inside the finer cascade's box, positive outside it (in the coarser one); NaN without
    geometry or outside every cascade."""
    p = np.asarray(position, np.float64)
    best = np.full(p.shape[:2], np.nan)
    for c in cascades[:-1]:
        lo = np.asarray(c["center"], np.float64) - c["size"] / 2.0
        t = np.minimum(p - lo, lo + c["size"] - p)       # per axis, positive inside
        inside = np.min(t, axis=-1)                       # L-inf depth into the box
        outside = np.linalg.norm(np.maximum(-t, 0.0), axis=-1)
        s = np.where(inside >= 0, -inside, outside) / c["voxel_size"]
        closer = np.isfinite(s) & ~(np.abs(best) <= np.abs(s))
        best = np.where(closer, s, best)
    return best


def depth_seam_distance(position, camera, cascades):
    """(H, W) signed distance of each pixel's view depth (along the camera's axis, as a shadow-map
    pass selects its cascade) to the nearest split between two of ``cascades`` (from a
    shadow-map method's ``fit_cascades``), in texels of the finer of the two: negative in the
    finer cascade; NaN without geometry."""
    p = np.asarray(position, np.float64)
    cam = np.asarray(camera.position, np.float64)
    forward = np.asarray(camera.target, np.float64) - cam
    forward /= np.linalg.norm(forward)
    depth = (p - cam) @ forward
    best = np.full(p.shape[:2], np.nan)
    for c in cascades[:-1]:
        s = (depth - c.split_far) / c.texel_size
        closer = np.isfinite(s) & ~(np.abs(best) <= np.abs(s))
        best = np.where(closer, s, best)
    return best


def _voxel_distance(scene, comparison, method: str):
    return seam_distance(comparison.gbuffer["position"], comparison.runs[method].cascades)


def _texel_distance(scene, comparison, method: str):
    # the cascades the shadow-map pass fits (the method's own float64 function, the same
    # inputs)
    cfg, st = scene.config, settings_of(scene.config, method)
    cascades = method_module(method).fit_cascades(
        cfg.camera, cfg.render.width / cfg.render.height, cfg.light.direction, scene.bounds,
        count=st.cascade_count, split_lambda=st.split_lambda,
        max_distance=st.resolved_max_distance(), resolution=st.resolution, stable=st.stable)
    return depth_seam_distance(comparison.gbuffer["position"], cfg.camera, cascades)


#: The signed distance to a cascade boundary, by the unit a method's ``SEAM_BLEND`` names: the
#: voxels of nested world boxes (the cascades its frame reports), or the texels of shadow maps
#: split by view depth.
BOUNDARY_DISTANCE = {"voxels": _voxel_distance, "texels": _texel_distance}


def seam_blends() -> dict[str, tuple[float, ...]]:
    """``{method: blend values}`` of each method whose module names its ``SEAM_BLEND``."""
    return {m: tuple(method_module(m).SEAM_BLEND[1]) for m in methods_with("SEAM_BLEND")}


@dataclass(frozen=True)
class SeamJob:
    """The seams scene rendered by ``method`` with its blend setting (its ``SEAM_BLEND``) at
    ``blend``: the IoU and mismatch in bins of the signed distance to a cascade boundary
    (:data:`BOUNDARY_DISTANCE`)."""

    overrides: tuple[str, ...]
    blend: float
    bins: tuple[float, ...] = SEAM_BINS
    method: str = SUBJECT

    def run(self) -> list[dict]:
        key, _, unit = method_module(self.method).SEAM_BLEND
        scene = load_scene(SEAMS, [*self.overrides, setting(self.method, key, repr(self.blend))])
        c = compare_scene(scene, soft_rays=0, voxel_truth=False, methods=(self.method,))
        method, evaluated = masks(c.runs[self.method].buffers)
        truth = np.asarray(c.reference.hard, bool)
        s = BOUNDARY_DISTANCE[unit](scene, c, self.method)
        rows = []
        for lo, hi in zip(self.bins[:-1], self.bins[1:]):
            sel = evaluated & (s >= lo) & (s < hi)
            union = int(np.count_nonzero(sel & (method | truth)))
            n = int(np.count_nonzero(sel))
            rows.append({"blend": self.blend, "bin_lo": lo, "bin_hi": hi, "method": self.method,
                         "status": "ok", "renderer": c.metrics["renderer"], "pixels": n,
                         "shadow_pixels": union,
                         "iou": (int(np.count_nonzero(sel & method & truth)) / union
                                 if union else None),
                         "mismatch": (int(np.count_nonzero(sel & (method != truth))) / n
                                      if n else None)})
        return rows


def _jobs(size: Sequence[str], blends: Mapping[str, Sequence[float]] | None = None) -> list:
    # the small size has too few pixels a bin at 96 x 96: 256 x 256 (still about a second)
    more = ("render.width=256", "render.height=256") if is_quick(size) else ()
    blends = seam_blends() if blends is None else blends
    return [SeamJob((*size, *more, *ONE_FRAME), b, method=m)
            for m, values in blends.items() for b in values]


def seam_jump(rows: Sequence[Mapping], key: str = "mismatch") -> float | None:
    """The step of ``key`` across the boundary: the bin just outside (``[0, next)``) minus the
    bin just inside (``[prev, 0)``), from one blend's rows."""
    inside = [r for r in rows if r["bin_hi"] == 0.0]
    outside = [r for r in rows if r["bin_lo"] == 0.0]
    if not inside or not outside or None in (inside[0][key], outside[0][key]):
        return None
    return outside[0][key] - inside[0][key]


def _description() -> str:
    blends = [f"{method_label(m)}'s {method_module(m).SEAM_BLEND[0]} "
              f"{and_list(f'{b:g}' for b in values)}" for m, values in seam_blends().items()]
    return (f"a fence's shadow across the cascade boundaries, {and_list(blends)}: the error "
            "against the distance to a boundary")


CASE = Case("seams", _jobs, _description())
