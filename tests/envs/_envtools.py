"""Helpers of the environment tests (imported by the test modules)."""

import numpy as np

import pneugym.envs  # noqa: F401  (registers the ids)

BEND = "PneuGym/BendReach-v0"
VALVE = "PneuGym/ValveReach-v0"
IDS = (BEND, VALVE)
SMALL_FRAMES = {"render_width": 96, "render_height": 64}


def sample_actions(env_id, n, seed=0, batch=None):
    """n reproducible actions (or n batches of ``batch``) for an id."""
    rng = np.random.default_rng(seed)
    shape = (n,) if batch is None else (n, batch)
    if env_id == BEND:
        return rng.uniform(-1.0, 1.0, shape + (1,)).astype(np.float32)
    return rng.integers(0, 3, shape)


def rollout(env, actions, seed):
    """(observations, rewards, infos) of reset(seed) followed by ``actions``."""
    obs, info = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], [info]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
    return np.array(observations), np.array(rewards), infos
