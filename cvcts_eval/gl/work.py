"""Work counters (``[render] count_work``): every pass counts the work it does (triangles read,
voxels stored, cone samples and the words or texels they read, shadow-map texels written, PCF
taps...), a count that does not depend on the GPU's speed, so llvmpipe gives the figures an H100
would (up to float rounding at cell faces).

The counters are one storage buffer (binding :data:`WORK_BINDING`) of 64-bit counts, two uints
a slot (low word, carry), added to by ``shaders/include/work.glsl``'s ``WORK_ADD(slot, n)``. Their
names are declared once, here for the G-buffer and in each method's module
(``WORK_COUNTERS``); ``name[n]`` declares ``n`` slots (``name.c0`` .. per cascade or map). The
shaders see each name as a define, ``WORK_`` + the name in capitals with ``.`` as ``_`` (its
first slot), and ``COUNT_WORK``: the frame renderer compiles every program of a frame inside
:func:`compiled_in`, so no pass can be left out, and with counting off the macros compile to
nothing (no cost, no buffer). Counts a pass knows on the CPU (the triangles of a raster draw) are
added with :meth:`WorkCounters.add`. Counts are reset at the start of every frame: a run's counts
are those of its last frame, the one whose buffers are scored.
"""

from __future__ import annotations

import contextlib
import contextvars
import re
from collections.abc import Iterable, Iterator

import numpy as np

__all__ = ["WORK_BINDING", "GBUFFER_COUNTERS", "WorkSlots", "WorkCounters", "compiled_in",
           "active", "work_slots", "define_name"]

#: The storage-buffer binding of the counters (the passes use 0-4).
WORK_BINDING = 7
#: The shared G-buffer's counters: triangles it reads (the compute G-buffer reads each twice, a
#: phase for depth and one for the triangle), and fragments shaded (raster, overdraw included)
#: or covered pixels depth-tested (compute).
GBUFFER_COUNTERS = ("gbuffer.triangles", "gbuffer.fragments")

_NAME = re.compile(r"^([a-z][a-z0-9_]*(?:\.[a-z][a-z0-9_]*)*)(?:\[([1-9][0-9]?)\])?$")


def define_name(counter: str) -> str:
    """The shaders' name of a counter: ``cvcts.cone.samples`` -> ``WORK_CVCTS_CONE_SAMPLES``."""
    return "WORK_" + counter.upper().replace(".", "_")


class WorkSlots:
    """The slot table of some counter declarations: ``names`` (``pass.counter`` or
    ``pass.counter[n]``) in order, each with its first slot and its number of slots."""

    def __init__(self, declarations: Iterable[str]):
        self.base: dict[str, int] = {}
        self.count: dict[str, int] = {}
        slot = 0
        for text in declarations:
            match = _NAME.match(text)
            if match is None:
                raise ValueError(f"work counter {text!r}: expected 'pass.counter' or "
                                 f"'pass.counter[n]' in lower case")
            name, n = match.group(1), int(match.group(2) or 0)
            if name in self.base:
                raise ValueError(f"work counter {name!r} declared twice")
            self.base[name], self.count[name] = slot, n
            slot += max(n, 1)
        self.slots = slot

    def defines(self) -> dict[str, int]:
        """The shaders' defines: ``COUNT_WORK``, ``WORK_BINDING`` and each counter's first slot."""
        out = {"COUNT_WORK": 1, "WORK_BINDING": WORK_BINDING}
        out.update({define_name(name): b for name, b in self.base.items()})
        return out

    def totals(self, counts: np.ndarray) -> dict[str, int]:
        """``{name: total}`` of ``counts`` (one int per slot), and ``name.cK`` of every slot of a
        counter declared with ``[n]``."""
        out = {}
        for name, base in self.base.items():
            n = self.count[name]
            out[name] = int(counts[base:base + max(n, 1)].sum())
            for k in range(n):
                out[f"{name}.c{k}"] = int(counts[base + k])
        return out


def work_slots() -> WorkSlots:
    """The slots of the G-buffer's counters and every registered method's ``WORK_COUNTERS``."""
    from ..methods import method_module, method_names   # gl is below methods; late

    declared = list(GBUFFER_COUNTERS)
    for name in method_names():
        declared += list(getattr(method_module(name), "WORK_COUNTERS", ()))
    return WorkSlots(declared)


class WorkCounters:
    """The counters' storage buffer and the CPU-side counts of one frame renderer."""

    def __init__(self, ctx, slots: WorkSlots | None = None):
        self.ctx, self.slots = ctx, slots or work_slots()
        self.buffer = ctx.buffer(reserve=8 * self.slots.slots)
        self._cpu = np.zeros(self.slots.slots, np.int64)
        self.reset()

    def reset(self) -> None:
        """Zero every count (at the start of a frame) and bind the buffer."""
        self.buffer.clear()
        self._cpu[:] = 0
        self.buffer.bind_to_storage_buffer(WORK_BINDING)

    def add(self, name: str, n: int, index: int = 0) -> None:
        """Add ``n`` to counter ``name`` (slot ``index`` of a counter of several) from the CPU."""
        count = self.slots.count[name]
        if not 0 <= index < max(count, 1):
            raise IndexError(f"work counter {name!r} has {max(count, 1)} slots, not {index + 1}")
        self._cpu[self.slots.base[name] + index] += int(n)

    def read(self) -> dict[str, int]:
        """The last frame's totals (:meth:`WorkSlots.totals`), GPU and CPU counts together."""
        words = np.frombuffer(self.buffer.read(), np.uint32).reshape(-1, 2).astype(np.int64)
        return self.slots.totals(words[:, 0] + (words[:, 1] << 32) + self._cpu)

    def release(self) -> None:
        self.buffer.release()


_ACTIVE: contextvars.ContextVar[WorkCounters | None] = contextvars.ContextVar(
    "cvcts_work_counters", default=None)


@contextlib.contextmanager
def compiled_in(work: WorkCounters | None) -> Iterator[None]:
    """Compile every program loaded inside with ``work``'s counters (None: without), and let the
    passes built inside find ``work`` (:func:`active`) for their CPU counts."""
    token = _ACTIVE.set(work)
    try:
        yield
    finally:
        _ACTIVE.reset(token)


def active() -> WorkCounters | None:
    """The counters the passes being built count into (see :func:`compiled_in`), or None."""
    return _ACTIVE.get()
