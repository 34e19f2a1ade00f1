"""The math of the cascaded-shadow-map baseline, in float64 numpy. No GL.

Practical split scheme (Zhang et al. 2006): each split distance blends the logarithmic and the
uniform split with ``lambda``. Stable cascades (as in MJP's Shadows sample): each cascade's
light-space box is the bounding sphere of its slice of the camera frustum (so its size does not
change as the camera turns), and its origin is snapped to whole shadow-map texels in light space
(so it does not shimmer as the camera moves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...transforms import look_at

__all__ = ["practical_splits", "frustum_slice_corners", "CsmCascade", "fit_cascades",
           "light_basis"]


def practical_splits(near: float, far: float, count: int, split_lambda: float) -> np.ndarray:
    """(count + 1,) view distances ``near = d_0 < d_1 < ... < d_count = far``."""
    if not 0 < near < far or count < 1 or not 0.0 <= split_lambda <= 1.0:
        raise ValueError("need 0 < near < far, count >= 1, 0 <= lambda <= 1")
    p = np.arange(count + 1) / count
    log = near * (far / near) ** p
    uniform = near + (far - near) * p
    d = split_lambda * log + (1.0 - split_lambda) * uniform
    d[0], d[-1] = near, far
    return d


def frustum_slice_corners(camera, aspect: float, d_near: float, d_far: float) -> np.ndarray:
    """(8, 3) world corners of the camera frustum between view distances d_near and d_far."""
    view = look_at(camera.position, camera.target, camera.up)
    rot = view[:3, :3].T
    t = math.tan(math.radians(camera.fov_y_deg) / 2.0)
    corners = []
    for d in (d_near, d_far):
        for sx in (-1, 1):
            for sy in (-1, 1):
                corners.append([sx * t * aspect * d, sy * t * d, -d])
    return np.asarray(camera.position, np.float64) + np.asarray(corners) @ rot.T


def light_basis(to_light) -> np.ndarray:
    """(3, 3) rows: light-space x, y and z (z points toward the light), right-handed."""
    z = np.asarray(to_light, np.float64)
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


@dataclass(frozen=True)
class CsmCascade:
    """One shadow-map cascade, all in float64 world units.

    ``center`` is the light-space box centre (in world space, texel-snapped when stable),
    ``radius`` the half-width of the square orthographic window, ``depth_min``/``depth_max`` the
    light-space z range (z toward the light) covering every caster in the scene, ``split_near``
    and ``split_far`` the view distances the cascade serves.
    """

    index: int
    center: np.ndarray
    radius: float
    depth_min: float
    depth_max: float
    split_near: float
    split_far: float
    resolution: int
    basis: np.ndarray

    @property
    def texel_size(self) -> float:
        return 2.0 * self.radius / self.resolution

    def summary(self) -> dict:
        return {"index": self.index, "split_near": self.split_near, "split_far": self.split_far,
                "radius": self.radius, "texel_size": self.texel_size,
                "resolution": self.resolution, "center": [float(v) for v in self.center]}

    def light_matrix(self, origin) -> np.ndarray:
        """(4, 4) world-relative-to-``origin`` to clip space: x, y in [-1, 1] over the window,
        z in [-1, 1] over [depth_min, depth_max] (z grows toward the light, so larger clip z is
        nearer the light)."""
        c = self.basis @ (self.center - np.asarray(origin, np.float64))
        m = np.eye(4)
        m[:3, :3] = self.basis
        m[:3, 3] = -c
        scale = np.diag([1.0 / self.radius, 1.0 / self.radius,
                         2.0 / (self.depth_max - self.depth_min), 1.0])
        shift = np.eye(4)
        shift[2, 3] = -(self.depth_min + self.depth_max) / (self.depth_max - self.depth_min)
        return shift @ scale @ m


def fit_cascades(camera, aspect: float, to_light, scene_bounds, *, count: int,
                 split_lambda: float, max_distance: float, resolution: int,
                 stable: bool = True, radius_step: float | None = None
                 ) -> tuple[CsmCascade, ...]:
    """The cascades of one frame.

    Depth ranges cover the whole scene box along the light, so casters outside a slice still
    cast into it (no pancaking needed). Stable cascades snap to a texel grid anchored at the
    centre of the scene box, in float64, and round their radius up to a step of 1/1024 of the
    slice's far distance: both move and scale with the scene, so the scene and camera translated or
    scaled together give the same shadow maps (no absolute length enters). ``radius_step``: a
    fixed step in world units instead (what the rounding was before: 1/16, which ties the maps to
    the unit of length).
    """
    basis = light_basis(to_light)
    far = min(camera.far, max_distance)
    splits = practical_splits(camera.near, far, count, split_lambda)
    lo, hi = np.asarray(scene_bounds[0], np.float64), np.asarray(scene_bounds[1], np.float64)
    anchor = (lo + hi) * 0.5
    box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    out = []
    for i in range(count):
        corners = frustum_slice_corners(camera, aspect, splits[i], splits[i + 1])
        if stable:
            center = corners.mean(axis=0)
            radius = float(np.max(np.linalg.norm(corners - center, axis=1)))
            step = splits[i + 1] / 1024.0 if radius_step is None else float(radius_step)
            radius = math.ceil(radius / step) * step
            texel = 2.0 * radius / resolution
            ls = basis @ (center - anchor)
            ls[:2] = np.round(ls[:2] / texel) * texel   # whole texels in light space
            center = anchor + basis.T @ ls
        else:
            ls = corners @ basis.T
            mn, mx = ls.min(0), ls.max(0)
            radius = float(max(mx[0] - mn[0], mx[1] - mn[1]) / 2.0)
            center = basis.T @ ((mn + mx) / 2.0)
        z_center = float(basis[2] @ center)
        z = box @ basis[2]
        pad = 1e-3 * (float(np.max(hi - lo)) or radius)
        out.append(CsmCascade(i, center, radius, float(z.min() - z_center - pad),
                              float(z.max() - z_center + pad), float(splits[i]),
                              float(splits[i + 1]), resolution, basis))
    return tuple(out)
