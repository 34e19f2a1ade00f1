"""The sweep folder: the files a sweep keeps there (:data:`OWN_FILES`), checked to be regular
files of it before anything is read or written; what its ``--out`` may neither be nor hold
(:func:`sweep_inputs`); and the removal of a folder a refused call made."""

from __future__ import annotations

import contextlib
import importlib.resources
import os
import stat
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from .. import files
from ..config import scene_files
from ..errors import CvctsError
from .grid import Grid

if TYPE_CHECKING:   # a type only: plan loads the engine (points, compare, Embree)
    from .plan import PlannedPoint

__all__ = ["LOCK_FILE", "RUNS_FILE", "WORKERS_FILE", "OWN_FILES", "IMAGES_DIR", "RECORDS_FILE",
           "CSV_FILE", "GRID_FILE", "check_own_files", "write_own_file", "sweep_inputs",
           "remove_if_untouched"]

#: The record file: one line per finished point, appended by the driver only.
RECORDS_FILE = "records.jsonl"
#: The record table, rebuilt from the whole record file after every run.
CSV_FILE = "records.csv"
#: The copy of the grid used last.
GRID_FILE = "grid.toml"
#: The lock file of a sweep folder (an flock on it: one driver a folder).
LOCK_FILE = ".sweep.lock"
#: One line per sweep invocation that measured something: when, how long, how many points, on
#: which executor and devices, and the time to the first record (issue 11's scaling figures).
RUNS_FILE = "sweep_runs.jsonl"
#: The Dask workers of the current or last run (their device reports, pids included), written
#: when the cluster is checked, before any point runs.
WORKERS_FILE = "workers.json"
#: The files a sweep keeps in its folder, each with what it is (for messages). Each must be a
#: regular file of the folder, or absent: a link (to a file outside, to ``/dev/zero``), a FIFO
#: or a directory in its place is refused before anything is read, written or truncated.
OWN_FILES = {RECORDS_FILE: "record file", CSV_FILE: "record table",
             GRID_FILE: "copy of the grid", RUNS_FILE: "run log",
             WORKERS_FILE: "list of workers", LOCK_FILE: "lock file"}
#: The gallery folder: a folder of the sweep folder itself (never a link out of it).
IMAGES_DIR = "images"


def check_own_files(out: Path) -> None:
    """Refuse (one :class:`CvctsError`) a sweep folder whose own files are not regular files of
    it, or whose ``images`` is not a folder of it; nothing is read or written first."""
    files.check_own_files(out, OWN_FILES, "sweep")
    images = out / IMAGES_DIR
    try:
        mode = os.lstat(images).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise CvctsError(images, "-", f"cannot inspect the gallery folder: "
                                      f"{files.os_reason(exc)}") from None
    if stat.S_ISLNK(mode):
        raise CvctsError(images, "-", "is a symbolic link: the sweep's gallery folder must be a "
                                      "folder of its own (images are never written through a "
                                      "link)")
    if not stat.S_ISDIR(mode):
        raise CvctsError(images, "-", "is not a folder: the sweep writes its gallery there")


def write_own_file(path: Path, text: str) -> None:
    """Replace one of the folder's own files whole (a temporary renamed over it)."""
    files.write_text_atomic(path, text, what=f"sweep's {OWN_FILES.get(path.name, 'file')}")


def sweep_inputs(scene_paths: Sequence[str | os.PathLike], grid: Grid,
                 planned: Sequence[PlannedPoint]) -> list[Path]:
    """What a sweep reads, which its ``--out`` may neither be nor hold: the scene files, their
    meshes (as the scene files, ``--set``, ``[fixed]`` and the points name them) and the grid."""
    inputs = [Path(os.fspath(s)) for s in scene_paths]
    if grid.source.startswith("experiments/"):
        shipped = importlib.resources.files("cvcts_eval") / grid.source
        if isinstance(shipped, Path):
            inputs.append(shipped)
    else:
        inputs.append(Path(grid.source))
    overrides: dict[str, list[Sequence[str]]] = {}
    for point in planned:   # the points' scene paths are absolute
        overrides.setdefault(point.scene_path, []).append(point.overrides)
    for scene, lists in overrides.items():
        inputs += scene_files(scene, lists)
    return inputs


def remove_if_untouched(out: Path) -> None:
    """Remove ``out`` (made by this call) if it holds nothing but its marker."""
    with contextlib.suppress(OSError):
        if set(os.listdir(out)) <= {files.MARKER}:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(out / files.MARKER)
            out.rmdir()
