"""robosuite's offscreen render contexts, freed in their own GL context.

robosuite 1.5.2's ``MjRenderContext.__del__`` frees MuJoCo's GL objects (the offscreen
framebuffer, its buffers, the mesh lists, the textures) in whatever GL context is current
when it runs, and only then destroys its own. GL object names are numbered per context,
so with several envs in one process, closing one env, or the garbage collector reclaiming
the render context of a robosuite env that rebuilt its sim (a hard reset), deletes the
same-numbered objects of the env rendered last. That env then renders without a
framebuffer or meshes, silently: wrong images, and much faster ones.

:func:`install` wraps the destructor so that, under EGL (what mv_bench renders with by
default), it makes its own context current first and afterwards makes current again the
context that was current before, so an env that relies on its context staying current
(robosuite's own render path does) is not left without one. Where it cannot (EGL refuses
because the context is current in another thread, or the interpreter is exiting and has
already cleared this module), it frees as robosuite does. Under other GL backends
robosuite's destructor is kept as it is.

:func:`make_current` makes a render context current unless it already is (robosuite makes
an env's context current only when creating it).
"""
from __future__ import annotations

import ctypes
import sys

from robosuite.utils import binding_utils

_WRAPPED = "_mv_bench_frees_in_own_context"


#: robosuite's EGL context module; loaded (by robosuite) only when it renders with EGL
_EGL_CONTEXT_MODULE = "robosuite.renderers.context.egl_context"
#: libEGL's ``eglGetCurrentContext``, called directly (PyOpenGL's wrapper costs more than the call)
_egl_get_current_context = None


def _egl_module(gl_ctx):
    """robosuite's EGL context module if ``gl_ctx`` is one of its live EGL contexts, else None."""
    egl_context = sys.modules.get(_EGL_CONTEXT_MODULE)
    if egl_context is None or not isinstance(gl_ctx, egl_context.EGLGLContext) or not gl_ctx._context:
        return None
    return egl_context


def _freeing_in_own_context(robosuite_del):
    def __del__(self):
        gl_ctx = getattr(self, "gl_ctx", None)
        try:
            egl_context = _egl_module(gl_ctx)
        except Exception:  # at interpreter exit this module's globals may already be None
            egl_context = None
        if egl_context is None:
            robosuite_del(self)
            return
        EGL = egl_context.EGL
        try:
            previous = EGL.eglGetCurrentContext()
            restore = bool(previous) and previous.address != gl_ctx._context.address
            gl_ctx.make_current()
        except Exception:  # EGL refuses (current in another thread): robosuite's way, as before
            robosuite_del(self)
            return
        try:
            robosuite_del(self)  # frees MuJoCo's objects, then destroys the context
        finally:
            if restore:
                EGL.eglMakeCurrent(egl_context.EGL_DISPLAY, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, previous)

    setattr(__del__, _WRAPPED, True)
    __del__.__doc__ = robosuite_del.__doc__
    return __del__


def install() -> None:
    """Make ``MjRenderContext.__del__`` free in its own GL context (idempotent)."""
    cls = binding_utils.MjRenderContext
    if not getattr(cls.__del__, _WRAPPED, False):
        cls.__del__ = _freeing_in_own_context(cls.__del__)


def make_current(gl_ctx) -> None:
    """Make robosuite's GL context ``gl_ctx`` current in this thread; under EGL, only if it
    is not already."""
    global _egl_get_current_context
    if _egl_module(gl_ctx) is not None:
        if _egl_get_current_context is None:
            function = ctypes.CDLL("libEGL.so.1").eglGetCurrentContext
            function.restype, function.argtypes = ctypes.c_void_p, []
            _egl_get_current_context = function
        if _egl_get_current_context() == gl_ctx._context.address:
            return
    gl_ctx.make_current()
