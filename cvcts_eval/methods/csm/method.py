"""The cascaded-shadow-map baseline on the GPU: a depth pass per cascade, then a shading pass.

Passes: :mod:`.passes.depth` (``shaders/csm_depth.glsl`` or ``shaders/csm_depth_comp.glsl``,
``[csm] depth_pass = "compute"``) and :mod:`.passes.shade` (``shaders/csm_shade_comp.glsl``).
Cascade fitting (practical splits, stable bounding spheres, texel snapping) is float64 CPU math
in :mod:`.csm_math`. It reads the G-buffer the frame renderer draws once for every method
(:mod:`cvcts_eval.gl.frame`), so its timings are comparable figure for figure with the other
methods': ``shadow_map_ms``, ``deferred_rendering_ms`` (shared), ``shading_ms``,
``total_draw_gpu_ms`` and ``total_draw_cpu_ms``.
"""

from __future__ import annotations

import numpy as np

from ...errors import ConfigError
from ...gl.context import gl_info, park
from .csm_math import fit_cascades
from .passes.depth import DepthPass
from .passes.shade import ShadePass
from .settings import applies

__all__ = ["CsmMethod"]


class CsmMethod:
    """Cascaded shadow maps (directional light), shading the shared G-buffer.

    The ``csm`` entry of the method registry. Passes: ``shadow_map`` (one depth pass per cascade,
    before the G-buffer) and ``shading`` (a compute pass over the G-buffer).
    """

    passes = ("shadow_map", "shading")

    def __init__(self, ctx, scene, geometry, origin):
        ok, why = applies(scene)
        if not ok:
            raise ConfigError(scene.config.source, "light.type", why)
        self.ctx, self.scene, self.buffers = ctx, scene, geometry
        cfg, c = scene.config, scene.config.csm
        #: the scene's ``[csm]`` section (what the passes are built from)
        self.settings = c
        self.info = gl_info(ctx)
        if c.resolution > self.info["max_texture_size"]:
            raise ConfigError(cfg.source, "csm.resolution", f"{c.resolution} exceeds "
                              f"GL_MAX_TEXTURE_SIZE {self.info['max_texture_size']}")
        self.origin = np.asarray(origin, np.float64)
        self.depth = self.shade = None
        try:
            self.depth = DepthPass(ctx, geometry, c)
            self.shade = ShadePass(ctx, c, cfg.render.width, cfg.render.height,
                                   compute_maps=self.depth.compute)
        except BaseException:
            self.release()   # a failed compile or allocation must not strand the others
            raise
        self.cascades = None
        self._prepared = None

    def fit(self):
        cfg, c = self.scene.config, self.settings
        return fit_cascades(cfg.camera, cfg.render.width / cfg.render.height, cfg.light.direction,
                            self.scene.bounds, count=c.cascade_count,
                            split_lambda=c.split_lambda, max_distance=c.resolved_max_distance(),
                            resolution=c.resolution, stable=c.stable)

    def prepare(self, camera_position=None) -> None:
        """Cascade fitting, light matrices, culling and uniform arrays, before the timed passes
        (the shadow cascades follow the view camera; ``camera_position`` moves only the
        methods' camera-centred structures, of which CSM has none)."""
        if self._prepared is not None:
            return
        cfg = self.scene.config
        cascades = self.fit()
        light = [c.light_matrix(self.origin) for c in cascades]
        self._prepared = (cascades, self.depth.prepare(cascades, light),
                          ShadePass.prepare(cascades, light, cfg.camera, cfg.light, self.origin))

    def run_before_gbuffer(self, timer) -> None:
        cascades, depth_plan, _ = self._prepared
        with timer.measure("shadow_map"):
            self.depth.run(depth_plan)
        self.cascades = cascades

    def run_after_gbuffer(self, timer, gbuffer) -> None:
        with timer.measure("shading"):
            self.shade.run(gbuffer, self.depth.maps, self._prepared[2])

    def check(self) -> None:
        """Raise if the last frame lost shadow-map texels (see :meth:`DepthPass.check`)."""
        self.depth.check()

    def read(self) -> dict[str, np.ndarray]:
        self.check()
        return self.shade.read()

    def cascade_summaries(self) -> list[dict]:
        return []   # shadow-map cascades are split by camera distance, not voxel boxes

    def memory(self) -> dict:
        return {**self.depth.memory(), "driver_reported_bytes": None}

    def record_extras(self) -> dict:
        d = self.depth
        return {"objects_culled_per_map": list(d.culled),
                "chunks_culled_per_map": list(d.chunks_culled),
                "maps_drawn_last_frame": d.drawn_last_frame, "map_frames_reused": d.reused}

    def writers(self, buffers: dict) -> dict:
        return {}

    def release(self):
        park(self.ctx)
        for part in (self.depth, self.shade):
            if part is not None:
                part.release()
        # (the depth pass stays: its counters and queue capacity are read after release)
        self.shade = None
