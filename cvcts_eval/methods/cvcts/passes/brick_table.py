"""The sparse voxel format's storage (``[cvcts] voxel_format = "bricks"``,
``shaders/include/voxel_bricks.glsl``): per cascade a hash table of bricks of
:data:`~..voxel_format.BRICK_VOXELS`^3 bits in one storage buffer, and the storage-buffer
bindings the voxel shaders share."""

from __future__ import annotations

import moderngl
import numpy as np

from ....errors import GLResourceError
from ....gl.context import check_error
from ....gl.program import load_compute, set_uniforms
from ....gl.work import active as active_work
from ..voxel_format import BRICK_SLOT_UINTS, BRICK_SURFACE_UINTS, BRICK_VOXELS, slot_uints

__all__ = ["BrickTable", "BRICK_BINDING", "BRICK_TABLE_BINDING", "SUPER_BRICKS", "super_words"]

#: The storage-buffer binding of the coarse occupancy level (the voxelizers write it, the cone
#: tracer reads it; the clear kernel's buffer too).
BRICK_BINDING = 3
#: The storage-buffer binding of the brick table (its slots: ``BRICK_SLOT_UINTS`` uints, a key
#: and 16 words of 8^3 bits).
BRICK_TABLE_BINDING = 4


#: Bricks a side of a super-brick: the occupancy level over the bricks (one bit a super-brick,
#: set when a brick inside it is inserted), so a reader skips the table in empty air. The
#: shaders' ``b >> 3`` in ``brick_super_bit`` (include/voxel_bricks.glsl) is this 8.
SUPER_BRICKS = 8


def super_side(resolution: int) -> int:
    """Super-bricks a side of a cascade of ``resolution`` voxels a side."""
    return -(-int(resolution) // (BRICK_VOXELS * SUPER_BRICKS))


def super_words(resolution: int) -> int:
    """uints of one cascade's super-brick bits at ``resolution`` voxels a side."""
    return -(-super_side(resolution) ** 3 // 32)


class BrickTable:
    """The brick tables of ``voxel_format = "bricks"`` (``shaders/include/voxel_bricks.glsl``):
    one storage buffer, per cascade ``capacity`` slots of a key and 8^3 bits, then one overflow
    counter a cascade, then per cascade the super-brick bits (:func:`super_words`). Cleared per
    cascade by compute stores over its region and its super-brick bits (never the counters: an
    overflow in any frame stays counted until :meth:`check` reads it). With ``surface`` (``[cvcts]
    surface = "planes"``) each region also holds 4 uints a slot of surface bounds after the bits
    (``shaders/include/brick_surface.glsl``; :meth:`surfaces` reads them back)."""

    def __init__(self, ctx, cascades: int, capacity: int, resolution: int,
                 surface: bool = False):
        if capacity is None or capacity < 1 or capacity & (capacity - 1):
            raise ValueError(f"brick capacity must be a power of two, got {capacity!r}")
        self.ctx, self.cascades, self.capacity = ctx, int(cascades), int(capacity)
        self.work = active_work()   # the frame's work counters, or None
        self.surface = bool(surface)
        self.region = self.capacity * slot_uints(self.surface)   # uints a cascade
        self.resolution = int(resolution)
        self.super_side = super_side(self.resolution)
        self.super_words = super_words(self.resolution)
        #: where the super-brick bits start (uints): after the regions and the counters
        self.super_first = self.region * self.cascades + self.cascades
        self.buffer = ctx.buffer(reserve=4 * (self.super_first
                                              + self.super_words * self.cascades))
        check_error(ctx, f"brick table of {cascades} x {capacity} slots")
        self.clear_program = load_compute(ctx, "clear_voxels_comp.glsl", {"CLEAR_BRICKS": 1})

    @property
    def size(self) -> int:
        return self.buffer.size

    def uniforms(self) -> dict:
        return {"brick_capacity": self.capacity,
                "brick_hash_shift": 32 - (self.capacity.bit_length() - 1),
                "brick_cascades": self.cascades, "brick_super_side": self.super_side,
                "brick_super_first": self.super_first, "brick_super_words": self.super_words}

    def bind(self) -> None:
        self.buffer.bind_to_storage_buffer(BRICK_TABLE_BINDING)

    def _zero(self, first: int, count: int) -> None:
        p = self.clear_program
        self.buffer.bind_to_storage_buffer(BRICK_BINDING)   # the clear kernel's binding
        set_uniforms(p, clear_first=first, clear_count=count)
        groups = (count + 255) // 256
        p.run(min(groups, 65535), (groups + 65534) // 65535)

    def clear(self, indices) -> None:
        """Empty the tables of the cascades ``indices`` (keys and bits)."""
        # the last frame's reads and stores end before the clears
        self.ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT)
        for i in indices:
            if self.work is not None:
                self.work.add("cvcts.clear.words", self.region + self.super_words)
            self._zero(i * self.region, self.region)
            self._zero(self.super_first + i * self.super_words, self.super_words)
        self.ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT)

    def clear_all(self) -> None:
        """Every table, the overflow counters and the super-brick bits (once, at allocation)."""
        self._zero(0, self.super_first + self.super_words * self.cascades)
        self.ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT)

    def _read(self, first: int, count: int) -> np.ndarray:
        self.ctx.memory_barrier(moderngl.BUFFER_UPDATE_BARRIER_BIT
                                | moderngl.SHADER_STORAGE_BARRIER_BIT)
        return np.frombuffer(self.buffer.read(size=4 * count, offset=4 * first), "<u4")

    def overflows(self) -> np.ndarray:
        """(cascades,) voxel stores since allocation that found no slot, per cascade."""
        return self._read(self.region * self.cascades, self.cascades).copy()

    def check(self) -> None:
        """Raise :class:`GLResourceError` if any store found no free slot (its voxel is missing).
        Reads a few bytes back: call it outside the timed passes."""
        lost = self.overflows()
        if lost.any():
            c = int(np.flatnonzero(lost)[0])
            raise GLResourceError(
                "<gl>", "cvcts.brick_capacity",
                f"cascade {c}'s brick table of {self.capacity} slots is full: {int(lost[c])} voxel "
                f"stores found no slot and are missing; raise cvcts.brick_capacity above "
                f"{self.capacity}")

    def used(self) -> list[int]:
        """Occupied slots (bricks) of each cascade's table."""
        return [int(np.count_nonzero(self._read(i * self.region, self.capacity)))
                for i in range(self.cascades)]

    def occupied(self, index: int) -> np.ndarray:
        """(N, 3) int64 occupied voxel indices ``[x, y, z]`` of cascade ``index``, sorted."""
        raw = self._read(index * self.region, self.region)
        slots, brick = self._bricks(raw)
        if not len(slots):
            return np.zeros((0, 3), np.int64)
        words = raw[self.capacity:self.capacity * BRICK_SLOT_UINTS].reshape(
            self.capacity, BRICK_SLOT_UINTS - 1)[slots]
        # bit i = x + 8 y + 64 z of a brick is bit i % 32 of word i // 32 (little-endian uints)
        bits = np.unpackbits(np.ascontiguousarray(words).view(np.uint8), axis=1,
                             bitorder="little").astype(bool)          # (n, 512)
        which, i = np.nonzero(bits)
        local = np.stack([i & 7, (i >> 3) & 7, i >> 6], axis=1)
        idx = brick[which] * BRICK_VOXELS + local
        return idx[np.lexsort((idx[:, 2], idx[:, 1], idx[:, 0]))]

    def _bricks(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The occupied slots of one cascade's region ``raw`` and their (n, 3) brick
        coordinates (a key is 1 + x + 512 y + 512^2 z: ``brick_key`` in voxel_bricks.glsl)."""
        keys = raw[:self.capacity]
        slots = np.flatnonzero(keys)
        k = keys[slots].astype(np.int64) - 1
        return slots, np.stack([k & 511, (k >> 9) & 511, (k >> 18) & 511], axis=1)

    def surfaces(self, index: int) -> dict[str, np.ndarray]:
        """The surface bounds of cascade ``index``'s bricks (``surface`` only), one row a brick
        in the table: ``brick`` (n, 3) brick coordinates, ``normal`` (n, 3) unit normals (as
        the shaders decode them), ``slab`` (n, 2) low and high bound of ``normal . (p - the
        brick's centre)`` and ``box_min``, ``box_max`` (n, 3) the box, all in voxels (the box
        from the brick's low corner); an empty bound has low above high."""
        if not self.surface:
            raise ValueError("this brick table holds no surface bounds (surface = 'none')")
        raw = self._read(index * self.region, self.region)
        slots, brick = self._bricks(raw)
        words = raw[self.capacity * BRICK_SLOT_UINTS:].reshape(
            self.capacity, BRICK_SURFACE_UINTS)[slots]
        return {"brick": brick, "normal": decode_normal(words[:, 0]),
                **decode_bounds(words[:, 1], words[:, 2], words[:, 3])}

    def release(self) -> None:
        self.buffer.release()
        self.clear_program.release()


#: The shaders' units of the surface bounds (``include/brick_surface.glsl``): voxels a step of
#: the slab's int16 and of the box's 10-bit fields.
SLAB_UNIT = 8.0 / 32767.0
BOX_UNIT = 8.0 / 1023.0


def decode_normal(words: np.ndarray) -> np.ndarray:
    """(n, 3) unit normals of octahedral snorm16 x 2 words (``surface_normal`` in GLSL)."""
    e = np.clip(_int16_pairs(words).astype(np.float64) / 32767.0, -1.0, 1.0)
    n = np.concatenate([e, 1.0 - np.abs(e).sum(axis=1, keepdims=True)], axis=1)
    t = np.maximum(-n[:, 2:], 0.0)
    n[:, :2] += np.where(n[:, :2] >= 0.0, -t, t)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def decode_bounds(slab: np.ndarray, low: np.ndarray, high: np.ndarray) -> dict[str, np.ndarray]:
    """The slab (n, 2) and box (n, 3) bounds in voxels of their packed words."""
    return {"slab": _int16_pairs(slab).astype(np.float64) * SLAB_UNIT,
            "box_min": _fields(low).astype(np.float64) * BOX_UNIT,
            "box_max": _fields(high).astype(np.float64) * BOX_UNIT}


def _int16_pairs(words: np.ndarray) -> np.ndarray:
    """(n, 2) the signed low and high 16 bits of uint words (GLSL's snorm16 x 2, int16 x 2)."""
    w = np.asarray(words, np.uint32)
    return np.stack([(w & 0xFFFF).astype(np.uint16).view(np.int16),
                     (w >> 16).astype(np.uint16).view(np.int16)], axis=1)


def _fields(words: np.ndarray) -> np.ndarray:
    """(n, 3) the 10-bit fields x, y, z of packed box words."""
    w = np.asarray(words, np.uint32)
    return np.stack([(w >> shift) & 1023 for shift in (0, 10, 20)], axis=1)
