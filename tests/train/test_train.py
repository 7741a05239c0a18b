"""train/: the smoke config trains, saves and loads; evaluation writes JSON; baselines behave."""

import json
import math
import re
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import pneugym.envs  # noqa: F401
from pneugym.control.pid import PIDPolicy
from pneugym.control.policies import SCRIPTED
from pneugym.control.valves import VALVE_POLICIES
from pneugym.errors import ParameterError
from pneugym.sb3 import load_model_policy, make_policy
from pneugym.sb3 import normalization_path as vecnormalize_path

TRAIN_DIR = Path(__file__).resolve().parents[2] / "train"
if str(TRAIN_DIR) not in sys.path:  # train/ is scripts, not a package
    sys.path.insert(0, str(TRAIN_DIR))

BEND, VALVE = "PneuGym/BendReach-v0", "PneuGym/ValveReach-v0"
SMOKE = TRAIN_DIR / "configs" / "smoke.json"


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def _smoke_cfg(tmp_path, **changes):
    from pneugym.training import load_config

    cfg = load_config(SMOKE)
    cfg.update(log_dir=str(tmp_path / "run"), output=str(tmp_path / "model.zip"), **changes)
    return cfg


def test_every_config_loads():
    from pneugym.training import load_config, output_path

    for path in sorted((TRAIN_DIR / "configs").glob("*.json")):
        cfg = load_config(path)
        assert cfg["algo"] in ("ppo", "sac") and output_path(cfg).suffix == ".zip", path


def test_smoke_training_saves_a_model_that_loads_and_acts(tmp_path):
    from pneugym.training import train

    summary = train(_smoke_cfg(tmp_path))
    assert summary["timesteps"] >= 512
    assert (tmp_path / "model.zip").is_file() and (tmp_path / "model.env.json").is_file()
    assert (tmp_path / "run" / "eval.csv").is_file() and (tmp_path / "run" / "monitor.csv").is_file()
    assert list((tmp_path / "run" / "checkpoints").glob("*.zip"))
    assert list((tmp_path / "run" / "tb").rglob("events.out.tfevents*"))
    env = gym.make(BEND, fluid_model="longwave")
    policy = make_policy(str(tmp_path / "model.zip"), env)
    obs, info = env.reset(seed=0)
    policy.reset(0)
    action = policy(obs, info)
    assert env.action_space.shape == np.shape(action) and np.isfinite(action).all()
    env.close()


def test_smoke_training_with_vecnormalize_saves_and_applies_the_statistics(tmp_path):
    from pneugym.training import train

    train(_smoke_cfg(tmp_path, vecnormalize={"norm_obs": True, "norm_reward": True},
                     total_timesteps=256, eval_freq=0, checkpoint_freq=128))
    model = tmp_path / "model.zip"
    assert vecnormalize_path(model).is_file()
    # statistics are JSON everywhere (models are shared files; a pickle would run code)
    assert vecnormalize_path(model).suffix == ".json" and not list(tmp_path.rglob("*.pkl"))
    assert list((tmp_path / "run" / "checkpoints").glob("model_*_steps.vecnormalize.json"))
    policy = load_model_policy(model)
    assert policy.obs_rms is not None
    obs = np.zeros(16, np.float32)
    assert not np.allclose(policy.normalize(obs), obs)


def test_an_empty_vecnormalize_table_is_vecnormalize_with_its_defaults(tmp_path):
    """{} is not 'off' (null is): the run normalises and saves its statistics."""
    from pneugym.training import load_config, train

    cfg = load_config(SMOKE, ["vecnormalize={}", f"log_dir={str(tmp_path / 'run')!r}",
                              f"output={str(tmp_path / 'model.zip')!r}", "total_timesteps=128",
                              "eval_freq=0", "checkpoint_freq=0"])
    assert cfg["vecnormalize"] == {}
    train(cfg)
    stats = json.loads(vecnormalize_path(tmp_path / "model.zip").read_text())
    assert stats["norm_obs"] and stats["norm_reward"]  # VecNormalize's defaults


def test_pneugym_train_refuses_to_overwrite_a_shipped_agent_without_force(capsys):
    """The shipped configs write the shipped agents: a rerun must say so before training."""
    from pneugym.cli import main

    assert main(["train", "--config", "bendreach_ppo"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is a shipped agent; pass --force" in err


def test_pneugym_train_trains_from_a_shipped_config_by_name(tmp_path, capsys):
    from pneugym.cli import main

    assert main(["train", "--config", "smoke", "--set", f"log_dir={str(tmp_path / 'run')!r}",
                 "--set", "total_timesteps=64", "--set", "eval_freq=0", "--set", "checkpoint_freq=0",
                 "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["output"] == str(tmp_path / "run" / "model.zip") and summary["timesteps"] >= 64
    assert (tmp_path / "run" / "model.env.json").is_file()


ZOO = """
PneuGym/BendReach-v0:
  n_envs: 4
  n_timesteps: !!float 64
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  n_steps: 16
  batch_size: 32
  learning_rate: lin_3e-4
  frame_stack: 2
  policy_kwargs: "dict(net_arch=[16, 16], log_std_init=-1)"
PneuGym/Track-v0:
  n_envs: 2
"""


def test_an_rl_zoo_hyperparameter_file_trains_like_the_json_config(tmp_path):
    """RL Zoo's ppo.yml: the table of the chosen env id, renamed keys, lin_ schedules,
    normalize and policy_kwargs read as literals (nothing run), frame_stack to the env."""
    from pneugym.training import load_config, train

    zoo = tmp_path / "ppo.yml"
    zoo.write_text(ZOO)
    cfg = load_config(zoo, ["env_id=PneuGym/BendReach-v0", f"log_dir={str(tmp_path / 'run')!r}",
                            "eval_freq=0", "checkpoint_freq=0", "progress_bar=False"])
    assert (cfg["algo"], cfg["num_envs"], cfg["total_timesteps"]) == ("ppo", 4, 64)
    assert cfg["algo_kwargs"] == {"n_steps": 16, "batch_size": 32, "learning_rate": "linear:3e-4"}
    assert cfg["vecnormalize"] == {"norm_obs": True, "norm_reward": False}
    assert cfg["policy_kwargs"] == {"net_arch": [16, 16], "log_std_init": -1}
    assert cfg["env_kwargs"] == {"frame_stack": 2}
    summary = train(cfg)
    assert summary["timesteps"] >= 64 and vecnormalize_path(tmp_path / "run" / "model.zip").is_file()


@pytest.mark.parametrize("text, words", [
    (ZOO, "it has tables for PneuGym/BendReach-v0, PneuGym/Track-v0; pick one with --set env_id=ID"),
    ("PneuGym/BendReach-v0:\n  env_wrapper: sb3_contrib.Foo\n", "env_wrapper: pneugym has no equivalent"),
    ("PneuGym/BendReach-v0:\n  policy_kwargs: \"dict(activation_fn=nn.ReLU)\"\n", "classes such as nn.ReLU"),
    ("PneuGym/BendReach-v0:\n  clip_range: lin_0.2\n", "a linear schedule is read for learning_rate only"),
    ("PneuGym/BendReach-v0:\n  n_timesteps: 1.5\n", "must be a whole number of steps"),
    ("[1, 2", "not a readable YAML file"),
])
def test_a_bad_zoo_file_is_refused_naming_the_key(tmp_path, text, words):
    from pneugym.training import load_config

    zoo = tmp_path / "ppo.yml"
    zoo.write_text(text)
    with pytest.raises(ParameterError, match=re.escape(words)):
        load_config(zoo)


def test_evaluate_writes_valid_json_for_scripted_and_saved_policies(tmp_path):
    from evaluate import main

    from pneugym.training import train

    train(_smoke_cfg(tmp_path, total_timesteps=256, eval_freq=0, checkpoint_freq=0))
    out = tmp_path / "eval.json"
    assert main(["--policy", "static", "--policy", "pid", "--policy", str(tmp_path / "model.zip"),
                 "--episodes", "2", "--seed", "0", "--json", str(out), "--plot",
                 str(tmp_path / "eval.png")]) == 0
    data = json.loads(out.read_text())  # allow_nan=False on writing: strict JSON
    assert set(data["policies"]) == {"static", "pid", "model"}
    for summary in data["policies"].values():
        assert summary["episodes"] == 2 and len(summary["per_episode"]) == 2
        assert math.isfinite(summary["return_mean"]) and summary["return_mean"] < 0
        assert 0.0 <= summary["unsettled_fraction"] <= 1.0
    # the model's env settings (longwave, 16 steps) came from model.env.json
    assert data["policies"]["model"]["settings"] == {"fluid_model": "longwave"}
    assert (tmp_path / "eval.png").is_file()


def test_settle_time_is_the_start_of_the_last_run_inside_the_band():
    from evaluate import settle_time

    t = np.arange(6) * 0.5
    assert settle_time([0.1, 0.05, 0.01, 0.03, 0.01, 0.01], t) == pytest.approx(2.0)
    assert settle_time([0.01] * 6, t) == 0.0
    assert settle_time([0.1, 0.01, 0.01, 0.01, 0.01, 0.05], t) == math.inf


def test_the_static_inverse_reaches_the_target_pressure_eventually():
    env = gym.make(BEND, fluid_model="longwave", max_episode_steps=300)  # 15 s
    policy = make_policy("static", env)
    obs, info = env.reset(seed=4)
    policy.reset(4)
    target = info["target_pressure_pa"]
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        assert info["inlet_pressure_pa"] == pytest.approx(target)
        done = terminated or truncated
    assert np.allclose(info["bladder_pressure_pa"], target, atol=0.01 * 1e5)
    assert info["distance"] < 0.01
    env.close()


@pytest.mark.parametrize("gains", [None, (100.0, 50.0, 5.0), (0.0, 0.0, 0.0)])
def test_pid_output_stays_in_the_action_space(gains):
    env = gym.make(BEND, fluid_model="longwave", max_episode_steps=40)
    policy = PIDPolicy(env, gains)
    for seed in (0, 1):
        obs, info = env.reset(seed=seed)
        policy.reset(seed)
        done = False
        while not done:
            action = policy(obs, info)
            assert env.action_space.contains(action)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
    env.close()


@pytest.mark.parametrize("env_id", [BEND, VALVE])
@pytest.mark.parametrize("name", SCRIPTED)
def test_every_baseline_runs(env_id, name):
    env = gym.make(env_id, fluid_model="longwave", max_episode_steps=10)
    if name in ("mpc", "mpc_estimated", "identify") and env_id == VALVE:  # regulator commands only
        with pytest.raises(ParameterError, match="regulator"):
            make_policy(name, env)
        return
    if name in VALVE_POLICIES:  # a valve Robot-v0's (tests/control/test_valve_baselines.py)
        with pytest.raises(ParameterError, match="Robot-v0"):
            make_policy(name, env)
        return
    if name == "pid_ik":  # ArmReach's (tests/test_control_arm.py): refused here, by name
        with pytest.raises(ParameterError, match="pid_ik"):
            make_policy(name, env)
        return
    policy = make_policy(name, env)
    obs, info = env.reset(seed=0)
    policy.reset(0)
    for _ in range(10):
        action = policy(obs, info)
        assert env.action_space.contains(action if env_id == BEND else int(action))
        obs, *_, info = env.step(action)
    env.close()


def test_bangbang_overdrives_then_holds_the_static_pressure():
    env = gym.make(BEND, fluid_model="longwave")
    policy = make_policy("bangbang", env)
    obs, info = env.reset(seed=2)
    policy.reset(2)
    actions = []
    for _ in range(60):
        actions.append(float(policy(obs, info)[0]))
        obs, *_, info = env.step(actions[-1])
    static = 2 * info["target_pressure_pa"] / 1e5 - 1
    assert actions[0] == 1.0 and actions[-1] == pytest.approx(static, abs=1e-6)
    env.close()


def test_the_shipped_default_agent_beats_the_static_inverse():
    from evaluate import run_episodes, summarize

    model = TRAIN_DIR / "models" / "bendreach_ppo.zip"
    assert model.is_file() and model.stat().st_size < 5e6
    env = gym.make(BEND)
    results = {}
    for name in ("static", str(model)):
        results[name] = summarize(run_episodes(env, make_policy(name, env), 10, 0), 6.0)
    env.close()
    agent, static = results[str(model)], results["static"]
    assert agent["unsettled_fraction"] == 0.0
    assert agent["settle_time_median_s"] < 0.5 * static["settle_time_median_s"]
    assert agent["return_mean"] > static["return_mean"]


def test_a_malformed_config_is_one_line_naming_it(tmp_path, capsys):
    from pneugym.cli import main

    bad = tmp_path / "bad.json"
    bad.write_text('{"algo": ')
    assert main(["train", "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--config" in err and "not valid JSON" in err


def test_an_algorithm_that_does_not_fit_the_action_space_is_refused_before_training(tmp_path):
    from pneugym.training import train

    with pytest.raises(ParameterError, match="algo=dqn needs a Discrete action space"):
        train(_smoke_cfg(tmp_path, algo="dqn"))
    assert not (tmp_path / "model.zip").exists()


def test_dqn_trains_on_valvereach_and_loading_needs_no_guessing(tmp_path):
    """The algorithm and env are recorded beside the model: evaluate.py, given only the
    model, loads it as DQN and runs it on ValveReach with the recorded settings."""
    from evaluate import main

    from pneugym.sb3 import read_model_record
    from pneugym.training import train

    train(_smoke_cfg(tmp_path, algo="dqn", env_id=VALVE, total_timesteps=128, eval_freq=0,
                     checkpoint_freq=0, algo_kwargs={"learning_starts": 32, "batch_size": 16}))
    model = tmp_path / "model.zip"
    record = read_model_record(model)
    assert (record.algo, record.env_id, record.env_kwargs) == ("dqn", VALVE, {"fluid_model": "longwave"})
    assert type(load_model_policy(model).model).__name__ == "DQN"
    out = tmp_path / "eval.json"
    assert main(["--policy", str(model), "--episodes", "1", "--json", str(out)]) == 0
    data = json.loads(out.read_text())["policies"]["model"]
    assert data["env"] == VALVE and data["settings"] == {"fluid_model": "longwave"}


@pytest.mark.parametrize("argv, match", [
    (["--policy", "missing.zip"], "'missing.zip' is none of these"),
    (["--policy", ""], "policy must be one of"),
    (["--policy", "static", "--episodes", "0"], "--episodes must be an integer >= 1"),
    (["--policy", "static", "--env", "CartPole-v1"], "--env must be one of"),
    (["--policy", str(TRAIN_DIR / "models" / "valvereach_ppo.zip"), "--env", BEND], "is not the env"),
])
def test_evaluate_bad_input_is_one_line_naming_the_parameter(capsys, argv, match):
    from evaluate import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGINT"])
def test_a_signal_stops_training_and_still_writes_the_model(tmp_path, signame):
    """An interrupted or killed run loses no finished work: SIGTERM or Ctrl-C stops after the
    current step, and the model, its record and the summary are written; the exit status is
    128 + the signal (143, 130), so a scheduler sees a preempted run as not finished."""
    import os
    import signal
    import subprocess
    import time

    cfg = json.loads(SMOKE.read_text())
    cfg.update(total_timesteps=10**8, log_dir=str(tmp_path / "run"), output=str(tmp_path / "model.zip"),
               checkpoint_freq=0)
    config = tmp_path / "long.json"
    config.write_text(json.dumps(cfg))
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, str(TRAIN_DIR / "train.py"), "--config", str(config)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=TRAIN_DIR.parent)
    try:
        deadline = time.time() + 240
        while not (tmp_path / "run" / "eval.csv").is_file():  # the first evaluation: it trains
            assert proc.poll() is None and time.time() < deadline, proc.communicate()
            time.sleep(0.2)
        proc.send_signal(getattr(signal, signame))
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 128 + getattr(signal, signame), err
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["stopped_by_signal"] == signame and summary["timesteps"] < 10**8
    assert (tmp_path / "model.zip").is_file() and (tmp_path / "model.env.json").is_file()
