"""Tests for tests/_voxel_reference.py (exact CPU voxelization ground truth, test-only)."""

import os
from fractions import Fraction
from itertools import product

import numpy as np
import pytest
import _voxel_reference as vr
from _voxel_reference import triangle_box_overlap, voxelize_center_sample, voxelize_conservative
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

HSET = settings(
    max_examples=int(os.environ.get("VOXREF_EXAMPLES", "150")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


# --------------------------------------------------------------------------
# independent exact oracles (Fractions, naive loops) -- test-only
# --------------------------------------------------------------------------


def _frac(x):
    return x if isinstance(x, Fraction) else Fraction(float(x))


def _frac_pt(p):
    return tuple(_frac(c) for c in p)


def oracle_tri_box(tri, box_min, box_max):
    """Closed triangle vs closed box via exact Sutherland-Hodgman clipping.

    A convex polygon meets a closed half-space iff some vertex is inside;
    clipping keeps exactly the intersection, so the final vertex list is
    non-empty iff the triangle and the box share a point.
    """
    poly = [_frac_pt(p) for p in tri]
    for ax in range(3):
        for bound, sgn in ((_frac(box_min[ax]), 1), (_frac(box_max[ax]), -1)):
            inside = lambda p: sgn * (p[ax] - bound) >= 0  # noqa: E731
            out = []
            for i in range(len(poly)):
                s, e = poly[i - 1], poly[i]
                if inside(e):
                    if not inside(s):
                        out.append(_lerp(s, e, ax, bound))
                    out.append(e)
                elif inside(s):
                    out.append(_lerp(s, e, ax, bound))
            poly = out
            if not poly:
                return False
    return True


def _lerp(s, e, ax, bound):
    t = (bound - s[ax]) / (e[ax] - s[ax])
    return tuple(s[k] + t * (e[k] - s[k]) for k in range(3))


def oracle_conservative(tris, R):
    g = np.zeros((R, R, R), bool)
    for tri in tris:
        lo = np.clip(np.floor(tri.min(0)) - 1, 0, R - 1).astype(int)
        hi = np.clip(np.floor(tri.max(0)) + 1, 0, R - 1).astype(int)
        for i, j, k in product(*[range(a, b + 1) for a, b in zip(lo, hi)]):
            if not g[i, j, k] and oracle_tri_box(tri, (i, j, k), (i + 1, j + 1, k + 1)):
                g[i, j, k] = True
    return g


def oracle_center_sample(tris, R):
    """Naive exact center-sample rasterization with Fractions."""
    g = np.zeros((R, R, R), bool)
    for tri in tris:
        P = [_frac_pt(p) for p in tri]
        f0 = [P[1][k] - P[0][k] for k in range(3)]
        f1 = [P[2][k] - P[0][k] for k in range(3)]
        n = [f0[1] * f1[2] - f0[2] * f1[1], f0[2] * f1[0] - f0[0] * f1[2], f0[0] * f1[1] - f0[1] * f1[0]]
        mags = [abs(c) for c in n]
        if max(mags) == 0:
            continue
        d = mags.index(max(mags))
        u, v = [a for a in range(3) if a != d]
        for a, b in product(range(R), range(R)):
            c = (Fraction(2 * a + 1, 2), Fraction(2 * b + 1, 2))
            E = []
            for e in range(3):
                A, B = P[e], P[(e + 1) % 3]
                E.append((B[u] - A[u]) * (c[1] - A[v]) - (B[v] - A[v]) * (c[0] - A[u]))
            if not (all(x >= 0 for x in E) or all(x <= 0 for x in E)):
                continue
            t = P[0][d] - (n[u] * (c[0] - P[0][u]) + n[v] * (c[1] - P[0][v])) / n[d]
            k = R - 1 if t == R else (t.numerator // t.denominator)
            if 0 <= k < R:
                idx = [0, 0, 0]
                idx[u], idx[v], idx[d] = a, b, k
                g[tuple(idx)] = True
    return g


# --------------------------------------------------------------------------
# geometry helpers
# --------------------------------------------------------------------------


def box_triangles(lo, hi):
    """12 triangles of the surface of the axis-aligned box [lo, hi]."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    tris = []
    for ax in range(3):
        u, v = [a for a in range(3) if a != ax]
        for val in (lo[ax], hi[ax]):
            q = []
            for cu, cv in ((lo[u], lo[v]), (hi[u], lo[v]), (hi[u], hi[v]), (lo[u], hi[v])):
                p = np.zeros(3)
                p[ax], p[u], p[v] = val, cu, cv
                q.append(p)
            tris += [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
    return np.array(tris)


def expected_shell(lo, hi, R):
    """Voxels whose closed box meets the surface of the closed box [lo, hi]."""
    rng = np.arange(R)
    touch = []
    inner = []
    for a, b in zip(lo, hi):
        # [i, i+1] meets [a, b]  <=>  ceil(a) - 1 <= i <= floor(b)
        touch.append((rng >= np.ceil(a) - 1) & (rng <= np.floor(b)))
        # [i, i+1] inside the open box (a, b)  <=>  i > a and i + 1 < b
        inner.append((rng > a) & (rng + 1 < b))
    T = touch[0][:, None, None] & touch[1][None, :, None] & touch[2][None, None, :]
    inside = inner[0][:, None, None] & inner[1][None, :, None] & inner[2][None, None, :]
    return T & ~inside


def expected_box_center_sample(lo, hi, R):
    """Analytic plain-rasterization result for the box surface."""
    g = np.zeros((R, R, R), bool)
    c = np.arange(R) + 0.5
    for ax in range(3):
        u, v = [a for a in range(3) if a != ax]
        cov = ((c >= lo[u]) & (c <= hi[u]))[:, None] & ((c >= lo[v]) & (c <= hi[v]))[None, :]
        for t in (lo[ax], hi[ax]):
            if t < 0 or t > R:
                continue
            k = R - 1 if t == R else int(np.floor(t))
            sl = [slice(None)] * 3
            sl[ax] = k
            g[tuple(sl)] |= cov  # remaining axes (u, v) are in increasing order
    return g


def voxels(g):
    return sorted(map(tuple, np.argwhere(g).tolist()))


# --------------------------------------------------------------------------
# hypothesis strategies
# --------------------------------------------------------------------------


def coord(lo, hi):
    # mix of arbitrary floats and short dyadics (which hit exact touching cases)
    return st.one_of(
        st.floats(lo, hi, allow_nan=False, allow_infinity=False),
        st.integers(int(4 * lo), int(4 * hi)).map(lambda k: k / 4.0),
    )


def triangles_strategy(R, lo=-1.5, hi=None, max_tris=3):
    hi = R + 1.5 if hi is None else hi
    tri = st.lists(coord(lo, hi), min_size=9, max_size=9).map(lambda c: np.array(c).reshape(3, 3))
    small = st.tuples(
        st.lists(coord(lo, hi), min_size=3, max_size=3),
        st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=9, max_size=9),
    ).map(lambda t: np.array(t[0])[None, :] + np.array(t[1]).reshape(3, 3))
    return st.lists(st.one_of(tri, small), min_size=1, max_size=max_tris).map(np.array)


# --------------------------------------------------------------------------
# tests: box shell
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "lo,hi,R",
    [
        ((2, 3, 1), (9, 12, 7), 16),  # integer faces: touching -> 2-voxel-thick shell
        ((2.3, 3.7, 1.1), (7.6, 12.2, 9.9), 16),  # generic: 1-voxel-thick shell
        ((-3.5, 2.25, -1.0), (5.5, 20.0, 16.0), 16),  # partly outside, faces on x=16...
        ((0, 0, 0), (16, 16, 16), 16),  # faces on the grid boundary
        ((4.5, 4.5, 4.5), (5.5, 5.5, 5.5), 16),  # box of size one voxel, half-offset
    ],
)
def test_box_shell(lo, hi, R):
    tris = box_triangles(lo, hi)
    got = voxelize_conservative(tris, R)
    exp = expected_shell(lo, hi, R)
    assert exp.any()
    assert np.array_equal(got, exp), (voxels(got & ~exp)[:10], voxels(exp & ~got)[:10])
    cs = voxelize_center_sample(tris, R)
    assert np.array_equal(cs, expected_box_center_sample(lo, hi, R))
    assert not (cs & ~got).any()


def test_box_shell_resolution_64():
    lo, hi = (3, 5.5, 10.25), (60, 41, 63.75)
    tris = box_triangles(lo, hi)
    assert np.array_equal(voxelize_conservative(tris, 64), expected_shell(lo, hi, 64))


# --------------------------------------------------------------------------
# tests: single voxel and the closed-box convention
# --------------------------------------------------------------------------

R8 = 8


def test_small_triangle_marks_exactly_its_voxel():
    tri = np.array([[[3.2, 4.1, 5.3], [3.8, 4.5, 5.7], [3.5, 4.9, 5.4]]])
    assert voxels(voxelize_conservative(tri, R8)) == [(3, 4, 5)]


def test_touching_shared_face_marks_both_voxels():
    tri = np.array([[[3.2, 4.1, 5.3], [4.0, 4.5, 5.7], [3.5, 4.9, 5.4]]])  # vertex on x = 4
    assert voxels(voxelize_conservative(tri, R8)) == [(3, 4, 5), (4, 4, 5)]
    # one ulp away from the face: neighbour no longer touched
    tri2 = tri.copy()
    tri2[0, 1, 0] = np.nextafter(4.0, 0.0)
    assert voxels(voxelize_conservative(tri2, R8)) == [(3, 4, 5)]
    # a triangle entirely on the far side by one ulp does not touch voxel 3
    far = np.array([[[np.nextafter(4.0, 5.0), 4.2, 5.2], [4.5, 4.5, 5.5], [4.5, 4.8, 5.3]]])
    assert voxels(voxelize_conservative(far, R8)) == [(4, 4, 5)]
    far[0, 0, 0] = 4.0
    assert voxels(voxelize_conservative(far, R8)) == [(3, 4, 5), (4, 4, 5)]


def test_touching_edge_and_corner():
    edge = np.array([[[3.2, 4.1, 5.3], [4.0, 5.0, 5.7], [3.5, 4.9, 5.4]]])  # vertex on edge x=4,y=5
    assert voxels(voxelize_conservative(edge, R8)) == [(3, 4, 5), (3, 5, 5), (4, 4, 5), (4, 5, 5)]
    corner = np.array([[[3.2, 4.1, 5.3], [4.0, 5.0, 6.0], [3.5, 4.9, 5.4]]])
    assert voxels(voxelize_conservative(corner, R8)) == [
        (i, j, k) for i in (3, 4) for j in (4, 5) for k in (5, 6)
    ]


def test_triangle_in_voxel_face_plane():
    tri = np.array([[[3.2, 4.2, 5.0], [3.8, 4.3, 5.0], [3.4, 4.8, 5.0]]])
    assert voxels(voxelize_conservative(tri, R8)) == [(3, 4, 4), (3, 4, 5)]
    # center sample: dominant axis z, depth exactly 5 -> voxel 5 (column centre (3.5, 4.5) inside)
    assert voxels(voxelize_center_sample(tri, R8)) == [(3, 4, 5)]


def test_grid_boundary_planes():
    tri0 = np.array([[[0.0, 1.2, 1.2], [0.0, 1.8, 1.3], [0.0, 1.5, 1.9]]])
    assert voxels(voxelize_conservative(tri0, R8)) == [(0, 1, 1)]
    triR = tri0.copy()
    triR[..., 0] = R8
    assert voxels(voxelize_conservative(triR, R8)) == [(R8 - 1, 1, 1)]
    # center sample on x = R: clamped to the last layer; just outside: dropped
    big = np.array([[[R8, 0.0, 0.0], [R8, 4.0, 0.0], [R8, 0.0, 4.0]]])
    assert voxelize_center_sample(big, R8)[R8 - 1].sum() == 10
    big[..., 0] = np.nextafter(float(R8), 99.0)
    assert not voxelize_center_sample(big, R8).any()
    assert not voxelize_conservative(big, R8).any()


def test_diagonal_edge_through_voxel_corner_exactly_and_off_by_ulp():
    # in the plane z = 0.5: hypotenuse x + y = s passes the corner (1, 1) of voxel (0, 0, 0)
    s = 2.0
    tri = np.array([[[0.0, s, 0.5], [s, 0.0, 0.5], [s, s, 0.5]]])
    assert voxelize_conservative(tri, 4)[0, 0, 0]
    s = np.nextafter(2.0, 3.0)
    tri = np.array([[[0.0, s, 0.5], [s, 0.0, 0.5], [s, s, 0.5]]])
    g = voxelize_conservative(tri, 4)
    assert not g[0, 0, 0]
    assert g[1, 0, 0] and g[0, 1, 0] and g[1, 1, 0]
    # same with a non-dyadic offset
    tri = np.array([[[0.1, 1.9, 0.5], [1.9, 0.1, 0.5], [1.9, 1.9, 0.5]]])
    assert voxelize_conservative(tri, 4)[0, 0, 0] == oracle_tri_box(tri[0], (0, 0, 0), (1, 1, 1))


# --------------------------------------------------------------------------
# tests: slivers, far-away and degenerate triangles
# --------------------------------------------------------------------------


def test_sliver_contiguous_run():
    tri = np.array([[[0.5, 3.3, 4.4], [10.5, 3.3, 4.4], [10.5, 3.31, 4.4]]])
    R = 16
    g = voxelize_conservative(tri, R)
    assert voxels(g) == [(i, 3, 4) for i in range(11)]
    assert not voxelize_center_sample(tri, R).any()  # centres y = 3.5 miss the sliver
    # a tilted sliver still covers every x layer it spans (no gaps)
    tri2 = np.array([[[0.2, 1.1, 2.05], [12.9, 7.3, 5.1], [12.9, 7.31, 5.11]]])
    g2 = voxelize_conservative(tri2, R)
    xs = np.unique(np.argwhere(g2)[:, 0])
    assert np.array_equal(xs, np.arange(0, 13))
    assert not (voxelize_center_sample(tri2, R) & ~g2).any()


@pytest.mark.parametrize(
    "tri",
    [
        [[100, 100, 100], [101, 100, 100], [100, 101, 100]],
        [[-5, -5, -5], [-2, -3, -4], [-1, -1.5, -2]],
        [[-1e6, 3, 3], [-1e6 + 1, 4, 3], [-1e6, 3, 4]],
        [[20, 0, 0], [0, 20, 0], [20, 20, 0]],  # in the plane z = 0 but beyond x + y = 16
        [[1e300, -1e300, 3], [1e300, 1e300, 3], [1e300, 1e300, 3.5]],
    ],
)
def test_far_outside_marks_nothing(tri):
    tri = np.array([tri], float)
    assert not voxelize_conservative(tri, 8).any()
    assert not voxelize_center_sample(tri, 8).any()


@pytest.mark.parametrize("big", [1e6, 1e200])
def test_huge_triangle_crossing_grid(big):
    # a plane through the grid given by vertices far outside it (1e200: float64 overflows)
    tri = np.array([[[-big, -big, 3.5], [big, -big, 3.5], [0.0, big, 3.5]]])
    g = voxelize_conservative(tri, 8)
    exp = np.zeros((8, 8, 8), bool)
    exp[:, :, 3] = True
    assert np.array_equal(g, exp)
    assert np.array_equal(voxelize_center_sample(tri, 8), exp)


def test_degenerate_triangles():
    R = 8
    seg = np.array([[[0.5, 0.5, 0.5], [3.5, 0.5, 0.5], [2.0, 0.5, 0.5]]])  # collinear
    assert voxels(voxelize_conservative(seg, R)) == [(i, 0, 0) for i in range(4)]
    pt = np.array([[[2.0, 2.0, 2.0]] * 3])  # a lattice point: 8 voxels
    assert voxels(voxelize_conservative(pt, R)) == [
        (i, j, k) for i in (1, 2) for j in (1, 2) for k in (1, 2)
    ]
    pt2 = np.array([[[2.5, 2.25, 2.75]] * 3])
    assert voxels(voxelize_conservative(pt2, R)) == [(2, 2, 2)]
    line = np.array([[[0.5, 3.0, 4.0], [2.5, 3.0, 4.0], [2.5, 3.0, 4.0]]])  # on a lattice edge line
    assert voxels(voxelize_conservative(line, R)) == [
        (i, j, k) for i in range(3) for j in (2, 3) for k in (3, 4)
    ]
    diag = np.array([[[0.5, 0.5, 0.5], [2.5, 2.5, 2.5], [1.5, 1.5, 1.5]]])  # through lattice points
    exp = oracle_conservative(diag, R)
    assert np.array_equal(voxelize_conservative(diag, R), exp)
    assert exp[0, 0, 1] and exp[1, 1, 1]
    for t in (seg, pt, pt2, line, diag):
        assert not voxelize_center_sample(t, R).any()


def test_empty_and_validation():
    assert voxelize_conservative(np.zeros((0, 3, 3)), 4).shape == (4, 4, 4)
    assert not voxelize_center_sample(np.zeros((0, 3, 3)), 4).any()
    with pytest.raises(ValueError):
        voxelize_conservative(np.zeros((2, 3)), 4)
    with pytest.raises(ValueError):
        voxelize_conservative(np.full((1, 3, 3), np.nan), 4)
    with pytest.raises(ValueError):
        voxelize_conservative(np.zeros((1, 3, 3)), 0)
    with pytest.raises(ValueError):
        voxelize_center_sample(np.zeros((1, 3, 3)), 4, axis_select="w")
    with pytest.raises(ValueError):
        triangle_box_overlap(np.zeros((1, 3, 3)), np.zeros(3), -1.0)


# --------------------------------------------------------------------------
# tests: triangle_box_overlap
# --------------------------------------------------------------------------


def test_overlap_shapes_and_broadcast():
    tris = np.array([[[0.2, 0.2, 0.2], [0.8, 0.2, 0.2], [0.2, 0.8, 0.2]]] * 2)
    tris[1] += 1.0
    bm = np.array([[0, 0, 0], [1, 1, 1], [5, 5, 5]], float)
    out = triangle_box_overlap(tris, bm, 0.5)
    assert out.shape == (2, 3) and out.dtype == bool
    assert out.tolist() == [[True, False, False], [False, True, False]]
    assert triangle_box_overlap(tris, bm[0], np.full(3, 0.5)).shape == (2,)
    assert triangle_box_overlap(tris[0], bm, 0.5).tolist() == [True, False, False]
    assert triangle_box_overlap(tris, np.zeros((4, 5, 3)), 0.5).shape == (2, 4, 5)
    # anisotropic and zero-size boxes
    assert triangle_box_overlap(tris[0], [0.3, 0.3, 0.0], [0.0, 0.0, 0.1])
    assert not triangle_box_overlap(tris[0], [0.3, 0.3, 0.0], [0.0, 0.0, 0.09])
    assert triangle_box_overlap(tris[0], [0.5, 0.5, 0.2], 0.0)  # point on the hypotenuse
    assert not triangle_box_overlap(tris[0], [0.5, np.nextafter(0.5, 1), 0.2], 0.0)


@HSET
@given(
    tri=triangles_strategy(4, lo=-1.0, hi=5.0, max_tris=1),
    boxes=st.lists(
        st.tuples(st.lists(coord(-1.0, 5.0), min_size=3, max_size=3),
                  st.lists(st.sampled_from([0.0, 0.25, 0.5, 1.0, 0.3]), min_size=3, max_size=3)),
        min_size=1, max_size=12,
    ),
)
def test_overlap_matches_clipping_oracle(tri, boxes):
    bm = np.array([b[0] for b in boxes], float)
    bh = np.array([b[1] for b in boxes], float)
    got = triangle_box_overlap(tri, bm, bh)
    bmax = [[Fraction(a) + 2 * Fraction(b) for a, b in zip(lo_, h_)] for lo_, h_ in zip(bm, bh)]
    exp = np.array([[oracle_tri_box(t, lo_, hi_) for lo_, hi_ in zip(bm, bmax)] for t in tri])
    assert np.array_equal(got, exp)


def test_float_filter_agrees_with_exact_path():
    rng = np.random.default_rng(1)
    n = 4000
    V = rng.uniform(0, 4, (n, 3, 3))
    # snap some coordinates to lattice values / ulp neighbours to create near-touching cases
    snap = rng.random((n, 3, 3)) < 0.3
    V[snap] = np.round(V[snap] * 2) / 2
    ulp = rng.random((n, 3, 3)) < 0.2
    V[ulp] = np.nextafter(V[ulp], rng.choice([-1.0, 10.0], size=ulp.sum()))
    deg = rng.random(n) < 0.05
    V[deg, 2] = V[deg, 1]  # zero-area triangles
    pt = rng.random(n) < 0.02
    V[pt, 1] = V[pt, 2] = V[pt, 0]  # points
    bm = rng.integers(0, 4, (n, 3)).astype(float)
    bm[rng.random(n) < 0.3] += 0.1
    h = np.full((n, 3), 0.5)
    h[rng.random(n) < 0.3] = 0.35
    got = vr._overlap_pairs(V, bm, h)
    exp = ~vr._sat_separated_exact(V, bm, h)
    assert np.array_equal(got, exp)
    assert 0.1 < got.mean() < 0.9  # non-trivial mix
    # cross-check a subset with the clipping oracle
    for p in range(0, n, 40):
        hi = [Fraction(bm[p, a]) + 2 * Fraction(h[p, a]) for a in range(3)]
        assert got[p] == oracle_tri_box(V[p], bm[p], hi)


# --------------------------------------------------------------------------
# tests: voxelizers vs oracles, properties
# --------------------------------------------------------------------------


@HSET
@given(tris=triangles_strategy(5))
def test_conservative_matches_oracle(tris):
    assert np.array_equal(voxelize_conservative(tris, 5), oracle_conservative(tris, 5))


@HSET
@given(tris=triangles_strategy(6))
def test_center_sample_matches_oracle(tris):
    assert np.array_equal(voxelize_center_sample(tris, 6), oracle_center_sample(tris, 6))


@HSET
@given(tris=triangles_strategy(8, max_tris=4))
def test_conservative_contains_center_sample(tris):
    cons = voxelize_conservative(tris, 8)
    for axis in ("dominant", 0, 1, 2):
        cs = voxelize_center_sample(tris, 8, axis_select=axis)
        assert not (cs & ~cons).any()


@HSET
@given(
    tris=st.lists(
        st.lists(st.integers(-80, 8 * 64 + 80), min_size=9, max_size=9).map(
            lambda c: np.array(c, float).reshape(3, 3) / 64.0
        ),
        min_size=1, max_size=3,
    ).map(np.array),
    off=st.tuples(*[st.integers(0, 3)] * 3),
)
def test_translation_and_clipping_consistency(tris, off):
    # coordinates are multiples of 1/64, so integer shifts are exact
    R, pad = 8, 3
    off = np.array(off)
    big = voxelize_conservative(tris + off, R + 2 * pad)
    small = voxelize_conservative(tris, R)
    crop = big[off[0] : off[0] + R, off[1] : off[1] + R, off[2] : off[2] + R]
    assert np.array_equal(small, crop)
    bigc = voxelize_center_sample(tris + off, R + 2 * pad)
    smallc = voxelize_center_sample(tris, R)
    cropc = bigc[off[0] : off[0] + R, off[1] : off[1] + R, off[2] : off[2] + R]
    # columns and depths are translation invariant; only the far-face clamp (depth == R
    # -> layer R - 1 in the small grid, layer R + off in the big one) may differ
    assert not (cropc & ~smallc).any()
    extra = np.argwhere(smallc & ~cropc)
    assert np.all((extra == R - 1).any(axis=1))


def test_dense_point_sampling():
    rng = np.random.default_rng(7)
    R = 16
    s, t = np.meshgrid(np.linspace(0, 1, 81), np.linspace(0, 1, 81), indexing="ij")
    keep = s + t <= 1
    bary = np.stack([1 - s[keep] - t[keep], s[keep], t[keep]], axis=-1)
    for trial in range(40):
        scale = [0.3, 2.0, 8.0, 20.0][trial % 4]
        base = rng.uniform(-2, R + 2, 3)
        tri = base + rng.normal(0, scale, (3, 3))
        if trial % 5 == 0:
            tri[:, trial % 3] = np.round(tri[0, trial % 3])  # axis-aligned in a lattice plane
        g = voxelize_conservative(tri[None], R)
        pts = bary @ tri
        frac = pts - np.floor(pts)
        safe = np.all((frac > 1e-9) & (frac < 1 - 1e-9), axis=1)
        ijk = np.floor(pts[safe]).astype(int)
        inside = np.all((ijk >= 0) & (ijk < R), axis=1)
        ijk = ijk[inside]
        assert g[ijk[:, 0], ijk[:, 1], ijk[:, 2]].all()
        # no gross over-marking: every marked voxel is within the sampling gap of a sample
        edges = np.linalg.norm(tri - np.roll(tri, 1, 0), axis=1).max()
        delta = edges / 80 + 1e-9
        marked = np.argwhere(g)
        if len(marked):
            lo = marked[:, None, :] - delta
            hi = marked[:, None, :] + 1 + delta
            near = np.all((pts[None] >= lo) & (pts[None] <= hi), axis=-1).any(axis=1)
            assert near.all()


def test_center_sample_dominant_axis_and_forced_axis():
    # triangle in the plane y = 2.5 (normal along y); hypotenuse x + z = 4 hits 4 centres
    tri = np.array([[[0.125, 2.5, 0.125], [3.875, 2.5, 0.125], [0.125, 2.5, 3.875]]])
    g = voxelize_center_sample(tri, 4)
    exp = np.zeros((4, 4, 4), bool)
    for i in range(4):
        for k in range(4):
            if i + k <= 3:  # centre (i+.5, k+.5) inside x + z <= 4 (inclusive)
                exp[i, 2, k] = True
    assert np.array_equal(g, exp)
    assert np.array_equal(voxelize_center_sample(tri, 4, axis_select="y"), g)
    assert not voxelize_center_sample(tri, 4, axis_select=0).any()  # edge-on: zero projected area
    # tie |n_x| == |n_y| -> lowest axis (x)
    tie = np.array([[[1.0, 0.0, 0.2], [0.0, 1.0, 0.2], [0.0, 1.0, 3.8]]]) + [1.25, 1.25, 0.0]
    n = np.cross(tie[0, 1] - tie[0, 0], tie[0, 2] - tie[0, 0])
    assert abs(n[0]) == abs(n[1]) > abs(n[2])
    assert np.array_equal(voxelize_center_sample(tie, 4), voxelize_center_sample(tie, 4, axis_select="x"))
    assert not np.array_equal(voxelize_center_sample(tie, 4), voxelize_center_sample(tie, 4, axis_select="y"))


def test_shared_edge_inclusive_no_gaps():
    # a square split along its diagonal: centres on the diagonal are covered (by both)
    sq = np.array([[[0.0, 0.0, 1.5], [4.0, 0.0, 1.5], [4.0, 4.0, 1.5]],
                   [[0.0, 0.0, 1.5], [4.0, 4.0, 1.5], [0.0, 4.0, 1.5]]])
    g = voxelize_center_sample(sq, 4)
    exp = np.zeros((4, 4, 4), bool)
    exp[:, :, 1] = True
    assert np.array_equal(g, exp)
    one = voxelize_center_sample(sq[:1], 4)
    assert one[:, :, 1].sum() == 10  # 6 strictly below the diagonal + 4 on it


def test_sphere_mesh_resolution_64_properties():
    nu, nv = 24, 16
    th = np.linspace(0, np.pi, nv + 1)
    ph = np.linspace(0, 2 * np.pi, nu + 1)
    TH, PH = np.meshgrid(th, ph, indexing="ij")
    X = np.stack([np.sin(TH) * np.cos(PH), np.sin(TH) * np.sin(PH), np.cos(TH)], -1) * 27.3 + 31.9
    tris = []
    for i in range(nv):
        for j in range(nu):
            a, b, c, d = X[i, j], X[i + 1, j], X[i + 1, j + 1], X[i, j + 1]
            tris += [[a, b, c], [a, c, d]]
    tris = np.array(tris)
    cons = voxelize_conservative(tris, 64)
    cs = voxelize_center_sample(tris, 64)
    assert not (cs & ~cons).any()
    assert cs.sum() > 1000
    # closed surface: the conservative shell 6-separates the centre from the corner
    free = ~cons
    seen = np.zeros_like(cons)
    seen[0, 0, 0] = True
    while True:  # flood fill over empty voxels by repeated 6-neighbour dilation
        grow = seen.copy()
        grow[1:] |= seen[:-1]
        grow[:-1] |= seen[1:]
        grow[:, 1:] |= seen[:, :-1]
        grow[:, :-1] |= seen[:, 1:]
        grow[:, :, 1:] |= seen[:, :, :-1]
        grow[:, :, :-1] |= seen[:, :, 1:]
        grow &= free
        if np.array_equal(grow, seen):
            break
        seen = grow
    assert seen.sum() > 100000 and not seen[32, 32, 32]


# --------------------------------------------------------------------------
# tests: float filters on adversarial near-touching inputs
# --------------------------------------------------------------------------


def _edge_through(rng, Q, n):
    """Triangles with an edge through (rounded) points Q, third vertex random."""
    d = rng.normal(size=(n, 3))
    s = rng.uniform(0.1, 1.5, (n, 1))
    t = rng.uniform(0.1, 1.5, (n, 1))
    C = Q + rng.normal(size=(n, 3)) * rng.uniform(0.2, 1.0, (n, 1))
    return np.stack([Q + s * d, Q - t * d, C], axis=1)


def test_overlap_near_lattice_corners():
    # an edge passing within rounding distance of a voxel corner: plain float64 SAT gets a
    # sizeable fraction of these wrong; the certified filter + exact fallback must not
    rng = np.random.default_rng(3)
    n = 3000
    corner = rng.integers(1, 4, (n, 3)).astype(float)
    V = _edge_through(rng, corner, n)
    bm = np.floor(corner - rng.integers(0, 2, (n, 3)))
    h = np.full((n, 3), 0.5)
    got = vr._overlap_pairs(V, bm, h)
    exp = ~vr._sat_separated_exact(V, bm, h)
    assert np.array_equal(got, exp)
    for p in range(0, n, 60):
        assert got[p] == oracle_tri_box(V[p], bm[p], bm[p] + 1)
    # and through the public API / the voxelizer
    for p in range(0, 300):
        g = voxelize_conservative(V[p : p + 1], 5)
        i, j, k = bm[p].astype(int)
        assert g[i, j, k] == exp[p]


def _edge_through_centre(rng, R, n):
    """Triangles with an edge through a voxel centre (up to rounding), half at an integer depth.

    The shape is drawn first so that the integer coordinate can be put on the
    triangle's dominant axis (translation does not change the normal)."""
    out = []
    for _ in range(n):
        e = rng.normal(size=3)
        s, t = rng.uniform(0.1, 1.5, 2)
        c3 = rng.normal(size=3) * rng.uniform(0.3, 1.0)
        d = int(np.argmax(np.abs(np.cross((s + t) * e, c3 + t * e))))
        Q = np.empty(3)
        Q[[a for a in range(3) if a != d]] = rng.integers(0, R, 2) + 0.5
        Q[d] = rng.integers(0, R + 1) + (0.0 if rng.random() < 0.5 else rng.uniform(0.2, 0.8))
        out.append([Q + s * e, Q - t * e, Q + c3])
    return np.array(out)


def test_center_sample_near_edges_and_integer_depths():
    # plain float64 evaluation gets ~10% of these triangles wrong (edge sign or floor)
    rng = np.random.default_rng(4)
    R = 5
    V = _edge_through_centre(rng, R, 600)
    cons = voxelize_conservative(V, R)
    for p in range(len(V)):
        tri = V[p : p + 1]
        got = voxelize_center_sample(tri, R)
        if p % 4 == 0:
            assert np.array_equal(got, oracle_center_sample(tri, R)), p
        else:
            assert np.array_equal(got, _center_sample_all_exact(tri[0], R)), p
        assert not (got & ~cons).any()


def _center_sample_all_exact(V, R):
    """The module's exact integer path applied to every column (bypassing the float filter)."""
    n = vr._exact_normal(V)
    mags = [abs(x) for x in n]
    g = np.zeros((R, R, R), bool)
    if max(mags) == 0:
        return g
    d = mags.index(max(mags))
    u, v = [a for a in range(3) if a != d]
    orient = (1 if n[d] > 0 else -1) * (-1 if d == 1 else 1)
    A, B = np.meshgrid(np.arange(R), np.arange(R), indexing="ij")
    a, b, k = vr._center_sample_exact(V, R, d, u, v, orient, A.ravel(), B.ravel())
    idx = np.empty((len(a), 3), int)
    idx[:, u], idx[:, v], idx[:, d] = a, b, k
    g[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return g
