"""The estimate `render` and `compare` print before a long frame on a software renderer
(:func:`cvcts_eval.render.software_estimate`): when it is printed, what it says, and never with
--quiet. The GL context is faked: nothing here draws."""

from __future__ import annotations

import re
from types import SimpleNamespace

import pytest

import cvcts_eval.compare as compare
import cvcts_eval.gl.context as gl_context
from cvcts_eval import render
from cvcts_eval.cli import main
from cvcts_eval.config import load_scene_config
from cvcts_eval.errors import GLUnavailableError
from cvcts_eval.methods import BASELINE, SUBJECT, method_names
from cvcts_eval.methods.cvcts import SOFTWARE_FRAME_S

from _scenes import ROOT

DRAGON = ROOT / "scenes" / "dragon_plane.toml"


def scene(*overrides: str) -> SimpleNamespace:
    return SimpleNamespace(config=load_scene_config(DRAGON, list(overrides)))


@pytest.fixture
def renderer(monkeypatch):
    """Set the faked context's renderer: ``renderer("llvmpipe (LLVM 15)")``."""
    def use(name: str | None):
        def context():
            if name is None:
                raise GLUnavailableError("<gl>", "context", "no EGL here")
            return object()
        monkeypatch.setattr(render, "get_context", context)
        monkeypatch.setattr(render, "gl_info", lambda ctx=None: {
            "renderer": name, "software_renderer": gl_context.is_software_renderer(name)})
    return use


def _seconds(line: str) -> float:
    found = re.search(r"about (\d+) s a frame", line)
    return float(found.group(1))


def test_a_default_frame_on_llvmpipe_is_announced(renderer):
    renderer("llvmpipe (LLVM 15.0.6, 256 bits)")
    line = render.software_estimate(scene())
    assert line.startswith("estimate: 6 frames of 720x720 with CVCTS on a software renderer")
    assert "llvmpipe" in line and "rough" in line
    # the defaults' DDA: its voxelization of 3 x 2048^3 dominates (llvmpipe measured 20.6 s)
    a, b = SOFTWARE_FRAME_S["dda"]
    assert _seconds(line) == round(a + b * 720 * 720) == 20
    cone = render.software_estimate(scene("cvcts.tracer=cone"))
    a, b = SOFTWARE_FRAME_S["cone"]
    assert _seconds(cone) == round(a + b * 720 * 720) == 52
    assert re.search(r"\d+\.\d minutes in all", line)
    assert "voxel truth" not in line


def test_the_estimate_follows_pixels_frames_and_voxels(renderer):
    renderer("llvmpipe")
    cone = ("cvcts.tracer=cone",)   # the cone's frame is its tracing of every pixel
    full = _seconds(render.software_estimate(scene(*cone)))
    half = _seconds(render.software_estimate(scene(*cone, "render.width=360", "render.height=360")))
    coarse = _seconds(render.software_estimate(scene(*cone, "cvcts.cascade_resolution=256")))
    assert full > 2.5 * half and coarse < 0.5 * full
    # the DDA's is its voxelization: fewer pixels save less than fewer voxels
    full = _seconds(render.software_estimate(scene()))
    half = _seconds(render.software_estimate(scene("render.width=360", "render.height=360")))
    coarse = _seconds(render.software_estimate(scene("cvcts.cascade_resolution=256")))
    assert half < full < 1.6 * half and coarse < 0.5 * full
    one = render.software_estimate(scene("timing.frames=1", "timing.warmup=0"))
    assert one.startswith("estimate: 1 frame of 720x720")
    truth = render.software_estimate(scene(*cone), method_names(), voxel_truth=True)
    assert f"about {render.SOFTWARE_VOXEL_TRUTH_S:.0f} s of voxel truth" in truth
    # the twin: the defaults' voxels cut to their surface bounds have no voxel truth to trace
    assert "voxel truth" not in render.software_estimate(scene(), method_names(), voxel_truth=True)


def test_no_estimate_for_short_work_a_gpu_no_context_or_no_cvcts(renderer):
    renderer("llvmpipe")
    small = ("render.width=64", "render.height=64", "timing.frames=1", "timing.warmup=0")
    assert render.software_estimate(scene(*small, "cvcts.tracer=cone")) is None
    # one frame: the defaults' voxelization of 3 x 2048^3 takes 12 s at any size, of 128^3 a third
    assert render.software_estimate(scene(*small)) is not None
    assert render.software_estimate(scene(*small, "cvcts.cascade_resolution=128")) is None
    assert render.software_estimate(scene(), (BASELINE,)) is None
    renderer("NVIDIA H100 80GB HBM3/PCIe/SSE2")
    assert render.software_estimate(scene()) is None
    renderer(None)   # the command's own error says why; the estimate stays silent
    assert render.software_estimate(scene()) is None
    assert SUBJECT in method_names()


@pytest.mark.parametrize("quiet", [False, True])
def test_compare_prints_it_first_unless_quiet(monkeypatch, renderer, tmp_path, capsys, quiet):
    renderer("llvmpipe")

    def fake(scene, out, **kwargs):
        print("frames ran")
        return {"metrics": {}, "outputs": []}
    monkeypatch.setattr(compare, "compare_to_folder", fake)
    args = ["compare", str(DRAGON), "--out", str(tmp_path / "out")] + (["--quiet"] if quiet else [])
    assert main(args) == 0
    out = capsys.readouterr().out.splitlines()
    if quiet:
        assert out == ["frames ran"]
    else:
        assert out[0].startswith("estimate: 6 frames of 720x720") and out[1] == "frames ran"


@pytest.mark.parametrize("quiet", [False, True])
def test_render_prints_it_before_the_frames_unless_quiet(monkeypatch, renderer, tmp_path, capsys,
                                                         quiet):
    renderer("llvmpipe")

    def frames(scene, names, **kwargs):
        print("frames ran")
        raise KeyboardInterrupt   # stop before anything is drawn or written
    monkeypatch.setattr(render, "run_methods", frames)
    args = ["render", str(DRAGON), "--out", str(tmp_path / "out")] + (["--quiet"] if quiet else [])
    assert main(args) != 0                     # "error: interrupted"
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    out = capsys.readouterr().out.splitlines()
    if quiet:
        assert out == ["frames ran"]
    else:
        assert out[0].startswith("estimate: 6 frames of 720x720") and out[1] == "frames ran"
