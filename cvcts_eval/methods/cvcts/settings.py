"""CVCTS settings: the scene file's ``[cvcts]`` section into :class:`CvctsConfig`, every check
of it, its ``[render] preset`` defaults, and its checks against the GL driver.

The field names and order of :class:`CvctsConfig` are part of every record id (the record hashes
the resolved settings): never reorder them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from fractions import Fraction
from typing import Any

from ...config.limits import origin_of
from ...config.reader import SectionReader, describe
from ...errors import ConfigError
from .cascades import total_memory_bytes
from .voxel_format import (BRICK_CAPACITY_RANGE, BRICK_VOXELS, BRICKS_MAX_RESOLUTION,
                           MAX_CASCADE_COUNT, SPARSE_FORMATS, VOXEL_FORMAT_MIN_RESOLUTION,
                           VOXEL_FORMATS, auto_brick_capacity, bytes_per_voxel)

__all__ = ["SECTION", "CI_SETTINGS", "ADDED_SETTINGS", "CvctsConfig", "parse_settings", "check_against_gl",
           "PRESETS", "THESIS_ALGORITHM", "DEFAULTS", "VOXELIZATION_VARIANTS", "CLEAR_MODES",
           "CONE_LODS", "TRACERS", "CONE_TRACE_SHADERS", "CONE_SAMPLES_MAX", "CONE_FROM_LIGHT",
           "cone_aperture_of", "ACCUMULATIONS", "SURFACES", "TRACER_DEFAULTS"]

#: The scene file's section of these settings.
SECTION = "cvcts"
#: Voxelization variants (thesis 3.1): plain rasterization, MSAA sample coverage (the thesis's
#: choice), conservative coverage by geometry-shader triangle dilation, and NVIDIA's hardware
#: conservative rasterization (GL_NV_conservative_raster) where the driver has it.
VOXELIZATION_VARIANTS = ("raster", "msaa", "conservative", "conservative_nv", "compute")
#: ... those that mark every voxel a triangle touches (``surface = "planes"`` needs one).
CONSERVATIVE_VOXELIZATIONS = ("conservative", "conservative_nv", "compute")
#: ``[cvcts] clear``: image stores over the whole volume, stores of 0 where the last frame stored
#: 1, stores of 0 over the bricks the last frame marked (the coarse level of ``empty_skip``), or
#: glClearTexImage (the thesis's).
CLEAR_MODES = ("compute", "written", "bricks", "glclear")
#: ``[cvcts] cone_lod``: the cascade a cone sample reads (see CvctsConfig).
CONE_LODS = ("position", "footprint")
#: ``[cvcts] accumulation``: how a cone sample's filtered occupancy adds to the occlusion.
ACCUMULATIONS = ("gain", "opacity")
#: ``[cvcts] tracer``: how a shadow ray reads the voxels (see CvctsConfig).
TRACERS = ("cone", "dda")
#: ``[cvcts] surface``: what a brick knows of the surface inside it (see CvctsConfig).
SURFACES = ("none", "planes")
#: ``[cvcts] cone_trace_shader``: the cone-tracing pass as a compute or a fragment shader.
CONE_TRACE_SHADERS = ("compute", "fragment")
#: The most cone samples a pixel the settings may allow (``cascade_count x cascade_resolution
#: / step_factor``; the defaults allow 12,288, and take about 1,000).
CONE_SAMPLES_MAX = 1 << 20


@dataclass(frozen=True)
class CvctsConfig:
    """CVCTS settings. The cascades' count and size are the thesis's main setting (Table 4.2: 3 of
    side 32); their storage (sparse bricks at 2048^3 with their surface bounds, 63 MB) and the
    tracer (the DDA, from 0.5 + 0.5 (1 - N.L) voxels) are the most accurate hard-shadow point
    measured under CSM's default memory (64 MB), above CSM's defaults on the four shipped scenes
    (issue 26, :data:`DEFAULTS`). ``tracer = "cone"`` brings the cone's own defaults
    (:data:`TRACER_DEFAULTS`); ``[render] preset = "thesis"`` gives the thesis's own, the cone on
    3 x 512^3 R8 (``PRESETS``)."""

    cascade_count: int = 3
    #: Side of Cascade_1 in world units; Cascade_i has side cascade_size * 2^(i-1).
    cascade_size: float = 32.0
    #: Voxels per side, the same for every cascade.
    cascade_resolution: int = 2048
    #: Full apex angle of the shadow cone, degrees, or "light" (:data:`CONE_FROM_LIGHT`): the
    #: light's own size (a directional light's ``angular_diameter_deg``, the sun's 0.53 unless
    #: the scene says; a point light's disc seen from each pixel, ``radius``), the penumbra the
    #: soft reference traces. The step and the penumbra grow with it (0.5 degrees: the tracer's
    #: IoU against the voxel truth 0.986 at 2048^3, 0.976 at 1 degree). A light of no size (a
    #: point light of radius 0) gives a cone of no width: a ray stepped by ``step_factor``
    #: finest voxels, exact but up to ``CONE_SAMPLES_MAX`` samples a pixel.
    cone_aperture_deg: float | str = "light"
    #: Longest shadow ray in world units; None ("auto") = the side of the largest cascade.
    max_distance: float | None = None
    #: Step = step_factor * max(cone diameter, voxel size of the sampled cascade).
    step_factor: float = 0.5
    #: Offset of the ray origin along the surface normal, in voxels of the coarsest cascade the
    #: ray has sampled (the thesis's start rule). It lifts the ray, so it moves the shadow.
    #: Unset, it follows the tracer (:data:`TRACER_DEFAULTS`): 0.5 for the DDA (with
    #: ``start_slope_voxels`` 0.5), 1 for the cone.
    start_bias_voxels: float = 0.5
    #: The march starts where the ray has risen this many voxels (of the coarsest cascade it has
    #: sampled) above the receiver's tangent plane: an offset along the light direction, of
    #: ``light_bias_voxels / N.L`` voxels, that keeps the ray on the true shadow ray and so does
    #: not move the shadow. 0: the thesis's rule.
    light_bias_voxels: float = 1.0
    #: The longest light offset, in voxels along the ray: where the light grazes the surface
    #: (N.L below ``light_bias_voxels / light_bias_max_voxels``) a longer skip would step over
    #: real occluders beside it.
    light_bias_max_voxels: float = 2.0
    #: Cone samples closer to the surface point than this many voxels (of the cascade sampled,
    #: along the ray) read their voxel unfiltered: trilinear filtering spreads the receiver's
    #: own voxels half a voxel toward the ray, which self-shadows a surface the light grazes.
    #: 0: every sample filtered (the thesis's).
    nearest_voxels: float = 4.0
    #: Villegas's k: occlusion += (1 - occlusion) * sample * gain.
    occlusion_gain: float = 0.5
    #: Which cascade a cone sample reads: "position" (the finest whose box contains it, the
    #: thesis's) or "footprint" (and no finer than the first whose voxel the step, step_factor x
    #: the cone's diameter, does not stride over: the cascades as mip levels, so a far thin
    #: occluder is not stepped over; the default: at 3 x 2048^3 it keeps IoU 0.960 where
    #: "position" falls to 0.893, reports/accuracy/).
    cone_lod: str = "footprint"
    #: "dda" (hard shadows by exact traversal of the voxels: the same ray and start rule, every
    #: cell crossed read unfiltered from the finest cascade containing it, as the voxel truth;
    #: the cone's aperture, step, gain, nearest_voxels and cone_lod do not apply; the default
    #: since issue 26) or "cone" (the cone's march above: soft shadows, the thesis's). The
    #: settings whose best value depends on it default by it (:data:`TRACER_DEFAULTS`).
    tracer: str = "dda"
    #: Blending between cascades (the thesis's future work): a receiver within this fraction of
    #: its cascade's side from the cascade box's boundary takes the mix of its own cascade's
    #: shadow and the next coarser one's, weighted by its depth into the band (all coarser at
    #: the boundary), so the start rule's step from one cascade's voxels to the next leaves no
    #: seam. Those receivers trace twice. 0 (the default) blends nothing.
    cascade_blend: float = 0.0
    #: "raster", "msaa" (the thesis's choice), "conservative", "conservative_nv" or "compute".
    #: Unset, it follows the tracer (:data:`TRACER_DEFAULTS`): "compute" for the DDA (its
    #: surface bounds need every voxel a triangle touches), "raster" for the cone.
    voxelization: str = "compute"
    #: Samples per pixel of the "msaa" variant.
    msaa_samples: int = 4
    #: How the cascades store their voxels: "r8" (a 3D texture of bytes, the thesis's), "r1"
    #: (bits) or "bricks" (sparse bricks of bits, the default; see ``SPARSE_FORMATS``).
    voxel_format: str = "bricks"
    #: Slots of the brick table of each cascade with ``voxel_format = "bricks"`` (a power of two),
    #: or None for :func:`auto_brick_capacity`. A frame that needs more stops with an error.
    brick_capacity: int | None = None
    #: Snap cascade centres to their voxel grid (thesis 3.1). Off only to show why it matters.
    snap: bool = True
    #: "compute" or "fragment" implementation of the cone-tracing pass.
    cone_trace_shader: str = "compute"
    #: Refuse settings whose cascade textures would exceed this many MB (checked before allocation).
    memory_budget_mb: float = 4096.0
    #: How the cascades are cleared each frame: "compute" (image stores, the default; see
    #: shaders/clear_voxels_comp.glsl) or "glclear" (glClearTexImage, the thesis's way: 26 ms
    #: against 1.7 ms for 3 x 512^3 R8 on an H100, voxelization included).
    clear: str = "compute"
    #: Work skips (each on by default, each bit-identical in what the metrics and images see;
    #: tests/test_skips.py): draw into a cascade only the objects (and chunks of
    #: 4096 triangles of large ones, see gl/geometry.py) whose bounds touch its box ...
    cull_objects: bool = True
    #: ... trace no cone from a pixel that faces away from the light ...
    skip_unlit: bool = True
    #: ... and keep a cascade's voxels from the last frame when neither its box nor the geometry
    #: changed (never under ``[timing] motion = "dynamic"``) ...
    reuse: bool = True
    #: ... and fetch no voxels in empty space: the voxelizers mark a coarse level (one texel per
    #: 8^3 brick, dilated by the trilinear footprint) and a cone sample in an empty brick reads 0
    #: without fetching its cascade.
    empty_skip: bool = True
    #: ... and, for ``voxel_format = "bricks"``, cache what a ray read (its last 4 bricks, 2 words
    #: of bits and a super-brick word; a brick in an empty super-brick needs no probe), so its
    #: reads follow the bricks it crosses, not its samples (every output bit-identical; the
    #: thesis preset's R8 voxels never read bricks, so it leaves this alone).
    read_caches: bool = True
    #: Cone samples less than this many voxels (of the cascade sampled) above the receiver's
    #: tangent plane also read their voxel unfiltered, and no coarser cascade than one whose
    #: voxel keeps them this high: a ray that grazes its surface (a sun a few degrees high)
    #: stays within reach of the surface's own voxels' filter footprint for many voxels beyond
    #: ``nearest_voxels``, which shadowed a bare plane whole at 2 and 1 degrees. 0: off.
    nearest_height_voxels: float = 1.5
    #: How a sample's filtered occupancy ``a`` adds to the occlusion: "gain" (Villegas's,
    #: ``occlusion += (1 - occlusion) * a * occlusion_gain``, the thesis's) or "opacity" (``a`` as
    #: the opacity of one voxel of path, corrected for the step: ``alpha = 1 - (1 - a)^min(step /
    #: voxel, 1)``, so an occluder seen by several overlapping samples occludes once, and a fully
    #: occupied footprint occludes fully; ``occlusion_gain`` does not apply).
    accumulation: str = "gain"
    #: What each sparse brick knows of the surface inside it (issue 26, part 3a): "none" (its
    #: voxels' bits only) or "planes" (16 bytes more a slot: a normal, the mean of its triangles',
    #: a slab along it and a box, bounds of its triangles' surface in it, rounded outward;
    #: ``shaders/include/brick_surface.glsl``). With "planes" the DDA blocks a ray at an
    #: occupied voxel only where its segment in the voxel meets both bounds, which cuts the
    #: voxels' growth past the surface at silhouettes. Needs ``voxel_format = "bricks"`` and
    #: ``tracer = "dda"`` (a cone's point samples cannot test a bound of no thickness) and a
    #: conservative ``voxelization`` (the bounds cut the voxels to the surface, so every voxel
    #: the surface touches must be there); costs a second walk of the triangles in the
    #: voxelization pass. Unset, it is "planes" where those hold (the defaults), else "none".
    surface: str = "planes"
    #: With ``surface = "planes"``: a ray's normal offset is ``start_bias_voxels`` or, where
    #: the slab of its receiver's own brick is thicker (a curved surface), that thickness (at
    #: most 1 voxel), so it starts clear of its own surface's bounds. With half a voxel it
    #: lifts the box's and the sphere's IoU (H100, 720x720: 0.9925 -> 0.9965, 0.9842 -> 0.9921)
    #: but under a sun 5 degrees high or less a ray from the ground beside a wall's foot starts
    #: inside the ground's voxels and is stopped where the wall's brick holds the ground too
    #: (its bounds hold both): the stress suite's standing box at 2 degrees, false shadow 11%
    #: of the view against 2.2% with 1 voxel. Off by default: ``start_slope_voxels`` lifts the
    #: same rays (those that rise slowly) without that cost.
    surface_start: bool = False
    #: The normal offset grows by this many voxels times ``1 - N.L``: nothing where the light is
    #: overhead, all of it where it grazes (a slope-scaled bias, as shadow maps scale theirs), so
    #: a ray that rises slowly (a low sun, a curved receiver near its terminator) starts clear of
    #: its own surface's voxels while a flat receiver under a high sun keeps a small offset (a
    #: small shift of its shadow). Unset, it follows the tracer: 0.5 for the DDA, 0 for the cone.
    #: With the DDA's defaults (``start_bias_voxels`` 0.5) on llvmpipe at 720x720: IoU 0.9746 /
    #: 0.9959 / 0.9896 / 0.9769 on dragon / box / sphere / fence against 0.9739 / 0.9925 /
    #: 0.9842 / 0.9637 with the offset of 1 voxel and no slope, and under a sun 2 degrees high the
    #: standing box's false shadow of 1 voxel's offset (2.2%) where half a voxel with no slope
    #: had 20% (reports/accuracy/README.md).
    start_slope_voxels: float = 0.5

    @property
    def bytes_per_voxel(self) -> Fraction:
        return bytes_per_voxel(self.voxel_format, self.cascade_resolution, self.brick_capacity,
                               self.surface == "planes")

    @property
    def resolved_brick_capacity(self) -> int | None:
        """Slots of each cascade's brick table ("bricks" only, else None)."""
        if self.voxel_format not in SPARSE_FORMATS:
            return None
        return self.brick_capacity or auto_brick_capacity(self.cascade_resolution)

    def resolved_max_distance(self) -> float:
        if self.max_distance is not None:
            return self.max_distance
        return self.cascade_size * 2.0 ** (self.cascade_count - 1)


#: ``cone_aperture_deg`` of a cone as wide as the light (:func:`cone_aperture_of`).
CONE_FROM_LIGHT = "light"


def cone_aperture_of(cv, light) -> float | None:
    """The full apex angle (degrees) of the cone ``cv`` traces toward ``light`` (a
    :class:`~cvcts_eval.config.settings.LightConfig`): its ``cone_aperture_deg``, or with
    "light" a directional light's ``angular_diameter_deg``; None for "light" and a point light,
    whose cone is its disc seen from each pixel (the shader's ``light_radius``)."""
    if cv.cone_aperture_deg != CONE_FROM_LIGHT:
        return float(cv.cone_aperture_deg)
    return float(light.angular_diameter_deg or 0.0) if light.type == "directional" else None


#: The settings a section with no keys resolves to: the DDA on conservative voxels cut to their
#: bricks' surface bounds, the ray lifted by half a voxel and half a voxel more times 1 - N.L
#: (issue 26: IoU 0.9746 / 0.9959 / 0.9896 / 0.9769 on dragon / box / sphere / fence at
#: 720x720 on llvmpipe, against CSM's defaults' 0.9673 / 0.9895 / 0.9878 / 0.9709;
#: reports/accuracy/README.md, and the time on the H100 in reports/h100/README.md).
DEFAULTS = CvctsConfig()
#: What the settings that depend on the tracer resolve to when a section leaves them unset, by
#: tracer (a preset's value, or the section's, wins); ``surface`` is "planes" only where it
#: applies (the DDA on bricks of a conservative voxelization), else "none". "cone": the cone's
#: own best (raster voxels: the defaults until issue 26, what every record without a ``tracer``
#: measured).
TRACER_DEFAULTS = {"dda": {"voxelization": "compute", "start_bias_voxels": 0.5,
                           "start_slope_voxels": 0.5},
                   "cone": {"voxelization": "raster", "start_bias_voxels": 1.0,
                            "start_slope_voxels": 0.0}}
#: The regression suite's CI-sized setting of this section (llvmpipe on 2 cores).
CI_SETTINGS = {"cascade_resolution": 128}
#: Keys added after records were first written, at the value that does what records without
#: them measured (see :func:`cvcts_eval.records.added_settings`: such a key at that value is
#: not part of a record id, so older sweeps resume).
ADDED_SETTINGS = {"tracer": "cone", "cascade_blend": 0.0,
                  # outputs are bit-identical either way, and no GPU timed the bricks before the
                  # caches came: every earlier record measured what read_caches = true measures
                  "read_caches": True,
                  # every record before issue 26 filtered samples at any height
                  "nearest_height_voxels": 0.0,
                  "accumulation": "gain", "surface": "none",
                  "surface_start": False, "start_slope_voxels": 0.0}

#: ``[render] preset`` -> the defaults it gives this section ("optimized" = the dataclass's).
#: "thesis": the thesis's algorithm (R8 voxels with hardware trilinear filtering, MSAA
#: voxelization, a 3 degree cone, Villegas's gain 1, the ray origin 2 voxels along the normal, no
#: light offset, every sample filtered and read from the finest cascade containing it) at its
#: main setting (3 x 512^3, Table 4.2) on its passes on the raster pipeline
#: (cone tracing in the light pass's fragment shader), no work skipped, and the compute clear
#: (see :mod:`cvcts_eval.methods.presets`).
THESIS_ALGORITHM = {"tracer": "cone", "voxel_format": "r8", "voxelization": "msaa",
                    "cone_aperture_deg": 3.0,
                    "occlusion_gain": 1.0,
                    "start_bias_voxels": 2.0, "light_bias_voxels": 0.0, "nearest_voxels": 0.0,
                    "nearest_height_voxels": 0.0,
                    "cone_lod": "position"}
PRESETS = {
    "optimized": {},
    "thesis": {**THESIS_ALGORITHM, "cascade_resolution": 512,
               "cone_trace_shader": "fragment", "clear": "compute",
               "cull_objects": False, "skip_unlit": False, "reuse": False, "empty_skip": False},
}


# --------------------------------------------------------------------------------------------
# the section: read in order (the first bad key is the one named), in three parts

def parse_settings(r: SectionReader) -> CvctsConfig:
    """The ``[cvcts]`` section, validated (a preset's defaults come through ``r``)."""
    # the defaults (a preset's replace them through the reader), those that follow the tracer
    # by the tracer (read first for them)
    tracer = r.string("tracer", DEFAULTS.tracer, choices=TRACERS)
    d = replace(DEFAULTS, tracer=tracer, **TRACER_DEFAULTS[tracer])
    tracing = _tracing(r, d)
    storage = _storage(r, d, tracing)
    _check_cost(r, tracing, storage)
    r.finish()
    return CvctsConfig(**tracing, **storage)


def _tracing(r: SectionReader, d: CvctsConfig) -> dict[str, Any]:
    """The cascades, the ray and the cone: every key up to ``voxelization``/``msaa_samples``."""
    out: dict[str, Any] = {}
    out["cascade_count"] = r.integer("cascade_count", d.cascade_count, minimum=1,
                                     maximum=MAX_CASCADE_COUNT)
    out["cascade_size"] = r.number("cascade_size", d.cascade_size, positive=True)
    out["cascade_resolution"] = r.integer("cascade_resolution", d.cascade_resolution, minimum=4,
                                          maximum=65536, power_of_two=True)
    aperture = r.raw("cone_aperture_deg", d.cone_aperture_deg)
    if aperture == CONE_FROM_LIGHT:
        out["cone_aperture_deg"] = CONE_FROM_LIGHT
    elif isinstance(aperture, str):
        raise r.fail("cone_aperture_deg", f"expected degrees (a number) or {CONE_FROM_LIGHT!r} "
                                          f"(the light's size), got {describe(aperture)}")
    else:
        out["cone_aperture_deg"] = r.number("cone_aperture_deg", exclusive_minimum=0.0,
                                            maximum=90.0)
    max_distance = r.raw("max_distance", "auto")
    out["max_distance"] = (None if max_distance == "auto"
                           else r.number("max_distance", positive=True))
    out["step_factor"] = r.number("step_factor", d.step_factor, exclusive_minimum=0.0,
                                  maximum=4.0)
    out["start_bias_voxels"] = r.number("start_bias_voxels", d.start_bias_voxels, minimum=0.0,
                                        maximum=64.0)
    out["start_slope_voxels"] = r.number("start_slope_voxels", d.start_slope_voxels,
                                         minimum=0.0, maximum=64.0)
    out["light_bias_voxels"] = r.number("light_bias_voxels", d.light_bias_voxels, minimum=0.0,
                                        maximum=64.0)
    out["light_bias_max_voxels"] = r.number("light_bias_max_voxels", d.light_bias_max_voxels,
                                            exclusive_minimum=0.0, maximum=4096.0)
    out["nearest_voxels"] = r.number("nearest_voxels", d.nearest_voxels, minimum=0.0,
                                     maximum=4096.0)
    out["nearest_height_voxels"] = r.number("nearest_height_voxels", d.nearest_height_voxels,
                                            minimum=0.0, maximum=64.0)
    out["accumulation"] = r.string("accumulation", d.accumulation, choices=ACCUMULATIONS)
    out["occlusion_gain"] = r.number("occlusion_gain", d.occlusion_gain, exclusive_minimum=0.0,
                                     maximum=128.0)
    out["cone_lod"] = r.string("cone_lod", d.cone_lod, choices=CONE_LODS)
    out["cascade_blend"] = r.number("cascade_blend", d.cascade_blend, minimum=0.0, maximum=0.25)
    out["tracer"] = d.tracer
    out["voxelization"] = r.string("voxelization", d.voxelization, choices=VOXELIZATION_VARIANTS)
    out["msaa_samples"] = r.integer("msaa_samples", d.msaa_samples, minimum=2, maximum=32,
                                    power_of_two=True)
    return out


def _storage(r: SectionReader, d: CvctsConfig, tracing: Mapping[str, Any]) -> dict[str, Any]:
    """How the voxels are stored, cleared and skipped: ``voxel_format`` to ``empty_skip``, and
    what a brick knows of its surface (``surface``)."""
    resolution, tracer = tracing["cascade_resolution"], tracing["tracer"]
    fmt = r.string("voxel_format", d.voxel_format, choices=tuple(VOXEL_FORMATS) + SPARSE_FORMATS)
    reason = None
    if resolution < VOXEL_FORMAT_MIN_RESOLUTION[fmt]:
        unit = (f"a brick is {BRICK_VOXELS} voxels a side" if fmt in SPARSE_FORMATS
                else "a texel holds 32 voxels along x")
        reason = (f"voxel_format {fmt!r} needs cascade_resolution >= "
                  f"{VOXEL_FORMAT_MIN_RESOLUTION[fmt]} ({unit}), got {resolution}")
    elif fmt == "bricks" and resolution > BRICKS_MAX_RESOLUTION:
        reason = (f"voxel_format 'bricks' holds at most cascade_resolution "
                  f"{BRICKS_MAX_RESOLUTION} (9 bits of brick coordinate an axis), got {resolution}")
    if reason is not None:
        if r.key("voxel_format") in r.overridden:
            raise ConfigError("--set", r.key("voxel_format"), reason)
        raise r.fail("voxel_format", reason)
    capacity = r.raw("brick_capacity", "auto")
    if capacity == "auto":
        capacity = None
    else:
        lo, hi = BRICK_CAPACITY_RANGE
        capacity = r.integer("brick_capacity", minimum=lo, maximum=hi, power_of_two=True)
        if fmt not in SPARSE_FORMATS:
            raise r.fail("brick_capacity", f"applies to voxel_format 'bricks' only (this scene's "
                                           f"is {fmt!r}); leave it 'auto'")
    out: dict[str, Any] = {"voxel_format": fmt, "brick_capacity": capacity}
    out["snap"] = r.boolean("snap", d.snap)
    out["cone_trace_shader"] = r.string("cone_trace_shader", d.cone_trace_shader,
                                        choices=CONE_TRACE_SHADERS)
    out["memory_budget_mb"] = r.number("memory_budget_mb", d.memory_budget_mb, positive=True)
    clear = out["clear"] = r.string("clear", d.clear, choices=CLEAR_MODES)
    if fmt == "bricks" and clear != "compute":
        reason = (f"{clear!r} clears a 3D texture; voxel_format 'bricks' is cleared by compute "
                  "stores over its brick table only (clear = 'compute')")
        if r.key("voxel_format") in r.overridden and r.key("clear") not in r.overridden:
            raise ConfigError("--set", r.key("voxel_format"), reason)
        raise r.fail("clear", reason)
    for skip in ("cull_objects", "skip_unlit", "reuse", "empty_skip", "read_caches"):
        out[skip] = r.boolean(skip, getattr(d, skip))
    # "planes" is the default where it applies, and refused, with why, where it does not
    why_not = _planes_refusal(fmt, tracer, tracing["voxelization"])
    surface = out["surface"] = r.string("surface", "none" if why_not else d.surface,
                                        choices=SURFACES)
    if surface == "planes" and why_not:
        raise r.fail("surface", why_not)
    out["surface_start"] = r.boolean("surface_start", d.surface_start)
    if out["surface_start"] and surface != "planes":
        raise r.fail("surface_start", "applies to surface 'planes' only (the offset follows the "
                                      "receiver brick's slab)")
    return out


def _planes_refusal(fmt: str, tracer: str, voxelization: str) -> str | None:
    """Why ``surface = "planes"`` cannot apply to these settings (None: it can)."""
    if fmt not in SPARSE_FORMATS:
        return (f"'planes' bounds the surface inside each sparse brick: it needs voxel_format "
                f"'bricks' (this scene's is {fmt!r})")
    if tracer != "dda":
        return (f"'planes' is read by tracer 'dda' only (a cone's point samples cannot test a "
                f"bound of no thickness); this scene's tracer is {tracer!r}")
    if voxelization not in CONSERVATIVE_VOXELIZATIONS:
        return (f"'planes' needs a conservative voxelization (voxelization 'compute', "
                f"'conservative' or 'conservative_nv'): {voxelization!r} marks one voxel a "
                f"column, and the surface in the voxels it leaves out would let light through")
    return None


def _check_cost(r: SectionReader, tracing: Mapping[str, Any], storage: Mapping[str, Any]) -> None:
    """The cone's samples a pixel and the cascades' bytes, against their limits."""
    count, resolution = tracing["cascade_count"], tracing["cascade_resolution"]
    step, budget = tracing["step_factor"], storage["memory_budget_mb"]
    fmt = storage["voxel_format"]
    # the cone's samples a pixel are at most cascade_count x resolution / step_factor (a step
    # is never under step_factor voxels of the cascade it reads, and a ray crosses each cascade
    # once): a step that small would run for ever
    cone_samples = count * resolution / step
    if cone_samples > CONE_SAMPLES_MAX:
        raise r.fail("step_factor", f"{step:g} allows up to {cone_samples:.3g} cone samples a "
                                    f"pixel (cascade_count x cascade_resolution / step_factor), "
                                    f"over the budget of {CONE_SAMPLES_MAX:,}")
    total_mb = total_memory_bytes(count, resolution, bytes_per_voxel(
        fmt, resolution, storage["brick_capacity"], storage["surface"] == "planes")) / 2**20
    if total_mb > budget:
        bounds = " with surface 'planes'" if storage["surface"] == "planes" else ""
        reason = (f"{count} cascades of {resolution}^3 {fmt}{bounds} need {total_mb:g} MB, over "
                  f"{r.key('memory_budget_mb')} = {budget:g}")
        # Name --set when any setting the total depends on came from the command line.
        if any(r.key(k) in r.overridden
               for k in ("cascade_count", "voxel_format", "brick_capacity", "memory_budget_mb",
                         "surface")):
            raise ConfigError("--set", r.key("cascade_resolution"), reason)
        raise r.fail("cascade_resolution", reason)


# --------------------------------------------------------------------------------------------
# against the GL driver

def check_against_gl(config, limits: Mapping[str, Any]) -> None:
    """Check the CVCTS settings of ``config`` (a SceneConfig) against what the GL driver offers,
    before anything is allocated.

    ``limits`` holds ``max_3d_texture_size``, ``max_samples`` and ``extensions`` (a mapping of
    extension name to bool), as :func:`cvcts_eval.gl.context.gl_info` returns them.
    """
    cv = config.methods[SECTION]
    key = f"{SECTION}."
    of = origin_of(config)
    origin = lambda k: of(key + k)  # noqa: E731
    if (cv.voxel_format not in SPARSE_FORMATS
            and cv.cascade_resolution > int(limits["max_3d_texture_size"])):
        raise ConfigError(origin("cascade_resolution"), key + "cascade_resolution",
                          f"{cv.cascade_resolution} exceeds this driver's GL_MAX_3D_TEXTURE_SIZE "
                          f"{limits['max_3d_texture_size']} ({limits.get('renderer', '?')})")
    if cv.voxelization == "msaa" and cv.msaa_samples > int(limits["max_samples"]):
        raise ConfigError(origin("msaa_samples"), key + "msaa_samples",
                          f"{cv.msaa_samples} exceeds this driver's GL_MAX_FRAMEBUFFER_SAMPLES "
                          f"{limits['max_samples']}")
    if cv.voxelization == "conservative_nv" and not limits["extensions"].get(
            "GL_NV_conservative_raster"):
        raise ConfigError(origin("voxelization"), key + "voxelization",
                          "'conservative_nv' needs GL_NV_conservative_raster, which "
                          f"{limits.get('renderer', 'this driver')} lacks; use 'conservative'")
