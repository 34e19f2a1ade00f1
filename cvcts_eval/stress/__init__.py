"""The numerical stress suite (issue 10): each case renders a family of scenes with every method
it applies to, scores every frame against Embree on the same pixels, and returns one row per
(frame, method).

One module a case, each returning its frames as jobs (see its docstring):

``scale`` (:mod:`.scale`)
    A scene scaled by 1e-3 and 1e3 with every length of its settings scaled alike.
``far-origin`` (:mod:`.far_origin`)
    The scene and its camera moved by ``(x, 0, -2x)`` for x up to 1e9; 1e13 is refused.
``elevation`` (:mod:`.elevation`)
    A sun 90 to 1 degrees high on a bare plane and a standing box; at 2 and 1 degrees each
    method's acne remedies.
``thin-wall`` (:mod:`.thin_wall`)
    A wall 0.05 to 4 finest voxels thick, in each cascade and orientation, at two phases of the
    voxel grid: the light leaking through it.
``seams`` (:mod:`.seams`)
    A fence's shadow across the cascade boundaries with each method's blend: the error against
    the distance to a boundary.
``camera-path`` (:mod:`.camera_path`)
    Sub-voxel and multi-voxel moves and a turn: the pixels that flicker between frames.

Layers, each importing only those above it: :mod:`.jobs` (the scenes, the sizes, a scored
frame), the six case modules, :mod:`.cases` (their order), :mod:`.page` (figures and
``index.md``, from rows only), :mod:`.suite` (the driver). No module here names a method: every
registered method (:mod:`cvcts_eval.methods`) is scored where the case needs nothing of it, and a
case that varies a method's own setting asks that method's module for it (``STRESS_SMALL``,
``length_settings``, ``GRAZING_REMEDIES``, ``WALL_VARIANTS``, ``SNAP_KEY``, ``STABLE_KEY``,
``SEAM_BLEND``).

Run ``cvcts-eval stress --out DIR`` (or :func:`run_stress`): ``DIR/stress.json`` holds every row,
``DIR/<case>.png`` one figure a case, ``DIR/index.md`` the tables and the headline figures. The
default size is small (96 x 96 pixels, 3 x 128^3 voxels, 4 x 1024^2 shadow texels: llvmpipe's);
``--full`` renders at the scenes' own size and the methods' defaults (a GPU's job).
"""

from __future__ import annotations

from .camera_path import PATH, PATH_DIRECTION, flicker, path_cameras
from .cases import CASES
from .elevation import sun
from .far_origin import moved_overrides
from .jobs import (BOX, FULL, ONE_FRAME, PLANE, QUICK, SCORES, SEAMS, STANDING, WALL, mask_scores,
                   score, vec)
from .page import figure_writers, headlines, index_markdown, path_summary, wall_summary
from .scale import scaled_overrides
from .seams import depth_seam_distance, seam_distance, seam_jump
from .suite import run_case, run_stress
from .thin_wall import leak_onset, shadow_interior, wall_anchor, wall_region

__all__ = ["CASES", "QUICK", "FULL", "ONE_FRAME", "SCORES", "BOX", "PLANE", "WALL", "SEAMS",
           "STANDING", "scaled_overrides", "moved_overrides", "score", "mask_scores", "vec",
           "run_case", "run_stress", "leak_onset", "flicker", "path_cameras", "PATH",
           "PATH_DIRECTION", "sun", "seam_distance", "depth_seam_distance", "seam_jump",
           "wall_region", "wall_anchor", "shadow_interior", "headlines",
           "figure_writers", "index_markdown", "wall_summary", "path_summary"]
