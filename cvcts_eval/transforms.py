"""Camera and projection matrices (OpenGL conventions, column vectors), float64 numpy. No GL."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["look_at", "perspective", "pixel_rays"]


def look_at(eye, target, up) -> np.ndarray:
    """(4, 4) view matrix: world to camera space (camera looks down -z)."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """(4, 4) OpenGL perspective projection (clip z in [-w, w])."""
    t = 1.0 / math.tan(math.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = t / aspect, t
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def pixel_rays(camera, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Camera rays through pixel centres, row 0 at the top of the image.

    Returns
    -------
    origins : (height, width, 3) float64
    directions : (height, width, 3) float64, unit
    """
    view = look_at(camera.position, camera.target, camera.up)
    rot = view[:3, :3].T  # camera to world
    t = math.tan(math.radians(camera.fov_y_deg) / 2.0)
    aspect = width / height
    x = ((np.arange(width) + 0.5) / width * 2.0 - 1.0) * t * aspect
    y = (1.0 - (np.arange(height) + 0.5) / height * 2.0) * t
    d = np.stack(np.broadcast_arrays(x[None, :], y[:, None], -np.ones((height, width))), axis=-1)
    d = d @ rot.T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = np.broadcast_to(np.asarray(camera.position, dtype=np.float64), d.shape).copy()
    return o, d
