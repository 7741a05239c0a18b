"""Registration of the ids, their defaults, and the manual's defaults table."""

import dataclasses
import importlib
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import pneugym.envs
from _envtools import BEND, IDS, VALVE
from pneugym.envs import (BendReachEnv, BendReachVectorEnv, PneuConfig, ValveReachEnv,
                          ValveReachVectorEnv)
from pneugym.envs.config import DEFAULT_EPISODE_STEPS


def test_ids_are_registered_with_time_limit_and_vector_entry_point():
    for env_id, cls, vcls in ((BEND, BendReachEnv, BendReachVectorEnv),
                              (VALVE, ValveReachEnv, ValveReachVectorEnv)):
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == DEFAULT_EPISODE_STEPS == 120
        env = gym.make(env_id)
        assert isinstance(env.unwrapped, cls)
        assert isinstance(env, gym.wrappers.TimeLimit)
        env.close()
        venv = gym.make_vec(env_id, num_envs=2)  # the vector entry point is the default
        assert isinstance(venv.unwrapped, vcls)
        assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
        assert venv.unwrapped.max_episode_steps == 120
        venv.close()


def test_importing_again_does_not_reregister_or_warn():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        importlib.reload(pneugym.envs)
    assert not caught
    assert all(env_id in gym.registry for env_id in IDS)


def test_default_spaces_and_timing():
    env = gym.make(BEND)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    assert env.observation_space.shape == (16,) and env.observation_space.dtype == np.float32
    assert env.unwrapped.dt == 0.05
    assert env.metadata["render_fps"] == 20 == round(1 / env.unwrapped.dt)
    env.close()
    env = gym.make(VALVE, observation="end", control_period_s=0.1)
    assert env.action_space == gym.spaces.Discrete(3)
    assert env.observation_space.shape == (7,)
    assert env.metadata["render_fps"] == 10
    env.close()


def _table_defaults(doc):
    rows = re.findall(r"^\s*\|\s*`(\w+)`\s*\|[^|]*\|\s*([^|]*?)\s*\|", doc, flags=re.M)
    return dict(rows)


@pytest.mark.parametrize("cls", [BendReachEnv, ValveReachEnv])
def test_manual_lists_every_setting_with_its_default(cls):
    table = _table_defaults(cls.__doc__)
    names = {f.name for f in dataclasses.fields(PneuConfig)} - {"render_width", "render_height"}
    assert names <= set(table), f"settings missing from the manual: {names - set(table)}"
    config = PneuConfig()
    for name, text in table.items():
        literal = re.fullmatch(r"`(.+)`", text)
        if literal is None:
            continue  # described in words (an object, or a rounded number)
        assert eval(literal.group(1)) == getattr(config, name), name  # noqa: S307
    assert float(table["compliance_rad_per_pa"]) == pytest.approx(config.compliance_rad_per_pa, rel=1e-2)
    assert float(table["valve_conductance_m3"]) == pytest.approx(config.valve_conductance_m3, rel=1e-2)
