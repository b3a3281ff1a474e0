"""pyrender and EGL plumbing: headless import, a fast-upload primitive, and a context release that is safe.

Nothing here is imported by ``common.render`` or ``common.render.camera``. pyrender itself is imported
only when `load_pyrender` runs.
"""

from __future__ import annotations

import functools
import os
from types import ModuleType
from typing import Any

import numpy as np


def load_pyrender() -> ModuleType:
    """Import pyrender for headless use: EGL by default, and numpy 2's missing ``np.infty`` restored.

    pyrender 0.1.45 still uses ``np.infty`` (removed in numpy 2) in bounds and shadow code, and PyOpenGL
    picks its platform at import time, so both are set up here before the first import. An explicit
    ``PYOPENGL_PLATFORM`` in the environment is respected.

    Mesa's llvmpipe rasterises in the calling thread (``LP_NUM_THREADS=0``) unless the environment says
    otherwise: a 128x128 frame gains nothing from rasteriser threads (`bench.render`: the same ms with
    0, 1 or 2), while an actor process per core loses to their hand-offs (`bench.pipeline`'s
    actor_alone_env_steps_per_s: 172 env steps/s with 0 against 152 with Mesa's default of one thread
    per core, quiet 2-core machine). A GPU's own EGL ignores it.
    """
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    os.environ.setdefault("LP_NUM_THREADS", "0")
    if not hasattr(np, "infty"):
        setattr(np, "infty", np.inf)  # noqa: B010 (np.infty is not in numpy 2's stubs)
    import pyrender

    return pyrender


@functools.cache
def interleaved_primitive_type() -> Any:
    """A pyrender Primitive uploaded from one pre-interleaved (V, 7) float32 array.

    pyrender's own upload hstacks positions and colours, flattens and converts them on every upload
    (about a third of a millisecond at 40 bricks); the merged geometry is already interleaved, so
    this subclass hands it to glBufferData as is. The attribute layout is pyrender 0.1.45's for a
    primitive with positions and color_0 (locations 0 and 1, then the instance matrix at 2-5).
    """
    import ctypes

    from OpenGL import GL

    pyrender = load_pyrender()
    base: Any = pyrender.Primitive

    class InterleavedPrimitive(base):
        _vaid: Any
        _buffers: list[Any]

        def __init__(self, vertices: np.ndarray, material: Any) -> None:
            self._interleaved = np.ascontiguousarray(vertices, dtype=np.float32)
            super().__init__(
                positions=self._interleaved[:, :3],
                color_0=self._interleaved[:, 3:7],
                material=material,
                mode=pyrender.constants.GLTF.TRIANGLES,
            )

        def _add_to_context(self) -> None:
            if self._vaid is not None:
                raise ValueError("Mesh is already bound to a context")
            self._vaid = GL.glGenVertexArrays(1)
            GL.glBindVertexArray(self._vaid)
            data = self._interleaved
            vertex_buffer = GL.glGenBuffers(1)
            self._buffers.append(vertex_buffer)
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, vertex_buffer)
            GL.glBufferData(GL.GL_ARRAY_BUFFER, data.nbytes, data, GL.GL_STATIC_DRAW)
            stride = data.shape[1] * data.itemsize
            for location, (size, offset) in enumerate(((3, 0), (4, 3))):
                GL.glVertexAttribPointer(
                    location, size, GL.GL_FLOAT, GL.GL_FALSE, stride, ctypes.c_void_p(offset * data.itemsize)
                )
                GL.glEnableVertexAttribArray(location)
            model = np.eye(4, dtype=np.float32).ravel()
            model_buffer = GL.glGenBuffers(1)
            self._buffers.append(model_buffer)
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, model_buffer)
            GL.glBufferData(GL.GL_ARRAY_BUFFER, model.nbytes, model, GL.GL_STATIC_DRAW)
            for column in range(4):
                location = 2 + column
                GL.glEnableVertexAttribArray(location)
                GL.glVertexAttribPointer(
                    location, 4, GL.GL_FLOAT, GL.GL_FALSE, 64, ctypes.c_void_p(16 * column)
                )
                GL.glVertexAttribDivisor(location, 1)
            GL.glBindVertexArray(0)

    return InterleavedPrimitive


def release_offscreen(offscreen: Any) -> None:
    """Free a pyrender ``OffscreenRenderer`` without breaking the other renderers of this process.

    pyrender's own ``delete()`` (also run by its ``__del__``) calls ``eglTerminate`` on the EGL display,
    which every context on the device shares, so closing (or garbage-collecting) one renderer would
    kill all the others. This frees the GL objects, destroys only this context, and detaches the
    platform so that pyrender's ``__del__`` has nothing left to terminate.
    """
    platform = getattr(offscreen, "_platform", None)
    if platform is None:
        return
    display = getattr(platform, "_egl_display", None)
    context = getattr(platform, "_egl_context", None)
    if display is None or context is None:  # not EGL (or already released): pyrender's own teardown
        offscreen.delete()
        return
    from OpenGL import EGL

    try:
        platform.make_current()
        offscreen._renderer.delete()
    finally:
        EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)
        EGL.eglDestroyContext(display, context)
        platform._egl_context = None
        platform._egl_display = None
        offscreen._renderer = None
        offscreen._platform = None
