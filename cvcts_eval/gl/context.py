"""The one place that creates the OpenGL context: standalone moderngl, EGL, OpenGL 4.5 core.

Works on Mesa llvmpipe (CPU, CI) and on NVIDIA's EGL driver. moderngl does not raise on a bad
allocation (it sets ``ctx.error``), so :func:`check_error` is called after every allocation.
"""

from __future__ import annotations

import ctypes
import os
import re

from ..errors import GLResourceError, GLUnavailableError

__all__ = ["get_context", "check_error", "park", "gl_info", "is_software_renderer", "REQUIRED_VERSION",
           "DEVICE_ENV", "device_index", "device_uuid"]

REQUIRED_VERSION = 450
#: Extensions that change what the passes can do.
EXTENSIONS_OF_INTEREST = (
    "GL_NV_conservative_raster",
    "GL_NV_conservative_raster_dilate",
    "GL_INTEL_conservative_rasterization",
    "GL_ARB_clear_texture",
    "GL_ARB_shader_image_load_store",
    "GL_ARB_compute_shader",
    "GL_ARB_timer_query",
)

_CONTEXT = None
_DEVICE = None

#: The environment variable that picks the EGL device a process renders on (0, 1, ...: the
#: order EGL enumerates them); unset, the driver's default device. One per GPU worker of a
#: multi-GPU sweep (``cvcts-eval sweep --executor dask --gpus N`` sets it for each worker).
DEVICE_ENV = "CVCTS_GL_DEVICE"


#: glcontext's own variable, which overrides the index it is given.
GLCONTEXT_ENV = "GLCONTEXT_DEVICE_INDEX"


def device_index() -> int | None:
    """The EGL device index :data:`DEVICE_ENV` asks for, or None when it is unset or empty.

    Raises
    ------
    GLUnavailableError
        If it is set to anything but a whole number 0 or more, or if glcontext's own
        ``GLCONTEXT_DEVICE_INDEX`` is set to another index (it would silently win).
    """
    text = os.environ.get(DEVICE_ENV, "").strip()
    if not text:
        return None
    if not text.isdigit():
        raise GLUnavailableError(DEVICE_ENV, text, "must be an EGL device index: 0, 1, 2, ...")
    other = os.environ.get(GLCONTEXT_ENV, "").strip()
    if other and other != str(int(text)):
        raise GLUnavailableError(DEVICE_ENV, text, f"{GLCONTEXT_ENV}={other} is set too and "
                                 f"would override it: unset one of them")
    return int(text)


def device_uuid(ctx) -> str | None:
    """The GPU's UUID (GL_EXT_memory_object's GL_DEVICE_UUID_EXT, hex) of the current context,
    which names the physical device whatever its EGL index; None without the extension. Mesa's
    software renderers report their driver's name, the same for every context."""
    if "GL_EXT_memory_object" not in ctx.extensions:
        return None
    try:
        egl = ctypes.CDLL("libEGL.so.1")
        egl.eglGetProcAddress.restype = ctypes.c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
        address = egl.eglGetProcAddress(b"glGetUnsignedBytevEXT")
    except (OSError, AttributeError):
        return None
    if not address:
        return None
    get = ctypes.CFUNCTYPE(None, ctypes.c_uint, ctypes.POINTER(ctypes.c_ubyte))(address)
    uuid = (ctypes.c_ubyte * 16)()
    get(0x9597, uuid)   # GL_DEVICE_UUID_EXT
    ctx.error           # reading clears a flag the query may have set
    return bytes(uuid).hex()

_INSTALL_HINT = ("install Mesa's EGL and drivers (Debian/Ubuntu: apt-get install -y libegl1 "
                 "libegl-mesa0 libgl1-mesa-dri libgles2) or an NVIDIA driver with EGL")


def get_context():
    """The process's GL context, created on first use.

    Raises
    ------
    GLUnavailableError
        If moderngl, libEGL or a driver is missing, or the driver offers less than OpenGL 4.5.
    """
    global _CONTEXT
    if _CONTEXT is not None:
        return _CONTEXT
    try:   # late on purpose: commands that draw nothing import this module
        import moderngl
    except ImportError as exc:  # pragma: no cover - a dependency of the package
        raise GLUnavailableError("<gl>", "moderngl", f"cannot import moderngl: {exc}") from None
    global _DEVICE
    device = device_index()
    extra = {} if device is None else {"device_index": device}
    try:
        ctx = moderngl.create_context(standalone=True, backend="egl", require=REQUIRED_VERSION,
                                      **extra)
    except Exception as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        found = re.search(r"requested device index (\d+), but found (\d+) devices?", message)
        if found:
            n = int(found.group(2))
            raise GLUnavailableError(DEVICE_ENV, str(device), f"EGL finds {n} device"
                                     f"{'' if n == 1 else 's'} (indices 0 to {n - 1})"
                                     ) from None
        what = "libEGL" if re.search(r"egl", message, re.I) else "an EGL driver"
        raise GLUnavailableError("<gl>", "context", f"cannot create an OpenGL context through EGL "
                                 f"({message}); {what} is missing: {_INSTALL_HINT}") from None
    if ctx.version_code < REQUIRED_VERSION:
        version = ctx.info.get("GL_VERSION", "?")
        ctx.release()
        raise GLUnavailableError("<gl>", "context", f"OpenGL {REQUIRED_VERSION // 100}."
                                 f"{REQUIRED_VERSION % 100 // 10} core is required, the driver "
                                 f"offers {version}: {_INSTALL_HINT}")
    # A 1x1 framebuffer to bind while others are released: moderngl re-binds the last bound
    # framebuffer after creating one, and binding a deleted name is GL_INVALID_OPERATION.
    ctx.extra = {"parking_fbo": ctx.simple_framebuffer((1, 1)),
                 "device_uuid": device_uuid(ctx)}   # while the new context is current
    _CONTEXT, _DEVICE = ctx, device
    return ctx


def park(ctx) -> None:
    """Bind the context's parking framebuffer (call before releasing framebuffers)."""
    parking = (getattr(ctx, "extra", None) or {}).get("parking_fbo")
    if parking is not None:
        parking.use()


def check_error(ctx, what: str) -> None:
    """Raise :class:`GLResourceError` if the GL error flag is set (``what`` names the call)."""
    error = ctx.error
    if error != "GL_NO_ERROR":
        raise GLResourceError("<gl>", what, f"{error} (renderer {ctx.info.get('GL_RENDERER')})")


def is_software_renderer(renderer: str) -> bool:
    """True for CPU rasterizers, whose timer queries are meaningless."""
    return bool(re.search(r"llvmpipe|softpipe|swrast|software|lavapipe", renderer, re.I))


def gl_info(ctx=None) -> dict:
    """What the driver is and offers: renderer, version, limits and the extensions that matter."""
    ctx = ctx or get_context()
    info = ctx.info
    extensions = set(ctx.extensions)
    renderer = info.get("GL_RENDERER", "")
    return {
        "renderer": renderer,
        "vendor": info.get("GL_VENDOR", ""),
        "version": info.get("GL_VERSION", ""),
        "version_code": ctx.version_code,
        "max_3d_texture_size": int(info["GL_MAX_3D_TEXTURE_SIZE"]),
        "max_texture_size": int(info["GL_MAX_TEXTURE_SIZE"]),
        # the MSAA voxelizer draws into a framebuffer without attachments, whose sample count is
        # bounded by GL_MAX_FRAMEBUFFER_SAMPLES (not GL_MAX_SAMPLES)
        "max_samples": int(info.get("GL_MAX_FRAMEBUFFER_SAMPLES", ctx.max_samples)),
        "software_renderer": is_software_renderer(renderer),
        "extensions": {name: name in extensions for name in EXTENSIONS_OF_INTEREST},
        "egl_vendor_file": os.environ.get("__EGL_VENDOR_LIBRARY_FILENAMES"),
        # the EGL device the process's context was made on (None: the driver's default), and
        # the physical device's UUID (GL_EXT_memory_object; None without it)
        "device_index": _DEVICE if ctx is _CONTEXT else None,
        "device_uuid": (getattr(ctx, "extra", None) or {}).get("device_uuid"),
    }
