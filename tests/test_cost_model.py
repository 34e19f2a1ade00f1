"""reports/work/cost_model.py's fit (issue 25): a least-squares time against work counts with
its R² and leave-one-out error, and the pass variants it keeps apart."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from _scenes import ROOT

_spec = importlib.util.spec_from_file_location("cost_model", ROOT / "reports" / "work" /
                                               "cost_model.py")
cost_model = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cost_model)


def test_an_exact_line_fits_with_no_error_and_noise_is_left_out_honestly():
    x = np.array([[1e6], [2e6], [4e6], [8e6]])
    y = 0.5 + 2e-7 * x[:, 0]
    exact = cost_model.fit(x, y)
    assert np.allclose(exact["coefficients"], [0.5, 2e-7]) and exact["points"] == 4
    assert exact["r2"] == pytest.approx(1.0) and exact["loo_rms_ms"] < 1e-9
    # the twin: noise leaves R² below 1 and a leave-one-out error above the fit's residuals
    noisy = cost_model.fit(x, y + np.array([0.1, -0.1, 0.1, -0.1]))
    assert noisy["r2"] < 1.0 and noisy["loo_rms_ms"] > 0.1
    # counts that never vary give no R² (the fit is the mean; it says nothing of growth)
    flat = cost_model.fit(np.array([[5.0], [5.0], [5.0]]), np.array([1.0, 1.1, 0.9]))
    assert flat["r2"] is None


def test_pass_variants_are_fitted_apart():
    v = cost_model.variant
    raster = {"cvcts.voxelization": "raster", "cvcts.voxel_format": "r8", "cvcts.clear": "compute"}
    assert v("voxelization_ms", raster) != v("voxelization_ms", {**raster,
                                                                "cvcts.voxel_format": "bricks"})
    assert v("cone_tracing_ms", {"cvcts.cone_trace_shader": "fragment"}) != \
        v("cone_tracing_ms", {"cvcts.cone_trace_shader": "compute"})
    # a record's settings as overrides, with what its revision did for the settings added since
    row = {"method": "cvcts", "cvcts.cascade_resolution": 64, "cvcts.max_distance": None,
           "point": "cvcts.cascade_resolution=64", "render.width": 720, "render.height": 720}
    overrides = cost_model.overrides_of(row)
    assert "cvcts.cascade_resolution=64" in overrides and "cvcts.light_bias_voxels=0.0" in overrides
    assert not any(o.startswith("cvcts.max_distance") for o in overrides)   # the scene's auto
