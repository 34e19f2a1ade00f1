"""The voxel truth: hard shadows traced exactly through CVCTS's own voxels. No GL.

Against the mesh truth (Embree on the triangles), CVCTS's error has two sources: the voxels
(resolution, voxelization variant, the cascades' reach) and the tracer (cone aperture, steps,
trilinear reads, the occlusion accumulation). The voxel truth separates them. It traces, with
Embree, the ray the cone tracer follows (the same start rule: the normal offset and the light
offset, in voxels of the coarsest cascade reached so far, as ``shaders/include/cone_trace.glsl``)
through the occupied voxels as solid boxes, each stretch of the ray against the cascade the cone
would sample there by position (the finest whose box contains it), up to the same maximum
distance. That is the best any tracer over these voxels and this start rule can do, so

* the *representation error* is the voxel truth against the mesh truth, and
* the *tracing error* is CVCTS against the voxel truth.

A user who sees the first dominate raises the resolution or changes the voxelization; the second,
the tracer. ``cvcts.tracer = "dda"`` traces exactly this on the GPU: its tracing error is 0 but
for float32 rounding at cell faces. (With ``cone_lod = "footprint"``, the default, the cone
reads a coarser cascade than this where its step would stride over a voxel: that coarsening
counts as the tracer's error.)
The boxes are the faces between occupied and empty voxels, merged into strips along
one axis (a ground plane's layer is a few hundred quads, not 2 x 512^2), in world coordinates in
float64 and recentred on the render origin before Embree sees float32
(:class:`cvcts_eval.reference.embree.EmbreeScene`).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ..methods.cvcts.cascades import RECEIVER_SLACK_VOXELS, select_cascade
from .embree import EmbreeScene

__all__ = ["Occupancy", "occupancy_faces", "VoxelOccluder", "voxel_truth_shadows", "ray_pieces",
           "RISE_MIN"]

#: The least height gained per unit of ray length in the light offset, as the shader (it keeps
#: ``0 / rise`` at 0 where the light is behind the surface).
RISE_MIN = 1e-6


class Occupancy:
    """The occupied voxels of one R^3 grid as sorted indices (no dense grid: a sparse cascade of
    2048^3 has a few million of its 8.6 billion voxels occupied).

    Parameters
    ----------
    occupancy : (R, R, R) bool indexed ``[x, y, z]``, or (N, 3) int indices
    resolution : int
        R; needed with indices, checked against a dense grid's shape.
    """

    def __init__(self, occupancy, resolution: int | None = None):
        a = np.asarray(occupancy)
        if a.dtype == bool:
            if a.ndim != 3 or len(set(a.shape)) != 1:
                raise ValueError(f"occupancy must be a cube (R, R, R), got shape {a.shape}")
            if resolution is not None and resolution != a.shape[0]:
                raise ValueError(f"occupancy of {a.shape[0]}^3 voxels, resolution {resolution}")
            resolution = a.shape[0]
            a = np.argwhere(a)
        elif a.ndim != 2 or a.shape[1] != 3 or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"occupancy must be (R, R, R) bool or (N, 3) integer indices, got "
                             f"{a.dtype} {a.shape}")
        if resolution is None:
            raise ValueError("occupancy given as indices needs its resolution")
        self.resolution = r = int(resolution)
        idx = a.astype(np.int64)
        if len(idx) and (idx.min() < 0 or idx.max() >= r):
            raise ValueError(f"voxel indices outside the {r}^3 grid")
        keys = np.unique((idx[:, 0] * r + idx[:, 1]) * r + idx[:, 2])
        self.keys = keys
        self.indices = np.stack([keys // (r * r), (keys // r) % r, keys % r], axis=1)

    @classmethod
    def of(cls, occupancy, resolution: int | None = None) -> "Occupancy":
        """``occupancy`` itself when it is one, else built from it (arguments as the class)."""
        return occupancy if isinstance(occupancy, cls) else cls(occupancy, resolution)

    def __len__(self) -> int:
        return len(self.keys)

    def contains(self, idx) -> np.ndarray:
        """Whether each (n, 3) index is occupied (indices outside the grid: no)."""
        idx = np.asarray(idx, np.int64).reshape(-1, 3)
        r = self.resolution
        ok = np.all((idx >= 0) & (idx < r), axis=1)
        keys = (idx[:, 0] * r + idx[:, 1]) * r + idx[:, 2]
        at = np.searchsorted(self.keys, keys)
        found = np.zeros(len(keys), bool)
        inside = at < len(self.keys)
        found[inside] = self.keys[at[inside]] == keys[inside]
        return ok & found


def occupancy_faces(occupancy, box_min, voxel_size) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of the occupied voxels as triangles.

    Parameters
    ----------
    occupancy : (R, R, R) bool indexed ``[x, y, z]``, or :class:`Occupancy`
        Voxel ``(i, j, k)`` spans ``box_min + [i, i + 1] * voxel_size`` (and so on).
    box_min : (3,) float
        World position of the grid's corner.
    voxel_size : float

    Returns
    -------
    vertices : (4q, 3) float64, world units
    faces : (2q, 3) int32
        Two triangles per quad; a quad is a run of unit faces, along one axis, that lie between
        an occupied and an empty voxel (or the grid's border). Closed: every occupied voxel's
        exposed sides are covered exactly once.

    Notes
    -----
    Works on the occupied voxels' indices, not the whole grid: each side's neighbour is a
    lookup in their sorted keys (3 x 512^3 of a scene like ours: a second or two a cascade).
    """
    occ = Occupancy.of(occupancy)
    box_min = np.asarray(box_min, dtype=np.float64).reshape(3)
    r = occ.resolution
    idx = occ.indices                                         # (N, 3) int64
    if not len(idx):
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32)
    quads = []
    for axis in range(3):
        u_axis, v_axis = (a for a in range(3) if a != axis)
        for step in (-1, 1):
            nb = idx.copy()
            nb[:, axis] += step
            inside = (nb[:, axis] >= 0) & (nb[:, axis] < r)
            exposed = ~inside
            exposed[inside] = ~occ.contains(nb[inside])
            f = idx[exposed]
            if not len(f):
                continue
            plane = f[:, axis] + (step > 0)
            u, v = f[:, u_axis], f[:, v_axis]
            order = np.lexsort((v, u, plane))
            plane, u, v = plane[order], u[order], v[order]
            # a run breaks where the plane or u changes or v skips
            new_run = np.ones(len(v), bool)
            new_run[1:] = (plane[1:] != plane[:-1]) | (u[1:] != u[:-1]) | (v[1:] != v[:-1] + 1)
            first = np.flatnonzero(new_run)
            last = np.append(first[1:], len(v)) - 1
            p = plane[first].astype(np.float64)
            uu = u[first].astype(np.float64)
            v0, v1 = v[first].astype(np.float64), v[last].astype(np.float64) + 1.0
            corners = np.empty((len(first), 4, 3))
            for c, (cu, cv) in enumerate(((uu, v0), (uu + 1.0, v0), (uu + 1.0, v1), (uu, v1))):
                corners[:, c, axis], corners[:, c, u_axis], corners[:, c, v_axis] = p, cu, cv
            quads.append(corners)
    q = np.concatenate(quads)
    vertices = box_min + q.reshape(-1, 3) * float(voxel_size)
    base = (np.arange(len(q)) * 4)[:, None]
    faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]]).astype(np.int32)
    return vertices, faces


class VoxelOccluder:
    """The occupied voxels of one grid as solid boxes, for occlusion queries.

    A segment is occluded where it crosses a boundary face (Embree over :func:`occupancy_faces`)
    or starts inside an occupied voxel (a lookup: a segment wholly inside the solid crosses no
    face). Parameters as :func:`occupancy_faces`; ``origin`` is the render origin Embree recentres
    on.
    """

    def __init__(self, occupancy, box_min, voxel_size, origin):
        self.occupancy = Occupancy.of(occupancy)
        self.box_min = np.asarray(box_min, dtype=np.float64).reshape(3)
        self.voxel_size = float(voxel_size)
        vertices, faces = occupancy_faces(self.occupancy, self.box_min, self.voxel_size)
        self.triangle_count = len(faces)
        self._embree = None
        if len(faces):
            mesh = SimpleNamespace(vertices=vertices, faces=faces, render_origin=origin)
            self._embree = EmbreeScene(mesh, origin)

    def inside(self, points) -> np.ndarray:
        """Whether each point lies in an occupied voxel (points outside the grid: no)."""
        r = self.occupancy.resolution
        idx = np.floor((np.asarray(points, np.float64) - self.box_min) / self.voxel_size)
        ok = np.all((idx >= 0) & (idx < r), axis=1)
        idx = np.clip(idx, 0, r - 1).astype(np.int64)
        return ok & self.occupancy.contains(idx)

    def occluded(self, origins, directions, lengths) -> np.ndarray:
        """Whether each segment ``origin + [0, length] * direction`` meets an occupied voxel."""
        hit = self.inside(origins)
        if self._embree is not None and (~hit).any():
            rest = ~hit
            hit[rest] = self._embree.occluded(np.asarray(origins)[rest],
                                              np.asarray(directions)[rest],
                                              np.asarray(lengths)[rest])
        return hit


def _slab(origin, direction, lo, hi):
    """Entry and exit ray parameters of the boxes [lo, hi] (closed), per ray; entry > exit: miss."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / direction
        t0 = (lo - origin) * inv
        t1 = (hi - origin) * inv
    # a direction component of 0: inside the slab -> (-inf, inf), outside -> empty
    zero = direction == 0.0
    inside = (origin >= lo) & (origin <= hi)
    t0 = np.where(zero, np.where(inside, -np.inf, np.inf), t0)
    t1 = np.where(zero, np.where(inside, np.inf, -np.inf), t1)
    near = np.max(np.minimum(t0, t1), axis=1)
    far = np.min(np.maximum(t0, t1), axis=1)
    return near, far


def _select(points, lows, highs) -> np.ndarray:
    """The finest cascade whose closed box contains each point, -1 for none (as the shader)."""
    out = np.full(len(points), -1, np.int64)
    for i in range(len(lows) - 1, -1, -1):
        inside = np.all((points >= lows[i]) & (points <= highs[i]), axis=1)
        out[inside] = i
    return out


def _stretch_pieces(ray, level, origin, direction, t, end, lows, highs) -> list:
    """The pieces of the stretches ``[t, end]`` of the rays ``ray`` on their level-``level``
    lines, each read from the finest cascade box containing it: the stretch inside box k less
    the part inside the finer boxes (as :func:`ray_pieces` returns them)."""
    pieces = []
    covered_lo = np.full(len(ray), np.inf)   # the part inside box k - 1, growing with k
    covered_hi = np.full(len(ray), -np.inf)
    for k in range(int(level.max()) + 1):
        near, far = _slab(origin, direction, lows[k], highs[k])
        lo, hi = np.maximum(near, t), np.minimum(far, end)
        has = (k <= level) & (hi > lo)
        # the box-k stretch minus the finer boxes' stretch (nested: one interval inside it,
        # so at most two pieces; none covered yet: the whole stretch, once)
        none = covered_hi < covered_lo
        for a, b, only in ((lo, np.minimum(hi, covered_lo), True),
                           (np.maximum(lo, covered_hi), hi, False)):
            sel = has & (b > a) & (only | ~none)
            if sel.any():
                pieces.append((ray[sel], np.full(int(sel.sum()), k),
                               origin[sel] + direction[sel] * a[sel, None], (b - a)[sel]))
        covered_lo = np.where(has, np.minimum(covered_lo, lo), covered_lo)
        covered_hi = np.where(has, np.maximum(covered_hi, hi), covered_hi)
    return pieces


def ray_pieces(position, normal, direction, limit, cascades, *, start_bias_voxels: float,
               light_bias_voxels: float, light_bias_max_voxels: float = 64.0,
               start_slope_voxels: float = 0.0):
    """The stretches of each shadow ray the cone tracer samples, and the cascade of each.

    Follows ``trace_shadow_cone``: the ray of level L starts at ``x + n * lift * v_L``, ``lift``
    ``start_bias + start_slope * (1 - clamp(N.L, 0, 1))`` (``slope_offset``), and
    its march at ``max(t, light_bias * v_L / max(N.L, light_bias / light_bias_max))``; L is the
    coarsest cascade the ray has entered, raised whenever the ray leaves L's box (the offsets then
    grow and the ray moves to the new level's line); each point is read from the finest cascade
    containing it. (The voxel truth reads every voxel unfiltered, as boxes: the tracer's
    ``nearest_voxels`` is what it does everywhere.)

    Parameters
    ----------
    position, normal, direction : (m, 3) float64
        Surface points, unit normals, unit directions toward the light.
    limit : (m,) float64
        Longest ray distance (the cone's ``max_distance``, or the distance to a point light).
    cascades : sequence of :class:`cvcts_eval.methods.cvcts.cascades.Cascade`, finest first,
        nested.

    Returns
    -------
    list of (ray index (p,) int64, cascade (p,) int64, origin (p, 3) float64, length (p,))
        Each piece: the ray it belongs to, the cascade to test it against, and the segment
        ``origin + [0, length] * direction`` (length > 0).
    """
    x = np.asarray(position, np.float64)
    n = np.asarray(normal, np.float64)
    d = np.asarray(direction, np.float64)
    limit = np.asarray(limit, np.float64)
    lows = np.array([c.box_min for c in cascades])
    highs = np.array([c.box_max for c in cascades])
    voxels = np.array([c.voxel_size for c in cascades])
    n_dot_l = np.einsum("ij,ij->i", n, d)
    rise = np.maximum(np.maximum(n_dot_l, light_bias_voxels / light_bias_max_voxels), RISE_MIN)
    lift = start_bias_voxels + start_slope_voxels * (1.0 - np.clip(n_dot_l, 0.0, 1.0))
    ray = np.arange(len(x))
    level = select_cascade(x, cascades, RECEIVER_SLACK_VOXELS)   # the shader's select_receiver
    t = np.zeros(len(x))
    keep = level >= 0
    ray, level, t = ray[keep], level[keep], t[keep]
    pieces = []
    for _ in range(4 * len(cascades) + 4):   # each pass raises the level or ends the ray
        if not len(ray):
            break
        # move to the line of the current level and raise it while the start lies outside it
        for _ in range(len(cascades)):
            t = np.maximum(t, light_bias_voxels * voxels[level] / rise[ray])
            origin = x[ray] + n[ray] * (lift[ray] * voxels[level])[:, None]
            c = _select(origin + d[ray] * t[:, None], lows, highs)
            up = c > level
            if not up.any():
                break
            level = np.where(up, c, level)
        out = (c < 0) | (t > limit[ray])
        ray, level, t, origin = ray[~out], level[~out], t[~out], origin[~out]
        if not len(ray):
            break
        # this line until it leaves the level's box (or reaches the limit) ...
        _, exit_ = _slab(origin, d[ray], lows[level], highs[level])
        end = np.minimum(exit_, limit[ray])
        # ... read from the finest box containing each point
        pieces += _stretch_pieces(ray, level, origin, d[ray], t, end, lows, highs)
        # past the box: the next level, on its own line
        go_on = (exit_ < limit[ray]) & (level < len(cascades) - 1)
        ray, t = ray[go_on], exit_[go_on]
        level = level[go_on] + 1
    return pieces


def voxel_truth_shadows(scene, position, normal, to_light, cascades, occupancies, *,
                        evaluated, origin=None) -> np.ndarray:
    """Hard shadows traced through the voxels (module docstring).

    Parameters
    ----------
    scene : Scene
        For the light and the ``[cvcts]`` start rule and maximum distance.
    position, normal : (H, W, 3) float
        The G-buffer.
    to_light : (H, W, 3) float
        Unit directions toward the light (:func:`cvcts_eval.metrics.light_directions`).
    cascades : sequence of Cascade
        The frame's cascades, finest first.
    occupancies : sequence of (R, R, R) bool, (N, 3) int indices or :class:`Occupancy`
        Each cascade's voxels, indexed ``[x, y, z]`` (``CvctsMethod.voxels`` or ``.occupied``).
    evaluated : (H, W) bool
        The pixels to trace (the metrics' evaluated pixels); the others are 0.
    origin : (3,) float, optional
        Render origin (default ``scene.render_origin``).

    Returns
    -------
    (H, W) uint8
        1 where the voxels occlude the ray, 0 elsewhere.
    """
    cv = scene.config.cvcts
    sel = np.asarray(evaluated, bool)
    out = np.zeros(sel.shape, np.uint8)
    if not sel.any():
        return out
    x = np.asarray(position, np.float64)[sel]
    n = np.asarray(normal, np.float64)[sel]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = np.asarray(to_light, np.float64)[sel]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    limit = np.full(len(x), float(cv.resolved_max_distance()))
    light = scene.config.light
    if light.type == "point":
        limit = np.minimum(limit, np.linalg.norm(np.asarray(light.position) - x, axis=1))
    pieces = ray_pieces(x, n, d, limit, cascades, start_bias_voxels=cv.start_bias_voxels,
                        start_slope_voxels=cv.start_slope_voxels,
                        light_bias_voxels=cv.light_bias_voxels,
                        light_bias_max_voxels=cv.light_bias_max_voxels)
    origin = scene.render_origin if origin is None else origin
    hit = np.zeros(len(x), bool)
    for k, (cascade, occ) in enumerate(zip(cascades, occupancies)):
        mine = [(r, o, s) for r, c, o, s in pieces if c[0] == k]
        occ = Occupancy.of(occ, cascade.resolution)
        if not mine or not len(occ):
            continue
        rays = np.concatenate([r for r, _, _ in mine])
        todo = ~hit[rays]
        if not todo.any():
            continue
        grid = VoxelOccluder(occ, cascade.box_min, cascade.voxel_size, origin)
        o = np.concatenate([o for _, o, _ in mine])[todo]
        s = np.concatenate([s for _, _, s in mine])[todo]
        rays = rays[todo]
        hit[rays[grid.occluded(o, d[rays], s)]] = True
    out[sel] = hit
    return out
