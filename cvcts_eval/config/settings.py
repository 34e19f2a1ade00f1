"""The scene's own settings: frozen dataclasses of the shared sections, and the whole scene.

``[camera]``, ``[light]``, ``[render]``, ``[[objects]]`` and ``[timing]`` are read into the
dataclasses here (:mod:`.sections`); each shadow method's section is read into its own settings
dataclass (``methods/<name>/settings.py``) and held in :attr:`SceneConfig.methods`. Field names
and order are part of every record id (the record hashes the resolved settings): never reorder.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..methods.presets import DEFAULT_GBUFFER

__all__ = ["Vec3", "PRIMITIVES", "LIGHT_TYPES", "MOTIONS", "CameraConfig", "LightConfig",
           "RenderConfig", "ObjectConfig", "TimingConfig", "SceneConfig", "as_dict",
           "ADDED_SETTINGS", "SUN_ANGULAR_DIAMETER_DEG", "LIGHT_MAX_ANGULAR_DIAMETER_DEG"]

#: The shared sections' settings added after records were first written, at the value that does
#: what records without them measured (:func:`cvcts_eval.records.added_settings`).
ADDED_SETTINGS = {"render.count_work": False}

Vec3 = tuple[float, float, float]

#: A directional light's ``angular_diameter_deg`` where the scene does not say: the sun's disc,
#: about 0.53 degrees seen from the Earth.
SUN_ANGULAR_DIAMETER_DEG = 0.53
#: The widest directional light a scene may have (a soft reference of 16 rays a pixel and CSM's
#: PCSS kernel stay meaningful well inside it).
LIGHT_MAX_ANGULAR_DIAMETER_DEG = 30.0

PRIMITIVES = ("plane", "box", "sphere")
LIGHT_TYPES = ("directional", "point")
#: ``[timing] motion``: whether the scene's geometry counts as moved every frame.
MOTIONS = ("dynamic", "static")


@dataclass(frozen=True)
class CameraConfig:
    position: Vec3
    target: Vec3
    fov_y_deg: float = 60.0
    near: float = 0.1
    far: float = 1000.0
    up: Vec3 = (0.0, 1.0, 0.0)


@dataclass(frozen=True)
class LightConfig:
    type: str = "directional"
    #: Unit vector from the scene toward the light (directional lights only).
    direction: Vec3 | None = None
    #: World position (point lights only).
    position: Vec3 | None = None
    #: Full angle the light's disc subtends, degrees (directional lights only; on load
    #: :data:`SUN_ANGULAR_DIAMETER_DEG` when the scene does not say). Its penumbrae come from it:
    #: the soft reference traces this cone, CVCTS's ``cone_aperture_deg = "light"`` and CSM's PCSS
    #: use it.
    angular_diameter_deg: float | None = None
    #: Radius of a spherical light, world units (point lights only; 0: a point, no penumbra).
    radius: float | None = None

    def sin_half_angle(self, distance):
        """Sine of the half angle a point light's sphere subtends from points ``distance`` from
        its centre (an array gives an array): 1 (a hemisphere) from inside it, 0 for a point.
        (A directional light's is its ``angular_diameter_deg``, the same from everywhere.)"""
        d = np.asarray(distance, np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(d > 0.0, (self.radius or 0.0) / d, 1.0)
        return np.minimum(s, 1.0) if (self.radius or 0.0) > 0.0 else np.zeros_like(d)


@dataclass(frozen=True)
class RenderConfig:
    width: int = 720
    height: int = 720
    #: One of :data:`~cvcts_eval.methods.presets.PRESETS`: recorded in every record's ``preset``
    #: column.
    preset: str = "optimized"
    #: One of :data:`~cvcts_eval.methods.presets.GBUFFER_KINDS`: how the shared G-buffer is drawn.
    gbuffer: str = DEFAULT_GBUFFER
    #: Every pass counts its work (:mod:`cvcts_eval.gl.work`; the record's ``work.*`` columns).
    #: Off by default: the counters' atomics cost GPU time, so a counted run's times are not
    #: those of the uncounted passes.
    count_work: bool = False


@dataclass(frozen=True)
class ObjectConfig:
    #: Absolute path of the mesh file (resolved against the scene file's folder), or None.
    mesh: Path | None = None
    primitive: str | None = None
    subdivide: int = 0
    fit_size: float | None = None
    scale: Vec3 = (1.0, 1.0, 1.0)
    rotate_deg: Vec3 = (0.0, 0.0, 0.0)
    place_on_ground: bool = False
    translate: Vec3 = (0.0, 0.0, 0.0)
    color: Vec3 = (0.8, 0.8, 0.8)
    #: plane: (sx, sz); box: extents (x, y, z); sphere: radius and icosphere subdivisions.
    size: tuple[float, float] = (1.0, 1.0)
    extents: Vec3 = (1.0, 1.0, 1.0)
    radius: float = 1.0
    sphere_subdivisions: int = 3
    #: Copies of the placed object on a square-ish grid of the x/z plane (ceil(sqrt(copies))
    #: columns), the first at the placed position, the rest toward +x and -z (thesis Figure 4.7).
    copies: int = 1
    #: Distance between neighbouring copies; None = 1.25 x the largest horizontal (x/z) extent.
    copy_spacing: float | None = None

    @property
    def label(self) -> str:
        return self.mesh.name if self.mesh is not None else str(self.primitive)


@dataclass(frozen=True)
class TimingConfig:
    """Frame protocol. ``render`` defaults to a short run; the thesis used 110/10/3."""

    frames: int = 5
    warmup: int = 1
    repeats: int = 1
    #: "dynamic" (the thesis's protocol): every frame counts as one in which the scene's geometry
    #: moved, so nothing drawn from it may be reused from the last frame. "static": the scene
    #: stands still, and a method's ``reuse`` skip may keep what it drew last frame.
    motion: str = "dynamic"


@dataclass(frozen=True)
class SceneConfig:
    name: str
    source: Path
    camera: CameraConfig
    light: LightConfig
    render: RenderConfig = field(default_factory=RenderConfig)
    objects: tuple[ObjectConfig, ...] = ()
    timing: TimingConfig = field(default_factory=TimingConfig)
    #: Each registered shadow method's settings, by its section name (see
    #: :mod:`cvcts_eval.methods`); also readable as attributes (``config.<section>``).
    methods: Mapping[str, Any] = field(default_factory=dict)
    #: The overrides applied on top of the file, as given (for the record).
    overrides: tuple[str, ...] = ()

    def __getattr__(self, name: str) -> Any:
        # only reached for names that are not fields: the method sections
        methods = self.__dict__.get("methods", {})
        if name in methods:
            return methods[name]
        raise AttributeError(f"{type(self).__name__!r} has no attribute or method section {name!r}")


def as_dict(obj: Any) -> Any:
    """Dataclasses, tuples and paths to plain JSON-ready values (for records and summaries).

    A :class:`SceneConfig`'s method sections come out beside the others (``"<section>": {...}``),
    as the scene file has them."""
    if isinstance(obj, SceneConfig):
        out = {f.name: as_dict(getattr(obj, f.name)) for f in fields(obj) if f.name != "methods"}
        out.update(as_dict(obj.methods))
        return out
    if hasattr(obj, "__dataclass_fields__"):
        return {f.name: as_dict(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [as_dict(v) for v in obj]
    if isinstance(obj, Mapping):
        return {str(k): as_dict(v) for k, v in obj.items()}
    if isinstance(obj, Path):
        return str(obj)
    return obj
