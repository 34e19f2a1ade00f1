"""Numerical stability: the whole pipeline far from the origin, and its twin without the float64
origin subtraction."""

from __future__ import annotations

import numpy as np
import pytest

from cvcts_eval.compare import compare_scene
from cvcts_eval.reference.shadow_rays import hard_shadows
from cvcts_eval.scene import load_scene

from _renderers import CsmRenderer, CvctsRenderer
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


# --- the reference and the scores far from the origin (issue 10's far-origin stress)

BOX = ROOT / "scenes" / "box_plane.toml"
BOX_SMALL = ["render.width=96", "render.height=96", "timing.frames=1", "timing.warmup=0",
             "timing.repeats=1", "cvcts.cascade_resolution=128", "csm.resolution=1024"]


def _box_moved(x: float, z: float) -> list[str]:
    """box_plane and its camera moved by (x, 0, z)."""
    return [f"camera.position=[{x!r},9.0,{z + 7.0!r}]", f"camera.target=[{x - 1.0!r},0.0,{z!r}]",
            f"objects.0.translate=[{x!r},0.0,{z!r}]", f"objects.1.translate=[{x!r},2.25,{z!r}]"]


def _compare(sets):
    return compare_scene(load_scene(BOX, BOX_SMALL + sets), soft_rays=0, voxel_truth=False)


@pytest.mark.parametrize("shift", [1e5, 1e6, 1e7])
def test_the_scores_far_from_the_origin_are_those_at_the_origin(ctx, shift):
    """The scene and its camera moved by (shift, 0, -2 shift): the reference's shadows and every
    method's scores are those at the origin (before, the reference traced from float32 world
    positions drifted: CSM's IoU 0.990 at the origin, 0.976 at 1e5, 0.78 at 1e6, 0 at 1e7)."""
    near, far = _compare(_box_moved(0.0, 0.0)), _compare(_box_moved(shift, -2 * shift))
    assert near.reference.hard.sum() > 100
    assert np.count_nonzero(near.reference.hard != far.reference.hard) <= 2
    for method in ("cvcts", "csm"):
        for key in ("iou", "mismatch", "false_lit", "false_shadow"):
            assert abs(near.metrics[method][key] - far.metrics[method][key]) <= 5e-4, (method, key)


def test_twin_a_reference_from_float32_world_positions_drifts(ctx):
    """The twin: the same G-buffer at 1e7, its positions rounded to float32 world coordinates
    (steps of one unit there) before the shadow rays are traced, changes a quarter of the
    shadow or more (measured: 123 of its 271 pixels)."""
    far = _compare(_box_moved(1e7, -2e7))
    g = far.gbuffer
    exact = hard_shadows(far.scene, g["position"], g["normal"])
    rounded = hard_shadows(far.scene, g["position"].astype(np.float32), g["normal"])
    np.testing.assert_array_equal(exact, far.reference.hard)
    assert exact.sum() > 100 and np.count_nonzero(exact != rounded) > 0.25 * exact.sum()   # 45%
