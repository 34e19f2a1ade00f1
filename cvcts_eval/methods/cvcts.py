"""``cvcts``: Cascaded Voxel Cone-Traced Shadows (the thesis's method, sections 3.1-3.4).

Settings: the scene file's ``[cvcts]`` section (:class:`cvcts_eval.config.CvctsConfig`). GL work:
:class:`cvcts_eval.gl.pipeline.CvctsMethod` (voxelization, then cone tracing over the shared
G-buffer).
"""

from __future__ import annotations

from ..cascades import total_memory_bytes
from ..config import CvctsConfig, parse_cvcts_settings

__all__ = ["NAME", "LABEL", "SECTION", "parse_settings", "applies", "PRESETS",
           "theoretical_memory_bytes", "DEFAULTS", "DEFAULT_POINT", "SCALING"]

NAME = "cvcts"
LABEL = "CVCTS"
SECTION = "cvcts"
parse_settings = parse_cvcts_settings
#: The settings a section with no keys resolves to (see CvctsConfig).
DEFAULTS = CvctsConfig()
#: What makes a point the default one in the report's findings.
DEFAULT_POINT = {k: getattr(DEFAULTS, k) for k in ("cascade_count", "cascade_size",
                                                   "cascade_resolution", "voxel_format",
                                                   "cone_aperture_deg", "tracer",
                                                   "voxelization")}
#: Voxelization writes resolution^3 texels a cascade: its time is fitted against that.
SCALING = ("cascade_resolution", 3, "cascade_resolution³ (voxels per cascade)")
#: ``[render] preset`` -> the defaults it gives this section ("optimized" = the dataclass's).
#: "thesis": the thesis's algorithm (R8 voxels with hardware trilinear filtering, MSAA
#: voxelization, a 3 degree cone, Villegas's gain 1, the ray origin 2 voxels along the normal, no
#: light offset, every sample filtered and read from the finest cascade containing it) at its
#: main setting (3 x 512^3, Table 4.2) on its passes on the raster pipeline
#: (cone tracing in the light pass's fragment shader), no work skipped, and the compute clear
#: (see config.PRESETS).
THESIS_ALGORITHM = {"voxel_format": "r8", "voxelization": "msaa", "cone_aperture_deg": 3.0,
                    "occlusion_gain": 1.0,
                    "start_bias_voxels": 2.0, "light_bias_voxels": 0.0, "nearest_voxels": 0.0,
                    "cone_lod": "position"}
PRESETS = {
    "optimized": {},
    "thesis": {**THESIS_ALGORITHM, "cascade_resolution": 512,
               "cone_trace_shader": "fragment", "clear": "compute",
               "cull_objects": False, "skip_unlit": False, "reuse": False, "empty_skip": False},
}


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
        from ..gl.pipeline import CvctsMethod

        return CvctsMethod
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
