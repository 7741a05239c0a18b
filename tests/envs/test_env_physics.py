"""The coupling: held inlets converge to the mechanics' steady pose, on the solver's clock."""

import math

import numpy as np
import pytest

from pneugym.envs import BendReachEnv, ValveReachEnv
from pneugym.fluid import BladderActuator, FluidStepper, Gas
from pneugym.mechanics import Mechanics

DT = 0.05


def _first_time_at(values, level):
    """Time (s, at control-period ends) when ``values`` first reach ``level``."""
    k = int(np.argmax(np.asarray(values) >= level))
    assert values[k] >= level
    return (k + 1) * DT


@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_constant_inlet_converges_to_steady_pose_on_the_solver_clock(model):
    u = 0.5
    p_in = u * 1e5
    env = BendReachEnv(fluid_model=model)
    env.reset(seed=0)
    headings, pressures, tips = [], [], []
    for _ in range(500):  # 25 s
        _, _, _, _, info = env.step(np.array([2 * u - 1], np.float32))
        headings.append(info["tip_heading_rad"])
        pressures.append(info["bladder_pressure_pa"])
        tips.append(info["tip_m"])
    mech = Mechanics(10, 0.01)
    x_ss, y_ss, h_ss = mech.steady_tip(p_in)
    np.testing.assert_allclose(tips[-1], [x_ss, y_ss], rtol=0, atol=1e-4 * 0.1)
    assert headings[-1] == pytest.approx(h_ss, rel=1e-4)

    # the fluid solver run directly, same grid, same clock
    grid = BladderActuator().grid(model, cells_per_channel=env.config.cells_per_channel)
    stepper = FluidStepper([grid], Gas(), rtol=env.config.rtol)
    stepper.set_inlet("pressure", pressure=p_in)
    direct = []
    for _ in range(500):
        stepper.advance(DT)
        direct.append(stepper.probe_pressure()[0])
    direct = np.array(direct)
    np.testing.assert_allclose(np.array(pressures), direct, rtol=1e-12, atol=1e-9)
    t90_env = _first_time_at(np.array(headings) / h_ss, 0.9)
    t90_fluid = _first_time_at(direct.mean(axis=1) / p_in, 0.9)
    assert t90_env == pytest.approx(t90_fluid)
    assert 2.0 < t90_env < 5.0  # the docstring's 3-4.3 s (resolved), ~10 % less long-wave


def test_valve_supply_fills_to_p_max_and_hold_keeps_the_gas():
    env = ValveReachEnv(fluid_model="longwave")
    env.reset(seed=0)
    for _ in range(400):
        _, _, _, _, info = env.step(0)
    np.testing.assert_allclose(info["bladder_pressure_pa"], 1e5, rtol=1e-3)  # slow tail
    mech = Mechanics(10, 0.01)
    np.testing.assert_allclose(info["tip_m"], mech.steady_tip(1e5)[:2], atol=2e-5)
    env.reset(seed=0)
    for _ in range(10):
        env.step(0)
    mass = env.core.stepper.mass()[0]
    _, _, _, _, info = env.step(1)
    assert info["reward_gas"] == 0.0
    assert info["gas_mass_pa_m3"] == pytest.approx(mass, rel=1e-9)
    assert env.core.stepper.mass()[0] == pytest.approx(mass, rel=1e-9)


def test_regulator_lag_follows_the_first_order_response():
    tau, u = 0.12, 0.8
    env = BendReachEnv(regulator_lag_s=tau)
    env.reset(seed=0)
    for k in range(1, 21):
        obs, *_ = env.step(np.array([2 * u - 1], np.float32))
        expected = u * (1.0 - math.exp(-k * DT / tau))
        assert obs[5] == pytest.approx(expected, rel=1e-5)


def test_reward_terms_sum_exactly_and_gas_cost_counts_inflow():
    env = BendReachEnv(gas_weight=0.5)
    _, info = env.reset(seed=3)
    full = env.core.mass_full[0] - env.core.mass_rest[0]
    mass = info["gas_mass_pa_m3"]
    for a in (1.0, 1.0, -1.0, 0.0):
        _, reward, _, _, info = env.step(np.array([a], np.float32))
        assert reward == info["reward_distance"] + info["reward_gas"]
        assert info["reward_distance"] == -info["distance"]
        inflow = info["gas_mass_pa_m3"] - mass
        assert info["reward_gas"] == pytest.approx(-0.5 * max(inflow, 0.0) / full, rel=1e-9, abs=1e-15)
        mass = info["gas_mass_pa_m3"]
    assert np.isclose(env.core.stepper.mass()[0], mass, rtol=1e-9)


def test_dynamic_chain_follows_the_kinematic_pose():
    kin, dyn = BendReachEnv(), BendReachEnv(mechanics="dynamic")
    for env in (kin, dyn):
        env.reset(seed=0)
    for _ in range(60):
        a = np.array([0.6], np.float32)
        _, _, _, _, i_kin = kin.step(a)
        _, _, _, _, i_dyn = dyn.step(a)
    np.testing.assert_array_equal(i_kin["bladder_pressure_pa"], i_dyn["bladder_pressure_pa"])
    # the chain (critically damped, ~25 ms) lags the slow pressure a little; gravity sags it
    # by <= 0.2 % of a link
    np.testing.assert_allclose(i_dyn["tip_m"], i_kin["tip_m"], atol=5e-5)
    assert dyn.core.scenes is not None and kin.core.scenes is None


def test_info_fluid_work_is_the_solver_work_of_this_episode():
    """info["fluid_work"] adds up the stepper's counters step by step (once per step, from
    its totals) and starts from zero at every reset; the episode gas equals the stepper's."""
    from pneugym.fluid.scheme import COUNTER_NAMES

    env = BendReachEnv(regulator_lag_s=0.01)  # several solver calls per control step
    for seed in (0, 1):
        _, info = env.reset(seed=seed)
        assert all(v == 0 for v in info["fluid_work"].values())
        for a in (1.0, -0.2, -0.2, 0.6):
            _, _, _, _, info = env.step(np.array([a], np.float32))
        st = env.core.stepper
        assert info["fluid_work"] == dict(zip(COUNTER_NAMES, st.counters[0].tolist()))
        assert info["fluid_work"]["steps"] > 4 and info["fluid_work"]["newton_iterations"] > 0
        assert info["gas_mass_pa_m3"] == pytest.approx(st.mass()[0], rel=1e-12)
