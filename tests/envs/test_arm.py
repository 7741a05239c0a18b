"""PneuGym/ArmReach-v0 and the arm builder (pneugym.chain.arm)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pneugym.envs  # noqa: F401  (registers the ids)
from pneugym.chain.arm import ArmScene, arm_tip_poses
from pneugym.envs.arm import static_baseline_returns, static_inverse_actions
from pneugym.errors import ParameterError
from pneugym.mechanics import DEFAULT_COMPLIANCE_RAD_PER_PA, Mechanics

ARM = "PneuGym/ArmReach-v0"
C = DEFAULT_COMPLIANCE_RAD_PER_PA


def test_arm_pose_is_the_chain_of_segments_with_accumulated_headings():
    lengths = (0.1, 0.05)
    p = np.stack([np.linspace(1e4, 9e4, 4), np.full(4, 5e4)])
    scene = ArmScene(lengths, 4)
    scene.set_pose(p)
    x, y, h = arm_tip_poses(p[None], C, lengths)[0]
    np.testing.assert_allclose(scene.tip_pose(), (x, y, h), atol=1e-12)
    # by hand: the second segment starts at the first's tip with its tip heading
    x0, y0, h0 = Mechanics(4, 0.025).tip_pose(p[0])
    x1, y1, h1 = Mechanics(4, 0.0125).tip_pose(p[1])
    want = (x0 + np.cos(h0) * x1 - np.sin(h0) * y1, y0 + np.sin(h0) * x1 + np.cos(h0) * y1, h0 + h1)
    np.testing.assert_allclose((x, y, h), want, atol=1e-12)
    assert scene.link_points().shape == (9, 2)


def test_dynamic_arm_tracks_the_kinematic_pose():
    p = np.full((3, 10), 6e4)
    scene = ArmScene((0.1, 0.07, 0.05), 10, mode="dynamic")
    for _ in range(20):
        scene.follow(p, 0.05)
    want = arm_tip_poses(p[None], C, scene.segment_lengths_m)[0]
    np.testing.assert_allclose(scene.tip_pose()[:2], want[:2], atol=2e-3 * scene.length_m)


def test_checkers_pass(no_warnings):
    for settings in ({}, {"segment_lengths_m": (0.08, 0.04), "observation": "end"},
                     {"observation": "none", "fluid_model": "longwave"}):
        env = gym.make(ARM, **settings)
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped)
        env.close()
    assert [str(w.message) for w in no_warnings] == []


@pytest.mark.parametrize("observation,size", [("none", 8), ("end", 11), ("all", 38)])
def test_observation_layout(observation, size):
    env = gym.make(ARM, observation=observation).unwrapped
    env.reset(seed=3)
    for _ in range(10):
        obs, reward, _, _, info = env.step(np.array([0.8, 0.0, -0.5], np.float32))
    assert obs.shape == (size,) and env.observation_space.contains(obs)
    length = 0.22
    np.testing.assert_allclose(obs[:2], info["tip_m"] / length, rtol=1e-6)
    np.testing.assert_allclose(obs[3:5], info["target_m"] / length, rtol=1e-6)
    np.testing.assert_allclose(obs[5:8], [0.9, 0.5, 0.25], rtol=1e-6)
    if observation == "all":
        np.testing.assert_allclose(obs[8:], info["bladder_pressure_pa"].ravel() / 1e5, rtol=1e-5)
    if observation == "end":
        np.testing.assert_allclose(obs[8:], info["end_pressure_pa"] / 1e5, rtol=1e-5, atol=1e-7)
    # reward terms sum to the reward; the distance term is the distance
    assert reward == info["reward_distance"] + info["reward_gas"]
    assert info["reward_distance"] == pytest.approx(
        -np.hypot(*(info["tip_m"] - info["target_m"])) / length, rel=1e-12)
    assert info["reward_gas"] < 0.0
    # the slow base segment's far end lags the fast tip segment's
    p = info["bladder_pressure_pa"]
    assert p[0, -1] / p[0, 0] < p[2, -1] / p[2, 0]


def _rollout(env, seed, n=30):
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    out = [obs]
    rewards = []
    for _ in range(n):
        obs, r, *_ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        out.append(obs)
        rewards.append(r)
    return np.array(out), np.array(rewards)


def test_seeded_and_deterministic():
    a, b = gym.make(ARM), gym.make(ARM)
    oa, ra = _rollout(a, 7)
    ob, rb = _rollout(b, 7)
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ra, rb)
    oc, _ = _rollout(a, 8)
    assert not np.array_equal(oa[0, 3:5], oc[0, 3:5])  # another seed, another target


def test_vector_env_equals_single_envs():
    n, steps = 3, 130  # past the 120-step truncation: next-step autoreset included
    vec = gym.make_vec(ARM, num_envs=n, vectorization_mode="vector_entry_point")
    singles = [gym.make(ARM) for _ in range(n)]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    obs, _ = vec.reset(seed=10)
    single = [e.reset(seed=10 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.array(single))
    done = np.zeros(n, bool)
    truncations = 0
    for t in range(steps):
        obs, rew, term, trunc, _ = vec.step(actions[t])
        for i, e in enumerate(singles):
            if done[i]:
                o, _ = e.reset()
                r = 0.0
                tr = False
            else:
                o, r, _, tr, _ = e.step(actions[t, i])
            np.testing.assert_array_equal(obs[i], o)
            assert rew[i] == r and trunc[i] == tr
            done[i] = tr
        truncations += int(trunc.sum())
    assert truncations == n
    vec.close()


def test_static_inverse_reaches_every_target():
    env = gym.make(ARM, segment_lengths_m=(0.06, 0.04))
    for seed in range(3):
        _, info = env.reset(seed=seed)
        assert np.all((info["target_pressure_pa"] >= 1e4) & (info["target_pressure_pa"] <= 9e4))
        action = static_inverse_actions(info["target_pressure_pa"], 1e5)
        for _ in range(120):
            _, _, _, truncated, info = env.step(action)
        assert truncated
        assert info["distance"] < 0.01  # within 1 % of the arm's length after 6 s


def test_static_baseline_returns_are_reproducible():
    r = static_baseline_returns(range(2))
    np.testing.assert_array_equal(r, static_baseline_returns(range(2)))
    assert np.all((r < 0) & (r > -20))


def test_rgb_array_shows_pressure_colours_and_target():
    env = gym.make(ARM, render_mode="rgb_array", render_width=96, render_height=96)
    env.reset(seed=0)
    f0 = env.render()
    for _ in range(40):
        env.step(np.ones(3, np.float32))
    f1 = env.render()
    assert f0.shape == f1.shape == (96, 96, 3) and f0.dtype == np.uint8
    assert (np.all(f0 == (220, 30, 30), axis=-1)).any()  # the target ring
    yellow = lambda f: np.sum((f[..., 0] > 150) & (f[..., 1] > 150) & (f[..., 2] < 90))  # noqa: E731
    assert yellow(f1) > yellow(f0) + 20  # the links turned from purple to yellow
    env.close()


def test_dynamic_mode_and_state_round_trip():
    env = gym.make(ARM, mechanics="dynamic").unwrapped
    env.reset(seed=1)
    for _ in range(5):
        env.step(np.full(3, 0.5, np.float32))
    state = env.get_state()
    after = [env.step(np.full(3, -0.2, np.float32))[0] for _ in range(3)]
    env.set_state(state)
    again = [env.step(np.full(3, -0.2, np.float32))[0] for _ in range(3)]
    np.testing.assert_array_equal(after, again)


@pytest.mark.parametrize("settings,match", [
    ({"segment_lengths_m": (0.1,)}, "2 or 3"),
    ({"segment_lengths_m": (0.1, -0.05)}, r"segment_lengths_m\[1\]"),
    ({"segment_lengths_m": "long"}, "segment_lengths_m"),
    ({"actuation": "twin"}, "actuation"),
    ({"regulator_lag_s": 0.1}, "regulator_lag_s"),
    ({"nope": 1}, "unknown setting"),
])
def test_bad_settings_raise(settings, match):
    with pytest.raises(ParameterError, match=match):
        gym.make(ARM, **settings)


def test_bad_actions_raise():
    env = gym.make(ARM).unwrapped
    env.reset(seed=0)
    for action in (np.zeros(2), np.array([0.0, np.nan, 0.0]), "a"):
        with pytest.raises(ParameterError, match="action"):
            env.step(action)
