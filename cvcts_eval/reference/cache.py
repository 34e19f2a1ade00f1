"""The on-disk cache of the reference's results (format version 3), checked on every read.

One file an entry, ``<cache_dir>/<kind>/<key>.cache``: a header line, then the array's bytes.
The header is a JSON object padded with spaces to a multiple of 64 bytes and ended by "\n":
``{"format": "cvcts-eval-cache", "version": 3, "kind": ..., "key": ..., "dtype": "<f4",
"shape": [H, W], "nbytes": N, "sha256": ...}``, the sha256 of the N bytes that follow (the
array in C order). An entry is used only if every one of those agrees with the file and with
what its caller expects (shape, dtype, values: each caller's ``validate``); anything else is a
bad entry: one line on stderr, the result computed again and the entry replaced. Entries are
never read through a link, and a FIFO, device or directory in an entry's place is never read or
waited on.

The key (:func:`cache_key`) is the sha256 of the kind, :data:`TRACER_VERSION`,
:data:`CACHE_VERSION`, the embreex version and everything the result depends on; the file name
is that key, so entries written by earlier versions of this package are found again as long as
none of these changes.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import json
import math
import os
import stat
import sys
import tempfile
import time
from dataclasses import fields
from importlib.metadata import version
from pathlib import Path

import numpy as np

from ..errors import CvctsError
from ..files import mode_name, os_reason
from .arrays import invalid

__all__ = ["TRACER_VERSION", "CACHE_VERSION", "CACHE_SUFFIX", "CACHE_ENTRY_LIMIT", "cache_dir",
           "check_cache_dir", "cache_key", "cached"]

#: The version of the tracing code (shadow rays, primary rays, Embree's use): bumped whenever a
#: change there changes results; part of every cache key. Its value keeps the name of the module
#: the reference grew from (``raytrace.py``), so entries written before the package split are
#: still found. 2: float64 positions take a float64 rounding term. 3: the soft reference over the
#: light's own cone (issue 26), a spherical light's rays ending on its surface, the cone's
#: cosine taken directly (entries of the revisions between kept the same key with other values).
TRACER_VERSION = "raytrace-3"

#: The cache's storage format: part of every key (an entry of an older format is a miss) and of
#: every entry's header. 3: one file an entry with its dtype, shape and sha256 (2: bare .npy).
CACHE_VERSION = 3
#: The file name ending of an entry.
CACHE_SUFFIX = ".cache"
#: The largest entry read when the caller does not say what shape and dtype it expects (bytes);
#: an entry over it is a bad entry, never read.
CACHE_ENTRY_LIMIT = 8 << 30

_CACHE_FORMAT = "cvcts-eval-cache"
_CACHE_SOURCE = "CVCTS_CACHE_DIR"
_HEADER_LIMIT = 64 << 10
_HEADER_ALIGN = 64
_CACHE_DTYPE_KINDS = "biufc"


def _cache_error(path, reason: str) -> CvctsError:
    return CvctsError(_CACHE_SOURCE, str(path), reason)


def cache_dir() -> Path:
    """``$CVCTS_CACHE_DIR``, or ``~/.cache/cvcts_eval`` (nothing is checked or created here:
    :func:`check_cache_dir` does that)."""
    env = os.environ.get("CVCTS_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    try:
        return Path.home() / ".cache" / "cvcts_eval"
    except RuntimeError:   # no HOME and no passwd entry
        raise _cache_error("-", "is not set and the home folder is unknown: set it to a "
                                "folder the reference cache may write") from None


def _folder(path: Path, *, create: bool, follow: bool) -> bool:
    """Whether ``path`` is a folder (created when missing and ``create``); anything else in its
    place is one :class:`CvctsError`. ``follow``: a link to a folder is taken (the cache's root,
    which the user names) or refused (a folder inside the cache)."""
    for attempt in (0, 1):
        try:
            st = os.stat(path) if follow else os.lstat(path)
        except FileNotFoundError:
            if not create:
                return False
            try:
                path.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise _cache_error(path, f"cannot create the cache folder: {os_reason(exc)}") \
                    from None
            continue   # check what is there now (a link raced in, another process's mkdir)
        except NotADirectoryError:
            raise _cache_error(path, "is under a file, not a folder: the reference cache must "
                                     "be a folder") from None
        except OSError as exc:
            raise _cache_error(path, f"cannot inspect the cache folder: {os_reason(exc)}") \
                from None
        if not stat.S_ISDIR(st.st_mode):
            raise _cache_error(path, f"is {mode_name(st.st_mode)}, not a folder: the reference "
                                     f"cache must be a folder (remove it or set "
                                     f"CVCTS_CACHE_DIR elsewhere)")
        return True
    raise _cache_error(path, "cannot create the cache folder")   # pragma: no cover


def _probe_writable(folder: Path) -> None:
    """One :class:`CvctsError` unless a file can be made in ``folder`` (modes, a read-only
    filesystem, a full disk's quota: whatever the kernel says)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".probe-", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise _cache_error(folder, f"cannot write in the cache folder: {os_reason(exc)}") \
            from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)


def check_cache_dir() -> Path:
    """The cache folder, created if missing and checked writable; a file in its place, a path
    under a file, or a folder that cannot be created or written is one :class:`CvctsError`
    (source ``CVCTS_CACHE_DIR``). Cheap (a temporary file made and removed): commands call it
    before their expensive work, and :func:`cached` before it computes."""
    root = cache_dir()
    _folder(root, create=True, follow=True)
    _probe_writable(root)
    return root


def _canonical(value):
    """JSON-ready form of a key part; arrays become their dtype, shape and sha256."""
    if isinstance(value, np.ndarray) or (hasattr(value, "__array__") and not np.isscalar(value)):
        a = np.ascontiguousarray(value)
        return {"__array__": [a.dtype.str, list(a.shape), hashlib.sha256(a.tobytes()).hexdigest()]}
    if hasattr(value, "__dataclass_fields__"):
        return {"__dataclass__": type(value).__name__,
                **{f.name: _canonical(getattr(value, f.name)) for f in fields(value)}}
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return {"__float__": float(value).hex()}  # exact, and inf/nan survive
    if value is None or isinstance(value, str):
        return value
    raise invalid("key_parts", f"cannot hash a {type(value).__name__} into a cache key")


def cache_key(kind: str, key_parts: dict) -> str:
    """sha256 hex digest of ``kind``, :data:`TRACER_VERSION`, :data:`CACHE_VERSION`, the
    embreex version and the parts."""
    payload = {"kind": kind, "code": TRACER_VERSION, "cache": CACHE_VERSION,
               "embreex": version("embreex"), "parts": _canonical(dict(key_parts))}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _raw(a: np.ndarray):
    """The bytes of C-contiguous ``a`` without a copy."""
    return memoryview(a).cast("B") if a.size else b""


def _entry_header(kind: str, key: str, a: np.ndarray) -> bytes:
    doc = {"format": _CACHE_FORMAT, "version": CACHE_VERSION, "kind": kind, "key": key,
           "dtype": a.dtype.str, "shape": [int(n) for n in a.shape], "nbytes": int(a.nbytes),
           "sha256": hashlib.sha256(_raw(a)).hexdigest()}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()
    # padded so the data starts aligned (numpy reads it in place)
    return text + b" " * (-(len(text) + 1) % _HEADER_ALIGN) + b"\n"


def _entry_array(buf: bytearray, kind: str, key: str) -> tuple[np.ndarray | None, str | None]:
    """The array of an entry's bytes, or why they are not a sound entry."""
    end = buf.find(b"\n", 0, _HEADER_LIMIT)
    if end < 0:
        return None, "no header line (not a cache entry, or cut short)"
    try:
        head = json.loads(bytes(buf[:end]))
    except (ValueError, RecursionError):
        return None, "its header is not JSON (damaged, or not a cache entry)"
    if not isinstance(head, dict) or head.get("format") != _CACHE_FORMAT:
        return None, "not a cvcts-eval cache entry"
    if head.get("version") != CACHE_VERSION:
        return None, f"format version {head.get('version')!r}, expected {CACHE_VERSION}"
    if head.get("kind") != kind or head.get("key") != key:
        return None, "its header names another entry (copied or renamed)"
    text, shape, nbytes, digest = (head.get(k) for k in ("dtype", "shape", "nbytes", "sha256"))
    try:
        dtype = np.dtype(text) if isinstance(text, str) else None
    except (TypeError, ValueError):
        dtype = None
    if (dtype is None or dtype.str != text or dtype.kind not in _CACHE_DTYPE_KINDS
            or dtype.fields is not None or dtype.subdtype is not None):
        return None, f"its header's dtype {text!r} is not a plain numeric dtype"
    if (not isinstance(shape, list) or len(shape) > 32
            or not all(type(n) is int and n >= 0 for n in shape)):
        return None, f"its header's shape {shape!r} is not a list of sizes"
    size = math.prod(shape)
    if type(nbytes) is not int or nbytes != size * dtype.itemsize:
        return None, f"its header's byte count {nbytes!r} does not match shape {shape} of {text}"
    if not (isinstance(digest, str) and len(digest) == 64):
        return None, "its header has no sha256"
    start = end + 1
    have = len(buf) - start
    if have != nbytes:
        return None, (f"truncated: {have:,} of its {nbytes:,} bytes of data" if have < nbytes
                      else f"{have - nbytes:,} bytes after its {nbytes:,} bytes of data")
    if hashlib.sha256(memoryview(buf)[start:]).hexdigest() != digest:
        return None, "checksum mismatch: its data changed after it was written"
    if not size:
        return np.empty(shape, dtype), None
    a = np.frombuffer(buf, dtype=dtype, count=size, offset=start).reshape(shape)
    return (a if a.flags.aligned else a.copy()), None


def _read_entry(path: Path, kind: str, key: str,
                limit: int) -> tuple[np.ndarray | None, str | None]:
    """``(array, None)`` for a sound entry, ``(None, None)`` for none, ``(None, why)`` for a bad
    one. Never follows a link, never waits on a FIFO, never reads more than ``limit`` bytes."""
    flags = (os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0)
             | getattr(os, "O_CLOEXEC", 0))
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        return None, None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return None, "a symbolic link (the cache never follows one)"
        return None, f"cannot be read: {os_reason(exc)}"
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            return None, f"{mode_name(st.st_mode)}, not a regular file"
        if st.st_size > limit:
            return None, f"{st.st_size:,} bytes, more than such an entry can be ({limit:,})"
        buf = bytearray(st.st_size)
        view, got = memoryview(buf), 0
        with io.FileIO(fd, "rb", closefd=False) as fh:
            while got < len(buf):
                n = fh.readinto(view[got:])
                if not n:
                    break
                got += n
        if got < len(buf):
            del buf[got:]
    except OSError as exc:
        return None, f"cannot be read: {os_reason(exc)}"
    finally:
        os.close(fd)
    return _entry_array(buf, kind, key)


def _unexpected(a: np.ndarray, shape, dtype, validate) -> str | None:
    """Why ``a`` is not what the caller expects, or None."""
    if dtype is not None and a.dtype != np.dtype(dtype):
        return f"holds {a.dtype} where {np.dtype(dtype)} is expected"
    if shape is not None and a.shape != tuple(shape):
        return f"has shape {a.shape} where {tuple(shape)} is expected"
    return None if validate is None else validate(a)


def _store_entry(path: Path, kind: str, key: str, a: np.ndarray) -> None:
    """Write ``a`` to a temporary beside ``path`` and rename it over ``path`` (a link or FIFO
    there is replaced, never written through)."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{time.monotonic_ns()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
                     | getattr(os, "O_CLOEXEC", 0), 0o644)
        with open(fd, "wb") as fh:
            fh.write(_entry_header(kind, key, a))
            fh.write(_raw(a))
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise _cache_error(path, f"cannot store the cache entry: {os_reason(exc)}") from None


def cached(kind: str, key_parts: dict, compute, *, shape=None, dtype=None,
           validate=None) -> np.ndarray:
    """Load ``kind``'s result for ``key_parts`` from the cache, or compute and store it.

    Parameters
    ----------
    kind : str
        A name for the kind of result (letters, digits, ``_``, ``-``): a sub-folder.
    key_parts : dict
        Everything the result depends on (arrays, dataclasses, numbers, strings, nested).
    compute : callable
        ``compute() -> np.ndarray``, called on a miss or a bad entry.
    shape, dtype : optional
        What the result must be. An entry of another shape or dtype is a bad entry.
    validate : callable, optional
        ``validate(array) -> str | None``: why a result of the right shape and dtype cannot be
        right (values out of range, ...), or None.

    Returns
    -------
    np.ndarray
        Stored as ``<cache_dir>/<kind>/<key>.cache`` (see the module docstring: header with
        dtype, shape and sha256, then the bytes), written atomically. An entry that is damaged,
        fails its checksum, is not what the caller expects, or is not a regular file (a link, a
        FIFO, a directory: never followed or opened) is a bad entry: one ``note:`` line on
        stderr names it and why, and the result is computed again and stored over it.

    Raises
    ------
    CvctsError
        Source ``CVCTS_CACHE_DIR``: the cache folder (or its ``kind`` sub-folder) is a file or
        a link, lies under a file, or cannot be created or written -- before ``compute`` runs.
    ArrayValidationError
        ``compute`` returned an object array or a result that fails the same expectations.
    """
    if not kind or not all(c.isalnum() or c in "_-" for c in kind):
        raise invalid("kind", f"expected letters, digits, '_' or '-', got {kind!r}")
    key = cache_key(kind, key_parts)
    root = cache_dir()
    folder = root / kind
    path = folder / f"{key}{CACHE_SUFFIX}"
    why, is_dir = None, False
    if _folder(root, create=False, follow=True) and _folder(folder, create=False, follow=False):
        limit = CACHE_ENTRY_LIMIT
        if shape is not None and dtype is not None:
            limit = _HEADER_LIMIT + math.prod(shape) * np.dtype(dtype).itemsize
        found, why = _read_entry(path, kind, key, limit)
        if found is not None:
            why = _unexpected(found, shape, dtype, validate)
            if why is None:
                return found
        is_dir = why is not None and os.path.isdir(path) and not os.path.islink(path)
    # a miss or a bad entry: the folder must take the new entry, checked before the work
    _folder(root, create=True, follow=True)
    _folder(folder, create=True, follow=False)
    _probe_writable(folder)
    if why is not None:
        tail = ("not stored: a directory is in its place (remove it)" if is_dir
                else "the entry is replaced")
        print(f"note: {path}: bad cache entry ({why}); computed again, {tail}", file=sys.stderr)
    result = np.asarray(compute())
    if result.dtype == object or result.dtype.kind not in _CACHE_DTYPE_KINDS \
            or result.dtype.fields is not None:
        raise invalid("compute", f"returned a {result.dtype} array; only plain numeric arrays can "
                                 "be cached")
    wrong = _unexpected(result, shape, dtype, validate)
    if wrong is not None:
        raise invalid("compute", f"the {kind} result {wrong}")
    result = np.ascontiguousarray(result)
    if not is_dir:
        _store_entry(path, kind, key, result)
    return result
