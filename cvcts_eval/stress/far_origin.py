"""The ``far-origin`` case: box_plane and its camera moved by ``(x, 0, -2x)`` for x up to 1e7 and
1e9 (:func:`moved_overrides`); the scores should be those at the origin. At 1e13 the placement
leaves the bound the scene reader accepts (``config.PLACEMENT_BOUND``): the row records the
refusal."""

from __future__ import annotations

from collections.abc import Sequence

from ..scene import load_scene
from .jobs import BOX, ONE_FRAME, Case, Job, vec

__all__ = ["moved_overrides", "CASE"]


def moved_overrides(config, offset: Sequence[float]) -> list[str]:
    """``--set`` overrides that move every object, the camera and a point light by ``offset``."""
    d = [float(c) for c in offset]
    cam = config.camera
    out = [f"camera.position={vec(a + b for a, b in zip(cam.position, d))}",
           f"camera.target={vec(a + b for a, b in zip(cam.target, d))}"]
    if config.light.position is not None:
        out.append(f"light.position={vec(a + b for a, b in zip(config.light.position, d))}")
    out += [f"objects.{i}.translate={vec(a + b for a, b in zip(o.translate, d))}"
            for i, o in enumerate(config.objects)]
    return out


def _jobs(size: Sequence[str], shifts=(0.0, 1e3, 1e4, 1e5, 1e6, 1e7, 1e9, 1e13)) -> list[Job]:
    config = load_scene(BOX, [*size, *ONE_FRAME]).config
    return [Job(BOX, (*size, *ONE_FRAME, *moved_overrides(config, (x, 0.0, -2.0 * x))),
                {"shift": x}) for x in shifts]


CASE = Case("far-origin", _jobs, "box_plane and its camera moved by (x, 0, -2x)")
