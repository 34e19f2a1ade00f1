"""Issue 22 for ``sweep`` and ``bench``: what a hostile user found, each with its twin.

Every refusal goes through the command line (``cvcts_eval.cli.main`` in this process, or a
subprocess with a timeout where a regression would hang: a FIFO, ``/dev/zero``, a port that
accepts and never answers): exit status 2, exactly one line on stderr, ``error: FILE: KEY:
reason``, and nothing changed on disk. Each twin (the good input beside it) works.

- budgets: a grid's points are counted from its lists' lengths before anything is expanded
  (:data:`cvcts_eval.sweep.grid.MAX_POINTS`, times the scenes), a dry run too; ``bench``'s ``--sweep``
  product likewise (:data:`cvcts_eval.bench.MAX_SETTINGS`); a grid file is a regular file of at
  most 1 MiB;
- ``--scheduler``: its form is checked before connecting, and the scheduler must answer within
  Dask's ``distributed.comm.timeouts.connect`` (2 s here), leaving no folder and no lock;
- the sweep folder: ``--out`` may not be or hold a scene, a mesh or the grid, nor be a folder this
  tool did not make; its own files must be regular files of it (a link out of it, a FIFO, a
  directory, a link to ``/dev/zero`` are refused before anything is read, truncated or written).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from cvcts_eval import bench, files, sweep
from cvcts_eval.cli import main
from cvcts_eval.errors import ConfigError
from cvcts_eval.sweep import grid as sweep_grid
from test_sweep import (BOX_SCENE, SMALL, TESTS, fake, grid_file, lines_of,  # noqa: F401
                        scene, write)

ROOT = Path(__file__).resolve().parents[1]
BOX_PLANE = ROOT / "scenes" / "box_plane.toml"

#: ``python -c DRIVER sweep ...``: the command line with the fake points module (no GL).
DRIVER = """\
import sys
sys.path.insert(0, {tests!r})
import _sweep_fake_points as fake
from cvcts_eval.cli import main
from cvcts_eval.sweep import plan
plan.points_module = lambda: fake
sys.exit(main(sys.argv[1:]))
"""


def _main(capsys, *argv) -> tuple[int, str, str]:
    status = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def _sub(*argv, env=None, timeout=60) -> tuple[int, str, str, float]:
    """The command line in a subprocess (fake points), killed after ``timeout`` seconds."""
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-c", DRIVER.format(tests=str(TESTS)),
                           *[str(a) for a in argv]], capture_output=True, text=True,
                          cwd=ROOT, env={**os.environ, **(env or {})}, timeout=timeout)
    return done.returncode, done.stdout, done.stderr, time.monotonic() - started


def _one_line(status: int, err: str, *parts: str) -> str:
    """The refusal: status 2, one ``error:`` line holding every one of ``parts``."""
    assert status == 2, err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    assert "Traceback" not in err
    for part in parts:
        assert part in err, err
    return err


def _snapshot(folder: Path) -> dict:
    """Every entry under ``folder`` (links not followed) with its bytes or link target."""
    out = {}
    for root, dirs, names in os.walk(folder):
        for name in dirs + names:
            path = Path(root) / name
            if path.is_symlink():
                out[str(path)] = ("link", os.readlink(path))
            elif path.is_file():
                out[str(path)] = ("file", path.read_bytes())
            else:
                out[str(path)] = ("other", path.is_dir())
    return out


def _values(n: int, first: int = 16) -> str:
    return "[" + ", ".join(str(first + i) for i in range(n)) + "]"


# --------------------------------------------------------------------------------------------
# 1 and 4: budgets, counted before anything is expanded (a dry run too)


MILLION = f"""\
name = "million"
[cvcts]
cascade_resolution = {_values(100)}
cascade_count = {_values(100, 1)}
"render.width" = {_values(10, 64)}
"render.height" = {_values(10, 64)}
"""


@pytest.mark.parametrize("dry_run", [True, False])
def test_a_grid_of_a_million_points_is_refused_at_once(tmp_path, scene, fake, capsys,
                                                        dry_run):
    """A 10^6-point grid ran for minutes and took 1.6 GB, even with --dry-run: now it is
    counted from its lists' lengths and refused with the count, in well under a second."""
    path, out = grid_file(tmp_path, MILLION), tmp_path / "out"
    started = time.monotonic()
    status, _, err = _main(capsys, "sweep", scene, "--grid", path, "--out", out,
                           *(["--dry-run"] if dry_run else []))
    assert time.monotonic() - started < 5
    _one_line(status, err, f"error: {path}: cvcts: ", "1,000,000 points", "100 x 100 x 10 x 10",
              f"limit of {sweep.MAX_POINTS:,} points")
    assert not out.exists() and fake.RUN == []


@pytest.mark.parametrize("dry_run", [True, False])
def test_a_grid_at_the_limit_runs_and_one_point_more_is_refused(tmp_path, scene, fake, capsys,
                                                                monkeypatch, dry_run):
    monkeypatch.setattr(sweep_grid, "MAX_POINTS", 12)
    at_limit = 'name = "g"\nprotocol = "quick"\n[cvcts]\ncascade_count = [1, 2, 3]\n' \
               '"render.width" = [16, 24, 32, 40]\n'
    flag = ["--dry-run"] if dry_run else []
    out = tmp_path / "out"
    status, stdout, err = _main(capsys, "sweep", scene, "--grid", grid_file(tmp_path, at_limit),
                                "--out", out, *flag)
    assert (status, err) == (0, "")
    assert stdout.splitlines()[-1].startswith("12 points: ")
    assert out.exists() != dry_run
    over = grid_file(tmp_path, at_limit + '[presets.one]\nmethod = "csm"\n', "over.toml")
    status, _, err = _main(capsys, "sweep", scene, "--grid", over, "--out", tmp_path / "o2",
                           *flag)
    _one_line(status, err, f"error: {over}: presets: ", "13 points", "limit of 12 points")
    assert not (tmp_path / "o2").exists()


def test_the_scenes_multiply_the_points(tmp_path, scene, fake, capsys, monkeypatch):
    monkeypatch.setattr(sweep_grid, "MAX_POINTS", 12)
    path = grid_file(tmp_path, 'name = "seven"\n[cvcts]\ncascade_count = [1, 2, 3, 4, 5, 6, 7]\n')
    status, _, err = _main(capsys, "sweep", scene, "--grid", path, "--out", tmp_path / "one",
                           "--dry-run")
    assert status == 0, err
    status, _, err = _main(capsys, "sweep", scene, scene, "--grid", path, "--out",
                           tmp_path / "two", "--dry-run")
    _one_line(status, err, "error: sweep: SCENE: ", "2 scenes x 7 points", "make 14 points")


def test_a_list_of_a_hundred_thousand_values_is_refused_quickly(tmp_path, capsys, scene, fake):
    """Each value was compared with every earlier one (10^10 comparisons here): now the list is
    counted first, and its values are checked for repeats in one pass."""
    path = grid_file(tmp_path, f'name = "long"\n[cvcts]\ncone_aperture_deg = '
                               f'{_values(100_000)}\n')
    started = time.monotonic()
    status, _, err = _main(capsys, "sweep", scene, "--grid", path, "--out", tmp_path / "out",
                           "--dry-run")
    assert time.monotonic() - started < 5
    _one_line(status, err, "cvcts: ", "100,000 points", "limit of 10,000")


def test_ten_thousand_values_are_checked_for_repeats_in_one_pass(tmp_path):
    """The twin: a list at the limit parses quickly; a repeat at its end is still found, with
    1 and 1.0 the same value and true not 1."""
    values = [f"{1 + i / 10_000}" for i in range(10_000)]
    started = time.monotonic()
    grid = sweep.load_grid(grid_file(tmp_path, f'name = "g"\n[cvcts]\ncone_aperture_deg = '
                                               f'[{", ".join(values)}]\n'))
    assert grid.point_count() == 10_000 and time.monotonic() - started < 5
    repeat = grid_file(tmp_path, f'name = "g"\n[cvcts]\ncone_aperture_deg = '
                                 f'[{", ".join(values[:-1])}, 1]\n', "repeat.toml")
    with pytest.raises(ConfigError, match="lists the value 1 twice"):
        sweep.load_grid(repeat)
    mixed = grid_file(tmp_path, 'name = "g"\n[csm]\n"render.width" = [1, true, "1", [1]]\n',
                      "mixed.toml")
    assert sweep.load_grid(mixed).point_count() == 4


def test_a_bench_sweep_of_a_million_settings_is_refused_at_once(tmp_path, capsys):
    out = tmp_path / "out"
    started = time.monotonic()
    status, _, err = _main(capsys, "bench", BOX_PLANE, "--out", out,
                           "--sweep", "cvcts.cascade_resolution=" + ",".join(
                               str(i) for i in range(1000)),
                           "--sweep", "render.width=" + ",".join(str(i) for i in range(1000)))
    assert time.monotonic() - started < 5
    _one_line(status, err, "error: --sweep: -: ", "1,000 x 1,000 = 1,000,000 settings",
              f"limit of {bench.MAX_SETTINGS:,}")
    assert not out.exists()


def test_a_bench_sweep_at_the_limit_is_made():
    values = ",".join(str(i) for i in range(bench.MAX_SETTINGS // 10))
    combos = bench.sweep_settings([f"cvcts.cone_aperture_deg={values}",
                                   "render.width=" + ",".join(str(i) for i in range(10))])
    assert len(combos) == bench.MAX_SETTINGS == bench.count_settings(
        [f"render.width={values}", "render.height=" + ",".join(str(i) for i in range(10))])


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "fifo"
    os.mkfifo(path)
    return path


def _grid_kinds(tmp_path, kind) -> Path:
    path = tmp_path / "g.toml"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "dev-zero":
        path.symlink_to("/dev/zero")
    elif kind == "directory":
        path.mkdir()
    elif kind == "huge":
        with open(path, "wb") as fh:
            fh.truncate(3 << 30)   # sparse: 3 GiB of nothing, on no disk
    elif kind == "not-utf8":
        path.write_bytes(b'name = "\xff"\n[csm]\n')
    elif kind == "nested":
        path.write_text('name = "g"\n[csm]\n"render.width" = ' + "[" * 600 + "]" * 600 + "\n")
    return path


@pytest.mark.parametrize("kind,reason", [
    ("fifo", "is a FIFO (named pipe), expected a grid file"),
    ("dev-zero", "is a device, expected a grid file"),
    ("directory", "is a directory, expected a grid file"),
    ("huge", "is 3 GiB, over the 1 MiB limit of a grid file"),
    ("not-utf8", "is not UTF-8 text (byte 8)"),
    ("nested", "nests arrays or tables too deeply"),
])
def test_a_grid_that_is_no_small_regular_file_is_one_line(tmp_path, kind, reason):
    """A 3 GB grid file ended in MemoryError; a FIFO or /dev/zero would wait or read for ever.
    In a subprocess: a regression fails in seconds instead of hanging the suite."""
    path = _grid_kinds(tmp_path, kind)
    status, _, err, seconds = _sub("sweep", BOX_PLANE, "--grid", path, "--out", tmp_path / "out",
                                   "--dry-run", timeout=60)
    _one_line(status, err, f"error: {path}: -: {reason}")
    assert seconds < 30 and not (tmp_path / "out").exists()


def test_a_grid_behind_a_link_is_read(tmp_path, scene, fake, capsys):
    """The twin: a regular grid file, and a link to one (inputs may be links), are read."""
    real = grid_file(tmp_path, SMALL, "real.toml")
    link = tmp_path / "link.toml"
    link.symlink_to(real)
    for path in (real, link):
        status, stdout, err = _main(capsys, "sweep", scene, "--grid", path, "--out",
                                    tmp_path / "out", "--dry-run")
        assert (status, err) == (0, "") and "5 points: 5 to run" in stdout


# --------------------------------------------------------------------------------------------
# 2: a scheduler that is no address, or does not answer


@contextlib.contextmanager
def _server(answer: bytes | None = None):
    """A TCP server in a thread on a free port: it accepts every connection and then says
    nothing (``answer`` None) or sends ``answer`` and closes. Yields (port, connections)."""
    srv = socket.create_server(("127.0.0.1", 0))
    srv.settimeout(0.1)
    accepted, stop = [], threading.Event()

    def serve():
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            accepted.append(conn)
            if answer is not None:
                with contextlib.suppress(OSError):
                    conn.sendall(answer)
                    conn.shutdown(socket.SHUT_RDWR)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield srv.getsockname()[1], accepted
    finally:
        stop.set()
        thread.join(5)
        for conn in accepted:
            conn.close()
        srv.close()


DASK_2S = {"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}


def _dask_sweep(tmp_path, scene_path, scheduler, out=None):
    path = grid_file(tmp_path, SMALL)
    return _sub("sweep", scene_path, "--grid", path, "--out", out or tmp_path / "out",
                "--executor", "dask", "--scheduler", scheduler, "--images", "none",
                env=DASK_2S, timeout=90)


@pytest.mark.parametrize("form", ["tcp://127.0.0.1:{port}", "127.0.0.1:{port}"])
def test_a_port_that_accepts_and_never_answers_is_one_line_in_seconds(tmp_path, scene, form):
    """It hung for 400 s and more, without a word, and left .sweep.lock behind: now the
    scheduler has Dask's connect timeout (2 s here) to answer, and the folder this call made is
    gone again."""
    pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    with _server() as (port, accepted):
        status, _, err, seconds = _dask_sweep(tmp_path, scene, form.format(port=port))
        assert accepted   # it did accept: the case that hung
    _one_line(status, err, "error: --scheduler: ", "no Dask scheduler answered within 2 s")
    assert seconds < 30
    assert not (tmp_path / "out").exists()


def test_a_sweep_folder_is_left_as_it_was_by_a_silent_scheduler(tmp_path, scene, fake,
                                                                  capsys):
    pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    out = tmp_path / "out"
    assert main(["sweep", str(scene), "--grid", str(grid_file(tmp_path, SMALL)), "--out",
                 str(out), "--images", "none"]) == 0
    capsys.readouterr()
    (out / "records.jsonl").write_bytes(b"".join(
        line + b"\n" for line in (out / "records.jsonl").read_bytes().splitlines()[:2]))
    before = _snapshot(out)
    with _server() as (port, _):
        status, _, err, _ = _dask_sweep(tmp_path, scene, f"tcp://127.0.0.1:{port}", out)
    _one_line(status, err, "no Dask scheduler answered")
    assert _snapshot(out) == before


def test_a_port_that_answers_garbage_is_one_line(tmp_path, scene):
    """An HTTP server's reply read as a Dask frame asked for an array of 3 EiB."""
    pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    with _server(b"HTTP/1.1 400 Bad Request\r\n\r\n") as (port, _):
        status, _, err, seconds = _dask_sweep(tmp_path, scene, f"tcp://127.0.0.1:{port}")
    _one_line(status, err, "error: --scheduler: ")
    assert seconds < 30 and not (tmp_path / "out").exists()


@pytest.mark.parametrize("address,reason", [
    ("not an address", "is not a scheduler address"),
    ("tcp://127.0.0.1", "expected HOST:PORT"),
    ("tcp://127.0.0.1:99999", "a port is 1 to 65535"),
    ("gopher://host:70", "has the scheme gopher://"),
    ("tcp://a b:1", "is not a scheduler address"),
    ("", "is not a scheduler address"),
])
def test_a_scheduler_that_is_no_address_is_one_line(tmp_path, scene, address, reason):
    """'not an address' printed its line, then a Client.__del__ traceback after a 60 s wait:
    now the form is checked before any connection, and no Client is made."""
    pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    status, _, err, seconds = _dask_sweep(tmp_path, scene, address)
    _one_line(status, err, "error: --scheduler: ", reason)
    assert "Exception ignored" not in err and seconds < 20
    assert not (tmp_path / "out").exists()


def test_a_scheduler_address_on_two_lines_is_shown_on_one(tmp_path, scene, fake, capsys):
    pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    status, _, err = _main(capsys, "sweep", scene, "--grid", grid_file(tmp_path, SMALL),
                           "--out", tmp_path / "out", "--executor", "dask", "--scheduler",
                           "tcp://a:1\nerror: forged")
    _one_line(status, err, "'tcp://a:1\\nerror: forged'")


@pytest.mark.parametrize("given,address", [
    ("tcp://127.0.0.1:8786", "tcp://127.0.0.1:8786"), ("127.0.0.1:8786", "tcp://127.0.0.1:8786"),
    ("node-3.cluster:1", "tcp://node-3.cluster:1"), ("tcp://[::1]:8786", "tcp://[::1]:8786"),
    ("tls://sched:8786", "tls://sched:8786"),
    ("inproc://10.0.0.1/123/4", "inproc://10.0.0.1/123/4"),
])
def test_scheduler_addresses_dask_takes(given, address):
    pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    assert sweep.check_scheduler_address(given) == address


def test_a_scheduler_that_answers_runs_the_sweep(tmp_path, scene, monkeypatch):
    """The twin of the silent port: a real scheduler, given as host:port, answers within the
    same 2 s; the driver (another process) runs every point on its worker."""
    distributed = pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS),
                                                      os.environ.get("PYTHONPATH", "")]))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=50) as cluster:
        address = cluster.scheduler_address.removeprefix("tcp://")
        status, stdout, err, _ = _dask_sweep(tmp_path, scene, address)
    assert status == 0, err
    assert "5 points: 5 done" in stdout
    assert len(lines_of(tmp_path / "out" / "records.jsonl")) == 5
    assert files.read_marker(tmp_path / "out")["command"] == "sweep"


def test_the_connect_timeout_is_dasks_and_must_be_a_duration(monkeypatch):
    dask_config = pytest.importorskip("dask.config")
    with dask_config.set({"distributed.comm.timeouts.connect": "7s"}):
        assert sweep.connect_timeout() == 7.0
    with dask_config.set({"distributed.comm.timeouts.connect": "soon"}):
        with pytest.raises(ConfigError, match="must be a duration"):
            sweep.connect_timeout()


# --------------------------------------------------------------------------------------------
# 3 (a): --out is claimed before any work


def test_out_holding_the_scene_is_refused(tmp_path, fake, capsys):
    """``sweep SCENE --out scenes/`` would have written records among the scene files."""
    folder = tmp_path / "scenes"
    folder.mkdir()
    scene_path = write(folder / "boxes.toml", BOX_SCENE.format(extra=""))
    grid = grid_file(tmp_path, SMALL)
    before = _snapshot(folder)
    status, _, err = _main(capsys, "sweep", scene_path, "--grid", grid, "--out", folder)
    _one_line(status, err, f"error: {folder}: --out: holds the input {scene_path}")
    assert _snapshot(folder) == before and fake.RUN == []
    status, _, err = _main(capsys, "sweep", scene_path, "--grid", grid, "--out", tmp_path,
                           "--dry-run")
    _one_line(status, err, f"error: {tmp_path}: --out: holds the input")
    # the twin: a folder of its own beside them
    status, _, err = _main(capsys, "sweep", scene_path, "--grid", grid, "--out",
                           folder / "sweep")
    assert (status, err) == (0, "")
    assert files.read_marker(folder / "sweep")["kind"] == "sweep"


def test_out_holding_a_mesh_or_the_grid_is_refused(tmp_path, scene_dir, fake, capsys):
    text = (ROOT / "scenes" / "dragon_plane.toml").read_text()
    scene_path = scene_dir / "dragon.toml"
    scene_path.write_text(text)
    grids = tmp_path / "grids"
    grids.mkdir()
    grid = grid_file(grids, 'name = "g"\n[csm]\n')
    status, _, err = _main(capsys, "sweep", scene_path, "--grid", grid, "--out",
                           scene_dir / "meshes")
    _one_line(status, err, "--out: holds the input", "stanford_dragon_19k.ply")
    status, _, err = _main(capsys, "sweep", scene_path, "--grid", grid, "--out", grids)
    _one_line(status, err, f"error: {grids}: --out: holds the input {grid}")
    status, _, err = _main(capsys, "sweep", scene_path, "--grid", grid, "--out",
                           scene_dir / "meshes" / "run", "--dry-run")
    assert status == 0, err


def test_out_holding_a_mesh_named_by_set_is_refused(tmp_path, scene_dir, fake, capsys):
    """A mesh named by ``--set`` (or [fixed], or a grid's list) is an input too."""
    scene_path = scene_dir / "dragon.toml"
    scene_path.write_text((ROOT / "scenes" / "dragon_plane.toml").read_text())
    out = tmp_path / "out"
    grid = grid_file(tmp_path, 'name = "g"\n[csm]\n')
    assert main(["sweep", str(scene_path), "--grid", str(grid), "--out", str(out)]) == 0
    shutil.copy(scene_dir / "meshes" / "stanford_dragon_19k.ply", out / "other.ply")
    capsys.readouterr()
    status, _, err = _main(capsys, "sweep", scene_path, "--grid", grid, "--out", out, "--set",
                           f"objects.0.mesh={str(out / 'other.ply')!r}")
    _one_line(status, err, f"--out: holds the input {out / 'other.ply'}")


def test_a_folder_the_tool_did_not_make_is_refused(tmp_path, scene, fake, capsys):
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "thesis.tex").write_text("\\chapter{Results}\n")
    before = _snapshot(out)
    status, _, err = _main(capsys, "sweep", scene, "--grid", grid_file(tmp_path, SMALL),
                           "--out", out)
    _one_line(status, err, f"error: {out}: --out: is a folder cvcts-eval did not make")
    assert _snapshot(out) == before


def test_a_sweep_folder_made_before_markers_is_taken_and_stamped(tmp_path, scene, fake,
                                                                 capsys):
    """The twin: a pre-marker sweep folder (recognised by its file names) is added to, and gets
    its marker."""
    path, out = grid_file(tmp_path, SMALL), tmp_path / "out"
    assert main(["sweep", str(scene), "--grid", str(path), "--out", str(out)]) == 0
    (out / files.MARKER).unlink()
    capsys.readouterr()
    status, stdout, err = _main(capsys, "sweep", scene, "--grid", path, "--out", out)
    assert (status, err) == (0, "") and "5 skipped" in stdout
    assert files.read_marker(out)["command"] == "sweep"


def test_a_bench_folder_is_not_a_sweep_folder(tmp_path, scene, fake, capsys):
    out = tmp_path / "out"
    out.mkdir()
    files.stamp(out, "bench")
    status, _, err = _main(capsys, "sweep", scene, "--grid", grid_file(tmp_path, SMALL),
                           "--out", out)
    _one_line(status, err, "holds the output of 'cvcts-eval bench'")
    status, _, err = _main(capsys, "bench", scene, "--out", tmp_path)
    _one_line(status, err, f"error: {tmp_path}: --out: holds the input {scene}")


# --------------------------------------------------------------------------------------------
# 3 (b, c, d): the folder's own files


@pytest.fixture
def swept(tmp_path, scene, fake, capsys):
    """A finished sweep folder, and the command that reruns it (with one more point to run)."""
    out = tmp_path / "out"
    assert main(["sweep", str(scene), "--grid", str(grid_file(tmp_path, SMALL)), "--out",
                 str(out), "--images", "first"]) == 0
    capsys.readouterr()
    more = grid_file(tmp_path, SMALL.replace("[512]", "[512, 1024]"), "more.toml")
    fake.RUN.clear()
    return out, ["sweep", str(scene), "--grid", str(more), "--out", str(out)]


def _outside(tmp_path) -> Path:
    """A file outside the folder ending in a partial line: the tail repair would cut it."""
    victim = tmp_path / "elsewhere" / "thesis.jsonl"
    victim.parent.mkdir()
    victim.write_bytes(b'{"record_id": "mine"}\n{"half a line')
    return victim


def _replace(path: Path, kind: str, victim: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif os.path.lexists(path):
        path.unlink()
    if kind == "link":
        path.symlink_to(victim)
    elif kind == "directory":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "dev-zero":
        path.symlink_to("/dev/zero")


@pytest.mark.parametrize("name", sorted(sweep.OWN_FILES))
@pytest.mark.parametrize("kind", ["link", "directory"])
def test_an_own_file_that_is_a_link_or_a_folder_is_refused_before_anything(
        tmp_path, swept, fake, capsys, name, kind):
    """records.jsonl linked to a file outside: its tail repair truncated that file, then the
    sweep refused. records.csv or sweep_runs.jsonl a folder: found after every point ran. Now
    each is refused first: the outside file's bytes, the folder, and the points untouched."""
    out, argv = swept
    victim = _outside(tmp_path)
    _replace(out / name, kind, victim)
    before, outside = _snapshot(out), victim.read_bytes()
    for dry in ([], ["--dry-run"]):
        status, _, err = _main(capsys, *argv, *dry)
        what = "is a symbolic link" if kind == "link" else "is a directory"
        _one_line(status, err, f"error: {out / name}: -: {what}")
        assert _snapshot(out) == before and victim.read_bytes() == outside
        assert fake.RUN == []


def test_the_twin_a_folder_of_regular_files_runs_the_new_point(swept, fake, capsys):
    out, argv = swept
    before = (out / "records.jsonl").read_bytes()
    status, stdout, err = _main(capsys, *argv)
    assert (status, err) == (0, "") and "1 done, 5 skipped" in stdout
    assert len(fake.RUN) == 1
    assert (out / "records.jsonl").read_bytes().startswith(before)
    assert len(lines_of(out / sweep.RUNS_FILE)) == 2


@pytest.mark.parametrize("kind", ["link", "file"])
def test_images_must_be_a_folder_of_its_own(tmp_path, swept, fake, capsys, kind):
    out, argv = swept
    shutil.rmtree(out / "images")
    gallery = tmp_path / "elsewhere"
    gallery.mkdir()
    if kind == "link":
        (out / "images").symlink_to(gallery)
    else:
        (out / "images").write_text("x")
    status, _, err = _main(capsys, *argv)
    _one_line(status, err, f"error: {out / 'images'}: -: ")
    assert list(gallery.iterdir()) == [] and fake.RUN == []


@pytest.mark.parametrize("name,kind,dry", [
    ("records.jsonl", "fifo", False), ("records.jsonl", "fifo", True),
    ("records.jsonl", "dev-zero", False), ("records.jsonl", "dev-zero", True),
    (sweep.RUNS_FILE, "fifo", False), (sweep.LOCK_FILE, "fifo", False),
    (sweep.LOCK_FILE, "dev-zero", False)])
def test_an_own_file_that_is_a_fifo_or_dev_zero_is_one_line(tmp_path, swept, name, kind, dry):
    """records.jsonl as a FIFO hung the sweep (a dry run too); as a link to /dev/zero it was
    read without limit. In a subprocess, so that a regression fails in seconds."""
    out, argv = swept
    _replace(out / name, kind, Path("/dev/zero"))
    before = _snapshot(out)
    status, _, err, seconds = _sub(*argv, *(["--dry-run"] if dry else []), timeout=60)
    reason = "is a FIFO (named pipe)" if kind == "fifo" else "is a symbolic link"
    _one_line(status, err, f"error: {out / name}: -: {reason}")
    assert seconds < 30 and _snapshot(out) == before


def test_bench_refuses_its_record_file_linked_out_of_its_folder(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    files.stamp(out, "bench")
    victim = _outside(tmp_path)
    (out / "records.jsonl").symlink_to(victim)
    before = victim.read_bytes()
    status, _, err = _main(capsys, "bench", BOX_PLANE, "--out", out)
    _one_line(status, err, f"error: {out / 'records.jsonl'}: -: is a symbolic link")
    assert victim.read_bytes() == before
    folder = tmp_path / "scenes"
    folder.mkdir()
    shutil.copy(BOX_PLANE, folder / "box.toml")
    status, _, err = _main(capsys, "bench", folder / "box.toml", "--out", folder)
    _one_line(status, err, f"error: {folder}: --out: holds the input {folder / 'box.toml'}")


def test_bench_writes_its_folder_with_its_marker(tmp_path, ctx, capsys):
    """The twin of bench's refusals (llvmpipe): two settings, one record each, the marker; a
    second run into the same folder adds to it."""
    out = tmp_path / "out"
    argv = ["bench", BOX_PLANE, "--out", out, "--scene-protocol", "--quiet",
            "--set", "timing.frames=1", "--set", "timing.warmup=0", "--set", "timing.repeats=1",
            "--set", "render.width=32", "--set", "render.height=32",
            "--sweep", "cvcts.cascade_resolution=16,32"]
    for runs in (1, 2):
        status, _, err = _main(capsys, *argv)
        assert (status, err) == (0, "")
        assert len(lines_of(out / "records.jsonl")) == 2 * runs
    assert files.read_marker(out)["command"] == "bench"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [files.MARKER, "records.csv", "records.jsonl", "summary.csv"])


def test_a_cache_folder_that_is_a_file_stops_the_sweep_before_any_point(tmp_path, scene, fake,
                                                                        capsys, monkeypatch):
    """One line before any point runs (each point would fail alone, and the sweep exit 1); no
    folder is left. Twin: with the cache a folder, the same sweep runs its points."""
    bad = tmp_path / "cache_file"
    bad.write_text("x")
    monkeypatch.setenv("CVCTS_CACHE_DIR", str(bad))
    out = tmp_path / "out"
    grid = grid_file(tmp_path, SMALL)
    status, _, err = _main(capsys, "sweep", scene, "--grid", grid, "--out", out)
    assert status == 2 and err.count("\n") == 1 and err.startswith("error: CVCTS_CACHE_DIR: ")
    assert not out.exists() and fake.RUN == []
    monkeypatch.setenv("CVCTS_CACHE_DIR", str(tmp_path / "cache"))
    status, _, err = _main(capsys, "sweep", scene, "--grid", grid, "--out", out)
    assert status == 0, err
    assert fake.RUN
