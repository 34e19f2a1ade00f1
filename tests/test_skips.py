"""Work skips: each is on by default, and each leaves what the metrics and the images see
bit-identical to the same frame with the skip off (issue 8). Each test's twin shows that the
skip does skip something in that scene: without that, identity would prove nothing."""

from __future__ import annotations

import numpy as np
import pytest
from _renderers import CsmRenderer, CvctsRenderer
from _scenes import render_once, scene

from cvcts_eval.gl.geometry import CHUNK_TRIANGLES
from cvcts_eval.metrics import evaluated_mask

pytestmark = pytest.mark.gl


def spheres_under_a_low_sun(motion="dynamic", csm=None, render=None, **cvcts):
    """Two spheres on a plane, lit from low behind them: a large part of each sphere faces
    away from the light, and the spheres cast long shadows on the plane."""
    return scene(
        camera={"position": [0.0, 6.0, 9.0], "target": [0.0, 0.5, 0.0], "fov_y_deg": 50.0},
        light={"type": "directional", "direction": [-0.3, 0.45, -0.8]},
        render=render or {"width": 96, "height": 96},
        objects=[{"primitive": "plane", "size": [20.0, 20.0]},
                 {"primitive": "sphere", "radius": 1.0, "translate": [-1.5, 1.0, 0.0]},
                 {"primitive": "sphere", "radius": 0.7, "translate": [1.5, 0.7, 0.5]}],
        cvcts={"cascade_count": 2, "cascade_size": 16.0, "cascade_resolution": 64, **cvcts},
        csm={"cascade_count": 2, "resolution": 512, **(csm or {})},
        timing={"frames": 1, "warmup": 0, "repeats": 1, "motion": motion})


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


def renderer_frames(renderer, positions):
    """Render one frame at each camera position (None: the scene's); return, per frame, the
    read-back outputs and the method's record extras."""
    out = []
    for position in positions:
        renderer.frame(camera_position=position)
        out.append((renderer.read_outputs(), renderer.method.record_extras()))
    return out


def cvcts_run(sc, ctx, positions, before_frame=None):
    renderer = CvctsRenderer(sc, ctx)
    try:
        frames = []
        for i, position in enumerate(positions):
            if before_frame is not None:
                before_frame(i, renderer)
            frames += renderer_frames(renderer, [position])
            frames[-1] = frames[-1] + ([renderer.voxels(c) for c in range(2)],)
        return frames
    finally:
        renderer.release()


STILL_THEN_MOVED = [None, None, None, (3.0, 6.0, 9.0), (3.0, 6.0, 9.0)]


def test_cascades_are_reused_while_nothing_moves_and_equal_a_fresh_voxelization(ctx):
    frames = cvcts_run(spheres_under_a_low_sun("static"), ctx, STILL_THEN_MOVED)
    fresh = cvcts_run(spheres_under_a_low_sun("static", reuse=False), ctx, STILL_THEN_MOVED)
    voxelized = [extras["cascades_voxelized_last_frame"] for _, extras, _ in frames]
    # both cascades on the first frame, none while still, those whose box moved, then none
    assert voxelized[0] == 2 and voxelized[1:3] == [0, 0] and voxelized[3] > 0 and voxelized[4] == 0
    assert [e["cascades_voxelized_last_frame"] for _, e, _ in fresh] == [2] * 5
    for (a, _, va), (b, _, vb) in zip(frames, fresh):
        assert all(np.array_equal(x, y) for x, y in zip(va, vb))
        for key in ("shadow", "image", "samples"):
            assert np.array_equal(a[key], b[key], equal_nan=True), key
    # under the thesis's protocol (motion "dynamic") nothing is ever reused
    dynamic = cvcts_run(spheres_under_a_low_sun(), ctx, STILL_THEN_MOVED[:3])
    assert [e["cascades_voxelized_last_frame"] for _, e, _ in dynamic] == [2, 2, 2]


def test_reuse_check_detects_stale_cascades(ctx):
    """The twin of the reuse test: a reuse that wrongly believes the moved cascades up to date
    leaves voxels that differ from a fresh voxelization, and the comparison above sees it."""
    def pretend_up_to_date(i, renderer):
        if i == 3:   # before the moved frame: claim to hold the moved cascades already
            voxelize = renderer.method.voxelize
            cascades = renderer.method.cascades_for(STILL_THEN_MOVED[3])
            plan = voxelize.prepare(cascades, renderer.origin)
            voxelize._holds = [(entry, renderer.buffers.version) for entry in plan]

    broken = cvcts_run(spheres_under_a_low_sun("static"), ctx, STILL_THEN_MOVED,
                       before_frame=pretend_up_to_date)
    fresh = cvcts_run(spheres_under_a_low_sun("static", reuse=False), ctx, STILL_THEN_MOVED)
    assert broken[3][1]["cascades_voxelized_last_frame"] == 0
    assert not all(np.array_equal(x, y) for x, y in zip(broken[3][2], fresh[3][2]))


def csm_run(sc, ctx, frames, between=None):
    """``frames`` frames of the CSM renderer: per frame, its outputs and record extras.
    ``between(i, renderer)`` runs before frame i (to move geometry or spoil a map)."""
    renderer = CsmRenderer(sc, ctx)
    try:
        out = []
        for i in range(frames):
            if between is not None:
                between(i, renderer)
            out += renderer_frames(renderer, [None])
        return out
    finally:
        renderer.release()


def test_shadow_maps_are_reused_while_nothing_moves_and_equal_fresh_ones(ctx):
    def geometry_moves_at_3(i, renderer):
        if i == 3:
            renderer.buffers.version += 1   # what FrameRenderer does under motion "dynamic"

    frames = csm_run(spheres_under_a_low_sun("static"), ctx, 5, geometry_moves_at_3)
    fresh = csm_run(spheres_under_a_low_sun("static", csm={"reuse": False}), ctx, 5)
    drawn = [extras["maps_drawn_last_frame"] for _, extras in frames]
    assert drawn == [2, 0, 0, 2, 0]
    assert frames[-1][1]["map_frames_reused"] == 6
    assert [e["maps_drawn_last_frame"] for _, e in fresh] == [2] * 5
    for (a, _), (b, _) in zip(frames, fresh):
        for key in ("shadow", "image", "cascade_index"):
            assert np.array_equal(a[key], b[key], equal_nan=True), key
    dynamic = csm_run(spheres_under_a_low_sun(), ctx, 3)
    assert [e["maps_drawn_last_frame"] for _, e in dynamic] == [2, 2, 2]


def test_shadow_map_reuse_keeps_what_the_maps_hold(ctx):
    """The twin: a reused map is read as it stands, so a map spoiled between frames (cleared,
    as a reuse that missed a change would leave it) shows in the outputs the test compares;
    with reuse off the same spoiling is drawn over."""
    def spoil_maps_at_1(i, renderer):
        if i == 1:
            for fbo in renderer.method.depth.fbos:
                fbo.clear(depth=1.0)

    reused = csm_run(spheres_under_a_low_sun("static"), ctx, 2, spoil_maps_at_1)
    redrawn = csm_run(spheres_under_a_low_sun("static", csm={"reuse": False}), ctx, 2,
                      spoil_maps_at_1)
    assert reused[1][1]["maps_drawn_last_frame"] == 0
    assert np.array_equal(redrawn[1][0]["shadow"], reused[0][0]["shadow"], equal_nan=True)
    assert not np.array_equal(reused[1][0]["shadow"], reused[0][0]["shadow"], equal_nan=True)


def spheres_spread_out(**csm):
    """A long row of spheres from the camera into the distance: the near maps' windows miss
    the far spheres."""
    spheres = [{"primitive": "sphere", "radius": 0.6, "translate": [0.0, 0.6, -4.0 * k]}
               for k in range(8)]
    return scene(
        camera={"position": [0.0, 3.0, 6.0], "target": [0.0, 0.5, -4.0], "fov_y_deg": 50.0},
        light={"type": "directional", "direction": [0.4, 0.8, 0.3]},
        render={"width": 96, "height": 96},
        objects=[{"primitive": "plane", "size": [12.0, 60.0], "translate": [0.0, 0.0, -20.0]},
                 *spheres],
        csm={"cascade_count": 3, "resolution": 512, "max_distance": 40.0, **csm},
        timing={"frames": 1, "warmup": 0, "repeats": 1})


@pytest.mark.parametrize("depth_pass", ["raster", "compute"])
def test_shadow_maps_draw_only_objects_in_their_window_and_change_nothing(ctx, depth_pass):
    on, r_on = render_once(spheres_spread_out(depth_pass=depth_pass), ctx, CsmRenderer)
    off, r_off = render_once(spheres_spread_out(cull_objects=False, depth_pass=depth_pass), ctx,
                             CsmRenderer)
    # the twin: culling dropped objects from the near maps, and none with it off
    culled = r_on.method.record_extras()["objects_culled_per_map"]
    assert culled[0] >= 3 and r_off.method.record_extras()["objects_culled_per_map"] == [0, 0, 0]
    for key in ("shadow", "image", "cascade_index"):
        assert np.array_equal(on[key], off[key], equal_nan=True), key
    # shadowed and lit pixels both: the identity is not one of blank maps
    assert (on["shadow"] > 0.5).sum() > 100 and (on["shadow"] < 0.5).sum() > 100


def spheres_in_a_grid(cull=True, variant="msaa"):
    """One object of four finely tessellated sphere copies (20,480 triangles: five chunks of
    geometry.CHUNK_TRIANGLES), only the first of which reaches the small first cascade."""
    return scene(
        camera={"position": [0.0, 2.0, 4.0], "target": [2.0, 1.0, -2.0], "fov_y_deg": 60.0},
        light={"type": "directional", "direction": [0.3, 0.8, 0.4]},
        render={"width": 64, "height": 64},
        objects=[{"primitive": "plane", "size": [40.0, 40.0]},
                 {"primitive": "sphere", "radius": 1.0, "subdivisions": 4,
                  "translate": [0.0, 1.0, 0.0], "copies": 4, "copy_spacing": 6.0}],
        cvcts={"cascade_count": 2, "cascade_size": 8.0, "cascade_resolution": 64,
               "voxelization": variant, "cull_objects": cull},
        csm={"cascade_count": 3, "resolution": 512, "max_distance": 20.0, "cull_objects": cull},
        timing={"frames": 1, "warmup": 0, "repeats": 1})


@pytest.mark.parametrize("variant", ["msaa", "compute"])
def test_chunks_of_a_large_object_outside_a_cascade_are_not_voxelized(ctx, variant):
    on = cvcts_run(spheres_in_a_grid(True, variant), ctx, [None])[0]
    off = cvcts_run(spheres_in_a_grid(False, variant), ctx, [None])[0]
    (out_on, extras_on, voxels_on), (out_off, extras_off, voxels_off) = on, off
    assert -(-4 * 5120 // CHUNK_TRIANGLES) == 5   # the chunks this test counts on
    # the twin: the object reaches the first cascade, so only chunk culling can skip its
    # other copies there; with culling off nothing is skipped
    assert extras_on["objects_culled_per_cascade"][0] == 0
    assert extras_on["chunks_culled_per_cascade"][0] >= 2
    assert extras_off["chunks_culled_per_cascade"] == [0, 0]
    for a, b in zip(voxels_on, voxels_off):
        assert a.any() and np.array_equal(a, b)
    for key in ("shadow", "image", "samples"):
        assert np.array_equal(out_on[key], out_off[key], equal_nan=True), key


def test_chunks_outside_a_shadow_map_window_are_not_drawn(ctx):
    on, r_on = render_once(spheres_in_a_grid(True), ctx, CsmRenderer)
    off, r_off = render_once(spheres_in_a_grid(False), ctx, CsmRenderer)
    extras_on, extras_off = r_on.method.record_extras(), r_off.method.record_extras()
    assert extras_on["chunks_culled_per_map"][0] >= 1
    assert extras_off["chunks_culled_per_map"] == [0, 0, 0]
    for key in ("shadow", "image", "cascade_index"):
        assert np.array_equal(on[key], off[key], equal_nan=True), key
    assert (on["shadow"] > 0.5).sum() > 20


def _bricks_of(voxels: np.ndarray, brick: int = 8) -> np.ndarray:
    """The coarse level the shaders should build from (R, R, R) occupancy [x, y, z]: a brick is
    set when any voxel within one voxel of it is (float64-free: pure index arithmetic)."""
    from scipy.ndimage import binary_dilation

    grown = binary_dilation(voxels, structure=np.ones((3, 3, 3), bool))
    r = voxels.shape[0]
    b = (r + brick - 1) // brick
    padded = np.zeros((b * brick,) * 3, bool)
    padded[:r, :r, :r] = grown
    return padded.reshape(b, brick, b, brick, b, brick).any(axis=(1, 3, 5))


@pytest.mark.parametrize("variant,shader", [("msaa", "compute"), ("compute", "compute"),
                                            ("compute", "fragment")])
def test_empty_bricks_take_no_fetch_and_change_nothing(ctx, variant, shader):
    def run(empty_skip, **options):
        # the coarse level is the dense formats' (the sparse format's table is its own skip)
        sc = spheres_under_a_low_sun(empty_skip=empty_skip, voxelization=variant,
                                     cone_trace_shader=shader, voxel_format="r8")
        renderer = CvctsRenderer(sc, ctx, **options)
        try:
            renderer.frame()
            out = renderer.read_outputs()
            v = renderer.method.voxelize
            bricks = None if v.bricks is None else [v.read_bricks(c) for c in range(2)]
            return out, bricks, [renderer.voxels(c) for c in range(2)]
        finally:
            renderer.release()

    on, bricks, voxels = run(True)
    off, none, _ = run(False)
    assert none is None
    # the coarse level is exactly the dilated occupancy, and mostly empty (what is skipped)
    for c in range(2):
        np.testing.assert_array_equal(bricks[c], _bricks_of(voxels[c]))
        assert bricks[c].mean() < 0.2
    for key in ("shadow", "image", "samples", "ray_distance", "cascade_index"):
        assert np.array_equal(on[key], off[key], equal_nan=key != "image"), key
    # the twin: bricks of each voxel alone are not the level the cone tracer needs, and they
    # miss samples whose trilinear footprint reaches into a neighbouring brick's voxels, so the
    # shadows change. Shown on the msaa variant's thin shells: the compute variant's conservative
    # shells already mark both voxels at every brick face of this scene (the plane at y = 0
    # lies on one), so there the dilation adds nothing its own voxels do not
    if variant == "msaa":
        undilated, thin, _ = run(True, brick_dilate=False)
        assert not np.array_equal(thin[0], _bricks_of(voxels[0]))
        assert not np.array_equal(undilated["shadow"], off["shadow"], equal_nan=True)
