"""The cone tracer's work per traced ray (issue 25), counted with ``[render] count_work`` on the
three shipped scenes at 360x360, one frame each, at CVCTS's defaults, the thesis preset and the
exact traversal (``tracer = "dda"``) at the defaults' voxels. A count, not a time: llvmpipe gives
the figures an H100 would. Run from the project root (about a minute on llvmpipe):

    python reports/work/count_reads.py reports/work/reads_REV.json

``reads_per_traced`` is the memory reads of a traced ray: texture fetches and storage-buffer
words (brick keys, brick bits, super-brick bits, coarse marks)."""
from __future__ import annotations

import json
import sys

from cvcts_eval.gl.frame import FrameRenderer
from cvcts_eval.records import git_revision
from cvcts_eval.scene import load_scene

POINTS = {"defaults": [], "thesis preset": ["render.preset=thesis"], "dda": ["cvcts.tracer=dda"]}
SIZE = ["render.width=360", "render.height=360", "render.count_work=true", "timing.frames=1",
        "timing.warmup=0"]
out = {"git_revision": git_revision(), "size": "360x360", "points": {}}
for scene in ("dragon_plane", "box_plane", "sphere_plane"):
    for name, extra in POINTS.items():
        r = FrameRenderer(load_scene(f"scenes/{scene}.toml", overrides=SIZE + extra), ("cvcts",))
        try:
            r.frame()
            w = r.work_counts("cvcts")
            out["renderer"] = r.info["renderer"]
        finally:
            r.release()
        traced = w["cvcts.cone.traced"]
        row = {"traced": traced,
               "reads_per_traced": (w["cvcts.cone.fetches"] + w["cvcts.cone.words"]) / traced,
               "samples_per_traced": w["cvcts.cone.samples"] / traced,
               "cells_per_traced": w["cvcts.cone.cells"] / traced,
               "probes_per_traced": w["cvcts.cone.probes"] / traced,
               "voxel_stores": w["cvcts.voxelize.stores"], "clear_words": w["cvcts.clear.words"]}
        out["points"][f"{scene} {name}"] = row
        print(f"{scene:13s} {name:14s} reads/ray {row['reads_per_traced']:8.1f}  "
              f"samples/ray {row['samples_per_traced']:7.1f}  cells/ray "
              f"{row['cells_per_traced']:6.1f}", flush=True)
with open(sys.argv[1], "w") as fh:
    json.dump(out, fh, indent=1)
    fh.write("\n")
