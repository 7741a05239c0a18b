"""ArmReach's ``pid_ik`` in the tuning protocol (pneugym.control.arm_tuning)."""

import gymnasium as gym
import pytest

import pneugym.envs  # noqa: F401
from pneugym.control.arm import ARM_IK_GAINS, ArmPID
from pneugym.control.tuning import BOUNDS, build, space, tune
from pneugym.errors import ParameterError
from pneugym.seeds import TUNING

ARM = "PneuGym/ArmReach-v0"


def test_pid_ik_space_starts_at_the_shipped_gains_and_builds_the_ik_pid():
    env = gym.make(ARM)
    sp = space(env, "pid_ik")
    assert sp.names == ("kp", "ki", "kd") and sp.start == ARM_IK_GAINS
    policy = build(env, sp, {"kp": 3.0, "ki": 1.0, "kd": 0.1})
    assert isinstance(policy, ArmPID) and policy.inverse == "ik"
    assert (policy.kp, policy.ki, policy.kd) == (3.0, 1.0, 0.1)
    env.close()


def test_pid_ik_tuning_stays_in_the_box_on_tuning_seeds():
    env = gym.make(ARM, max_episode_steps=8)
    seen = []
    reset = env.reset

    def spy(*, seed=None, options=None):
        seen.append(seed)
        return reset(seed=seed, options=options)

    env.reset = spy
    result = tune(env, "pid_ik", evaluations=4, episodes=2, starts=2)
    assert result["evaluations"] == 4 and result["parameters"] == ["kp", "ki", "kd"]
    for row in result["history"]:
        assert all(BOUNDS[n][0] <= row[n] <= BOUNDS[n][1] for n in ("kp", "ki", "kd"))
    assert seen and all(TUNING.start <= s < TUNING.stop for s in seen)
    env.close()


def test_pid_ik_is_refused_off_the_arm():
    env = gym.make("PneuGym/BendReach-v0")
    with pytest.raises(ParameterError, match="ArmReach"):
        space(env, "pid_ik")
    env.close()
