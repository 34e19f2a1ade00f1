"""GPU timer queries around each pass, per frame, with implausible results rejected.

A GL_TIME_ELAPSED query measures the GPU time between its begin and end. Results that cannot be
real (under 1 us, 2^32 ns or more — llvmpipe's first query returned exactly 2^32 — or over 10 s) are
recorded as ``None`` and left out of every mean, never averaged.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

__all__ = ["PassTimer", "plausible_ns"]

_MAX_PLAUSIBLE_NS = 10_000_000_000
#: No pass of a frame takes less than a microsecond on any GPU (llvmpipe has returned 1 ns).
_MIN_PLAUSIBLE_NS = 1_000


def plausible_ns(ns) -> bool:
    """moderngl reads GL_QUERY_RESULT as 32 bits, so 2^32 - 1 and above cannot be real."""
    return ns is not None and _MIN_PLAUSIBLE_NS <= ns < min(2**32 - 1, _MAX_PLAUSIBLE_NS)


def _query_pool(ctx) -> list:
    """Free timer queries of the context. moderngl 5.13 cannot delete a query, so released
    timers hand theirs back here for the next renderer instead of leaking them."""
    extra = getattr(ctx, "extra", None)
    if extra is None:
        ctx.extra = extra = {}
    return extra.setdefault("free_time_queries", [])


class PassTimer:
    """One timer query per pass, reused every frame (and by later timers of the context)."""

    def __init__(self, ctx, passes):
        self.ctx = ctx
        pool = _query_pool(ctx)
        self.queries = {name: pool.pop() if pool else ctx.query(time=True) for name in passes}

    @contextmanager
    def measure(self, name: str):
        with self.queries[name]:
            yield

    def frame(self, run_passes) -> dict:
        """Run one frame (``run_passes(timer)``), finish the GPU, return each pass's time in ms
        (``<pass>_ms``, None where the result was rejected) and ``total_draw_cpu_ms``, the wall
        time of the whole frame with the GPU finished. Totals per method are the frame
        renderer's business (:func:`cvcts_eval.gl.frame.method_figures`)."""
        start = time.perf_counter()
        run_passes(self)
        self.ctx.finish()
        cpu_ms = (time.perf_counter() - start) * 1e3
        record = {}
        for name, query in self.queries.items():
            ns = query.elapsed
            record[f"{name}_ms"] = ns / 1e6 if plausible_ns(ns) else None
        record["total_draw_cpu_ms"] = cpu_ms
        return record

    def release(self):
        _query_pool(self.ctx).extend(self.queries.values())
        self.queries = {}
