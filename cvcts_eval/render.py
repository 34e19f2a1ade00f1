"""Running methods by the frame protocol, and ``cvcts-eval render``.

:func:`run_methods` renders one scene with any registered methods in the same frames (one shared
G-buffer) by the scene's ``[timing]`` protocol and reads every buffer back once;
:func:`run_record` turns one method's run into a :class:`~cvcts_eval.records.RunRecord`.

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
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import as_dict
from .errors import CvctsError
from .files import claim_output, write_folder
from .records import json_default

__all__ = ["run_protocol", "collect_frames", "summarize_frames", "run_methods", "MethodRun",
           "FrameResult", "run_record", "render_to_folder", "scene_inputs", "json_writer",
           "records_writers", "FIGURES"]

#: The thesis's five figures (section 4) every CVCTS record carries.
FIGURES = ("total_draw_gpu_ms", "voxelization_ms", "deferred_rendering_ms", "cone_tracing_ms",
           "total_draw_cpu_ms")


def _mean(values):
    kept = [v for v in values if v is not None]
    return statistics.fmean(kept) if kept else None


def collect_frames(renderer, timing, *, progress: bool = False) -> list[list[dict]]:
    """The thesis's protocol (section 4): per repeat, ``warmup + frames`` frames; the warm-up
    frames are dropped. Returns the kept frames' records, per repeat."""
    from tqdm import tqdm

    total = timing.repeats * (timing.warmup + timing.frames)
    bar = tqdm(total=total, desc="frames", unit="frame", disable=not progress, leave=False)
    repeats = []
    try:
        for _ in range(timing.repeats):
            frames = []
            for i in range(timing.warmup + timing.frames):
                record = renderer.frame()
                if i >= timing.warmup:
                    frames.append(record)
                bar.update()
            repeats.append(frames)
    finally:
        bar.close()
    return repeats


def summarize_frames(repeats: list[list[dict]], timing) -> dict:
    """The mean of each repeat's frames, and the repeats' means averaged (the thesis's figure).

    Rejected timer results (None) are left out of the means and counted.
    """
    figures = list(repeats[0][0]) if repeats and repeats[0] else list(FIGURES)
    repeat_means = [{k: _mean([f[k] for f in frames]) for k in figures} for frames in repeats]
    means = {k: _mean([m[k] for m in repeat_means]) for k in figures}
    rejected = sum(f[k] is None for frames in repeats for f in frames for k in figures)
    return {"protocol": as_dict(timing), "frames": repeats, "repeat_means": repeat_means,
            "means": means, "rejected_results": rejected}


def run_protocol(renderer, timing, *, progress: bool = False) -> dict:
    """:func:`collect_frames` then :func:`summarize_frames`."""
    return summarize_frames(collect_frames(renderer, timing, progress=progress), timing)


@dataclass
class MethodRun:
    """One method's part of a run: its buffers, timings, memory and cascades."""

    name: str
    buffers: dict
    timings: dict          # summarize_frames() of the method's figures
    memory: dict
    cascades: list
    extras: dict
    writers: dict = field(default_factory=dict)
    #: ``(cascades, occupancies)`` of the last frame (``Cascade`` objects and (R, R, R) bool
    #: arrays) for a method that has voxels, when :func:`run_methods` was asked for them.
    voxels: tuple | None = None


@dataclass
class FrameResult:
    """What :func:`run_methods` returns: the shared G-buffer, each method's run, the GL info."""

    gbuffer: dict
    runs: dict             # name -> MethodRun
    info: dict
    origin: np.ndarray


def run_methods(scene, names: Sequence[str], *, progress: bool = False,
                voxels: bool = False) -> FrameResult:
    """Render ``scene`` with the methods ``names`` in the same frames (one shared G-buffer) by
    its ``[timing]`` protocol; read every buffer back once, after the last frame. ``voxels``:
    also read back the cascades' occupancy of the methods that have one (``MethodRun.voxels``)."""
    from .gl.frame import FrameRenderer

    renderer = FrameRenderer(scene, names)
    try:
        repeats = collect_frames(renderer, scene.config.timing, progress=progress)
        gbuffer = renderer.read_gbuffer()
        runs = {}
        for name, method in renderer.methods.items():
            own = [[renderer.method_figures(f, name) for f in frames] for frames in repeats]
            buffers = {**gbuffer, **method.read()}
            timings = summarize_frames(own, scene.config.timing)
            # rejected queries of the passes themselves (a derived total is not another one)
            raw = [f"{name}.{p}_ms" for p in method.passes] + ["deferred_rendering_ms"]
            timings["rejected_results"] = sum(f[k] is None for frames in repeats for f in frames
                                              for k in raw)
            occupancy = None
            if voxels and hasattr(method, "occupied") and method.cascades:
                occupancy = (list(method.cascades),
                             [method.occupied(c.index) for c in method.cascades])
            runs[name] = MethodRun(name, buffers, timings, method.memory(),
                                   method.cascade_summaries(), method.record_extras(),
                                   method.writers(buffers), occupancy)
    finally:
        renderer.release()
    return FrameResult(gbuffer, runs, renderer.info, renderer.origin)


def _mb(value):
    return None if value is None else value / 2**20


def allocated_bytes(memory: dict) -> int | None:
    """What a method's storage took as GL was asked (``memory_allocated_mb``): its textures'
    texels and, for ``voxel_format = "bricks"``, the brick tables' buffer; None if unknown."""
    texels = memory.get("allocated_texel_bytes")
    if texels is None:
        return None
    return texels + (memory.get("brick_table_bytes") or 0)


def run_record(scene, run: MethodRun | None, info: dict | None, *, method: str, command: str,
               metrics: dict | None = None, reference: dict | None = None, status: str = "ok",
               error: str = "", extras: dict | None = None, record_id: str | None = None,
               reference_inputs: dict | None = None):
    """The :class:`~cvcts_eval.records.RunRecord` of one method's run (``run`` None for a point
    that did not render: failed or not applicable). ``reference_inputs`` (what the scores
    depend on beyond the method's settings) are part of the record's id and its columns."""
    from .methods import method_label, method_module
    from .records import (RunRecord, flat_settings, metric_columns, point_key, provenance,
                          scene_sha256, timing_columns)

    cfg = scene.config
    settings = flat_settings(cfg, method)
    scene_hash = scene_sha256(scene)
    timings, memory = {}, {}
    frames_timed = rejected = 0
    if run is not None:
        frames = [f for repeat in run.timings["frames"] for f in repeat]
        timings = timing_columns(frames)
        frames_timed, rejected = len(frames), run.timings["rejected_results"]
        memory = run.memory
    columns = dict(metric_columns(metrics))
    for key, value in {**(reference_inputs or {}), **(reference or {})}.items():
        columns[f"reference.{key}"] = value
    return RunRecord(
        record_id=record_id or point_key(scene_hash, method, settings, extra=reference_inputs),
        status=status, command=command, provenance=provenance(info),
        scene=cfg.name, scene_file=str(cfg.source), scene_sha256=scene_hash,
        width_px=cfg.render.width, height_px=cfg.render.height,
        triangles=scene.triangle_count, vertices=scene.vertex_count, objects=len(scene.objects),
        method=method, method_label=method_label(method), preset=cfg.render.preset,
        settings=settings,
        memory_theoretical_mb=_mb(method_module(method).theoretical_memory_bytes(cfg)),
        memory_allocated_mb=_mb(allocated_bytes(memory)),
        memory_driver_mb=_mb(memory.get("driver_reported_bytes")),
        frames_timed=frames_timed, rejected_timer_results=rejected, timings=timings,
        metrics=columns, extras={**(run.extras if run else {}), **(extras or {})}, error=error)


def timings_document(scene, run: MethodRun, info: dict, origin) -> dict:
    """``timings.json``: the method's means, per-frame figures, memory, cascades, settings."""
    from .records import git_revision

    return {
        "scene": scene.config.name,
        "method": run.name,
        "renderer": info["renderer"],
        "gl_version": info["version"],
        "software_renderer": info["software_renderer"],
        "timings_meaningful": not info["software_renderer"],
        "git_revision": git_revision(),
        "width": scene.config.render.width,
        "height": scene.config.render.height,
        "triangles": scene.triangle_count,
        **run.timings["means"],
        "timing": run.timings,
        "memory": run.memory,
        "cascades": run.cascades,
        **run.extras,
        "render_origin": [float(c) for c in origin],
        "settings": as_dict(scene.config),
    }


def scene_inputs(scene) -> list[Path]:
    """What a command reads for ``scene``, that its ``--out`` must not destroy: the scene file,
    its mesh files and the Embree reference cache."""
    from .raytrace import cache_dir

    paths = [Path(scene.config.source)] if scene.config.source else []
    paths += [o.mesh for o in scene.config.objects if o.mesh is not None]
    paths.append(cache_dir())
    return paths


def json_writer(document) -> callable:
    """A writer of ``document`` as indented JSON."""
    return lambda p: p.write_text(json.dumps(document, indent=2, default=json_default) + "\n")


def records_writers(records) -> dict:
    """``records.jsonl`` (one line per record) and ``records.csv`` (the same rows)."""
    from .records import write_csv

    rows = [r.row() for r in records]
    text = "".join(json.dumps(r, default=json_default) + "\n" for r in rows)
    return {"records.jsonl": lambda p: p.write_text(text),
            "records.csv": lambda p: write_csv(rows, p)}


def method_writers(run: MethodRun) -> dict:
    """The files of one method's buffers: ``shadow_<m>.npy``, ``image_<m>.png``, its own views."""
    from .images import write_png

    b = run.buffers
    return {f"shadow_{run.name}.npy": lambda p: np.save(p, b["shadow"]),
            f"image_{run.name}.png": lambda p: write_png(p, b["image"]),
            **run.writers}


def gbuffer_writers(gbuffer: dict) -> dict:
    return {"position.npy": lambda p: np.save(p, gbuffer["position"].astype(np.float32)),
            "normal.npy": lambda p: np.save(p, gbuffer["normal"])}


def render_to_folder(scene, out, *, method: str = "cvcts", progress: bool = False) -> dict:
    """Render ``scene`` with ``method`` by its ``[timing]`` protocol and write every output."""
    from .methods import applies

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
