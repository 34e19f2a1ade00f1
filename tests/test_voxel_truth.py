"""The voxel truth (cvcts_eval.reference.voxel_truth): the voxels as solid boxes, the cone's
path, and the split of CVCTS's error into the voxels' part and the tracer's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _scenes import scene
from hypothesis import given, settings
from hypothesis import strategies as st

from cvcts_eval.compare import compare_scene
from cvcts_eval.methods.cvcts import THESIS_ALGORITHM as THESIS
from cvcts_eval.methods.cvcts.cascades import RECEIVER_SLACK_VOXELS, build_cascades, select_cascade
from cvcts_eval.reference.voxel_truth import (Occupancy, VoxelOccluder, _select, occupancy_faces,
                                              ray_pieces)


def _exposed_faces(occ):
    count = 0
    for axis in range(3):
        pad = np.zeros(tuple(s + 2 if a == axis else s for a, s in enumerate(occ.shape)), bool)
        sl = [slice(None)] * 3
        sl[axis] = slice(1, -1)
        pad[tuple(sl)] = occ
        count += int(np.count_nonzero(np.diff(pad.astype(np.int8), axis=axis)))
    return count


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.05, 0.9))
def test_faces_cover_every_exposed_voxel_side_once(seed, fill):
    rng = np.random.default_rng(seed)
    occ = rng.random((5, 5, 5)) < fill
    vertices, faces = occupancy_faces(occ, (1.0, -2.0, 0.5), 0.25)
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert area.sum() == pytest.approx(_exposed_faces(occ) * 0.25**2)
    # every triangle lies in a voxel plane: one coordinate constant on a multiple of the voxel
    local = (tri - np.array([1.0, -2.0, 0.5])) / 0.25
    flat = np.ptp(local, axis=1) == 0
    assert np.all(flat.sum(axis=1) == 1)
    assert np.allclose(local[flat.repeat(3, 0).reshape(tri.shape)] % 1.0, 0.0)


def test_a_plane_layer_is_a_few_strips():
    occ = np.zeros((64, 64, 64), bool)
    occ[:, 10, :] = True
    vertices, faces = occupancy_faces(occ, (0.0, 0.0, 0.0), 1.0)
    # top and bottom: a strip per row (128); the x sides: one strip each (2); the z sides, whose
    # runs are along y, one voxel long: 64 each. Unmerged it would be 2 x 64^2 + 4 x 64 quads.
    assert len(faces) == 2 * (2 * 64 + 2 + 2 * 64)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_segments_are_occluded_exactly_where_they_cross_an_occupied_voxel(seed):
    rng = np.random.default_rng(seed)
    occ = rng.random((6, 6, 6)) < 0.15
    if not occ.any():
        occ[2, 3, 1] = True
    box_min, voxel = np.array([-1.5, 0.0, 2.0]), 0.5
    grid = VoxelOccluder(occ, box_min, voxel, origin=np.zeros(3))
    m = 200
    start = box_min + rng.random((m, 3)) * 6 * voxel
    end = box_min + rng.random((m, 3)) * 6 * voxel
    d = end - start
    length = np.linalg.norm(d, axis=1)
    d /= length[:, None]
    hit = grid.occluded(start, d, length)
    # dense samples along each segment against the grid (a grazing crossing may slip between
    # samples: those rays are left out of the comparison)
    steps = 1000
    s = np.linspace(0.0, 1.0, steps + 1)
    points = start[:, None] + (end - start)[:, None] * s[None, :, None]

    def occupied(q):
        idx = np.floor((q - box_min) / voxel).astype(int)
        inside = np.all((idx >= 0) & (idx < 6), axis=-1)
        idx = np.clip(idx, 0, 5)
        return occ[idx[..., 0], idx[..., 1], idx[..., 2]] & inside

    crossed = occupied(points).sum(axis=1)
    # near an occupied voxel: the 8 corners of a cube of the sample spacing around each sample
    # (a crossing shorter than a step shows there)
    near = np.zeros(crossed.shape, int)
    eps = (length / steps)[:, None, None]
    for corner in np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T:
        near += occupied(points + eps * corner).sum(axis=1)
    clear_cut = (near == 0) | (crossed > 8)
    assert clear_cut.sum() > 0.8 * m
    np.testing.assert_array_equal(hit[clear_cut], crossed[clear_cut] > 0)
    # the faces alone miss a segment wholly inside the solid: the start lookup catches it
    solid = VoxelOccluder(np.ones((6, 6, 6), bool), box_min, voxel, origin=np.zeros(3))
    assert solid.triangle_count > 0 and solid.occluded(start, d, length).all()



def test_a_receiver_just_outside_a_face_is_traced_from_that_cascade(monkeypatch):
    """The voxel truth picks a receiver's cascade as the shader does (RECEIVER_SLACK_VOXELS): a
    floor point 1/64 voxel under cascade 0's bottom face starts its ray at cascade 0's offsets
    (a voxel of 0.125 up); the twin, with no slack, at cascade 1's (0.25 up: its receiver fell
    to the coarser cascade, as the shader's did before)."""
    import cvcts_eval.reference.voxel_truth as vt

    cascades = build_cascades((0.0, 4.0, 0.0), 8.0, 2, 64)
    v0 = cascades[0].voxel_size
    below = cascades[0].box_min[1] - v0 / 64
    args = (np.array([[0.0, below, 0.0]]), np.array([[0.0, 1.0, 0.0]]),
            np.array([[0.6, 0.8, 0.0]]), np.array([20.0]), cascades)
    kw = {"start_bias_voxels": 1.0, "light_bias_voxels": 0.0}

    def lowest_start():
        return min(float(o[0, 1]) for _, _, o, _ in ray_pieces(*args, **kw)) - below

    assert lowest_start() == pytest.approx(v0)
    monkeypatch.setattr(vt, "RECEIVER_SLACK_VOXELS", 0.0)
    assert lowest_start() == pytest.approx(2 * v0)

def _march(x, n, d, limit, cascades, start_bias, light_bias, dt, light_bias_max=64.0):
    """The shader's loop with tiny steps: (cascade, point) of every sample."""
    voxels = [c.voxel_size for c in cascades]
    lows = np.array([c.box_min for c in cascades])
    highs = np.array([c.box_max for c in cascades])

    def select(p):
        return int(_select(p[None], lows, highs)[0])

    level = int(select_cascade(x, cascades, RECEIVER_SLACK_VOXELS)[0])   # the receiver's
    if level < 0:
        return []
    rise = max(float(n @ d), light_bias / light_bias_max, 1e-6)
    dist, out = 0.0, []
    while dist <= limit:
        dist = max(dist, light_bias * voxels[level] / rise)
        p = x + n * start_bias * voxels[level] + d * dist
        c = select(p)
        while c > level:
            level = c
            dist = max(dist, light_bias * voxels[level] / rise)
            p = x + n * start_bias * voxels[level] + d * dist
            c = select(p)
        if c < 0 or dist > limit:
            break
        out.append((c, p))
        dist += dt
    return out


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([(2.0, 0.0), (0.5, 2.0), (0.0, 3.0)]))
def test_pieces_are_where_the_march_samples_and_in_the_cascade_it_reads(seed, biases):
    rng = np.random.default_rng(seed)
    cascades = build_cascades(rng.normal(size=3), 2.0, 3, 8)
    x = rng.uniform(-3.0, 3.0, size=3)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    if n @ d < 0:
        d = -d
    limit = 7.0
    start_bias, light_bias = biases
    samples = _march(x, n, d, limit, cascades, start_bias, light_bias, 1e-3)
    pieces = ray_pieces(x[None], n[None], d[None], np.array([limit]), cascades,
                        start_bias_voxels=start_bias, light_bias_voxels=light_bias)
    segs = [(int(c[0]), o[0], s[0]) for _, c, o, s in pieces]
    if not samples:
        assert not segs
        return
    for c, p in samples:
        # the sample lies on a piece of its cascade (to the step's rounding)
        ok = False
        for k, o, s in segs:
            t = (p - o) @ d
            if k == c and -2e-3 <= t <= s + 2e-3 and np.linalg.norm(o + d * t - p) < 1e-9:
                ok = True
                break
        assert ok, (c, p, segs)
    for k, o, s in segs:   # and every piece longer than a few steps holds samples
        if s > 5e-3:
            assert any(kk == k and -1e-9 <= (p - o) @ d <= s + 1e-9
                       and np.linalg.norm(o + d * ((p - o) @ d) - p) < 1e-9
                       for kk, p in samples)


def _box_over_plane(resolution, light=None, **cvcts):
    tilt = math.radians(35.0)
    light = light or {"type": "directional", "direction": [math.sin(tilt), math.cos(tilt), 0.3]}
    return scene(camera={"position": [0.0, 9.0, 6.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 45.0},
                 light=light,
                 render={"width": 128, "height": 128},
                 objects=[{"primitive": "plane", "size": [30.0, 30.0]},
                          {"primitive": "box", "extents": [2.0, 1.0, 1.5],
                           "rotate_deg": [0.0, 20.0, 0.0], "translate": [0.3, 1.7, 0.1]}],
                 cvcts={"cascade_count": 2, "cascade_size": 12.0,
                        "cascade_resolution": resolution, **cvcts})


def _split(sc):
    c = compare_scene(sc, soft_rays=0, methods=["cvcts"])
    return c.metrics["cvcts"], c.runs["cvcts"].buffers["shadow_voxel_truth"]


def test_voxel_truth_takes_the_blame_for_coarse_voxels(ctx):
    """With the thesis's tracer. At 32^3 a voxel is 0.375 units: the voxels' shadow is far from
    the mesh's, and CVCTS's follows its voxels (tracing IoU far above IoU against the mesh). At 128^3 the voxels' shadow
    comes much closer to the mesh's (measured here: representation IoU 0.35 and 0.67, tracing
    IoU 0.89 and 0.98, IoU 0.32 and 0.67)."""
    coarse, truth = _split(_box_over_plane(32, **THESIS))
    assert truth.any()
    assert coarse["tracing_iou"] > coarse["iou"] + 0.3
    assert coarse["representation_iou"] < 0.5
    fine, _ = _split(_box_over_plane(128, **THESIS))
    assert fine["representation_iou"] > coarse["representation_iou"] + 0.2
    assert fine["tracing_iou"] > 0.95


def test_voxel_truth_follows_the_start_rule(ctx):
    """With no offset at all every receiver lies in its own voxels: the voxel truth is shadow
    everywhere it traces (the representation is at fault, and CVCTS, the thesis's tracer here,
    agrees with it). The light offset clears them."""
    m, truth = _split(_box_over_plane(64, **{**THESIS, "start_bias_voxels": 0.0}))
    assert m["representation_false_shadow"] > 0.5          # measured 0.90
    assert m["tracing_mismatch"] < 0.01                    # 0.001
    lifted, _ = _split(_box_over_plane(64, **{**THESIS, "start_bias_voxels": 0.0,
                                              "light_bias_voxels": 2.0,
                                              "light_bias_max_voxels": 64.0}))
    assert lifted["representation_false_shadow"] < 0.03    # 0.016


@pytest.mark.parametrize("voxel_format", ["r8", "r1", "bricks"])
@pytest.mark.parametrize("light", ["sun", "point"])
def test_the_dda_tracer_is_the_voxel_truth(ctx, voxel_format, light):
    """``tracer = "dda"`` traverses the voxels exactly, on the GPU: its shadow is the voxel
    truth's (Embree through the same voxels) but for float32 rounding at cell faces (measured
    here: no pixel differs), for every format, through both cascades, and under a point light."""
    extra = {} if light == "sun" else {"light": {"type": "point", "position": [2.0, 7.0, 1.0]}}
    # the voxels as they are: no surface bounds (the voxel truth does not apply to them)
    sc = _box_over_plane(64, tracer="dda", voxel_format=voxel_format, surface="none", **extra)
    m, truth = _split(sc)
    assert truth.sum() > 300
    assert m["tracing_mismatch"] <= 5e-4 and m["tracing_iou"] >= 0.995


def test_the_cone_is_not_the_voxel_truth(ctx):
    """The twin: the cone's march over the same voxels (its filter, steps and soft
    accumulation) misses the voxel truth by more (measured: tracing mismatch 0.6%)."""
    m, _ = _split(_box_over_plane(64, tracer="cone"))
    assert m["tracing_mismatch"] > 2e-3 and m["tracing_iou"] < 0.95


def test_sparse_indices_give_the_dense_grids_boxes():
    """The voxel truth of a sparse cascade (indices read from its brick table) is that of the
    same voxels as a dense grid."""
    rng = np.random.default_rng(3)
    occ = rng.random((12, 12, 12)) < 0.2
    dense_v, dense_f = occupancy_faces(occ, (0.5, -1.0, 2.0), 0.25)
    idx = np.argwhere(occ)[rng.permutation(int(occ.sum()))]      # any order
    sparse_v, sparse_f = occupancy_faces(Occupancy(idx, 12), (0.5, -1.0, 2.0), 0.25)
    np.testing.assert_array_equal(dense_f, sparse_f)
    np.testing.assert_allclose(dense_v, sparse_v)
    points = rng.uniform(0.0, 4.0, (500, 3)) + (0.5, -1.0, 2.0)
    a = VoxelOccluder(occ, (0.5, -1.0, 2.0), 0.25, origin=np.zeros(3)).inside(points)
    b = VoxelOccluder(Occupancy(idx, 12), (0.5, -1.0, 2.0), 0.25, origin=np.zeros(3)).inside(points)
    np.testing.assert_array_equal(a, b)
    assert a.any() and not a.all()
    with pytest.raises(ValueError, match="outside the 12"):
        Occupancy(idx + 12, 12)


def test_voxels_cut_to_their_surface_have_no_voxel_truth(ctx):
    """``surface = "planes"`` shadows with voxels cut to the bounds of their bricks' surface: the
    voxel truth (their whole cubes) is not what it traces, so none is scored (the twin above, the
    DDA on whole voxels, is scored and agrees with its truth)."""
    c = compare_scene(_box_over_plane(64, tracer="dda", voxelization="compute",
                                      surface="planes"), soft_rays=0, methods=["cvcts"])
    assert "tracing_iou" not in c.metrics["cvcts"]
    assert "shadow_voxel_truth" not in c.runs["cvcts"].buffers
    assert c.metrics["cvcts"]["iou"] > 0.5   # measured 0.558 (whole voxels 0.548)
