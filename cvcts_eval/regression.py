"""The regression suite's golden figures: ``reference/golden/<scene>.json``.

For every scene in ``scenes/`` at a CI-sized setting, the golden file holds the error metrics of
every registered shadow method against the Embree reference, the checksum of the reference mask, a tolerance per
figure and a note of how and on what renderer it was made. ``tests/test_regression.py`` recomputes
them: a figure that gets worse by more than its tolerance fails, and so does a missing golden file;
``pytest --regenerate-references`` rewrites them on purpose.
"""

from __future__ import annotations

import datetime
import hashlib
import json
from pathlib import Path

import numpy as np

from .compare import compare_scene
from .methods import method_module, method_names, method_section
from .files import write_text_atomic
from .records import WORK_PER_SLOT
from .scene import load_scene

__all__ = ["CI_OVERRIDES", "TOLERANCES", "figures_for", "check_against_golden", "golden_path",
           "write_golden", "WORK_POINTS", "work_figures", "check_work", "work_golden_path",
           "write_work_golden"]

#: The CI-sized setting every golden figure is made at (small enough for llvmpipe on 2 cores):
#: each method's own ``CI_SETTINGS``, between the shared render size and frame protocol.
CI_OVERRIDES = ("render.width=160", "render.height=160",
                *(f"{method_section(m)}.{key}={value}" for m in method_names()
                  for key, value in getattr(method_module(m), "CI_SETTINGS", {}).items()),
                "timing.frames=1", "timing.warmup=0", "timing.repeats=1")
SOFT_RAYS = 4

#: figure -> (direction, absolute tolerance). "lower": an error (may not grow by more than the
#: tolerance); "higher": a score (may not fall by more than the tolerance).
TOLERANCES = {
    "mismatch": ("lower", 0.002),
    "false_shadow": ("lower", 0.002),
    "false_lit": ("lower", 0.002),
    "mismatch_away_from_edges": ("lower", 0.001),
    "boundary_mean_px": ("lower", 0.25),
    "boundary_p95_px": ("lower", 0.5),
    "iou": ("higher", 0.005),
    "ssim": ("higher", 0.005),
}


def golden_path(scene_path, root=None) -> Path:
    root = Path(root) if root else Path(__file__).resolve().parents[1] / "reference" / "golden"
    return root / f"{Path(scene_path).stem}.json"


def figures_for(scene_path) -> tuple[dict, dict]:
    """Recompute the figures of one scene at the CI setting: ``(figures, result)``."""
    scene = load_scene(scene_path, CI_OVERRIDES)
    result = compare_scene(scene, soft_rays=SOFT_RAYS)
    m = result.metrics
    hard = result.reference.hard
    figures = {"renderer": m["renderer"],
               "reference_mask_sha256": hashlib.sha256(
                   np.ascontiguousarray(hard, np.uint8).tobytes()).hexdigest(),
               "reference_shadowed_pixels": int(np.count_nonzero(hard)),
               "methods": {}}
    for method in method_names():
        if m[method].get("applies") is False:
            figures["methods"][method] = {"applies": False}
            continue
        figures["methods"][method] = {k: m[method].get(k) for k in TOLERANCES}
    return figures, result


def check_against_golden(figures: dict, golden: dict) -> list[str]:
    """Every way ``figures`` is worse than ``golden`` beyond its tolerance, one line each."""
    problems = []
    same_renderer = figures["renderer"] == golden["renderer"]
    if same_renderer and figures["reference_mask_sha256"] != golden["reference_mask_sha256"]:
        problems.append("reference mask changed (checksum differs on the same renderer: "
                        f"{figures['reference_shadowed_pixels']} shadowed pixels, golden "
                        f"{golden['reference_shadowed_pixels']})")
    for method, gold in golden["methods"].items():
        new = figures["methods"].get(method)
        if new is None:
            problems.append(f"{method}: missing")
            continue
        if gold.get("applies") is False or new.get("applies") is False:
            if gold.get("applies") != new.get("applies"):
                problems.append(f"{method}: applies changed")
            continue
        for key, (direction, tol) in golden.get("tolerances", TOLERANCES).items():
            g, v = gold.get(key), new.get(key)
            if g is None or v is None:
                if (g is None) != (v is None):
                    problems.append(f"{method}.{key}: {v} (golden {g})")
                continue
            worse = v - g if direction == "lower" else g - v
            if worse > tol:
                problems.append(f"{method}.{key}: {v:.5g}, golden {g:.5g} (tolerance {tol:g})")
    return problems


def write_golden(scene_path, figures: dict, root=None) -> Path:
    path = golden_path(scene_path, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "scene": Path(scene_path).name,
        "note": ("Regenerated with `pytest tests/test_regression.py --regenerate-references` at the "
                 f"CI setting {list(CI_OVERRIDES)}, soft reference {SOFT_RAYS} rays/pixel, on "
                 f"{figures['renderer']}, {datetime.date.today().isoformat()}. Figures are errors "
                 "of each method against Embree hard shadows from the same G-buffer."),
        "overrides": list(CI_OVERRIDES),
        "tolerances": {k: list(v) for k, v in TOLERANCES.items()},
        **figures,
    }
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path)
    return path


# -- work counts (issue 25): the default scene's work at both methods' defaults and presets ------

#: The scene, size and points of the work golden: a count a change may not grow past
#: :data:`WORK_TOLERANCE` (relative) without regenerating it on purpose.
WORK_SCENE = "dragon_plane.toml"
WORK_OVERRIDES = ("render.width=64", "render.height=64", "render.count_work=true",
                  "timing.frames=1", "timing.warmup=0", "timing.repeats=1")
#: The defaults (CVCTS's DDA with the surface bounds since issue 26), CVCTS's cone at its own
#: defaults, and the thesis preset.
WORK_POINTS = {"defaults": (), "cone": ("cvcts.tracer=cone",), "thesis": ("render.preset=thesis",)}
#: Counts differ across renderers only by float rounding at cell faces: 2% (and 2 counts).
WORK_TOLERANCE = 0.02


def work_golden_path(root=None) -> Path:
    return golden_path("work_" + WORK_SCENE, root)


def work_figures(scene_path) -> dict:
    """The work counts (totals, not per cascade) of every method at each of
    :data:`WORK_POINTS`, on the scene at :data:`WORK_OVERRIDES`, one frame each."""
    from .gl.frame import FrameRenderer

    out: dict = {"points": {}}
    for point, extra in WORK_POINTS.items():
        scene = load_scene(scene_path, (*WORK_OVERRIDES, *extra))
        renderer = FrameRenderer(scene, method_names())
        try:
            out["renderer"] = renderer.info["renderer"]
            renderer.frame()
            out["points"][point] = {
                m: {k: v for k, v in renderer.work_counts(m).items()
                    if not WORK_PER_SLOT.search(k)}   # totals, not each cascade's
                for m in method_names()}
        finally:
            renderer.release()
    return out


def check_work(figures: dict, golden: dict) -> list[str]:
    """Every count of ``figures`` over ``golden``'s by more than the tolerance, one line each
    (a count that fell is no failure: regenerate to keep the gain), and every count missing."""
    problems = []
    tolerance = golden.get("tolerance", WORK_TOLERANCE)
    for point, methods in golden["points"].items():
        for method, counts in methods.items():
            new = figures["points"].get(point, {}).get(method, {})
            for key, gold in counts.items():
                value = new.get(key)
                if value is None:
                    problems.append(f"{point} {key}: missing")
                elif value > gold * (1 + tolerance) + 2:
                    problems.append(f"{point} {key}: {value:,}, golden {gold:,} "
                                    f"(+{(value - gold) / max(gold, 1):.1%})")
    return problems


def write_work_golden(figures: dict, root=None) -> Path:
    path = work_golden_path(root)
    record = {"scene": WORK_SCENE,
              "note": ("Regenerated with `pytest tests/test_regression.py "
                       f"--regenerate-references` at {list(WORK_OVERRIDES)} on "
                       f"{figures['renderer']}, {datetime.date.today().isoformat()}: each "
                       "method's work counts (one frame) at its defaults and the thesis preset."),
              "overrides": list(WORK_OVERRIDES), "tolerance": WORK_TOLERANCE, **figures}
    write_text_atomic(path, json.dumps(record, indent=2) + "\n", what="work golden")
    return path
