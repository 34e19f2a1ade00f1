"""The cascaded-shadow-map baseline: depth pass per cascade, then a shading pass.

Shaders: ``shaders/csm_depth.glsl`` (or ``shaders/csm_depth_comp.glsl``, ``[csm] depth_pass =
"compute"``), ``shaders/csm_shade_comp.glsl``. Cascade fitting (practical
splits, stable bounding spheres, texel snapping) is float64 CPU math in :mod:`cvcts_eval.csm_math`.
It reads the G-buffer the frame renderer draws once for every method (:mod:`cvcts_eval.gl.frame`),
so its timings are comparable figure for figure with CVCTS's: ``shadow_map_ms``,
``deferred_rendering_ms`` (shared), ``shading_ms``, ``total_draw_gpu_ms`` and ``total_draw_cpu_ms``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import CSM_FILTERS
from ..csm_math import fit_cascades
from ..errors import ConfigError
from .context import check_error, gl_info, park
from .frame import SingleMethodRenderer
from .gbuffer import BACKGROUND, GBUFFER_UNITS
from .program import load_compute, load_program, set_uniforms
from .tile_queue import TileQueue, dispatch_triangles, tile_bound

__all__ = ["CsmMethod", "CsmRenderer", "csm_applies", "depth_tile_capacity"]
_MAX = 8
_MAP_UNIT0 = len(GBUFFER_UNITS)
_GL_R32UI = 0x8236
#: The compute depth pass's constants (``shaders/csm_depth_comp.glsl``).
SMALL_TEXELS = 64
TILE_TEXELS = 256


def depth_tile_capacity(triangle_extent, resolution: int, texel_sizes) -> int:
    """An upper bound on the tiles the compute depth pass queues in one frame: per map, each
    triangle whose texel bounds may hold more than SMALL_TEXELS texels adds its tiles. A
    triangle's extent along any direction is at most sqrt(3) times its largest axis extent, and
    an extent of L texels spans at most floor(L) + 2 texel centres (never more than R)."""
    extent = np.asarray(triangle_extent, np.float64) * np.sqrt(3.0)
    return tile_bound(extent, texel_sizes, resolution, SMALL_TEXELS, TILE_TEXELS)


def csm_applies(scene) -> tuple[bool, str]:
    """Whether the baseline applies to the scene's light, and why not (see the method module)."""
    from ..methods.csm import applies

    return applies(scene)


@dataclass(frozen=True)
class CsmSettings:
    cascade_count: int
    resolution: int
    split_lambda: float
    max_distance: float
    stable: bool
    depth_bias_texels: float
    slope_bias_texels: float
    normal_offset_texels: float
    filter: str
    blend_band: float
    cull_objects: bool = True
    reuse: bool = True
    depth_pass: str = "raster"


class CsmMethod:
    """Cascaded shadow maps (directional light), shading the shared G-buffer.

    The ``csm`` entry of the method registry. Passes: ``shadow_map`` (one depth pass per cascade,
    before the G-buffer) and ``shading`` (a compute pass over the G-buffer).
    """

    passes = ("shadow_map", "shading")

    def __init__(self, ctx, scene, geometry, origin):
        ok, why = csm_applies(scene)
        if not ok:
            raise ConfigError(scene.config.source, "light.type", why)
        self.ctx, self.scene, self.buffers = ctx, scene, geometry
        cfg, c = scene.config, scene.config.csm
        self.info = gl_info(ctx)
        if c.resolution > self.info["max_texture_size"]:
            raise ConfigError(cfg.source, "csm.resolution", f"{c.resolution} exceeds "
                              f"GL_MAX_TEXTURE_SIZE {self.info['max_texture_size']}")
        self.settings = CsmSettings(
            c.cascade_count, c.resolution, c.split_lambda,
            c.resolved_max_distance(),
            c.stable, c.depth_bias_texels, c.slope_bias_texels, c.normal_offset_texels, c.filter,
            c.blend_band, c.cull_objects, c.reuse, c.depth_pass)
        self.origin = np.asarray(origin, np.float64)
        try:
            self._allocate(cfg, c)
        except BaseException:
            self.release()   # a failed compile or allocation must not strand the others
            raise
        self.cascades = None
        self._prepared = None
        self.culled = [0] * c.cascade_count
        self.chunks_culled = [0] * c.cascade_count
        #: per map, what it holds: (matrix, draws, geometry version), None when unknown
        self._holds = [None] * c.cascade_count
        self.drawn_last_frame = 0
        self.reused = 0

    def _allocate(self, cfg, c) -> None:
        w, h = cfg.render.width, cfg.render.height
        import moderngl

        self.compute = c.depth_pass == "compute"
        #: tiles the compute depth pass's queue holds (0 before its first frame; kept after
        #: release, for the record)
        self.kernels, self.queue, self.capacity, self.fbos = (), None, 0, []
        self.depth_program = self.depth_vao = None
        if self.compute:
            self.maps = [self.ctx.texture((c.resolution, c.resolution), 1, dtype="u4")
                         for _ in range(c.cascade_count)]
            check_error(self.ctx, f"{c.cascade_count} R32UI maps {c.resolution}^2")
            for m in self.maps:
                m.filter = (moderngl.NEAREST, moderngl.NEAREST)   # integer texels
                m.repeat_x = m.repeat_y = False
            kernels = self.kernels = []   # appended one by one: a failed compile releases the rest
            for k in (0, 1, 2):
                kernels.append(load_compute(self.ctx, "csm_depth_comp.glsl", {"KERNEL": k}))
            self.kernels = tuple(kernels)
            for k in self.kernels:
                set_uniforms(k, resolution=c.resolution, **{f"map{i}": i for i in range(8)})
        else:
            self.depth_program = load_program(self.ctx, "csm_depth.glsl")
            self.depth_vao = self.buffers.vertex_array(self.depth_program)
            self.maps = [self.ctx.depth_texture((c.resolution, c.resolution))
                         for _ in range(c.cascade_count)]
            check_error(self.ctx, f"{c.cascade_count} depth textures {c.resolution}^2")
            for m in self.maps:
                m.compare_func = ""   # read depths, compare in the shader
                m.repeat_x = m.repeat_y = False
            self.fbos = [self.ctx.framebuffer(depth_attachment=m) for m in self.maps]
        defines = {"FILTER": CSM_FILTERS.index(c.filter)}
        if self.compute:
            defines["COMPUTE_MAPS"] = 1
        self.shade = load_compute(self.ctx, "csm_shade_comp.glsl", defines)
        size = (w, h)
        self.out_shadow = self.ctx.texture(size, 1, dtype="f4")
        self.out_image = self.ctx.texture(size, 4, dtype="f1")
        self.out_cascade = self.ctx.texture(size, 1, dtype="f4")
        check_error(self.ctx, "CSM allocation")
        set_uniforms(self.shade, resolution=c.resolution, depth_bias_texels=c.depth_bias_texels,
                     slope_bias_texels=c.slope_bias_texels,
                     normal_offset_texels=c.normal_offset_texels, blend_band=c.blend_band,
                     background=BACKGROUND, **GBUFFER_UNITS,
                     **{f"csm_map{i}": _MAP_UNIT0 + i for i in range(_MAX)})

    def fit(self):
        cfg, st = self.scene.config, self.settings
        return fit_cascades(cfg.camera, cfg.render.width / cfg.render.height, cfg.light.direction,
                            self.scene.bounds, count=st.cascade_count,
                            split_lambda=st.split_lambda, max_distance=st.max_distance,
                            resolution=st.resolution, stable=st.stable)

    def prepare(self, camera_position=None) -> None:
        """Cascade fitting, light matrices, culling and uniform arrays, before the timed passes
        (the shadow cascades follow the view camera; ``camera_position`` moves only CVCTS's)."""
        if self._prepared is not None:
            return
        cascades = self.fit()
        light = [c.light_matrix(self.origin) for c in cascades]
        matrices = [np.ascontiguousarray(m.T, np.float32).tobytes() for m in light]
        draws = [self._draws(c) for c in cascades]
        if self.compute:
            self._reserve_queue(cascades)
            # the compute pass's light matrices, one block of _MAX (unused ones zero)
            self._light_block = b"".join(matrices).ljust(64 * _MAX, b"\0")
        self._prepared = (cascades, matrices, self._shade_uniforms(cascades, light), draws)

    def _reserve_queue(self, cascades) -> None:
        """A tile queue for the compute depth pass that this frame's maps cannot overflow
        (reallocated, outside the timed passes, only when a frame needs more)."""
        need = depth_tile_capacity(self.buffers.triangle_extent, self.settings.resolution,
                                   [c.texel_size for c in cascades])
        if self.queue is not None and need <= self.queue.capacity:
            return
        if self.queue is not None:
            self.queue.release()
        self.queue = TileQueue(self.ctx, need, "CSM depth")
        self.capacity = need
        for k in self.kernels:
            set_uniforms(k, queue_capacity=need)

    def _draws(self, cascade) -> tuple:
        """The index ranges to draw into one map: every object, or (culling) those whose world
        box, seen from the light, overlaps the map's square window. Depth covers the whole scene,
        so only x and y can miss; a caster outside the window writes no texel."""
        def touches(lo, hi) -> bool:
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                for z in (lo[2], hi[2])])
            ls = (corners - cascade.center) @ cascade.basis[:2].T
            # a texel-sized margin: culling must never drop a triangle the rasterizer would draw
            margin = cascade.radius + cascade.texel_size
            return bool(np.all(ls.max(0) >= -margin) and np.all(ls.min(0) <= margin))

        ranges, objects, chunks = self.buffers.ranges_touching(touches, self.settings.cull_objects)
        self.culled[cascade.index] = objects
        self.chunks_culled[cascade.index] = chunks
        return ranges

    def run_before_gbuffer(self, timer) -> None:
        import moderngl

        cascades, matrices, _, draws = self._prepared
        ctx = self.ctx
        version = self.buffers.version
        with timer.measure("shadow_map"):
            stale = []
            for i, holds in enumerate(zip(matrices, draws, [version] * len(draws))):
                if self.settings.reuse and self._holds[i] == holds:
                    self.reused += 1
                    continue
                stale.append(i)
                self._holds[i] = holds
            self.drawn_last_frame = len(stale)
            if stale and self.compute:
                self._draw_compute(stale, draws)
            elif stale:
                ctx.enable(moderngl.DEPTH_TEST)
                ctx.disable(moderngl.CULL_FACE)
                for i in stale:
                    self.fbos[i].use()
                    self.fbos[i].clear(depth=1.0)
                    self.depth_program["light_matrix"].write(matrices[i])
                    for first, count in draws[i]:
                        self.depth_vao.render(moderngl.TRIANGLES, vertices=count, first=first)
                ctx.disable(moderngl.DEPTH_TEST)
        self.cascades = cascades

    def _draw_compute(self, stale, draws) -> None:
        import moderngl

        ctx = self.ctx
        clear, triangles, tiles = self.kernels[2], self.kernels[0], self.kernels[1]
        r = self.settings.resolution
        for k in self.kernels:
            set_uniforms(k, light_matrix=self._light_block)
        for i, tex in enumerate(self.maps):
            tex.bind_to_image(i, read=True, write=True, format=_GL_R32UI)
        for i in stale:
            clear["map"].value = i
            clear.run((r + 7) // 8, (r + 7) // 8, 1)
        ctx.memory_barrier(moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)   # cleared before the minima
        self.queue.begin(self.buffers)
        for i in stale:
            triangles["map"].value = i
            dispatch_triangles(triangles, draws[i])
        self.queue.run_tiles(tiles)
        ctx.memory_barrier(moderngl.TEXTURE_FETCH_BARRIER_BIT
                           | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)

    def check(self) -> None:
        """Raise if a frame queued more tiles than the compute depth pass's queue holds (texels
        would be missing). Reads 8 bytes back: call it outside the timed passes."""
        if self.compute and self.queue is not None:
            self.queue.check("csm.depth_pass", "the compute depth pass", "shadow map texels")

    def run_after_gbuffer(self, timer, gbuffer) -> None:
        with timer.measure("shading"):
            self._shade(gbuffer, self._prepared[2])

    def _shade_uniforms(self, cascades, light_matrices) -> dict:
        cfg = self.scene.config
        mats = np.zeros((_MAX, 4, 4), np.float32)
        far = np.zeros(_MAX, np.float32)
        near = np.zeros(_MAX, np.float32)
        texel = np.ones(_MAX, np.float32)
        depth_range = np.ones(_MAX, np.float32)
        for c, m in zip(cascades, light_matrices):
            mats[c.index] = m.T   # column-major for GL
            far[c.index], near[c.index] = c.split_far, c.split_near
            texel[c.index] = c.texel_size
            depth_range[c.index] = c.depth_max - c.depth_min
        cam = np.asarray(cfg.camera.position, np.float64)
        forward = np.asarray(cfg.camera.target, np.float64) - cam
        forward /= np.linalg.norm(forward)
        return {"csm_matrix": mats.tobytes(), "csm_split_far": far.tobytes(),
                "csm_split_near": near.tobytes(), "csm_texel": texel.tobytes(),
                "csm_depth_range": depth_range.tobytes(), "csm_count": len(cascades),
                "camera_position": tuple(np.float32(cam - self.origin).tolist()),
                "camera_forward": tuple(float(v) for v in forward),
                "to_light": tuple(float(v) for v in cfg.light.direction)}

    def _shade(self, gbuffer, uniforms) -> None:
        import moderngl

        s = self.shade
        set_uniforms(s, **uniforms)
        gbuffer.use_textures()
        for i in range(_MAX):
            self.maps[min(i, len(self.maps) - 1)].use(_MAP_UNIT0 + i)
        for unit, tex in enumerate((self.out_shadow, self.out_image, self.out_cascade)):
            tex.bind_to_image(unit, read=False, write=True)
        w, h = self.scene.config.render.width, self.scene.config.render.height
        s.run((w + 7) // 8, (h + 7) // 8, 1)
        self.ctx.memory_barrier(moderngl.TEXTURE_FETCH_BARRIER_BIT
                                | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT
                                | moderngl.TEXTURE_UPDATE_BARRIER_BIT)

    def read(self) -> dict[str, np.ndarray]:
        self.check()
        w, h = self.scene.config.render.width, self.scene.config.render.height
        shadow = np.frombuffer(self.out_shadow.read(), np.float32).reshape(h, w)[::-1]
        image = np.frombuffer(self.out_image.read(), np.uint8).reshape(h, w, 4)[::-1]
        cascade = np.frombuffer(self.out_cascade.read(), np.float32).reshape(h, w)[::-1]
        covered = shadow >= 0
        return {
            "shadow": np.ascontiguousarray(np.where(covered, shadow, np.nan).astype(np.float32)),
            "image": np.ascontiguousarray(image[..., :3]),
            "cascade_index": np.ascontiguousarray(cascade.round().astype(np.int8)),
        }

    def cascade_summaries(self) -> list[dict]:
        return []   # shadow-map cascades are split by camera distance, not voxel boxes

    def memory(self) -> dict:
        st = self.settings
        per = st.resolution ** 2 * 4   # 4 bytes a texel (see texture_format)
        return {"map_bytes": per, "cascades": st.cascade_count,
                "total_bytes_theoretical": per * st.cascade_count,
                # moderngl's depth textures are GL_DEPTH_COMPONENT24, padded to 4 bytes a texel;
                # the compute pass's maps GL_R32UI (float32 depth bits)
                "texture_format": "r32ui" if self.compute else "depth24",
                "allocated_texel_bytes": sum(m.width * m.height * 4 for m in self.maps),
                "driver_reported_bytes": None}

    def record_extras(self) -> dict:
        return {"objects_culled_per_map": list(self.culled),
                "chunks_culled_per_map": list(self.chunks_culled),
                "maps_drawn_last_frame": self.drawn_last_frame, "map_frames_reused": self.reused}

    def writers(self, buffers: dict) -> dict:
        return {}

    def release(self):
        park(self.ctx)
        parts = [*getattr(self, "fbos", ()), *getattr(self, "maps", ())]
        parts += [*getattr(self, "kernels", ())]
        parts += [getattr(self, name, None) for name in (
            "depth_vao", "depth_program", "shade", "out_shadow", "out_image", "out_cascade",
            "queue")]
        for part in parts:
            if part is not None:
                part.release()
        self.fbos, self.maps, self.kernels = [], [], ()
        for name in ("depth_vao", "depth_program", "shade", "out_shadow", "out_image",
                     "out_cascade", "queue"):
            setattr(self, name, None)


class CsmRenderer(SingleMethodRenderer):
    """The shared G-buffer and CSM alone (what tests use)."""

    METHOD = "csm"

    def __init__(self, scene, ctx=None, origin=None):
        super().__init__(scene, ctx, origin=origin)

    def fit(self):
        return self.method.fit()
