"""A frame: one G-buffer, shared, then every shadow method reads it and writes its shadow buffer.

The frame renderer owns the scene buffers, the G-buffer pass and one instance of each method
(looked up in :mod:`cvcts_eval.methods`); it hands each method what it reads, and times every pass
with one timer query each. The G-buffer is its own figure (``deferred_rendering_ms``), so each
method's cost is reported with it (``total_draw_gpu_ms``, the thesis's figure) and without it
(``shadow_method_gpu_ms``). Methods' passes run in the thesis's order: the scene-only passes
(voxelization, shadow maps), then the G-buffer, then the screen-space passes.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import contextmanager

import numpy as np

from ..config import check_render_against_gl
from ..methods import SUBJECT, method_class
from .context import check_error, get_context, gl_info, park
from .gbuffer import GBufferSettings, gbuffer_pass
from .geometry import SceneBuffers
from .timing import PassTimer
from .work import WorkCounters, compiled_in

__all__ = ["FrameRenderer", "GBUFFER_PASS", "method_figures"]

#: The shared G-buffer pass's name in the timings (the thesis's "Deferred Rendering").
GBUFFER_PASS = "deferred_rendering"


class _MethodTimer:
    """The frame's timer as one method sees it: its pass names, prefixed with the method's."""

    def __init__(self, timer: PassTimer, prefix: str):
        self.timer, self.prefix = timer, prefix

    @contextmanager
    def measure(self, name: str):
        with self.timer.measure(f"{self.prefix}.{name}"):
            yield


class FrameRenderer:
    """Renders one scene: the shared G-buffer and the named shadow methods, every frame.

    Parameters
    ----------
    scene : cvcts_eval.scene.Scene
    methods : sequence of str
        Registry names (:data:`cvcts_eval.methods.REGISTRY`), in the order they run; by default
        the method under test (:data:`cvcts_eval.methods.SUBJECT`) alone.
    ctx : moderngl.Context, optional
        Defaults to the process's context.
    origin : (3,) float, optional
        The render origin, subtracted in float64 before anything becomes float32; defaults to
        the scene's. ``(0, 0, 0)`` sends world coordinates to the GPU (tests show why not).
    options : mapping, optional
        ``{method name: {keyword: value}}`` passed to that method's constructor.
    """

    def __init__(self, scene, methods: Sequence[str] = (SUBJECT,), ctx=None, *, origin=None,
                 options=None):
        self.ctx = ctx or get_context()
        self.scene = scene
        self.info = gl_info(self.ctx)
        check_render_against_gl(scene.config, self.info)   # before anything is allocated
        self.origin = np.asarray(scene.render_origin if origin is None else origin, np.float64)
        self.names = tuple(methods)
        classes = {name: method_class(name) for name in self.names}
        self.buffers = self.gbuffer = self.timer = self.work = None
        self.methods: dict = {}
        options = options or {}
        try:
            cfg = scene.config
            if cfg.render.count_work:
                self.work = WorkCounters(self.ctx)
            self.buffers = SceneBuffers(self.ctx, scene, self.origin)
            with compiled_in(self.work):   # every program of the frame counts, or none does
                self.gbuffer = gbuffer_pass(self.ctx, self.buffers, GBufferSettings(
                    width=cfg.render.width, height=cfg.render.height, kind=cfg.render.gbuffer))
                for name, cls in classes.items():
                    self.methods[name] = cls(self.ctx, scene, self.buffers, self.origin,
                                             **options.get(name, {}))
            passes = [GBUFFER_PASS] + [f"{name}.{p}" for name, m in self.methods.items()
                                       for p in m.passes]
            self.timer = PassTimer(self.ctx, passes)
            check_error(self.ctx, "frame allocation")
        except BaseException:
            self.release()   # a failed compile or allocation must not strand the others
            raise
        self._prepared_key = ...
        self._view = None
        self._read = None
        self._work_read = None

    def frame(self, camera_position=None) -> dict:
        """Render one frame; return every pass's time (``"deferred_rendering_ms"``,
        ``"<method>.<pass>_ms"``; None where a result was rejected) and ``total_draw_cpu_ms``.

        ``camera_position`` moves the methods' camera-centred structures (cascades), not the
        view, for stability experiments. CPU work happens before the timed passes, once while
        the camera stays put, so the timer queries measure GPU work, not Python. Under
        ``[timing] motion = "dynamic"`` every frame counts as one in which the geometry moved
        (``buffers.version`` is bumped), so no method reuses what it drew the frame before.
        """
        key = None if camera_position is None else tuple(map(float, camera_position))
        if self._view is None:   # the view camera never moves: its uniforms (and the compute
            # G-buffer's queue bound, a pass over every triangle) are formed once
            self._view = self.gbuffer.prepare(self.scene.config.camera, self.origin)
        if key != self._prepared_key:
            for method in self.methods.values():
                method.prepare(camera_position)
            self._prepared_key = key
        if self.scene.config.timing.motion == "dynamic":
            self.buffers.version += 1   # as if the geometry moved: nothing drawn may be reused
        timers = {name: _MethodTimer(self.timer, name) for name in self.methods}
        if self.work is not None:
            self.work.reset()   # this frame's counts only

        def passes(timer):
            for name, method in self.methods.items():
                method.run_before_gbuffer(timers[name])
            with timer.measure(GBUFFER_PASS):
                self.gbuffer.run(self._view)
            for name, method in self.methods.items():
                method.run_after_gbuffer(timers[name], self.gbuffer)

        record = self.timer.frame(passes)
        check_error(self.ctx, "frame")
        self._read = self._work_read = None
        return record

    def method_figures(self, frame: dict, name: str) -> dict:
        """One method's view of a frame's timings, in the thesis's figures: its passes,
        ``deferred_rendering_ms``, ``shadow_method_gpu_ms`` (its passes alone),
        ``total_draw_gpu_ms`` (with the G-buffer) and ``total_draw_cpu_ms``."""
        return method_figures(frame, name, self.methods[name].passes)

    def read_gbuffer(self) -> dict[str, np.ndarray]:
        """The last frame's G-buffer (read back once per frame, shared by every method)."""
        if self._read is None:
            self._read = self.gbuffer.read(self.origin)
        return self._read

    def work_counts(self, name: str) -> dict[str, int]:
        """The last frame's work counts (``[render] count_work``) of the shared G-buffer and of
        method ``name``: ``{"gbuffer.triangles": n, "<name>.<pass>.<counter>": n, ...}``; {}
        when the frame does not count."""
        if self.work is None:
            return {}
        if self._work_read is None:   # read back once a frame, shared by every method
            self._work_read = self.work.read()
        return {k: v for k, v in self._work_read.items()
                if k.startswith(("gbuffer.", f"{name}."))}

    def read(self, name: str) -> dict[str, np.ndarray]:
        """The G-buffer and method ``name``'s buffers of the last frame."""
        return {**self.read_gbuffer(), **self.methods[name].read()}

    def release(self):
        park(self.ctx)
        for part in (*self.methods.values(), self.gbuffer, self.timer, self.buffers, self.work):
            if part is not None:
                part.release()
        self.methods = {}
        self.gbuffer = self.timer = self.buffers = self.work = None


def method_figures(frame: dict, name: str, passes: Sequence[str]) -> dict:
    """See :meth:`FrameRenderer.method_figures` (a function, for frames read back from files)."""
    out = {}
    own = []
    for p in passes:
        out[f"{p}_ms"] = value = frame.get(f"{name}.{p}_ms")
        own.append(value)
    gbuffer = frame.get(f"{GBUFFER_PASS}_ms")
    out[f"{GBUFFER_PASS}_ms"] = gbuffer
    out["shadow_method_gpu_ms"] = None if None in own else sum(own)
    out["total_draw_gpu_ms"] = (None if out["shadow_method_gpu_ms"] is None or gbuffer is None
                                else out["shadow_method_gpu_ms"] + gbuffer)
    out["total_draw_cpu_ms"] = frame.get("total_draw_cpu_ms")
    return out
