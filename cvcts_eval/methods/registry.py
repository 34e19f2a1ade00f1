"""The registry of shadow methods: ``name -> module``, and what the rest asks of a method.

Commands, sweeps, the regression suite and the report find methods here and name none of them:
adding a technique is one package (its settings, its GL class) plus one line in
:data:`REGISTRY`.

A method module defines:

- ``NAME``, ``LABEL`` (for tables and plots) and ``SECTION`` (its scene-file section, ``[cvcts]``);
- ``parse_settings(reader)``: its section, validated (``reader`` is a
  :class:`cvcts_eval.config.reader.SectionReader`), returning a frozen settings dataclass;
- ``applies(scene) -> (bool, reason)``: whether it can render the scene at all (no GL);
- ``theoretical_memory_bytes(config) -> int``: what its textures need, before allocating (no GL);
- ``Method``: the class implementing :class:`~cvcts_eval.methods.protocol.ShadowMethod`, built by
  the frame renderer (:class:`cvcts_eval.gl.frame.FrameRenderer`); its module imports moderngl
  only inside methods;
- optionally ``check_scene(settings, config, reader)``: checks of its settings against the shared
  sections (``config`` the :class:`~cvcts_eval.config.settings.SceneConfig`, ``reader`` the scene
  file's top-level reader, for ``reader.fail("<section>.<key>", reason)``);
- optionally ``DEFAULT_POINT`` (the settings, by key, that make a point "the default" in the
  report's findings) and ``SCALING`` (``(key, power, description)``: the setting whose size a
  pass's time is fitted against, e.g. cascade_resolution to the 3rd power).
- optionally ``software_frame_s(settings) -> (a, b)``: seconds a frame at ``settings`` takes
  on a software renderer, ``a + b x pixels`` (the estimate ``render`` and ``compare`` print),
  and ``voxel_truth_applies(settings) -> bool`` (whether ``compare`` and sweeps read its
  voxels back for a voxel truth, :mod:`cvcts_eval.runs.frames`);
- optionally ``PRESETS``: ``{preset name: {key: default}}``, the defaults each ``[render] preset``
  (:data:`cvcts_eval.methods.presets.PRESETS`) gives the section; keys the scene gives win. The
  report's speed-up table pairs records that differ only in these keys (and then ``DEFAULTS``,
  the section's dataclass with no keys given, is needed).
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

from ..errors import ConfigError
from .presets import render_path

__all__ = ["REGISTRY", "SUBJECT", "BASELINE", "method_names", "method_module", "method_class",
           "method_section", "method_label", "applies", "default_point", "scaling", "preset_keys",
           "path_settings", "software_frame_s", "voxel_truth_applies"]

#: name -> module. One line per method; the order is the order of tables and plots.
REGISTRY: dict[str, str] = {
    "cvcts": "cvcts_eval.methods.cvcts",
    "csm": "cvcts_eval.methods.csm",
}
#: The method under test (the thesis's) and the baseline it is held against, for the report's
#: findings ("the cheapest CVCTS point that matches CSM's default").
SUBJECT = "cvcts"
BASELINE = "csm"


def method_names() -> tuple[str, ...]:
    return tuple(REGISTRY)


def method_module(name: str) -> ModuleType:
    """The module of method ``name`` (imported on first use); unknown names are a ConfigError."""
    if name not in REGISTRY:
        raise ConfigError("--method", name, f"unknown shadow method; known: {', '.join(REGISTRY)}")
    return importlib.import_module(REGISTRY[name])


def method_class(name: str) -> type:
    return method_module(name).Method


def method_section(name: str) -> str:
    return method_module(name).SECTION


def method_label(name: str) -> str:
    return method_module(name).LABEL


def applies(name: str, scene) -> tuple[bool, str]:
    return method_module(name).applies(scene)


def default_point(name: str) -> dict:
    """``{"<section>.<key>": value}`` of method ``name``'s default point ({} if it has none)."""
    module = method_module(name)
    return {f"{module.SECTION}.{k}": v for k, v in getattr(module, "DEFAULT_POINT", {}).items()}


def software_frame_s(name: str, config) -> tuple[float, float] | None:
    """Method ``name``'s ``software_frame_s`` of its settings in ``config`` (a SceneConfig), or
    None when the module has none (see the module notes)."""
    module = method_module(name)
    found = getattr(module, "software_frame_s", None)
    return None if found is None else found(config.methods[module.SECTION])


def voxel_truth_applies(name: str, config) -> bool:
    """Whether ``compare`` traces method ``name``'s voxel truth at its settings in ``config``
    (the module's ``voxel_truth_applies``; True when it has none)."""
    module = method_module(name)
    found = getattr(module, "voxel_truth_applies", None)
    return True if found is None else bool(found(config.methods[module.SECTION]))


def scaling(name: str) -> tuple[str, int, str] | None:
    """``("<section>.<key>", power, description)`` or None (see the module notes)."""
    module = method_module(name)
    found = getattr(module, "SCALING", None)
    return None if found is None else (f"{module.SECTION}.{found[0]}", found[1], found[2])


def path_settings(name: str, preset: str) -> dict[str, Any]:
    """``section.key -> value`` of every key some preset of method ``name`` sets, as ``preset``
    resolves it (the preset's value, else the section's default): a record whose columns hold
    these values ran on that path, whatever its ``render.preset`` says."""
    module = method_module(name)
    presets = getattr(module, "PRESETS", {})
    keys = sorted({k for table in presets.values() for k in table})
    table = presets.get(preset, {})
    out = {f"{module.SECTION}.{k}": table.get(k, getattr(module.DEFAULTS, k)) for k in keys}
    return {**render_path(preset), **out}


def preset_keys(name: str) -> frozenset[str]:
    """The ``section.key`` columns of method ``name`` that some preset sets, and
    ``render.preset``: what two records may differ in and still be one point on two paths."""
    module = method_module(name)
    keys = {f"{module.SECTION}.{k}" for table in getattr(module, "PRESETS", {}).values()
            for k in table}
    return frozenset(keys | set(render_path("optimized")) | {"render.preset"})
