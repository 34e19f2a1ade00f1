"""CSM settings: the scene file's ``[csm]`` section into :class:`CsmConfig`, and its check
against the camera.

The field names and order of :class:`CsmConfig` are part of every record id (the record hashes
the resolved settings): never reorder them.
"""

from __future__ import annotations

from dataclasses import dataclass

from ...config.reader import SectionReader

__all__ = ["SECTION", "applies", "CI_SETTINGS", "ADDED_SETTINGS", "CsmConfig", "parse_settings", "check_scene", "DEFAULTS",
           "CSM_FILTERS", "CSM_DEPTH_PASSES", "CSM_AUTO_MAX_DISTANCE", "MAX_CASCADE_COUNT"]

#: The scene file's section of these settings.
SECTION = "csm"
#: The most shadow maps (the depth passes' ``light_matrix[8]``, shaders/csm_depth_comp.glsl).
MAX_CASCADE_COUNT = 8
#: Shadow-map filters of the CSM baseline ("pcss": percentage-closer soft shadows, a blocker
#: search and a kernel sized by the light's ``angular_diameter_deg`` and the blockers' distance).
#: Their order is the shader's FILTER number.
CSM_FILTERS = ("none", "pcf3", "pcf5", "poisson", "pcss")
#: How the baseline draws its depth maps.
CSM_DEPTH_PASSES = ("raster", "compute")
#: The CSM baseline's automatic shadow distance: 32 x 2^2, the maximum ray distance of CVCTS at
#: the thesis's main setting (3 cascades, the first of side 32; Table 4.2). A constant, so that
#: the baseline does not move when CVCTS's settings are swept (tests/test_methods.py holds it to
#: CVCTS's defaults).
CSM_AUTO_MAX_DISTANCE = 32.0 * 2.0 ** (3 - 1)


@dataclass(frozen=True)
class CsmConfig:
    """The cascaded-shadow-map baseline (directional lights only)."""

    cascade_count: int = 4
    #: Practical split scheme: lambda * logarithmic + (1 - lambda) * uniform.
    split_lambda: float = 0.75
    #: Depth texels per side of each cascade's shadow map (power of two, 512 to 4096).
    resolution: int = 2048
    #: Shadow distance from the camera; None ("auto") = :data:`CSM_AUTO_MAX_DISTANCE`, the maximum
    #: ray distance of the thesis's main CVCTS setting, whatever ``[cvcts]`` says: the baseline
    #: must not move when CVCTS's settings are swept.
    max_distance: float | None = None
    #: Stable cascades: bounding spheres and texel-snapped origins (no shimmering).
    stable: bool = True
    #: Receiver depth bias: constant + slope-scaled, in shadow-map texels (world size).
    depth_bias_texels: float = 1.0
    slope_bias_texels: float = 1.0
    #: Receiver moved along its normal by this many texels, times (1 - N.L).
    normal_offset_texels: float = 1.5
    filter: str = "pcf3"
    #: Fraction of each cascade's depth range blended into the next one (0: no blend band).
    blend_band: float = 0.0
    #: Skips: draw into a cascade's map only the objects (and chunks of large ones) whose
    #: bounds touch its light box ...
    cull_objects: bool = True
    #: ... and keep the maps of the last frame when neither their light boxes nor the geometry
    #: changed (never under ``[timing] motion = "dynamic"``).
    reuse: bool = True
    #: "raster" (a depth-only draw per map) or "compute" (triangle-parallel, the rasterizer's
    #: coverage rule, float32 depth by atomic minimum: shaders/csm_depth_comp.glsl).
    depth_pass: str = "raster"
    #: ``filter = "pcss"``: the widest blocker search and filter kernel, a radius in texels.
    pcss_max_texels: float = 64.0

    def resolved_max_distance(self) -> float:
        return CSM_AUTO_MAX_DISTANCE if self.max_distance is None else self.max_distance


#: The settings a section with no keys resolves to.
DEFAULTS = CsmConfig()
#: The regression suite's CI-sized setting of this section (llvmpipe on 2 cores).
CI_SETTINGS = {"resolution": 1024}
#: Keys added after records were first written, at the value that does what records without
#: them measured (:func:`cvcts_eval.records.added_settings`): a filter other than PCSS never
#: reads ``pcss_max_texels``.
ADDED_SETTINGS = {"pcss_max_texels": 64.0}


def parse_settings(r: SectionReader) -> CsmConfig:
    """The ``[csm]`` section, validated (a preset's defaults come through ``r``)."""
    count = r.integer("cascade_count", 4, minimum=1, maximum=MAX_CASCADE_COUNT)
    lam = r.number("split_lambda", 0.75, minimum=0.0, maximum=1.0)
    resolution = r.integer("resolution", 2048, minimum=512, maximum=4096, power_of_two=True)
    max_distance = r.raw("max_distance", "auto")
    max_distance = None if max_distance == "auto" else r.number("max_distance", positive=True)
    stable = r.boolean("stable", True)
    depth_bias = r.number("depth_bias_texels", 1.0, minimum=0.0, maximum=1000.0)
    slope_bias = r.number("slope_bias_texels", 1.0, minimum=0.0, maximum=1000.0)
    normal_offset = r.number("normal_offset_texels", 1.5, minimum=0.0, maximum=1000.0)
    filt = r.string("filter", "pcf3", choices=CSM_FILTERS)
    blend = r.number("blend_band", 0.0, minimum=0.0, maximum=0.5)
    cull_objects = r.boolean("cull_objects", True)
    reuse = r.boolean("reuse", True)
    depth_pass = r.string("depth_pass", "raster", choices=CSM_DEPTH_PASSES)
    pcss_max_texels = r.number("pcss_max_texels", 64.0, minimum=1.0, maximum=256.0)
    r.finish()
    return CsmConfig(cascade_count=count, split_lambda=lam, resolution=resolution,
                     max_distance=max_distance, stable=stable, depth_bias_texels=depth_bias,
                     slope_bias_texels=slope_bias, normal_offset_texels=normal_offset,
                     filter=filt, blend_band=blend, cull_objects=cull_objects, reuse=reuse,
                     depth_pass=depth_pass, pcss_max_texels=pcss_max_texels)


def check_scene(settings: CsmConfig, config, root: SectionReader) -> None:
    """The practical split scheme runs from the camera's near plane to ``max_distance``."""
    near = config.camera.near
    if settings.max_distance is not None and settings.max_distance <= near:
        raise root.fail(f"{SECTION}.max_distance", f"must be greater than camera.near "
                                                   f"({near:g}), got {settings.max_distance:g}")


def applies(scene) -> tuple[bool, str]:
    """Shadow maps cover directional lights only."""
    if scene.config.light.type != "directional":
        return False, ("cascaded shadow maps cover directional lights only; this scene has a "
                       f"{scene.config.light.type} light")
    return True, ""
