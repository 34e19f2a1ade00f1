"""The one GL context, its error checks, and shader loading."""

from __future__ import annotations

import subprocess
import sys
import zipfile

import pytest

from cvcts_eval.errors import GLResourceError
from cvcts_eval.gl.context import check_error, get_context, gl_info, is_software_renderer
from cvcts_eval.gl.program import load_program, preprocess

from _scenes import ROOT


def test_context_is_opengl_45_core_and_made_once(ctx):
    assert ctx.version_code >= 450
    assert get_context() is ctx
    info = gl_info(ctx)
    assert info["max_3d_texture_size"] >= 256
    assert set(info["extensions"]) >= {"GL_NV_conservative_raster", "GL_ARB_clear_texture"}


def test_a_bad_texture_size_is_caught_after_allocation(ctx):
    too_big = int(ctx.info["GL_MAX_3D_TEXTURE_SIZE"]) * 2
    try:
        ctx.texture3d((too_big, 4, 4), 1, dtype="f1")
    except Exception:
        pass  # some moderngl versions raise; ours sets ctx.error, which must not go unnoticed
    with pytest.raises(GLResourceError, match="GL_INVALID_VALUE"):
        check_error(ctx, "3D texture")
    assert ctx.error == "GL_NO_ERROR"   # reading the flag clears it


def test_software_renderers_are_recognised():
    assert is_software_renderer("llvmpipe (LLVM 15.0.6, 256 bits)")
    assert not is_software_renderer("NVIDIA H100 80GB HBM3/PCIe/SSE2")


def test_shader_includes_and_defines(ctx):
    src = preprocess("voxelize.glsl", "FRAGMENT_SHADER", {"VARIANT": 2})
    assert src.startswith("#version 450 core\n#define FRAGMENT_SHADER\n#define VARIANT 2\n")
    assert "triangle_box_overlap" in src and "#include" not in src
    program = load_program(ctx, "gbuffer.glsl")
    assert "view_projection" in program
    program.release()


def test_a_shader_error_names_the_file(ctx, tmp_path, monkeypatch):
    (tmp_path / "include").mkdir()
    (tmp_path / "broken.glsl").write_text("#version 450 core\n#ifdef VERTEX_SHADER\nvoid main() "
                                          "{ gl_Position = undefined_thing; }\n#endif\n")
    (tmp_path / "cycle.glsl").write_text('#version 450 core\n#include "a.glsl"\n')
    (tmp_path / "include" / "a.glsl").write_text('#include "a.glsl"\n')
    monkeypatch.setenv("CVCTS_SHADER_DIR", str(tmp_path))
    with pytest.raises(GLResourceError, match="broken.glsl: compile"):
        load_program(ctx, "broken.glsl")
    with pytest.raises(GLResourceError, match="include cycle"):
        preprocess("cycle.glsl", "VERTEX_SHADER")


def test_info_command_prints_the_renderer(ctx, capsys):
    from cvcts_eval.cli import main

    assert main(["info"]) == 0
    assert ctx.info["GL_RENDERER"] in capsys.readouterr().out


@pytest.mark.slow
def test_the_wheel_carries_the_shaders(tmp_path):
    """An installed wheel finds its GLSL inside the package (cvcts_eval/shaders/)."""
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp_path), str(ROOT)], check=True, capture_output=True)
    wheel = next(tmp_path.glob("cvcts_eval-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    shaders = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "shaders").rglob("*.glsl"))
    assert shaders
    for rel in shaders:
        assert f"cvcts_eval/{rel}" in names
