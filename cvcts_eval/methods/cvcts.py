"""``cvcts``: Cascaded Voxel Cone-Traced Shadows (the thesis's method, sections 3.1-3.4).

Settings: the scene file's ``[cvcts]`` section (:class:`cvcts_eval.config.CvctsConfig`). GL work:
:class:`cvcts_eval.gl.pipeline.CvctsMethod` (voxelization, then cone tracing over the shared
G-buffer).
"""

from __future__ import annotations

from ..cascades import total_memory_bytes
from ..config import CvctsConfig, parse_cvcts_settings
from ..gl.pipeline import CvctsMethod as Method

__all__ = ["NAME", "LABEL", "SECTION", "Method", "parse_settings", "applies",
           "theoretical_memory_bytes", "DEFAULTS"]

NAME = "cvcts"
LABEL = "CVCTS"
SECTION = "cvcts"
parse_settings = parse_cvcts_settings
#: The settings a section with no keys resolves to (the thesis's main setting, Table 4.2).
DEFAULTS = CvctsConfig()


def applies(scene) -> tuple[bool, str]:
    """Cone tracing handles directional and point lights alike."""
    return True, ""


def theoretical_memory_bytes(config) -> int:
    """resolution^3 x bytes per voxel x cascades, as the thesis counts (section 4)."""
    cv = config.cvcts
    return total_memory_bytes(cv.cascade_count, cv.cascade_resolution, cv.bytes_per_voxel)
