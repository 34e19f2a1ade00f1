"""Running methods by the frame protocol: one scene, any registered methods in the same frames.

:func:`run_methods` renders one scene with the methods in the same frames (one shared G-buffer)
by the scene's ``[timing]`` protocol (:func:`collect_frames`: per repeat, warm-up frames dropped;
:func:`summarize_frames`: the thesis's means) and reads every buffer back once, after the last
frame. Every command that draws (``render``, ``compare``, a sweep's point, ``bench``) draws here.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from ..config import as_dict
from ..gl.frame import FrameRenderer
from ..methods import method_module, voxel_truth_applies

__all__ = ["run_protocol", "collect_frames", "summarize_frames", "run_methods", "MethodRun",
           "FrameResult", "FIGURES", "work_columns"]

#: The thesis's five figures (section 4) every CVCTS record carries.
FIGURES = ("total_draw_gpu_ms", "voxelization_ms", "deferred_rendering_ms", "cone_tracing_ms",
           "total_draw_cpu_ms")


def _mean(values):
    kept = [v for v in values if v is not None]
    return statistics.fmean(kept) if kept else None


def collect_frames(renderer, timing, *, progress: bool = False) -> list[list[dict]]:
    """The thesis's protocol (section 4): per repeat, ``warmup + frames`` frames; the warm-up
    frames are dropped. Returns the kept frames' records, per repeat."""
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
    #: The last frame's work counts (``[render] count_work``; :func:`work_columns`):
    #: ``{"work.<counter>": value}``, {} when the frame did not count.
    work: dict = field(default_factory=dict)


@dataclass
class FrameResult:
    """What :func:`run_methods` returns: the shared G-buffer, each method's run, the GL info."""

    gbuffer: dict
    runs: dict             # name -> MethodRun
    info: dict
    origin: np.ndarray


def work_columns(counts: Mapping[str, int], method: str,
                 buffers: Mapping | None = None) -> dict[str, float | int]:
    """A record's ``work.*`` columns of one method's counts (:meth:`FrameRenderer.work_counts`):
    every count, the means its module's ``WORK_RATIOS`` define (``name: (numerators,
    denominator)``: the numerators' sum over the denominator; None where it is 0), and the
    per-pixel figures its ``work_per_pixel(buffers)`` gives from the frame's buffers (p95s)."""
    if not counts:
        return {}
    module = method_module(method)
    out: dict[str, float | int | None] = {f"work.{k}": v for k, v in counts.items()}
    for name, (numerators, denominator) in getattr(module, "WORK_RATIOS", {}).items():
        d = counts.get(denominator, 0)
        out[f"work.{name}"] = sum(counts.get(n, 0) for n in numerators) / d if d else None
    if buffers is not None and hasattr(module, "work_per_pixel"):
        out.update({f"work.{k}": v for k, v in module.work_per_pixel(buffers).items()})
    return out


def run_methods(scene, names: Sequence[str], *, progress: bool = False,
                voxels: bool = False) -> FrameResult:
    """Render ``scene`` with the methods ``names`` in the same frames (one shared G-buffer) by
    its ``[timing]`` protocol; read every buffer back once, after the last frame. ``voxels``:
    also read back the cascades' occupancy of the methods that have one (``MethodRun.voxels``)."""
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
            # (a method whose shadows are of more than its voxels' cubes has no voxel truth)
            if (voxels and hasattr(method, "occupied") and method.cascades
                    and voxel_truth_applies(name, scene.config)):
                occupancy = (list(method.cascades),
                             [method.occupied(c.index) for c in method.cascades])
            runs[name] = MethodRun(name, buffers, timings, method.memory(),
                                   method.cascade_summaries(), method.record_extras(),
                                   method.writers(buffers), occupancy,
                                   work_columns(renderer.work_counts(name), name, buffers))
    finally:
        renderer.release()
    return FrameResult(gbuffer, runs, renderer.info, renderer.origin)
