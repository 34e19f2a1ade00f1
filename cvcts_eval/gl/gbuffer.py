"""Deferred rendering: the G-buffer pass (thesis 3.2).

Reads: the scene buffers and the camera. Writes: ``position`` (RGBA32F, xyz relative to the render
origin, w = 1 where geometry), ``normal`` (RGBA32F, unit, facing the viewer), ``albedo`` (RGBA8),
at the scene's render size. Two passes honour that contract (``[render] gbuffer``):
:class:`GBufferPass` rasterizes (``shaders/gbuffer.glsl``, with a GL_DEPTH_COMPONENT24 depth
buffer) and :class:`ComputeGBufferPass` is a visibility buffer in compute shaders
(``shaders/gbuffer_comp.glsl``: nearest triangle per pixel by 32-bit atomics, then a resolve).
:func:`gbuffer_pass` builds the one the settings name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..transforms import look_at, perspective
from .context import check_error, park
from .program import load_compute, load_program, set_uniforms
from .tile_queue import TileQueue, dispatch_triangles
from .work import active as active_work

# (moderngl is imported inside the functions that draw: the commands import this module, through
# gl.frame, on paths that draw nothing)

__all__ = ["GBufferSettings", "GBufferPass", "ComputeGBufferPass", "gbuffer_pass",
           "gbuffer_tile_bound", "GBUFFER_UNITS", "BACKGROUND"]

#: Texture units the screen-space passes read the G-buffer from (``include/gbuffer_inputs.glsl``).
GBUFFER_UNITS = {"gbuffer_position": 0, "gbuffer_normal": 1, "gbuffer_albedo": 2}
#: Colour of pixels without geometry, in every method's shaded image.
BACKGROUND = (0.55, 0.68, 0.85)


@dataclass(frozen=True)
class GBufferSettings:
    width: int
    height: int
    #: Rebuild positions from the pixel ray and the triangle's plane (off: the interpolated
    #: attribute, kept only so tests can show the difference).
    reconstruct_positions: bool = True
    #: "raster" (:class:`GBufferPass`) or "compute" (:class:`ComputeGBufferPass`).
    kind: str = "raster"
    #: The compute pass's edge rule (off: rays exactly on a shared edge belong to neither
    #: triangle, kept only so tests can show the holes).
    watertight: bool = True


def gbuffer_pass(ctx, buffers, settings: GBufferSettings):
    """The G-buffer pass ``settings.kind`` names."""
    cls = ComputeGBufferPass if settings.kind == "compute" else GBufferPass
    return cls(ctx, buffers, settings)


class GBufferPass:
    """The rasterized G-buffer: position, normal and albedo of every pixel, from the scene
    buffers and the view camera."""

    def __init__(self, ctx, buffers, settings: GBufferSettings):
        self.ctx, self.buffers, self.settings = ctx, buffers, settings
        self.work = active_work()   # the frame's work counters, or None
        try:
            self._allocate_targets()
            self.program = load_program(ctx, "gbuffer.glsl",
                                        {"RECONSTRUCT": int(settings.reconstruct_positions)})
            self.vao = buffers.vertex_array(self.program)
            self.depth = ctx.depth_texture(self.size)
            self.fbo = ctx.framebuffer([self.position, self.normal, self.albedo], self.depth)
            check_error(ctx, "G-buffer allocation")
        except BaseException:
            self.release()   # a failed compile must not strand the targets
            raise

    def _allocate_targets(self) -> None:
        """position, normal and albedo at the render size (what every pass kind writes)."""
        import moderngl

        ctx = self.ctx
        self.size = size = (self.settings.width, self.settings.height)
        self.position = ctx.texture(size, 4, dtype="f4")
        self.normal = ctx.texture(size, 4, dtype="f4")
        self.albedo = ctx.texture(size, 4, dtype="f1")
        for tex in (self.position, self.normal, self.albedo):
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        check_error(ctx, "G-buffer targets")
        self.textures = {"position": self.position, "normal": self.normal, "albedo": self.albedo}

    def use_textures(self) -> None:
        """Bind position, normal and albedo to :data:`GBUFFER_UNITS` for a screen-space pass."""
        for name, unit in GBUFFER_UNITS.items():
            self.textures[name.removeprefix("gbuffer_")].use(unit)

    @staticmethod
    def view_projection(camera, origin, width, height) -> np.ndarray:
        """(4, 4) float64 camera matrix relative to ``origin`` (subtracted in float64)."""
        origin = np.asarray(origin, dtype=np.float64)
        view = look_at(np.asarray(camera.position) - origin, np.asarray(camera.target) - origin,
                       camera.up)
        return perspective(camera.fov_y_deg, width / height, camera.near, camera.far) @ view

    def prepare(self, camera, origin) -> dict:
        """The camera's uniforms relative to ``origin`` (float64, then float32), before the timed
        pass: the view-projection matrix and the pixel-ray frame the positions are rebuilt from."""
        w, h = self.settings.width, self.settings.height
        origin = np.asarray(origin, dtype=np.float64)
        vp = self.view_projection(camera, origin, w, h)
        rotation = look_at(camera.position, camera.target, camera.up)[:3, :3]
        basis = np.stack([rotation[0], rotation[1], -rotation[2]], axis=1)  # right, up, forward
        t = math.tan(math.radians(camera.fov_y_deg) / 2.0)
        return {"view_projection": np.ascontiguousarray(vp.T, np.float32).tobytes(),
                "camera_basis": np.ascontiguousarray(basis.T, np.float32).tobytes(),
                "camera_position": tuple(np.float32(np.asarray(camera.position) - origin).tolist()),
                "tan_half_fov": (t * w / h, t), "viewport": (float(w), float(h)),
                "near_far": (float(camera.near), float(camera.far))}

    def run(self, plan: dict) -> None:
        """Rasterize the scene into the G-buffer; ``plan`` from :meth:`prepare`."""
        import moderngl

        ctx = self.ctx
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        set_uniforms(self.program, **plan)   # the ray frame is absent when interpolating
        if self.work is not None:
            self.work.add("gbuffer.triangles", self.buffers.triangle_count)
        self.vao.render(moderngl.TRIANGLES)
        ctx.disable(moderngl.DEPTH_TEST)

    def read(self, origin) -> dict[str, np.ndarray]:
        """Read back once: world positions (float64, NaN where no geometry), normals, albedo.

        Row 0 is the top of the image. World positions are formed in float64 (origin added back)
        and stay float64 for everything traced from them on the CPU (the reference's shadow rays
        start there: rounded to float32 at 1e5 units they moved by up to 4e-3, half a finest
        voxel, and the scores drifted); ``position.npy`` keeps them in float64.
        """
        w, h = self.settings.width, self.settings.height
        pos = np.frombuffer(self.position.read(), np.float32).reshape(h, w, 4)[::-1]
        nrm = np.frombuffer(self.normal.read(), np.float32).reshape(h, w, 4)[::-1]
        alb = np.frombuffer(self.albedo.read(), np.uint8).reshape(h, w, 4)[::-1]
        covered = pos[..., 3] > 0
        local = np.where(covered[..., None], pos[..., :3], np.nan).astype(np.float32)
        world = local.astype(np.float64) + np.asarray(origin, np.float64)
        normal = np.where(covered[..., None], nrm[..., :3], np.nan).astype(np.float32)
        return {"position": np.ascontiguousarray(world),
                "position_local": np.ascontiguousarray(local),
                "normal": np.ascontiguousarray(normal),
                "albedo": np.ascontiguousarray(alb[..., :3]),
                "covered": covered}

    def release(self):
        park(self.ctx)   # never leave a framebuffer bound that is about to be deleted
        for name in ("vao", "fbo", "position", "normal", "albedo", "depth", "program"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.release()
                setattr(self, name, None)


#: The compute G-buffer's constants (``shaders/gbuffer_comp.glsl``).
SMALL_PIXELS = 64
TILE_PIXELS = 256
_GL_R32UI = 0x8236


def gbuffer_tile_bound(corners, camera, origin, width: int, height: int) -> int:
    """An upper bound on the tiles the compute G-buffer queues for one camera: each triangle
    whose pixel bounds (its part in front of the near plane, projected) may hold more than
    SMALL_PIXELS pixels adds ceil(pixels / TILE_PIXELS). ``corners`` (n, 3, 3) float64, relative
    to ``origin``. Formed in float64 with a slightly nearer near plane and two pixels of slack a
    side plus the shader's float32 rounding, so it contains the shader's bounds (one pixel of
    slack)."""
    corners = np.asarray(corners, np.float64)
    if not len(corners):
        return 0
    rot = look_at(camera.position, camera.target, camera.up)[:3, :3]
    basis = np.stack([rot[0], rot[1], -rot[2]])   # right, up, forward (rows)
    cam = (corners - (np.asarray(camera.position, np.float64) - np.asarray(origin, np.float64))
           ) @ basis.T
    near = camera.near * (1.0 - 1e-3)
    t = math.tan(math.radians(camera.fov_y_deg) / 2.0)
    tan = np.array([t * width / height, t])
    lo = np.full((len(cam), 2), np.inf)
    hi = np.full((len(cam), 2), -np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(3):
            a, b = cam[:, i], cam[:, (i + 1) % 3]
            front = a[:, 2] >= near
            p = a[:, :2] / a[:, 2:3]
            lo = np.where(front[:, None], np.minimum(lo, p), lo)
            hi = np.where(front[:, None], np.maximum(hi, p), hi)
            cross = (a[:, 2] >= near) != (b[:, 2] >= near)
            u = (near - a[:, 2]) / (b[:, 2] - a[:, 2])
            q = (a[:, :2] + u[:, None] * (b[:, :2] - a[:, :2])) / near
            lo = np.where(cross[:, None], np.minimum(lo, q), lo)
            hi = np.where(cross[:, None], np.maximum(hi, q), hi)
    seen = np.isfinite(lo).all(axis=1)
    size = np.array([width, height], np.float64)
    # the shader's float32 error, in pixels: its near-plane crossings carry ~ulp(|v|) / near
    # (tangent units) of rounding, large for long triangles seen from close (a 2e4 plane from a
    # hair above it); four ulps of the largest camera-relative coordinate, then pixels
    reach = np.abs(cam[seen]).max(axis=(1, 2))
    slack = 2.0 + np.ceil(4.0 * 2.0 ** -24 * reach[:, None] / near / tan * 0.5 * size)
    wlo = np.clip((lo[seen] / tan * 0.5 + 0.5) * size, -3.0, size + 3.0)
    whi = np.clip((hi[seen] / tan * 0.5 + 0.5) * size, -3.0, size + 3.0)
    first = np.maximum(np.ceil(wlo - 0.5) - slack, 0)
    last = np.minimum(np.floor(whi - 0.5) + slack, size - 1)
    pixels = np.prod(np.maximum(last - first + 1, 0), axis=1)
    big = pixels > SMALL_PIXELS
    return int(np.sum(np.ceil(pixels[big] / TILE_PIXELS)))


class ComputeGBufferPass(GBufferPass):
    """The G-buffer as a visibility buffer in compute shaders (``shaders/gbuffer_comp.glsl``):
    per pixel the nearest triangle (depth, then triangle index, by 32-bit atomics; large
    triangles through a tile queue), then a resolve that writes the same position, normal and
    albedo targets as :class:`GBufferPass` (positions by the same ray-plane formula)."""

    def __init__(self, ctx, buffers, settings: GBufferSettings):
        self.ctx, self.buffers, self.settings = ctx, buffers, settings
        self.work = active_work()
        self.kernels, self.queue, self.capacity = {}, None, 0
        self.ids = self.depths = None
        try:
            self._allocate_targets()
            self.depths = ctx.texture(self.size, 1, dtype="u4")
            self.ids = ctx.texture(self.size, 1, dtype="u4")
            check_error(ctx, "compute G-buffer visibility images")
            reconstruct = int(settings.reconstruct_positions)
            for name, kernel, phase in (("triangles0", 0, 0), ("triangles1", 0, 1),
                                        ("tiles0", 1, 0), ("tiles1", 1, 1), ("clear", 2, 0),
                                        ("resolve", 3, 0)):
                self.kernels[name] = load_compute(ctx, "gbuffer_comp.glsl", {
                    "KERNEL": kernel, "PHASE": phase, "RECONSTRUCT": reconstruct,
                    "WATERTIGHT": int(settings.watertight)})
        except BaseException:
            self.release()
            raise
        self._uniforms_of = None

    def prepare(self, camera, origin) -> dict:
        """As :meth:`GBufferPass.prepare`, and a tile queue this camera cannot overflow
        (reallocated, outside the timed passes, only when a camera needs more)."""
        plan = super().prepare(camera, origin)
        need = gbuffer_tile_bound(self.buffers.triangle_corners, camera, origin,
                                  self.settings.width, self.settings.height)
        if self.queue is None or need > self.queue.capacity:
            if self.queue is not None:
                self.queue.release()
            self.queue = TileQueue(self.ctx, need, "G-buffer")
            self.capacity = need
        return plan

    def run(self, plan: dict) -> None:
        """The visibility buffer and its resolve; ``plan`` from :meth:`prepare`."""
        import moderngl

        ctx, k = self.ctx, self.kernels
        if self._uniforms_of is not plan:
            for kernel in k.values():
                set_uniforms(kernel, queue_capacity=self.capacity, **plan)
            self._uniforms_of = plan
        w, h = self.size
        groups = ((w + 7) // 8, (h + 7) // 8, 1)
        self.depths.bind_to_image(0, read=True, write=True, format=_GL_R32UI)
        self.ids.bind_to_image(1, read=True, write=True, format=_GL_R32UI)
        k["clear"].run(*groups)
        ranges = ((0, 3 * self.buffers.triangle_count),) if self.buffers.triangle_count else ()
        if self.work is not None:   # each of the two phases reads every triangle
            self.work.add("gbuffer.triangles", 2 * self.buffers.triangle_count)
        self.queue.begin(self.buffers)
        ctx.memory_barrier(moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)   # cleared before minima
        dispatch_triangles(k["triangles0"], ranges)
        self.queue.run_tiles(k["tiles0"])
        ctx.memory_barrier(moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)   # depths before indices
        dispatch_triangles(k["triangles1"], ranges)
        self.queue.run_tiles(k["tiles1"])
        ctx.memory_barrier(moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)
        for unit, tex in enumerate((self.position, self.normal, self.albedo), start=2):
            tex.bind_to_image(unit, read=False, write=True)
        k["resolve"].run(*groups)
        ctx.memory_barrier(moderngl.TEXTURE_FETCH_BARRIER_BIT
                           | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT
                           | moderngl.TEXTURE_UPDATE_BARRIER_BIT)

    def check(self) -> None:
        """Raise if a frame queued more tiles than the queue holds (pixels would be missing).
        Reads 8 bytes back: call it outside the timed passes."""
        if self.queue is not None:
            self.queue.check("render.gbuffer", "the compute G-buffer", "pixels")

    def read(self, origin) -> dict[str, np.ndarray]:
        self.check()
        return super().read(origin)

    def release(self):
        park(self.ctx)
        for kernel in self.kernels.values():
            kernel.release()
        self.kernels = {}
        for name in ("queue", "depths", "ids"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.release()
                setattr(self, name, None)
        super().release()
