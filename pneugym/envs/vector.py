"""Vector versions of the reach tasks: B actuators in one batched fluid solve per step.

``gym.make_vec("PneuGym/BendReach-v0", num_envs=B, vectorization_mode="vector_entry_point")``
builds :class:`BendReachVectorEnv` (likewise ValveReach). It steps the B channels of one
:class:`~pneugym.envs.core.ReachCore`: one ``FluidStepper.advance`` call for the whole batch,
the Eq. 19 tip pose as one numpy expression (MuJoCo only for frames or ``mechanics="dynamic"``).

It behaves exactly like ``SyncVectorEnv`` over B single environments: reset(seed=s) seeds
sub-environment i with s + i, autoreset is next-step (the step after ``truncated`` returns
the reset observation, reward 0 and the reset ``info``), truncation after
``max_episode_steps`` (the registration's 120 unless given), and ``info`` is a dict of
arrays, each key with its ``_key`` mask, as ``SyncVectorEnv`` builds it.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from pneugym.envs.config import DEFAULT_EPISODE_STEPS, PneuConfig, make_config
from pneugym.envs.core import ReachCore
from pneugym.envs.reach import check_seed, render_fps
from pneugym.envs.rendering import check_render_mode
from pneugym.envs.tasks import REWARD_KEYS, BendTask, ReachTask, ValveTask
from pneugym.errors import ParameterError, check_counts, check_generator, check_int, check_table, show


def _masked(info: dict, mask: np.ndarray) -> dict:
    """``info`` with a ``_key`` mask beside every key (recursively), as SyncVectorEnv does."""
    out = {}
    for key, value in info.items():
        out[key] = _masked(value, mask) if isinstance(value, dict) else value
        out[f"_{key}"] = mask.copy()
    return out


class PneuReachVectorEnv(VectorEnv):
    """B reach environments in one batch; see :class:`pneugym.envs.reach.BendReachEnv` for
    the task (spaces, reward, arguments) and the module docstring for the vector semantics.

    Parameters: ``num_envs`` (B >= 1), ``max_episode_steps`` (steps per episode, None = never
    truncate), ``render_mode`` (None or "rgb_array": ``render()`` returns a tuple of B
    frames), ``config`` and ``**settings`` as for the single environment.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20,
                                "autoreset_mode": AutoresetMode.NEXT_STEP}
    #: The task (a :class:`~pneugym.envs.tasks.ReachTask` subclass) of every channel.
    task_class: type[ReachTask]

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = DEFAULT_EPISODE_STEPS,
                 render_mode: str | None = None, config: PneuConfig | None = None,
                 config_file=None, **settings):
        self.num_envs = check_int("num_envs", num_envs, low=1)
        self.max_episode_steps = (None if max_episode_steps is None
                                  else check_int("max_episode_steps", max_episode_steps, low=1))
        self.config = make_config(config, config_file, **settings)
        self.render_mode = check_render_mode(render_mode, ("rgb_array",))
        self._use_core(ReachCore(self.config, self.task_class, self.num_envs), self.config.control_period_s)

    def _use_core(self, core, control_period_s: float) -> None:
        """Take ``core`` (B = num_envs copies) and the spaces, metadata and episode counters
        that follow from it; every vector env of the package starts so."""
        self._core = core
        low, high = core.observation_bounds()
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = core.task.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**type(self).metadata, "render_fps": render_fps(control_period_s)}
        self._rngs: list[np.random.Generator] | None = None
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._prev_done = np.zeros(self.num_envs, dtype=bool)
        self._needs_reset = True

    @property
    def dt(self) -> float:
        """Simulated seconds per ``step`` (= ``config.control_period_s``)."""
        return self.config.control_period_s

    @property
    def core(self) -> ReachCore:
        return self._core

    @property
    def task(self) -> ReachTask:
        """The task (actuator, sensors, rewards) of the B channels."""
        return self._core.task

    @property
    def skipped_solves(self) -> int:
        """Steps in which the batched solver call was skipped (all channels at rest)."""
        return self._core.skipped_solves

    # -- seeding --------------------------------------------------------------------------------
    def _seed_channels(self, seed) -> None:
        b = self.num_envs
        if seed is None:
            if self._rngs is None:
                self._rngs = [seeding.np_random()[0] for _ in range(b)]
            return
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            seeds = [check_seed(seed) + i for i in range(b)]
        else:
            try:
                seeds = list(seed)
            except TypeError:
                raise ParameterError(f"seed must be None, an int or {b} ints, got {seed!r}") from None
            if len(seeds) != b:
                raise ParameterError(f"seed must be None, an int or {b} ints, got {len(seeds)}")
            seeds = [check_seed(s) for s in seeds]
        self._rngs = [seeding.np_random(s)[0] for s in seeds]

    # -- the VectorEnv API ----------------------------------------------------------------------
    def reset(self, *, seed=None, options: dict[str, Any] | None = None):
        self._seed_channels(seed)
        super().reset(seed=check_seed(seed) if isinstance(seed, (int, np.integer)) else None)
        every = np.arange(self.num_envs)
        self._core.reset(every, self._rngs)
        self._steps[:] = 0
        self._prev_done[:] = False
        self._needs_reset = False
        mask = np.ones(self.num_envs, bool)
        return self._core.observations(), _masked(self._core.infos(), mask)

    def step(self, actions):
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before step()")
        b, core = self.num_envs, self._core
        commands = core.task.check_action(actions, b)
        done = self._prev_done
        if done.any():  # next-step autoreset: these return their reset observation
            idx = np.flatnonzero(done)
            core.reset(idx, [self._rngs[k] for k in idx])
        active = ~done
        if active.any():
            r_dist, r_gas = core.step(commands, active)
        else:
            r_dist = r_gas = np.zeros(b)
        r_dist = np.where(active, r_dist, 0.0)
        r_gas = np.where(active, r_gas, 0.0)
        rewards = r_dist + r_gas
        self._steps = np.where(active, self._steps + 1, 0)
        terminated = np.zeros(b, dtype=bool)
        truncated = (active & (self._steps >= self.max_episode_steps)
                     if self.max_episode_steps is not None else np.zeros(b, dtype=bool))
        self._prev_done = terminated | truncated
        info = _masked(core.infos(), np.ones(b, bool))
        if active.any():  # (an environment that was reset has its reset info: no reward terms)
            for key, value in zip(REWARD_KEYS, (r_dist, r_gas)):
                info[key], info[f"_{key}"] = value, active.copy()
        return core.observations(), rewards, terminated, truncated, info

    # -- state (planning, MPC) ----------------------------------------------------------------
    def get_state(self) -> dict:
        """A snapshot of all B channels to restore with :meth:`set_state`, bit for bit: the
        simulation (:meth:`ReachCore.get_state`), each channel's random generator, the step
        counts and the pending autoresets. A plain dict (copyable, picklable)."""
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before get_state()")
        return {"env": type(self).__name__, "core": self._core.get_state(),
                "rngs": copy.deepcopy(self._rngs), "np_random": copy.deepcopy(self._np_random),
                "steps": self._steps.copy(), "prev_done": self._prev_done.copy()}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` of a vector env of the same task, size and grid."""
        if not isinstance(state, dict) or state.get("env") != type(self).__name__:
            raise ParameterError(f"state must come from {type(self).__name__}.get_state()")
        check_table("state", state, ("env", "core", "rngs", "np_random", "steps", "prev_done"))
        check_generator("state np_random", state["np_random"])
        rngs, b = state["rngs"], self.num_envs
        if not isinstance(rngs, list) or len(rngs) != b:
            raise ParameterError(f"state rngs must be a list of {b} numpy Generators, got {show(rngs)}")
        for k, rng in enumerate(rngs):
            check_generator(f"state rngs[{k}]", rng)
        steps = check_counts("state steps", state["steps"], self._steps.shape)
        done = state["prev_done"]
        if not (isinstance(done, np.ndarray) and done.dtype == bool and done.shape == (b,)):
            raise ParameterError(f"state prev_done must be a ({b},) bool array, got {show(done)}")
        self._core.set_state(state["core"])
        self._rngs = copy.deepcopy(rngs)
        self._np_random = copy.deepcopy(state["np_random"])
        self._steps = steps.astype(self._steps.dtype)
        self._prev_done = done.copy()
        self._needs_reset = False

    def __getstate__(self):
        """The constructor's arguments and, once reset, the simulation state (so a copy or a
        pickle continues where this one is; MuJoCo objects are rebuilt, not copied)."""
        out = {"args": (self.num_envs, self.max_episode_steps, self.render_mode, self.config)}
        if not self._needs_reset:
            out["simulation_state"] = self.get_state()
        return out

    def __setstate__(self, d):
        type(self).__init__(self, *d["args"])
        if d.get("simulation_state") is not None:
            self.set_state(d["simulation_state"])

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; make the vector "
                            "environment with render_mode='rgb_array' to get frames")
            return None
        return tuple(self._core.render(k) for k in range(self.num_envs))

    def close_extras(self, **kwargs) -> None:
        self._core.close()


class BendReachVectorEnv(PneuReachVectorEnv):
    """B :class:`~pneugym.envs.reach.BendReachEnv` in one batch (see :class:`PneuReachVectorEnv`)."""

    task_class = BendTask


class ValveReachVectorEnv(PneuReachVectorEnv):
    """B :class:`~pneugym.envs.reach.ValveReachEnv` in one batch (see :class:`PneuReachVectorEnv`)."""

    task_class = ValveTask
