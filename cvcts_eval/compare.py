"""``cvcts-eval compare``: every shadow method and Embree on exactly the same pixels.

All methods run in the same frames over one shared G-buffer; its points, read back from the GPU,
are what Embree traces from, so the comparison measures shadow error alone, not rasterization
differences; an independent Embree primary-ray render checks the G-buffer itself. Writes the
G-buffer (``position.npy``, ``normal.npy``), per method ``shadow_<m>.npy``, ``image_<m>.png``,
``diff_<m>.png``, ``timings_<m>.json`` and its own views, plus ``shadow_reference.npy`` (uint8:
1 occluded, 0 lit or no geometry), ``shadow_soft_reference.npy`` (and ``.png``), per method
``softdiff_<m>.png`` (its shadow against the soft reference), ``image_reference.png``,
``metrics.json``, ``diff_legend.png``, ``side_by_side.png`` and ``records.jsonl``/``records.csv``
(one :class:`~cvcts_eval.records.RunRecord` per method). For a method with voxels (CVCTS), also
its voxel truth (:mod:`cvcts_eval.reference.voxel_truth`): ``shadow_voxel_truth_<m>.npy``,
``diff_voxel_truth_<m>.png`` (the voxels' own error against the mesh truth) and the
``representation_*`` / ``tracing_*`` figures in its metrics.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import ResultError
from .files import claim_output, write_folder
from .gl.gbuffer import BACKGROUND
from .images import (diff_image, save_diff_legend, shadow_image, side_by_side, soft_diff_image,
                     write_png)
from .methods import applies, method_label, method_names
from .metrics import evaluated_mask, light_directions, mask_rates, shadow_metrics
from .records import SOFT_REFERENCE_LIGHT, flat_settings, point_key, scene_sha256
from .reference.cache import check_cache_dir
from .reference.embree import EmbreeScene
from .reference.primary_rays import check_gbuffer
from .reference.shadow_rays import hard_shadows_cached, soft_shadows_cached
from .reference.voxel_truth import voxel_truth_shadows
from .render import gbuffer_writers, json_writer, method_writers, records_writers, scene_inputs
from .runs.frames import run_methods
from .runs.record import run_record, timings_document

__all__ = ["compare_to_folder", "compare_scene", "shade_reference", "Reference",
           "trace_reference", "score_run", "score_voxel_truth", "Comparison", "reference_inputs",
           "diff_images", "diff_writers", "receivers", "RECEIVER_KINDS",
           "EVALUATION_VOXEL_WORLD", "reference_key", "shared_reference", "forget_shared"]


def shade_reference(albedo, normal, to_light, occlusion, background) -> np.ndarray:
    """The shaded image of a shadow buffer, by the same formula as ``shaders/include/shading.glsl``.

    albedo : (H, W, 3) uint8; normal, to_light : (H, W, 3); occlusion : (H, W) in [0, 1], NaN
    where no geometry. Returns (H, W, 3) uint8.
    """
    a = np.asarray(albedo, np.float64) / 255.0
    lam = np.clip(np.sum(np.asarray(normal, np.float64) * to_light, axis=-1), 0.0, None)
    occ = np.nan_to_num(np.asarray(occlusion, np.float64), nan=0.0)
    linear = a * (0.18 + 0.82 * lam * (1.0 - occ))[..., None]
    rgb = np.clip(linear, 0.0, 1.0) ** (1.0 / 2.2)
    out = np.round(np.nan_to_num(rgb) * 255.0).astype(np.uint8)
    out[np.isnan(occlusion)] = np.round(np.asarray(background) * 255.0).astype(np.uint8)
    return out


@dataclass
class Reference:
    """Embree's verdict on the G-buffer's points: hard shadows, the soft (cone) fraction, the
    shaded reference image and the primary-ray check of the G-buffer itself."""

    hard: np.ndarray
    soft: np.ndarray | None
    image: np.ndarray
    to_light: np.ndarray
    gbuffer_check: dict
    summary: dict
    #: receiver kind -> (H, W) bool: the pixels whose surface is that kind (:func:`receivers`)
    receivers: dict = field(default_factory=dict)
    #: (H, W) bool: the G-buffer's pixels that hold geometry (None: not known, every pixel)
    geometry: np.ndarray | None = None

    def shadow_buffer(self) -> np.ndarray:
        """The hard shadows as a method's shadow buffer: float32, 1 occluded, 0 lit, NaN where
        there is no geometry (so the pictures of both draw the same sky)."""
        out = self.hard.astype(np.float32)
        if self.geometry is not None:
            out[~self.geometry] = np.nan
        return out


def trace_reference(scene, gbuffer: dict, *, soft_rays: int = 16) -> Reference:
    """Trace the reference from the read-back G-buffer (cached by content hash: a sweep traces
    it once per scene, camera, light and size). The soft reference's cone is the light's own
    (``[light] angular_diameter_deg``, or a point light's ``radius``), whatever a method's
    settings: one soft reference per scene and view, shared by every method and point."""
    cfg = scene.config
    position, normal = gbuffer["position"], gbuffer["normal"]
    start = time.perf_counter()
    embree = EmbreeScene(scene)
    hard = hard_shadows_cached(scene, position, normal, embree=embree)
    seconds = time.perf_counter() - start
    hard_traced = embree.last_rays_per_second is not None   # None: it came from the cache
    soft, soft_traced = None, None
    start_soft = time.perf_counter()
    if soft_rays > 0:
        before, embree.last_rays_per_second = embree.last_rays_per_second, None
        soft = soft_shadows_cached(scene, position, normal, rays_per_pixel=soft_rays,
                                   embree=embree)
        soft_traced = embree.last_rays_per_second is not None
        if not soft_traced:
            embree.last_rays_per_second = before
    soft_seconds = time.perf_counter() - start_soft if soft_rays > 0 else None
    check = check_gbuffer(scene, position)
    light = cfg.light
    to_light = light_directions(position, light.type,
                                light.direction if light.type == "directional" else light.position)
    image = shade_reference(gbuffer["albedo"], normal, to_light,
                            np.where(np.isnan(position[..., 0]), np.nan, hard.astype(np.float64)),
                            BACKGROUND)
    summary = {
        "method": "embree hard shadows from the read-back G-buffer",
        "rays": int(np.count_nonzero(~np.isnan(position[..., 0]))),
        # None when the result came from the cache (nothing was traced)
        "rays_per_second": embree.last_rays_per_second,
        "seconds_including_cache": seconds,
        "soft_seconds_including_cache": soft_seconds,
        "hard_traced": hard_traced, "soft_traced": soft_traced,
        "soft_rays_per_pixel": soft_rays,
        # the scalars only: per-pixel arrays (masks, errors) stay out of the JSON
        "gbuffer_check": {k: v for k, v in check.items() if np.ndim(v) == 0},
    }
    return Reference(hard, soft, image, to_light, check, summary,
                     receivers(scene, check["prim_id"], ~check["disagree_mask"]),
                     ~np.isnan(position[..., 0]))


#: What each receiver kind of :func:`receivers` holds.
RECEIVER_KINDS = {"ground": "the plane primitives (the ground the shadows fall on)",
                  "occluder": "every other object's surface (the occluders' own shadows)"}


def receivers(scene, prim_id, agree) -> dict:
    """The pixels of each receiver kind (:data:`RECEIVER_KINDS`), by the ray tracer's primary
    hit where it agrees with the G-buffer: ``{"ground": (H, W) bool, "occluder": ...}``."""
    prim = np.asarray(prim_id)
    counts = [len(o.faces) for o in scene.objects]
    first = np.cumsum([0] + counts[:-1])
    hit = (prim >= 0) & np.asarray(agree, bool)
    index = np.full(prim.shape, -1)
    index[hit] = np.searchsorted(first, prim[hit], side="right") - 1
    ground = [i for i, o in enumerate(scene.objects) if o.label == "plane"]
    is_ground = np.isin(index, ground) & hit
    return {"ground": is_ground, "occluder": hit & ~is_ground}


#: The voxel the evaluation's edge band is measured in (``metrics.EDGE_BAND_VOXELS`` of them):
#: the finest voxel of the thesis's main CVCTS setting, 32 / 512 world units, for every method
#: and every setting, so that "mismatch away from edges" counts the same pixels for all of them.
#: A constant, not the defaults': records and golden figures keep their meaning when the
#: defaults change (tests/test_compare.py).
EVALUATION_VOXEL_WORLD = 32.0 / 512


def reference_inputs(scene, soft_rays: int) -> dict:
    """What a method's scores depend on beyond its own settings and the scene (whose light, its
    size included, the scene hash holds): part of every record's id. No method's setting is
    here: a CSM record's id does not change with a CVCTS setting."""
    return {"soft_rays_per_pixel": int(soft_rays), "soft_reference": SOFT_REFERENCE_LIGHT,
            "evaluation_voxel_world": EVALUATION_VOXEL_WORLD}


def score_run(scene, run, reference: Reference) -> dict:
    """:func:`cvcts_eval.metrics.shadow_metrics` of one method's run against the reference."""
    cfg = scene.config
    b = run.buffers
    return shadow_metrics(b["shadow"], reference.hard, position=b["position"], normal=b["normal"],
                          to_light=reference.to_light,
                          finest_voxel_size=EVALUATION_VOXEL_WORLD,
                          camera_position=cfg.camera.position, soft_reference=reference.soft,
                          image_reference=reference.image, cascade_index=b["cascade_index"],
                          image_method=b["image"], cascades=run.cascades or None,
                          receivers=reference.receivers)


def score_voxel_truth(scene, run, reference: Reference, origin, *, threshold: float) -> dict:
    """Split a voxel method's error (:mod:`cvcts_eval.reference.voxel_truth`): ``representation_<rate>``
    of the voxel truth against the mesh truth, ``tracing_<rate>`` of the method against the
    voxel truth, for the rates of :func:`cvcts_eval.metrics.mask_rates` over the evaluated
    pixels. Sets ``run.buffers["shadow_voxel_truth"]`` (uint8) and frees ``run.voxels``."""
    b = run.buffers
    start = time.perf_counter()
    evaluated = evaluated_mask(b["shadow"], position=b["position"], normal=b["normal"],
                               to_light=reference.to_light)
    cascades, occupancies = run.voxels
    truth = voxel_truth_shadows(scene, b["position"], b["normal"], reference.to_light, cascades,
                                occupancies, evaluated=evaluated, origin=origin)
    run.voxels = None
    b["shadow_voxel_truth"] = truth
    with np.errstate(invalid="ignore"):
        method_mask = b["shadow"] > threshold
    out = {"voxel_truth_seconds": time.perf_counter() - start}
    for prefix, mine, against in (("representation", truth > 0, reference.hard > 0),
                                  ("tracing", method_mask, truth > 0)):
        rates = mask_rates(mine, against, evaluated)
        for key in ("iou", "mismatch", "false_shadow", "false_lit"):
            out[f"{prefix}_{key}"] = rates[key]
    return out


def reference_columns(reference: Reference) -> dict:
    """The reference's scalars for a run record (``reference.*`` columns)."""
    check = reference.summary["gbuffer_check"]
    return {"rays": reference.summary["rays"],
            "soft_rays_per_pixel": reference.summary["soft_rays_per_pixel"],
            "gbuffer_agree_fraction": check.get("agree_fraction"),
            # wall time of the hard and the soft reference, traced or read from the cache
            # (where a multi-GPU sweep spends its CPU: issue 11)
            "hard_seconds": reference.summary["seconds_including_cache"],
            "soft_seconds": reference.summary.get("soft_seconds_including_cache"),
            # True: traced by this process; False: read from the cache (None: no soft one)
            "hard_traced": reference.summary.get("hard_traced"),
            "soft_traced": reference.summary.get("soft_traced")}


@dataclass
class Comparison:
    """What :func:`compare_scene` returns."""

    scene: object
    gbuffer: dict
    runs: dict                       # name -> MethodRun, for the methods that apply
    not_applicable: dict             # name -> reason
    reference: Reference
    metrics: dict                    # name -> metrics, or {"applies": False, "reason"}; "reference"
    info: dict
    origin: np.ndarray
    records: list = field(default_factory=list)


#: The least share of pixels on which the G-buffer and Embree's primary rays must agree (both
#: miss, or both hit within 1e-3 of the distance) for a run to be scored: rounding moves a few
#: silhouette pixels (the shipped scenes agree on 99.9% and more), a lost object many more.
GBUFFER_AGREE_MIN = 0.98
#: ... but this many pixels may always disagree (a 2 x 2 image has no room for a share).
GBUFFER_DISAGREE_ALLOWED = 4


def check_results(scene, gbuffer: dict, runs: dict, reference: Reference) -> None:
    """Refuse to score a frame whose results cannot be right (:class:`ResultError`, exit 3):
    the G-buffer disagrees with Embree's primary rays beyond rounding (an object lost to float32,
    a depth range the depth buffer cannot hold), or a method's shadow buffer is empty (NaN) on
    G-buffer pixels that hold geometry."""
    check = reference.gbuffer_check
    pixels = int(np.asarray(check["disagree_mask"]).size)
    allowed = max(GBUFFER_DISAGREE_ALLOWED, int((1.0 - GBUFFER_AGREE_MIN) * pixels))
    if check["disagree_count"] > allowed:
        raise ResultError(
            scene.config.source, "reference.gbuffer_check",
            f"the GPU's G-buffer and Embree's primary rays agree on only "
            f"{check['agree_fraction']:.2%} of {pixels:,} pixels (at least "
            f"{GBUFFER_AGREE_MIN:.0%} needed; {check['gpu_only_hits']:,} hit only on the GPU, "
            f"{check['reference_only_hits']:,} only in Embree): no figure of this frame would "
            f"be right; look for geometry far from the camera or a near/far range float32 "
            f"cannot hold")
    geometry = np.isfinite(np.asarray(gbuffer["position"])).all(axis=-1)
    for name, run in runs.items():
        empty = geometry & np.isnan(np.asarray(run.buffers["shadow"], np.float64))
        if int(empty.sum()) > GBUFFER_DISAGREE_ALLOWED:
            raise ResultError(
                scene.config.source, f"{name}.shadow",
                f"the {name} shadow buffer is empty on {int(empty.sum()):,} of "
                f"{int(geometry.sum()):,} pixels that hold geometry: no figure of this frame "
                f"would be right")


# --- one frame's G-buffer and reference, shared by the next frame of the same pixels

#: The last shared frame of this process: ``(key, G-buffer, Reference)``, or empty. One is
#: enough: a sweep's points of one scene come one after another.
_LAST_FRAME: dict = {}


def reference_key(scene, soft_rays: int, scene_hash: str | None = None) -> str:
    """What a :class:`Reference` depends on besides the G-buffer's pixels, as a hash: the record
    identity of the scene without a method (its content, :func:`~cvcts_eval.records.
    scene_sha256`; the common sections camera, light, render and timing; :func:`reference_inputs`)
    and the objects' labels (the receivers). No method's own section is in it."""
    extra = {**reference_inputs(scene, soft_rays), "labels": [o.label for o in scene.objects]}
    return point_key(scene_hash or scene_sha256(scene), "", flat_settings(scene.config, None),
                     extra=extra)


def _same_pixels(a: dict, b: dict) -> bool:
    """Whether two read-back G-buffers hold the same arrays, bit for bit (NaN and -0.0 too)."""
    if a.keys() != b.keys():
        return False
    for name, x in a.items():
        x, y = np.ascontiguousarray(x), np.ascontiguousarray(b[name])
        if x.dtype != y.dtype or x.shape != y.shape or not np.array_equal(
                x.reshape(-1).view(np.uint8), y.reshape(-1).view(np.uint8)):
            return False
    return True


def _freeze(*groups) -> None:
    """Make the shared frame's arrays read-only: a later writer fails instead of changing what
    the next point is scored against."""
    for group in groups:
        for a in group:
            if isinstance(a, np.ndarray):
                a.flags.writeable = False


def _reused(reference: Reference, seconds: float) -> Reference:
    """The last frame's reference, for a frame of the same pixels: nothing traced, nothing read
    from the disk cache (``reference.hard_traced`` False, the seconds those of the lookup)."""
    soft = reference.soft is not None
    summary = {**reference.summary, "rays_per_second": None, "seconds_including_cache": seconds,
               "soft_seconds_including_cache": 0.0 if soft else None,
               "hard_traced": False, "soft_traced": False if soft else None}
    return replace(reference, summary=summary)


def shared_reference(scene, gbuffer: dict, *, soft_rays: int, key: str) -> Reference:
    """:func:`trace_reference`, or the last shared frame's reference when ``key``
    (:func:`reference_key`) and every G-buffer array are the same: then the reference, its
    primary-ray check, shading and receivers would be the same too. The frame traced here is
    kept (read-only) for the next one."""
    start = time.perf_counter()
    last = _LAST_FRAME.get("frame")
    if last is not None and last[0] == key and _same_pixels(last[1], gbuffer):
        return _reused(last[2], time.perf_counter() - start)
    forget_shared()   # free the last frame before this one is traced
    reference = trace_reference(scene, gbuffer, soft_rays=soft_rays)
    _freeze(gbuffer.values(), (reference.hard, reference.soft, reference.image,
                               reference.to_light, reference.geometry),
            reference.gbuffer_check.values(),
            reference.receivers.values())
    _LAST_FRAME["frame"] = (key, gbuffer, reference)
    return reference


def forget_shared() -> None:
    """Drop the shared frame (:func:`shared_reference`)."""
    _LAST_FRAME.clear()


def compare_scene(scene, *, soft_rays: int = 16, progress: bool = False, methods=None,
                  command: str = "compare", voxel_truth: bool = True, share_gbuffer: bool = False,
                  record_ids: dict | None = None, scene_hash: str | None = None) -> Comparison:
    """Run every registered method (or ``methods``) that applies in the same frames, trace the
    reference, score each; methods that do not apply are reported with their reason.
    ``voxel_truth``: also trace the voxel truth of each method that has voxels and split its
    error into the voxels' part and the tracer's (:func:`score_voxel_truth`).
    ``share_gbuffer``: take the reference of the last such frame of the same scene and pixels
    (:func:`shared_reference`; the frames are drawn and timed all the same). ``record_ids``
    (method -> id) and ``scene_hash``: already known, not computed again."""
    names = tuple(methods or method_names())
    verdicts = {name: applies(name, scene) for name in names}
    running = [name for name in names if verdicts[name][0]]
    not_applicable = {name: why for name, (ok, why) in verdicts.items() if not ok}
    scene_hash = scene_hash or scene_sha256(scene)
    record_ids = record_ids or {}
    result = run_methods(scene, running, progress=progress, voxels=voxel_truth)
    if share_gbuffer:
        reference = shared_reference(scene, result.gbuffer, soft_rays=soft_rays,
                                     key=reference_key(scene, soft_rays, scene_hash))
    else:
        reference = trace_reference(scene, result.gbuffer, soft_rays=soft_rays)
    check_results(scene, result.gbuffer, result.runs, reference)
    metrics = {}
    records = []
    ref_columns = reference_columns(reference)
    inputs = reference_inputs(scene, soft_rays)
    frame = {"frame_methods": " ".join(running)}   # whose passes share the frames' CPU time
    for name in names:
        if name in not_applicable:
            metrics[name] = {"applies": False, "reason": not_applicable[name]}
            records.append(run_record(scene, None, result.info, method=name, command=command,
                                      status="not_applicable", error=not_applicable[name],
                                      reference_inputs=inputs, scene_hash=scene_hash,
                                      record_id=record_ids.get(name)))
            continue
        run = result.runs[name]
        metrics[name] = score_run(scene, run, reference)
        if run.voxels is not None:
            metrics[name].update(score_voxel_truth(scene, run, reference, result.origin,
                                                   threshold=metrics[name]["threshold"]))
        records.append(run_record(scene, run, result.info, method=name, command=command,
                                  metrics=metrics[name], reference=ref_columns,
                                  reference_inputs=inputs, extras=frame, scene_hash=scene_hash,
                                  record_id=record_ids.get(name)))
    metrics["reference"] = reference.summary
    metrics["renderer"] = result.info["renderer"]
    return Comparison(scene, result.gbuffer, result.runs, not_applicable, reference, metrics,
                      result.info, result.origin, records)


def diff_images(comparison: Comparison) -> dict:
    """File name -> diff image: ``diff_<m>.png`` per method against the mesh truth,
    ``diff_voxel_truth_<m>.png`` per method with a voxel truth (its voxels' own error: the voxel
    truth against the mesh truth), and with a soft reference ``shadow_soft_reference.png`` (it,
    as a shadow buffer) and ``softdiff_<m>.png`` (each method's unthresholded shadow against
    it, :func:`~cvcts_eval.images.soft_diff_image`)."""
    g, ref = comparison.gbuffer, comparison.reference
    images = {}
    if ref.soft is not None:
        images["shadow_soft_reference.png"] = shadow_image(ref.soft)
    for name, run in comparison.runs.items():
        evaluated = evaluated_mask(run.buffers["shadow"], position=g["position"],
                                   normal=g["normal"], to_light=ref.to_light)
        images[f"diff_{name}.png"] = diff_image(run.buffers["shadow"], ref.hard, evaluated)
        if "shadow_voxel_truth" in run.buffers:
            images[f"diff_voxel_truth_{name}.png"] = diff_image(
                run.buffers["shadow_voxel_truth"].astype(np.float32), ref.hard, evaluated)
        if ref.soft is not None:
            images[f"softdiff_{name}.png"] = soft_diff_image(run.buffers["shadow"], ref.soft,
                                                             evaluated)
    return images


def diff_writers(comparison: Comparison, images: dict | None = None) -> tuple[dict, dict]:
    """Writers of :func:`diff_images` (``images``, computed when omitted) and
    ``diff_legend.png``; also each method's diff image by method name."""
    images = diff_images(comparison) if images is None else images
    writers = {file: (lambda d: lambda p: write_png(p, d))(d) for file, d in images.items()}
    writers["diff_legend.png"] = lambda p: save_diff_legend(p)
    return writers, {name: images[f"diff_{name}.png"] for name in comparison.runs}


def compare_to_folder(scene, out, *, soft_rays: int = 16, progress: bool = False,
                      voxel_truth: bool = True) -> dict:
    """Run :func:`compare_scene` and write every output, whole or not at all."""
    inputs = scene_inputs(scene)
    out = claim_output(out, "compare", inputs)   # before any work
    check_cache_dir()                            # a bad CVCTS_CACHE_DIR, before the frame
    c = compare_scene(scene, soft_rays=soft_rays, progress=progress, voxel_truth=voxel_truth)
    ref = c.reference
    writers = {**gbuffer_writers(c.gbuffer),
               "shadow_reference.npy": lambda p: np.save(p, ref.hard.astype(np.uint8)),
               "image_reference.png": lambda p: write_png(p, ref.image),
               "metrics.json": json_writer(c.metrics)}
    if ref.soft is not None:
        writers["shadow_soft_reference.npy"] = lambda p: np.save(p, ref.soft.astype(np.float32))
    for name, run in c.runs.items():
        writers.update(method_writers(run))
        if "shadow_voxel_truth" in run.buffers:
            writers[f"shadow_voxel_truth_{name}.npy"] = (
                lambda t: lambda p: np.save(p, t))(run.buffers["shadow_voxel_truth"])
        writers[f"timings_{name}.json"] = json_writer(
            timings_document(scene, run, c.info, c.origin))
    first = next(iter(c.runs.values()), None)
    if first is not None:   # the cascade index of the first method (CVCTS's), as `render` writes
        writers["cascade_index.npy"] = lambda p: np.save(p, first.buffers["cascade_index"])
    images = diff_images(c)
    diff, diffs = diff_writers(c, images)
    writers.update(diff)
    writers.update(records_writers(c.records))
    panels = {method_label(n): run.buffers["image"] for n, run in c.runs.items()}
    panels["Embree (hard)"] = ref.image
    panels.update({f"diff {method_label(n)}": d for n, d in diffs.items()})
    panels.update({f"diff voxel truth ({method_label(n)})": images[f"diff_voxel_truth_{n}.png"]
                   for n in c.runs if f"diff_voxel_truth_{n}.png" in images})
    writers["side_by_side.png"] = lambda p: side_by_side(
        panels, p, title=f"{scene.config.name}: {c.info['renderer']}")
    names = write_folder(out, writers, "compare", inputs)
    return {"outputs": names, "metrics": c.metrics, "records": [r.row() for r in c.records]}
