"""Error metrics and comparison images (cvcts_eval.metrics, cvcts_eval.images) on synthetic
buffers: a flat ground plane seen from above, one world cell of PITCH per pixel. No GL."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image

from cvcts_eval.images import (DIFF_LEGEND, diff_image, legend_html, save_diff_legend,
                               side_by_side)
from cvcts_eval.metrics import (evaluated_mask, light_directions, shadow_boundary,
                                shadow_metrics)

H, W = 48, 64
PITCH = 0.25          # world units per pixel (dyadic: distances are exact)
VOXEL = 0.25          # finest voxel: the edge band is 2 voxels = 2 pixels
TO_LIGHT = np.array([0.0, 1.0, 0.0])
CAMERA = np.array([0.0, 0.0, 0.0])


def plane(h=H, w=W, pitch=PITCH):
    """(position, normal): the plane y = 0, pixel (r, c) at world (c * pitch, 0, r * pitch)."""
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float32)
    position = np.stack([cols * pitch, np.zeros_like(rows), rows * pitch], axis=-1)
    normal = np.zeros((h, w, 3), np.float32)
    normal[..., 1] = 1.0
    return position.astype(np.float32), normal


def stripe(r0, r1, h=H, w=W):
    """uint8 mask, rows r0..r1-1 shadowed over the full width."""
    m = np.zeros((h, w), np.uint8)
    m[r0:r1] = 1
    return m


def square(r0, c0, side, h=H, w=W):
    m = np.zeros((h, w), np.uint8)
    m[r0:r0 + side, c0:c0 + side] = 1
    return m


def metrics(method, reference, **kw):
    position, normal = kw.pop("geometry", plane(*np.shape(reference)))
    args = dict(position=position, normal=normal, to_light=TO_LIGHT, finest_voxel_size=VOXEL,
                camera_position=CAMERA)
    args.update(kw)
    return shadow_metrics(np.asarray(method, np.float32), np.asarray(reference, np.uint8), **args)


def test_identical_masks_are_perfect():
    ref = square(10, 12, 15)
    m = metrics(ref, ref)
    assert m["evaluated_pixels"] == H * W
    assert m["mismatch"] == 0.0 and m["false_lit"] == 0.0 and m["false_shadow"] == 0.0
    assert m["iou"] == 1.0
    assert m["mismatch_away_from_edges"] == 0.0
    assert m["boundary_mean_px"] == 0.0 and m["boundary_p95_px"] == 0.0
    assert m["mae_hard"] == 0.0


def test_iou_is_one_when_both_empty_and_zero_when_disjoint():
    empty = np.zeros((H, W), np.uint8)
    m = metrics(empty, empty)
    assert m["iou"] == 1.0 and m["mismatch"] == 0.0
    assert m["boundary_mean_px"] is None and m["boundary_p95_px"] is None
    assert metrics(square(2, 2, 5), square(30, 30, 5))["iou"] == 0.0
    # overlapping squares: |A & B| = 4 * 5, |A | B| = 2 * 25 - 20
    assert metrics(square(10, 10, 5), square(11, 10, 5))["iou"] == pytest.approx(20 / 30)


def test_swapping_truth_and_prediction_swaps_false_lit_and_false_shadow(np_rng):
    a = (np_rng.random((H, W)) < 0.3).astype(np.uint8)
    b = (np_rng.random((H, W)) < 0.6).astype(np.uint8)
    ab, ba = metrics(a, b), metrics(b, a)
    assert ab["false_lit"] > 0 and ab["false_shadow"] > 0 and ab["false_lit"] != ab["false_shadow"]
    assert ab["false_lit"] == ba["false_shadow"]
    assert ab["false_shadow"] == ba["false_lit"]
    assert ab["mismatch"] == ba["mismatch"] == ab["false_lit"] + ab["false_shadow"]
    assert ab["iou"] == ba["iou"]


@given(st.integers(0, 2**32 - 1), st.floats(0.05, 0.95))
def test_rates_are_consistent(seed, threshold):
    rng = np.random.default_rng(seed)
    method = rng.random((9, 11)).astype(np.float32)
    ref = (rng.random((9, 11)) < 0.5).astype(np.uint8)
    m = metrics(method, ref, threshold=threshold)
    mm, rr = method > np.float32(threshold), ref > 0
    assert m["false_shadow"] == np.count_nonzero(mm & ~rr) / ref.size
    assert m["false_lit"] == np.count_nonzero(~mm & rr) / ref.size
    assert m["mismatch"] == pytest.approx(m["false_lit"] + m["false_shadow"])
    assert 0.0 <= m["iou"] <= 1.0
    json.dumps(m, allow_nan=False)


def test_threshold_is_strict():
    ref = stripe(10, 20)
    soft = np.where(ref > 0, 0.5, 0.0).astype(np.float32)  # exactly at the threshold: lit
    assert metrics(soft, ref)["false_lit"] == pytest.approx(10 / H)
    assert metrics(soft, ref, threshold=0.49)["mismatch"] == 0.0


def test_fully_lit_method_on_half_shadowed_image_leaks_the_shadowed_fraction():
    ref = np.zeros((H, W), np.uint8)
    ref[:, : W // 2] = 1
    m = metrics(np.zeros((H, W)), ref)
    assert m["false_lit"] == 0.5 == m["reference_shadowed"]
    assert m["false_shadow"] == 0.0 and m["mismatch"] == 0.5
    assert m["iou"] == 0.0
    assert m["boundary_pixels_method"] == 0 and m["boundary_mean_px"] is None


def test_one_pixel_shift_of_an_edge_is_one_pixel():
    for shift in (1, -1):
        m = metrics(stripe(10 + shift, 20 + shift), stripe(10, 20))
        assert m["boundary_mean_px"] == 1.0 and m["boundary_p95_px"] == 1.0
    grown = metrics(stripe(9, 21), stripe(10, 20))
    assert grown["boundary_mean_px"] == 1.0
    two = metrics(stripe(12, 22), stripe(10, 20))
    assert two["boundary_mean_px"] == 2.0 and two["boundary_p95_px"] == 2.0


def test_one_pixel_shift_of_a_square():
    # 10x10 square shifted down by one row. The method's shadow contour has 36 pixels: the 18 on
    # the moved top and bottom edges (less the two top corners that land on the reference's side
    # columns) are 1 px from the reference's contour, the 18 on the side columns lie on it.
    m = metrics(square(11, 10, 10), square(10, 10, 10))
    assert m["boundary_pixels_method"] == m["boundary_pixels_reference"] == 36
    assert m["boundary_p95_px"] == 1.0 and m["boundary_max_px"] == 1.0
    assert m["boundary_mean_px"] == 0.5
    diag = metrics(square(13, 13, 10), square(10, 10, 10))
    assert diag["boundary_max_px"] == pytest.approx(np.hypot(3, 3))


def test_boundary_definitions():
    ref = stripe(10, 20).astype(bool)
    every = np.ones((H, W), bool)
    two = shadow_boundary(ref, every)
    assert np.flatnonzero(two.any(axis=1)).tolist() == [9, 10, 19, 20]
    one = shadow_boundary(ref, every, two_sided=False)
    assert np.flatnonzero(one.any(axis=1)).tolist() == [10, 19]
    # an edge against a pixel that is not evaluated is no edge
    partial = every.copy()
    partial[:10] = False
    assert np.flatnonzero(shadow_boundary(ref, partial).any(axis=1)).tolist() == [19, 20]


def _scene_with_excluded_pixels(rng, *, backfacing=True):
    """Method/reference/geometry where columns 0-7 face away from the light (or, with
    ``backfacing=False``, face it) and columns 8-15 have no geometry."""
    position, normal = plane()
    ref = square(10, 20, 20)
    method = square(11, 21, 20).astype(np.float32)
    if backfacing:
        normal[:, :8, 1] = -1.0
    position[:, 8:16] = np.nan
    normal[:, 8:16] = np.nan
    method[:, 8:16] = np.nan
    method[:, :8] = rng.random((H, 8))
    ref[:, :8] = rng.random((H, 8)) < 0.5
    return method, ref, (position, normal)


def test_backfacing_and_no_geometry_pixels_are_excluded(np_rng):
    method, ref, geometry = _scene_with_excluded_pixels(np_rng)
    soft = ref.astype(np.float32)
    base = metrics(method, ref, geometry=geometry, soft_reference=soft)
    assert base["evaluated_pixels"] == H * (W - 16)

    method2, ref2, soft2 = method.copy(), ref.copy(), soft.copy()
    method2[:, :8] = 1.0 - method2[:, :8]
    ref2[:, :16] = 1 - ref2[:, :16]
    soft2[:, :16] = 0.25
    method2[:5, 8:16] = 1.0  # a method value where there is no geometry: still not evaluated
    changed = metrics(method2, ref2, geometry=geometry, soft_reference=soft2)
    assert changed == base

    # a NaN method value alone (geometry present) also excludes the pixel
    method3 = method.copy()
    method3[0, 30] = np.nan
    assert metrics(method3, ref, geometry=geometry)["evaluated_pixels"] == base["evaluated_pixels"] - 1


def test_twin_where_including_the_pixels_would_change_the_metrics(np_rng):
    method, ref, geometry = _scene_with_excluded_pixels(np_rng, backfacing=False)
    base = metrics(method, ref, geometry=geometry)
    assert base["evaluated_pixels"] == H * (W - 8)
    method2 = method.copy()
    method2[:, :8] = 1.0 - method2[:, :8]
    changed = metrics(method2, ref, geometry=geometry)
    assert changed["mismatch"] != base["mismatch"]
    assert changed["false_lit"] != base["false_lit"]


def test_n_dot_l_zero_is_excluded():
    position, normal = plane()
    normal[:, :4] = (1.0, 0.0, 0.0)  # perpendicular to the light
    e = evaluated_mask(np.zeros((H, W), np.float32), position=position, normal=normal,
                       to_light=TO_LIGHT)
    assert not e[:, :4].any() and e[:, 4:].all()


def test_mismatch_away_from_edges_leaves_out_the_edge_band():
    ref = stripe(10, 20)
    shifted = stripe(11, 21)
    m = metrics(shifted, ref)
    assert m["mismatch"] == pytest.approx(2 * W / (H * W))
    assert m["mismatch_away_from_edges"] == 0.0
    # boundary rows 9, 10, 19, 20; band 2 voxels = 0.5 world = 2 px: rows 7..8, 21..22 are
    # within 1..2 px; row 22 is exactly 2 px away and counts as away, row 21 does not
    near = [r for r in range(H) if min(abs(r - b) for b in (9, 10, 19, 20)) < 2]
    assert m["evaluated_away_from_edges"] == (H - len(near)) * W

    far = shifted.copy()
    far[40, 30] = 1  # a false shadow far from every edge
    m_far = metrics(far, ref)
    assert m_far["mismatch_away_from_edges"] == pytest.approx(1 / m["evaluated_away_from_edges"])

    at_band = shifted.copy()
    at_band[22, 30] = 1  # exactly 2 voxels from the boundary row 20
    assert metrics(at_band, ref)["mismatch_away_from_edges"] > 0
    inside = shifted.copy()
    inside[21, 30] = 1  # 1 voxel from it
    assert metrics(inside, ref)["mismatch_away_from_edges"] == 0.0


def test_edge_band_is_in_world_units():
    ref = stripe(10, 20)
    two = stripe(12, 22)  # errors in rows 10, 11 (false lit) and 20, 21 (false shadow)
    wide = metrics(two, ref)                             # band 0.5 world = 2 px
    narrow = metrics(two, ref, finest_voxel_size=0.1)   # band 0.2 world < 1 px
    assert wide["mismatch_away_from_edges"] == 0.0
    # rows 11 and 21 are 1 px = 0.25 world from the nearest boundary row (10, 20): away
    assert narrow["mismatch_away_from_edges"] == pytest.approx(2 * W / narrow["evaluated_away_from_edges"])
    # the same image with the world stretched 4x: the same pixels are 4x farther away
    wide_world = metrics(two, ref, geometry=plane(pitch=4 * PITCH))
    assert wide_world["mismatch_away_from_edges"] == narrow["mismatch_away_from_edges"] * (
        narrow["evaluated_away_from_edges"] / wide_world["evaluated_away_from_edges"])


def test_no_reference_edge_means_everything_is_away():
    m = metrics(square(3, 3, 4), np.zeros((H, W), np.uint8))
    assert m["evaluated_away_from_edges"] == H * W
    assert m["mismatch_away_from_edges"] == pytest.approx(16 / (H * W))
    assert m["boundary_mean_px"] is None  # no reference contour to measure against


def test_per_cascade_rates_split_correctly():
    ref = np.zeros((H, W), np.uint8)
    ref[:, 16:] = 1
    method = ref.copy()
    method[:, 40:48] = 0          # false lit inside cascade 1
    method[:4, 4:8] = 1           # false shadow inside cascade 0
    method[:, 0:4] = 1            # would be false shadow, but faces away from the light
    position, normal = plane()
    normal[:, 0:4, 1] = -1.0
    cascade = np.full((H, W), 1, np.int8)
    cascade[:, :32] = 0
    cascade[:, 0:2] = 2           # only on pixels that are not evaluated: no entry
    cascade[:, 56:] = -1
    summaries = [{"index": 0, "size": 32.0, "voxel_size": 0.0625, "center": [0, 0, 0]},
                 {"index": 1, "size": 64.0, "voxel_size": 0.125, "center": [0, 0, 0]}]
    m = metrics(method, ref, geometry=(position, normal), cascade_index=cascade,
                cascades=summaries)
    by = {e["cascade"]: e for e in m["per_cascade"]}
    assert sorted(by) == [-1, 0, 1]
    assert [by[i]["evaluated_pixels"] for i in (-1, 0, 1)] == [8 * H, 28 * H, 24 * H]
    assert by[0]["false_shadow"] == 16 / (28 * H) and by[0]["false_lit"] == 0.0
    assert by[1]["false_lit"] == 8 * H / (24 * H) and by[1]["false_shadow"] == 0.0
    assert by[1]["iou"] == pytest.approx(16 / 24)
    assert by[-1]["mismatch"] == 0.0 and "voxel_size" not in by[-1]
    assert by[1]["voxel_size"] == 0.125 and by[0]["size"] == 32.0
    assert sum(e["evaluated_pixels"] for e in m["per_cascade"]) == m["evaluated_pixels"]


def test_per_distance_band():
    ref = np.zeros((H, W), np.uint8)
    method = ref.copy()
    method[:, 40:] = 1  # false shadow at x >= 10 world
    m = metrics(method, ref, camera_position=(0.0, 0.0, 0.0), distance_bands=(0.0, 10.0, np.inf))
    near, far = m["per_distance_band"]
    assert near["distance_min_world"] == 0.0 and near["distance_max_world"] == 10.0
    assert far["distance_max_world"] is None
    position, _ = plane()
    distance = np.hypot(position[..., 0], position[..., 2])  # camera at the origin, y = 0
    is_far = distance >= 10.0
    assert near["evaluated_pixels"] == np.count_nonzero(~is_far) > 0
    assert far["evaluated_pixels"] == np.count_nonzero(is_far) > 0
    assert near["false_shadow"] == 0.0  # x >= 10 implies distance >= 10
    assert far["false_shadow"] == np.count_nonzero(is_far & (method > 0)) / np.count_nonzero(is_far)
    assert far["false_lit"] == 0.0
    empty = metrics(method, ref, distance_bands=(100.0, 200.0))["per_distance_band"][0]
    assert empty["evaluated_pixels"] == 0 and empty["mismatch"] is None
    with pytest.raises(ValueError, match="distance_bands"):
        metrics(method, ref, distance_bands=(0.0, 5.0, 5.0))


def test_mae_soft_and_hard():
    ref = stripe(10, 20)
    method = np.full((H, W), 0.25, np.float32)
    soft = np.full((H, W), 0.5, np.float32)
    soft[0, 0] = np.nan  # no soft value: left out of mae_soft only
    m = metrics(method, ref, soft_reference=soft)
    assert m["mae_soft"] == 0.25 and m["soft_pixels"] == H * W - 1
    assert m["mae_hard"] == pytest.approx((10 * 0.75 + (H - 10) * 0.25) / H)
    assert metrics(method, ref)["mae_soft"] is None


def _images(rng):
    a = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    b = a.copy()
    b[10:30, 10:40] = 255 - b[10:30, 10:40]
    return a, b


def test_ssim_is_one_on_identical_and_lower_on_different(np_rng):
    a, b = _images(np_rng)
    ref = stripe(10, 20)
    same = metrics(ref, ref, image_method=a, image_reference=a)
    other = metrics(ref, ref, image_method=b, image_reference=a)
    assert same["ssim"] == pytest.approx(1.0)
    assert other["ssim"] < 0.9
    as_float = metrics(ref, ref, image_method=a / 255.0, image_reference=a)
    assert as_float["ssim"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="both"):
        metrics(ref, ref, image_method=a)


def test_flip_is_zero_on_identical_and_positive_on_different(np_rng):
    pytest.importorskip("flip_evaluator")
    a, b = _images(np_rng)
    ref = stripe(10, 20)
    same = metrics(ref, ref, image_method=a, image_reference=a)
    assert same["flip"] == 0.0 and same["flip_note"] is None and same["flip_ppd"] > 0
    assert metrics(ref, ref, image_method=b, image_reference=a)["flip"] > 0.05


def test_flip_unavailable_gives_none_with_a_reason(np_rng, monkeypatch):
    monkeypatch.setitem(sys.modules, "flip_evaluator", None)  # import raises ImportError
    a, _ = _images(np_rng)
    ref = stripe(10, 20)
    m = metrics(ref, ref, image_method=a, image_reference=a)
    assert m["flip"] is None and "flip_evaluator" in m["flip_note"]
    assert m["ssim"] == pytest.approx(1.0)


def test_results_are_json_ready(np_rng):
    a, b = _images(np_rng)
    ref = stripe(10, 20)
    m = metrics(square(5, 5, 9).astype(np.float32) * 0.9, ref, cascade_index=np.zeros((H, W), np.int8),
                soft_reference=ref.astype(np.float32), image_method=b, image_reference=a)
    json.dumps(m, allow_nan=False)

    def walk(x):
        if isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)
        else:
            assert x is None or type(x) in (int, float, str, bool), (x, type(x))
    walk(m)


def test_input_validation():
    ref = stripe(10, 20)
    position, normal = plane()
    with pytest.raises(ValueError, match="shadow_reference"):
        metrics(ref, ref[:-1])
    with pytest.raises(ValueError, match="position"):
        metrics(ref, ref, geometry=(position[:-1], normal[:-1]))
    with pytest.raises(ValueError, match="to_light"):
        metrics(ref, ref, to_light=np.ones((2, 3)))
    with pytest.raises(ValueError, match="finest_voxel_size"):
        metrics(ref, ref, finest_voxel_size=0.0)
    with pytest.raises(ValueError, match="cascade_index"):
        metrics(ref, ref, cascade_index=np.zeros((H, W), np.float32))


def test_light_directions():
    position, _ = plane(4, 5)
    position[0, 0] = np.nan
    d = light_directions(position, "directional", (0.0, 2.0, 0.0))
    assert d.shape == (4, 5, 3) and np.isnan(d[0, 0]).all()
    np.testing.assert_array_equal(d[1:], np.broadcast_to([0.0, 1.0, 0.0], (3, 5, 3)))
    light = np.array([1.0, 3.0, 0.5])
    p = light_directions(position, "point", light)
    expected = (light - position[2, 3]) / np.linalg.norm(light - position[2, 3])
    np.testing.assert_allclose(p[2, 3], expected, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(p[1:], axis=-1), 1.0, rtol=1e-12)
    with pytest.raises(ValueError, match="light_type"):
        light_directions(position, "spot", light)


def test_point_light_evaluated_pixels():
    position, normal = plane(8, 8)
    # a light below the plane's far half: those pixels face away from it
    directions = light_directions(position, "point", (0.0, 1.0, 0.0))
    assert evaluated_mask(np.zeros((8, 8)), position=position, normal=normal,
                          to_light=directions).all()
    below = light_directions(position, "point", (0.0, -1.0, 0.0))
    assert not evaluated_mask(np.zeros((8, 8)), position=position, normal=normal,
                              to_light=below).any()


# ------------------------------------------------------------------------------- images


def test_diff_image_colours_at_known_pixels():
    method = np.array([[0.0, 1.0, 0.9, 0.1, 1.0, np.nan]], np.float32)
    ref = np.array([[0, 1, 0, 1, 1, 0]], np.uint8)
    evaluated = np.array([[True, True, True, True, False, False]])
    img = diff_image(method, ref, evaluated)
    assert img.shape == (1, 6, 3) and img.dtype == np.uint8
    names = ["both lit", "both shadowed", "false shadow", "false lit", "not evaluated",
             "not evaluated"]
    assert [tuple(int(v) for v in px) for px in img[0]] == [DIFF_LEGEND[n] for n in names]


def test_diff_colours_are_clearly_different():
    colours = np.array(list(DIFF_LEGEND.values()), float)
    assert len(set(map(tuple, colours))) == len(colours) == 5
    pairwise = np.linalg.norm(colours[:, None] - colours[None], axis=-1)
    assert pairwise[~np.eye(len(colours), dtype=bool)].min() > 90


def test_legends(tmp_path):
    html = legend_html()
    for name, (r, g, b) in DIFF_LEGEND.items():
        assert name in html and f"rgb({r},{g},{b})" in html
    path = save_diff_legend(tmp_path / "legend.png")
    with Image.open(path) as im:
        assert im.format == "PNG" and im.width > 100


def test_side_by_side_writes_a_png(tmp_path, np_rng):
    import matplotlib.pyplot  # noqa: F401  (only to see that no pyplot figure is created)

    a, b = _images(np_rng)
    ref = stripe(10, 20)
    diff = diff_image(ref.astype(np.float32), ref, np.ones((H, W), bool))
    grey = np.where(ref > 0, 1.0, np.nan)
    before = matplotlib.pyplot.get_fignums()
    path = side_by_side({"CVCTS": a, "CSM": b, "Embree": a / 255.0, "diff CVCTS": diff,
                         "shadow": grey}, tmp_path / "panels.png")
    assert matplotlib.pyplot.get_fignums() == before
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.width >= 5 * W and im.height > H
    path2 = side_by_side({"x": a, "y": b, "z": a}, tmp_path / "grid.png", columns=2, title="t")
    with Image.open(path2) as im:
        assert im.width >= 2 * W and im.height > 2 * H
    with pytest.raises(ValueError):
        side_by_side({}, tmp_path / "none.png")


def test_modules_import_no_gl_or_pyplot():
    code = ("import sys, cvcts_eval.metrics, cvcts_eval.images; "
            "bad = [m for m in ('moderngl', 'embreex', 'matplotlib.pyplot', 'flip_evaluator', "
            "'cvcts_eval.gl', 'cvcts_eval.render') if m in sys.modules]; print(bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_signed_displacement_tells_growth_from_shift_from_shrinkage():
    ref = stripe(10, 20)
    grown = metrics(stripe(9, 21), ref)
    shifted = metrics(stripe(11, 21), ref)
    shrunk = metrics(stripe(11, 19), ref)
    # IoU and the unsigned distance cannot tell growth from a shift
    assert grown["boundary_mean_px"] == shifted["boundary_mean_px"] == shrunk["boundary_mean_px"]
    assert grown["boundary_signed_mean_px"] == 1.0 and grown["boundary_outward_fraction"] == 1.0
    assert shrunk["boundary_signed_mean_px"] == -1.0 and shrunk["boundary_outward_fraction"] == 0.0
    assert shifted["boundary_signed_mean_px"] == 0.0
    assert shifted["boundary_outward_fraction"] == 0.5
    # world space: one pixel is PITCH world units = one voxel here
    assert grown["boundary_signed_mean_voxels"] == 1.0 and grown["boundary_p95_voxels"] == 1.0
    assert shrunk["boundary_signed_mean_voxels"] == -1.0
    assert grown["boundary_signed_median_voxels"] == 1.0
    # the mean vector: the shift's vectors all point back up (-z), growth's cancel
    assert shifted["boundary_shift_voxels"] == 1.0
    assert shifted["boundary_shift_world"] == [0.0, 0.0, -PITCH]
    assert grown["boundary_shift_voxels"] == 0.0 and shrunk["boundary_shift_voxels"] == 0.0
    json.dumps(shifted, allow_nan=False)


def test_signed_displacement_counts_voxels_in_world_units():
    ref = square(10, 10, 12)
    m = metrics(square(10, 13, 12), ref, finest_voxel_size=3 * PITCH)   # moved 3 px = 1 voxel
    dx, _, dz = m["boundary_shift_world"]
    assert dx < -PITCH and abs(dz) < 0.1 * abs(dx)   # back along -x (corner ties break one way)
    assert m["boundary_p95_voxels"] == pytest.approx(1.0)
    same = metrics(ref, ref)
    assert same["boundary_signed_mean_voxels"] == 0.0 and same["boundary_shift_voxels"] == 0.0


def test_signed_displacement_is_none_without_both_contours():
    empty = np.zeros((H, W), np.uint8)
    m = metrics(empty, stripe(10, 20))
    assert m["boundary_signed_mean_px"] is None and m["boundary_shift_world"] is None


def test_errors_as_fractions_of_the_true_shadow():
    ref = stripe(10, 20)                       # 10 rows of shadow
    m = metrics(stripe(12, 23), ref)           # 2 rows leak, 3 rows too many
    assert m["false_lit_of_shadow"] == pytest.approx(0.2)
    assert m["false_shadow_of_shadow"] == pytest.approx(0.3)
    assert m["false_lit_of_shadow"] == pytest.approx(m["false_lit"] / m["reference_shadowed"])
    assert metrics(stripe(1, 3), np.zeros((H, W), np.uint8))["false_shadow_of_shadow"] is None


def test_per_receiver_rates_split_the_evaluated_pixels():
    ref = stripe(10, 20)
    method = stripe(12, 20)                     # rows 10, 11 leak
    left = np.zeros((H, W), bool)
    left[:, : W // 2] = True
    m = metrics(method, ref, receivers={"ground": left, "occluder": ~left})
    kinds = {e["receiver"]: e for e in m["per_receiver"]}
    assert set(kinds) == {"ground", "occluder"}
    assert kinds["ground"]["evaluated_pixels"] + kinds["occluder"]["evaluated_pixels"] == H * W
    assert m["receiver_ground_false_lit_of_shadow"] == pytest.approx(0.2)
    assert m["receiver_ground_iou"] == pytest.approx(0.8) == m["receiver_occluder_iou"]
    # a leak on one kind only shows on that kind
    only_left = np.where(left, method, ref)
    m = metrics(only_left, ref, receivers={"ground": left, "occluder": ~left})
    assert m["receiver_ground_iou"] == pytest.approx(0.8) and m["receiver_occluder_iou"] == 1.0
    assert metrics(ref, ref)["per_receiver"] == []
