"""``cvcts-eval render``, and the files a command writes of a frame.

The command is a thin user of the engine: :func:`cvcts_eval.runs.frames.run_methods` draws the
frames, :func:`cvcts_eval.runs.record.run_record` makes the record; here they are written.
``render`` writes (row 0 is the top of every image):

- ``position.npy`` float64 (H, W, 3) world-space position (as traced from), NaN where no geometry;
- ``normal.npy`` float32 (H, W, 3) unit world-space normal, NaN where none;
- ``shadow_<method>.npy`` float32 (H, W): 0 fully lit, 1 fully shadowed, NaN where no geometry;
- ``cascade_index.npy`` int8 (H, W): the cascade (0-based) of the pixel's first sample, -1 none;
- ``image_<method>.png`` and the method's own views (CVCTS: ``cascade_samples.png``,
  ``ray_distance.png``);
- ``timings.json``: renderer, per-frame figures, means, memory, resolved settings;
- ``records.jsonl`` / ``records.csv``: the run's record (:mod:`cvcts_eval.records`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .errors import CvctsError
from .files import claim_output, write_folder
from .gl.context import get_context, gl_info
from .images import write_png
from .methods import (SUBJECT, applies, default_point, method_label, scaling, software_frame_s,
                      voxel_truth_applies)
from .records import json_default, write_csv
from .reference.cache import cache_dir
from .runs.frames import MethodRun, run_methods
from .runs.record import run_record, timings_document

__all__ = ["render_to_folder", "scene_inputs", "json_writer", "records_writers",
           "method_writers", "gbuffer_writers", "software_estimate",
           "ESTIMATE_FROM_S"]

#: Fewer voxels a side cost less: at 360x360, 256 took 0.4 of 2048's time, 1024 0.8 (the time
#: is scaled by ``1 + 0.2 x log2(resolution / default)``, within 0.3 to 1.5).
SOFTWARE_HALVING = 0.2
#: The voxel truth (``compare``, on the CPU) at the defaults' 3 x 2048^3: about 30 s at any size
#: (32 s at 128x128, 35 s at 360x360), scaled by (resolution / default)^2 (1024: 7 s).
SOFTWARE_VOXEL_TRUTH_S = 30.0
#: The estimate is printed from this many seconds on.
ESTIMATE_FROM_S = 10.0


def scene_inputs(scene) -> list[Path]:
    """What a command reads for ``scene``, that its ``--out`` must not destroy: the scene file,
    its mesh files and the Embree reference cache."""
    paths = [Path(scene.config.source)] if scene.config.source else []
    paths += [o.mesh for o in scene.config.objects if o.mesh is not None]
    paths.append(cache_dir())
    return paths


def json_writer(document) -> callable:
    """A writer of ``document`` as indented JSON."""
    return lambda p: p.write_text(json.dumps(document, indent=2, default=json_default) + "\n")


def records_writers(records) -> dict:
    """``records.jsonl`` (one line per record) and ``records.csv`` (the same rows)."""
    rows = [r.row() for r in records]
    text = "".join(json.dumps(r, default=json_default) + "\n" for r in rows)
    return {"records.jsonl": lambda p: p.write_text(text),
            "records.csv": lambda p: write_csv(rows, p)}


def method_writers(run: MethodRun) -> dict:
    """The files of one method's buffers: ``shadow_<m>.npy``, ``image_<m>.png``, its own views."""
    b = run.buffers
    return {f"shadow_{run.name}.npy": lambda p: np.save(p, b["shadow"]),
            f"image_{run.name}.png": lambda p: write_png(p, b["image"]),
            **run.writers}


def gbuffer_writers(gbuffer: dict) -> dict:
    """``position.npy``: the world positions as the project uses them, float64 (the render
    origin added back in float64), so a user who traces from them far from the origin gets what
    the reference got (float32 holds 1e6 only to 0.06); ``normal.npy``: float32 unit normals."""
    return {"position.npy": lambda p: np.save(p, np.asarray(gbuffer["position"], np.float64)),
            "normal.npy": lambda p: np.save(p, gbuffer["normal"])}


def software_estimate(scene, methods=(SUBJECT,), *, voxel_truth: bool = False) -> str | None:
    """One line that says about how long the frames of ``methods`` on ``scene`` will take on a
    software renderer (the subject's ``software_frame_s`` of its settings, ``a + b x pixels``:
    CVCTS's by tracer in :mod:`cvcts_eval.methods.cvcts`; other methods' frames are about a
    hundred times cheaper and not counted), or None when that is under :data:`ESTIMATE_FROM_S`,
    the subject gives no such figure or the GL renderer is a GPU (no context: None).
    ``voxel_truth``: and the voxel truth ``compare`` traces after the frames where it applies to
    the settings (:data:`SOFTWARE_VOXEL_TRUTH_S`)."""
    if SUBJECT not in methods:
        return None
    try:
        info = gl_info(get_context())
    except CvctsError:
        return None   # the command itself says why, in its own words
    if not info["software_renderer"]:
        return None
    render, timing = scene.config.render, scene.config.timing
    pixels = render.width * render.height
    frames = timing.repeats * (timing.warmup + timing.frames)
    voxel_truth = voxel_truth and voxel_truth_applies(SUBJECT, scene.config)
    factor, extra_s = 1.0, SOFTWARE_VOXEL_TRUTH_S if voxel_truth else 0.0
    found = scaling(SUBJECT)
    if found is not None:
        section, key = found[0].split(".", 1)
        value = getattr(getattr(scene.config, section), key, None)
        default = default_point(SUBJECT).get(found[0])
        if isinstance(value, (int, float)) and isinstance(default, (int, float)) and value > 0:
            factor = min(1.5, max(0.3, 1.0 + SOFTWARE_HALVING * math.log2(value / default)))
            extra_s *= (value / default) ** 2
    model = software_frame_s(SUBJECT, scene.config)
    if model is None:
        return None
    a, b = model
    frame_s = (a + b * pixels) * factor
    total = frames * frame_s + extra_s
    if total < ESTIMATE_FROM_S:
        return None
    more = f", and about {extra_s:.0f} s of voxel truth after them" if extra_s >= 1 else ""
    return (f"estimate: {frames} frame{'s' if frames != 1 else ''} of {render.width}x"
            f"{render.height} with {method_label(SUBJECT)} on a software renderer "
            f"({info['renderer']}): about {frame_s:.0f} s a frame{more}, {_duration(total)} in "
            f"all (a rough figure, measured on 2 cores; fewer pixels, frames "
            f"(--set timing.frames=1 --set timing.warmup=0) or voxels take less)")


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.1f} minutes"


def render_to_folder(scene, out, *, method: str = SUBJECT, progress: bool = False) -> dict:
    """Render ``scene`` with ``method`` by its ``[timing]`` protocol and write every output
    (``progress``: also the estimate of :func:`software_estimate` before a long frame)."""
    inputs = scene_inputs(scene)
    out = claim_output(out, "render", inputs)   # before any work
    ok, why = applies(method, scene)
    if not ok:
        raise CvctsError(scene.config.source, method, f"does not apply: {why}")
    if progress:
        line = software_estimate(scene, (method,))
        if line:
            print(line, flush=True)
    result = run_methods(scene, [method], progress=progress)
    run = result.runs[method]
    record = run_record(scene, run, result.info, method=method, command="render")
    document = timings_document(scene, run, result.info, result.origin)
    writers = {**gbuffer_writers(result.gbuffer),
               **method_writers(run),
               "cascade_index.npy": lambda p: np.save(p, run.buffers["cascade_index"]),
               "timings.json": json_writer(document),
               **records_writers([record])}
    document["outputs"] = write_folder(out, writers, "render", inputs)
    return document
