"""One Dask worker per GPU for sweeps (issue 11): ``cvcts-eval sweep --executor dask --gpus N``.

:func:`local_gpu_cluster` starts a Dask cluster on this host with ``N`` worker processes, one
thread each, worker ``i`` with ``CVCTS_GL_DEVICE=i`` (and glcontext's ``GLCONTEXT_DEVICE_INDEX=i``)
in its environment, so that its GL context is made on EGL device ``i``
(:func:`cvcts_eval.gl.context.get_context`). No two workers are given the same index, and
:func:`check_worker_devices` then asks every worker, before any point runs, for its host, the
EGL index and the physical device's UUID of its context and its renderer
(:func:`worker_device`, run as a task in the worker's own thread): a worker whose context failed
(an index EGL does not have), two workers on one physical GPU of one host (a cluster started by
hand, or two EGL indices of one device), or a worker on a software renderer beside GPU workers
(an EGL device list with Mesa's llvmpipe after the GPUs) stop the sweep with one line. A cluster
of software renderers only (a CPU host, the tests) may share the one device it has.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
from collections.abc import Iterator, Mapping, Sequence

from .errors import ConfigError

__all__ = ["worker_device", "ask_workers", "checked_devices", "check_worker_devices",
           "local_gpu_cluster", "device_names", "MAX_GPUS"]

#: The largest --gpus accepted (a host with more would be new to this testbed).
MAX_GPUS = 64
#: Seconds the workers have to start and make their GL contexts.
STARTUP_SECONDS = 300


def worker_device() -> dict:
    """Run in a worker: make (or reuse) its GL context and report where it is. The context's
    device must be the one ``CVCTS_GL_DEVICE`` names (``ok`` False and ``error`` otherwise)."""
    from .errors import CvctsError
    from .gl.context import DEVICE_ENV, device_index, get_context, gl_info

    out = {"pid": os.getpid(), "host": socket.gethostname(),
           "asked": os.environ.get(DEVICE_ENV) or None}
    try:
        asked = device_index()
        info = gl_info(get_context())
    except CvctsError as exc:
        return {**out, "ok": False, "error": exc.reason}
    out.update(device_index=info["device_index"], device_uuid=info["device_uuid"],
               renderer=info["renderer"], software_renderer=info["software_renderer"])
    if info["device_index"] != asked:
        return {**out, "ok": False, "error": f"its context is on EGL device "
                                             f"{info['device_index']}, not {asked}"}
    return {**out, "ok": True, "error": None}


def ask_workers(client) -> dict[str, dict]:
    """``{address: worker_device() report}`` of every worker of ``client``'s cluster, each run
    as a task pinned to its worker: a GL context is current in the thread that made it, and a
    worker's tasks run in its executor thread (``client.run`` would use another one)."""
    import time

    addresses = sorted(client.scheduler_info().get("workers", {}))
    futures = {a: client.submit(worker_device, workers=[a], allow_other_workers=False,
                                pure=False, key=f"cvcts-device-check-{a}-{os.getpid()}")
               for a in addresses}
    try:
        # one deadline for all of them (not STARTUP_SECONDS a worker, one after another)
        deadline = time.monotonic() + STARTUP_SECONDS
        return {a: f.result(timeout=max(0.1, deadline - time.monotonic()))
                for a, f in futures.items()}
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(list(futures.values()))
        raise


def checked_devices(client, *, source: str, value: str) -> list[dict]:
    """:func:`ask_workers`, then :func:`check_worker_devices`: the reports, sorted; a worker
    lost or timed out while making its context is a :class:`ConfigError` too."""
    try:
        reports = ask_workers(client)
    except Exception as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise ConfigError(source, value, f"the workers' device check failed: "
                          f"{type(exc).__name__}: {text}") from None
    return check_worker_devices(reports, source=source, value=value)


def check_worker_devices(reports: Mapping[str, Mapping], *, source: str = "--gpus",
                         value: str = "-") -> list[dict]:
    """Check :func:`worker_device`'s report from every worker (``{address: report}``); return
    them sorted by device. Raises :class:`ConfigError` (one line) for a worker whose context
    failed or is on the wrong device, and for two workers on one hardware device."""
    if not reports:
        raise ConfigError(source, value, "the cluster has no workers")
    for address, r in sorted(reports.items()):
        if not r.get("ok"):
            raise ConfigError(source, value, f"worker {address} (CVCTS_GL_DEVICE="
                                             f"{r.get('asked') or 'unset'}): {r.get('error')}")
    hardware = {a: r for a, r in reports.items() if not r.get("software_renderer")}
    if hardware and len(hardware) < len(reports):
        address = sorted(set(reports) - set(hardware))[0]
        raise ConfigError(source, value, f"worker {address} (CVCTS_GL_DEVICE="
                          f"{reports[address].get('asked') or 'unset'}) renders on "
                          f"{reports[address].get('renderer')}, a software renderer, beside GPU "
                          f"workers: give it a GPU's EGL index")
    by_device: dict = {}
    for address, r in sorted(hardware.items()):
        # the physical device where the driver names it, else its EGL index, on its host
        device = r.get("device_uuid") or f"index {r.get('device_index')}"
        by_device.setdefault((r.get("host"), device), []).append(address)
    for (host, _), addresses in sorted(by_device.items(), key=str):
        if len(addresses) > 1:
            first = reports[addresses[0]]
            indices = ", ".join(str(reports[a].get("device_index")) for a in addresses)
            which = ("the default EGL device" if first.get("device_index") is None
                     else f"one GPU (EGL {indices})")
            raise ConfigError(source, value, f"workers {', '.join(addresses)} on {host} share "
                              f"{which}, {first.get('renderer')}: give each worker its own GPU "
                              f"with CVCTS_GL_DEVICE=0, 1, ...")
    return [dict(r, address=a) for a, r in sorted(
        reports.items(), key=lambda kv: (str(kv[1].get("device_index")), kv[0]))]


def _check_count(gpus: int) -> int:
    if isinstance(gpus, bool) or not isinstance(gpus, int) or not 1 <= gpus <= MAX_GPUS:
        raise ConfigError("--gpus", str(gpus), f"must be a whole number 1 to {MAX_GPUS}")
    return gpus


@contextlib.contextmanager
def local_gpu_cluster(gpus: int, *, env: Mapping[str, str] | None = None
                      ) -> Iterator[tuple[object, list[dict]]]:
    """``(client, devices)``: a Dask cluster on this host with one single-threaded worker
    process per GPU (worker ``i`` on EGL device ``i``), checked by
    :func:`check_worker_devices`; closed on exit. ``env``: more environment for the workers."""
    from .sweep import _require_distributed

    _check_count(gpus)
    distributed = _require_distributed()
    from distributed.deploy.spec import SpecCluster

    from .gl.context import DEVICE_ENV, GLCONTEXT_ENV

    base = dict(env or {})
    # memory_limit 0: a full-size point holds GBs of buffers; Dask's default share of the RAM
    # per worker (RAM / cores) would have the nanny kill it
    workers = {f"gpu{i}": {"cls": distributed.Nanny,
                           "options": {"nthreads": 1, "memory_limit": 0,
                                       "env": {**base, DEVICE_ENV: str(i), GLCONTEXT_ENV: str(i)},
                                       "name": f"gpu{i}", "silence_logs": logging.ERROR}}
               for i in range(gpus)}
    scheduler = {"cls": distributed.Scheduler, "options": {"dashboard_address": None}}
    with contextlib.ExitStack() as stack:
        try:
            cluster = stack.enter_context(SpecCluster(workers=workers, scheduler=scheduler,
                                                      silence_logs=logging.ERROR))
            client = stack.enter_context(distributed.Client(cluster, set_as_default=False))
            client.wait_for_workers(gpus, timeout=STARTUP_SECONDS)
        except Exception as exc:   # a worker that died in EGL, a timeout, a port in use
            text = " ".join(str(exc).split()) or type(exc).__name__
            raise ConfigError("--gpus", str(gpus), f"the {gpus}-worker cluster did not start: "
                              f"{type(exc).__name__}: {text}") from None
        yield client, checked_devices(client, source="--gpus", value=str(gpus))


def device_names(devices: Sequence[Mapping]) -> str:
    """``"2 workers: 0 NVIDIA H100 ..., 1 NVIDIA H100 ..."``: the devices a sweep ran on."""
    return f"{len(devices)} worker{'s' if len(devices) != 1 else ''}: " + ", ".join(
        f"{'default' if d.get('device_index') is None else d['device_index']} "
        f"{d.get('renderer')}" for d in devices)
