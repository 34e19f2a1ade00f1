"""The cost model (issue 25; cvcts_eval/report/cost_model.py, fitted by
reports/work/cost_model.py): a least-squares time against work counts with its R² and
leave-one-out error, the pass variants it keeps apart, and its predictions in the report,
labelled as predictions."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
from _scenes import ROOT
from test_report import record, write_sweep

from cvcts_eval import report
from cvcts_eval.cli import main
from cvcts_eval.errors import CvctsError
from cvcts_eval.report import cost_model as model

_spec = importlib.util.spec_from_file_location("cost_model_script", ROOT / "reports" / "work" /
                                               "cost_model.py")
script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(script)


def test_an_exact_line_fits_with_no_error_and_noise_is_left_out_honestly():
    x = np.array([[1e6], [2e6], [4e6], [8e6]])
    y = 0.5 + 2e-7 * x[:, 0]
    exact = model.fit(x, y)
    assert np.allclose(exact["coefficients"], [0.5, 2e-7]) and exact["points"] == 4
    assert exact["r2"] == pytest.approx(1.0) and exact["loo_rms_ms"] < 1e-9
    # the twin: noise leaves R² below 1 and a leave-one-out error above the fit's residuals
    noisy = model.fit(x, y + np.array([0.1, -0.1, 0.1, -0.1]))
    assert noisy["r2"] < 1.0 and noisy["loo_rms_ms"] > 0.1
    # counts that never vary give no R² (the fit is the mean; it says nothing of growth)
    flat = model.fit(np.array([[5.0], [5.0], [5.0]]), np.array([1.0, 1.1, 0.9]))
    assert flat["r2"] is None


def test_pass_variants_are_fitted_apart_and_records_are_recounted_as_they_ran():
    v = model.variant
    raster = {"cvcts.voxelization": "raster", "cvcts.voxel_format": "r8", "cvcts.clear": "compute"}
    assert v("voxelization_ms", raster) != v("voxelization_ms", {**raster,
                                                                "cvcts.voxel_format": "bricks"})
    assert v("cone_tracing_ms", {"cvcts.cone_trace_shader": "fragment"}) != \
        v("cone_tracing_ms", {"cvcts.cone_trace_shader": "compute"})
    assert model.figures_of("cvcts") == ["voxelization_ms", "cone_tracing_ms",
                                         "deferred_rendering_ms"]
    # a record's settings as overrides, with what its revision did for the settings added since
    row = {"method": "cvcts", "cvcts.cascade_resolution": 64, "cvcts.max_distance": None,
           "point": "cvcts.cascade_resolution=64", "render.width": 720, "render.height": 720}
    overrides = script.overrides_of(row)
    assert "cvcts.cascade_resolution=64" in overrides and "cvcts.light_bias_voxels=0.0" in overrides
    assert not any(o.startswith("cvcts.max_distance") for o in overrides)   # the scene's auto


def test_the_bricks_cone_is_fitted_on_its_samples_and_its_caches_are_a_variant():
    """The sparse bricks' cone does no texture fetch: its time is fitted against its samples
    (the DDA's against its cells, the bricks' voxelizer against triangles and stores), and the
    tracer without its read caches is a variant of its own. The twin: the r8 cone keeps its
    fetches, and a model of the bricks cone predicts nothing for counts without samples."""
    bricks = {"cvcts.cone_trace_shader": "compute", "cvcts.voxel_format": "bricks",
              "cvcts.tracer": "cone", "cvcts.read_caches": True}
    var = model.variant("cone_tracing_ms", bricks)
    assert model.features_of("cone_tracing_ms", var) == ("cvcts.cone.samples",)
    cone = ("cone_tracing_ms",)
    assert model.features_of(*cone, ("compute", "bricks", "dda")) == ("cvcts.cone.cells",)
    assert model.features_of(*cone, ("compute", "r8", "cone")) == ("cvcts.cone.fetches",)
    assert model.features_of("voxelization_ms", ("raster", "bricks", "compute")) == (
        "cvcts.voxelize.triangles", "cvcts.voxelize.stores")
    assert model.variant("cone_tracing_ms", {**bricks, "cvcts.read_caches": False}) != var
    models = {("cone_tracing_ms", var): {"coefficients": [0.5, 3e-8], "loo_rms_ms": 0.2}}
    got = model.predict(models, "cone_tracing_ms", {"cvcts.cone.samples": 4e8}, bricks)
    assert got[0] == pytest.approx(12.5)
    assert model.predict(models, "cone_tracing_ms", {"cvcts.cone.fetches": 4e8}, bricks) is None
    assert model.features_of(*cone, ("compute", "r1", "cone")) == ("cvcts.cone.samples",)


def test_a_model_fitted_on_other_counts_is_refused(tmp_path):
    """A model file whose bricks voxelizer was fitted on the clear's words (as every voxelizer
    was before the bricks had counts of their own) is one error naming the key; the same model
    with today's counts loads."""
    entry = {"figure": "voxelization_ms", "variant": ["raster", "bricks", "compute"],
             "coefficients": [0.1, 1e-6, 1e-9], "loo_rms_ms": 0.2}
    path = tmp_path / "m.json"
    path.write_text(json.dumps({"models": [
        {**entry, "features": ["cvcts.voxelize.triangles", "cvcts.clear.words"]}]}))
    with pytest.raises(CvctsError, match=r"models\[0\]\.features: fitted on"):
        model.load_cost_model(path)
    path.write_text(json.dumps({"models": [
        {**entry, "features": ["cvcts.voxelize.triangles", "cvcts.voxelize.stores"]}]}))
    assert len(model.load_cost_model(path).models) == 1


def _model_file(tmp_path):
    path = tmp_path / "model.json"
    path.write_text(json.dumps({"card": "NVIDIA H100", "records_revision": "abc1234", "models": [
        {"figure": "cone_tracing_ms", "variant": ["compute", "r8", "cone"],
         "coefficients": [0.1, 1e-8], "loo_rms_ms": 0.03},
        {"figure": "deferred_rendering_ms", "variant": ["raster"], "coefficients": [0.7, 2e-6],
         "loo_rms_ms": 0.05}]}))
    return path


def _counted(fmt):
    return record("cvcts", {"cascade_resolution": 512, "voxel_format": fmt}, **{
        "cvcts.cone_trace_shader": "compute", "cvcts.tracer": "cone",
        "render.gbuffer": "raster", "work.cvcts.cone.fetches": 50_000_000,
        "work.gbuffer.triangles": 77330, "work.cvcts.cone.traced": 100_000,
        "work.cvcts.cone.reads_per_traced": 500.0})


def test_the_report_shows_predictions_labelled_and_no_prediction_for_untimed_variants(tmp_path):
    rows = [_counted("r8"), _counted("bricks")]
    out = report.build_report([write_sweep(tmp_path / "s", rows)], tmp_path / "r",
                              cost_model=_model_file(tmp_path))
    section = out.read_text().split('<h2 id="work">')[1].split("<h2")[0]
    assert "predictions, not measurements" in section and "NVIDIA H100, revision abc1234" in section
    assert "<th>predicted cone tracing ms</th>" in section
    assert "0.60 ± 0.03" in section            # 0.1 + 1e-8 x 50 M fetches, r8 (fitted)
    assert '<td class="num">no prediction</td>' in section   # bricks: never timed
    assert "0.85 ± 0.05" in section             # the G-buffer: 0.7 + 2e-6 x 77,330
    # the twin: without a model, no predicted column
    plain = report.build_report([write_sweep(tmp_path / "t", rows)], tmp_path / "q")
    assert "predicted" not in plain.read_text().split('<h2 id="work">')[1].split("<h2")[0]


def test_a_bad_model_file_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"models": [{"figure": "cone_tracing_ms", "variant": []}]}))
    with pytest.raises(CvctsError, match=r"models\[0\]"):
        model.load_cost_model(bad)
    sweep = write_sweep(tmp_path / "s", [_counted("r8")])
    assert main(["report", str(sweep), "--out", str(tmp_path / "r"), "--cost-model",
                 str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.json" in err[0] and not (tmp_path / "r").exists()
