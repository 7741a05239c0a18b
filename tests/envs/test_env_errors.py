"""Bad actions and bad settings raise clear errors; out-of-range Box actions are clipped."""

import gymnasium as gym
import numpy as np
import pytest

from _envtools import BEND, VALVE
from pneugym.envs import BendReachEnv, PneuConfig, ValveReachEnv
from pneugym.errors import ParameterError


@pytest.mark.parametrize("bad", [np.array([np.nan], np.float32), [np.inf], [-np.inf]])
def test_non_finite_box_action_raises_naming_the_action(bad):
    env = BendReachEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(bad)


@pytest.mark.parametrize("bad", [[0.1, 0.2], [[0.1]], "up", None])
def test_box_action_of_wrong_shape_or_type_raises(bad):
    env = BendReachEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


def test_out_of_range_box_actions_are_clipped():
    a, b = BendReachEnv(), BendReachEnv()
    for env in (a, b):
        env.reset(seed=4)
    for big, clipped in ((7.5, 1.0), (-3.0, -1.0), (1.0 + 1e-6, 1.0)):
        out_a = a.step(np.array([big]))
        out_b = b.step(np.array([clipped], np.float32))
        np.testing.assert_array_equal(out_a[0], out_b[0])
        assert out_a[1] == out_b[1]
    assert a.core.inlet_pressure()[0] == pytest.approx(1e5)


@pytest.mark.parametrize("bad", [3, -1, 1.5, np.nan, True, "0", [0, 1], None])
def test_invalid_discrete_action_raises(bad):
    env = ValveReachEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


@pytest.mark.parametrize("ok", [0, 1, 2, np.int64(2), np.array(1), np.array([0]), 2.0])
def test_valid_discrete_actions(ok):
    env = ValveReachEnv()
    env.reset(seed=0)
    env.step(ok)


@pytest.mark.parametrize("settings,match", [
    ({"fluid_model": "exact"}, "fluid_model"),
    ({"mechanics": "soft"}, "mechanics"),
    ({"observation": "some"}, "observation"),
    ({"p_max_pa": -1.0}, "p_max_pa"),
    ({"p_max_pa": float("nan")}, "p_max_pa"),
    ({"control_period_s": 0.0}, "control_period_s"),
    ({"rtol": 0.5}, "rtol"),
    ({"cells_per_channel": 0}, "cells_per_channel"),
    ({"cells_per_channel": 2.5}, "cells_per_channel"),
    ({"cells_per_channel": 65}, "cells_per_channel"),
    ({"regulator_lag_s": -0.1}, "regulator_lag_s"),
    ({"valve_conductance_m3": 0.0}, "valve_conductance_m3"),
    ({"target_pressure_range": (0.9, 0.1)}, "target_pressure_range"),
    ({"target_pressure_range": (0.0, 0.5)}, "target_pressure_range"),
    ({"target_pressure_range": 0.5}, "target_pressure_range"),
    ({"randomize_pi_e": (2.0, 1.0)}, "randomize_pi_e"),
    ({"randomize_viscosity": (0.0, 1.0)}, "randomize_viscosity"),
    ({"gas_weight": -1.0}, "gas_weight"),
    ({"render_width": 4}, "render_width"),
    ({"camera": "top"}, "camera"),
    ({"actuator": "fig4"}, "actuator"),
    ({"mechanics": "dynamic", "control_period_s": 0.051}, "control_period_s"),
    ({"p_max": 1e5}, "unknown setting"),
])
def test_bad_settings_raise_at_construction(settings, match):
    with pytest.raises(ParameterError, match=match):
        gym.make(BEND, **settings)


def test_regulator_lag_is_refused_by_the_valve_task():
    with pytest.raises(ParameterError, match="regulator_lag_s applies to BendReach only"):
        ValveReachEnv(regulator_lag_s=0.1)


def test_config_object_and_overrides():
    env = BendReachEnv(config=PneuConfig(p_max_pa=2e5), observation="none")
    assert env.config.p_max_pa == 2e5 and env.config.observation == "none"
    with pytest.raises(ParameterError, match="config must be a PneuConfig"):
        BendReachEnv(config={"p_max_pa": 2e5})


def test_step_before_reset_and_bad_render_mode():
    with pytest.raises(gym.error.ResetNeeded):
        BendReachEnv().step(np.zeros(1, np.float32))
    with pytest.raises(ParameterError, match="render_mode"):
        BendReachEnv(render_mode="ascii")


def test_vector_actions_are_checked():
    venv = gym.make_vec(BEND, num_envs=3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="action must have shape"):
        venv.step(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="action must be finite"):
        venv.step(np.array([[0.0], [np.nan], [0.0]]))
    venv.close()
    venv = gym.make_vec(VALVE, num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        venv.step(np.array([0, 5]))
    venv.close()
    with pytest.raises(ParameterError, match="num_envs"):
        gym.make_vec(BEND, num_envs=0)


def test_envs_pickle_by_their_constructor_arguments():
    import pickle

    env = ValveReachEnv(observation="end", p_max_pa=2e5)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.config == env.config
    o1, _ = env.reset(seed=2)
    o2, _ = clone.reset(seed=2)
    np.testing.assert_array_equal(o1, o2)
