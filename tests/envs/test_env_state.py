"""get_state / set_state, deepcopy and pickle of a running env: a restored
simulation continues bit for bit as the original did."""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

from pneugym.envs import BendReachEnv, ValveReachEnv
from pneugym.errors import ParameterError

CASES = {
    "bend-lag": (BendReachEnv, {"regulator_lag_s": 0.02}),
    "bend-randomised": (BendReachEnv, {"randomize_viscosity": (0.5, 2.0), "randomize_pi_e": (0.5, 2.0)}),
    "valve": (ValveReachEnv, {}),
    "bend-dynamic": (BendReachEnv, {"mechanics": "dynamic", "observation": "end"}),
}


def _actions(env, n, seed):
    env.action_space.seed(seed)
    return [env.action_space.sample() for _ in range(n)]


def _record(env, actions):
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, info["bladder_pressure_pa"], info["fluid_work"], info["tip_m"]))
    return out


def _assert_same(a, b):
    for (o1, r1, p1, w1, t1), (o2, r2, p2, w2, t2) in zip(a, b, strict=True):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
        np.testing.assert_array_equal(p1, p2)
        np.testing.assert_array_equal(t1, t2)
        assert w1 == w2


@pytest.mark.parametrize("case", CASES)
def test_restore_replays_the_same_steps_bit_for_bit(case):
    cls, kwargs = CASES[case]
    env = cls(**kwargs)
    env.reset(seed=7)
    _record(env, _actions(env, 5, 1))               # step k
    snap = env.get_state()
    actions = _actions(env, 8, 2)
    first = _record(env, actions)                   # n more
    env.set_state(snap)
    _assert_same(first, _record(env, actions))      # n again
    env.set_state(copy.deepcopy(snap))              # the state is reusable and copyable
    _assert_same(first, _record(env, actions))
    env.set_state(pickle.loads(pickle.dumps(snap)))
    _assert_same(first, _record(env, actions))
    env.close()


def test_the_restored_rng_draws_the_same_next_episode():
    env = BendReachEnv(randomize_viscosity=(0.5, 2.0))
    env.reset(seed=3)
    snap = env.get_state()
    _, info_a = env.reset()
    env.set_state(snap)
    _, info_b = env.reset()
    assert info_a["target_pressure_pa"] == info_b["target_pressure_pa"]
    np.testing.assert_array_equal(info_a["domain_factors"], info_b["domain_factors"])


@pytest.mark.parametrize("clone", [copy.deepcopy, lambda e: pickle.loads(pickle.dumps(e))])
def test_copies_of_a_running_env_continue_identically(clone):
    """A deep copy or pickle used to come back un-reset (ResetNeeded on step)."""
    env = gym.make("PneuGym/ValveReach-v0")
    env.reset(seed=5)
    actions = [0, 0, 1, 2, 0, 1, 1, 2]
    _record(env, actions[:3])
    twin = clone(env)
    _assert_same(_record(env, actions), _record(twin, actions))
    env.close()
    twin.close()


def test_vector_env_state_and_copies_continue_identically():
    venv = gym.make_vec("PneuGym/BendReach-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        max_episode_steps=6)
    venv.reset(seed=11)
    venv.action_space.seed(0)
    acts = [venv.action_space.sample() for _ in range(14)]
    for a in acts[:4]:
        venv.step(a)
    snap = venv.get_state()
    twin = pickle.loads(pickle.dumps(venv))
    first = [venv.step(a) for a in acts[4:]]        # crosses a truncation and its autoreset
    for other in (twin, None):
        if other is None:
            venv.set_state(snap)
            other = venv
        again = [other.step(a) for a in acts[4:]]
        for x, y in zip(first, again, strict=True):
            for u, v in zip(x[:4], y[:4]):
                np.testing.assert_array_equal(u, v)
            np.testing.assert_array_equal(x[4]["bladder_pressure_pa"], y[4]["bladder_pressure_pa"])
    venv.close()


def test_a_state_of_another_env_is_refused():
    bend, valve = BendReachEnv(), ValveReachEnv()
    with pytest.raises(gym.error.ResetNeeded):
        bend.get_state()
    bend.reset(seed=0)
    valve.reset(seed=0)
    with pytest.raises(ParameterError, match="BendReachEnv.get_state"):
        bend.set_state(valve.get_state())
    from pneugym.fluid import BladderActuator

    other = BendReachEnv(actuator=BladderActuator(n_bladders=4))
    other.reset(seed=0)
    with pytest.raises(ParameterError, match="does not fit"):
        bend.set_state(other.get_state())


def _tampered(env, change):
    state = copy.deepcopy(env.get_state())
    change(state)
    return state


TAMPERED_ENV_STATES = {
    "NaN target": (lambda s: s["core"]["task_state"]["target"].__setitem__((0, 0), np.nan), "state target[0, 0]"),
    "1e300 target": (lambda s: s["core"]["task_state"]["target"].__setitem__((0, 0), 1e300), "<= 1.1 m"),
    "NaN domain factor": (lambda s: s["core"]["physics"]["arrays"]["factors"].__setitem__((0, 1), np.nan),
                          "state factors[0, 1]"),
    "domain factor off the range": (lambda s: s["core"]["physics"]["arrays"]["factors"].__setitem__((0, 3), 2.0),
                                    "(compliance) must be in the config's range"),
    "negative count": (lambda s: s["core"]["physics"]["arrays"]["counts"].__setitem__((0, 0, 0), -3),
                       "state counts[0, 0, 0] must be an integer"),
    "np_random = 5": (lambda s: s.update(np_random=5), "np_random must be a numpy random Generator"),
    "obs of another shape": (lambda s: s["core"].update(obs=np.zeros((1, 99), np.float32)), "state obs must have"),
    "NaN cell pressure": (lambda s: s["core"]["physics"]["stepper"]._p.__setitem__((0, 0), np.nan),
                          "state stepper p[0, 0]"),
    "cell gas off its pressure": (lambda s: s["core"]["physics"]["stepper"]._cell_gas.__setitem__((0, 0), 1e3),
                                  "cell gas does not match its pressures"),
    "negative stepper counter": (lambda s: s["core"]["physics"]["stepper"].counters.__setitem__((0, 0), -1),
                                 "state stepper counters[0, 0]"),
    "unknown field": (lambda s: s["core"].update(extra=1), "unknown field(s) 'extra'"),
}


@pytest.mark.parametrize("case", TAMPERED_ENV_STATES)
def test_a_tampered_env_state_is_refused_naming_the_field(case):
    change, words = TAMPERED_ENV_STATES[case]
    env = BendReachEnv()
    env.reset(seed=0)
    env.step(env.action_space.sample())
    with pytest.raises(ParameterError) as err:
        env.set_state(_tampered(env, change))
    assert words in str(err.value)


@pytest.mark.parametrize("kwargs", [{"frame_stack": 4}, {"randomize_compliance": (0.5, 2.0),
                                                         "observation": "supply", "frame_stack": 8}])
def test_a_state_of_another_observation_layout_is_refused(kwargs):
    """A BendReach state into a frame_stack 4 env, or into BendReachUncertain's settings,
    is refused naming the observation (it raised KeyError: 'stack')."""
    plain, other = BendReachEnv(), BendReachEnv(**kwargs)
    plain.reset(seed=0)
    other.reset(seed=0)
    with pytest.raises(ParameterError, match="does not fit this one's"):
        other.set_state(plain.get_state())
