"""PneuGym/Track-v0: checkers, determinism, vector = single, frames, rewards, targets."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import FrameStackObservation
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pneugym.envs  # noqa: F401
from pneugym.envs.track import POSITION_SIZE, PREVIEW_S, TrackEnv
from pneugym.errors import ParameterError

TRACK = "PneuGym/Track-v0"


def _actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 1)).astype(np.float32)


@pytest.mark.parametrize("settings", [{}, {"observation": "tip"}, {"observation": "supply", "frame_stack": 3},
                                      {"observation": "end", "randomize_pi_e": (0.5, 2.0),
                                       "randomize_viscosity": (0.5, 2.0)}])
def test_checkers_pass_with_no_warnings(settings, no_warnings):
    env = gym.make(TRACK, **settings)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in no_warnings] == []


def test_registration_and_episode_length():
    env = gym.make(TRACK)
    assert env.spec.max_episode_steps == 160
    env.reset(seed=0)
    for i in range(160):
        *_, truncated, _ = env.step(env.action_space.sample())
        assert truncated == (i == 159)
    env.close()


def test_same_seed_gives_the_same_episode_and_another_seed_does_not():
    runs = []
    for seed in (3, 3, 4):
        env = gym.make(TRACK)
        obs, info = env.reset(seed=seed)
        trace = [obs]
        for a in _actions(40):
            obs, reward, *_ = env.step(a)
            trace.append(np.append(obs, reward))
        runs.append(np.concatenate(trace))
        env.close()
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0], runs[2])


@pytest.mark.parametrize("settings", [{}, {"observation": "supply", "frame_stack": 2}])
def test_vector_env_equals_single_envs_including_autoreset(settings):
    b, steps = 3, 30
    vec = gym.make_vec(TRACK, num_envs=b, vectorization_mode="vector_entry_point",
                       max_episode_steps=12, **settings)
    acts = np.random.default_rng(1).uniform(-1, 1, (steps, b, 1)).astype(np.float32)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(TRACK, max_episode_steps=12, **settings)
                                     for _ in range(b)])
    o1, _ = vec.reset(seed=10)
    o2, _ = sync.reset(seed=10)
    np.testing.assert_array_equal(o1, o2)
    for a in acts:
        o1, r1, _, t1, i1 = vec.step(a)
        o2, r2, _, t2, _ = sync.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(t1, t2)
        if "reward_terms" in i1:
            np.testing.assert_array_equal(i1["reward_terms"]["reward_distance"]
                                          + i1["reward_terms"]["reward_gas"], r1)
    vec.close()
    sync.close()


def test_reward_terms_sum_to_the_reward():
    env = gym.make(TRACK)
    env.reset(seed=2)
    for a in _actions(30, 2):
        _, reward, _, _, info = env.step(a)
        terms = info["reward_terms"]
        assert set(terms) == {"reward_distance", "reward_gas"}
        assert terms["reward_distance"] + terms["reward_gas"] == reward
        assert terms["reward_distance"] == pytest.approx(-info["distance"])
    env.close()


def test_target_moves_inside_the_reachable_set_and_the_preview_is_its_future():
    env = gym.make(TRACK, randomize_compliance=(0.5, 2.0)).unwrapped
    lo, hi = env.config.target_pressure_range
    obs, info = env.reset(seed=5)
    mech, p_max = env.core.mechs[0], env.config.p_max_pa
    targets, previews = [], []
    for k in range(60):
        u = info["target_pressure_pa"] / p_max
        assert lo <= u <= hi
        assert u == pytest.approx(env.task.target_fraction(0, info["time_s"]), abs=1e-12)
        x, y, _ = mech.steady_tip(info["target_pressure_pa"])
        np.testing.assert_allclose(info["target_m"], (x, y), atol=1e-12)
        # the gas of the target's uniform state: the cubic is exact for the thin-shell wall
        assert info["target_gas_mass_pa_m3"] == pytest.approx(
            env.core.physics.uniform_mass(0, info["target_pressure_pa"]), rel=1e-10)
        targets.append(obs[3:5].copy())
        previews.append(obs[5:13].reshape(-1, 2).copy())
        obs, _, _, _, info = env.step(np.zeros(1, np.float32))
    moved = np.ptp(np.array(targets), axis=0)
    assert moved.max() > 0.01  # it moves
    ahead = round(PREVIEW_S[0] / env.config.control_period_s)
    for k in range(40):  # the 0.25 s preview is the target 5 steps later
        np.testing.assert_allclose(previews[k][0], targets[k + ahead], atol=1e-6)
    env.close()


def test_observation_sets_and_frame_stack_layout():
    sizes = {"all": POSITION_SIZE + 11, "end": POSITION_SIZE + 2, "none": POSITION_SIZE + 1,
             "supply": POSITION_SIZE + 2, "tip": POSITION_SIZE}
    for name, size in sizes.items():
        env = gym.make(TRACK, observation=name, frame_stack=3)
        assert env.observation_space.shape == (3 * size,)
        obs, _ = env.reset(seed=0)
        frames = obs.reshape(3, size)
        assert (frames == frames[0]).all()  # after reset: three copies
        history = [frames[0]] * 3
        for a in _actions(4):
            obs, *_ = env.step(a)
            history.append(obs.reshape(3, size)[-1])
            np.testing.assert_array_equal(obs.reshape(3, size), np.array(history[-3:]))
        env.close()
    env = gym.make(TRACK, observation="supply").unwrapped
    env.reset(seed=0)
    obs, *_, info = env.step(np.ones(1, np.float32))
    full = env.core.mass_full[0] - env.core.mass_rest[0]
    assert obs[-2] == pytest.approx(1.0)  # supply pressure = p_max
    assert obs[-1] == pytest.approx((info["gas_mass_pa_m3"] - env.core.mass_rest[0]) / full / 0.05,
                                    rel=1e-5)


def test_gymnasium_frame_stack_wrapper_works_too():
    env = FrameStackObservation(gym.make(TRACK), 4)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, TrackEnv().observation_space.shape[0])
    obs, *_ = env.step(np.zeros(1, np.float32))
    assert env.observation_space.contains(obs)
    env.close()


def test_bad_settings_name_the_parameter():
    with pytest.raises(ParameterError, match="frame_stack"):
        gym.make(TRACK, frame_stack=0)
    with pytest.raises(ParameterError, match="target_period_range_s"):
        gym.make(TRACK, target_period_range_s=(3.0, 0.5))
    with pytest.raises(ParameterError, match="frame_stack"):
        gym.make("PneuGym/BendReach-v0", frame_stack=65)
    with pytest.raises(ParameterError, match="observation"):
        gym.make("PneuGym/BendReach-v0", observation="tips")


def test_state_round_trip_is_bit_exact():
    env = gym.make(TRACK, frame_stack=2).unwrapped
    env.reset(seed=8)
    for a in _actions(5):
        env.step(a)
    state = env.get_state()
    after = [env.step(a)[:2] for a in _actions(10, 3)]
    env.set_state(state)
    again = [env.step(a)[:2] for a in _actions(10, 3)]
    for (o1, r1), (o2, r2) in zip(after, again):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def test_rgb_array_frame_shows_pressure_colours():
    env = gym.make(TRACK, render_mode="rgb_array", render_width=96, render_height=64)
    env.reset(seed=0)
    first = env.render()
    for _ in range(20):
        env.step(np.ones(1, np.float32))
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert not np.array_equal(frame, first)  # links coloured by pressure, the tip moved
    env.close()
