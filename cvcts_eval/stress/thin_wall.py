"""The ``thin-wall`` case: a floating wall 0.05 to 4 finest voxels thick, square to the light,
turned about the vertical and tilted in every axis (:data:`WALL_ORIENTATIONS`), for each
voxelization variant and storage format a voxel method names (its module's ``WALL_VARIANTS``), in
each cascade (the cascades' anchor moved, not the view: :func:`wall_anchor`) and at two phases of
the voxel grid (the wall centred on a voxel plane and in a voxel): the light leaking through it
(the lit share of its true shadow's interior on the ground: :func:`shadow_interior`) against its
thickness (:func:`leak_onset`)."""

from __future__ import annotations

import math
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..compare import check_results, trace_reference
from ..errors import CvctsError
from ..gl.frame import FrameRenderer
from ..methods import SUBJECT, method_module
from ..metrics import away_from_edges
from ..scene import load_scene, rotation_matrix_deg
from .jobs import (FULL, ONE_FRAME, SCORES, WALL, Case, Job, finest_voxel, is_quick, mask_scores,
                   masks, methods_with, refused, setting, settings_of, vec)

__all__ = ["WALL_THICKNESS", "WALL_ORIENTATIONS", "WALL_CASCADES", "WALL_PHASES",
           "LEAK_BAND_VOXELS", "orientation_label", "wall_overrides", "wall_region", "wall_anchor",
           "shadow_interior", "WallJob", "leak_onset", "CASE"]

WALL_THICKNESS = (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0)   # finest voxels (4: a coarsest voxel)
#: The wall's rotations (degrees about x, y, z, as ``rotate_deg``): square to the light, turned
#: about the vertical, and tilted about both horizontal axes as well (its faces then cross the
#: voxel grid diagonally in every axis: what a rasterizer without conservative coverage misses).
WALL_ORIENTATIONS = ((0.0, 0.0, 0.0), (0.0, 45.0, 0.0), (20.0, 30.0, 20.0), (35.0, 45.0, 35.0))
#: The cascades the wall is measured in (0: the finest); each frame moves the cascades' anchor
#: (:func:`wall_anchor`), not the view, so the pixels and the truth are those of cascade 0.
WALL_CASCADES = (0, 1, 2)
#: Where the wall's centre lies in a voxel of the cascade it is measured in (:func:`wall_anchor`):
#: on a voxel plane and in the middle of a voxel; a leak is counted at the worse of the two.
WALL_PHASES = (0.0, 0.5)
#: The leak is counted this many voxels (of the wall's cascade) inside the true shadow's edges,
#: past any edge displacement of the cascade's voxels.
LEAK_BAND_VOXELS = 2.0


def orientation_label(rotate_deg: Sequence[float]) -> str:
    """``"20/30/20"``: a wall's rotation about x, y and z, in degrees."""
    return "/".join(f"{a:g}" for a in rotate_deg)


def wall_overrides(config, thickness_voxels: float, rotate_deg: Sequence[float],
                   method: str = SUBJECT) -> list[str]:
    """The wall of ``scenes/stress/thin_wall.toml`` (its object 1) made ``thickness_voxels``
    finest voxels of ``method`` thick and rotated by ``rotate_deg`` (degrees about x, y, z)."""
    wall = config.objects[1]
    thickness = thickness_voxels * finest_voxel(config, method)
    return [f"objects.1.extents={vec([thickness, *wall.extents[1:]])}",
            f"objects.1.rotate_deg={vec(rotate_deg)}"]


def wall_region(config):
    """(lo, hi) float64 world box holding the wall of ``thin_wall.toml`` (object 1, at its
    rotation) and its shadow on the ground plane (y = 0) along the directional light: what must
    lie in one cascade for the wall to be measured there."""
    wall = config.objects[1]
    half = np.asarray(wall.extents, np.float64) / 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    corners = corners @ rotation_matrix_deg(wall.rotate_deg).T + np.asarray(wall.translate)
    to_light = np.asarray(config.light.direction, np.float64)
    ground = corners - corners[:, 1:2] / to_light[1] * to_light   # along -to_light to y = 0
    points = np.vstack([corners, ground])
    return points.min(axis=0), points.max(axis=0)


def wall_anchor(config, cascade: int, phase: float | None = None,
                method: str = SUBJECT) -> list[float]:
    """The cascades' anchor (the camera position they are centred on) that puts
    :func:`wall_region` inside cascade ``cascade``'s box of ``method`` and outside every finer
    one: the region's centre for cascade 0; for cascade k > 0 that moved along +z until the
    region lies midway between the boxes of cascades k - 1 and k. ``phase`` (with snapping off,
    which centres the boxes on the anchor exactly) also moves it along x so that the wall's
    centre lies ``phase`` of a voxel of that cascade past a voxel boundary: 0 on a voxel plane
    (a thin wall square to x straddles two voxel columns), 0.5 in the middle of a voxel (it lies
    in one); in y and z the grid stays where snapping puts it. Raises ValueError if the region
    does not fit with a margin of a voxel."""
    cv = settings_of(config, method)
    if not 0 <= cascade < cv.cascade_count:
        raise ValueError(f"cascade {cascade} is not one of the scene's {cv.cascade_count}")
    lo, hi = wall_region(config)
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    sides = method_module(method).cascade_sides(cv.cascade_size, cv.cascade_count)
    outer = sides[cascade] / 2.0
    voxel = sides[cascade] / cv.cascade_resolution
    anchor = centre.copy()
    if cascade > 0:
        inner = sides[cascade - 1] / 2.0
        anchor[2] += (inner + outer) / 2.0   # centre.z + half.z < anchor.z - inner, and so on
        if (outer - inner) / 2.0 - half[2] <= voxel:
            raise ValueError(f"the wall and its shadow do not fit between cascades "
                             f"{cascade - 1} and {cascade}")
    if phase is not None:
        # The boxes' voxel boundaries lie at anchor + i * voxel (half a side is R / 2 voxels).
        # y and z stay on the snapped grid (multiples of the voxel); x carries the phase.
        anchor = np.round(anchor / voxel) * voxel
        wall_x = float(config.objects[1].translate[0])
        anchor[0] = wall_x - phase * voxel + voxel * round((anchor[0] - wall_x) / voxel)
    if np.any(half + np.abs(centre - anchor) >= outer - voxel):
        raise ValueError(f"the wall and its shadow do not fit in cascade {cascade}")
    return anchor.tolist()


def shadow_interior(position, truth, evaluated, band: float):
    """The true shadow's pixels at least ``band`` (world units) from every pixel of its edge
    (:func:`~cvcts_eval.metrics.away_from_edges`)."""
    return truth & away_from_edges(position, truth, evaluated, band)


@dataclass(frozen=True)
class WallJob(Job):
    """The thin wall rendered by its one method once per cascade of ``cascades`` and phase of
    ``phases``, the cascades' anchor moved (:func:`wall_anchor`) so that the wall and its shadow
    lie in that cascade, the wall's centre at that phase of its voxel; the view and Embree's
    truth stay. A row a (cascade, phase): :data:`~cvcts_eval.stress.jobs.SCORES`, ``leak`` (the
    lit share of :func:`shadow_interior` of the wall's true shadow on the ground, with a band of
    :data:`LEAK_BAND_VOXELS` voxels of that cascade), ``leak_pixels`` (its pixels) and
    ``in_cascade``, the share of them whose cone started in that cascade (1 by design)."""

    cascades: tuple[int, ...] = WALL_CASCADES
    phases: tuple[float, ...] = WALL_PHASES

    def run(self) -> list[dict]:
        try:
            return self._run()
        except (CvctsError, ValueError) as exc:
            # a refused scene or setting, a GL limit, a frame whose results cannot be right, a
            # wall that does not fit a cascade: this job's row says so, the suite goes on
            return refused(self.labels, exc)

    def _frames(self, scene, method: str, anchors):
        """The method's buffers and cascades at each anchor, the G-buffer and the renderer."""
        r = FrameRenderer(scene, [method])
        frames = []
        try:
            for anchor in anchors:
                r.frame(camera_position=anchor)
                frames.append(types.SimpleNamespace(
                    buffers=dict(r.read(method)),
                    cascades=r.methods[method].cascade_summaries()))
            return frames, r.read_gbuffer(), r.info.get("renderer")
        finally:
            r.release()

    def _run(self) -> list[dict]:
        (method,) = self.methods
        scene = load_scene(self.path, list(self.overrides))
        settings = [(k, phase, wall_anchor(scene.config, k, phase, method))
                    for k in self.cascades for phase in self.phases]
        frames, gbuffer, renderer_name = self._frames(scene, method, [a for *_, a in settings])
        reference = trace_reference(scene, gbuffer, soft_rays=0)
        truth = np.asarray(reference.hard, bool)
        ground = truth & reference.receivers["ground"]   # the wall's shadow, not its back face
        cv = settings_of(scene.config, method)
        rows = []
        for (k, phase, _), run in zip(settings, frames):
            check_results(scene, gbuffer, {method: run}, reference)
            metrics = mask_scores(run.buffers["shadow"], reference, gbuffer)
            shadowed, evaluated = masks(run.buffers)
            band = LEAK_BAND_VOXELS * cv.cascade_size * 2.0 ** k / cv.cascade_resolution
            interior = shadow_interior(gbuffer["position"], ground, evaluated, band)
            n = int(np.count_nonzero(interior))
            held = int(np.count_nonzero(interior & (run.buffers["cascade_index"] == k)))
            rows.append({**self.labels, "cascade": k, "phase": phase, "method": method,
                         "status": "ok", "renderer": renderer_name,
                         "reference_pixels": int(truth.sum()),
                         **{key: metrics.get(key) for key in SCORES},
                         "leak": int(np.count_nonzero(interior & ~shadowed)) / n if n else None,
                         "leak_pixels": n, "in_cascade": held / n if n else None})
        return rows


def leak_onset(rows: Sequence[Mapping], *, tolerance: float = 0.01) -> float | None:
    """The thinnest wall from which on, for every thicker wall too, at most ``tolerance`` of the
    true shadow's interior is lit (``leak``; ``None`` when even the thickest leaks). Rows of one
    variant, orientation and cascade; several rows of one thickness (the grid's phases) count at
    the worst of them."""
    worst: dict[float, float] = {}
    for r in rows:
        if r.get("status") == "ok":
            leak = r.get("leak")
            t = r["thickness_voxels"]
            worst[t] = math.inf if leak is None else max(leak, worst.get(t, -math.inf))
    onset = None
    for t in sorted(worst, reverse=True):
        if worst[t] > tolerance:
            break
        onset = t
    return onset


def _size_settings(size: Sequence[str], method: str) -> tuple[str, ...]:
    """More pixels inside the wall's shadow than at 96 x 96; at the full size the method's
    ``WALL_FULL`` (one resolution for every variant, the largest whose cascades fit the default
    memory budget)."""
    if is_quick(size):
        return ("render.width=144", "render.height=144")
    if tuple(size) == FULL:
        return tuple(setting(method, k, str(v))
                     for k, v in getattr(method_module(method), "WALL_FULL", {}).items())
    return ()


def _jobs(size: Sequence[str], thicknesses=WALL_THICKNESS, orientations=WALL_ORIENTATIONS,
          variants=None, cascades=WALL_CASCADES, phases=WALL_PHASES) -> list[Job]:
    jobs = []
    for m in methods_with("WALL_VARIANTS"):
        module = method_module(m)
        for variant, fmt in module.WALL_VARIANTS if variants is None else variants:
            base = (*size, *_size_settings(size, m), *ONE_FRAME,
                    setting(m, "voxelization", variant), setting(m, "voxel_format", fmt),
                    setting(m, module.SNAP_KEY, "false"))   # the anchor sets the phase
            config = load_scene(WALL, base).config
            jobs += [WallJob(WALL, (*base, *wall_overrides(config, t, rot, m)),
                             {"variant": variant, "voxel_format": fmt,
                              "orientation": orientation_label(rot),
                              "thickness_voxels": t}, (m,), tuple(cascades), tuple(phases))
                     for rot in orientations for t in thicknesses]
    return jobs


CASE = Case("thin-wall", _jobs,
            "a wall 0.05 to 4 finest voxels thick, square, turned and tilted, in each cascade, "
            "at two phases of its voxel grid: the light leaking through it")
