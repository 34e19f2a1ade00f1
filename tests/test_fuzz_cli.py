"""Hostile input, drawn by hypothesis (issue 10): every ``--set`` override over the whole
settings space, with values at and beyond every bound (zero, negative, tiny, huge, NaN, inf,
wrong types), one to three at a time, on ``scene check`` (no GL: many cases) and on ``render``
at a tiny size on the GL context (fewer). Each case must end with exit 0 and nothing on stderr,
or exit 2 with exactly one ``error: SOURCE: KEY: reason`` line: never a traceback, never a hang
(an alarm per case), never a half-written output folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cvcts_eval.cli import main
from cvcts_eval.config import CameraConfig, ObjectConfig, RenderConfig, TimingConfig
from cvcts_eval.methods.csm.settings import CsmConfig
from cvcts_eval.methods.cvcts.settings import CvctsConfig

from _alarm import alarm
from _scenes import ROOT

BOX = ROOT / "scenes" / "box_plane.toml"


def _keys(section: str, cls) -> list[str]:
    return [f"{section}.{f.name}" for f in dataclasses.fields(cls)]


#: Every key a user can --set (the objects' through object 0 and 1 of the box scene, and one
#: index past the last object), and a few that do not exist.
KEYS = (_keys("camera", CameraConfig) + _keys("render", RenderConfig)
        + _keys("cvcts", CvctsConfig) + _keys("csm", CsmConfig) + _keys("timing", TimingConfig)
        + [k.replace("objects.", f"objects.{i}.") for i in (0, 1)
           for k in _keys("objects", ObjectConfig)]
        + ["light.type", "light.direction", "light.position", "objects.2.color", "name",
           "render.width.x", "cvcts.no_such_key", "objects.-1.color", "nosection.key"])

#: Values as TOML text: at and past bounds, non-finite, of every type.
VALUES = ["0", "-1", "1", "2", "3", "7", "8", "9", "63", "64", "100", "300", "512", "4096",
          "4097", "65536", "2147483648", "9223372036854775807", "99999999999999999999999",
          "0.0", "-0.0", "1e-300", "-1e-300", "5e-324", "1e300", "-1e300", "1e12", "1e13",
          "nan", "inf", "-inf", "0.5", "1.5", "true", "false", '""', '"auto"', '"x"', '"raster"',
          '"bricks"', '"dda"', '"point"', '"thesis"', "[]", "[0,0,0]", "[1,1,1]", "[0,1,0]",
          "[nan,0,0]", "[inf,1,0]", "[1e300,0,0]", "[1,2]", "[1,2,3,4]", '["a","b","c"]',
          "{}", "{x = 1}", "[[1]]", "word", "1_000", "0x10", "1979-05-27"]

OVERRIDES = st.lists(st.tuples(st.sampled_from(KEYS), st.sampled_from(VALUES)), min_size=1,
                     max_size=3)


def _run(args, seconds: int) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with alarm(seconds), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(list(args))   # any exception but SystemExit fails the case
    return status, out.getvalue(), err.getvalue()


def _check(status: int, err: str, sets) -> None:
    lines = err.splitlines()
    if status == 0:
        assert err == "", (sets, err)
        return
    assert status == 2, (sets, status, err)
    assert len(lines) == 1 and lines[0].startswith("error: "), (sets, err)
    assert "Traceback" not in err and lines[0].count(": ") >= 2, (sets, err)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(OVERRIDES)
def test_scene_check_answers_every_override_with_a_result_or_one_line(overrides):
    sets = [f"{k}={v}" for k, v in overrides]
    status, _, err = _run(["scene", "check", str(BOX), *[a for s in sets for a in ("--set", s)]],
                          seconds=60)
    _check(status, err, sets)


TINY = ["render.width=16", "render.height=16", "timing.frames=1", "timing.warmup=0",
        "timing.repeats=1", "cvcts.cascade_resolution=32", "csm.resolution=512"]
#: Keys that only scale a render's cost within its budgets (frames, sizes, resolutions, copies):
#: the scene-check fuzz above draws them (their bounds and budgets); the render fuzz leaves them
#: at TINY so that its cases stay seconds long in CI.
COST_KEYS = ("timing.", "render.width", "render.height", "cvcts.cascade_resolution",
             "cvcts.brick_capacity", "csm.resolution", "subdivide", "copies",
             "sphere_subdivisions", "step_factor", "msaa_samples")
RENDER_OVERRIDES = st.lists(st.tuples(st.sampled_from([k for k in KEYS
                                                       if not any(c in k for c in COST_KEYS)]),
                                      st.sampled_from(VALUES)), min_size=1, max_size=3)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(overrides=RENDER_OVERRIDES, method=st.sampled_from(["cvcts", "csm"]))
def test_render_answers_every_override_with_a_result_or_one_line(ctx, tmp_path_factory,
                                                                 overrides, method):
    """The tiny render, then the drawn overrides (none of COST_KEYS)."""
    out = tmp_path_factory.mktemp("fuzz") / "out"
    sets = TINY + [f"{k}={v}" for k, v in overrides]
    status, _, err = _run(["render", str(BOX), "--out", str(out), "--quiet", "--method", method,
                           *[a for s in sets for a in ("--set", s)]], seconds=240)
    _check(status, err, sets)
    if status == 0:
        assert (out / "records.jsonl").is_file()
    else:
        assert not out.exists()   # refused: nothing written, not even an empty folder


def test_the_fuzz_check_fails_on_a_traceback_or_two_lines():
    """The twin: what the check refuses."""
    with pytest.raises(AssertionError):
        _check(2, "error: a: b: c\nerror: d: e: f\n", [])
    with pytest.raises(AssertionError):
        _check(1, "Traceback (most recent call last):\n", [])
    with pytest.raises(AssertionError):
        _check(0, "a warning\n", [])
    _check(2, "error: --set: render.width: must be >= 8, got 0\n", [])
    _check(0, "", [])
