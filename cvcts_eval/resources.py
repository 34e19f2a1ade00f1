"""Where the project's data files are at run time, in a checkout and in an installed wheel."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import CvctsError

__all__ = ["shader_dir", "scene_dir", "project_root"]

_PACKAGE = Path(__file__).resolve().parent


def project_root() -> Path | None:
    """The checkout's root (the folder holding pyproject.toml and shaders/), or None if installed."""
    root = _PACKAGE.parent
    return root if (root / "pyproject.toml").is_file() and (root / "shaders").is_dir() else None


def shader_dir() -> Path:
    """The folder of GLSL sources.

    Looked up in order: ``$CVCTS_SHADER_DIR``; the checkout's top-level ``shaders/``; the copy a
    wheel carries inside the package (``cvcts_eval/shaders/``, see pyproject.toml).
    """
    override = os.environ.get("CVCTS_SHADER_DIR")
    candidates = [Path(override)] if override else []
    root = project_root()
    if root is not None:
        candidates.append(root / "shaders")
    candidates.append(_PACKAGE / "shaders")
    for folder in candidates:
        if folder.is_dir():
            return folder
    raise CvctsError(candidates[0], "-", "shader folder not found (broken install?)")


def scene_dir() -> Path:
    """The folder of the shipped scenes (``box_plane.toml``, ``stress/``, ``meshes/``): the
    checkout's top-level ``scenes/``, else the copy a wheel carries (``cvcts_eval/scenes/``).
    The packaged path is returned even when missing, so that a broken install fails where a
    scene is read, with the path it looked for."""
    root = project_root()
    if root is not None and (root / "scenes").is_dir():
        return root / "scenes"
    return _PACKAGE / "scenes"
