"""Deferred rendering: the G-buffer pass (thesis 3.2).

Reads: the scene buffers and the camera. Writes: ``position`` (RGBA32F, xyz relative to the render
origin, w = 1 where geometry), ``normal`` (RGBA32F, unit, facing the viewer), ``albedo`` (RGBA8),
at the scene's render size, with a depth buffer (GL_DEPTH_COMPONENT24).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..transforms import look_at, perspective
from .context import check_error, park
from .program import load_program, set_uniforms

__all__ = ["GBufferSettings", "GBufferPass", "GBUFFER_UNITS", "BACKGROUND"]

#: Texture units the screen-space passes read the G-buffer from (``include/gbuffer_inputs.glsl``).
GBUFFER_UNITS = {"gbuffer_position": 0, "gbuffer_normal": 1, "gbuffer_albedo": 2}
#: Colour of pixels without geometry, in every method's shaded image.
BACKGROUND = (0.55, 0.68, 0.85)


@dataclass(frozen=True)
class GBufferSettings:
    width: int
    height: int
    #: Rebuild positions from the pixel ray and the triangle's plane (off: the interpolated
    #: attribute, kept only so tests can show the difference).
    reconstruct_positions: bool = True


class GBufferPass:
    reads = ("scene buffers", "camera")
    writes = ("position", "normal", "albedo")

    def __init__(self, ctx, buffers, settings: GBufferSettings):
        import moderngl

        self.ctx, self.buffers, self.settings = ctx, buffers, settings
        size = (settings.width, settings.height)
        self.program = load_program(ctx, "gbuffer.glsl",
                                    {"RECONSTRUCT": int(settings.reconstruct_positions)})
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

    def use_textures(self) -> None:
        """Bind position, normal and albedo to :data:`GBUFFER_UNITS` for a screen-space pass."""
        for name, unit in GBUFFER_UNITS.items():
            self.textures[name.removeprefix("gbuffer_")].use(unit)

    @staticmethod
    def view_projection(camera, origin, width, height) -> np.ndarray:
        """(4, 4) float64 camera matrix relative to ``origin`` (subtracted in float64)."""
        origin = np.asarray(origin, dtype=np.float64)
        view = look_at(np.asarray(camera.position) - origin, np.asarray(camera.target) - origin,
                       camera.up)
        return perspective(camera.fov_y_deg, width / height, camera.near, camera.far) @ view

    def prepare(self, camera, origin) -> dict:
        """The camera's uniforms relative to ``origin`` (float64, then float32), before the timed
        pass: the view-projection matrix and the pixel-ray frame the positions are rebuilt from."""
        import math

        w, h = self.settings.width, self.settings.height
        origin = np.asarray(origin, dtype=np.float64)
        vp = self.view_projection(camera, origin, w, h)
        rotation = look_at(camera.position, camera.target, camera.up)[:3, :3]
        basis = np.stack([rotation[0], rotation[1], -rotation[2]], axis=1)  # right, up, forward
        t = math.tan(math.radians(camera.fov_y_deg) / 2.0)
        return {"view_projection": np.ascontiguousarray(vp.T, np.float32).tobytes(),
                "camera_basis": np.ascontiguousarray(basis.T, np.float32).tobytes(),
                "camera_position": tuple(np.float32(np.asarray(camera.position) - origin).tolist()),
                "tan_half_fov": (t * w / h, t), "viewport": (float(w), float(h))}

    def run(self, plan: dict) -> None:
        """Rasterize the scene into the G-buffer; ``plan`` from :meth:`prepare`."""
        import moderngl

        ctx = self.ctx
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        set_uniforms(self.program, **plan)   # the ray frame is absent when interpolating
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
        park(self.ctx)   # never leave a framebuffer bound that is about to be deleted
        for obj in (self.vao, self.fbo, self.position, self.normal, self.albedo, self.depth,
                    self.program):
            obj.release()
