"""``cvcts-eval render``: the output contract, whole-or-nothing writes, the frame protocol."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from cvcts_eval.cli import main
from cvcts_eval.gl.timing import plausible_ns
from cvcts_eval.render import FIGURES, run_protocol, write_outputs_atomically

from _scenes import ROOT

DRAGON = str(ROOT / "scenes" / "dragon_plane.toml")
SMALL = ["--set", "render.width=96", "--set", "render.height=80",
         "--set", "cvcts.cascade_resolution=64", "--set", "timing.frames=2",
         "--set", "timing.warmup=1", "--quiet"]
OUTPUTS = {"position.npy", "normal.npy", "shadow_cvcts.npy", "cascade_index.npy",
           "image_cvcts.png", "cascade_samples.png", "ray_distance.png", "timings.json",
           "records.jsonl", "records.csv"}


def test_render_writes_the_whole_contract(ctx, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["render", DRAGON, "--out", str(out), *SMALL]) == 0
    assert {p.name for p in out.iterdir()} == OUTPUTS
    pos, nrm = np.load(out / "position.npy"), np.load(out / "normal.npy")
    shadow, index = np.load(out / "shadow_cvcts.npy"), np.load(out / "cascade_index.npy")
    assert pos.shape == nrm.shape == (80, 96, 3) and pos.dtype == nrm.dtype == np.float32
    assert shadow.shape == index.shape == (80, 96)
    assert shadow.dtype == np.float32 and index.dtype == np.int8
    geometry = ~np.isnan(pos[..., 0])
    np.testing.assert_array_equal(geometry, ~np.isnan(shadow))
    assert not np.any((index >= 0) & ~geometry)
    np.testing.assert_allclose(np.linalg.norm(nrm[geometry], axis=-1), 1.0, atol=1e-5)
    assert np.all((shadow[geometry] >= 0) & (shadow[geometry] <= 1))
    # the default scene is framed so that its shadow matters
    assert 0.03 < np.mean(shadow[geometry] > 0.5) < 0.6
    record = json.loads((out / "timings.json").read_text())
    for key in FIGURES:
        assert key in record
    assert record["settings"]["cvcts"]["cascade_resolution"] == 64
    # the default format, sparse bricks: 1,024 slots of 68 bytes a cascade at 64^3 ("auto")
    assert record["memory"]["total_bytes_theoretical"] == 3 * 1024 * 68
    assert record["memory"]["brick_table_bytes"] == 3 * 1024 * 68 + 3 * 4   # + overflow counters
    assert record["timing"]["protocol"] == {"frames": 2, "warmup": 1, "repeats": 1,
                                          "motion": "dynamic"}
    assert len(record["timing"]["frames"][0]) == 2
    assert record["software_renderer"] == (not record["timings_meaningful"])
    # far ground beyond the largest cascade gets no sample (-1), nearer surfaces facing the
    # light always one (those facing away take no cone: [cvcts] skip_unlit)
    top = record["cascades"][-1]
    inside_top = np.all(np.abs(pos - np.array(top["center"])) <= top["size"] / 2 - 1.0, axis=-1)
    lit_side = np.nan_to_num(nrm) @ np.asarray(record["settings"]["light"]["direction"]) > 0
    assert np.all(index[geometry & inside_top & lit_side] >= 0)
    assert np.all(index[geometry & ~lit_side] == -1)
    assert np.any(geometry & (index == -1))


def test_a_failed_render_leaves_the_output_folder_untouched(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "shadow_cvcts.npy").write_bytes(b"old")

    def boom(path):
        raise OSError("disk full")

    with pytest.raises(OSError):
        write_outputs_atomically(out, {"shadow_cvcts.npy": lambda p: p.write_bytes(b"new"),
                                       "timings.json": boom})
    assert (out / "shadow_cvcts.npy").read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]   # no temporary left behind
    write_outputs_atomically(out, {"shadow_cvcts.npy": lambda p: p.write_bytes(b"new")})
    assert (out / "shadow_cvcts.npy").read_bytes() == b"new"


def test_resolution_over_the_gl_limit_is_refused_before_allocation(ctx, tmp_path, capsys):
    limit = int(ctx.info["GL_MAX_3D_TEXTURE_SIZE"])
    out = tmp_path / "out"
    code = main(["render", DRAGON, "--out", str(out), "--set", "cvcts.cascade_count=1",
                 "--set", "cvcts.voxel_format=r8",   # a 3D texture (bricks have no such limit)
                 "--set", f"cvcts.cascade_resolution={limit * 2}",
                 "--set", "cvcts.memory_budget_mb=1e9", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith("error: --set: cvcts.cascade_resolution: ")
    assert "GL_MAX_3D_TEXTURE_SIZE" in err[0]
    assert not out.exists()


def test_out_that_is_a_file_is_an_error(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    assert main(["render", DRAGON, "--out", str(target), *SMALL]) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.parametrize("ns,ok", [(None, False), (0, False), (1, False), (2**32, False),
                                   (2**32 - 1, False), (20_000_000_000, False), (1_000, True),
                                   (26_600_000, True)])
def test_implausible_timer_results_are_rejected(ns, ok):
    assert plausible_ns(ns) is ok


def test_protocol_drops_warmup_and_rejected_results():
    from cvcts_eval.config import TimingConfig

    class FakeRenderer:
        def __init__(self):
            self.n = 0

        def frame(self):
            self.n += 1
            value = None if self.n == 3 else float(self.n)   # frame 3's queries rejected
            return {k: value for k in FIGURES}

    result = run_protocol(FakeRenderer(), TimingConfig(frames=3, warmup=1, repeats=2))
    # repeat 1: frames 2, 3 (rejected), 4 -> mean 3; repeat 2: frames 6, 7, 8 -> mean 7
    assert result["repeat_means"][0]["voxelization_ms"] == 3.0
    assert result["repeat_means"][1]["voxelization_ms"] == 7.0
    assert result["means"]["voxelization_ms"] == 5.0
    assert result["rejected_results"] == len(FIGURES)


@pytest.mark.gpu
def test_timer_queries_are_plausible_on_a_real_gpu(real_gpu, tmp_path):
    out = tmp_path / "out"
    assert main(["render", DRAGON, "--out", str(out), "--quiet"]) == 0
    record = json.loads((out / "timings.json").read_text())
    assert record["timing"]["rejected_results"] == 0
    assert 0 < record["voxelization_ms"] < 1000 and 0 < record["cone_tracing_ms"] < 1000
    assert record["total_draw_cpu_ms"] >= record["total_draw_gpu_ms"] * 0.9


def test_an_output_folder_is_replaced_whole(tmp_path):
    """A second run into the folder leaves only its own files: the first run's
    ``shadow_csm.npy`` (a method that applied then and not now) is gone, not kept beside a
    metrics.json saying CSM does not apply."""
    out = tmp_path / "out"
    write_outputs_atomically(out, {"shadow_cvcts.npy": lambda p: p.write_bytes(b"1"),
                                   "shadow_csm.npy": lambda p: p.write_bytes(b"1")})
    write_outputs_atomically(out, {"shadow_cvcts.npy": lambda p: p.write_bytes(b"2")})
    assert sorted(p.name for p in out.iterdir()) == ["shadow_cvcts.npy"]
    assert (out / "shadow_cvcts.npy").read_bytes() == b"2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_temporaries_of_a_killed_run_are_removed_and_a_live_runs_kept(tmp_path):
    """A kill leaves ``.out.tmp-PID-*``: the next run removes it when PID is gone, and keeps a
    temporary whose run is alive (it is still writing)."""
    import subprocess

    gone = subprocess.Popen(["true"])
    gone.wait()
    dead = tmp_path / f".out.tmp-{gone.pid}-abc"
    live = tmp_path / f".out.tmp-{os.getppid()}-xyz"
    for folder in (dead, live):
        folder.mkdir()
        (folder / "half.npy").write_bytes(b"x")
    write_outputs_atomically(tmp_path / "out", {"a.npy": lambda p: p.write_bytes(b"1")})
    assert not dead.exists() and live.exists()


def test_two_runs_into_one_folder_at_once_leave_one_whole(tmp_path):
    """Writers in two threads at once: the folder ends as one run's files, never a mix."""
    import threading

    out = tmp_path / "out"
    names = [[f"{k}_{i}.npy" for i in range(20)] for k in ("a", "b")]

    def run(files):
        for _ in range(5):
            write_outputs_atomically(out, {n: (lambda p: p.write_bytes(b"x")) for n in files})

    threads = [threading.Thread(target=run, args=(files,)) for files in names]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    got = sorted(p.name for p in out.iterdir())
    assert got in (sorted(names[0]), sorted(names[1]))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
