"""Exact CPU reference voxelizers (pure numpy). Test-only: it lives in ``tests/``.

This module is the ground truth against which GPU voxelization (plain
rasterization and geometry-shader conservative dilation) is compared
(``tests/test_voxelize.py``; its own tests: ``tests/test_voxel_reference.py``).

Conventions
-----------
* Coordinates are *voxel coordinates*: the grid spans ``[0, R]^3`` and voxel
  ``(i, j, k)`` is the **closed** box ``[i, i+1] x [j, j+1] x [k, k+1]``.
  Output grids are ``(R, R, R)`` bool arrays indexed ``[i, j, k]`` = ``[x, y, z]``.
* Triangles are **closed** sets (interior, edges and vertices).  A triangle and
  a box overlap when they share at least one point, so *touching counts*: a
  triangle lying in the plane ``x = 4`` marks voxels with ``i = 3`` and ``i = 4``;
  a vertex exactly on a voxel corner marks all 8 voxels around that corner.
* Exactness: every predicate is first evaluated in float64 together with a
  rigorous forward error bound (or, for the SAT, detected to be error-free when
  all inputs are short dyadic numbers, e.g. integers or multiples of 1/256 in a
  64-grid).  Results whose sign cannot be certified are recomputed with exact
  integer arithmetic (every float64 is a dyadic rational, so inputs are
  rescaled by a common power of two to Python ints held in numpy object
  arrays).  The results are therefore exact for the given float64 inputs, not
  merely "correct up to rounding".
* Degenerate (zero-area) triangles are handled by the same SAT: the triangle
  normal is the zero vector, its projection interval and box radius are both
  0 and the strict separation test ``0 > 0`` never fires, i.e. the axis is
  effectively skipped; zero edge cross products are skipped the same way.
  The remaining axes (3 box face normals, and ``d x e_k`` for the segment
  direction ``d``) are exactly the separating axes of a segment (or a point)
  against a box, so a degenerate triangle marks exactly the voxels that its
  segment / point touches.  Plain (center-sample) rasterization, like GPU
  rasterization, produces nothing for zero-area triangles.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = [
    "snap_grid",
    "triangle_box_overlap",
    "voxelize_conservative",
    "voxelize_center_sample",
]

# Unit roundoff of float64.
_U = 2.0**-53
# Tiny absolute slack covering underflow in the float filters.
_TINY = 2.0**-1000
# Number of (triangle, box) pairs evaluated per vectorized chunk.
_CHUNK = 8192
_EYE = np.eye(3)


def snap_grid(grid, steps: int):
    """Grid coordinates snapped as the GPU voxelizers snap their vertices (``snap_grid`` in
    ``shaders/voxelize.glsl``): to the nearest multiple of ``1 / steps`` voxel (halves up) where
    float32 holds that step (``|g| < 2^23 / steps``); ``steps = 0`` snaps nothing."""
    g = np.asarray(grid, np.float64)
    if not steps:
        return g
    return np.where(np.abs(g) < 2.0 ** 23 / steps, np.floor(g * steps + 0.5) / steps, g)


# --------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------


def _cross(a, b):
    """Cross product over the last axis; works for float and object arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    comps = [a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0]
    if np.asarray(a).dtype == object or np.asarray(b).dtype == object:
        # keep Python ints (never let numpy narrow 0-d results to int64)
        comps = [np.asarray(c, dtype=object) for c in comps]
    return np.stack(comps, axis=-1)


def _cross_abs(a, b):
    """Magnitude bound ``|a1 b2| + |a2 b1|, ...`` of a cross product (a, b >= 0)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 + a2 * b1, a2 * b0 + a0 * b2, a0 * b1 + a1 * b0], axis=-1)


def _dyadic_parts(x):
    """Split nonzero float64 values as ``x = odd * 2**exp`` (odd int64, exp int64)."""
    mant, ex = np.frexp(x)
    m = np.ldexp(mant, 53).astype(np.int64)  # exact: |mant| < 1
    low = m & -m  # lowest set bit (power of two)
    tz = np.frexp(low.astype(np.float64))[1].astype(np.int64) - 1
    return m >> tz, ex.astype(np.int64) - 53 + tz


def _short_dyadic(arrays, max_bits):
    """True if all values are ``X * 2**-q`` with integers ``|X| < 2**max_bits``.

    Used to certify that a float64 evaluation of a low-degree polynomial is
    free of rounding (all intermediates are then exactly representable).
    """
    x = np.concatenate([np.ravel(a) for a in arrays])
    x = x[x != 0]
    if x.size == 0:
        return True
    _, low_exp = _dyadic_parts(x)
    q = -int(low_exp.min())
    top = int(np.frexp(np.abs(x).max())[1])  # max|x| < 2**top
    bits = top + q
    # keep every intermediate a normal float (no under/overflow)
    return bits <= max_bits and abs(q) <= 300 and abs(top) <= 300


def _to_scaled_ints(arrays, max_exp=None):
    """Exact integer images of float64 arrays under one common power-of-two scale.

    Parameters
    ----------
    arrays : sequence of ndarray of float64
        Finite values.
    max_exp : int, optional
        Upper bound for the common exponent (to make extra constants integral).

    Returns
    -------
    ints : list of ndarray of object (Python int)
        ``arrays[j] == ints[j] * 2.0**E`` exactly, same shapes.
    E : int
        The common exponent.
    """
    parts = []
    exps = [] if max_exp is None else [int(max_exp)]
    for a in arrays:
        a = np.asarray(a, dtype=np.float64)
        nz = a != 0
        odd = np.zeros(a.shape, dtype=np.int64)
        ex = np.zeros(a.shape, dtype=np.int64)
        if nz.any():
            odd[nz], ex[nz] = _dyadic_parts(a[nz])
            exps.append(int(ex[nz].min()))
        parts.append((odd, ex, nz))
    E = min(exps) if exps else 0
    ints = []
    for odd, ex, nz in parts:
        shift = np.where(nz, ex - E, 0).astype(object)
        ints.append(np.left_shift(odd.astype(object), shift))
    return ints, E


def _quiet_fp(fn):
    """Silence float overflow/invalid warnings: non-finite intermediates are
    detected explicitly and routed to the exact integer path."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            return fn(*args, **kwargs)

    return wrapper


def _check_triangles(triangles):
    tri = np.asarray(triangles, dtype=np.float64)
    if tri.ndim < 2 or tri.shape[-2:] != (3, 3):
        raise ValueError(f"triangles must have shape (m, 3, 3), got {tri.shape}")
    tri = tri.reshape(-1, 3, 3)
    if not np.all(np.isfinite(tri)):
        raise ValueError("triangles must be finite")
    return tri


def _check_resolution(resolution):
    if isinstance(resolution, (bool, np.bool_)) or not isinstance(
        resolution, (int, np.integer)
    ):
        raise TypeError("resolution must be an integer")
    R = int(resolution)
    if R < 1:
        raise ValueError("resolution must be >= 1")
    return R


# --------------------------------------------------------------------------
# separating-axis test, paired form: pair p = (V[p], bm[p], h[p])
# --------------------------------------------------------------------------

# error-bound factors (>= 2x the derived worst case)
_GAMMA_EDGE = 16 * _U
_GAMMA_NORMAL = 32 * _U


def _sat_axes(f):
    """The 10 non-face SAT axes: 9 edge x box-axis cross products + normal.

    f : (n, 3, 3) edges ``f[:, j] = v[j+1] - v[j]``  ->  (n, 10, 3)
    """
    eye = _EYE if f.dtype != object else _EYE.astype(np.int64).astype(object)
    edge_axes = _cross(f[:, :, None, :], eye[None, None, :, :]).reshape(-1, 9, 3)
    normal = _cross(f[:, 0], f[:, 1])[:, None, :]
    return np.concatenate([edge_axes, normal], axis=1)


@_quiet_fp
def _sat_classify_float(V, bm, h):
    """Float64 SAT with certified error bounds.

    Parameters
    ----------
    V : (n, 3, 3) float64
        Triangle vertices ``V[p, vertex, xyz]``.
    bm, h : (n, 3) float64
        Box minimum corner and half extents (``h >= 0``).

    Returns
    -------
    sep, nosep : (n,) bool
        ``sep``: certainly separated (disjoint).  ``nosep``: certainly no axis
        separates (closed sets overlap).  Neither: undecided in float64.
    """
    exact = _short_dyadic((V, bm, h), max_bits=15)  # degree-3 terms fit 53 bits

    # ---- 3 box face normals (exact comparisons where bm + 2h is exact) ----
    vmin = V.min(axis=1)
    vmax = V.max(axis=1)
    h2 = 2.0 * h
    bmax = bm + h2
    z = bmax - bm
    err = (bm - (bmax - z)) + (h2 - z)  # TwoSum: true bmax == bmax + err
    d_hi = vmin - bmax  # sign of fl(a - b) is exact
    aerr = 2.0 * np.abs(err)
    sep_f = (d_hi > aerr) | (vmax < bm)
    nosep_f = ((d_hi < -aerr) | ((err == 0) & (vmin <= bmax))) & (vmax >= bm)

    # ---- 9 edge axes + triangle normal ----
    c = bm + h
    w = V - c[:, None, :]
    f = np.roll(V, -1, axis=1) - V
    axes = _sat_axes(f)  # (n, 10, 3)
    p = np.einsum("nai,nvi->nav", axes, w)  # (n, 10, 3)
    r = np.einsum("nai,ni->na", np.abs(axes), h)  # (n, 10)
    with np.errstate(invalid="ignore", over="ignore"):
        margin = np.maximum(p.min(axis=-1) - r, -r - p.max(axis=-1))
        if exact:
            bound = 0.0
        else:
            Vabs = np.abs(V)
            Wabs = Vabs.max(axis=1) + np.abs(bm) + h  # >= |w| (+ rounding)
            F = Vabs + np.roll(Vabs, -1, axis=1)  # >= |f|
            Aabs = np.concatenate(
                [
                    np.abs(_cross(F[:, :, None, :], _EYE[None, None])).reshape(-1, 9, 3),
                    _cross_abs(F[:, 0], F[:, 1])[:, None, :],
                ],
                axis=1,
            )
            mag = np.einsum("nai,ni->na", Aabs, Wabs + h)
            gamma = np.array([_GAMMA_EDGE] * 9 + [_GAMMA_NORMAL])
            bound = gamma * mag + _TINY
        sep_a = margin > bound
        nosep_a = margin <= -bound  # closed boxes: margin == 0 is touching
    sep = sep_f.any(axis=-1) | sep_a.any(axis=-1)
    nosep = nosep_f.all(axis=-1) & nosep_a.all(axis=-1)
    return sep, nosep


def _sat_separated_exact(V, bm, h):
    """Exact SAT in integer arithmetic. Same inputs as the float version.

    Returns
    -------
    (n,) bool
        True where a separating axis exists (closed triangle and box disjoint).
    """
    (Vi, bmi, hi), _ = _to_scaled_ints([V, bm, h])
    vmin = Vi.min(axis=1)
    vmax = Vi.max(axis=1)
    sep = ((vmin > bmi + 2 * hi) | (vmax < bmi)).any(axis=-1)
    w = Vi - (bmi + hi)[:, None, :]
    f = np.roll(Vi, -1, axis=1) - Vi
    axes = _sat_axes(f)
    p = (axes[:, :, None, :] * w[:, None, :, :]).sum(axis=-1)  # (n, 10, 3)
    r = (np.abs(axes) * hi[:, None, :]).sum(axis=-1)  # (n, 10)
    sep |= ((p.min(axis=-1) > r) | (p.max(axis=-1) < -r)).any(axis=-1)
    return np.asarray(sep, dtype=bool)


@_quiet_fp
def _overlap_pairs(V, bm, h):
    """Exact closed triangle/box overlap for paired arrays (see _sat_classify_float)."""
    out = np.zeros(len(V), dtype=bool)
    for s in range(0, len(V), _CHUNK):
        sl = slice(s, s + _CHUNK)
        Vs, bs, hs = V[sl], bm[sl], h[sl]
        sep, nosep = _sat_classify_float(Vs, bs, hs)
        res = nosep.copy()
        amb = ~sep & ~nosep
        if amb.any():
            res[amb] = ~_sat_separated_exact(Vs[amb], bs[amb], hs[amb])
        out[sl] = res
    return out


# --------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------


@_quiet_fp
def triangle_box_overlap(triangles, box_min, box_half):
    """Exact overlap test between closed triangles and closed axis-aligned boxes.

    Separating-axis test of Akenine-Möller (2001): the 3 box face normals, the
    triangle normal and the 9 cross products of triangle edges with the box
    axes.  An axis separates only if the projection intervals are *strictly*
    disjoint, so touching (a shared face, edge or corner point) counts as
    overlap.  Zero axes (degenerate triangle normal, edges parallel to a box
    axis, zero-length edges) never separate and are thereby skipped, which
    makes segments and points (zero-area triangles) work correctly.  The result
    is exact for the given float64 values (float filter with certified error
    bounds, exact integer fallback).

    Parameters
    ----------
    triangles : array_like, shape (m, 3, 3) or (3, 3)
        Vertices ``triangles[t, vertex, xyz]`` (float64, finite).
    box_min : array_like, shape (..., 3)
        Minimum corner of each box.
    box_half : array_like, shape (..., 3) or scalar
        Half extents (>= 0); the box is ``[box_min, box_min + 2 * box_half]``.
        ``box_min`` and ``box_half`` are broadcast together to ``B + (3,)``.

    Returns
    -------
    ndarray of bool, shape (m,) + B
        ``out[t, b]`` is True where triangle ``t`` and box ``b`` intersect.
        For ``box_min`` of shape ``(k, 3)`` this is ``(m, k)``; for a single
        ``(3, 3)`` triangle the leading ``m`` axis is dropped.

    Raises
    ------
    ValueError
        On bad shapes, non-finite input or negative half extents.
    """
    tri = np.asarray(triangles, dtype=np.float64)
    single = tri.ndim == 2
    if single:
        tri = tri[None]
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        raise ValueError(f"triangles must have shape (m, 3, 3), got {tri.shape}")
    bm, bh = np.broadcast_arrays(
        np.asarray(box_min, dtype=np.float64), np.asarray(box_half, dtype=np.float64)
    )
    if bm.ndim == 0 or bm.shape[-1] != 3:
        raise ValueError("box_min / box_half must broadcast to shape (..., 3)")
    if not (np.all(np.isfinite(tri)) and np.all(np.isfinite(bm)) and np.all(np.isfinite(bh))):
        raise ValueError("inputs must be finite")
    if np.any(bh < 0):
        raise ValueError("box_half must be >= 0")
    bshape = bm.shape[:-1]
    bm = np.ascontiguousarray(bm).reshape(-1, 3)
    bh = np.ascontiguousarray(bh).reshape(-1, 3)
    m, k = tri.shape[0], bm.shape[0]
    out = np.zeros((m, k), dtype=bool)
    if m and k:
        tb = max(1, _CHUNK // k)  # triangles per block
        for t0 in range(0, m, tb):
            tt = tri[t0 : t0 + tb]
            n = len(tt)
            V = np.repeat(tt, k, axis=0)
            res = _overlap_pairs(V, np.tile(bm, (n, 1)), np.tile(bh, (n, 1)))
            out[t0 : t0 + n] = res.reshape(n, k)
    out = out.reshape((m,) + bshape)
    return out[0] if single else out


@_quiet_fp
def _plane_keep(V, centres, half):
    """Cheap certified prefilter: False only where the triangle's plane misses the box.

    V : (3, 3); centres : (K, 3) box centres; half : scalar half extent.
    """
    f0 = V[1] - V[0]
    f1 = V[2] - V[1]
    n = _cross(f0, f1)
    Nabs = _cross_abs(np.abs(V[1]) + np.abs(V[0]), np.abs(V[2]) + np.abs(V[1]))
    with np.errstate(invalid="ignore", over="ignore"):
        d = (centres - V[0]) @ n
        r = half * np.abs(n).sum()
        mag = (np.abs(centres) + np.abs(V[0])) @ Nabs + half * Nabs.sum()
        bound = 64 * _U * mag + _TINY
        drop = np.abs(d) - r > bound  # NaN -> keep
    return ~drop


@_quiet_fp
def voxelize_conservative(triangles, resolution):
    """Exact conservative voxelization (closed voxels vs closed triangles).

    Parameters
    ----------
    triangles : array_like, shape (m, 3, 3)
        Vertices in voxel coordinates: the grid spans ``[0, R]^3`` and voxel
        ``(i, j, k)`` is the closed box ``[i, i+1] x [j, j+1] x [k, k+1]``.
    resolution : int
        Grid size ``R`` (>= 1).

    Returns
    -------
    ndarray of bool, shape (R, R, R)
        Indexed ``[i, j, k]`` (x, y, z); True where the closed voxel box and the
        closed triangle share a point (touching counts: a triangle on the plane
        ``x = i`` marks both layers ``i - 1`` and ``i``, a vertex on a lattice
        point marks up to 8 voxels).  Triangles partly outside the grid mark
        only the voxels inside it (a triangle on the grid boundary plane
        ``x = 0`` or ``x = R`` marks layer ``0`` or ``R - 1``).  Degenerate
        triangles mark exactly the voxels touched by their segment or point
        (zero SAT axes never separate, see module docstring).

    Notes
    -----
    Per triangle: voxels of the closed bounding box (``i`` in
    ``[ceil(min) - 1, floor(max)]``, clipped to the grid) are prefiltered by a
    certified plane test and then decided by the exact SAT of
    :func:`triangle_box_overlap`.
    """
    tri = _check_triangles(triangles)
    R = _check_resolution(resolution)
    grid = np.zeros((R, R, R), dtype=bool)
    for V in tri:
        lo = np.clip(np.ceil(V.min(axis=0)) - 1, 0, R).astype(np.int64)
        hi = np.clip(np.floor(V.max(axis=0)), -1, R - 1).astype(np.int64)
        if np.any(hi < lo):
            continue
        ax = [np.arange(a, b + 1) for a, b in zip(lo, hi)]
        idx = np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1).reshape(-1, 3)
        bmin = idx.astype(np.float64)
        keep = _plane_keep(V, bmin + 0.5, 0.5)
        idx, bmin = idx[keep], bmin[keep]
        if len(idx) == 0:
            continue
        K = len(idx)
        ok = _overlap_pairs(np.broadcast_to(V, (K, 3, 3)), bmin, np.full((K, 3), 0.5))
        hit = idx[ok]
        grid[hit[:, 0], hit[:, 1], hit[:, 2]] = True
    return grid


_AXIS_NAMES = {"x": 0, "y": 1, "z": 2}


def _exact_normal(V):
    """Exact normal of a triangle as Python ints (common positive scale)."""
    (Vi,), _ = _to_scaled_ints([V])
    return _cross(Vi[1] - Vi[0], Vi[2] - Vi[0])


@_quiet_fp
def voxelize_center_sample(triangles, resolution, axis_select="dominant"):
    """Exact reference for plain (non-conservative) voxelization by rasterization.

    For each triangle a projection axis ``d`` is chosen; the triangle is
    projected onto the two other axes ``(u, v)`` (in increasing axis order) and
    a voxel column ``(a, b)`` is covered when the projected voxel centre
    ``(a + 0.5, b + 0.5)`` lies inside the projected triangle.  The depth
    coordinate ``t`` of the triangle's plane above that centre gives the voxel
    ``floor(t)`` along ``d``.

    Parameters
    ----------
    triangles : array_like, shape (m, 3, 3)
        Vertices in voxel coordinates (see :func:`voxelize_conservative`).
    resolution : int
        Grid size ``R`` (>= 1).
    axis_select : {"dominant", 0, 1, 2, "x", "y", "z"}, optional
        ``"dominant"`` (default): the axis of the largest ``|n_d|`` of the
        triangle normal ``n = (v1 - v0) x (v2 - v0)``, ties resolved to the
        lowest axis index (computed exactly).  An axis index / name forces that
        projection axis for every triangle.

    Returns
    -------
    ndarray of bool, shape (R, R, R)
        Indexed ``[i, j, k]`` (x, y, z).

    Notes
    -----
    * Edge test: *inclusive and top-left-free*.  With the three 2-D edge
      functions ``E_e(P) = cross(B - A, P - A)`` oriented by the sign of the
      projected area, a centre is inside iff all ``E_e >= 0``; centres exactly
      on an edge or vertex are covered, so a centre on an edge shared by two
      triangles is covered by both (no top-left tie breaking, never a gap).
    * Depth: ``k = floor(t)``; the closed far face is clamped, i.e. ``t == R``
      gives ``k = R - 1``; any other ``t`` outside ``[0, R)`` is dropped
      (depth clipping).  Columns outside ``[0, R)^2`` do not exist.
    * Zero projected area (degenerate triangles, or ``n_d == 0`` for a forced
      axis) produces nothing.
    * All decisions (axis choice, edge signs, floor) are exact for the float64
      input: float evaluation with certified error bounds, exact integer
      fallback for undecided centres.  Hence every covered voxel contains the
      triangle point above its centre, so this result is always a subset of
      :func:`voxelize_conservative`.
    """
    tri = _check_triangles(triangles)
    R = _check_resolution(resolution)
    if isinstance(axis_select, str):
        if axis_select == "dominant":
            forced = None
        elif axis_select in _AXIS_NAMES:
            forced = _AXIS_NAMES[axis_select]
        else:
            raise ValueError(f"unknown axis_select {axis_select!r}")
    elif isinstance(axis_select, (int, np.integer)) and 0 <= int(axis_select) <= 2:
        forced = int(axis_select)
    else:
        raise ValueError(f"unknown axis_select {axis_select!r}")

    grid = np.zeros((R, R, R), dtype=bool)
    for V in tri:
        n_ex = _exact_normal(V)
        if forced is None:
            mags = [abs(x) for x in n_ex]
            if max(mags) == 0:
                continue
            d = mags.index(max(mags))  # first maximum -> lowest axis on ties
        else:
            d = forced
        if n_ex[d] == 0:
            continue
        u, v = [a for a in range(3) if a != d]
        # sign of the projected (u, v) area: +n_d for d in {0, 2}, -n_d for d == 1
        orient = (1 if n_ex[d] > 0 else -1) * (-1 if d == 1 else 1)
        cols = _center_sample_columns(V, R, d, u, v, orient)
        if cols is None:
            continue
        a, b, k = cols
        idx = np.empty((len(a), 3), dtype=np.int64)
        idx[:, u], idx[:, v], idx[:, d] = a, b, k
        grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return grid


@_quiet_fp
def _center_sample_columns(V, R, d, u, v, orient):
    """Covered columns of one triangle: returns (a, b, k) int arrays or None."""
    lo = V.min(axis=0)
    hi = V.max(axis=0)
    a0 = int(np.clip(np.ceil(lo[u] - 0.5) - 1, 0, R))
    a1 = int(np.clip(np.floor(hi[u] - 0.5) + 1, -1, R - 1))
    b0 = int(np.clip(np.ceil(lo[v] - 0.5) - 1, 0, R))
    b1 = int(np.clip(np.floor(hi[v] - 0.5) + 1, -1, R - 1))
    if a1 < a0 or b1 < b0:
        return None
    A, B = np.meshgrid(np.arange(a0, a1 + 1), np.arange(b0, b1 + 1), indexing="ij")
    A = A.ravel()
    B = B.ravel()
    Pu = A + 0.5
    Pv = B + 0.5

    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        # ---- inclusive edge functions with certified bounds ----
        inside_def = np.ones(len(A), dtype=bool)
        outside_def = np.zeros(len(A), dtype=bool)
        for e in range(3):
            P0, P1 = V[e], V[(e + 1) % 3]
            du_e = P1[u] - P0[u]
            dv_e = P1[v] - P0[v]
            pu = Pu - P0[u]
            pv = Pv - P0[v]
            sE = orient * (du_e * pv - dv_e * pu)
            bE = 16 * _U * (abs(du_e) * np.abs(pv) + abs(dv_e) * np.abs(pu))
            bE = np.where(bE > 0, bE + _TINY, 0.0)
            inside_def &= sE >= bE
            outside_def |= sE < -bE

        # ---- depth t = v0_d - (n_u (Pu - v0_u) + n_v (Pv - v0_v)) / n_d ----
        f0 = V[1] - V[0]
        f1 = V[2] - V[0]
        n = _cross(f0, f1)
        Nabs = _cross_abs(np.abs(f0), np.abs(f1))
        dn = 8 * _U * Nabs  # |n_true - n| (>= 1.9x the derived bound)
        du = Pu - V[0, u]
        dv = Pv - V[0, v]
        S = n[u] * du + n[v] * dv
        q = S / n[d]
        t = V[0, d] - q
        zz = t - V[0, d]
        e_sub = (V[0, d] - (t - zz)) + (-q - zz)  # TwoSum error of V0_d - q
        dS = (dn[u] + 3 * _U * abs(n[u])) * np.abs(du) + (dn[v] + 3 * _U * abs(n[v])) * np.abs(dv)
        denom = abs(n[d]) - dn[d]
        err_q = np.where(
            denom > 0,
            (dS + np.abs(q) * (1 + _U) * dn[d]) / denom + _U * np.abs(q),
            np.inf,
        )
        raw = np.abs(e_sub) + 2 * err_q
        Bt = np.where(raw > 0, raw * (1 + 1e-6) + 4 * _U * np.abs(t) + _TINY, 0.0)
        finite = np.isfinite(t) & np.isfinite(Bt)
        depth_amb = ~finite | ((Bt > 0) & (np.ceil(t - Bt) <= np.floor(t + Bt)))
        kf = np.floor(np.where(finite, t, 0.0))
        kf = np.where((Bt == 0) & (t == R), R - 1, kf)
        kf = np.clip(kf, -1, R)  # out-of-range stays out-of-range

    amb = (~inside_def & ~outside_def) | (inside_def & depth_amb)
    good = inside_def & ~depth_amb & (kf >= 0) & (kf < R)
    a_out = [A[good]]
    b_out = [B[good]]
    k_out = [kf[good].astype(np.int64)]

    if amb.any():
        ea, eb, ek = _center_sample_exact(V, R, d, u, v, orient, A[amb], B[amb])
        a_out.append(ea)
        b_out.append(eb)
        k_out.append(ek)
    return np.concatenate(a_out), np.concatenate(b_out), np.concatenate(k_out)


def _center_sample_exact(V, R, d, u, v, orient, A, B):
    """Exact integer evaluation of the center-sample rule for columns (A, B)."""
    (Vi,), E = _to_scaled_ints([V], max_exp=-1)  # E <= -1 so 0.5 is integral
    one = 1 << (-E)
    half = one >> 1
    Pu = A.astype(object) * one + half
    Pv = B.astype(object) * one + half
    inside = np.ones(len(A), dtype=bool)
    for e in range(3):
        P0, P1 = Vi[e], Vi[(e + 1) % 3]
        sE = orient * ((P1[u] - P0[u]) * (Pv - P0[v]) - (P1[v] - P0[v]) * (Pu - P0[u]))
        inside &= np.asarray(sE >= 0, dtype=bool)
    n = _cross(Vi[1] - Vi[0], Vi[2] - Vi[0])
    num = Vi[0, d] * n[d] - (n[u] * (Pu - Vi[0, u]) + n[v] * (Pv - Vi[0, v]))
    den = n[d] * one  # t = num / den exactly
    k = np.floor_divide(num, den)  # Python floor division: exact floor(t)
    at_far = np.asarray(num == R * den, dtype=bool)
    k = np.where(at_far, R - 1, k)
    k = np.clip(k, -1, R).astype(np.int64)  # small ints now: exact conversion
    good = inside & (k >= 0) & (k < R)
    return A[good], B[good], k[good]
