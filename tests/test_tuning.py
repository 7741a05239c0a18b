"""The tuning protocol (pneugym.control.tuning), the PID's derivative filter and the
identify-then-act baseline (pneugym.control.identify)."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import pneugym.envs  # noqa: F401
from pneugym.cli import main
from pneugym.control.identify import IdentifyThenAct
from pneugym.control.pid import PIDFeedForward, PIDPolicy
from pneugym.control.policies import make_policy
from pneugym.control.tuning import BOUNDS, build, mean_return, space, tune
from pneugym.errors import ParameterError
from pneugym.seeds import TEST, TUNING, VALIDATION

BEND = "PneuGym/BendReach-v0"
UNCERTAIN = "PneuGym/BendReachUncertain-v0"
TRACK = "PneuGym/Track-v0"


def _short(env_id, steps=30):
    return gym.make(env_id, max_episode_steps=steps)


def test_tuner_spends_its_budget_inside_the_box_and_keeps_the_best():
    env = _short(BEND)
    result = tune(env, "pid", evaluations=7, episodes=2, starts=2)
    assert result["evaluations"] == len(result["history"]) == 7
    for row in result["history"]:
        for name in result["parameters"]:
            low, high, _ = BOUNDS[name]
            assert low <= row[name] <= high
    assert result["best"]["return_mean"] == max(r["return_mean"] for r in result["history"])
    assert result["best"]["return_mean"] >= result["start"]["return_mean"]
    env.close()


def test_tuning_resets_only_tuning_seeds():
    env = _short(UNCERTAIN, 10)
    seen = []
    reset = env.reset

    def spy(*, seed=None, options=None):
        seen.append(seed)
        return reset(seed=seed, options=options)

    env.reset = spy
    tune(env, "identify", evaluations=3, episodes=3, starts=1)
    assert seen and all(TUNING.start <= s < TUNING.stop for s in seen)
    for other in (TEST, VALIDATION):
        assert not any(other.start <= s < other.stop for s in seen)
    env.close()


@pytest.mark.parametrize("env_id, policy, cls", [
    (UNCERTAIN, "identify", IdentifyThenAct), (UNCERTAIN, "pid", PIDFeedForward),
    (TRACK, "pid", PIDFeedForward), (BEND, "pid", PIDPolicy), ("PneuGym/ValveReach-v0", "pid", PIDPolicy)])
def test_tuner_scores_the_policy_make_policy_gives(env_id, policy, cls):
    env = gym.make(env_id)
    sp = space(env, policy)
    assert type(build(env, sp, dict(zip(sp.names, sp.start)))) is cls
    assert type(make_policy(policy, env)) is cls
    env.close()


def test_search_space_has_the_lead_only_where_the_target_moves():
    assert "lead" in space(gym.make(TRACK), "pid").names
    assert "lead" not in space(gym.make(UNCERTAIN), "pid").names
    assert space(gym.make(UNCERTAIN), "identify").names == ("share", "kp", "ki")
    assert space(gym.make("PneuGym/ValveReach-v0"), "pid").names == ("kp", "ki", "kd", "band")
    with pytest.raises(ParameterError, match="policy"):
        space(gym.make(TRACK), "lqr")


def _commands(env, gains, seed=7, steps=20):
    pid = PIDFeedForward(env, gains)
    obs, info = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        out.append(pid.command(info))
        obs, *_, info = env.step(np.array([2.0 * out[-1] - 1.0], np.float32))
    return out, pid


def test_unfiltered_derivative_is_the_difference_quotient_of_before():
    env = gym.make(TRACK)
    four, _ = _commands(env, (4.0, 0.0, 0.05, 0.25))
    five, _ = _commands(env, (4.0, 0.0, 0.05, 0.25, 0.0))
    assert four == five
    env.close()


def test_derivative_filter_is_first_order_backward_euler():
    env = gym.make(TRACK)
    pid = PIDFeedForward(env, (0.0, 0.0, 1.0, 0.0, 0.1))
    _, info = env.reset(seed=3)
    dt, tau = pid.dt, 0.1
    pid.command(info)
    e0 = pid.last_error
    stepped = {**info, "tip_heading_rad": info["tip_heading_rad"] - 0.01}  # a step in the error
    pid.command(stepped)
    jump = pid.last_error - e0
    assert pid.deriv == pytest.approx(jump / (tau + dt))
    first = pid.deriv
    pid.command(stepped)  # the error holds: the filtered derivative decays by tau / (tau + dt)
    assert pid.deriv == pytest.approx(first * tau / (tau + dt))
    with pytest.raises(ParameterError, match="tau_d"):
        PIDFeedForward(env, (1.0, 0.0, 0.0, 0.0, -0.1))
    with pytest.raises(ParameterError, match="gains"):
        PIDFeedForward(env, (1.0, 0.0))
    env.close()


def test_identify_reads_the_compliance_factor_from_the_first_fill_step():
    env = gym.make(UNCERTAIN)
    policy = make_policy("identify", env)
    assert isinstance(policy, IdentifyThenAct)
    for seed in (TUNING.start, TUNING.start + 1):
        obs, info = env.reset(seed=seed)
        policy.reset(seed)
        for _ in range(2):
            obs, *_, info = env.step(policy(obs, info))
        assert policy.factor == pytest.approx(info["domain_factors"][3], rel=1e-9)
    env.close()


def test_identify_never_reads_the_episode_compliance_or_target_pressure():
    env = gym.make(UNCERTAIN, max_episode_steps=40)
    a, b = IdentifyThenAct(env), IdentifyThenAct(env)
    obs, info = env.reset(seed=TUNING.start + 2)
    for _ in range(40):
        hidden = {**info, "target_pressure_pa": math.nan, "target_gas_mass_pa_m3": math.nan,
                  "domain_factors": np.full(4, math.nan), "bladder_pressure_pa": math.nan}
        action = a(obs, info)
        np.testing.assert_array_equal(action, b(obs, hidden))
        obs, *_, info = env.step(action)
    env.close()


def test_identify_beats_the_nominal_pid_on_tuning_episodes():
    env = gym.make(UNCERTAIN)
    seeds = TUNING.seeds(4)
    assert mean_return(env, make_policy("identify", env), seeds) > mean_return(env, make_policy("pid", env), seeds)
    env.close()


def test_identify_refuses_what_its_model_does_not_cover():
    with pytest.raises(ParameterError, match="bend|BendReach"):
        IdentifyThenAct(gym.make(TRACK))
    with pytest.raises(ParameterError, match="randomize_pi_e"):
        IdentifyThenAct(gym.make(UNCERTAIN, randomize_pi_e=(0.8, 1.2)))
    with pytest.raises(ParameterError, match="share"):
        IdentifyThenAct(gym.make(UNCERTAIN), (3.0, 1.0, 0.0))


def test_baselines_tune_command_writes_the_run(tmp_path, capsys):
    out = tmp_path / "tune.json"
    assert main(["baselines", "tune", "--env", BEND, "--evaluations", "2", "--episodes", "1",
                 "--starts", "1", "--quiet", "--json", str(out)]) == 0
    run = json.loads(out.read_text())
    assert run["env"] == BEND and run["evaluations"] == 2 and run["seeds"] == [TUNING.start] * 2
    assert main(["baselines", "tune", "--env", BEND, "--policy", "lqr"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "policy" in err[0]


def test_baselines_tune_takes_a_valve_robot_by_the_same_protocol(tmp_path, capsys):
    """One command for every baseline: a valve-driven Robot-v0's relay is tuned by
    ``pneugym baselines tune --robot`` on the tuning episodes, and a missing or misplaced
    --robot is one line naming it."""
    out = tmp_path / "relay.json"
    assert main(["baselines", "tune", "--env", "PneuGym/Robot-v0", "--robot", "robot_tank_arm.toml",
                 "--policy", "relay", "--evaluations", "2", "--episodes", "1", "--starts", "1", "--quiet",
                 "--json", str(out)]) == 0
    run = json.loads(out.read_text())
    assert run["policy"] == "relay" and run["evaluations"] == 2 and run["env"] == "PneuGym/Robot-v0"
    capsys.readouterr()
    assert main(["baselines", "tune", "--env", "PneuGym/Robot-v0", "--policy", "relay"]) == 2
    assert main(["baselines", "tune", "--env", BEND, "--robot", "robot_tank_arm.toml"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("--robot" in line for line in err)
