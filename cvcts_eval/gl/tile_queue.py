"""What the triangle-parallel compute passes share (``shaders/voxelize_comp.glsl``,
``shaders/csm_depth_comp.glsl``, both through ``shaders/include/tile_queue.glsl``): one invocation
per triangle walks a small triangle's cells itself and cuts a large one into tiles of cells,
queued for a second kernel whose workgroups stride over the queue. The queue is sized on the CPU
with :func:`tile_bound` so that no frame can overflow it; each pass reads its overflow counter
back outside the timed passes and raises if it ever did.
"""

from __future__ import annotations

import numpy as np

from ..errors import GLResourceError
from .context import check_error
from .program import set_uniforms

# (moderngl is imported inside the functions that draw: the commands import this module, through
# gl.frame, on paths that draw nothing)

__all__ = ["tile_bound", "dispatch_triangles", "TileQueue", "GROUP", "MAX_GROUPS", "TILE_GROUPS"]

#: invocations of a triangle kernel's workgroup; workgroups a dispatch row may hold (llvmpipe's
#: limit, NVIDIA's is far larger); workgroups of the tile kernel
GROUP = 64
MAX_GROUPS = 65535
TILE_GROUPS = 4096


def tile_bound(extent, cell_sizes, resolution: int, small: int, tile: int) -> int:
    """An upper bound on the tiles one frame queues: per grid (one cell size of ``cell_sizes``
    each), each triangle whose square of cells may hold more than ``small`` cells adds
    ceil(cells / ``tile``). ``extent`` is each triangle's extent along the grid's axes, world
    units; an extent of L cells touches at most floor(L) + 2 cells a side, never more than
    ``resolution``."""
    extent = np.asarray(extent, np.float64)
    total = 0
    for size in cell_sizes:
        # (1 + 1e-5): the shaders measure the extent in float32, which may round it up
        side = np.minimum(np.floor(extent / size * (1.0 + 1e-5)) + 2.0, float(resolution))
        cells = side * side
        big = cells > small
        total += int(np.sum(np.ceil(cells[big] / tile)))
    return total


def dispatch_triangles(kernel, ranges) -> None:
    """Run a triangle kernel over index ranges ``(first index, index count)``: one invocation a
    triangle, in 2D past :data:`MAX_GROUPS` workgroups."""
    for first, count in ranges:
        n = count // 3
        groups = (n + GROUP - 1) // GROUP
        set_uniforms(kernel, first_triangle=first // 3, triangle_count=n)
        kernel.run(min(groups, MAX_GROUPS), (groups + MAX_GROUPS - 1) // MAX_GROUPS)


class TileQueue:
    """The queue buffer of one pass (``include/tile_queue.glsl``, binding 2): two counters, then
    ``capacity`` (triangle, tag | tile << 3) pairs."""

    def __init__(self, ctx, capacity: int, what: str):
        self.ctx, self.capacity = ctx, int(capacity)
        self.buffer = ctx.buffer(reserve=8 + 8 * max(self.capacity, 1))
        check_error(ctx, f"{what} queue of {self.capacity} tiles")
        self.buffer.write(bytes(8))   # both counters defined (reserve leaves them undefined)

    def begin(self, geometry) -> None:
        """Before a pass's triangle kernels: reset the tile counter (after the last pass's reads
        of the queue) and bind the scene's vertex and index buffers and the queue."""
        import moderngl

        self.ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT
                                | moderngl.BUFFER_UPDATE_BARRIER_BIT)
        self.buffer.write(bytes(4), offset=0)
        geometry.vbo.bind_to_storage_buffer(0)
        geometry.ibo.bind_to_storage_buffer(1)
        self.buffer.bind_to_storage_buffer(2)

    def run_tiles(self, kernel) -> None:
        """The tile kernel over what the triangle kernels queued."""
        import moderngl

        if self.capacity:
            self.ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT)
            kernel.run(min(self.capacity, TILE_GROUPS))

    def most_asked(self) -> int:
        """The most tiles any pass asked for since allocation (8 bytes read back: outside the
        timed passes)."""
        import moderngl

        self.ctx.memory_barrier(moderngl.BUFFER_UPDATE_BARRIER_BIT)   # the shaders' atomics
        return int(np.frombuffer(self.buffer.read(size=8), np.uint32)[1])

    def check(self, key: str, what: str, missing: str) -> None:
        """Raise :class:`GLResourceError` (``key``) if any pass asked for more tiles than the
        queue holds (``what`` queued them; ``missing`` is what the dropped tiles would have
        written). Reads 8 bytes back: call it outside the timed passes."""
        asked = self.most_asked()
        if asked > self.capacity:
            raise GLResourceError("<gl>", key, f"{what} queued {asked} tiles, over its capacity "
                                  f"of {self.capacity}: {missing} are missing")

    def release(self) -> None:
        self.buffer.release()
