"""The control engineer's baselines (pneugym.control): PID + feed-forward and MPC."""

import gymnasium as gym
import numpy as np
import pytest

import pneugym.envs  # noqa: F401
from pneugym.control import MPC, PIDFeedForward
from pneugym.control.policies import make_policy
from pneugym.errors import ParameterError

TRACK = "PneuGym/Track-v0"


def _episode(env, policy, seed, steps=None):
    obs, info = env.reset(seed=seed)
    policy.reset(seed)
    total, n = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        total += reward
        n += 1
        if terminated or truncated or n == steps:
            return total


def test_mpc_planning_does_not_disturb_the_controlled_env():
    env = gym.make(TRACK)
    twin = gym.make(TRACK)
    mpc = MPC(env, horizon=4, hold=2, grid=3)
    obs, info = env.reset(seed=1)
    twin.reset(seed=1)
    for _ in range(6):
        before = env.unwrapped.get_state()
        action = mpc(obs, info)
        after = env.unwrapped.get_state()
        np.testing.assert_array_equal(before["core"]["obs"], after["core"]["obs"])
        assert before["core"]["physics"]["stepper"].t == after["core"]["physics"]["stepper"].t
        obs, reward, _, _, info = env.step(action)
        obs2, reward2, *_ = twin.step(action)  # the same actions on an env MPC never saw
        np.testing.assert_array_equal(obs, obs2)
        assert reward == reward2
    assert len(mpc.step_ms) == 6 and all(ms > 0 for ms in mpc.step_ms)
    env.close()
    twin.close()


def test_mpc_and_pid_beat_the_static_inverse_on_track():
    env = gym.make(TRACK)
    static, pid, mpc = make_policy("static", env), make_policy("pid", env), make_policy("mpc", env)
    assert isinstance(pid, PIDFeedForward) and isinstance(mpc, MPC)
    for seed in (100, 101):
        r_static = _episode(env, static, seed, 60)
        assert _episode(env, pid, seed, 60) > r_static
        assert _episode(env, mpc, seed, 60) > r_static
    env.close()


def test_bad_arguments_name_the_parameter():
    env = gym.make(TRACK)
    with pytest.raises(ParameterError, match="lead"):
        PIDFeedForward(env, (1.0, 0.0, 0.0, 2.0))
    with pytest.raises(ParameterError, match="kp"):
        PIDFeedForward(env, (-1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="hold"):
        MPC(env, horizon=3, hold=4)
    with pytest.raises(ParameterError, match="tail"):
        MPC(env, tail="lqr")
    with pytest.raises(ParameterError, match="bangbang"):
        make_policy("bangbang", env)
    with pytest.raises(ParameterError, match="regulator"):
        MPC(gym.make("PneuGym/ValveReach-v0"))
    env.close()


def test_pid_feedforward_holds_a_fixed_target_on_bendreach():
    env = gym.make("PneuGym/BendReach-v0")
    policy = PIDFeedForward(env)
    obs, info = env.reset(seed=3)
    for _ in range(120):
        obs, _, _, _, info = env.step(policy(obs, info))
    assert info["distance"] < 0.02
    env.close()
