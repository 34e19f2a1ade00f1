"""The G-buffer (thesis 3.2): positions exact enough for pixel-level comparison with a ray tracer,
on both passes that draw it ([render] gbuffer: the raster pass and the compute visibility
buffer), which agree with each other."""

from __future__ import annotations

import numpy as np
import pytest
from _renderers import CsmRenderer, CvctsRenderer
from _scenes import render_once, scene, triangle_scene

from cvcts_eval.errors import GLResourceError
from cvcts_eval.gl.gbuffer import GBufferSettings, gbuffer_pass
from cvcts_eval.gl.geometry import SceneBuffers
from cvcts_eval.transforms import pixel_rays


def render_buffers(ctx, sc):
    return render_once(sc, ctx)[0]


KINDS = ["raster", "compute"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("offset", [0.0, 1000.0])
def test_positions_match_ray_plane_intersections_at_pixel_centres(ctx, offset, kind):
    cam = {"position": [3.0 + offset, 6.0, 9.0 + offset], "target": [offset, 0.0, offset],
           "fov_y_deg": 60.0}
    sc = scene(camera=cam, render={"width": 96, "height": 64, "gbuffer": kind},
               objects=[{"primitive": "plane", "size": [40.0, 40.0],
                         "translate": [offset, 0.0, offset]}])
    out = render_buffers(ctx, sc)
    origins, dirs = pixel_rays(sc.config.camera, 96, 64)
    t = -origins[..., 1] / dirs[..., 1]
    truth = origins + t[..., None] * dirs
    inside = (t > 0) & np.all(np.abs(truth[..., [0, 2]] - offset) < 19.0, axis=-1)
    got = out["position"].astype(np.float64)
    assert np.isnan(got[~inside & (t < 0)]).all()   # sky stays NaN
    dist = np.linalg.norm(truth[inside] - origins[inside], axis=-1)
    # relative to the render origin the G-buffer is as exact as float32 allows ...
    local = out["position_local"].astype(np.float64) + sc.render_origin
    assert np.max(np.linalg.norm(local[inside] - truth[inside], axis=-1) / dist) < 2e-6
    # ... and the world positions (those float32 local ones, the origin added back in float64)
    # stay within the bound that position.npy, written in float64, keeps
    err = np.linalg.norm(got[inside] - truth[inside], axis=-1)
    assert np.max(err / dist) < 2e-5, np.max(err / dist)
    # one pixel's footprint at that distance is ~ dist * 2 tan(30 deg) / 64 = 0.018 * dist
    np.testing.assert_allclose(out["normal"][inside], np.broadcast_to([0, 1, 0], got[inside].shape),
                               atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("reconstruct", [True, False])
def test_reconstructed_positions_beat_interpolation_on_a_huge_plane(ctx, reconstruct, kind):
    """Positions are rebuilt from the pixel ray and the triangle's plane; the twin interpolates
    them across the two triangles of a 2000-unit plane and misses the same bound (by 10x on
    llvmpipe; NVIDIA's interpolation was 1.6e-4 of the distance on a 40-unit plane)."""
    sc = scene(camera={"position": [3.0, 6.0, 9.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 60.0,
                       "far": 5000.0},
               render={"width": 96, "height": 64},
               objects=[{"primitive": "plane", "size": [2000.0, 2000.0]}])
    buffers = SceneBuffers(ctx, sc)
    gbuffer = gbuffer_pass(ctx, buffers, GBufferSettings(96, 64, reconstruct, kind=kind))
    try:
        gbuffer.run(gbuffer.prepare(sc.config.camera, buffers.origin))
        local = gbuffer.read(buffers.origin)["position_local"].astype(np.float64) + buffers.origin
    finally:
        gbuffer.release()
        buffers.release()
    origins, dirs = pixel_rays(sc.config.camera, 96, 64)
    t = -origins[..., 1] / dirs[..., 1]
    truth = origins + t[..., None] * dirs
    inside = (t > 0) & (t < 4000) & np.all(np.abs(truth[..., [0, 2]]) < 999.0, axis=-1)
    rel = np.linalg.norm(local[inside] - truth[inside], axis=-1) / t[inside]
    assert (np.max(rel) < 2e-6) == reconstruct, np.max(rel)


@pytest.mark.parametrize("kind", KINDS)
def test_row_zero_is_the_top_of_the_image(ctx, kind):
    # camera looking at the horizon: the sky (no geometry) is at the top rows
    sc = scene(camera={"position": [0.0, 2.0, 10.0], "target": [0.0, 2.0, 0.0]},
               render={"gbuffer": kind},
               objects=[{"primitive": "plane", "size": [400.0, 400.0]}])
    out = render_buffers(ctx, sc)
    assert np.isnan(out["position"][0]).all()
    assert not np.isnan(out["position"][-1]).any()
    assert np.isnan(out["shadow"][0]).all() and (out["cascade_index"][0] == -1).all()


# --------------------------------------------------------------------------------------------
# the compute G-buffer (shaders/gbuffer_comp.glsl) against the raster one


def _both(sc_of):
    """The G-buffer of ``sc_of(kind)`` from each pass kind."""
    return {kind: render_buffers(None, sc_of(kind)) for kind in KINDS}


def _assert_same_surface(a, b, max_coverage_diff=0, rel=2e-5):
    """Coverage differs on at most ``max_coverage_diff`` pixels; where both hit, positions
    agree to ``rel`` of their distance from the camera, normals to 1e-3, albedo to one step
    of 8 bits (0.7 x 255 = 178.5 rounds either way)."""
    differ = a["covered"] != b["covered"]
    assert differ.sum() <= max_coverage_diff, differ.sum()
    both = a["covered"] & b["covered"]
    assert both.sum() > 500
    scale = np.linalg.norm(a["position_local"][both], axis=-1).max()
    err = np.linalg.norm(a["position_local"][both].astype(np.float64)
                         - b["position_local"][both], axis=-1)
    assert np.max(err) < rel * max(scale, 1.0), np.max(err)
    np.testing.assert_allclose(a["normal"][both], b["normal"][both], atol=1e-3)
    assert np.abs(a["albedo"][both].astype(int) - b["albedo"][both]).max() <= 1


def _objects_scene(kind, camera=None, render=None, **extra):
    cam = camera or {"position": [4.0, 5.0, 8.0], "target": [0.5, 0.5, 0.0], "fov_y_deg": 55.0}
    return scene(camera=cam, render={"width": 128, "height": 96, "gbuffer": kind, **(render or {})},
                 objects=[{"primitive": "plane", "size": [40.0, 40.0], "color": [0.8, 0.7, 0.6]},
                          {"primitive": "sphere", "radius": 1.0, "translate": [0, 1.2, 0],
                           "color": [0.2, 0.5, 0.9]},
                          {"primitive": "box", "extents": [1.0, 1.5, 1.0],
                           "translate": [2.5, 0.75, -0.5], "color": [0.9, 0.2, 0.1]}], **extra)


def test_the_compute_gbuffer_equals_the_raster_one():
    got = _both(_objects_scene)
    # the rasterizer snaps vertices to 1/256 pixel; the compute pass tests the exact ray: they
    # may split an edge's pixel differently, never more than a few
    _assert_same_surface(got["raster"], got["compute"], max_coverage_diff=6)


def test_the_compute_gbuffer_clips_at_the_near_plane_as_the_rasterizer_does():
    # at eye height, looking along -z: the ground plane's triangles and a box's reach behind the
    # camera and cross its near plane (0.5); the plane ends beyond far (30) at the horizon
    cam = [0.0, 1.0, 0.5]

    def sc_of(kind):
        return scene(camera={"position": cam, "target": [0.0, 1.0, -5.0], "near": 0.5,
                             "far": 30.0},
                     render={"width": 96, "height": 96, "gbuffer": kind},
                     objects=[{"primitive": "plane", "size": [200.0, 200.0]},
                              {"primitive": "box", "extents": [0.8, 0.8, 1.2],
                               "translate": [-0.6, 0.6, 0.1]}])

    got = _both(sc_of)
    _assert_same_surface(got["raster"], got["compute"], max_coverage_diff=4)
    g = got["compute"]
    depth = (g["position"][g["covered"]].astype(np.float64) - cam) @ [0.0, 0.0, -1.0]
    assert depth.min() >= 0.5 - 1e-5 and depth.max() <= 30.0 + 1e-4
    assert g["covered"][-1].all()                       # the plane below the camera
    assert (g["position"][60, :20, 1] > 0.19).all()     # the box's cut-open side, on the left
    assert not g["covered"][:47].any()                  # sky above the horizon ...
    assert not g["covered"][48, 40:].any()              # ... and the plane beyond far


def test_the_compute_gbuffer_is_watertight_where_rays_pass_exactly_through_edges(ctx):
    """A grid of triangles whose vertices, edges (vertical, horizontal) and every other cell's
    diagonal hold pixel-centre rays exactly (dyadic coordinates: e = 0 in the edge test): every
    pixel is covered. The twin rejects rays exactly on an edge (no owner) and shows the holes."""
    # a 16 x 16 image at fov 90 looking down -z from the origin: pixel i's centre ray meets
    # z = -1 at (2 i - 15) / 16; the grid's lines lie on every other pixel's
    xs = [(4 * a - 15) / 16 for a in range(-1, 10)]
    tri = []
    for i in range(len(xs) - 1):
        for j in range(len(xs) - 1):
            x0, x1, y0, y1 = xs[i], xs[i + 1], xs[j], xs[j + 1]
            if (i + j) % 2:   # both diagonals, alternating
                tri += [[[x0, y0, -1.0], [x1, y0, -1.0], [x1, y1, -1.0]],
                        [[x0, y0, -1.0], [x1, y1, -1.0], [x0, y1, -1.0]]]
            else:
                tri += [[[x0, y0, -1.0], [x1, y0, -1.0], [x0, y1, -1.0]],
                        [[x1, y0, -1.0], [x1, y1, -1.0], [x0, y1, -1.0]]]
    sc = triangle_scene(tri, camera={"position": [0.0, 0.0, 0.0], "target": [0.0, 0.0, -1.0],
                                     "fov_y_deg": 90.0, "near": 0.1, "far": 10.0},
                        render={"width": 16, "height": 16})
    holes = {}
    for watertight in (True, False):
        buffers = SceneBuffers(ctx, sc, origin=np.zeros(3))
        g = gbuffer_pass(ctx, buffers, GBufferSettings(16, 16, kind="compute",
                                                       watertight=watertight))
        try:
            g.run(g.prepare(sc.config.camera, buffers.origin))
            holes[watertight] = int((~g.read(buffers.origin)["covered"]).sum())
        finally:
            g.release()
            buffers.release()
    assert holes[True] == 0
    assert holes[False] > 100, holes


def test_the_compute_gbuffer_queue_bound_holds_and_its_check_fires(ctx):
    sc = _objects_scene("compute", camera={"position": [0.0, 0.6, 3.0],
                                           "target": [0.0, 0.3, 0.0], "near": 0.05})
    buffers = SceneBuffers(ctx, sc)
    g = gbuffer_pass(ctx, buffers, GBufferSettings(128, 96, kind="compute"))
    try:
        g.run(g.prepare(sc.config.camera, buffers.origin))
        asked = g.queue.most_asked()
        assert 0 < asked <= g.capacity   # large triangles were queued, all of them
        g.read(buffers.origin)            # passes its own check
        g.queue.capacity = asked - 1      # as if the bound had been too small
        with pytest.raises(GLResourceError, match="render.gbuffer.*pixels are missing"):
            g.read(buffers.origin)
    finally:
        g.release()
        buffers.release()


@pytest.mark.parametrize("method", ["cvcts", "csm"])
def test_shadows_are_the_same_on_either_gbuffer(method):
    cls = CsmRenderer if method == "csm" else CvctsRenderer
    out = {kind: render_once(_objects_scene(
        kind, light={"type": "directional", "direction": [0.4, 0.8, 0.3]},
        cvcts={"cascade_size": 16.0}), renderer_class=cls)[0] for kind in KINDS}
    both = out["raster"]["covered"] & out["compute"]["covered"]
    differ = np.abs(out["raster"]["shadow"][both] - out["compute"]["shadow"][both]) > 0.05
    assert differ.mean() < 0.002, differ.sum()
