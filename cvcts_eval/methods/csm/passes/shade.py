"""The baseline's shading pass: a compute pass over the shared G-buffer that reads the shadow
maps (``shaders/csm_shade_comp.glsl``, filtered by ``[csm] filter``; "pcss" with the light's
``angular_diameter_deg``) and writes the shadow, the
shaded image and the cascade of every pixel."""

from __future__ import annotations

import math

import moderngl
import numpy as np

from ....gl.context import check_error, park
from ....gl.gbuffer import BACKGROUND, GBUFFER_UNITS
from ....gl.program import load_compute, set_uniforms
from ..settings import CSM_FILTERS, MAX_CASCADE_COUNT

__all__ = ["ShadePass"]

_MAP_UNIT0 = len(GBUFFER_UNITS)


class ShadePass:
    """``settings``: the scene's ``[csm]`` section; ``width``, ``height``: the frame's."""

    def __init__(self, ctx, settings, width: int, height: int, compute_maps: bool):
        self.ctx, self.width, self.height = ctx, width, height
        self.program = self.out_shadow = self.out_image = self.out_cascade = None
        c = settings
        defines = {"FILTER": CSM_FILTERS.index(c.filter)}
        if compute_maps:
            defines["COMPUTE_MAPS"] = 1
        try:
            self.program = load_compute(ctx, "csm_shade_comp.glsl", defines)
            size = (width, height)
            self.out_shadow = ctx.texture(size, 1, dtype="f4")
            self.out_image = ctx.texture(size, 4, dtype="f1")
            self.out_cascade = ctx.texture(size, 1, dtype="f4")
            check_error(ctx, "CSM allocation")
        except BaseException:
            self.release()   # a failed compile or allocation must not strand the others
            raise
        set_uniforms(self.program, resolution=c.resolution,
                     depth_bias_texels=c.depth_bias_texels, slope_bias_texels=c.slope_bias_texels,
                     normal_offset_texels=c.normal_offset_texels, blend_band=c.blend_band,
                     pcss_max_texels=c.pcss_max_texels,
                     background=BACKGROUND, **GBUFFER_UNITS,
                     **{f"csm_map{i}": _MAP_UNIT0 + i for i in range(MAX_CASCADE_COUNT)})

    @staticmethod
    def prepare(cascades, light_matrices, camera, light, origin) -> dict:
        """The pass's uniforms for a frame's cascades (CPU work, before the timed passes)."""
        mats = np.zeros((MAX_CASCADE_COUNT, 4, 4), np.float32)
        far = np.zeros(MAX_CASCADE_COUNT, np.float32)
        near = np.zeros(MAX_CASCADE_COUNT, np.float32)
        texel = np.ones(MAX_CASCADE_COUNT, np.float32)
        depth_range = np.ones(MAX_CASCADE_COUNT, np.float32)
        for c, m in zip(cascades, light_matrices):
            mats[c.index] = m.T   # column-major for GL
            far[c.index], near[c.index] = c.split_far, c.split_near
            texel[c.index] = c.texel_size
            depth_range[c.index] = c.depth_max - c.depth_min
        cam = np.asarray(camera.position, np.float64)
        forward = np.asarray(camera.target, np.float64) - cam
        forward /= np.linalg.norm(forward)
        return {"csm_matrix": mats.tobytes(), "csm_split_far": far.tobytes(),
                "csm_split_near": near.tobytes(), "csm_texel": texel.tobytes(),
                "csm_depth_range": depth_range.tobytes(), "csm_count": len(cascades),
                "camera_position": tuple(np.float32(cam - origin).tolist()),
                "camera_forward": tuple(float(v) for v in forward),
                "to_light": tuple(float(v) for v in light.direction),
                "light_tan_half": math.tan(math.radians(light.angular_diameter_deg or 0.0) / 2.0)}

    def run(self, gbuffer, maps, uniforms) -> None:
        s = self.program
        set_uniforms(s, **uniforms)
        gbuffer.use_textures()
        for i in range(MAX_CASCADE_COUNT):
            maps[min(i, len(maps) - 1)].use(_MAP_UNIT0 + i)
        for unit, tex in enumerate((self.out_shadow, self.out_image, self.out_cascade)):
            tex.bind_to_image(unit, read=False, write=True)
        s.run((self.width + 7) // 8, (self.height + 7) // 8, 1)
        self.ctx.memory_barrier(moderngl.TEXTURE_FETCH_BARRIER_BIT
                                | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT
                                | moderngl.TEXTURE_UPDATE_BARRIER_BIT)

    def read(self) -> dict[str, np.ndarray]:
        """``shadow``, ``image`` and ``cascade_index`` of the last frame; row 0 is the top."""
        w, h = self.width, self.height
        shadow = np.frombuffer(self.out_shadow.read(), np.float32).reshape(h, w)[::-1]
        image = np.frombuffer(self.out_image.read(), np.uint8).reshape(h, w, 4)[::-1]
        cascade = np.frombuffer(self.out_cascade.read(), np.float32).reshape(h, w)[::-1]
        covered = shadow >= 0
        return {
            "shadow": np.ascontiguousarray(np.where(covered, shadow, np.nan).astype(np.float32)),
            "image": np.ascontiguousarray(image[..., :3]),
            "cascade_index": np.ascontiguousarray(cascade.round().astype(np.int8)),
        }

    def release(self) -> None:
        park(self.ctx)
        for part in (self.program, self.out_shadow, self.out_image, self.out_cascade):
            if part is not None:
                part.release()
        self.program = self.out_shadow = self.out_image = self.out_cascade = None
