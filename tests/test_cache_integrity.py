"""The Embree reference cache is never trusted blindly (issue 22, cvcts_eval/reference/cache.py).

Every entry carries its dtype, shape and the sha256 of its bytes, and is checked on load against
them and against what its caller expects (hard shadows: a uint8 0/1 mask of the G-buffer's shape,
0 where there is no geometry; soft shadows: float32 fractions, NaN exactly off geometry; primary
hits: float64 (H, W, 8) with valid face indices). A bad entry is traced again with one ``note:``
line on stderr and replaced; a link, FIFO or directory in an entry's place is never followed or
read. A cache folder that is a file, or cannot be created or written, is one error line (source
``CVCTS_CACHE_DIR``) before any tracing. Each check has its twin: a good entry is used without
tracing, and with the check switched off the bad entry gives a wrong answer.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from _scenes import scene

from cvcts_eval.cli import main
from cvcts_eval.errors import ArrayValidationError, CvctsError
from cvcts_eval.reference import cache as store
from cvcts_eval.reference import primary_rays as primary
from cvcts_eval.reference import shadow_rays as shadows

ROOT = Path(__file__).resolve().parents[1]
PLANE = {"primitive": "plane", "size": [40.0, 40.0]}


def _light(zenith_deg: float) -> dict:
    th = math.radians(zenith_deg)
    return {"type": "directional", "direction": [math.sin(th), math.cos(th), 0.0]}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CVCTS_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture
def no_hang():
    """A regression that blocks (reading a FIFO) fails within seconds instead of hanging."""
    def expire(signum, frame):
        raise TimeoutError("the cache blocked (a FIFO read?)")

    old = signal.signal(signal.SIGALRM, expire)
    signal.alarm(10)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def frame():
    """A sphere over a plane and a G-buffer of ground points (41 x 41), its first three rows
    without geometry (NaN), and the fresh hard shadows (some shadowed, some lit)."""
    sc = scene(light=_light(20.0), objects=[PLANE, {"primitive": "sphere",
                                                    "translate": [0, 1.5, 0]}])
    xs = np.arange(-2.0, 2.05, 0.1)
    x, z = np.meshgrid(xs, xs)
    pos = np.stack([x, np.zeros_like(x), z], axis=-1).astype(np.float32)
    pos[:3] = np.nan
    nrm = np.broadcast_to(np.float32([0, 1, 0]), pos.shape).copy()
    fresh = shadows.hard_shadows(sc, pos, nrm)
    assert 0 < fresh.sum() < fresh[3:].size   # both shadow and light
    return sc, pos, nrm, fresh


@pytest.fixture
def traces(monkeypatch):
    """The calls of the tracers behind the cached functions."""
    calls = []
    for module, name in ((shadows, "hard_shadows"), (shadows, "soft_shadows"),
                         (primary, "primary_hits")):
        real = getattr(module, name)

        def counted(*a, _real=real, _name=name, **k):
            calls.append(_name)
            return _real(*a, **k)
        monkeypatch.setattr(module, name, counted)
    return calls


def _entry(cache: Path, kind: str) -> Path:
    (path,) = (cache / kind).glob(f"*{store.CACHE_SUFFIX}")
    return path


def _split(path: Path) -> tuple[bytes, bytes]:
    data = path.read_bytes()
    end = data.index(b"\n") + 1
    return data[:end], data[end:]


def _header(path: Path) -> dict:
    return json.loads(_split(path)[0])


def _rewrite(path: Path, array) -> None:
    """A consistent entry (header and checksum recomputed) holding ``array``."""
    head = _header(path)
    path.unlink()
    store._store_entry(path, head["kind"], head["key"], np.ascontiguousarray(array))


def _with_data(path: Path, change) -> None:
    """The entry's data bytes changed by ``change``, its header (and checksum) left as written."""
    head, data = _split(path)
    path.write_bytes(head + change(data))


def _stored(path: Path) -> np.ndarray:
    """The entry's array as written, read with no check at all (what the old cache did)."""
    head = _header(path)
    data = _split(path)[1]
    n = math.prod(head["shape"]) * np.dtype(head["dtype"]).itemsize
    return np.frombuffer(data[:n], head["dtype"]).reshape(head["shape"])


def _hard(frame):
    sc, pos, nrm, _ = frame
    return shadows.hard_shadows_cached(sc, pos, nrm)


def _one_note(capsys, entry: Path, reason: str) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith(f"note: {entry}: bad cache entry (") and reason in err, err
    return err


def _checksum_off(monkeypatch) -> None:
    """The checksum check switched off: each entry's sha256 taken as whatever its data is."""
    real = store._entry_array

    def unchecked(buf, kind, key):
        end = buf.index(b"\n")
        head, data = json.loads(bytes(buf[:end])), bytes(buf[end + 1:])
        head["sha256"] = hashlib.sha256(data).hexdigest()
        return real(bytearray(json.dumps(head).encode() + b"\n" + data), kind, key)
    monkeypatch.setattr(store, "_entry_array", unchecked)


def _inverted(data: bytes) -> bytes:
    return bytes(1 - b for b in data)


def _one_byte_flipped(data: bytes) -> bytes:
    i = len(data) // 2
    return data[:i] + bytes([data[i] ^ 1]) + data[i + 1:]


# --------------------------------------------------------------------------------------------
# a good entry is used


def test_a_good_entry_is_used_without_tracing(cache, frame, traces, capsys):
    first = _hard(frame)
    again = _hard(frame)
    assert traces == ["hard_shadows"] and capsys.readouterr().err == ""
    np.testing.assert_array_equal(again, frame[3])
    assert again.dtype == np.uint8 and again.flags.writeable
    head = _header(_entry(cache, "hard_shadows"))
    assert head["version"] == store.CACHE_VERSION and head["shape"] == list(first.shape)
    assert head["dtype"] == "|u1" and len(head["sha256"]) == 64
    assert (len(_split(_entry(cache, "hard_shadows"))[0]) % 64) == 0   # data starts aligned


# --------------------------------------------------------------------------------------------
# bad entries are traced again, with one line, and replaced

DAMAGE = {
    # the bytes changed, the header not: the checksum catches it
    "inverted": (lambda p: _with_data(p, _inverted), "checksum mismatch"),
    "one byte flipped": (lambda p: _with_data(p, _one_byte_flipped), "checksum mismatch"),
    "truncated": (lambda p: p.write_bytes(p.read_bytes()[:-100]), "truncated"),
    "bytes appended": (lambda p: p.write_bytes(p.read_bytes() + b"\0" * 8), "bytes after"),
    "empty": (lambda p: p.write_bytes(b""), "no header line"),
    "header damaged": (lambda p: p.write_bytes(b"[" + p.read_bytes()[1:]), "not JSON"),
    "not an entry": (lambda p: p.write_bytes(b"\x93NUMPY\x01\x00v\x00{}\n"), "not JSON"),
    # consistent entries (checksum recomputed) that are not what the caller expects
    "7-filled": (lambda p: _rewrite(p, np.full((41, 41), 7, np.uint8)), "holds 7 in a 0/1"),
    "inverted, checksum recomputed": (lambda p: _rewrite(p, 1 - _stored(p)),
                                      "pixels without geometry as shadowed"),
    "wrong shape": (lambda p: _rewrite(p, _stored(p).reshape(-1)), "has shape (1681,)"),
    "rows missing": (lambda p: _rewrite(p, _stored(p)[:40]), "has shape (40, 41)"),
    "wrong dtype": (lambda p: _rewrite(p, _stored(p).astype(np.float32)), "holds float32"),
}


@pytest.mark.parametrize("case", DAMAGE)
def test_a_bad_entry_is_traced_again_and_replaced(cache, frame, traces, capsys, case):
    damage, reason = DAMAGE[case]
    _hard(frame)
    entry = _entry(cache, "hard_shadows")
    good = entry.read_bytes()
    damage(entry)
    assert entry.read_bytes() != good   # the damage is real
    capsys.readouterr()
    got = _hard(frame)
    _one_note(capsys, entry, reason)
    assert traces == ["hard_shadows"] * 2
    np.testing.assert_array_equal(got, frame[3])
    assert got.shape == frame[3].shape and got.dtype == np.uint8
    # replaced: used again without a word, byte for byte the first entry
    assert entry.read_bytes() == good
    _hard(frame)
    assert traces == ["hard_shadows"] * 2 and capsys.readouterr().err == ""


@pytest.mark.parametrize("case, off", [("7-filled", "_hard_validator"),
                                       ("inverted, checksum recomputed", "_hard_validator"),
                                       ("wrong shape", "_gbuffer_shape"),
                                       ("one byte flipped", "checksum")])
def test_without_its_check_the_bad_entry_gives_a_wrong_answer(cache, frame, traces, capsys,
                                                              monkeypatch, case, off):
    """The twin: the same entry with the check that catches it switched off is used as it is
    (wrong values, or the wrong shape that made a traceback downstream), silently."""
    damage, _ = DAMAGE[case]
    _hard(frame)
    damage(_entry(cache, "hard_shadows"))
    if off == "checksum":
        _checksum_off(monkeypatch)
    else:
        monkeypatch.setattr(shadows, off, lambda position: None)
    got = _hard(frame)
    assert traces == ["hard_shadows"] and capsys.readouterr().err == ""
    assert got.shape != frame[3].shape or not np.array_equal(got, frame[3])


def test_a_fifo_in_the_cache_is_never_read(cache, frame, traces, capsys, no_hang):
    _hard(frame)
    entry = _entry(cache, "hard_shadows")
    good = entry.read_bytes()
    entry.unlink()
    os.mkfifo(entry)
    got = _hard(frame)
    _one_note(capsys, entry, "a FIFO (named pipe), not a regular file")
    np.testing.assert_array_equal(got, frame[3])
    assert entry.is_file() and not entry.is_symlink() and entry.read_bytes() == good


def test_a_link_in_the_cache_is_never_followed(cache, frame, traces, capsys, tmp_path,
                                               no_hang):
    """Even a link to a sound copy of the entry is not followed; the link is replaced by a
    file, and what it named is left alone."""
    _hard(frame)
    entry = _entry(cache, "hard_shadows")
    elsewhere = tmp_path / "copy.cache"
    elsewhere.write_bytes(entry.read_bytes())
    entry.unlink()
    entry.symlink_to(elsewhere)
    got = _hard(frame)
    _one_note(capsys, entry, "a symbolic link")
    np.testing.assert_array_equal(got, frame[3])
    assert not entry.is_symlink() and entry.is_file()
    assert elsewhere.read_bytes() == entry.read_bytes()
    # a link to something that would block or never end
    for target in ("/dev/zero", "fifo"):
        if target == "fifo":
            target = tmp_path / "fifo"
            os.mkfifo(target)
        entry.unlink()
        entry.symlink_to(target)
        np.testing.assert_array_equal(_hard(frame), frame[3])
        _one_note(capsys, entry, "a symbolic link")


def test_a_directory_in_an_entrys_place_is_traced_around_and_left(cache, frame, traces, capsys):
    _hard(frame)
    entry = _entry(cache, "hard_shadows")
    entry.unlink()
    entry.mkdir()
    (entry / "keep").write_text("not the cache's")
    got = _hard(frame)
    assert "not stored: a directory is in its place" in _one_note(
        capsys, entry, "a directory, not a regular file")
    np.testing.assert_array_equal(got, frame[3])
    assert (entry / "keep").read_text() == "not the cache's"


def test_an_entry_of_another_key_or_version_is_bad(cache, traces, capsys):
    def compute(value):
        def f():
            traces.append(value)
            return np.full(4, value, np.float64)
        return f

    store.cached("demo", {"k": 1}, compute(1.0))
    store.cached("demo", {"k": 2}, compute(2.0))
    one = cache / "demo" / f"{store.cache_key('demo', {'k': 1})}{store.CACHE_SUFFIX}"
    two = cache / "demo" / f"{store.cache_key('demo', {'k': 2})}{store.CACHE_SUFFIX}"
    one.write_bytes(two.read_bytes())   # sound in itself, but key 2's
    capsys.readouterr()
    assert store.cached("demo", {"k": 1}, compute(1.0))[0] == 1.0
    _one_note(capsys, one, "names another entry")
    head, data = _split(two)
    doc = json.loads(head)
    doc["version"] = store.CACHE_VERSION - 1
    two.write_bytes(json.dumps(doc).encode() + b"\n" + data)
    assert store.cached("demo", {"k": 2}, compute(2.0))[0] == 2.0
    _one_note(capsys, two, f"format version {store.CACHE_VERSION - 1}")
    assert traces == [1.0, 2.0, 1.0, 2.0]


def test_the_cache_version_is_part_of_the_key_and_old_entries_are_misses(cache, monkeypatch,
                                                                         capsys):
    calls = []
    (cache / "demo").mkdir(parents=True)
    old = cache / "demo" / f"{store.cache_key('demo', {'k': 1})}.npy"   # a version-2 entry
    np.save(old, np.zeros(3))
    assert store.cached("demo", {"k": 1}, lambda: calls.append(1) or np.ones(3))[0] == 1.0
    assert calls == [1] and capsys.readouterr().err == ""   # a miss, not a bad entry
    key = store.cache_key("demo", {"k": 1})
    monkeypatch.setattr(store, "CACHE_VERSION", store.CACHE_VERSION + 1)
    assert store.cache_key("demo", {"k": 1}) != key


def test_soft_shadow_entries_are_checked(cache, frame, traces, capsys):
    sc, pos, nrm, _ = frame

    def soft():
        return shadows.soft_shadows_cached(sc, pos, nrm, aperture_deg=5.0, rays_per_pixel=4)

    fresh = soft()
    entry = _entry(cache, "soft_shadows")
    good = entry.read_bytes()
    assert soft() is not None and traces == ["soft_shadows"]   # the twin: used as it is
    cases = [(lambda a: np.where(np.isnan(a), a, np.float32(7.0)), "outside [0, 1]"),
             (lambda a: np.where(np.isnan(a), np.float32(0.0), a), "where there is no geometry"),
             (lambda a: np.where(np.isnan(a), a, np.float32(0.3)), "no multiple of 1/4"),
             (lambda a: a.astype(np.float64), "holds float64")]
    for change, reason in cases:
        _rewrite(entry, change(_stored(entry).copy()))
        capsys.readouterr()
        np.testing.assert_array_equal(soft(), fresh)
        _one_note(capsys, entry, reason)
        assert entry.read_bytes() == good
    assert traces == ["soft_shadows"] * (1 + len(cases))


def test_primary_hit_entries_are_checked(cache, frame, traces, capsys):
    sc = frame[0]
    # level with the ground: the upper rows see the sky (misses)
    camera = replace(sc.config.camera, position=(0.0, 1.0, 10.0), target=(0.0, 1.0, 0.0))

    def hits():
        return primary.primary_hits_cached(sc, camera, 24, 16)

    fresh = hits()
    entry = _entry(cache, "primary_hits")
    hits()
    assert traces == ["primary_hits"]   # the twin: used as it is
    packed = _stored(entry).copy()
    hit = packed[..., 7] >= 0
    assert hit.any() and (~hit).any()
    cases = []
    bad = packed.copy()
    bad[hit, 7] = 10**6
    cases.append((bad, "face indices"))
    bad = packed.copy()
    bad[hit, 3:6] *= 2.0
    cases.append((bad, "not unit vectors"))
    bad = packed.copy()
    bad[~hit, 0] = 1.0
    cases.append((bad, "misses without NaN"))
    cases.append((packed[:, :-1], "has shape (16, 23, 8)"))
    for array, reason in cases:
        _rewrite(entry, array)
        capsys.readouterr()
        got = hits()
        _one_note(capsys, entry, reason)
        for k in fresh:
            np.testing.assert_array_equal(got[k], fresh[k])
    assert traces == ["primary_hits"] * (1 + len(cases))


def test_a_compute_that_breaks_the_expectation_is_an_error_not_an_entry(cache):
    with pytest.raises(ArrayValidationError, match="has shape"):
        store.cached("demo", {"k": 1}, lambda: np.zeros(3, np.uint8), shape=(4,), dtype=np.uint8)
    with pytest.raises(ArrayValidationError, match="out of range"):
        store.cached("demo", {"k": 1}, lambda: np.zeros(4, np.uint8), shape=(4,), dtype=np.uint8,
                  validate=lambda a: "out of range")
    assert not list((cache / "demo").glob(f"*{store.CACHE_SUFFIX}"))


# --------------------------------------------------------------------------------------------
# the cache folder itself


def _refused(exc: CvctsError, words: str) -> None:
    assert exc.source == "CVCTS_CACHE_DIR" and words in exc.reason
    assert "\n" not in str(exc)


@pytest.mark.parametrize("layout, words", [
    ("file", "is a regular file, not a folder"),
    ("under a file", "is under a file"),
    ("kind is a file", "is a regular file, not a folder"),
    ("kind is a link", "is a symbolic link, not a folder"),
])
def test_a_cache_folder_that_is_no_folder_is_one_error_before_any_work(tmp_path, monkeypatch,
                                                                       layout, words):
    base = tmp_path / "c"
    if layout == "file":
        base.write_text("x")
        where = base
    elif layout == "under a file":
        base.write_text("x")
        where = base / "sub"
    else:
        where = base
        base.mkdir()
        if layout == "kind is a file":
            (base / "demo").write_text("x")
        else:
            (tmp_path / "elsewhere").mkdir()
            (base / "demo").symlink_to(tmp_path / "elsewhere")
    monkeypatch.setenv("CVCTS_CACHE_DIR", str(where))
    calls = []
    with pytest.raises(CvctsError) as info:
        store.cached("demo", {"k": 1}, lambda: calls.append(1) or np.ones(3))
    _refused(info.value, words)
    assert calls == []   # refused before the work
    if layout in ("file", "under a file"):
        with pytest.raises(CvctsError) as info:
            store.check_cache_dir()
        _refused(info.value, words)


def test_a_good_cache_folder_passes_and_is_made(tmp_path, monkeypatch):
    """The twin: a missing folder is created, a link to a folder (the user's) is taken."""
    monkeypatch.setenv("CVCTS_CACHE_DIR", str(tmp_path / "new" / "cache"))
    assert store.check_cache_dir() == tmp_path / "new" / "cache"
    assert (tmp_path / "new" / "cache").is_dir()
    assert list((tmp_path / "new" / "cache").iterdir()) == []   # the probe is gone
    (tmp_path / "link").symlink_to(tmp_path / "new" / "cache")
    monkeypatch.setenv("CVCTS_CACHE_DIR", str(tmp_path / "link"))
    assert store.cached("demo", {"k": 1}, lambda: np.ones(3))[0] == 1.0


_UNWRITABLE = """
import json, sys
import numpy as np
from cvcts_eval.errors import CvctsError
from cvcts_eval.reference import cache as store
calls = []
out = {}
out["hit"] = float(store.cached("demo", {"k": 1}, lambda: calls.append(1) or np.zeros(3))[0])
for name, call in (("miss", lambda: store.cached("demo", {"k": 2},
                                                 lambda: calls.append(2) or np.zeros(3))),
                   ("check", store.check_cache_dir)):
    try:
        call()
        out[name] = None
    except CvctsError as exc:
        out[name] = [exc.source, exc.reason, str(exc)]
out["calls"] = calls
print(json.dumps(out))
"""


def test_an_unwritable_cache_folder_is_one_error_before_any_work(tmp_path):
    """A read-only folder (mode 0o500) still serves its entries, but a miss is refused before
    its work, in one line. Root ignores modes, so as root the check runs without the
    capabilities that let it (setpriv; the /sys case below needs none)."""
    prefix = []
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("as root, and no setpriv to drop CAP_DAC_OVERRIDE")
        prefix = ["setpriv", "--bounding-set=-dac_override,-dac_read_search,-fowner", "--"]
    cache = tmp_path / "cache"
    env = {**os.environ, "CVCTS_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-c", "from cvcts_eval.reference import cache as store; "
                    "import numpy as np; store.cached('demo', {'k': 1}, lambda: np.ones(3))"],
                   env=env, check=True, timeout=60)
    try:
        for folder in (cache / "demo", cache):
            os.chmod(folder, 0o500)
        run = subprocess.run([*prefix, sys.executable, "-c", _UNWRITABLE], env=env, timeout=60,
                             capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        got = json.loads(run.stdout)
        assert got["hit"] == 1.0 and got["calls"] == []   # a hit needs no write
        for name in ("miss", "check"):
            source, reason, text = got[name]
            assert source == "CVCTS_CACHE_DIR" and "cannot write in the cache folder" in reason
            assert "\n" not in text
    finally:
        for folder in (cache, cache / "demo"):
            os.chmod(folder, 0o755)
    # the twin: the same folder writable again takes the miss
    run = subprocess.run([*prefix, sys.executable, "-c", _UNWRITABLE], env=env, timeout=60,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["miss"] is None


def _nobody_may_write(folder: str) -> bool:
    try:
        fd, name = tempfile.mkstemp(dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(name)
    return True


@pytest.mark.skipif(not os.path.isdir("/sys") or _nobody_may_write("/sys"),
                    reason="needs /sys, a folder no one (root included) may write")
def test_a_folder_even_root_cannot_write_is_one_error_before_any_work(monkeypatch):
    """The same refusal for root, who ignores modes: /sys takes no new files or folders."""
    monkeypatch.setenv("CVCTS_CACHE_DIR", "/sys")
    calls = []
    with pytest.raises(CvctsError) as info:
        store.cached("demo", {"k": 1}, lambda: calls.append(1) or np.ones(3))
    _refused(info.value, "cannot create the cache folder")
    with pytest.raises(CvctsError) as info:
        store.check_cache_dir()
    _refused(info.value, "cannot write in the cache folder")
    assert calls == []


# --------------------------------------------------------------------------------------------
# end to end: compare on a damaged cache


SMALL_BOX = ["render.width=64", "render.height=64", "timing.frames=1", "timing.warmup=0",
             "timing.repeats=1", "cvcts.cascade_resolution=64", "csm.resolution=512"]


def _compare(out: Path) -> list[str]:
    return ["compare", str(ROOT / "scenes" / "box_plane.toml"), "--out", str(out), "--quiet",
            "--soft-rays", "0", "--no-voxel-truth",
            *[a for s in SMALL_BOX for a in ("--set", s)]]


def _scores(out: Path) -> str:
    doc = json.loads((out / "metrics.json").read_text())
    return json.dumps({m: doc[m] for m in ("cvcts", "csm")}, sort_keys=True)


def test_compare_on_an_inverted_entry_retraces_and_scores_the_same(ctx, cache, tmp_path,
                                                                   capsys, monkeypatch):
    """The issue's case end to end: an inverted reference entry. Traced again (one note), the
    scores are the fresh ones; the twin, with the checksum check off, scores the inverted
    reference with exit 0 and not a word (what the cache did before)."""
    assert main(_compare(tmp_path / "a")) == 0
    entry = _entry(cache, "hard_shadows")
    good = entry.read_bytes()
    _with_data(entry, _inverted)
    capsys.readouterr()
    assert main(_compare(tmp_path / "b")) == 0
    _one_note(capsys, entry, "checksum mismatch")
    assert entry.read_bytes() == good
    np.testing.assert_array_equal(np.load(tmp_path / "a" / "shadow_reference.npy"),
                                  np.load(tmp_path / "b" / "shadow_reference.npy"))
    assert _scores(tmp_path / "a") == _scores(tmp_path / "b")

    _with_data(entry, _inverted)
    _checksum_off(monkeypatch)
    assert main(_compare(tmp_path / "c")) == 0
    assert "note:" not in capsys.readouterr().err
    assert _scores(tmp_path / "c") != _scores(tmp_path / "a")


def test_compare_with_the_cache_folder_a_file_is_one_line(ctx, tmp_path, monkeypatch, capsys):
    (tmp_path / "cachefile").write_text("x")
    monkeypatch.setenv("CVCTS_CACHE_DIR", str(tmp_path / "cachefile"))
    assert main(_compare(tmp_path / "out")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"error: CVCTS_CACHE_DIR: {tmp_path / 'cachefile'}: is a regular file")
    assert not (tmp_path / "out").exists()
