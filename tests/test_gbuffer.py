"""The G-buffer (thesis 3.2): positions exact enough for pixel-level comparison with a ray tracer."""

from __future__ import annotations

import numpy as np
import pytest
from _scenes import render_once, scene

from cvcts_eval.transforms import pixel_rays


def render_buffers(ctx, sc):
    return render_once(sc, ctx)[0]


@pytest.mark.parametrize("offset", [0.0, 1000.0])
def test_positions_match_ray_plane_intersections_at_pixel_centres(ctx, offset):
    cam = {"position": [3.0 + offset, 6.0, 9.0 + offset], "target": [offset, 0.0, offset],
           "fov_y_deg": 60.0}
    sc = scene(camera=cam, render={"width": 96, "height": 64},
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
    # ... and the float32 world positions of position.npy add their own rounding (6e-6 at 1000)
    err = np.linalg.norm(got[inside] - truth[inside], axis=-1)
    assert np.max(err / dist) < 2e-5, np.max(err / dist)
    # one pixel's footprint at that distance is ~ dist * 2 tan(30 deg) / 64 = 0.018 * dist
    np.testing.assert_allclose(out["normal"][inside], np.broadcast_to([0, 1, 0], got[inside].shape),
                               atol=1e-6)


@pytest.mark.parametrize("reconstruct", [True, False])
def test_reconstructed_positions_beat_interpolation_on_a_huge_plane(ctx, reconstruct):
    """Positions are rebuilt from the pixel ray and the triangle's plane; the twin interpolates
    them across the two triangles of a 2000-unit plane and misses the same bound (by 10x on
    llvmpipe; NVIDIA's interpolation was 1.6e-4 of the distance on a 40-unit plane)."""
    from cvcts_eval.gl.gbuffer import GBufferPass, GBufferSettings
    from cvcts_eval.gl.geometry import SceneBuffers

    sc = scene(camera={"position": [3.0, 6.0, 9.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 60.0,
                       "far": 5000.0},
               render={"width": 96, "height": 64},
               objects=[{"primitive": "plane", "size": [2000.0, 2000.0]}])
    buffers = SceneBuffers(ctx, sc)
    gbuffer = GBufferPass(ctx, buffers, GBufferSettings(96, 64, reconstruct))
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


def test_row_zero_is_the_top_of_the_image(ctx):
    # camera looking at the horizon: the sky (no geometry) is at the top rows
    sc = scene(camera={"position": [0.0, 2.0, 10.0], "target": [0.0, 2.0, 0.0]},
               objects=[{"primitive": "plane", "size": [400.0, 400.0]}])
    out = render_buffers(ctx, sc)
    assert np.isnan(out["position"][0]).all()
    assert not np.isnan(out["position"][-1]).any()
    assert np.isnan(out["shadow"][0]).all() and (out["cascade_index"][0] == -1).all()
