"""The one way to Embree: all of a scene's triangles as one robust geometry, and its two queries.

Embree (through ``embreex``) works in float32 only, so every world-space array is recentred in
float64 by an origin near the geometry (:attr:`Scene.render_origin` by default) before it is
cast, exactly as the GL layer does.

Facts about embreex 4.4 this module is built around (measured, see ``tests/test_raytrace.py``):

* ``EmbreeScene.run`` takes float32 C-contiguous arrays; ``query='OCCLUDED'`` returns int32, 0
  for occluded and -1 for clear. ``tnear`` is fixed at 0, so a ray that starts on a surface hits
  it: shadow-ray origins must be offset
  (:func:`cvcts_eval.reference.shadow_rays.shadow_ray_offset`).
* It does not check its inputs: direction or distance arrays shorter than the origins crash the
  process, and NaN origins, zero directions, NaN vertices and out-of-range indices come back
  "clear" without a word. So every array is validated first (:mod:`.arrays`,
  :class:`ArrayValidationError`), and :meth:`EmbreeScene.occluded` (with its twin for closest
  hits, :meth:`EmbreeScene.intersect`) is the only code that calls Embree.
* ``EmbreeScene(robust=True)`` calls ``rtcSetSceneFlags(scene, RTC_SCENE_FLAG_ROBUST)`` (it is
  also embreex's default); this module asks for it explicitly. Measured: without it ~5-10% of
  rays aimed exactly at the edges or vertices of a closed icosphere leak; with it none through
  edges, but a few per thousand through vertices of fine icospheres (subdivision 4-5; none on
  boxes or subdivision 2-3) still slip past the entry point. Rays that go on through a closed
  mesh are then caught by its far side, so only open meshes could leak at exact vertices.
"""

from __future__ import annotations

import time

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from ..errors import CvctsError
from .arrays import (SOURCE, as_float64, as_rows_of_three, finite_rows, first_bad_row, invalid,
                     to_float32, unit_directions)

__all__ = ["EmbreeScene", "RAYS_PER_CALL"]

#: Rays per embree call: bounds the float32 copies, and embreex's int counter.
RAYS_PER_CALL = 1 << 20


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
        self.scene = scene
        origin = scene.render_origin if origin is None else origin
        self.origin = as_float64(origin, "origin").reshape(-1)
        if self.origin.shape != (3,) or not np.isfinite(self.origin).all():
            raise invalid("origin", f"expected 3 finite numbers, got {np.asarray(origin)!r}")
        vertices = as_rows_of_three(scene.vertices, "vertices")
        bad = ~np.isfinite(vertices).all(axis=1)
        if bad.any():
            raise invalid("vertices", f"{int(bad.sum())} vertices are not finite (first: vertex "
                                      f"{first_bad_row(bad)})")
        faces = np.asarray(scene.faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
            raise invalid("faces", f"expected integer shape (m, 3), got {faces.dtype} "
                                   f"{faces.shape}")
        if len(faces) == 0:
            raise invalid("faces", "the scene has no triangles")
        out = (faces < 0) | (faces >= len(vertices))
        if out.any():
            row = first_bad_row(out)
            raise invalid("faces", f"face {row} indexes vertex {int(faces[out][0])}, outside "
                                   f"0..{len(vertices) - 1}")
        local = to_float32(vertices - self.origin, "vertices")
        self.vertex_count, self.triangle_count = len(vertices), len(faces)
        self.robust = bool(robust)
        self._embree = rtcore_scene.EmbreeScene(robust=self.robust)
        self._mesh = TriangleMesh(self._embree, local, np.ascontiguousarray(faces, np.int32))
        self.last_rays_per_second: float | None = None
        self.last_seconds: float | None = None

    # ----------------------------------------------------------------------------------------

    def _prepare(self, origins, directions, max_distances):
        """Validate and convert one query's arrays: (float32 origins, dirs, tfar), n."""
        o = as_rows_of_three(origins, "origins")
        d = as_rows_of_three(directions, "directions")
        n = len(o)
        if len(d) != n:
            raise invalid("directions", f"has {len(d)} rows for {n} origins (one direction per "
                                        "origin)")
        bad = ~finite_rows(o)
        if bad.any():
            raise invalid("origins", f"{int(bad.sum())} origins are not finite (first: row "
                                     f"{first_bad_row(bad)})")
        d = unit_directions(d, "directions")
        if max_distances is None:
            t = np.full(n, np.inf, np.float32)
        else:
            t64 = as_float64(max_distances, "max_distances")
            if t64.shape != (n,):
                raise invalid("max_distances", f"expected shape ({n},), got {t64.shape}")
            bad = ~(t64 > 0)  # NaN too
            if bad.any():
                raise invalid("max_distances", f"{int(bad.sum())} distances are not positive "
                                               f"(first: row {first_bad_row(bad)}, "
                                               f"{t64[first_bad_row(bad)]!r})")
            with np.errstate(over="ignore"):  # beyond float32: unbounded
                t = t64.astype(np.float32)
            # never trace further than asked: round down where float32 rounded up
            up = np.isfinite(t) & (t.astype(np.float64) > t64)
            t[up] = np.nextafter(t[up], np.float32(0))
            t = np.where(t > 0, t, np.float32(np.finfo(np.float32).tiny))  # underflow to 0
        o32 = to_float32(o - self.origin, "origins")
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
        for lo in range(0, n, RAYS_PER_CALL):
            hi = min(n, lo + RAYS_PER_CALL)
            t0 = time.perf_counter()
            res = self._embree.run(o32[lo:hi], d32[lo:hi], dists=t32[lo:hi].copy(),
                                   query="OCCLUDED")
            traced += time.perf_counter() - t0
            res = np.asarray(res)
            if res.shape != (hi - lo,) or np.any((res != 0) & (res != -1)):
                raise CvctsError(SOURCE, "-", "embreex returned an unexpected occlusion result "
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
        for lo in range(0, n, RAYS_PER_CALL):
            hi = min(n, lo + RAYS_PER_CALL)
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
