"""An SB3 ``VecEnv`` over a pneugym vector environment (one batched fluid solve per step).

The pneugym vector envs follow Gymnasium's next-step autoreset; SB3 expects same-step
autoreset (the step that ends an episode returns the *reset* observation and puts the final
one in ``info["terminal_observation"]``). The reach tasks never terminate and every channel
is truncated after the same number of steps, so all channels end together and the adapter
simply calls ``reset()`` (seed=None: each channel's generator continues) on that step. A
partial end (only possible with a custom setup) resets just those channels of the core.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

import pneugym.envs  # noqa: F401  (registers the ids)


def make_pneu_vec(env_id: str, num_envs: int, env_kwargs: dict | None = None,
                  max_episode_steps: int | None = None):
    kwargs = dict(env_kwargs or {})
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = max_episode_steps
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)


class PneuSB3VecEnv(VecEnv):
    def __init__(self, venv, seed: int | None = None):
        self.venv = venv
        self.inner = venv.unwrapped
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._first_seed = seed
        self._actions = None
        self.render_mode = None

    def reset(self):
        seed, self._first_seed = self._first_seed, None
        obs, _ = self.venv.reset(seed=seed)
        return obs

    def step_async(self, actions):
        a = np.asarray(actions)
        if isinstance(self.action_space, gym.spaces.Box):
            a = a.reshape(self.num_envs, -1)
        else:
            a = a.reshape(self.num_envs).astype(np.int64)
        self._actions = a

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos = [{} for _ in range(self.num_envs)]
        for k in ("distance", "reward_distance", "reward_gas"):
            if k in info:
                for i in range(self.num_envs):
                    infos[i][k] = float(info[k][i])
        if dones.any():
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            if dones.all():
                obs, _ = self.venv.reset()
            else:  # pragma: no cover - the reach tasks end all channels together
                idx = np.flatnonzero(dones)
                inner = self.inner
                inner.core.reset(idx, [inner._rngs[k] for k in idx])
                inner._steps[idx] = 0
                inner._prev_done[idx] = False
                obs = obs.copy()
                obs[idx] = inner.core.observations()[idx]
        return obs, rewards.astype(np.float32), dones, infos

    def close(self):
        self.venv.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.inner, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.inner, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self.inner, method_name)(*method_args, **method_kwargs)
                for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]

    def seed(self, seed=None):
        self._first_seed = seed
        return [seed]
