"""Run records: one flat row per (scene, method, setting), written by every command.

A :class:`RunRecord` joins what a run cost (per-pass GPU times with their statistics over frames,
memory) with what it got wrong (every error figure of ``compare``), and says where it came from
(project version and revision, GL renderer and driver, CPU, host, UTC time, scene content hash).
Its :meth:`RunRecord.row` is one flat mapping of column -> scalar: ``pandas.read_json(path,
lines=True)`` and ``pandas.read_csv`` read the record files without post-processing.

Column names (units in the names):

- identity: ``record_id`` (the point key: a hash of scene content, method and resolved settings),
  ``status`` (``ok``, ``failed`` or ``not_applicable``), ``error`` (one line, empty when ok),
  ``command``;
- provenance: ``project_version``, ``git_revision``, ``gl_renderer``, ``gl_vendor``,
  ``gl_version`` (holds the driver version on NVIDIA and Mesa), ``software_renderer``,
  ``timings_meaningful``, ``cpu``, ``host``, ``python_version``, ``utc_time``,
  ``gl_device_index`` (the EGL device of ``CVCTS_GL_DEVICE``; empty: the default device);
- scene: ``scene``, ``scene_file``, ``scene_sha256``, ``width_px``, ``height_px``, ``triangles``,
  ``vertices``, ``objects``;
- method: ``method``, ``method_label``, ``preset`` (``optimized`` or ``thesis``: the path whose
  defaults it ran with, see :data:`cvcts_eval.methods.presets.PRESETS`), and every resolved setting as ``<section>.<key>``
  (``cvcts.cascade_resolution``, ``render.width``, ``timing.frames``, ...); lists become JSON text;
- memory: ``memory_theoretical_mb``, ``memory_allocated_mb`` (the storage allocated as GL was
  asked: texels, and the brick tables' buffer of ``voxel_format = "bricks"``),
  ``memory_driver_mb`` (what the driver reports, NVIDIA only);
- time: ``frames_timed``, ``rejected_timer_results``, and for every figure F of the method
  (``total_draw_gpu_ms``, ``shadow_method_gpu_ms`` = the method's own passes without the shared
  G-buffer, ``deferred_rendering_ms``, each pass, ``total_draw_cpu_ms``): ``F_mean``, ``F_median``,
  ``F_p95``, ``F_std`` over all timed frames of all repeats;
- error: every scalar of :func:`cvcts_eval.metrics.shadow_metrics` as ``metric.<name>``
  (``metric.iou``, ``metric.mismatch`` ... fractions of the evaluated pixels), and the reference:
  ``reference.rays``, ``reference.gbuffer_agree_fraction``, ``reference.hard_seconds`` and
  ``reference.soft_seconds`` (wall time), ``reference.hard_traced`` and ``reference.soft_traced``
  (True: traced by the process that ran the point; False: read from the cache, or shared
  with the point before it of the same scene, :func:`cvcts_eval.compare.shared_reference`), and what the scores depend on beyond
  the method's settings and the scene (``reference.soft_rays_per_pixel``,
  ``reference.soft_reference`` = ``"light"``: the soft reference is the light's own cone, its size
  in ``light.*``; records before it have ``reference.soft_aperture_deg``, a cone of CVCTS's
  aperture, not comparable; ``reference.evaluation_voxel_world``: part of the record id);
- extras: ``frame_methods`` (the methods whose passes shared the frames: their CPU time
  ``total_draw_cpu_ms`` is the whole frame's), a method's own measurements
  (``objects_culled_per_cascade``, ``chunks_culled_per_cascade``), and a sweep's ``grid``, ``point_name`` (the grid's name of a
  named point, ``[presets.NAME]``), ``point`` (the point's
  own overrides, ``path=value`` separated by spaces), ``thesis_experiment`` and ``images_dir``.
"""

from __future__ import annotations

import csv
import datetime
import hashlib
import io
import json
import math
import os
import platform
import re
import socket
import stat
import statistics
import subprocess
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from . import __version__
from .config import as_dict
from .config.settings import ADDED_SETTINGS as SHARED_ADDED_SETTINGS
from .errors import CvctsError
from .files import (LIMITS, check_own_file, open_append, read_bytes, write_all,
                    write_text_atomic)
from .methods import method_module, method_names, method_section

__all__ = ["RunRecord", "Provenance", "provenance", "git_revision", "flat_settings",
           "timing_columns", "metric_columns", "point_key", "scene_sha256", "STATUSES",
           "read_records", "write_csv", "json_default", "append_record", "repair_tail",
           "latest_rows", "cpu_name", "added_settings", "WORK_PER_SLOT", "SOFT_REFERENCE_LIGHT"]

STATUSES = ("ok", "failed", "not_applicable")
#: ``reference.soft_reference`` of a record whose soft scores are against the light's own cone
#: (:func:`cvcts_eval.compare.trace_reference`; the light's size is in its ``light.*`` columns).
#: Records written before it have ``reference.soft_aperture_deg`` instead: scored against a cone
#: of CVCTS's aperture, not comparable (:func:`cvcts_eval.report.rows.soft_reference_of`).
SOFT_REFERENCE_LIGHT = "light"


def git_revision() -> str | None:
    """This project's revision: ``$CVCTS_GIT_REVISION`` when set (a copy without ``.git``, sent
    to a GPU machine), else ``git rev-parse`` run in the package's own checkout, and only when
    that checkout's top level is this project (holds ``cvcts_eval/`` and ``pyproject.toml``): a
    copy sitting inside some other repository must not record that repository's revision."""
    if os.environ.get("CVCTS_GIT_REVISION"):
        return os.environ["CVCTS_GIT_REVISION"]
    here = Path(__file__).resolve().parent
    try:
        top = subprocess.run(["git", "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, timeout=5, cwd=here)
        if top.returncode != 0 or Path(top.stdout.strip()).resolve() != here.parent:
            return None
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=here)
        rev = out.stdout.strip()
        if not rev or out.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, cwd=here)
        return rev + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what ``platform`` says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@dataclass(frozen=True)
class Provenance:
    project_version: str
    git_revision: str | None
    gl_renderer: str | None
    gl_vendor: str | None
    gl_version: str | None
    software_renderer: bool | None
    cpu: str
    host: str
    python_version: str
    utc_time: str
    #: The EGL device the GL context was made on (``CVCTS_GL_DEVICE``; None: the default).
    gl_device_index: int | None = None

    @property
    def timings_meaningful(self) -> bool:
        return self.software_renderer is False


def provenance(gl_info: Mapping[str, Any] | None) -> Provenance:
    """Where a record comes from; ``gl_info`` as :func:`cvcts_eval.gl.context.gl_info` returns
    it (None when no GL context was made, e.g. a point that failed before rendering)."""
    gl = gl_info or {}
    return Provenance(
        project_version=__version__, git_revision=git_revision(),
        gl_renderer=gl.get("renderer"), gl_vendor=gl.get("vendor"), gl_version=gl.get("version"),
        software_renderer=gl.get("software_renderer"), cpu=cpu_name(), host=socket.gethostname(),
        python_version=platform.python_version(),
        utc_time=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        gl_device_index=gl.get("device_index"))


def _scalar(value: Any) -> Any:
    """A JSON/CSV scalar: lists and tuples become compact JSON text, NaN/inf become None."""
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        return json.dumps([_scalar(v) for v in value], separators=(",", ":"))
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()   # numpy scalars
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def flat_settings(config, method: str | None) -> dict[str, Any]:
    """Every resolved setting that a record of ``method`` depends on, as ``section.key`` columns.

    The common sections (camera, light, render, timing) and the method's own section; another
    method's section is left out (it does not change this method's result).
    """
    out: dict[str, Any] = {}
    sections = ["camera", "light", "render", "timing"]
    if method is not None:
        sections.append(method_section(method))
    for section in sections:
        values = as_dict(getattr(config, section))
        for key, value in values.items():
            out[f"{section}.{key}"] = _scalar(value)
    return out


def _percentile(values: list[float], q: float) -> float:
    """Linear-interpolation percentile (numpy's default), without numpy."""
    s = sorted(values)
    if len(s) == 1:
        return s[0]
    pos = (len(s) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def timing_columns(frames: Iterable[Mapping[str, float | None]]) -> dict[str, float | None]:
    """``F_mean``, ``F_median``, ``F_p95``, ``F_std`` (population) for every figure ``F`` of the
    frames; rejected results (None) are left out, and a figure with none kept gives None."""
    frames = list(frames)
    names: list[str] = []
    for f in frames:
        names += [k for k in f if k not in names]
    out: dict[str, float | None] = {}
    for name in names:
        kept = [float(f[name]) for f in frames if f.get(name) is not None]
        out[f"{name}_mean"] = statistics.fmean(kept) if kept else None
        out[f"{name}_median"] = statistics.median(kept) if kept else None
        out[f"{name}_p95"] = _percentile(kept, 95) if kept else None
        out[f"{name}_std"] = statistics.pstdev(kept) if kept else None
    return out


def metric_columns(metrics: Mapping[str, Any] | None) -> dict[str, Any]:
    """The scalar figures of :func:`cvcts_eval.metrics.shadow_metrics` as ``metric.<name>``."""
    if not metrics:
        return {}
    return {f"metric.{k}": _scalar(v) for k, v in metrics.items()
            if v is None or isinstance(v, (bool, int, float, str))}


def _canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def scene_sha256(scene) -> str:
    """Content hash of what a scene renders: placed geometry (float64 vertices, faces, colours),
    camera, light and render size. Equal for equal content, whatever the file is called."""
    h = hashlib.sha256()
    for obj in scene.objects:
        for array in (obj.vertices, obj.faces):
            h.update(str(array.dtype).encode() + str(array.shape).encode())
            h.update(memoryview(array).cast("B"))
        h.update(_canonical_json(list(obj.color)).encode())
    cfg = scene.config
    # the render size, not the preset: a path is a setting of the methods, not scene content
    render = {"width": cfg.render.width, "height": cfg.render.height}
    h.update(_canonical_json({"camera": as_dict(cfg.camera), "light": as_dict(cfg.light),
                              "render": render}).encode())
    return h.hexdigest()


#: The name of a work count of one slot of a counter of several (``work.<counter>.c0`` ...,
#: :meth:`cvcts_eval.gl.work.WorkSlots.totals`): tables of totals leave these out.
WORK_PER_SLOT = re.compile(r"\.c\d+$")


def added_settings() -> dict[str, Any]:
    """``section.key -> value`` of the settings added after records were first written (the
    shared sections' and each method's ``ADDED_SETTINGS``), each with the value that does what records without it
    measured: at that value a setting is left out of :func:`point_key`, so a sweep resumed after
    the setting was added keeps its records instead of measuring them again."""
    return {**SHARED_ADDED_SETTINGS,
            **{f"{method_section(m)}.{k}": v for m in method_names()
               for k, v in getattr(method_module(m), "ADDED_SETTINGS", {}).items()}}


def point_key(scene_hash: str, method: str, settings: Mapping[str, Any], *,
              extra: Mapping[str, Any] | None = None) -> str:
    """The identity of a measured point: scene content, method and every resolved setting (the
    timing protocol included; :func:`added_settings` at their earlier behaviour left out); a
    sweep skips a point whose key is already in its records."""
    added = added_settings()
    settings = {k: v for k, v in settings.items() if not (k in added and v == added[k])}
    payload = {"scene": scene_hash, "method": method, "settings": settings,
               "extra": dict(extra or {})}
    return hashlib.sha256(_canonical_json(payload).encode()).hexdigest()[:20]


@dataclass(frozen=True)
class RunRecord:
    """One row of a record table. Build with the constructor, write :meth:`row`."""

    record_id: str
    status: str
    command: str
    provenance: Provenance
    scene: str
    scene_file: str
    scene_sha256: str
    width_px: int
    height_px: int
    triangles: int
    vertices: int
    objects: int
    method: str
    method_label: str
    #: ``render.preset`` (``optimized`` or ``thesis``): the path whose defaults the run used
    preset: str = ""
    settings: Mapping[str, Any] = field(default_factory=dict)
    memory_theoretical_mb: float | None = None
    memory_allocated_mb: float | None = None
    memory_driver_mb: float | None = None
    frames_timed: int = 0
    rejected_timer_results: int = 0
    timings: Mapping[str, float | None] = field(default_factory=dict)
    metrics: Mapping[str, Any] = field(default_factory=dict)
    extras: Mapping[str, Any] = field(default_factory=dict)
    error: str = ""

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    def row(self) -> dict[str, Any]:
        """The flat mapping written to records.jsonl (one line) and records.csv (one row)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "provenance":
                out.update({k.name: getattr(value, k.name) for k in fields(value)})
                out["timings_meaningful"] = value.timings_meaningful
            elif f.name in ("settings", "timings", "metrics", "extras"):
                out.update({k: _scalar(v) for k, v in value.items()})
            else:
                out[f.name] = _scalar(value)
        return out


def json_default(value):
    """``json.dumps(default=...)`` for numpy values and paths."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON-serializable: {type(value).__name__}")


#: The largest magnitude a number of a record may have. Every figure a run writes is far below
#: it (bytes of memory ~1e11, placements up to 1e12); a larger one is a damaged or forged line,
#: and would overflow the report's plots.
RECORD_NUMBER_LIMIT = 1e18


def _not_a_number(token: str):
    raise ValueError(f"{token} is not a number a record can hold")


def _short_number(value) -> str:
    text = repr(value)
    return text if len(text) <= 24 else f"{text[:12]}...({len(text)} digits)"


def _check_row(path: Path, number: int, row: Any) -> dict[str, Any]:
    """``row`` (line ``number`` of ``path``) as a record, or one :class:`CvctsError`: a JSON
    object whose ``record_id`` is a non-empty string, ``status`` one of :data:`STATUSES`, and
    every value a string, a boolean, null or a finite number of magnitude at most
    :data:`RECORD_NUMBER_LIMIT` (records are flat)."""
    where = f"line {number}"
    if not isinstance(row, dict):
        raise CvctsError(path, where, f"not a run record (a JSON {type(row).__name__}, "
                                      "expected an object)")
    rid = row.get("record_id")
    if not isinstance(rid, str) or not rid:
        what = "missing" if "record_id" not in row else f"a {type(rid).__name__}"
        raise CvctsError(path, f"{where}: record_id", f"is {what}: a run record's record_id is "
                                                      "a non-empty string")
    status = row.get("status", "ok")
    if status not in STATUSES:
        raise CvctsError(path, f"{where}: status", f"is {str(status)[:40]!r}: one of "
                                                   f"{', '.join(STATUSES)}")
    for key, value in row.items():
        if value is None or isinstance(value, (str, bool)):
            continue
        if isinstance(value, (int, float)):
            if not (abs(value) <= RECORD_NUMBER_LIMIT):
                raise CvctsError(path, f"{where}: {key[:80]}",
                                 f"{_short_number(value)} is out of range (a record's numbers "
                                 f"are finite, at most {RECORD_NUMBER_LIMIT:.0e} in magnitude)")
            continue
        raise CvctsError(path, f"{where}: {key[:80]}",
                         f"holds a {type(value).__name__}: a record's values are numbers, "
                         "strings, booleans or null")
    return row


def read_records(path) -> list[dict[str, Any]]:
    """The whole lines of a records.jsonl file, in order. A last line without its newline (a
    write cut short by a kill) is not a record and is left out; any other bad line is an error.
    Records written before ``render.preset`` existed are read with today's columns (their named
    point's ``preset`` as ``point_name``, and ``preset`` empty: unknown).

    The file must be a regular file (a link to one is followed) of at most
    ``files.LIMITS["records"]`` bytes, each line at most ``files.LIMITS["record_line"]``; every
    line is checked by :func:`_check_row`. Anything else is one :class:`CvctsError` naming the
    file and line."""
    path = Path(path)
    data = read_bytes(path, limit=LIMITS["records"], what="records file", missing_ok=True)
    if data is None:
        return []
    lines = data.split(b"\n")
    complete, tail = lines[:-1], lines[-1]   # tail is b"" when the file ends with a newline
    rows = []
    for number, line in enumerate(complete, 1):
        if not line.strip():
            continue
        if len(line) > LIMITS["record_line"]:
            raise CvctsError(path, f"line {number}", f"is {len(line):,} bytes long: not a run "
                                                     "record")
        try:
            row = json.loads(line, parse_constant=_not_a_number)
        except RecursionError:
            raise CvctsError(path, f"line {number}", "not a run record: nested too deeply") \
                from None
        except (ValueError, UnicodeDecodeError) as exc:
            raise CvctsError(path, f"line {number}", f"not a JSON record: {exc}") from None
        rows.append(_current_columns(_check_row(path, number, row)))
    del tail  # an unterminated last line: a record whose write was cut short
    return rows


def _current_columns(row: dict[str, Any]) -> dict[str, Any]:
    if "render.preset" in row or "point_name" in row or "preset" not in row:
        return row
    out = {k: v for k, v in row.items() if k != "preset"}
    out["preset"] = ""
    if "grid" in row:
        out["point_name"] = row.get("preset") or ""
    return out


def write_csv(rows: list[Mapping[str, Any]], path) -> None:
    """All rows as one CSV (the union of their columns, in first-seen order), written atomically
    (never through a link: a link or a directory at ``path`` is one :class:`CvctsError`)."""
    path = Path(path)
    columns: list[str] = []
    seen = set()
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                columns.append(k)
    fh = io.StringIO(newline="")
    writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in columns})
    write_text_atomic(path, fh.getvalue(), what="CSV table")


def repair_tail(path: str | os.PathLike) -> int:
    """Cut off a partial last line (a write cut short by a kill); return the bytes dropped.
    Only a regular file of the folder is cut: a link (to a file outside, say) or anything else
    at ``path`` is one :class:`CvctsError` and nothing is touched."""
    path = Path(path)
    if not check_own_file(path, what="records file"):
        return 0
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOFOLLOW | os.O_NONBLOCK)
    except FileNotFoundError:
        return 0
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):   # replaced in between
            raise CvctsError(path, "-", "is not a regular file: not a records file")
        size = os.fstat(fd).st_size
        if size == 0 or os.pread(fd, 1, size - 1) == b"\n":
            return 0
        end = size
        keep = 0
        while end > 0:
            start = max(0, end - 65536)
            chunk = os.pread(fd, end - start, start)
            at = chunk.rfind(b"\n")
            if at >= 0:
                keep = start + at + 1
                break
            end = start
        os.ftruncate(fd, keep)
        os.fsync(fd)
        return size - keep
    finally:
        os.close(fd)


def append_record(path: str | os.PathLike, row: Mapping[str, Any]) -> None:
    """Append one record as one whole line: one ``os.write`` on an ``O_APPEND`` descriptor, then
    fsync. A partial last line left by a kill is cut off first (:func:`repair_tail`), so a killed
    writer never loses or doubles a record and never glues two together."""
    # NaN and infinities are not JSON: they become null, as RunRecord.row() writes them
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in row.items()}
    data = (json.dumps(clean, default=json_default) + "\n").encode("utf-8")
    path = Path(path)
    created = not os.path.lexists(path)
    repair_tail(path)
    fd = open_append(path, what="records file")
    try:
        write_all(fd, data)   # we are the only writer
        os.fsync(fd)
    finally:
        os.close(fd)
    if created:
        _fsync_dir(path.parent)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def latest_rows(rows: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """One row per record id, in order of first appearance: the last ``ok`` or
    ``not_applicable`` row of the id when there is one, else its last row (a point retried after
    a failure keeps its success; one that failed again keeps its latest error). Rows without an
    id are all kept."""
    best: dict[Any, Mapping[str, Any]] = {}
    for n, row in enumerate(rows):
        rid = row.get("record_id") or ("", n)
        kept = best.get(rid)
        if kept is None or row.get("status") != "failed" or kept.get("status") == "failed":
            best[rid] = row
    return list(best.values())