"""Building small scenes in tests, without scene files."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
from _renderers import CvctsRenderer

from cvcts_eval.config import parse_scene_config
from cvcts_eval.scene import Scene, SceneObject, _vertex_normals, build_scene

ROOT = Path(__file__).resolve().parents[1]

BASE = {
    "name": "test",
    "camera": {"position": [0.0, 10.0, 10.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 50.0,
               "near": 0.1, "far": 500.0},
    "light": {"type": "directional", "direction": [0.0, 1.0, 0.0]},
    "render": {"width": 64, "height": 64},
    "objects": [{"primitive": "plane", "size": [20.0, 20.0]}],
    # the cone, the mechanism most unit tests check (the defaults' tracer is the DDA since
    # issue 26: a test of the DDA asks for it, and gets its defaults, the surface bounds)
    "cvcts": {"cascade_count": 1, "cascade_size": 8.0, "cascade_resolution": 64, "tracer": "cone"},
    "timing": {"frames": 1, "warmup": 0, "repeats": 1},
}


def config(**sections):
    """A validated SceneConfig: BASE with sections replaced (dicts merged into BASE's, except
    ``light``, which is replaced whole)."""
    data = copy.deepcopy(BASE)
    for name, value in sections.items():
        if isinstance(value, dict) and isinstance(data.get(name), dict) and name != "light":
            data[name].update(value)
        else:
            data[name] = value
    return parse_scene_config(data, ROOT / "scenes" / "test.toml")


def scene(**sections) -> Scene:
    return build_scene(config(**sections))


def triangle_scene(triangles, **sections) -> Scene:
    """A scene of raw world-space triangles ``(m, 3, 3)`` (objects from BASE are replaced)."""
    cfg = config(**sections)
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    vertices = tri.reshape(-1, 3)
    faces = np.arange(len(vertices), dtype=np.int32).reshape(-1, 3)
    obj = SceneObject("triangles", vertices, faces, _vertex_normals(vertices, faces), (0.8, 0.8, 0.8))
    return Scene(cfg, (obj,))


def dragon_triangles(fit_size=6.0, quantum=None, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The 19k dragon as (m, 3, 3) float64 triangles, fitted, optionally quantized and moved."""
    from cvcts_eval.scene import load_mesh_file

    v, f = load_mesh_file(ROOT / "scenes" / "meshes" / "stanford_dragon_19k.ply")
    lo, hi = v.min(0), v.max(0)
    v = (v - (lo + hi) / 2) * (fit_size / np.max(hi - lo))
    if quantum is not None:
        v = np.round(v / quantum) * quantum
    return v[f] + np.asarray(offset, dtype=np.float64)


def render_once(sc, ctx=None, renderer_class=None, **kwargs):
    """Render one frame of ``sc`` and read every buffer back: ``(outputs, renderer)``.

    The renderer is released (its ``cascades`` and settings stay readable).
    """
    renderer = (renderer_class or CvctsRenderer)(sc, ctx, **kwargs)
    try:
        renderer.frame()
        return renderer.read_outputs(), renderer
    finally:
        renderer.release()
