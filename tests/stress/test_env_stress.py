"""The reach environments under random and adversarial actions.

Each scenario of :data:`pneugym.bench.stress.ENV_SCENARIOS` (both envs; random,
alternating-extreme, out-of-range and held-supply actions; default, long-wave, 10 bar,
lagged-regulator, long/short-period and domain-randomised settings) runs a few hundred
steps through episode resets: observations and rewards finite and inside the spaces,
reward terms summing to the reward, only ValueError for the refused actions (NaN, inf;
out-of-range or non-integer for Discrete), and the env keeps working after each refusal.
``pneugym bench stress --env-steps 100000`` runs the same for 1e5 steps each.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pneugym.envs  # noqa: F401
from pneugym.bench.stress import ENV_SCENARIOS, run_env

STEPS = 400  # x 8 scenarios: ~3000 steps


@pytest.mark.parametrize("env_id, style, settings", ENV_SCENARIOS,
                         ids=[f"{e.split('/')[-1]}-{s}-{i}" for i, (e, s, _) in enumerate(ENV_SCENARIOS)])
def test_env_survives_adversarial_actions(env_id, style, settings):
    res = run_env(env_id, STEPS, style, seed=7, settings=settings, bad_every=100)
    assert not res.violations, f"{res.label}: " + "; ".join(
        f"step {v['step']}: {v['invariant']}: {v['detail']}" for v in res.violations[:5])
    assert res.steps_run == STEPS
    assert res.episodes >= STEPS // 120          # TimeLimit resets went through
    assert res.bad_rejected == len(range(50, STEPS, 100)) * (5 if "Valve" in env_id else 3)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_bend_reach_refuses_non_finite_actions_and_keeps_its_state(bad):
    env = gym.make("PneuGym/BendReach-v0")
    env.reset(seed=0)
    env.step(np.array([0.5], np.float32))
    before = env.unwrapped.core.stepper.p.copy()
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([bad], np.float32))
    np.testing.assert_array_equal(env.unwrapped.core.stepper.p, before)
    obs, reward, *_ = env.step(np.array([0.5], np.float32))
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)


@pytest.mark.parametrize("bad", [-1, 3, 1.5, np.nan, "hold", True, [0, 1]])
def test_valve_reach_refuses_invalid_actions(bad):
    env = gym.make("PneuGym/ValveReach-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    obs, reward, *_ = env.step(0)
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)


def test_bug10_p_max_is_refused_or_works():
    # Found: PneuConfig accepted p_max_pa up to 1e8 Pa, and at 1e8 (Π_E of the bladders
    # 5e-4) the first full-pressure step raised SolverError out of env.step (5e7 worked).
    # Either answer is fine: refuse the setting, or step without an exception.
    from pneugym.errors import ParameterError

    for p_max in (1e6, 1e8):
        try:
            env = gym.make("PneuGym/BendReach-v0", p_max_pa=p_max)
        except ParameterError as exc:
            assert "p_max_pa" in str(exc)
            continue
        env.reset(seed=0)
        for _ in range(3):
            obs, reward, *_ = env.step(np.array([1.0], np.float32))
        assert np.all(np.isfinite(obs)) and np.isfinite(reward)
