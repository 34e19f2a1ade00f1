"""One method's run as a record: :func:`run_record` (a :class:`~cvcts_eval.records.RunRecord`)
and :func:`timings_document` (``timings.json``)."""

from __future__ import annotations

from ..config import as_dict
from ..methods import method_label, method_module
from ..records import (RunRecord, flat_settings, git_revision, metric_columns, point_key,
                       provenance, scene_sha256, timing_columns)
from .frames import MethodRun

__all__ = ["run_record", "timings_document", "allocated_bytes"]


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
               reference_inputs: dict | None = None, scene_hash: str | None = None):
    """The :class:`~cvcts_eval.records.RunRecord` of one method's run (``run`` None for a point
    that did not render: failed or not applicable). ``reference_inputs`` (what the scores
    depend on beyond the method's settings) are part of the record's id and its columns.
    ``record_id`` and ``scene_hash`` (:func:`~cvcts_eval.records.scene_sha256`), when the
    caller knows them, are not computed again."""
    cfg = scene.config
    settings = flat_settings(cfg, method)
    scene_hash = scene_hash or scene_sha256(scene)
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
        metrics=columns, extras={**(run.extras if run else {}), **(run.work if run else {}),
                                 **(extras or {})}, error=error)


def timings_document(scene, run: MethodRun, info: dict, origin) -> dict:
    """``timings.json``: the method's means, per-frame figures, memory, cascades, settings."""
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
