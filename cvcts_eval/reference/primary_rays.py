"""The independent primary-ray check of the G-buffer: Embree's camera rays against the GPU's.

:func:`primary_hits` renders the scene's visible surface with Embree through the same pixel
centres as the GPU (:func:`cvcts_eval.transforms.pixel_rays`), in float64 but for Embree's own
float32 search; :func:`check_gbuffer` compares a G-buffer with it pixel by pixel, so a G-buffer
the rasterizer got wrong fails before any shadow is scored against it.
"""

from __future__ import annotations

import numpy as np

from ..transforms import pixel_rays
from .arrays import as_float64, invalid
from .cache import cached
from .embree import EmbreeScene

__all__ = ["primary_hits", "check_gbuffer", "primary_hits_cached"]


def primary_hits(scene, camera, width: int, height: int, *,
                 embree: EmbreeScene | None = None) -> dict[str, np.ndarray]:
    """An independent camera-ray render through pixel centres (row 0 at the top).

    Rays are clipped to the camera's [near, far] view depth like the GPU's frustum. Embree finds
    the triangle; the hit point is then recomputed in float64 as the intersection of the ray with
    that triangle's plane (float64 vertices), so positions are exact to float64 rounding.

    Parameters
    ----------
    scene : Scene
    camera : CameraConfig
    width, height : int

    Returns
    -------
    dict
        ``position`` (H, W, 3) float64 world, NaN where the ray misses; ``normal`` (H, W, 3)
        float64 unit geometric normal of the hit triangle, facing the ray (n . d < 0);
        ``distance`` (H, W) float64 from the camera along the ray, NaN on a miss;
        ``prim_id`` (H, W) int64 face index, -1 on a miss.
    """
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or int(v) != v or v < 1:
            raise invalid(name, f"expected an integer >= 1, got {v!r}")
    width, height = int(width), int(height)
    embree = EmbreeScene(scene) if embree is None else embree
    cam, dirs = pixel_rays(camera, width, height)
    o, d = cam.reshape(-1, 3), dirs.reshape(-1, 3)
    forward = np.asarray(camera.target, np.float64) - np.asarray(camera.position, np.float64)
    forward /= np.linalg.norm(forward)
    cos = d @ forward
    start, end = camera.near / cos, camera.far / cos
    res = embree.intersect(o + start[:, None] * d, d, end - start)
    hit, prim = res["hit"], res["prim_id"]
    k = len(o)
    position = np.full((k, 3), np.nan)
    normal = np.full((k, 3), np.nan)
    distance = np.full(k, np.nan)
    if hit.any():
        tri = scene.vertices[scene.faces[prim[hit]]]
        ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(ng, axis=1, keepdims=True)
        ng = np.where(length > 0, ng / np.where(length > 0, length, 1.0), -d[hit])
        oh, dh = o[hit], d[hit]
        denom = np.einsum("ij,ij->i", dh, ng)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.einsum("ij,ij->i", tri[:, 0] - oh, ng) / denom
        coarse = start[hit] + res["distance"][hit]
        # grazing hits: the plane intersection is ill-conditioned, keep Embree's distance
        t = np.where(np.isfinite(t) & (np.abs(denom) > 1e-6), t, coarse)
        flip = np.einsum("ij,ij->i", dh, ng) > 0
        ng[flip] *= -1.0
        position[hit] = oh + t[:, None] * dh
        normal[hit] = ng
        distance[hit] = t
    return {"position": position.reshape(height, width, 3),
            "normal": normal.reshape(height, width, 3),
            "distance": distance.reshape(height, width),
            "prim_id": prim.reshape(height, width)}


def check_gbuffer(scene, position, *, rel_tol: float = 1e-3, camera=None,
                  reference: dict | None = None) -> dict:
    """Compare a G-buffer's visible surface with the ray tracer's, pixel by pixel.

    A pixel agrees when both miss, or both hit and the positions differ by at most ``rel_tol``
    times the ray tracer's distance from the camera.

    Parameters
    ----------
    scene : Scene
    position : (H, W, 3) array_like
        G-buffer world positions, NaN where no geometry.
    rel_tol : float
    camera : CameraConfig, optional
        Defaults to ``scene.config.camera``.
    reference : dict, optional
        A :func:`primary_hits` result for the same camera and size (computed when omitted).

    Returns
    -------
    dict
        ``agree_fraction`` float; ``disagree_count`` int; ``disagree_mask`` (H, W) bool;
        ``max_rel_error`` float (over pixels both hit; NaN if none); ``rel_error`` (H, W)
        float64 (NaN unless both hit); ``gpu_only_hits`` and ``reference_only_hits`` int;
        ``prim_id`` (H, W) int64, the ray tracer's face at each pixel (-1 on a miss).
    """
    p = as_float64(position, "position")
    if p.ndim != 3 or p.shape[2] != 3:
        raise invalid("position", f"expected shape (H, W, 3), got {p.shape}")
    if not (rel_tol > 0):
        raise invalid("rel_tol", f"expected > 0, got {rel_tol!r}")
    h, w = p.shape[:2]
    camera = scene.config.camera if camera is None else camera
    ref = primary_hits(scene, camera, w, h) if reference is None else reference
    if ref["position"].shape != p.shape:
        raise invalid("reference", f"shape {ref['position'].shape} does not match {p.shape}")
    gpu_hit = np.isfinite(p).all(axis=-1)
    ref_hit = np.isfinite(ref["position"]).all(axis=-1)
    both = gpu_hit & ref_hit
    rel = np.full((h, w), np.nan)
    rel[both] = (np.linalg.norm(p[both] - ref["position"][both], axis=-1)
                 / ref["distance"][both])
    agree = (~gpu_hit & ~ref_hit) | (both & (np.nan_to_num(rel, nan=np.inf) <= rel_tol))
    return {"agree_fraction": float(agree.mean()),
            "disagree_count": int((~agree).sum()),
            "disagree_mask": ~agree,
            "max_rel_error": float(np.max(rel[both])) if both.any() else float("nan"),
            "rel_error": rel,
            "gpu_only_hits": int((gpu_hit & ~ref_hit).sum()),
            "reference_only_hits": int((ref_hit & ~gpu_hit).sum()),
            "prim_id": ref["prim_id"]}


def _primary_validator(faces: int):
    """What stored primary hits must be: face indices in -1..faces-1, finite values and unit
    normals on hits, NaN on misses."""
    def validate(a: np.ndarray) -> str | None:
        prim = a[..., 7]
        if not np.all(np.isfinite(prim) & (prim == np.rint(prim)) & (prim >= -1)
                      & (prim < faces)):
            return f"has face indices that are not integers in -1..{faces - 1}"
        hit = prim >= 0
        values = a[..., :7]
        if not np.isfinite(values[hit]).all() or not np.isnan(values[~hit]).all():
            return "has hits without finite values or misses without NaN"
        norms = np.linalg.norm(a[..., 3:6][hit], axis=-1)
        if np.any(np.abs(norms - 1.0) > 1e-6):
            return "has normals that are not unit vectors"
        return None
    return validate


def primary_hits_cached(scene, camera, width: int, height: int) -> dict[str, np.ndarray]:
    """:func:`primary_hits` through :func:`cached` (keyed by geometry, camera and size). An
    entry is used only if it is float64 (height, width, 8), its face indices integers of the
    scene's faces (-1 on a miss), finite values and unit normals on hits, NaN on misses."""
    parts = {"vertices": np.asarray(scene.vertices, np.float64),
             "faces": np.asarray(scene.faces, np.int64), "camera": camera,
             "size": [int(width), int(height)]}

    def compute():
        r = primary_hits(scene, camera, width, height)
        return np.concatenate([r["position"], r["normal"], r["distance"][..., None],
                               r["prim_id"][..., None].astype(np.float64)], axis=-1)

    packed = cached("primary_hits", parts, compute, shape=(int(height), int(width), 8),
                    dtype=np.float64, validate=_primary_validator(len(scene.faces)))
    return {"position": packed[..., 0:3], "normal": packed[..., 3:6], "distance": packed[..., 6],
            "prim_id": packed[..., 7].astype(np.int64)}
