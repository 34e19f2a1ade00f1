"""The few GL entry points moderngl does not expose, called through ctypes on the current context.

- ``glClearTexImage`` (GL 4.4 / ARB_clear_texture): the thesis clears each cascade with it every
  frame; moderngl 5.x has no Texture3D.clear().
- ``glEnable``/``glDisable`` of ``GL_CONSERVATIVE_RASTERIZATION_NV`` (NVIDIA's extension).

Function pointers come from ``eglGetProcAddress`` (the context is an EGL context).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

from ..errors import GLUnavailableError

__all__ = ["clear_texture", "set_capability", "GL_CONSERVATIVE_RASTERIZATION_NV"]

GL_RED = 0x1903
GL_UNSIGNED_BYTE = 0x1401
_GL_RED_INTEGER = 0x8D94
_GL_UNSIGNED_INT = 0x1405
GL_CONSERVATIVE_RASTERIZATION_NV = 0x9346


@functools.lru_cache(maxsize=None)
def _proc(name: str, restype, *argtypes):
    lib_name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    egl = ctypes.CDLL(lib_name)
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    address = egl.eglGetProcAddress(name.encode())
    if not address:
        raise GLUnavailableError("<gl>", name, "the driver does not export this entry point")
    return ctypes.CFUNCTYPE(restype, *argtypes)(address)


def clear_texture(texture, level: int = 0, *, integer: bool = False) -> None:
    """Zero every texel of ``texture`` with glClearTexImage: a single-channel 8-bit texture, or
    with ``integer`` a single-channel 32-bit unsigned integer one (R32UI)."""
    fn = _proc("glClearTexImage", None, ctypes.c_uint, ctypes.c_int, ctypes.c_uint, ctypes.c_uint,
               ctypes.c_void_p)
    if integer:
        fn(texture.glo, level, _GL_RED_INTEGER, _GL_UNSIGNED_INT, None)
    else:
        fn(texture.glo, level, GL_RED, GL_UNSIGNED_BYTE, None)  # NULL data: clear to zero


def set_capability(cap: int, enabled: bool) -> None:
    name = "glEnable" if enabled else "glDisable"
    _proc(name, None, ctypes.c_uint)(cap)

_GL_GPU_MEMORY_INFO_CURRENT_AVAILABLE_VIDMEM_NVX = 0x9049


def available_video_memory_kib(ctx) -> int | None:
    """Free video memory in KiB from GL_NVX_gpu_memory_info, or None where the driver lacks it."""
    if "GL_NVX_gpu_memory_info" not in ctx.extensions:
        return None
    value = ctypes.c_int(0)
    _proc("glGetIntegerv", None, ctypes.c_uint, ctypes.POINTER(ctypes.c_int))(
        _GL_GPU_MEMORY_INFO_CURRENT_AVAILABLE_VIDMEM_NVX, ctypes.byref(value))
    return int(value.value)
