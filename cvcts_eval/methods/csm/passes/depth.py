"""The baseline's depth pass: one shadow map a cascade, drawn before the G-buffer.

Shaders: ``shaders/csm_depth.glsl`` (a depth-only draw a map, ``[csm] depth_pass = "raster"``) or
``shaders/csm_depth_comp.glsl`` (``"compute"``: triangle-parallel, the rasterizer's coverage rule,
float32 depth by atomic minimum into R32UI maps, through the shared tile queue). A map whose
light matrix, draws and geometry are those it already holds is kept (``[csm] reuse``).
"""

from __future__ import annotations

import moderngl
import numpy as np

from ....gl.context import check_error, park
from ....gl.program import load_compute, load_program, set_uniforms
from ....gl.tile_queue import TileQueue, dispatch_triangles, tile_bound
from ....gl.work import active as active_work
from ..settings import MAX_CASCADE_COUNT

__all__ = ["DepthPass", "depth_tile_capacity", "SMALL_TEXELS", "TILE_TEXELS"]

_GL_R32UI = 0x8236
#: The compute depth pass's constants (``shaders/csm_depth_comp.glsl``).
SMALL_TEXELS = 64
TILE_TEXELS = 256


def depth_tile_capacity(triangle_extent, resolution: int, texel_sizes) -> int:
    """An upper bound on the tiles the compute depth pass queues in one frame: per map, each
    triangle whose texel bounds may hold more than SMALL_TEXELS texels adds its tiles. A
    triangle's extent along any direction is at most sqrt(3) times its largest axis extent, and
    an extent of L texels spans at most floor(L) + 2 texel centres (never more than R)."""
    extent = np.asarray(triangle_extent, np.float64) * np.sqrt(3.0)
    return tile_bound(extent, texel_sizes, resolution, SMALL_TEXELS, TILE_TEXELS)


class DepthPass:
    """One depth map a cascade (``settings``: the scene's ``[csm]`` section,
    :class:`~cvcts_eval.methods.csm.settings.CsmConfig`), and what it culled and kept."""

    def __init__(self, ctx, buffers, settings):
        self.ctx, self.buffers, self.settings = ctx, buffers, settings
        self.work = active_work()   # the frame's work counters, or None
        c = settings
        self.compute = c.depth_pass == "compute"
        #: tiles the compute depth pass's queue holds (0 before its first frame; kept after
        #: release, for the record)
        self.kernels, self.queue, self.capacity, self.fbos, self.maps = (), None, 0, [], []
        self.program = self.vao = None
        try:
            self._allocate_compute(c) if self.compute else self._allocate_raster(c)
        except BaseException:
            self.release()   # a failed compile or allocation must not strand the others
            raise
        self.culled = [0] * c.cascade_count
        self.chunks_culled = [0] * c.cascade_count
        #: per map, what it holds: (matrix, draws, geometry version), None when unknown
        self._holds = [None] * c.cascade_count
        self.drawn_last_frame = 0
        self.reused = 0
        self._light_block = b""

    def _allocate_compute(self, c) -> None:
        self.maps = [self.ctx.texture((c.resolution, c.resolution), 1, dtype="u4")
                     for _ in range(c.cascade_count)]
        check_error(self.ctx, f"{c.cascade_count} R32UI maps {c.resolution}^2")
        for m in self.maps:
            m.filter = (moderngl.NEAREST, moderngl.NEAREST)   # integer texels
            m.repeat_x = m.repeat_y = False
        kernels = self.kernels = []   # appended one by one: a failed compile releases the rest
        for k in (0, 1, 2):
            kernels.append(load_compute(self.ctx, "csm_depth_comp.glsl", {"KERNEL": k}))
        self.kernels = tuple(kernels)
        for k in self.kernels:
            set_uniforms(k, resolution=c.resolution,
                         **{f"map{i}": i for i in range(MAX_CASCADE_COUNT)})

    def _allocate_raster(self, c) -> None:
        self.program = load_program(self.ctx, "csm_depth.glsl")
        self.vao = self.buffers.vertex_array(self.program)
        self.maps = [self.ctx.depth_texture((c.resolution, c.resolution))
                     for _ in range(c.cascade_count)]
        check_error(self.ctx, f"{c.cascade_count} depth textures {c.resolution}^2")
        for m in self.maps:
            m.compare_func = ""   # read depths, compare in the shader
            m.repeat_x = m.repeat_y = False
        self.fbos = [self.ctx.framebuffer(depth_attachment=m) for m in self.maps]

    def prepare(self, cascades, light_matrices) -> tuple:
        """CPU work of a frame, before the timed pass: each map's light matrix (column-major
        bytes) and draws (culled), and a queue the compute pass cannot overflow."""
        matrices = [np.ascontiguousarray(m.T, np.float32).tobytes() for m in light_matrices]
        draws = [self._draws(c) for c in cascades]
        if self.compute:
            self._reserve_queue(cascades)
            # the compute pass's light matrices, one block of MAX_CASCADE_COUNT (unused ones zero)
            self._light_block = b"".join(matrices).ljust(64 * MAX_CASCADE_COUNT, b"\0")
        return matrices, draws

    def _reserve_queue(self, cascades) -> None:
        """A tile queue for the compute depth pass that this frame's maps cannot overflow
        (reallocated, outside the timed passes, only when a frame needs more)."""
        need = depth_tile_capacity(self.buffers.triangle_extent, self.settings.resolution,
                                   [c.texel_size for c in cascades])
        if self.queue is not None and need <= self.queue.capacity:
            return
        if self.queue is not None:
            self.queue.release()
        self.queue = TileQueue(self.ctx, need, "CSM depth")
        self.capacity = need
        for k in self.kernels:
            set_uniforms(k, queue_capacity=need)

    def _draws(self, cascade) -> tuple:
        """The index ranges to draw into one map: every object, or (culling) those whose world
        box, seen from the light, overlaps the map's square window. Depth covers the whole scene,
        so only x and y can miss; a caster outside the window writes no texel."""
        def touches(lo, hi) -> bool:
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                for z in (lo[2], hi[2])])
            ls = (corners - cascade.center) @ cascade.basis[:2].T
            # a texel-sized margin: culling must never drop a triangle the rasterizer would draw
            margin = cascade.radius + cascade.texel_size
            return bool(np.all(ls.max(0) >= -margin) and np.all(ls.min(0) <= margin))

        ranges, objects, chunks = self.buffers.ranges_touching(touches, self.settings.cull_objects)
        self.culled[cascade.index] = objects
        self.chunks_culled[cascade.index] = chunks
        return ranges

    def run(self, plan) -> None:
        """Draw every map whose content is out of date (all of them unless ``reuse``): GL calls
        only, see :meth:`prepare`."""
        matrices, draws = plan
        version = self.buffers.version
        stale = []
        for i, holds in enumerate(zip(matrices, draws, [version] * len(draws))):
            if self.settings.reuse and self._holds[i] == holds:
                self.reused += 1
                continue
            stale.append(i)
            self._holds[i] = holds
        self.drawn_last_frame = len(stale)
        if stale and self.compute:
            self._draw_compute(stale, draws)
        elif stale:
            self._draw_raster(stale, matrices, draws)

    def _draw_raster(self, stale, matrices, draws) -> None:
        ctx = self.ctx
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        for i in stale:
            self._count(i, draws[i])
            self.fbos[i].use()
            self.fbos[i].clear(depth=1.0)
            self.program["light_matrix"].write(matrices[i])
            if self.work is not None:
                self.program["map_index"].value = i
            for first, count in draws[i]:
                self.vao.render(moderngl.TRIANGLES, vertices=count, first=first)
        ctx.disable(moderngl.DEPTH_TEST)

    def _draw_compute(self, stale, draws) -> None:
        ctx = self.ctx
        clear, triangles, tiles = self.kernels[2], self.kernels[0], self.kernels[1]
        r = self.settings.resolution
        for k in self.kernels:
            set_uniforms(k, light_matrix=self._light_block)
        for i, tex in enumerate(self.maps):
            tex.bind_to_image(i, read=True, write=True, format=_GL_R32UI)
        for i in stale:
            self._count(i, draws[i])
            clear["map"].value = i
            clear.run((r + 7) // 8, (r + 7) // 8, 1)
        ctx.memory_barrier(moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)   # cleared before the minima
        self.queue.begin(self.buffers)
        for i in stale:
            triangles["map"].value = i
            dispatch_triangles(triangles, draws[i])
        self.queue.run_tiles(tiles)
        ctx.memory_barrier(moderngl.TEXTURE_FETCH_BARRIER_BIT
                           | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)

    def _count(self, index: int, draws) -> None:
        """Map ``index``'s CPU-known work: the triangles its draws read, the texels its clear
        writes."""
        if self.work is not None:
            self.work.add("csm.depth.triangles", sum(c for _, c in draws) // 3, index)
            self.work.add("csm.depth.cleared", self.settings.resolution ** 2)

    def check(self) -> None:
        """Raise if a frame queued more tiles than the compute depth pass's queue holds (texels
        would be missing). Reads 8 bytes back: call it outside the timed passes."""
        if self.compute and self.queue is not None:
            self.queue.check("csm.depth_pass", "the compute depth pass", "shadow map texels")

    def memory(self) -> dict:
        per = self.settings.resolution ** 2 * 4   # 4 bytes a texel (see texture_format)
        return {"map_bytes": per, "cascades": self.settings.cascade_count,
                "total_bytes_theoretical": per * self.settings.cascade_count,
                # moderngl's depth textures are GL_DEPTH_COMPONENT24, padded to 4 bytes a texel;
                # the compute pass's maps GL_R32UI (float32 depth bits)
                "texture_format": "r32ui" if self.compute else "depth24",
                "allocated_texel_bytes": sum(m.width * m.height * 4 for m in self.maps)}

    def release(self) -> None:
        park(self.ctx)   # never leave a framebuffer bound that is about to be deleted
        for part in (*self.fbos, *self.maps, *self.kernels, self.vao, self.program, self.queue):
            if part is not None:
                part.release()
        self.fbos, self.maps, self.kernels = [], [], ()
        self.vao = self.program = self.queue = None
