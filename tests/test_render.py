"""``cvcts-eval render``: the output contract, whole-or-nothing writes, the frame protocol."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cvcts_eval.cli import main
from cvcts_eval.files import MARKER
from cvcts_eval.gl.timing import plausible_ns
from cvcts_eval.render import gbuffer_writers
from cvcts_eval.runs.frames import FIGURES, run_protocol

from _scenes import ROOT

DRAGON = str(ROOT / "scenes" / "dragon_plane.toml")
SMALL = ["--set", "render.width=96", "--set", "render.height=80",
         "--set", "cvcts.cascade_resolution=64", "--set", "timing.frames=2",
         "--set", "timing.warmup=1", "--quiet"]
OUTPUTS = {"position.npy", "normal.npy", "shadow_cvcts.npy", "cascade_index.npy",
           "image_cvcts.png", "cascade_samples.png", "ray_distance.png", "timings.json",
           "records.jsonl", "records.csv", MARKER}


def test_render_writes_the_whole_contract(ctx, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["render", DRAGON, "--out", str(out), *SMALL]) == 0
    assert {p.name for p in out.iterdir()} == OUTPUTS
    pos, nrm = np.load(out / "position.npy"), np.load(out / "normal.npy")
    shadow, index = np.load(out / "shadow_cvcts.npy"), np.load(out / "cascade_index.npy")
    assert pos.shape == nrm.shape == (80, 96, 3)
    assert pos.dtype == np.float64 and nrm.dtype == np.float32   # world positions keep float64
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
    # the default format, sparse bricks: 1,024 slots of 68 bytes a cascade at 64^3 ("auto"),
    # and 16 of the surface bounds (surface = "planes", the defaults)
    assert record["memory"]["total_bytes_theoretical"] == 3 * 1024 * 84
    # + an overflow counter and a word of super-brick bits a cascade
    assert record["memory"]["brick_table_bytes"] == 3 * 1024 * 84 + 3 * 4 + 3 * 4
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


def test_position_npy_keeps_world_positions_exact_far_from_the_origin(tmp_path):
    """A user re-tracing from position.npy at 1e6 from the origin gets the positions Embree
    traced from, to the last bit; the twin (float32, as before) is off by up to 0.06."""
    rng = np.random.default_rng(5)
    world = 1e6 + rng.uniform(0.0, 1.0, (16, 16, 3))
    world[0, 0] = np.nan   # no geometry stays NaN
    gbuffer = {"position": world, "normal": np.zeros((16, 16, 3), np.float32)}
    gbuffer_writers(gbuffer)["position.npy"](tmp_path / "position.npy")
    written = np.load(tmp_path / "position.npy")
    assert written.dtype == np.float64
    np.testing.assert_array_equal(written, world)
    as_float32 = world.astype(np.float32).astype(np.float64)
    assert np.nanmax(np.abs(as_float32 - world)) > 0.01   # what float32 would have lost
