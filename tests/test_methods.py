"""The method registry, the shared frame and the run record: what a new technique plugs into."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from cvcts_eval import compare, methods, points
from cvcts_eval.compare import compare_scene
from cvcts_eval.errors import ConfigError
from cvcts_eval.gl.frame import FrameRenderer
from cvcts_eval.images import shadow_image
from cvcts_eval.methods.csm.settings import CSM_AUTO_MAX_DISTANCE, CsmConfig
from cvcts_eval.methods.cvcts.settings import CvctsConfig
from cvcts_eval.points import prepare_point, run_point
from cvcts_eval.records import (RunRecord, added_settings, append_record, point_key, provenance,
                                read_records, timing_columns, write_csv)
from cvcts_eval.report import build_report
from cvcts_eval.scene import load_scene
from cvcts_eval.sweep import run_sweep

from _scenes import ROOT, config, scene

DRAGON = ROOT / "scenes" / "dragon_plane.toml"


@pytest.fixture
def toy_registered(monkeypatch):
    """The third method, added the way the README says: one module and one registry line."""
    monkeypatch.syspath_prepend(str(ROOT / "tests"))
    monkeypatch.setitem(methods.REGISTRY, "toy", "_toy_method")
    yield


def test_registry_names_every_method_and_refuses_unknown_ones():
    assert methods.method_names()[:2] == ("cvcts", "csm")
    assert methods.method_label("csm") == "CSM" and methods.method_section("cvcts") == "cvcts"
    with pytest.raises(ConfigError, match="unknown shadow method; known: cvcts, csm"):
        methods.method_module("nope")


def test_a_new_method_brings_its_own_validated_section(toy_registered):
    assert config(toy={"brightness": 0.5}).toy.brightness == 0.5
    assert config().toy.brightness == 1.0
    with pytest.raises(ConfigError, match="toy.brightness: must be <= 1"):
        config(toy={"brightness": 2.0})
    with pytest.raises(ConfigError, match="toy.shiny: unknown key"):
        config(toy={"shiny": True})


def test_the_baseline_shadow_distance_is_cvcts_main_setting_and_names_no_method():
    """CSM's automatic distance is a constant of its own settings (it imports no other method),
    equal to CVCTS's ray distance at its defaults (the thesis's main setting, 3 cascades from a
    side of 32)."""
    assert CSM_AUTO_MAX_DISTANCE == CvctsConfig().resolved_max_distance() == 128.0
    assert CsmConfig().resolved_max_distance() == CSM_AUTO_MAX_DISTANCE
    assert config(cvcts={"cascade_size": 4.0}).csm.resolved_max_distance() == 128.0


def test_a_method_checks_its_settings_against_the_shared_sections():
    """``check_scene`` of a method's module runs once every section is read: CSM's distance
    must pass the camera's near plane (named as the scene's key)."""
    with pytest.raises(ConfigError, match=r"csm.max_distance: must be greater than camera.near"):
        config(csm={"max_distance": 0.05})
    assert config(csm={"max_distance": 0.2}).csm.max_distance == 0.2


def test_without_its_registry_line_the_section_is_an_unknown_key():
    with pytest.raises(ConfigError, match="toy: unknown key"):
        config(toy={"brightness": 0.5})


def test_a_new_method_is_compared_and_recorded_with_no_other_change(ctx, toy_registered):
    sc = scene(objects=[{"primitive": "plane", "size": [20.0, 20.0]},
                        {"primitive": "box", "extents": [2.0, 1.0, 2.0], "translate": [0, 2, 0]}],
               cvcts={"cascade_size": 32.0})
    result = compare_scene(sc, soft_rays=0)
    assert list(result.runs) == ["cvcts", "csm", "toy"]
    toy = result.metrics["toy"]
    assert toy["false_shadow"] == 0 and toy["false_lit"] == pytest.approx(toy["reference_shadowed"])
    assert toy["reference_shadowed"] > 0.01
    rows = {r.method: r.row() for r in result.records}
    assert rows["toy"]["method_label"] == "Unshadowed" and rows["toy"]["toy.brightness"] == 1.0
    assert "nothing_ms_mean" in rows["toy"]
    assert rows["toy"]["metric.iou"] == 0.0
    assert rows["cvcts"]["metric.iou"] > 0.5 and rows["csm"]["metric.iou"] > 0.5
    assert {r["preset"] for r in rows.values()} == {"optimized"}
    assert {r["render.preset"] for r in rows.values()} == {"optimized"}


def test_timing_columns_are_statistics_over_frames_without_rejected_ones():
    frames = [{"a_ms": 1.0, "b_ms": None}, {"a_ms": 2.0, "b_ms": None}, {"a_ms": 6.0, "b_ms": 4.0}]
    cols = timing_columns(frames)
    assert cols["a_ms_mean"] == 3.0 and cols["a_ms_median"] == 2.0
    assert cols["a_ms_p95"] == pytest.approx(5.6)   # numpy's linear percentile of [1, 2, 6]
    assert cols["a_ms_std"] == pytest.approx((14 / 3) ** 0.5)
    assert cols["b_ms_mean"] == 4.0 and cols["b_ms_std"] == 0.0


def test_point_key_changes_with_any_setting_and_nothing_else():
    base = {"cvcts.cascade_resolution": 64, "render.width": 32}
    k = point_key("abc", "cvcts", base)
    assert k == point_key("abc", "cvcts", dict(reversed(list(base.items()))))
    assert k != point_key("abc", "cvcts", {**base, "render.width": 33})
    assert k != point_key("abd", "cvcts", base)
    assert k != point_key("abc", "csm", base)


def test_a_setting_added_later_keeps_the_earlier_points_keys():
    """A record written before ``cvcts.tracer`` existed measured the cone: the same point with
    tracer "cone" keeps its key (a resumed sweep does not measure it again); "dda" is another
    point. The twin: any other new key changes it."""
    base = {"cvcts.cascade_resolution": 64, "render.width": 32}
    k = point_key("abc", "cvcts", base)
    assert added_settings()["cvcts.tracer"] == "cone"
    assert k == point_key("abc", "cvcts", {**base, "cvcts.tracer": "cone"})
    assert k != point_key("abc", "cvcts", {**base, "cvcts.tracer": "dda"})
    assert k != point_key("abc", "cvcts", {**base, "cvcts.some_new_key": "cone"})


def _record(**kw):
    fields = dict(record_id="x", status="ok", command="test", provenance=provenance(None),
                  scene="s", scene_file="s.toml", scene_sha256="h", width_px=2, height_px=2,
                  triangles=1, vertices=3, objects=1, method="cvcts", method_label="CVCTS",
                  settings={"cvcts.cascade_resolution": 64, "camera.position": (1.0, 2.0, 3.0)},
                  timings={"voxelization_ms_mean": 1.5}, metrics={"metric.iou": 0.9})
    fields.update(kw)
    return RunRecord(**fields)


def test_a_record_row_is_flat_scalars():
    row = _record().row()
    assert all(v is None or isinstance(v, (str, int, float, bool)) for v in row.values()), row
    assert row["camera.position"] == "[1.0,2.0,3.0]" and row["metric.iou"] == 0.9
    for key in ("project_version", "git_revision", "gl_renderer", "cpu", "host", "utc_time",
                "timings_meaningful"):
        assert key in row
    with pytest.raises(ValueError, match="status"):
        _record(status="maybe")


def test_record_files_read_back_with_pandas(tmp_path):
    pd = pytest.importorskip("pandas")
    rows = [_record(record_id=str(i)).row() for i in range(3)]
    for row in rows:
        append_record(tmp_path / "r.jsonl", row)
    write_csv(rows, tmp_path / "r.csv")
    a = pd.read_json(tmp_path / "r.jsonl", lines=True)
    b = pd.read_csv(tmp_path / "r.csv")
    assert len(a) == len(b) == 3
    assert a["metric.iou"].tolist() == b["metric.iou"].tolist() == [0.9] * 3
    assert a["cvcts.cascade_resolution"].dtype.kind == "i"


def test_a_line_cut_short_by_a_kill_is_dropped_by_readers_and_by_the_next_append(tmp_path):
    path = tmp_path / "r.jsonl"
    append_record(path, _record(record_id="a").row())
    with open(path, "ab") as fh:
        fh.write(b'{"record_id": "b", "sta')       # the kill came mid-write
    assert [r["record_id"] for r in read_records(path)] == ["a"]
    append_record(path, _record(record_id="c").row())
    assert [r["record_id"] for r in read_records(path)] == ["a", "c"]
    assert path.read_bytes().count(b"\n") == 2
    # the twin: a damaged line that is not the last is an error, not skipped
    path.write_bytes(path.read_bytes().replace(b'"c"', b'"c'))
    with pytest.raises(Exception, match="line 2"):
        read_records(path)


def _git(cwd, *args):
    subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                   env={"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
                        "GIT_COMMITTER_EMAIL": "t@t", "PATH": "/usr/bin:/bin"})


def _revision_seen_from(package_parent):
    code = ("import sys; sys.path.insert(0, sys.argv[1]); "
            "from cvcts_eval.records import git_revision; print(git_revision())")
    env = {"PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code, str(package_parent)], capture_output=True,
                         text=True, env=env, check=True)
    return out.stdout.strip()


def test_git_revision_is_never_that_of_a_repository_the_copy_sits_inside(tmp_path):
    outer = tmp_path / "outer"
    copy = outer / "vendored" / "cvcts_eval_copy"
    shutil.copytree(ROOT / "cvcts_eval", copy / "cvcts_eval",
                    ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "pyproject.toml").write_text("")
    _git(outer.parent, "init", "-q", str(outer))
    _git(outer, "add", "-A")
    _git(outer, "commit", "-qm", "outer")
    assert _revision_seen_from(copy) == "None"
    # the twin: the same copy as its own repository records its revision
    _git(copy, "init", "-q")
    _git(copy, "add", "-A")
    _git(copy, "commit", "-qm", "own")
    own = _revision_seen_from(copy)
    assert own not in ("None", "") and len(own) >= 7


def test_run_point_joins_time_and_error_in_one_row(ctx, tmp_path):
    overrides = ("render.width=48", "render.height=48", "cvcts.cascade_resolution=32",
                 "timing.frames=2", "timing.warmup=0", "timing.repeats=1")
    spec = prepare_point(DRAGON, "cvcts", overrides, soft_rays=0)
    row = run_point(spec, soft_rays=0, images_dir=tmp_path / "img", extras={"grid": "g"})
    assert row["record_id"] == spec.record_id and row["status"] == "ok" and row["grid"] == "g"
    assert 0 < row["metric.iou"] <= 1 and row["frames_timed"] == 2
    assert row["cvcts.cascade_resolution"] == 32 and row["render.width"] == 48
    assert row["reference.gbuffer_agree_fraction"] > 0.99
    assert {p.name for p in (tmp_path / "img").iterdir()} >= {
        "image_cvcts.png", "shadow_cvcts.png", "image_reference.png", "shadow_reference.png",
        "diff_cvcts.png", "diff_legend.png", "cascade_samples.png", "ray_distance.png"}
    # one sky in both shadow pictures: the reference's no-geometry pixels are drawn as the
    # method's, not as lit (white)
    mine, truth = (np.asarray(Image.open(tmp_path / "img" / f"shadow_{w}.png"))
                   for w in ("cvcts", "reference"))
    sky = np.all(mine == shadow_image(np.full((1, 1), np.nan))[0, 0], axis=-1)
    assert 0 < sky.sum() < sky.size
    np.testing.assert_array_equal(truth[sky], mine[sky])
    assert not np.all(truth[sky] == 255)
    json.dumps(row)
    # another setting is another point; the same setting is the same point
    assert prepare_point(DRAGON, "cvcts", overrides, soft_rays=0).record_id == spec.record_id
    other = prepare_point(DRAGON, "cvcts", overrides[:2] + ("cvcts.cascade_resolution=64",),
                          soft_rays=0)
    assert other.record_id != spec.record_id
    # the reference it is scored against is part of the point: more soft rays, another point
    assert prepare_point(DRAGON, "cvcts", overrides, soft_rays=4).record_id != spec.record_id
    with pytest.raises(RuntimeError, match="record id changed"):   # and a mismatch is caught
        run_point(spec, soft_rays=4)


def test_a_csm_point_does_not_depend_on_cvcts_settings(ctx):
    """CSM's shadow distance, the evaluation band and the soft reference are the scene's, not
    CVCTS's: sweeping CVCTS settings, its cone's aperture included, must not change (or
    re-identify) a CSM point (issue 26: the soft reference is the light's own cone). The twin:
    the light's size, which the soft reference is traced from, does re-identify it."""
    base = ["render.width=64", "render.height=64", "csm.resolution=512", "timing.frames=1",
            "timing.warmup=0"]
    moved = base + ["cvcts.cascade_size=64", "cvcts.cascade_count=2"]
    a, b = (prepare_point(ROOT / "scenes" / "box_plane.toml", "csm", o, soft_rays=0)
            for o in (base, moved))
    assert a.record_id == b.record_id
    ma, mb = (compare_scene(load_scene(ROOT / "scenes" / "box_plane.toml", o), soft_rays=0,
                            methods=["csm"]).metrics["csm"] for o in (base, moved))
    for key in ("mismatch", "iou", "mismatch_away_from_edges", "edge_band_world"):
        assert ma[key] == mb[key], key
    c = prepare_point(ROOT / "scenes" / "box_plane.toml", "csm",
                      base + ["cvcts.cone_aperture_deg=6"], soft_rays=0)
    assert c.record_id == a.record_id
    d = prepare_point(ROOT / "scenes" / "box_plane.toml", "csm",
                      base + ["light.angular_diameter_deg=2"], soft_rays=0)
    assert d.record_id != a.record_id
    sa, sc_ = (compare_scene(load_scene(ROOT / "scenes" / "box_plane.toml", o), soft_rays=4,
                             methods=["csm"]) for o in (base, base + ["cvcts.cone_aperture_deg=6"]))
    np.testing.assert_array_equal(sa.reference.soft, sc_.reference.soft)


def test_methods_in_one_frame_give_what_each_gives_alone(ctx):
    """No GL state leaks between methods sharing a frame: every shadow buffer equals the one the
    method renders in frames of its own, in either order."""
    sc = scene(objects=[{"primitive": "plane", "size": [20.0, 20.0]},
                        {"primitive": "box", "extents": [2.0, 1.0, 2.0], "translate": [0, 2, 0]}],
               cvcts={"cascade_size": 32.0, "voxelization": "conservative"})

    def shadows(names):
        r = FrameRenderer(sc, names, ctx)
        try:
            r.frame()
            return {n: (r.read(n)["shadow"], r.read(n)["image"]) for n in names}
        finally:
            r.release()

    alone = {**shadows(("cvcts",)), **shadows(("csm",))}
    for order in (("cvcts", "csm"), ("csm", "cvcts")):
        together = shadows(order)
        for name in order:
            np.testing.assert_array_equal(together[name][0], alone[name][0])
            np.testing.assert_array_equal(together[name][1], alone[name][1])
    assert np.nanmax(alone["cvcts"][0]) > 0.5 and np.nanmax(alone["csm"][0]) > 0.5


def test_a_new_method_is_swept_and_reported_with_no_other_change(ctx, toy_registered, tmp_path):
    """The toy method's registry line is all it takes: a grid sweeps it, its records hold its
    own settings and label, and the report draws it beside the others."""
    grid = tmp_path / "toy.toml"
    grid.write_text('name = "toy"\nprotocol = "quick"\nmethods = ["cvcts", "toy"]\n'
                    '[cvcts]\ncascade_resolution = [32]\n[toy]\nbrightness = [1.0, 0.5]\n'
                    '[fixed]\n"render.width" = 64\n"render.height" = 64\n')
    summary = run_sweep([ROOT / "scenes" / "box_plane.toml"], grid, tmp_path / "sweep",
                        quick=True, progress=False, images="none", voxel_truth=False,
                        soft_rays=0)
    assert summary.failed == 0
    # the scenes kept from prepare to run and the last shared frame go with the sweep
    assert not points._CARRIED.scenes and not compare._LAST_FRAME
    rows = [json.loads(line) for line in
            (tmp_path / "sweep" / "records.jsonl").read_text().splitlines()]
    toys = [r for r in rows if r["method"] == "toy"]
    assert sorted(r["toy.brightness"] for r in toys) == [0.5, 1.0]
    assert {r["method_label"] for r in toys} == {"Unshadowed"} and len(rows) == 3
    build_report([str(tmp_path / "sweep")], tmp_path / "report")
    page = (tmp_path / "report" / "index.md").read_text()
    assert "Unshadowed" in page and "CVCTS" in page
