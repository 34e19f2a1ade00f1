"""The CVCTS voxel formats: one home for their constants and their bytes a voxel.

``[cvcts] voxel_format`` is "r8" (a byte a voxel, the thesis's; hardware trilinear filtering),
"r1" (a bit, 32 voxels along x in an R32UI texel; 8x less; the cone tracer filters it itself,
with the same weights) or "bricks" (sparse bricks of :data:`BRICK_VOXELS`^3 one-bit voxels,
only occupied bricks stored, in a hash table of ``brick_capacity`` slots a cascade; the slot is
the brick's address: a key of 4 bytes and 8^3 bits, :data:`BRICK_SLOT_BYTES` = 68 bytes;
``shaders/include/voxel_store.glsl``); ``[cvcts] surface = "planes"`` adds
:data:`BRICK_SURFACE_BYTES` a slot, the bounds of the surface in the brick
(``shaders/include/brick_surface.glsl``). The settings (:mod:`.settings`), the GL passes and the
command-line summary read these constants from here.
"""

from __future__ import annotations

from fractions import Fraction

__all__ = ["MAX_CASCADE_COUNT", "BRICK_VOXELS", "BRICK_KEY_BYTES", "BRICK_SLOT_BYTES",
           "BRICK_SLOT_UINTS", "BRICK_SURFACE_BYTES", "BRICK_SURFACE_UINTS", "slot_uints",
           "slot_bytes", "VOXEL_FORMATS", "SPARSE_FORMATS", "VOXEL_FORMAT_MIN_RESOLUTION",
           "BRICKS_MAX_RESOLUTION", "BRICK_CAPACITY_RANGE", "auto_brick_capacity",
           "bytes_per_voxel"]

#: The most cascades a scene may have (the cone tracer binds one texture unit a cascade).
MAX_CASCADE_COUNT = 8
#: Voxels a side of one sparse brick.
BRICK_VOXELS = 8
#: Bytes of a brick's key in its table slot.
BRICK_KEY_BYTES = 4
#: Bytes of one slot of the brick table: the key and the brick's bits (4 + 8^3 / 8 = 68).
BRICK_SLOT_BYTES = BRICK_KEY_BYTES + BRICK_VOXELS ** 3 // 8
#: The same slot in 32-bit words (17).
BRICK_SLOT_UINTS = BRICK_SLOT_BYTES // 4
#: Bytes a slot adds with ``surface = "planes"``: the brick's normal, a slab along it and a box,
#: the bounds of its surface (4 uints; 51 MB of the defaults' tables become 63 MB).
BRICK_SURFACE_BYTES = 16
BRICK_SURFACE_UINTS = BRICK_SURFACE_BYTES // 4


def slot_uints(surface: bool = False) -> int:
    """uints of one slot of the brick table, with or without the surface bounds."""
    return BRICK_SLOT_UINTS + (BRICK_SURFACE_UINTS if surface else 0)


def slot_bytes(surface: bool = False) -> int:
    """Bytes of one slot of the brick table (68, or 84 with the surface bounds)."""
    return 4 * slot_uints(surface)
#: Bytes per voxel of each dense 3D texture format.
VOXEL_FORMATS = {"r8": Fraction(1), "r1": Fraction(1, 8)}
#: The sparse formats: their bytes a voxel are those of the table over the cascade,
#: ``capacity * BRICK_SLOT_BYTES / R^3``.
SPARSE_FORMATS = ("bricks",)
#: The least resolution of each format (an R1 texel holds 32 voxels along x; a brick is 8 a side).
VOXEL_FORMAT_MIN_RESOLUTION = {"r8": 4, "r1": 32, "bricks": BRICK_VOXELS}
#: The largest resolution of "bricks" (a brick key holds 9 bits of brick coordinate an axis).
BRICKS_MAX_RESOLUTION = 4096
#: The brick table's capacity range (slots a cascade, a power of two).
BRICK_CAPACITY_RANGE = (64, 2 ** 24)


def auto_brick_capacity(resolution: int) -> int:
    """``brick_capacity = "auto"``: room for four layers of bricks across the cascade (a surface
    like a ground plane crossing it fills one or two), a power of two, at least 1024."""
    bricks_a_side = -(-int(resolution) // BRICK_VOXELS)
    need = max(4 * bricks_a_side ** 2, 1024)
    return 1 << (need - 1).bit_length()


def bytes_per_voxel(voxel_format: str, resolution: int, brick_capacity: int | None = None,
                    surface: bool = False) -> Fraction:
    """Theoretical bytes a voxel of a cascade in ``voxel_format`` (a fraction; for "bricks" the
    whole table's bytes over the cascade's voxels, with ``surface`` its slots' surface bounds)."""
    if voxel_format in SPARSE_FORMATS:
        if brick_capacity is None:
            brick_capacity = auto_brick_capacity(resolution)
        return Fraction(int(brick_capacity) * slot_bytes(surface), int(resolution) ** 3)
    return VOXEL_FORMATS[voxel_format]
