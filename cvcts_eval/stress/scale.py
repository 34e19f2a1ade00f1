"""The ``scale`` case: box_plane scaled by 1e-3 and 1e3 with every length of its settings scaled
alike (:func:`scaled_overrides`); the scores should be those at scale 1."""

from __future__ import annotations

from collections.abc import Sequence

from ..methods import method_module
from ..scene import load_scene
from .jobs import BOX, ONE_FRAME, Case, Job, methods_with, num, setting, settings_of, vec

__all__ = ["scaled_overrides", "CASE"]


def scaled_overrides(config, s: float) -> list[str]:
    """``--set`` overrides that scale every length of ``config`` (a ``SceneConfig``) by ``s``:
    the camera, the light's position and radius, each object's placement and size, and each method's
    lengths (its module's ``length_settings``: the cascades' side, the methods' distances).
    Angles, resolutions and biases given in voxels or texels stay."""
    cam = config.camera
    out = [f"camera.position={vec(c * s for c in cam.position)}",
           f"camera.target={vec(c * s for c in cam.target)}",
           f"camera.near={num(cam.near * s)}", f"camera.far={num(cam.far * s)}"]
    if config.light.position is not None:
        out.append(f"light.position={vec(c * s for c in config.light.position)}")
    if config.light.radius:
        out.append(f"light.radius={num(config.light.radius * s)}")
    for i, o in enumerate(config.objects):
        key = f"objects.{i}."
        out.append(f"{key}translate={vec(c * s for c in o.translate)}")
        if o.copy_spacing is not None:
            out.append(f"{key}copy_spacing={num(o.copy_spacing * s)}")
        if o.mesh is not None:
            out.append(f"{key}fit_size={num(o.fit_size * s)}" if o.fit_size is not None
                       else f"{key}scale={vec(c * s for c in o.scale)}")
        elif o.primitive == "plane":
            out.append(f"{key}size={vec(c * s for c in o.size)}")
        elif o.primitive == "box":
            out.append(f"{key}extents={vec(c * s for c in o.extents)}")
        elif o.primitive == "sphere":
            out.append(f"{key}radius={num(o.radius * s)}")
    for m in methods_with("length_settings"):
        lengths = method_module(m).length_settings(settings_of(config, m))
        out += [setting(m, k, num(v * s)) for k, v in lengths.items()]
    return out


def _jobs(size: Sequence[str], scales=(1e-3, 1.0, 1e3)) -> list[Job]:
    config = load_scene(BOX, [*size, *ONE_FRAME]).config
    return [Job(BOX, (*size, *ONE_FRAME, *scaled_overrides(config, s)), {"scale": s})
            for s in scales]


CASE = Case("scale", _jobs, "box_plane scaled by 1e-3 and 1e3, its settings alike")
