"""Cone-traced shadows (thesis 3.3, 3.4): shadow extent, cascade selection, both shader versions."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from _scenes import render_once, scene

from cvcts_eval.gl.context import get_context
from cvcts_eval.scene import Scene


HALF = 1.0          # the box is 2 x 0.5 x 2, its bottom 2 units above the plane
GAP = 2.0
APERTURE_DEG = 3.0


def render(ctx, sc):
    out, renderer = render_once(sc, ctx)
    return out, renderer.cascades


def floating_box(light=(0.0, 1.0, 0.0), **cvcts):
    return scene(
        camera={"position": [0.0, 9.0, 4.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 45.0},
        light={"type": "directional", "direction": list(light)},
        render={"width": 160, "height": 160},
        objects=[{"primitive": "plane", "size": [30.0, 30.0]},
                 {"primitive": "box", "extents": [2 * HALF, 0.5, 2 * HALF],
                  "translate": [0.0, GAP + 0.25, 0.0]}],
        cvcts={"cascade_count": 2, "cascade_size": 16.0, "cascade_resolution": 128,
               "cone_aperture_deg": APERTURE_DEG, "voxelization": "conservative", **cvcts})


def footprint_errors(out, cascades, x_range=(-HALF, HALF), z_range=(-HALF, HALF), reach=GAP):
    """Shadowed ground pixels outside, and lit ground pixels inside, the expected footprint.

    The tolerance is the voxel size at the footprint plus the penumbra the cone's aperture
    implies at ``reach``, the distance from the ground to the occluder along the ray.
    """
    pos, shadow = out["position"].astype(np.float64), out["shadow"]
    ground = np.abs(pos[..., 1]) < 1e-3
    voxel = max(c.voxel_size for c in cascades if c.contains(np.zeros(3)))  # at the footprint
    tol = voxel + reach * math.tan(math.radians(APERTURE_DEG) / 2.0)
    x, z = pos[..., 0], pos[..., 2]
    # signed distance outside the rectangle (Chebyshev): > 0 outside, < 0 inside
    d = np.maximum(np.maximum(x_range[0] - x, x - x_range[1]),
                   np.maximum(z_range[0] - z, z - z_range[1]))
    shadowed = shadow > 0.5
    wrong_dark = ground & shadowed & (d > tol)
    wrong_lit = ground & ~shadowed & (d < -tol)
    return int(wrong_dark.sum()), int(wrong_lit.sum()), int((ground & (d < -tol)).sum())


@pytest.mark.parametrize("shader", ["compute", "fragment"])
def test_box_shadow_matches_its_footprint(ctx, shader):
    out, cascades = render(ctx, floating_box(cone_trace_shader=shader))
    dark, lit, inside = footprint_errors(out, cascades)
    assert inside > 200, "the footprint must cover many pixels for the test to mean anything"
    assert (dark, lit) == (0, 0)


@pytest.mark.parametrize("voxel_format", ["r1", "bricks"])
def test_box_shadow_matches_its_footprint_with_one_bit_voxels(ctx, voxel_format):
    out, cascades = render(ctx, floating_box(voxel_format=voxel_format))
    dark, lit, inside = footprint_errors(out, cascades)
    assert inside > 200 and (dark, lit) == (0, 0)


def test_footprint_check_fails_for_a_tilted_light():
    """The discriminating twin: with the sun 30 degrees off vertical the shadow moves by more
    than a unit, and the same footprint check must report it."""
    ctx = get_context()
    tilt = math.radians(30.0)
    out, cascades = render(ctx, floating_box(light=(math.sin(tilt), math.cos(tilt), 0.0)))
    dark, lit, _ = footprint_errors(out, cascades)
    assert dark > 50 and lit > 50
    # ... and the shadow is where the geometry says: the union of the box's bottom face (height
    # GAP) and top face (GAP + 0.5) projected along the light onto the ground, moved by the
    # normal offset of the ray origins (2 voxels of the ground's cascade, raised vertically,
    # shift where an oblique ray meets the box by bias * tan(tilt))
    shift_bottom, shift_top = GAP * math.tan(tilt), (GAP + 0.5) * math.tan(tilt)
    ground_cascade = next(c for c in cascades if c.contains(np.zeros(3)))
    bias_shift = 2.0 * ground_cascade.voxel_size * math.tan(tilt)
    dark, lit, inside = footprint_errors(
        out, cascades, x_range=(-HALF - shift_top + bias_shift, HALF - shift_bottom + bias_shift),
        reach=(GAP + 0.5) / math.cos(tilt))
    assert inside > 200 and (dark, lit) == (0, 0)


@pytest.mark.parametrize("voxel_format,tracer,surface", [
    ("r8", "cone", "none"), ("r1", "cone", "none"), ("bricks", "cone", "none"),
    ("bricks", "dda", "none"), ("bricks", "dda", "planes")])
def test_compute_and_fragment_versions_agree(ctx, voxel_format, tracer, surface):
    a, _ = render(ctx, floating_box(cone_trace_shader="compute", voxel_format=voxel_format,
                                    tracer=tracer, surface=surface))
    b, _ = render(ctx, floating_box(cone_trace_shader="fragment", voxel_format=voxel_format,
                                    tracer=tracer, surface=surface))
    geometry = ~np.isnan(a["shadow"])
    np.testing.assert_array_equal(geometry, ~np.isnan(b["shadow"]))
    np.testing.assert_allclose(a["shadow"][geometry], b["shadow"][geometry], atol=1e-5)
    np.testing.assert_array_equal(a["cascade_index"], b["cascade_index"])
    np.testing.assert_allclose(a["samples"], b["samples"])


def far_thin_plate(cone_lod, voxel_format="r8"):
    """A plate one voxel thick, 6 units over the ground, under a vertical sun; a 12 degree cone
    is 1.26 wide there, so its step (0.63) strides over five of the plate's voxels (0.125)."""
    return scene(
        camera={"position": [0.0, 9.0, 4.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 45.0},
        light={"type": "directional", "direction": [0.0, 1.0, 0.0]},
        render={"width": 128, "height": 128},
        objects=[{"primitive": "plane", "size": [30.0, 30.0]},
                 {"primitive": "box", "extents": [3.0, 0.02, 3.0], "translate": [0.0, 6.0, 0.0]}],
        cvcts={"cascade_count": 3, "cascade_size": 8.0, "cascade_resolution": 64,
               "cone_aperture_deg": 12.0, "cone_lod": cone_lod, "voxel_format": voxel_format})


def plate_shadow(out):
    """(lit pixels under the plate's middle, their count, shadowed pixels well outside it)."""
    pos, shadow = out["position"].astype(np.float64), out["shadow"]
    ground = np.abs(pos[..., 1]) < 1e-3
    x, z = np.abs(pos[..., 0]), np.abs(pos[..., 2])
    inside = ground & (x < 1.0) & (z < 1.0)
    outside = ground & ((x > 2.5) | (z > 2.5))
    return int((shadow[inside] < 0.5).sum()), int(inside.sum()), int((shadow[outside] > 0.5).sum())


@pytest.mark.parametrize("voxel_format", ["r8", "bricks"])
def test_footprint_lod_keeps_a_far_thin_occluder(ctx, voxel_format):
    out, _ = render(ctx, far_thin_plate("footprint", voxel_format))
    lit, inside, dark_outside = plate_shadow(out)
    assert inside > 500 and lit == 0 and dark_outside == 0


def test_position_lod_strides_over_a_far_thin_occluder(ctx):
    """The twin: reading the finest cascade containing each sample, the wide cone's steps miss
    the plate's voxels under a third of its shadow or more."""
    out, _ = render(ctx, far_thin_plate("position"))
    lit, inside, _ = plate_shadow(out)
    assert inside > 500 and lit > 0.3 * inside


def test_cascade_index_is_i_only_outside_cascade_i_minus_1(ctx):
    sc = scene(camera={"position": [0.0, 3.0, 0.0], "target": [20.0, 0.0, 20.0],
                       "fov_y_deg": 90.0},
               render={"width": 128, "height": 128},
               objects=[{"primitive": "plane", "size": [120.0, 120.0]}],
               cvcts={"cascade_count": 3, "cascade_size": 8.0, "cascade_resolution": 32,
                      "start_bias_voxels": 2.0})
    out, cascades = render(ctx, sc)
    index = out["cascade_index"].astype(int)
    pos = out["position"].astype(np.float64)
    normal = out["normal"].astype(np.float64)
    seen = set(np.unique(index[index >= 0]).tolist())
    assert seen == {0, 1, 2}
    for i in seen:
        pixels = index == i
        # the first sample is the surface point raised by the bias of the cascade it falls in
        first = pos[pixels] + normal[pixels] * 2.0 * cascades[i].voxel_size
        assert cascades[i].contains(first).all()
        if i > 0:
            assert not cascades[i - 1].contains(first).any()
    # pixels beyond the last cascade have no sample at all
    far = ~np.isnan(pos[..., 0]) & (index == -1)
    if far.any():
        assert not cascades[-1].contains(pos[far]).any()


def test_point_light_shadow_and_lit_ground(ctx):
    sc = scene(camera={"position": [0.0, 9.0, 4.0], "target": [0.0, 0.0, 0.0]},
               light={"type": "point", "position": [0.0, 6.0, 0.0]},
               render={"width": 96, "height": 96},
               objects=[{"primitive": "plane", "size": [30.0, 30.0]},
                        {"primitive": "box", "extents": [1.0, 0.5, 1.0], "translate": [0.0, 3.0, 0.0]}],
               cvcts={"cascade_count": 2, "cascade_size": 16.0, "cascade_resolution": 64})
    out, _ = render(ctx, sc)
    pos, shadow = out["position"].astype(np.float64), out["shadow"]
    ground = np.abs(pos[..., 1]) < 1e-3
    r = np.maximum(np.abs(pos[..., 0]), np.abs(pos[..., 2]))
    # a point light 3 units above a box of half-width 0.5 at height 2.75..3.25: the shadow on
    # the ground spans about 0.5 * 6 / 2.75 = 1.09 units (half-width)
    assert np.all(shadow[ground & (r < 0.8)] > 0.5)
    assert np.all(shadow[ground & (r > 1.5)] < 0.5)


# --- the start rule: the normal offset (the thesis's) against the offset along the light

def lone_plane(elevation_deg, render_preset="optimized", **cvcts):
    """An unoccluded plane under a sun ``elevation_deg`` above the horizon."""
    e = math.radians(elevation_deg)
    return scene(camera={"position": [0.0, 6.0, 9.0], "target": [0.0, 0.0, 0.0]},
                 light={"type": "directional", "direction": [math.cos(e), math.sin(e), 0.0]},
                 render={"width": 96, "height": 96, "preset": render_preset},
                 objects=[{"primitive": "plane", "size": [60.0, 60.0]}],
                 cvcts={"cascade_count": 2, "cascade_size": 16.0, "cascade_resolution": 64,
                        **cvcts})


@pytest.mark.parametrize("voxelization", ["raster", "msaa", "conservative", "compute"])
@pytest.mark.parametrize("elevation", [5.0, 20.0, 60.0])
def test_the_default_start_rule_leaves_an_unoccluded_plane_lit(ctx, elevation, voxelization):
    """The acne case: at the defaults' start rule (no bias given here), every voxelization."""
    out, _ = render(ctx, lone_plane(elevation, voxelization=voxelization))
    shadow, traced = out["shadow"], out["cascade_index"] >= 0   # pixels with voxels to read
    assert traced.sum() > 5000
    assert np.count_nonzero(shadow[traced] > 0.5) == 0   # no acne: every pixel is lit


@pytest.mark.parametrize("elevation", [5.0, 20.0, 60.0])
def test_the_light_offset_alone_and_the_thesis_rule_leave_it_lit(ctx, elevation):
    for sc in (lone_plane(elevation, start_bias_voxels=0.0, light_bias_voxels=2.0,
                          light_bias_max_voxels=64.0),
               lone_plane(elevation, render_preset="thesis")):
        out, _ = render(ctx, sc)
        shadow, traced = out["shadow"], out["cascade_index"] >= 0
        assert traced.sum() > 5000
        assert np.count_nonzero(shadow[traced] > 0.5) == 0


@pytest.mark.parametrize("voxel_format,tracer", [("r1", "cone"), ("bricks", "cone"),
                                                 ("r8", "dda"), ("bricks", "dda")])
def test_the_compact_formats_leave_an_unoccluded_plane_lit(ctx, voxel_format, tracer):
    """The acne case at 5 degrees for the formats whose filter is the tracer's own, and for the
    exact traversal (every cell unfiltered)."""
    out, _ = render(ctx, lone_plane(5.0, voxel_format=voxel_format, tracer=tracer))
    shadow, traced = out["shadow"], out["cascade_index"] >= 0
    assert traced.sum() > 5000
    assert np.count_nonzero(shadow[traced] > 0.5) == 0


@pytest.mark.parametrize("tracer", ["cone", "dda"])
@pytest.mark.parametrize("elevation", [5.0, 20.0, 60.0])
def test_the_defaults_own_cascades_leave_an_unoccluded_plane_lit(ctx, elevation, tracer):
    """The acne case at the defaults' cascades themselves (3 of side 32 at 2048^3, bricks)."""
    out, _ = render(ctx, lone_plane(elevation, cascade_count=3, cascade_size=32.0,
                                    cascade_resolution=2048, tracer=tracer))
    shadow, traced = out["shadow"], out["cascade_index"] >= 0
    assert traced.sum() > 5000
    assert np.count_nonzero(shadow[traced] > 0.5) == 0


def test_unfiltered_near_samples_keep_a_low_sun_plane_lit(ctx):
    """The twin of the acne test at 5 degrees: with every sample filtered, the capped light
    offset leaves the first samples within the trilinear reach of the plane's own voxels."""
    out, _ = render(ctx, lone_plane(5.0, nearest_voxels=0.0, nearest_height_voxels=0.0))
    shadow, traced = out["shadow"], out["cascade_index"] >= 0
    assert np.count_nonzero(shadow[traced] > 0.5) > 0.9 * traced.sum()


@pytest.mark.parametrize("cascades", ["small", "defaults"])
@pytest.mark.parametrize("elevation", [2.0, 1.0])
def test_a_grazing_sun_leaves_an_unoccluded_plane_lit(ctx, elevation, cascades):
    """Issue 26: under a sun 2 and 1 degrees high a ray stays within 1.5 voxels of its plane for
    tens of voxels, past nearest_voxels; samples that low read their voxel unfiltered
    (nearest_height_voxels), so the plane stays lit. The twin: with that rule off, the filter
    gathers the plane's own voxels and shadows nearly all of it (the acne reports/stress/ had
    at the defaults)."""
    sizes = {} if cascades == "small" else {"cascade_count": 3, "cascade_size": 32.0,
                                            "cascade_resolution": 2048}
    out, _ = render(ctx, lone_plane(elevation, **sizes))
    shadow, traced = out["shadow"], out["cascade_index"] >= 0
    assert traced.sum() > 5000
    assert np.count_nonzero(shadow[traced] > 0.5) == 0
    off, _ = render(ctx, lone_plane(elevation, nearest_height_voxels=0.0, **sizes))
    assert np.count_nonzero(off["shadow"][traced] > 0.5) > 0.9 * traced.sum()


def test_plane_shadows_itself_without_either_offset(ctx):
    """The twin: with neither offset, the receiver's own voxels occlude it."""
    out, _ = render(ctx, lone_plane(20.0, start_bias_voxels=0.0, light_bias_voxels=0.0))
    shadow, traced = out["shadow"], out["cascade_index"] >= 0
    assert traced.sum() > 5000
    assert np.count_nonzero(shadow[traced] > 0.5) > 0.9 * traced.sum()


def test_light_offset_does_not_move_the_shadow(ctx):
    """The normal offset lifts every ray by its height and moves an oblique shadow by height x
    tan(tilt); the light offset clears the receiver's voxels by the same height and leaves the
    shadow at the footprint the geometry gives. The check at that footprint passes for the one
    and fails for the other."""
    tilt = math.radians(30.0)
    light = (math.sin(tilt), math.cos(tilt), 0.0)
    shift_bottom, shift_top = GAP * math.tan(tilt), (GAP + 0.5) * math.tan(tilt)
    geometric = dict(x_range=(-HALF - shift_top, HALF - shift_bottom),
                     reach=(GAP + 0.5) / math.cos(tilt))
    along, cascades = render(ctx, floating_box(light=light, start_bias_voxels=0.0,
                                               light_bias_voxels=4.0))
    dark, lit, inside = footprint_errors(along, cascades, **geometric)
    assert inside > 200 and (dark, lit) == (0, 0)
    lifted, cascades = render(ctx, floating_box(light=light, start_bias_voxels=4.0))
    dark, lit, _ = footprint_errors(lifted, cascades, **geometric)
    assert dark + lit > 50


def test_capped_light_offset_keeps_contact_shadows(ctx):
    """Under a low sun the light offset light_bias / N.L is long (1 / sin 10 deg = 5.8 voxels)
    and steps over a thin wall beside the receiver: the ground just behind the wall leaks light.
    light_bias_max_voxels = 2 caps the skip and keeps the contact shadow; the twin, uncapped,
    leaks there."""
    from cvcts_eval.compare import compare_scene

    e = math.radians(10.0)

    def leaks(cap):
        sc = scene(camera={"position": [-2.5, 4.0, 0.0], "target": [-0.6, 0.0, 0.0],
                           "fov_y_deg": 50.0},
                   light={"type": "directional", "direction": [math.cos(e), math.sin(e), 0.0]},
                   render={"width": 128, "height": 128},
                   objects=[{"primitive": "plane", "size": [40.0, 40.0]},
                            {"primitive": "box", "extents": [0.1, 3.0, 6.0],
                             "translate": [0.0, 1.5, 0.0]}],
                   cvcts={"cascade_count": 1, "cascade_size": 8.0, "cascade_resolution": 64,
                          "voxelization": "raster", "start_bias_voxels": 1.0,
                          "light_bias_voxels": 1.0, "light_bias_max_voxels": cap})
        c = compare_scene(sc, soft_rays=0, methods=["cvcts"], voxel_truth=False)
        pos = c.runs["cvcts"].buffers["position"].astype(np.float64)
        shadow = c.runs["cvcts"].buffers["shadow"]
        # the ground 0.3 to 0.7 units behind the wall: in the wall's shadow (Embree says so)
        band = (np.abs(pos[..., 1]) < 1e-3) & (pos[..., 0] > -0.7) & (pos[..., 0] < -0.3)
        truth = c.reference.hard > 0
        assert band.sum() > 300 and truth[band].all()
        return int(np.count_nonzero(band & ~(shadow > 0.5))), int(band.sum())

    capped, n = leaks(2.0)
    assert capped <= 0.02 * n
    uncapped, n = leaks(64.0)
    assert uncapped > 0.5 * n


def _floor_on_the_box_face(ctx, drop):
    """The ground ``drop`` below the finest box's bottom face (camera 4 up, box 8 a side, so the
    face is y = 0), a wall on it; its shadow's pixels and how many CVCTS drew lit."""
    sc = scene(camera={"position": [-2.5, 4.0, 0.0], "target": [-0.6, -drop, 0.0],
                       "fov_y_deg": 50.0},
               light={"type": "directional", "direction": [0.6, 0.8, 0.0]},
               render={"width": 96, "height": 96},
               objects=[{"primitive": "plane", "size": [40.0, 40.0],
                         "translate": [0.0, -drop, 0.0]},
                        {"primitive": "box", "extents": [0.5, 1.0, 6.0],
                         "translate": [0.0, 0.5 - drop, 0.0]}],
               cvcts={"cascade_count": 1, "cascade_size": 8.0, "cascade_resolution": 64})
    out, cascades = render(ctx, sc)
    assert cascades[0].center[1] - cascades[0].size / 2 == 0.0
    pos, shadow = out["position"].astype(np.float64), out["shadow"]
    behind = (np.abs(pos[..., 1] + drop) < 1e-3) & (pos[..., 0] < -0.4) & (pos[..., 0] > -0.6)
    return int(behind.sum()), int(np.count_nonzero(behind & (shadow < 0.5)))


def test_a_floor_on_the_finest_boxs_face_is_traced(ctx):
    """A receiver rounding puts just outside its box still traces from it: the floor lies 1/64
    voxel under the finest box's bottom face (NVIDIA's rounding put one exactly on it one ulp
    under), and the wall's shadow on it is drawn."""
    n, lit = _floor_on_the_box_face(ctx, 0.125 / 64)
    assert n > 100 and lit == 0


def test_without_the_receiver_slack_the_floor_finds_no_cascade(ctx, monkeypatch):
    """The twin: with no slack the same floor is outside every cascade, and drawn lit."""
    import cvcts_eval.methods.cvcts.passes.cone_trace as cone_trace

    monkeypatch.setattr(cone_trace, "RECEIVER_SLACK_VOXELS", 0.0)
    n, lit = _floor_on_the_box_face(ctx, 0.125 / 64)
    assert n > 100 and lit == n


def _penumbra_pixels(out):
    """Ground pixels partly shadowed (0.05 < shadow < 0.95)."""
    pos, shadow = out["position"].astype(np.float64), out["shadow"]
    ground = np.abs(pos[..., 1]) < 1e-3
    return int((ground & (shadow > 0.05) & (shadow < 0.95)).sum())


def test_a_cone_from_the_light_is_the_lights_size(ctx):
    """cone_aperture_deg = "light" (the default) traces the directional light's disc: the same
    buffers as that many degrees given (issue 26); the twin, a light twice as wide, traces
    another cone."""
    def box(size, aperture):
        sc = floating_box(cone_aperture_deg=aperture)
        return Scene(replace(sc.config, light=replace(sc.config.light, angular_diameter_deg=size)),
                     sc.objects)
    light, _ = render(ctx, box(6.0, "light"))
    given, _ = render(ctx, box(6.0, 6.0))
    np.testing.assert_array_equal(light["shadow"], given["shadow"])
    wider, _ = render(ctx, box(12.0, "light"))
    geometry = ~np.isnan(light["shadow"])
    assert (np.abs(wider["shadow"] - light["shadow"])[geometry] > 0.05).sum() > 100


def test_a_spherical_point_light_sets_each_cone(ctx):
    """With "light" and a point light of radius r, each cone is the sphere seen from its pixel:
    a penumbra as wide as the reference's (asin(r / d) at d ~ 20: about 11 degrees for r = 2),
    where a point (r = 0) gives a hard edge, and as the same number of degrees given does."""
    def lit_by(radius, aperture="light"):
        return scene(
            camera={"position": [0.0, 9.0, 4.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 45.0},
            light={"type": "point", "position": [0.0, 22.25, 0.0], "radius": radius},
            render={"width": 160, "height": 160},
            objects=[{"primitive": "plane", "size": [30.0, 30.0]},
                     {"primitive": "box", "extents": [2 * HALF, 0.5, 2 * HALF],
                      "translate": [0.0, GAP + 0.25, 0.0]}],
            cvcts={"cascade_count": 2, "cascade_size": 16.0, "cascade_resolution": 128,
                   "cone_aperture_deg": aperture, "voxelization": "conservative"})
    sphere, _ = render(ctx, lit_by(2.0))
    point, _ = render(ctx, lit_by(0.0))
    degrees = 2 * math.degrees(math.asin(2.0 / 20.0))
    given, _ = render(ctx, lit_by(0.0, degrees))
    wide, narrow, fixed = (_penumbra_pixels(o) for o in (sphere, point, given))
    assert wide > 3 * max(narrow, 1)
    assert abs(wide - fixed) <= 0.2 * fixed


def test_opacity_accumulation_makes_a_full_umbra(ctx):
    """accumulation = "opacity": a sample's filtered occupancy is the opacity of one voxel of
    path, so a footprint full of voxels occludes fully and the box's umbra is 1 (the soft
    reference's value there). The twin: Villegas's gain 0.5 leaves much of the same umbra short
    of 1 (0.5 a hit), which is most of its soft error on the shipped scenes (issue 26)."""
    def umbra(accumulation):
        out, cascades = render(ctx, floating_box(accumulation=accumulation))
        pos, shadow = out["position"].astype(np.float64), out["shadow"]
        ground = np.abs(pos[..., 1]) < 1e-3
        inner = ground & (np.abs(pos[..., 0]) < HALF - 0.3) & (np.abs(pos[..., 2]) < HALF - 0.3)
        assert inner.sum() > 100
        return shadow[inner]
    opaque, gained = umbra("opacity"), umbra("gain")
    assert np.all(opaque > 0.999)
    assert np.mean(gained < 0.999) > 0.5
