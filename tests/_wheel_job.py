"""Build this checkout's wheel, install it non-editable into a fresh venv and run the
checks of tests/test_wheel.py from a folder outside the clone; write what each printed.

    python tests/_wheel_job.py OUT_DIR      # OUT_DIR/report.json: {check: {rc, stdout, stderr}}

The test session starts this in the background as soon as it has collected the wheel tests
(tests/conftest.py), so the build, the install and numba's compile for the new install run
on the second core while the other tests run; the tests then read the report.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: what the wheel must hold beside the code (pneugym.resources)
SHIPPED = ("pneugym/data/models/chain.xml", "pneugym/data/models/fig4_actuator.toml",
           "pneugym/data/models/network_manifold.toml", "pneugym/data/agents/bendreach_ppo.zip",
           "pneugym/data/agents/bendreach_ppo.env.json", "pneugym/data/train_configs/smoke.json")

ENV_SCRIPT = """
import json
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


def _run(argv, cwd, env, timeout=900) -> dict:
    try:
        proc = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        return {"rc": "timeout", "stdout": str(exc.stdout or "")[-3000:], "stderr": str(exc.stderr or "")[-3000:]}
    return {"rc": proc.returncode, "stdout": proc.stdout[-3000:], "stderr": proc.stderr[-5000:]}


def build_and_install(tmp: Path) -> tuple[Path, dict]:
    """(venv python, report of the build): the wheel of a copy of the checkout, installed
    non-editable into a fresh venv whose dependencies are this environment's."""
    src = tmp / "src"  # build from a copy: the build leaves nothing in the checkout
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv", "__pycache__", "build", "*.egg-info", "out", "runs", ".hypothesis"))
    report = {"build": _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                             "-w", str(tmp / "dist"), str(src)], tmp, dict(os.environ))}
    wheel = next((tmp / "dist").glob("pneugym-*.whl"), None)
    if wheel is None:
        return None, report
    names = set(zipfile.ZipFile(wheel).namelist())
    report["missing"] = [n for n in SHIPPED if n not in names]
    report["stray"] = sorted(n for n in names if n.startswith(("tests/", "train/", "models/")))
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # the dependencies are this environment's; its editable pneugym is not seen: a path in a
    # .pth file is added to sys.path, but the .pth files inside it are not run
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    report["install"] = _run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q",
                              "--no-deps", "--no-index", str(wheel)], tmp, dict(os.environ))
    return python, report


def main(out_dir: str) -> int:
    tmp = Path(out_dir)
    python, report = build_and_install(tmp)
    if python is not None:
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
        env.update(MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), OMP_NUM_THREADS="1")
        user = tmp / "user"
        user.mkdir()
        pneugym = str(python.parent / "pneugym")
        report["envs"] = _run([str(python), "-c", ENV_SCRIPT], user, env)
        # the README's clone path works outside the clone too: it names the shipped file
        report["network"] = _run([pneugym, "simulate", "--network", "models/network_manifold.toml", "--backend",
                                  "reference", "--duration", "0.02", "--dt-out", "0.01", "--json", "net.json"],
                                 user, env)
        report["rollout"] = _run([pneugym, "rollout", "--policy", "bendreach_ppo", "--steps", "3", "--video",
                                  "v.mp4", "--plot", "v.png"], user, env)
        report["config"] = _run([pneugym, "simulate", "--config", "fig4_actuator.toml", "--times", "0.05",
                                 "--json", "f.json"], user, env)
        report["user_dir"] = str(user)
    (tmp / "report.json").write_text(json.dumps(report, indent=1))
    return 0


#: seconds the wheel tests wait for the background job (build, install, numba's compile)
WHEEL_JOB_TIMEOUT_S = 900


def session_report(config) -> dict:
    """The background wheel job's report, waiting for it (or running it here if the session
    did not start it)."""
    import tempfile

    job = getattr(config, "_pneugym_wheel_job", None)
    if job is None:
        out = Path(tempfile.mkdtemp(prefix="pneugym-wheel-"))
        subprocess.run([sys.executable, str(Path(__file__)), str(out)], check=True, timeout=WHEEL_JOB_TIMEOUT_S)
    else:
        proc, out = job
        proc.wait(timeout=WHEEL_JOB_TIMEOUT_S)
        assert proc.returncode == 0, f"the wheel job failed (exit {proc.returncode})"
    return json.loads((out / "report.json").read_text())


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
