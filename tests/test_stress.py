"""Numerical stability: the whole pipeline far from the origin, and its twin without the float64
origin subtraction."""

from __future__ import annotations

import numpy as np
import pytest

from cvcts_eval.gl.csm import CsmRenderer
from cvcts_eval.gl.pipeline import CvctsRenderer
from cvcts_eval.scene import load_scene

from _scenes import ROOT, render_once

SMALL = ["render.width=128", "render.height=128", "cvcts.cascade_resolution=128",
         "csm.resolution=1024"]
NEAR = ROOT / "scenes" / "dragon_plane.toml"
FAR = ROOT / "scenes" / "stress" / "dragon_far_from_origin.toml"
SHIFT = np.array([1e5, 0.0, -1e5])


def buffers(renderer_class, path, origin_zero=False):
    sc = load_scene(path, SMALL)
    return render_once(sc, None, renderer_class, origin=np.zeros(3) if origin_zero else None)[0]


def test_the_stress_scene_is_the_default_scene_moved():
    near, far = load_scene(NEAR, SMALL), load_scene(FAR, SMALL)
    np.testing.assert_allclose(far.vertices - SHIFT, near.vertices, atol=1e-9)
    np.testing.assert_array_equal(far.render_origin - SHIFT, near.render_origin)


@pytest.mark.parametrize("renderer_class", [CvctsRenderer, CsmRenderer], ids=["cvcts", "csm"])
def test_shadows_far_from_the_origin_match_those_at_the_origin(ctx, renderer_class):
    near, far = buffers(renderer_class, NEAR), buffers(renderer_class, FAR)
    np.testing.assert_array_equal(np.isnan(near["shadow"]), np.isnan(far["shadow"]))
    differ = np.nansum(np.abs(near["shadow"] - far["shadow"]) > 1e-4)
    assert differ <= 0.0005 * near["shadow"].size, differ
    # the same G-buffer to the last bits (vertices + 1e5 round in float64 at 1.5e-11)
    np.testing.assert_allclose(near["position_local"], far["position_local"], rtol=0, atol=1e-5)


@pytest.mark.parametrize("renderer_class", [CvctsRenderer, CsmRenderer], ids=["cvcts", "csm"])
def test_twin_float32_world_coordinates_change_the_shadows(ctx, renderer_class):
    near = buffers(renderer_class, NEAR)
    raw = buffers(renderer_class, FAR, origin_zero=True)
    geometry = ~np.isnan(near["shadow"]) & ~np.isnan(raw["shadow"])
    differ = np.sum(np.abs(near["shadow"][geometry] - raw["shadow"][geometry]) > 1e-4)
    assert differ > 0.002 * near["shadow"].size, differ
