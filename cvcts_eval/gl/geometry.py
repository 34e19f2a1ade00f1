"""Scene geometry on the GPU: float32 vertex data relative to the render origin.

The origin is subtracted in float64 on the CPU (precision is designed: float32 world coordinates
far from the origin change the voxelization), and every array is validated before GL sees it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ArrayValidationError
from .context import check_error

__all__ = ["SceneBuffers", "validated_float32"]


def validated_float32(name: str, array, shape_tail: tuple[int, ...]) -> np.ndarray:
    """``array`` as a C-contiguous float32 array of shape (n, *shape_tail), all finite."""
    a = np.asarray(array)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        raise ArrayValidationError("<gl>", name, f"expected shape (n, {', '.join(map(str, shape_tail))}), "
                                                 f"got {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(a).all():
        raise ArrayValidationError("<gl>", name, f"{int((~np.isfinite(a)).sum())} non-finite values "
                                                 "(after conversion to float32)")
    return a


@dataclass
class ObjectRange:
    label: str
    first: int        # first index in the index buffer
    count: int        # number of indices
    bounds: np.ndarray  # (2, 3) float64 world-space box


class SceneBuffers:
    """Vertex and index buffers of a whole scene, positions relative to ``origin``.

    Attributes
    ----------
    origin : (3,) float64
        The render origin; every GPU-side position is relative to it.
    vbo : moderngl.Buffer
        Interleaved position (3f), normal (3f), colour (3f).
    ibo : moderngl.Buffer
        uint32 triangle indices.
    objects : list of ObjectRange
        Per-object index ranges, for per-object draws and culling.
    version : int
        Bumped whenever the geometry counts as changed (every frame under ``[timing] motion =
        "dynamic"``, see :class:`cvcts_eval.gl.frame.FrameRenderer`): what a method drew from an
        older version may not be reused.
    """

    def __init__(self, ctx, scene, origin=None):
        self.ctx = ctx
        self.origin = np.asarray(scene.render_origin if origin is None else origin, dtype=np.float64)
        positions = validated_float32("vertices", scene.vertices - self.origin, (3,))
        normals = validated_float32("normals", np.concatenate([o.normals for o in scene.objects]), (3,))
        colors = validated_float32("colors", np.concatenate(
            [np.broadcast_to(o.color, o.vertices.shape) for o in scene.objects]), (3,))
        faces = np.ascontiguousarray(scene.faces, dtype=np.uint32)
        if faces.size and int(faces.max()) >= len(positions):
            raise ArrayValidationError("<gl>", "faces", "index out of range")
        self.vertex_count = len(positions)
        self.vbo = ctx.buffer(np.hstack([positions, normals, colors]).astype(np.float32).tobytes())
        self.ibo = ctx.buffer(faces.tobytes())
        check_error(ctx, "scene buffers")
        self.version = 0
        #: float64 (triangles,): each triangle's largest axis extent, world units (the compute
        #: voxelizer sizes its queue with it)
        corners = scene.vertices[scene.faces] if len(scene.faces) else np.zeros((0, 3, 3))
        self.triangle_extent = np.ptp(corners, axis=1).max(axis=1) if len(corners) else np.zeros(0)
        self.objects = []
        first = 0
        for obj in scene.objects:
            count = obj.faces.size
            self.objects.append(ObjectRange(obj.label, first, count,
                                            np.stack([obj.vertices.min(0), obj.vertices.max(0)])))
            first += count

    def vertex_array(self, program):
        """A VAO binding what ``program`` reads (attributes it lacks are skipped)."""
        members = set(program)
        fmt, names = [], []
        for name in ("in_position", "in_normal", "in_color"):
            fmt.append("3f" if name in members else "12x")
            if name in members:
                names.append(name)
        vao = self.ctx.vertex_array(program, [(self.vbo, " ".join(fmt), *names)], self.ibo,
                                    index_element_size=4)
        check_error(self.ctx, "vertex array")
        return vao

    def release(self):
        self.vbo.release()
        self.ibo.release()
