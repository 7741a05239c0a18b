"""Frames on demand only; "human" refuses cleanly without a display."""

import gymnasium as gym
import numpy as np
import pytest
from _envtools import BEND, SMALL_FRAMES, VALVE

from pneugym.envs import BendReachEnv, DisplayError, ValveReachEnv
from pneugym.envs.core import project_to_pixels


def test_no_mujoco_scene_without_frames_in_kinematic_mode():
    env = BendReachEnv(render_mode="rgb_array", **SMALL_FRAMES)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.ones(1, np.float32))
    assert env.core.scenes is None and env.core._view is None and not env.core.has_renderer
    env.render()
    assert env.core.has_renderer
    env.close()
    assert not env.core.has_renderer


@pytest.mark.parametrize("env_id,settings", [(BEND, {}), (VALVE, {"mechanics": "dynamic"})])
def test_rgb_array_frame_is_not_blank_and_bends(env_id, settings):
    env = gym.make(env_id, render_mode="rgb_array", **SMALL_FRAMES, **settings)
    env.reset(seed=1)
    straight = env.render()
    assert straight.shape == (64, 96, 3) and straight.dtype == np.uint8
    assert straight.std() > 10 and len(np.unique(straight.reshape(-1, 3), axis=0)) > 30
    action = np.ones(1, np.float32) if env_id == BEND else 0
    for _ in range(30):
        env.step(action)
    bent = env.render()
    assert np.abs(bent.astype(int) - straight).sum(axis=2).astype(bool).sum() > 30
    env.close()


def test_target_ring_is_drawn_where_the_target_projects():
    env = BendReachEnv(render_mode="rgb_array", render_width=240, render_height=240)
    _, info = env.reset(seed=2)
    frame = env.render().astype(int)
    red = (frame[..., 0] > 180) & (frame[..., 1] < 80) & (frame[..., 2] < 80)
    rows, cols = np.nonzero(red)
    col, row = project_to_pixels(info["target_m"], env.config.length_m, "bend", 240, 240)
    assert red.sum() > 10
    assert abs(cols.mean() - col) < 1.5 and abs(rows.mean() - row) < 1.5
    env.close()


def test_vector_render_returns_one_frame_per_environment():
    venv = gym.make_vec(BEND, num_envs=3, render_mode="rgb_array", **SMALL_FRAMES)
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 3 and all(f.shape == (64, 96, 3) for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # different targets
    venv.close()


def test_render_without_mode_warns_and_returns_none(recwarn):
    env = BendReachEnv()
    env.reset(seed=0)
    assert env.render() is None
    assert any("render_mode" in str(w.message) for w in recwarn)


@pytest.mark.parametrize("cls", [BendReachEnv, ValveReachEnv])
def test_human_mode_without_display_is_made_and_fails_clearly_at_its_first_frame(cls, monkeypatch):
    """Gymnasium's check_env makes an env of every declared render mode: "human" must be
    made on a headless machine; its first frame (render, or reset in that mode) says why not."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = cls(render_mode="human")
    with pytest.raises(DisplayError, match="needs a display.*skip_render_check=True"):
        env.reset(seed=0)
    with pytest.raises(DisplayError, match="needs a display"):
        env.render()
    env.close()
    made = gym.make(BEND, render_mode="human")
    with pytest.raises(DisplayError, match="needs a display"):
        made.reset(seed=0)
    made.close()
    with pytest.raises(ValueError, match="render_mode"):  # vector: frames only
        gym.make_vec(BEND, num_envs=2, render_mode="human")


def test_gymnasium_check_env_runs_headless_up_to_the_human_frame(monkeypatch):
    """The default check_env (render checks included) gets through every other check and
    fails only at the human mode's frame, with the DisplayError that says what to do."""
    from gymnasium.utils.env_checker import check_env

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = gym.make(BEND, render_mode="rgb_array")
    with pytest.raises(DisplayError, match="skip_render_check=True"):
        check_env(env.unwrapped)
    check_env(env.unwrapped, skip_render_check=True)


UNCLOSED_SCRIPT = """
import gymnasium as gym, pneugym
env = gym.make("PneuGym/BendReach-v0", render_mode="rgb_array", render_width=32, render_height=32)
env.reset(seed=0)
print(env.render().shape)
"""


@pytest.mark.parametrize("backend", ["osmesa", "egl"])
def test_an_unclosed_env_exits_with_a_clean_stderr(backend):
    """19.10: a GL context left to Renderer.__del__ at exit printed 'Exception ignored'
    (osmesa); the renderers are now closed at exit, before the interpreter's teardown."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "MUJOCO_GL": backend,
           "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", UNCLOSED_SCRIPT], capture_output=True, text=True,
                         env=env, timeout=120, check=False)
    if out.returncode != 0 and "OpenGL context" in out.stderr:
        pytest.skip(f"no {backend} GL backend here")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(32, 32, 3)"
    assert out.stderr.strip() == ""
