"""The CVCTS frame: voxelization, deferred rendering, cone tracing (thesis 3), pass by pass.

The pipeline owns the passes and hands each what it reads; no pass reaches into another's
textures. Everything on the GPU is relative to the scene's render origin (float64 on the CPU).
"""

from __future__ import annotations

import numpy as np

from ..cascades import build_cascades, cascade_memory_bytes
from ..config import check_against_gl
from .cone_trace import ConeTracePass, ConeTraceSettings
from .context import check_error, get_context, gl_info, park
from .raw import available_video_memory_kib
from .gbuffer import GBufferPass, GBufferSettings
from .geometry import SceneBuffers
from .timing import PassTimer
from .voxelize import VoxelizePass, VoxelizeSettings

__all__ = ["CvctsRenderer"]


class CvctsRenderer:
    """Renders one scene with CVCTS. Create once, call :meth:`frame` per frame.

    Parameters
    ----------
    scene : cvcts_eval.scene.Scene
    ctx : moderngl.Context, optional
        Defaults to the process's context (:func:`cvcts_eval.gl.context.get_context`).
    cull_objects : bool
        Skip objects whose bounds miss a cascade's box when voxelizing it.
    origin : (3,) float, optional
        The render origin, subtracted in float64 before anything becomes float32. Defaults to
        the scene's (:attr:`Scene.render_origin`); ``(0, 0, 0)`` sends world coordinates to the
        GPU, which tests use to show what the subtraction prevents.
    """

    def __init__(self, scene, ctx=None, *, cull_objects: bool = True, origin=None):
        self.ctx = ctx or get_context()
        self.scene = scene
        cfg, cv = scene.config, scene.config.cvcts
        self.info = gl_info(self.ctx)
        check_against_gl(cfg, self.info)   # before anything is allocated
        self.origin = np.asarray(scene.render_origin if origin is None else origin, np.float64)
        self.buffers = self.voxelize = self.gbuffer = self.cone_trace = self.timer = None
        try:
            self._allocate(cfg, cv, cull_objects)
        except BaseException:
            self.release()   # a failed compile or allocation must not strand the others
            raise
        self.cascades = None
        self._prepared = None

    def _allocate(self, cfg, cv, cull_objects) -> None:
        self.buffers = SceneBuffers(self.ctx, self.scene, self.origin)
        w, h = cfg.render.width, cfg.render.height
        free_before = available_video_memory_kib(self.ctx)
        self.voxelize = VoxelizePass(self.ctx, self.buffers, VoxelizeSettings(
            cv.cascade_resolution, cv.cascade_count, cv.voxelization, cv.msaa_samples,
            cv.voxel_format, cull_objects, cv.clear))
        self.ctx.finish()
        free_after = available_video_memory_kib(self.ctx)
        self.measured_cascade_bytes = (None if free_before is None or free_after is None
                                       else (free_before - free_after) * 1024)
        self.gbuffer = GBufferPass(self.ctx, self.buffers, GBufferSettings(w, h))
        self.cone_trace = ConeTracePass(self.ctx, ConeTraceSettings(
            w, h, cv.cone_aperture_deg, cv.resolved_max_distance(), cv.step_factor,
            cv.start_bias_voxels, cv.occlusion_gain, cv.cone_trace_shader))
        self.timer = PassTimer(self.ctx)
        check_error(self.ctx, "renderer allocation")

    def cascades_for(self, camera_position=None):
        cv = self.scene.config.cvcts
        position = self.scene.config.camera.position if camera_position is None else camera_position
        return build_cascades(position, cv.cascade_size, cv.cascade_count, cv.cascade_resolution,
                              bytes_per_voxel=cv.bytes_per_voxel, snap=cv.snap)

    def frame(self, camera_position=None) -> dict:
        """Render one frame; return its timings (ms; None where a query result was rejected).

        ``camera_position`` moves the cascades (not the view) for stability experiments. All CPU
        work (cascade snapping, offsets, culling, uniform arrays) happens before the timed passes,
        so the timer queries measure GPU work, not Python.
        """
        cfg = self.scene.config
        key = None if camera_position is None else tuple(map(float, camera_position))
        if self._prepared is None or self._prepared[0] != key:
            cascades = self.cascades_for(camera_position)
            view_projection = self.gbuffer.prepare(cfg.camera, self.origin)
            self._prepared = (key, cascades, view_projection,
                              self.voxelize.prepare(cascades, self.origin),
                              self.cone_trace.prepare(cascades, self.origin, cfg.light))
        _, cascades, view_projection, voxel_plan, cone_plan = self._prepared

        def passes(timer):
            with timer.measure("voxelization"):
                self.voxelize.run(voxel_plan)
            with timer.measure("deferred_rendering"):
                self.gbuffer.run(view_projection)
            with timer.measure("cone_tracing"):
                self.cone_trace.run(self.gbuffer, self.voxelize.textures, cone_plan)

        record = self.timer.frame(passes)
        check_error(self.ctx, "frame")
        self.cascades = cascades
        return record

    def voxels(self, index: int) -> np.ndarray:
        """(R, R, R) bool occupancy of cascade ``index`` after the last frame, [x, y, z]."""
        return self.voxelize.read(index)

    def read_outputs(self) -> dict[str, np.ndarray]:
        """Read the last frame's buffers back (once)."""
        out = self.gbuffer.read(self.origin)
        out.update(self.cone_trace.read())
        return out

    def memory(self) -> dict:
        cv = self.scene.config.cvcts
        per = cascade_memory_bytes(cv.cascade_resolution, cv.bytes_per_voxel)
        return {"cascade_bytes_theoretical": per, "cascades": cv.cascade_count,
                "total_bytes_theoretical": per * cv.cascade_count,
                "total_mb_theoretical": per * cv.cascade_count / 2**20,
                "texture_format": cv.voxel_format,
                "allocated_texel_bytes": sum(t.width * t.height * t.depth * t.components
                                             for t in self.voxelize.textures),
                # the driver's own figure (GL_NVX_gpu_memory_info, NVIDIA), None elsewhere
                "driver_reported_bytes": self.measured_cascade_bytes}

    def record_extras(self) -> dict:
        """What this method adds to its run record."""
        return {"objects_culled_per_cascade": list(self.voxelize.culled)}

    def release(self):
        park(self.ctx)
        for part in (self.voxelize, self.gbuffer, self.cone_trace, self.timer, self.buffers):
            if part is not None:
                part.release()
