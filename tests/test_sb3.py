"""pneugym.sb3: the SB3 VecEnv adapter, the algorithm table and the JSON normalisation file."""

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

import pneugym.envs  # noqa: F401
from pneugym.errors import ParameterError

sb3 = pytest.importorskip("pneugym.sb3")

BEND, VALVE = "PneuGym/BendReach-v0", "PneuGym/ValveReach-v0"
FAST = {"fluid_model": "longwave"}


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def test_importing_pneugym_and_its_envs_does_not_load_stable_baselines3():
    code = ("import sys, pneugym, pneugym.envs, pneugym.control.policies, pneugym.cli; "
            "print(sorted(m for m in ('stable_baselines3', 'torch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("env_id", [BEND, VALVE])
def test_each_channel_of_the_adapter_follows_the_single_env_with_the_same_seed(env_id):
    """Contract: channel i seeded s + i steps exactly as gym.make(...) reset with s + i, the
    episode-ending step returns the next episode's reset observation (SB3's same-step
    autoreset) with the last one in terminal_observation, and the unseeded second episode
    continues each channel's generator as the single env's reset() does."""
    n, steps, seed = 2, 4, 7
    venv = sb3.make_sb3_vec_env(env_id, n, seed=seed, max_episode_steps=steps, **FAST)
    venv.action_space.seed(0)
    actions = [np.stack([venv.action_space.sample() for _ in range(n)]) for _ in range(2 * steps)]
    vec_obs = [venv.reset()]
    vec_steps = [venv.step(a) for a in actions]
    venv.close()
    for i in range(n):
        env = gym.make(env_id, max_episode_steps=steps, **FAST)
        obs, _ = env.reset(seed=seed + i)
        np.testing.assert_array_equal(vec_obs[0][i], obs)
        for k, action in enumerate(actions):
            obs, reward, terminated, truncated, _ = env.step(action[i])
            v_obs, v_rew, v_done, v_info = vec_steps[k]
            assert v_rew[i] == pytest.approx(reward, rel=1e-6) and v_done[i] == (terminated or truncated)
            if truncated:
                np.testing.assert_array_equal(v_info[i]["terminal_observation"], obs)
                assert v_info[i]["TimeLimit.truncated"] is True
                obs, _ = env.reset()
            np.testing.assert_array_equal(v_obs[i], obs)
        env.close()


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_ppo_and_sac_learn_through_vecmonitor_and_vecnormalize(algo, tmp_path):
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = VecNormalize(VecMonitor(sb3.make_sb3_vec_env(BEND, 4, seed=0, max_episode_steps=16, **FAST)))
    cls = sb3.check_algorithm(algo, venv.action_space)
    kwargs = ({"n_steps": 32, "batch_size": 64, "n_epochs": 2} if algo == "ppo"
              else {"learning_starts": 64, "batch_size": 32, "buffer_size": 1000})
    model = cls("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs={"net_arch": [8, 8]}, **kwargs)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(256)
    assert model.num_timesteps >= 256
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    assert len(model.ep_info_buffer) >= 4  # VecMonitor saw whole 16-step episodes
    assert venv.obs_rms.count > 256  # VecNormalize updated its statistics
    venv.training = False
    returns, lengths = evaluate_policy(model, venv, n_eval_episodes=4, return_episode_rewards=True)
    assert lengths == [16] * 4 and np.all(np.isfinite(returns)) and np.all(np.array(returns) < 0)
    path = sb3.save_normalization(venv, tmp_path / "m.vecnormalize.json")
    stats = sb3.read_normalization(path)
    obs = venv.get_original_obs()
    np.testing.assert_allclose(stats.normalize_obs(obs), venv.normalize_obs(obs), rtol=1e-6)
    venv.close()


def test_the_algorithm_table_matches_each_action_space():
    box, discrete = spaces.Box(-1, 1, (1,), np.float32), spaces.Discrete(3)
    fits = {name: [type(s).__name__ for s in (box, discrete) if isinstance(s, f)]
            for name, (_, f) in sb3.ALGORITHMS.items()}
    assert fits == {"ppo": ["Box", "Discrete"], "a2c": ["Box", "Discrete"], "sac": ["Box"],
                    "td3": ["Box"], "ddpg": ["Box"], "dqn": ["Discrete"]}
    with pytest.raises(ParameterError, match=r"algo=dqn needs a Discrete .*fitting: ppo, a2c, sac, td3, ddpg"):
        sb3.check_algorithm("dqn", box)
    with pytest.raises(ParameterError, match=r"algo=sac needs a Box"):
        sb3.check_algorithm("sac", discrete)
    with pytest.raises(ParameterError, match=r"algo must be one of ppo, a2c, sac, td3, ddpg, dqn"):
        sb3.check_algorithm("trpo")


def _stats_file(tmp_path, **changes):
    raw = {"format": sb3.NORMALIZATION_FORMAT, "obs_rms": {"mean": [0.0, 1.0], "var": [1.0, 4.0], "count": 10.0},
           "ret_rms": {"mean": 0.0, "var": 1.0, "count": 10.0}, "norm_obs": True, "norm_reward": False,
           "clip_obs": 5.0, "clip_reward": 10.0, "gamma": 0.99, "epsilon": 1e-8}
    raw.update(changes)
    path = tmp_path / "m.vecnormalize.json"
    path.write_text(json.dumps(raw))
    return path


def test_normalization_statistics_read_back_and_normalize_as_vecnormalize(tmp_path):
    stats = sb3.read_normalization(_stats_file(tmp_path))
    np.testing.assert_allclose(stats.normalize_obs([1.0, 100.0]), [1.0, 5.0], rtol=1e-6)  # (x-m)/sd, clipped


@pytest.mark.parametrize("changes, match", [
    ({"format": "pickle"}, "format"),
    ({"obs_rms": {"mean": [0.0, float("nan")], "var": [1.0, 1.0], "count": 1.0}}, "finite"),
    ({"obs_rms": {"mean": [0.0, 0.0], "var": [1.0, -1.0], "count": 1.0}}, "var >= 0"),
    ({"obs_rms": {"mean": [0.0], "var": [1.0, 1.0], "count": 1.0}}, "equal-length"),
    ({"obs_rms": {"mean": [0.0], "var": [1.0], "count": 0.0}}, "count must be finite and > 0"),
    ({"clip_obs": -1.0}, "clip_obs must be a finite number > 0"),
    ({"norm_obs": "yes"}, "norm_obs must be true or false"),
    ({"extra": 1}, "keys must be"),
])
def test_bad_normalization_statistics_are_refused_naming_the_field(tmp_path, changes, match):
    with pytest.raises(ParameterError, match=match):
        sb3.read_normalization(_stats_file(tmp_path, **changes))


def test_make_sb3_vec_env_refuses_a_foreign_env_id():
    with pytest.raises(ParameterError, match="env_id must be one of PneuGym/BendReach-v0"):
        sb3.make_sb3_vec_env("CartPole-v1", 2)


def test_a_trusted_pickle_converts_to_the_same_statistics(tmp_path):
    """convert_trusted_pickle (for a .pkl the user made) keeps mean, var, count and settings."""
    import pickle

    from stable_baselines3.common.vec_env import VecNormalize

    vec = VecNormalize(sb3.make_sb3_vec_env(BEND, 2, seed=0, max_episode_steps=4, **FAST), clip_obs=7.0)
    vec.reset()
    for _ in range(3):
        vec.step(np.zeros((2, 1), np.float32))
    pkl = tmp_path / "m.vecnormalize.pkl"
    pkl.write_bytes(pickle.dumps(vec))  # VecNormalize pickles without its venv
    stats = sb3.read_normalization(sb3.convert_trusted_pickle(pkl))
    np.testing.assert_array_equal(stats.obs_rms.mean, vec.obs_rms.mean)
    np.testing.assert_array_equal(stats.obs_rms.var, vec.obs_rms.var)
    assert (stats.obs_rms.count, stats.clip_obs) == (vec.obs_rms.count, 7.0)
    vec.close()
