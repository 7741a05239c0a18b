"""The wheel works outside the clone: a user who installs pneugym from a built wheel (not
editable) can render every env id, run dynamic mechanics, simulate a shipped network and roll
out a shipped agent, with every file the package needs inside the wheel."""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: what the wheel must hold beside the code (pneugym.resources)
SHIPPED = ("pneugym/data/models/chain.xml", "pneugym/data/models/fig4_actuator.toml",
           "pneugym/data/models/network_manifold.toml", "pneugym/data/agents/bendreach_ppo.zip",
           "pneugym/data/agents/bendreach_ppo.env.json", "pneugym/data/train_configs/smoke.json")

ENV_SCRIPT = """
import json, sys
import gymnasium as gym
import numpy as np
import pneugym

assert "site-packages" in pneugym.__file__, pneugym.__file__
frames = {}
for env_id in sorted(i for i in gym.registry if i.startswith("PneuGym/")):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.std() > 0, env_id
    frames[env_id] = list(frame.shape)
    env.close()
env = gym.make("PneuGym/BendReach-v0", mechanics="dynamic", render_mode="rgb_array")
env.reset(seed=0)
for _ in range(3):
    obs, reward, *_ = env.step(np.ones(1, np.float32))
assert np.isfinite(reward) and env.render().shape[2] == 3
assert env.unwrapped.model.nbody > 1
print(json.dumps(frames))
"""


def _run(argv, cwd, env, timeout=600):
    proc = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{argv}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    return proc


@pytest.fixture(scope="module")
def wheel_env(tmp_path_factory):
    """(venv python, environment, an empty folder outside the clone) with the wheel of this
    checkout installed non-editable; the dependencies come from the test's own environment."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"  # build from a copy: the build leaves nothing in the checkout
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv", "__pycache__", "build", "*.egg-info", "out", "runs", ".hypothesis"))
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
          str(tmp / "dist"), str(src)], tmp, dict(os.environ))
    wheel = next((tmp / "dist").glob("pneugym-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    assert not [n for n in SHIPPED if n not in names], "files missing from the wheel"
    assert not [n for n in names if n.startswith(("tests/", "train/", "models/"))]
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # the dependencies are this environment's; its editable pneugym is not seen: a path in a
    # .pth file is added to sys.path, but the .pth files inside it are not run
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
          "--no-index", str(wheel)], tmp, dict(os.environ))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), OMP_NUM_THREADS="1")
    outside = tmp / "user"
    outside.mkdir()
    return python, env, outside


def test_an_installed_wheel_renders_every_id_and_runs_dynamic_mechanics(wheel_env):
    python, env, outside = wheel_env
    frames = json.loads(_run([str(python), "-c", ENV_SCRIPT], outside, env).stdout.strip().splitlines()[-1])
    assert len(frames) >= 5


def test_an_installed_wheel_simulates_a_shipped_network_and_rolls_out_a_shipped_agent(wheel_env):
    python, env, outside = wheel_env
    pneugym = str(python.parent / "pneugym")
    # the README's clone path works outside the clone too: it names the shipped file
    _run([pneugym, "simulate", "--network", "models/network_manifold.toml", "--backend", "reference",
          "--duration", "0.02", "--dt-out", "0.01", "--json", "net.json"], outside, env)
    assert json.loads((outside / "net.json").read_text())["kind"]
    proc = _run([pneugym, "rollout", "--policy", "bendreach_ppo", "--steps", "3", "--video", "v.mp4",
                 "--plot", "v.png"], outside, env)
    assert "PneuGym/BendReach-v0" in proc.stdout
    assert (outside / "v.mp4").stat().st_size > 0 and (outside / "v.png").stat().st_size > 0
    _run([pneugym, "simulate", "--config", "fig4_actuator.toml", "--times", "0.05", "--json", "f.json"],
         outside, env)
