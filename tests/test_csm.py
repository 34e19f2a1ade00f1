"""The cascaded-shadow-map baseline: split scheme, stable cascades, and the GL passes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _renderers import CsmRenderer
from _scenes import render_once, scene
from hypothesis import given
from hypothesis import strategies as st

from cvcts_eval.config import CameraConfig
from cvcts_eval.errors import ConfigError, GLResourceError
from cvcts_eval.gl.frame import FrameRenderer
from cvcts_eval.methods.csm.csm_math import (fit_cascades, frustum_slice_corners, light_basis,
                                             practical_splits)
from cvcts_eval.methods.csm.passes import depth as depth_module


@given(st.floats(0.01, 10), st.floats(1.5, 1e4), st.integers(1, 8), st.floats(0, 1))
def test_practical_splits_are_increasing_and_blend_log_and_uniform(near, ratio, count, lam):
    far = near * ratio
    d = practical_splits(near, far, count, lam)
    assert d[0] == near and d[-1] == far and np.all(np.diff(d) > 0)
    log = practical_splits(near, far, count, 1.0)
    uni = practical_splits(near, far, count, 0.0)
    np.testing.assert_allclose(uni, np.linspace(near, far, count + 1), rtol=1e-12)
    np.testing.assert_allclose(log, near * (far / near) ** (np.arange(count + 1) / count), rtol=1e-9)
    np.testing.assert_allclose(d, lam * log + (1 - lam) * uni, rtol=1e-9)


def camera(pos, target):
    return CameraConfig(tuple(pos), tuple(target), 60.0, 0.1, 500.0, (0.0, 1.0, 0.0))


BOUNDS = np.array([[-50.0, 0.0, -50.0], [50.0, 10.0, 50.0]])
LIGHT = np.array([-1.0, 0.75, 0.2]) / np.linalg.norm([-1.0, 0.75, 0.2])


def fit(cam, stable=True):
    return fit_cascades(cam, 1.0, LIGHT, BOUNDS, count=4, split_lambda=0.75, max_distance=100.0,
                        resolution=1024, stable=stable)


@given(st.tuples(*[st.floats(-20, 20)] * 3), st.floats(0, 2 * math.pi))
def test_stable_cascades_keep_their_size_when_the_camera_turns(pos, yaw):
    target = np.array(pos) + [math.cos(yaw), -0.3, math.sin(yaw)]
    a = fit(camera(pos, np.array(pos) + [1.0, -0.3, 0.0]))
    b = fit(camera(pos, target))
    for ca, cb in zip(a, b):
        assert abs(ca.radius - cb.radius) < 1e-9 and ca.texel_size == cb.texel_size


@given(st.tuples(*[st.floats(-20, 20)] * 3), st.tuples(*[st.floats(-0.3, 0.3)] * 3))
def test_stable_cascade_origins_sit_on_whole_texels(pos, move):
    cam = camera(np.array(pos) + move, np.array(pos) + move + [1.0, -0.3, 0.2])
    basis = light_basis(LIGHT)
    for c in fit(cam):
        ls = basis @ (c.center - BOUNDS.mean(axis=0))   # the grid is anchored at the box centre
        k = ls[:2] / c.texel_size
        np.testing.assert_allclose(k, np.round(k), atol=1e-6)


def test_unstable_cascades_move_by_fractions_of_a_texel():
    """The twin: without stabilization a small camera move shifts the window by sub-texel
    amounts (the shimmering stable cascades prevent)."""
    basis = light_basis(LIGHT)
    a = fit(camera([0.0, 5.0, 0.0], [1.0, 4.7, 0.2]), stable=False)
    b = fit(camera([0.013, 5.0, 0.0], [1.013, 4.7, 0.2]), stable=False)
    frac = [(basis @ (cb.center - ca.center))[:2] / ca.texel_size for ca, cb in zip(a, b)]
    assert any(np.any(np.abs(f - np.round(f)) > 0.01) for f in frac)


def test_slices_lie_inside_their_cascade_window():
    cam = camera([3.0, 6.0, 10.0], [0.0, 1.0, 0.0])
    basis = light_basis(LIGHT)
    for c in fit(cam):
        corners = frustum_slice_corners(cam, 1.0, c.split_near, c.split_far)
        rel = (corners - c.center) @ basis.T
        assert np.all(np.abs(rel[:, :2]) <= c.radius + 1e-9)


# -- GL ------------------------------------------------------------------------------------------

def render_csm(ctx, sc):
    return render_once(sc, ctx, CsmRenderer)


def box_scene(**csm):
    return scene(camera={"position": [0.0, 9.0, 4.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 45.0},
                 light={"type": "directional", "direction": [0.0, 1.0, 0.0]},
                 render={"width": 160, "height": 160},
                 objects=[{"primitive": "plane", "size": [30.0, 30.0]},
                          {"primitive": "box", "extents": [2.0, 0.5, 2.0],
                           "translate": [0.0, 2.25, 0.0]}],
                 csm={"resolution": 1024, "max_distance": 40.0, **csm})


@pytest.mark.parametrize("filt", ["none", "pcf3", "pcf5", "poisson"])
def test_csm_box_shadow_matches_its_footprint(ctx, filt):
    out, r = render_csm(ctx, box_scene(filter=filt))
    pos, shadow = out["position"].astype(np.float64), out["shadow"]
    ground = np.abs(pos[..., 1]) < 1e-3
    d = np.maximum(np.abs(pos[..., 0]), np.abs(pos[..., 2]))
    texel = max(c.texel_size for c in r.cascades)
    tol = 3 * texel   # a 5x5 filter reaches 2 texels, plus one for the texel grid
    assert np.all(shadow[ground & (d < 1.0 - tol)] > 0.5)
    assert np.all(shadow[ground & (d > 1.0 + tol)] < 0.5)
    assert np.sum(ground & (d < 1.0 - tol)) > 200
    # no acne: the lit plane far from the box is fully lit
    assert np.all(shadow[ground & (d > 1.5)] == 0.0)


def test_one_frame_draws_one_g_buffer_shared_by_every_method(ctx):
    sc = box_scene()
    r = FrameRenderer(sc, ("cvcts", "csm"), ctx)
    try:
        frame = r.frame()
        a, b = r.read("cvcts"), r.read("csm")
        figures = {name: r.method_figures(frame, name) for name in ("cvcts", "csm")}
    finally:
        r.release()
    # one G-buffer pass in the frame, and both methods read the very same arrays
    assert [k for k in frame if "deferred" in k] == ["deferred_rendering_ms"]
    assert a["position"] is b["position"] and a["normal"] is b["normal"]
    for name, own in (("cvcts", ("voxelization_ms", "cone_tracing_ms")),
                      ("csm", ("shadow_map_ms", "shading_ms"))):
        f = figures[name]
        assert set(own) <= set(f) and f["deferred_rendering_ms"] == frame["deferred_rendering_ms"]
        parts = [f[k] for k in own]
        if None not in parts and f["deferred_rendering_ms"] is not None:
            assert f["shadow_method_gpu_ms"] == pytest.approx(sum(parts))
            assert f["total_draw_gpu_ms"] == pytest.approx(sum(parts) + f["deferred_rendering_ms"])
    # the same G-buffer as a frame of CVCTS alone
    alone, _ = render_once(sc, ctx)
    np.testing.assert_array_equal(alone["position"], a["position"])
    np.testing.assert_array_equal(alone["normal"], a["normal"])


def test_csm_refuses_point_lights(ctx):
    sc = scene(light={"type": "point", "position": [0.0, 5.0, 0.0]})
    with pytest.raises(ConfigError, match="directional lights only"):
        CsmRenderer(sc, ctx)


def slab_scene(depth_pass, **csm):
    """A large thin slab held over the ground (its two big faces are triangles far over the
    compute depth pass's inline limit, so they go through its tile queue) and a sphere."""
    return scene(
        camera={"position": [0.0, 7.0, 10.0], "target": [0.0, 0.5, 0.0], "fov_y_deg": 55.0},
        light={"type": "directional", "direction": [0.35, 0.85, 0.25]},
        render={"width": 96, "height": 96},
        objects=[{"primitive": "plane", "size": [24.0, 24.0]},
                 {"primitive": "box", "extents": [5.0, 0.3, 3.0], "translate": [-1.0, 2.5, 0.0]},
                 {"primitive": "sphere", "radius": 0.8, "translate": [2.5, 0.8, 1.5]}],
        csm={"cascade_count": 2, "resolution": 1024, "depth_pass": depth_pass, **csm},
        timing={"frames": 1, "warmup": 0, "repeats": 1})


@pytest.mark.gl
def test_compute_depth_pass_gives_the_raster_pass_shadows(ctx):
    raster, _ = render_csm(ctx, slab_scene("raster"))
    compute, r = render_csm(ctx, slab_scene("compute"))
    assert r.method.memory()["texture_format"] == "r32ui" and r.method.depth.capacity > 100
    a, b = raster["shadow"], compute["shadow"]
    counted = np.isfinite(a)
    assert np.array_equal(counted, np.isfinite(b))
    assert (a[counted] > 0.5).sum() > 300   # the slab's and the sphere's shadows
    # depth rounding only (float32 against 24-bit): at most a few filtered values move
    assert ((a > 0.5) != (b > 0.5))[counted].mean() < 0.002
    assert (np.abs(a - b)[counted] > 1e-6).mean() < 0.005
    assert np.array_equal(raster["cascade_index"], compute["cascade_index"])


@pytest.mark.gl
def test_compute_depth_queue_overflow_is_caught_and_would_lose_shadows(ctx, monkeypatch):
    """The twin of the test above: with a queue too small for the slab's tiles the check raises,
    and what the pass drew without them loses the slab's shadow, which the comparison sees."""
    raster, _ = render_csm(ctx, slab_scene("raster"))
    monkeypatch.setattr(depth_module, "depth_tile_capacity", lambda *args: 1)
    renderer = CsmRenderer(slab_scene("compute"), ctx)
    try:
        renderer.frame()
        with pytest.raises(GLResourceError, match="over its capacity of 1"):
            renderer.read_outputs()
        monkeypatch.setattr(renderer.method, "check", lambda: None)
        short = renderer.read_outputs()["shadow"]
    finally:
        renderer.release()
    counted = np.isfinite(raster["shadow"])
    assert ((raster["shadow"] > 0.5) != (short > 0.5))[counted].mean() > 0.02


def _scaled_fit(s, **kw):
    cam = camera([3.0 * s, 6.0 * s, 10.0 * s], [0.0, 1.0 * s, 0.0])
    cam = CameraConfig(cam.position, cam.target, 60.0, 0.1 * s, 500.0 * s, (0.0, 1.0, 0.0))
    return fit_cascades(cam, 1.0, LIGHT, BOUNDS * s, count=4, split_lambda=0.75,
                        max_distance=100.0 * s, resolution=1024, **kw)


@pytest.mark.parametrize("s", [1e-3, 3.7, 1e3])
def test_stable_cascades_scale_with_the_scene(s):
    """Scene, camera and distances scaled by s: every cascade's centre, radius and depth range
    scale by s (the texel grid is anchored at the scene box and the radius rounds to a step of
    the shadowed distance)."""
    for a, b in zip(_scaled_fit(1.0), _scaled_fit(s)):
        np.testing.assert_allclose(b.center, a.center * s, rtol=1e-9, atol=1e-12 * s)
        assert math.isclose(b.radius, a.radius * s, rel_tol=1e-9)
        assert math.isclose(b.depth_min, a.depth_min * s, rel_tol=1e-9)


def test_twin_a_radius_step_in_world_units_ties_the_cascades_to_the_unit():
    """The twin: the radius rounded to a fixed 1/16 world unit (the rule before) does not scale:
    at 1e-3 every cascade is too wide (measured: the finest 9.7 times, the widest 1.4)."""
    one, small = _scaled_fit(1.0, radius_step=1 / 16), _scaled_fit(1e-3, radius_step=1 / 16)
    assert all(b.radius > 1.3 * a.radius * 1e-3 for a, b in zip(one, small))
    assert small[0].radius > 5 * one[0].radius * 1e-3
