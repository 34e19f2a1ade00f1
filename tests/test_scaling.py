"""``cvcts-eval scaling`` (cvcts_eval/scaling.py): the multi-GPU figures from sweep folders."""

from __future__ import annotations

import json

import pytest

from cvcts_eval import scaling
from cvcts_eval.cli import main
from cvcts_eval.errors import CvctsError
from cvcts_eval.sweep import RUNS_FILE


def _folder(tmp_path, name, workers, runs, times, traced=None, device=0):
    """A sweep folder: ``runs`` = [(seconds, done, first_record_seconds)], ``times`` =
    {record_id: total_draw_gpu_ms_mean}."""
    folder = tmp_path / name
    folder.mkdir()
    devices = [{"address": f"tcp://w{i}", "device_index": device + i,
                "renderer": "NVIDIA H100 80GB HBM3/PCIe/SSE2", "pid": 100 + i}
               for i in range(workers)]
    (folder / RUNS_FILE).write_text("".join(json.dumps(
        {"gpus": workers, "workers": workers, "seconds": s, "done": d, "points": d,
         "first_record_seconds": f, "devices": devices}) + "\n" for s, d, f in runs))
    rows = [{"record_id": rid, "status": "ok", "gl_renderer": "NVIDIA H100 80GB HBM3/PCIe/SSE2",
             "gl_version": "4.5.0 NVIDIA 550.54", "software_renderer": False,
             "total_draw_gpu_ms_mean": t, "shadow_method_gpu_ms_mean": t / 2,
             "deferred_rendering_ms_mean": 0.5,
             "reference.hard_seconds": 2.0, "reference.soft_seconds": 3.0,
             "reference.hard_traced": bool(traced and rid in traced),
             "reference.soft_traced": False} for rid, t in times.items()]
    rows.append({"record_id": "x", "status": "failed"})   # not measured: left out
    (folder / "records.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return folder


def test_efficiency_is_points_per_hour_per_gpu_over_the_one_gpu_baseline(tmp_path):
    times = {f"p{i}": 10.0 + i for i in range(4)}
    one = _folder(tmp_path, "gpus-1", 1, [(1800.0, 5, 40.0), (1800.0, 5, 30.0)], times,
                  traced={"p0"})
    repeat = _folder(tmp_path, "gpus-1b", 1, [(3000.0, 10, 35.0)],
                     {k: v * 1.01 for k, v in times.items()})
    two = _folder(tmp_path, "gpus-2", 2, [(3600.0, 18, 41.0)],
                  {k: v * (0.98 if k == "p1" else 1.0) for k, v in times.items()})
    rows = scaling.scaling_rows([one, repeat, two])
    assert [r["role"] for r in rows] == ["baseline", "repeat", "scaled"]
    assert rows[0]["points_per_hour"] == pytest.approx(10.0)
    assert rows[0]["first_record_seconds"] == 40.0   # the first run's
    assert rows[1]["efficiency"] == pytest.approx(12.0 / 10.0)
    assert rows[2]["points_per_hour_per_gpu"] == pytest.approx(9.0)
    assert rows[2]["efficiency"] == pytest.approx(0.9)
    t = rows[2]["timing_vs_baseline"]["total_draw_gpu_ms"]
    assert t["points"] == 4 and t["median_ratio"] == pytest.approx(1.0)
    assert t["max_deviation"] == pytest.approx(0.02)
    assert rows[1]["timing_vs_baseline"]["total_draw_gpu_ms"]["median_ratio"] == \
        pytest.approx(1.01)
    assert (rows[0]["references_traced"], rows[0]["references_cached"]) == (1, 3)
    assert rows[0]["reference_seconds"] == pytest.approx(20.0)
    assert rows[2]["device_indices"] == [0, 1]


def test_the_command_writes_the_page_and_refuses_what_is_no_scaling_run(tmp_path, capsys):
    one = _folder(tmp_path, "gpus-1", 1, [(3600.0, 10, 40.0)], {"p": 10.0})
    two = _folder(tmp_path, "gpus-2", 2, [(3600.0, 19, 41.0)], {"p": 10.2})
    out = tmp_path / "report"
    assert main(["scaling", str(one), str(two), "--out", str(out)]) == 0
    page = (out / "index.md").read_text()
    assert "| gpus-2 | scaled | 2 | 19 | 3600 | 19.0 | 9.5 | 0.950 | 41.0 |" in page
    assert (out / "scaling.png").stat().st_size > 1000
    assert json.loads((out / "scaling.json").read_text())["rows"][1]["efficiency"] == 0.95
    capsys.readouterr()

    # no one-GPU folder; a folder that is no sweep; two GPU counts in one folder
    mixed = _folder(tmp_path, "mixed", 2, [(10.0, 1, 1.0)], {"p": 1.0})
    with open(mixed / RUNS_FILE, "a") as f:
        f.write(json.dumps({"workers": 4, "seconds": 1.0, "done": 1}) + "\n")
    for args, words in (([str(two)], "no one-GPU run"), ([str(tmp_path)], "not a sweep folder"),
                        ([str(one), str(mixed)], "give each GPU count its own --out")):
        assert main(["scaling", *args, "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err
        assert not (tmp_path / "bad").exists()


def test_a_runs_file_that_is_not_json_names_its_line(tmp_path):
    folder = _folder(tmp_path, "gpus-1", 1, [(1.0, 1, 1.0)], {"p": 1.0})
    with open(folder / RUNS_FILE, "a") as f:
        f.write("{not json\n")
    with pytest.raises(CvctsError) as info:
        scaling.folder_summary(folder)
    assert info.value.key == "line 2"
