"""``cvcts-eval compare``: the output contract, and errors that fall as resolution grows."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cvcts_eval.cli import main
from cvcts_eval.compare import compare_scene
from cvcts_eval.scene import load_scene

from _scenes import ROOT, scene

BASE = ["render.width=160", "render.height=160", "timing.frames=1", "timing.warmup=0"]
BOX = ROOT / "scenes" / "box_plane.toml"


def test_compare_writes_every_output(ctx, tmp_path):
    out = tmp_path / "out"
    args = ["compare", str(ROOT / "scenes" / "dragon_plane.toml"), "--out", str(out), "--quiet",
            "--soft-rays", "2"] + [a for s in BASE + ["cvcts.cascade_resolution=64",
                                                      # the cone: its voxels have a voxel truth
                                                      "cvcts.tracer=cone",
                                                      "csm.resolution=512"] for a in ("--set", s)]
    assert main(args) == 0
    names = {p.name for p in out.iterdir()}
    assert names >= {"position.npy", "normal.npy", "shadow_cvcts.npy", "cascade_index.npy",
                     "image_cvcts.png", "cascade_samples.png", "ray_distance.png",
                     "timings_cvcts.json", "timings_csm.json", "records.jsonl", "records.csv",
                     "shadow_csm.npy", "shadow_reference.npy", "metrics.json", "diff_cvcts.png",
                     "diff_csm.png", "side_by_side.png", "diff_legend.png",
                     "shadow_voxel_truth_cvcts.npy", "diff_voxel_truth_cvcts.png"}
    assert "shadow_voxel_truth_csm.npy" not in names   # CSM has no voxels
    ref = np.load(out / "shadow_reference.npy")
    pos = np.load(out / "position.npy")
    assert ref.dtype == np.uint8 and ref.shape == (160, 160) and set(np.unique(ref)) <= {0, 1}
    assert not np.any(ref[np.isnan(pos[..., 0])])   # 0 where no geometry
    # figures, not per-pixel arrays (those are the .npy files)
    assert (out / "metrics.json").stat().st_size < 100_000
    metrics = json.loads((out / "metrics.json").read_text())
    for method in ("cvcts", "csm"):
        for key in ("mismatch", "false_shadow", "false_lit", "iou", "mismatch_away_from_edges",
                    "boundary_mean_px", "boundary_p95_px", "evaluated_pixels", "per_cascade"):
            assert key in metrics[method], (method, key)
        m = metrics[method]
        assert m["mismatch"] == pytest.approx(m["false_shadow"] + m["false_lit"])
        # receivers: the dragon's own surface and the plane, together every evaluated pixel
        kinds = {e["receiver"]: e["evaluated_pixels"] for e in m["per_receiver"]}
        assert set(kinds) == {"ground", "occluder"} and min(kinds.values()) > 500
        assert sum(kinds.values()) >= 0.99 * m["evaluated_pixels"]
    split = metrics["cvcts"]
    for key in ("representation_iou", "tracing_iou", "representation_false_lit",
                "tracing_false_shadow"):
        assert 0.0 <= split[key] <= 1.0, key
    assert "representation_iou" not in metrics["csm"]
    assert metrics["reference"]["gbuffer_check"]["agree_fraction"] >= 0.995
    # one record per method, time and error in the same row
    rows = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
    assert [r["method"] for r in rows] == ["cvcts", "csm"]
    for r in rows:
        assert r["status"] == "ok" and r["command"] == "compare"
        assert r["metric.iou"] == pytest.approx(metrics[r["method"]]["iou"])
        assert r["total_draw_gpu_ms_mean"] is None or r["total_draw_gpu_ms_mean"] > 0
        assert "deferred_rendering_ms_median" in r and "shadow_method_gpu_ms_p95" in r
    assert rows[0]["cvcts.cascade_resolution"] == 64 and "csm.resolution" not in rows[0]
    assert rows[1]["csm.resolution"] == 512 and "cvcts.cascade_resolution" not in rows[1]
    # the default format, sparse bricks: 1,024 slots of 68 bytes a cascade at 64^3; allocated,
    # the table's buffer (with an overflow counter a cascade and its super-brick bits, one word
    # at 64^3)
    assert rows[0]["memory_theoretical_mb"] == pytest.approx(3 * 1024 * 68 / 2**20)
    assert rows[0]["memory_allocated_mb"] == pytest.approx((3 * 1024 * 68 + 12 + 12) / 2**20)
    assert rows[1]["memory_theoretical_mb"] == pytest.approx(4 * 4 * 512**2 / 2**20)
    assert rows[1]["memory_allocated_mb"] == rows[1]["memory_theoretical_mb"]


def test_point_lights_score_cvcts_and_say_csm_does_not_apply(ctx):
    sc = scene(light={"type": "point", "position": [0.0, 6.0, 0.0]},
               objects=[{"primitive": "plane", "size": [30.0, 30.0]},
                        {"primitive": "box", "extents": [1.0, 0.5, 1.0], "translate": [0.0, 3.0, 0.0]}],
               cvcts={"cascade_count": 2, "cascade_size": 16.0, "cascade_resolution": 64})
    result = compare_scene(sc, soft_rays=0)
    assert result.metrics["csm"] == {"applies": False, "reason": result.metrics["csm"]["reason"]}
    assert "directional" in result.metrics["csm"]["reason"]
    assert result.metrics["cvcts"]["evaluated_pixels"] > 0
    statuses = {r.method: (r.status, r.error) for r in result.records}
    assert statuses["cvcts"] == ("ok", "")
    assert statuses["csm"][0] == "not_applicable" and "directional" in statuses["csm"][1]


def mismatches(method, key, values, fixed):
    out = []
    for v in values:
        sc = load_scene(BOX, BASE + fixed + [f"{key}={v}"])
        out.append(compare_scene(sc, soft_rays=0, methods=[method]).metrics[method]["mismatch"])
    return out


def assert_falls(errors, noise):
    assert all(b <= a + noise for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < errors[0] / 3, errors


@pytest.mark.slow
def test_cvcts_error_falls_as_cascade_resolution_grows(ctx):
    assert_falls(mismatches("cvcts", "cvcts.cascade_resolution", [32, 64, 128, 256],
                            ["csm.resolution=512"]), noise=0.001)


@pytest.mark.slow
def test_csm_error_falls_as_its_resolution_grows(ctx):
    assert_falls(mismatches("csm", "csm.resolution", [512, 1024, 2048, 4096],
                            ["cvcts.cascade_resolution=32"]), noise=0.0002)


def test_the_evaluation_voxel_is_the_thesis_main_settings_whatever_the_defaults():
    """The edge band of "mismatch away from edges" and the signed displacement's voxel are
    32/512 world units for every point: a change of the defaults (sparse bricks at 2048^3 since
    issue 9) changes no figure's meaning and no record's id."""
    from cvcts_eval.compare import EVALUATION_VOXEL_WORLD, reference_inputs

    assert EVALUATION_VOXEL_WORLD == 0.0625
    sc = load_scene(ROOT / "scenes" / "dragon_plane.toml", ["render.width=8", "render.height=8"])
    assert reference_inputs(sc, 0)["evaluation_voxel_world"] == 0.0625


# --- no silently wrong result: a frame whose G-buffer Embree does not see is not scored

SMALL_BOX = ["render.width=64", "render.height=64", "timing.frames=1", "timing.warmup=0",
             "timing.repeats=1", "cvcts.cascade_resolution=64", "csm.resolution=512"]


def _compare_box(tmp_path, capsys, *sets):
    out = tmp_path / "out"
    args = ["compare", str(BOX), "--out", str(out), "--quiet", "--soft-rays", "0",
            "--no-voxel-truth"] + [a for s in (*SMALL_BOX, *sets) for a in ("--set", s)]
    code = main(args)
    return code, capsys.readouterr(), out


@pytest.fixture
def no_precision_refusal(monkeypatch):
    """Let through the inputs :func:`cvcts_eval.scene.check_precision` refuses at load, to reach
    the check after the frame (the net under the load-time refusal)."""
    import cvcts_eval.scene as scene_module

    monkeypatch.setattr(scene_module, "check_precision", lambda scene: None)


PRECISION_CASES = [("camera.fov_y_deg=1e-9", "camera.fov_y_deg"),
                   ("camera.near=1e-30", "camera.near"),
                   ("objects.1.translate=[1e9,0,0]", "objects")]


def test_a_gbuffer_embree_does_not_see_fails_with_status_3(ctx, tmp_path, capsys,
                                                           no_precision_refusal):
    """A near plane the depth buffer cannot resolve: the GPU's G-buffer and Embree's primary
    rays disagree on every pixel (llvmpipe and NVIDIA 580 alike). No figure is reported and
    nothing is written (the issue's case printed SSIM 1.0000, exit 0)."""
    code, io, out = _compare_box(tmp_path, capsys, "camera.near=1e-30")
    err = io.err.strip().splitlines()
    assert code == 3 and len(err) == 1 and io.out == ""
    assert err[0].startswith(f"error: {BOX}: reference.gbuffer_check: the GPU's G-buffer and "
                             "Embree's primary rays agree on only 0.00%")
    assert not out.exists()


def test_a_field_of_view_float32_cannot_split_is_scored_only_where_both_agree(
        ctx, tmp_path, capsys, no_precision_refusal):
    """A field of view of 1e-9 degrees is a driver's matter: llvmpipe's G-buffer agrees with
    Embree on 25% of the pixels (exit 3, nothing written), NVIDIA 580's on all of them (scored).
    Either way no frame is scored below :data:`GBUFFER_AGREE_MIN`."""
    from cvcts_eval.compare import GBUFFER_AGREE_MIN

    code, io, out = _compare_box(tmp_path, capsys, "camera.fov_y_deg=1e-9")
    if code == 3:
        assert "reference.gbuffer_check" in io.err and not out.exists()
    else:
        assert code == 0
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["reference"]["gbuffer_check"]["agree_fraction"] >= GBUFFER_AGREE_MIN


def test_without_the_check_the_same_frame_is_scored_silently(ctx, tmp_path, capsys, monkeypatch,
                                                            no_precision_refusal):
    """The twin: with the tolerance opened, the frame above exits 0 and scores nothing real."""
    import cvcts_eval.compare as compare

    monkeypatch.setattr(compare, "GBUFFER_AGREE_MIN", 0.0)
    code, io, out = _compare_box(tmp_path, capsys, "camera.near=1e-30")
    assert code == 0 and io.err == ""
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["reference"]["gbuffer_check"]["agree_fraction"] == 0.0


def test_an_empty_method_buffer_on_geometry_fails(ctx):
    """A method whose shadow buffer is NaN where the G-buffer holds geometry is refused."""
    from types import SimpleNamespace

    from cvcts_eval.compare import check_results
    from cvcts_eval.errors import ResultError

    sc = load_scene(BOX, SMALL_BOX)
    position = np.zeros((8, 8, 3), np.float32)
    position[:2] = np.nan
    ok = {"disagree_mask": np.zeros((8, 8), bool), "disagree_count": 0, "agree_fraction": 1.0,
          "gpu_only_hits": 0, "reference_only_hits": 0}
    reference = SimpleNamespace(gbuffer_check=ok)
    shadow = np.where(np.isnan(position[..., 0]), np.nan, 0.0).astype(np.float32)
    runs = {"cvcts": SimpleNamespace(buffers={"shadow": shadow})}
    check_results(sc, {"position": position}, runs, reference)    # NaN only off geometry: fine
    shadow[4:6] = np.nan                                          # 16 geometry pixels lost
    with pytest.raises(ResultError, match=r"cvcts.shadow: the cvcts shadow buffer is empty on 16 "
                                          r"of 48 pixels"):
        check_results(sc, {"position": position}, runs, reference)
    assert ResultError("f", "k", "r").exit_status == 3


@pytest.mark.parametrize("setting, key", PRECISION_CASES)
def test_numbers_float32_cannot_hold_are_refused_before_any_work(tmp_path, capsys, setting, key):
    """Geometry a billion units out (float32 steps of 32 units at the render origin), a field
    of view of 1e-9 degrees, a near plane of 1e-30: one line naming the key, exit 2, nothing
    run or written (the render would otherwise end at the check above, or worse)."""
    code, io, out = _compare_box(tmp_path, capsys, setting)
    err = io.err.strip().splitlines()
    assert code == 2 and len(err) == 1 and io.out == ""
    assert err[0].startswith(f"error: --set: {key}: ")
    assert not out.exists()


def test_the_precision_refusal_leaves_ordinary_scenes_alone():
    """The twin: the shipped scenes, and the default scene far from the world origin (its
    render origin moves with it), pass; a near plane 1/100 of the default's passes too."""
    from cvcts_eval.scene import check_precision

    for path in sorted((ROOT / "scenes").glob("*.toml")):
        check_precision(load_scene(path))
    check_precision(load_scene(ROOT / "scenes" / "stress" / "dragon_far_from_origin.toml"))
    check_precision(load_scene(BOX, ["camera.near=0.001"]))


@pytest.mark.parametrize("width, height", [(1, 1), (2, 2), (1, 400), (72, 2)])
def test_images_too_small_to_score_are_refused_at_load(tmp_path, capsys, width, height):
    """SSIM's window and the edge band need room: 1x1, 2x2, 1x400 or 72x2 pixels are refused
    with one line (they raised a ValueError from SSIM after the whole frame had run)."""
    code, io, out = _compare_box(tmp_path, capsys, f"render.width={width}",
                                 f"render.height={height}")
    err = io.err.strip().splitlines()
    assert code == 2 and len(err) == 1 and not out.exists()
    axis, size = ("width", width) if width < 8 else ("height", height)
    assert err[0] == f"error: --set: render.{axis}: must be >= 8, got {size}"


def test_the_smallest_image_allowed_is_scored(ctx, tmp_path, capsys):
    """The twin: 8x8 pixels run and are scored (SSIM over a 7x7 window)."""
    code, io, out = _compare_box(tmp_path, capsys, "render.width=8", "render.height=8")
    assert code == 0, io.err
    metrics = json.loads((out / "metrics.json").read_text())
    assert 0.0 <= metrics["cvcts"]["ssim"] <= 1.0
