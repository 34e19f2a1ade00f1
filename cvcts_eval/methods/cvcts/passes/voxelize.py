"""Voxelization of every cascade (thesis 3.1, 3.4). Shaders: ``shaders/voxelize.glsl`` (the
rasterizer's variants) and ``shaders/voxelize_comp.glsl`` (``voxelization = "compute"``).

Reads: the scene buffers and the frame's cascades (from :mod:`..cascades`). Writes: one
3D occupancy texture per cascade (GL_R8: 0 empty, 1 occupied), cleared every frame by a compute
pass of image stores (or glClearTexImage, as the thesis did: ``[cvcts] clear``), then filled
with image stores (``voxel_format = "r1"``: bits in R32UI texels, set by image atomics;
``"bricks"``: no texture, a :class:`.brick_table.BrickTable` of sparse bricks). The
orthographic projection of the cascade box and the choice of the dominant axis happen in the
geometry shader; the cascade's
box minimum relative to the render origin is computed in float64 on the CPU. The compute variant
reads the same vertex and index buffers, triangle-parallel, with the same exact per-column test
as the "conservative" variant.
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from ....gl.context import check_error, park
from ....gl.program import load_compute, load_program, set_uniforms
from ....gl.raw import GL_CONSERVATIVE_RASTERIZATION_NV, clear_texture, set_capability
from ....gl.tile_queue import TileQueue, dispatch_triangles, tile_bound
from ....gl.work import active as active_work
from ..settings import VOXELIZATION_VARIANTS
from ..voxel_format import BRICK_VOXELS, MAX_CASCADE_COUNT
from .brick_table import BRICK_BINDING, BrickTable

__all__ = ["VoxelizeSettings", "VoxelizePass", "brick_side", "tile_capacity", "GRID_SNAP",
           "VOXELS_PER_TEXEL"]

_GL_R8 = 0x8229
_GL_R32UI = 0x8236
#: Voxels along x in one texel of each dense ``[cvcts] voxel_format``
#: (``shaders/include/voxel_store.glsl``).
VOXELS_PER_TEXEL = {"r8": 1, "r1": 32}
#: Steps a voxel to which the voxelizers snap vertices' grid coordinates (``snap_grid`` in
#: ``shaders/voxelize.glsl``), so that a face on a voxel plane falls on one side whatever the
#: float32 rounding (issue 10's scale stress); 0 snaps nothing (the tests' twin).
GRID_SNAP = 256


@dataclass(frozen=True)
class VoxelizeSettings:
    """What the pass reads of the scene's ``[cvcts]`` section: built by :meth:`from_config`
    (no defaults here: the section's dataclass has them)."""

    resolution: int
    cascade_count: int
    #: ``voxelization``: one of :data:`VOXELIZATION_VARIANTS`.
    variant: str
    msaa_samples: int
    voxel_format: str
    #: Draw only the objects whose bounds touch the cascade box (thesis future work: "skip
    #: models outside a cascade"); the geometry shader also drops triangles outside it.
    cull_objects: bool
    #: "compute" (image stores over the whole volume), "written" (store 0 where the last frame's
    #: voxelization stored 1: the same draws again), "bricks" (store 0 over the bricks the last
    #: voxelization marked) or "glclear" (glClearTexImage, the thesis's).
    clear: str
    #: Keep a cascade from the last frame when its plan (box, scale, draws) and the geometry's
    #: version are unchanged.
    reuse: bool
    #: Side of the finest cascade, world units (the compute variant sizes its queue with it).
    cascade_size: float
    #: ``empty_skip``: build the coarse occupancy level (``include/bricks.glsl``) the cone tracer
    #: skips empty bricks with (always with ``clear = "bricks"``, which clears through it).
    bricks: bool
    #: Dilate each voxel's brick marks by the trilinear footprint (off only for tests).
    brick_dilate: bool
    #: Slots of each cascade's brick table (``voxel_format = "bricks"`` only; a power of two).
    brick_capacity: int | None
    #: ``surface = "planes"``: bound the surface inside each brick (a second walk of the
    #: triangles after the voxelization, ``SURFACE_PASS`` in ``shaders/voxelize_comp.glsl``).
    surface: bool = False

    @classmethod
    def from_config(cls, cv, brick_dilate: bool = True) -> VoxelizeSettings:
        """From ``cv``, the scene's :class:`~cvcts_eval.methods.cvcts.settings.CvctsConfig`."""
        return cls(resolution=cv.cascade_resolution, cascade_count=cv.cascade_count,
                   variant=cv.voxelization, msaa_samples=cv.msaa_samples,
                   voxel_format=cv.voxel_format, cull_objects=cv.cull_objects, clear=cv.clear,
                   reuse=cv.reuse, cascade_size=cv.cascade_size, bricks=cv.empty_skip,
                   brick_dilate=brick_dilate, brick_capacity=cv.resolved_brick_capacity,
                   surface=cv.surface == "planes")



def brick_side(resolution: int) -> int:
    """Bricks a side of one cascade's coarse level."""
    return (resolution + BRICK_VOXELS - 1) // BRICK_VOXELS


#: The compute variant's constants (``shaders/voxelize_comp.glsl``): triangles with more columns
#: than SMALL_COLUMNS are cut into tiles of TILE_COLUMNS for the second kernel.
SMALL_COLUMNS = 16
TILE_COLUMNS = 256


def tile_capacity(triangle_extent, resolution: int, voxel_sizes) -> int:
    """An upper bound on the tiles the compute voxelizer queues in one frame: per cascade, each
    triangle whose bounding square may span more than SMALL_COLUMNS columns (an extent of L
    voxels touches at most floor(L) + 2 columns; never more than R^2) adds its tiles."""
    return tile_bound(triangle_extent, voxel_sizes, resolution, SMALL_COLUMNS, TILE_COLUMNS)


class VoxelizePass:
    """Voxelizes the scene into every cascade (``settings``: see :class:`VoxelizeSettings`)."""

    def __init__(self, ctx, buffers, settings: VoxelizeSettings):
        if settings.variant not in VOXELIZATION_VARIANTS:
            raise ValueError(f"unknown voxelization variant {settings.variant!r}")
        self.ctx, self.buffers, self.settings = ctx, buffers, settings
        #: the frame's work counters (``[render] count_work``), or None
        self.work = active_work()
        self.compute = settings.variant == "compute"
        self.program = self.vao = self.fbo = self.queue = None
        self.bricks = self.clear_bricks = self.clear_dirty = None
        self.kernels = ()
        self.textures = []
        self.table = None
        self.r1 = settings.voxel_format == "r1"
        #: sparse bricks: no textures, one storage buffer of brick tables (``BrickTable``)
        self.sparse = settings.voxel_format == "bricks"
        self.image_format = _GL_R32UI if self.r1 else _GL_R8
        self.format_defines = ({"VOXEL_R1": 1} if self.r1 else
                               {"VOXEL_BRICKS": 1} if self.sparse else {})
        #: the surface bounds' passes (``surface = "planes"``): the finishing kernel and the
        #: bounding walk's two kernels
        self.surface = settings.surface and self.sparse
        self.finish_surface = None
        self.surface_kernels = ()
        if self.surface:
            self.format_defines = {**self.format_defines, "BRICK_SURFACE": 1}
        self._allocate_voxels()
        self._allocate_bricks()
        self._allocate_voxelizer()
        self.clear_program = (None if self.sparse else   # (the table clears itself)
                              load_compute(ctx, "clear_voxels_comp.glsl", self.format_defines))
        self.culled = [0] * settings.cascade_count
        self.chunks_culled = [0] * settings.cascade_count
        #: per cascade, what it holds: (plan entry, geometry version), None when unknown
        self._holds = [None] * settings.cascade_count
        #: cascades voxelized in the last frame, and cascade-frames reused since allocation
        self.voxelized_last_frame = 0
        self.reused = 0
        if self.sparse:
            self.table.clear_all()   # overflow counters included, once: they add up over frames
        self.clear()   # defined content from the start (and storage committed)
        self._clear_bricks(range(settings.cascade_count))

    def _allocate_voxels(self) -> None:
        """The cascades' storage: one 3D texture each (R8 or R1 bits), or the brick table."""
        ctx, settings = self.ctx, self.settings
        r = settings.resolution
        if self.sparse:
            self.table = BrickTable(ctx, settings.cascade_count, settings.brick_capacity, r,
                                    surface=self.surface)
        width = r // VOXELS_PER_TEXEL.get(settings.voxel_format, 1)
        for _ in range(0 if self.sparse else settings.cascade_count):
            if self.r1:   # bits, 32 voxels along x a texel; the cone tracer filters them itself
                tex = ctx.texture3d((width, r, r), 1, dtype="u4")
                check_error(ctx, f"3D texture {width} x {r}^2 R32UI ({r}^3 voxels of one bit)")
                tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            else:
                tex = ctx.texture3d((r, r, r), 1, dtype="f1")
                check_error(ctx, f"3D texture {r}^3 R8")
                # hardware trilinear for cone tracing
                tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = tex.repeat_z = False
            self.textures.append(tex)

    def _allocate_bricks(self) -> None:
        """The coarse occupancy level (``empty_skip``, ``clear = "bricks"``) and its clears."""
        ctx, settings = self.ctx, self.settings
        r = settings.resolution
        #: bricks a cascade side (0 without the coarse level)
        # (the sparse format's own table is its coarse level: a missing brick reads 0)
        with_bricks = (settings.bricks or settings.clear == "bricks") and not self.sparse
        self.brick_side = brick_side(r) if with_bricks else 0
        if with_bricks:
            b = self.brick_side
            self.bricks = ctx.buffer(reserve=4 * b ** 3 * settings.cascade_count)
            check_error(ctx, f"coarse occupancy of {settings.cascade_count} x {b}^3 bricks")
            self.clear_bricks = load_compute(ctx, "clear_voxels_comp.glsl", {"CLEAR_BRICKS": 1})
            self.clear_dirty = load_compute(ctx, "clear_voxels_comp.glsl",
                                            {"CLEAR_DIRTY": 1, **self.format_defines})
            set_uniforms(self.clear_dirty, brick_side=b, resolution=r)

    def _allocate_voxelizer(self) -> None:
        """The voxelizer itself: the compute kernels and their tile queue, or the rasterizer's
        program and framebuffer."""
        ctx, settings, buffers = self.ctx, self.settings, self.buffers
        r = settings.resolution
        defines = {"BRICK_DILATE": int(settings.brick_dilate), "GRID_SNAP": GRID_SNAP,
                   **self.format_defines}
        if self.compute or self.surface:
            voxels = [settings.cascade_size * 2.0 ** i / r for i in range(settings.cascade_count)]
            self.capacity = tile_capacity(buffers.triangle_extent, r, voxels)
            self.queue = TileQueue(ctx, self.capacity, "voxelization")
        if self.surface:
            kernels = self.surface_kernels = []
            for k in (0, 1):
                kernels.append(load_compute(ctx, "voxelize_comp.glsl",
                                            {"KERNEL": k, "SURFACE_PASS": 1, **defines}))
            self.surface_kernels = tuple(kernels)
            self.finish_surface = load_compute(ctx, "brick_surface_comp.glsl",
                                               {"BRICK_SURFACE": 1})
            set_uniforms(self.finish_surface, **self.table_uniforms())
            self._kernel_uniforms(self.surface_kernels)
        if self.compute:
            kernels = self.kernels = []   # appended one by one: a failed compile releases the rest
            for k in (0, 1):
                kernels.append(load_compute(ctx, "voxelize_comp.glsl", {"KERNEL": k, **defines}))
            self.kernels = tuple(kernels)
            self._kernel_uniforms(self.kernels)
        else:
            variant_id = VOXELIZATION_VARIANTS.index(settings.variant)
            self.program = load_program(ctx, "voxelize.glsl", {"VARIANT": variant_id, **defines})
            self.vao = buffers.vertex_array(self.program)
            samples = settings.msaa_samples if settings.variant == "msaa" else 0
            self.fbo = ctx.empty_framebuffer((r, r), samples=samples)
            check_error(ctx, "voxelization framebuffer")
            self.program["resolution"].value = r
            set_uniforms(self.program, voxels=0, brick_side=self.brick_side,
                         **self.table_uniforms())

    def _kernel_uniforms(self, kernels) -> None:
        r = self.settings.resolution
        for k in kernels:
            set_uniforms(k, resolution=r, queue_capacity=self.capacity, brick_side=self.brick_side,
                         **{f"cascade{i}": i for i in range(MAX_CASCADE_COUNT)},
                         **self.table_uniforms())

    def table_uniforms(self) -> dict:
        """The brick table's uniforms (``include/voxel_bricks.glsl``); none for dense formats."""
        return {} if self.table is None else self.table.uniforms()

    def prepare(self, cascades, origin) -> list:
        """CPU work of a frame, done before the timed pass: per cascade its float32 grid offset
        (box minimum minus the render origin, in float64 first), scale and the draw ranges of the
        objects, and of the chunks of large ones, whose bounds touch its box."""
        origin = np.asarray(origin, dtype=np.float64)
        plan = []
        for cascade in cascades:
            # a voxel's margin: the GPU tests in float32 grid units what this tests in float64
            # world units, so a triangle touching the box from a hair outside may still mark
            # its edge voxels; culling must never drop one
            lo, hi = cascade.box_min - cascade.voxel_size, cascade.box_max + cascade.voxel_size
            ranges, objects, chunks = self.buffers.ranges_touching(
                lambda a, b: not (np.any(a > hi) or np.any(b < lo)), self.settings.cull_objects)
            self.culled[cascade.index] = objects
            self.chunks_culled[cascade.index] = chunks
            offset = tuple(np.float32(cascade.box_min - origin).tolist())
            plan.append((offset, 1.0 / cascade.voxel_size, ranges))
        return plan

    def run(self, plan, version: int = 0) -> None:
        """Clear and voxelize every cascade whose content is out of date (all of them unless
        ``reuse``): GL calls only, see :meth:`prepare`. ``version`` is the geometry's."""
        stale, previous = [], []
        for index, entry in enumerate(plan):
            holds = (entry, version)
            if self.settings.reuse and self._holds[index] == holds:
                self.reused += 1
                continue
            stale.append(index)
            previous.append(self._holds[index])
            self._holds[index] = holds
        self.voxelized_last_frame = len(stale)
        if not stale:
            return
        if self.settings.clear == "written":
            # store 0 where the last voxelization of each cascade stored 1; a cascade whose
            # content is unknown (the first frame) is cleared whole
            known = [(i, held[0]) for i, held in zip(stale, previous) if held is not None]
            unknown = [i for i, held in zip(stale, previous) if held is None]
            if unknown:
                self.clear(unknown)
            self._voxelize(known, 0.0)
            self.ctx.memory_barrier(moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)
        elif self.settings.clear == "bricks":
            self._clear_dirty(stale)
        else:
            self.clear(stale)
        self._clear_bricks(stale)
        self._voxelize([(i, plan[i]) for i in stale], 1.0)
        if self.surface:
            self._bound_surfaces([(i, plan[i]) for i in stale])
        # the image stores (and brick marks) are visible to the cone tracer and to read-backs
        self.ctx.memory_barrier(moderngl.TEXTURE_FETCH_BARRIER_BIT
                                | moderngl.TEXTURE_UPDATE_BARRIER_BIT
                                | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT
                                | moderngl.SHADER_STORAGE_BARRIER_BIT)

    def _voxelize(self, work, value: float) -> None:
        """Store ``value`` into every voxel the plan entries ``work`` ((cascade, entry) pairs)
        overlap."""
        if not work:
            return
        if self.work is not None and value > 0.0:   # a draw reads each triangle of its ranges
            for index, (_, _, ranges) in work:
                self.work.add("cvcts.voxelize.triangles", sum(c for _, c in ranges) // 3, index)
        if self.compute:
            self._voxelize_compute(work, value)
            return
        ctx = self.ctx
        self.fbo.use()
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self.program["store_value"].value = value
        self._bind_bricks()
        nv = self.settings.variant == "conservative_nv"
        if nv:
            set_capability(GL_CONSERVATIVE_RASTERIZATION_NV, True)
        try:
            for index, (offset, scale, ranges) in work:
                self._bind_cascade(index, 0)
                set_uniforms(self.program, cascade=index)
                self.program["grid_offset"].value = offset
                self.program["grid_scale"].value = scale
                for first, count in ranges:
                    self.vao.render(moderngl.TRIANGLES, vertices=count, first=first)
        finally:
            if nv:
                set_capability(GL_CONSERVATIVE_RASTERIZATION_NV, False)

    def _bound_surfaces(self, work) -> None:
        """``surface = "planes"``: turn each stored brick's normal sums into its normal and empty
        bounds (``shaders/brick_surface_comp.glsl``), then walk the triangles again to widen the
        bounds (``SURFACE_PASS``)."""
        ctx, p = self.ctx, self.finish_surface
        ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT)
        self.table.bind()
        groups = (self.table.capacity + 255) // 256
        for index, _ in work:
            set_uniforms(p, cascade=index)
            p.run(min(groups, 65535), (groups + 65534) // 65535)
        ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT)
        self._voxelize_compute(work, 1.0, self.surface_kernels)

    def _voxelize_compute(self, work, value: float, kernels=None) -> None:
        triangles, tiles = kernels = kernels or self.kernels
        self.queue.begin(self.buffers)
        offsets = np.zeros((MAX_CASCADE_COUNT, 3), np.float32)   # the shader's arrays
        scales = np.ones(MAX_CASCADE_COUNT, np.float32)
        for index, (offset, scale, _) in work:
            offsets[index], scales[index] = offset, scale
        for k in kernels:
            set_uniforms(k, grid_offset=offsets.tobytes(), grid_scale=scales.tobytes(),
                         store_value=value)
        for index in range(self.settings.cascade_count):
            self._bind_cascade(index, index)
        self._bind_bricks()
        for index, (_, _, ranges) in work:
            triangles["cascade"].value = index
            dispatch_triangles(triangles, ranges)
        self.queue.run_tiles(tiles)

    def _bind_cascade(self, index: int, unit: int) -> None:
        """Cascade ``index``'s voxels for the voxelizers' stores: its image at ``unit``, or the
        brick table (one buffer for every cascade)."""
        if self.sparse:
            self.table.bind()
        else:
            self.textures[index].bind_to_image(unit, read=self.r1, write=True,
                                               format=self.image_format)

    def _bind_bricks(self) -> None:
        if self.bricks is not None:
            self.bricks.bind_to_storage_buffer(BRICK_BINDING)

    def _clear_bricks(self, indices) -> None:
        """Zero the coarse level's bricks of the cascades ``indices`` (before they are voxelized
        again, so that their bricks hold this frame's voxels only)."""
        if self.bricks is None or not indices:
            return
        n = self.brick_side ** 3
        p = self.clear_bricks
        self._bind_bricks()
        for i in indices:
            if self.work is not None:
                self.work.add("cvcts.clear.words", n)
            set_uniforms(p, clear_first=i * n, clear_count=n)
            groups = (n + 255) // 256
            p.run(min(groups, 65535), (groups + 65534) // 65535)
        self.ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT)

    def _clear_dirty(self, indices) -> None:
        """Store 0 into every voxel of the bricks the last voxelization of each cascade
        ``indices`` marked (``clear = "bricks"``): the marks are dilated, so this clears every
        1 the cascade holds, as a full clear would."""
        ctx, p = self.ctx, self.clear_dirty
        # the last frame's fetches and brick reads end before the clears
        ctx.memory_barrier(moderngl.TEXTURE_UPDATE_BARRIER_BIT
                           | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT
                           | moderngl.SHADER_STORAGE_BARRIER_BIT)
        self._bind_bricks()
        n = self.brick_side ** 3
        groups = (n + 63) // 64
        for i in indices:
            self.textures[i].bind_to_image(0, read=False, write=True, format=self.image_format)
            set_uniforms(p, cascade=i)
            p.run(min(groups, 65535), (groups + 65534) // 65535)
        ctx.memory_barrier(moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)

    def read_bricks(self, index: int) -> np.ndarray:
        """(B, B, B) bool coarse level of cascade ``index``, indexed [x, y, z] (a copy back)."""
        b = self.brick_side
        self.ctx.memory_barrier(moderngl.BUFFER_UPDATE_BARRIER_BIT)
        raw = np.frombuffer(self.bricks.read(size=4 * b ** 3, offset=4 * b ** 3 * index),
                            np.uint32).reshape(b, b, b)   # [z, y, x]
        return np.ascontiguousarray(raw.transpose(2, 1, 0) > 0)

    def check(self) -> None:
        """Raise if a frame queued more tiles than the compute voxelizer's queue holds (its
        voxels would be missing). Reads 8 bytes back: call it outside the timed passes."""
        if self.queue is not None:
            self.queue.check("voxelization", "the compute voxelizer", "voxels")
        if self.sparse:
            self.table.check()

    def clear(self, indices=None) -> None:
        """Zero the cascade textures ``indices`` (all by default), by compute image stores or
        glClearTexImage (the "written" clear falls back to image stores here)."""
        ctx = self.ctx
        if self.sparse:
            self.table.clear(range(self.settings.cascade_count) if indices is None else indices)
            return
        # the previous frame's image stores and texture fetches end before the clears
        ctx.memory_barrier(moderngl.TEXTURE_UPDATE_BARRIER_BIT
                           | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)
        textures = [self.textures[i] for i in
                    (range(len(self.textures)) if indices is None else indices)]
        r = self.settings.resolution
        width = r // VOXELS_PER_TEXEL[self.settings.voxel_format]
        if self.work is not None:   # texels zeroed, by either clear
            self.work.add("cvcts.clear.words", len(textures) * width * r * r)
        if self.settings.clear == "glclear":
            for tex in textures:
                clear_texture(tex, integer=self.r1)
            return
        groups = ((width + 7) // 8, (r + 7) // 8, (r + 3) // 4)
        for tex in textures:
            tex.bind_to_image(0, read=False, write=True, format=self.image_format)
            self.clear_program.run(*groups)
        ctx.memory_barrier(moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)

    def read(self, index: int) -> np.ndarray:
        """(R, R, R) bool occupancy of one cascade, indexed [x, y, z] (a GPU-to-CPU copy)."""
        self.check()
        r = self.settings.resolution
        if self.sparse:
            out = np.zeros((r, r, r), bool)
            idx = self.table.occupied(index)
            out[idx[:, 0], idx[:, 1], idx[:, 2]] = True
            return out
        if self.r1:   # [z, y, x / 32] uints, bit x % 32 of each: little-endian bytes, then bits
            raw = np.frombuffer(self.textures[index].read(), dtype="<u4").reshape(r, r, r // 32)
            bits = np.unpackbits(raw.view(np.uint8), bitorder="little").reshape(r, r, r)
            return np.ascontiguousarray(bits.transpose(2, 1, 0) > 0)
        data = np.frombuffer(self.textures[index].read(), dtype=np.uint8).reshape(r, r, r)
        return np.ascontiguousarray(data.transpose(2, 1, 0) > 0)

    def occupied(self, index: int) -> np.ndarray:
        """(N, 3) int64 indices ``[x, y, z]`` of cascade ``index``'s occupied voxels, sorted
        (a copy back; for "bricks" from its table alone, never the whole grid)."""
        if self.sparse:
            self.check()
            return self.table.occupied(index)
        return np.argwhere(self.read(index))   # (read checks)

    def release(self):
        park(self.ctx)   # never leave a framebuffer bound that is about to be deleted
        for obj in (self.vao, self.fbo, self.program, self.clear_program, self.queue, self.table,
                    self.bricks, self.clear_bricks, self.clear_dirty, *self.kernels,
                    self.finish_surface, *self.surface_kernels, *self.textures):
            if obj is not None:
                obj.release()
