"""Offscreen frames of a chain scene.  The GL context is made on the first frame only.

Headless Linux needs ``MUJOCO_GL=egl`` (or ``osmesa``) *before* mujoco is imported;
:mod:`pneugym` sets ``egl`` as a default when no display is present.
"""

from __future__ import annotations

import atexit
import weakref

import mujoco
import numpy as np

from pneugym.errors import ParameterError, check_int

MAX_SIZE_PX = 8192

#: Every LazyRenderer that may hold a GL context. A context left to ``Renderer.__del__``
#: at interpreter exit is freed after the GL module's globals are gone (osmesa prints
#: "Exception ignored in Renderer.__del__"); :func:`close_all` frees them first.
_LIVE: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def close_all() -> None:
    """Free the GL context of every renderer still open (run at exit, before teardown)."""
    for frames in list(_LIVE):
        frames.close()


class LazyRenderer:
    """At most one ``mujoco.Renderer`` for ``model``, created by the first :meth:`render`.

    A request for another image size replaces it (one GL context per scene at any time).
    """

    def __init__(self, model: mujoco.MjModel):
        self._model = model
        self._renderer: mujoco.Renderer | None = None
        self._size: tuple[int, int] | None = None
        self._cameras = tuple(model.camera(i).name for i in range(model.ncam))

    @property
    def created(self) -> bool:
        """True once a GL context exists (and until :meth:`close`)."""
        return self._renderer is not None

    def _ensure(self, width: int, height: int) -> mujoco.Renderer:
        if self._renderer is not None and self._size == (width, height):
            return self._renderer
        self.close()
        vis = self._model.vis.global_
        vis.offwidth = max(vis.offwidth, width)    # the framebuffer is sized from the model
        vis.offheight = max(vis.offheight, height)
        try:
            self._renderer = mujoco.Renderer(self._model, height=height, width=width)
        except Exception as exc:  # no GL backend: say how to get one
            raise RuntimeError(f"could not create an offscreen OpenGL context ({exc}); on a "
                               "headless machine set MUJOCO_GL=egl (or osmesa) before mujoco "
                               "is imported") from exc
        self._size = (width, height)
        _LIVE.add(self)
        return self._renderer

    def render(self, data: mujoco.MjData, width: int, height: int, camera: str) -> np.ndarray:
        """uint8 RGB frame, shape (height, width, 3), from the named fixed camera."""
        width = check_int("width", width, low=1, high=MAX_SIZE_PX)
        height = check_int("height", height, low=1, high=MAX_SIZE_PX)
        if camera not in self._cameras:
            raise ParameterError(f"camera must be one of {', '.join(self._cameras)}; "
                                 f"got {camera!r}")
        renderer = self._ensure(width, height)
        mujoco.mj_camlight(self._model, data)  # kinematic mode never computes camera poses
        renderer.update_scene(data, camera=camera)
        return renderer.render()

    def close(self) -> None:
        """Free the GL context; idempotent."""
        renderer, self._renderer, self._size = self._renderer, None, None
        _LIVE.discard(self)
        if renderer is not None:
            renderer.close()
