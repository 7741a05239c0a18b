"""Seeding: same seed and actions give identical trajectories; targets are reachable."""

import gymnasium as gym
import numpy as np
import pytest
from _envtools import BEND, IDS, VALVE, rollout, sample_actions

from pneugym.mechanics import Mechanics

DR = {"randomize_pi_e": (0.5, 2.0), "randomize_pi_p": (0.8, 1.25),
      "randomize_viscosity": (0.5, 2.0), "randomize_compliance": (0.7, 1.4)}


def _equal_infos(a, b):
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], dict):
            _equal_infos(a[key], b[key])
        else:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("settings", [{}, DR])
def test_same_seed_same_actions_same_trajectory(env_id, settings):
    actions = sample_actions(env_id, 25, seed=1)
    runs = []
    for _ in range(2):
        env = gym.make(env_id, **settings)
        runs.append(rollout(env, actions, seed=11))
        env.close()
    (o1, r1, i1), (o2, r2, i2) = runs
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    for a, b in zip(i1, i2):
        _equal_infos(a, b)
    # and the same env, reset with the same seed mid-episode, repeats itself
    env = gym.make(env_id, **settings)
    env.reset(seed=3)
    env.step(actions[0])
    o3, r3, _ = rollout(env, actions, seed=11)
    np.testing.assert_array_equal(o1, o3)
    np.testing.assert_array_equal(r1, r3)


def test_different_seeds_give_different_targets_from_the_reachable_set():
    env = gym.make(BEND)
    cfg = env.unwrapped.config
    mech = Mechanics(10, 0.01)
    targets = []
    for seed in range(20):
        _, info = env.reset(seed=seed)
        u = info["target_pressure_pa"] / cfg.p_max_pa
        assert 0.1 <= u <= 0.9
        np.testing.assert_allclose(info["target_m"], mech.steady_tip(info["target_pressure_pa"])[:2],
                                   rtol=0, atol=1e-15)
        targets.append(info["target_m"])
    assert len({tuple(t) for t in targets}) == 20


def test_randomisation_draws_factors_after_the_target_and_scales_the_physics():
    plain, dr = gym.make(VALVE), gym.make(VALVE, **DR)
    _, i_plain = plain.reset(seed=5)
    _, i_dr = dr.reset(seed=5)
    assert i_plain["target_pressure_pa"] == i_dr["target_pressure_pa"]  # u is drawn first
    np.testing.assert_array_equal(i_plain["domain_factors"], np.ones(4))
    f = i_dr["domain_factors"]
    lows, highs = np.array([v[0] for v in DR.values()]), np.array([v[1] for v in DR.values()])
    assert np.all((f >= lows) & (f <= highs)) and np.all(f != 1.0)
    core, cfg = dr.unwrapped.core, dr.unwrapped.config
    assert core.grids[0] is not core._base_grid
    assert core.gases[0].p_atm == pytest.approx(cfg.gas.p_atm * f[1])
    assert core.gases[0].viscosity == pytest.approx(cfg.gas.viscosity * f[2])
    assert core.mechs[0].compliance_rad_per_pa == pytest.approx(cfg.compliance_rad_per_pa * f[3])
    # the target is the steady pose under the episode's own compliance
    np.testing.assert_allclose(i_dr["target_m"], core.mechs[0].steady_tip(i_dr["target_pressure_pa"])[:2])
    # Pi_E scales through Young's modulus: the bladders' collapse pressure scales with it
    assert core.stepper.collapse[0] == pytest.approx(plain.unwrapped.core.stepper.collapse[0] * f[0])
