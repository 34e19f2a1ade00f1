"""Plain-data summaries of a scene (for ``scene check`` and run records). No GL.

The cascades and memory are those of the method under test (:data:`cvcts_eval.methods.SUBJECT`,
whose settings have the cascades); its section comes out under its own name, as the scene file
has it.
"""

from __future__ import annotations

from .config import as_dict
from .methods import SUBJECT, method_section
from .methods.cvcts.cascades import build_cascades, total_memory_bytes
from .scene import Scene

__all__ = ["scene_summary", "scene_cascades"]


def scene_cascades(scene: Scene):
    """The cascades of the scene's (static) camera."""
    c = scene.config.methods[method_section(SUBJECT)]
    return build_cascades(scene.config.camera.position, c.cascade_size, c.cascade_count,
                          c.cascade_resolution, bytes_per_voxel=c.bytes_per_voxel)


def scene_summary(scene: Scene) -> dict:
    cfg = scene.config
    section = method_section(SUBJECT)
    settings = cfg.methods[section]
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
        section: as_dict(settings),
        "cascades": [c.summary() for c in cascades],
        # slots of each cascade's brick table (voxel_format "bricks", "auto" resolved), or None
        "brick_capacity": settings.resolved_brick_capacity,
        "memory_bytes_total": total_memory_bytes(len(cascades), settings.cascade_resolution,
                                                 settings.bytes_per_voxel),
    }
