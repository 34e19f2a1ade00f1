"""The CVCTS method on the GPU: voxelization, then cone tracing over the shared G-buffer (thesis 3).

:class:`CvctsMethod` is the ``cvcts`` entry of the method registry (:mod:`cvcts_eval.methods`);
the frame renderer (:mod:`cvcts_eval.gl.frame`) runs it beside the shared G-buffer. The pass
order is the thesis's: voxelization (:mod:`.passes.voxelize`), deferred rendering, cone tracing
(:mod:`.passes.cone_trace`); the cascades are :mod:`.cascades`. Everything on the GPU is
relative to the render origin (float64 on the CPU).
"""

from __future__ import annotations

import numpy as np

from ...gl.context import check_error, gl_info, park
from ...gl.raw import available_video_memory_kib
from ...images import distance_image, samples_image, write_png
from .cascades import build_cascades, cascade_memory_bytes
from .passes.cone_trace import ConeTracePass, ConeTraceSettings
from .passes.voxelize import VoxelizePass, VoxelizeSettings
from .settings import check_against_gl

__all__ = ["CvctsMethod"]


class CvctsMethod:
    """Voxel cascades and cone-traced shadows, reading the shared G-buffer.

    Parameters
    ----------
    ctx, scene, geometry, origin
        As the frame renderer hands them (see :class:`cvcts_eval.methods.ShadowMethod`). The
        work skips are settings of the scene's ``[cvcts]`` section.
    """

    passes = ("voxelization", "cone_tracing")

    def __init__(self, ctx, scene, geometry, origin, brick_dilate: bool = True):
        # brick_dilate: off only in tests, to show the empty-space skip needs the dilated level
        self.ctx, self.scene, self.geometry = ctx, scene, geometry
        self.origin = np.asarray(origin, np.float64)
        cfg, cv = scene.config, scene.config.cvcts
        self.info = gl_info(ctx)
        check_against_gl(cfg, self.info)   # before anything is allocated
        self.voxelize = self.cone_trace = None
        try:
            free_before = available_video_memory_kib(ctx)
            self.voxelize = VoxelizePass(ctx, geometry,
                                         VoxelizeSettings.from_config(cv, brick_dilate))
            ctx.finish()
            free_after = available_video_memory_kib(ctx)
            self.measured_cascade_bytes = (None if free_before is None or free_after is None
                                           else (free_before - free_after) * 1024)
            self.cone_trace = ConeTracePass(ctx, ConeTraceSettings.from_config(
                cv, cfg.render.width, cfg.render.height))
            check_error(ctx, "CVCTS allocation")
        except BaseException:
            self.release()
            raise
        self.cascades = None
        self._plan = None

    def cascades_for(self, camera_position=None):
        cv = self.scene.config.cvcts
        position = self.scene.config.camera.position if camera_position is None else camera_position
        return build_cascades(position, cv.cascade_size, cv.cascade_count, cv.cascade_resolution,
                              bytes_per_voxel=cv.bytes_per_voxel, snap=cv.snap)

    def prepare(self, camera_position=None) -> None:
        """Cascade snapping, grid offsets, culling and uniform arrays, before the timed passes."""
        cascades = self.cascades_for(camera_position)
        self._plan = (cascades, self.voxelize.prepare(cascades, self.origin),
                      self.cone_trace.prepare(cascades, self.origin, self.scene.config.light))

    def run_before_gbuffer(self, timer) -> None:
        cascades, voxel_plan, _ = self._plan
        with timer.measure("voxelization"):
            self.voxelize.run(voxel_plan, self.geometry.version)
        self.cascades = cascades

    def run_after_gbuffer(self, timer, gbuffer) -> None:
        with timer.measure("cone_tracing"):
            v = self.voxelize
            cv = self.scene.config.cvcts
            # (the coarse level may exist for the "bricks" clear alone)
            bricks = (v.bricks, v.brick_side) if cv.empty_skip and v.bricks is not None else None
            self.cone_trace.run(gbuffer, v.textures, self._plan[2], bricks, table=v.table)

    def voxels(self, index: int) -> np.ndarray:
        """(R, R, R) bool occupancy of cascade ``index`` after the last frame, [x, y, z]."""
        return self.voxelize.read(index)

    def occupied(self, index: int) -> np.ndarray:
        """(N, 3) indices of cascade ``index``'s occupied voxels after the last frame (no dense
        grid for the sparse format)."""
        return self.voxelize.occupied(index)

    def read(self) -> dict[str, np.ndarray]:
        self.voxelize.check()   # a voxelizer that lost voxels (a full queue or table) fails here
        return self.cone_trace.read()

    def cascade_summaries(self) -> list[dict]:
        return [c.summary() for c in self.cascades or ()]

    def memory(self) -> dict:
        cv = self.scene.config.cvcts
        per = cascade_memory_bytes(cv.cascade_resolution, cv.bytes_per_voxel)
        return {"cascade_bytes_theoretical": per, "cascades": cv.cascade_count,
                "total_bytes_theoretical": per * cv.cascade_count,
                "texture_format": cv.voxel_format,
                # texels x components x bytes a component ("f1": 1, "u4": 4)
                "allocated_texel_bytes": sum(t.width * t.height * t.depth * t.components
                                             * int(t.dtype[1:]) for t in self.voxelize.textures),
                # voxel_format "bricks": the brick tables' buffer (slots and overflow counters)
                "brick_table_bytes": (0 if self.voxelize.table is None
                                      else self.voxelize.table.size),
                "brick_capacity": cv.resolved_brick_capacity,
                # the coarse occupancy level of cvcts.empty_skip: a uint per 8^3 brick
                "brick_bytes": (0 if self.voxelize.bricks is None else self.voxelize.bricks.size),
                # the driver's own figure (GL_NVX_gpu_memory_info, NVIDIA), None elsewhere
                "driver_reported_bytes": self.measured_cascade_bytes}

    def record_extras(self) -> dict:
        # a measurement, not a setting: no section prefix
        return {"objects_culled_per_cascade": list(self.voxelize.culled),
                "chunks_culled_per_cascade": list(self.voxelize.chunks_culled),
                "cascades_voxelized_last_frame": self.voxelize.voxelized_last_frame,
                "cascade_frames_reused": self.voxelize.reused,
                # voxel_format "bricks": bricks stored a cascade after the last frame
                "bricks_used_per_cascade": (None if self.voxelize.table is None
                                            else self.voxelize.table.used())}

    def writers(self, buffers: dict) -> dict:
        """``cascade_samples.png`` (thesis Figure 5.1) and ``ray_distance.png`` (Figure 5.2)."""
        max_distance = self.scene.config.cvcts.resolved_max_distance()
        return {
            "cascade_samples.png": lambda p: write_png(p, samples_image(buffers["samples"])),
            "ray_distance.png": lambda p: write_png(
                p, distance_image(buffers["ray_distance"], max_distance)),
        }

    def release(self):
        park(self.ctx)
        for part in (self.voxelize, self.cone_trace):
            if part is not None:
                part.release()
        self.voxelize = self.cone_trace = None

