"""A chain model with its state: joint targets in, pose and frames out.

``mode="kinematic"`` (default) writes the targets into ``qpos`` and runs ``mj_kinematics`` only:
the pose is exactly Eq. 19's chain, at the cost of a few microseconds.  ``mode="dynamic"``
sends the targets to position actuators and integrates with ``mj_step``, so link inertia,
gravity and contact with obstacles make the pose lag or miss its target.

Every position is reported in the chain plane relative to the base, (x, y) in metres, with
the sign convention of :mod:`pneugym.mechanics` (positive angles bend toward +y = world +z).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from pneugym.chain.builder import ChainConfig, build_model
from pneugym.chain.colormap import pressure_rgb
from pneugym.errors import ParameterError, check_finite, check_nonnegative

_STEP_TOLERANCE = 1e-6  # fraction of a timestep by which a duration may miss a multiple


def _as_slice(indices):
    """A slice when the addresses are contiguous (always, for this builder): 4x faster writes."""
    idx = np.asarray(indices, dtype=int)
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


class ChainScene:
    """The MuJoCo chain of :class:`ChainConfig`; ``ChainScene(n_links=10)`` or
    ``ChainScene(config, mode="dynamic")`` (keyword arguments override the config)."""

    def __init__(self, config: ChainConfig | None = None, **overrides):
        if config is None:
            if "n_links" not in overrides:
                raise ParameterError("n_links is required (an integer >= 1)")
            config = ChainConfig(**overrides)
        elif not isinstance(config, ChainConfig):
            raise ParameterError(f"config must be a ChainConfig, got {type(config).__name__}")
        elif overrides:
            config = dataclasses.replace(config, **overrides)
        self.config = config
        self.model = build_model(config)
        self.data = mujoco.MjData(self.model)
        m, n = self.model, config.n_links
        self._qadr = _as_slice([m.joint(f"joint{i}").qposadr[0] for i in range(n)])
        self._dadr = _as_slice([m.joint(f"joint{i}").dofadr[0] for i in range(n)])
        self._geom_ids = np.array([m.geom(f"bladder{i}").id for i in range(n)])
        self._link_ids = np.array([m.body(f"link{i}").id for i in range(n)])
        self._act_ids = (_as_slice([m.actuator(f"act{i}").id for i in range(n)])
                         if config.mode == "dynamic" else None)
        self._tip = self.data.site("tip")
        self._base = np.array(m.body("base").pos)  # a child of the world: pos is world pos
        self._targets = np.zeros(n)
        self._frames = None  # LazyRenderer, made by the first render()
        mujoco.mj_kinematics(m, self.data)

    # -- sizes ----------------------------------------------------------------------------
    @property
    def n_links(self) -> int:
        return self.config.n_links

    @property
    def mode(self) -> str:
        return self.config.mode

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def time_s(self) -> float:
        """Simulated time (s): the sum of the durations passed to :meth:`advance`."""
        return float(self.data.time)

    # -- input ----------------------------------------------------------------------------
    def _angles(self, joint_angles) -> np.ndarray:
        arr = np.asarray(joint_angles, dtype=float)
        if arr.shape != (self.n_links,):
            raise ParameterError(f"joint_angles must have shape ({self.n_links},) (rad), "
                                 f"got shape {arr.shape}")
        if not np.isfinite(arr).all():
            raise ParameterError(f"joint_angles must be finite, got {joint_angles!r}")
        return arr

    def set_targets(self, joint_angles) -> None:
        """Relative joint angles (rad, shape (N,)) that the next :meth:`advance` goes to."""
        self._targets[:] = self._angles(joint_angles)
        if self._act_ids is not None:
            self.data.ctrl[self._act_ids] = self._targets

    @property
    def targets(self) -> np.ndarray:
        return self._targets.copy()

    def substeps(self, duration_s: float) -> int:
        """round(duration / timestep); ParameterError unless that is a multiple to 1e-6 step."""
        duration_s = check_nonnegative("duration_s", duration_s, "s")
        dt = self.timestep_s
        n = round(duration_s / dt)
        if abs(n * dt - duration_s) > _STEP_TOLERANCE * dt:
            raise ParameterError(f"duration_s must be a multiple of timestep_s = {dt:g} s, got "
                                 f"{duration_s:g} s ({duration_s / dt:.6g} steps)")
        return n

    def advance(self, duration_s: float = 0.0) -> None:
        """Move toward the targets for ``duration_s`` seconds.

        kinematic: the pose jumps to the targets (velocities zero); the duration only advances
        ``time_s``.  dynamic: ``substeps(duration_s)`` calls of ``mj_step``.
        """
        m, d = self.model, self.data
        if self._act_ids is None:
            if duration_s:
                d.time += check_nonnegative("duration_s", duration_s, "s")
            d.qpos[self._qadr] = self._targets
            mujoco.mj_kinematics(m, d)
            return
        n = self.substeps(duration_s)
        if n:
            mujoco.mj_step(m, d, nstep=n)
        mujoco.mj_kinematics(m, d)  # mj_step leaves positions one step behind qpos

    def set_pose(self, joint_angles) -> None:
        """Put the chain at ``joint_angles`` at rest (targets too), in either mode."""
        self.set_targets(joint_angles)
        self.data.qpos[self._qadr] = self._targets
        self.data.qvel[self._dadr] = 0.0
        mujoco.mj_kinematics(self.model, self.data)

    def reset(self) -> None:
        """Straight chain at rest, time 0, targets 0 (link colours are kept)."""
        mujoco.mj_resetData(self.model, self.data)
        self._targets[:] = 0.0
        mujoco.mj_kinematics(self.model, self.data)

    # -- state ----------------------------------------------------------------------------
    def get_state(self) -> dict:
        """The simulation state, bit for bit: MuJoCo's full integration state (time, qpos,
        qvel, act, ctrl, warm start, ...) and the joint targets. Plain numpy arrays."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return {"mujoco_integration": state, "targets": self._targets.copy()}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` of a scene of the same model."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        arr = np.asarray(state["mujoco_integration"], dtype=float)
        if arr.shape != (mujoco.mj_stateSize(self.model, spec),):
            raise ParameterError(f"scene state of shape {arr.shape} does not fit this chain")
        mujoco.mj_setState(self.model, self.data, arr, spec)
        self._targets[:] = state["targets"]
        mujoco.mj_kinematics(self.model, self.data)  # as advance() leaves the positions

    # -- output ---------------------------------------------------------------------------
    def joint_angles(self) -> np.ndarray:
        """Actual relative joint angles (rad), shape (N,)."""
        return self.data.qpos[self._qadr].copy()

    def tip_position(self) -> np.ndarray:
        """Tip (x, y) in the chain plane relative to the base (m), from the ``tip`` site."""
        p = self._tip.xpos
        return np.array([p[0] - self._base[0], p[2] - self._base[2]])

    def tip_heading(self) -> float:
        """Heading of the last link (rad, counter-clockwise from +x, not wrapped to +-pi).

        In a planar chain of hinges this is the sum of the actual joint angles.
        """
        return float(self.data.qpos[self._qadr].sum())

    def tip_pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, heading_rad), comparable with :meth:`pneugym.mechanics.Mechanics.tip_pose`."""
        x, y = self.tip_position()
        return float(x), float(y), self.tip_heading()

    def link_points(self) -> np.ndarray:
        """Base, joints and tip in the chain plane (m), shape (N+1, 2)."""
        pts = np.vstack([self.data.xpos[self._link_ids], self._tip.xpos[None, :]])
        return np.column_stack([pts[:, 0] - self._base[0], pts[:, 2] - self._base[2]])

    # -- looks ----------------------------------------------------------------------------
    def set_pressure_colors(self, p, p_max: float) -> None:
        """Colour link n by bladder pressure p_n (Pa gauge): viridis from 0 (dark purple) to
        ``p_max`` (yellow); values outside [0, p_max] are clipped to the end colours."""
        arr = np.asarray(check_finite("p", p), dtype=float)
        if arr.shape != (self.n_links,):
            raise ParameterError(f"p must have shape ({self.n_links},) (Pa), got {arr.shape}")
        self.model.geom_rgba[self._geom_ids, :3] = pressure_rgb(arr, p_max)
        self.model.geom_rgba[self._geom_ids, 3] = 1.0

    def link_colors(self) -> np.ndarray:
        """Current RGBA of the link geoms, shape (N, 4)."""
        return self.model.geom_rgba[self._geom_ids].copy()

    @property
    def has_renderer(self) -> bool:
        """Whether a GL context exists (only after the first :meth:`render`)."""
        return self._frames is not None and self._frames.created

    def render(self, width: int = 320, height: int = 240, camera: str = "side") -> np.ndarray:
        """uint8 RGB frame (height, width, 3) of the current pose from a named camera."""
        if self._frames is None:
            from pneugym.chain.render import LazyRenderer
            self._frames = LazyRenderer(self.model)
        return self._frames.render(self.data, width, height, camera)

    def close(self) -> None:
        """Free the renderer (if any); idempotent.  The scene stays usable without frames."""
        frames, self._frames = getattr(self, "_frames", None), None
        if frames is not None:
            frames.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: nothing left to free reliably
            pass
