"""The vector environments equal B single environments, with one solver call per step."""

import gymnasium as gym
import numpy as np
import pytest
from _envtools import BEND, VALVE, sample_actions

from pneugym.envs.vector import BendReachVectorEnv
from pneugym.fluid import FluidStepper

B = 4
CASES = [
    (BEND, {}),
    (VALVE, {}),
    (BEND, {"regulator_lag_s": 0.1, "fluid_model": "longwave", "observation": "end"}),
    (VALVE, {"randomize_pi_e": (0.5, 2.0), "randomize_pi_p": (0.8, 1.25),
             "randomize_viscosity": (0.5, 2.0), "randomize_compliance": (0.7, 1.4)}),
    (VALVE, {"mechanics": "dynamic", "observation": "none"}),
]


def _assert_infos_equal(ours, theirs, path=""):
    assert set(ours) == set(theirs), path
    for key, value in theirs.items():
        if isinstance(value, dict):
            _assert_infos_equal(ours[key], value, path + key + "/")
        else:
            np.testing.assert_array_equal(ours[key], value, err_msg=path + key)


@pytest.mark.parametrize("env_id,settings", CASES)
def test_vector_env_equals_sync_vector_of_single_envs(env_id, settings):
    """Same seeds -> same observations, rewards, flags and infos, through autoresets."""
    ours = gym.make_vec(env_id, num_envs=B, vectorization_mode="vector_entry_point",
                        max_episode_steps=5, **settings)
    theirs = gym.make_vec(env_id, num_envs=B, vectorization_mode="sync", max_episode_steps=5,
                          **settings)
    assert isinstance(ours.unwrapped, gym.vector.VectorEnv)
    assert ours.single_observation_space == theirs.single_observation_space
    assert ours.action_space == theirs.action_space
    o1, i1 = ours.reset(seed=7)
    o2, i2 = theirs.reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    _assert_infos_equal(i1, i2)
    truncations = 0
    for actions in sample_actions(env_id, 13, seed=2, batch=B):  # two autoresets
        out1, out2 = ours.step(actions), theirs.step(actions)
        for a, b in zip(out1[:4], out2[:4]):
            np.testing.assert_array_equal(a, b)
        _assert_infos_equal(out1[4], out2[4])
        truncations += out1[3].sum()
    assert truncations == 2 * B
    ours.close()
    theirs.close()


def test_one_batched_solver_call_per_step(monkeypatch):
    calls = []
    original = FluidStepper.advance

    def spy(self, dt, **kwargs):
        calls.append(self.batch_size)
        return original(self, dt, **kwargs)

    monkeypatch.setattr(FluidStepper, "advance", spy)
    venv = gym.make_vec(BEND, num_envs=16)
    venv.reset(seed=0)
    for actions in sample_actions(BEND, 6, batch=16):
        venv.step(actions)
    assert calls == [16] * 6
    venv.close()


def test_no_solver_call_while_everything_rests(monkeypatch):
    calls = []
    original = FluidStepper.advance
    monkeypatch.setattr(FluidStepper, "advance",
                        lambda self, dt, **kw: calls.append(1) or original(self, dt, **kw))
    venv = BendReachVectorEnv(num_envs=3)
    venv.reset(seed=0)
    for _ in range(4):  # command 0 Pa on gas at 0 Pa: nothing can move
        venv.step(-np.ones((3, 1), np.float32))
    assert calls == [] and venv.skipped_solves == 4
    actions = -np.ones((3, 1), np.float32)
    actions[1] = 0.0
    venv.step(actions)  # one channel moves: one call for the batch
    assert calls == [1]
    venv.close()


def test_skipping_at_rest_changes_no_number(monkeypatch):
    """Fill, hold until the gas settles (the solver then idles), fill again: identical runs
    with and without the env's own rest test."""
    actions = [0] * 15 + [1] * 300 + [0] * 5
    runs = []
    for skip in (True, False):
        if not skip:
            monkeypatch.setattr(FluidStepper, "all_at_rest", lambda self: False)
        env = gym.make(VALVE, fluid_model="longwave", max_episode_steps=400).unwrapped
        obs = [env.reset(seed=1)[0]]
        obs += [env.step(a)[0] for a in actions]
        runs.append((np.array(obs), env.core.stepper.p.copy(), env.skipped_solves))
    (o1, p1, skipped), (o2, p2, never) = runs
    assert skipped > 50 and never == 0
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(p1, p2)


def test_partial_reset_keeps_the_other_channels():
    """A reset of some channels (not used by the next-step vector envs, which keep every
    channel in lock-step) leaves the others' gas and inlets as they were."""
    from gymnasium.utils import seeding

    from pneugym.envs.config import PneuConfig
    from pneugym.envs.core import ReachCore

    core = ReachCore(PneuConfig(fluid_model="longwave"), "bend", 3)
    core.reset([0, 1, 2], [seeding.np_random(s)[0] for s in range(3)])
    for _ in range(10):
        core.step(np.array([0.3e5, 0.6e5, 0.9e5]))
    p_before, in_before = core.stepper.p.copy(), core.stepper.in_p.copy()
    core.reset([1], [seeding.np_random(1)[0]])
    np.testing.assert_array_equal(core.stepper.p[[0, 2]], p_before[[0, 2]])
    np.testing.assert_array_equal(core.stepper.in_p[[0, 2]], in_before[[0, 2]])
    assert np.all(core.stepper.p[1] == 0.0) and core.stepper.in_p[1] == 0.0
    active = np.array([True, False, True])
    core.step(np.array([0.3e5, 1e5, 0.9e5]), active)  # the reset channel sits out a step
    assert np.all(core.stepper.p[1] == 0.0) and core.elapsed[1] == 0.0
    fresh = ReachCore(PneuConfig(fluid_model="longwave"), "bend", 1)
    fresh.reset([0], [seeding.np_random(1)[0]])
    for _ in range(10):
        core.step(np.array([0.3e5, 0.6e5, 0.9e5]))
        fresh.step(np.array([0.6e5]))
    np.testing.assert_allclose(core.bladder_p[1], fresh.bladder_p[0], rtol=1e-3)
    np.testing.assert_array_equal(core.target[1], fresh.target[0])


def test_stepper_rest_test_matches_what_advance_skips():
    """FluidStepper.at_rest() (and all_at_rest(), the env's test) is the kernel's own test:
    where it says True, advance() does no work; where it says False, it does."""
    from pneugym.fluid import BladderActuator

    grid = BladderActuator().grid("longwave")
    rng = np.random.default_rng(0)
    for level in (0.0, 5e4):
        for spread in (0.0, 1e-5, 4e-3, 6e-3, 1.0):  # tol = 1e-3 * 1e-4 * 5e4 = 5e-3 Pa
            for inlet_offset in (0.0, 4e-3, 6e-3):
                for kind in ("pressure", "sealed", "valve"):
                    p0 = level + spread * rng.random((1, grid.n_cells))
                    st = FluidStepper([grid], initial_pressure=p0)
                    st.set_inlet(kind, pressure=level + inlet_offset)
                    rest = bool(st.at_rest()[0])
                    assert st.all_at_rest() == rest
                    st.advance(0.05)
                    assert rest == (st.work()["steps"] == 0), (level, spread, inlet_offset, kind)
