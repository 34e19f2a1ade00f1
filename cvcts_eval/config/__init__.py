"""Scene files (TOML) into frozen dataclasses, with every check of user input.

The contract (``scenes/dragon_plane.toml`` is the worked example)::

    name = "dragon_plane"
    [camera]   position, target, fov_y_deg, near, far, up (y is up by default)
    [light]    type = "directional" (direction: from the scene TOWARD the light; angular_diameter_deg,
               0.53 the sun's) | "point" (position; radius, 0 a point)
    [render]   width, height, preset, gbuffer
    [[objects]] mesh = "relative/path.ply" | primitive = "plane" | "box" | "sphere", transforms, color
    [<method>] each registered shadow method's own section (see cvcts_eval.methods)
    [timing]   frames, warmup, repeats, motion

Unknown keys, wrong types and bad values raise :class:`~cvcts_eval.errors.ConfigError` naming the
file (or ``--set`` for a command-line override), the dotted key and the reason. Nothing is
silently repaired: the only transformation on load is normalizing the light direction, which the
contract asks for.

The package, bottom to top: :mod:`.reader` (the validating reader of one table),
:mod:`.overrides` (``--set``), :mod:`.limits` (sizes, and the render against GL),
:mod:`.settings` (the shared sections' dataclasses and the whole scene), :mod:`.sections`
(reading the shared sections) and :mod:`.loader` (a file into a scene; each method's section is
read by the method's own parser, found through the registry). A method's settings live in its
own package (``cvcts_eval/methods/<name>/settings.py``), never here.
"""

from __future__ import annotations

from ..methods.presets import GBUFFER_KINDS, PRESETS, RENDER_PRESETS
from .limits import (PLACEMENT_BOUND, RENDER_BYTES_PER_PIXEL, RENDER_MAX_PIXELS, RENDER_MIN_SIDE,
                     SCENE_MAX_BYTES, SOFT_RAYS_MAX, check_render_against_gl, check_soft_rays,
                     origin_of)
from .loader import load_scene_config, parse_scene_config, scene_files
from .overrides import apply_overrides, parse_override
from .reader import SectionReader, describe, section
from .settings import (CameraConfig, LightConfig, ObjectConfig, RenderConfig, SceneConfig,
                       TimingConfig, as_dict)

__all__ = [
    "CameraConfig", "LightConfig", "RenderConfig", "ObjectConfig", "TimingConfig", "SceneConfig",
    "as_dict", "load_scene_config", "parse_scene_config", "scene_files", "parse_override",
    "apply_overrides", "SectionReader", "section", "describe", "check_render_against_gl",
    "check_soft_rays", "origin_of", "SOFT_RAYS_MAX", "SCENE_MAX_BYTES", "RENDER_MAX_PIXELS",
    "RENDER_BYTES_PER_PIXEL", "PLACEMENT_BOUND", "RENDER_MIN_SIDE", "PRESETS", "GBUFFER_KINDS",
    "RENDER_PRESETS",
]
