"""Work skips: each is on by default, and each leaves what the metrics and the images see
bit-identical to the same frame with the skip off (issue 8). Each test's twin shows that the
skip does skip something in that scene: without that, identity would prove nothing."""

from __future__ import annotations

import numpy as np
import pytest
from _scenes import render_once, scene

from cvcts_eval.metrics import evaluated_mask

pytestmark = pytest.mark.gl


def spheres_under_a_low_sun(**cvcts):
    """Two spheres on a plane, lit from low behind them: a large part of each sphere faces
    away from the light, and the spheres cast long shadows on the plane."""
    return scene(
        camera={"position": [0.0, 6.0, 9.0], "target": [0.0, 0.5, 0.0], "fov_y_deg": 50.0},
        light={"type": "directional", "direction": [-0.3, 0.45, -0.8]},
        render={"width": 96, "height": 96},
        objects=[{"primitive": "plane", "size": [20.0, 20.0]},
                 {"primitive": "sphere", "radius": 1.0, "translate": [-1.5, 1.0, 0.0]},
                 {"primitive": "sphere", "radius": 0.7, "translate": [1.5, 0.7, 0.5]}],
        cvcts={"cascade_count": 2, "cascade_size": 16.0, "cascade_resolution": 64, **cvcts})


def test_unlit_pixels_take_no_cone_and_change_nothing_the_metrics_or_images_see(ctx):
    on, _ = render_once(spheres_under_a_low_sun(skip_unlit=True), ctx)
    off, _ = render_once(spheres_under_a_low_sun(skip_unlit=False), ctx)
    geometry = np.isfinite(off["shadow"])
    light = np.array([-0.3, 0.45, -0.8]) / np.linalg.norm([-0.3, 0.45, -0.8])
    facing_away = geometry & (np.einsum("hwc,c->hw", off["normal"].astype(np.float64), light) <= 0)
    untraced_on = geometry & (on["samples"][..., 3] == 0)
    untraced_off = geometry & (off["samples"][..., 3] == 0)   # outside every cascade
    # the twin: with the skip off, every pixel facing away from the light took samples
    assert facing_away.sum() > 300
    assert np.all(off["samples"][..., 3][facing_away] > 0)
    # with it on, exactly those took none (besides pixels outside every cascade), and hold
    # occlusion 1
    assert np.array_equal(untraced_on, facing_away | untraced_off)
    assert np.all(on["shadow"][facing_away] == 1.0)
    # everything the images and the metrics see is unchanged, bit for bit
    assert np.array_equal(on["image"], off["image"])
    counted = evaluated_mask(off["shadow"], position=off["position"], normal=off["normal"],
                             to_light=light)
    assert counted.sum() > 1000 and not (counted & facing_away).any()
    assert np.array_equal(on["shadow"][counted], off["shadow"][counted])
    traced = geometry & ~facing_away
    for key in ("shadow", "samples", "ray_distance", "cascade_index"):
        assert np.array_equal(on[key][traced], off[key][traced]), key
