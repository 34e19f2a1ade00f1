"""Embree ray-traced ground truth: hard and soft shadows, primary hits, a result cache.

No GL here. Embree (through ``embreex``) works in float32 only, so every world-space array is
recentred in float64 by an origin near the geometry (:attr:`Scene.render_origin` by default)
before it is cast, exactly as the GL layer does.

Facts about embreex 4.4 this module is built around (measured, see ``tests/test_raytrace.py``):

* ``EmbreeScene.run`` takes float32 C-contiguous arrays; ``query='OCCLUDED'`` returns int32, 0
  for occluded and -1 for clear. ``tnear`` is fixed at 0, so a ray that starts on a surface hits
  it: shadow-ray origins must be offset (:func:`shadow_ray_offset`).
* It does not check its inputs: direction or distance arrays shorter than the origins crash the
  process, and NaN origins, zero directions, NaN vertices and out-of-range indices come back
  "clear" without a word. So every array is validated here first (:class:`ArrayValidationError`),
  and :meth:`EmbreeScene.occluded` (with its twin for closest hits, used by
  :func:`primary_hits`) is the only code that calls Embree.
* ``EmbreeScene(robust=True)`` calls ``rtcSetSceneFlags(scene, RTC_SCENE_FLAG_ROBUST)`` (it is
  also embreex's default); this module asks for it explicitly. Measured: without it ~5-10% of
  rays aimed exactly at the edges or vertices of a closed icosphere leak; with it none through
  edges, but a few per thousand through vertices of fine icospheres (subdivision 4-5; none on
  boxes or subdivision 2-3) still slip past the entry point. Rays that go on through a closed
  mesh are then caught by its far side, so only open meshes could leak at exact vertices.

The shadow-ray offset
---------------------
A G-buffer position ``p`` (``position.npy``: float32 *world* coordinates; in memory float64) lies
off its surface by rounding. The shadow ray starts at ``p + offset * n`` with::

    offset = a * max(|p|_inf, E) * eps + b * E          E = the scene's extent

* ``eps`` is the machine epsilon of the positions given: 2^-23 for float32 world positions
  (``position.npy``), 2^-52 for the float64 world positions the G-buffer read-back forms in
  memory (local float32 + the origin in float64), which are exact but for the ``b`` term's
  errors wherever the scene sits: with float32 world positions the reference's shadow rays
  drifted from 1e5 units on (CSM's IoU 0.990 at the origin, 0.976 at 1e5, 0.78 at 1e6).
* ``a = 2`` (:data:`OFFSET_ULP_FACTOR`): rounding a world position to float32 moves each
  coordinate by at most ``2**-24 |p_i|``, so the point by at most ``sqrt(3) * 2**-24 * |p|_inf
  ~ 0.87 * 2**-23 |p|_inf`` along any unit normal; ``a = 2`` covers it more than twice. This term
  grows with the distance from the world origin. Measured on a lit tilted plane (tests): a fixed
  offset of 1e-6 self-shadows about half its pixels once the scene sits 1e3 units from the
  origin; the ``b`` term alone fails from 1e4 on, and ``a = 0.25`` at 1e4 to 1e6.
* ``b = 2**-17 ~ 7.6e-6`` (:data:`OFFSET_EXTENT_FACTOR`): errors that scale with coordinates
  relative to the render origin (at most ~E): the GPU's float32 interpolation of positions
  relative to the origin, the float32 cast of the recentred ray origin and vertices here, and
  Embree's own float32 arithmetic -- each a few units of ``2**-24 E``; ``2**-17 E = 128 * 2**-24
  E``. On llvmpipe the measured off-surface error of G-buffer positions is far below this
  (tested in ``test_gpu_gbuffer_off_surface_error_is_covered_by_the_offset``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from .errors import ArrayValidationError, CvctsError
from .files import mode_name, os_reason
from .transforms import pixel_rays

__all__ = [
    "EmbreeScene",
    "OFFSET_ULP_FACTOR",
    "OFFSET_EXTENT_FACTOR",
    "OFFSET_SCALE",
    "RAYTRACE_VERSION",
    "scene_extent",
    "shadow_ray_offset",
    "hard_shadows",
    "soft_shadows",
    "cone_directions",
    "primary_hits",
    "check_gbuffer",
    "CACHE_VERSION",
    "cache_dir",
    "check_cache_dir",
    "cache_key",
    "cached",
    "hard_shadows_cached",
    "soft_shadows_cached",
    "primary_hits_cached",
]

#: ``a`` of the offset formula: multiples of ``2**-23 * max(|p|_inf, E)`` (float32 world rounding).
OFFSET_ULP_FACTOR = 2.0
#: ``b`` of the offset formula: multiples of the scene extent E (origin-relative float32 errors).
OFFSET_EXTENT_FACTOR = 2.0**-17
#: ``(a, b)``, the default ``offset_scale`` of :func:`hard_shadows` and :func:`soft_shadows`.
OFFSET_SCALE = (OFFSET_ULP_FACTOR, OFFSET_EXTENT_FACTOR)

#: Bumped whenever a change here changes results: part of every cache key.
RAYTRACE_VERSION = "raytrace-2"   # 2: float64 positions take a float64 rounding term

_SOURCE = "<embree>"
_CHUNK = 1 << 20  # rays per embree call: bounds the float32 copies, and embreex's int counter


def _fail(key: str, reason: str) -> ArrayValidationError:
    return ArrayValidationError(_SOURCE, key, reason)


# --------------------------------------------------------------------------------------------
# validation helpers


def _as_float64(a, key: str) -> np.ndarray:
    try:
        out = np.asarray(a)
    except Exception as exc:  # ragged lists and the like
        raise _fail(key, f"cannot be read as an array: {exc}") from None
    if out.dtype == object or not (np.issubdtype(out.dtype, np.floating)
                                   or np.issubdtype(out.dtype, np.integer)
                                   or out.dtype == np.bool_):
        raise _fail(key, f"expected a numeric array, got dtype {out.dtype}")
    return out.astype(np.float64, copy=False)


def _rows3(a, key: str) -> np.ndarray:
    out = _as_float64(a, key)
    if out.ndim != 2 or out.shape[1] != 3:
        raise _fail(key, f"expected shape (n, 3), got {out.shape}")
    return out


def _first_bad(mask: np.ndarray) -> int:
    return int(np.argmax(mask.reshape(len(mask), -1).any(axis=1)))


def _finite_rows(a: np.ndarray) -> np.ndarray:
    """(n,) bool: rows of (n, 3) ``a`` with all three finite (column-wise: fast for short rows)."""
    return np.isfinite(a[:, 0]) & np.isfinite(a[:, 1]) & np.isfinite(a[:, 2])


def _max_abs_rows(a: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(np.abs(a[:, 0]), np.abs(a[:, 1])), np.abs(a[:, 2]))


def _norm_rows(a: np.ndarray) -> np.ndarray:
    return np.sqrt(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1] + a[:, 2] * a[:, 2])


def _unit_directions(d: np.ndarray, key: str) -> np.ndarray:
    """Normalise (n, 3) float64 directions, refusing non-finite and zero ones."""
    bad = ~_finite_rows(d)
    if bad.any():
        raise _fail(key, f"{int(bad.sum())} directions are not finite (first: row "
                         f"{_first_bad(bad)})")
    scale = _max_abs_rows(d)  # scale first: no overflow for huge components
    zero = scale == 0.0
    if zero.any():
        raise _fail(key, f"{int(zero.sum())} directions are zero (first: row {_first_bad(zero)})")
    d = d / scale[:, None]
    return d / _norm_rows(d)[:, None]


def _to_float32(a: np.ndarray, key: str) -> np.ndarray:
    with np.errstate(over="ignore"):
        out = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(out).all():
        raise _fail(key, "overflows float32 after recentring (coordinates beyond ~3.4e38)")
    return out


def scene_extent(scene) -> float:
    """The scene's extent E: the longest side of its bounding box (1.0 for a single point)."""
    lo, hi = scene.bounds
    return float(np.max(hi - lo)) or 1.0


# --------------------------------------------------------------------------------------------
# the Embree scene


class EmbreeScene:
    """All objects of a scene as one robust Embree triangle geometry.

    Parameters
    ----------
    scene : cvcts_eval.scene.Scene
    origin : (3,) float, optional
        Subtracted (in float64) from vertices and ray origins before they become float32.
        Defaults to ``scene.render_origin``.
    robust : bool
        Ask Embree for ``RTC_SCENE_FLAG_ROBUST`` (watertight triangle tests). Only tests that
        show what it prevents should turn it off.

    Attributes
    ----------
    origin : (3,) float64
    vertex_count, triangle_count : int
    last_rays_per_second : float or None
        Rays traced per second of Embree time by the last query (``None`` before the first).
    last_seconds : float or None
        Wall time of the last query, validation and conversions included.

    Raises
    ------
    ArrayValidationError
        Non-finite vertices, faces of the wrong shape or indexing outside the vertex array,
        coordinates that overflow float32 after recentring.
    """

    def __init__(self, scene, origin=None, *, robust: bool = True):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.scene = scene
        origin = scene.render_origin if origin is None else origin
        self.origin = _as_float64(origin, "origin").reshape(-1)
        if self.origin.shape != (3,) or not np.isfinite(self.origin).all():
            raise _fail("origin", f"expected 3 finite numbers, got {np.asarray(origin)!r}")
        vertices = _rows3(scene.vertices, "vertices")
        bad = ~np.isfinite(vertices).all(axis=1)
        if bad.any():
            raise _fail("vertices", f"{int(bad.sum())} vertices are not finite (first: vertex "
                                    f"{_first_bad(bad)})")
        faces = np.asarray(scene.faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
            raise _fail("faces", f"expected integer shape (m, 3), got {faces.dtype} {faces.shape}")
        if len(faces) == 0:
            raise _fail("faces", "the scene has no triangles")
        out = (faces < 0) | (faces >= len(vertices))
        if out.any():
            row = _first_bad(out)
            raise _fail("faces", f"face {row} indexes vertex {int(faces[out][0])}, outside "
                                 f"0..{len(vertices) - 1}")
        local = _to_float32(vertices - self.origin, "vertices")
        self.vertex_count, self.triangle_count = len(vertices), len(faces)
        self.robust = bool(robust)
        self._embree = rtcore_scene.EmbreeScene(robust=self.robust)
        self._mesh = TriangleMesh(self._embree, local, np.ascontiguousarray(faces, np.int32))
        self.last_rays_per_second: float | None = None
        self.last_seconds: float | None = None

    # ----------------------------------------------------------------------------------------

    def _prepare(self, origins, directions, max_distances):
        """Validate and convert one query's arrays: (float32 origins, dirs, tfar), n."""
        o = _rows3(origins, "origins")
        d = _rows3(directions, "directions")
        n = len(o)
        if len(d) != n:
            raise _fail("directions", f"has {len(d)} rows for {n} origins (one direction per "
                                      "origin)")
        bad = ~_finite_rows(o)
        if bad.any():
            raise _fail("origins", f"{int(bad.sum())} origins are not finite (first: row "
                                   f"{_first_bad(bad)})")
        d = _unit_directions(d, "directions")
        if max_distances is None:
            t = np.full(n, np.inf, np.float32)
        else:
            t64 = _as_float64(max_distances, "max_distances")
            if t64.shape != (n,):
                raise _fail("max_distances", f"expected shape ({n},), got {t64.shape}")
            bad = ~(t64 > 0)  # NaN too
            if bad.any():
                raise _fail("max_distances", f"{int(bad.sum())} distances are not positive "
                                             f"(first: row {_first_bad(bad)}, "
                                             f"{t64[_first_bad(bad)]!r})")
            with np.errstate(over="ignore"):  # beyond float32: unbounded
                t = t64.astype(np.float32)
            # never trace further than asked: round down where float32 rounded up
            up = np.isfinite(t) & (t.astype(np.float64) > t64)
            t[up] = np.nextafter(t[up], np.float32(0))
            t = np.where(t > 0, t, np.float32(np.finfo(np.float32).tiny))  # underflow to 0
        o32 = _to_float32(o - self.origin, "origins")
        d32 = np.ascontiguousarray(d, dtype=np.float32)
        return o32, d32, np.ascontiguousarray(t, dtype=np.float32), n

    def occluded(self, origins, directions, max_distances=None) -> np.ndarray:
        """Whether each ray hits any triangle between its origin and its maximum distance.

        Parameters
        ----------
        origins : (n, 3) array_like
            World-space ray origins (any real dtype; read as float64, recentred, then cast).
        directions : (n, 3) array_like
            Non-zero ray directions, one per origin; normalised here.
        max_distances : (n,) array_like, optional
            World-space lengths of the rays along the normalised directions, > 0 (``inf``
            allowed). Default: unbounded.

        Returns
        -------
        (n,) bool
            True where occluded. A ray starting on a surface hits it (Embree's tnear is 0).

        Notes
        -----
        Arrays are converted to float32 C-contiguous copies (origins after recentring in
        float64) and traced in chunks of 2**20 rays. A float32 distance that rounds up is
        stepped down one ulp, so a ray never reaches further than asked. Sets
        :attr:`last_rays_per_second` (Embree time only) and :attr:`last_seconds`.

        Raises
        ------
        ArrayValidationError
            Keys ``origins``, ``directions``, ``max_distances``: wrong shape, mismatched
            lengths, non-finite values, zero directions, distances not > 0.
        """
        start = time.perf_counter()
        o32, d32, t32, n = self._prepare(origins, directions, max_distances)
        out = np.empty(n, dtype=bool)
        traced = 0.0
        for lo in range(0, n, _CHUNK):
            hi = min(n, lo + _CHUNK)
            t0 = time.perf_counter()
            res = self._embree.run(o32[lo:hi], d32[lo:hi], dists=t32[lo:hi].copy(),
                                   query="OCCLUDED")
            traced += time.perf_counter() - t0
            res = np.asarray(res)
            if res.shape != (hi - lo,) or np.any((res != 0) & (res != -1)):
                raise CvctsError(_SOURCE, "-", "embreex returned an unexpected occlusion result "
                                               f"(shape {res.shape}, values {np.unique(res)[:5]})")
            out[lo:hi] = res == 0
        self._record(n, traced, start)
        return out

    def intersect(self, origins, directions, max_distances=None) -> dict[str, np.ndarray]:
        """Closest hits (same validation as :meth:`occluded`).

        Returns
        -------
        dict
            ``hit`` (n,) bool; ``prim_id`` (n,) int64 index into ``scene.faces`` (-1 on a miss);
            ``distance`` (n,) float64, Embree's float32 hit distance (``inf`` on a miss).
        """
        start = time.perf_counter()
        o32, d32, t32, n = self._prepare(origins, directions, max_distances)
        prim = np.full(n, -1, dtype=np.int64)
        dist = np.full(n, np.inf)
        traced = 0.0
        for lo in range(0, n, _CHUNK):
            hi = min(n, lo + _CHUNK)
            t0 = time.perf_counter()
            res = self._embree.run(o32[lo:hi], d32[lo:hi], dists=t32[lo:hi].copy(),
                                   query="INTERSECT", output=True)
            traced += time.perf_counter() - t0
            p = np.asarray(res["primID"]).astype(np.int64)
            g = np.asarray(res["geomID"]).astype(np.int64)
            hit = (g >= 0) & (p >= 0) & (p < self.triangle_count)
            prim[lo:hi] = np.where(hit, p, -1)
            dist[lo:hi] = np.where(hit, np.asarray(res["tfar"], np.float64), np.inf)
        self._record(n, traced, start)
        return {"hit": prim >= 0, "prim_id": prim, "distance": dist}

    def _record(self, n: int, traced: float, start: float) -> None:
        self.last_seconds = time.perf_counter() - start
        self.last_rays_per_second = n / traced if traced > 0 else (float("inf") if n else 0.0)


# --------------------------------------------------------------------------------------------
# shadow rays


def _offset_constants(offset_scale) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in offset_scale)
    except (TypeError, ValueError):
        raise _fail("offset_scale", f"expected two numbers (a, b), got {offset_scale!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and a >= 0 and b >= 0 and a + b > 0):
        raise _fail("offset_scale", f"expected finite a, b >= 0, not both 0, got {(a, b)}")
    return a, b


def position_eps(points) -> float:
    """The machine epsilon of world positions as given (2^-23 for float32, the files' type; 2^-52
    for float64, the G-buffer read-back's in memory): the ``eps`` of :func:`shadow_ray_offset`."""
    kind = np.asarray(points).dtype
    return float(np.finfo(kind).eps) if np.issubdtype(kind, np.floating) else 2.0**-52


def shadow_ray_offset(scene, points, offset_scale=OFFSET_SCALE, *,
                      eps: float | None = None) -> np.ndarray:
    """Distance to move shadow-ray origins along the normal, per point.

    ``offset = a * max(|p|_inf, E) * eps + b * E`` with ``(a, b) = offset_scale``, E the scene
    extent and ``eps`` the positions' machine epsilon (:func:`position_eps` of ``points`` unless
    given; see the module docstring for the constants).

    Parameters
    ----------
    scene : Scene
    points : (..., 3) array_like
        World positions (the float32 G-buffer positions, or float64).
    offset_scale : (float, float)

    Returns
    -------
    (...) float64
    """
    a, b = _offset_constants(offset_scale)
    # the world rounding of the points as given: 2^-23 for float32 world positions (the files),
    # 2^-52 for the float64 ones the G-buffer read-back forms (origin added in float64): those
    # are exact but for the b term's errors, whatever their distance from the world origin
    eps = position_eps(points) if eps is None else float(eps)
    p = _as_float64(points, "position")
    e = scene_extent(scene)
    flat = p.reshape(-1, 3)
    magnitude = np.maximum(_max_abs_rows(flat), e).reshape(p.shape[:-1])
    return a * magnitude * eps + b * e


def _gbuffer_inputs(position, normal):
    """Validate (H, W, 3) position and normal: (p (k, 3), n (k, 3) unit, geometry mask (H, W))."""
    p = _as_float64(position, "position")
    if p.ndim != 3 or p.shape[2] != 3:
        raise _fail("position", f"expected shape (H, W, 3), got {p.shape}")
    nrm = _as_float64(normal, "normal")
    if nrm.shape != p.shape:
        raise _fail("normal", f"expected shape {p.shape} (as position), got {nrm.shape}")
    finite = np.isfinite(p)
    geometry = finite[..., 0] & finite[..., 1] & finite[..., 2]
    partial = (finite[..., 0] | finite[..., 1] | finite[..., 2]) & ~geometry
    if partial.any():
        r, c = np.argwhere(partial)[0]
        raise _fail("position", f"{int(partial.sum())} pixels are partly non-finite (first: "
                                f"row {r}, column {c}); no geometry is NaN in all three")
    inf = np.isinf(p)
    if inf.any():
        r, c = np.argwhere(inf.any(axis=-1))[0]
        raise _fail("position", f"infinite position at row {r}, column {c}")
    n = nrm[geometry]
    bad = ~_finite_rows(n) | (_max_abs_rows(n) == 0.0)
    if bad.any():
        r, c = np.argwhere(geometry)[int(np.argmax(bad))]
        raise _fail("normal", f"{int(bad.sum())} pixels with geometry have a zero or non-finite "
                              f"normal (first: row {r}, column {c})")
    n = _unit_directions(n, "normal") if len(n) else n.reshape(0, 3)
    return p[geometry], n, geometry


def _light_rays(light, origins: np.ndarray, offsets: np.ndarray):
    """Directions toward the light and ray lengths for shadow rays from ``origins``.

    Returns (directions (k, 3) unit float64, max_distances (k,) or None, usable (k,) bool):
    ``usable`` is False where a point light lies within the offset of the origin (lit).
    """
    if light.type == "directional":
        d = np.asarray(light.direction, np.float64)
        d = np.broadcast_to(d / np.linalg.norm(d), origins.shape)
        return d, None, np.ones(len(origins), bool)
    to_light = np.asarray(light.position, np.float64) - origins
    dist = _norm_rows(to_light)
    usable = dist > offsets
    safe = np.where(usable, dist, 1.0)[:, None]
    d = np.where(usable[:, None], to_light / safe, np.array([0.0, 1.0, 0.0]))
    return d, np.where(usable, dist - offsets, 1.0), usable


def hard_shadows(scene, position, normal, *, embree: EmbreeScene | None = None,
                 offset_scale=OFFSET_SCALE) -> np.ndarray:
    """Ray-traced hard shadows of the scene's light at G-buffer positions.

    One occlusion ray per pixel with geometry, from ``p + offset * n`` toward the light
    (directional: unbounded; point: up to the light, less the offset). Pixels facing away from
    the light get a ray too (it hits their own surface: shadowed).

    Parameters
    ----------
    scene : Scene
    position : (H, W, 3) array_like
        World positions, NaN (all three) where no geometry (``position.npy``, float32).
    normal : (H, W, 3) array_like
        Normals facing the viewer (normalised here); read only where there is geometry.
    embree : EmbreeScene, optional
        Reuse a built scene (built from ``scene`` when omitted).
    offset_scale : (float, float)
        ``(a, b)`` of :func:`shadow_ray_offset`.

    Returns
    -------
    (H, W) uint8
        1 occluded, 0 lit or no geometry.
    """
    p, n, geometry = _gbuffer_inputs(position, normal)
    embree = EmbreeScene(scene) if embree is None else embree
    out = np.zeros(geometry.shape, np.uint8)
    if not len(p):
        return out
    offsets = shadow_ray_offset(scene, p, offset_scale, eps=position_eps(position))
    origins = p + offsets[:, None] * n
    d, tmax, usable = _light_rays(scene.config.light, origins, offsets)
    hit = np.zeros(len(p), bool)
    if usable.any():
        hit[usable] = embree.occluded(origins[usable], d[usable],
                                      None if tmax is None else tmax[usable])
    out[geometry] = hit
    return out


def _orthonormal_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing unit ``axis`` (k, 3) to an orthonormal frame (Duff et al.)."""
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    sign = np.where(z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    t = np.stack([1.0 + sign * x * x * a, sign * b, -sign * x], axis=1)
    s = np.stack([b, sign + y * y * a, -y], axis=1)
    return t, s


def _strata(rays_per_pixel: int) -> tuple[int, int]:
    """(cos theta cells, phi cells) with product rays_per_pixel, as square as it divides."""
    nc = max(d for d in range(1, int(math.isqrt(rays_per_pixel)) + 1) if rays_per_pixel % d == 0)
    return nc, rays_per_pixel // nc


def _cone_samples(axis: np.ndarray, aperture_deg: float, rays_per_pixel: int, rng):
    """Yield the (k, 3) directions of one stratum at a time (see :func:`cone_directions`)."""
    k = len(axis)
    nc, nphi = _strata(rays_per_pixel)
    cos_max = math.cos(math.radians(aperture_deg) / 2.0)
    t, s = _orthonormal_basis(axis)
    rotation = rng.random(k)
    for i in range(nc):
        for j in range(nphi):
            u, v = rng.random(k), rng.random(k)
            cos_theta = 1.0 - (i + u) / nc * (1.0 - cos_max)
            sin_theta = np.sqrt(np.maximum(0.0, 1.0 - cos_theta * cos_theta))
            phi = 2.0 * np.pi * ((j + v) / nphi + rotation)
            yield ((sin_theta * np.cos(phi))[:, None] * t
                   + (sin_theta * np.sin(phi))[:, None] * s + cos_theta[:, None] * axis)


def cone_directions(axis, aperture_deg: float, rays_per_pixel: int, rng) -> np.ndarray:
    """Stratified directions, uniform over the solid angle of a cone around each axis.

    The cone has full apex angle ``aperture_deg``. Cells are a grid in (cos theta, phi) with
    ``rays_per_pixel`` cells (as square as it factors: 16 -> 4 x 4), one jittered sample per
    cell, and a random rotation in phi per axis (which keeps the stratification).

    Parameters
    ----------
    axis : (k, 3) float
        Unit cone axes.
    aperture_deg : float
        Full apex angle in degrees, 0 <= aperture < 180.
    rays_per_pixel : int
    rng : numpy.random.Generator

    Returns
    -------
    (rays_per_pixel, k, 3) float64
        Unit directions; sample ``i * n_phi + j`` lies in cos-theta cell i, phi cell j.
    """
    axis = np.ascontiguousarray(axis, np.float64).reshape(-1, 3)
    return np.stack(list(_cone_samples(axis, aperture_deg, rays_per_pixel, rng)))


def soft_shadows(scene, position, normal, *, aperture_deg: float, rays_per_pixel: int = 16,
                 seed: int = 0, embree: EmbreeScene | None = None,
                 offset_scale=OFFSET_SCALE) -> np.ndarray:
    """Fraction of a cone of shadow rays around the light direction that is occluded.

    Parameters
    ----------
    scene, position, normal, embree, offset_scale
        As for :func:`hard_shadows` (point lights: rays end at the light's distance).
    aperture_deg : float
        Full apex angle of the cone, 0 <= aperture_deg < 180.
    rays_per_pixel : int
        Samples per pixel, stratified in (cos theta, phi) (:func:`cone_directions`).
    seed : int
        Seeds the jitter: equal seeds give equal results.

    Returns
    -------
    (H, W) float32
        Occluded fraction in [0, 1], NaN where no geometry.
    """
    aperture = float(aperture_deg)
    if not (math.isfinite(aperture) and 0.0 <= aperture < 180.0):
        raise _fail("aperture_deg", f"expected 0 <= aperture_deg < 180, got {aperture_deg!r}")
    if isinstance(rays_per_pixel, bool) or int(rays_per_pixel) != rays_per_pixel \
            or rays_per_pixel < 1:
        raise _fail("rays_per_pixel", f"expected an integer >= 1, got {rays_per_pixel!r}")
    rays_per_pixel = int(rays_per_pixel)
    p, n, geometry = _gbuffer_inputs(position, normal)
    embree = EmbreeScene(scene) if embree is None else embree
    out = np.full(geometry.shape, np.nan, np.float32)
    if not len(p):
        return out
    offsets = shadow_ray_offset(scene, p, offset_scale, eps=position_eps(position))
    origins = p + offsets[:, None] * n
    axis, tmax, usable = _light_rays(scene.config.light, origins, offsets)
    axis = np.ascontiguousarray(axis)
    rng = np.random.default_rng(seed)
    count = np.zeros(len(p))
    for sample in _cone_samples(axis, aperture, rays_per_pixel, rng):
        if usable.any():
            count[usable] += embree.occluded(origins[usable], sample[usable],
                                             None if tmax is None else tmax[usable])
    out[geometry] = (count / rays_per_pixel).astype(np.float32)
    return out


# --------------------------------------------------------------------------------------------
# primary rays and the G-buffer check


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
            raise _fail(name, f"expected an integer >= 1, got {v!r}")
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
    p = _as_float64(position, "position")
    if p.ndim != 3 or p.shape[2] != 3:
        raise _fail("position", f"expected shape (H, W, 3), got {p.shape}")
    if not (rel_tol > 0):
        raise _fail("rel_tol", f"expected > 0, got {rel_tol!r}")
    h, w = p.shape[:2]
    camera = scene.config.camera if camera is None else camera
    ref = primary_hits(scene, camera, w, h) if reference is None else reference
    if ref["position"].shape != p.shape:
        raise _fail("reference", f"shape {ref['position'].shape} does not match {p.shape}")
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


# --------------------------------------------------------------------------------------------
# the cache
#
# One file an entry, ``<cache_dir>/<kind>/<key>.cache``: a header line, then the array's bytes.
# The header is a JSON object padded with spaces to a multiple of 64 bytes and ended by "\n":
# ``{"format": "cvcts-eval-cache", "version": 3, "kind": ..., "key": ..., "dtype": "<f4",
# "shape": [H, W], "nbytes": N, "sha256": ...}``, the sha256 of the N bytes that follow (the
# array in C order). An entry is used only if every one of those agrees with the file and with
# what its caller expects (shape, dtype, values); anything else is a bad entry: one line on
# stderr, the result computed again and the entry replaced. Entries are never read through a
# link, and a FIFO, device or directory in an entry's place is never read or waited on.

#: The cache's storage format: part of every key (an entry of an older format is a miss) and of
#: every entry's header. 3: one file an entry with its dtype, shape and sha256 (2: bare .npy).
CACHE_VERSION = 3
#: The file name ending of an entry.
CACHE_SUFFIX = ".cache"
#: The largest entry read when the caller does not say what shape and dtype it expects (bytes);
#: an entry over it is a bad entry, never read.
CACHE_ENTRY_LIMIT = 8 << 30

_CACHE_FORMAT = "cvcts-eval-cache"
_CACHE_SOURCE = "CVCTS_CACHE_DIR"
_HEADER_LIMIT = 64 << 10
_HEADER_ALIGN = 64
_CACHE_DTYPE_KINDS = "biufc"


def _cache_error(path, reason: str) -> CvctsError:
    return CvctsError(_CACHE_SOURCE, str(path), reason)


def cache_dir() -> Path:
    """``$CVCTS_CACHE_DIR``, or ``~/.cache/cvcts_eval`` (nothing is checked or created here:
    :func:`check_cache_dir` does that)."""
    env = os.environ.get("CVCTS_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    try:
        return Path.home() / ".cache" / "cvcts_eval"
    except RuntimeError:   # no HOME and no passwd entry
        raise _cache_error("-", "is not set and the home folder is unknown: set it to a "
                                "folder the reference cache may write") from None


def _folder(path: Path, *, create: bool, follow: bool) -> bool:
    """Whether ``path`` is a folder (created when missing and ``create``); anything else in its
    place is one :class:`CvctsError`. ``follow``: a link to a folder is taken (the cache's root,
    which the user names) or refused (a folder inside the cache)."""
    import stat

    for attempt in (0, 1):
        try:
            st = os.stat(path) if follow else os.lstat(path)
        except FileNotFoundError:
            if not create:
                return False
            try:
                path.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise _cache_error(path, f"cannot create the cache folder: {os_reason(exc)}") \
                    from None
            continue   # check what is there now (a link raced in, another process's mkdir)
        except NotADirectoryError:
            raise _cache_error(path, "is under a file, not a folder: the reference cache must "
                                     "be a folder") from None
        except OSError as exc:
            raise _cache_error(path, f"cannot inspect the cache folder: {os_reason(exc)}") \
                from None
        if not stat.S_ISDIR(st.st_mode):
            raise _cache_error(path, f"is {mode_name(st.st_mode)}, not a folder: the reference "
                                     f"cache must be a folder (remove it or set "
                                     f"CVCTS_CACHE_DIR elsewhere)")
        return True
    raise _cache_error(path, "cannot create the cache folder")   # pragma: no cover


def _probe_writable(folder: Path) -> None:
    """One :class:`CvctsError` unless a file can be made in ``folder`` (modes, a read-only
    filesystem, a full disk's quota: whatever the kernel says)."""
    import tempfile

    try:
        fd, name = tempfile.mkstemp(prefix=".probe-", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise _cache_error(folder, f"cannot write in the cache folder: {os_reason(exc)}") \
            from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)


def check_cache_dir() -> Path:
    """The cache folder, created if missing and checked writable; a file in its place, a path
    under a file, or a folder that cannot be created or written is one :class:`CvctsError`
    (source ``CVCTS_CACHE_DIR``). Cheap (a temporary file made and removed): commands call it
    before their expensive work, and :func:`cached` before it computes."""
    root = cache_dir()
    _folder(root, create=True, follow=True)
    _probe_writable(root)
    return root


def _canonical(value):
    """JSON-ready form of a key part; arrays become their dtype, shape and sha256."""
    if isinstance(value, np.ndarray) or (hasattr(value, "__array__") and not np.isscalar(value)):
        a = np.ascontiguousarray(value)
        return {"__array__": [a.dtype.str, list(a.shape), hashlib.sha256(a.tobytes()).hexdigest()]}
    if hasattr(value, "__dataclass_fields__"):
        from dataclasses import fields

        return {"__dataclass__": type(value).__name__,
                **{f.name: _canonical(getattr(value, f.name)) for f in fields(value)}}
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return {"__float__": float(value).hex()}  # exact, and inf/nan survive
    if value is None or isinstance(value, str):
        return value
    raise _fail("key_parts", f"cannot hash a {type(value).__name__} into a cache key")


def cache_key(kind: str, key_parts: dict) -> str:
    """sha256 hex digest of ``kind``, :data:`RAYTRACE_VERSION`, :data:`CACHE_VERSION`, the
    embreex version and the parts."""
    from importlib.metadata import version

    payload = {"kind": kind, "code": RAYTRACE_VERSION, "cache": CACHE_VERSION,
               "embreex": version("embreex"), "parts": _canonical(dict(key_parts))}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _raw(a: np.ndarray):
    """The bytes of C-contiguous ``a`` without a copy."""
    return memoryview(a).cast("B") if a.size else b""


def _entry_header(kind: str, key: str, a: np.ndarray) -> bytes:
    doc = {"format": _CACHE_FORMAT, "version": CACHE_VERSION, "kind": kind, "key": key,
           "dtype": a.dtype.str, "shape": [int(n) for n in a.shape], "nbytes": int(a.nbytes),
           "sha256": hashlib.sha256(_raw(a)).hexdigest()}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()
    # padded so the data starts aligned (numpy reads it in place)
    return text + b" " * (-(len(text) + 1) % _HEADER_ALIGN) + b"\n"


def _entry_array(buf: bytearray, kind: str, key: str) -> tuple[np.ndarray | None, str | None]:
    """The array of an entry's bytes, or why they are not a sound entry."""
    end = buf.find(b"\n", 0, _HEADER_LIMIT)
    if end < 0:
        return None, "no header line (not a cache entry, or cut short)"
    try:
        head = json.loads(bytes(buf[:end]))
    except (ValueError, RecursionError):
        return None, "its header is not JSON (damaged, or not a cache entry)"
    if not isinstance(head, dict) or head.get("format") != _CACHE_FORMAT:
        return None, "not a cvcts-eval cache entry"
    if head.get("version") != CACHE_VERSION:
        return None, f"format version {head.get('version')!r}, expected {CACHE_VERSION}"
    if head.get("kind") != kind or head.get("key") != key:
        return None, "its header names another entry (copied or renamed)"
    text, shape, nbytes, digest = (head.get(k) for k in ("dtype", "shape", "nbytes", "sha256"))
    try:
        dtype = np.dtype(text) if isinstance(text, str) else None
    except (TypeError, ValueError):
        dtype = None
    if (dtype is None or dtype.str != text or dtype.kind not in _CACHE_DTYPE_KINDS
            or dtype.fields is not None or dtype.subdtype is not None):
        return None, f"its header's dtype {text!r} is not a plain numeric dtype"
    if (not isinstance(shape, list) or len(shape) > 32
            or not all(type(n) is int and n >= 0 for n in shape)):
        return None, f"its header's shape {shape!r} is not a list of sizes"
    size = math.prod(shape)
    if type(nbytes) is not int or nbytes != size * dtype.itemsize:
        return None, f"its header's byte count {nbytes!r} does not match shape {shape} of {text}"
    if not (isinstance(digest, str) and len(digest) == 64):
        return None, "its header has no sha256"
    start = end + 1
    have = len(buf) - start
    if have != nbytes:
        return None, (f"truncated: {have:,} of its {nbytes:,} bytes of data" if have < nbytes
                      else f"{have - nbytes:,} bytes after its {nbytes:,} bytes of data")
    if hashlib.sha256(memoryview(buf)[start:]).hexdigest() != digest:
        return None, "checksum mismatch: its data changed after it was written"
    if not size:
        return np.empty(shape, dtype), None
    a = np.frombuffer(buf, dtype=dtype, count=size, offset=start).reshape(shape)
    return (a if a.flags.aligned else a.copy()), None


def _read_entry(path: Path, kind: str, key: str,
                limit: int) -> tuple[np.ndarray | None, str | None]:
    """``(array, None)`` for a sound entry, ``(None, None)`` for none, ``(None, why)`` for a bad
    one. Never follows a link, never waits on a FIFO, never reads more than ``limit`` bytes."""
    import errno
    import io
    import stat

    flags = (os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0)
             | getattr(os, "O_CLOEXEC", 0))
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        return None, None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return None, "a symbolic link (the cache never follows one)"
        return None, f"cannot be read: {os_reason(exc)}"
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            return None, f"{mode_name(st.st_mode)}, not a regular file"
        if st.st_size > limit:
            return None, f"{st.st_size:,} bytes, more than such an entry can be ({limit:,})"
        buf = bytearray(st.st_size)
        view, got = memoryview(buf), 0
        with io.FileIO(fd, "rb", closefd=False) as fh:
            while got < len(buf):
                n = fh.readinto(view[got:])
                if not n:
                    break
                got += n
        if got < len(buf):
            del buf[got:]
    except OSError as exc:
        return None, f"cannot be read: {os_reason(exc)}"
    finally:
        os.close(fd)
    return _entry_array(buf, kind, key)


def _unexpected(a: np.ndarray, shape, dtype, validate) -> str | None:
    """Why ``a`` is not what the caller expects, or None."""
    if dtype is not None and a.dtype != np.dtype(dtype):
        return f"holds {a.dtype} where {np.dtype(dtype)} is expected"
    if shape is not None and a.shape != tuple(shape):
        return f"has shape {a.shape} where {tuple(shape)} is expected"
    return None if validate is None else validate(a)


def _store_entry(path: Path, kind: str, key: str, a: np.ndarray) -> None:
    """Write ``a`` to a temporary beside ``path`` and rename it over ``path`` (a link or FIFO
    there is replaced, never written through)."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{time.monotonic_ns()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
                     | getattr(os, "O_CLOEXEC", 0), 0o644)
        with open(fd, "wb") as fh:
            fh.write(_entry_header(kind, key, a))
            fh.write(_raw(a))
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise _cache_error(path, f"cannot store the cache entry: {os_reason(exc)}") from None


def cached(kind: str, key_parts: dict, compute, *, shape=None, dtype=None,
           validate=None) -> np.ndarray:
    """Load ``kind``'s result for ``key_parts`` from the cache, or compute and store it.

    Parameters
    ----------
    kind : str
        A name for the kind of result (letters, digits, ``_``, ``-``): a sub-folder.
    key_parts : dict
        Everything the result depends on (arrays, dataclasses, numbers, strings, nested).
    compute : callable
        ``compute() -> np.ndarray``, called on a miss or a bad entry.
    shape, dtype : optional
        What the result must be. An entry of another shape or dtype is a bad entry.
    validate : callable, optional
        ``validate(array) -> str | None``: why a result of the right shape and dtype cannot be
        right (values out of range, ...), or None.

    Returns
    -------
    np.ndarray
        Stored as ``<cache_dir>/<kind>/<key>.cache`` (see the comment above: header with
        dtype, shape and sha256, then the bytes), written atomically. An entry that is damaged,
        fails its checksum, is not what the caller expects, or is not a regular file (a link, a
        FIFO, a directory: never followed or opened) is a bad entry: one ``note:`` line on
        stderr names it and why, and the result is computed again and stored over it.

    Raises
    ------
    CvctsError
        Source ``CVCTS_CACHE_DIR``: the cache folder (or its ``kind`` sub-folder) is a file or
        a link, lies under a file, or cannot be created or written -- before ``compute`` runs.
    ArrayValidationError
        ``compute`` returned an object array or a result that fails the same expectations.
    """
    import sys

    if not kind or not all(c.isalnum() or c in "_-" for c in kind):
        raise _fail("kind", f"expected letters, digits, '_' or '-', got {kind!r}")
    key = cache_key(kind, key_parts)
    root = cache_dir()
    folder = root / kind
    path = folder / f"{key}{CACHE_SUFFIX}"
    why, is_dir = None, False
    if _folder(root, create=False, follow=True) and _folder(folder, create=False, follow=False):
        limit = CACHE_ENTRY_LIMIT
        if shape is not None and dtype is not None:
            limit = _HEADER_LIMIT + math.prod(shape) * np.dtype(dtype).itemsize
        found, why = _read_entry(path, kind, key, limit)
        if found is not None:
            why = _unexpected(found, shape, dtype, validate)
            if why is None:
                return found
        is_dir = why is not None and os.path.isdir(path) and not os.path.islink(path)
    # a miss or a bad entry: the folder must take the new entry, checked before the work
    _folder(root, create=True, follow=True)
    _folder(folder, create=True, follow=False)
    _probe_writable(folder)
    if why is not None:
        tail = ("not stored: a directory is in its place (remove it)" if is_dir
                else "the entry is replaced")
        print(f"note: {path}: bad cache entry ({why}); computed again, {tail}", file=sys.stderr)
    result = np.asarray(compute())
    if result.dtype == object or result.dtype.kind not in _CACHE_DTYPE_KINDS \
            or result.dtype.fields is not None:
        raise _fail("compute", f"returned a {result.dtype} array; only plain numeric arrays can "
                               "be cached")
    wrong = _unexpected(result, shape, dtype, validate)
    if wrong is not None:
        raise _fail("compute", f"the {kind} result {wrong}")
    result = np.ascontiguousarray(result)
    if not is_dir:
        _store_entry(path, kind, key, result)
    return result


def _scene_key(scene) -> dict:
    return {"vertices": np.asarray(scene.vertices, np.float64),
            "faces": np.asarray(scene.faces, np.int64),
            "light": scene.config.light}


def _geometry(position: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels with geometry (all three coordinates finite)."""
    return np.isfinite(position).all(axis=-1)


def _gbuffer_shape(position: np.ndarray):
    """(H, W) of a well-formed G-buffer, else None (the trace itself says what is wrong)."""
    ok = position.ndim == 3 and position.shape[2] == 3 and position.dtype.kind in "fiu"
    return tuple(position.shape[:2]) if ok else None


def _hard_validator(position: np.ndarray):
    def validate(a: np.ndarray) -> str | None:
        top = int(a.max(initial=0))
        if top > 1:
            return f"holds {top} in a 0/1 mask ({int(np.count_nonzero(a > 1))} pixels)"
        stray = int(np.count_nonzero(a[~_geometry(position)]))
        if stray:
            return f"marks {stray} pixels without geometry as shadowed"
        return None
    return validate


def _soft_validator(position: np.ndarray, rays_per_pixel: int):
    def validate(a: np.ndarray) -> str | None:
        geometry = _geometry(position)
        off = int(np.count_nonzero(~np.isnan(a[~geometry])))
        if off:
            return f"has {off} values where there is no geometry (NaN expected)"
        on = a[geometry].astype(np.float64)
        bad = ~(np.isfinite(on) & (on >= 0.0) & (on <= 1.0))
        if bad.any():
            return f"has {int(bad.sum())} fractions outside [0, 1] or not finite"
        counts = on * rays_per_pixel
        if np.any(np.abs(counts - np.rint(counts)) > max(1e-3, 1e-6 * rays_per_pixel)):
            return f"has fractions that are no multiple of 1/{rays_per_pixel}"
        return None
    return validate


def _primary_validator(faces: int):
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


def hard_shadows_cached(scene, position, normal, *, offset_scale=OFFSET_SCALE,
                        embree: EmbreeScene | None = None) -> np.ndarray:
    """:func:`hard_shadows` through :func:`cached` (keyed by geometry, light, the G-buffer
    arrays, camera, size and offset constants). An entry is used only if it is a uint8 0/1
    mask of the G-buffer's shape, 0 wherever there is no geometry."""
    a, b = _offset_constants(offset_scale)
    position, normal = np.asarray(position), np.asarray(normal)
    parts = {**_scene_key(scene), "camera": scene.config.camera, "size": list(position.shape),
             "position": position, "normal": normal, "offset_scale": [a, b],
             "origin": None if embree is None else embree.origin}
    shape = _gbuffer_shape(position)
    return cached("hard_shadows", parts, lambda: hard_shadows(
        scene, position, normal, embree=embree, offset_scale=(a, b)),
        shape=shape, dtype=np.uint8, validate=None if shape is None else _hard_validator(position))


def soft_shadows_cached(scene, position, normal, *, aperture_deg: float,
                        rays_per_pixel: int = 16, seed: int = 0, offset_scale=OFFSET_SCALE,
                        embree: EmbreeScene | None = None) -> np.ndarray:
    """:func:`soft_shadows` through :func:`cached` (also keyed by aperture, rays, seed). An
    entry is used only if it is float32 of the G-buffer's shape, NaN exactly where there is no
    geometry and elsewhere a multiple of ``1 / rays_per_pixel`` in [0, 1]."""
    a, b = _offset_constants(offset_scale)
    position, normal = np.asarray(position), np.asarray(normal)
    parts = {**_scene_key(scene), "camera": scene.config.camera, "size": list(position.shape),
             "position": position, "normal": normal, "offset_scale": [a, b],
             "aperture_deg": float(aperture_deg), "rays_per_pixel": int(rays_per_pixel),
             "seed": int(seed), "origin": None if embree is None else embree.origin}
    shape = _gbuffer_shape(position)
    validate = None
    if shape is not None and int(rays_per_pixel) >= 1:
        validate = _soft_validator(position, int(rays_per_pixel))
    return cached("soft_shadows", parts, lambda: soft_shadows(
        scene, position, normal, aperture_deg=aperture_deg, rays_per_pixel=rays_per_pixel,
        seed=seed, embree=embree, offset_scale=(a, b)),
        shape=shape, dtype=np.float32, validate=validate)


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
