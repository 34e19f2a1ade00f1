"""``csm``: the cascaded-shadow-map baseline (directional lights only).

Settings: the scene file's ``[csm]`` section (:class:`.settings.CsmConfig`). GL work:
:class:`.method.CsmMethod` (a depth pass per cascade, then shading over the shared G-buffer:
:mod:`.passes`); cascade fitting is :mod:`.csm_math`.
"""

from __future__ import annotations

from .csm_math import fit_cascades  # for the stress suite's seams case
from .settings import (ADDED_SETTINGS, CI_SETTINGS, DEFAULTS, SECTION, applies, check_scene,
                       parse_settings)

__all__ = ["NAME", "LABEL", "SECTION", "ADDED_SETTINGS", "parse_settings", "check_scene", "CI_SETTINGS", "applies",
           "PRESETS", "theoretical_memory_bytes", "DEFAULTS", "DEFAULT_POINT", "SCALING",
           "WORK_COUNTERS"]

NAME = "csm"
LABEL = "CSM"
#: What makes a point the default one in the report's findings.
DEFAULT_POINT = {k: getattr(DEFAULTS, k) for k in ("resolution", "cascade_count", "filter")}
#: Its passes' work counters (``[render] count_work``: :mod:`cvcts_eval.gl.work`), per map where
#: ``[8]``: the depth pass's triangles read and fragments rasterized (raster) or texels covered
#: (compute), the texels its clears write; the shading pass's pixels with a cascade and the map
#: texels its filter read.
WORK_COUNTERS = ("csm.depth.triangles[8]", "csm.depth.texels[8]", "csm.depth.cleared",
                 "csm.shade.pixels", "csm.shade.taps")
#: The means of its counts in the record (``work.<name>``): (numerators summed, denominator).
WORK_RATIOS = {"csm.shade.taps_per_pixel": (("csm.shade.taps",), "csm.shade.pixels")}
#: A depth pass writes resolution^2 texels a cascade.
SCALING = ("resolution", 2, "resolution² (texels per shadow map)")
#: ``[render] preset`` -> the defaults it gives this section: "thesis" skips no work.
PRESETS = {"optimized": {}, "thesis": {"cull_objects": False, "reuse": False,
                                       "depth_pass": "raster"}}

# -- what the numerical stress suite (cvcts_eval.stress) varies in this method ------------------
#: Its settings at the suite's small size (llvmpipe's: a frame in about a second).
STRESS_SMALL = {"resolution": 1024}
#: Its blend across cascade splits, the values the seams case measures, and the unit of the
#: distance to a split (texels of the finer shadow map).
SEAM_BLEND = ("blend_band", (0.0, 0.1), "texels")
#: The setting of stable cascades (the camera path turns it off).
STABLE_KEY = "stable"


def length_settings(settings) -> dict[str, float]:
    """Its settings in world units (the stress suite's scale case multiplies them)."""
    return {"max_distance": settings.resolved_max_distance()}


def theoretical_memory_bytes(config) -> int:
    """4 bytes per depth texel (GL_DEPTH_COMPONENT24 padded), resolution^2 per cascade."""
    c = config.csm
    return 4 * c.resolution ** 2 * c.cascade_count


def __getattr__(name: str):
    # ``Method`` is the GL class, imported on first use: reading a method's settings, memory or
    # defaults (config, sweeps, the report) loads no GL code
    if name == "Method":
        from .method import CsmMethod

        return CsmMethod
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
