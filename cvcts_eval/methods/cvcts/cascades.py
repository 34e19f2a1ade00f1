"""The math of camera-centred voxel cascades (thesis 3.1 and 3.4), in float64 numpy. No GL.

Cascade ``i`` (0-based here; the thesis's Cascade_{i+1}) is an axis-aligned cube of side
``cascade_size * 2**i`` holding ``cascade_resolution**3`` voxels. Its centre follows the camera but
moves only in whole voxels of its own size (thesis 3.1: "only camera position increments that are
the same size as one voxel ... should be used"), so a camera moving inside one voxel cell leaves
the voxelization unchanged.

Snapping is exact: the voxel size is ``cascade_size * 2**i / resolution`` with ``resolution`` a power
of two, which is exact in binary floating point, and the voxel index of the camera is computed
with rational arithmetic (:class:`fractions.Fraction`), so no rounding of ``p / voxel_size`` can
move a centre. Ties (a coordinate exactly half-way between two grid points) go up.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

__all__ = [
    "Cascade",
    "cascade_sides",
    "voxel_index_of",
    "snap_to_grid",
    "build_cascades",
    "select_cascade",
    "RECEIVER_SLACK_VOXELS",
    "cascade_memory_bytes",
    "total_memory_bytes",
    "MIB",
]

MIB = 1 << 20

#: A receiver (a G-buffer point) this many voxels of a cascade outside its box still counts as in
#: it, for the cascade it traces from (``shadow_at`` in ``shaders/include/cone_trace.glsl``). The
#: G-buffer's float32 positions carry rounding: a floor lying exactly on the bottom face of the
#: finest box came back one ulp below it on NVIDIA 580 (-1.5000001 for -1.5, the local float32
#: coordinate), so 2,816 of 16,384 pixels of a test frame found no cascade and were drawn lit.
#: The slack is far above that rounding (an ulp of a local coordinate, which the origin keeps
#: within a few cascade sides) and far below the offsets a ray starts with (a voxel and more).
RECEIVER_SLACK_VOXELS = 1.0 / 16.0


@dataclass(frozen=True)
class Cascade:
    """One cascade box.

    Attributes
    ----------
    index : int
        0-based cascade number (the thesis's Cascade_{index+1}).
    size : float
        Side of the cube in world units.
    resolution : int
        Voxels per side.
    voxel_size : float
        ``size / resolution``, exact.
    center_index : (3,) tuple of int
        The centre in whole voxels: ``center == center_index * voxel_size``.
    center : (3,) float64
        The centre in world units (``center_index * voxel_size``, correctly rounded).
    bytes_per_voxel : int
    """

    index: int
    size: float
    resolution: int
    voxel_size: float
    center_index: tuple[int, int, int]
    center: np.ndarray
    bytes_per_voxel: int = 1

    @property
    def label(self) -> str:
        return f"Cascade_{self.index + 1}"

    @property
    def box_min(self) -> np.ndarray:
        return self.center - self.size / 2.0

    @property
    def box_max(self) -> np.ndarray:
        return self.center + self.size / 2.0

    @property
    def memory_bytes(self) -> int:
        return cascade_memory_bytes(self.resolution, self.bytes_per_voxel)

    def contains(self, points, slack_voxels: float = 0.0) -> np.ndarray:
        """(n,) bool: which points lie in this cascade's closed box, grown by ``slack_voxels`` of
        its voxels on every side."""
        p = np.asarray(points, dtype=np.float64)
        half = self.size / 2.0 + slack_voxels * self.voxel_size
        return np.all(np.abs(p - self.center) <= half, axis=-1)

    def summary(self) -> dict:
        return {"index": self.index, "label": self.label, "size": self.size,
                "resolution": self.resolution, "voxel_size": self.voxel_size,
                "center": [float(c) for c in self.center],
                "center_index": [int(c) for c in self.center_index],
                "memory_bytes": self.memory_bytes}


def cascade_sides(cascade_size: float, count: int) -> np.ndarray:
    """(count,) float64 sides: ``cascade_size * 2**i`` (thesis 3.4)."""
    if not cascade_size > 0 or count < 1:
        raise ValueError("cascade_size must be > 0 and count >= 1")
    return np.ldexp(np.full(count, float(cascade_size)), np.arange(count))


def _voxel_index_1d(coordinate: float, voxel_size: float) -> int:
    """round-half-up(coordinate / voxel_size), exactly."""
    q = Fraction(coordinate) / Fraction(voxel_size)
    return int((q + Fraction(1, 2)).__floor__())


def voxel_index_of(point, voxel_size: float) -> tuple[int, int, int]:
    """The grid point nearest ``point`` in whole voxels (exact; ties go up)."""
    p = np.asarray(point, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(p)):
        raise ValueError(f"point must be finite, got {p.tolist()}")
    return tuple(_voxel_index_1d(float(c), float(voxel_size)) for c in p)


def snap_to_grid(point, voxel_size: float) -> np.ndarray:
    """(3,) float64: ``point`` snapped per axis to the nearest multiple of ``voxel_size``."""
    index = voxel_index_of(point, voxel_size)
    return np.array([float(Fraction(k) * Fraction(voxel_size)) for k in index])


def build_cascades(camera_position, cascade_size: float, count: int, resolution: int, *,
                   bytes_per_voxel: int = 1, snap: bool = True) -> tuple[Cascade, ...]:
    """The cascades of one frame, centred on the camera.

    Parameters
    ----------
    camera_position : (3,) float
        World-space camera position (float64).
    cascade_size : float
        Side of Cascade_1.
    count, resolution : int
        Number of cascades; voxels per side (a power of two).
    snap : bool, keyword-only
        Snap each centre to its cascade's voxel grid (thesis 3.1). ``False`` centres the boxes
        exactly on the camera; it exists so that tests can show what snapping prevents.
    """
    if resolution < 1 or resolution & (resolution - 1):
        raise ValueError(f"resolution must be a power of two, got {resolution}")
    cam = np.asarray(camera_position, dtype=np.float64).reshape(3)
    cascades = []
    for i, side in enumerate(cascade_sides(cascade_size, count)):
        voxel = float(side) / resolution  # exact: resolution is a power of two
        if snap:
            index = voxel_index_of(cam, voxel)
            center = np.array([float(Fraction(k) * Fraction(voxel)) for k in index])
        else:
            index = voxel_index_of(cam, voxel)
            center = cam.copy()
        center.flags.writeable = False
        cascades.append(Cascade(i, float(side), resolution, voxel, index, center, bytes_per_voxel))
    return tuple(cascades)


def select_cascade(points, cascades, slack_voxels: float = 0.0) -> np.ndarray:
    """(n,) int: the lowest cascade whose closed box, grown by ``slack_voxels`` of its own voxels
    on every side, contains each point, -1 where none does. A receiver's cascade (the shader's
    ``select_receiver``) takes :data:`RECEIVER_SLACK_VOXELS`; a sample along a ray takes none."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.full(len(p), -1, dtype=np.int64)
    for cascade in reversed(cascades):  # lowest wins: assign from the top down
        out[cascade.contains(p, slack_voxels)] = cascade.index
    return out


def cascade_memory_bytes(resolution: int, bytes_per_voxel=1) -> int:
    """Theoretical texture bytes of one cascade: ``resolution**3 * bytes_per_voxel`` (thesis 4),
    rounded up to a whole byte (``bytes_per_voxel`` may be a fraction: 1/8 for one bit)."""
    bits = int(resolution) ** 3 * Fraction(bytes_per_voxel) * 8
    return int(-(-bits // 8))


def total_memory_bytes(count: int, resolution: int, bytes_per_voxel: int = 1) -> int:
    return int(count) * cascade_memory_bytes(resolution, bytes_per_voxel)
