"""A cost model from the last GPU run (issue 25): each pass variant's H100 time against the work
it does, and the H100 time it predicts for today's points.

The H100 records of ``reports/h100_2026-12-13_5b674f4/sweeps/`` (revision 5b674f4, 2026-12-13)
timed settings whose work the counters (``[render] count_work``) count today (and those of
``reports/h100/sweeps/``, 2026-12-22, the pass variants the first never timed: :data:`NEW_SWEEPS`):
each record's point is rendered once
more here, on llvmpipe, at its size, with every setting of its record and, for the settings
added since, the value that does what that revision did (:data:`EARLIER`: no light offset, every
sample filtered, the finest cascade containing it, no coarse level, the raster depth pass). The
counts pair with the record's times. Per pass variant (what kind of work the pass does:
:func:`variant`) a least-squares fit of the mean time against a constant and one or two counts
(its ``features_of``), with its R² and leave-one-out error; then the prediction for each of
:data:`TARGETS` where its pass variants were measured, "no prediction" where one never was.
These are predictions, not measurements. Run from the project root (several minutes on
llvmpipe; counts are cached in OUT's ``counts`` between runs):

    python reports/work/cost_model.py reports/work/cost_model.json
"""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from cvcts_eval.gl.frame import FrameRenderer
from cvcts_eval.records import git_revision, read_records
from cvcts_eval.report.cost_model import FEATURES, features_of, fit, predict, variant
from cvcts_eval.report.settings import _point_overrides
from cvcts_eval.scene import load_scene
from cvcts_eval.sweep.grid import toml_value

#: The run the model is fitted to (the one before today's defaults: 2026-12-13, revision 5b674f4).
RECORDS = Path("reports/h100_2026-12-13_5b674f4/sweeps")
SWEEPS = ("dragon_plane-cvcts-vs-csm", "dragon_plane-thesis-vertices",
          "dragon_plane-thesis-resolution", "dragon_plane-thesis-count")
#: Records the fit never sees, predicted and compared with what the H100 measured: the other two
#: scenes of the same run.
HELD_OUT = ("box_plane-cvcts-vs-csm", "sphere_plane-cvcts-vs-csm")
#: The run of today's defaults (2026-12-22, revisions b3aaa89 and d86a83d): its records join the
#: fit only for the pass variants the earlier run never timed (sparse bricks, the DDA, the compute
#: passes, PCSS), so the earlier run's models stay as they were; held out, the other scenes'.
NEW_RECORDS = Path("reports/h100/sweeps")
NEW_SWEEPS = ("dragon_plane-cvcts-vs-csm", "dragon_plane-moonshot", "dragon_plane-perf",
              "dragon_plane-perf-core")
NEW_HELD_OUT = ("box_plane-cvcts-vs-csm", "sphere_plane-cvcts-vs-csm", "box_plane-moonshot",
                "sphere_plane-moonshot")
#: Settings added since 5b674f4, at the value that does what it did (the others do not change
#: the work of the records' points: light_bias_max_voxels with no light offset, brick_capacity
#: of r8 voxels).
EARLIER = {"cvcts": {"light_bias_voxels": 0.0, "nearest_voxels": 0.0, "cone_lod": "position",
                     "tracer": "cone", "cascade_blend": 0.0, "empty_skip": False},
           "csm": {"depth_pass": "raster"}, "render": {"gbuffer": "raster"}}
#: Today's points to predict (method, overrides) at the records' size.
TARGETS = {"CVCTS defaults": ("cvcts", []), "CVCTS thesis preset": ("cvcts", ["render.preset=thesis"]),
           "CSM defaults": ("csm", []), "CSM thesis preset": ("csm", ["render.preset=thesis"])}
SIZE = ["render.width=720", "render.height=720"]


def overrides_of(row: dict) -> list[str]:
    method = row["method"]
    own = {k: v for k, v in row.items() if k.startswith(f"{method}.")}
    own.update(_point_overrides(row))
    for section, values in EARLIER.items():
        if section in ("render", method):
            for key, value in values.items():
                own.setdefault(f"{section}.{key}", value)
    own["render.width"], own["render.height"] = row["render.width"], row["render.height"]
    # a None setting is the scene's default ("auto"): left to the scene
    return [f"{k}={toml_value(v)}" for k, v in own.items() if v is not None]


def count(scene_file: str, method: str, overrides: list[str]) -> tuple[dict, dict]:
    """One frame's work counts and the resolved settings of ``method`` (and render)."""
    sc = load_scene(scene_file, overrides=[*overrides, "render.count_work=true",
                                           "timing.frames=1", "timing.warmup=0"])
    r = FrameRenderer(sc, (method,))
    try:
        r.frame()
        work = r.work_counts(method)
    finally:
        r.release()
    section = getattr(sc.config, method)
    settings = {f"{method}.{k}": v for k, v in dataclasses.asdict(section).items()}
    settings["render.gbuffer"] = sc.config.render.gbuffer
    return work, settings


def row_variants(row: dict) -> set:
    """The (figure, variant) pairs of a record's timed passes, from its own settings (those it
    lacks at :data:`EARLIER`'s values, what its revision did)."""
    settings = dict(row)
    for section, values in EARLIER.items():
        for key, value in values.items():
            settings.setdefault(f"{section}.{key}", value)
    return {(f, variant(f, settings)) for f in FEATURES if row.get(f"{f}_mean") is not None}


def counted_rows(sweeps, cache: dict, records: Path = RECORDS, wanted=None):
    """Each ok H100 record of ``sweeps`` under ``records`` with its counts and settings (counted
    here once; kept in ``cache`` by record id); with ``wanted`` (a predicate on the record's
    :func:`row_variants`), only the records it accepts."""
    for sweep in sweeps:
        for row in read_records(records / sweep / "records.jsonl"):
            if row.get("status") != "ok" or (wanted and not wanted(row_variants(row))):
                continue
            key = row["record_id"]
            if key not in cache:
                work, settings = count(f"scenes/{Path(row['scene_file']).name}",
                                       row["method"], overrides_of(row))
                cache[key] = {"work": work, "settings": settings}
                print(f"counted {sweep} {row.get('point') or '(defaults)'}", flush=True)
            yield row, cache[key]["work"], cache[key]["settings"]


def held_out(models: dict, cache: dict, new_variants: set) -> dict:
    """Per pass figure (and variant, for the variants today's run added), the model's error on
    :data:`HELD_OUT` and :data:`NEW_HELD_OUT` (records it never saw)."""
    errors: dict = {}
    runs = [(counted_rows(HELD_OUT, cache), False),
            (counted_rows(NEW_HELD_OUT, cache, NEW_RECORDS,
                          wanted=lambda v: bool(v & new_variants)), True)]
    for rows, new in runs:
        for row, work, settings in rows:
            for figure in FEATURES:
                measured = row.get(f"{figure}_mean")
                var = variant(figure, settings)
                if measured is None or ((figure, var) in new_variants) != new:
                    continue
                got = predict(models, figure, work, settings)
                if got is not None:
                    key = f"{figure} {'/'.join(map(str, var))}" if new else figure
                    errors.setdefault(key, []).append((got[0], measured))
    out = {}
    for figure, pairs in errors.items():
        p, m = np.array(pairs).T
        out[figure] = {"points": len(p), "mean_abs_error_ms": float(np.mean(np.abs(p - m))),
                       "max_abs_error_ms": float(np.max(np.abs(p - m))),
                       "mean_relative_error": float(np.mean(np.abs(p - m) / m)),
                       "measured_mean_ms": float(np.mean(m))}
    return out


def main(out_path: str) -> None:
    out_file = Path(out_path)
    cache = json.loads(out_file.read_text()).get("counts", {}) if out_file.is_file() else {}
    samples: dict = {}
    card = ""

    def take(rows, only=None):
        nonlocal card
        for row, work, settings in rows:
            card = row.get("gl_renderer") or card
            for figure in FEATURES:
                var = variant(figure, settings)
                features = features_of(figure, var)
                t = row.get(f"{figure}_mean")
                if t is None or any(f not in work for f in features) or (
                        only is not None and (figure, var) in only):
                    continue
                samples.setdefault((figure, var), []).append(([work[f] for f in features], t))

    take(counted_rows(SWEEPS, cache))
    earlier = set(samples)
    new_variants = set()
    for sweep in NEW_SWEEPS:   # today's run: the variants the earlier one never timed
        for row in read_records(NEW_RECORDS / sweep / "records.jsonl"):
            if row.get("status") == "ok":
                new_variants |= row_variants(row) - earlier
    take(counted_rows(NEW_SWEEPS, cache, NEW_RECORDS, wanted=lambda v: bool(v & new_variants)),
         only=earlier)
    models = {}
    for (figure, var), pts in samples.items():
        if len(pts) < len(features_of(figure, var)) + 2:
            continue   # too few points to fit and leave one out
        x = np.array([p[0] for p in pts], float)
        y = np.array([p[1] for p in pts], float)
        models[(figure, var)] = fit(x, y)
    predictions = {}
    for name, (method, extra) in TARGETS.items():
        work, settings = count("scenes/dragon_plane.toml", method, SIZE + extra)
        passes = {}
        for figure, features in FEATURES.items():
            if not all(f in work for f in features):
                continue
            got = predict(models, figure, work, settings)
            if got is None:
                passes[figure] = {"variant": list(variant(figure, settings)),
                                  "prediction": None, "why": "this pass variant was never timed"}
                continue
            passes[figure] = {"variant": list(variant(figure, settings)), "prediction_ms": got[0],
                              "loo_rms_ms": got[1]["loo_rms_ms"]}
        predictions[name] = passes
    result = {"note": "predictions of H100 times (5b674f4's records, and b3aaa89's for the pass "
                      "variants 5b674f4 never timed) from today's work counts, not measurements",
              "git_revision": git_revision(), "records_revision": "5b674f4 + b3aaa89",
              "card": card,
              "models": [{"figure": f, "variant": list(v), "features": list(features_of(f, v)),
                          "records": "b3aaa89" if (f, v) in new_variants else "5b674f4", **m}
                         for (f, v), m in models.items()],
              "predictions": predictions, "held_out": held_out(models, cache, new_variants),
              "counts": cache}
    out_file.write_text(json.dumps(result, indent=1) + "\n")
    for m in result["models"]:
        print(f"{m['figure']:22s} {str(m['variant']):34s} n={m['points']:2d} "
              f"R2={m['r2'] if m['r2'] is None else round(m['r2'], 3)} "
              f"LOO {m['loo_rms_ms']:.3f} ms")
    for figure, e in result["held_out"].items():
        print(f"held out {figure:22s} n={e['points']:2d} mean |error| "
              f"{e['mean_abs_error_ms']:.3f} ms (max {e['max_abs_error_ms']:.3f}; "
              f"{e['mean_relative_error']:.1%} of {e['measured_mean_ms']:.3f} ms)")
    for name, passes in predictions.items():
        print(name, {f: (round(p["prediction_ms"], 3) if p.get("prediction_ms") is not None
                         else "no prediction") for f, p in passes.items()})


if __name__ == "__main__":
    main(sys.argv[1])
