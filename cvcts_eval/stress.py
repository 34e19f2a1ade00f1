"""The numerical stress suite (issue 10): each case renders a family of scenes with CVCTS and CSM,
scores every frame against Embree on the same pixels, and returns one row per (frame, method).

Cases (``CASES``):

``scale``
    A scene scaled by 1e-3 and 1e3 with every length of its settings scaled alike
    (:func:`scaled_overrides`): the scores should be those at scale 1.
``far-origin``
    The scene and its camera moved by ``(x, 0, -2x)`` for x up to 1e7
    and 1e9 (:func:`moved_overrides`): the scores should be those at the origin. At 1e13 the
    placement leaves the bound the scene reader accepts (``config.PLACEMENT_BOUND``): the row
    records the refusal.
``elevation``
    A directional light 90 to 1 degrees above the ground, on the bare plane (any shadow is acne)
    and on a box standing on it (``scenes/stress/standing_box.toml``: false shadow and false lit
    against the elevation, its shadow in view down to 1 degree); at 2 and 1 degrees also CVCTS
    with each of :data:`GRAZING_REMEDIES` (settings that remove its acne there, and what they
    cost in false lit).
``thin-wall``
    A floating wall 0.05 to 4 finest voxels thick, square to the light, turned about the
    vertical and tilted in every axis (:data:`WALL_ORIENTATIONS`), for each voxelization variant
    and storage format, in each cascade (the cascades' anchor moved, not the view:
    :func:`wall_anchor`) and at two phases of the voxel grid (the wall centred on a voxel plane
    and in a voxel): the light leaking through it (the lit share of its true shadow's interior on
    the ground: :func:`shadow_interior`) against its thickness.
``seams``
    A fence's shadow running across the cascade boundaries (``scenes/stress/seams.toml``),
    with ``cvcts.cascade_blend`` 0, 0.05 and 0.1 and, for CSM, ``csm.blend_band`` 0 and 0.1
    (:data:`SEAM_SETTINGS`): each method's IoU and mismatch in bins of the signed distance to
    the nearest boundary (:func:`seam_distance`, in voxels; :func:`csm_seam_distance`, in
    texels), and the step across it (:func:`seam_jump`).
``camera-path``
    Camera moves of 0.1 and 1.5 finest voxels and turns of 0.5 degrees (:data:`PATH`): the
    flicker, the fraction of pixels that change lit/shadowed between consecutive frames where
    the truth did not (:func:`flicker`). Once with the view fixed and only CVCTS's cascades
    moving (snapping on and off: what the voxels themselves do), once with the camera moving
    (both methods, CSM's stable cascades on and off: what a viewer sees).

Run ``cvcts-eval stress --out DIR`` (or :func:`run_stress`): ``DIR/stress.json`` holds every row,
``DIR/<case>.png`` one figure a case, ``DIR/index.md`` the tables and the headline figures. The
default size is small (96 x 96 pixels, 3 x 128^3 voxels, 4 x 1024^2 shadow texels: llvmpipe's);
``--full`` renders at the scenes' own size and the methods' defaults (a GPU's job).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from .errors import ConfigError, CvctsError
from .resources import scene_dir

__all__ = ["CASES", "QUICK", "FULL", "scaled_overrides", "moved_overrides", "score",
           "run_case", "run_stress", "leak_onset", "flicker", "path_cameras", "sun",
           "seam_distance", "csm_seam_distance", "seam_jump", "wall_region", "wall_anchor",
           "shadow_interior"]

_SCENES = scene_dir()   # the checkout's scenes/, or the wheel's copy
BOX = _SCENES / "box_plane.toml"
PLANE = _SCENES / "stress" / "plane.toml"
WALL = _SCENES / "stress" / "thin_wall.toml"
SEAMS = _SCENES / "stress" / "seams.toml"
STANDING = _SCENES / "stress" / "standing_box.toml"

#: The small size: every frame renders in about a second on llvmpipe.
QUICK = ("render.width=96", "render.height=96", "cvcts.cascade_resolution=128",
         "csm.resolution=1024")
#: The scenes' own size and the methods' defaults.
FULL: tuple[str, ...] = ()
#: One frame a render, no warm-up: the suite scores, it does not time.
ONE_FRAME = ("timing.frames=1", "timing.warmup=0", "timing.repeats=1")
SCORES = ("iou", "mismatch", "false_lit", "false_shadow", "false_lit_of_shadow",
          "false_shadow_of_shadow", "method_shadowed", "reference_shadowed",
          "mismatch_away_from_edges", "false_lit_of_shadow_away_from_edges",
          "false_shadow_away_from_edges")


def _num(x: float) -> str:
    return repr(float(x))


def _vec(v: Iterable[float]) -> str:
    return "[" + ",".join(_num(c) for c in v) + "]"


def scaled_overrides(config, s: float) -> list[str]:
    """``--set`` overrides that scale every length of ``config`` (a ``SceneConfig``) by ``s``:
    the camera, the light's position, each object's placement and size, the cascades' side, the
    methods' distances. Angles, resolutions and biases given in voxels or texels stay."""
    cam = config.camera
    out = [f"camera.position={_vec(c * s for c in cam.position)}",
           f"camera.target={_vec(c * s for c in cam.target)}",
           f"camera.near={_num(cam.near * s)}", f"camera.far={_num(cam.far * s)}"]
    if config.light.position is not None:
        out.append(f"light.position={_vec(c * s for c in config.light.position)}")
    for i, o in enumerate(config.objects):
        key = f"objects.{i}."
        out.append(f"{key}translate={_vec(c * s for c in o.translate)}")
        if o.copy_spacing is not None:
            out.append(f"{key}copy_spacing={_num(o.copy_spacing * s)}")
        if o.mesh is not None:
            out.append(f"{key}fit_size={_num(o.fit_size * s)}" if o.fit_size is not None
                       else f"{key}scale={_vec(c * s for c in o.scale)}")
        elif o.primitive == "plane":
            out.append(f"{key}size={_vec(c * s for c in o.size)}")
        elif o.primitive == "box":
            out.append(f"{key}extents={_vec(c * s for c in o.extents)}")
        elif o.primitive == "sphere":
            out.append(f"{key}radius={_num(o.radius * s)}")
    out.append(f"cvcts.cascade_size={_num(config.cvcts.cascade_size * s)}")
    if config.cvcts.max_distance is not None:
        out.append(f"cvcts.max_distance={_num(config.cvcts.max_distance * s)}")
    out.append(f"csm.max_distance={_num(config.csm.resolved_max_distance() * s)}")
    return out


def moved_overrides(config, offset: Sequence[float]) -> list[str]:
    """``--set`` overrides that move every object, the camera and a point light by ``offset``."""
    d = [float(c) for c in offset]
    cam = config.camera
    out = [f"camera.position={_vec(a + b for a, b in zip(cam.position, d))}",
           f"camera.target={_vec(a + b for a, b in zip(cam.target, d))}"]
    if config.light.position is not None:
        out.append(f"light.position={_vec(a + b for a, b in zip(config.light.position, d))}")
    out += [f"objects.{i}.translate={_vec(a + b for a, b in zip(o.translate, d))}"
            for i, o in enumerate(config.objects)]
    return out


def score(path, overrides: Sequence[str] = (), *, methods=("cvcts", "csm"), extra=None,
          **labels) -> list[dict]:
    """Render ``path`` with ``overrides`` by each of ``methods`` that applies, score each against
    Embree (hard shadows, no voxel truth) and return one row a method: ``labels``, the method,
    the reference's shadowed pixels, :data:`SCORES` and ``extra(comparison, method)`` (a dict)
    when given. A scene the testbed refuses gives one row with ``status = "refused"`` and the
    reason."""
    from .compare import compare_scene
    from .scene import load_scene

    try:
        scene = load_scene(path, list(overrides))
        c = compare_scene(scene, soft_rays=0, voxel_truth=False, methods=methods)
    except ConfigError as exc:
        return [{**labels, "method": None, "status": "refused", "reason": str(exc)}]
    rows = []
    for m in methods:
        metrics = c.metrics.get(m, {})
        if metrics.get("applies") is False:
            continue
        rows.append({**labels, "method": m, "status": "ok", "renderer": c.metrics["renderer"],
                     "reference_pixels": int(c.reference.hard.sum()),
                     **{k: metrics.get(k) for k in SCORES},
                     **(extra(c, m) if extra is not None else {})})
    return rows


# -- the cases: each returns its frames as jobs (scene, overrides, methods, labels) --------------

@dataclass(frozen=True)
class Job:
    path: Path
    overrides: tuple[str, ...]
    labels: dict
    methods: tuple[str, ...] = ("cvcts", "csm")

    def run(self) -> list[dict]:
        return score(self.path, self.overrides, methods=self.methods, **self.labels)


def _scale(size: Sequence[str], scales=(1e-3, 1.0, 1e3)) -> list[Job]:
    from .scene import load_scene

    config = load_scene(BOX, [*size, *ONE_FRAME]).config
    return [Job(BOX, (*size, *ONE_FRAME, *scaled_overrides(config, s)), {"scale": s})
            for s in scales]


def _far_origin(size: Sequence[str],
                shifts=(0.0, 1e3, 1e4, 1e5, 1e6, 1e7, 1e9, 1e13)) -> list[Job]:
    from .scene import load_scene

    config = load_scene(BOX, [*size, *ONE_FRAME]).config
    return [Job(BOX, (*size, *ONE_FRAME, *moved_overrides(config, (x, 0.0, -2.0 * x))),
                {"shift": x}) for x in shifts]


def sun(elevation_deg: float, azimuth_deg: float = 0.0) -> list[float]:
    """The unit vector toward a sun ``elevation_deg`` above the ground (y up), from azimuth
    ``azimuth_deg`` (0: +x, 90: +z)."""
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    v = [math.cos(e) * math.cos(a), math.sin(e), math.cos(e) * math.sin(a)]
    return [0.0 if abs(c) < 1e-15 else c for c in v]


#: CVCTS settings that remove its acne under a grazing sun (below 5 degrees), each measured at
#: :data:`GRAZING` beside the defaults: what each costs in false lit on the standing box is the
#: trade.
GRAZING_REMEDIES = (("start_bias_voxels=2", ("cvcts.start_bias_voxels=2",)),
                    ("light_bias_max_voxels=32", ("cvcts.light_bias_max_voxels=32",)),
                    ("tracer=dda", ("cvcts.tracer=dda",)))
GRAZING = (2.0, 1.0)


def _elevation(size: Sequence[str], elevations=(90.0, 45.0, 15.0, 5.0, 2.0, 1.0),
               remedies=GRAZING_REMEDIES, grazing=GRAZING) -> list[Job]:
    scenes = ((PLANE, "plane"), (STANDING, "standing_box"))
    jobs = [Job(path, (*size, *ONE_FRAME, f"light.direction={_vec(sun(e))}"),
                {"elevation_deg": e, "scene": name, "setting": "defaults"})
            for e in elevations for path, name in scenes]
    jobs += [Job(path, (*size, *ONE_FRAME, f"light.direction={_vec(sun(e))}", *extra),
                 {"elevation_deg": e, "scene": name, "setting": setting}, ("cvcts",))
             for setting, extra in remedies for e in grazing for path, name in scenes]
    return jobs


WALL_THICKNESS = (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0)   # finest voxels (4: a coarsest voxel)
#: The wall's rotations (degrees about x, y, z, as ``rotate_deg``): square to the light, turned
#: about the vertical, and tilted about both horizontal axes as well (its faces then cross the
#: voxel grid diagonally in every axis: what a rasterizer without conservative coverage misses).
WALL_ORIENTATIONS = ((0.0, 0.0, 0.0), (0.0, 45.0, 0.0), (20.0, 30.0, 20.0), (35.0, 45.0, 35.0))
WALL_VARIANTS = (("raster", "r8"), ("msaa", "r8"), ("conservative", "r8"), ("compute", "r8"),
                 ("conservative", "r1"), ("compute", "bricks"))
#: The cascades the wall is measured in (0: the finest); each frame moves the cascades' anchor
#: (:func:`wall_anchor`), not the view, so the pixels and the truth are those of cascade 0.
WALL_CASCADES = (0, 1, 2)
#: Where the wall's centre lies in a voxel of the cascade it is measured in (:func:`wall_anchor`):
#: on a voxel plane and in the middle of a voxel; a leak is counted at the worse of the two.
WALL_PHASES = (0.0, 0.5)


def orientation_label(rotate_deg: Sequence[float]) -> str:
    """``"20/30/20"``: a wall's rotation about x, y and z, in degrees."""
    return "/".join(f"{a:g}" for a in rotate_deg)


def wall_overrides(config, thickness_voxels: float, rotate_deg: Sequence[float]) -> list[str]:
    """The wall of ``scenes/stress/thin_wall.toml`` (its object 1) made ``thickness_voxels``
    finest voxels thick and rotated by ``rotate_deg`` (degrees about x, y, z)."""
    c = config.cvcts
    voxel = c.cascade_size / c.cascade_resolution
    wall = config.objects[1]
    return [f"objects.1.extents={_vec([thickness_voxels * voxel, *wall.extents[1:]])}",
            f"objects.1.rotate_deg={_vec(rotate_deg)}"]


def wall_region(config):
    """(lo, hi) float64 world box holding the wall of ``thin_wall.toml`` (object 1, at its
    rotation) and its shadow on the ground plane (y = 0) along the directional light: what must
    lie in one cascade for the wall to be measured there."""
    import numpy as np

    from .scene import rotation_matrix_deg

    wall = config.objects[1]
    half = np.asarray(wall.extents, np.float64) / 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    corners = corners @ rotation_matrix_deg(wall.rotate_deg).T + np.asarray(wall.translate)
    to_light = np.asarray(config.light.direction, np.float64)
    ground = corners - corners[:, 1:2] / to_light[1] * to_light   # along -to_light to y = 0
    points = np.vstack([corners, ground])
    return points.min(axis=0), points.max(axis=0)


def wall_anchor(config, cascade: int, phase: float | None = None) -> list[float]:
    """The cascades' anchor (the camera position they are centred on) that puts
    :func:`wall_region` inside cascade ``cascade``'s box and outside every finer one: the
    region's centre for cascade 0; for cascade k > 0 that moved along +z until the region lies
    midway between the boxes of cascades k - 1 and k. ``phase`` (with ``cvcts.snap = false``,
    which centres the boxes on the anchor exactly) also moves it along x so that the wall's
    centre lies ``phase`` of a voxel of that cascade past a voxel boundary: 0 on a voxel plane
    (a thin wall square to x straddles two voxel columns), 0.5 in the middle of a voxel (it lies
    in one); in y and z the grid stays where snapping puts it. Raises ValueError if the region
    does not fit with a margin of a voxel."""
    import numpy as np

    from .cascades import cascade_sides

    cv = config.cvcts
    if not 0 <= cascade < cv.cascade_count:
        raise ValueError(f"cascade {cascade} is not one of the scene's {cv.cascade_count}")
    lo, hi = wall_region(config)
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    sides = cascade_sides(cv.cascade_size, cv.cascade_count)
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


def _thin_wall(size: Sequence[str], thicknesses=WALL_THICKNESS, orientations=WALL_ORIENTATIONS,
               variants=WALL_VARIANTS, cascades=WALL_CASCADES, phases=WALL_PHASES) -> list[Job]:
    from .scene import load_scene

    # more pixels inside the wall's shadow than at 96 x 96; at the full size one resolution for
    # every variant, the largest whose R8 cascades fit the default memory budget (3 x 1 GB)
    more = (("render.width=144", "render.height=144") if tuple(size) == QUICK else
            ("cvcts.cascade_resolution=1024",) if tuple(size) == FULL else ())
    jobs = []
    for variant, fmt in variants:
        base = (*size, *more, *ONE_FRAME, f"cvcts.voxelization={variant}",
                f"cvcts.voxel_format={fmt}", "cvcts.snap=false")   # the anchor sets the phase
        config = load_scene(WALL, base).config
        jobs += [WallJob(WALL, (*base, *wall_overrides(config, t, rot)),
                         {"variant": variant, "voxel_format": fmt,
                          "orientation": orientation_label(rot),
                          "thickness_voxels": t}, ("cvcts",), tuple(cascades), tuple(phases))
                 for rot in orientations for t in thicknesses]
    return jobs


#: The leak is counted this many voxels (of the wall's cascade) inside the true shadow's edges,
#: past any edge displacement of the cascade's voxels.
LEAK_BAND_VOXELS = 2.0


def mask_scores(shadow, reference, gbuffer) -> dict:
    """:data:`SCORES` of one shadow buffer against the reference, as
    :func:`~cvcts_eval.compare.score_run` gives them (the same pixels, threshold and edge band)
    without the image metrics (SSIM, FLIP) and boundary distances it also computes: the thin
    wall scores six frames a wall, and those would be most of its time."""
    import numpy as np

    from .compare import EVALUATION_VOXEL_WORLD
    from .metrics import EDGE_BAND_VOXELS, away_from_edges, evaluated_mask, mask_rates

    s = np.asarray(shadow, np.float64)
    truth = np.asarray(reference.hard) > 0
    evaluated = evaluated_mask(s, position=gbuffer["position"], normal=gbuffer["normal"],
                               to_light=reference.to_light)
    with np.errstate(invalid="ignore"):
        method = s > 0.5
    out = mask_rates(method, truth, evaluated)
    away = mask_rates(method, truth, away_from_edges(
        np.asarray(gbuffer["position"], np.float64), truth, evaluated,
        EDGE_BAND_VOXELS * EVALUATION_VOXEL_WORLD))
    out.update(mismatch_away_from_edges=away["mismatch"],
               false_lit_of_shadow_away_from_edges=away["false_lit_of_shadow"],
               false_shadow_away_from_edges=away["false_shadow"])
    return out


def shadow_interior(position, truth, evaluated, band: float):
    """The true shadow's pixels at least ``band`` (world units) from every pixel of its edge
    (:func:`~cvcts_eval.metrics.away_from_edges`)."""
    from .metrics import away_from_edges

    return truth & away_from_edges(position, truth, evaluated, band)


@dataclass(frozen=True)
class WallJob(Job):
    """The thin wall rendered once per cascade of ``cascades`` and phase of ``phases``, the
    cascades' anchor moved (:func:`wall_anchor`) so that the wall and its shadow lie in that
    cascade, the wall's centre at that phase of its voxel; the view and Embree's truth stay. A
    row a (cascade, phase): :data:`SCORES`, ``leak`` (the lit share of :func:`shadow_interior`
    of the wall's true shadow on the ground, with a band of :data:`LEAK_BAND_VOXELS` voxels of
    that cascade), ``leak_pixels`` (its pixels) and ``in_cascade``, the share of them whose
    cone started in that cascade (1 by design)."""

    cascades: tuple[int, ...] = WALL_CASCADES
    phases: tuple[float, ...] = WALL_PHASES

    def run(self) -> list[dict]:
        try:
            return self._run()
        except (CvctsError, ValueError) as exc:
            # a refused scene or setting, a GL limit, a frame whose results cannot be right, a
            # wall that does not fit a cascade: this job's row says so, the suite goes on
            return [{**self.labels, "method": None, "status": "refused", "reason": str(exc)}]

    def _run(self) -> list[dict]:
        import types

        import numpy as np

        from .compare import check_results, trace_reference
        from .gl.frame import FrameRenderer
        from .scene import load_scene

        scene = load_scene(self.path, list(self.overrides))
        settings = [(k, phase, wall_anchor(scene.config, k, phase))
                    for k in self.cascades for phase in self.phases]
        r = FrameRenderer(scene, ["cvcts"])
        frames = []
        try:
            for _, _, anchor in settings:
                r.frame(camera_position=anchor)
                frames.append(types.SimpleNamespace(
                    buffers=dict(r.read("cvcts")), cascades=r.methods["cvcts"].cascade_summaries()))
            gbuffer, renderer_name = r.read_gbuffer(), r.info.get("renderer")
        finally:
            r.release()
        reference = trace_reference(scene, gbuffer, soft_rays=0)
        truth = np.asarray(reference.hard, bool)
        ground = truth & reference.receivers["ground"]   # the wall's shadow, not its back face
        cv = scene.config.cvcts
        rows = []
        for (k, phase, _), run in zip(settings, frames):
            check_results(scene, gbuffer, {"cvcts": run}, reference)
            metrics = mask_scores(run.buffers["shadow"], reference, gbuffer)
            shadowed, evaluated = _masks(run.buffers)
            band = LEAK_BAND_VOXELS * cv.cascade_size * 2.0 ** k / cv.cascade_resolution
            interior = shadow_interior(gbuffer["position"], ground, evaluated, band)
            n = int(np.count_nonzero(interior))
            held = int(np.count_nonzero(interior & (run.buffers["cascade_index"] == k)))
            rows.append({**self.labels, "cascade": k, "phase": phase, "method": "cvcts",
                         "status": "ok", "renderer": renderer_name,
                         "reference_pixels": int(truth.sum()),
                         **{key: metrics.get(key) for key in SCORES},
                         "leak": int(np.count_nonzero(interior & ~shadowed)) / n if n else None,
                         "leak_pixels": n, "in_cascade": held / n if n else None})
        return rows


def _masks(buffers, threshold: float = 0.5):
    """(shadowed, evaluated) boolean masks of a method's shadow buffer (NaN: no geometry)."""
    import numpy as np

    shadow = np.asarray(buffers["shadow"], np.float64)
    evaluated = np.isfinite(shadow)
    with np.errstate(invalid="ignore"):
        return shadow > threshold, evaluated


def flicker(before, after, truth_before=None, truth_after=None) -> float | None:
    """The fraction of pixels, evaluated in both frames and whose truth did not change, whose
    method state (lit or shadowed) changed: ``before`` and ``after`` are (shadowed, evaluated)
    mask pairs; without the truth (a fixed view) every evaluated pixel counts."""
    import numpy as np

    both = before[1] & after[1]
    if truth_before is not None:
        both &= truth_before == truth_after
    n = int(np.count_nonzero(both))
    return None if n == 0 else int(np.count_nonzero((before[0] != after[0]) & both)) / n


#: The path's segments: (name, step in finest voxels or degrees, steps, kind).
PATH = (("sub-voxel", 0.1, 4, "move"), ("multi-voxel", 1.5, 4, "move"),
        ("rotation", 0.5, 4, "turn"))
#: The direction of the path's moves (not along a grid axis, so every axis crosses cells).
PATH_DIRECTION = (0.8, 0.36, 0.48)


def path_cameras(config, segment) -> list[tuple[list[float], list[float]]]:
    """The (position, target) of each frame of one of :data:`PATH`'s segments, from the scene's
    camera: moves of ``step`` finest voxels along :data:`PATH_DIRECTION` (target alike), or turns
    of ``step`` degrees of the target about the camera's vertical."""
    import numpy as np

    _, step, steps, kind = segment
    cam = config.camera
    p, t = np.asarray(cam.position, np.float64), np.asarray(cam.target, np.float64)
    voxel = config.cvcts.cascade_size / config.cvcts.cascade_resolution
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
    """One segment of the camera path for one setting: ``mode = "view"`` moves the camera (both
    methods, truth traced each frame); ``"cascades"`` keeps the view and moves only CVCTS's
    cascades' anchor (``FrameRenderer.frame(camera_position)``), so the truth stays put."""

    path: Path
    overrides: tuple[str, ...]
    segment: tuple
    mode: str
    labels: dict
    methods: tuple[str, ...] = ("cvcts", "csm")

    def run(self) -> list[dict]:
        from .compare import compare_scene
        from .gl.frame import FrameRenderer
        from .scene import load_scene

        try:
            scene = load_scene(self.path, list(self.overrides))
        except ConfigError as exc:
            return [{**self.labels, "method": None, "status": "refused", "reason": str(exc)}]
        cams = path_cameras(scene.config, self.segment)
        frames: dict[str, list] = {}
        truths = []
        renderer_name = None
        if self.mode == "cascades":
            r = FrameRenderer(scene, ["cvcts"])
            try:
                for position, _ in cams:
                    r.frame(camera_position=position)
                    frames.setdefault("cvcts", []).append(_masks(r.read("cvcts")))
                renderer_name = r.info.get("renderer")
            finally:
                r.release()
        else:
            for position, target in cams:
                sc = load_scene(self.path, [*self.overrides, f"camera.position={_vec(position)}",
                                            f"camera.target={_vec(target)}"])
                c = compare_scene(sc, soft_rays=0, voxel_truth=False, methods=self.methods)
                renderer_name = c.metrics["renderer"]
                truths.append(c.reference.hard)
                for m, run in c.runs.items():
                    frames.setdefault(m, []).append(_masks(run.buffers))
        rows = []
        for m, masks in frames.items():
            for k in range(1, len(masks)):
                tb, ta = (truths[k - 1], truths[k]) if truths else (None, None)
                rows.append({**self.labels, "segment": self.segment[0], "mode": self.mode,
                             "method": m, "status": "ok", "renderer": renderer_name,
                             "step": k, "flicker": flicker(masks[k - 1], masks[k], tb, ta)})
        return rows


def _camera_path(size: Sequence[str], segments=PATH) -> list:
    base = (*size, *ONE_FRAME)
    jobs = []
    for segment in segments:
        for snap in (True, False):
            jobs.append(PathJob(BOX, (*base, f"cvcts.snap={str(snap).lower()}"), segment,
                                "cascades", {"snap": snap}))
        jobs.append(PathJob(BOX, base, segment, "view", {"snap": True, "stable": True}))
        jobs.append(PathJob(BOX, (*base, "csm.stable=false"), segment, "view",
                            {"snap": True, "stable": False}, ("csm",)))
    return jobs


#: Bin edges of the signed distance to a cascade boundary, in voxels of the finer cascade
#: (negative: inside it).
SEAM_BINS = (-48.0, -32.0, -24.0, -16.0, -12.0, -8.0, -4.0, 0.0, 4.0, 8.0, 16.0, 32.0, 48.0)
SEAM_BLENDS = (0.0, 0.05, 0.1)


def seam_distance(position, cascades):
    """(H, W) signed distance of each pixel's world position to the nearest boundary between two
    of ``cascades`` (their ``summary()`` dicts), in voxels of the finer of the two: negative
    inside the finer cascade's box, positive outside it (in the coarser one); NaN without
    geometry or outside every cascade."""
    import numpy as np

    p = np.asarray(position, np.float64)
    best = np.full(p.shape[:2], np.nan)
    for c in cascades[:-1]:
        lo = np.asarray(c["center"], np.float64) - c["size"] / 2.0
        t = np.minimum(p - lo, lo + c["size"] - p)       # per axis, positive inside
        inside = np.min(t, axis=-1)                       # L-inf depth into the box
        outside = np.linalg.norm(np.maximum(-t, 0.0), axis=-1)
        s = np.where(inside >= 0, -inside, outside) / c["voxel_size"]
        closer = np.isfinite(s) & ~(np.abs(best) <= np.abs(s))
        best = np.where(closer, s, best)
    return best


def csm_seam_distance(position, camera, cascades):
    """(H, W) signed distance of each pixel's view depth (along the camera's axis, as the CSM
    pass selects its cascade) to the nearest split between two of ``cascades``
    (``csm_math.CsmCascade``), in texels of the finer of the two: negative in the finer
    cascade; NaN without geometry."""
    import numpy as np

    p = np.asarray(position, np.float64)
    cam = np.asarray(camera.position, np.float64)
    forward = np.asarray(camera.target, np.float64) - cam
    forward /= np.linalg.norm(forward)
    depth = (p - cam) @ forward
    best = np.full(p.shape[:2], np.nan)
    for c in cascades[:-1]:
        s = (depth - c.split_far) / c.texel_size
        closer = np.isfinite(s) & ~(np.abs(best) <= np.abs(s))
        best = np.where(closer, s, best)
    return best


#: The blend setting of each method the seams case measures, and its values.
SEAM_SETTINGS = {"cvcts": ("cvcts.cascade_blend", SEAM_BLENDS),
                 "csm": ("csm.blend_band", (0.0, 0.1))}


@dataclass(frozen=True)
class SeamJob:
    """The seams scene rendered by ``method`` with its blend setting (:data:`SEAM_SETTINGS`) at
    ``blend``: the IoU and mismatch in bins of the signed distance to a cascade boundary
    (:func:`seam_distance` for CVCTS, in voxels; :func:`csm_seam_distance` for CSM, in
    texels)."""

    overrides: tuple[str, ...]
    blend: float
    bins: tuple[float, ...] = SEAM_BINS
    method: str = "cvcts"

    def run(self) -> list[dict]:
        import numpy as np

        from .compare import compare_scene
        from .csm_math import fit_cascades
        from .scene import load_scene

        key = SEAM_SETTINGS[self.method][0]
        scene = load_scene(SEAMS, [*self.overrides, f"{key}={self.blend!r}"])
        c = compare_scene(scene, soft_rays=0, voxel_truth=False, methods=(self.method,))
        run = c.runs[self.method]
        method, evaluated = _masks(run.buffers)
        truth = np.asarray(c.reference.hard, bool)
        cfg = scene.config
        if self.method == "cvcts":
            s = seam_distance(c.gbuffer["position"], run.cascades)
        else:   # the cascades the CSM pass fits (the same float64 function, the same inputs)
            st = cfg.csm
            cascades = fit_cascades(cfg.camera, cfg.render.width / cfg.render.height,
                                    cfg.light.direction, scene.bounds,
                                    count=st.cascade_count, split_lambda=st.split_lambda,
                                    max_distance=st.resolved_max_distance(),
                                    resolution=st.resolution, stable=st.stable)
            s = csm_seam_distance(c.gbuffer["position"], cfg.camera, cascades)
        rows = []
        for lo, hi in zip(self.bins[:-1], self.bins[1:]):
            sel = evaluated & (s >= lo) & (s < hi)
            union = int(np.count_nonzero(sel & (method | truth)))
            n = int(np.count_nonzero(sel))
            rows.append({"blend": self.blend, "bin_lo": lo, "bin_hi": hi, "method": self.method,
                         "status": "ok", "renderer": c.metrics["renderer"], "pixels": n,
                         "shadow_pixels": union,
                         "iou": (int(np.count_nonzero(sel & method & truth)) / union
                                 if union else None),
                         "mismatch": (int(np.count_nonzero(sel & (method != truth))) / n
                                      if n else None)})
        return rows


def _seams(size: Sequence[str], settings=None) -> list:
    # the small size has too few pixels a bin at 96 x 96: 256 x 256 (still about a second)
    more = ("render.width=256", "render.height=256") if tuple(size) == QUICK else ()
    settings = SEAM_SETTINGS if settings is None else settings
    return [SeamJob((*size, *more, *ONE_FRAME), b, method=m)
            for m, (_, blends) in settings.items() for b in blends]


def seam_jump(rows: Sequence[Mapping], key: str = "mismatch") -> float | None:
    """The step of ``key`` across the boundary: the bin just outside (``[0, next)``) minus the
    bin just inside (``[prev, 0)``), from one blend's rows."""
    inside = [r for r in rows if r["bin_hi"] == 0.0]
    outside = [r for r in rows if r["bin_lo"] == 0.0]
    if not inside or not outside or None in (inside[0][key], outside[0][key]):
        return None
    return outside[0][key] - inside[0][key]


@dataclass(frozen=True)
class Case:
    name: str
    run: Callable
    description: str


CASES = {c.name: c for c in (
    Case("scale", _scale, "box_plane scaled by 1e-3 and 1e3, its settings alike"),
    Case("far-origin", _far_origin, "box_plane and its camera moved by (x, 0, -2x)"),
    Case("elevation", _elevation, "a sun 90 to 1 degrees high on the bare plane and on a box "
                                  "standing on it; at 2 and 1 degrees CVCTS's acne remedies too"),
    Case("thin-wall", _thin_wall,
         "a wall 0.05 to 4 finest voxels thick, square, turned and tilted, in each cascade, at "
         "two phases of its voxel grid: the light leaking through it"),
    Case("seams", _seams, "a fence's shadow across the cascade boundaries, CVCTS's "
                          "cascade_blend 0, 0.05 and 0.1 and CSM's blend_band 0 and 0.1: the "
                          "error against the distance to a boundary"),
    Case("camera-path", _camera_path,
         "sub-voxel and multi-voxel camera moves and a turn: pixels that flicker between frames"),
)}


def _check_cases(names: list[str]) -> list[str]:
    for n in names:
        if n not in CASES:
            raise CvctsError("--case", n, f"unknown stress case; known: {', '.join(CASES)}")
    return names


def run_case(name: str, size: Sequence[str] = QUICK, *, progress: bool = False, **kw) -> list[dict]:
    """The rows of case ``name`` at ``size`` (:data:`QUICK` or :data:`FULL` overrides)."""
    _check_cases([name])
    from tqdm import tqdm

    rows = []
    for job in tqdm(CASES[name].run(size, **kw), desc=name, disable=not progress, leave=False):
        rows += [{"case": name, **r} for r in job.run()]
    return rows


def leak_onset(rows: Sequence[Mapping], *, tolerance: float = 0.01) -> float | None:
    """The thinnest wall from which on, for every thicker wall too, at most ``tolerance`` of the
    true shadow's interior is lit (``leak``; ``None`` when even the thickest leaks). Rows of one
    variant, orientation and cascade; several rows of one thickness (the grid's phases) count at the
    worst of them."""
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


def run_stress(out, cases: Sequence[str] = (), *, full: bool = False,
               progress: bool = True) -> list[dict]:
    """Every case (or ``cases``) into ``out``: ``stress.json``, a figure a case, ``index.md``;
    the folder is written whole or not at all."""
    from .files import claim_output, write_folder
    from .render import json_writer
    from .raytrace import cache_dir, check_cache_dir
    from .stress_report import figure_writers, index_markdown

    names = _check_cases(list(cases) or list(CASES))
    inputs = [scene_dir(), cache_dir()]
    out = claim_output(out, "stress", inputs)   # before any work
    check_cache_dir()
    size = FULL if full else QUICK
    rows = []
    for n in names:
        rows += run_case(n, size, progress=progress)
    renderers = sorted({r["renderer"] for r in rows if r.get("renderer")})
    document = {"size": "full" if full else "quick", "overrides": list(size),
                "renderer": ", ".join(renderers) or None, "rows": rows}
    writers = {"stress.json": json_writer(document), **figure_writers(rows),
               "index.md": lambda p: p.write_text(index_markdown(document))}
    write_folder(out, writers, "stress", inputs)
    return rows

