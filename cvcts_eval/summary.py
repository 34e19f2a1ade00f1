"""Plain-data summaries of a scene (for ``scene check`` and run records). No GL."""

from __future__ import annotations

from .cascades import build_cascades, total_memory_bytes
from .config import as_dict
from .scene import Scene

__all__ = ["scene_summary", "scene_cascades"]


def scene_cascades(scene: Scene):
    """The cascades of the scene's (static) camera."""
    c = scene.config.cvcts
    return build_cascades(scene.config.camera.position, c.cascade_size, c.cascade_count,
                          c.cascade_resolution, bytes_per_voxel=c.bytes_per_voxel)


def scene_summary(scene: Scene) -> dict:
    cfg = scene.config
    cascades = scene_cascades(scene)
    return {
        "name": cfg.name,
        "file": str(cfg.source),
        "overrides": list(cfg.overrides),
        "triangles": scene.triangle_count,
        "vertices": scene.vertex_count,
        "bounds": scene.bounds.tolist(),
        "objects": [{"label": o.label, "triangles": int(len(o.faces)),
                     "vertices": int(len(o.vertices))} for o in scene.objects],
        "camera": as_dict(cfg.camera),
        "light": as_dict(cfg.light),
        "render": as_dict(cfg.render),
        "cvcts": as_dict(cfg.cvcts),
        "cascades": [c.summary() for c in cascades],
        # slots of each cascade's brick table (voxel_format "bricks", "auto" resolved), or None
        "brick_capacity": cfg.cvcts.resolved_brick_capacity,
        "memory_bytes_total": total_memory_bytes(len(cascades), cfg.cvcts.cascade_resolution,
                                                 cfg.cvcts.bytes_per_voxel),
    }
