"""One measured point of a sweep: (scene, method, overrides) -> one run record row.

:func:`prepare_point` validates the point and computes its identity without GL (so a sweep can
skip points already measured); :func:`run_point` renders the shared G-buffer and the method by the
scene's ``[timing]`` protocol, traces (or reuses, by content hash) the Embree reference from the
same G-buffer points, scores the method and returns its :meth:`RunRecord.row`. Both are plain
top-level functions of picklable arguments, so a Dask worker can run them (one GL context per
worker process, made on first use).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["PointSpec", "prepare_point", "run_point", "failed_row"]


@dataclass(frozen=True)
class PointSpec:
    scene_path: str
    method: str
    overrides: tuple[str, ...]
    record_id: str
    scene_name: str


def _load(scene_path, overrides):
    from .scene import load_scene

    return load_scene(scene_path, list(overrides))


def _identity(scene, method: str, soft_rays: int) -> str:
    from .compare import reference_inputs
    from .records import flat_settings, point_key, scene_sha256

    return point_key(scene_sha256(scene), method, flat_settings(scene.config, method),
                     extra=reference_inputs(scene, soft_rays))


def prepare_point(scene_path, method: str, overrides: Sequence[str] = (), *,
                  soft_rays: int = 16) -> PointSpec:
    """Load and validate the point's scene (CvctsError on bad input); its record id (scene
    content, method, every resolved setting, and what the scores depend on: ``soft_rays``).
    No GL."""
    from .methods import method_module

    method_module(method)   # an unknown method is a ConfigError here, before anything runs
    scene = _load(scene_path, overrides)
    return PointSpec(str(scene_path), method, tuple(overrides),
                     _identity(scene, method, soft_rays), scene.config.name)


def _write_images(folder: Path, comparison, name: str) -> None:
    from .compare import diff_writers
    from .images import save_diff_legend, shadow_image, write_png

    run = comparison.runs[name]
    ref = comparison.reference
    folder.mkdir(parents=True, exist_ok=True)
    writers = {f"image_{name}.png": lambda p: write_png(p, run.buffers["image"]),
               f"shadow_{name}.png": lambda p: write_png(p, shadow_image(run.buffers["shadow"])),
               "image_reference.png": lambda p: write_png(p, ref.image),
               "shadow_reference.png": lambda p: write_png(p, shadow_image(
                   ref.hard.astype("float32"))),
               "diff_legend.png": lambda p: save_diff_legend(p),
               **run.writers}
    diff_files, _ = diff_writers(comparison)
    for key in (f"diff_{name}.png", f"diff_voxel_truth_{name}.png"):
        if key in diff_files:   # the method's error, and its voxels' (voxel truth vs the mesh)
            writers[key] = diff_files[key]
    for file_name, write in writers.items():
        write(folder / file_name)


def run_point(spec: PointSpec, *, soft_rays: int = 16, images_dir=None,
              extras: Mapping | None = None, command: str = "sweep",
              voxel_truth: bool = True) -> dict:
    """Render, score and record one point; returns its row (status ``ok``, or
    ``not_applicable`` when the method cannot render the scene). Raises CvctsError for a setting
    the driver refuses (the caller records it as a failed row)."""
    from .compare import compare_scene

    scene = _load(spec.scene_path, spec.overrides)
    extras = dict(extras or {})
    comparison = compare_scene(scene, soft_rays=soft_rays, methods=[spec.method],
                               command=command, voxel_truth=voxel_truth)
    record = comparison.records[0]
    if images_dir is not None and spec.method in comparison.runs:
        _write_images(Path(images_dir), comparison, spec.method)
        extras["images_dir"] = str(images_dir)
    row = record.row()
    row.update({k: v for k, v in extras.items()})
    if row["record_id"] != spec.record_id:   # the identity is computed twice: must agree
        raise RuntimeError(f"record id changed between prepare ({spec.record_id}) and run "
                           f"({row['record_id']})")
    return row


def failed_row(scene_path, method: str, overrides: Sequence[str], error: str, *,
               record_id: str | None = None, extras: Mapping | None = None,
               command: str = "sweep") -> dict:
    """The row of a point that failed (bad setting, refused by the driver, crashed): status
    ``failed`` with the one-line error; the scene columns are filled in when it loads."""
    from .records import RunRecord, provenance

    error = " ".join(str(error).split())
    try:
        scene = _load(scene_path, overrides)
    except Exception:   # the failure may be the scene itself: record what is known
        scene = None
    if scene is not None:
        from .render import run_record

        record = run_record(scene, None, None, method=method, command=command,
                            status="failed", error=error, extras=dict(extras or {}),
                            record_id=record_id)
        return record.row()
    from .methods import REGISTRY, method_label

    record = RunRecord(
        record_id=record_id or "", status="failed", command=command,
        provenance=provenance(None), scene=Path(str(scene_path)).stem,
        scene_file=str(scene_path), scene_sha256="", width_px=0, height_px=0, triangles=0,
        vertices=0, objects=0, method=method,
        method_label=method_label(method) if method in REGISTRY else method,
        settings={"point.overrides": list(overrides)}, extras=dict(extras or {}), error=error)
    return record.row()
