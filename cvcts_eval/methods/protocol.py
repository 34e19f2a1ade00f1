"""The :class:`ShadowMethod` protocol: what the frame renderer needs of a shadow technique."""

from __future__ import annotations

from typing import Any, ClassVar, Protocol, runtime_checkable

__all__ = ["ShadowMethod"]


@runtime_checkable
class ShadowMethod(Protocol):
    """What the frame renderer needs of a shadow technique.

    Constructed as ``Method(ctx, scene, geometry, origin, **options)``; ``geometry`` is the
    shared :class:`cvcts_eval.gl.geometry.SceneBuffers`, ``origin`` the float64 render origin.
    """

    #: The timed passes the method runs, in order; ``deferred_rendering`` (the shared G-buffer)
    #: is not one of them.
    passes: ClassVar[tuple[str, ...]]
    info: dict

    def prepare(self, camera_plan: Any) -> None:
        """CPU work before the timed passes (cascade fitting, uniforms); cached by the caller."""

    def run_before_gbuffer(self, timer) -> None:
        """GL work that needs only the scene (voxelization, shadow maps), inside ``timer``."""

    def run_after_gbuffer(self, timer, gbuffer) -> None:
        """GL work that reads the shared G-buffer (cone tracing, shading), inside ``timer``."""

    def read(self) -> dict:
        """The last frame's buffers: at least ``shadow`` (H, W) float32 0 lit .. 1 shadowed, NaN
        where no geometry, ``image`` (H, W, 3) uint8 shaded and ``cascade_index`` (H, W) int8."""

    def memory(self) -> dict:
        """``total_bytes_theoretical``, ``allocated_texel_bytes``, ``driver_reported_bytes``."""

    def record_extras(self) -> dict:
        """Scalars this method adds to its run record."""

    def cascade_summaries(self) -> list[dict]:
        """Plain-data cascades of the last frame (for per-cascade metrics), or []."""

    def writers(self, buffers: dict) -> dict:
        """Extra output files of ``render``/``compare``: name -> ``f(path)``."""

    def release(self) -> None: ...
