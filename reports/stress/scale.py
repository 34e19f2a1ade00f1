"""Issue 10's scale stress, measured (not a test yet: both methods fail it): box_plane scaled by
1e-3 and 1e3, camera, near/far, sizes and the methods' distances scaled alike, scored against
Embree on llvmpipe at 96x96 (CSM 4 x 1024^2, CVCTS 3 x 128^3). The figures should equal those at
scale 1; the last row leaves cvcts.cascade_size unscaled (the twin: voxels 1000x too small).
Run from the project root: ``python reports/stress/scale.py`` (under a minute); writes
``reports/stress/scale.json``."""
from __future__ import annotations

import json
from pathlib import Path

from cvcts_eval.compare import compare_scene
from cvcts_eval.scene import load_scene

BOX = Path("scenes/box_plane.toml")
BASE = ["render.width=96", "render.height=96", "timing.frames=1", "timing.warmup=0",
        "timing.repeats=1", "cvcts.cascade_resolution=128", "csm.resolution=1024"]


def scaled(s: float, cascades: bool = True) -> list[str]:
    sets = [f"camera.position=[0.0,{9 * s!r},{7 * s!r}]", f"camera.target=[{-1 * s!r},0.0,0.0]",
            f"camera.near={0.1 * s!r}", f"camera.far={500 * s!r}",
            f"objects.0.size=[{100 * s!r},{100 * s!r}]",
            f"objects.1.extents=[{2 * s!r},{0.5 * s!r},{2 * s!r}]",
            f"objects.1.translate=[0.0,{2.25 * s!r},0.0]", f"csm.max_distance={64 * s!r}"]
    return sets + ([f"cvcts.cascade_size={16 * s!r}"] if cascades else [])


rows = []
for s, cascades in ((1.0, True), (1e-3, True), (1e3, True), (1e3, False)):
    c = compare_scene(load_scene(BOX, BASE + scaled(s, cascades)), soft_rays=0, voxel_truth=False)
    row = {"scale": s, "cascade_size_scaled": cascades,
           "reference_shadowed_pixels": int(c.reference.hard.sum()), "renderer": c.metrics["renderer"]}
    for m in ("cvcts", "csm"):
        row[m] = {k: c.metrics[m][k] for k in ("iou", "mismatch", "false_lit", "false_shadow")}
    rows.append(row)
    print(s, cascades, {m: (round(row[m]["iou"], 4), round(100 * row[m]["mismatch"], 3))
                        for m in ("cvcts", "csm")}, row["reference_shadowed_pixels"], flush=True)
Path("reports/stress/scale.json").write_text(json.dumps(rows, indent=1) + "\n")
