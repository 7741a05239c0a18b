"""Registration of the ids, their defaults, and the manual's defaults table."""

import dataclasses
import importlib
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from _envtools import BEND, IDS, VALVE
from gymnasium.vector import AutoresetMode

import pneugym.envs
from pneugym.envs import BendReachEnv, BendReachVectorEnv, PneuConfig, ValveReachEnv, ValveReachVectorEnv
from pneugym.envs.config import DEFAULT_EPISODE_STEPS

ROOT = Path(__file__).resolve().parents[2]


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


def _child_env() -> dict:
    """The environment of a child interpreter that imports this checkout (PYTHONPATH on)."""
    paths = [str(ROOT)] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])
    return {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}


def _run_fresh(code: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter that sees this checkout."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=_child_env(), timeout=240)


def test_import_pneugym_alone_registers_the_ids_cheaply():
    """19.4: ``import pneugym`` registers every id, importing neither numba, MuJoCo nor the envs."""
    out = _run_fresh(
        "import sys, pneugym, gymnasium as gym\n"
        "print(sorted(i for i in gym.registry if i.startswith('PneuGym/')))\n"
        "print(sorted(m for m in ('numba', 'mujoco', 'pneugym.envs') if m in sys.modules))\n"
        "env = gym.make('PneuGym/BendReach-v0'); env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, env.spec.max_episode_steps)\n")
    assert out.returncode == 0, out.stderr
    ids, heavy, made = out.stdout.splitlines()
    assert ids == str(sorted(pneugym.ENV_IDS))  # every registered id
    assert heavy == "[]"
    assert made == "BendReachEnv 120"


FORKSERVER_SCRIPT = """
import gymnasium as gym
import pneugym  # noqa: F401 - the only pneugym import: the forkserver runs it as __mp_main__


def main():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([lambda: gym.make("PneuGym/ValveReach-v0")] * 2, start_method="forkserver")
    obs = venv.reset()
    venv.step([0, 1])
    venv.close()
    print(obs.shape)


if __name__ == "__main__":
    main()
"""


def test_subproc_vec_env_with_forkserver_and_only_import_pneugym(tmp_path):
    """19.4: SB3's SubprocVecEnv (forkserver start) in a script that imports only ``pneugym``:
    the workers see what the forkserver's run of the script registered."""
    pytest.importorskip("stable_baselines3")
    script = tmp_path / "train_forkserver.py"
    script.write_text(FORKSERVER_SCRIPT)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         env=_child_env(), timeout=240)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(2, 16)"


def test_module_prefixed_id_needs_no_import_at_all():
    """Gymnasium's ``module:id`` form imports pneugym itself (for workers that import nothing)."""
    out = _run_fresh("import gymnasium as gym\n"
                     "env = gym.make('pneugym:PneuGym/BendReach-v0'); env.reset(seed=0); print('ok')")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
