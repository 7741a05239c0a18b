"""Gymnasium's and stable-baselines3's environment checkers pass without a single warning."""

import gymnasium as gym
import pytest
from _envtools import BEND, VALVE
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

CONFIGS = [
    (BEND, {}),
    (VALVE, {}),
    (BEND, {"fluid_model": "longwave", "observation": "none"}),
    (VALVE, {"fluid_model": "longwave", "observation": "end"}),
    (BEND, {"mechanics": "dynamic", "observation": "end"}),
    (VALVE, {"mechanics": "dynamic", "observation": "none"}),
    (BEND, {"regulator_lag_s": 0.1, "observation": "all"}),
    (VALVE, {"randomize_pi_e": (0.5, 2.0), "randomize_pi_p": (0.8, 1.25),
             "randomize_viscosity": (0.5, 2.0), "randomize_compliance": (0.8, 1.25)}),
]


@pytest.mark.parametrize("env_id,settings", CONFIGS)
def test_checkers_pass_with_no_warnings(env_id, settings, no_warnings):
    env = gym.make(env_id, **settings)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in no_warnings] == []


def test_observations_stay_in_the_space_over_an_episode():
    for env_id in (BEND, VALVE):
        env = gym.make(env_id)
        env.action_space.seed(0)
        obs, _ = env.reset(seed=0)
        for _ in range(120):
            assert env.observation_space.contains(obs)
            obs, *_rest, truncated, _info = env.step(env.action_space.sample())
        assert truncated
        env.close()


def test_made_env_with_passive_checker_warns_nothing(no_warnings):
    for env_id in (BEND, VALVE):
        env = gym.make(env_id)
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env.close()
    assert [str(w.message) for w in no_warnings] == []


@pytest.mark.parametrize("observation,size", [("none", 6), ("end", 7), ("all", 16)])
def test_observation_layout_matches_the_manual(observation, size):
    import numpy as np

    env = gym.make(BEND, observation=observation).unwrapped
    env.reset(seed=1)
    for _ in range(20):
        obs, _, _, _, info = env.step(np.array([0.5], np.float32))
    length, p_max = env.config.length_m, env.config.p_max_pa
    assert obs.shape == (size,)
    expected = [*(info["tip_m"] / length), info["tip_heading_rad"], *(info["target_m"] / length),
                info["inlet_pressure_pa"] / p_max]
    if observation == "end":
        expected.append(info["end_pressure_pa"] / p_max)
    elif observation == "all":
        expected.extend(info["bladder_pressure_pa"] / p_max)
    np.testing.assert_allclose(obs, np.array(expected, np.float32), rtol=1e-6)
    assert info["inlet_pressure_pa"] == pytest.approx(0.75 * p_max)  # (a + 1) / 2 * p_max


IDS = ["PneuGym/BendReach-v0", "PneuGym/ValveReach-v0", "PneuGym/Track-v0", "PneuGym/ArmReach-v0",
       "PneuGym/BendReachUncertain-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_info_says_is_success_within_the_success_band_single_and_vector(env_id):
    """SB3's success rate reads info["is_success"]: the tip within SUCCESS_DISTANCE of the
    target (in actuator lengths), the same in the single and the vector env."""
    import numpy as np

    from pneugym.envs.tasks import SUCCESS_DISTANCE

    env = gym.make(env_id)
    _, info = env.reset(seed=3)
    assert info["is_success"] is (info["distance"] < SUCCESS_DISTANCE)
    for _ in range(3):
        _, _, _, _, info = env.step(env.action_space.sample())
        assert isinstance(info["is_success"], bool)
        assert info["is_success"] == (info["distance"] < SUCCESS_DISTANCE)
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    _, infos = vec.reset(seed=3)
    assert infos["is_success"].dtype == bool and infos["_is_success"].all()
    np.testing.assert_array_equal(infos["is_success"], infos["distance"] < SUCCESS_DISTANCE)
    vec.close()
    env.close()


def test_unwrapped_model_and_data_are_the_mujoco_scene():
    """As in Gymnasium's MuJoCo envs: env.unwrapped.model / .data, posed by Eq. 19 in
    kinematic mode, the simulated chain in dynamic mode."""
    import mujoco

    for mechanics in ("kinematic", "dynamic"):
        env = gym.make(BEND, mechanics=mechanics)
        env.reset(seed=0)
        env.step(env.action_space.high)
        model, data = env.unwrapped.model, env.unwrapped.data
        assert isinstance(model, mujoco.MjModel) and isinstance(data, mujoco.MjData)
        assert model.body("link0") is not None and data.site("tip").xpos.shape == (3,)
        env.close()
