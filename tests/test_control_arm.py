"""ArmReach baselines (pneugym.control.arm): the segment-bend PID law and the MPC search."""

import gymnasium as gym
import numpy as np
import pytest

import pneugym  # noqa: F401
from pneugym.control.arm import ArmMPC, ArmPID, ArmStatic
from pneugym.control.policies import make_policy
from pneugym.errors import ParameterError


@pytest.fixture(scope="module")
def arm():
    env = gym.make("PneuGym/ArmReach-v0")
    yield env
    env.close()


def test_pid_without_gains_is_the_static_inverse(arm):
    """Kp = Ki = Kd = 0: u_k = u*_k, the static inverse's command, at every step."""
    obs, info = arm.reset(seed=3)
    pid, static = ArmPID(arm, (0.0, 0.0, 0.0)), ArmStatic(arm)
    for _ in range(5):
        a = pid(obs, info)
        np.testing.assert_array_equal(a, static(obs, info))
        obs, _, _, _, info = arm.step(a)


def test_static_inverse_of_an_antagonistic_pair_bends_both_ways():
    """A pair holds |u*_k| p_max on the side of the net target's sign, the other side vented
    (so a segment bent toward -y is not left straight), and reaches the target as the
    single-channel arm does; the PID without gains commands the same."""
    env = gym.make("PneuGym/ArmReach-v0", actuation="antagonistic")
    p_max = env.unwrapped.config.p_max_pa
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        static, pid = ArmStatic(env), ArmPID(env, (0.0, 0.0, 0.0))
        a = static(obs, info)
        u = info["target_pressure_pa"] / p_max
        np.testing.assert_allclose((a[0::2] + 1) / 2, np.maximum(u, 0), atol=1e-7)
        np.testing.assert_allclose((a[1::2] + 1) / 2, np.maximum(-u, 0), atol=1e-7)
        np.testing.assert_array_equal(a, pid(obs, info))
    for _ in range(120):
        obs, _, _, _, info = env.step(static(obs, info))
    assert (info["target_pressure_pa"] < 0).any() and info["distance"] < 0.02


def test_pid_law_is_feedforward_plus_proportional_bend_error(arm):
    """u_k = clip(u*_k + Kp (u*_k - mean_n p_kn / p_max)) (Eq. 19: a segment's bend is
    c sum p_kn, so its mean pressure measures the bend)."""
    obs, info = arm.reset(seed=4)
    obs, _, _, _, info = arm.step(arm.action_space.sample() * 0 + 0.2)
    p_max = arm.unwrapped.config.p_max_pa
    u_star = info["target_pressure_pa"] / p_max
    bend = info["bladder_pressure_pa"].mean(axis=1) / p_max
    want = np.clip(u_star + 3.0 * (u_star - bend), 0.0, 1.0)
    np.testing.assert_allclose(ArmPID(arm, (3.0, 0.0, 0.0)).command(info), want, rtol=1e-12)


def test_mpc_chooses_at_least_the_pid_score(arm):
    """The PID's command is a candidate, so the MPC's choice scores at least as well over
    the horizon (a one-step policy improvement), and the plant is left untouched."""
    obs, info = arm.reset(seed=5)
    mpc = ArmMPC(arm, horizon=3, grid=3)
    before = arm.unwrapped.get_state()
    saved = (mpc.pid.integral.copy(), mpc.pid.last_error)
    u_pid = mpc.pid.command(info)
    mpc.pid.integral, mpc.pid.last_error = saved
    pid_score = mpc._score(before, u_pid, info)
    mpc.pid.integral, mpc.pid.last_error = saved
    action = mpc(obs, info)
    chosen = mpc._score(before, (action.astype(float) + 1.0) / 2.0, info)
    assert chosen >= pid_score - 1e-9
    after = arm.unwrapped.get_state()
    for key in ("obs", "elapsed", "inflow"):
        np.testing.assert_array_equal(after["core"]["arrays"][key], before["core"]["arrays"][key])
    assert len(mpc.step_ms) == 1
    mpc.close()


def test_make_policy_gives_the_arm_baselines(arm):
    assert isinstance(make_policy("pid", arm), ArmPID)
    assert isinstance(make_policy("static", arm), ArmStatic)
    with pytest.raises(ParameterError, match="kp"):
        ArmPID(arm, (-1.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="ArmReach"):
        env = gym.make("PneuGym/BendReach-v0")
        try:
            ArmPID(env)
        finally:
            env.close()


def test_inverse_kinematics_puts_the_steady_tip_on_the_target(arm):
    """solve_ik: the steady pose (Eq. 19 over every segment, nominal c) of its pressures
    has the tip on the target to 1e-6 L, for targets the env draws."""
    from pneugym.control.arm import arm_core, solve_ik

    core = arm_core(arm)
    for seed in range(6):
        _, info = arm.reset(seed=seed)
        u = solve_ik(core, info["target_m"])
        assert ((0.0 <= u) & (u <= 1.0)).all()
        tip = core.steady_tip((u * core.config.p_max_pa)[None, :])[0, :2]
        assert np.hypot(*(tip - info["target_m"])) / core.length_m < 1e-6


def test_pid_ik_is_made_by_name_and_refused_off_the_arm(arm):
    pid = make_policy("pid_ik", arm)
    assert isinstance(pid, ArmPID) and pid.inverse == "ik"
    env = gym.make("PneuGym/BendReach-v0")
    with pytest.raises(ParameterError, match="pid_ik"):
        make_policy("pid_ik", env)
    env.close()
