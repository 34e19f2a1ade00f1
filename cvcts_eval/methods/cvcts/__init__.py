"""``cvcts``: Cascaded Voxel Cone-Traced Shadows (the thesis's method, sections 3.1-3.4).

Settings: the scene file's ``[cvcts]`` section (:class:`.settings.CvctsConfig`; the voxel formats:
:mod:`.voxel_format`). GL work:
:class:`.method.CvctsMethod` (voxelization, then cone tracing over the shared G-buffer:
:mod:`.passes`); cascade math is :mod:`.cascades`.
"""

from __future__ import annotations

from .cascades import cascade_sides, total_memory_bytes  # cascade_sides: for the stress suite
from .settings import ADDED_SETTINGS, CI_SETTINGS, DEFAULTS, PRESETS, SECTION, THESIS_ALGORITHM, parse_settings

__all__ = ["NAME", "LABEL", "SECTION", "parse_settings", "applies", "PRESETS",
           "THESIS_ALGORITHM", "CI_SETTINGS", "theoretical_memory_bytes", "DEFAULTS",
           "DEFAULT_POINT", "SCALING", "WORK_COUNTERS"]

NAME = "cvcts"
LABEL = "CVCTS"
#: What makes a point the default one in the report's findings. Not ``cascade_size``: a scene
#: sets its cascades' extent as it sets CSM's ``max_distance`` (box_plane, sphere_plane and
#: fence_posts: 16), so the scene's own record is its defaults, not a grid's point at the library's
#: 32 (on fence_posts IoU 0.612 at 32 against the scene's 0.441 at 16: the H100 run of
#: 2026-12-22 named the wrong one).
DEFAULT_POINT = {k: getattr(DEFAULTS, k) for k in ("cascade_count", "cascade_resolution",
                                                   "voxel_format", "cone_aperture_deg", "tracer",
                                                   "voxelization", "surface",
                                                   "start_bias_voxels", "start_slope_voxels")}
#: Its passes' work counters (``[render] count_work``: :mod:`cvcts_eval.gl.work`), per cascade
#: where ``[8]``: the voxelizer's triangles read, voxel stores and bricks inserted, the words
#: (or texels) the clear writes; the cone tracer's pixels with geometry, rays traced, pixels it
#: skipped facing away, samples, filtered samples, texture fetches, storage words read, brick
#: lookups, samples the coarse level answered empty, and DDA cells; and per cascade the voxels
#: the surface bounds' walk visits (``surface = "planes"``).
WORK_COUNTERS = ("cvcts.voxelize.triangles[8]", "cvcts.voxelize.stores[8]",
                 "cvcts.voxelize.bricks[8]", "cvcts.clear.words",
                 "cvcts.cone.pixels", "cvcts.cone.traced", "cvcts.cone.unlit",
                 "cvcts.cone.samples", "cvcts.cone.filtered", "cvcts.cone.fetches",
                 "cvcts.cone.words", "cvcts.cone.probes", "cvcts.cone.empty", "cvcts.cone.cells",
                 "cvcts.voxelize.surface[8]")
#: The means of its counts in the record (``work.<name>``): (numerators summed, denominator).
#: ``cone.reads_per_traced``: the memory reads of a traced ray (texture fetches and storage
#: words), the figure the thesis preset's hardware trilinear fetches are compared by.
WORK_RATIOS = {"cvcts.cone.samples_per_traced": (("cvcts.cone.samples",), "cvcts.cone.traced"),
               "cvcts.cone.cells_per_traced": (("cvcts.cone.cells",), "cvcts.cone.traced"),
               "cvcts.cone.reads_per_traced": (("cvcts.cone.fetches", "cvcts.cone.words"),
                                               "cvcts.cone.traced")}
#: Voxelization writes resolution^3 texels a cascade: its time is fitted against that.
SCALING = ("cascade_resolution", 3, "cascade_resolution³ (voxels per cascade)")

#: Seconds a frame at 3 x 2048^3 of the default scene takes on a software renderer, as ``a + b x
#: pixels``, by tracer: one frame of dragon_plane on Mesa llvmpipe (LLVM 15, 2 cores), the
#: command's whole run: the DDA (the defaults) 12.9 / 13.2 / 20.6 s at 128 / 360 / 720 pixels a
#: side (the compute voxelization and the surface bounds' walk of 2048^3 dominate), the cone
#: 4.8 / 20.2 / 54.7 s (its tracing of every pixel dominates; 35 to 44 s at 720 on another
#: day). Rough figures: they move with the load on the cores and the scene.
SOFTWARE_FRAME_S = {"dda": (12.0, 16e-6), "cone": (3.0, 95e-6)}


def software_frame_s(settings) -> tuple[float, float]:
    """``(a, b)`` of :data:`SOFTWARE_FRAME_S` for ``settings`` (a :class:`CvctsConfig`)."""
    return SOFTWARE_FRAME_S[settings.tracer]


def voxel_truth_applies(settings) -> bool:
    """Whether the voxel truth (Embree through the occupied voxels' cubes) is what shadows at
    ``settings`` are made of: not with ``surface = "planes"``, whose voxels are cut to the
    bounds of their bricks' surface (the cubes would split its error wrongly)."""
    return settings.surface != "planes"


# -- what the numerical stress suite (cvcts_eval.stress) varies in this method ------------------
#: Its settings at the suite's small size (llvmpipe's: a frame in about a second).
STRESS_SMALL = {"cascade_resolution": 128}
#: Settings (``key=value``, several separated by spaces) the elevation case measures beside the
#: defaults (the DDA) under a sun below 5 degrees: the DDA without any offset of the ray's start
#: (its twin: acne), without the slope of its normal offset (half a voxel only: false shadow
#: beside the standing box's foot); the cone at its defaults (``nearest_height_voxels``, issue
#: 26), without that rule (its twin: the acne the cone had), and with a long skip along the
#: light (the light offset as a remedy: it steps over the standing box too).
GRAZING_REMEDIES = ("start_bias_voxels=0 start_slope_voxels=0 light_bias_voxels=0",
                    "start_slope_voxels=0",
                    "tracer=cone", "tracer=cone nearest_height_voxels=0",
                    "tracer=cone light_bias_max_voxels=32")
#: Its blend across cascade boundaries, the values the seams case measures, and the unit of the
#: distance to a boundary (voxels of the finer cascade's box).
SEAM_BLEND = ("cascade_blend", (0.0, 0.05, 0.1), "voxels")
#: The setting that snaps the cascades to the voxel grid (the camera path turns it on and off; the
#: thin wall turns it off to set the wall's phase in a voxel).
SNAP_KEY = "snap"
#: The thin wall's (voxelization, voxel_format) variants, and its settings at the full size (one
#: resolution for every variant: the largest whose R8 cascades fit the default memory budget).
WALL_VARIANTS = (("raster", "r8"), ("msaa", "r8"), ("conservative", "r8"), ("compute", "r8"),
                 ("conservative", "r1"), ("compute", "bricks"))
WALL_FULL = {"cascade_resolution": 1024}


def length_settings(settings) -> dict[str, float]:
    """Its settings in world units (the stress suite's scale case multiplies them)."""
    lengths = {"cascade_size": settings.cascade_size}
    if settings.max_distance is not None:
        lengths["max_distance"] = settings.max_distance
    return lengths


def work_per_pixel(buffers) -> dict[str, float | None]:
    """The p95 over the traced pixels of the steps a pixel's ray took (cone samples, or DDA
    cells: the ``samples`` buffer's total), for the record's ``work.*`` columns."""
    import numpy as np

    steps = np.asarray(buffers["samples"])[..., 3]
    traced = (np.asarray(buffers["cascade_index"]) >= 0) & (steps > 0)
    return {"cvcts.cone.steps_p95": float(np.percentile(steps[traced], 95))
            if traced.any() else None}


def applies(scene) -> tuple[bool, str]:
    """Cone tracing handles directional and point lights alike."""
    return True, ""


def theoretical_memory_bytes(config) -> int:
    """resolution^3 x bytes per voxel x cascades, as the thesis counts (section 4)."""
    cv = config.cvcts
    return total_memory_bytes(cv.cascade_count, cv.cascade_resolution, cv.bytes_per_voxel)


def __getattr__(name: str):
    # ``Method`` is the GL class, imported on first use: reading a method's settings, memory or
    # defaults (config, sweeps, the report) loads no GL code
    if name == "Method":
        from .method import CvctsMethod

        return CvctsMethod
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
