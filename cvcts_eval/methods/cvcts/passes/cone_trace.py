"""Cone-traced shadows and shading (thesis 3.3, 3.4). Shaders: ``shaders/cone_trace_comp.glsl``,
``shaders/cone_trace_frag.glsl`` and their shared ``shaders/include/cone_trace.glsl``.

Reads: the G-buffer textures, the cascade textures and the frame's cascades, the light. Writes:
``shadow`` (R32F: 0 lit .. 1 shadowed, -1 where no geometry), ``image`` (RGBA8, shaded),
``samples`` (RGBA32F: samples taken in cascades 1-3 and in all), ``ray`` (RG32F: distance
travelled, cascade of the first sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import moderngl
import numpy as np

from ....gl.context import check_error, park
from ....gl.gbuffer import BACKGROUND, GBUFFER_UNITS
from ....gl.program import load_compute, load_program, set_uniforms
from ..cascades import RECEIVER_SLACK_VOXELS
from ..settings import cone_aperture_of
from ..voxel_format import MAX_CASCADE_COUNT
from .brick_table import BRICK_BINDING

__all__ = ["ConeTraceSettings", "ConeTracePass"]

_CASCADE_UNIT0 = len(GBUFFER_UNITS)


@dataclass(frozen=True)
class ConeTraceSettings:
    """What the pass reads of the scene's ``[cvcts]`` section (see
    :class:`~cvcts_eval.methods.cvcts.settings.CvctsConfig` for each) and the frame's size: built by
    :meth:`from_config` (no defaults here: the section's dataclass has them)."""

    width: int
    height: int
    #: Degrees, or "light" (the light's size: set each frame by :meth:`ConeTracePass.prepare`).
    cone_aperture_deg: float | str
    #: ``resolved_max_distance()``: world units.
    max_distance: float
    step_factor: float
    start_bias_voxels: float
    start_slope_voxels: float
    occlusion_gain: float
    #: ``cone_trace_shader``: "compute" or "fragment".
    shader: str
    #: No cone from pixels facing away from the light (see ``shadow_at`` in the shader).
    skip_unlit: bool
    #: The march starts where the ray is this many voxels above the tangent plane ...
    light_bias_voxels: float
    #: ... or this many voxels along the ray, whichever is less.
    light_bias_max_voxels: float
    #: Samples closer than this many voxels (along the ray) read their voxel unfiltered.
    nearest_voxels: float
    #: "position" (the finest cascade containing the sample) or "footprint" (and none whose
    #: voxel the step strides over).
    cone_lod: str
    #: ``cascade_resolution``: voxels a cascade side, and their format ("r8": hardware
    #: trilinear; "r1": bits; "bricks": sparse bits).
    resolution: int
    voxel_format: str
    #: "cone" (the cone's march) or "dda" (hard shadows by exact traversal of the voxels).
    tracer: str
    #: The blend band at each cascade's boundary, a fraction of its side (0: none).
    cascade_blend: float
    #: The sparse bricks' read caches and super-brick skip (``include/cone_trace.glsl``).
    read_caches: bool = True
    #: Samples lower than this many voxels above the tangent plane read their voxel unfiltered.
    nearest_height_voxels: float = 0.0
    #: "gain" (Villegas's) or "opacity" (step-corrected opacity).
    accumulation: str = "gain"
    #: ``surface = "planes"``: the DDA reads the bricks' surface bounds ...
    surface: bool = False
    #: ... and (``surface_start``) offsets a ray by its receiver brick's slab where thicker.
    surface_start: bool = False

    @classmethod
    def from_config(cls, cv, width: int, height: int) -> ConeTraceSettings:
        """From ``cv``, the scene's :class:`~cvcts_eval.methods.cvcts.settings.CvctsConfig`, for a frame of
        ``width`` x ``height``."""
        return cls(width=width, height=height, cone_aperture_deg=cv.cone_aperture_deg,
                   max_distance=cv.resolved_max_distance(), step_factor=cv.step_factor,
                   start_bias_voxels=cv.start_bias_voxels,
                   start_slope_voxels=cv.start_slope_voxels, occlusion_gain=cv.occlusion_gain,
                   shader=cv.cone_trace_shader, skip_unlit=cv.skip_unlit,
                   light_bias_voxels=cv.light_bias_voxels,
                   light_bias_max_voxels=cv.light_bias_max_voxels,
                   nearest_voxels=cv.nearest_voxels, cone_lod=cv.cone_lod,
                   resolution=cv.cascade_resolution, voxel_format=cv.voxel_format,
                   tracer=cv.tracer, cascade_blend=cv.cascade_blend,
                   read_caches=cv.read_caches, nearest_height_voxels=cv.nearest_height_voxels,
                   accumulation=cv.accumulation, surface=cv.surface == "planes",
                   surface_start=cv.surface == "planes" and cv.surface_start)


class ConeTracePass:
    """Traces a shadow cone (or a DDA ray) from every pixel of the G-buffer through the
    cascades, and shades it."""

    def __init__(self, ctx, settings: ConeTraceSettings):
        self.ctx, self.settings = ctx, settings
        size = (settings.width, settings.height)
        self.shadow = ctx.texture(size, 1, dtype="f4")
        self.image = ctx.texture(size, 4, dtype="f1")
        self.samples = ctx.texture(size, 4, dtype="f4")
        self.ray = ctx.texture(size, 2, dtype="f4")
        self.outputs = {"shadow": self.shadow, "image": self.image, "samples": self.samples,
                        "ray": self.ray}
        for tex in self.outputs.values():
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        defines = {"r1": {"VOXEL_R1": 1}, "bricks": {"VOXEL_BRICKS": 1}}.get(
            settings.voxel_format, {})
        if settings.tracer == "dda":
            defines = {**defines, "TRACER_DDA": 1}
        if settings.surface and settings.voxel_format == "bricks":
            defines = {**defines, "BRICK_SURFACE": 1}
            if settings.surface_start:
                defines = {**defines, "SURFACE_START": 1}
        if not settings.read_caches:
            defines = {**defines, "NO_READ_CACHES": 1}
        if settings.shader == "compute":
            self.program = load_compute(ctx, "cone_trace_comp.glsl", defines)
            self.fbo = None
            self.vao = None
        else:
            self.program = load_program(ctx, "cone_trace_frag.glsl", defines)
            self.fbo = ctx.framebuffer(list(self.outputs.values()))
            self.vao = ctx.vertex_array(self.program, [])
        check_error(ctx, "cone-tracing allocation")
        set_uniforms(self.program,
                     max_distance=settings.max_distance, step_factor=settings.step_factor,
                     start_bias=settings.start_bias_voxels,
                     start_slope=settings.start_slope_voxels,
                     light_bias=settings.light_bias_voxels,
                     light_bias_max=settings.light_bias_max_voxels,
                     nearest_voxels=settings.nearest_voxels,
                     nearest_height=settings.nearest_height_voxels,
                     accumulate_opacity=int(settings.accumulation == "opacity"),
                     cone_lod=int(settings.cone_lod == "footprint"),
                     cascade_resolution=settings.resolution,
                     receiver_slack=RECEIVER_SLACK_VOXELS,
                     occlusion_gain=settings.occlusion_gain, background=BACKGROUND,
                     skip_unlit=int(settings.skip_unlit), cascade_blend=settings.cascade_blend,
                     brick_side=0, **GBUFFER_UNITS,
                     **{f"cascade{i}": _CASCADE_UNIT0 + i for i in range(MAX_CASCADE_COUNT)})

    def prepare(self, cascades, origin, light) -> dict:
        """CPU work of a frame, done before the timed pass: the cascades' boxes relative to the
        render origin (float64, then float32) and the light, as uniform values."""
        origin = np.asarray(origin, dtype=np.float64)
        mins = np.zeros((MAX_CASCADE_COUNT, 3), np.float32)
        sizes = np.ones(MAX_CASCADE_COUNT, np.float32)
        voxels = np.ones(MAX_CASCADE_COUNT, np.float32)
        for c in cascades:
            mins[c.index] = c.box_min - origin
            sizes[c.index], voxels[c.index] = c.size, c.voxel_size
        if light.type == "point":
            vector = tuple(np.float32(np.asarray(light.position) - origin).tolist())
        else:
            vector = tuple(float(c) for c in light.direction)
        # the cone: a fixed aperture, the directional light's, or (a point light's) its sphere
        # seen from each pixel, which the shader works out from the radius
        aperture = cone_aperture_of(self.settings, light)
        radius = float(light.radius or 0.0) if aperture is None else 0.0
        tan_half = 0.0 if aperture is None else math.tan(math.radians(aperture) / 2.0)
        return {"cascade_count": len(cascades), "cascade_min": mins.tobytes(),
                "cascade_size": sizes.tobytes(), "cascade_voxel": voxels.tobytes(),
                "light_is_point": int(light.type == "point"), "light_vector": vector,
                "cone_tan_half": tan_half, "light_radius": radius}

    def run(self, gbuffer, cascade_textures, plan, bricks=None, table=None) -> None:
        """Trace and shade every pixel (GL calls only: see :meth:`prepare`). ``bricks``: the
        voxelizer's coarse occupancy level, ``(buffer, bricks a side)``, or None
        (every sample fetches its cascade). ``table``: the voxelizer's
        :class:`~.brick_table.BrickTable` (``voxel_format = "bricks"``: no textures)."""
        ctx, p = self.ctx, self.program
        count = plan["cascade_count"]
        set_uniforms(p, **plan)
        gbuffer.use_textures()
        if table is not None:
            table.bind()
            set_uniforms(p, **table.uniforms())
        for i in range(MAX_CASCADE_COUNT if cascade_textures else 0):
            # units past the last cascade repeat it: never sampled
            cascade_textures[min(i, count - 1)].use(_CASCADE_UNIT0 + i)
        if bricks is None:
            set_uniforms(p, brick_side=0)
        else:
            bricks[0].bind_to_storage_buffer(BRICK_BINDING)
            set_uniforms(p, brick_side=bricks[1])
        if self.fbo is None:
            for unit, tex in enumerate(self.outputs.values()):
                tex.bind_to_image(unit, read=False, write=True)
            w, h = self.settings.width, self.settings.height
            p.run((w + 7) // 8, (h + 7) // 8, 1)
            ctx.memory_barrier(moderngl.TEXTURE_FETCH_BARRIER_BIT
                               | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT
                               | moderngl.TEXTURE_UPDATE_BARRIER_BIT)
        else:
            self.fbo.use()
            ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
            self.vao.render(moderngl.TRIANGLES, vertices=3)

    def read(self) -> dict[str, np.ndarray]:
        """Read back once; row 0 is the top of the image."""
        w, h = self.settings.width, self.settings.height
        shadow = np.frombuffer(self.shadow.read(), np.float32).reshape(h, w)[::-1]
        image = np.frombuffer(self.image.read(), np.uint8).reshape(h, w, 4)[::-1]
        samples = np.frombuffer(self.samples.read(), np.float32).reshape(h, w, 4)[::-1]
        ray = np.frombuffer(self.ray.read(), np.float32).reshape(h, w, 2)[::-1]
        covered = shadow >= 0
        return {
            "shadow": np.ascontiguousarray(np.where(covered, shadow, np.nan).astype(np.float32)),
            "image": np.ascontiguousarray(image[..., :3]),
            "samples": np.ascontiguousarray(samples),
            "ray_distance": np.ascontiguousarray(np.where(covered, ray[..., 0], np.nan)),
            "cascade_index": np.ascontiguousarray(np.where(covered, ray[..., 1], -1)
                                                  .round().astype(np.int8)),
        }

    def release(self):
        park(self.ctx)   # never leave a framebuffer bound that is about to be deleted
        for obj in (self.program, self.fbo, self.vao, *self.outputs.values()):
            if obj is not None:
                obj.release()

