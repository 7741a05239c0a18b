"""Fixtures of the environment tests."""

import warnings

import gymnasium as gym
import pytest

import pneugym.envs  # noqa: F401  (registers the ids)

BEND = "PneuGym/BendReach-v0"


@pytest.fixture
def no_warnings():
    """Record every warning; the test body asserts on the list."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught


@pytest.fixture
def make():
    """gym.make that closes what it made."""
    made = []

    def _make(env_id=BEND, **kwargs):
        env = gym.make(env_id, **kwargs)
        made.append(env)
        return env

    yield _make
    for env in made:
        env.close()
