"""cvcts_eval.files: bounded reads, no writes through links, and ``--out`` owning only what it
made (issue 22). Each refusal has its twin: the good input next to it is accepted."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from cvcts_eval.errors import CvctsError
from cvcts_eval.files import (MARKER, check_own_file, claim_output, open_append, read_bytes,
                              read_marker, stamp, write_folder, write_text_atomic)


def one(name: bytes = b"x"):
    return lambda p: p.write_bytes(name)


# ---------------------------------------------------------------------------------------------
# reading


def test_a_regular_file_under_its_limit_is_read(tmp_path):
    f = tmp_path / "a.toml"
    f.write_bytes(b"x" * 100)
    assert read_bytes(f, limit=100) == b"x" * 100
    link = tmp_path / "link.toml"          # a link to a regular file is followed for reading
    link.symlink_to(f)
    assert read_bytes(link, limit=100) == b"x" * 100


def test_a_file_over_its_limit_is_refused_before_it_is_read(tmp_path):
    f = tmp_path / "a.toml"
    f.write_bytes(b"x" * 101)
    with pytest.raises(CvctsError, match="101 bytes, over the 100 bytes limit"):
        read_bytes(f, limit=100)


def test_a_directory_is_refused(tmp_path):
    with pytest.raises(CvctsError, match="is a directory"):
        read_bytes(tmp_path, limit=100)


def test_a_missing_file_is_refused_or_none(tmp_path):
    with pytest.raises(CvctsError, match="no such"):
        read_bytes(tmp_path / "none", limit=100)
    assert read_bytes(tmp_path / "none", limit=100, missing_ok=True) is None


@pytest.mark.parametrize("kind", ["fifo", "dev-zero"])
def test_a_fifo_or_a_device_is_refused_at_once(tmp_path, kind):
    """A FIFO with no writer would block an open() for ever, /dev/zero a read: both are one
    line, at once. Run in a child so that a regression fails in seconds instead of hanging."""
    path = tmp_path / "records.jsonl"
    if kind == "fifo":
        os.mkfifo(path)
    else:
        path.symlink_to("/dev/zero")
    code = ("import sys; from cvcts_eval.files import read_bytes\n"
            "from cvcts_eval.errors import CvctsError\n"
            "try:\n    read_bytes(sys.argv[1], limit=1 << 30)\n"
            "except CvctsError as e:\n    print(e); sys.exit(2)\n")
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                          text=True, timeout=30)
    assert done.returncode == 2, done.stderr
    assert ("FIFO" if kind == "fifo" else "a device") in done.stdout


# ---------------------------------------------------------------------------------------------
# a command's own files


def test_own_files_are_never_written_through_a_link(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_text("precious\n")
    folder = tmp_path / "sweep"
    folder.mkdir()
    link = folder / "records.jsonl"
    link.symlink_to(outside)
    with pytest.raises(CvctsError, match="symbolic link"):
        check_own_file(link)
    with pytest.raises(CvctsError, match="symbolic link"):
        open_append(link)
    with pytest.raises(CvctsError, match="symbolic link"):
        write_text_atomic(link, "new\n")
    assert outside.read_text() == "precious\n"
    # twin: the same file name as a regular file is written
    link.unlink()
    write_text_atomic(link, "new\n")
    fd = open_append(link)
    os.write(fd, b"more\n")
    os.close(fd)
    assert link.read_text() == "new\nmore\n" and outside.read_text() == "precious\n"


def test_a_directory_in_place_of_an_own_file_is_one_line(tmp_path):
    (tmp_path / "records.csv").mkdir()
    with pytest.raises(CvctsError, match="is a directory"):
        write_text_atomic(tmp_path / "records.csv", "a,b\n")
    assert check_own_file(tmp_path / "grid.toml") is False


# ---------------------------------------------------------------------------------------------
# --out owns only what it made


def test_out_that_is_or_holds_an_input_is_refused(tmp_path):
    scene = tmp_path / "scenes" / "a.toml"
    scene.parent.mkdir()
    scene.write_text("x")
    for out in (scene.parent, tmp_path, scene):
        with pytest.raises(CvctsError, match="input"):
            claim_output(out, "render", [scene])
    # twin: a folder beside the input, or below its folder, is fine
    assert claim_output(tmp_path / "out", "render", [scene]) == tmp_path / "out"
    assert claim_output(scene.parent / "out", "render", [scene]) == scene.parent / "out"


def test_an_input_reached_through_a_link_is_still_an_input(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "records.jsonl").write_text("")
    alias = tmp_path / "alias"
    alias.symlink_to(data)
    with pytest.raises(CvctsError, match="input"):
        claim_output(data, "report", [alias / "records.jsonl"])


def test_out_that_holds_the_current_directory_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for out in (".", str(tmp_path), str(tmp_path.parent)):
        with pytest.raises(CvctsError, match="current directory"):
            claim_output(out, "report")
    assert claim_output("sub", "report") == Path("sub")          # twin


def test_a_folder_this_tool_did_not_make_is_refused_whole(tmp_path):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "thesis.tex").write_text("chapter 1")
    with pytest.raises(CvctsError, match="did not make"):
        claim_output(thesis, "report")
    with pytest.raises(CvctsError, match="did not make"):
        write_folder(thesis, {"index.md": one()}, "report")
    assert [p.name for p in thesis.iterdir()] == ["thesis.tex"]
    # twin: an empty folder is taken
    empty = tmp_path / "empty"
    empty.mkdir()
    write_folder(empty, {"index.md": one()}, "report")
    assert sorted(p.name for p in empty.iterdir()) == [MARKER, "index.md"]


def test_a_folder_of_another_kind_is_refused(tmp_path):
    frame = tmp_path / "frame"
    write_folder(frame, {"shadow_cvcts.npy": one()}, "render")
    assert read_marker(frame)["command"] == "render"
    with pytest.raises(CvctsError, match="'cvcts-eval render'"):
        claim_output(frame, "report")
    with pytest.raises(CvctsError, match="'cvcts-eval render'"):
        claim_output(frame, "sweep")
    # twin: commands of one kind replace each other's folder (compare after render)
    write_folder(frame, {"metrics.json": one()}, "compare")
    assert sorted(p.name for p in frame.iterdir()) == [MARKER, "metrics.json"]
    assert read_marker(frame)["command"] == "compare"


def test_a_forged_or_foreign_marker_is_no_marker(tmp_path):
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    (folder / MARKER).write_text(json.dumps({"made_by": "someone", "kind": "report",
                                             "command": "report"}))
    with pytest.raises(CvctsError, match="did not make"):
        claim_output(folder, "report")
    (folder / MARKER).unlink()
    (folder / MARKER).symlink_to(tmp_path / "elsewhere.json")
    assert read_marker(folder) is None


def test_pre_marker_folders_are_recognised_by_their_file_names(tmp_path):
    report = tmp_path / "report"
    report.mkdir()
    for name in ("index.html", "index.md", "findings.json", "memory_dragon.png"):
        (report / name).write_text("x")
    (report / "gallery").mkdir()
    assert claim_output(report, "report") == report
    with pytest.raises(CvctsError, match="'report' command"):
        claim_output(report, "render")
    # twin: the same folder with one file the report never writes is not recognised
    (report / "thesis.tex").write_text("x")
    with pytest.raises(CvctsError, match="did not make"):
        claim_output(report, "report")


def test_a_bare_record_folder_is_nobody_s_to_replace(tmp_path):
    """records.jsonl and records.csv alone (what a sweep or a bench also holds) are not taken
    for a frame folder: render would have replaced a week of records."""
    folder = tmp_path / "records"
    folder.mkdir()
    for name in ("records.jsonl", "records.csv"):
        (folder / name).write_text("x")
    for command in ("render", "sweep", "bench"):
        with pytest.raises(CvctsError, match="did not make"):
            claim_output(folder, command)
    (folder / "grid.toml").write_text("")           # twin: with its grid it is a sweep's
    assert claim_output(folder, "sweep") == folder
    with pytest.raises(CvctsError, match="'sweep' command"):
        claim_output(folder, "render")


def test_out_path_problems_are_one_line_before_any_work(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(CvctsError, match="exists and is not a folder"):
        claim_output(f, "render")
    with pytest.raises(CvctsError, match="is under .*file, which is not a folder"):
        claim_output(f / "sub" / "out", "render")
    with pytest.raises(CvctsError, match="at most 200"):
        claim_output(tmp_path / ("n" * 240), "render")
    with pytest.raises(CvctsError, match="is empty"):
        claim_output("", "render")
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "real")
    with pytest.raises(CvctsError, match="symbolic link"):
        claim_output(link, "render")
    assert claim_output(tmp_path / ("n" * 200), "render")   # twin: at the limit


def test_replacing_a_folder_never_follows_a_link_out_of_it(tmp_path):
    outside = tmp_path / "precious"
    outside.mkdir()
    (outside / "data.bin").write_bytes(b"keep")
    out = tmp_path / "out"
    write_folder(out, {"a.npy": one()}, "render")
    (out / "escape").symlink_to(outside)            # a link planted inside the folder
    (out / "file_link.npy").symlink_to(outside / "data.bin")
    write_folder(out, {"b.npy": one()}, "render")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "b.npy"]   # replaced whole
    assert (outside / "data.bin").read_bytes() == b"keep"


def test_stamp_marks_an_appended_folder_once(tmp_path):
    stamp(tmp_path, "sweep")
    first = read_marker(tmp_path)
    assert first["kind"] == "sweep" and first["command"] == "sweep"
    marker = tmp_path / MARKER
    aged = json.dumps({**first, "utc_time": "2000-01-01T00:00:00+00:00"})
    marker.write_text(aged)      # a marker written long ago is kept as it is
    stamp(tmp_path, "sweep")
    assert marker.read_text() == aged
    marker.write_text("{not json")   # twin: no marker (a damaged one) is written anew
    stamp(tmp_path, "sweep")
    assert read_marker(tmp_path)["kind"] == "sweep"


# ---------------------------------------------------------------------------------------------
# whole or not at all (moved here from test_render.py with the helper)


def test_a_failed_write_leaves_the_output_folder_untouched(tmp_path):
    out = tmp_path / "out"
    write_folder(out, {"shadow_cvcts.npy": one(b"old")}, "render")

    def boom(path):
        raise OSError("disk full")

    with pytest.raises(OSError):
        write_folder(out, {"shadow_cvcts.npy": one(b"new"), "timings.json": boom}, "render")
    assert (out / "shadow_cvcts.npy").read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]   # no temporary left behind
    write_folder(out, {"shadow_cvcts.npy": one(b"new")}, "render")
    assert (out / "shadow_cvcts.npy").read_bytes() == b"new"


def test_an_output_folder_is_replaced_whole(tmp_path):
    """A second run into the folder leaves only its own files: the first run's
    ``shadow_csm.npy`` (a method that applied then and not now) is gone."""
    out = tmp_path / "out"
    write_folder(out, {"shadow_cvcts.npy": one(b"1"), "shadow_csm.npy": one(b"1")}, "compare")
    write_folder(out, {"shadow_cvcts.npy": one(b"2")}, "compare")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "shadow_cvcts.npy"]
    assert (out / "shadow_cvcts.npy").read_bytes() == b"2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_nested_names_make_their_folders(tmp_path):
    write_folder(tmp_path / "rep", {"gallery/p1/a.png": one()}, "report")
    assert (tmp_path / "rep" / "gallery" / "p1" / "a.png").read_bytes() == b"x"


def test_temporaries_of_a_killed_run_are_removed_and_a_live_runs_kept(tmp_path):
    """A kill leaves ``.out.tmp-PID-*``: the next run removes it when PID is gone, and keeps a
    temporary whose run is alive (it is still writing)."""
    gone = subprocess.Popen(["true"])
    gone.wait()
    dead = tmp_path / f".out.tmp-{gone.pid}-abc"
    live = tmp_path / f".out.tmp-{os.getppid()}-xyz"
    for folder in (dead, live):
        folder.mkdir()
        (folder / "half.npy").write_bytes(b"x")
    write_folder(tmp_path / "out", {"a.npy": one()}, "render")
    assert not dead.exists() and live.exists()


def test_two_runs_into_one_folder_at_once_leave_one_whole(tmp_path):
    """Writers in two threads at once: the folder ends as one run's files, never a mix."""
    out = tmp_path / "out"
    names = [[f"{k}_{i}.npy" for i in range(20)] for k in ("a", "b")]

    def run(files):
        for _ in range(5):
            write_folder(out, {n: one() for n in files}, "render")

    threads = [threading.Thread(target=run, args=(files,)) for files in names]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    got = sorted(p.name for p in out.iterdir() if p.name != MARKER)
    assert got in (sorted(names[0]), sorted(names[1]))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_link_planted_at_the_temporary_name_is_not_written_through(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_text("precious\n")
    target = tmp_path / "grid.toml"
    (tmp_path / f".grid.toml.{os.getpid()}.tmp").symlink_to(outside)
    write_text_atomic(target, "name = 'x'\n")
    assert target.read_text() == "name = 'x'\n" and outside.read_text() == "precious\n"
