"""Planned points: a grid's points on its scenes (:func:`expand_points`), each validated without
GL and given its record id (:func:`prepare_points`), equal points merged, and which of them draw
gallery images (:func:`choose_images`).

A point is identified by its record id (a hash of the scene's content, the method and every
resolved setting: :func:`cvcts_eval.records.point_key`), so what a folder already holds is
skipped by id, whoever asked for it (:mod:`cvcts_eval.sweep.run`).
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from tqdm import tqdm

from .. import files, points
from ..config import SCENE_MAX_BYTES, parse_override
from ..errors import ConfigError, CvctsError, MeshError, one_line
from ..records import point_key
from .grid import PROTOCOLS, QUICK_PROTOCOL, Grid, check_point_count, override_text

__all__ = ["PlannedPoint", "DONE_STATUSES", "points_module", "expand_points",
           "prepare_points", "choose_images", "record_extras", "done_ids", "refused_before",
           "pending"]

#: The statuses of a record that a rerun skips (a failed point is tried again).
DONE_STATUSES = ("ok", "not_applicable")

#: The reasons of a grid or scene *file* mistake (as opposed to a value a setting refuses).
_STRUCTURAL = ("unknown key", "expected ", "missing (required)", "no such object",
               "is not a table", "cannot set a whole", "cannot parse value", "needs exactly one")


@dataclass
class PlannedPoint:
    """One point of a sweep, before and after validation."""

    scene_path: str
    method: str
    table: str                              # the method table (NAME, NAME[1]) or presets.NAME
    own: tuple[tuple[str, Any], ...]        # the point's own (path, value) settings
    overrides: tuple[str, ...]              # protocol + [fixed] + --set + own, in that order
    preset: str = ""
    written: Mapping[str, str] = field(default_factory=dict)   # path -> key as written
    spec: Any = None                        # points.PointSpec once validated
    error: str = ""                         # the one-line refusal of a point that failed
    record_id: str = ""
    images: bool = False

    @property
    def own_text(self) -> str:
        return " ".join(override_text(p, v) for p, v in self.own)

    @property
    def label(self) -> str:
        scene = self.spec.scene_name if self.spec is not None else Path(self.scene_path).stem
        what = self.own_text or "(defaults)"
        return f"{scene} {self.method}{f' [{self.preset}]' if self.preset else ''} {what}"


def points_module() -> ModuleType:
    """The module that prepares, runs and fails one point: :mod:`cvcts_eval.points` (the
    sweep's unit tests put a fake in its place here; the driver hands it on to the executors)."""
    return points


def record_extras(grid: Grid, point: PlannedPoint) -> dict[str, Any]:
    """The columns a sweep adds to each record of ``point``."""
    return {"grid": grid.name, "point_name": point.preset, "point": point.own_text,
            "thesis_experiment": grid.thesis_experiment or ""}


def _cli_paths(overrides: Sequence[str]) -> dict[str, str]:
    """dotted path -> override text of ``--set`` overrides (malformed ones are a ConfigError)."""
    out = {}
    for text in overrides:
        path, _ = parse_override(text)
        out[".".join(str(p) for p in path)] = text
    return out


def _base_overrides(grid: Grid, quick: bool, overrides: Sequence[str]) -> tuple[str, ...]:
    """What every point of ``grid`` starts from: the protocol, [fixed], then ``--set``."""
    protocol = QUICK_PROTOCOL if quick else PROTOCOLS[grid.protocol]
    return (*protocol, *(override_text(p, v) for p, v in grid.fixed), *overrides)


def expand_points(grid: Grid, scene_paths: Sequence[str | os.PathLike], *, quick: bool = False,
                  overrides: Sequence[str] = ()) -> list[PlannedPoint]:
    """Every point of every scene, in order (scene, method, its products, its presets); not
    validated yet. ``overrides`` are extra fixed ``--set`` overrides (applied after [fixed]).

    The points are counted first (:meth:`Grid.point_count` times the scenes): more than
    :data:`~cvcts_eval.sweep.grid.MAX_POINTS` is a :class:`ConfigError` with the count, and
    nothing is made."""
    check_point_count(grid, len(scene_paths))
    cli = _cli_paths(overrides)
    for method in grid.methods:
        swept = grid.swept_paths(method)
        for path, text in cli.items():
            if path in swept:
                raise ConfigError("--set", path, f"is set by the points of grid {grid.name!r} "
                                                 f"({method}); a --set cannot fix it")
    base = _base_overrides(grid, quick, overrides)
    planned = []
    for scene in scene_paths:
        # absolute: a Dask worker started in another folder must find it too (not in the id)
        scene = os.path.abspath(os.fspath(scene))
        for method in grid.methods:
            for prod in (p for p in grid.products if p.method == method):
                for own in prod.combinations():
                    planned.append(PlannedPoint(
                        scene, method, prod.label, own,
                        (*base, *(override_text(p, v) for p, v in own)),
                        written=dict(prod.written)))
            for pre in (p for p in grid.presets if p.method == method):
                planned.append(PlannedPoint(
                    scene, method, f"presets.{pre.name}", pre.settings,
                    (*base, *(override_text(p, v) for p, v in pre.settings)), preset=pre.name,
                    written=dict(pre.written)))
    return planned


def _key_path(key: str) -> str:
    """``objects[0].copies`` (a config error's key) -> ``objects.0.copies`` (an override path)."""
    return re.sub(r"\[(\d+)\]", r".\1", key)


def _structural(exc: CvctsError) -> bool:
    """A grid or scene *file* mistake (unknown key, wrong type, bad path) rather than a value
    a setting refuses (a range, a memory budget, a GL limit)."""
    reason = exc.reason
    return (isinstance(exc, ConfigError) and not isinstance(exc, MeshError)
            and (reason.startswith(_STRUCTURAL) or re.match(r"element \d+: expected ", reason)
                 is not None))


def _fallback_id(scene_path: str, method: str, overrides: Sequence[str]) -> str:
    """A stable id for a point refused at validation (no resolved settings to hash)."""
    try:
        scene_hash = hashlib.sha256(files.read_bytes(scene_path, limit=SCENE_MAX_BYTES,
                                                     what="scene file")).hexdigest()
    except CvctsError:
        scene_hash = f"unreadable:{scene_path}"
    return point_key(scene_hash, method, {"overrides": list(overrides)},
                     extra={"refused_at_validation": True})


def prepare_points(grid: Grid, planned: list[PlannedPoint], *, quick: bool = False,
                   overrides: Sequence[str] = (), progress: bool = False,
                   soft_rays: int = 16) -> list[PlannedPoint]:
    """Validate every point (no GL), in place; return them with duplicates (equal record ids)
    merged. A file mistake raises ConfigError naming the grid or the scene; a refused value
    sets the point's ``error`` and its fallback ``record_id``."""
    engine = points_module()
    _check_scenes(grid, planned, engine, _base_overrides(grid, quick, overrides),
                  overrides=overrides, soft_rays=soft_rays)
    points.forget_carried()   # the [fixed]-only scenes of that check are no point's: none runs
    for point in tqdm(planned, desc="validate", unit="point", disable=not progress,
                      leave=False):
        _validate(grid, point, engine, soft_rays=soft_rays)
    return _merged(planned)


def _check_scenes(grid: Grid, planned: list[PlannedPoint], engine: ModuleType,
                  base: tuple[str, ...], *, overrides: Sequence[str], soft_rays: int) -> None:
    """Each (scene, method) with [fixed] and ``--set`` only: a mistake there is no point's
    fault, and is one :class:`ConfigError` naming [fixed], ``--set`` or the scene."""
    fixed_paths = {p for p, _ in grid.fixed}
    cli_paths = set(_cli_paths(overrides))
    for scene, method in dict.fromkeys((p.scene_path, p.method) for p in planned):
        try:
            engine.prepare_point(scene, method, base, soft_rays=soft_rays)
        except CvctsError as exc:
            path = _key_path(exc.key)
            if path in grid.swept_paths(method) and not _structural(exc):
                continue   # the points set it: each of them decides
            if exc.source == "--set" and path in fixed_paths and path not in cli_paths:
                raise ConfigError(grid.source, f"fixed.{path}", f"{exc.reason} (scene {scene})"
                                  ) from None
            if exc.source == "--set":   # [fixed] and --set are both "--set" to the scene loader
                raise ConfigError("--set" if cli_paths else grid.source, exc.key,
                                  f"{exc.reason} (scene {scene} with the grid's [fixed]"
                                  f"{' and --set' if cli_paths else ''}; every {method} point "
                                  "would be refused)") from None
            raise


def _validate(grid: Grid, point: PlannedPoint, engine: ModuleType, *, soft_rays: int) -> None:
    """Give ``point`` its spec and record id, or (a refused value) its error and fallback id; a
    file mistake is one :class:`ConfigError` naming the grid's key."""
    try:
        point.spec = engine.prepare_point(point.scene_path, point.method, point.overrides,
                                          soft_rays=soft_rays)
        point.record_id = point.spec.record_id
    except CvctsError as exc:
        if _structural(exc):
            path = _key_path(exc.key)
            if path in point.written:
                raise ConfigError(grid.source, f"{point.table}.{point.written[path]}",
                                  f"{exc.reason} (scene {point.scene_path})") from None
            raise ConfigError(grid.source, point.table, f"{exc} (scene {point.scene_path})"
                              ) from None
        point.error = one_line(exc, limit=None)
        point.record_id = _fallback_id(point.scene_path, point.method, point.overrides)


def _merged(planned: list[PlannedPoint]) -> list[PlannedPoint]:
    """One point per record id, the first; the presets of the others join its name."""
    merged: dict[str, PlannedPoint] = {}
    for point in planned:
        kept = merged.get(point.record_id)
        if kept is None:
            merged[point.record_id] = point
        elif point.preset and point.preset not in kept.preset.split("+"):
            kept.preset = f"{kept.preset}+{point.preset}" if kept.preset else point.preset
    return list(merged.values())


def choose_images(planned: list[PlannedPoint], images: str) -> None:
    """Mark the points that draw gallery images: ``"first"`` of each (scene, method) and every
    preset, ``"all"``, or ``"none"``."""
    seen = set()
    for point in planned:
        if point.spec is None:
            continue
        first = (point.scene_path, point.method) not in seen
        seen.add((point.scene_path, point.method))
        point.images = images == "all" or (images == "first" and (first or bool(point.preset)))


# --------------------------------------------------------------------------------------------
# resume: what a folder's records already hold


def done_ids(rows: Iterable[Mapping[str, Any]]) -> set[str]:
    """The record ids a rerun skips: those recorded ``ok`` or ``not_applicable``."""
    return {r["record_id"] for r in rows if r.get("status") in DONE_STATUSES}


def refused_before(rows: Iterable[Mapping[str, Any]]) -> set[tuple[str, Any]]:
    """``(record id, error)`` of the failed records: a point refused at validation is recorded
    again only when its refusal changes."""
    return {(r["record_id"], r.get("error")) for r in rows if r.get("status") == "failed"}


def pending(planned: Sequence[PlannedPoint], done: set[str]) -> list[PlannedPoint]:
    """The points to run: not done, and not refused at validation."""
    return [p for p in planned if p.record_id not in done and not p.error]
