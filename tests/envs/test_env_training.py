"""Short stable-baselines3 runs: PPO trains on both tasks without error."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from _envtools import BEND, VALVE


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def _ppo(env, seed=0):
    from stable_baselines3 import PPO

    return PPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=2, seed=seed,
               device="cpu", policy_kwargs={"net_arch": [32, 32]})


def test_ppo_trains_on_bend_reach():
    env = gym.make(BEND, fluid_model="longwave")
    model = _ppo(env).learn(total_timesteps=2048)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.shape == action.shape and np.isfinite(action).all()
    env.close()


def test_ppo_trains_on_valve_reach():
    env = gym.make(VALVE, fluid_model="longwave", observation="end")
    model = _ppo(env).learn(total_timesteps=1024)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))
    env.close()


@pytest.mark.slow
def test_training_twice_with_one_seed_gives_the_same_policy():
    params = []
    for _ in range(2):
        env = gym.make(BEND, fluid_model="longwave")
        model = _ppo(env, seed=3).learn(total_timesteps=1024)
        params.append(torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach())
        env.close()
    assert torch.equal(params[0], params[1])
