"""The Dask cluster of ``sweep --executor dask``: a ``--scheduler`` given by address, or one worker
per GPU on this host (``--gpus N``, issue 11), and the check that every worker is on its own GL
device. Nothing here runs a point: that is :mod:`cvcts_eval.sweep.executors`.

**A scheduler by address.** :func:`check_scheduler_address` checks ``--scheduler``'s form before
any connection; :func:`dask_client` connects within Dask's ``distributed.comm.timeouts.connect``
(:func:`connect_timeout`: 30 s unless configured), asking the scheduler who it is first, so a
port that accepts and never answers is one line, not a hang; every worker must run one thread.

**One worker per GPU.** :func:`local_gpu_cluster` starts a Dask cluster on this host with ``N``
worker processes, one thread each, worker ``i`` with ``CVCTS_GL_DEVICE=i`` (and glcontext's
``GLCONTEXT_DEVICE_INDEX=i``) in its environment, so that its GL context is made on EGL device
``i`` (:func:`cvcts_eval.gl.context.get_context`). No two workers are given the same index.

**The device check.** :func:`checked_devices` asks every worker, before any point runs, for its
host, the EGL index and the physical device's UUID of its context and its renderer
(:func:`worker_device`, run as a task in the worker's own thread): a worker whose context failed
(an index EGL does not have), two workers on one physical GPU of one host (a cluster started by
hand, or two EGL indices of one device), or a worker on a software renderer beside GPU workers
(an EGL device list with Mesa's llvmpipe after the GPUs) stop the sweep with one line. A cluster
of software renderers only (a CPU host, the tests) may share the one device it has.

dask.distributed is an optional dependency (``cvcts_eval[distributed]``): it is imported inside
the functions that need it, never when the sweep package is imported.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import re
import socket
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from ..errors import ConfigError, CvctsError, exception_text
from ..gl.context import DEVICE_ENV, GLCONTEXT_ENV, device_index, get_context, gl_info

__all__ = ["worker_device", "ask_workers", "checked_devices", "check_worker_devices",
           "local_gpu_cluster", "device_names", "MAX_GPUS", "check_gpu_count",
           "require_distributed", "is_client", "check_scheduler_address", "connect_timeout",
           "dask_client", "close_client"]

#: The largest --gpus accepted (a host with more would be new to this testbed).
MAX_GPUS = 64
#: Seconds the workers have to start and make their GL contexts.
STARTUP_SECONDS = 300


def require_distributed():
    """The ``distributed`` module, or one :class:`ConfigError` when it is not installed."""
    try:
        import distributed   # optional (cvcts_eval[distributed]): loaded only for Dask
    except ImportError:
        raise ConfigError("--executor", "dask", "needs dask.distributed, which is not "
                                                "installed: install cvcts_eval[distributed]"
                          ) from None
    return distributed


def close_client(client, timeout: float = 10) -> None:
    with contextlib.suppress(Exception):
        client.close(timeout=timeout)


# --------------------------------------------------------------------------------------------
# a scheduler given by address


#: HOST:PORT of a scheduler address (a name, an IPv4 address or a bracketed IPv6 one).
_HOST_PORT = re.compile(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_](?:[A-Za-z0-9_.-]{0,252}[A-Za-z0-9_])?)"
                        r":([0-9]{1,5})")
_ADDRESS_EXAMPLE = "a scheduler address such as tcp://host:8786 (or host:8786)"


def _shown(text: str) -> str:
    """``text`` for an error's key: on one line and short."""
    shown = text if text.isprintable() else ascii(text)
    return shown if len(shown) <= 120 else shown[:117] + "..."


def is_client(scheduler: Any) -> bool:
    """Whether ``scheduler`` is a ``distributed.Client`` (without importing distributed)."""
    distributed = sys.modules.get("distributed")
    return distributed is not None and isinstance(scheduler, distributed.Client)


def check_scheduler_address(address: Any) -> str:
    """A ``--scheduler`` address as Dask connects to it (``host:port`` gets ``tcp://``), checked
    before any connection: anything else is one :class:`ConfigError`."""
    if not isinstance(address, str):
        raise ConfigError("--scheduler", _shown(repr(address)), f"expected {_ADDRESS_EXAMPLE}")
    key = _shown(address)
    text = address.strip()
    if not text or len(text) > 1000 or any(c.isspace() or not c.isprintable() for c in text):
        raise ConfigError("--scheduler", key, f"is not {_ADDRESS_EXAMPLE}")
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    if not re.fullmatch(r"[a-z][a-z0-9+.-]{0,19}", scheme):
        raise ConfigError("--scheduler", key, f"is not {_ADDRESS_EXAMPLE}")
    if scheme == "inproc":   # a scheduler of this process (LocalCluster(processes=False))
        if not re.fullmatch(r"[A-Za-z0-9_.:/\[\]-]+", rest):
            raise ConfigError("--scheduler", key, f"is not {_ADDRESS_EXAMPLE}")
        return text
    # optional dependency, loaded only for --executor dask
    from distributed.comm.registry import backends, get_backend

    try:
        get_backend(scheme)
    except (ValueError, ImportError):
        raise ConfigError("--scheduler", key, f"has the scheme {scheme}://, which this Dask "
                          f"does not know (it knows {', '.join(sorted(backends))})") from None
    match = _HOST_PORT.fullmatch(rest)
    if match is None:
        raise ConfigError("--scheduler", key, f"is not {_ADDRESS_EXAMPLE}: expected "
                                              f"HOST:PORT after {scheme}://")
    if not 1 <= int(match.group(2)) <= 65535:
        raise ConfigError("--scheduler", key, f"has the port {match.group(2)}: a port is 1 to "
                                              f"65535")
    return f"{scheme}://{rest}"


def connect_timeout() -> float:
    """Seconds a scheduler has to accept the connection and answer (Dask's
    ``distributed.comm.timeouts.connect``, 30 s unless configured)."""
    # optional dependency, loaded only for --executor dask
    import dask.config
    from dask.utils import parse_timedelta

    value = dask.config.get("distributed.comm.timeouts.connect", 30)
    try:
        seconds = parse_timedelta(value, "s")
    except (TypeError, ValueError, KeyError):
        seconds = None
    if not isinstance(seconds, (int, float)) or not 0 < seconds <= 86400:
        raise ConfigError("distributed.comm.timeouts.connect", _shown(str(value)),
                          "must be a duration of more than 0 s and at most a day (Dask's "
                          "config, e.g. DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=30s)")
    return float(seconds)


def _within(seconds: float, fn, *args, **kwargs) -> tuple[bool, Any, BaseException | None]:
    """Run ``fn`` in a daemon thread for at most ``seconds``: ``(finished, result, error)``.
    A call still running then is left behind (it cannot keep the process alive)."""
    box: dict[str, Any] = {}

    def run():
        try:
            box["result"] = fn(*args, **kwargs)
        except BaseException as exc:   # handed to the caller
            box["error"] = exc

    thread = threading.Thread(target=run, name="cvcts-scheduler-connect", daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        return False, None, None
    return True, box.get("result"), box.get("error")


def _ask_identity(address: str, timeout: float) -> Any:
    """Connect to ``address`` and ask who answers there, all within ``timeout`` seconds (Dask's
    own connect bounds the TCP connection but not the handshake after it: a port that accepts
    and never answers would wait for ever)."""
    # optional dependency, loaded only for --executor dask
    from distributed.comm import connect
    from distributed.security import Security

    args = Security().get_connection_args("client")

    async def ask():
        comm = await connect(address, timeout=timeout, **args)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded():
        # a second over Dask's own connect timeout: its "timed out" wins while connecting
        return await asyncio.wait_for(ask(), timeout + 1)

    return asyncio.run(bounded())


def _forget_half_made(error: BaseException) -> None:
    """A ``distributed.Client`` whose constructor raised is left half made, referenced from the
    error's traceback: when it is collected at exit its ``__del__`` waits twice its timeout for
    an event loop that is gone and prints a traceback. Close it now, while its loop runs."""
    client_class = require_distributed().Client
    tb, seen = error.__traceback__, set()
    while tb is not None:
        obj = tb.tb_frame.f_locals.get("self")
        if isinstance(obj, client_class) and id(obj) not in seen:
            seen.add(id(obj))
            close_client(obj, timeout=5)
            with contextlib.suppress(Exception):
                obj.status = "closed"   # its __del__ then has nothing to do
        tb = tb.tb_next
    error.__traceback__ = None


def _make_client(address: str, timeout: float, state: dict):
    """``distributed.Client(address)``, run in a thread of its own by :func:`_connect`; a client
    made after :func:`_connect` gave up on it (``state["abandoned"]``) is closed again."""
    client_class = require_distributed().Client
    try:
        client = client_class(address, timeout=timeout, set_as_default=False)
    except BaseException as exc:
        _forget_half_made(exc)
        raise
    if state.get("abandoned"):
        close_client(client)
        return None
    return client


def _check_identity(key: str, timeout: float, finished: bool, reply: Any,
                    error: BaseException | None) -> None:
    """One :class:`ConfigError` unless a Dask scheduler answered :func:`_ask_identity`."""
    if not finished or isinstance(error, TimeoutError):
        raise ConfigError("--scheduler", key, f"no Dask scheduler answered within "
                          f"{timeout:g} s: the port accepts connections but does not speak "
                          f"Dask's protocol (the wait is Dask's "
                          f"distributed.comm.timeouts.connect)")
    if isinstance(error, OSError):   # refused, unreachable, closed, timed out connecting
        raise ConfigError("--scheduler", key, f"cannot connect: {exception_text(error)}")
    if error is not None:   # garbage for a handshake (an HTTP server), a broken backend
        raise ConfigError("--scheduler", key, f"cannot talk to a Dask scheduler there: "
                                              f"{exception_text(error)}")
    if not isinstance(reply, dict) or "workers" not in reply:
        kind = reply.get("type") if isinstance(reply, dict) else None
        what = (f"a Dask {str(kind).lower()}, not the scheduler: give the scheduler's "
                f"address" if kind in ("Worker", "Nanny")
                else "something answers there, but not a Dask scheduler")
        raise ConfigError("--scheduler", key, what)


def _connect(address: str, timeout: float):
    """A ``distributed.Client`` of the scheduler at ``address`` (checked by
    :func:`check_scheduler_address`), or one :class:`ConfigError` within about ``timeout`` s:
    the scheduler is asked who it is first (bounded), then the client is made (bounded too)."""
    require_distributed()
    key = _shown(address)
    started = time.monotonic()
    if not address.startswith("inproc://"):
        _check_identity(key, timeout, *_within(timeout + 5, _ask_identity, address, timeout))
    remaining = max(5.0, timeout - (time.monotonic() - started))
    state: dict = {}
    finished, client, error = _within(remaining + 10, _make_client, address, remaining, state)
    if not finished:
        state["abandoned"] = True
        raise ConfigError("--scheduler", key, f"the scheduler answered, but a client could not "
                                              f"connect within {remaining:g} s")
    if error is not None:
        if isinstance(error, Exception):
            raise ConfigError("--scheduler", key, f"cannot connect: {exception_text(error)}")
        raise error
    return client


def dask_client(scheduler: Any):
    """``(client, owned)`` for ``scheduler`` (an address or a ``distributed.Client``), checked:
    every worker must run one task at a time (one GL context per process)."""
    if is_client(scheduler):
        client, owned = scheduler, False
    else:
        address = check_scheduler_address(scheduler)
        client, owned = _connect(address, connect_timeout()), True
    try:
        workers = client.scheduler_info().get("workers", {})
    except Exception as exc:
        if owned:
            close_client(client)
        raise ConfigError("--scheduler", _shown(str(scheduler)), f"the scheduler did not list "
                          f"its workers: {exception_text(exc)}") from None
    crowded = [(addr, w.get("nthreads")) for addr, w in workers.items()
               if (w.get("nthreads") or 1) > 1]
    if crowded:
        if owned:
            close_client(client)
        addr, n = crowded[0]
        raise ConfigError("--scheduler", _shown(str(scheduler)), f"worker {addr} runs {n} "
                          "threads; each worker process holds one GL context and must run one "
                          "task at a time: start workers with --nthreads 1")
    return client, owned


# --------------------------------------------------------------------------------------------
# the workers' devices


def worker_device() -> dict:
    """Run in a worker: make (or reuse) its GL context and report where it is. The context's
    device must be the one ``CVCTS_GL_DEVICE`` names (``ok`` False and ``error`` otherwise)."""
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
        raise ConfigError(source, value, f"the workers' device check failed: "
                          f"{exception_text(exc)}") from None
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


def check_gpu_count(gpus: int) -> int:
    """``--gpus``: a whole number 1 to :data:`MAX_GPUS`, else one :class:`ConfigError`."""
    if isinstance(gpus, bool) or not isinstance(gpus, int) or not 1 <= gpus <= MAX_GPUS:
        raise ConfigError("--gpus", str(gpus), f"must be a whole number 1 to {MAX_GPUS}")
    return gpus


@contextlib.contextmanager
def local_gpu_cluster(gpus: int, *, env: Mapping[str, str] | None = None
                      ) -> Iterator[tuple[object, list[dict]]]:
    """``(client, devices)``: a Dask cluster on this host with one single-threaded worker
    process per GPU (worker ``i`` on EGL device ``i``), checked by
    :func:`check_worker_devices`; closed on exit. ``env``: more environment for the workers."""
    check_gpu_count(gpus)
    distributed = require_distributed()
    # optional dependency, loaded only for --gpus
    from distributed.deploy.spec import SpecCluster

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
            raise ConfigError("--gpus", str(gpus), f"the {gpus}-worker cluster did not start: "
                              f"{exception_text(exc)}") from None
        yield client, checked_devices(client, source="--gpus", value=str(gpus))


def device_names(devices: Sequence[Mapping]) -> str:
    """``"2 workers: 0 NVIDIA H100 ..., 1 NVIDIA H100 ..."``: the devices a sweep ran on."""
    return f"{len(devices)} worker{'s' if len(devices) != 1 else ''}: " + ", ".join(
        f"{'default' if d.get('device_index') is None else d['device_index']} "
        f"{d.get('renderer')}" for d in devices)
