"""``pneugym rollout``: defaults, video and plot files, saved models."""

import re

import gymnasium as gym
import pytest
from _envtools import BEND, VALVE

from pneugym.cli import main


def _summary(capsys):
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    return out[0]


def test_defaults_run_one_full_episode(capsys):
    assert main(["rollout"]) == 0
    line = _summary(capsys)
    assert line.startswith(f"{BEND} policy=bangbang seed=0 steps=120 ")
    final = float(re.search(r"final_distance=(\S+) L", line).group(1))
    assert final < 0.01  # bang-bang reaches the target within 1 % of the length
    assert re.search(r"return=-?\d+\.\d+", line)


def test_video_and_plot_are_written(tmp_path, capsys):
    video, plot = tmp_path / "out" / "r.gif", tmp_path / "out" / "r.png"
    assert main(["rollout", "--env", VALVE, "--policy", "constant", "--steps", "6",
                 "--video", str(video), "--plot", str(plot), "--set", "render_width=64",
                 "--set", "render_height=48"]) == 0
    line = _summary(capsys)
    assert "steps=6 " in line
    assert video.stat().st_size > 1000 and plot.stat().st_size > 10_000
    import imageio.v3 as iio

    frames = iio.imread(video, index=None)
    assert frames.shape[0] == 7 and frames.shape[1] == 48  # reset + 6 steps; panel beside


@pytest.mark.parametrize("env_id", ["PneuGym/ArmReach-v0", "PneuGym/Track-v0", "PneuGym/BendReachUncertain-v0"])
def test_every_task_rolls_out_with_video_and_plot(env_id, tmp_path, capsys):
    """Each registered task writes its video (the arm: all its bladders in the panel) and
    plot; the distance in mm is in the task's own length (the arm: the whole arm's)."""
    video, plot = tmp_path / "r.gif", tmp_path / "r.png"
    assert main(["rollout", "--env", env_id, "--policy", "pid", "--steps", "4", "--video", str(video),
                 "--plot", str(plot), "--set", "render_width=64", "--set", "render_height=48"]) == 0
    line = _summary(capsys)
    assert line.startswith(f"{env_id} policy=pid seed=0 steps=4 ")
    assert video.stat().st_size > 1000 and plot.stat().st_size > 10_000
    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    length = env.unwrapped._core.length_m if "Arm" in env_id else env.unwrapped.config.length_m
    final, mm = map(float, re.search(r"final_distance=(\S+) L \((\S+) mm\)", line).groups())
    assert mm == pytest.approx(final * length * 1e3, rel=2e-3)


def test_mp4_by_suffix(tmp_path, capsys):
    video = tmp_path / "r.mp4"
    assert main(["rollout", "--policy", "random", "--steps", "3", "--video", str(video),
                 "--set", "render_width=64", "--set", "render_height=48"]) == 0
    assert video.stat().st_size > 500


@pytest.mark.parametrize("argv,match", [
    (["--policy", "nope"], "policy must be one of"),
    (["--video", "x.avi"], "--video must end in"),
    (["--set", "fluid_model"], "KEY=VALUE"),
    (["--set", "p_max=3"], "unknown setting"),
    (["--env", "PneuGym/Nothing-v0"], "--env"),
    (["--steps", "0"], "--steps"),
])
def test_bad_arguments_exit_2_with_one_line(argv, match, capsys):
    assert main(["rollout", *argv]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err


def test_saved_models_load_by_trying_ppo_then_sac(tmp_path, capsys):
    import torch
    from stable_baselines3 import PPO, SAC

    torch.set_num_threads(1)
    env = gym.make(BEND, fluid_model="longwave")
    PPO("MlpPolicy", env, n_steps=64, device="cpu").save(tmp_path / "ppo")
    SAC("MlpPolicy", env, buffer_size=100, device="cpu").save(tmp_path / "sac.zip")
    env.close()
    for path, extra in ((tmp_path / "ppo.zip", []), (tmp_path / "sac.zip", []),
                        (tmp_path / "sac.zip", ["--algo", "sac"])):
        assert main(["rollout", "--policy", str(path), "--steps", "4", *extra,
                     "--set", "fluid_model='longwave'"]) == 0
        assert "steps=4 " in _summary(capsys)
    assert main(["rollout", "--policy", str(tmp_path / "sac.zip"), "--algo", "ppo",
                 "--steps", "2"]) == 2
    assert "could not load" in capsys.readouterr().err
