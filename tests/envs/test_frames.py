"""Observation options of BendReach and ValveReach: "tip" and "supply" sets, frame stacks,
and the uncertain-compliance variant PneuGym/BendReachUncertain-v0."""

import math

import gymnasium as gym
import numpy as np
import pytest
from _envtools import BEND, IDS, VALVE, sample_actions
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from pneugym.control.pid import PIDFeedForward
from pneugym.control.policies import make_policy

UNCERTAIN = "PneuGym/BendReachUncertain-v0"


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("settings", [{"observation": "tip"}, {"observation": "supply", "frame_stack": 3},
                                      {"observation": "all", "frame_stack": 2}])
def test_checkers_pass_with_the_new_observations(env_id, settings, no_warnings):
    env = gym.make(env_id, **settings)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in no_warnings] == []


@pytest.mark.parametrize("env_id", IDS)
def test_frames_are_the_post_step_frame_cut_or_extended_and_stacked_oldest_first(env_id):
    """"tip" = tip + target (entries 0..4 of the "none" frame); "supply" = the "none" frame
    + the inlet flow of the last period in actuator fills per second; a stack of k holds
    the last k frames, all k equal after a reset."""
    plain = gym.make(env_id, observation="none").unwrapped
    tip = gym.make(env_id, observation="tip", frame_stack=3).unwrapped
    supply = gym.make(env_id, observation="supply").unwrapped
    o_plain, _ = plain.reset(seed=2)
    o_tip, _ = tip.reset(seed=2)
    o_sup, _ = supply.reset(seed=2)
    np.testing.assert_array_equal(o_tip.reshape(3, 5), np.tile(o_plain[:5], (3, 1)))
    history = [o_plain[:5]] * 3
    full = supply.core.mass_full[0] - supply.core.mass_rest[0]
    gas = supply.core.mass_rest[0]
    for a in sample_actions(env_id, 6, seed=1):
        o_plain, *_ = plain.step(a)
        o_tip, *_ = tip.step(a)
        o_sup, _, _, _, info = supply.step(a)
        history.append(o_plain[:5])
        np.testing.assert_array_equal(o_tip.reshape(3, 5), np.array(history[-3:]))
        np.testing.assert_array_equal(o_sup[:6], o_plain)
        # the flow entry: the gas that entered in the period / one fill / the period
        assert o_sup[6] == pytest.approx((info["gas_mass_pa_m3"] - gas) / full / 0.05, rel=1e-5, abs=1e-6)
        gas = info["gas_mass_pa_m3"]
    for e in (plain, tip, supply):
        e.close()


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_equals_single_envs_with_frames(env_id):
    b, steps, settings = 3, 25, {"observation": "supply", "frame_stack": 4}
    vec = gym.make_vec(env_id, num_envs=b, vectorization_mode="vector_entry_point",
                       max_episode_steps=10, **settings)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(env_id, max_episode_steps=10, **settings)
                                     for _ in range(b)])
    o1, _ = vec.reset(seed=4)
    o2, _ = sync.reset(seed=4)
    np.testing.assert_array_equal(o1, o2)
    for a in sample_actions(env_id, steps, seed=2, batch=b):
        o1, r1, *_ = vec.step(a)
        o2, r2, *_ = sync.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
    vec.close()
    sync.close()


def test_state_round_trip_keeps_the_stack():
    env = gym.make(VALVE, observation="tip", frame_stack=4).unwrapped
    env.reset(seed=1)
    for a in sample_actions(VALVE, 4):
        env.step(a)
    state = env.get_state()
    after = [env.step(a)[0] for a in sample_actions(VALVE, 6, seed=5)]
    env.set_state(state)
    again = [env.step(a)[0] for a in sample_actions(VALVE, 6, seed=5)]
    np.testing.assert_array_equal(np.array(after), np.array(again))


def test_the_uncertain_variant_is_registered_with_its_settings():
    env = gym.make(UNCERTAIN)
    cfg = env.unwrapped.config
    assert (cfg.randomize_compliance, cfg.observation, cfg.frame_stack) == ((0.5, 2.0), "supply", 8)
    assert env.observation_space.shape == (8 * 7,)
    factors = [env.reset(seed=s)[1]["domain_factors"][-1] for s in range(40)]
    assert 0.5 <= min(factors) < 0.7 and 1.4 < max(factors) <= 2.0
    vec = gym.make_vec(UNCERTAIN, num_envs=2, vectorization_mode="vector_entry_point")
    assert vec.single_observation_space.shape == (56,)
    vec.close()
    env.close()


def test_nominal_pid_reads_the_target_heading_from_its_position_not_from_c():
    """Eq. 19 with N equal joint angles phi: the tip lies at angle (N + 1) phi / 2, so the
    target heading N phi follows from the target position alone and equals N c u p_max for
    the episode's (unknown) c."""
    env = gym.make(UNCERTAIN)
    pid = make_policy("pid", env)
    assert isinstance(pid, PIDFeedForward) and pid.nominal
    for seed in range(5):
        _, info = env.reset(seed=seed)
        c = env.unwrapped.core.physics.compliance[0]
        heading = pid._feedforward(info, 0.0) * pid.full_bend
        assert heading == pytest.approx(10 * c * info["target_pressure_pa"], rel=1e-9)
        n = 10
        assert heading == pytest.approx(2 * n * math.atan2(info["target_m"][1], info["target_m"][0]) / (n + 1))
    env.close()
    assert make_policy("pid", gym.make(BEND)).__class__ is not PIDFeedForward


def test_static_on_the_uncertain_variant_is_the_nominal_inverse():
    """u = target heading / (N c_nom p_max): exact only where the episode's c is nominal."""
    env = gym.make(UNCERTAIN)
    static = make_policy("static", env)
    _, info = env.reset(seed=0)
    s = info["domain_factors"][-1]
    u = (float(static(None, info)[0]) + 1.0) / 2.0
    assert u == pytest.approx(min(1.0, s * info["target_pressure_pa"] / env.unwrapped.config.p_max_pa), rel=1e-6)
    env.close()
