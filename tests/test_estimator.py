"""The non-privileged MPC (pneugym.control.estimator): it plans from an estimated state."""

import gymnasium as gym
import numpy as np
import pytest

import pneugym.envs  # noqa: F401
from pneugym.control import MPC
from pneugym.control.estimator import EstimatedMPC, StateEstimator
from pneugym.control.policies import make_policy
from pneugym.errors import ParameterError

TRACK = "PneuGym/Track-v0"
UNCERTAIN = "PneuGym/BendReachUncertain-v0"


def _returns(env, policy, seed, steps):
    obs, info = env.reset(seed=seed)
    policy.reset(seed)
    out = []
    for _ in range(steps):
        obs, reward, _, _, info = env.step(policy(obs, info))
        out.append(float(reward))
    return np.array(out), info


def _no_peeking(env):
    def refuse():
        raise AssertionError("the non-privileged MPC read the plant's state")

    env.unwrapped.get_state = refuse


def test_made_by_name_and_labelled():
    env = gym.make(TRACK)
    policy = make_policy("mpc_estimated", env)
    assert isinstance(policy, EstimatedMPC) and policy.privileged is False
    assert MPC.privileged is True
    policy.close()
    env.close()


def test_track_plans_from_the_observer_alone_and_matches_the_exact_model():
    """The observer never reads the plant's state; with the model exact (Track randomises
    nothing) its state is the plant's, so the plans, and the returns, are the MPC's."""
    env = gym.make(TRACK)
    ref, _ = _returns(env, MPC(env), 3, 6)
    policy = make_policy("mpc_estimated", env)
    _no_peeking(env)
    got, _ = _returns(env, policy, 3, 6)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    assert max(policy.estimator.innovation) < 1e-9
    policy.close()
    env.close()


def test_unknown_compliance_is_fitted_from_the_observed_heading():
    env = gym.make(UNCERTAIN)
    est = StateEstimator(env)
    _no_peeking(env)
    for seed in (0, 1):
        obs, info = env.reset(seed=seed)
        est.reset()
        est.observe(info)
        action = np.ones(1, np.float32)
        for _ in range(5):
            obs, _, _, _, info = env.step(action)
            est.observe(info, action)
        c = float(env.unwrapped.core.physics.compliance[0])
        assert est.compliance == pytest.approx(c, rel=1e-6)
        assert c != pytest.approx(env.unwrapped.config.compliance, rel=1e-3)
    est.close()
    env.close()


def test_refused_where_more_than_the_compliance_is_unknown():
    env = gym.make("PneuGym/BendReach-v0", randomize_viscosity=(0.8, 1.2))
    with pytest.raises(ParameterError, match="randomize_viscosity"):
        StateEstimator(env)
    env.close()


def test_model_settings_give_the_observer_and_the_plan_a_wrong_model():
    env = gym.make(TRACK, regulator_lag_s=0.1)
    policy = EstimatedMPC(env, {"regulator_lag_s": 0.0})
    assert env.unwrapped.config.regulator_lag_s == 0.1
    assert policy.estimator.model.config.regulator_lag_s == 0.0
    assert policy.model.config.regulator_lag_s == 0.0
    policy.close()
    env.close()
