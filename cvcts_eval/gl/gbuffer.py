"""Deferred rendering: the G-buffer pass (thesis 3.2).

Reads: the scene buffers and the camera. Writes: ``position`` (RGBA32F, xyz relative to the render
origin, w = 1 where geometry), ``normal`` (RGBA32F, unit, facing the viewer), ``albedo`` (RGBA8),
at the scene's render size, with a depth buffer (GL_DEPTH_COMPONENT24).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..transforms import look_at, perspective
from .context import check_error
from .program import load_program

__all__ = ["GBufferSettings", "GBufferPass"]


@dataclass(frozen=True)
class GBufferSettings:
    width: int
    height: int


class GBufferPass:
    reads = ("scene buffers", "camera")
    writes = ("position", "normal", "albedo")

    def __init__(self, ctx, buffers, settings: GBufferSettings):
        import moderngl

        self.ctx, self.buffers, self.settings = ctx, buffers, settings
        size = (settings.width, settings.height)
        self.program = load_program(ctx, "gbuffer.glsl")
        self.vao = buffers.vertex_array(self.program)
        self.position = ctx.texture(size, 4, dtype="f4")
        self.normal = ctx.texture(size, 4, dtype="f4")
        self.albedo = ctx.texture(size, 4, dtype="f1")
        for tex in (self.position, self.normal, self.albedo):
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.depth = ctx.depth_texture(size)
        self.fbo = ctx.framebuffer([self.position, self.normal, self.albedo], self.depth)
        check_error(ctx, "G-buffer allocation")
        self.textures = {"position": self.position, "normal": self.normal, "albedo": self.albedo}

    @staticmethod
    def view_projection(camera, origin, width, height) -> np.ndarray:
        """(4, 4) float64 camera matrix relative to ``origin`` (subtracted in float64)."""
        origin = np.asarray(origin, dtype=np.float64)
        view = look_at(np.asarray(camera.position) - origin, np.asarray(camera.target) - origin,
                       camera.up)
        return perspective(camera.fov_y_deg, width / height, camera.near, camera.far) @ view

    @staticmethod
    def prepare(view_projection: np.ndarray) -> bytes:
        """The camera matrix as the uniform's bytes (column-major float32), before the timed pass."""
        return np.ascontiguousarray(view_projection.T, dtype=np.float32).tobytes()

    def run(self, view_projection: bytes) -> None:
        """Rasterize the scene into the G-buffer; ``view_projection`` from :meth:`prepare`."""
        import moderngl

        ctx = self.ctx
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        self.program["view_projection"].write(view_projection)
        self.vao.render(moderngl.TRIANGLES)
        ctx.disable(moderngl.DEPTH_TEST)

    def read(self, origin) -> dict[str, np.ndarray]:
        """Read back once: world positions (float32, NaN where no geometry), normals, albedo.

        Row 0 is the top of the image. World positions are formed in float64 (origin added back)
        and then rounded to float32, as the output contract asks.
        """
        w, h = self.settings.width, self.settings.height
        pos = np.frombuffer(self.position.read(), np.float32).reshape(h, w, 4)[::-1]
        nrm = np.frombuffer(self.normal.read(), np.float32).reshape(h, w, 4)[::-1]
        alb = np.frombuffer(self.albedo.read(), np.uint8).reshape(h, w, 4)[::-1]
        covered = pos[..., 3] > 0
        local = np.where(covered[..., None], pos[..., :3], np.nan).astype(np.float32)
        world = (local.astype(np.float64) + np.asarray(origin, np.float64)).astype(np.float32)
        normal = np.where(covered[..., None], nrm[..., :3], np.nan).astype(np.float32)
        return {"position": np.ascontiguousarray(world),
                "position_local": np.ascontiguousarray(local),
                "normal": np.ascontiguousarray(normal),
                "albedo": np.ascontiguousarray(alb[..., :3]),
                "covered": covered}

    def release(self):
        for obj in (self.vao, self.fbo, self.position, self.normal, self.albedo, self.depth,
                    self.program):
            obj.release()
