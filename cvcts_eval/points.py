"""One measured point of a sweep: (scene, method, overrides) -> one run record row.

A point flows one way. :func:`prepare_point` builds the point's scene once, validates it and
computes its record id once, without GL (so a sweep can skip points already measured); the scene
stays in this process for :func:`run_point` (up to :data:`CARRY_MAX_TRIANGLES` of them
together). :func:`run_point` runs one frame of the method
(:func:`cvcts_eval.compare.compare_scene`: the shared G-buffer and the method by the scene's
``[timing]`` protocol, the Embree reference from the same G-buffer points, the scores) and
returns its :meth:`RunRecord.row`. Points of one scene that differ only in method settings
draw and time their own frames but share one reference (``share_gbuffer``:
:func:`cvcts_eval.compare.shared_reference`). Both are plain top-level functions of picklable
arguments, so a Dask worker can run them (one GL context per worker process, made on first use;
the worker builds the scene from the spec and checks that its record id is the spec's).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from .compare import compare_scene, diff_writers, reference_inputs
from .errors import one_line
from .images import save_diff_legend, shadow_image, write_png
from .methods import REGISTRY, method_label, method_module
from .records import RunRecord, flat_settings, point_key, provenance, scene_sha256
from .runs.record import run_record
from .scene import load_scene

__all__ = ["PointSpec", "prepare_point", "run_point", "failed_row", "CARRY_MAX_TRIANGLES",
           "forget_carried"]


@dataclass(frozen=True)
class PointSpec:
    scene_path: str
    method: str
    overrides: tuple[str, ...]
    record_id: str
    scene_name: str


#: The most triangles of the scenes :func:`prepare_point` keeps for :func:`run_point`, all
#: together (about 50-60 bytes each: vertices, normals, faces). A sweep prepares every point
#: before it runs the first, so a point past the budget (or run in another process) builds its
#: scene again.
CARRY_MAX_TRIANGLES = 2_000_000


class _Carried:
    """The scenes prepared in this process, by ``(spec, soft_rays)``, until run (or forgotten)."""

    def __init__(self):
        self.scenes: dict = {}
        self.triangles = 0

    def keep(self, key, scene, scene_hash: str) -> None:
        self.take(key)
        if self.triangles + scene.triangle_count <= CARRY_MAX_TRIANGLES:
            self.scenes[key] = (scene, scene_hash)
            self.triangles += scene.triangle_count

    def take(self, key):
        """``(scene, scene hash)``, no longer kept; None when it was not."""
        entry = self.scenes.pop(key, None)
        if entry is not None:
            self.triangles -= entry[0].triangle_count
        return entry


_CARRIED = _Carried()


def forget_carried(keep: Iterable[PointSpec] = ()) -> None:
    """Drop the scenes :func:`prepare_point` kept for :func:`run_point`, all but those of the
    specs in ``keep`` (the points this process will still run)."""
    keep = set(keep)
    for key in [k for k in _CARRIED.scenes if k[0] not in keep]:
        _CARRIED.take(key)


def _identity(scene, method: str, soft_rays: int, scene_hash: str) -> str:
    return point_key(scene_hash, method, flat_settings(scene.config, method),
                     extra=reference_inputs(scene, soft_rays))


def prepare_point(scene_path, method: str, overrides: Sequence[str] = (), *,
                  soft_rays: int = 16) -> PointSpec:
    """Load and validate the point's scene (CvctsError on bad input); its record id (scene
    content, method, every resolved setting, and what the scores depend on: ``soft_rays``).
    No GL. The scene is kept for :func:`run_point` in this process."""
    method_module(method)   # an unknown method is a ConfigError here, before anything runs
    scene = load_scene(scene_path, list(overrides))
    scene_hash = scene_sha256(scene)
    spec = PointSpec(str(scene_path), method, tuple(overrides),
                     _identity(scene, method, soft_rays, scene_hash), scene.config.name)
    _CARRIED.keep((spec, int(soft_rays)), scene, scene_hash)
    return spec


def _scene_of(spec: PointSpec, soft_rays: int):
    """The point's scene and its hash: the one :func:`prepare_point` built in this process, or
    (another process, a scene past the budget) built again here, whose record id must then be
    the spec's (RuntimeError: the scene file or its meshes changed since)."""
    carried = _CARRIED.take((spec, int(soft_rays)))
    if carried is not None:
        return carried
    scene = load_scene(spec.scene_path, list(spec.overrides))
    scene_hash = scene_sha256(scene)
    record_id = _identity(scene, spec.method, soft_rays, scene_hash)
    if record_id != spec.record_id:
        raise RuntimeError(f"record id changed between prepare ({spec.record_id}) and run "
                           f"({record_id})")
    return scene, scene_hash


def _write_images(folder: Path, comparison, name: str) -> None:
    run = comparison.runs[name]
    ref = comparison.reference
    folder.mkdir(parents=True, exist_ok=True)
    writers = {f"image_{name}.png": lambda p: write_png(p, run.buffers["image"]),
               f"shadow_{name}.png": lambda p: write_png(p, shadow_image(run.buffers["shadow"])),
               "image_reference.png": lambda p: write_png(p, ref.image),
               "shadow_reference.png": lambda p: write_png(p, shadow_image(ref.shadow_buffer())),
               "diff_legend.png": save_diff_legend,
               **run.writers}
    diff_files, _ = diff_writers(comparison)
    for key in (f"diff_{name}.png", f"diff_voxel_truth_{name}.png", f"softdiff_{name}.png",
                "shadow_soft_reference.png"):
        if key in diff_files:   # the method's error, its voxels' (voxel truth vs the mesh) and
            writers[key] = diff_files[key]   # its soft error (against the soft reference)
    for file_name, write in writers.items():
        write(folder / file_name)


def run_point(spec: PointSpec, *, soft_rays: int = 16, images_dir=None,
              extras: Mapping | None = None, command: str = "sweep",
              voxel_truth: bool = True, share_gbuffer: bool = True) -> dict:
    """Render, score and record one point; returns its row (status ``ok``, or
    ``not_applicable`` when the method cannot render the scene). Raises CvctsError for a setting
    the driver refuses (the caller records it as a failed row). ``share_gbuffer``: score against
    the last point's reference when this point's scene and G-buffer pixels are the same
    (:func:`cvcts_eval.compare.shared_reference`; every metric and the record id are the same either way; the ``reference.*_traced`` and
    ``*_seconds`` columns say whether this point traced it)."""
    scene, scene_hash = _scene_of(spec, soft_rays)
    extras = dict(extras or {})
    comparison = compare_scene(scene, soft_rays=soft_rays, methods=[spec.method],
                               command=command, voxel_truth=voxel_truth,
                               share_gbuffer=share_gbuffer, scene_hash=scene_hash,
                               record_ids={spec.method: spec.record_id})
    record = comparison.records[0]
    if images_dir is not None and spec.method in comparison.runs:
        _write_images(Path(images_dir), comparison, spec.method)
        extras["images_dir"] = str(images_dir)
    row = record.row()
    row.update(extras)
    return row


def failed_row(scene_path, method: str, overrides: Sequence[str], error: str, *,
               record_id: str | None = None, extras: Mapping | None = None,
               command: str = "sweep") -> dict:
    """The row of a point that failed (bad setting, refused by the driver, crashed): status
    ``failed`` with the one-line error; the scene columns are filled in when it loads."""
    error = one_line(error, limit=None)
    try:
        scene = load_scene(scene_path, list(overrides))
    except Exception:   # the failure may be the scene itself: record what is known
        scene = None
    if scene is not None:
        record = run_record(scene, None, None, method=method, command=command,
                            status="failed", error=error, extras=dict(extras or {}),
                            record_id=record_id)
        return record.row()
    record = RunRecord(
        record_id=record_id or "", status="failed", command=command,
        provenance=provenance(None), scene=Path(str(scene_path)).stem,
        scene_file=str(scene_path), scene_sha256="", width_px=0, height_px=0, triangles=0,
        vertices=0, objects=0, method=method,
        method_label=method_label(method) if method in REGISTRY else method,
        settings={"point.overrides": list(overrides)}, extras=dict(extras or {}), error=error)
    return record.row()
