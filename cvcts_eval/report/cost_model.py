"""The cost model of the work counters (issue 25): each pass variant's GPU time against the work
it does (``[render] count_work``'s counts), fitted on GPU records, and its predictions for
records that counted their work. Predictions, never measurements: the report labels them so and
never plots them.

``reports/work/cost_model.py`` counts the work of GPU records' points and fits the model
(:func:`fit` per :func:`variant` and :data:`FEATURES`) into a JSON file that
:func:`load_cost_model` reads back (``cvcts-eval report --cost-model FILE``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CvctsError
from ..files import read_bytes

__all__ = ["FEATURES", "variant", "features_of", "fit", "CostModel", "load_cost_model",
           "predict"]

#: pass figure -> the counts its time is fitted against (a constant besides).
FEATURES = {
    "voxelization_ms": ("cvcts.voxelize.triangles", "cvcts.clear.words"),
    "cone_tracing_ms": ("cvcts.cone.fetches",),
    "deferred_rendering_ms": ("gbuffer.triangles",),
    "shadow_map_ms": ("csm.depth.texels", "csm.depth.triangles", "csm.depth.cleared"),
    "shading_ms": ("csm.shade.taps",),
}


def variant(figure: str, settings: Mapping) -> tuple:
    """What kind of work a pass does (from ``section.key`` settings): a time is fitted and
    predicted within one variant only. The sparse bricks' tracer without its read caches is a
    variant of its own (other instructions a sample: on the H100 12.08 ms against 13.16 with
    them, the same samples)."""
    get = settings.get
    if figure == "voxelization_ms":
        return (get("cvcts.voxelization"), get("cvcts.voxel_format"), get("cvcts.clear"))
    if figure == "cone_tracing_ms":
        out = (get("cvcts.cone_trace_shader"), get("cvcts.voxel_format"), get("cvcts.tracer"))
        if get("cvcts.voxel_format") == "bricks" and get("cvcts.read_caches") is False:
            out += ("no read caches",)
        return out
    if figure == "deferred_rendering_ms":
        return (get("render.gbuffer"),)
    if figure == "shadow_map_ms":
        return (get("csm.depth_pass"),)
    return (get("csm.filter"),)


def features_of(figure: str, var: Sequence) -> tuple[str, ...]:
    """The counts pass ``figure``'s time is fitted against in variant ``var``: :data:`FEATURES`,
    but for the variants whose work is another count. The cone through one-bit or sparse-brick
    voxels does no texture fetch: its time follows its samples (the H100 run of 2026-12-22: an
    instruction-bound 32 G samples/s, `reports/perf_log.md`), the DDA's its cells; the bricks'
    voxelizer stores bits by atomics, so its stores join its triangles."""
    var = tuple(var)
    if figure == "cone_tracing_ms" and len(var) > 2 and var[1] in ("r1", "bricks"):
        return ("cvcts.cone.cells",) if var[2] == "dda" else ("cvcts.cone.samples",)
    if figure == "voxelization_ms" and len(var) > 1 and var[1] == "bricks":
        return ("cvcts.voxelize.triangles", "cvcts.voxelize.stores")
    return FEATURES[figure]


def fit(x, y) -> dict:
    """Least squares of ``y`` (ms) against a constant and the columns of ``x``: coefficients,
    R² (None where the counts never vary: the fit is then the mean and says nothing of growth),
    the leave-one-out RMS error and the number of points."""
    y = np.asarray(y, float)
    x = np.asarray(x, float).reshape(len(y), -1)
    a = np.column_stack([np.ones(len(y)), x])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    ss = float(np.sum((y - y.mean()) ** 2))
    varies = bool(np.ptp(x, axis=0).max() > 0) if x.size else False
    loo = []
    for i in range(len(y)):
        keep = np.arange(len(y)) != i
        c, *_ = np.linalg.lstsq(a[keep], y[keep], rcond=None)
        loo.append(float(a[i] @ c - y[i]))
    r2 = 1 - float(np.sum((y - a @ coef) ** 2)) / ss if ss > 0 and varies else None
    return {"coefficients": coef.tolist(), "r2": r2,
            "loo_rms_ms": float(np.sqrt(np.mean(np.square(loo)))), "points": len(y)}


@dataclass
class CostModel:
    """Fitted models by (figure, variant), and whose times they were fitted on."""

    models: dict = field(default_factory=dict)
    card: str = ""
    records_revision: str = ""

    @property
    def source(self) -> str:
        return f"{self.card or 'a GPU'}, revision {self.records_revision or 'unknown'}"


def load_cost_model(path) -> CostModel:
    """The model file ``path`` (``reports/work/cost_model.py``'s JSON); a file that is not one
    raises one :class:`CvctsError` naming the file, the key and why."""
    path = Path(path)
    try:
        data = json.loads(read_bytes(path, limit=64 * 2**20, what="cost model"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CvctsError(path, "-", f"not a cost model JSON file ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("models"), list):
        raise CvctsError(path, "models", "expected a list of fitted models")
    models = {}
    for i, m in enumerate(data["models"]):
        ok = (isinstance(m, dict) and m.get("figure") in FEATURES
              and isinstance(m.get("variant"), list)
              and isinstance(m.get("coefficients"), list)
              and all(isinstance(c, (int, float)) for c in m["coefficients"])
              and isinstance(m.get("loo_rms_ms"), (int, float)))
        wanted = list(features_of(m["figure"], m["variant"])) if ok else []
        if not ok or len(m["coefficients"]) != len(wanted) + 1:
            raise CvctsError(path, f"models[{i}]", "expected figure, variant, coefficients (a "
                                                   "constant and one a count) and loo_rms_ms")
        if "features" in m and list(m["features"]) != wanted:
            raise CvctsError(path, f"models[{i}].features", f"fitted on {m['features']}, but this "
                             f"version predicts {m['figure']} from {wanted}: refit "
                             "(reports/work/cost_model.py)")
        models[(m["figure"], tuple(m["variant"]))] = m
    return CostModel(models, str(data.get("card") or ""), str(data.get("records_revision") or ""))


def predict(models: Mapping, figure: str, work: Mapping, settings: Mapping
            ) -> tuple[float, dict] | None:
    """The predicted time (ms) of pass ``figure`` for ``work`` (counts by name) at
    ``settings``, and the model; None where its variant was never fitted or a count is
    missing."""
    var = variant(figure, settings)
    model, features = models.get((figure, var)), features_of(figure, var)
    if model is None or not all(f in work for f in features):
        return None
    c = model["coefficients"]
    return c[0] + sum(ci * work[f] for ci, f in zip(c[1:], features)), model


def figures_of(method: str) -> list[str]:
    """The pass figures of :data:`FEATURES` a method's records carry (counts of its own and the
    shared G-buffer's)."""
    return [f for f, counts in FEATURES.items()
            if all(c.split(".", 1)[0] in (method, "gbuffer") for c in counts)]


def predicted_cells(model: CostModel, row: Mapping, figures: Sequence[str]) -> list[str]:
    """``row``'s predicted time of each of ``figures``, as text ("1.65 ± 0.11" ms, ± the
    leave-one-out RMS) or "no prediction"."""
    work = {k.removeprefix("work."): v for k, v in row.items() if k.startswith("work.")}
    cells = []
    for figure in figures:
        got = predict(model.models, figure, work, row)
        cells.append("no prediction" if got is None
                     else f"{got[0]:.2f} ± {got[1]['loo_rms_ms']:.2f}")
    return cells
