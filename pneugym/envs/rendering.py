"""Rendering of the reach tasks: frames, the target ring, ``render_mode`` checks, the viewer.

Frames (``"rgb_array"``) come from :class:`Frames` (the MuJoCo chain coloured by pressure,
the target projected into the camera) and need no display (MuJoCo's EGL backend). A
window needs one: :func:`require_display` says so with a clear error *before* anything
touches GLFW, which would otherwise abort the process on a headless machine.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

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
            "video, e.g. `pneugym rollout --video out/rollout.mp4`; Gymnasium's check_env "
            "renders every mode: pass skip_render_check=True there.")


def check_render_mode(render_mode, allowed=RENDER_MODES):
    """``render_mode`` after checking it is None or one of ``allowed``. A "human" env is
    made even without a display (Gymnasium's ``check_env`` makes one of every declared
    mode): its first frame, :meth:`HumanViewer.show`, raises :class:`DisplayError`."""
    if render_mode is not None and render_mode not in allowed:
        raise ParameterError(
            f"render_mode must be None or one of {', '.join(allowed)}; got {render_mode!r}")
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



class Frames:
    """The frames of B channels: the MuJoCo chain of a channel, posed and coloured by its
    bladder pressures, with the target drawn as a red ring.

    Dynamic mode shows each channel's own chain (the physics'). Kinematic mode poses one
    scene shared by all channels, made on the first request (so no MuJoCo model exists
    until a frame is asked for).
    """

    def __init__(self, config, physics, task):
        self.config, self.physics, self.task = config, physics, task
        self.view = None  # kinematic mode's scene, made lazily

    def scene_for(self, k: int):
        """The MuJoCo chain showing channel ``k``."""
        cfg, ph = self.config, self.physics
        if ph.scenes is not None:
            scene = ph.scenes[k]
        else:
            if self.view is None:
                from pneugym.chain import ChainScene

                n = ph.n_bladders
                self.view = ChainScene(n_links=n, link_length_m=cfg.length_m / n)
            scene = self.view
            scene.set_pose(ph.mechs[k].joint_angles(ph.bladder_p[k]))
        scene.set_pressure_colors(ph.bladder_p[k], cfg.p_max_pa)
        return scene

    def render(self, k: int) -> np.ndarray:
        """uint8 (H, W, 3) frame of channel ``k``: links coloured by pressure, target marked."""
        cfg = self.config
        frame = self.scene_for(k).render(cfg.render_width, cfg.render_height, camera=cfg.camera)
        return draw_target(frame, self.task.target[k], cfg.length_m, cfg.camera)

    @property
    def has_renderer(self) -> bool:
        scenes = self.physics.scenes if self.physics.scenes is not None else [self.view]
        return any(s is not None and s.has_renderer for s in scenes)

    def close(self) -> None:
        for s in (self.physics.scenes or []) + [self.view]:
            if s is not None:
                s.close()
        self.view = None


def project_to_pixels(xy, length_m: float, camera: str, width: int, height: int):
    """Chain-plane point (m, relative to the base) -> (column, row) in a frame of ``camera``.

    Both fixed cameras look along the chain plane's normal, so the projection is affine:
    the camera's view centre maps to the image centre and its half-height to height / 2.
    """
    from pneugym.chain import builder as b

    if camera == "bend":
        centre = np.array(b.BEND_VIEW_CENTER) * length_m
        half = b.BEND_VIEW_HALF * length_m
    else:
        centre, half = np.zeros(2), b.CAMERA_MARGIN * length_m
    px_per_m = 0.5 * height / half
    col = 0.5 * width + (xy[0] - centre[0]) * px_per_m
    row = 0.5 * height - (xy[1] - centre[1]) * px_per_m
    return col, row


def draw_target(frame: np.ndarray, target_m, length_m: float, camera: str) -> np.ndarray:
    """``frame`` with a red ring at the target (a copy; the scene has no target body)."""
    h, w = frame.shape[:2]
    col, row = project_to_pixels(target_m, length_m, camera, w, h)
    radius = max(3.0, 0.02 * min(h, w))
    rr, cc = np.ogrid[:h, :w]
    dist = np.hypot(rr + 0.5 - row, cc + 0.5 - col)
    ring = np.abs(dist - radius) <= max(1.0, radius / 5)
    out = frame.copy()
    out[ring] = (220, 30, 30)
    return out
