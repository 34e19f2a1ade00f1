"""Work counters (``[render] count_work``, issue 25): every pass counts its work, and the counts
equal what the CPU counts for the same scene; every skip's counter drops where the skip acts
(its twin, with the skip off, shows the higher count); counting changes no pixel."""

from __future__ import annotations

import numpy as np
import pytest
from _renderers import CsmRenderer, CvctsRenderer
from _scenes import ROOT, scene, triangle_scene
from _voxel_reference import snap_grid, voxelize_conservative
from test_skips import spheres_under_a_low_sun
from test_voxelize import Z

from cvcts_eval.gl.work import WorkCounters, WorkSlots, define_name
from cvcts_eval.methods.cvcts.settings import cone_aperture_of
from cvcts_eval.methods.cvcts.passes.voxelize import GRID_SNAP

pytestmark = pytest.mark.gl


def low_sun(count=True, motion="dynamic", csm=None, **cvcts):
    """tests/test_skips.py's two spheres under a low sun (much of each faces away from it), at
    64 x 64, counted (or not)."""
    return spheres_under_a_low_sun(motion, csm, {"width": 64, "height": 64, "count_work": count},
                                   **cvcts)


def counted(sc, ctx, renderer_class=CvctsRenderer, frames=1):
    """The buffers and work counts of the last of ``frames`` frames of ``sc``, and the
    (released) renderer."""
    r = renderer_class(sc, ctx)
    try:
        for _ in range(frames):
            r.frame()
        return r.read_outputs(), r.work_counts(r.METHOD), r
    finally:
        r.release()


# -- the slot table and the 64-bit counts ------------------------------------------------------

def test_the_slot_table_gives_each_counter_its_slots_and_refuses_bad_names():
    slots = WorkSlots(["a.b", "a.per[3]", "c.d"])
    assert (slots.base, slots.count, slots.slots) == ({"a.b": 0, "a.per": 1, "c.d": 4},
                                                     {"a.b": 0, "a.per": 3, "c.d": 0}, 5)
    assert slots.defines()["WORK_A_PER"] == 1 and define_name("c.d") == "WORK_C_D"
    assert slots.totals(np.array([7, 1, 2, 3, 9])) == {
        "a.b": 7, "a.per": 6, "a.per.c0": 1, "a.per.c1": 2, "a.per.c2": 3, "c.d": 9}
    for bad in (["A.b"], ["a.b", "a.b"], ["a.b[0]"], ["a..b"]):
        with pytest.raises(ValueError):
            WorkSlots(bad)


def test_counts_carry_past_2_to_the_32(ctx):
    """Three adds of 2^31 to one slot make 3 x 2^31: the low word wrapped into the carry. The
    twin: the low word alone (what a plain 32-bit counter would hold) is 2^31."""
    work = WorkCounters(ctx, WorkSlots(["t.big", "t.small"]))
    shader = None
    try:
        work_glsl = (ROOT / "shaders" / "include" / "work.glsl").read_text()
        defines = "".join(f"#define {k} {v}\n" for k, v in work.slots.defines().items())
        shader = ctx.compute_shader("#version 450 core\n" + defines + work_glsl + """
layout(local_size_x = 1) in;
void main() { WORK_ADD(WORK_T_BIG, 0x80000000u); WORK_ADD(WORK_T_SMALL, 5u); }
""")
        work.reset()
        shader.run(3)
        assert work.read() == {"t.big": 3 * 2**31, "t.small": 15}
        assert np.frombuffer(work.buffer.read(), np.uint32)[0] == 2**31
    finally:
        if shader is not None:
            shader.release()
        work.release()


def test_counting_off_compiles_no_counter_and_counting_changes_no_pixel(ctx):
    out_on, work_on, _ = counted(low_sun(True), ctx)
    out_off, work_off, r_off = counted(low_sun(False), ctx)
    assert work_off == {} and r_off.work is None
    assert work_on["cvcts.cone.samples"] > 0 and work_on["gbuffer.triangles"] > 0
    for key in ("shadow", "image", "samples", "cascade_index"):
        assert np.array_equal(out_on[key], out_off[key], equal_nan=True), key


# -- counts against the CPU's -------------------------------------------------------------------

def test_cone_counts_equal_the_buffers_and_every_pixel_is_accounted_for(ctx):
    out, work, r = counted(low_sun(voxel_format="r8", cascade_blend=0.0), ctx)
    geometry = np.isfinite(out["shadow"])
    samples = out["samples"][..., 3]
    assert work["cvcts.cone.pixels"] == geometry.sum()
    assert work["cvcts.cone.samples"] == samples[geometry].sum()
    # every pixel with geometry traced one ray, faced away, or lay outside every cascade
    p = out["position"][geometry]
    inside = np.zeros(len(p), bool)
    for c in r.cascades:
        inside |= np.all((p >= c.box_min) & (p <= np.asarray(c.box_min) + c.size), axis=1)
    assert 0 < (~inside).sum() and work["cvcts.cone.unlit"] > 0
    assert work["cvcts.cone.traced"] + work["cvcts.cone.unlit"] \
        + (~inside & (samples[geometry] == 0)).sum() == geometry.sum()
    # an r8 sample is one fetch: hardware trilinear, or the voxel's texel up close
    assert work["cvcts.cone.fetches"] == work["cvcts.cone.samples"] - work["cvcts.cone.empty"]
    assert 0 < work["cvcts.cone.filtered"] < work["cvcts.cone.samples"]


def _hand_count(position, normal, light, cascades, cv, aperture_deg) -> np.ndarray:
    """Cone samples of each point (shaders/include/cone_trace.glsl's march, in float32, over
    empty air: nothing occludes), one point at a time, for a cone of ``aperture_deg``."""
    f = np.float32
    lo = [np.asarray(c.box_min, f) for c in cascades]
    size = [f(c.size) for c in cascades]
    voxel = [f(c.voxel_size) for c in cascades]
    tan_half = f(np.tan(np.radians(aperture_deg) / 2))
    limit = f(cv.resolved_max_distance())
    step = f(cv.step_factor)

    def select(p):
        for i in range(len(cascades)):
            t = (p - lo[i]) / size[i]
            if np.all(t >= 0) and np.all(t <= 1):
                return i
        return -1

    counts = []
    for pos, n in zip(position.astype(f), normal.astype(f)):
        rise = f(max(max(float(np.dot(n, light)), cv.light_bias_voxels
                         / cv.light_bias_max_voxels), 1e-6))
        level, dist, samples = select(pos), f(0.0), 0
        while level >= 0 and dist <= limit:
            def at(lv, d):
                d = max(d, f(cv.light_bias_voxels) * voxel[lv] / rise)
                return d, pos + n * (f(cv.start_bias_voxels) * voxel[lv]) + light * d
            dist, p = at(level, dist)
            c = select(p)
            while c > level:
                level = c
                dist, p = at(level, dist)
                c = select(p)
            if c < 0 or dist > limit:
                break
            width = f(2.0) * tan_half * dist
            samples += 1
            dist = dist + max(voxel[c], width) * step
        counts.append(samples)
    return np.asarray(counts)


def test_cone_samples_equal_a_count_by_hand_over_empty_air(ctx):
    """A plane under a sun straight above: every ray climbs through empty air until it leaves
    the cascades or reaches the shadow distance, so its samples follow from the step rule alone
    (counted here in float32, as the shader steps)."""
    sc = scene(camera={"position": [0.0, 5.0, 6.0], "target": [0.0, 0.0, 0.0]},
               light={"type": "directional", "direction": [0.0, 1.0, 0.0]},
               render={"width": 24, "height": 24, "count_work": True},
               objects=[{"primitive": "plane", "size": [8.0, 8.0]}],
               cvcts={"cascade_count": 2, "cascade_size": 6.0, "cascade_resolution": 64,
                      "voxel_format": "r8", "cone_lod": "position", "max_distance": 9.0},
               timing={"frames": 1, "warmup": 0, "repeats": 1})
    out, work, r = counted(sc, ctx)
    geometry = np.isfinite(out["shadow"])
    aperture = cone_aperture_of(sc.config.cvcts, sc.config.light)   # the sun's 0.53 degrees
    by_hand = _hand_count(out["position"][geometry] - r.origin, out["normal"][geometry],
                          np.array([0.0, 1.0, 0.0], np.float32),
                          [_relative(c, r.origin) for c in r.cascades], sc.config.cvcts,
                          aperture)
    gpu = out["samples"][..., 3][geometry]
    assert by_hand.sum() > 20 * geometry.sum()   # tens of samples a ray
    assert np.mean(gpu == by_hand) >= 0.98, np.unique(gpu - by_hand, return_counts=True)
    assert abs(work["cvcts.cone.samples"] - by_hand.sum()) <= 0.002 * by_hand.sum()
    # the twin: a cone ten times as wide outgrows a voxel and steps further: fewer samples
    some = np.flatnonzero(by_hand > 0)[:50]
    assert len(some) == 50
    assert _hand_count(out["position"][geometry][some] - r.origin,
                       out["normal"][geometry][some], np.array([0.0, 1.0, 0.0], np.float32),
                       [_relative(c, r.origin) for c in r.cascades],
                       sc.config.cvcts, 10 * aperture).sum() < by_hand[some].sum()


class _relative:
    """A cascade's box relative to the render origin (as the shader sees it)."""

    def __init__(self, cascade, origin):
        self.box_min = np.asarray(cascade.box_min, np.float64) - origin
        self.size, self.voxel_size = cascade.size, cascade.voxel_size


@pytest.mark.parametrize("voxel_format", ["r8", "bricks"])
def test_voxelizer_counts_equal_the_exact_voxelizer(ctx, voxel_format):
    """The compute voxelizer stores each voxel a triangle overlaps once: its stores are the sum
    of the exact CPU voxelizer's voxels per triangle, and each new brick is inserted once."""
    R, size = 32, 4.0
    rng = np.random.default_rng(5)
    triangles = rng.uniform(-1.5, 1.5, (6, 3, 3)) + [0.0, 0.0, Z]   # inside cascade 0
    sc = triangle_scene(triangles, camera={"position": [0.0, 0.0, 10.0], "target": [0, 0, 0]},
                        render={"count_work": True, "width": 16, "height": 16},
                        cvcts={"cascade_count": 1, "cascade_size": size, "cascade_resolution": R,
                               "voxelization": "compute", "voxel_format": voxel_format},
                        timing={"frames": 1, "warmup": 0, "repeats": 1})
    r = CvctsRenderer(sc, ctx)
    try:
        r.frame()
        work = r.work_counts("cvcts")
        voxels = r.voxels(0)
        cascade = r.cascades[0]
    finally:
        r.release()
    grid = snap_grid((triangles - cascade.box_min) / cascade.voxel_size, GRID_SNAP)
    per_triangle = [voxelize_conservative(grid[i:i + 1], R).sum() for i in range(len(grid))]
    assert work["cvcts.voxelize.triangles"] == work["cvcts.voxelize.triangles.c0"] == 6
    assert abs(work["cvcts.voxelize.stores.c0"] - sum(per_triangle)) <= 2   # float32 ties
    assert work["cvcts.voxelize.stores.c0"] > voxels.sum()   # triangles share voxels
    if voxel_format == "bricks":
        bricks = {tuple(v // 8) for v in np.argwhere(voxels)}
        assert work["cvcts.voxelize.bricks.c0"] == len(bricks)
    else:
        assert work["cvcts.voxelize.bricks"] == 0


def test_the_clears_count_their_words(ctx):
    sc = low_sun(voxel_format="r8", clear="compute")
    _, work, _ = counted(sc, ctx)
    assert work["cvcts.clear.words"] == 2 * 64 ** 3 + 2 * 8 ** 3   # textures, coarse marks
    _, bricks, _ = counted(low_sun(voxel_format="bricks", brick_capacity=1024), ctx)
    # the two tables (keys and bits) and their super-brick bits (one word each at 64^3)
    assert bricks["cvcts.clear.words"] == 2 * 1024 * 17 + 2


def test_csm_counts_every_tap_and_its_two_depth_passes_agree(ctx):
    out, work, _ = counted(low_sun(csm={"filter": "pcf3", "blend_band": 0.0}), ctx, CsmRenderer)
    shaded = (out["cascade_index"] >= 0).sum()
    assert work["csm.shade.pixels"] == shaded > 1000
    assert work["csm.shade.taps"] == 9 * shaded
    assert work["csm.depth.cleared"] == 2 * 512 ** 2
    _, compute, _ = counted(low_sun(csm={"filter": "pcf3", "depth_pass": "compute"}), ctx,
                            CsmRenderer)
    # the rasterizer's fragments and the compute pass's covered texels: the same rule
    assert abs(compute["csm.depth.texels"] - work["csm.depth.texels"]) \
        <= 1e-3 * work["csm.depth.texels"]


# -- every skip drops its counter; the twin, off, does not ----------------------------------------

def test_unlit_pixels_take_no_sample(ctx):
    _, on, _ = counted(low_sun(skip_unlit=True), ctx)
    _, off, _ = counted(low_sun(skip_unlit=False), ctx)
    assert on["cvcts.cone.unlit"] > 100 and off["cvcts.cone.unlit"] == 0
    assert on["cvcts.cone.traced"] == off["cvcts.cone.traced"] - on["cvcts.cone.unlit"]
    assert on["cvcts.cone.samples"] < off["cvcts.cone.samples"]


def test_an_empty_brick_costs_one_read_instead_of_a_fetch(ctx):
    _, on, _ = counted(low_sun(voxel_format="r8", empty_skip=True), ctx)
    _, off, _ = counted(low_sun(voxel_format="r8", empty_skip=False), ctx)
    assert on["cvcts.cone.samples"] == off["cvcts.cone.samples"]
    assert on["cvcts.cone.empty"] > 0.5 * on["cvcts.cone.samples"] and off["cvcts.cone.empty"] == 0
    assert on["cvcts.cone.fetches"] < 0.5 * off["cvcts.cone.fetches"]
    assert off["cvcts.cone.words"] == 0 < on["cvcts.cone.words"] < on["cvcts.cone.empty"]


@pytest.mark.parametrize("method", ["cvcts", "csm"])
def test_a_static_frame_writes_no_voxel_and_draws_no_map(ctx, method):
    renderer = CvctsRenderer if method == "cvcts" else CsmRenderer
    _, still, _ = counted(low_sun(motion="static"), ctx, renderer, frames=2)
    _, moving, _ = counted(low_sun(motion="dynamic"), ctx, renderer, frames=2)
    written = ("cvcts.voxelize.stores", "cvcts.voxelize.triangles", "cvcts.clear.words") \
        if method == "cvcts" else ("csm.depth.texels", "csm.depth.triangles", "csm.depth.cleared")
    for key in written:
        assert still[key] == 0 < moving[key], key


def spheres_in_a_row(cull: bool):
    """One object of four finely tessellated sphere copies, only the first of which reaches the
    small first cascade (tests/test_skips.py's scene, counted)."""
    return scene(
        camera={"position": [0.0, 2.0, 4.0], "target": [2.0, 1.0, -2.0], "fov_y_deg": 60.0},
        light={"type": "directional", "direction": [0.3, 0.8, 0.4]},
        render={"width": 64, "height": 64, "count_work": True},
        objects=[{"primitive": "plane", "size": [40.0, 40.0]},
                 {"primitive": "sphere", "radius": 1.0, "subdivisions": 4,
                  "translate": [0.0, 1.0, 0.0], "copies": 4, "copy_spacing": 6.0}],
        cvcts={"cascade_count": 2, "cascade_size": 8.0, "cascade_resolution": 64,
               "voxelization": "compute", "cull_objects": cull},
        csm={"cascade_count": 3, "resolution": 512, "max_distance": 20.0, "cull_objects": cull},
        timing={"frames": 1, "warmup": 0, "repeats": 1})


def test_culled_chunks_read_no_triangle(ctx):
    on = counted(spheres_in_a_row(True), ctx)[1]
    off = counted(spheres_in_a_row(False), ctx)[1]
    assert on["cvcts.voxelize.triangles.c0"] < off["cvcts.voxelize.triangles.c0"]
    assert off["cvcts.voxelize.triangles.c0"] == off["cvcts.voxelize.triangles.c1"]
    on = counted(spheres_in_a_row(True), ctx, CsmRenderer)[1]
    off = counted(spheres_in_a_row(False), ctx, CsmRenderer)[1]
    assert on["csm.depth.triangles.c0"] < off["csm.depth.triangles.c0"]


def test_the_record_carries_the_counts_and_their_means_only_when_counting(ctx):
    from cvcts_eval.points import prepare_point, run_point

    base = ("render.width=48", "render.height=48", "cvcts.cascade_resolution=64",
            "cvcts.tracer=cone", "timing.frames=1", "timing.warmup=0", "timing.repeats=1")
    dragon = ROOT / "scenes" / "dragon_plane.toml"
    row = run_point(prepare_point(dragon, "cvcts", base + ("render.count_work=true",),
                                  soft_rays=0), soft_rays=0)
    assert row["status"] == "ok" and row["render.count_work"] is True
    traced = row["work.cvcts.cone.traced"]
    assert traced > 0 and row["work.gbuffer.triangles"] == row["triangles"]
    assert row["work.cvcts.cone.reads_per_traced"] == pytest.approx(
        (row["work.cvcts.cone.fetches"] + row["work.cvcts.cone.words"]) / traced)
    assert row["work.cvcts.cone.samples_per_traced"] == pytest.approx(
        row["work.cvcts.cone.samples"] / traced)
    assert row["work.cvcts.voxelize.triangles.c0"] == row["triangles"]
    # the p95 of a traced pixel's samples: above their mean (the shadowed rays stop early)
    assert row["work.cvcts.cone.samples_per_traced"] < row["work.cvcts.cone.steps_p95"] \
        <= 2 * row["work.cvcts.cone.samples_per_traced"]
    plain = prepare_point(dragon, "cvcts", base, soft_rays=0)
    # the twin: without counting no work column, and the point keeps its id of before the
    # setting existed (count_work false is left out of the key)
    row = run_point(plain, soft_rays=0)
    assert not [k for k in row if k.startswith("work.")]
    assert prepare_point(dragon, "cvcts", base + ("render.count_work=false",),
                         soft_rays=0).record_id == plain.record_id
    # read_caches on is what every earlier record measured (outputs bit-identical, no GPU timed
    # bricks before): left out of the id; off is another point
    assert prepare_point(dragon, "cvcts", base + ("cvcts.read_caches=true",),
                         soft_rays=0).record_id == plain.record_id
    assert prepare_point(dragon, "cvcts", base + ("cvcts.read_caches=false",),
                         soft_rays=0).record_id != plain.record_id


# -- the sparse bricks' reads follow what a ray crosses (issue 25's cut) ---------------------------

@pytest.mark.parametrize("tracer,resolution,share", [("cone", 256, 0.25), ("dda", 2048, 0.5)])
def test_read_caches_cut_the_reads_and_change_nothing(ctx, tracer, resolution, share):
    """The brick, super-brick and word caches of the cone tracer (``read_caches``): the same
    shadows, bit for bit, for a fraction of the reads. The twin, caches off: every brick probed,
    each word read anew."""
    out_on, on, _ = counted(low_sun(voxel_format="bricks", cascade_resolution=resolution,
                                    tracer=tracer), ctx)
    out_off, off, _ = counted(low_sun(voxel_format="bricks", cascade_resolution=resolution,
                                      tracer=tracer, read_caches=False), ctx)
    for key in ("shadow", "image", "samples", "ray_distance", "cascade_index"):
        assert np.array_equal(out_on[key], out_off[key], equal_nan=True), key
    assert on["cvcts.cone.traced"] == off["cvcts.cone.traced"] > 1000
    assert on["cvcts.cone.words"] < share * off["cvcts.cone.words"]
    assert on["cvcts.cone.probes"] < share * off["cvcts.cone.probes"]


def test_super_brick_bits_mark_exactly_the_super_bricks_that_hold_a_brick(ctx):
    from cvcts_eval.methods.cvcts.passes.brick_table import SUPER_BRICKS

    sc = low_sun(voxel_format="bricks", cascade_resolution=512)
    r = CvctsRenderer(sc, ctx)
    try:
        r.frame()
        table = r.method.voxelize.table
        words = np.frombuffer(table.buffer.read(), "<u4")
        for c in range(table.cascades):
            voxels = table.occupied(c)
            assert len(voxels) > 0
            held = {tuple(v) for v in voxels // (8 * SUPER_BRICKS)}
            first = table.super_first + c * table.super_words
            bits = np.unpackbits(words[first:first + table.super_words].view(np.uint8),
                                 bitorder="little")
            side = table.super_side
            marked = {(i % side, (i // side) % side, i // side ** 2)
                      for i in np.flatnonzero(bits[:side ** 3])}
            assert marked == held and len(held) < side ** 3   # empty air stays unmarked
    finally:
        r.release()
