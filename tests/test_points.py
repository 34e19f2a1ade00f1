"""One measured point (:mod:`cvcts_eval.points`): the scene built once, the record id computed
once, and points of one scene sharing one G-buffer's reference with rows unchanged."""

from __future__ import annotations

import json
import math
import pickle

import numpy as np
import pytest

import cvcts_eval.compare as compare
import cvcts_eval.points as points
import cvcts_eval.sweep.run as sweep_run
from cvcts_eval.cli import main as cli_main
from cvcts_eval.compare import Reference, forget_shared, shared_reference

from _scenes import ROOT

BOX = ROOT / "scenes" / "box_plane.toml"
SMALL = ("render.width=48", "render.height=48", "timing.frames=1", "timing.warmup=0",
         "timing.repeats=1")
#: Three points of one scene that differ only in method settings (two methods).
POINTS = [("cvcts", ("cvcts.cascade_resolution=32",)), ("cvcts", ("cvcts.cascade_resolution=64",)),
          ("csm", ("csm.resolution=512",))]


@pytest.fixture
def traces(monkeypatch):
    """Counts the references traced (each one: Embree's shadow rays and primary-ray check)."""
    calls = []
    real = compare.trace_reference

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(compare, "trace_reference", counting)
    return calls


def _rows(tmp_path, share: bool, soft_rays: int = 2) -> list[dict]:
    rows = []
    for i, (method, own) in enumerate(POINTS):
        spec = points.prepare_point(BOX, method, SMALL + own, soft_rays=soft_rays)
        rows.append(points.run_point(spec, soft_rays=soft_rays, share_gbuffer=share,
                                     images_dir=tmp_path / f"{share}{i}"))
    return rows


def _scores(row: dict) -> dict:
    """The record id and every metric column but wall times."""
    return {k: v for k, v in row.items()
            if k == "record_id" or (k.startswith("metric.") and not k.endswith("_seconds"))}


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a)
                      and math.isnan(b))


def test_points_of_one_scene_share_one_reference_and_score_the_same(ctx, tmp_path, traces):
    shared = _rows(tmp_path, share=True)
    assert len(traces) == 1                       # one reference for the three points
    assert [r["reference.hard_traced"] for r in shared[1:]] == [False, False]
    assert [r["reference.soft_traced"] for r in shared[1:]] == [False, False]
    forget_shared()
    alone = _rows(tmp_path, share=False)
    assert len(traces) == 1 + 3                   # the twin: one reference a point
    for a, b in zip(shared, alone):
        assert set(a) == set(b)                   # the same columns
        sa, sb = _scores(a), _scores(b)
        assert len(sa) > 20 and sa.keys() == sb.keys()
        assert all(_same(sa[k], sb[k]) for k in sa), {k: (sa[k], sb[k]) for k in sa
                                                      if not _same(sa[k], sb[k])}
    for i in range(len(POINTS)):                  # and the same images
        for f in (tmp_path / f"True{i}").iterdir():
            assert f.read_bytes() == (tmp_path / f"False{i}" / f.name).read_bytes(), f.name


def test_another_light_is_another_reference(ctx, tmp_path, traces):
    for light in ([0.3, 1.0, 0.2], [-0.3, 1.0, 0.2]):
        spec = points.prepare_point(BOX, "csm", SMALL + (f"light.direction={light}",),
                                    soft_rays=0)
        points.run_point(spec, soft_rays=0)
    assert len(traces) == 2


def test_a_prepared_scene_is_built_once_and_a_worker_checks_its_id(ctx, monkeypatch):
    loads = []
    real = points.load_scene
    monkeypatch.setattr(points, "load_scene", lambda *a: loads.append(a) or real(*a))
    spec = points.prepare_point(BOX, "csm", SMALL, soft_rays=0)
    row = points.run_point(spec, soft_rays=0)
    assert len(loads) == 1 and row["record_id"] == spec.record_id
    # a Dask worker gets the spec alone (it pickles without the scene) and builds it again
    moved = pickle.loads(pickle.dumps(spec))
    assert moved == spec and len(pickle.dumps(spec)) < 2000
    assert points.run_point(moved, soft_rays=0)["record_id"] == spec.record_id
    assert len(loads) == 2
    with pytest.raises(RuntimeError, match="record id changed"):   # another reference: caught
        points.run_point(moved, soft_rays=1)


def test_scenes_past_the_budget_are_built_again(monkeypatch):
    monkeypatch.setattr(points, "CARRY_MAX_TRIANGLES", 0)
    spec = points.prepare_point(BOX, "csm", SMALL, soft_rays=0)
    assert points._CARRIED.scenes == {} and points._CARRIED.triangles == 0
    monkeypatch.setattr(points, "CARRY_MAX_TRIANGLES", 10**9)
    points.prepare_point(BOX, "csm", SMALL, soft_rays=0)
    points.prepare_point(BOX, "csm", SMALL, soft_rays=0)   # the same point: kept once
    assert list(points._CARRIED.scenes) == [(spec, 0)] and points._CARRIED.triangles > 0


# --- the shared reference without GL: only the same key and the same bits reuse it

def _gbuffer(value=0.0):
    position = np.full((4, 4, 3), 1.0, np.float32)
    position[0, 0] = value
    return {"position": position, "normal": np.zeros((4, 4, 3), np.float32)}


def _reference():
    hard = np.zeros((4, 4), np.uint8)
    summary = {"seconds_including_cache": 1.0, "soft_seconds_including_cache": None,
               "hard_traced": True, "soft_traced": None, "rays_per_second": 5.0}
    return Reference(hard, None, np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4, 3)),
                     {"disagree_mask": np.zeros((4, 4), bool)}, summary,
                     {"ground": np.ones((4, 4), bool)})


def test_the_shared_reference_needs_the_same_key_and_the_same_bits(monkeypatch):
    traced = []
    monkeypatch.setattr(compare, "trace_reference",
                        lambda scene, gbuffer, soft_rays: traced.append(1) or _reference())
    first = shared_reference(None, _gbuffer(), soft_rays=0, key="a")
    assert first.summary["hard_traced"] is True and len(traced) == 1
    assert not first.hard.flags.writeable                # what the next point gets is kept
    again = shared_reference(None, _gbuffer(), soft_rays=0, key="a")
    assert len(traced) == 1 and again.hard is first.hard
    assert again.summary["hard_traced"] is False and again.summary["rays_per_second"] is None
    assert first.summary["hard_traced"] is True          # the first frame's summary unchanged
    # each step's count, so that two wrong rules cannot cancel out (array_equal would reuse
    # -0.0 and retrace NaN: the same total)
    shared_reference(None, _gbuffer(), soft_rays=0, key="b")          # another scene
    assert len(traced) == 2
    shared_reference(None, _gbuffer(-0.0), soft_rays=0, key="b")      # one bit differs
    assert len(traced) == 3
    shared_reference(None, _gbuffer(np.nan), soft_rays=0, key="b")
    assert len(traced) == 4
    shared_reference(None, _gbuffer(np.nan), soft_rays=0, key="b")    # NaN is NaN: reused
    assert len(traced) == 4
    gb = _gbuffer(np.nan)
    gb["albedo"] = np.zeros((4, 4, 3), np.uint8)
    shared_reference(None, gb, soft_rays=0, key="b")                  # another array
    assert len(traced) == 5


def test_the_sweep_switch_turns_sharing_off_with_the_same_records(ctx, tmp_path, traces):
    """``sweep --no-share-gbuffer``: one trace a point instead of one a scene, the same ids and
    scores; the twin (the default) traces once."""
    grid = tmp_path / "g.toml"
    grid.write_text('name = "g"\nprotocol = "quick"\nmethods = ["cvcts", "csm"]\n'
                    '[cvcts]\ncascade_resolution = [32, 64]\n[csm]\nresolution = [512]\n'
                    '[fixed]\n"render.width" = 48\n"render.height" = 48\n')
    runs = {}
    for share in (True, False):
        args = ["sweep", str(BOX), "--grid", str(grid), "--out", str(tmp_path / f"s{share}"),
                "--quick", "--quiet", "--images", "none", "--soft-rays", "2",
                "--no-voxel-truth", *([] if share else ["--no-share-gbuffer"])]
        before = len(traces)
        assert cli_main(args) == 0
        runs[share] = (len(traces) - before,
                       [json.loads(line) for line in
                        (tmp_path / f"s{share}" / "records.jsonl").read_text().splitlines()])
    assert runs[True][0] == 1 and runs[False][0] == 3
    assert len(runs[True][1]) == len(runs[False][1]) == 3
    for a, b in zip(runs[True][1], runs[False][1]):   # NaN-aware, as the first test compares
        sa, sb = _scores(a), _scores(b)
        assert sa.keys() == sb.keys() and all(_same(sa[k], sb[k]) for k in sa)


def test_a_sweep_frees_the_shared_frame_and_the_kept_scenes(ctx, tmp_path, monkeypatch):
    """At its end a sweep drops the last shared frame and the scenes kept from prepare to run;
    the twin (the sweep's release turned off) leaves the frame behind."""
    grid = tmp_path / "g.toml"
    grid.write_text('name = "g"\nprotocol = "quick"\nmethods = ["csm"]\n'
                    '[csm]\nresolution = [512, 1024]\n'
                    '[fixed]\n"render.width" = 48\n"render.height" = 48\n')
    args = ["sweep", str(BOX), "--grid", str(grid), "--quick", "--quiet", "--images", "none",
            "--soft-rays", "0", "--no-voxel-truth"]
    assert cli_main([*args, "--out", str(tmp_path / "a")]) == 0
    assert not compare._LAST_FRAME and not points._CARRIED.scenes
    monkeypatch.setattr(sweep_run, "forget_shared", lambda: None)
    assert cli_main([*args, "--out", str(tmp_path / "b")]) == 0
    assert compare._LAST_FRAME
