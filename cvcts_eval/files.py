"""Files the tool reads and folders it writes: bounded, checked, and owned.

Three promises (README, "What the tool promises about your files"):

- **Every file read is a regular file under a size limit**, checked before a byte is read
  (:func:`read_bytes`): a FIFO, a device, ``/dev/zero`` behind a link or a directory is one
  line, never a hang or an unbounded read.
- **Nothing is written through a link**: the files a command keeps in its own folder (records,
  run logs, the lock, the grid copy) must be regular files of that folder
  (:func:`check_own_file`); appends open with ``O_NOFOLLOW`` (:func:`open_append`).
- **``--out`` owns only what it made.** A folder this tool writes carries a marker file,
  ``.cvcts-eval.json``, naming the command and version that made it. :func:`claim_output`
  refuses, before any work, an ``--out`` that is or holds one of the command's inputs (or the
  current directory), a non-empty folder without the marker, and a folder another kind of command
  made. :func:`write_folder` writes a folder whole under a lock and swaps it in; the old folder
  is removed without following any link out of it.

Folders written before markers existed are recognised by their file names alone
(:data:`LEGACY_FILES`): a folder all of whose entries are files the command writes, holding its
signature file, is taken as that command's output. A folder holding anything else (a
``thesis.tex``) is never replaced.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import fnmatch
import json
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

from . import __version__
from .errors import ConfigError, CvctsError

try:
    import fcntl
except ImportError:   # pragma: no cover - not POSIX: no lock
    fcntl = None

__all__ = ["MARKER", "KINDS", "LIMITS", "read_bytes", "check_own_file", "check_own_files",
           "open_append", "write_all", "write_text_atomic", "claim_output", "make_folder",
           "stamp", "write_folder", "folder_lock", "read_marker", "mode_name", "os_reason"]

#: The marker file in every folder this tool writes.
MARKER = ".cvcts-eval.json"

#: The kind of folder each command writes. Commands of one kind may replace each other's folders
#: (``compare`` after ``render``); a folder of another kind is refused.
KINDS = {"render": "frame", "compare": "frame", "report": "report", "stress": "stress",
         "scaling": "scaling", "sweep": "sweep", "bench": "bench"}

#: Size limits (bytes) of each kind of file the tool reads. A file over its limit is refused
#: before it is read.
LIMITS = {
    "scene": 1 << 20,          # scene TOML (config.SCENE_MAX_BYTES)
    "grid": 1 << 20,           # a grid TOML
    "records": 1 << 30,        # records.jsonl: 20,000 records are ~100 MB
    "record_line": 4 << 20,    # one record line
    "run_log": 64 << 20,       # sweep_runs.jsonl
    "marker": 64 << 10,        # .cvcts-eval.json
}

#: The file names (fnmatch patterns) a command's folder held before markers existed, and the
#: files of which one must be there (its signature) for a folder to be recognised as such. The
#: signatures tell the kinds apart: a sweep always wrote grid.toml, a bench summary.csv, a frame
#: timings.json or metrics.json.
LEGACY_FILES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "frame": (("timings.json", "metrics.json"),
              ("*.npy", "*.png", "*.json", "records.jsonl", "records.csv")),
    "report": (("findings.json",), ("index.html", "index.md", "findings.json",
                                    "thesis_comparison.csv", "*.png", "gallery")),
    "stress": (("stress.json",), ("stress.json", "index.md", "*.png")),
    "scaling": (("scaling.json",), ("scaling.json", "scaling.png", "index.md")),
    "sweep": (("grid.toml", ".sweep.lock"),
              ("records.jsonl", "records.csv", "grid.toml", "sweep_runs.jsonl", "workers.json",
               ".sweep.lock", "images", ".*.tmp")),
    "bench": (("summary.csv",), ("records.jsonl", "records.csv", "summary.csv", ".*.tmp")),
}


def _fail(path, key: str, reason: str):
    raise CvctsError(path, key, reason)


def _size(n: int) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:g} {unit}"
    return f"{n} bytes"


def mode_name(mode: int) -> str:
    """What a ``st_mode`` is, as a phrase: "a directory", "a FIFO (named pipe)", ..."""
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a regular file" if stat.S_ISREG(mode) else "not a regular file"


def os_reason(exc: OSError) -> str:
    """The reason of an OS error, without its errno and file name."""
    return exc.strerror or type(exc).__name__


# ---------------------------------------------------------------------------------------------
# reading


def read_bytes(path, *, limit: int, what: str = "file", key: str = "-",
               missing_ok: bool = False) -> bytes | None:
    """The bytes of ``path``, a regular file (a link to one is followed) of at most ``limit``
    bytes, checked before reading. Anything else is one :class:`CvctsError` naming the file.

    ``missing_ok``: return None for a file that does not exist.
    """
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; fstat then refuses it
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        if missing_ok:
            return None
        _fail(path, key, f"no such {what}")
    except IsADirectoryError:
        _fail(path, key, f"is a directory, expected a {what}")
    except OSError as exc:
        _fail(path, key, f"cannot read the {what}: {os_reason(exc)}")
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            _fail(path, key, f"is {mode_name(st.st_mode)}, expected a {what} (a regular file)")
        if st.st_size > limit:
            _fail(path, key, f"is {_size(st.st_size)}, over the {_size(limit)} limit of a {what}")
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:   # it grew while we read
                _fail(path, key, f"grew past the {_size(limit)} limit of a {what} while read")
        return b"".join(chunks)
    except OSError as exc:
        _fail(path, key, f"cannot read the {what}: {os_reason(exc)}")
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------------------------
# a command's own files


def check_own_file(path, *, what: str = "file") -> bool:
    """True if ``path`` is a regular file, False if it does not exist; a link, a directory or
    anything else there is one :class:`CvctsError`: a command's own files are never written or
    truncated through a link, and a directory in their place is not theirs."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return False
    except NotADirectoryError:
        _fail(path, "-", "is under a file, not a folder")
    except OSError as exc:
        _fail(path, "-", f"cannot inspect the {what}: {os_reason(exc)}")
    if stat.S_ISLNK(st.st_mode):
        _fail(path, "-", f"is a symbolic link: the {what} must be a regular file of its folder "
                         f"(it is never written through a link)")
    if not stat.S_ISREG(st.st_mode):
        _fail(path, "-", f"is {mode_name(st.st_mode)}, expected the {what} (a regular file)")
    return True


def check_own_files(folder, names: Mapping[str, str], owner: str) -> None:
    """:func:`check_own_file` of each of ``names`` (file name -> what it is) in ``folder``, if
    the folder exists: before a command reads or writes any of them."""
    folder = Path(folder)
    if folder.is_dir():
        for name, what in names.items():
            check_own_file(folder / name, what=f"{owner}'s {what}")


def open_append(path, *, what: str = "file") -> int:
    """An ``O_APPEND`` descriptor of ``path`` (created if missing), never through a link."""
    check_own_file(path, what=what)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW
                     | getattr(os, "O_CLOEXEC", 0), 0o644)
    except OSError as exc:
        _fail(path, "-", f"cannot write the {what}: {os_reason(exc)}")
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):   # raced in between
        os.close(fd)
        _fail(path, "-", f"is {mode_name(st.st_mode)}, expected the {what}")
    return fd


def write_all(fd: int, data: bytes) -> None:
    """Write all of ``data`` to ``fd`` (a short write, on a full disk or a signal, goes on)."""
    written = os.write(fd, data)
    while written < len(data):
        written += os.write(fd, data[written:])


def write_text_atomic(path, text: str, *, what: str = "file") -> None:
    """Write ``text`` to a temporary beside ``path`` and rename it over ``path``. A link at
    ``path`` is refused (a rename would replace the link, not what it names, but a link there is
    not this folder's own file)."""
    path = Path(path)
    check_own_file(path, what=what)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)   # a stale one of a dead process with our pid (or a planted link)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
                     | getattr(os, "O_CLOEXEC", 0), 0o644)
        with open(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        _fail(path, "-", f"cannot write the {what}: {os_reason(exc)}")


# ---------------------------------------------------------------------------------------------
# output folders


def marker_text(command: str) -> str:
    """The marker of a folder ``command`` writes: made by, command, kind, version, UTC time."""
    doc = {"made_by": "cvcts-eval", "command": command, "kind": KINDS[command],
           "version": __version__,
           "utc_time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    return json.dumps(doc, indent=1) + "\n"


def read_marker(folder) -> dict | None:
    """The marker of ``folder``, or None when it has none (or one that is not a regular file,
    too large, or not this tool's)."""
    path = Path(folder) / MARKER
    try:
        st = os.lstat(path)
    except OSError:
        return None
    if not stat.S_ISREG(st.st_mode) or st.st_size > LIMITS["marker"]:
        return None
    try:
        doc = json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    if (not isinstance(doc, dict) or doc.get("made_by") != "cvcts-eval"
            or doc.get("kind") not in set(KINDS.values())
            or not isinstance(doc.get("command"), str)):
        return None
    return doc


def _legacy_kind(folder: Path, names: list[str]) -> str | None:
    """The kind whose pre-marker output ``folder`` (with entries ``names``) is, if exactly one
    kind's names and signature fit."""
    found = []
    for kind, (signatures, patterns) in LEGACY_FILES.items():
        signed = [n for n in signatures if n in names and (folder / n).is_file()
                  and not (folder / n).is_symlink()]
        if signed and all(any(fnmatch.fnmatchcase(n, p) for p in patterns) for n in names):
            found.append(kind)
    return found[0] if len(found) == 1 else None


def _resolved(path: Path) -> Path:
    try:
        return path.resolve()
    except (OSError, RuntimeError):   # a link loop: compare it as written
        return Path(os.path.abspath(path))


def _within(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def _check_out_path(out: Path) -> None:
    text = os.fspath(out)
    if "\0" in text:
        _fail("--out", "-", "holds a NUL byte")
    if len(os.fsencode(text)) > 3000:
        _fail("--out", "-", f"is {len(os.fsencode(text))} bytes long: name a shorter path")
    for part in out.parts:
        # the temporaries beside it add ".NAME.tmp-PID-XXXXXXXX"
        if len(os.fsencode(part)) > 200:
            _fail(out, "--out", f"has a name of {len(os.fsencode(part))} bytes: at most 200")


def _check_out_kind(out: Path) -> None:
    if out.is_symlink():
        _fail(out, "--out", "is a symbolic link: name the folder itself")
    # an existing file on the way: mkdir would fail after the work
    probe = out
    while True:
        if os.path.lexists(probe):
            if not probe.is_dir():
                if probe == out:
                    _fail(out, "--out", "exists and is not a folder")
                _fail(out, "--out", f"is under {probe}, which is not a folder")
            break
        if probe.parent == probe:
            break
        probe = probe.parent


def claim_output(out, command: str, inputs: Iterable = ()) -> Path:
    """Check ``out`` for ``command`` before any work; return it as a Path.

    Refused (one :class:`CvctsError`, exit status 2):

    - an empty path, a path under a file, a file, a symbolic link, a name too long;
    - an ``out`` that is, or holds, one of ``inputs`` (files or folders the command reads), the
      current directory, or the filesystem root;
    - a non-empty folder this tool did not make (no marker, and not recognised by
      :data:`LEGACY_FILES`), or one another kind of command made.
    """
    kind = KINDS[command]
    if not os.fspath(out).strip():
        _fail("--out", "-", "is empty: name the output folder")
    out = Path(out)
    _check_out_path(out)
    where = _resolved(out)
    if where.parent == where:
        _fail(out, "--out", "is the filesystem root")
    cwd = _resolved(Path.cwd())
    if _within(cwd, where):
        _fail(out, "--out", "is (or holds) the current directory: name a folder of its own")
    for item in inputs:
        if item is None:
            continue
        item = Path(item)
        if not os.path.lexists(item):
            continue
        for candidate in {Path(os.path.abspath(item)), _resolved(item)}:
            if _within(candidate, where):
                what = "is" if candidate == where else "holds"
                _fail(out, "--out", f"{what} the input {item}: writing there would destroy it")
    _check_out_kind(out)
    if out.is_dir():
        try:
            names = sorted(os.listdir(out))
        except OSError as exc:
            _fail(out, "--out", f"cannot list the folder: {os_reason(exc)}")
        if names:
            marker = read_marker(out)
            if marker is None:
                legacy = _legacy_kind(out, names)
                if legacy is None:
                    _fail(out, "--out", f"is a folder cvcts-eval did not make (it has no "
                                        f"{MARKER}): name a new or empty folder")
                if legacy != kind:
                    _fail(out, "--out", f"holds the output of a '{legacy}' command; "
                                        f"'{command}' writes a {kind} folder: name another")
            elif marker["kind"] != kind:
                _fail(out, "--out", f"holds the output of 'cvcts-eval {marker['command']}' (a "
                                    f"{marker['kind']} folder); '{command}' writes a {kind} "
                                    f"folder: name another")
    return out


def make_folder(out: Path) -> bool:
    """Create ``out`` (and its parents) for a command that adds to it; True if this call made
    it. A folder that cannot be made is one :class:`CvctsError`."""
    created = not os.path.lexists(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _fail(out, "--out", f"cannot create the folder: {os_reason(exc)}")
    return created


def stamp(folder, command: str) -> None:
    """Write ``folder``'s marker if it has none (an appended-to folder, claimed first)."""
    path = Path(folder) / MARKER
    if read_marker(folder) is None:
        write_text_atomic(path, marker_text(command), what="marker")


class folder_lock:
    """An exclusive flock for the length of a ``with`` block (freed by a kill).

    On the folder itself by default, waiting for the holder: the lock a command takes to swap a
    folder in whole. With ``name``, on that file inside the folder (created, never opened through
    a link nor as a FIFO: :func:`check_own_file`); with ``wait=False`` a held lock is at once one
    :class:`ConfigError` saying ``busy`` (a sweep: a second driver of one folder would run the
    same points). :meth:`remove` deletes the lock file while it is held.
    """

    def __init__(self, folder: Path, *, name: str | None = None, wait: bool = True,
                 what: str = "lock file", busy: str = "another command holds this folder's lock"):
        self.folder = Path(folder)
        self.path = self.folder / name if name else self.folder
        self.wait, self.what, self.busy = wait, what, busy
        self.fd = None

    def _open(self) -> int:
        if self.path == self.folder:
            return os.open(self.folder, os.O_RDONLY | os.O_DIRECTORY)
        check_own_file(self.path, what=self.what)
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK
                         | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as exc:
            raise CvctsError(self.path, "-", f"cannot open the {self.what}: "
                                             f"{exc.strerror or exc}") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):   # raced in after the check
            os.close(fd)
            raise CvctsError(self.path, "-", f"is not a regular file, expected the {self.what}")
        return fd

    def __enter__(self):
        if fcntl is None:   # pragma: no cover - not POSIX: no lock
            return self
        self.fd = self._open()
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | (0 if self.wait else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(self.fd)
            self.fd = None
            raise ConfigError(self.folder, "-", self.busy) from None
        return self

    def remove(self) -> None:
        """Delete the lock file while it is held (a folder this call made and leaves again)."""
        if self.path != self.folder:
            with contextlib.suppress(OSError):
                os.unlink(self.path)

    def __exit__(self, *exc):
        if self.fd is not None:
            os.close(self.fd)   # closing releases the lock
            self.fd = None
        return False


def _remove_stale_temporaries(out: Path) -> None:
    """Remove the ``.NAME.tmp-PID-*`` and ``.NAME.old-PID-*`` folders of runs that are gone."""
    pattern = re.compile(rf"^\.{re.escape(out.name)}\.(?:tmp|old)-(\d+)-")
    for entry in out.parent.iterdir():
        m = pattern.match(entry.name)
        if m is None or entry.is_symlink() or not entry.is_dir():
            continue
        try:
            os.kill(int(m.group(1)), 0)
            continue              # its run is alive: it is writing there
        except ProcessLookupError:
            shutil.rmtree(entry, ignore_errors=True)
        except PermissionError:
            continue              # alive, another user's


def write_folder(out, writers: Mapping[str, Callable[[Path], object]], command: str,
                 inputs: Iterable = ()) -> list[str]:
    """Write every file into a temporary folder beside ``out``, then swap it in for ``out``
    whole: the old folder is renamed away, the new one in, the old one removed (without
    following a link out of it), so a reader never sees files of two runs mixed.

    ``writers`` maps file names (``gallery/x/y.png`` makes its folders) to ``f(path)``. The
    folder gets its marker. If any writer fails, ``out`` does not change. The swap holds a lock
    on the parent folder, so two runs into one folder take turns (the later one's folder wins
    whole), and checks ``out`` again under it; temporaries of killed runs are removed then.
    Returns the names written (the marker not included).
    """
    out = claim_output(out, command, inputs)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-{os.getpid()}-", dir=out.parent))
    except OSError as exc:
        _fail(out, "--out", f"cannot create the folder: {os_reason(exc)}")
    try:
        for name, write in writers.items():
            target = tmp / name
            target.parent.mkdir(parents=True, exist_ok=True)
            write(target)
        (tmp / MARKER).write_text(marker_text(command), encoding="utf-8")
        with folder_lock(out.parent):
            _remove_stale_temporaries(out)
            claim_output(out, command, inputs)   # again: another run may have made it meanwhile
            old = None
            if os.path.lexists(out):
                old = out.parent / f".{out.name}.old-{os.getpid()}-{tmp.name.rsplit('-', 1)[-1]}"
                os.rename(out, old)
            try:
                os.rename(tmp, out)
            except OSError:
                if old is not None:
                    os.rename(old, out)
                raise
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)   # never follows links (fd-based)
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS,
                         errno.EBUSY, errno.ENAMETOOLONG):
            _fail(out, "--out", f"cannot write the folder: {os_reason(exc)}")
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return list(writers)
