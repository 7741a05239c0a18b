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


@pytest.mark.parametrize("bad", [3, -1, 1.5, np.nan, True, "0", [0, 1], None,
                                 2.0, np.array([1.0]), np.float32(0.0)])
def test_invalid_discrete_action_raises(bad):
    """Discrete(3) takes integers only (as Discrete.contains): a float, even 1.0, is refused."""
    env = ValveReachEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


@pytest.mark.parametrize("ok", [0, 1, 2, np.int64(2), np.int8(1), np.array(1), np.array([0]),
                                np.uint8(2)])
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
    with pytest.raises(ValueError, match="integer in 0..2 for each of 2 environments.*float64"):
        venv.step(np.array([1.0, 0.0]))
    venv.step(np.array([1, 0], dtype=np.int32))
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


def test_numpy_integer_seeds_are_accepted_like_python_ints():
    """15.10: reset(seed=np.int64(5)) equals reset(seed=5), single and vector."""
    env = BendReachEnv()
    np.testing.assert_array_equal(env.reset(seed=np.int64(5))[0], env.reset(seed=5)[0])
    venv = gym.make_vec(BEND, num_envs=2, vectorization_mode="vector_entry_point")
    a, _ = venv.reset(seed=np.int64(5))
    b, _ = venv.reset(seed=5)
    c, _ = venv.reset(seed=[np.int64(5), np.int32(6)])
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    for bad in (-1, 2.5, True, [1, -2]):
        with pytest.raises(ParameterError, match="seed"):
            venv.reset(seed=bad)
    with pytest.raises(ParameterError, match="seed must be None or an integer >= 0"):
        env.reset(seed=np.float64(3))
    venv.close()


def test_observation_bounds_are_finite_and_huge_compliance_is_refused():
    """15.7: c = 1e35 once put inf in the observation and its bounds; now the total bend
    N c p_max is bounded by MAX_TOTAL_BEND_RAD (4 pi) and every bound is finite."""
    from pneugym.envs.config import MAX_TOTAL_BEND_RAD

    with pytest.raises(ParameterError, match="compliance_rad_per_pa.*4 pi"):
        BendReachEnv(compliance_rad_per_pa=1e35)
    with pytest.raises(ParameterError, match="compliance_rad_per_pa.*randomize_compliance"):
        BendReachEnv(randomize_compliance=(1.0, 100.0), p_max_pa=1e6)
    c_max = MAX_TOTAL_BEND_RAD / (10 * 1e5) * (1 - 1e-12)  # the largest c allowed at 1 bar
    env = BendReachEnv(compliance_rad_per_pa=c_max)
    space = env.observation_space
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    env.reset(seed=0)
    for _ in range(3):
        obs, reward, *_ = env.step(np.array([1.0], np.float32))
        assert np.isfinite(obs).all() and np.isfinite(reward) and space.contains(obs)


@pytest.mark.parametrize("p_max", [1e2 * (1 - 1e-9), 1e-12, 1e6 * (1 + 1e-9)])
def test_p_max_outside_the_working_range_is_refused(p_max):
    """15.8: 1e-12 Pa was inside the documented (0, 1e6] and divided by zero."""
    with pytest.raises(ParameterError, match=r"p_max_pa must be in \[100, 1e\+06\]"):
        BendReachEnv(p_max_pa=p_max)


@pytest.mark.parametrize("name, value", [("randomize_viscosity", (1e-300, 1e3)),
                                         ("randomize_pi_e", (0.01, 1.0)),
                                         ("randomize_pi_p", (1.0, 1e3))])
def test_randomisation_outside_the_tested_ranges_is_refused(name, value):
    with pytest.raises(ParameterError, match=name):
        BendReachEnv(**{name: value})


def test_every_corner_of_the_allowed_ranges_resets_and_steps_finitely():
    """15.8: each corner of (p_max_pa, Pi_E, Pi_P, mu factors) -- a 10-bar valve supply or a
    regulator step on the softest wall in the thinnest gas -- steps without error or NaN."""
    import itertools

    from pneugym.envs.config import P_MAX_RANGE_PA, RANDOMIZE_RANGES

    for env_cls, actions in ((BendReachEnv, [np.array([1.0], np.float32), np.array([-1.0], np.float32)]),
                             (ValveReachEnv, [0, 1, 2, 0])):
        for p_max, pe, pp, mu in itertools.product(P_MAX_RANGE_PA, RANDOMIZE_RANGES["pi_e"],
                                                   RANDOMIZE_RANGES["pi_p"], RANDOMIZE_RANGES["viscosity"]):
            env = env_cls(p_max_pa=p_max, randomize_pi_e=(pe, pe), randomize_pi_p=(pp, pp),
                          randomize_viscosity=(mu, mu))
            obs, _ = env.reset(seed=0)
            for a in actions * 2:
                obs, reward, *_ = env.step(a)
                assert np.isfinite(obs).all() and np.isfinite(reward), (p_max, pe, pp, mu)
            env.close()


def test_compliance_scaling_relates_the_bend_to_the_wall():
    """19.10: by default c ignores E and w; inverse_stiffness makes c ~ 1 / (E w), relative
    to the Fig. 4 wall, also for each episode's randomised E."""
    from pneugym.fluid import BladderActuator

    stiff = BladderActuator(youngs=20e6)
    thin = BladderActuator(w_bladder=2.5e-6)
    base = PneuConfig().compliance_rad_per_pa
    assert PneuConfig(actuator=stiff).compliance == base
    assert PneuConfig(compliance_scaling="inverse_stiffness").compliance == base
    inverse = {"compliance_scaling": "inverse_stiffness"}
    assert PneuConfig(actuator=stiff, **inverse).compliance == pytest.approx(base / 2)
    assert PneuConfig(actuator=thin, **inverse).compliance == pytest.approx(2 * base)
    # the steady bend at a held pressure follows c: half as far with the doubled modulus
    headings = {}
    for scaling in ("fixed", "inverse_stiffness"):
        env = BendReachEnv(actuator=stiff, compliance_scaling=scaling, observation="none")
        env.reset(seed=0)
        for _ in range(200):
            _, _, _, _, info = env.step(np.array([1.0], np.float32))
        headings[scaling] = info["tip_heading_rad"]
    assert headings["inverse_stiffness"] == pytest.approx(headings["fixed"] / 2, rel=1e-9)
    env = BendReachEnv(compliance_scaling="inverse_stiffness", randomize_pi_e=(2.0, 2.0))
    env.reset(seed=0)
    assert env.core.mechs[0].compliance_rad_per_pa == pytest.approx(base / 2)
    with pytest.raises(ParameterError, match="compliance_scaling"):
        PneuConfig(compliance_scaling="linear")
