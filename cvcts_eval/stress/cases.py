"""The stress cases, by name, in the order of the suite and its page: one module each."""

from __future__ import annotations

from . import camera_path, elevation, far_origin, scale, seams, thin_wall

__all__ = ["CASES"]

CASES = {c.name: c for c in (scale.CASE, far_origin.CASE, elevation.CASE, thin_wall.CASE,
                             seams.CASE, camera_path.CASE)}
