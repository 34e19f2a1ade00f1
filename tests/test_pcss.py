"""CSM's percentage-closer soft shadows (``[csm] filter = "pcss"``, issue 26): a penumbra sized by
the light's ``angular_diameter_deg`` and the blockers' distance, scored against the one soft
reference (Embree's rays over the light's disc)."""

from __future__ import annotations

import numpy as np
import pytest
from _scenes import scene

from cvcts_eval.compare import compare_scene

pytestmark = pytest.mark.gl


def posts(filter_name: str, sun_deg: float = 6.0):
    """Two posts 3 units tall and a plate 2 units up on a plane, the sun 45 degrees high."""
    return scene(
        camera={"position": [0.0, 7.0, 6.0], "target": [0.0, 0.0, 0.5], "fov_y_deg": 50.0},
        light={"type": "directional", "direction": [0.0, 1.0, -1.0],
               "angular_diameter_deg": sun_deg},
        render={"width": 128, "height": 128},
        objects=[{"primitive": "plane", "size": [30.0, 30.0]},
                 {"primitive": "box", "extents": [0.2, 3.0, 0.2], "translate": [-1.5, 1.5, 0.0]},
                 {"primitive": "box", "extents": [0.2, 3.0, 0.2], "translate": [1.5, 1.5, 0.0]},
                 {"primitive": "box", "extents": [1.0, 0.1, 1.0], "translate": [0.0, 2.0, -1.0]}],
        csm={"filter": filter_name, "resolution": 1024, "max_distance": 30.0})


def scores(sc):
    """(CSM's metrics, its shadow buffer, the G-buffer's float64 positions)."""
    c = compare_scene(sc, soft_rays=16, methods=["csm"])
    return (c.metrics["csm"], c.runs["csm"].buffers["shadow"],
            c.gbuffer["position"].astype(np.float64))


def test_pcss_matches_the_soft_reference_better_than_pcf(ctx):
    """Under a 6 degree sun the penumbrae are several texels wide: PCSS's soft error, overall
    and inside the penumbra band, is well under PCF 3x3's, which stays hard (the twin)."""
    pcss, _, _ = scores(posts("pcss"))
    pcf, _, _ = scores(posts("pcf3"))
    assert pcss["penumbra_pixels"] > 300
    assert pcss["mae_soft"] < 0.7 * pcf["mae_soft"]
    assert pcss["mae_soft_penumbra"] < 0.7 * pcf["mae_soft_penumbra"]
    # and the hard shadows stay: PCSS's thresholded shadow is still the reference's
    assert pcss["iou"] > 0.85


def test_pcss_hardens_at_contact_and_follows_the_light(ctx):
    """The penumbra is narrow where a post meets the ground and wide where its tip's shadow
    falls (contact hardening); with a light of no size PCSS is a hard shadow (the twin)."""
    _, shadow, pos = scores(posts("pcss"))
    ground = np.abs(pos[..., 1]) < 1e-3
    soft = ground & (shadow > 0.05) & (shadow < 0.95)
    # a post at x = +-1.5 casts toward +z: its base near z = 0, its tip near z = 3
    near_post = np.abs(np.abs(pos[..., 0]) - 1.5) < 0.6
    base = soft & near_post & (pos[..., 2] > 0.1) & (pos[..., 2] < 0.8)
    tip = soft & near_post & (pos[..., 2] > 2.0) & (pos[..., 2] < 2.7)
    assert tip.sum() > 2 * max(base.sum(), 1)
    _, point, _ = scores(posts("pcss", sun_deg=0.0))
    partial = ground & (point > 0.05) & (point < 0.95)
    assert partial.sum() < 0.25 * soft.sum()
