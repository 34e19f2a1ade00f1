"""``cvcts-eval compare``: CVCTS, the CSM baseline and Embree on exactly the same pixels.

The G-buffer points read back from the GPU are what Embree traces from, so the comparison measures
shadow error alone, not rasterization differences; an independent Embree primary-ray render checks
the G-buffer itself. Writes everything ``render`` writes, plus ``shadow_csm.npy``,
``shadow_reference.npy`` (uint8: 1 occluded, 0 lit or no geometry), ``shadow_soft_reference.npy``,
``metrics.json``, ``timings_csm.json``, ``image_csm.png``, ``image_reference.png``,
``diff_cvcts.png``, ``diff_csm.png``, ``diff_legend.png`` and ``side_by_side.png``.
"""

from __future__ import annotations

import time

import numpy as np

from .render import _json, _png, check_out_folder, cvcts_writers, run_renderer, \
    write_outputs_atomically

__all__ = ["compare_to_folder", "compare_scene", "shade_reference"]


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


def compare_scene(scene, *, soft_rays: int = 16, progress: bool = False) -> dict:
    """Run all three and score both methods; returns buffers, records and metrics."""
    from .gl.csm import CsmRenderer, csm_applies
    from .gl.pipeline import CvctsRenderer
    from .gl.gbuffer import BACKGROUND
    from .metrics import light_directions, shadow_metrics
    from . import raytrace

    cfg = scene.config
    cv_buffers, cv_record = run_renderer(CvctsRenderer, scene, progress=progress, method="cvcts")
    applies, why = csm_applies(scene)
    if applies:
        csm_buffers, csm_record = run_renderer(CsmRenderer, scene, progress=progress, method="csm")
        same = np.array_equal(cv_buffers["position"], csm_buffers["position"], equal_nan=True)
    else:
        csm_buffers, csm_record, same = None, {"method": "csm", "applies": False, "reason": why}, None

    position, normal = cv_buffers["position"], cv_buffers["normal"]
    start = time.perf_counter()
    embree = raytrace.EmbreeScene(scene)
    reference = raytrace.hard_shadows_cached(scene, position, normal, embree=embree)
    hard_seconds = time.perf_counter() - start
    soft = None
    if soft_rays > 0:
        soft = raytrace.soft_shadows_cached(scene, position, normal,
                                            aperture_deg=cfg.cvcts.cone_aperture_deg,
                                            rays_per_pixel=soft_rays, embree=embree)
    gbuffer_check = raytrace.check_gbuffer(scene, position)

    light = cfg.light
    to_light = light_directions(position, light.type,
                                light.direction if light.type == "directional" else light.position)
    image_reference = shade_reference(cv_buffers["albedo"], normal, to_light,
                                      np.where(np.isnan(position[..., 0]), np.nan,
                                               reference.astype(np.float64)), BACKGROUND)
    common = dict(position=position, normal=normal, to_light=to_light,
                  finest_voxel_size=cfg.cvcts.cascade_size / cfg.cvcts.cascade_resolution,
                  camera_position=cfg.camera.position, soft_reference=soft,
                  image_reference=image_reference)
    metrics = {"cvcts": shadow_metrics(cv_buffers["shadow"], reference,
                                       cascade_index=cv_buffers["cascade_index"],
                                       image_method=cv_buffers["image"],
                                       cascades=cv_record["cascades"], **common)}
    if applies:
        metrics["csm"] = shadow_metrics(csm_buffers["shadow"], reference,
                                        cascade_index=csm_buffers["cascade_index"],
                                        image_method=csm_buffers["image"], **common)
        metrics["csm"]["gbuffer_identical_to_cvcts"] = bool(same)
    else:
        metrics["csm"] = {"applies": False, "reason": why}
    rays = int(np.count_nonzero(~np.isnan(position[..., 0])))
    metrics["reference"] = {
        "method": "embree hard shadows from the read-back G-buffer",
        "rays": rays,
        "rays_per_second": embree.last_rays_per_second,
        "seconds_including_cache": hard_seconds,
        "soft_rays_per_pixel": soft_rays,
        # the scalars only: per-pixel arrays (masks, errors) stay out of the JSON
        "gbuffer_check": {k: v for k, v in gbuffer_check.items() if np.ndim(v) == 0},
    }
    metrics["renderer"] = cv_record["renderer"]
    return {"cvcts": (cv_buffers, cv_record), "csm": (csm_buffers, csm_record),
            "reference": reference, "soft": soft, "image_reference": image_reference,
            "metrics": metrics, "gbuffer_disagree": gbuffer_check.get("disagree_mask"),
            "evaluated_to_light": to_light}


def compare_to_folder(scene, out, *, soft_rays: int = 16, progress: bool = False) -> dict:
    """Run :func:`compare_scene` and write every output, whole or not at all."""
    from .images import diff_image, save_diff_legend, side_by_side
    from .metrics import evaluated_mask

    out = check_out_folder(out)
    result = compare_scene(scene, soft_rays=soft_rays, progress=progress)
    cv_buffers, cv_record = result["cvcts"]
    csm_buffers, csm_record = result["csm"]
    reference, metrics = result["reference"], result["metrics"]
    position, normal = cv_buffers["position"], cv_buffers["normal"]
    evaluated = evaluated_mask(cv_buffers["shadow"], position=position, normal=normal,
                               to_light=result["evaluated_to_light"])
    diff_cvcts = diff_image(cv_buffers["shadow"], reference, evaluated)
    panels = {"CVCTS": cv_buffers["image"]}
    writers = cvcts_writers(scene, cv_buffers, cv_record)
    writers.update({
        "shadow_reference.npy": lambda p: np.save(p, reference.astype(np.uint8)),
        "image_reference.png": lambda p: _png(p, result["image_reference"]),
        "diff_cvcts.png": lambda p: _png(p, diff_cvcts),
        "diff_legend.png": lambda p: save_diff_legend(p),
        "metrics.json": _json(metrics),
        "timings_csm.json": _json(csm_record),
    })
    if result["soft"] is not None:
        writers["shadow_soft_reference.npy"] = lambda p: np.save(p, result["soft"].astype(np.float32))
    if csm_buffers is not None:
        diff_csm = diff_image(csm_buffers["shadow"], reference, evaluated)
        writers.update({
            "shadow_csm.npy": lambda p: np.save(p, csm_buffers["shadow"]),
            "image_csm.png": lambda p: _png(p, csm_buffers["image"]),
            "diff_csm.png": lambda p: _png(p, diff_csm),
        })
        panels["CSM"] = csm_buffers["image"]
    panels["Embree (hard)"] = result["image_reference"]
    panels["diff CVCTS"] = diff_cvcts
    if csm_buffers is not None:
        panels["diff CSM"] = diff_csm
    writers["side_by_side.png"] = lambda p: side_by_side(
        panels, p, title=f"{scene.config.name}: {cv_record['renderer']}")
    names = write_outputs_atomically(out, writers)
    return {"outputs": names, "metrics": metrics, "cvcts": cv_record, "csm": csm_record}
