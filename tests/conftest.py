"""Shared fixtures. This file is the only place tests get a GL context (through
cvcts_eval.gl.context, the one place that creates it); ctx.error is checked after each GL test."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from cvcts_eval import compare, points

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"

settings.register_profile("dev", max_examples=60, deadline=None)
settings.register_profile("ci", max_examples=300, deadline=None, derandomize=True,
                          print_blob=True, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("thorough", max_examples=3000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


@pytest.fixture(autouse=True)
def _nothing_kept_between_tests():
    """Each test starts with no scene kept from prepare to run and no shared frame (a sweep
    frees both at its end; a test that calls points or compare_scene directly may not)."""
    yield
    points.forget_carried()
    compare.forget_shared()


@pytest.fixture(scope="session")
def gl_ctx():
    from cvcts_eval.errors import GLUnavailableError
    from cvcts_eval.gl.context import get_context

    try:
        return get_context()
    except GLUnavailableError as exc:
        if os.environ.get("CI"):
            raise  # CI installs Mesa: a missing context there is a failure, not a skip
        pytest.skip(f"no OpenGL 4.5 context: {exc}")


@pytest.fixture
def ctx(gl_ctx):
    """The GL context, with the error flag clear before and checked after the test."""
    gl_ctx.error  # reading clears a stale flag
    yield gl_ctx
    assert gl_ctx.error == "GL_NO_ERROR"


@pytest.fixture
def real_gpu(ctx):
    from cvcts_eval.gl.context import is_software_renderer

    renderer = ctx.info["GL_RENDERER"]
    if is_software_renderer(renderer):
        pytest.skip(f"needs a real GPU for timings; this is {renderer}")
    return ctx


@pytest.fixture
def np_rng():
    return np.random.default_rng(20261213)


@pytest.fixture
def scene_dir(tmp_path):
    """A temporary folder holding a copy of the dragon mesh, for writing scene files into."""
    import shutil

    (tmp_path / "meshes").mkdir()
    shutil.copy(SCENES / "meshes" / "stanford_dragon_19k.ply", tmp_path / "meshes")
    return tmp_path


def pytest_collection_modifyitems(config, items):
    # GL tests are marked `gl` through the fixture: a test that asks for `ctx` needs a context.
    for item in items:
        if "ctx" in getattr(item, "fixturenames", ()) and "gl" not in item.keywords:
            item.add_marker(pytest.mark.gl)


def pytest_addoption(parser):
    parser.addoption("--regenerate-references", action="store_true", default=False,
                     help="rewrite the golden figures in reference/golden/ instead of checking them")


@pytest.fixture
def regenerate_references(request):
    return request.config.getoption("--regenerate-references")
