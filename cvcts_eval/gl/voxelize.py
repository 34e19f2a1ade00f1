"""Voxelization of every cascade (thesis 3.1, 3.4). Shaders: ``shaders/voxelize.glsl``.

Reads: the scene buffers and the frame's cascades (from :mod:`cvcts_eval.cascades`). Writes: one
3D occupancy texture per cascade (GL_R8: 0 empty, 1 occupied), cleared every frame by a compute
pass of image stores (or glClearTexImage, as the thesis did: ``[cvcts] clear``), then filled
with image stores. The orthographic projection of
the cascade box and the choice of the dominant axis happen in the geometry shader; the cascade's
box minimum relative to the render origin is computed in float64 on the CPU.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import VOXELIZATION_VARIANTS
from .context import check_error, park
from .program import load_compute, load_program
from .raw import GL_CONSERVATIVE_RASTERIZATION_NV, clear_texture, set_capability

__all__ = ["VoxelizeSettings", "VoxelizePass"]

_GL_R8 = 0x8229


@dataclass(frozen=True)
class VoxelizeSettings:
    resolution: int
    cascade_count: int
    variant: str = "msaa"
    msaa_samples: int = 4
    voxel_format: str = "r8"
    #: Draw only the objects whose bounds touch the cascade box (thesis future work: "skip
    #: models outside a cascade"); the geometry shader also drops triangles outside it.
    cull_objects: bool = True
    #: "compute" (image stores) or "glclear" (glClearTexImage, the thesis's).
    clear: str = "compute"
    #: Keep a cascade from the last frame when its plan (box, scale, draws) and the geometry's
    #: version are unchanged.
    reuse: bool = True


class VoxelizePass:
    reads = ("scene buffers", "cascades")
    writes = ("cascade textures",)

    def __init__(self, ctx, buffers, settings: VoxelizeSettings):
        import moderngl

        if settings.variant not in VOXELIZATION_VARIANTS:
            raise ValueError(f"unknown voxelization variant {settings.variant!r}")
        self.ctx, self.buffers, self.settings = ctx, buffers, settings
        r = settings.resolution
        variant_id = VOXELIZATION_VARIANTS.index(settings.variant)
        self.program = load_program(ctx, "voxelize.glsl", {"VARIANT": variant_id})
        self.vao = buffers.vertex_array(self.program)
        self.textures = []
        for _ in range(settings.cascade_count):
            tex = ctx.texture3d((r, r, r), 1, dtype="f1")
            check_error(ctx, f"3D texture {r}^3 R8")
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)  # hardware trilinear for cone tracing
            tex.repeat_x = tex.repeat_y = tex.repeat_z = False
            self.textures.append(tex)
        samples = settings.msaa_samples if settings.variant == "msaa" else 0
        self.fbo = ctx.empty_framebuffer((r, r), samples=samples)
        check_error(ctx, "voxelization framebuffer")
        self.program["resolution"].value = r
        self.program["voxels"].value = 0
        self.clear_program = load_compute(ctx, "clear_voxels_comp.glsl")
        self.culled = [0] * settings.cascade_count
        #: per cascade, what it holds: (plan entry, geometry version), None when unknown
        self._holds = [None] * settings.cascade_count
        #: cascades voxelized in the last frame, and cascade-frames reused since allocation
        self.voxelized_last_frame = 0
        self.reused = 0
        self.clear()   # defined content from the start (and storage committed)

    def prepare(self, cascades, origin) -> list:
        """CPU work of a frame, done before the timed pass: per cascade its float32 grid offset
        (box minimum minus the render origin, in float64 first), scale and the draw ranges of the
        objects whose bounds touch its box."""
        origin = np.asarray(origin, dtype=np.float64)
        plan = []
        for cascade in cascades:
            lo, hi = cascade.box_min, cascade.box_max
            ranges = [(o.first, o.count) for o in self.buffers.objects
                      if not self.settings.cull_objects
                      or not (np.any(o.bounds[0] > hi) or np.any(o.bounds[1] < lo))]
            self.culled[cascade.index] = len(self.buffers.objects) - len(ranges)
            offset = tuple(np.float32(cascade.box_min - origin).tolist())
            plan.append((offset, 1.0 / cascade.voxel_size, ranges))
        return plan

    def run(self, plan, version: int = 0) -> None:
        """Clear and voxelize every cascade whose content is out of date (all of them unless
        ``reuse``): GL calls only, see :meth:`prepare`. ``version`` is the geometry's."""
        import moderngl

        ctx = self.ctx
        stale = []
        for index, entry in enumerate(plan):
            holds = (entry, version)
            if self.settings.reuse and self._holds[index] == holds:
                self.reused += 1
                continue
            stale.append(index)
            self._holds[index] = holds
        self.voxelized_last_frame = len(stale)
        if not stale:
            return
        self.clear(stale)
        self.fbo.use()
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        nv = self.settings.variant == "conservative_nv"
        if nv:
            set_capability(GL_CONSERVATIVE_RASTERIZATION_NV, True)
        try:
            for index in stale:
                offset, scale, ranges = plan[index]
                self.textures[index].bind_to_image(0, read=False, write=True, format=_GL_R8)
                self.program["grid_offset"].value = offset
                self.program["grid_scale"].value = scale
                for first, count in ranges:
                    self.vao.render(moderngl.TRIANGLES, vertices=count, first=first)
        finally:
            if nv:
                set_capability(GL_CONSERVATIVE_RASTERIZATION_NV, False)
        # the image stores are visible to the cone tracer's fetches and to read-backs
        ctx.memory_barrier(moderngl.TEXTURE_FETCH_BARRIER_BIT
                           | moderngl.TEXTURE_UPDATE_BARRIER_BIT
                           | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)

    def clear(self, indices=None) -> None:
        """Zero the cascade textures ``indices`` (all by default), by compute image stores or
        glClearTexImage."""
        import moderngl

        ctx = self.ctx
        # the previous frame's image stores and texture fetches end before the clears
        ctx.memory_barrier(moderngl.TEXTURE_UPDATE_BARRIER_BIT
                           | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)
        textures = [self.textures[i] for i in
                    (range(len(self.textures)) if indices is None else indices)]
        if self.settings.clear == "glclear":
            for tex in textures:
                clear_texture(tex)
            return
        groups = ((self.settings.resolution + 7) // 8, (self.settings.resolution + 7) // 8,
                  (self.settings.resolution + 3) // 4)
        for tex in textures:
            tex.bind_to_image(0, read=False, write=True, format=_GL_R8)
            self.clear_program.run(*groups)
        ctx.memory_barrier(moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)

    def read(self, index: int) -> np.ndarray:
        """(R, R, R) bool occupancy of one cascade, indexed [x, y, z] (a GPU-to-CPU copy)."""
        r = self.settings.resolution
        data = np.frombuffer(self.textures[index].read(), dtype=np.uint8).reshape(r, r, r)
        return np.ascontiguousarray(data.transpose(2, 1, 0) > 0)

    def release(self):
        park(self.ctx)   # never leave a framebuffer bound that is about to be deleted
        for obj in (self.vao, self.fbo, self.program, self.clear_program, *self.textures):
            obj.release()
