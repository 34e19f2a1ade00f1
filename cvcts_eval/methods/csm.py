"""``csm``: the cascaded-shadow-map baseline (directional lights only).

Settings: the scene file's ``[csm]`` section (:class:`cvcts_eval.config.CsmConfig`). GL work:
:class:`cvcts_eval.gl.csm.CsmMethod` (a depth pass per cascade, then shading over the shared
G-buffer); cascade fitting is :mod:`cvcts_eval.csm_math`.
"""

from __future__ import annotations

from ..config import CsmConfig, parse_csm_settings

__all__ = ["NAME", "LABEL", "SECTION", "parse_settings", "applies", "PRESETS",
           "theoretical_memory_bytes", "DEFAULTS", "DEFAULT_POINT", "SCALING"]

NAME = "csm"
LABEL = "CSM"
SECTION = "csm"
parse_settings = parse_csm_settings
DEFAULTS = CsmConfig()
#: What makes a point the default one in the report's findings.
DEFAULT_POINT = {k: getattr(DEFAULTS, k) for k in ("resolution", "cascade_count", "filter")}
#: A depth pass writes resolution^2 texels a cascade.
SCALING = ("resolution", 2, "resolution² (texels per shadow map)")
#: ``[render] preset`` -> the defaults it gives this section: "thesis" skips no work.
PRESETS = {"optimized": {}, "thesis": {"cull_objects": False, "reuse": False,
                                       "depth_pass": "raster"}}


def applies(scene) -> tuple[bool, str]:
    """Shadow maps cover directional lights only."""
    if scene.config.light.type != "directional":
        return False, ("cascaded shadow maps cover directional lights only; this scene has a "
                       f"{scene.config.light.type} light")
    return True, ""


def theoretical_memory_bytes(config) -> int:
    """4 bytes per depth texel (GL_DEPTH_COMPONENT24 padded), resolution^2 per cascade."""
    c = config.csm
    return 4 * c.resolution ** 2 * c.cascade_count


def __getattr__(name: str):
    # ``Method`` is the GL class, imported on first use: reading a method's settings, memory or
    # defaults (config, sweeps, the report) loads no GL code
    if name == "Method":
        from ..gl.csm import CsmMethod

        return CsmMethod
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
