"""Cone samples per traced pixel (a count, not a time: it depends on the GPU only through float rounding; for
``tracer = "dda"``, the cells its traversal visits) at the points of
``reports/accuracy/README.md``, on ``scenes/dragon_plane.toml`` at 360x360. Run from the project
root: ``python reports/accuracy/cone_samples.py`` (about a minute on llvmpipe); writes
``reports/accuracy/cone_samples.json``."""
from __future__ import annotations

import json
import numpy as np
from cvcts_eval.scene import load_scene
from cvcts_eval.gl.frame import FrameRenderer

R8_512 = ["cvcts.voxel_format=r8", "cvcts.cascade_resolution=512", "cvcts.cone_aperture_deg=1"]
points = {
    "thesis preset": ["render.preset=thesis"],
    "defaults until issue 9 (r8 512^3, 1 deg, footprint)": R8_512,
    "bricks 1024^3, 1 deg, footprint": ["cvcts.voxel_format=bricks", "cvcts.cascade_resolution=1024", "cvcts.brick_capacity=65536", "cvcts.cone_aperture_deg=1"],
    "bricks 2048^3, 0.5 deg, footprint (moonshot)": ["cvcts.voxel_format=bricks", "cvcts.cascade_resolution=2048", "cvcts.brick_capacity=131072", "cvcts.cone_aperture_deg=0.5"],
    "defaults (bricks 2048^3 auto, 0.5 deg, footprint)": [],
    "tracer dda at the defaults' voxels (cells visited)": ["cvcts.tracer=dda"],
    "tracer dda, bricks 4096^3 (cells visited)": ["cvcts.tracer=dda", "cvcts.cascade_resolution=4096", "cvcts.brick_capacity=524288"],
}
out = {}
for name, sets in points.items():
    sc = load_scene("scenes/dragon_plane.toml", overrides=sets + ["render.width=360", "render.height=360", "timing.frames=1", "timing.warmup=0", "timing.repeats=1"])
    r = FrameRenderer(sc, ("cvcts",))
    try:
        r.frame()
        o = r.read("cvcts")
    finally:
        r.release()
    traced = o["cascade_index"] >= 0
    s = o["samples"][..., 3][traced]
    out[name] = {"mean_samples": float(s.mean()), "p95": float(np.percentile(s, 95)), "traced_pixels": int(traced.sum())}
    print(name, out[name], flush=True)
json.dump(out, open("reports/accuracy/cone_samples.json", "w"), indent=1)
