"""Scene files (TOML) into a :class:`~cvcts_eval.config.settings.SceneConfig`.

The shared sections are read here (:mod:`.sections`); each registered method's section is read
by the method's own ``parse_settings``, found through the registry (:mod:`cvcts_eval.methods`):
this module names no method.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..methods import method_module, method_names
from .limits import SCENE_MAX_BYTES
from .overrides import apply_overrides
from .reader import SectionReader, describe, section
from .sections import parse_camera, parse_light, parse_object, parse_render, parse_timing
from .settings import SceneConfig

__all__ = ["parse_scene_config", "load_scene_config", "scene_files"]


def parse_scene_config(data: Mapping[str, Any], source: Path, *, overridden: Iterable[str] = (),
                       overrides: Sequence[str] = ()) -> SceneConfig:
    """Validate a parsed TOML document into a :class:`SceneConfig`.

    Parameters
    ----------
    data : mapping
        The TOML document (as ``tomllib`` returns it), overrides already applied.
    source : Path
        The scene file; relative mesh paths are resolved against its folder.
    overridden : iterable of str
        Dotted keys that came from ``--set``: errors in them name ``--set`` as their source.
    """
    source = Path(source)
    root = SectionReader(source, "", data, set(overridden))
    name = root.string("name")
    if not name.strip():
        raise root.fail("name", "is empty")
    camera = parse_camera(section(root, "camera", required=True))
    light = parse_light(section(root, "light", required=True))
    render = parse_render(section(root, "render"))
    objects_raw = root.raw("objects", required=True)
    if not isinstance(objects_raw, list) or not objects_raw:
        raise root.fail("objects", "expected at least one [[objects]] table")
    objects = []
    for i, table in enumerate(objects_raw):
        reader = SectionReader(source, f"objects[{i}].", table if isinstance(table, dict) else {},
                               root.overridden)
        if not isinstance(table, dict):
            raise reader.fail("", f"expected a table, got {describe(table)}")
        objects.append(parse_object(reader, source.parent))
    timing = parse_timing(section(root, "timing"))
    methods = _method_sections(root, render.preset)
    config = SceneConfig(name=name, source=source, camera=camera, light=light, render=render,
                         objects=tuple(objects), timing=timing, methods=methods,
                         overrides=tuple(overrides))
    _check_methods_against_scene(config, root)
    root.finish()
    return config


def _method_sections(root: SectionReader, preset: str = "optimized") -> dict[str, Any]:
    """Each registered method's section, parsed by the method's own ``parse_settings``, with
    the defaults of ``preset`` (the module's ``PRESETS[preset]``) for the keys it lacks."""
    out = {}
    for name in method_names():
        module = method_module(name)
        defaults = getattr(module, "PRESETS", {}).get(preset, {})
        out[module.SECTION] = module.parse_settings(section(root, module.SECTION,
                                                           defaults=defaults))
    return out


def _check_methods_against_scene(config: SceneConfig, root: SectionReader) -> None:
    """A method's settings that depend on the shared sections (``check_scene(settings, config,
    reader)`` of its module, optional), once every section is read."""
    for name in method_names():
        module = method_module(name)
        check = getattr(module, "check_scene", None)
        if check is not None:
            check(config.methods[module.SECTION], config, root)


def load_scene_config(path: str | Path, overrides: Sequence[str] = ()) -> SceneConfig:
    """Read and validate a scene file, with ``section.key=value`` overrides applied on top."""
    path = Path(path)
    try:
        if path.exists() and not path.is_dir() and not path.is_file():
            # a FIFO or a device: reading would wait for a writer, or never end
            raise ConfigError(path, "-", "is not a regular file, expected a .toml scene file")
        if path.is_file() and path.stat().st_size > SCENE_MAX_BYTES:
            raise ConfigError(path, "-", f"is {path.stat().st_size:,} bytes, over the "
                                         f"{SCENE_MAX_BYTES:,} a scene file may have")
        text = path.read_bytes().decode("utf-8-sig")   # a leading byte-order mark is not TOML
    except FileNotFoundError:
        raise ConfigError(path, "-", "no such file") from None
    except IsADirectoryError:
        raise ConfigError(path, "-", "is a directory, expected a .toml scene file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(path, "-", f"cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "-", f"invalid TOML: {exc}") from None
    data, keys = apply_overrides(data, overrides)
    return parse_scene_config(data, path, overridden=keys, overrides=overrides)


def scene_files(path: str | Path, override_lists: Iterable[Sequence[str]] = ((),)) -> list[Path]:
    """The scene file and the mesh files it names, under each of ``override_lists`` (the
    settings of the points a command will run): what a command reads, which its ``--out`` may
    neither be nor hold. One load per distinct set of ``objects.N.mesh`` overrides; a set that
    does not load names no mesh (its error is said in full where the scene is validated)."""
    path = Path(path)
    out, seen = [path], set()
    for overrides in override_lists:
        meshes = tuple(o for o in overrides if ".mesh=" in o)
        if meshes in seen:
            continue
        seen.add(meshes)
        try:
            config = load_scene_config(path, list(meshes))
        except Exception:   # any refusal: the validation of the points says it in full
            continue
        out += [obj.mesh for obj in config.objects if obj.mesh is not None]
    return out
