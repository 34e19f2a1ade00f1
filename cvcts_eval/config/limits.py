"""Size limits of a scene, and the checks of its settings against what the GL driver offers.

The limits here are those every scene shares (file size, render size, placement bounds, the soft
reference's rays); a method's own limits live with its settings (``methods/<name>/settings.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..files import LIMITS

__all__ = ["add_reference_options", "SCENE_MAX_BYTES", "RENDER_MAX_PIXELS", "RENDER_BYTES_PER_PIXEL", "PLACEMENT_BOUND",
           "RENDER_MIN_SIDE", "SOFT_RAYS_MAX", "check_soft_rays", "origin_of",
           "check_render_against_gl"]

#: Rays a pixel of the soft reference (``--soft-rays``): Embree traces width x height x N.
SOFT_RAYS_MAX = 1024
#: The largest scene file read (a scene is a few hundred lines; meshes are separate files).
SCENE_MAX_BYTES = LIMITS["scene"]
#: The most pixels a render may have (16384^2 was accepted and then failed with "framebuffer
#: not complete"): the G-buffer (RGBA32F position and normal, albedo, depth), each method's
#: outputs (shadow, image, samples, ray) and the read-backs take about this many bytes a pixel.
RENDER_MAX_PIXELS = 4096 * 4096
RENDER_BYTES_PER_PIXEL = 100
#: The largest ``fit_size``, ``scale`` and ``translate`` component, camera and light coordinate,
#: and near/far distance: placed vertices and the view stay finite in float64 with room to spare
#: (far geometry is then judged by scene.check_precision).
PLACEMENT_BOUND = 1e12
#: The least render width and height: the comparisons' SSIM needs a window of 3x3 pixels or more
#: and the edge band of "mismatch away from edges" a few pixels either side of a boundary.
RENDER_MIN_SIDE = 8


def check_soft_rays(value) -> int:
    """``--soft-rays``: an integer from 0 to :data:`SOFT_RAYS_MAX`, else a ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= SOFT_RAYS_MAX:
        raise ConfigError("--soft-rays", "-", f"must be 0 to {SOFT_RAYS_MAX}, got {value}")
    return value


def add_reference_options(parser, voxel_truth_help: str) -> None:
    """``--soft-rays N`` and ``--no-voxel-truth``: what a scoring command (``compare``,
    ``sweep``) traces besides the hard reference; ``voxel_truth_help`` is the latter's help."""
    parser.add_argument("--soft-rays", type=int, default=16, metavar="N",
                        help="rays per pixel of the soft (cone) reference; 0 skips it "
                             "(default 16)")
    parser.add_argument("--no-voxel-truth", dest="voxel_truth", action="store_false",
                        help=voxel_truth_help)


def origin_of(config) -> Callable[[str], str | Path]:
    """``key -> "--set"`` for keys of ``config`` (a SceneConfig) overridden on the command line,
    else the scene file."""
    overridden = {o.split("=", 1)[0].strip() for o in config.overrides}
    return lambda key: "--set" if key in overridden else config.source


def check_render_against_gl(config, limits: Mapping[str, Any]) -> None:
    """The render size against GL_MAX_TEXTURE_SIZE, before any G-buffer is allocated."""
    origin = origin_of(config)
    for axis, size in (("width", config.render.width), ("height", config.render.height)):
        if size > int(limits["max_texture_size"]):
            raise ConfigError(origin(f"render.{axis}"), f"render.{axis}", f"{size} exceeds this "
                              f"driver's GL_MAX_TEXTURE_SIZE {limits['max_texture_size']}")
