"""Reading record folders: each input is a records file or a sweep folder holding
``records.jsonl``, checked before it is opened, read once (:func:`cvcts_eval.records.read_records`)
and kept as one :class:`RecordSet` with one row per record id.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .. import files
from ..errors import CvctsError, exception_text
from ..records import STATUSES, latest_rows, read_records

@dataclass
class RecordSet:
    """The records of one file; ``rows`` carry ``_set`` (index) and ``_dir`` (the file's folder,
    which ``images_dir`` is relative to)."""

    source: Path
    rows: list[dict] = field(default_factory=list)


def _stat(path: Path, key: str, missing: str) -> os.stat_result:
    try:
        return os.stat(path)
    except FileNotFoundError:
        raise CvctsError(path, key, missing) from None
    except OSError as exc:   # a link loop, no permission, a name too long
        raise CvctsError(path, key, f"cannot read: {files.os_reason(exc)}") from None
    except ValueError as exc:   # a NUL byte in the name
        raise CvctsError(path, key, f"cannot read: {exception_text(exc)}") from None


def _records_file(path: Path) -> Path:
    """The records file an input names: a regular file, or a folder's ``records.jsonl`` (a
    regular file). Anything else (missing, a FIFO, a device, a directory where the records file
    should be) is one :class:`CvctsError`, checked before anything is opened."""
    st = _stat(path, "-", "no such file or folder")
    if stat.S_ISDIR(st.st_mode):
        inner = path / "records.jsonl"
        if not os.path.lexists(inner):
            raise CvctsError(path, "records.jsonl", "folder holds no records.jsonl")
        inner_st = _stat(inner, "-", "is a link to nothing (no such file)")
        if not stat.S_ISREG(inner_st.st_mode):
            raise CvctsError(inner, "-", f"is {files.mode_name(inner_st.st_mode)}, expected a "
                                         "records file (a regular file)")
        return inner
    if not stat.S_ISREG(st.st_mode):
        raise CvctsError(path, "-", f"is {files.mode_name(st.st_mode)}, expected a records "
                                    "file or a sweep folder")
    return path


def _check_row(path: Path, row: dict) -> None:
    where = f"record {row.get('record_id')}"
    if row.get("status") not in STATUSES:
        raise CvctsError(path, where, f"status must be one of {', '.join(STATUSES)}, "
                                      f"got {row.get('status')!r}")
    for key in ("method", "scene"):
        if row["status"] == "ok" and not isinstance(row.get(key), str):
            raise CvctsError(path, where, f"an ok record needs a text {key!r}")


def load_record_sets(inputs: str | os.PathLike | Sequence[str | os.PathLike]) -> list[RecordSet]:
    """Record files (or sweep folders holding ``records.jsonl``), each read once, one row per
    record id (:func:`latest_rows`). No ok record at all is an error."""
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    inputs = list(inputs)
    if not inputs:
        raise CvctsError("RECORDS", "-", "no record files given")
    sets: list[RecordSet] = []
    seen: set[Path] = set()
    for item in inputs:
        path = _records_file(Path(item))
        if path.resolve() in seen:
            continue
        seen.add(path.resolve())
        rows = read_records(path)
        for row in rows:
            _check_row(path, row)
        index = len(sets)
        sets.append(RecordSet(path, [dict(r, _set=index, _dir=str(path.parent))
                                     for r in latest_rows(rows)]))
    if not any(r["status"] == "ok" for s in sets for r in s.rows):
        raise CvctsError(", ".join(str(i) for i in inputs), "status", "no record with status ok")
    return sets
