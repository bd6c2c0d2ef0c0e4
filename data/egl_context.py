"""Each EGL client's own GL context, made current before pybullet draws or uploads for it.

pybullet's EGL plugin gives every client that loads it an OpenGL context of its own (a
pbuffer surface and a context on the process's one EGL display), makes it current once,
when the client loads the plugin, and never again: its ``startRendering`` draws into
whichever context is current on the calling thread. EGL keeps one current context per
thread, so in a process with two EGL clients A and B:

- after B is made, A's calls go through B's context: balls that A swaps for new ones
  (removed, and others added in their freed body ids) are missing from every later frame
  of A (``test_data_egl_context.py``);
- after B closes, its ``closeWindow`` leaves no context current, and A's frames are its
  last image again and again, whatever the scene;
- a client made in one thread and drawn in another has no current context there at all
  (measured: the process died of a segmentation fault).

:class:`EglContext` records the context the plugin made current (``eglGetCurrentContext``
with its display and surfaces, after the client's first, test image) and makes it current again
with ``eglMakeCurrent`` when another one is current: before each frame, before bodies are
added, changed or removed, and before the client disconnects (the plugin then frees its GL
objects in its own context, not in another client's). libEGL is the process's, the
library the plugin itself calls (``libEGL.so.1``, the GL vendor-neutral dispatch).

An ``eglMakeCurrent`` that fails raises :class:`~vlink.errors.DataError`: EGL refuses a
context that is current in another thread, and nothing releases a client's context, so a
client is drawn from the thread that made it (or one where it was made current since).

Sharing works because the plugin keeps its GL object names (shaders, buffers) in static
variables, and each client's fresh context creates its objects in the same order, so the
names agree; the tests compare a client's frames with a fresh client's to the byte.
"""

from __future__ import annotations

import ctypes
import functools
from dataclasses import dataclass

from vlink.errors import DataError

_EGL_DRAW, _EGL_READ = 0x3059, 0x305A
_EGL_ERRORS = {
    0x3002: "EGL_BAD_ACCESS (the context is current in another thread)",
    0x3006: "EGL_BAD_CONTEXT",
    0x3007: "EGL_BAD_CURRENT_SURFACE",
    0x3008: "EGL_BAD_DISPLAY",
    0x300D: "EGL_BAD_SURFACE",
}


@functools.cache
def _libegl() -> ctypes.CDLL | None:
    """The process's libEGL with the five entry points typed, or None (no libEGL)."""
    try:
        lib = ctypes.CDLL("libEGL.so.1")
    except OSError:
        return None
    ptr = ctypes.c_void_p
    for name, args in [
        ("eglGetCurrentDisplay", []),
        ("eglGetCurrentContext", []),
        ("eglGetCurrentSurface", [ctypes.c_int]),
    ]:
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, ptr
    lib.eglMakeCurrent.argtypes, lib.eglMakeCurrent.restype = [ptr, ptr, ptr, ptr], ctypes.c_uint
    lib.eglGetError.argtypes, lib.eglGetError.restype = [], ctypes.c_int
    return lib


@dataclass(frozen=True)
class EglContext:
    """An EGL context and the display and surfaces it was current with (raw handles)."""

    display: int | None  # ctypes gives None for a NULL handle
    draw: int | None
    read: int | None
    context: int

    @classmethod
    def current(cls) -> EglContext | None:
        """The calling thread's current context, or None (none current, or no libEGL)."""
        lib = _libegl()
        if lib is None or not lib.eglGetCurrentContext():
            return None
        return cls(
            lib.eglGetCurrentDisplay(),
            lib.eglGetCurrentSurface(_EGL_DRAW),
            lib.eglGetCurrentSurface(_EGL_READ),
            lib.eglGetCurrentContext(),
        )

    def make_current(self) -> None:
        """Make this context current on the calling thread (a no-op where it is already)."""
        lib = _libegl()
        if lib is None or lib.eglGetCurrentContext() == self.context:
            return
        if not lib.eglMakeCurrent(self.display, self.draw, self.read, self.context):
            code = lib.eglGetError()
            raise DataError(
                "could not make the EGL renderer's context current: "
                + _EGL_ERRORS.get(code, f"EGL error {code:#x}")
            )

    def release(self) -> None:
        """Leave no context current on the calling thread (GL calls then do nothing)."""
        lib = _libegl()
        if lib is not None:
            lib.eglMakeCurrent(self.display, None, None, None)
