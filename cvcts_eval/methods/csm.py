"""``csm``: the cascaded-shadow-map baseline (directional lights only).

Settings: the scene file's ``[csm]`` section (:class:`cvcts_eval.config.CsmConfig`). GL work:
:class:`cvcts_eval.gl.csm.CsmMethod` (a depth pass per cascade, then shading over the shared
G-buffer); cascade fitting is :mod:`cvcts_eval.csm_math`.
"""

from __future__ import annotations

from ..config import CsmConfig, parse_csm_settings
from ..gl.csm import CsmMethod as Method, csm_applies

__all__ = ["NAME", "LABEL", "SECTION", "Method", "parse_settings", "applies",
           "theoretical_memory_bytes", "DEFAULTS"]

NAME = "csm"
LABEL = "CSM"
SECTION = "csm"
parse_settings = parse_csm_settings
DEFAULTS = CsmConfig()
applies = csm_applies


def theoretical_memory_bytes(config) -> int:
    """4 bytes per depth texel (GL_DEPTH_COMPONENT24 padded), resolution^2 per cascade."""
    c = config.csm
    return 4 * c.resolution ** 2 * c.cascade_count
