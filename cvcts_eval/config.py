"""Scene files (TOML) into frozen dataclasses, with every check of user input.

The contract (``scenes/dragon_plane.toml`` is the worked example)::

    name = "dragon_plane"
    [camera]   position, target, fov_y_deg, near, far, up (y is up by default)
    [light]    type = "directional" (direction: from the scene TOWARD the light) | "point" (position)
    [render]   width, height
    [[objects]] mesh = "relative/path.ply" | primitive = "plane" | "box" | "sphere", transforms, color
    [cvcts]    cascade_count, cascade_size, cascade_resolution, ...
    [timing]   frames, warmup, repeats

Unknown keys, wrong types and bad values raise :class:`~cvcts_eval.errors.ConfigError` naming the
file (or ``--set`` for a command-line override), the dotted key and the reason. Nothing is
silently repaired: the only transformation on load is normalizing the light direction, which the
contract asks for.
"""

from __future__ import annotations

from fractions import Fraction

import math
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .cascades import total_memory_bytes
from .errors import ConfigError
from .files import LIMITS

__all__ = [
    "CameraConfig",
    "LightConfig",
    "RenderConfig",
    "ObjectConfig",
    "CvctsConfig",
    "CsmConfig",
    "TimingConfig",
    "SceneConfig",
    "load_scene_config",
    "parse_scene_config",
    "parse_override",
    "apply_overrides",
    "MAX_CASCADE_COUNT",
    "VOXELIZATION_VARIANTS",
    "VOXEL_FORMATS",
    "SPARSE_FORMATS",
    "auto_brick_capacity",
    "bytes_per_voxel",
    "SectionReader",
    "check_against_gl",
    "check_render_against_gl",
    "parse_cvcts_settings",
    "parse_csm_settings",
    "PRESETS",
    "GBUFFER_KINDS",
    "RENDER_PRESETS",
]

Vec3 = tuple[float, float, float]

MAX_CASCADE_COUNT = 8
PRIMITIVES = ("plane", "box", "sphere")
LIGHT_TYPES = ("directional", "point")
#: Voxelization variants (thesis 3.1): plain rasterization, MSAA sample coverage (the thesis's
#: choice), conservative coverage by geometry-shader triangle dilation, and NVIDIA's hardware
#: conservative rasterization (GL_NV_conservative_raster) where the driver has it.
VOXELIZATION_VARIANTS = ("raster", "msaa", "conservative", "conservative_nv", "compute")
#: Bytes per voxel of each supported 3D texture format.
#: ``[cvcts] voxel_format`` -> bytes a voxel: "r8" (a byte, the thesis's; hardware trilinear
#: filtering) or "r1" (a bit, 32 voxels along x in an R32UI texel; 8x less; the cone tracer
#: filters it itself, with the same weights).
VOXEL_FORMATS = {"r8": Fraction(1), "r1": Fraction(1, 8)}
#: ``voxel_format = "bricks"``: sparse bricks of BRICK_VOXELS^3 one-bit voxels, only occupied
#: bricks stored, in a hash table of ``brick_capacity`` slots a cascade (the slot is the brick's
#: address: a key of 4 bytes and 8^3 bits, 68 bytes; ``shaders/include/voxel_store.glsl``).
#: Its bytes a voxel are those of the table over the cascade: ``capacity * 68 / R^3``.
SPARSE_FORMATS = ("bricks",)
BRICK_VOXELS = 8
BRICK_SLOT_BYTES = 4 + BRICK_VOXELS ** 3 // 8
#: The least and largest resolution of each format (an R1 texel holds 32 voxels along x; a
#: brick key holds 9 bits of brick coordinate an axis).
VOXEL_FORMAT_MIN_RESOLUTION = {"r8": 4, "r1": 32, "bricks": BRICK_VOXELS}
BRICKS_MAX_RESOLUTION = 4096
#: The brick table's capacity range (slots a cascade, a power of two).
BRICK_CAPACITY_RANGE = (64, 2 ** 24)


def auto_brick_capacity(resolution: int) -> int:
    """``brick_capacity = "auto"``: room for four layers of bricks across the cascade (a surface
    like a ground plane crossing it fills one or two), a power of two, at least 1024."""
    bricks_a_side = -(-int(resolution) // BRICK_VOXELS)
    need = max(4 * bricks_a_side ** 2, 1024)
    return 1 << (need - 1).bit_length()


def bytes_per_voxel(voxel_format: str, resolution: int, brick_capacity: int | None = None
                    ) -> Fraction:
    """Theoretical bytes a voxel of a cascade in ``voxel_format`` (a fraction; for "bricks" the
    whole table's bytes over the cascade's voxels)."""
    if voxel_format in SPARSE_FORMATS:
        if brick_capacity is None:
            brick_capacity = auto_brick_capacity(resolution)
        return Fraction(int(brick_capacity) * BRICK_SLOT_BYTES, int(resolution) ** 3)
    return VOXEL_FORMATS[voxel_format]
#: ``[cvcts] clear``: image stores over the whole volume, stores of 0 where the last frame stored
#: 1, stores of 0 over the bricks the last frame marked (the coarse level of ``empty_skip``), or
#: glClearTexImage (the thesis's).
CLEAR_MODES = ("compute", "written", "bricks", "glclear")
#: ``[cvcts] cone_lod``: the cascade a cone sample reads (see CvctsConfig).
CONE_LODS = ("position", "footprint")
#: ``[cvcts] tracer``: how a shadow ray reads the voxels (see CvctsConfig).
TRACERS = ("cone", "dda")
#: The most cone samples a pixel the settings may allow (``cascade_count x cascade_resolution
#: / step_factor``; the defaults allow 12,288, and take about 1,000).
CONE_SAMPLES_MAX = 1 << 20
#: Rays a pixel of the soft reference (``--soft-rays``): Embree traces width x height x N.
SOFT_RAYS_MAX = 1024


def check_soft_rays(value) -> int:
    """``--soft-rays``: an integer from 0 to :data:`SOFT_RAYS_MAX`, else a ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= SOFT_RAYS_MAX:
        raise ConfigError("--soft-rays", "-", f"must be 0 to {SOFT_RAYS_MAX}, got {value}")
    return value
#: The largest scene file read (a scene is a few hundred lines; meshes are separate files).
SCENE_MAX_BYTES = LIMITS["scene"]
#: The most pixels a render may have (16384^2 was accepted and then failed with "framebuffer
#: not complete"): the G-buffer (RGBA32F position and normal, albedo, depth), each method's
#: outputs (shadow, image, samples, ray) and the read-backs take about this many bytes a pixel.
RENDER_MAX_PIXELS = 4096 * 4096
RENDER_BYTES_PER_PIXEL = 100
#: The largest ``fit_size``, ``scale`` and ``translate`` component, camera and light coordinate,
#: and near/far distance: placed vertices and the view stay finite in float64 with room to spare
#: (far geometry is then judged by scene.check_precision).
PLACEMENT_BOUND = 1e12
#: The least render width and height: the comparisons' SSIM needs a window of 3x3 pixels or more
#: and the edge band of "mismatch away from edges" a few pixels either side of a boundary.
RENDER_MIN_SIDE = 8
#: ``[timing] motion``: whether the scene's geometry counts as moved every frame.
MOTIONS = ("dynamic", "static")
#: ``[render] preset``: where the defaults of each method's speed settings come from.
#: "optimized": the fastest correct path (the dataclass defaults below); "thesis": the thesis's
#: passes on the raster pipeline with no work skipped (and the compute clear: glClearTexImage's
#: cost on datacenter GPUs is a driver artefact, not the method's). A key the scene or ``--set``
#: gives wins over its preset; each method's module lists what its presets set (``PRESETS``).
PRESETS = ("optimized", "thesis")
#: ``[render] gbuffer``: the shared G-buffer pass on the raster pipeline (``shaders/gbuffer.glsl``)
#: or as a compute visibility buffer (``shaders/gbuffer_comp.glsl``).
GBUFFER_KINDS = ("raster", "compute")
#: What each preset gives the ``[render]`` keys the scene lacks (as the methods' ``PRESETS``).
RENDER_PRESETS = {"optimized": {}, "thesis": {"gbuffer": "raster"}}


# --------------------------------------------------------------------------------------------
# dataclasses


@dataclass(frozen=True)
class CameraConfig:
    position: Vec3
    target: Vec3
    fov_y_deg: float = 60.0
    near: float = 0.1
    far: float = 1000.0
    up: Vec3 = (0.0, 1.0, 0.0)


@dataclass(frozen=True)
class LightConfig:
    type: str = "directional"
    #: Unit vector from the scene toward the light (directional lights only).
    direction: Vec3 | None = None
    #: World position (point lights only).
    position: Vec3 | None = None


@dataclass(frozen=True)
class RenderConfig:
    width: int = 720
    height: int = 720
    #: One of :data:`PRESETS`: recorded in every record's ``preset`` column.
    preset: str = "optimized"
    #: One of :data:`GBUFFER_KINDS`: how the shared G-buffer is drawn.
    gbuffer: str = "raster"


@dataclass(frozen=True)
class ObjectConfig:
    #: Absolute path of the mesh file (resolved against the scene file's folder), or None.
    mesh: Path | None = None
    primitive: str | None = None
    subdivide: int = 0
    fit_size: float | None = None
    scale: Vec3 = (1.0, 1.0, 1.0)
    rotate_deg: Vec3 = (0.0, 0.0, 0.0)
    place_on_ground: bool = False
    translate: Vec3 = (0.0, 0.0, 0.0)
    color: Vec3 = (0.8, 0.8, 0.8)
    #: plane: (sx, sz); box: extents (x, y, z); sphere: radius and icosphere subdivisions.
    size: tuple[float, float] = (1.0, 1.0)
    extents: Vec3 = (1.0, 1.0, 1.0)
    radius: float = 1.0
    sphere_subdivisions: int = 3
    #: Copies of the placed object on a square-ish grid of the x/z plane (ceil(sqrt(copies))
    #: columns), the first at the placed position, the rest toward +x and -z (thesis Figure 4.7).
    copies: int = 1
    #: Distance between neighbouring copies; None = 1.25 x the largest horizontal (x/z) extent.
    copy_spacing: float | None = None

    @property
    def label(self) -> str:
        return self.mesh.name if self.mesh is not None else str(self.primitive)


@dataclass(frozen=True)
class CvctsConfig:
    """CVCTS settings. The cascades' count and size are the thesis's main setting (Table 4.2: 3 of
    side 32); their storage (sparse bricks at 2048^3, 51 MB), the cone and the tracer's
    settings are the most accurate point measured within the thesis's memory (384 MB) and
    under CSM's default (64 MB): IoU 0.969 on the default scene against CSM's 0.968
    (``reports/accuracy/``). ``[render] preset = "thesis"`` gives the thesis's own, 3 x 512^3
    R8 (methods/cvcts.py ``PRESETS``)."""

    cascade_count: int = 3
    #: Side of Cascade_1 in world units; Cascade_i has side cascade_size * 2^(i-1).
    cascade_size: float = 32.0
    #: Voxels per side, the same for every cascade.
    cascade_resolution: int = 2048
    #: Full apex angle of the shadow cone. The step and the penumbra grow with it (0.5 degrees:
    #: the tracer's IoU against the voxel truth 0.986 at 2048^3, 0.976 at 1 degree).
    cone_aperture_deg: float = 0.5
    #: Longest shadow ray in world units; None ("auto") = the side of the largest cascade.
    max_distance: float | None = None
    #: Step = step_factor * max(cone diameter, voxel size of the sampled cascade).
    step_factor: float = 0.5
    #: Offset of the ray origin along the surface normal, in voxels of the coarsest cascade the
    #: ray has sampled (the thesis's start rule). It lifts the ray, so it moves the shadow.
    start_bias_voxels: float = 1.0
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
    #: "cone" (the cone's march above: soft shadows) or "dda" (hard shadows by exact traversal
    #: of the voxels: the same ray and start rule, every cell crossed read unfiltered from the
    #: finest cascade containing it, as the voxel truth; the cone's aperture, step, gain,
    #: nearest_voxels and cone_lod do not apply).
    tracer: str = "cone"
    #: Blending between cascades (the thesis's future work): a receiver within this fraction of
    #: its cascade's side from the cascade box's boundary takes the mix of its own cascade's
    #: shadow and the next coarser one's, weighted by its depth into the band (all coarser at
    #: the boundary), so the start rule's step from one cascade's voxels to the next leaves no
    #: seam. Those receivers trace twice. 0 (the default) blends nothing.
    cascade_blend: float = 0.0
    #: "raster", "msaa" (the thesis's choice), "conservative", "conservative_nv" or "compute".
    voxelization: str = "raster"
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

    @property
    def bytes_per_voxel(self) -> Fraction:
        return bytes_per_voxel(self.voxel_format, self.cascade_resolution, self.brick_capacity)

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


#: Shadow-map filters of the CSM baseline.
CSM_FILTERS = ("none", "pcf3", "pcf5", "poisson")
#: How the baseline draws its depth maps.
CSM_DEPTH_PASSES = ("raster", "compute")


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

    def resolved_max_distance(self) -> float:
        return CSM_AUTO_MAX_DISTANCE if self.max_distance is None else self.max_distance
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


#: The CSM baseline's automatic shadow distance: 32 x 2^2, CVCTS's at its main setting.
CSM_AUTO_MAX_DISTANCE = CvctsConfig().resolved_max_distance()


@dataclass(frozen=True)
class TimingConfig:
    """Frame protocol. ``render`` defaults to a short run; the thesis used 110/10/3."""

    frames: int = 5
    warmup: int = 1
    repeats: int = 1
    #: "dynamic" (the thesis's protocol): every frame counts as one in which the scene's geometry
    #: moved, so nothing drawn from it may be reused from the last frame. "static": the scene
    #: stands still, and a method's ``reuse`` skip may keep what it drew last frame.
    motion: str = "dynamic"


@dataclass(frozen=True)
class SceneConfig:
    name: str
    source: Path
    camera: CameraConfig
    light: LightConfig
    render: RenderConfig = field(default_factory=RenderConfig)
    objects: tuple[ObjectConfig, ...] = ()
    timing: TimingConfig = field(default_factory=TimingConfig)
    #: Each registered shadow method's settings, by its section name (``cvcts``, ``csm``, ...;
    #: see :mod:`cvcts_eval.methods`); also readable as attributes (``config.cvcts``).
    methods: Mapping[str, Any] = field(default_factory=dict)
    #: The overrides applied on top of the file, as given (for the record).
    overrides: tuple[str, ...] = ()

    def __getattr__(self, name: str) -> Any:
        # only reached for names that are not fields: the method sections
        methods = self.__dict__.get("methods", {})
        if name in methods:
            return methods[name]
        raise AttributeError(f"{type(self).__name__!r} has no attribute or method section {name!r}")


# --------------------------------------------------------------------------------------------
# a small validating reader


class _Reader:
    """Reads typed values out of one TOML table, remembering which keys it consumed.

    A method module's ``parse_settings(reader)`` gets one of these for its section; every value
    it reads is checked here (types, ranges, unknown keys via :meth:`finish`)."""

    def __init__(self, source: Path, prefix: str, table: Mapping[str, Any], overridden: set[str],
                 defaults: Mapping[str, Any] | None = None):
        self.source = source
        self.prefix = prefix
        self.table = table
        self.overridden = overridden
        #: defaults that replace the reader's own for keys the table lacks (a preset's)
        self.defaults = dict(defaults or {})
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def fail(self, name: str, reason: str) -> ConfigError:
        key = self.key(name) if name else self.prefix.rstrip(".") or "-"
        origin = "--set" if key in self.overridden else self.source
        return ConfigError(origin, key, reason)

    def has(self, name: str) -> bool:
        return name in self.table

    def raw(self, name: str, default: Any = ..., *, required: bool = False) -> Any:
        self.used.add(name)
        if name in self.table:
            return self.table[name]
        if name in self.defaults:
            return self.defaults[name]
        if required:
            raise self.fail(name, "missing (required)")
        return default

    def number(self, name, default=..., *, required=False, positive=False, minimum=None,
               maximum=None, exclusive_minimum=None) -> float:
        value = self.raw(name, default, required=required)
        if value is ...:
            raise self.fail(name, "missing (required)")
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(name, f"expected a number, got {_describe(value)}")
        value = _as_float(value)
        if not math.isfinite(value):
            raise self.fail(name, f"must be finite, got {value}")
        if positive and not value > 0:
            raise self.fail(name, f"must be > 0, got {value:g}")
        if exclusive_minimum is not None and not value > exclusive_minimum:
            raise self.fail(name, f"must be > {exclusive_minimum:g}, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.fail(name, f"must be >= {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self.fail(name, f"must be <= {maximum:g}, got {value:g}")
        return value

    def integer(self, name, default=..., *, minimum=None, maximum=None, power_of_two=False) -> int:
        value = self.raw(name, default, required=default is ...)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"expected an integer, got {_describe(value)}")
        if minimum is not None and value < minimum:
            raise self.fail(name, f"must be >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self.fail(name, f"must be <= {maximum}, got {value}")
        if power_of_two and (value <= 0 or value & (value - 1)):
            raise self.fail(name, f"must be a power of two, got {value}")
        return value

    def boolean(self, name, default) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.fail(name, f"expected true or false, got {_describe(value)}")
        return value

    def string(self, name, default=..., *, choices: Sequence[str] | None = None) -> str:
        value = self.raw(name, default, required=default is ...)
        if value is None:
            return None
        if not isinstance(value, str):
            raise self.fail(name, f"expected a string, got {_describe(value)}")
        if choices is not None and value not in choices:
            raise self.fail(name, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return value

    def vector(self, name, length, default=..., *, positive=False,
               bound: float | None = None) -> tuple[float, ...]:
        if name not in self.table and name not in self.defaults and default is not ...:
            self.used.add(name)
            return default
        value = self.raw(name, default, required=default is ...)
        if not isinstance(value, list) or len(value) != length:
            raise self.fail(name, f"expected a list of {length} numbers, got {_describe(value)}")
        out = []
        for i, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise self.fail(name, f"element {i}: expected a number, got {_describe(item)}")
            item = _as_float(item)
            if not math.isfinite(item):
                raise self.fail(name, f"element {i}: must be finite, got {item}")
            if positive and not item > 0:
                raise self.fail(name, f"element {i}: must be > 0, got {item:g}")
            if bound is not None and abs(item) > bound:
                raise self.fail(name, f"element {i}: must lie within +-{bound:g}, got {item:g}")
            out.append(item)
        return tuple(out)

    def finish(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise self.fail(unknown[0], "unknown key" + _did_you_mean(unknown[0], self.used))


def _as_float(value: int | float) -> float:
    """float(value), with integers too large for a float mapped to +-inf (so they fail as non-finite)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _did_you_mean(name: str, known: Iterable[str]) -> str:
    import difflib

    close = difflib.get_close_matches(name, sorted(known), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


SectionReader = _Reader


def _section(root: _Reader, name: str, *, required: bool = False,
             defaults: Mapping[str, Any] | None = None) -> _Reader:
    table = root.raw(name, {}, required=required)
    if not isinstance(table, dict):
        raise root.fail(name, f"expected a table [{name}], got {_describe(table)}")
    return _Reader(root.source, f"{name}.", table, root.overridden, defaults)


# --------------------------------------------------------------------------------------------
# sections


def _camera(r: _Reader) -> CameraConfig:
    position = r.vector("position", 3, bound=PLACEMENT_BOUND)
    target = r.vector("target", 3, bound=PLACEMENT_BOUND)
    up = r.vector("up", 3, (0.0, 1.0, 0.0), bound=PLACEMENT_BOUND)
    fov = r.number("fov_y_deg", 60.0, exclusive_minimum=0.0)
    if fov >= 180.0:
        raise r.fail("fov_y_deg", f"must be < 180, got {fov:g}")
    near = r.number("near", 0.1, positive=True, maximum=PLACEMENT_BOUND)
    far = r.number("far", 1000.0, positive=True, maximum=PLACEMENT_BOUND)
    if not far > near:
        raise r.fail("far", f"must be greater than near ({near:g}), got {far:g}")
    forward = [t - p for t, p in zip(target, position)]
    if _norm(forward) == 0.0:
        raise r.fail("target", "equals camera.position: the view direction is undefined")
    if _norm(up) == 0.0:
        raise r.fail("up", "has zero length")
    if _norm(_cross(forward, up)) <= 1e-12 * _norm(forward) * _norm(up):
        raise r.fail("up", "is parallel to the view direction (target - position)")
    r.finish()
    return CameraConfig(position, target, fov, near, far, up)


def _light(r: _Reader) -> LightConfig:
    kind = r.string("type", "directional", choices=LIGHT_TYPES)
    if kind == "directional":
        direction = r.vector("direction", 3)   # normalized without overflow
        length = _norm(direction)
        if length == 0.0:
            raise r.fail("direction", "has zero length")
        if r.has("position"):
            raise r.fail("position", "only point lights have a position (light.type is 'directional')")
        r.finish()
        return LightConfig(kind, tuple(c / length for c in direction), None)
    position = r.vector("position", 3, bound=PLACEMENT_BOUND)
    if r.has("direction"):
        raise r.fail("direction", "only directional lights have a direction (light.type is 'point')")
    r.finish()
    return LightConfig(kind, None, position)


def _render(r: _Reader) -> RenderConfig:
    # at least RENDER_MIN_SIDE: SSIM's window (3x3 at the least) and the metrics' edge band
    width = r.integer("width", 720, minimum=RENDER_MIN_SIDE, maximum=16384)
    height = r.integer("height", 720, minimum=RENDER_MIN_SIDE, maximum=16384)
    if width * height > RENDER_MAX_PIXELS:
        side = "height" if r.key("height") in r.overridden else "width"
        raise r.fail(side, f"{width} x {height} = {width * height:,} pixels, over the "
                           f"{RENDER_MAX_PIXELS:,} (4096^2) the render targets may have (about "
                           f"{RENDER_BYTES_PER_PIXEL} bytes a pixel across the G-buffer and the "
                           f"methods' outputs: "
                           f"{width * height * RENDER_BYTES_PER_PIXEL / 2**30:.1f} GB here)")
    preset = r.string("preset", "optimized", choices=PRESETS)
    defaults = RENDER_PRESETS[preset]
    gbuffer = r.string("gbuffer", defaults.get("gbuffer", RenderConfig.gbuffer),
                       choices=GBUFFER_KINDS)
    r.finish()
    return RenderConfig(width, height, preset, gbuffer)


def _object(r: _Reader, folder: Path) -> ObjectConfig:
    has_mesh, has_primitive = r.has("mesh"), r.has("primitive")
    if has_mesh == has_primitive:
        raise r.fail("", "needs exactly one of 'mesh' or 'primitive'")
    kw: dict[str, Any] = {}
    if has_mesh:
        rel = r.string("mesh")
        if not rel:
            raise r.fail("mesh", "is empty")
        if "\0" in rel:
            raise r.fail("mesh", "contains a NUL character")
        kw["mesh"] = (folder / rel).resolve()
        kw["subdivide"] = r.integer("subdivide", 0, minimum=0, maximum=4)
    else:
        primitive = r.string("primitive", choices=PRIMITIVES)
        kw["primitive"] = primitive
        if primitive == "plane":
            kw["size"] = r.vector("size", 2, (1.0, 1.0), positive=True)
        elif primitive == "box":
            kw["extents"] = r.vector("extents", 3, (1.0, 1.0, 1.0), positive=True)
        else:
            kw["radius"] = r.number("radius", 1.0, positive=True)
            kw["sphere_subdivisions"] = r.integer("subdivisions", 3, minimum=0, maximum=6)
    if r.has("fit_size") and r.has("scale"):
        raise r.fail("scale", "give either 'fit_size' or 'scale', not both")
    kw["fit_size"] = r.number("fit_size", None, positive=True, maximum=PLACEMENT_BOUND)
    scale = r.raw("scale", 1.0)
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        kw["scale"] = (r.number("scale", 1.0, positive=True, maximum=PLACEMENT_BOUND),) * 3
    else:
        kw["scale"] = r.vector("scale", 3, positive=True, bound=PLACEMENT_BOUND)
    kw["rotate_deg"] = r.vector("rotate_deg", 3, (0.0, 0.0, 0.0))
    kw["place_on_ground"] = r.boolean("place_on_ground", False)
    kw["translate"] = r.vector("translate", 3, (0.0, 0.0, 0.0), bound=PLACEMENT_BOUND)
    color = r.vector("color", 3, (0.8, 0.8, 0.8))
    if any(not 0.0 <= c <= 1.0 for c in color):
        raise r.fail("color", f"components must lie in [0, 1], got {list(color)}")
    kw["color"] = color
    kw["copies"] = r.integer("copies", 1, minimum=1, maximum=64)
    kw["copy_spacing"] = r.number("copy_spacing", None, positive=True)
    r.finish()
    return ObjectConfig(**kw)


def parse_cvcts_settings(r: _Reader) -> CvctsConfig:
    d = CvctsConfig()   # the defaults (a preset's replace them through the reader)
    count = r.integer("cascade_count", d.cascade_count, minimum=1, maximum=MAX_CASCADE_COUNT)
    size = r.number("cascade_size", d.cascade_size, positive=True)
    resolution = r.integer("cascade_resolution", d.cascade_resolution, minimum=4, maximum=65536,
                           power_of_two=True)
    aperture = r.number("cone_aperture_deg", d.cone_aperture_deg, exclusive_minimum=0.0,
                        maximum=90.0)
    max_distance = r.raw("max_distance", "auto")
    if max_distance == "auto":
        max_distance = None
    else:
        max_distance = r.number("max_distance", positive=True)
    step = r.number("step_factor", 0.5, exclusive_minimum=0.0, maximum=4.0)
    bias = r.number("start_bias_voxels", d.start_bias_voxels, minimum=0.0, maximum=64.0)
    light_bias = r.number("light_bias_voxels", d.light_bias_voxels, minimum=0.0, maximum=64.0)
    light_bias_max = r.number("light_bias_max_voxels", d.light_bias_max_voxels,
                              exclusive_minimum=0.0, maximum=4096.0)
    nearest = r.number("nearest_voxels", d.nearest_voxels, minimum=0.0, maximum=4096.0)
    gain = r.number("occlusion_gain", d.occlusion_gain, exclusive_minimum=0.0, maximum=128.0)
    cone_lod = r.string("cone_lod", d.cone_lod, choices=CONE_LODS)
    cascade_blend = r.number("cascade_blend", d.cascade_blend, minimum=0.0, maximum=0.25)
    tracer = r.string("tracer", d.tracer, choices=TRACERS)
    variant = r.string("voxelization", d.voxelization, choices=VOXELIZATION_VARIANTS)
    samples = r.integer("msaa_samples", 4, minimum=2, maximum=32, power_of_two=True)
    fmt = r.string("voxel_format", d.voxel_format, choices=tuple(VOXEL_FORMATS) + SPARSE_FORMATS)
    reason = None
    if resolution < VOXEL_FORMAT_MIN_RESOLUTION[fmt]:
        unit = "a brick is 8 voxels a side" if fmt == "bricks" else "a texel holds 32 voxels along x"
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
    snap = r.boolean("snap", True)
    shader = r.string("cone_trace_shader", "compute", choices=("compute", "fragment"))
    budget = r.number("memory_budget_mb", 4096.0, positive=True)
    clear = r.string("clear", "compute", choices=CLEAR_MODES)
    if fmt == "bricks" and clear != "compute":
        reason = (f"{clear!r} clears a 3D texture; voxel_format 'bricks' is cleared by compute "
                  "stores over its brick table only (clear = 'compute')")
        if r.key("voxel_format") in r.overridden and r.key("clear") not in r.overridden:
            raise ConfigError("--set", r.key("voxel_format"), reason)
        raise r.fail("clear", reason)
    cull_objects = r.boolean("cull_objects", True)
    skip_unlit = r.boolean("skip_unlit", True)
    reuse = r.boolean("reuse", True)
    empty_skip = r.boolean("empty_skip", True)
    # the cone's samples a pixel are at most cascade_count x resolution / step_factor (a step
    # is never under step_factor voxels of the cascade it reads, and a ray crosses each cascade
    # once): a step that small would run for ever
    cone_samples = count * resolution / step
    if cone_samples > CONE_SAMPLES_MAX:
        raise r.fail("step_factor", f"{step:g} allows up to {cone_samples:.3g} cone samples a "
                                    f"pixel (cascade_count x cascade_resolution / step_factor), "
                                    f"over the budget of {CONE_SAMPLES_MAX:,}")
    total_mb = total_memory_bytes(count, resolution,
                                  bytes_per_voxel(fmt, resolution, capacity)) / 2**20
    if total_mb > budget:
        reason = (f"{count} cascades of {resolution}^3 {fmt} need {total_mb:g} MB, over "
                  f"cvcts.memory_budget_mb = {budget:g}")
        # Name --set when any setting the total depends on came from the command line.
        if any(r.key(k) in r.overridden
               for k in ("cascade_count", "voxel_format", "brick_capacity", "memory_budget_mb")):
            raise ConfigError("--set", r.key("cascade_resolution"), reason)
        raise r.fail("cascade_resolution", reason)
    r.finish()
    return CvctsConfig(
        cascade_count=count, cascade_size=size, cascade_resolution=resolution,
        cone_aperture_deg=aperture, max_distance=max_distance, step_factor=step,
        start_bias_voxels=bias, light_bias_voxels=light_bias,
        light_bias_max_voxels=light_bias_max, nearest_voxels=nearest, occlusion_gain=gain,
        cone_lod=cone_lod, tracer=tracer, cascade_blend=cascade_blend, voxelization=variant, msaa_samples=samples,
        voxel_format=fmt, brick_capacity=capacity, snap=snap, cone_trace_shader=shader, memory_budget_mb=budget,
        clear=clear, cull_objects=cull_objects, skip_unlit=skip_unlit,
        reuse=reuse, empty_skip=empty_skip)


def parse_csm_settings(r: _Reader) -> CsmConfig:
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
    r.finish()
    return CsmConfig(count, lam, resolution, max_distance, stable, depth_bias, slope_bias,
                     normal_offset, filt, blend, cull_objects, reuse, depth_pass)


def _timing(r: _Reader) -> TimingConfig:
    frames = r.integer("frames", 5, minimum=1, maximum=100_000)
    warmup = r.integer("warmup", 1, minimum=0, maximum=100_000)
    repeats = r.integer("repeats", 1, minimum=1, maximum=1000)
    motion = r.string("motion", "dynamic", choices=MOTIONS)
    r.finish()
    return TimingConfig(frames, warmup, repeats, motion)


# --------------------------------------------------------------------------------------------
# entry points


def parse_scene_config(data: Mapping[str, Any], source: Path, *, overridden: Iterable[str] = (),
                       overrides: Sequence[str] = ()) -> SceneConfig:
    """Validate a parsed TOML document into a :class:`SceneConfig`.

    Parameters
    ----------
    data : mapping
        The TOML document (as ``tomllib`` returns it), overrides already applied.
    source : Path
        The scene file; relative mesh paths are resolved against its folder.
    overridden : iterable of str
        Dotted keys that came from ``--set``: errors in them name ``--set`` as their source.
    """
    source = Path(source)
    root = _Reader(source, "", data, set(overridden))
    name = root.string("name")
    if not name.strip():
        raise root.fail("name", "is empty")
    camera = _camera(_section(root, "camera", required=True))
    light = _light(_section(root, "light", required=True))
    render = _render(_section(root, "render"))
    objects_raw = root.raw("objects", required=True)
    if not isinstance(objects_raw, list) or not objects_raw:
        raise root.fail("objects", "expected at least one [[objects]] table")
    objects = []
    for i, table in enumerate(objects_raw):
        reader = _Reader(source, f"objects[{i}].", table if isinstance(table, dict) else {},
                         root.overridden)
        if not isinstance(table, dict):
            raise reader.fail("", f"expected a table, got {_describe(table)}")
        objects.append(_object(reader, source.parent))
    timing = _timing(_section(root, "timing"))
    methods = _method_sections(root, render.preset)
    csm = methods.get("csm")
    if csm is not None and csm.max_distance is not None and csm.max_distance <= camera.near:
        # the practical split scheme runs from the camera's near plane to this distance
        raise root.fail("csm.max_distance", f"must be greater than camera.near "
                                            f"({camera.near:g}), got {csm.max_distance:g}")
    root.finish()
    return SceneConfig(name, source, camera, light, render, tuple(objects), timing, methods,
                       tuple(overrides))


def _method_sections(root: _Reader, preset: str = "optimized") -> dict[str, Any]:
    """Each registered method's section, parsed by the method's own ``parse_settings``, with
    the defaults of ``preset`` (the module's ``PRESETS[preset]``) for the keys it lacks."""
    from .methods import REGISTRY, method_module

    out = {}
    for name in REGISTRY:
        module = method_module(name)
        defaults = getattr(module, "PRESETS", {}).get(preset, {})
        out[module.SECTION] = module.parse_settings(_section(root, module.SECTION,
                                                            defaults=defaults))
    return out


def parse_override(text: str) -> tuple[list[str | int], Any]:
    """Parse ``section.key=value`` (``objects.0.color=[1,0,0]`` for an object).

    The value is read as a TOML value; a bare word that is not valid TOML (``point``) is taken
    as a string, so ``--set light.type=point`` works without shell quoting.
    """
    if "=" not in text:
        raise ConfigError("--set", text, "expected section.key=value")
    path_text, value_text = text.split("=", 1)
    parts = [p.strip() for p in path_text.strip().split(".")]
    if len(parts) < 2 or any(not p for p in parts):
        raise ConfigError("--set", path_text.strip() or "-", "expected section.key=value")
    path: list[str | int] = [int(p) if p.isdecimal() else p for p in parts]
    try:
        value = tomllib.loads(f"v = {value_text}")["v"]
    except tomllib.TOMLDecodeError:
        if not value_text.strip() or any(c in value_text for c in "[]{}\"'=,"):
            raise ConfigError("--set", path_text.strip(),
                              f"cannot parse value {value_text!r} as TOML") from None
        value = value_text.strip()
    return path, value


def _dotted(path: Sequence[str | int]) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> tuple[dict[str, Any], set[str]]:
    """Return a copy of ``data`` with each ``section.key=value`` set, and the dotted keys set."""
    import copy

    data = copy.deepcopy(data)
    keys = set()
    for text in overrides:
        path, value = parse_override(text)
        node: Any = data
        for depth, part in enumerate(path[:-1]):
            where = _dotted(path[: depth + 1])
            if isinstance(part, int):
                if not isinstance(node, list) or part >= len(node):
                    raise ConfigError("--set", where, "no such object")
                node = node[part]
            else:
                if not isinstance(node, dict):
                    raise ConfigError("--set", where, "is not a table")
                if part not in node:  # a table that only --set names: its errors name --set
                    keys.add(where)
                node = node.setdefault(part, {})
        last = path[-1]
        if isinstance(last, int) or isinstance(node, list):
            raise ConfigError("--set", _dotted(path), "cannot set a whole object or list element")
        if not isinstance(node, dict):
            raise ConfigError("--set", _dotted(path[:-1]),
                              f"is a value ({_describe(node)}), not a table: it has no key "
                              f"{last!r}")
        node[last] = value
        keys.add(_dotted(path))
    return data, keys


def load_scene_config(path: str | Path, overrides: Sequence[str] = ()) -> SceneConfig:
    """Read and validate a scene file, with ``section.key=value`` overrides applied on top."""
    path = Path(path)
    try:
        if path.exists() and not path.is_dir() and not path.is_file():
            # a FIFO or a device: reading would wait for a writer, or never end
            raise ConfigError(path, "-", "is not a regular file, expected a .toml scene file")
        if path.is_file() and path.stat().st_size > SCENE_MAX_BYTES:
            raise ConfigError(path, "-", f"is {path.stat().st_size:,} bytes, over the "
                                         f"{SCENE_MAX_BYTES:,} a scene file may have")
        text = path.read_bytes().decode("utf-8-sig")   # a leading byte-order mark is not TOML
    except FileNotFoundError:
        raise ConfigError(path, "-", "no such file") from None
    except IsADirectoryError:
        raise ConfigError(path, "-", "is a directory, expected a .toml scene file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(path, "-", f"cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "-", f"invalid TOML: {exc}") from None
    data, keys = apply_overrides(data, overrides)
    return parse_scene_config(data, path, overridden=keys, overrides=overrides)


def scene_files(path: str | Path, override_lists: Iterable[Sequence[str]] = ((),)) -> list[Path]:
    """The scene file and the mesh files it names, under each of ``override_lists`` (the
    settings of the points a command will run): what a command reads, which its ``--out`` may
    neither be nor hold. One load per distinct set of ``objects.N.mesh`` overrides; a set that
    does not load names no mesh (its error is said in full where the scene is validated)."""
    path = Path(path)
    out, seen = [path], set()
    for overrides in override_lists:
        meshes = tuple(o for o in overrides if ".mesh=" in o)
        if meshes in seen:
            continue
        seen.add(meshes)
        try:
            config = load_scene_config(path, list(meshes))
        except Exception:   # any refusal: the validation of the points says it in full
            continue
        out += [obj.mesh for obj in config.objects if obj.mesh is not None]
    return out


def as_dict(obj: Any) -> Any:
    """Dataclasses, tuples and paths to plain JSON-ready values (for records and summaries).

    A :class:`SceneConfig`'s method sections come out beside the others (``"cvcts": {...}``),
    as the scene file has them."""
    if isinstance(obj, SceneConfig):
        out = {f.name: as_dict(getattr(obj, f.name)) for f in fields(obj) if f.name != "methods"}
        out.update(as_dict(obj.methods))
        return out
    if hasattr(obj, "__dataclass_fields__"):
        return {f.name: as_dict(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [as_dict(v) for v in obj]
    if isinstance(obj, Mapping):
        return {str(k): as_dict(v) for k, v in obj.items()}
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _norm(v: Sequence[float]) -> float:
    return math.hypot(*v)  # no overflow to inf (or underflow to 0) for huge (tiny) components


def _cross(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def check_against_gl(config: SceneConfig, limits: Mapping[str, Any]) -> None:
    """Check the CVCTS settings against what the GL driver offers, before anything is allocated.

    ``limits`` holds ``max_3d_texture_size``, ``max_samples`` and ``extensions`` (a mapping of
    extension name to bool), as :func:`cvcts_eval.gl.context.gl_info` returns them.
    """
    cv = config.cvcts
    key = "cvcts."
    of = _origin_of(config)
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


def _origin_of(config: SceneConfig):
    """``key -> "--set"`` for keys overridden on the command line, else the scene file."""
    overridden = {o.split("=", 1)[0].strip() for o in config.overrides}
    return lambda key: "--set" if key in overridden else config.source


def check_render_against_gl(config: SceneConfig, limits: Mapping[str, Any]) -> None:
    """The render size against GL_MAX_TEXTURE_SIZE, before any G-buffer is allocated."""
    origin = _origin_of(config)
    for axis, size in (("width", config.render.width), ("height", config.render.height)):
        if size > int(limits["max_texture_size"]):
            raise ConfigError(origin(f"render.{axis}"), f"render.{axis}", f"{size} exceeds this "
                              f"driver's GL_MAX_TEXTURE_SIZE {limits['max_texture_size']}")
