"""The ``camera-path`` case: camera moves of 0.1 and 1.5 finest voxels and turns of 0.5 degrees
(:data:`PATH`): the flicker, the fraction of pixels that change lit/shadowed between consecutive
frames where the truth did not (:func:`flicker`). Once with the view fixed and only a method's
cascades moving, snapping on and off (what the voxels themselves do: the methods whose module
names its ``SNAP_KEY``), once with the camera moving (every method, and those with stable
cascades, ``STABLE_KEY``, with them off too: what a viewer sees)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..compare import compare_scene
from ..errors import ConfigError
from ..gl.frame import FrameRenderer
from ..methods import method_module, method_names
from ..scene import load_scene
from .jobs import BOX, ONE_FRAME, Case, finest_voxel, masks, methods_with, refused, setting, vec

__all__ = ["PATH", "PATH_DIRECTION", "path_cameras", "flicker", "PathJob", "CASE"]

#: The path's segments: (name, step in finest voxels or degrees, steps, kind).
PATH = (("sub-voxel", 0.1, 4, "move"), ("multi-voxel", 1.5, 4, "move"),
        ("rotation", 0.5, 4, "turn"))
#: The direction of the path's moves (not along a grid axis, so every axis crosses cells).
PATH_DIRECTION = (0.8, 0.36, 0.48)


def flicker(before, after, truth_before=None, truth_after=None) -> float | None:
    """The fraction of pixels, evaluated in both frames and whose truth did not change, whose
    method state (lit or shadowed) changed: ``before`` and ``after`` are (shadowed, evaluated)
    mask pairs; without the truth (a fixed view) every evaluated pixel counts."""
    both = before[1] & after[1]
    if truth_before is not None:
        both &= truth_before == truth_after
    n = int(np.count_nonzero(both))
    return None if n == 0 else int(np.count_nonzero((before[0] != after[0]) & both)) / n


def path_cameras(config, segment) -> list[tuple[list[float], list[float]]]:
    """The (position, target) of each frame of one of :data:`PATH`'s segments, from the scene's
    camera: moves of ``step`` finest voxels (:func:`~cvcts_eval.stress.jobs.finest_voxel`) along
    :data:`PATH_DIRECTION` (target alike), or turns of ``step`` degrees of the target about the
    camera's vertical."""
    _, step, steps, kind = segment
    cam = config.camera
    p, t = np.asarray(cam.position, np.float64), np.asarray(cam.target, np.float64)
    voxel = finest_voxel(config)
    out = []
    for k in range(steps + 1):
        if kind == "move":
            d = np.asarray(PATH_DIRECTION) * (k * step * voxel)
            out.append(((p + d).tolist(), (t + d).tolist()))
        else:
            a = math.radians(k * step)
            rel = t - p
            rot = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0],
                            [-math.sin(a), 0.0, math.cos(a)]])
            out.append((p.tolist(), (p + rot @ rel).tolist()))
    return out


@dataclass(frozen=True)
class PathJob:
    """One segment of the camera path for one setting: ``mode = "view"`` moves the camera (each
    of ``methods``, truth traced each frame); ``"cascades"`` keeps the view and moves only the
    cascades' anchor of ``methods`` (``FrameRenderer.frame(camera_position)``), so the truth
    stays put."""

    path: Path
    overrides: tuple[str, ...]
    segment: tuple
    mode: str
    labels: dict
    methods: tuple[str, ...] = field(default_factory=method_names)

    def _cascade_frames(self, scene, cams, frames: dict) -> str | None:
        r = FrameRenderer(scene, list(self.methods))
        try:
            for position, _ in cams:
                r.frame(camera_position=position)
                for m in self.methods:
                    frames.setdefault(m, []).append(masks(r.read(m)))
            return r.info.get("renderer")
        finally:
            r.release()

    def _view_frames(self, cams, frames: dict, truths: list) -> str | None:
        renderer_name = None
        for position, target in cams:
            sc = load_scene(self.path, [*self.overrides, f"camera.position={vec(position)}",
                                        f"camera.target={vec(target)}"])
            c = compare_scene(sc, soft_rays=0, voxel_truth=False, methods=self.methods)
            renderer_name = c.metrics["renderer"]
            truths.append(c.reference.hard)
            for m, run in c.runs.items():
                frames.setdefault(m, []).append(masks(run.buffers))
        return renderer_name

    def run(self) -> list[dict]:
        try:
            scene = load_scene(self.path, list(self.overrides))
        except ConfigError as exc:
            return refused(self.labels, exc)
        cams = path_cameras(scene.config, self.segment)
        frames: dict[str, list] = {}
        truths: list = []
        renderer_name = (self._cascade_frames(scene, cams, frames) if self.mode == "cascades"
                         else self._view_frames(cams, frames, truths))
        rows = []
        for m, mine in frames.items():
            for k in range(1, len(mine)):
                tb, ta = (truths[k - 1], truths[k]) if truths else (None, None)
                rows.append({**self.labels, "segment": self.segment[0], "mode": self.mode,
                             "method": m, "status": "ok", "renderer": renderer_name,
                             "step": k, "flicker": flicker(mine[k - 1], mine[k], tb, ta)})
        return rows


def _jobs(size, segments=PATH) -> list[PathJob]:
    base = (*size, *ONE_FRAME)
    jobs = []
    for segment in segments:
        for m in methods_with("SNAP_KEY"):
            jobs += [PathJob(BOX, (*base, setting(m, method_module(m).SNAP_KEY, str(snap).lower())),
                             segment, "cascades", {"snap": snap}, (m,)) for snap in (True, False)]
        jobs.append(PathJob(BOX, base, segment, "view", {"snap": True, "stable": True}))
        jobs += [PathJob(BOX, (*base, setting(m, method_module(m).STABLE_KEY, "false")), segment,
                         "view", {"snap": True, "stable": False}, (m,))
                 for m in methods_with("STABLE_KEY")]
    return jobs


CASE = Case("camera-path", _jobs,
            "sub-voxel and multi-voxel camera moves and a turn: pixels that flicker between "
            "frames")
