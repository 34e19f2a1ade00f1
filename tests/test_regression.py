"""The regression suite: every scene's error figures against its golden file in reference/golden/.

Run ``pytest tests/test_regression.py --regenerate-references`` to rewrite the golden files on
purpose (and commit them with a note of why). On a failure, diff images are written to
``reports/regression-failures/<scene>/``.
"""

from __future__ import annotations

import json

import pytest

from cvcts_eval.regression import (TOLERANCES, WORK_SCENE, check_against_golden, check_work,
                                   figures_for, golden_path, work_figures, work_golden_path,
                                   write_golden, write_work_golden)

from _scenes import ROOT

SCENES = sorted((ROOT / "scenes").glob("*.toml"))


def write_failure_images(scene_path, result, root=ROOT / "reports" / "regression-failures"):
    from cvcts_eval.compare import diff_writers
    from cvcts_eval.images import side_by_side
    from cvcts_eval.methods import method_label

    folder = root / scene_path.stem
    folder.mkdir(parents=True, exist_ok=True)
    _, diffs = diff_writers(result)
    panels = {"Embree (hard)": result.reference.image}
    panels.update({f"diff {method_label(name)}": d for name, d in diffs.items()})
    side_by_side(panels, folder / "diff.png", title=f"regression failure: {scene_path.name}")
    return folder


@pytest.mark.slow
@pytest.mark.parametrize("scene_path", SCENES, ids=[p.stem for p in SCENES])
def test_errors_do_not_grow_past_their_golden_tolerance(ctx, scene_path, regenerate_references):
    figures, result = figures_for(scene_path)
    golden_file = golden_path(scene_path)
    if regenerate_references:
        write_golden(scene_path, figures)
        return
    assert golden_file.is_file(), (f"golden file {golden_file} is missing: run pytest "
                                   "tests/test_regression.py --regenerate-references")
    golden = json.loads(golden_file.read_text())
    problems = check_against_golden(figures, golden)
    if problems:
        folder = write_failure_images(scene_path, result)
        pytest.fail(f"{scene_path.name}: " + "; ".join(problems) + f" (diff images in {folder})")


def test_the_check_fails_when_an_error_grows():
    """The discriminating twin of the regression test, on made-up figures."""
    golden = {"renderer": "r", "reference_mask_sha256": "a", "reference_shadowed_pixels": 10,
              "methods": {"cvcts": {k: 0.1 for k in TOLERANCES}, "csm": {"applies": False}}}
    same = json.loads(json.dumps(golden))
    assert check_against_golden(same, golden) == []
    worse = json.loads(json.dumps(golden))
    worse["methods"]["cvcts"]["false_lit"] = 0.1 + 2 * TOLERANCES["false_lit"][1]
    worse["methods"]["cvcts"]["iou"] = 0.1 - 2 * TOLERANCES["iou"][1]
    problems = check_against_golden(worse, golden)
    assert len(problems) == 2 and "false_lit" in problems[0] and "iou" in problems[1]
    better = json.loads(json.dumps(golden))
    better["methods"]["cvcts"]["mismatch"] = 0.0
    assert check_against_golden(better, golden) == []
    moved = json.loads(json.dumps(golden))
    moved["reference_mask_sha256"] = "b"
    assert "reference mask changed" in check_against_golden(moved, golden)[0]
    moved["renderer"] = "another"   # on another renderer the checksum is not compared
    assert check_against_golden(moved, golden) == []


@pytest.mark.slow
def test_work_does_not_grow_past_its_golden(ctx, regenerate_references):
    """The default scene's work counts at both methods' defaults, CVCTS's cone and the thesis
    preset: a change that makes a pass do more work fails here, on any renderer (issue 25)."""
    figures = work_figures(ROOT / "scenes" / WORK_SCENE)
    if regenerate_references:
        write_work_golden(figures)
        return
    golden_file = work_golden_path()
    assert golden_file.is_file(), (f"golden file {golden_file} is missing: run pytest "
                                   "tests/test_regression.py --regenerate-references")
    golden = json.loads(golden_file.read_text())
    assert golden["points"]["defaults"]["cvcts"]["cvcts.cone.cells"] > 0       # the DDA
    assert golden["points"]["defaults"]["cvcts"]["cvcts.voxelize.surface"] > 0
    assert golden["points"]["cone"]["cvcts"]["cvcts.cone.samples"] > 0
    problems = check_work(figures, golden)
    assert not problems, "work grew: " + "; ".join(problems)


def test_the_work_check_fails_when_a_count_grows():
    """The discriminating twin of the work golden, on made-up counts."""
    golden = {"points": {"defaults": {"cvcts": {"cvcts.cone.samples": 1000, "cvcts.x": 0}}}}
    same = json.loads(json.dumps(golden))
    assert check_work(same, golden) == []
    worse = json.loads(json.dumps(golden))
    worse["points"]["defaults"]["cvcts"]["cvcts.cone.samples"] = 2000
    problems = check_work(worse, golden)
    assert len(problems) == 1 and "cvcts.cone.samples: 2,000, golden 1,000" in problems[0]
    better = json.loads(json.dumps(golden))
    better["points"]["defaults"]["cvcts"]["cvcts.cone.samples"] = 500
    assert check_work(better, golden) == []
    # the tolerance, 2 % and 2 counts: 1,022 passes, 1,023 fails
    for value, fails in ((1022, False), (1023, True)):
        near = json.loads(json.dumps(golden))
        near["points"]["defaults"]["cvcts"]["cvcts.cone.samples"] = value
        assert bool(check_work(near, golden)) is fails, value
    gone = {"points": {"defaults": {"cvcts": {"cvcts.x": 0}}}}
    assert "missing" in check_work(gone, golden)[0]


def test_a_failure_writes_its_diff_images(ctx, tmp_path):
    from cvcts_eval.compare import compare_scene

    from _scenes import scene

    sc = scene(objects=[{"primitive": "plane", "size": [20.0, 20.0]},
                        {"primitive": "box", "extents": [1.0, 1.0, 1.0], "translate": [0, 2, 0]}])
    folder = write_failure_images(ROOT / "scenes" / "x.toml", compare_scene(sc, soft_rays=0),
                                  root=tmp_path)
    from PIL import Image

    with Image.open(folder / "diff.png") as image:
        assert image.size[0] > 3 * 64


def test_every_scene_has_a_golden_file():
    missing = [p.name for p in SCENES if not golden_path(p).is_file()]
    assert not missing, f"no golden figures for {missing}: run --regenerate-references"
