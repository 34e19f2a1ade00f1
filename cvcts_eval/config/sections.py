"""The scene's shared sections read and checked: ``[camera]``, ``[light]``, ``[render]``,
``[[objects]]`` and ``[timing]`` (each method's section is read by its own ``parse_settings``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..methods.presets import GBUFFER_KINDS, PRESETS, RENDER_PRESETS
from .limits import PLACEMENT_BOUND, RENDER_BYTES_PER_PIXEL, RENDER_MAX_PIXELS, RENDER_MIN_SIDE
from .reader import SectionReader
from .settings import (LIGHT_MAX_ANGULAR_DIAMETER_DEG, LIGHT_TYPES, MOTIONS, PRIMITIVES,
                       SUN_ANGULAR_DIAMETER_DEG, CameraConfig, LightConfig, ObjectConfig,
                       RenderConfig, TimingConfig)

__all__ = ["parse_camera", "parse_light", "parse_render", "parse_object", "parse_timing"]


def _norm(v: Sequence[float]) -> float:
    return math.hypot(*v)  # no overflow to inf (or underflow to 0) for huge (tiny) components


def _cross(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def parse_camera(r: SectionReader) -> CameraConfig:
    position = r.vector("position", 3, bound=PLACEMENT_BOUND)
    target = r.vector("target", 3, bound=PLACEMENT_BOUND)
    up = r.vector("up", 3, (0.0, 1.0, 0.0), bound=PLACEMENT_BOUND)
    fov = r.number("fov_y_deg", 60.0, exclusive_minimum=0.0)
    if fov >= 180.0:
        raise r.fail("fov_y_deg", f"must be < 180, got {fov:g}")
    near = r.number("near", 0.1, positive=True, maximum=PLACEMENT_BOUND)
    far = r.number("far", 1000.0, positive=True, maximum=PLACEMENT_BOUND)
    if not far > near:
        raise r.fail("far", f"must be greater than near ({near:g}), got {far:g}")
    forward = [t - p for t, p in zip(target, position)]
    if _norm(forward) == 0.0:
        raise r.fail("target", "equals camera.position: the view direction is undefined")
    if _norm(up) == 0.0:
        raise r.fail("up", "has zero length")
    if _norm(_cross(forward, up)) <= 1e-12 * _norm(forward) * _norm(up):
        raise r.fail("up", "is parallel to the view direction (target - position)")
    r.finish()
    return CameraConfig(position=position, target=target, fov_y_deg=fov, near=near, far=far,
                        up=up)


def parse_light(r: SectionReader) -> LightConfig:
    """The only transformation on load: a directional light's direction is normalized. Its size
    (``angular_diameter_deg``, directional; ``radius``, point) is where penumbrae come from."""
    kind = r.string("type", "directional", choices=LIGHT_TYPES)
    if kind == "directional":
        direction = r.vector("direction", 3)   # normalized without overflow
        length = _norm(direction)
        if length == 0.0:
            raise r.fail("direction", "has zero length")
        for other in ("position", "radius"):
            if r.has(other):
                raise r.fail(other, f"only point lights have a {other} (light.type is "
                                    "'directional')")
        size = r.number("angular_diameter_deg", SUN_ANGULAR_DIAMETER_DEG, minimum=0.0,
                        maximum=LIGHT_MAX_ANGULAR_DIAMETER_DEG)
        r.finish()
        return LightConfig(type=kind, direction=tuple(c / length for c in direction),
                           position=None, angular_diameter_deg=size, radius=None)
    position = r.vector("position", 3, bound=PLACEMENT_BOUND)
    for other in ("direction", "angular_diameter_deg"):
        if r.has(other):
            article = "an" if other[0] in "aeiou" else "a"
            raise r.fail(other, f"only directional lights have {article} {other} (light.type is "
                                "'point')")
    radius = r.number("radius", 0.0, minimum=0.0, maximum=PLACEMENT_BOUND)
    r.finish()
    return LightConfig(type=kind, direction=None, position=position, angular_diameter_deg=None,
                       radius=radius)


def parse_render(r: SectionReader) -> RenderConfig:
    # at least RENDER_MIN_SIDE: SSIM's window (3x3 at the least) and the metrics' edge band
    width = r.integer("width", 720, minimum=RENDER_MIN_SIDE, maximum=16384)
    height = r.integer("height", 720, minimum=RENDER_MIN_SIDE, maximum=16384)
    if width * height > RENDER_MAX_PIXELS:
        side = "height" if r.key("height") in r.overridden else "width"
        raise r.fail(side, f"{width} x {height} = {width * height:,} pixels, over the "
                           f"{RENDER_MAX_PIXELS:,} (4096^2) the render targets may have (about "
                           f"{RENDER_BYTES_PER_PIXEL} bytes a pixel across the G-buffer and the "
                           f"methods' outputs: "
                           f"{width * height * RENDER_BYTES_PER_PIXEL / 2**30:.1f} GB here)")
    preset = r.string("preset", "optimized", choices=PRESETS)
    defaults = RENDER_PRESETS[preset]
    gbuffer = r.string("gbuffer", defaults.get("gbuffer", RenderConfig.gbuffer),
                       choices=GBUFFER_KINDS)
    count_work = r.boolean("count_work", RenderConfig.count_work)
    r.finish()
    return RenderConfig(width=width, height=height, preset=preset, gbuffer=gbuffer,
                        count_work=count_work)


def parse_object(r: SectionReader, folder: Path) -> ObjectConfig:
    """One ``[[objects]]`` table: exactly one of a mesh (relative to ``folder``) or a primitive,
    then its placement."""
    has_mesh, has_primitive = r.has("mesh"), r.has("primitive")
    if has_mesh == has_primitive:
        raise r.fail("", "needs exactly one of 'mesh' or 'primitive'")
    kw: dict[str, Any] = {}
    if has_mesh:
        rel = r.string("mesh")
        if not rel:
            raise r.fail("mesh", "is empty")
        if "\0" in rel:
            raise r.fail("mesh", "contains a NUL character")
        kw["mesh"] = (folder / rel).resolve()
        kw["subdivide"] = r.integer("subdivide", 0, minimum=0, maximum=4)
    else:
        primitive = r.string("primitive", choices=PRIMITIVES)
        kw["primitive"] = primitive
        if primitive == "plane":
            kw["size"] = r.vector("size", 2, (1.0, 1.0), positive=True)
        elif primitive == "box":
            kw["extents"] = r.vector("extents", 3, (1.0, 1.0, 1.0), positive=True)
        else:
            kw["radius"] = r.number("radius", 1.0, positive=True)
            kw["sphere_subdivisions"] = r.integer("subdivisions", 3, minimum=0, maximum=6)
    if r.has("fit_size") and r.has("scale"):
        raise r.fail("scale", "give either 'fit_size' or 'scale', not both")
    kw["fit_size"] = r.number("fit_size", None, positive=True, maximum=PLACEMENT_BOUND)
    scale = r.raw("scale", 1.0)
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        kw["scale"] = (r.number("scale", 1.0, positive=True, maximum=PLACEMENT_BOUND),) * 3
    else:
        kw["scale"] = r.vector("scale", 3, positive=True, bound=PLACEMENT_BOUND)
    kw["rotate_deg"] = r.vector("rotate_deg", 3, (0.0, 0.0, 0.0))
    kw["place_on_ground"] = r.boolean("place_on_ground", False)
    kw["translate"] = r.vector("translate", 3, (0.0, 0.0, 0.0), bound=PLACEMENT_BOUND)
    color = r.vector("color", 3, (0.8, 0.8, 0.8))
    if any(not 0.0 <= c <= 1.0 for c in color):
        raise r.fail("color", f"components must lie in [0, 1], got {list(color)}")
    kw["color"] = color
    kw["copies"] = r.integer("copies", 1, minimum=1, maximum=64)
    kw["copy_spacing"] = r.number("copy_spacing", None, positive=True)
    r.finish()
    return ObjectConfig(**kw)


def parse_timing(r: SectionReader) -> TimingConfig:
    frames = r.integer("frames", 5, minimum=1, maximum=100_000)
    warmup = r.integer("warmup", 1, minimum=0, maximum=100_000)
    repeats = r.integer("repeats", 1, minimum=1, maximum=1000)
    motion = r.string("motion", "dynamic", choices=MOTIONS)
    r.finish()
    return TimingConfig(frames=frames, warmup=warmup, repeats=repeats, motion=motion)
