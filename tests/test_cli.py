"""The ``cvcts-eval`` command line: help, ``scene check`` on the real default scene (the thesis's
memory figures), the console script and ``python -m``. Pure: no GL."""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cvcts_eval import __version__
from cvcts_eval.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "dragon_plane.toml"
SCRIPT = Path(sys.executable).parent / "cvcts-eval"
MIB = 2**20


def _run_main(args) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(list(args))
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def default_json():
    """``scene check scenes/dragon_plane.toml --json``, run once for the module."""
    status, out, err = _run_main(["scene", "check", str(SCENE), "--json"])
    assert (status, err) == (0, "")
    return json.loads(out)


# --------------------------------------------------------------------------------------------
# help


@pytest.mark.parametrize("args, expect", [
    ([], "Cascaded Voxel Cone-Traced Shadows"),
    (["info"], "--json"),
    (["scene"], "check"),
    (["scene", "check"], "--set"),
    (["render"], "--out"),
])
def test_help(capsys, args, expect):
    with pytest.raises(SystemExit) as info:
        main([*args, "--help"])
    assert info.value.code == 0
    out, err = capsys.readouterr()
    assert out.startswith("usage: cvcts-eval" + "".join(" " + a for a in args))
    assert expect in out
    assert err == ""


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"cvcts-eval {__version__}"


@pytest.mark.parametrize("args", [[], ["scene"], ["scene", "check"], ["frobnicate"]])
def test_usage_errors_exit_2(capsys, args):
    with pytest.raises(SystemExit) as info:
        main(args)
    assert info.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and "error:" in err and "Traceback" not in err


def test_python_m_help():
    proc = subprocess.run([sys.executable, "-m", "cvcts_eval", "--help"], capture_output=True,
                          text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: cvcts-eval")
    for command in ("info", "scene", "render"):
        assert command in proc.stdout


# --------------------------------------------------------------------------------------------
# scene check on the default scene


def test_default_scene_json(default_json):
    s = default_json
    assert s["name"] == "dragon_plane"
    assert s["triangles"] == 77_328 + 2 == 77_330
    assert [o["triangles"] for o in s["objects"]] == [77_328, 2]
    assert s["vertices"] == sum(o["vertices"] for o in s["objects"]) > 0
    bounds = s["bounds"]
    assert len(bounds) == 2 and all(len(corner) == 3 for corner in bounds)
    assert bounds[0] == [-100.0, 0.0, -100.0]  # the 200 x 200 plane, the dragon on the ground
    assert bounds[1][0] == 100.0 and bounds[1][2] == 100.0
    assert 0.0 < bounds[1][1] <= 10.0  # the dragon's top: fit_size 10 bounds its longest side
    assert s["overrides"] == []
    assert s["light"]["type"] == "directional"
    assert sum(c * c for c in s["light"]["direction"]) == pytest.approx(1.0, rel=1e-15)


def test_default_scene_cascades(default_json):
    cascades = default_json["cascades"]
    assert len(cascades) == 3
    for c in cascades:
        assert {"index", "size", "resolution", "voxel_size", "center", "memory_bytes"} <= set(c)
        assert len(c["center"]) == 3
    assert [c["index"] for c in cascades] == [0, 1, 2]
    assert [c["size"] for c in cascades] == [32.0, 64.0, 128.0]
    assert [c["resolution"] for c in cascades] == [2048] * 3
    assert [c["voxel_size"] for c in cascades] == [0.015625, 0.03125, 0.0625]
    # sparse bricks: 4 x (2048 / 8)^2 = 2^18 slots of 68 bytes a cascade ("auto") and 16 of
    # the surface bounds (surface = "planes")
    assert default_json["brick_capacity"] == 2**18
    assert [c["memory_bytes"] for c in cascades] == [2**18 * 84] * 3 == [21 * MIB] * 3
    assert default_json["memory_bytes_total"] == 63 * MIB
    camera = default_json["camera"]["position"]
    for c in cascades:  # centred on the camera, snapped to within half a voxel
        assert all(abs(a - b) <= c["voxel_size"] / 2 for a, b in zip(c["center"], camera))


def test_default_scene_text():
    status, out, err = _run_main(["scene", "check", str(SCENE)])
    assert (status, err) == (0, "")
    assert "dragon_plane" in out
    assert "77,330 triangles" in out
    assert ("63 MB in total (theoretical: sparse bricks, 262,144 slots of 84 bytes a cascade, "
            "the surface bounds' 16 included)") in out
    assert out.count("21 MB") == 3
    # the cone's defaults: no surface bounds
    status, out, err = _run_main(["scene", "check", str(SCENE), "--set", "cvcts.tracer=cone"])
    assert (status, err) == (0, "")
    assert "51 MB in total (theoretical: sparse bricks, 262,144 slots of 68 bytes a cascade)" in out


def test_resolution_256_is_48_mb():
    """Thesis Table 4.4: three cascades of 256^3 r8 take 48 MB."""
    args = ["scene", "check", str(SCENE), "--set", "cvcts.cascade_resolution=256",
            "--set", "cvcts.voxel_format=r8"]
    status, out, err = _run_main([*args, "--json"])
    assert (status, err) == (0, "")
    s = json.loads(out)
    assert s["memory_bytes_total"] == 48 * MIB
    assert [c["memory_bytes"] for c in s["cascades"]] == [16 * MIB] * 3
    assert [c["voxel_size"] for c in s["cascades"]] == [0.125, 0.25, 0.5]
    assert s["overrides"] == ["cvcts.cascade_resolution=256", "cvcts.voxel_format=r8"]
    assert s["brick_capacity"] is None
    status, out, err = _run_main(args)
    assert (status, err) == (0, "")
    assert "48 MB in total (theoretical: r8, resolution^3 voxels a cascade" in out


def test_bad_set_on_default_scene():
    status, out, err = _run_main(["scene", "check", str(SCENE),
                                  "--set", "cvcts.cascade_resolution=300"])
    assert status == 2 and out == ""
    assert err == "error: --set: cvcts.cascade_resolution: must be a power of two, got 300\n"


# --------------------------------------------------------------------------------------------
# the console script


def _script_env():
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    return env


def test_console_script_exists():
    assert SCRIPT.is_file() and os.access(SCRIPT, os.X_OK), SCRIPT


def test_console_script_scene_check():
    proc = subprocess.run([str(SCRIPT), "scene", "check", str(SCENE), "--json"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120, env=_script_env())
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    s = json.loads(proc.stdout)
    assert s["triangles"] == 77_330 and s["memory_bytes_total"] == 63 * MIB


def test_console_script_bad_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENE.read_text().replace("cascade_size = 32.0",
                                             "cascade_size = 32.0\ncascade_resolution = 300")
                   .replace('"meshes/', f'"{ROOT / "scenes" / "meshes"}/'))
    proc = subprocess.run([str(SCRIPT), "scene", "check", str(bad)], capture_output=True,
                          text=True, cwd=tmp_path, timeout=120, env=_script_env())
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.splitlines() == [
        f"error: {bad}: cvcts.cascade_resolution: must be a power of two, got 300"]


def test_console_script_missing_file(tmp_path):
    missing = tmp_path / "missing.toml"
    proc = subprocess.run([str(SCRIPT), "scene", "check", str(missing)], capture_output=True,
                          text=True, cwd=tmp_path, timeout=120, env=_script_env())
    assert proc.returncode == 2
    assert proc.stderr == f"error: {missing}: -: no such file\n"


@pytest.mark.parametrize("command", ["render", "compare", "bench"])
def test_an_empty_out_is_refused_before_any_work(tmp_path, monkeypatch, command):
    """``--out ""`` wrote every output into the current directory; now one line, exit 2, and
    the directory stays empty. (The twin, a named folder, is every other render test.)"""
    monkeypatch.chdir(tmp_path)
    status, out, err = _run_main([command, str(SCENE), "--out", " "])
    assert (status, out) == (2, "")
    assert err == "error: --out: -: is empty: name the output folder\n"
    assert list(tmp_path.iterdir()) == []


def test_bench_into_a_file_is_refused_before_any_work(tmp_path):
    """``bench --out FILE`` raised FileExistsError after the whole bench; now one line, exit 2,
    and the file is untouched (as render and compare already did)."""
    target = tmp_path / "file"
    target.write_text("x")
    status, out, err = _run_main(["bench", str(SCENE), "--out", str(target)])
    assert (status, out) == (2, "")
    assert err == f"error: {target}: --out: exists and is not a folder\n"
    assert target.read_text() == "x"


@pytest.mark.parametrize("rays, ok", [(1024, True), (1025, False), (-1, False)])
def test_soft_rays_are_bounded(tmp_path, rays, ok):
    """``--soft-rays`` without a bound ran for ever: 0 to 1024 rays a pixel, else one line."""
    status, out, err = _run_main(["compare", str(SCENE), "--out", str(tmp_path / "o"),
                                  "--soft-rays", str(rays), "--set", "render.width=0"])
    if ok:   # accepted: the next problem reported is the scene's
        assert err.startswith("error: --set: render.width:")
    else:
        assert (status, err) == (2, f"error: --soft-rays: -: must be 0 to 1024, got {rays}\n")
