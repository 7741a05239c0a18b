"""Residual RL on ArmReach (``pneugym.control.residual.ResidualArm(env, s)``, or its alias
``gym.make(ARM, residual_scale=s)``): actions are per-segment residuals on the ``pid_ik``
controller the shipped residual agents were trained on (RESIDUAL_BASE_GAINS),
u_k = clip(u_pid,k + s a_k, low, 1) (pneugym.control.residual.ResidualBase)."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pneugym.envs  # noqa: F401  (registers the ids)
from pneugym.control.arm import ARM_IK_GAINS, RESIDUAL_BASE_GAINS, ArmPID, segment_actions
from pneugym.control.policies import make_policy
from pneugym.errors import ParameterError

ARM = "PneuGym/ArmReach-v0"


def _rollout(env, policy, seed, steps=120):
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(seed)
    rewards, observations = [], [obs]
    for _ in range(steps):
        obs, reward, _, _, info = env.step(policy(obs, info))
        rewards.append(reward)
        observations.append(obs)
    return np.array(rewards), np.array(observations)


@pytest.mark.parametrize("actuation", ["single", "antagonistic"])
def test_zero_residual_is_the_pid_ik_baseline_bit_for_bit(actuation):
    """a = 0 reproduces the residual base's pid_ik trajectory exactly (same rewards, same obs)."""
    base = gym.make(ARM, actuation=actuation)
    residual = gym.make(ARM, actuation=actuation, residual_scale=0.5)
    zero = np.zeros(residual.action_space.shape, np.float32)
    for seed in (0, 7):
        r1, o1 = _rollout(base, ArmPID(base, RESIDUAL_BASE_GAINS, inverse="ik"), seed, 60)
        r2, o2 = _rollout(residual, lambda obs, info: zero, seed, 60)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(o1, o2)


def test_re_tuning_pid_ik_leaves_the_residual_base_where_the_agents_were_trained():
    """``--policy pid_ik`` has the protocol's gains; the residual base keeps the grid's (6, 0,
    0), the controller the shipped residual agents learned a correction to."""
    assert RESIDUAL_BASE_GAINS == (6.0, 0.0, 0.0)
    arm = gym.make(ARM)
    assert (make_policy("pid_ik", arm).kp, make_policy("pid_ik", arm).ki) == ARM_IK_GAINS[:2]


def test_the_action_is_one_residual_per_segment_added_to_the_pid_command():
    """Step 1's regulator commands are clip(u_pid + s a) p_max (a pair: the net command on
    side a if positive, else on side b), with u_pid the pid_ik command from the reset."""
    s = 0.5
    for actuation, low in (("single", 0.0), ("antagonistic", -1.0)):
        env = gym.make(ARM, actuation=actuation, residual_scale=s)
        core = env.unwrapped._core
        assert env.action_space.shape == (3,)
        _, info = env.reset(seed=3)
        pid = ArmPID(core, RESIDUAL_BASE_GAINS, inverse="ik")
        u_pid = pid.command(info)
        a = np.array([1.0, -0.6, 0.2], np.float32)
        _, _, _, _, info = env.step(a)
        want = (segment_actions(np.clip(u_pid + s * a, low, 1.0), core.sides).astype(float) + 1) / 2
        np.testing.assert_allclose(info["inlet_pressure_pa"], want * core.config.p_max_pa, rtol=1e-12)


def test_vector_env_equals_single_envs_and_pickles_its_mode():
    """The batched vector env gives each arm the single env's trajectory; a pickle keeps
    residual_scale and the controllers' memory (it continues bit for bit)."""
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (40, 2, 3)).astype(np.float32)
    venv = gym.make_vec(ARM, num_envs=2, vectorization_mode="vector_entry_point", residual_scale=0.5)
    venv.reset(seed=10)
    rewards = []
    for t in range(20):
        rewards.append(venv.step(actions[t])[1])
    copy = pickle.loads(pickle.dumps(venv.unwrapped))
    assert copy.single_action_space.shape == (3,)
    for t in range(20, 40):
        r = venv.step(actions[t])[1]
        np.testing.assert_array_equal(copy.step(actions[t])[1], r)
        rewards.append(r)
    rewards = np.array(rewards)
    for k in range(2):
        env = gym.make(ARM, residual_scale=0.5)
        env.reset(seed=10 + k)
        single = [env.step(actions[t, k])[1] for t in range(40)]
        np.testing.assert_allclose(single, rewards[:, k], rtol=1e-12, atol=1e-15)


def test_both_env_checkers_pass():
    check_env(gym.make(ARM, residual_scale=1.0).unwrapped, skip_render_check=True)
    sb3_check_env(gym.make(ARM, residual_scale=1.0).unwrapped)


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5, float("nan"), "half", True])
def test_bad_residual_scale_names_the_parameter_and_range(bad):
    with pytest.raises(ParameterError, match=r"residual_scale must be None or a number in \(0, 1\]"):
        gym.make(ARM, residual_scale=bad)


@pytest.mark.parametrize("name", ["pid", "pid_ik", "static", "mpc"])
def test_baselines_refuse_an_env_of_residual_actions(name):
    """A baseline's pressure actions would be read as residuals: refused, with the reason."""
    env = gym.make(ARM, residual_scale=0.5)
    with pytest.raises(ParameterError, match="residual_scale"):
        make_policy(name, env)


def test_the_wrapper_is_what_residual_scale_builds_and_the_env_takes_no_residual_scale():
    from pneugym.control.residual import ResidualArm
    from pneugym.envs.arm import ArmReachEnv

    wrapped, alias = ResidualArm(gym.make(ARM), 0.5), gym.make(ARM, residual_scale=0.5)
    assert wrapped.action_space == alias.action_space == gym.spaces.Box(-1, 1, (3,), np.float32)
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1, 1, (15, 3)).astype(np.float32)
    r1, o1 = _rollout(wrapped, lambda obs, info, it=iter(actions): next(it), 4, 15)
    r2, o2 = _rollout(alias, lambda obs, info, it=iter(actions): next(it), 4, 15)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(o1, o2)
    with pytest.raises(ParameterError, match="already residuals"):
        ResidualArm(wrapped, 0.5)
    with pytest.raises(ParameterError, match="residual_scale is the residual wrapper's"):
        ArmReachEnv(residual_scale=0.5)
