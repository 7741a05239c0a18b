"""``render_mode`` checks and the on-screen viewer of ``render_mode="human"``.

Frames (``"rgb_array"``) come from :meth:`pneugym.envs.core.ReachCore.render` and need no
display (MuJoCo's EGL backend). A window needs one: :func:`require_display` says so with a
clear error *before* anything touches GLFW, which would otherwise abort the process on a
headless machine.
"""

from __future__ import annotations

import os
import sys
import time

from pneugym.errors import ParameterError, PneugymError

RENDER_MODES = ("human", "rgb_array")


class DisplayError(PneugymError, RuntimeError):
    """``render_mode="human"`` was asked for where no window can open."""


def display_available() -> bool:
    """Whether a window can open: on Linux a DISPLAY or WAYLAND_DISPLAY must be set."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def require_display() -> None:
    """Raise :class:`DisplayError` unless a window can open."""
    if not display_available():
        raise DisplayError(
            "render_mode='human' needs a display, but neither DISPLAY nor WAYLAND_DISPLAY is "
            "set (headless machine). Use render_mode='rgb_array' and write the frames to a "
            "video, e.g. `pneugym rollout --video out/rollout.mp4`.")


def check_render_mode(render_mode, allowed=RENDER_MODES):
    """``render_mode`` after checking it is None or one of ``allowed`` (and, for "human",
    that a display exists)."""
    if render_mode is not None and render_mode not in allowed:
        raise ParameterError(
            f"render_mode must be None or one of {', '.join(allowed)}; got {render_mode!r}")
    if render_mode == "human":
        require_display()
    return render_mode


class HumanViewer:
    """A passive MuJoCo viewer window, paced at ``fps`` frames per second of wall time."""

    def __init__(self, fps: float):
        self.fps = float(fps)
        self._viewer = None
        self._model = None
        self._last = None

    def show(self, scene) -> None:
        require_display()
        if self._viewer is None or self._model is not scene.model:
            self.close()
            try:
                import mujoco.viewer

                self._viewer = mujoco.viewer.launch_passive(scene.model, scene.data)
            except Exception as exc:  # pragma: no cover - needs a display
                raise DisplayError(f"could not open a MuJoCo viewer window ({exc}); use "
                                   "render_mode='rgb_array' instead") from exc
            self._model = scene.model
        if not self._viewer.is_running():  # pragma: no cover - the user closed the window
            return
        self._viewer.sync()
        now = time.perf_counter()
        if self._last is not None:
            wait = 1.0 / self.fps - (now - self._last)
            if wait > 0:
                time.sleep(wait)
        self._last = time.perf_counter()

    def close(self) -> None:
        viewer, self._viewer, self._model = self._viewer, None, None
        if viewer is not None:  # pragma: no cover - needs a display
            viewer.close()

