"""The ``elevation`` case: a directional light 90 to 1 degrees above the ground, on the bare plane
(any shadow is acne) and on a box standing on it (``scenes/stress/standing_box.toml``: false
shadow and false lit against the elevation, its shadow in view down to 1 degree); at
:data:`GRAZING` (2 and 1 degrees) also each method with each of its remedies (its module's
``GRAZING_REMEDIES``: settings that remove its acne there, and what they cost in false lit)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..methods import method_label, method_module
from .jobs import (ONE_FRAME, PLANE, STANDING, Case, Job, and_list, methods_with, setting,
                   vec)

__all__ = ["sun", "grazing_remedies", "GRAZING", "CASE"]

#: The elevations (degrees) at which each remedy is measured beside the defaults.
GRAZING = (2.0, 1.0)


def sun(elevation_deg: float, azimuth_deg: float = 0.0) -> list[float]:
    """The unit vector toward a sun ``elevation_deg`` above the ground (y up), from azimuth
    ``azimuth_deg`` (0: +x, 90: +z)."""
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    v = [math.cos(e) * math.cos(a), math.sin(e), math.cos(e) * math.sin(a)]
    return [0.0 if abs(c) < 1e-15 else c for c in v]


def grazing_remedies() -> tuple[tuple[str, str, tuple[str, ...]], ...]:
    """``(method, label, overrides)`` of each remedy a method's module names in
    ``GRAZING_REMEDIES`` (``key=value`` in its section, several separated by spaces; the label
    is that text)."""
    return tuple((m, text, tuple(setting(m, *kv.split("=", 1)) for kv in text.split()))
                 for m in methods_with("GRAZING_REMEDIES")
                 for text in method_module(m).GRAZING_REMEDIES)


def _jobs(size: Sequence[str], elevations=(90.0, 45.0, 15.0, 5.0, 2.0, 1.0), remedies=None,
          grazing=GRAZING) -> list[Job]:
    remedies = grazing_remedies() if remedies is None else remedies
    scenes = ((PLANE, "plane"), (STANDING, "standing_box"))
    jobs = [Job(path, (*size, *ONE_FRAME, f"light.direction={vec(sun(e))}"),
                {"elevation_deg": e, "scene": name, "setting": "defaults"})
            for e in elevations for path, name in scenes]
    jobs += [Job(path, (*size, *ONE_FRAME, f"light.direction={vec(sun(e))}", *extra),
                 {"elevation_deg": e, "scene": name, "setting": label}, (method,))
             for method, label, extra in remedies for e in grazing for path, name in scenes]
    return jobs


CASE = Case("elevation", _jobs,
            "a sun 90 to 1 degrees high on the bare plane and on a box standing on it; at "
            f"{and_list(f'{e:g}' for e in GRAZING)} degrees "
            f"{and_list(method_label(m) for m in methods_with('GRAZING_REMEDIES'))}'s acne "
            "remedies too")
