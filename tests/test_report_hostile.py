"""The report against hostile input and hostile folders (issue 22): ``--out`` owns only what it
made, odd record files are one line, and the report's work is linear in the records.

Every refusal has its discriminating twin beside it: the same call with the one thing changed
that makes it legitimate, which must work (so a test cannot pass by refusing everything).
Records are made as in tests/test_report.py.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_report import H100, LLVMPIPE, record, write_sweep

from cvcts_eval import files, report
from cvcts_eval.errors import CvctsError

#: The tree whose cvcts_eval this test imports (the CLI runs the same code).
ROOT = Path(report.__file__).resolve().parents[2]


def _small_rows() -> list[dict]:
    """A small software-renderer sweep (no time plots, no pass bars: quick to build)."""
    rows = [record("cvcts", {"cascade_resolution": r}, scene="sphere_plane", renderer=LLVMPIPE,
                   minute=i) for i, r in enumerate((64, 128))]
    rows += [record("csm", {"resolution": r}, scene="sphere_plane", renderer=LLVMPIPE,
                    minute=5 + i) for i, r in enumerate((1024, 2048))]
    return rows


@pytest.fixture
def sweep(tmp_path) -> Path:
    return write_sweep(tmp_path / "sweeps" / "sphere_plane-quick", _small_rows())


def _snapshot(folder: Path) -> dict[str, tuple[str, int]]:
    """Every entry under ``folder``: its content hash (or kind) and mtime."""
    out = {}
    for path in sorted(folder.rglob("*")):
        st = path.lstat()
        digest = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "dir"
        out[str(path.relative_to(folder))] = (digest, st.st_mtime_ns)
    return out


def _one_line(exc: CvctsError) -> str:
    text = str(exc)
    assert "\n" not in text
    return text


def _cli(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """``cvcts-eval ARGS`` in a fresh interpreter (a hang is a failure, not a hung test)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "cvcts_eval", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd or ROOT, env=env)


def _refused_in_one_line(done: subprocess.CompletedProcess) -> str:
    assert done.returncode == 2, (done.returncode, done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert "Traceback" not in done.stderr
    return lines[0]


# ---------------------------------------------------------------------------------------------
# --out owns only what it made


def test_out_the_sweep_folder_is_refused_and_the_sweep_is_untouched(sweep, monkeypatch):
    before = _snapshot(sweep)
    calls = []
    monkeypatch.setattr(report.write, "load_record_sets",
                        lambda *a, **k: calls.append(a) or pytest.fail("records were read"))
    with pytest.raises(CvctsError) as e:
        report.build_report(sweep, sweep)
    assert "is the input" in _one_line(e.value)
    with pytest.raises(CvctsError) as e:   # the records file given, --out its folder
        report.build_report(sweep / "records.jsonl", sweep)
    assert "holds the input" in _one_line(e.value)
    assert not calls      # refused before a record was read
    assert _snapshot(sweep) == before
    assert sorted(p.name for p in sweep.parent.iterdir()) == [sweep.name]   # no temporaries


def test_out_the_sweep_folder_is_refused_by_the_cli_in_one_line(sweep):
    before = _snapshot(sweep)
    line = _refused_in_one_line(_cli("report", str(sweep), "--out", str(sweep)))
    assert "--out" in line and "input" in line
    assert _snapshot(sweep) == before


def test_twin_out_a_new_folder_works_and_a_second_run_replaces_it(sweep, tmp_path):
    out = tmp_path / "reports" / "quick"
    index = report.build_report(sweep, out)
    assert index == out / "index.html" and index.is_file()
    assert files.read_marker(out)["kind"] == "report"
    (out / "stale.png").write_bytes(b"from an older build")
    report.build_report(sweep, out)
    assert not (out / "stale.png").exists() and (out / "index.html").is_file()
    assert files.read_marker(out)["command"] == "report"
    assert sorted(p.name for p in out.parent.iterdir()) == ["quick"]   # no temporaries left


def test_a_pre_marker_report_folder_is_replaced(sweep, tmp_path):
    """A report folder written before markers existed is recognised by its file names."""
    out = tmp_path / "old_report"
    out.mkdir()
    for name in ("index.html", "index.md", "findings.json", "accuracy_memory_x.png"):
        (out / name).write_text("old")
    report.build_report(sweep, out)
    assert (out / "index.html").read_text() != "old"
    assert not (out / "accuracy_memory_x.png").exists()


def test_out_the_parent_of_the_sweep_is_refused(sweep):
    parent = sweep.parent
    before = _snapshot(parent)
    with pytest.raises(CvctsError) as e:
        report.build_report(sweep, parent)
    assert "holds the input" in _one_line(e.value)
    line = _refused_in_one_line(_cli("report", str(sweep), "--out", str(parent)))
    assert "holds the input" in line
    assert _snapshot(parent) == before


def test_out_a_folder_holding_a_thesis_is_refused_and_the_thesis_kept(sweep, tmp_path):
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "thesis.tex").write_text("\\chapter{Results}\n")
    before = _snapshot(out)
    with pytest.raises(CvctsError) as e:
        report.build_report(sweep, out)
    assert "did not make" in _one_line(e.value)
    _refused_in_one_line(_cli("report", str(sweep), "--out", str(out)))
    assert _snapshot(out) == before
    assert (out / "thesis.tex").read_text() == "\\chapter{Results}\n"


def test_twin_an_empty_folder_is_accepted(sweep, tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    report.build_report(sweep, out)
    assert (out / "index.md").is_file() and files.read_marker(out)["kind"] == "report"


def test_out_a_frame_folder_that_render_made_is_refused(sweep, tmp_path):
    frames = tmp_path / "frames"
    files.write_folder(frames, {"shadow_cvcts.png": lambda p: p.write_bytes(b"png")}, "render")
    assert files.read_marker(frames)["kind"] == "frame"
    before = _snapshot(frames)
    with pytest.raises(CvctsError) as e:
        report.build_report(sweep, frames)
    assert "render" in _one_line(e.value)
    assert _snapshot(frames) == before


def test_out_the_current_directory_is_refused(sweep, tmp_path, monkeypatch):
    """``--out .`` was EBUSY (renaming the working directory away); now refused up front."""
    work = tmp_path / "work"
    work.mkdir()
    (work / "notes.txt").write_text("mine")
    monkeypatch.chdir(work)
    with pytest.raises(CvctsError) as e:
        report.build_report(sweep, ".")
    assert "current directory" in _one_line(e.value)
    line = _refused_in_one_line(_cli("report", str(sweep), "--out", ".", cwd=work))
    assert "current directory" in line
    assert sorted(os.listdir(work)) == ["notes.txt"]
    # the twin: a folder of its own under the current directory
    report.build_report(sweep, "sub")
    assert (work / "sub" / "index.html").is_file()


# ---------------------------------------------------------------------------------------------
# Odd record files: one line, never a traceback or a hang


def _odd_inputs(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """name -> (input, what the one line says)."""
    odd = tmp_path / "odd"
    odd.mkdir()
    (odd / "records.jsonl").mkdir()                        # a directory given as the file
    (odd / "dir_inside").mkdir()
    (odd / "dir_inside" / "records.jsonl").mkdir()        # a sweep folder whose file is a dir
    os.mkfifo(odd / "fifo.jsonl")
    (odd / "fifo_inside").mkdir()
    os.mkfifo(odd / "fifo_inside" / "records.jsonl")
    (odd / "dangling").mkdir()
    (odd / "dangling" / "records.jsonl").symlink_to(odd / "nowhere.jsonl")
    (odd / "zero.jsonl").symlink_to("/dev/zero")
    return {"directory as the file": (odd / "records.jsonl", "records.jsonl"),
            "directory in the folder": (odd / "dir_inside", "a directory"),
            "fifo": (odd / "fifo.jsonl", "FIFO"),
            "fifo in the folder": (odd / "fifo_inside", "FIFO"),
            "missing": (odd / "missing.jsonl", "no such file or folder"),
            "dangling link": (odd / "dangling", "no such file"),
            "a device behind a link": (odd / "zero.jsonl", "a device")}


def test_odd_record_files_are_one_line_errors(sweep, tmp_path):
    for name, (path, says) in _odd_inputs(tmp_path).items():
        with pytest.raises(CvctsError) as e:
            report.build_report([sweep, path], tmp_path / f"out_{name.replace(' ', '_')}")
        assert says in _one_line(e.value), name
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(("out_", ".out_"))]


def test_odd_record_files_through_the_cli_never_hang(sweep, tmp_path):
    odd = _odd_inputs(tmp_path)
    for name in ("fifo", "fifo in the folder", "a device behind a link"):
        line = _refused_in_one_line(_cli("report", str(odd[name][0]), "--out",
                                         str(tmp_path / "out"), timeout=60))
        assert odd[name][1] in line, name
    # the twin: the same call on a regular records file
    done = _cli("report", str(sweep / "records.jsonl"), "--out", str(tmp_path / "out"))
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(tmp_path / "out" / "index.html")


def test_a_bad_record_line_is_one_line(sweep, tmp_path):
    """records.read_records refuses what is not a flat record; the report passes it on."""
    bad = tmp_path / "bad"
    bad.mkdir()
    row = record("csm", {}, scene="sphere_plane")
    (bad / "records.jsonl").write_text(json.dumps(row | {"record_id": ["a", "list"]}) + "\n")
    with pytest.raises(CvctsError) as e:
        report.build_report([sweep, bad], tmp_path / "out")
    assert "record_id" in _one_line(e.value)
    assert not (tmp_path / "out").exists()


def test_a_gallery_image_larger_than_the_gallery_is_not_read(tmp_path, monkeypatch):
    rows = _small_rows()
    sweep = write_sweep(tmp_path / "sweep", rows, images_for=1)
    image = Path(rows[0]["images_dir"]) / "image_cvcts.png"
    with open(image, "r+b") as fh:      # sparse: costs no disk
        fh.truncate(report.gallery.MAX_GALLERY_BYTES + 1)
    read = []
    real = files.read_bytes
    monkeypatch.setattr(files, "read_bytes", lambda p, **k: read.append(Path(p)) or real(p, **k))
    report.build_report(sweep, tmp_path / "out")
    assert image not in read
    assert "gallery stops at" in (tmp_path / "out" / "index.md").read_text()


# ---------------------------------------------------------------------------------------------
# Linear in the records


class CountingRow(dict):
    """A record row that counts how often the report looks into it."""

    reads = 0

    def get(self, *args):
        CountingRow.reads += 1
        return super().get(*args)

    def __getitem__(self, key):
        CountingRow.reads += 1
        return super().__getitem__(key)

    def __iter__(self):
        CountingRow.reads += 1
        return super().__iter__()

    def __contains__(self, key):
        CountingRow.reads += 1
        return super().__contains__(key)


def _week_of_sweeps(n: int) -> list[dict]:
    """``n`` ok records as a week of sweeps makes them: two methods, many distinct points (so
    the Pareto fronts grow with ``n``), two grids, three scenes (one of them without ``point``
    texts: its labels come from the settings that vary), a GPU and a software renderer."""
    rows = []
    for i in range(n):
        scene = ("dragon_plane", "box_plane", "sphere_plane")[i % 3]
        renderer = LLVMPIPE if i % 7 == 3 else H100
        grid = "cvcts-vs-csm" if i % 5 else "week-2"
        shift = ((i * 7919) % 101) / 2000.0
        if i % 2:
            settings = {"cascade_resolution": (64, 128, 256, 512)[i // 2 % 4],
                        "cone_aperture_deg": round(1.0 + 0.01 * i, 4)}
            row = record("cvcts", settings, scene=scene, renderer=renderer, grid=grid,
                         cvcts_iou_shift=shift - 0.02)
        else:
            settings = {"resolution": (512, 1024, 2048, 4096)[i // 2 % 4],
                        "split_lambda": round(0.5 + 0.001 * i, 4)}
            row = record("csm", settings, scene=scene, renderer=renderer, grid=grid)
            row["metric.iou"] -= shift
            row["memory_theoretical_mb"] *= 1 + shift
        if scene == "sphere_plane":
            row["point"] = ""
        row["record_id"] = f"{i:020d}"
        rows.append(row)
    return rows


def _reads(n: int, monkeypatch) -> int:
    """How often the whole report (every section and finding, plots drawn but not rendered to
    PNG) looks into its ``n`` records."""
    def no_png(fig, name, title):
        report.plots.pyplot().close(fig)
        return report.plots.Plot(name, title, b"")

    monkeypatch.setattr(report.plots, "_save", no_png)
    rows = [CountingRow(r, _set=0, _dir=".") for r in _week_of_sweeps(n)]
    CountingRow.reads = 0
    report.write._context([report.RecordSet(Path("records.jsonl"), rows)], "scale")
    return CountingRow.reads


#: Doubling the records may at most multiply the reads by this (linear: 2; the report before
#: issue 22 measured 2.96 from 400 to 800 records, its labels alone 2.5 or more).
LINEAR_GROWTH = 2.3


def _growth(monkeypatch, n: int = 400) -> float:
    return _reads(2 * n, monkeypatch) / _reads(n, monkeypatch)


def test_the_report_is_linear_in_the_records(monkeypatch):
    """Doubling the records doubles the report's reads of them (a quadratic report: towards
    four times); counted, not timed."""
    growth = _growth(monkeypatch)
    assert 1.7 < growth < LINEAR_GROWTH, growth


def test_twin_a_label_that_scans_its_group_per_row_is_caught(monkeypatch):
    """The discriminating twin: the point label as it was before issue 22 (a pass over the
    group for every label) fails the same measure."""
    def old_label(self, row):
        group = [r for rows in self._methods.buckets for r in rows]
        same_method = [r for r in group if r.get("method") == row.get("method")]
        mine = [r for r in same_method if r.get("grid") == row.get("grid")] or [row]
        report.method_sections(mine)
        if not any(r.get("point") for r in same_method):
            report.settings._varying(mine, report.settings._setting_columns(mine))
        return fast(self, row)

    fast = report.PointLabels.of
    monkeypatch.setattr(report.PointLabels, "of", old_label)
    assert _growth(monkeypatch) >= LINEAR_GROWTH
