"""Scene geometry: meshes and primitives, loaded and placed in float64, validated.

Every vertex stays float64 here. Conversion to float32 happens only in the GL and Embree layers,
after subtracting an origin near the geometry (see :func:`Scene.render_origin`).

trimesh is the loader, but it is not trusted to report damage: it silently drops faces whose
vertices are NaN when processing, loads some truncated PLY files as zero faces and raises
``ValueError`` for a missing file. So PLY headers are read here first (declared counts and, for
binary files, the minimum byte size they imply) and every loaded array is checked.
"""

from __future__ import annotations

import functools
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import ObjectConfig, SceneConfig, load_scene_config
from .errors import ConfigError, MeshError

__all__ = ["SceneObject", "Scene", "load_scene", "build_scene", "rotation_matrix_deg",
           "read_ply_header", "load_mesh_file"]

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb", ".gltf")
#: The largest mesh file read (checked before reading: a mesh is read whole into memory).
MESH_MAX_BYTES = 1 << 30


@dataclass(frozen=True)
class SceneObject:
    """One placed object.

    Attributes
    ----------
    label : str
    vertices : (n, 3) float64, world space
    faces : (m, 3) int32, counter-clockwise seen from outside
    normals : (n, 3) float64, unit vertex normals (flat objects carry unshared vertices)
    color : (3,) float
    """

    label: str
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    color: tuple[float, float, float]


@dataclass(frozen=True)
class Scene:
    """A validated scene: its configuration and its placed geometry."""

    config: SceneConfig
    objects: tuple[SceneObject, ...]

    @functools.cached_property
    def vertices(self) -> np.ndarray:
        """(n, 3) float64 world-space vertices of all objects."""
        return _frozen(np.concatenate([o.vertices for o in self.objects]))

    @functools.cached_property
    def faces(self) -> np.ndarray:
        """(m, 3) int32 faces of all objects, indexing :attr:`vertices`."""
        offsets = np.cumsum([0] + [len(o.vertices) for o in self.objects[:-1]])
        return _frozen(np.concatenate([o.faces + off for o, off in zip(self.objects, offsets)])
                       .astype(np.int32))

    @property
    def triangle_count(self) -> int:
        return int(sum(len(o.faces) for o in self.objects))

    @property
    def vertex_count(self) -> int:
        return int(sum(len(o.vertices) for o in self.objects))

    @functools.cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64: the min and max corner of all geometry."""
        v = self.vertices
        return _frozen(np.stack([v.min(axis=0), v.max(axis=0)]))

    @functools.cached_property
    def render_origin(self) -> np.ndarray:
        """(3,) float64 origin subtracted (in float64) before anything becomes float32.

        The centre of the geometry's bounding box, rounded to a multiple of a power of two near
        1/1024 of the scene's extent, so that translating the whole scene by a round amount
        translates the origin by exactly the same amount.
        """
        lo, hi = self.bounds
        extent = float(np.max(hi - lo)) or 1.0
        quantum = 2.0 ** math.floor(math.log2(extent / 1024.0))
        return _frozen(np.round((lo + hi) * 0.5 / quantum) * quantum)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


# --------------------------------------------------------------------------------------------
# mesh files

_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2,
              "int16": 2, "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4,
              "float": 4, "float32": 4, "double": 8, "float64": 8}


def read_ply_header(path: Path, data: bytes) -> dict:
    """Parse a PLY header: format, elements with counts and properties, header byte length.

    Raises :class:`MeshError` for anything that is not a well-formed PLY header.
    """
    if not data.startswith(b"ply"):
        raise MeshError(path, "-", "not a PLY file (no 'ply' magic)")
    end = data.find(b"end_header")
    if end < 0:
        raise MeshError(path, "-", "truncated PLY header (no end_header)")
    header_end = data.find(b"\n", end) + 1 or len(data)
    lines = data[:end].decode("ascii", errors="replace").splitlines()
    fmt, elements = None, []
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and re.fullmatch(r"\d+", words[2]):
            elements.append({"name": words[1], "count": int(words[2]), "properties": []})
        elif words[0] == "property" and elements:
            elements[-1]["properties"].append(words[1:])
        else:
            raise MeshError(path, "-", f"malformed PLY header line {line!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshError(path, "-", f"unknown PLY format {fmt!r}")
    return {"format": fmt, "elements": elements, "header_bytes": header_end}


def _check_ply_size(path: Path, data: bytes, header: dict) -> tuple[int, int]:
    """Check that the body can hold what the header declares; return (vertices, faces) declared."""
    counts = {e["name"]: e["count"] for e in header["elements"]}
    nv, nf = counts.get("vertex", 0), counts.get("face", 0)
    body = len(data) - header["header_bytes"]
    if header["format"] == "ascii":
        rows = sum(1 for line in data[header["header_bytes"]:].splitlines() if line.strip())
        need = sum(e["count"] for e in header["elements"])
        if rows < need:
            raise MeshError(path, "-", f"truncated PLY: header declares {need} data rows, the file "
                                       f"has {rows}")
        return nv, nf
    need = 0
    for e in header["elements"]:
        row = 0
        for prop in e["properties"]:
            if prop[0] == "list":  # a list row holds at least its count and, for faces, 3 items
                if len(prop) < 4 or prop[1] not in _PLY_SIZES or prop[2] not in _PLY_SIZES:
                    raise MeshError(path, "-", f"malformed PLY list property {' '.join(prop)!r}")
                row += _PLY_SIZES[prop[1]] + (3 if e["name"] == "face" else 0) * _PLY_SIZES[prop[2]]
            elif prop[0] in _PLY_SIZES:
                row += _PLY_SIZES[prop[0]]
            else:
                raise MeshError(path, "-", f"unknown PLY property type {prop[0]!r}")
        need += row * e["count"]
    if body < need:
        raise MeshError(path, "-", f"truncated PLY: header declares {nv} vertices and {nf} faces "
                                   f"({need} bytes at least), the body has {body} bytes")
    return nv, nf


def _check_stl(path: Path, key: str, data: bytes) -> None:
    """A binary STL is 84 + 50 n bytes for the n triangles its header declares; an ASCII one
    starts with ``solid`` and is ASCII. Anything else is damaged (trimesh would guess at its
    encoding and fail on a missing module)."""
    n = int.from_bytes(data[80:84], "little") if len(data) >= 84 else None
    if n is not None and len(data) == 84 + 50 * n:
        return
    if data[:5].lower() == b"solid" and data.isascii():
        return
    declared = (f"its header declares {n:,} triangles ({84 + 50 * n:,} bytes)" if n is not None
                else "it is shorter than the 84-byte binary header")
    raise MeshError(path, key, f"damaged STL: neither ASCII nor whole binary; {declared}, the file "
                               f"has {len(data):,} bytes")


def _check_obj_indices(path: Path, key: str, data: bytes) -> None:
    """OBJ vertex indices start at 1 (negative: from the end); 0 is no vertex (trimesh would take
    it for the last one)."""
    for number, line in enumerate(data.splitlines(), 1):
        parts = line.split()
        if not parts or parts[0] != b"f":
            continue
        for token in parts[1:]:
            if token.split(b"/")[0].lstrip(b"+-") in (b"0", b""):
                text = token.decode(errors="replace")
                raise MeshError(path, key, f"line {number}: face index {text!r} (OBJ indices "
                                           f"start at 1)")


def _trimesh():
    """trimesh, loaded on first use on purpose: its import takes over a second, and commands
    that read no mesh (report, scaling, --help) must not pay it."""
    import trimesh

    return trimesh


def load_mesh_file(path: Path, key: str = "mesh") -> tuple[np.ndarray, np.ndarray]:
    """Load a triangle mesh as ``(vertices (n, 3) float64, faces (m, 3) int64)``, validated."""
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(path, key, f"unsupported mesh format {path.suffix!r} "
                                   f"(supported: {', '.join(MESH_SUFFIXES)})")
    try:
        if not path.exists():
            raise FileNotFoundError
        if not path.is_file():   # a folder, a FIFO or a device would hang or fail mid-read
            raise MeshError(path, key, "is not a regular file")
        size = path.stat().st_size
        if size > MESH_MAX_BYTES:
            raise MeshError(path, key, f"is {size / 2**20:,.0f} MB, over the "
                                       f"{MESH_MAX_BYTES >> 20:,} MB a mesh may have (it is read "
                                       f"whole into memory)")
        if path.suffix.lower() == ".ply":
            with open(path, "rb") as f:   # the magic before the whole file is read
                if not f.read(3) == b"ply":
                    raise MeshError(path, key, "not a PLY file (no 'ply' magic)")
        data = path.read_bytes()
    except FileNotFoundError:
        raise MeshError(path, key, "mesh file not found") from None
    except OSError as exc:
        raise MeshError(path, key, f"cannot read mesh file: {exc.strerror or exc}") from None
    if path.suffix.lower() == ".stl":
        _check_stl(path, key, data)
    if path.suffix.lower() == ".obj":
        _check_obj_indices(path, key, data)
    declared = None
    if path.suffix.lower() == ".ply":
        try:
            declared = _check_ply_size(path, data, read_ply_header(path, data))
        except MeshError as exc:  # name the scene key, not "-"
            raise MeshError(path, key, exc.reason) from None
    try:
        mesh = _trimesh().load(io.BytesIO(data), file_type=path.suffix.lower()[1:], force="mesh",
                            process=False)
    except Exception as exc:  # trimesh raises many types for damaged files
        raise MeshError(path, key, f"cannot parse mesh: {type(exc).__name__}: {exc}") from None
    vertices = np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(mesh, "faces", np.empty((0, 3))), dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise MeshError(path, key, "mesh has no triangles")
    if declared is not None and len(faces) < declared[1]:
        raise MeshError(path, key, f"header declares {declared[1]} faces but only {len(faces)} "
                                   "loaded (truncated or dropped faces)")
    if declared is not None and len(vertices) != declared[0]:
        raise MeshError(path, key, f"header declares {declared[0]} vertices but {len(vertices)} "
                                   "loaded")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise MeshError(path, key, f"{int(bad.sum())} vertices are not finite (first: vertex "
                                   f"{int(np.argmax(bad))})")
    out = (faces < 0) | (faces >= len(vertices))
    if out.any():
        row = int(np.argmax(out.any(axis=1)))
        raise MeshError(path, key, f"face {row} indexes vertex {int(faces[out][0])}, outside "
                                   f"0..{len(vertices) - 1}")
    return vertices, faces


# --------------------------------------------------------------------------------------------
# placing objects


def rotation_matrix_deg(angles_deg) -> np.ndarray:
    """R = Rz @ Ry @ Rx for rotations about world X, then Y, then Z (degrees)."""
    ax, ay, az = np.radians(np.asarray(angles_deg, dtype=np.float64))
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _primitive(obj: ObjectConfig) -> tuple[np.ndarray, np.ndarray, bool]:
    """(vertices, faces, smooth) of a primitive in its own frame."""
    trimesh = _trimesh()
    if obj.primitive == "plane":
        hx, hz = obj.size[0] / 2.0, obj.size[1] / 2.0
        v = np.array([[-hx, 0, -hz], [hx, 0, -hz], [hx, 0, hz], [-hx, 0, hz]], dtype=np.float64)
        return v, np.array([[0, 2, 1], [0, 3, 2]], dtype=np.int64), False
    if obj.primitive == "box":
        box = trimesh.creation.box(extents=obj.extents)
        return np.asarray(box.vertices, np.float64), np.asarray(box.faces, np.int64), False
    sphere = trimesh.creation.icosphere(subdivisions=obj.sphere_subdivisions, radius=obj.radius)
    return np.asarray(sphere.vertices, np.float64), np.asarray(sphere.faces, np.int64), True


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals; vertices on degenerate fans get their face's normal."""
    tri = vertices[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
    normals = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], face_n)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    fallback = np.array([0.0, 1.0, 0.0])
    return np.where(length > 0, normals / np.where(length > 0, length, 1.0), fallback)


def _unshare(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Give every face its own three vertices (for flat shading through vertex normals)."""
    return vertices[faces].reshape(-1, 3), np.arange(faces.size, dtype=np.int64).reshape(-1, 3)


def _mesh(path: Path, key: str, subdivide: int) -> tuple[np.ndarray, np.ndarray]:
    """The mesh file, Loop-subdivided ``subdivide`` times; read-only arrays, cached while the
    file's size and modification time stay the same (a sweep loads one mesh for every point)."""
    try:
        stat = Path(path).stat()
        stamp = (stat.st_mtime_ns, stat.st_size)
    except OSError:
        stamp = None   # load_mesh_file says what is wrong (failures are never cached)
    return _load_subdivided(Path(path), key, subdivide, stamp)


@functools.lru_cache(maxsize=8)
def _load_subdivided(path: Path, key: str, subdivide: int, stamp) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces = load_mesh_file(path, key)
    if subdivide:
        vertices, faces = _trimesh().remesh.subdivide_loop(vertices, faces, iterations=subdivide)
    return _frozen(np.asarray(vertices, np.float64)), _frozen(np.asarray(faces))


def place_object(obj: ObjectConfig, source: Path, index: int) -> SceneObject:
    key = f"objects[{index}].mesh"
    if obj.mesh is not None:
        vertices, faces = _mesh(obj.mesh, key, obj.subdivide)
        smooth = True
    else:
        vertices, faces, smooth = _primitive(obj)
    vertices = np.asarray(vertices, dtype=np.float64)
    if obj.fit_size is not None:
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        longest = float(np.max(hi - lo))
        if longest == 0.0:
            raise MeshError(obj.mesh or source, f"objects[{index}].fit_size",
                            "the mesh has zero extent: nothing to fit")
        vertices = (vertices - (lo + hi) / 2.0) * (obj.fit_size / longest)
    else:
        vertices = vertices * np.asarray(obj.scale)
    vertices = vertices @ rotation_matrix_deg(obj.rotate_deg).T
    if obj.place_on_ground:
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        vertices = vertices - np.array([(lo[0] + hi[0]) / 2.0, lo[1], (lo[2] + hi[2]) / 2.0])
    vertices = vertices + np.asarray(obj.translate)
    if not smooth:
        vertices, faces = _unshare(vertices, faces)
    normals = _vertex_normals(vertices, faces)
    if obj.copies > 1:
        # The thesis's vertex experiment (Figure 4.7): N copies on a square-ish grid of the x/z
        # plane, ceil(sqrt(N)) columns, the first where the object was placed, the others toward
        # +x (columns) and -z (rows). Copies are translations: normals are tiled, not recomputed.
        spacing = obj.copy_spacing
        if spacing is None:
            extent = vertices.max(axis=0) - vertices.min(axis=0)
            spacing = 1.25 * float(max(extent[0], extent[2]))
            if not spacing > 0.0:
                raise MeshError(obj.mesh or source, f"objects[{index}].copies",
                                "the object has no horizontal extent: give copy_spacing")
        columns = math.isqrt(obj.copies - 1) + 1   # ceil(sqrt(copies)), exactly
        k = np.arange(obj.copies)
        offsets = np.stack([(k % columns) * spacing, np.zeros(obj.copies),
                            -(k // columns) * spacing], axis=1)
        count = len(vertices)
        vertices = (vertices[None, :, :] + offsets[:, None, :]).reshape(-1, 3)
        faces = (faces[None, :, :] + (k * count)[:, None, None]).reshape(-1, 3)
        normals = np.tile(normals, (obj.copies, 1))
    return SceneObject(obj.label, _frozen(vertices), _frozen(faces.astype(np.int32)),
                       _frozen(normals), obj.color)


#: float32 steps a finest voxel must hold at the geometry's distance from the render origin ...
PRECISION_STEPS_PER_VOXEL = 8
#: ... and a pixel at the target's distance (both float32: positions, the view matrix).
PRECISION_STEPS_PER_PIXEL = 4
#: The least ``near / distance`` of the farthest geometry the depth buffer can still tell from
#: the far plane (depth = 1 - near / z in [0, 1], within float32's 2^-24 steps near 1).
DEPTH_RESOLUTION_MIN = 2.0 ** -20


def _float32_step(magnitude: float) -> float:
    """The spacing of float32 values at ``magnitude`` (its unit in the last place)."""
    return float(np.spacing(np.float32(magnitude)))


def _source_of(config: SceneConfig, prefix: str):
    """``"--set"`` when an override names a key under ``prefix`` (``camera``, ``objects.2.``),
    else the scene file: where an error about those keys comes from."""
    return "--set" if any(o.startswith(prefix) for o in config.overrides) else config.source


def check_precision(scene: Scene) -> None:
    """Refuse, before anything is drawn, a scene whose numbers float32 cannot hold (positions
    reach the GPU as float32 after the render origin is subtracted in float64):

    * geometry so far from the render origin (the centre of its bounds) that float32 steps
      exceed 1/PRECISION_STEPS_PER_VOXEL of the finest voxel;
    * a field of view so narrow, for the scene's extent, that a pixel at the target's distance
      spans fewer than PRECISION_STEPS_PER_PIXEL float32 steps;
    * a near plane so close that the depth buffer cannot tell the farthest geometry from the far
      plane (``near / distance`` under DEPTH_RESOLUTION_MIN).

    Each refusal is a :class:`ConfigError` naming the key to change (``--set`` when an override
    gave it)."""
    cfg = scene.config
    if not scene.objects or not len(scene.vertices):
        return

    origin = np.asarray(scene.render_origin, np.float64)
    reach = float(np.max(np.abs(scene.vertices - origin)))
    step = _float32_step(reach)
    cv = cfg.cvcts
    voxel = cv.cascade_size / cv.cascade_resolution
    if step > voxel / PRECISION_STEPS_PER_VOXEL:
        limit = voxel / PRECISION_STEPS_PER_VOXEL * 2.0**23
        raise ConfigError(_source_of(cfg, "objects"), "objects",
                          f"the geometry reaches {reach:.4g} units from the render origin (the "
                          f"centre of its bounds), where float32 steps by {step:.3g}, over 1/"
                          f"{PRECISION_STEPS_PER_VOXEL} of the finest voxel ({voxel:.4g}): keep it "
                          f"within about {limit:.4g} units of its centre, or coarsen "
                          f"cvcts.cascade_size / cascade_resolution")
    cam = cfg.camera
    eye = np.asarray(cam.position, np.float64)
    target_distance = float(np.linalg.norm(np.asarray(cam.target, np.float64) - eye))
    pixel = target_distance * 2.0 * math.tan(math.radians(cam.fov_y_deg) / 2.0) / cfg.render.height
    step = _float32_step(max(reach, float(np.max(np.abs(eye - origin)))))
    if pixel < PRECISION_STEPS_PER_PIXEL * step:
        raise ConfigError(_source_of(cfg, "camera"), "camera.fov_y_deg",
                          f"a pixel at the target's distance spans {pixel:.3g} units, under "
                          f"{PRECISION_STEPS_PER_PIXEL} float32 steps ({step:.3g}) at the scene's "
                          f"distance from the render origin: pixels could not be told apart; "
                          f"widen the field of view or bring the camera nearer")
    lo, hi = scene.bounds
    corners = np.array([[a[0], b[1], c[2]] for a in (lo, hi) for b in (lo, hi) for c in (lo, hi)])
    farthest = min(cam.far, float(np.max(np.linalg.norm(corners - eye, axis=1))))
    if farthest > cam.near and cam.near / farthest < DEPTH_RESOLUTION_MIN:
        raise ConfigError(_source_of(cfg, "camera"), "camera.near",
                          f"{cam.near:.3g} is {cam.near / farthest:.3g} of the farthest geometry's "
                          f"distance ({farthest:.4g}): the depth buffer cannot tell it from the "
                          f"far plane (at least {DEPTH_RESOLUTION_MIN:.3g} needed); raise "
                          f"camera.near")


#: The most triangles a scene may have after subdivision and copies (estimated before any
#: subdividing: four objects of the 19k dragon subdivided 4 times, 19.8M, aborted llvmpipe).
SCENE_MAX_TRIANGLES = 8_000_000


def check_triangle_budget(config: SceneConfig) -> None:
    """Refuse, before subdividing anything, a scene over :data:`SCENE_MAX_TRIANGLES`: each
    mesh's own faces x 4^subdivide (Loop subdivision) x copies (primitives are a few thousand
    at most and not counted)."""
    total = 0
    for i, obj in enumerate(config.objects):
        if obj.mesh is None:
            continue
        _, faces = _mesh(obj.mesh, f"objects[{i}].mesh", 0)
        here = len(faces) * 4 ** obj.subdivide * obj.copies
        total += here
        if total > SCENE_MAX_TRIANGLES:
            key = f"objects[{i}].subdivide" if obj.subdivide else f"objects[{i}].copies"
            raise ConfigError(_source_of(config, f"objects.{i}."), key, f"the scene would have {total:,} triangles or more "
                                          f"(this object: {len(faces):,} x 4^{obj.subdivide} x "
                                          f"{obj.copies} copies = {here:,}), over the budget of "
                                          f"{SCENE_MAX_TRIANGLES:,}")


def build_scene(config: SceneConfig) -> Scene:
    """Load and place every object of a validated configuration; refuse numbers float32 cannot
    hold (:func:`check_precision`) and scenes over the triangle budget
    (:func:`check_triangle_budget`, before subdividing)."""
    check_triangle_budget(config)
    objects = tuple(place_object(o, config.source, i) for i, o in enumerate(config.objects))
    scene = Scene(config, objects)
    check_precision(scene)
    return scene


def load_scene(path: str | Path, overrides=()) -> Scene:
    """Read, validate and build a scene file (``overrides``: ``section.key=value`` strings)."""
    return build_scene(load_scene_config(path, overrides))
