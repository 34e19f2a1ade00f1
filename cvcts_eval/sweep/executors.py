"""Where the pending points run: in this process (:func:`run_local`) or as tasks on a Dask cluster
(:func:`run_dask`). Either way each finished point comes back to the driver, which alone writes
it: one whole line of ``records.jsonl`` (:func:`record_point`), a failure included.

``engine`` is the module that runs and fails points (:func:`cvcts_eval.sweep.plan.points_module`);
a Dask task is its ``run_point``, pickled by reference, so the workers import the same module.
"""

from __future__ import annotations

import sys
import time
from asyncio import CancelledError
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

from tqdm import tqdm

from ..errors import CvctsError, exception_text
from ..records import append_record
from .folder import IMAGES_DIR, RECORDS_FILE
from .grid import Grid
from .plan import PlannedPoint, record_extras
from .run_log import SweepSummary

__all__ = ["run_local", "run_dask", "record_point", "failure_text"]


def failure_text(exc: BaseException) -> str:
    """The ``error`` of a point that raised: a :class:`CvctsError` as it prints (it names its
    file and key), anything else as ``Type: message``; on one line."""
    return str(exc) if isinstance(exc, CvctsError) else exception_text(exc)


def _images_dir(out: Path, point: PlannedPoint) -> str | None:
    return str((out / IMAGES_DIR / point.record_id).resolve()) if point.images else None


def record_point(point: PlannedPoint, row: Mapping[str, Any] | None, exc: BaseException | None,
                 grid: Grid, records_path: Path, summary: SweepSummary,
                 engine: ModuleType) -> None:
    """Write one finished point (its row, or a failed row for ``exc``) and count it."""
    if exc is not None or row is None:
        error = failure_text(exc) if exc is not None else "the point returned no record"
        row = engine.failed_row(point.scene_path, point.method, point.overrides, error,
                                record_id=point.record_id, extras=record_extras(grid, point))
        summary.failures.append((point.label, error))
    append_record(records_path, row)
    if row.get("gl_renderer"):
        summary.renderers.add(str(row["gl_renderer"]))
    if summary.first_record_seconds is None:
        summary.first_record_seconds = time.monotonic() - summary.started
    if row.get("status") == "failed":
        summary.failed += 1
        if exc is None:
            summary.failures.append((point.label, str(row.get("error", ""))))
    else:
        summary.done += 1


def _bar(total: int, grid: Grid, progress: bool):
    return tqdm(total=total, desc=grid.name, unit="point", disable=not progress,
                dynamic_ncols=True, file=sys.stderr)


def _point_options(grid: Grid, out: Path, point: PlannedPoint, *, soft_rays: int,
                   voxel_truth: bool, share_gbuffer: bool) -> dict[str, Any]:
    """The keywords of ``run_point`` for ``point``, in this process or on a Dask worker."""
    return {"soft_rays": soft_rays, "voxel_truth": voxel_truth, "share_gbuffer": share_gbuffer,
            "images_dir": _images_dir(out, point), "extras": record_extras(grid, point),
            "command": "sweep"}


def run_local(pending: list[PlannedPoint], grid: Grid, out: Path, summary: SweepSummary, *,
              engine: ModuleType, soft_rays: int, progress: bool,
              voxel_truth: bool = True, share_gbuffer: bool = True) -> None:
    """The points one after another in this process (and its one GL context)."""
    with _bar(len(pending), grid, progress) as bar:
        for point in pending:
            bar.set_postfix_str(point.label[:60], refresh=False)
            row, error = None, None
            try:
                row = engine.run_point(point.spec, **_point_options(
                    grid, out, point, soft_rays=soft_rays, voxel_truth=voxel_truth,
                    share_gbuffer=share_gbuffer))
            except Exception as exc:   # any failure of one point is that point's record
                error = exc
            record_point(point, row, error, grid, out / RECORDS_FILE, summary, engine)
            bar.update(1)


def run_dask(pending: list[PlannedPoint], grid: Grid, out: Path, summary: SweepSummary, *,
             engine: ModuleType, soft_rays: int, progress: bool, client,
             voxel_truth: bool = True, share_gbuffer: bool = True) -> None:
    """Points as Dask tasks; their rows come back here and only this process writes them."""
    # optional dependency, loaded only for --executor dask
    from distributed import as_completed

    futures = {}
    for point in pending:
        future = client.submit(engine.run_point, point.spec, **_point_options(
            grid, out, point, soft_rays=soft_rays, voxel_truth=voxel_truth,
            share_gbuffer=share_gbuffer), pure=False)
        futures[future] = point
    with _bar(len(pending), grid, progress) as bar:
        try:
            for future in as_completed(futures, loop=client.loop):
                point = futures[future]
                row, error = None, None
                try:
                    row = future.result()
                except (Exception, CancelledError) as exc:   # the task raised, or was lost
                    error = exc
                record_point(point, row, error, grid, out / RECORDS_FILE, summary, engine)
                bar.set_postfix_str(point.label[:60], refresh=False)
                bar.update(1)
        except BaseException:
            client.cancel(list(futures))
            raise
