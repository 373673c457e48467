"""The OpenGL backend that MuJoCo renders with, chosen explicitly before the first GL context.

MuJoCo reads MUJOCO_GL when `mujoco` is first imported, and PyOpenGL fixes its platform on its own
first import. `choose_backend()` is called by the renderer before it opens a context (and by `realm-sim
bench` before it records the backend): a user's MUJOCO_GL is respected; otherwise EGL is used (a GPU when
present, Mesa's software rasteriser otherwise), and OSMesa when no EGL display starts.
"""

from __future__ import annotations

import ctypes
import os
import sys


def _egl_display_starts() -> bool:
    """Whether an EGL device display initialises (the same route mujoco.egl takes), via ctypes."""
    try:
        egl = ctypes.CDLL("libEGL.so.1")
    except OSError:
        return False
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    query_ptr = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
    display_ptr = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
    if not query_ptr or not display_ptr:
        return False
    query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                             ctypes.POINTER(ctypes.c_int))(query_ptr)
    platform_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p,
                                        ctypes.c_void_p)(display_ptr)
    egl.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    egl.eglTerminate.argtypes = [ctypes.c_void_p]
    devices, count = (ctypes.c_void_p * 16)(), ctypes.c_int(0)
    if not query(16, devices, ctypes.byref(count)):
        return False
    for device in devices[:count.value]:
        display = platform_display(0x313F, device, None)  # EGL_PLATFORM_DEVICE_EXT
        if display and egl.eglInitialize(display, None, None):
            egl.eglTerminate(display)
            return True
    return False


def choose_backend() -> None:
    """Set MUJOCO_GL (unless the user did): EGL when a display starts, OSMesa otherwise."""
    if "MUJOCO_GL" in os.environ or not sys.platform.startswith("linux"):
        return
    chosen = "egl"
    if not _egl_display_starts():
        print("realm-sim: EGL could not start a display; falling back to OSMesa software rendering "
              "(MUJOCO_GL=osmesa, needs libOSMesa)", file=sys.stderr)
        chosen = "osmesa"
    os.environ["MUJOCO_GL"] = chosen
    if "mujoco" in sys.modules:
        # mujoco was imported first and chose its context class without MUJOCO_GL: choose again,
        # which works as long as PyOpenGL has not fixed its platform yet.
        if "OpenGL" in sys.modules:
            print(f"realm-sim: OpenGL was imported before the backend was chosen; set MUJOCO_GL={chosen} "
                  "for headless rendering", file=sys.stderr)
            return
        import importlib

        try:
            from mujoco.rendering.classic import gl_context
        except ImportError:  # mujoco 3.x
            from mujoco import gl_context
        gl_context.GLContext = importlib.import_module(f"mujoco.{chosen}").GLContext


def backend() -> str:
    """The OpenGL backend MuJoCo renders with (the MUJOCO_GL value in effect)."""
    return os.environ.get("MUJOCO_GL", "default")
