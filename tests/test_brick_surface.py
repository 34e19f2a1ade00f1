"""``[cvcts] surface = "planes"`` (issue 26, part 3a): each sparse brick bounds the surface inside
it (a slab along its mean normal and a box), and the DDA blocks a ray at an occupied voxel only
where its segment meets both. The bounds must hold every point of the triangles (else light
leaks), be tight (else they cut nothing), and cut the voxels' growth past a silhouette."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _renderers import CvctsRenderer
from _scenes import config, render_once, scene, triangle_scene
from _voxel_reference import snap_grid
from test_voxelize import Z

from cvcts_eval.errors import ConfigError
from cvcts_eval.methods.cvcts.cascades import total_memory_bytes
from cvcts_eval.methods.cvcts.passes.voxelize import GRID_SNAP
from cvcts_eval.methods.cvcts.voxel_format import auto_brick_capacity, bytes_per_voxel

#: What the test allows a point of a triangle outside its brick's bounds (voxels): float32
#: rounding of grid coordinates; the tracer allows 0.01 (SURFACE_EPS in brick_surface.glsl).
TOLERANCE = 0.005


def random_triangles(seed=5, count=6):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.5, 1.5, (count, 3, 3)) + [0.0, 0.0, Z]   # inside cascade 0


def bounded(ctx, triangles, voxelization="compute", R=32, size=4.0):
    """The surface bounds of cascade 0 after one frame of ``triangles``, its box and voxel, and
    the frame's work counts."""
    sc = triangle_scene(triangles, camera={"position": [0.0, 0.0, 10.0], "target": [0, 0, 0]},
                        render={"count_work": True, "width": 16, "height": 16},
                        cvcts={"cascade_count": 1, "cascade_size": size, "cascade_resolution": R,
                               "voxelization": voxelization, "voxel_format": "bricks",
                               "tracer": "dda", "surface": "planes"})
    r = CvctsRenderer(sc, ctx)
    try:
        r.frame()
        work = r.work_counts("cvcts")
        bounds = r.method.voxelize.table.surfaces(0)
        occupied = r.method.occupied(0)
        cascade = r.cascades[0]
    finally:
        r.release()
    return bounds, occupied, cascade, work


def points_on(triangles, cascade, n=4000, seed=1):
    """(m, 3) grid coordinates of points spread over every triangle (snapped as the GPU snaps
    the vertices), with their triangle's unit normal."""
    rng = np.random.default_rng(seed)
    grid = snap_grid((np.asarray(triangles) - cascade.box_min) / cascade.voxel_size, GRID_SNAP)
    u, v = rng.random((2, len(grid), n))
    flip = u + v > 1.0
    u, v = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - v, v)
    a, b, c = grid[:, 0, None], grid[:, 1, None], grid[:, 2, None]
    pts = a + u[..., None] * (b - a) + v[..., None] * (c - a)
    normal = np.cross(b - a, c - a)
    normal = np.broadcast_to(normal / np.linalg.norm(normal, axis=-1, keepdims=True), pts.shape)
    return pts.reshape(-1, 3), normal.reshape(-1, 3)


def outside_bounds(bounds, pts, R):
    """Per point inside the grid: how far (voxels) it lies outside its brick's box and slab, and
    whether its brick is in the table."""
    pts = pts[np.all((pts >= 0) & (pts < R), axis=1)]
    rows = {tuple(b): i for i, b in enumerate(bounds["brick"])}
    brick = np.floor(pts / 8).astype(np.int64)
    row = np.array([rows.get(tuple(b), -1) for b in brick])
    found = row >= 0
    pts, brick, row = pts[found], brick[found], row[found]
    local = pts - brick * 8
    box = np.maximum(bounds["box_min"][row] - local, local - bounds["box_max"][row]).max(axis=1)
    s = np.einsum("ij,ij->i", bounds["normal"][row], local - 4.0)
    slab = np.maximum(bounds["slab"][row, 0] - s, s - bounds["slab"][row, 1])
    return box, slab, found


@pytest.mark.parametrize("voxelization", ["compute", "conservative"])
def test_every_point_of_every_triangle_lies_within_its_bricks_bounds(ctx, voxelization):
    triangles = random_triangles()
    bounds, occupied, cascade, work = bounded(ctx, triangles, voxelization)
    pts, _ = points_on(triangles, cascade)
    box, slab, found = outside_bounds(bounds, pts, 32)
    assert found.all(), "a point of a triangle lies in a brick the table does not hold"
    assert len(box) > 10000
    assert box.max() <= TOLERANCE and slab.max() <= TOLERANCE
    # every brick was reached by the bounding walk, and its bounds are not the whole brick
    assert np.all(bounds["slab"][:, 0] <= bounds["slab"][:, 1])
    assert np.all(bounds["box_min"] <= bounds["box_max"])
    thickness = bounds["slab"][:, 1] - bounds["slab"][:, 0]
    assert np.median(thickness) < 0.05   # most bricks hold one flat triangle
    if voxelization == "compute":
        # the bounding walk visits what the voxelizer stored, voxel for voxel
        assert work["cvcts.voxelize.surface.c0"] == work["cvcts.voxelize.stores.c0"] > 0


def test_the_bounds_are_tight_points_half_a_voxel_off_the_surface_fall_outside(ctx):
    """The discriminating twin of the containment check: the same points moved half a voxel
    along their triangle's normal are outside their brick's slab (where their brick holds one
    triangle), so the check above can fail."""
    triangles = random_triangles()
    bounds, _, cascade, _ = bounded(ctx, triangles)
    pts, normal = points_on(triangles, cascade)
    moved = pts + 0.5 * normal
    box, slab, found = outside_bounds(bounds, moved, 32)
    inside = moved[np.all((moved >= 0) & (moved < 32), axis=1)][found]
    rows = {tuple(b): i for i, b in enumerate(bounds["brick"])}
    row = np.array([rows[tuple(b)] for b in np.floor(inside / 8).astype(np.int64)])
    flat = bounds["slab"][row, 1] - bounds["slab"][row, 0] < 0.05   # one flat triangle
    assert flat.sum() > 1000
    assert np.mean(np.maximum(box, slab)[flat] > TOLERANCE) > 0.95


def test_no_surface_bounds_cost_nothing(ctx):
    sc = triangle_scene(random_triangles(), camera={"position": [0.0, 0.0, 10.0],
                                                    "target": [0, 0, 0]},
                        render={"count_work": True, "width": 16, "height": 16},
                        cvcts={"cascade_count": 1, "cascade_size": 4.0, "cascade_resolution": 32,
                               "voxelization": "compute", "tracer": "dda", "surface": "none"})
    r = CvctsRenderer(sc, ctx)
    try:
        r.frame()
        work = r.work_counts("cvcts")
        assert r.method.voxelize.table.size < bounded_table_size(ctx)
        with pytest.raises(ValueError, match="no surface bounds"):
            r.method.voxelize.table.surfaces(0)
    finally:
        r.release()
    assert work["cvcts.voxelize.surface"] == 0 < work["cvcts.voxelize.stores"]


def bounded_table_size(ctx):
    sc = triangle_scene(random_triangles(), cvcts={
        "cascade_count": 1, "cascade_size": 4.0, "cascade_resolution": 32,
        "voxelization": "compute", "tracer": "dda", "surface": "planes"})
    r = CvctsRenderer(sc, ctx)
    try:
        return r.method.voxelize.table.size
    finally:
        r.release()


# -- the tracer: the growth past a silhouette is cut ---------------------------------------------

HALF = 1.0   # the box is 2 x 0.5 x 2, its bottom 2 units over the ground


def floating_box(surface):
    return scene(
        camera={"position": [0.0, 9.0, 4.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 45.0},
        light={"type": "directional", "direction": [0.0, 1.0, 0.0]},
        render={"width": 192, "height": 192},
        objects=[{"primitive": "plane", "size": [30.0, 30.0]},
                 {"primitive": "box", "extents": [2 * HALF, 0.5, 2 * HALF],
                  "translate": [0.0, 2.25, 0.0]}],
        cvcts={"cascade_count": 2, "cascade_size": 16.0, "cascade_resolution": 64,
               "voxelization": "compute", "tracer": "dda", "surface": surface})


def growth(out, voxel):
    """Ground pixels shadowed in the band 0.3 to 0.9 voxels outside the box's footprint (the
    conservative voxels of its faces reach a voxel out), lit ground pixels well inside it, and
    the band's pixels."""
    pos, shadow = out["position"].astype(np.float64), out["shadow"]
    ground = np.abs(pos[..., 1]) < 1e-3
    d = np.maximum(np.abs(pos[..., 0]), np.abs(pos[..., 2])) - HALF   # Chebyshev, > 0 outside
    band = ground & (d > 0.3 * voxel) & (d < 0.9 * voxel)
    inside = ground & (d < -voxel)
    return int((band & (shadow > 0.5)).sum()), int((inside & (shadow <= 0.5)).sum()), int(band.sum())


@pytest.mark.parametrize("surface", ["none", "planes"])
def test_the_planes_cut_the_voxels_growth_past_the_silhouette(ctx, surface):
    """Under a vertical sun the box's shadow is its footprint. Its faces lie on voxel planes, so
    the conservative voxelizer marks a voxel outside each: without the bounds (the twin) the
    shadow reaches that voxel out; with them it ends at the footprint, and nothing inside leaks."""
    out, renderer = render_once(floating_box(surface), ctx)
    # the voxels of the box's (the ground lies in the coarser cascade)
    voxel = min(c.voxel_size for c in renderer.cascades if c.contains(np.array([0.0, 2.25, 0.0])))
    grown, leaked, band = growth(out, voxel)
    assert band > 100 and leaked == 0
    if surface == "planes":
        assert grown == 0
    else:
        assert grown > 0.9 * band


# -- the settings ------------------------------------------------------------------------------

@pytest.mark.parametrize("cvcts,match", [
    ({"surface": "planes"}, "tracer 'dda' only"),
    ({"surface": "planes", "tracer": "dda", "voxel_format": "r8"}, "needs voxel_format 'bricks'"),
    ({"surface": "planes", "tracer": "dda", "voxelization": "raster"}, "conservative"),
    ({"surface": "planes", "tracer": "dda", "voxelization": "msaa"}, "conservative"),
    ({"surface": "flat", "tracer": "dda"}, "surface"),
])
def test_planes_refuse_what_cannot_read_or_hold_them(cvcts, match):
    with pytest.raises(ConfigError, match=match) as err:
        config(cvcts={"voxelization": "compute", **cvcts})
    assert "cvcts.surface" in str(err.value)


def test_planes_add_sixteen_bytes_a_slot_to_the_memory():
    cv = config(cvcts={"cascade_resolution": 2048, "tracer": "dda", "voxelization": "compute",
                       "surface": "planes"}).cvcts
    capacity = auto_brick_capacity(2048)
    assert cv.bytes_per_voxel == bytes_per_voxel("bricks", 2048, capacity) * 84 / 68
    assert total_memory_bytes(3, 2048, cv.bytes_per_voxel) == 3 * capacity * 84
    # the defaults' 3 x 2048^3 tables with the bounds stay under CSM's 4 x 2048^2 x 4 bytes
    assert total_memory_bytes(3, 2048, cv.bytes_per_voxel) < 4 * 2048 ** 2 * 4
    assert math.isclose(total_memory_bytes(3, 2048, cv.bytes_per_voxel) / 2 ** 20, 63.0)


# -- the start offset that follows the receiver's brick ----------------------------------------

def ball_acne(ctx, surface_start, start_bias=0.5, slope=0.0):
    """Shadowed pixels on the lit side of a ball (convex: none is shadowed) and that side's
    pixels, at 64^3 over 8 units (a brick is an eighth of the ball's circumference)."""
    light = np.array([0.6, 0.8, 0.0])
    sc = scene(camera={"position": [3.0, 2.0, 3.0], "target": [0.0, 1.0, 0.0], "fov_y_deg": 40.0},
               light={"type": "directional", "direction": light.tolist()},
               render={"width": 128, "height": 128},
               objects=[{"primitive": "plane", "size": [20.0, 20.0]},
                        {"primitive": "sphere", "radius": 1.0, "subdivisions": 4,
                         "translate": [0.0, 1.5, 0.0]}],
               cvcts={"cascade_count": 1, "cascade_size": 8.0, "cascade_resolution": 64,
                      "voxelization": "compute", "tracer": "dda", "surface": "planes",
                      "start_bias_voxels": start_bias, "surface_start": surface_start,
                      "start_slope_voxels": slope})
    out, _ = render_once(sc, ctx)
    on_ball = np.linalg.norm(out["position"] - [0.0, 1.5, 0.0], axis=-1) < 1.01
    lit_side = on_ball & (out["normal"] @ light > 0.0)
    return int((out["shadow"][lit_side] > 0.5).sum()), int(lit_side.sum())


@pytest.mark.parametrize("surface_start, slope", [(False, 0.0), (True, 0.0), (False, 0.5)])
def test_a_curved_receiver_starts_clear_of_its_own_bricks_slab(ctx, surface_start, slope):
    """With half a voxel of normal offset a ray from the ball's terminator starts inside its own
    brick's slab (the ball curves by more than that across a brick) and shadows itself; with
    ``surface_start`` its offset is that slab's thickness, and with the defaults' slope
    (``start_slope_voxels`` 0.5: half a voxel more times 1 - N.L, most near the terminator) the
    rays that rise slowly start higher: either way the lit side is lit (the twin: neither, the
    acne is there)."""
    acne, pixels = ball_acne(ctx, surface_start, slope=slope)
    assert pixels > 3000
    assert (acne == 0) if (surface_start or slope) else (acne > 10)


def test_surface_start_applies_to_planes_only():
    with pytest.raises(ConfigError, match="surface 'planes' only") as err:
        config(cvcts={"voxelization": "compute", "tracer": "dda", "surface": "none",
                      "surface_start": True})
    assert "cvcts.surface_start" in str(err.value)
