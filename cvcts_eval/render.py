"""``cvcts-eval render``, and the files a command writes of a frame.

The command is a thin user of the engine: :func:`cvcts_eval.runs.frames.run_methods` draws the
frames, :func:`cvcts_eval.runs.record.run_record` makes the record; here they are written.
``render`` writes (row 0 is the top of every image):

- ``position.npy`` float32 (H, W, 3) world-space position, NaN where no geometry;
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
from pathlib import Path

import numpy as np

from .errors import CvctsError
from .files import claim_output, write_folder
from .images import write_png
from .methods import SUBJECT, applies
from .records import json_default, write_csv
from .reference.cache import cache_dir
from .runs.frames import MethodRun, run_methods
from .runs.record import run_record, timings_document

__all__ = ["render_to_folder", "scene_inputs", "json_writer", "records_writers",
           "method_writers", "gbuffer_writers"]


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
    return {"position.npy": lambda p: np.save(p, gbuffer["position"].astype(np.float32)),
            "normal.npy": lambda p: np.save(p, gbuffer["normal"])}


def render_to_folder(scene, out, *, method: str = SUBJECT, progress: bool = False) -> dict:
    """Render ``scene`` with ``method`` by its ``[timing]`` protocol and write every output."""
    inputs = scene_inputs(scene)
    out = claim_output(out, "render", inputs)   # before any work
    ok, why = applies(method, scene)
    if not ok:
        raise CvctsError(scene.config.source, method, f"does not apply: {why}")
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
