"""The project's corpus of hostile input (issue 22): every path argument of every command, given
every kind of file a user can name by mistake or on purpose, and damaged record lines. Each case
ends with exactly one ``error: SOURCE: KEY: reason`` line and exit status 2 (or 3), within
seconds, with nothing outside ``--out`` touched and no folder left where the call made none;
its twin, the good input beside it, is accepted.

The file-kind cases are enumerated, not drawn: there are few enough to run them all (about 150,
none needs GL: every one is refused before any frame is drawn).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
from pathlib import Path

import pytest

from cvcts_eval.cli import error_line, main
from cvcts_eval.errors import CvctsError
from cvcts_eval.files import MARKER
from cvcts_eval.records import RECORD_NUMBER_LIMIT, read_records

from _alarm import alarm
from _scenes import ROOT

TINY = ["--set", "render.width=16", "--set", "render.height=16", "--set", "timing.frames=1",
        "--set", "timing.warmup=0", "--set", "timing.repeats=1",
        "--set", "cvcts.cascade_resolution=32", "--set", "csm.resolution=512"]

GRID = """name = "hostile"
methods = ["cvcts"]
[cvcts]
cascade_resolution = [32, 64]
"""

RECORD = {"record_id": "abc", "status": "ok", "scene": "box_plane", "method": "cvcts",
          "metric.iou": 0.9, "memory_theoretical_mb": 1.0, "total_draw_gpu_ms_mean": None}


def run_cli(args, seconds: int = 60) -> tuple[int, str]:
    """Exit status and stderr of one command (an alarm stops a hang; a traceback fails)."""
    err = io.StringIO()
    with alarm(seconds), contextlib.redirect_stdout(io.StringIO()), \
            contextlib.redirect_stderr(err):
        status = main([str(a) for a in args])
    return status, err.getvalue()


def assert_one_line(status: int, err: str, *, statuses=(2, 3)) -> str:
    lines = err.splitlines()
    assert status in statuses, (status, err)
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def world(tmp_path):
    """Valid inputs of every command, and a file outside every folder that must survive."""
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    scene = scenes / "box_plane.toml"
    shutil.copy(ROOT / "scenes" / "box_plane.toml", scene)
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "records.jsonl").write_text(json.dumps(RECORD) + "\n")
    (sweep / "sweep_runs.jsonl").write_text(json.dumps(
        {"workers": 1, "gpus": 1, "seconds": 10.0, "done": 1, "points": 1, "failed": 0,
         "skipped": 0, "first_record_seconds": 5.0, "devices": [], "grid": "hostile",
         "executor": "local", "interrupted": False, "utc_time": "2026-12-18T00:00:00+00:00"})
        + "\n")
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me\n")
    return {"tmp": tmp_path, "scene": scene, "grid": grid, "sweep": sweep,
            "precious": precious, "cache": tmp_path / "cache"}


def _make(kind: str, path: Path, w: dict) -> Path:
    """Put a hostile thing of ``kind`` at ``path``; return the path to pass."""
    if kind == "missing":
        return path
    if kind == "directory":
        path.mkdir()
        return path
    if kind == "fifo":
        os.mkfifo(path)
        return path
    if kind == "dev-zero-link":
        path.symlink_to("/dev/zero")
        return path
    if kind == "dev-null":
        return Path("/dev/null")
    if kind == "dangling-link":
        path.symlink_to(path.parent / "nowhere")
        return path
    if kind == "link-loop":
        path.symlink_to(path)
        return path
    if kind == "under-a-file":
        w["precious"].with_name("plain").write_text("x")
        return w["precious"].with_name("plain") / path.name
    if kind == "empty-file":
        path.write_bytes(b"")
        return path
    if kind == "binary":
        path.write_bytes(bytes(range(256)) * 64)
        return path
    if kind == "huge-sparse":
        with open(path, "wb") as fh:
            fh.truncate(2 << 30)   # 2 GiB, no blocks: over every limit
        return path
    if kind == "link-to-precious":
        path.symlink_to(w["precious"])
        return path
    if kind == "file":
        path.write_text("x")
        return path
    if kind == "link-to-folder":
        (path.parent / "real").mkdir()
        path.symlink_to(path.parent / "real")
        return path
    if kind == "unmarked-folder":
        path.mkdir()
        (path / "thesis.tex").write_text("chapter 1\n")
        return path
    if kind == "too-long":
        return path.parent / ("n" * 250)
    if kind == "input-folder":
        return w["scene"].parent
    if kind == "parent-of-inputs":
        return w["tmp"]
    raise AssertionError(kind)


INPUT_KINDS = ["missing", "directory", "fifo", "dev-zero-link", "dev-null", "dangling-link",
               "link-loop", "under-a-file", "empty-file", "binary", "huge-sparse",
               "link-to-precious"]
OUT_KINDS = ["file", "fifo", "dev-null", "link-to-folder", "dangling-link", "under-a-file",
             "unmarked-folder", "too-long", "input-folder", "parent-of-inputs"]

#: command -> (its arguments with {in} / {out} slots, which input slot it has)
COMMANDS = {
    "scene-check": (["scene", "check", "{scene}"], ["scene"]),
    "render": (["render", "{scene}", "--out", "{out}", "--quiet", *TINY], ["scene"]),
    "compare": (["compare", "{scene}", "--out", "{out}", "--quiet", "--soft-rays", "0",
                 *TINY], ["scene"]),
    "bench": (["bench", "{scene}", "--out", "{out}", "--quiet", "--scene-protocol", *TINY],
              ["scene"]),
    "sweep": (["sweep", "{scene}", "--grid", "{grid}", "--out", "{out}", "--dry-run"],
              ["scene", "grid"]),
    "report": (["report", "{records}", "--out", "{out}"], ["records"]),
    "stress": (["stress", "--out", "{out}", "--case", "scale", "--quiet"], []),
    "scaling": (["scaling", "{folder}", "--out", "{out}"], ["folder"]),
}

CASES = ([(c, slot, k) for c, (_, slots) in COMMANDS.items() for slot in slots
          for k in INPUT_KINDS if not (slot == "records" and k == "empty-file")]
         + [(c, "out", k) for c, (args, _) in COMMANDS.items() if "{out}" in args
            for k in OUT_KINDS])


def _snapshot(folder: Path) -> dict:
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink() or not p.exists():
            out[str(p)] = ("link", os.readlink(p)) if p.is_symlink() else ("gone",)
        elif p.is_file():
            out[str(p)] = ("file", p.read_bytes()) if p.stat().st_size < 1 << 20 else \
                ("big", p.stat().st_size)
        elif p.is_dir():
            out[str(p)] = ("dir",)
        else:
            out[str(p)] = ("other",)
    return out


@pytest.mark.parametrize("command,slot,kind", CASES,
                         ids=[f"{c}-{s}-{k}" for c, s, k in CASES])
def test_every_path_argument_answers_every_file_kind_with_one_line(world, monkeypatch, command,
                                                                   slot, kind):
    monkeypatch.setenv("CVCTS_CACHE_DIR", str(world["cache"]))
    monkeypatch.chdir(world["tmp"])
    args, _ = COMMANDS[command]
    hostile = _make(kind, world["tmp"] / f"hostile_{slot}", world)
    values = {"scene": world["scene"], "grid": world["grid"], "records": world["sweep"],
              "folder": world["sweep"], "out": world["tmp"] / "out"}
    values[slot] = hostile
    before = _snapshot(world["tmp"])
    status, err = run_cli([a.format(**values) if "{" in a else a for a in args])
    line = assert_one_line(status, err)
    assert ": " in line[len("error: "):]
    after = _snapshot(world["tmp"])
    assert after == before, "a refused command changed files"
    assert world["precious"].read_text() == "keep me\n"


@pytest.mark.parametrize("command", [c for c, (args, _) in COMMANDS.items() if "{out}" in args])
def test_the_file_kind_cases_accept_a_fresh_out(world, monkeypatch, command):
    """The twin of the --out cases: a fresh folder passes the same check, with the same
    inputs; sweep's dry run and report (no GL) run to the end with it."""
    from cvcts_eval.files import claim_output

    monkeypatch.setenv("CVCTS_CACHE_DIR", str(world["cache"]))
    monkeypatch.chdir(world["tmp"])
    fresh = world["tmp"] / "fresh"
    assert claim_output(fresh, command, [world["scene"], world["grid"], world["sweep"]]) == fresh
    if command in ("sweep", "report"):
        args, _ = COMMANDS[command]
        values = {"scene": world["scene"], "grid": world["grid"], "records": world["sweep"],
                  "out": fresh}
        status, err = run_cli([a.format(**values) if "{" in a else a for a in args], 120)
        assert status == 0, err


def test_render_into_the_scene_s_own_folder_keeps_the_scene(world, capsys):
    scene = world["scene"]
    text = scene.read_bytes()
    status = main(["render", str(scene), "--out", str(scene.parent), "--quiet", *TINY])
    line = assert_one_line(status, capsys.readouterr().err)
    assert "holds the input" in line and str(scene) in line
    assert scene.read_bytes() == text and sorted(scene.parent.iterdir()) == [scene]


@pytest.mark.gl
def test_render_beside_the_scene_writes_its_folder(ctx, world, capsys):
    """The twin: a folder beside the scene (in the scene's folder) is written, the scene kept."""
    scene = world["scene"]
    out = scene.parent / "out"
    assert main(["render", str(scene), "--out", str(out), "--quiet", *TINY]) == 0
    assert (out / MARKER).is_file() and scene.is_file()
    assert main(["render", str(scene), "--out", str(out), "--quiet", *TINY]) == 0   # again


# ---------------------------------------------------------------------------------------------
# damaged record lines


BAD_LINES = {
    "record_id a list": (json.dumps({**RECORD, "record_id": ["a"]}), "record_id: is a list"),
    "no record_id": (json.dumps({"status": "ok"}), "record_id: is missing"),
    "deep nesting": ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    "nested value": (json.dumps({**RECORD, "metric.iou": {"a": 1}}), "metric.iou: holds a dict"),
    "1e308": (json.dumps({**RECORD, "metric.iou": 1e308}), "metric.iou: 1e+308 is out of range"),
    "NaN": (json.dumps(RECORD).replace("0.9", "NaN"), "NaN is not a number"),
    "Infinity": (json.dumps(RECORD).replace("0.9", "-Infinity"), "-Infinity is not a number"),
    "huge integer": (json.dumps(RECORD).replace("0.9", "9" * 300), "(300 digits) is out of"),
    "status unknown": (json.dumps({**RECORD, "status": "great"}), "status: is 'great'"),
    "not an object": ("[1, 2]", "a JSON list"),
    "not JSON": ("{nope", "not a JSON record"),
    "over the line limit": (json.dumps({**RECORD, "error": "x" * (5 << 20)}), "bytes long"),
}


@pytest.mark.parametrize("case", sorted(BAD_LINES))
def test_a_damaged_record_line_is_one_line_naming_file_line_and_key(tmp_path, case):
    line, reason = BAD_LINES[case]
    path = tmp_path / "records.jsonl"
    path.write_text(json.dumps(RECORD) + "\n" + line + "\n")
    with pytest.raises(CvctsError) as info:
        read_records(path)
    assert str(info.value).startswith(f"{path}: line 2")
    assert reason in str(info.value)
    # twin: the same file without the damaged line reads
    path.write_text(json.dumps(RECORD) + "\n")
    assert [r["record_id"] for r in read_records(path)] == ["abc"]


def test_the_largest_number_a_record_holds_is_read(tmp_path):
    """The bound is far above any figure a run writes (bytes of 3 x 4096^3 voxels are 2e11, a
    placement up to 1e12), and holds at the limit itself; one step past it is refused."""
    path = tmp_path / "records.jsonl"
    big = {**RECORD, "memory_allocated_bytes": 3 * 4096 ** 3, "render_origin_x": -1e12,
           "at_limit": RECORD_NUMBER_LIMIT}
    path.write_text(json.dumps(big) + "\n")
    assert read_records(path)[0]["at_limit"] == RECORD_NUMBER_LIMIT
    path.write_text(json.dumps({**big, "at_limit": RECORD_NUMBER_LIMIT * (1 + 1e-15)}) + "\n")
    with pytest.raises(CvctsError, match="at_limit: .* is out of range"):
        read_records(path)


@pytest.mark.parametrize("case", ["record_id a list", "deep nesting", "1e308", "NaN"])
def test_report_refuses_a_damaged_record_in_one_line_and_writes_nothing(tmp_path, case):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "records.jsonl").write_text(json.dumps(RECORD) + "\n" + BAD_LINES[case][0] + "\n")
    out = tmp_path / "report"
    status, err = run_cli(["report", sweep, "--out", out])
    line = assert_one_line(status, err, statuses=(2,))
    assert "line 2" in line
    assert not out.exists()


def test_report_of_the_good_record_writes_its_folder(tmp_path):
    """The twin of the damaged-record cases."""
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "records.jsonl").write_text(json.dumps(RECORD) + "\n")
    status, err = run_cli(["report", sweep, "--out", tmp_path / "report"], 120)
    assert status == 0, err
    assert (tmp_path / "report" / "index.html").is_file()


# ---------------------------------------------------------------------------------------------
# the edge: whatever escapes is one line


def test_os_errors_are_one_line_naming_the_file():
    line, status = error_line(PermissionError(13, "Permission denied", "/x/records.csv"))
    assert (line, status) == ("/x/records.csv: -: Permission denied", 2)
    line, status = error_line(RecursionError("maximum recursion depth exceeded"))
    assert status == 2 and "nested too deeply" in line


def test_a_fault_of_the_tool_is_one_line_with_exit_1_and_a_traceback_on_request(monkeypatch,
                                                                                capsys):
    import cvcts_eval.cli as cli

    def broken(args):
        raise ZeroDivisionError("division by zero")

    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    info = parser._subparsers._group_actions[0].choices["info"]
    info.set_defaults(func=broken)
    assert cli.main(["info"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error: ZeroDivisionError" in err
    # twin: the developer's switch shows the traceback
    monkeypatch.setenv("CVCTS_TRACEBACK", "1")
    with pytest.raises(ZeroDivisionError):
        cli.main(["info"])

