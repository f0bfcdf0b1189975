"""A headless OpenGL context on its own EGL display, for moderngl (ctypes; no Drake).

Why not ``moderngl.create_standalone_context(backend="egl")``: that context lives on the EGL
display of the first device, which is the display Drake's ``RenderEngineVtk`` uses too; when
a VTK engine is destroyed, VTK terminates that display and every context on it, and a later
render on ours would silently draw nothing. This context sits on Mesa's surfaceless platform
display (``EGL_PLATFORM_SURFACELESS_MESA``), which no other library here terminates; where
that platform is missing it falls back to the device display (and says so in
:attr:`EglContext.platform`).

:class:`EglContext` is the loader moderngl takes (``moderngl.create_context(context=...)``):
``load_opengl_function(name)``, and ``__enter__``/``__exit__`` that make the context current
and restore whatever context was current before (VTK's, for instance).
"""

from __future__ import annotations

import ctypes
import ctypes.util

_EGL_PLATFORM_SURFACELESS_MESA = 0x31DD
_EGL_PLATFORM_DEVICE_EXT = 0x313F
_EGL_OPENGL_API = 0x30A2
_EGL_CONTEXT_MAJOR_VERSION = 0x3098
_EGL_CONTEXT_MINOR_VERSION = 0x30FB
_EGL_CONTEXT_OPENGL_PROFILE_MASK = 0x30FD
_EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT = 0x1
_EGL_DRAW = 0x3059
_EGL_READ = 0x305A
_EGL_NONE = 0x3038

_egl = None


def _lib():
    global _egl
    if _egl is None:
        name = ctypes.util.find_library("EGL") or "libEGL.so.1"
        try:
            lib = ctypes.CDLL(name)
        except OSError as error:
            raise RuntimeError(
                f"the gl renderer needs libEGL (Mesa or a GPU driver); cannot load {name!r}: "
                f"{error}"
            ) from None
        vp, ci = ctypes.c_void_p, ctypes.c_int
        for fname, res, args in (
            ("eglGetPlatformDisplay", vp, [ctypes.c_uint, vp, vp]),
            ("eglQueryDevicesEXT", ci, [ci, ctypes.POINTER(vp), ctypes.POINTER(ci)]),
            ("eglInitialize", ci, [vp, ctypes.POINTER(ci), ctypes.POINTER(ci)]),
            ("eglBindAPI", ci, [ctypes.c_uint]),
            ("eglCreateContext", vp, [vp, vp, vp, ctypes.POINTER(ci)]),
            ("eglDestroyContext", ci, [vp, vp]),
            ("eglMakeCurrent", ci, [vp, vp, vp, vp]),
            ("eglGetCurrentContext", vp, []),
            ("eglGetCurrentDisplay", vp, []),
            ("eglGetCurrentSurface", vp, [ci]),
            ("eglGetProcAddress", vp, [ctypes.c_char_p]),
            ("eglGetError", ci, []),
        ):
            if hasattr(lib, fname):
                f = getattr(lib, fname)
                f.restype, f.argtypes = res, args
        _egl = lib
    return _egl


class EglContext:
    """An OpenGL 3.3 core context on a private EGL display (see the module); current after
    construction, until the first ``__exit__``."""

    def __init__(self):
        egl = _lib()
        self.platform = "surfaceless"
        self.display = egl.eglGetPlatformDisplay(_EGL_PLATFORM_SURFACELESS_MESA, None, None)
        major, minor = ctypes.c_int(), ctypes.c_int()
        if not self.display or not egl.eglInitialize(
            self.display, ctypes.byref(major), ctypes.byref(minor)
        ):
            self.platform = "device"
            device = ctypes.c_void_p()
            count = ctypes.c_int()
            if not hasattr(egl, "eglQueryDevicesEXT"):
                raise RuntimeError("EGL has neither the surfaceless platform nor devices")
            egl.eglQueryDevicesEXT(1, ctypes.byref(device), ctypes.byref(count))
            self.display = egl.eglGetPlatformDisplay(_EGL_PLATFORM_DEVICE_EXT, device, None)
            if not self.display or not egl.eglInitialize(
                self.display, ctypes.byref(major), ctypes.byref(minor)
            ):
                raise RuntimeError(f"cannot initialise an EGL display (error {self._error()})")
        if not egl.eglBindAPI(_EGL_OPENGL_API):
            raise RuntimeError(f"EGL cannot bind the OpenGL API (error {self._error()})")
        attributes = (ctypes.c_int * 7)(
            _EGL_CONTEXT_MAJOR_VERSION,
            3,
            _EGL_CONTEXT_MINOR_VERSION,
            3,
            _EGL_CONTEXT_OPENGL_PROFILE_MASK,
            _EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT,
            _EGL_NONE,
        )
        self.context = egl.eglCreateContext(self.display, None, None, attributes)
        if not self.context:
            raise RuntimeError(
                f"cannot create an OpenGL 3.3 core context on EGL (error {self._error()})"
            )
        self._saved: list = []
        self.__enter__()

    @staticmethod
    def _error() -> str:
        return hex(_lib().eglGetError())

    def load_opengl_function(self, name: str) -> int:
        return _lib().eglGetProcAddress(name.encode()) or 0

    def __enter__(self):
        egl = _lib()
        self._saved.append(
            (
                egl.eglGetCurrentDisplay(),
                egl.eglGetCurrentSurface(_EGL_DRAW),
                egl.eglGetCurrentSurface(_EGL_READ),
                egl.eglGetCurrentContext(),
            )
        )
        if not egl.eglMakeCurrent(self.display, None, None, self.context):
            self._saved.pop()
            raise RuntimeError(f"cannot make the gl renderer's context current ({self._error()})")
        return self

    def __exit__(self, *args):
        egl = _lib()
        display, draw, read, context = self._saved.pop()
        if display and context:
            egl.eglMakeCurrent(display, draw, read, context)
        else:
            egl.eglMakeCurrent(self.display, None, None, None)

    def release(self):
        if self.context:
            _lib().eglDestroyContext(self.display, self.context)
            self.context = None
