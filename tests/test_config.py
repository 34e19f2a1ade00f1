"""Scene files and --set overrides: every bad input is one line, ``error: FILE: KEY: reason``,
with exit status 2 (issue point 4); good input loads into the documented values. Pure: no GL."""

from __future__ import annotations

import copy
import json
import math
import os
import struct
from pathlib import Path

import numpy as np
import pytest

from cvcts_eval.cli import main
from cvcts_eval.config import (CameraConfig, LightConfig, RenderConfig, TimingConfig,
                               load_scene_config, parse_scene_config)
from cvcts_eval.errors import ConfigError, CvctsError, MeshError
from cvcts_eval.methods import path_settings, preset_keys
from cvcts_eval.methods.cvcts.settings import CONE_SAMPLES_MAX, CvctsConfig
from cvcts_eval.records import scene_sha256
from cvcts_eval.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
DRAGON = ROOT / "scenes" / "meshes" / "stanford_dragon_19k.ply"
DRAGON_TRIANGLES = 19_332
DRAGON_VERTICES = 9_666

# --------------------------------------------------------------------------------------------
# writing scene files and meshes

#: A minimal valid scene (cascade resolution 64 keeps everything small).
BASE = {
    "name": "test_scene",
    "camera": {"position": [0.0, 2.0, 6.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 50.0,
               "near": 0.1, "far": 100.0},
    "light": {"type": "directional", "direction": [1.0, 2.0, 2.0]},
    "objects": [{"primitive": "plane", "size": [10.0, 10.0]}],
    "cvcts": {"cascade_count": 3, "cascade_size": 8.0, "cascade_resolution": 64},
}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\0", "\\u0000") + '"'
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def dump_toml(doc: dict) -> str:
    """Just enough TOML writing for scene documents (tables, arrays of tables, nan/inf)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in doc.items()
             if not isinstance(v, dict) and not (k == "objects" and _is_table_list(v))]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
        elif k == "objects" and _is_table_list(v):
            for obj in v:
                lines += ["", "[[objects]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in obj.items()]
    return "\n".join(lines) + "\n"


def _is_table_list(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def write_scene(folder: Path, doc: dict | None = None, *, text: str | None = None,
                name: str = "scene.toml") -> Path:
    """Write a scene (BASE unless ``doc`` or raw ``text`` is given) and return its path."""
    path = folder / name
    path.write_text(text if text is not None else dump_toml(BASE if doc is None else doc))
    return path


def ply_ascii(vertices, faces) -> bytes:
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(vertices)}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {len(faces)}\n"
            "property list uchar int vertex_indices\nend_header\n")
    body = "".join(" ".join(repr(float(c)) for c in v) + "\n" for v in vertices)
    body += "".join(f"3 {a} {b} {c}\n" for a, b, c in faces)
    return (head + body).encode("ascii")


def ply_binary(vertices, faces) -> bytes:
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
            "property float x\nproperty float y\nproperty float z\n"
            f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    body = b"".join(struct.pack("<3f", *v) for v in vertices)
    body += b"".join(struct.pack("<B3i", 3, *f) for f in faces)
    return head.encode("ascii") + body


TET_V = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
TET_F = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
NAN_V = [TET_V[0], (float("nan"), 0.0, 0.0), TET_V[2], TET_V[3]]
OUT_F = TET_F[:3] + [(1, 2, 7)]
NEG_F = TET_F[:3] + [(1, -1, 3)]


def _drop_last_line(data: bytes) -> bytes:
    return data[: data.rstrip(b"\n").rfind(b"\n") + 1]


OBJ_TET = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"


def _stl_binary(vertices, faces) -> bytes:
    out = bytearray(b"\0" * 80) + struct.pack("<I", len(faces))
    for f in faces:
        out += struct.pack("<3f", 0.0, 0.0, 0.0)
        for i in f:
            out += struct.pack("<3f", *map(float, vertices[i]))
        out += b"\0\0"
    return bytes(out)


def make_mesh(folder: Path, kind: str) -> str:
    """Write one (good or damaged) mesh file into ``folder``; return its name."""
    if kind == "missing":
        return "missing.ply"
    if kind == "directory":
        (folder / "x.ply").mkdir()
        return "x.ply"
    if kind == "fifo":
        os.mkfifo(folder / "pipe.obj")   # reading it would wait for a writer for ever
        return "pipe.obj"
    files = {
        "ascii_ok": ("ok_ascii.ply", lambda: ply_ascii(TET_V, TET_F)),
        "binary_ok": ("ok_binary.ply", lambda: ply_binary(TET_V, TET_F)),
        "ascii_nan": ("nan_ascii.ply", lambda: ply_ascii(NAN_V, TET_F)),
        "binary_nan": ("nan_binary.ply", lambda: ply_binary(NAN_V, TET_F)),
        "ascii_out_of_range": ("oor_ascii.ply", lambda: ply_ascii(TET_V, OUT_F)),
        "binary_out_of_range": ("oor_binary.ply", lambda: ply_binary(TET_V, OUT_F)),
        "binary_negative_index": ("neg_binary.ply", lambda: ply_binary(TET_V, NEG_F)),
        "ascii_no_faces": ("nofaces_ascii.ply", lambda: ply_ascii(TET_V, [])),
        "binary_no_faces": ("nofaces_binary.ply", lambda: ply_binary(TET_V, [])),
        "binary_truncated": ("half_dragon.ply",
                             lambda: DRAGON.read_bytes()[: DRAGON.stat().st_size // 2]),
        "ascii_truncated": ("cut_ascii.ply", lambda: _drop_last_line(ply_ascii(TET_V, TET_F))),
        "ascii_cut_mid_line": ("cut_mid.ply", lambda: ply_ascii(TET_V, TET_F)[:-3]),
        "ascii_short_vertex_row": ("short_row.ply", lambda: ply_ascii(TET_V, TET_F).replace(
            b"0.0 0.0 1.0\n", b"0.0 0.0\n")),
        "binary_one_byte_short": ("short_binary.ply", lambda: ply_binary(TET_V, TET_F)[:-1]),
        "header_truncated": ("cut_header.ply", lambda: ply_ascii(TET_V, TET_F)[:40]),
        "garbage": ("garbage.ply", lambda: b"this is not a mesh at all\n" * 20),
        "empty_file": ("empty.ply", lambda: b""),
        "unsupported": ("points.xyz", lambda: b"0 0 0\n1 0 0\n0 1 0\n"),
        "obj_ok": ("ok.obj", lambda: OBJ_TET),
        "obj_zero_index": ("zero.obj", lambda: OBJ_TET.replace(b"f 1 2 3", b"f 0 1 2")),
        "obj_zero_index_slashes": ("zero_slash.obj", lambda: OBJ_TET.replace(b"f 1 2 3",
                                                                             b"f 0/1 1/1 2/1")),
        "stl_ok": ("ok.stl", lambda: _stl_binary(TET_V, TET_F)),
        "stl_truncated": ("cut.stl", lambda: _stl_binary(TET_V, TET_F)[:-30]),
        "stl_tiny": ("tiny.stl", lambda: _stl_binary(TET_V, TET_F)[:50]),
    }
    name, content = files[kind]
    (folder / name).write_bytes(content())
    return name


def with_changes(*changes) -> dict:
    """A deep copy of BASE with ``(dotted.path, value)`` changes; value ``DELETE`` removes."""
    doc = copy.deepcopy(BASE)
    for path, value in changes:
        node = doc
        parts = path.split(".")
        for p in parts[:-1]:
            node = node[int(p)] if p.isdigit() else node.setdefault(p, {})
        last = int(parts[-1]) if parts[-1].isdigit() else parts[-1]
        if value is DELETE:
            del node[last]
        else:
            node[last] = value
    return doc


DELETE = object()


def run_check(args, capsys):
    """Run ``cvcts-eval scene check ARGS`` in-process; return (status, stdout, stderr)."""
    status = main(["scene", "check", *map(str, args)])
    out, err = capsys.readouterr()
    return status, out, err


def assert_one_error(status, err, source, key, fragment):
    assert status == 2
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.strip() == line and line
    assert line.startswith(f"error: {source}: {key}: "), line
    assert fragment in line, line


# --------------------------------------------------------------------------------------------
# bad scene files: (id, changes to BASE, expected key, fragment of the reason)

FILE_CASES = [
    # unknown keys
    ("unknown-top-level", [("lights", {"type": "point"})], "lights",
     "unknown key (did you mean 'light'?)"),
    ("unknown-top-level-scalar", [("version", 2)], "version", "unknown key"),
    ("unknown-in-cvcts", [("cvcts.cascade_resolutoin", 64)], "cvcts.cascade_resolutoin",
     "unknown key (did you mean 'cascade_resolution'?)"),
    ("unknown-in-camera", [("camera.fov_y_degs", 40.0)], "camera.fov_y_degs",
     "did you mean 'fov_y_deg'?"),
    ("unknown-in-object", [("objects.0.colour", [1.0, 0.0, 0.0])], "objects[0].colour",
     "did you mean 'color'?"),
    ("primitive-key-on-wrong-primitive", [("objects.0.radius", 2.0)], "objects[0].radius",
     "unknown key"),
    ("unknown-in-timing", [("timing", {"frame": 3})], "timing.frame", "did you mean 'frames'?"),
    # wrong types
    ("string-for-number", [("camera.fov_y_deg", "wide")], "camera.fov_y_deg",
     "expected a number, got the string 'wide'"),
    ("bool-for-int", [("cvcts.cascade_count", True)], "cvcts.cascade_count",
     "expected an integer, got a boolean"),
    ("float-for-int", [("cvcts.cascade_resolution", 64.0)], "cvcts.cascade_resolution",
     "expected an integer, got the number 64.0"),
    ("bool-for-number", [("camera.near", False)], "camera.near", "expected a number, got a boolean"),
    ("string-for-int", [("render", {"width": "720"})], "render.width",
     "expected an integer, got the string '720'"),
    ("list-too-short", [("camera.position", [0.0, 1.0])], "camera.position",
     "expected a list of 3 numbers, got a list of 2"),
    ("list-too-long", [("objects.0.size", [1.0, 2.0, 3.0])], "objects[0].size",
     "expected a list of 2 numbers, got a list of 3"),
    ("number-for-list", [("camera.target", 0.0)], "camera.target",
     "expected a list of 3 numbers, got the number 0.0"),
    ("string-in-list", [("light.direction", [0.0, "up", 0.0])], "light.direction",
     "element 1: expected a number, got the string 'up'"),
    ("string-for-bool", [("cvcts.snap", "yes")], "cvcts.snap", "expected true or false"),
    ("int-for-bool", [("objects.0.place_on_ground", 1)], "objects[0].place_on_ground",
     "expected true or false, got the number 1"),
    ("number-for-name", [("name", 5)], "name", "expected a string, got the number 5"),
    ("empty-name", [("name", "  ")], "name", "is empty"),
    ("scalar-for-section", [("camera", 5)], "camera", "expected a table [camera]"),
    ("bad-choice", [("cvcts.voxelization", "magic")], "cvcts.voxelization",
     "must be one of 'raster', 'msaa', 'conservative', 'conservative_nv', 'compute', got 'magic'"),
    ("bad-preset", [("render.preset", "fast")], "render.preset",
     "must be one of 'optimized', 'thesis', got 'fast'"),
    ("objects-not-tables", [("objects", [1, 2])], "objects[0]", "expected a table, got the number 1"),
    # non-finite
    ("nan-number", [("cvcts.cascade_size", float("nan"))], "cvcts.cascade_size",
     "must be finite, got nan"),
    ("inf-number", [("camera.fov_y_deg", float("inf"))], "camera.fov_y_deg",
     "must be finite, got inf"),
    ("inf-in-vector", [("light.direction", [0.0, float("inf"), 0.0])], "light.direction",
     "element 1: must be finite, got inf"),
    ("nan-in-translate", [("objects.0.translate", [float("nan"), 0.0, 0.0])],
     "objects[0].translate", "element 0: must be finite, got nan"),
    ("minus-inf-position", [("camera.position", [0.0, float("-inf"), 0.0])], "camera.position",
     "element 1: must be finite, got -inf"),
    ("int-too-large-for-float", [("cvcts.cascade_size", 10**400)], "cvcts.cascade_size",
     "must be finite, got inf"),
    ("int-too-large-in-vector", [("objects.0.translate", [0, -(10**400), 0])],
     "objects[0].translate", "element 1: must be finite, got -inf"),
    # light
    ("zero-light-direction", [("light.direction", [0.0, 0.0, 0.0])], "light.direction",
     "has zero length"),
    ("missing-light-direction", [("light", {"type": "directional"})], "light.direction",
     "missing (required)"),
    ("point-light-missing-position", [("light", {"type": "point"})], "light.position",
     "missing (required)"),
    ("point-light-with-direction",
     [("light", {"type": "point", "position": [0.0, 5.0, 0.0], "direction": [0.0, 1.0, 0.0]})],
     "light.direction", "only directional lights have a direction"),
    ("directional-light-with-position", [("light.position", [0.0, 5.0, 0.0])], "light.position",
     "only point lights have a position"),
    # the light's size (issue 26)
    ("negative-angular-diameter", [("light.angular_diameter_deg", -1.0)],
     "light.angular_diameter_deg", "must be >= 0, got -1"),
    ("huge-angular-diameter", [("light.angular_diameter_deg", 45.0)],
     "light.angular_diameter_deg", "must be <= 30, got 45"),
    ("string-angular-diameter", [("light.angular_diameter_deg", "sun")],
     "light.angular_diameter_deg", "expected a number, got the string 'sun'"),
    ("directional-light-with-radius", [("light.radius", 0.5)], "light.radius",
     "only point lights have a radius (light.type is 'directional')"),
    ("point-light-with-angular-diameter",
     [("light", {"type": "point", "position": [0.0, 5.0, 0.0], "angular_diameter_deg": 1.0})],
     "light.angular_diameter_deg",
     "only directional lights have an angular_diameter_deg (light.type is 'point')"),
    ("negative-point-light-radius",
     [("light", {"type": "point", "position": [0.0, 5.0, 0.0], "radius": -0.1})],
     "light.radius", "must be >= 0, got -0.1"),
    ("cone-aperture-other-word", [("cvcts.cone_aperture_deg", "sun")], "cvcts.cone_aperture_deg",
     "expected degrees (a number) or 'light' (the light's size), got the string 'sun'"),
    ("cone-aperture-zero", [("cvcts.cone_aperture_deg", 0.0)], "cvcts.cone_aperture_deg",
     "must be > 0, got 0"),
    ("bad-accumulation", [("cvcts.accumulation", "sum")], "cvcts.accumulation",
     "must be one of 'gain', 'opacity', got 'sum'"),
    ("negative-nearest-height", [("cvcts.nearest_height_voxels", -1.0)],
     "cvcts.nearest_height_voxels", "must be >= 0, got -1"),
    ("bad-csm-filter", [("csm.filter", "pcss5")], "csm.filter",
     "must be one of 'none', 'pcf3', 'pcf5', 'poisson', 'pcss', got 'pcss5'"),
    ("pcss-texels-too-small", [("csm.pcss_max_texels", 0.5)], "csm.pcss_max_texels",
     "must be >= 1, got 0.5"),
    ("unknown-light-type", [("light.type", "spot")], "light.type",
     "must be one of 'directional', 'point', got 'spot'"),
    ("missing-light", [("light", DELETE)], "light", "missing (required)"),
    # non-positive sizes
    ("plane-size-zero", [("objects.0.size", [0.0, 10.0])], "objects[0].size",
     "element 0: must be > 0, got 0"),
    ("plane-size-negative", [("objects.0.size", [10.0, -1.0])], "objects[0].size",
     "element 1: must be > 0, got -1"),
    ("box-extents-zero", [("objects.0", {"primitive": "box", "extents": [1.0, 0.0, 1.0]})],
     "objects[0].extents", "element 1: must be > 0, got 0"),
    ("sphere-radius-zero", [("objects.0", {"primitive": "sphere", "radius": 0.0})],
     "objects[0].radius", "must be > 0, got 0"),
    ("sphere-radius-negative", [("objects.0", {"primitive": "sphere", "radius": -2})],
     "objects[0].radius", "must be > 0, got -2"),
    ("fit-size-zero", [("objects.0.fit_size", 0.0)], "objects[0].fit_size", "must be > 0, got 0"),
    ("fit-size-negative", [("objects.0.fit_size", -3.0)], "objects[0].fit_size",
     "must be > 0, got -3"),
    ("scale-zero", [("objects.0.scale", 0)], "objects[0].scale", "must be > 0, got 0"),
    ("scale-vector-negative", [("objects.0.scale", [1.0, -1.0, 1.0])], "objects[0].scale",
     "element 1: must be > 0, got -1"),
    ("fit-size-and-scale", [("objects.0.fit_size", 2.0), ("objects.0.scale", 2.0)],
     "objects[0].scale", "give either 'fit_size' or 'scale', not both"),
    ("cascade-size-zero", [("cvcts.cascade_size", 0.0)], "cvcts.cascade_size",
     "must be > 0, got 0"),
    ("cascade-size-negative", [("cvcts.cascade_size", -8.0)], "cvcts.cascade_size",
     "must be > 0, got -8"),
    ("cascade-blend-too-wide", [("cvcts.cascade_blend", 0.5)], "cvcts.cascade_blend",
     "must be <= 0.25, got 0.5"),
    ("cascade-blend-negative", [("cvcts.cascade_blend", -0.1)], "cvcts.cascade_blend",
     "must be >= 0, got -0.1"),
    ("render-width-zero", [("render", {"width": 0})], "render.width", "must be >= 8, got 0"),
    ("render-height-two", [("render", {"height": 2})], "render.height", "must be >= 8, got 2"),
    ("sphere-subdivisions-too-many", [("objects.0", {"primitive": "sphere", "subdivisions": 7})],
     "objects[0].subdivisions", "must be <= 6, got 7"),
    # cascades
    ("resolution-not-power-of-two", [("cvcts.cascade_resolution", 300)],
     "cvcts.cascade_resolution", "must be a power of two, got 300"),
    ("resolution-below-minimum", [("cvcts.cascade_resolution", 2)], "cvcts.cascade_resolution",
     "must be >= 4, got 2"),
    ("resolution-zero", [("cvcts.cascade_resolution", 0)], "cvcts.cascade_resolution",
     "must be >= 4, got 0"),
    ("resolution-negative", [("cvcts.cascade_resolution", -64)], "cvcts.cascade_resolution",
     "must be >= 4, got -64"),
    ("resolution-huge-power-of-two", [("cvcts.cascade_resolution", 2**400)],
     "cvcts.cascade_resolution", "must be <= 65536"),
    ("cascade-count-zero", [("cvcts.cascade_count", 0)], "cvcts.cascade_count",
     "must be >= 1, got 0"),
    ("cascade-count-nine", [("cvcts.cascade_count", 9)], "cvcts.cascade_count",
     "must be <= 8, got 9"),
    ("msaa-samples-not-power-of-two", [("cvcts.msaa_samples", 3)], "cvcts.msaa_samples",
     "must be a power of two, got 3"),
    ("max-distance-bad-string", [("cvcts.max_distance", "far")], "cvcts.max_distance",
     "expected a number, got the string 'far'"),
    ("memory-over-budget-in-file",
     [("cvcts.cascade_resolution", DELETE), ("cvcts.memory_budget_mb", 50.0)],
     "cvcts.cascade_resolution", "3 cascades of 2048^3 bricks with surface 'planes' need 63 MB, over "
     "cvcts.memory_budget_mb = 50"),
    # camera
    ("far-equals-near", [("camera.near", 1.0), ("camera.far", 1.0)], "camera.far",
     "must be greater than near (1), got 1"),
    ("far-below-near", [("camera.near", 1.0), ("camera.far", 0.5)], "camera.far",
     "must be greater than near (1), got 0.5"),
    ("near-zero", [("camera.near", 0.0)], "camera.near", "must be > 0, got 0"),
    ("target-equals-position", [("camera.target", [0.0, 2.0, 6.0])], "camera.target",
     "equals camera.position"),
    ("up-parallel-to-view", [("camera.position", [0.0, 5.0, 0.0])], "camera.up",
     "is parallel to the view direction"),
    ("up-zero", [("camera.up", [0.0, 0.0, 0.0])], "camera.up", "has zero length"),
    ("fov-180", [("camera.fov_y_deg", 180.0)], "camera.fov_y_deg", "must be < 180, got 180"),
    ("fov-zero", [("camera.fov_y_deg", 0)], "camera.fov_y_deg", "must be > 0, got 0"),
    ("missing-camera-position", [("camera.position", DELETE)], "camera.position",
     "missing (required)"),
    # objects
    ("color-above-one", [("objects.0.color", [1.5, 0.0, 0.0])], "objects[0].color",
     "components must lie in [0, 1], got [1.5, 0.0, 0.0]"),
    ("color-below-zero", [("objects.0.color", [0.5, -0.1, 0.0])], "objects[0].color",
     "components must lie in [0, 1]"),
    ("objects-missing", [("objects", DELETE)], "objects", "missing (required)"),
    ("objects-empty", [("objects", [])], "objects", "expected at least one [[objects]] table"),
    ("mesh-and-primitive", [("objects.0.mesh", "meshes/stanford_dragon_19k.ply")], "objects[0]",
     "needs exactly one of 'mesh' or 'primitive'"),
    ("neither-mesh-nor-primitive", [("objects.0", {"color": [0.5, 0.5, 0.5]})], "objects[0]",
     "needs exactly one of 'mesh' or 'primitive'"),
    ("unknown-primitive", [("objects.0.primitive", "cone")], "objects[0].primitive",
     "must be one of 'plane', 'box', 'sphere', got 'cone'"),
    ("second-object-bad", [("objects", [{"primitive": "plane"}, {"primitive": "box", "extents": [1, 1, -1]}])],
     "objects[1].extents", "element 2: must be > 0, got -1"),
    ("mesh-empty-string", [("objects.0", {"mesh": ""})], "objects[0].mesh", "is empty"),
    ("mesh-not-a-string", [("objects.0", {"mesh": 5})], "objects[0].mesh",
     "expected a string, got the number 5"),
    ("mesh-nul-character", [("objects.0", {"mesh": "a\0.ply"})], "objects[0].mesh",
     "contains a NUL character"),
    ("subdivide-too-many", [("objects.0", {"mesh": "meshes/stanford_dragon_19k.ply", "subdivide": 5})],
     "objects[0].subdivide", "must be <= 4, got 5"),
    ("subdivide-on-primitive", [("objects.0.subdivide", 1)], "objects[0].subdivide", "unknown key"),
]


@pytest.mark.parametrize("changes, key, fragment", [c[1:] for c in FILE_CASES],
                         ids=[c[0] for c in FILE_CASES])
def test_bad_scene_file(tmp_path, capsys, changes, key, fragment):
    path = write_scene(tmp_path, with_changes(*changes))
    status, out, err = run_check([path], capsys)
    assert_one_error(status, err, path, key, fragment)
    assert out == ""


def test_base_scene_is_valid(tmp_path, capsys):
    """The cases above each break one thing of a scene that is itself valid."""
    status, out, err = run_check([write_scene(tmp_path)], capsys)
    assert (status, err) == (0, "")
    assert "test_scene" in out


def test_toml_syntax_error(tmp_path, capsys):
    path = write_scene(tmp_path, text='name = "x"\n[camera\nposition = [0, 1, 2]\n')
    status, _, err = run_check([path], capsys)
    assert_one_error(status, err, path, "-", "invalid TOML")


def test_duplicate_key_is_a_toml_error(tmp_path, capsys):
    path = write_scene(tmp_path, text=dump_toml(BASE) + '\n[cvcts]\ncascade_count = 2\n')
    status, _, err = run_check([path], capsys)
    assert_one_error(status, err, path, "-", "invalid TOML")


def test_missing_scene_file(tmp_path, capsys):
    path = tmp_path / "nope.toml"
    status, _, err = run_check([path], capsys)
    assert_one_error(status, err, path, "-", "no such file")


def test_scene_file_is_a_directory(tmp_path, capsys):
    path = tmp_path / "dir.toml"
    path.mkdir()
    status, _, err = run_check([path], capsys)
    assert_one_error(status, err, path, "-", "is a directory")


def test_scene_file_not_utf8(tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    status, _, err = run_check([path], capsys)
    assert_one_error(status, err, path, "-", "cannot read")


# --------------------------------------------------------------------------------------------
# meshes

MESH_CASES = [
    ("ascii_nan", "1 vertices are not finite (first: vertex 1)"),
    ("binary_nan", "1 vertices are not finite (first: vertex 1)"),
    ("ascii_out_of_range", "face 3 indexes vertex 7, outside 0..3"),
    ("binary_out_of_range", "face 3 indexes vertex 7, outside 0..3"),
    ("binary_negative_index", "face 3 indexes vertex -1, outside 0..3"),
    ("ascii_no_faces", "mesh has no triangles"),
    ("binary_no_faces", "mesh has no triangles"),
    ("binary_truncated", "truncated PLY: header declares 9666 vertices and 19332 faces"),
    ("ascii_truncated", "truncated PLY: header declares 8 data rows, the file has 7"),
    ("ascii_cut_mid_line", "header declares 4 faces but only 3 loaded"),
    ("ascii_short_vertex_row", "cannot parse mesh"),
    ("binary_one_byte_short", "truncated PLY: header declares 4 vertices and 4 faces (100 bytes "
                              "at least), the body has 99 bytes"),
    ("header_truncated", "truncated PLY header (no end_header)"),
    ("garbage", "not a PLY file (no 'ply' magic)"),
    ("empty_file", "not a PLY file"),
    ("missing", "mesh file not found"),
    ("directory", "is not a regular file"),
    ("fifo", "is not a regular file"),
    ("obj_zero_index", "line 5: face index '0' (OBJ indices start at 1)"),
    ("obj_zero_index_slashes", "line 5: face index '0/1' (OBJ indices start at 1)"),
    ("stl_truncated", "damaged STL: neither ASCII nor whole binary; its header declares 4 "
                      "triangles (284 bytes), the file has 254 bytes"),
    ("stl_tiny", "damaged STL: neither ASCII nor whole binary; it is shorter than the 84-byte"),
    ("unsupported", "unsupported mesh format '.xyz'"),
]


@pytest.mark.parametrize("kind, fragment", MESH_CASES, ids=[c[0] for c in MESH_CASES])
def test_bad_mesh(tmp_path, capsys, kind, fragment):
    name = make_mesh(tmp_path, kind)
    doc = with_changes(("objects", [{"primitive": "plane"}, {"mesh": name, "fit_size": 2.0}]))
    path = write_scene(tmp_path, doc)
    status, out, err = run_check([path], capsys)
    assert_one_error(status, err, (tmp_path / name).resolve(), "objects[1].mesh", fragment)
    assert out == ""


@pytest.mark.parametrize("kind", ["obj_ok", "stl_ok"])
def test_the_twins_of_the_damaged_obj_and_stl_load(tmp_path, kind):
    """The same tetrahedron, whole and 1-based, loads: 4 faces."""
    name = make_mesh(tmp_path, kind)
    scene = load_scene(write_scene(tmp_path, with_changes(("objects", [{"mesh": name}]))))
    assert len(scene.objects[0].faces) == 4


def _never_read(monkeypatch, name: str) -> None:
    """Fail the test if the file called ``name`` is read whole (Path.read_bytes)."""
    read = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes",
                        lambda self: pytest.fail(f"{name} read") if self.name == name
                        else read(self))


def test_a_mesh_over_the_size_limit_is_refused_before_reading(tmp_path, capsys, monkeypatch):
    """A mesh is read whole into memory: a file over MESH_MAX_BYTES is refused from its size
    (a 6 GB file reached 6.4 GB of memory); the twin at the real limit loads."""
    import cvcts_eval.scene as scene_module

    name = make_mesh(tmp_path, "binary_ok")
    path = write_scene(tmp_path, with_changes(("objects", [{"mesh": name}])))
    monkeypatch.setattr(scene_module, "MESH_MAX_BYTES", 100)
    _never_read(monkeypatch, name)
    status, out, err = run_check([path], capsys)
    assert_one_error(status, err, (tmp_path / name).resolve(), "objects[0].mesh",
                     "over the 0 MB a mesh may have")
    monkeypatch.undo()
    assert load_scene(path).objects[0].faces.shape == (4, 3)


def test_a_fifo_as_scene_file_is_refused_at_once(tmp_path, capsys):
    """A named pipe as the scene: reading would wait for a writer for ever."""
    path = tmp_path / "pipe.toml"
    os.mkfifo(path)
    status, _, err = run_check([path], capsys)
    assert_one_error(status, err, path, "-", "is not a regular file")


@pytest.mark.parametrize("kind", ["ascii_ok", "binary_ok"])
def test_good_small_ply(tmp_path, kind):
    name = make_mesh(tmp_path, kind)
    scene = load_scene(write_scene(tmp_path, with_changes(("objects", [{"mesh": name}]))))
    (obj,) = scene.objects
    assert obj.label == name
    assert obj.faces.tolist() == [list(f) for f in TET_F]
    np.testing.assert_array_equal(obj.vertices, np.array(TET_V))


def test_mesh_errors_are_one_family(tmp_path):
    name = make_mesh(tmp_path, "binary_truncated")
    path = write_scene(tmp_path, with_changes(("objects", [{"mesh": name}])))
    with pytest.raises(MeshError) as info:
        load_scene(path)
    assert isinstance(info.value, ConfigError) and isinstance(info.value, CvctsError)
    assert info.value.source == str((tmp_path / name).resolve())
    assert info.value.key == "objects[0].mesh"


# --------------------------------------------------------------------------------------------
# --set

SET_CASES = [
    ("malformed", ["--set", "foo"], "foo", "expected section.key=value"),
    ("no-section", ["--set", "name=x"], "name", "expected section.key=value"),
    ("empty-path", ["--set", "=5"], "-", "expected section.key=value"),
    ("empty-value", ["--set", "cvcts.cascade_resolution="], "cvcts.cascade_resolution",
     "cannot parse value '' as TOML"),
    ("unparsable-value", ["--set", "objects.0.color=[1,0"], "objects.0.color",
     "cannot parse value '[1,0' as TOML"),
    ("not-power-of-two", ["--set", "cvcts.cascade_resolution=300"], "cvcts.cascade_resolution",
     "must be a power of two, got 300"),
    ("unknown-key", ["--set", "cvcts.cascade_resolutoin=256"], "cvcts.cascade_resolutoin",
     "unknown key (did you mean 'cascade_resolution'?)"),
    ("unknown-section", ["--set", "cvcst.cascade_count=2"], "cvcst",
     "unknown key (did you mean 'cvcts'?)"),
    ("no-such-object", ["--set", "objects.5.color=[1,0,0]"], "objects[5]", "no such object"),
    ("whole-object", ["--set", "objects.0=1"], "objects[0]", "cannot set a whole object"),
    ("fit-size-huge", ["--set", "objects.0.fit_size=1e300"], "objects[0].fit_size",
     "must be <= 1e+12, got 1e+300"),
    ("translate-huge", ["--set", "objects.0.translate=[0,1e300,0]"], "objects[0].translate",
     "element 1: must lie within +-1e+12, got 1e+300"),
    ("step-factor-tiny", ["--set", "cvcts.step_factor=1e-300"], "cvcts.step_factor",
     "1e-300 allows up to 1.92e+302 cone samples a pixel (cascade_count x cascade_resolution / "
     "step_factor), over the budget of 1,048,576"),
    ("render-too-many-pixels", ["--set", "render.width=16384", "--set", "render.height=16384"],
     "render.height", "16384 x 16384 = 268,435,456 pixels, over the 16,777,216 (4096^2)"),
    ("key-inside-a-value", ["--set", "camera.fov_y_deg.x=3"], "camera.fov_y_deg",
     "is a value (the number 50.0), not a table: it has no key 'x'"),
    ("key-inside-an-absent-value", ["--set", "render.width.x=3"], "render.width",
     "expected an integer, got a table"),
    ("into-a-scalar", ["--set", "name.x=1"], "name", "is a value (the string 'test_scene'), not a table"),
    ("unknown-section-key", ["--set", "render.depth=24"], "render.depth", "unknown key"),
    ("into-a-list", ["--set", "camera.position.x=1"], "camera.position.x", "cannot set a whole"),
    ("bare-word-for-number", ["--set", "camera.fov_y_deg=wide"], "camera.fov_y_deg",
     "expected a number, got the string 'wide'"),
    ("object-color", ["--set", "objects.0.color=[1,0,2]"], "objects[0].color",
     "components must lie in [0, 1]"),
    ("zero-direction", ["--set", "light.direction=[0,0,0]"], "light.direction", "has zero length"),
    ("new-section-bad", ["--set", "timing.frames=0"], "timing.frames", "must be >= 1, got 0"),
    ("non-ascii-digit-index", ["--set", "objects.\u00b2.color=[1,0,0]"], "objects.\u00b2",
     "is not a table"),
    ("csm-max-distance-under-near", ["--set", "csm.max_distance=0.05"], "csm.max_distance",
     "must be greater than camera.near (0.1), got 0.05"),
    ("memory-over-budget", ["--set", "cvcts.memory_budget_mb=100", "--set", "cvcts.voxel_format=r8",
                            "--set", "cvcts.cascade_resolution=512"],
     "cvcts.cascade_resolution", "need 384 MB, over cvcts.memory_budget_mb = 100"),
    ("memory-budget-only-overridden", ["--set", "cvcts.memory_budget_mb=0.1"],
     "cvcts.cascade_resolution",
     "3 cascades of 64^3 bricks with surface 'planes' need 0.246094 MB, over "
     "cvcts.memory_budget_mb = 0.1"),
]


@pytest.mark.parametrize("args, key, fragment", [c[1:] for c in SET_CASES],
                         ids=[c[0] for c in SET_CASES])
def test_bad_set(tmp_path, capsys, args, key, fragment):
    path = write_scene(tmp_path)
    status, out, err = run_check([path, *args], capsys)
    assert_one_error(status, err, "--set", key, fragment)
    assert out == ""


def test_memory_budget_at_the_default_resolution(tmp_path, capsys):
    """2048^3 sparse bricks are the default: a file that never names the resolution, with a
    50 MB budget set; under the thesis preset, its 3 x 512^3 R8."""
    path = write_scene(tmp_path, with_changes(("cvcts.cascade_resolution", DELETE)))
    status, _, err = run_check([path, "--set", "cvcts.memory_budget_mb=50"], capsys)
    assert_one_error(status, err, "--set", "cvcts.cascade_resolution",
                     "3 cascades of 2048^3 bricks with surface 'planes' need 63 MB, over "
                     "cvcts.memory_budget_mb = 50")
    # the cone's defaults hold no surface bounds: 51 MB
    status, _, err = run_check([path, "--set", "cvcts.memory_budget_mb=50",
                                "--set", "cvcts.tracer=cone"], capsys)
    assert_one_error(status, err, "--set", "cvcts.cascade_resolution",
                     "3 cascades of 2048^3 bricks need 51 MB, over cvcts.memory_budget_mb = 50")
    status, _, err = run_check([path, "--set", "cvcts.memory_budget_mb=100",
                                "--set", "render.preset=thesis"], capsys)
    assert_one_error(status, err, "--set", "cvcts.cascade_resolution",
                     "3 cascades of 512^3 r8 need 384 MB, over cvcts.memory_budget_mb = 100")


def test_error_in_file_key_names_the_file_despite_set(tmp_path, capsys):
    """Only the overridden key is blamed on --set; a bad key of the file still names the file."""
    path = write_scene(tmp_path, with_changes(("cvcts.cascade_resolution", 300)))
    status, _, err = run_check([path, "--set", "cvcts.cascade_count=2"], capsys)
    assert_one_error(status, err, path, "cvcts.cascade_resolution", "must be a power of two")


def test_set_fixes_a_bad_file_value(tmp_path):
    path = write_scene(tmp_path, with_changes(("cvcts.cascade_resolution", 300)))
    config = load_scene_config(path, ["cvcts.cascade_resolution=128"])
    assert config.cvcts.cascade_resolution == 128


def test_set_switch_directional_to_point_is_refused_clearly(tmp_path, capsys):
    """The file names a direction; switching the type with --set does not silently drop it."""
    path = write_scene(tmp_path)
    status, _, err = run_check(
        [path, "--set", "light.type=point", "--set", "light.position=[0,20,0]"], capsys)
    assert_one_error(status, err, path, "light.direction",
                     "only directional lights have a direction (light.type is 'point')")


def test_set_point_light(tmp_path, capsys):
    doc = with_changes(("light", {"type": "point", "position": [1.0, 2.0, 3.0]}))
    path = write_scene(tmp_path, doc)
    sets = ["light.type=point", "light.position=[0,20,0]"]
    config = load_scene_config(path, sets)
    assert config.light == LightConfig("point", None, (0.0, 20.0, 0.0), None, 0.0)
    assert config.overrides == tuple(sets)
    status, out, err = run_check([path, "--set", sets[0], "--set", sets[1]], capsys)
    assert (status, err) == (0, "")


def test_set_point_light_on_a_file_without_direction(tmp_path):
    """A [light] with only a type is incomplete alone, and completed by --set."""
    path = write_scene(tmp_path, with_changes(("light", {"type": "directional"})))
    config = load_scene_config(path, ["light.type=point", "light.position=[0,20,0]"])
    assert config.light.type == "point" and config.light.position == (0.0, 20.0, 0.0)


def test_overrides_recorded_and_applied(tmp_path, capsys):

    path = write_scene(tmp_path)
    sets = ["cvcts.cascade_resolution=128", "objects.0.color=[1,0,0]", "cvcts.snap=false",
            "render.width=640", "light.type=\"directional\""]
    config = load_scene_config(path, sets)
    assert config.overrides == tuple(sets)
    assert config.cvcts.cascade_resolution == 128
    assert config.cvcts.snap is False
    assert config.objects[0].color == (1.0, 0.0, 0.0)
    assert config.render == RenderConfig(640, 720)
    args = [a for s in sets for a in ("--set", s)]
    status, out, err = run_check([path, *args, "--json"], capsys)
    assert (status, err) == (0, "")
    summary = json.loads(out)
    assert summary["overrides"] == sets
    assert summary["cvcts"]["cascade_resolution"] == 128
    assert [c["resolution"] for c in summary["cascades"]] == [128] * 3
    # bricks: 1,024 slots ("auto") of 68 bytes and 16 of the surface bounds
    assert summary["memory_bytes_total"] == 3 * 1024 * 84


def test_later_set_wins(tmp_path):
    path = write_scene(tmp_path)
    config = load_scene_config(path, ["cvcts.cascade_count=2", "cvcts.cascade_count=5"])
    assert config.cvcts.cascade_count == 5


# --------------------------------------------------------------------------------------------
# good input


def test_defaults(tmp_path):
    doc = {"name": "minimal", "camera": {"position": [0.0, 1.0, 5.0], "target": [0.0, 0.0, 0.0]},
           "light": {"direction": [0.0, 1.0, 0.0]}, "objects": [{"primitive": "plane"}]}
    config = load_scene_config(write_scene(tmp_path, doc))
    assert config.name == "minimal"
    assert config.camera == CameraConfig((0.0, 1.0, 5.0), (0.0, 0.0, 0.0), 60.0, 0.1, 1000.0,
                                         (0.0, 1.0, 0.0))
    assert config.light == LightConfig("directional", (0.0, 1.0, 0.0), None, 0.53, None)
    assert config.render == RenderConfig(720, 720)
    assert config.timing == TimingConfig(5, 1, 1)
    assert config.cvcts == CvctsConfig()
    assert (config.cvcts.cascade_count, config.cvcts.cascade_size,
            config.cvcts.cascade_resolution) == (3, 32.0, 2048)
    assert (config.cvcts.voxel_format, config.cvcts.resolved_brick_capacity,
            config.cvcts.cone_aperture_deg) == ("bricks", 2**18, "light")
    assert config.cvcts.max_distance is None and config.cvcts.resolved_max_distance() == 128.0
    (obj,) = config.objects
    assert (obj.primitive, obj.mesh, obj.size, obj.color) == ("plane", None, (1.0, 1.0),
                                                              (0.8, 0.8, 0.8))
    assert config.overrides == ()
    assert config.source == tmp_path / "scene.toml"


def test_the_light_has_a_size_and_the_cone_follows_it(tmp_path):
    """The sun's 0.53 degrees unless the scene says; CVCTS's cone is the light's by default, a
    number when given; a point light's radius is 0 unless given."""
    from cvcts_eval.methods.cvcts.settings import cone_aperture_of
    config = load_scene_config(write_scene(tmp_path))
    assert config.light.angular_diameter_deg == 0.53 and config.light.radius is None
    assert cone_aperture_of(config.cvcts, config.light) == 0.53
    wide = load_scene_config(write_scene(tmp_path, with_changes(
        ("light.angular_diameter_deg", 4.0))))
    assert cone_aperture_of(wide.cvcts, wide.light) == 4.0
    fixed = load_scene_config(write_scene(tmp_path, with_changes(
        ("light.angular_diameter_deg", 4.0), ("cvcts.cone_aperture_deg", 1.5))))
    assert cone_aperture_of(fixed.cvcts, fixed.light) == 1.5
    point = load_scene_config(write_scene(tmp_path, with_changes(
        ("light", {"type": "point", "position": [0.0, 5.0, 0.0], "radius": 0.25}))))
    assert point.light.radius == 0.25 and point.light.angular_diameter_deg is None
    assert cone_aperture_of(point.cvcts, point.light) is None   # the shader's, per pixel
    np.testing.assert_allclose(point.light.sin_half_angle(np.array([0.5, 1.0, 0.2])),
                               [0.5, 0.25, 1.0])


def test_max_distance_auto_and_number(tmp_path):
    assert load_scene_config(write_scene(tmp_path, with_changes(
        ("cvcts.max_distance", "auto")))).cvcts.max_distance is None
    assert load_scene_config(write_scene(tmp_path, with_changes(
        ("cvcts.max_distance", 12)))).cvcts.max_distance == 12.0


@pytest.mark.parametrize("direction, expected", [
    ([1.0, 2.0, 2.0], (1 / 3, 2 / 3, 2 / 3)),
    ([0.0, -5.0, 0.0], (0.0, -1.0, 0.0)),
    ([1e200, 1e200, 0.0], (math.sqrt(0.5), math.sqrt(0.5), 0.0)),  # no overflow to a 0 vector
    ([1e-200, 0.0, 0.0], (1.0, 0.0, 0.0)),  # tiny but not zero
])
def test_light_direction_normalized(tmp_path, direction, expected):
    config = load_scene_config(write_scene(tmp_path, with_changes(("light.direction", direction))))
    assert config.light.type == "directional" and config.light.position is None
    np.testing.assert_allclose(config.light.direction, expected, rtol=1e-15, atol=1e-15)
    assert math.isclose(math.hypot(*config.light.direction), 1.0, rel_tol=1e-15)


def test_mesh_path_is_relative_to_the_scene_file(scene_dir):
    sub = scene_dir / "sub"
    sub.mkdir()
    doc = with_changes(("objects", [{"mesh": "../meshes/stanford_dragon_19k.ply"}]))
    config = load_scene_config(write_scene(sub, doc))
    assert config.objects[0].mesh == (scene_dir / "meshes" / "stanford_dragon_19k.ply").resolve()


def _box_scene(tmp_path, **obj):
    doc = with_changes(("objects", [{"primitive": "box", **obj}]))
    return load_scene(write_scene(tmp_path, doc))


def test_transform_order_box(tmp_path):
    """fit_size, then rotate, then place_on_ground, then translate, with known numbers."""
    scene = _box_scene(tmp_path, extents=[2.0, 4.0, 1.0], fit_size=8.0, rotate_deg=[0.0, 0.0, 90.0],
                       place_on_ground=True, translate=[10.0, 1.0, -3.0])
    # fit: x2 -> extents (4, 8, 2); Rz(90): (x, y) -> (-y, x) -> extents (8, 4, 2);
    # ground: y from 0, x and z centred; translate last (so the bottom is at y = 1, not 0).
    np.testing.assert_allclose(scene.bounds, [[6.0, 1.0, -4.0], [14.0, 5.0, -2.0]], atol=1e-12)
    assert scene.triangle_count == 12


def test_fit_size_before_rotation(tmp_path):
    """fit_size measures the unrotated mesh: after Rz(45) the rotated box is larger than 8."""
    scene = _box_scene(tmp_path, extents=[2.0, 4.0, 1.0], fit_size=8.0, rotate_deg=[0.0, 0.0, 45.0])
    half = 6.0 / math.sqrt(2.0)  # (4 + 2) / sqrt(2): the half-extents 2 and 4 rotated by 45 deg
    np.testing.assert_allclose(scene.bounds, [[-half, -half, -1.0], [half, half, 1.0]], atol=1e-12)


def test_rotation_order_x_then_y(tmp_path):
    """R = Rz Ry Rx: about x first, then y. Extents (1, 2, 3) -> Rx90 (1, 3, 2) -> Ry90 (2, 3, 1)."""
    scene = _box_scene(tmp_path, extents=[1.0, 2.0, 3.0], rotate_deg=[90.0, 90.0, 0.0])
    np.testing.assert_allclose(scene.bounds[1] - scene.bounds[0], [2.0, 3.0, 1.0], atol=1e-12)


def test_scale_vector_and_scalar(tmp_path):
    scene = _box_scene(tmp_path, scale=[1.0, 2.0, 3.0], translate=[0.0, 0.0, 5.0])
    np.testing.assert_allclose(scene.bounds, [[-0.5, -1.0, 3.5], [0.5, 1.0, 6.5]], atol=1e-12)
    scene = _box_scene(tmp_path, scale=2)
    np.testing.assert_allclose(scene.bounds, [[-1.0] * 3, [1.0] * 3], atol=1e-12)


def test_place_on_ground_after_rotation(tmp_path):
    """A box rotated 90 deg about x stands on what was its side: its bottom is at y = 0."""
    scene = _box_scene(tmp_path, extents=[1.0, 2.0, 3.0], rotate_deg=[90.0, 0.0, 0.0],
                       place_on_ground=True)
    np.testing.assert_allclose(scene.bounds, [[-0.5, 0.0, -1.0], [0.5, 3.0, 1.0]], atol=1e-12)


def test_dragon_triangles(scene_dir):
    doc = with_changes(("objects", [{"mesh": "meshes/stanford_dragon_19k.ply", "fit_size": 10.0,
                                     "place_on_ground": True}]))
    scene = load_scene(write_scene(scene_dir, doc))
    assert scene.triangle_count == DRAGON_TRIANGLES
    assert scene.vertex_count == DRAGON_VERTICES
    lo, hi = scene.bounds
    assert lo[1] == pytest.approx(0.0, abs=1e-12)
    assert float(np.max(hi - lo)) == pytest.approx(10.0, rel=1e-12)
    assert np.all(np.isfinite(scene.objects[0].normals))
    np.testing.assert_allclose(np.linalg.norm(scene.objects[0].normals, axis=1), 1.0, rtol=1e-12)


def test_dragon_subdivided_once(scene_dir):
    doc = with_changes(("objects", [{"mesh": "meshes/stanford_dragon_19k.ply", "subdivide": 1}]))
    scene = load_scene(write_scene(scene_dir, doc))
    assert scene.triangle_count == 4 * DRAGON_TRIANGLES == 77_328
    assert scene.faces.dtype == np.int32 and scene.faces.max() < scene.vertex_count


def test_plane_normal_faces_up(tmp_path):
    doc = with_changes(("objects", [{"primitive": "plane", "size": [4.0, 2.0],
                                     "translate": [0.0, -1.0, 0.0]}]))
    scene = load_scene(write_scene(tmp_path, doc))
    (plane,) = scene.objects
    assert scene.triangle_count == 2
    np.testing.assert_array_equal(plane.normals, np.tile([0.0, 1.0, 0.0], (len(plane.normals), 1)))
    tri = plane.vertices[plane.faces]
    geometric = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(geometric[:, 1] > 0) and np.allclose(geometric[:, [0, 2]], 0.0)
    np.testing.assert_allclose(scene.bounds, [[-2.0, -1.0, -1.0], [2.0, -1.0, 1.0]])


def test_sphere_radius(tmp_path):
    scene = load_scene(write_scene(tmp_path, with_changes(
        ("objects", [{"primitive": "sphere", "radius": 2.5, "subdivisions": 1}]))))
    r = np.linalg.norm(scene.vertices, axis=1)
    np.testing.assert_allclose(r, 2.5, rtol=1e-12)
    assert scene.triangle_count == 80  # icosphere: 20 * 4^1


def test_presets_give_defaults_and_the_scene_wins(tmp_path):

    path = write_scene(tmp_path, copy.deepcopy(BASE))
    optimized = load_scene_config(path)
    thesis = load_scene_config(path, ["render.preset=thesis"])
    assert optimized.render.preset == "optimized" and thesis.render.preset == "thesis"
    assert optimized.cvcts.skip_unlit and optimized.cvcts.reuse and optimized.csm.cull_objects
    assert optimized.cvcts.cone_trace_shader == "compute"
    assert (thesis.cvcts.skip_unlit, thesis.cvcts.cull_objects, thesis.cvcts.reuse) == (
        False, False, False)
    assert thesis.cvcts.cone_trace_shader == "fragment" and thesis.cvcts.clear == "compute"
    assert (thesis.csm.cull_objects, thesis.csm.reuse) == (False, False)
    # keys the preset does not set keep their values
    assert thesis.cvcts.cascade_size == optimized.cvcts.cascade_size
    # the thesis's main setting where the scene gives none: 3 x 512^3 R8 (BASE gives 64)
    assert (thesis.cvcts.voxel_format, thesis.cvcts.cascade_resolution) == ("r8", 64)
    plain = copy.deepcopy(BASE)
    del plain["cvcts"]["cascade_resolution"]
    assert parse_scene_config({**plain, "render": {"preset": "thesis"}},
                              path).cvcts.cascade_resolution == 512
    assert parse_scene_config(plain, path).cvcts.cascade_resolution == 2048
    # a key the scene (or --set) gives wins over its preset
    mixed = load_scene_config(path, ["render.preset=thesis", "cvcts.skip_unlit=true"])
    assert mixed.cvcts.skip_unlit and not mixed.cvcts.reuse
    doc = copy.deepcopy(BASE)
    doc.setdefault("cvcts", {})["reuse"] = True
    doc.setdefault("render", {})["preset"] = "thesis"
    assert parse_scene_config(doc, path).cvcts.reuse
    # a path is not scene content: the scene's hash (and so its Embree reference) is shared
    assert scene_sha256(load_scene(path)) == scene_sha256(load_scene(path, ["render.preset=thesis"]))
    assert scene_sha256(load_scene(path)) != scene_sha256(load_scene(path, ["render.width=64"]))
    # what the report pairs thesis and optimized records on
    assert {"cvcts.skip_unlit", "cvcts.voxelization", "render.preset"} <= preset_keys("cvcts")
    assert {"cvcts.cascade_resolution", "cvcts.voxel_format"} <= preset_keys("cvcts")
    assert "cvcts.cascade_size" not in preset_keys("cvcts")
    assert preset_keys("csm") == {"csm.cull_objects", "csm.reuse", "csm.depth_pass",
                                  "render.gbuffer", "render.preset"}


def test_the_gbuffer_kind_is_a_render_key_its_preset_defaults(tmp_path):

    path = write_scene(tmp_path, copy.deepcopy(BASE))
    assert load_scene_config(path).render.gbuffer == RenderConfig.gbuffer
    assert load_scene_config(path, ["render.preset=thesis"]).render.gbuffer == "raster"
    both = load_scene_config(path, ["render.preset=thesis", "render.gbuffer=compute"])
    assert both.render.gbuffer == "compute"   # the scene's key wins
    # it is on both methods' paths, as each preset resolves it
    for method in ("cvcts", "csm"):
        assert path_settings(method, "thesis")["render.gbuffer"] == "raster"
        assert path_settings(method, "optimized")["render.gbuffer"] == RenderConfig.gbuffer
    with pytest.raises(ConfigError, match="render.gbuffer.*must be one of"):
        load_scene_config(path, ["render.gbuffer=mesh_shader"])


def test_a_csm_distance_just_past_the_near_plane_is_accepted(tmp_path):
    """The twin of "csm-max-distance-under-near": 0.2 against a near plane of 0.1 loads."""
    path = write_scene(tmp_path)
    assert load_scene_config(path, ["csm.max_distance=0.2"]).csm.max_distance == 0.2


def test_a_utf8_byte_order_mark_is_read(tmp_path):
    """Editors on Windows write one: the file loads as without it (it gave "Invalid
    statement"); a mark anywhere else is still not TOML."""
    plain = write_scene(tmp_path)
    marked = tmp_path / "marked.toml"
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    assert load_scene_config(marked).cvcts == load_scene_config(plain).cvcts
    inside = tmp_path / "inside.toml"
    inside.write_bytes(plain.read_bytes() + b"\xef\xbb\xbf")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_scene_config(inside)


def test_a_scene_over_the_triangle_budget_is_refused_before_subdividing(tmp_path, capsys,
                                                                        monkeypatch):
    """Four dragons subdivided four times (19.8M triangles) aborted llvmpipe: refused from the
    estimate (19,332 x 4^4 x 4), before any subdivision runs; the twin, once subdivided, loads
    (77,328 x 4 copies)."""
    import trimesh

    doc = with_changes(("objects", [{"mesh": str(DRAGON), "subdivide": 4, "copies": 4}]))
    path = write_scene(tmp_path, doc)
    monkeypatch.setattr(trimesh.remesh, "subdivide_loop", lambda *a, **k: pytest.fail("ran"))
    status, _, err = run_check([path], capsys)
    assert_one_error(status, err, path, "objects[0].subdivide",
                     "the scene would have 19,795,968 triangles or more (this object: 19,332 x "
                     "4^4 x 4 copies = 19,795,968), over the budget of 8,000,000")
    monkeypatch.undo()
    doc["objects"][0]["subdivide"] = 1
    assert load_scene(write_scene(tmp_path, doc)).triangle_count == 4 * 77_328


def test_the_smallest_step_the_sample_budget_allows_loads(tmp_path):
    """The twin of "step-factor-tiny": 3 cascades of 64^3 (BASE) at the budget exactly load."""
    path = write_scene(tmp_path)
    step = 3 * 64 / CONE_SAMPLES_MAX
    assert load_scene_config(path, [f"cvcts.step_factor={step!r}"]).cvcts.step_factor == step


def test_the_largest_render_allowed_loads(tmp_path):
    """The twin of "render-too-many-pixels": 4096 x 4096, and 16384 x 1024, load."""
    path = write_scene(tmp_path)
    for w, h in ((4096, 4096), (16384, 1024)):
        cfg = load_scene_config(path, [f"render.width={w}", f"render.height={h}"])
        assert (cfg.render.width, cfg.render.height) == (w, h)


def test_a_file_that_is_not_a_ply_is_refused_from_its_first_bytes(tmp_path, capsys, monkeypatch):
    """The magic is read before the file: a large non-PLY named .ply is never read whole."""
    name = make_mesh(tmp_path, "garbage")
    path = write_scene(tmp_path, with_changes(("objects", [{"mesh": name}])))
    _never_read(monkeypatch, name)
    status, _, err = run_check([path], capsys)
    assert_one_error(status, err, (tmp_path / name).resolve(), "objects[0].mesh",
                     "not a PLY file (no 'ply' magic)")


def test_the_settings_that_follow_the_tracer(tmp_path):
    """An empty [cvcts] gives the DDA on conservative voxels cut to their bricks' surface bounds,
    its ray lifted by 0.5 voxel and 0.5 more times 1 - N.L (issue 26); the cone gets what it was
    measured best with (raster voxels, 1 voxel, no slope), and a DDA whose voxels cannot hold
    the bounds no bounds. A value the file or a preset names always wins."""
    path = write_scene(tmp_path)

    def cv(*sets):
        c = load_scene_config(path, list(sets)).cvcts
        return (c.tracer, c.voxelization, c.surface, c.surface_start, c.start_bias_voxels,
                c.start_slope_voxels)

    assert cv() == ("dda", "compute", "planes", False, 0.5, 0.5)
    assert cv("cvcts.tracer=\"cone\"") == ("cone", "raster", "none", False, 1.0, 0.0)
    assert cv("cvcts.voxelization=\"raster\"") == ("dda", "raster", "none", False, 0.5, 0.5)
    assert cv("cvcts.voxelization=\"conservative\"") == ("dda", "conservative", "planes", False,
                                                           0.5, 0.5)
    assert cv("cvcts.surface_start=true", "cvcts.start_slope_voxels=0") == (
        "dda", "compute", "planes", True, 0.5, 0.0)
    assert cv("cvcts.surface=\"none\"") == ("dda", "compute", "none", False, 0.5, 0.5)
    assert cv("cvcts.tracer=\"cone\"", "cvcts.voxelization=\"compute\"",
              "cvcts.start_slope_voxels=0.25") == ("cone", "compute", "none", False, 1.0, 0.25)
    assert cv("render.preset=\"thesis\"") == ("cone", "msaa", "none", False, 2.0, 0.0)
    assert cv("cvcts.voxel_format=\"r1\"", "cvcts.cascade_resolution=512") == (
        "dda", "compute", "none", False, 0.5, 0.5)
    # an explicit surface the tracer cannot read is refused, not repaired
    with pytest.raises(ConfigError, match="'planes' is read by tracer 'dda' only"):
        load_scene_config(path, ["cvcts.tracer=\"cone\"", "cvcts.surface=\"planes\""])
