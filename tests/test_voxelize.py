"""Voxelization on the GPU (thesis 3.1, 3.4) against the exact CPU reference, and its stability."""

from __future__ import annotations

import numpy as np
import pytest
from _renderers import CvctsRenderer
from _scenes import dragon_triangles, scene, triangle_scene
from _voxel_reference import (snap_grid, triangle_box_overlap, voxelize_center_sample,
                              voxelize_conservative)

from cvcts_eval.errors import ConfigError, GLResourceError
from cvcts_eval.methods.cvcts.passes import voxelize as voxelize_module
from cvcts_eval.methods.cvcts.passes.voxelize import GRID_SNAP
from cvcts_eval.runs.record import allocated_bytes

R = 32
SIZE = 4.0          # cascade side: voxel = 1/8
VOXEL = SIZE / R


def voxelize_gpu(ctx, triangles, variant, *, camera=(0.0, 0.0, 10.0), resolution=R, size=SIZE,
                 **extra):
    """GPU voxels of cascade 0 and the CPU reference triangles in grid coordinates, snapped as
    the GPU snaps them."""
    sc = triangle_scene(triangles, camera={"position": list(camera), "target": [0.0, 0.0, 0.0]},
                        cvcts={"cascade_size": size, "cascade_resolution": resolution,
                               "voxelization": variant, **extra})
    renderer = CvctsRenderer(sc, ctx)
    try:
        renderer.frame()
        voxels = renderer.voxels(0)
        box_min = renderer.cascades[0].box_min
        voxel = renderer.cascades[0].voxel_size
    finally:
        renderer.release()
    grid = (np.asarray(triangles, np.float64).reshape(-1, 3, 3) - box_min) / voxel
    return voxels, snap_grid(grid, GRID_SNAP)


def box_triangles(lo, hi):
    import trimesh

    box = trimesh.creation.box(bounds=[lo, hi])
    return np.asarray(box.vertices)[np.asarray(box.faces)]


# The camera sits at (0, 0, 10): cascade centre (0, 0, 10) at voxel 1/8, box [-2, 2] x [-2, 2] x
# [8, 12]. Test geometry lives around z = 10, off the voxel grid by fractions (no exact ties).
Z = 10.0


@pytest.mark.parametrize("triangles", [
    pytest.param(box_triangles([-0.61, -0.43, Z - 0.27], [0.72, 0.38, Z + 0.55]), id="box"),
    pytest.param([[[-1.03, -0.71, Z - 0.2], [1.21, -0.33, Z + 0.4], [0.1, 1.37, Z - 0.9]]],
                 id="triangle"),
    pytest.param([[[-1.51, 0.013, Z + 0.031], [1.47, 0.021, Z + 0.04], [1.49, 0.029, Z + 0.04]]],
                 id="sliver"),
    pytest.param(dragon_triangles(3.0, offset=(0.03, 0.01, Z)), id="dragon"),
    # larger than the cascade: the compute variant's tile kernel walks it
    pytest.param([[[-7.13, -6.07, Z - 0.31], [6.91, -5.83, Z + 0.47], [0.21, 7.33, Z - 0.11]]],
                 id="large"),
    pytest.param(np.concatenate([box_triangles([-1.7, -1.3, Z - 0.9], [1.6, 1.45, Z + 1.2]),
                                 dragon_triangles(2.0, offset=(0.2, -0.1, Z))]), id="mixed"),
])
@pytest.mark.parametrize("voxel_format", ["r8", "r1", "bricks"])
@pytest.mark.parametrize("variant", ["conservative", "compute"])
@pytest.mark.slow   # the exact CPU voxelizer of tests/_voxel_reference.py: 7-8 s a case
def test_conservative_equals_exact_overlap(ctx, triangles, variant, voxel_format):
    """The exact CPU voxelizer checks each voxel format (r1 and the sparse bricks store bits)."""
    gpu, grid = voxelize_gpu(ctx, triangles, variant, voxel_format=voxel_format)
    expected = voxelize_conservative(grid, R)
    assert expected.any()
    diff = np.argwhere(gpu != expected)
    # The GPU's exact test runs in float32: it may only disagree where a triangle passes within
    # float32 rounding of a voxel's boundary (seen once on NVIDIA, never on llvmpipe).
    ties = [v for v in diff if is_near_tie(grid, v)]
    assert len(diff) == len(ties) <= 2, f"{len(diff)} voxels differ, e.g. {diff[:5].tolist()}"


def is_near_tie(grid, voxel, eps=1e-4) -> bool:
    """Whether some triangle touches the voxel grown by ``eps`` but not the voxel shrunk by it."""
    lo = np.asarray(voxel, np.float64)
    grown = triangle_box_overlap(grid, lo[None] - eps, 0.5 + eps)
    shrunk = triangle_box_overlap(grid, lo[None] + eps, 0.5 - eps)
    return bool(np.any(np.asarray(grown) & ~np.asarray(shrunk)))


@pytest.mark.slow   # the exact CPU voxelizer: about 15 s
def test_plain_raster_is_inside_the_exact_overlap_and_loses_slivers(ctx):
    dragon = dragon_triangles(3.0, offset=(0.03, 0.01, Z))
    gpu, grid = voxelize_gpu(ctx, dragon, "raster")
    exact = voxelize_conservative(grid, R)
    centre = voxelize_center_sample(grid, R)
    # Documented: plain rasterization marks a subset of the exact overlap, ...
    assert not np.any(gpu & ~exact)
    assert gpu.sum() < exact.sum()
    # ... the voxel of each covered pixel centre; only the rasterizer's tie and sub-pixel
    # rounding rules make it differ from the CPU centre-sample model, on a few voxels.
    assert np.sum(gpu != centre) <= 0.01 * centre.sum()
    # A sliver thinner than a voxel that covers no pixel centre marks nothing at all.
    sliver = [[[-1.51, 0.013, Z + 0.031], [1.47, 0.021, Z + 0.04], [1.49, 0.029, Z + 0.04]]]
    gpu, grid = voxelize_gpu(ctx, sliver, "raster")
    assert voxelize_conservative(grid, R).sum() >= 20
    assert gpu.sum() <= 2


@pytest.mark.slow   # the exact CPU voxelizer: about 8 s
def test_msaa_lies_between_raster_and_exact(ctx):
    dragon = dragon_triangles(3.0, offset=(0.03, 0.01, Z))
    msaa, grid = voxelize_gpu(ctx, dragon, "msaa", msaa_samples=4)
    raster, _ = voxelize_gpu(ctx, dragon, "raster")
    exact = voxelize_conservative(grid, R)
    # Documented: MSAA marks the voxel under the centroid of the covered samples, so it covers
    # more pixels than plain rasterization but never a voxel the triangle does not touch.
    assert np.sum(msaa & ~exact) <= 0.002 * exact.sum()
    assert msaa.sum() > raster.sum()


@pytest.mark.parametrize("variant", ["raster", "conservative", "compute"])
def test_moving_the_camera_inside_one_voxel_cell_changes_nothing(ctx, variant):
    dragon = dragon_triangles(3.0, offset=(0.0, 0.0, Z))
    cams = [(0.01, 0.02, Z), (0.06, -0.055, Z + 0.031)]  # the same 1/8 cell of every axis
    with_snap = [voxelize_gpu(ctx, dragon, variant, camera=c)[0] for c in cams]
    assert np.array_equal(with_snap[0], with_snap[1])
    # The discriminating twin: the same move with snapping off changes the voxelization.
    without = [voxelize_gpu(ctx, dragon, variant, camera=c, snap=False)[0] for c in cams]
    assert not np.array_equal(without[0], without[1])


@pytest.mark.parametrize("variant", ["conservative", "compute"])
@pytest.mark.parametrize("k", [(1, 0, 0), (3, -2, 1)])
def test_moving_the_camera_by_k_voxels_shifts_the_content_by_k(ctx, k, variant):
    # dyadic vertices and camera: every float32 subtraction on the GPU is exact
    dragon = dragon_triangles(3.0, quantum=2.0**-12, offset=(0.0, 0.0, Z))
    k = np.array(k)
    cam0 = np.array([0.0, 0.0, Z])

    def shifted_equal(cam1, snap=True):
        a = voxelize_gpu(ctx, dragon, variant, camera=tuple(cam0), snap=snap)[0]
        b = voxelize_gpu(ctx, dragon, variant, camera=tuple(cam1), snap=snap)[0]
        # world voxel w sits at a[w - c0] and b[w - c1]: compare on the overlap
        sa = tuple(slice(max(0, d), R + min(0, d)) for d in k)
        sb = tuple(slice(max(0, -d), R + min(0, -d)) for d in k)
        return np.array_equal(a[sa], b[sb]) and a[sa].any()

    assert shifted_equal(cam0 + k * VOXEL)
    # twin: a move of k voxels and a fraction, snapping off: no longer a whole-voxel shift
    assert not shifted_equal(cam0 + (k + 0.37) * VOXEL, snap=False)
    # with snapping on, the fraction is absorbed (the centre still moves by exactly k)
    assert shifted_equal(cam0 + (k + 0.37) * VOXEL)


@pytest.mark.parametrize("variant", ["conservative", "compute"])
def test_translating_scene_and_camera_by_1e5_changes_no_voxel(ctx, variant):
    t = np.array([1e5, -1e5, 1e5])
    base = dragon_triangles(6.0, offset=(0.013, 0.007, 0.0))

    def voxels(offset, origin=None):
        sc = triangle_scene(base + offset, camera={"position": list(offset + [0.3, 1.1, 4.0]),
                                                   "target": list(offset)},
                            cvcts={"cascade_count": 2, "cascade_size": 8.0,
                                   "cascade_resolution": 64, "voxelization": variant})
        renderer = CvctsRenderer(sc, ctx, origin=origin)
        try:
            renderer.frame()
            return [renderer.voxels(i) for i in range(2)]
        finally:
            renderer.release()

    near, far = voxels(np.zeros(3)), voxels(t)
    for a, b in zip(near, far):
        assert a.any() and np.array_equal(a, b)
    # twin: send float32 world coordinates (no origin subtracted on the CPU) and voxels change
    raw = voxels(t, origin=np.zeros(3))
    changed = sum(int(np.sum(a != b)) for a, b in zip(near, raw))
    assert changed > 0


def test_objects_outside_a_cascade_are_skipped_but_change_nothing(ctx):
    results = {}
    for cull in (True, False):
        sc = scene(objects=[{"primitive": "box", "extents": [1.0, 1.0, 1.0]},
                            {"primitive": "sphere", "radius": 1.0, "translate": [40.0, 0.0, 0.0]}],
                   cvcts={"cascade_count": 2, "cascade_size": 16.0, "cascade_resolution": 32,
                          "voxelization": "conservative", "cull_objects": cull},
                   camera={"position": [0.0, 3.0, 5.0]})
        renderer = CvctsRenderer(sc, ctx)
        try:
            renderer.frame()
            results[cull] = ([renderer.voxels(i) for i in range(2)], list(renderer.method.voxelize.culled))
        finally:
            renderer.release()
    assert results[True][1] == [1, 1]   # the far sphere lies outside both cascades
    assert results[False][1] == [0, 0]  # the twin: culling off draws it into both
    for a, b in zip(results[True][0], results[False][0]):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("variant", ["conservative", "compute", "msaa"])
@pytest.mark.parametrize("clear", ["glclear", "compute", "written", "bricks"])
def test_cascades_are_cleared_every_frame(ctx, clear, variant, monkeypatch):
    """Move the cascades far between two frames of one renderer: the second frame must hold only
    what a fresh renderer makes there. The twin skips the clear and keeps stale voxels."""
    dragon = dragon_triangles(3.0, offset=(0.0, 0.0, Z))
    sc = triangle_scene(dragon, camera={"position": [0.0, 0.0, Z], "target": [0.0, 0.0, 0.0]},
                        cvcts={"cascade_size": SIZE, "cascade_resolution": R, "clear": clear,
                               "voxelization": variant, "voxel_format": "r8"})
    away = (1.1, 0.0, Z)   # the dragon partly leaves the 4-unit box

    def frames(skip_clear=False):
        renderer = CvctsRenderer(sc, ctx)
        try:
            renderer.frame()
            if skip_clear:   # neither a whole-volume clear nor stores of 0 where 1 was stored
                voxelize = renderer.method.voxelize
                store = voxelize._voxelize
                monkeypatch.setattr(voxelize, "clear", lambda indices=None: None)
                monkeypatch.setattr(voxelize, "_clear_dirty", lambda indices: None)
                monkeypatch.setattr(voxelize, "_voxelize",
                                    lambda work, value: store(work, value) if value else None)
            renderer.frame(camera_position=away)
            return renderer.voxels(0)
        finally:
            renderer.release()

    fresh = CvctsRenderer(sc, ctx)
    try:
        fresh.frame(camera_position=away)
        expected = fresh.voxels(0)
    finally:
        fresh.release()
    assert np.array_equal(frames(), expected)
    stale = frames(skip_clear=True)
    assert np.sum(stale & ~expected) > 100


def test_the_compute_voxelizer_refuses_to_drop_what_its_queue_cannot_hold(ctx, monkeypatch):
    """Large triangles go through the tile queue. With a queue too small for them, reading the
    voxels raises instead of returning a volume with holes; with the bound the pass computes,
    the same triangle is voxelized exactly (test_conservative_equals_exact_overlap[large])."""
    large = [[[-7.13, -6.07, Z - 0.31], [6.91, -5.83, Z + 0.47], [0.21, 7.33, Z - 0.11]]]
    monkeypatch.setattr(voxelize_module, "tile_capacity", lambda *a: 1)
    with pytest.raises(GLResourceError, match="over its capacity of 1"):
        voxelize_gpu(ctx, large, "compute")


def test_the_brick_clear_builds_its_marks_without_the_empty_skip(ctx):
    """clear = "bricks" keeps the coarse level for itself when the cone tracer does not use it
    (empty_skip off): the cascades still equal a fresh voxelization after a move."""
    dragon = dragon_triangles(3.0, offset=(0.0, 0.0, Z))
    sc = triangle_scene(dragon, camera={"position": [0.0, 0.0, Z], "target": [0.0, 0.0, 0.0]},
                        cvcts={"cascade_size": SIZE, "cascade_resolution": R, "clear": "bricks",
                               "voxelization": "compute", "empty_skip": False,
                               "voxel_format": "r8"})
    away = (1.1, 0.0, Z)
    renderer = CvctsRenderer(sc, ctx)
    try:
        assert renderer.method.voxelize.bricks is not None
        renderer.frame()
        renderer.frame(camera_position=away)
        moved = renderer.voxels(0)
    finally:
        renderer.release()
    fresh = CvctsRenderer(sc, ctx)
    try:
        fresh.frame(camera_position=away)
        assert np.array_equal(moved, fresh.voxels(0))
    finally:
        fresh.release()


# --- one bit a voxel ([cvcts] voxel_format = "r1")

def _sphere_over_plane(**cvcts):
    return scene(camera={"position": [0.0, 3.0, 5.0], "target": [0.0, 0.5, 0.0]},
                 render={"width": 96, "height": 96},
                 objects=[{"primitive": "plane", "size": [30.0, 30.0]},
                          {"primitive": "sphere", "radius": 1.3, "translate": [0.3, 1.7, 0.1]}],
                 cvcts={"cascade_count": 2, "cascade_size": 8.0, "cascade_resolution": 64,
                        "reuse": False, "voxel_format": "r8", **cvcts})


def _two_frames(ctx, sc):
    renderer = CvctsRenderer(sc, ctx)
    try:
        renderer.frame()
        renderer.frame()   # the second frame's clear removes the first's voxels
        return renderer.read_outputs(), [renderer.voxels(i) for i in range(2)], renderer.memory()
    finally:
        renderer.release()


@pytest.mark.parametrize("clear", ["compute", "written", "bricks", "glclear"])
@pytest.mark.parametrize("variant", ["raster", "msaa", "conservative", "compute"])
def test_one_bit_voxels_hold_exactly_the_byte_voxels(ctx, variant, clear):
    _, r8, m8 = _two_frames(ctx, _sphere_over_plane(voxelization=variant, clear=clear))
    _, r1, m1 = _two_frames(ctx, _sphere_over_plane(voxelization=variant, clear=clear,
                                                    voxel_format="r1"))
    assert all(v.sum() > 2000 for v in r8)
    for a, b in zip(r8, r1):
        np.testing.assert_array_equal(a, b)
    # 8x less memory, in theory and as allocated
    assert m1["total_bytes_theoretical"] * 8 == m8["total_bytes_theoretical"]
    assert m1["allocated_texel_bytes"] * 8 == m8["allocated_texel_bytes"]


def test_one_bit_voxels_shadow_as_the_byte_voxels(ctx):
    """The tracer filters the bits itself with the hardware's trilinear weights: the shadows
    agree to the hardware's filter precision (llvmpipe: 8-bit weights)."""
    a, _, _ = _two_frames(ctx, _sphere_over_plane())
    b, _, _ = _two_frames(ctx, _sphere_over_plane(voxel_format="r1"))
    g = ~np.isnan(a["shadow"])
    assert (a["shadow"][g] > 0.5).sum() > 500
    assert np.abs(a["shadow"][g] - b["shadow"][g]).max() < 0.03
    assert np.count_nonzero((a["shadow"][g] > 0.5) != (b["shadow"][g] > 0.5)) <= 0.002 * g.sum()
    np.testing.assert_array_equal(a["cascade_index"], b["cascade_index"])


def test_one_bit_voxels_need_32_a_side():
    with pytest.raises(ConfigError, match="needs cascade_resolution >= 32"):
        scene(cvcts={"cascade_resolution": 16, "voxel_format": "r1"})


# --- sparse bricks ([cvcts] voxel_format = "bricks")

@pytest.mark.parametrize("variant", ["raster", "msaa", "conservative", "compute"])
def test_sparse_bricks_hold_exactly_the_byte_voxels(ctx, variant):
    _, r8, _ = _two_frames(ctx, _sphere_over_plane(voxelization=variant))
    _, sparse, m = _two_frames(ctx, _sphere_over_plane(voxelization=variant,
                                                       voxel_format="bricks"))
    assert all(v.sum() > 2000 for v in r8)
    for a, b in zip(r8, sparse):
        np.testing.assert_array_equal(a, b)
    # the table's memory: its slots (a key and 8^3 bits each), and 4 bytes of overflow counter a
    # cascade and its super-brick bits (one word below 64 x 32 voxels a side) beside them as
    # allocated
    capacity = m["brick_capacity"]
    assert m["total_bytes_theoretical"] == 2 * capacity * 68
    assert m["brick_table_bytes"] == m["total_bytes_theoretical"] + 2 * 4 + 2 * 4
    assert m["allocated_texel_bytes"] == 0 and m["brick_bytes"] == 0
    # and a record's memory_allocated_mb counts the table (no texels to count)
    assert allocated_bytes(m) == m["brick_table_bytes"]


def test_sparse_bricks_store_only_occupied_bricks(ctx):
    """A brick of the table holds at least one voxel, and the occupied voxels read back sparsely
    are those of the dense read-back."""
    renderer = CvctsRenderer(_sphere_over_plane(voxel_format="bricks"), ctx)
    try:
        renderer.frame()
        used = renderer.method.record_extras()["bricks_used_per_cascade"]
        for i in range(2):
            dense = renderer.voxels(i)
            sparse = renderer.method.occupied(i)
            np.testing.assert_array_equal(sparse, np.argwhere(dense))
            bricks = {tuple(b) for b in (sparse // 8).tolist()}
            assert used[i] == len(bricks)
            # a 64^3 cascade has 512 bricks: the plane and the sphere occupy a part of them
            assert 64 <= used[i] < 512
    finally:
        renderer.release()


def test_sparse_bricks_shadow_as_the_one_bit_voxels(ctx):
    """The same bits, filtered by the same code: the shadows agree to float rounding."""
    a, _, _ = _two_frames(ctx, _sphere_over_plane(voxel_format="r1"))
    b, _, _ = _two_frames(ctx, _sphere_over_plane(voxel_format="bricks"))
    g = ~np.isnan(a["shadow"])
    assert (a["shadow"][g] > 0.5).sum() > 500
    np.testing.assert_allclose(a["shadow"][g], b["shadow"][g], atol=1e-5)
    np.testing.assert_array_equal(a["cascade_index"], b["cascade_index"])
    np.testing.assert_allclose(a["samples"], b["samples"])


def test_a_full_brick_table_refuses_the_frame(ctx):
    """The twin of the exactness tests: a table too small for the scene loses voxels, and the
    read-back refuses to return them (a frame is never silently missing voxels)."""
    renderer = CvctsRenderer(_sphere_over_plane(voxel_format="bricks", brick_capacity=64), ctx)
    try:
        renderer.frame()
        with pytest.raises(GLResourceError, match="brick table of 64 slots is full"):
            renderer.read_outputs()
        with pytest.raises(GLResourceError, match="raise cvcts.brick_capacity"):
            renderer.voxels(0)
    finally:
        renderer.release()


@pytest.mark.parametrize(("cvcts", "message"), [
    ({"cascade_resolution": 4}, "needs cascade_resolution >= 8"),
    ({"cascade_resolution": 8192}, "at most cascade_resolution 4096"),
    ({"clear": "written"}, "cleared by compute stores over its brick table"),
    ({"clear": "glclear"}, "cleared by compute stores over its brick table"),
    ({"brick_capacity": 1000}, "power of two"),
    ({"brick_capacity": 32}, ">= 64"),
])
def test_sparse_bricks_refuse_what_they_cannot_hold(cvcts, message):
    with pytest.raises(ConfigError, match=message):
        scene(cvcts={"voxel_format": "bricks", **cvcts})


def test_a_brick_capacity_needs_the_sparse_format():
    with pytest.raises(ConfigError, match="applies to voxel_format 'bricks' only"):
        scene(cvcts={"voxel_format": "r1", "brick_capacity": 1024})
    assert scene(cvcts={"brick_capacity": "auto"}).config.cvcts.brick_capacity is None
