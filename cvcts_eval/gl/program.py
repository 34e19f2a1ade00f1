"""GLSL program loading: one file per program in ``shaders/``, stages selected by defines.

Each file holds all stages of one program, guarded by ``#ifdef VERTEX_SHADER`` /
``GEOMETRY_SHADER`` / ``FRAGMENT_SHADER`` / ``COMPUTE_SHADER`` (as moderngl-window does).
``#include "name.glsl"`` pulls in shared snippets from ``shaders/include/`` (cycles are errors);
``defines`` are inserted after ``#version``. No GLSL lives inside Python.
"""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import GLResourceError
from ..resources import shader_dir
from .context import check_error
from .work import active

__all__ = ["preprocess", "load_program", "load_compute", "set_uniforms"]

_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$', re.M)
_VERSION = re.compile(r"^\s*#version[^\n]*\n", re.M)
STAGES = ("VERTEX_SHADER", "GEOMETRY_SHADER", "FRAGMENT_SHADER")


def _resolve_includes(text: str, folder: Path, stack: tuple[str, ...]) -> str:
    def repl(match: re.Match) -> str:
        name = match.group(1)
        if name in stack:
            raise GLResourceError(folder / name, "#include", "include cycle: "
                                  + " -> ".join(stack + (name,)))
        path = folder / "include" / name
        if not path.is_file():
            raise GLResourceError(path, "#include", f"included from {stack[-1]}: file not found")
        return _resolve_includes(path.read_text(), folder, stack + (name,))

    return _INCLUDE.sub(repl, text)


def preprocess(name: str, stage: str, defines: dict | None = None) -> str:
    """The source of one stage of ``shaders/<name>``, includes resolved, defines inserted (and
    the work counters' of :func:`cvcts_eval.gl.work.compiled_in`, when active)."""
    folder = shader_dir()
    path = folder / name
    if not path.is_file():
        raise GLResourceError(path, "-", "shader file not found")
    text = _resolve_includes(path.read_text(), folder, (name,))
    match = _VERSION.search(text)
    if match is None:
        raise GLResourceError(path, "#version", "missing #version line")
    lines = [f"#define {stage}"]
    work = active()   # the frame's work counters, when it counts (gl/work.py)
    for key, value in {**(work.slots.defines() if work else {}), **(defines or {})}.items():
        lines.append(f"#define {key} {int(value) if isinstance(value, bool) else value}")
    return text[: match.end()] + "\n".join(lines) + "\n#line 2\n" + text[match.end():]


def _stages_in(name: str) -> list[str]:
    text = (shader_dir() / name).read_text()
    return [s for s in STAGES if re.search(rf"#if(def)?\s+(defined\()?{s}", text)]


def load_program(ctx, name: str, defines: dict | None = None, *, varyings=()):
    """Compile and link the stages ``shaders/<name>`` defines; raise with the driver's log."""
    stages = _stages_in(name)
    sources = {s: preprocess(name, s, defines) for s in stages}
    try:
        program = ctx.program(
            vertex_shader=sources["VERTEX_SHADER"],
            geometry_shader=sources.get("GEOMETRY_SHADER"),
            fragment_shader=sources.get("FRAGMENT_SHADER"),
            varyings=varyings)
    except Exception as exc:
        raise GLResourceError(shader_dir() / name, "compile", _first_error(exc)) from None
    check_error(ctx, f"program {name}")
    return program


def load_compute(ctx, name: str, defines: dict | None = None):
    try:
        shader = ctx.compute_shader(preprocess(name, "COMPUTE_SHADER", defines))
    except Exception as exc:
        raise GLResourceError(shader_dir() / name, "compile", _first_error(exc)) from None
    check_error(ctx, f"compute shader {name}")
    return shader


def set_uniforms(program, **values) -> None:
    """Set the uniforms the program uses. The GLSL compiler drops unused ones (a variant that
    never reads a uniform has none), so names it lacks are skipped; ``bytes`` values are written
    whole (arrays and matrices)."""
    for name, value in values.items():
        if name in program:
            if isinstance(value, (bytes, bytearray)):
                program[name].write(value)
            else:
                program[name].value = value


def _first_error(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower()]
    return "; ".join((errors or lines)[:3]) or type(exc).__name__
