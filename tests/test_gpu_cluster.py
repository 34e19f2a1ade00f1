"""Issue 11 on the CPU: the GL device a process renders on (CVCTS_GL_DEVICE), the check that every
Dask worker is on its own device, and ``sweep --executor dask --gpus N`` on a local cluster
(llvmpipe: one EGL device, so N = 1 runs and N = 2 is refused before anything runs)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

import _sweep_fake_points as fake
from cvcts_eval import sweep
from cvcts_eval.sweep import cluster as sweep_cluster
from cvcts_eval.sweep import plan
from cvcts_eval.errors import ConfigError, GLUnavailableError
from cvcts_eval.gl import context

from _scenes import ROOT

TINY = ('name = "tiny"\nprotocol = "quick"\n[cvcts]\ncascade_resolution = [16, 32]\n'
        '[csm]\nresolution = [512]\n[fixed]\n"render.width" = 32\n"render.height" = 32\n')


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "cvcts_eval", *args], capture_output=True,
                          text=True, cwd=ROOT, env={**os.environ, **(env or {})}, timeout=300)


@pytest.mark.parametrize("text,index", [("", None), ("  ", None), ("0", 0), ("3", 3)])
def test_the_device_variable_names_an_egl_device_or_the_default(monkeypatch, text, index):
    monkeypatch.setenv(context.DEVICE_ENV, text)
    assert context.device_index() == index


@pytest.mark.parametrize("text", ["x", "-1", "1.5", "0x1"])
def test_a_device_variable_that_is_no_index_is_refused(monkeypatch, text):
    monkeypatch.setenv(context.DEVICE_ENV, text)
    with pytest.raises(GLUnavailableError) as info:
        context.device_index()
    assert info.value.source == context.DEVICE_ENV and "device index" in info.value.reason


@pytest.mark.gl
def test_a_context_on_a_device_egl_lacks_is_one_line_and_the_one_it_has_is_recorded(gl_ctx):
    """A device index past EGL's devices: one line, exit 2, the count in it. The twin: device 0
    (there is always one) makes the context and ``info --json`` reports it."""
    bad = _cli("info", env={context.DEVICE_ENV: "999"})
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.count("\n") == 1 and "EGL finds" in bad.stderr and "Traceback" not in bad.stderr
    good = _cli("info", "--json", env={context.DEVICE_ENV: "0"})
    assert good.returncode == 0, good.stderr
    assert json.loads(good.stdout)["device_index"] == 0
    unset = _cli("info", "--json", env={context.DEVICE_ENV: ""})
    assert json.loads(unset.stdout)["device_index"] is None


def test_worker_device_refuses_a_context_on_another_device_than_asked(ctx, monkeypatch):
    """The process's context was made on the default device; a worker told to use device 0 that
    finds that context reports the mismatch instead of rendering on it."""
    monkeypatch.setenv(context.DEVICE_ENV, "")
    assert sweep_cluster.worker_device()["ok"]
    monkeypatch.setenv(context.DEVICE_ENV, "0")
    report = sweep_cluster.worker_device()
    assert not report["ok"] and "not 0" in report["error"]
    with pytest.raises(ConfigError, match="not 0"):
        sweep_cluster.check_worker_devices({"tcp://w:1": report})


def _report(device, renderer="NVIDIA H100 PCIe/PCIe/SSE2", software=False, host="node1",
            uuid=None):
    return {"ok": True, "device_index": device, "renderer": renderer, "host": host,
            "device_uuid": uuid if uuid or software else f"gpu-{device}",
            "software_renderer": software, "asked": None if device is None else str(device)}


LLVMPIPE = "llvmpipe (LLVM 15.0.6, 256 bits)"


def test_two_workers_on_one_gpu_are_refused_and_software_renderers_may_share():
    one_each = {"tcp://a:1": _report(1), "tcp://b:1": _report(0)}
    assert [d["device_index"] for d in sweep_cluster.check_worker_devices(one_each)] == [0, 1]
    for shared in ({"tcp://a:1": _report(0), "tcp://b:1": _report(0)},
                   {"tcp://a:1": _report(None), "tcp://b:1": _report(None)},
                   # two EGL indices of one physical device: the UUID tells
                   {"tcp://a:1": _report(0, uuid="ab12"), "tcp://b:1": _report(1, uuid="ab12")}):
        with pytest.raises(ConfigError, match="share") as info:
            sweep_cluster.check_worker_devices(shared)
        assert "CVCTS_GL_DEVICE" in info.value.reason
    # the twins: device 0 of two hosts is two GPUs; the same pairing on a CPU rasterizer is no
    # shared GPU
    hosts = {"tcp://a:1": _report(0, host="node1"), "tcp://b:1": _report(0, host="node2")}
    assert len(sweep_cluster.check_worker_devices(hosts)) == 2
    llvmpipe = {a: _report(None, LLVMPIPE, True) for a in ("tcp://a:1", "tcp://b:1")}
    assert len(sweep_cluster.check_worker_devices(llvmpipe)) == 2
    with pytest.raises(ConfigError, match="no workers"):
        sweep_cluster.check_worker_devices({})


def test_a_software_renderer_beside_gpu_workers_is_refused():
    """An EGL device list with llvmpipe after the GPUs would put a --gpus worker on the CPU."""
    mixed = {"tcp://a:1": _report(0), "tcp://b:1": _report(1, LLVMPIPE, True)}
    with pytest.raises(ConfigError, match="software renderer") as info:
        sweep_cluster.check_worker_devices(mixed)
    assert "tcp://b:1" in info.value.reason


def test_glcontexts_own_device_variable_may_not_contradict_ours(monkeypatch):
    monkeypatch.setenv(context.DEVICE_ENV, "1")
    monkeypatch.setenv(context.GLCONTEXT_ENV, "1")
    assert context.device_index() == 1
    monkeypatch.setenv(context.GLCONTEXT_ENV, "3")
    with pytest.raises(GLUnavailableError, match="would override"):
        context.device_index()


@pytest.mark.parametrize("kwargs,source", [
    (dict(gpus=0, executor="dask"), "--gpus"), (dict(gpus=65, executor="dask"), "--gpus"),
    (dict(gpus=True, executor="dask"), "--gpus"), (dict(gpus=2), "--gpus"),
    (dict(gpus=2, executor="dask", scheduler="tcp://127.0.0.1:1"), "--gpus"),
    (dict(executor="dask"), "--scheduler")])
def test_gpus_is_checked_before_anything_runs(tmp_path, kwargs, source):
    grid = tmp_path / "g.toml"
    grid.write_text(TINY)
    out = tmp_path / "out"
    with pytest.raises(ConfigError) as info:
        sweep.run_sweep([ROOT / "scenes" / "box_plane.toml"], grid, out, **kwargs)
    assert info.value.source == source
    assert not out.exists()


def _software_only(gl_ctx):
    info = context.gl_info(gl_ctx)
    if not info["software_renderer"]:
        pytest.skip(f"checks llvmpipe's one EGL device; this is {info['renderer']} "
                    "(reports/multi_gpu/reproduce.sh is the GPU host's run)")


@pytest.mark.slow
@pytest.mark.gl
def test_a_sweep_on_one_worker_per_gpu(tmp_path, gl_ctx):
    """``--gpus 1`` on llvmpipe: a worker process on EGL device 0 renders every point; each
    record names the device, and sweep_runs.jsonl holds the run's time, its time to the first
    record and its devices. ``--gpus 2`` (a device llvmpipe does not have) is refused with one
    line before any point runs and leaves no folder."""
    pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    _software_only(gl_ctx)
    grid = tmp_path / "g.toml"
    grid.write_text(TINY)
    out = tmp_path / "one"
    done = _cli("sweep", "scenes/box_plane.toml", "--grid", str(grid), "--out", str(out),
                "--executor", "dask", "--gpus", "1", "--soft-rays", "0", "--images", "none",
                "--no-voxel-truth")
    assert done.returncode == 0, done.stderr
    assert "devices: 1 worker: 0 llvmpipe" in done.stdout
    rows = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
    assert len(rows) == 3 and {r["status"] for r in rows} == {"ok"}
    assert {r["gl_device_index"] for r in rows} == {0}
    (run,) = [json.loads(line) for line in (out / sweep.RUNS_FILE).read_text().splitlines()]
    assert (run["gpus"], run["workers"], run["done"]) == (1, 1, 3)
    assert 0 < run["first_record_seconds"] <= run["seconds"]
    assert run["devices"][0]["device_index"] == 0
    assert run["devices"][0]["pid"] not in (os.getpid(), None)   # a worker process of its own
    (worker,) = json.loads((out / sweep.WORKERS_FILE).read_text())
    assert (worker["device_index"], worker["pid"]) == (0, run["devices"][0]["pid"])

    refused = _cli("sweep", "scenes/box_plane.toml", "--grid", str(grid), "--out",
                   str(tmp_path / "two"), "--executor", "dask", "--gpus", "2")
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    lines = [ln for ln in refused.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "EGL finds 1 device" in lines[0] and "--gpus" in lines[0]
    assert not (tmp_path / "two").exists()


@pytest.mark.slow
@pytest.mark.gl
def test_a_worker_killed_mid_sweep_loses_and_doubles_no_point(tmp_path, monkeypatch, gl_ctx):
    """Two worker processes run points (the fake ones of test_sweep: no GL in the points, half a
    second each); one is killed (SIGKILL) once the first record is written. Its Nanny starts it
    again with the same environment (so the same device), Dask reruns its lost task, and the
    sweep ends with every point recorded exactly once and none failed."""
    distributed = pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    _software_only(gl_ctx)   # two workers on the one device: allowed for a CPU rasterizer only
    monkeypatch.setattr(plan, "points_module", lambda: fake)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT / "tests"), os.environ.get("PYTHONPATH",
                                                                                  "")]))
    monkeypatch.setenv("FAKE_SLEEP", "0.5")
    grid = tmp_path / "g.toml"
    grid.write_text('name = "eight"\nprotocol = "quick"\n[cvcts]\n'
                    'cascade_resolution = [16, 32, 64, 128]\ncone_aperture_deg = [2.0, 4.0]\n')
    out = tmp_path / "out"
    result = {}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=50) as cluster, \
            distributed.Client(cluster, set_as_default=False) as client:
        victim = sorted(client.run(os.getpid).items())[0][1]

        def drive():
            result["summary"] = sweep.run_sweep([ROOT / "scenes" / "box_plane.toml"], grid, out,
                                                executor="dask",
                                                scheduler=cluster.scheduler_address)
        thread = threading.Thread(target=drive)
        thread.start()
        deadline = time.monotonic() + 120
        while not (out / "records.jsonl").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(victim, signal.SIGKILL)
        thread.join(timeout=300)
        assert not thread.is_alive()
        pids = set(client.run(os.getpid).values())
    summary = result["summary"]
    assert (summary.points, summary.done, summary.failed) == (8, 8, 0)
    rows = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
    assert len(rows) == 8 and len({r["record_id"] for r in rows}) == 8
    assert victim not in pids and len(pids) == 2   # the killed worker was replaced


def test_a_cluster_that_does_not_start_is_one_line_and_leaves_no_folder(tmp_path, monkeypatch):
    pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    import distributed.deploy.spec as spec

    def refuse(*args, **kwargs):
        raise OSError("[Errno 98] Address already in use")

    monkeypatch.setattr(spec, "SpecCluster", refuse)
    grid = tmp_path / "g.toml"
    grid.write_text(TINY)
    out = tmp_path / "out"
    with pytest.raises(ConfigError) as info:
        sweep.run_sweep([ROOT / "scenes" / "box_plane.toml"], grid, out, executor="dask", gpus=2)
    assert info.value.source == "--gpus" and "did not start" in info.value.reason
    assert "Address already in use" in info.value.reason
    assert not out.exists()


def test_a_rerun_with_nothing_to_measure_logs_no_run(tmp_path, monkeypatch):
    """sweep_runs.jsonl holds the runs that measured points: a rerun of a finished folder adds
    no line (it would read as a run of one worker and no time)."""
    monkeypatch.setattr(plan, "points_module", lambda: fake)
    monkeypatch.setattr(fake, "RUN", [])
    grid = tmp_path / "g.toml"
    grid.write_text(TINY)
    out = tmp_path / "out"
    for _ in range(2):
        sweep.run_sweep([ROOT / "scenes" / "box_plane.toml"], grid, out)
    (run,) = [json.loads(line) for line in (out / sweep.RUNS_FILE).read_text().splitlines()]
    assert (run["done"], run["workers"], run["executor"]) == (3, 1, "local")
