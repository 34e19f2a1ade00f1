"""``cvcts-eval scaling`` on hostile run logs and outputs (issue 22, cvcts_eval/scaling.py).

Every line of ``sweep_runs.jsonl`` is checked like a record: a bad one is one line, ``error:
FILE: line N: KEY: reason``, exit status 2, nothing written. The log is read bounded and only
if it is a regular file. ``scaling.json`` never holds NaN or Infinity. ``--out`` is claimed
before anything is read and written whole. Each refusal has its twin: the valid log passes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cvcts_eval.cli import main
from cvcts_eval.files import LIMITS, MARKER
from cvcts_eval.sweep import RUNS_FILE

ROOT = Path(__file__).resolve().parents[1]


def _run(n=1, **extra) -> dict:
    """A run line of ``n`` workers, as sweep.run_log.log_run writes it, with ``extra`` keys replaced."""
    devices = [{"address": f"tcp://w{i}", "host": "h", "device_index": i,
                "device_uuid": f"GPU-{i}", "renderer": "NVIDIA H100 80GB HBM3/PCIe/SSE2",
                "pid": 100 + i} for i in range(n)]
    return {"utc_time": "2026-12-13T10:00:00+00:00", "grid": "quick", "executor": "dask",
            "gpus": n, "workers": n, "points": 10, "done": 10, "failed": 0, "skipped": 0,
            "seconds": 3600.0, "first_record_seconds": 40.0, "interrupted": False,
            "renderers": ["NVIDIA H100 80GB HBM3/PCIe/SSE2"], "devices": devices, **extra}


def _sweep(tmp_path, name, workers, log: str | None = None, records=None) -> Path:
    folder = tmp_path / name
    folder.mkdir()
    if log is None:
        log = json.dumps(_run(workers)) + "\n"
    (folder / RUNS_FILE).write_text(log)
    rows = records if records is not None else [
        {"record_id": "p", "status": "ok", "gl_renderer": "NVIDIA H100",
         "gl_version": "4.5.0 NVIDIA 550.54", "software_renderer": False,
         "total_draw_gpu_ms_mean": 10.0 * workers, "shadow_method_gpu_ms_mean": 5.0,
         "deferred_rendering_ms_mean": 0.5, "reference.hard_seconds": 2.0,
         "reference.soft_seconds": 3.0, "reference.hard_traced": True,
         "reference.soft_traced": False}]
    (folder / "records.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return folder


@pytest.fixture
def baseline(tmp_path):
    return _sweep(tmp_path, "gpus-1", 1)


def _refused(capsys, args, *words) -> str:
    code = main(["scaling", *map(str, args)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    for w in words:
        assert w in err, err
    return err


def _line(bad: dict) -> str:
    """A run log: a good run, then ``bad`` on line 2."""
    return json.dumps(_run(2)) + "\n" + json.dumps(bad) + "\n"


BAD_RUNS = {
    "workers missing": ({k: v for k, v in _run(2).items() if k != "workers"}, "workers",
                        "is missing"),
    "seconds missing": ({k: v for k, v in _run(2).items() if k != "seconds"}, "seconds",
                        "is missing"),
    "done missing": ({k: v for k, v in _run(2).items() if k != "done"}, "done", "is missing"),
    "workers -4": (_run(2, workers=-4), "workers", "is -4: expected a positive integer"),
    "workers 0": (_run(2, workers=0), "workers", "is 0"),
    "workers a string": (_run(2, workers="2"), "workers", "is a string"),
    "workers a float": (_run(2, workers=2.0), "workers", "is 2.0"),
    "workers true": (_run(2, workers=True), "workers", "is a boolean"),
    "workers huge": (_run(2, workers=10**30), "workers",
                     "is an integer of 31 digits: out of range"),
    "gpus 0": (_run(2, gpus=0), "gpus", "is 0"),
    "seconds NaN": (_run(2, seconds=float("nan")), "seconds", "is NaN: expected a finite"),
    "seconds Infinity": (_run(2, seconds=float("inf")), "seconds", "is Infinity"),
    "seconds negative": (_run(2, seconds=-1.0), "seconds", "is -1.0"),
    "seconds a string": (_run(2, seconds="3600"), "seconds", "is a string"),
    "seconds null": (_run(2, seconds=None), "seconds", "is null"),
    "seconds 1e400": (_run(2, seconds=10**400), "seconds", "is an integer of 401 digits"),
    "seconds 1e13": (_run(2, seconds=1e13), "seconds", "is 10000000000000.0: out of range"),
    "first record NaN": (_run(2, first_record_seconds=float("nan")), "first_record_seconds",
                         "is NaN"),
    "first record negative": (_run(2, first_record_seconds=-3), "first_record_seconds",
                              "is -3"),
    "done negative": (_run(2, done=-1), "done", "is -1: expected a count"),
    "done a float": (_run(2, done=1.5), "done", "is 1.5"),
    "points negative": (_run(2, points=-2), "points", "is -2"),
    "failed a string": (_run(2, failed="0"), "failed", "is a string"),
    "skipped NaN": (_run(2, skipped=float("nan")), "skipped", "is NaN"),
    "devices not a list": (_run(2, devices={"a": 1}), "devices", "is an object"),
    "device not an object": (_run(2, devices=[3]), "devices[0]", "is a number"),
    "device index a string": (_run(2, devices=[{"device_index": "0"}]),
                              "devices[0].device_index", "is a string"),
    "device index negative": (_run(2, devices=[{"device_index": -1}]),
                              "devices[0].device_index", "is -1"),
    "renderer a number": (_run(2, devices=[{"renderer": 7}]), "devices[0].renderer",
                          "is a number"),
    "interrupted a string": (_run(2, interrupted="no"), "interrupted", "is a string"),
    "renderers a string": (_run(2, renderers="NVIDIA"), "renderers", "is a string"),
    "renderers holding a number": (_run(2, renderers=[7]), "renderers",
                                   "is an array holding a non-string"),
    "grid a number": (_run(2, grid=3), "grid", "is a number"),
}


@pytest.mark.parametrize("case", BAD_RUNS)
def test_a_bad_run_line_is_one_error_naming_file_line_and_key(tmp_path, baseline, capsys, case):
    bad, key, words = BAD_RUNS[case]
    folder = _sweep(tmp_path, "gpus-2", 2, log=_line(bad))
    out = tmp_path / "out"
    _refused(capsys, [baseline, folder, "--out", out],
             f"error: {folder / RUNS_FILE}: line 2: {key}: {words}")
    assert not out.exists()


NOT_RUNS = {
    "an array": ("[1, 2]", "line 2: is an array: a run line is a JSON object"),
    "a number": ("3", "line 2: is a number"),
    "null": ("null", "line 2: is null"),
    "a string": ('"run"', "line 2: is a string"),
    "not JSON": ("{not json", "line 2: not JSON"),
    "nested too deeply": ("[" * 100000 + "]" * 100000, "line 2: not a run: nested too deeply"),
}


@pytest.mark.parametrize("case", NOT_RUNS)
def test_a_line_that_is_no_json_object_is_one_error(tmp_path, baseline, capsys, case):
    text, words = NOT_RUNS[case]
    folder = tmp_path / "gpus-2"
    _sweep(tmp_path, "gpus-2", 2)
    path = folder / RUNS_FILE
    path.write_text(json.dumps(_run(2)) + "\n" + text + "\n")
    _refused(capsys, [baseline, folder, "--out", tmp_path / "out"], f"error: {path}: {words}")
    assert not (tmp_path / "out").exists()


def test_a_line_that_is_not_utf8_is_one_error(tmp_path, baseline, capsys):
    folder = _sweep(tmp_path, "gpus-2", 2)
    path = folder / RUNS_FILE
    path.write_bytes(json.dumps(_run(2)).encode() + b'\n{"grid": "\xff"}\n')
    _refused(capsys, [baseline, folder, "--out", tmp_path / "out"],
             f"error: {path}: line 2: not UTF-8 text")


def test_the_valid_log_passes_and_its_json_is_strict(tmp_path, baseline, capsys):
    """The twin of every refusal above: the same folders with good lines (every optional key
    null where it may be) give the page, and scaling.json parses with no NaN or Infinity."""
    good = _run(2, gpus=None, first_record_seconds=None, points=None, interrupted=None,
                renderers=None, devices=[{"device_index": None, "renderer": None}, {"device_index": 1}])
    folder = _sweep(tmp_path, "gpus-2", 2, log=_line(good))
    idle = _sweep(tmp_path, "gpus-4", 4, log=json.dumps(_run(4, seconds=0.0, done=0)) + "\n")
    out = tmp_path / "out"
    assert main(["scaling", str(baseline), str(folder), str(idle), "--out", str(out)]) == 0
    capsys.readouterr()

    def no_constants(name):
        raise AssertionError(f"scaling.json holds {name}")

    doc = json.loads((out / "scaling.json").read_text(), parse_constant=no_constants)
    rows = {Path(r["folder"]).name: r for r in doc["rows"]}
    assert rows["gpus-2"]["runs"] == 2 and rows["gpus-2"]["points"] == 20
    assert rows["gpus-2"]["device_indices"] == [0, 1, None]
    assert rows["gpus-4"]["points_per_hour"] is None and rows["gpus-4"]["efficiency"] is None
    assert (out / MARKER).is_file() and (out / "index.md").is_file()


def test_a_line_cut_short_by_a_kill_is_no_run_but_the_same_line_whole_is_an_error(
        tmp_path, baseline, capsys):
    """sweep appends one line a run; a kill can leave the last one without its end. That is no
    run (as read_records does for records); the twin: the same text ended is a bad line."""
    folder = _sweep(tmp_path, "gpus-2", 2)
    path = folder / RUNS_FILE
    path.write_text(json.dumps(_run(2)) + "\n" + '{"workers": 2, "seco')
    assert main(["scaling", str(baseline), str(folder), "--out", str(tmp_path / "o")]) == 0
    capsys.readouterr()
    path.write_text(json.dumps(_run(2)) + "\n" + '{"workers": 2, "seco' + "\n")
    _refused(capsys, [baseline, folder, "--out", tmp_path / "o2"], "line 2: not JSON")
    # a whole JSON line without its end is read (and checked) like any other
    path.write_text(json.dumps(_run(2)) + "\n" + json.dumps(_run(2, workers=-4)))
    _refused(capsys, [baseline, folder, "--out", tmp_path / "o2"], "line 2: workers: is -4")


def test_a_run_log_that_is_no_regular_file_is_refused_without_hanging(tmp_path, baseline,
                                                                       capsys):
    folder = _sweep(tmp_path, "gpus-2", 2)
    path = folder / RUNS_FILE
    path.unlink()
    path.mkdir()
    _refused(capsys, [baseline, folder, "--out", tmp_path / "o"], f"error: {path}:",
             "directory")
    path.rmdir()
    os.mkfifo(path)
    # in a child, so that a regression (a read that waits for a writer) fails in seconds
    run = subprocess.run([sys.executable, "-m", "cvcts_eval", "scaling", str(baseline),
                          str(folder), "--out", str(tmp_path / "o")], capture_output=True,
                         text=True, timeout=60, cwd=tmp_path,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    assert run.stderr.startswith(f"error: {path}:") and "FIFO" in run.stderr
    assert not (tmp_path / "o").exists()


def test_a_run_log_over_its_limit_is_refused_before_it_is_read(tmp_path, baseline, capsys,
                                                              monkeypatch):
    folder = _sweep(tmp_path, "gpus-2", 2)
    size = (folder / RUNS_FILE).stat().st_size
    monkeypatch.setitem(LIMITS, "run_log", size - 1)
    _refused(capsys, [baseline, folder, "--out", tmp_path / "o"], "over the", "run log")
    monkeypatch.setitem(LIMITS, "run_log", size)   # the twin: at the limit it is read
    assert main(["scaling", str(baseline), str(folder), "--out", str(tmp_path / "o")]) == 0


def test_records_scaling_reads_as_numbers_must_be_numbers(tmp_path, baseline, capsys):
    row = {"record_id": "p", "status": "ok", "total_draw_gpu_ms_mean": "fast"}
    folder = _sweep(tmp_path, "gpus-2", 2, records=[row])
    _refused(capsys, [baseline, folder, "--out", tmp_path / "o"],
             f"error: {folder / 'records.jsonl'}: p: total_draw_gpu_ms_mean: is a string")
    folder = _sweep(tmp_path, "gpus-2b", 2, records=[{**row, "total_draw_gpu_ms_mean": -1.0}])
    _refused(capsys, [baseline, folder, "--out", tmp_path / "o"], "is -1.0")


def test_out_is_claimed_before_anything_is_read(tmp_path, baseline, capsys):
    """--out that is an input, or a folder cvcts-eval did not make, is refused before the run
    logs are read (a bad log is not what is reported) and is left as it was."""
    bad = _sweep(tmp_path, "gpus-2", 2, log=_line(_run(2, workers=-4)))
    _refused(capsys, [baseline, bad, "--out", baseline], "--out", "is the input")
    assert sorted(p.name for p in baseline.iterdir()) == ["records.jsonl", RUNS_FILE]
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "thesis.tex").write_text("mine")
    _refused(capsys, [baseline, bad, "--out", mine], "did not make")
    assert (mine / "thesis.tex").read_text() == "mine"
    # the twin: a folder scaling made is replaced whole
    out = tmp_path / "out"
    two = _sweep(tmp_path, "gpus-2c", 2)
    assert main(["scaling", str(baseline), str(two), "--out", str(out)]) == 0
    (out / "stale.txt").write_text("from before")
    assert main(["scaling", str(baseline), str(two), "--out", str(out)]) == 0
    assert not (out / "stale.txt").exists() and (out / "scaling.json").is_file()
    capsys.readouterr()


def test_a_failing_write_leaves_no_half_folder(tmp_path, baseline, capsys, monkeypatch):
    def broken(draw, path):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr("cvcts_eval.scaling.save_figure", broken)
    two = _sweep(tmp_path, "gpus-2", 2)
    out = tmp_path / "out"
    _refused(capsys, [baseline, two, "--out", out], "No space left on device")
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
