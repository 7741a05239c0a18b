"""The configuration file (docs/configuration.md) reaches every command that makes an env:
``--config FILE`` and nested ``--set section.field=value``; a setting a command takes is
applied, one it does not take is refused by name."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pneugym.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "models" / "fig4_actuator.toml"


def _six_bladders(tmp_path) -> Path:
    path = tmp_path / "six.toml"
    path.write_text("[actuator]\nn_bladders = 6\nyoungs = 5e6\n\n[env]\nobservation = \"end\"\n")
    return path


def test_rollout_takes_a_config_file_and_nested_sets(tmp_path, capsys):
    plot = tmp_path / "r.png"
    assert main(["rollout", "--policy", "static", "--steps", "2", "--config", str(_six_bladders(tmp_path)),
                 "--set", "actuator.r_bladder=8e-4", "--plot", str(plot)]) == 0
    assert "steps=2" in capsys.readouterr().out and plot.is_file()


def test_env_settings_of_config_and_set_reach_gym_make(tmp_path):
    import argparse

    import gymnasium as gym

    import pneugym  # noqa: F401
    from pneugym.commands._options import add_config_options
    from pneugym.commands.rollout import env_settings

    parser = argparse.ArgumentParser()
    add_config_options(parser)
    args = parser.parse_args(["--config", str(_six_bladders(tmp_path)), "--set", "actuator.r_bladder=8e-4",
                              "--set", "rtol=1e-4"])
    env = gym.make("PneuGym/BendReach-v0", **env_settings(args))
    cfg = env.unwrapped.config
    assert (cfg.actuator.n_bladders, cfg.actuator.youngs, cfg.actuator.r_bladder) == (6, 5e6, 8e-4)
    assert cfg.observation == "end" and cfg.rtol == 1e-4
    env.close()


def test_the_example_file_gives_the_default_env(tmp_path):
    import argparse

    from pneugym.commands._options import add_config_options
    from pneugym.commands.rollout import env_settings
    from pneugym.envs import PneuConfig
    from pneugym.envs.config import make_config

    parser = argparse.ArgumentParser()
    add_config_options(parser)
    assert make_config(**env_settings(parser.parse_args(["--config", str(EXAMPLE)]))) == PneuConfig()


@pytest.mark.parametrize("argv, words", [
    (["--config", "{tmp}/missing.toml"], "does not exist"),
    (["--set", "actuator.bladders=6"], "unknown setting 'bladders' (no such field in [actuator])"),
    (["--set", "actuator.n_bladders=0"], "n_bladders"),
    (["--set", "pump.x=1"], "unknown section [pump]"),
])
def test_bad_config_is_one_line_naming_the_field(tmp_path, capsys, argv, words):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(["rollout", "--policy", "static", "--steps", "1", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


def test_train_config_takes_an_env_file_and_nested_sets(tmp_path):
    from pneugym.training import load_config

    cfg_path = tmp_path / "c.json"
    cfg_path.write_text(json.dumps({"env_config": str(_six_bladders(tmp_path)),
                                    "env_kwargs": {"actuator": {"youngs": 7e6}}}))
    cfg = load_config(cfg_path, ["actuator.r_bladder=8e-4", "gas.viscosity=2e-5", "seed=3"])
    kwargs = cfg["env_kwargs"]
    # the config's own env_kwargs win over the file; --set wins over both
    assert kwargs["actuator"] == {"n_bladders": 6, "youngs": 7e6, "r_bladder": 8e-4}
    assert kwargs["gas"] == {"viscosity": 2e-5} and kwargs["observation"] == "end" and cfg["seed"] == 3


def test_evaluate_takes_a_config_file(tmp_path):
    out = tmp_path / "e.json"
    proc = subprocess.run([sys.executable, str(ROOT / "train" / "evaluate.py"), "--policy", "static",
                           "--episodes", "1", "--config", str(_six_bladders(tmp_path)),
                           "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(out.read_text())
    assert summary["policies"]["static"]["settings"]["actuator"]["n_bladders"] == 6


def test_evaluate_checks_its_outputs_before_the_episodes(tmp_path):
    """A bad --json path is one line before any episode runs."""
    (tmp_path / "file.txt").write_text("x")
    proc = subprocess.run([sys.executable, str(ROOT / "train" / "evaluate.py"), "--policy", "static",
                           "--episodes", "1", "--json", str(tmp_path / "file.txt" / "e.json")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "is a file, not a folder" in proc.stderr
    assert "return" not in proc.stdout  # no episode ran


def test_simulate_takes_a_config_file_and_flags_win(tmp_path):
    """Precedence: Fig. 4 defaults < --config < --set < an explicit flag."""
    js = tmp_path / "s.json"
    assert main(["simulate", "--times", "0.05", "--config", str(_six_bladders(tmp_path)),
                 "--set", "actuator.youngs=6e6", "--set", "gas.viscosity=2e-5", "--r-bladder", "9e-4",
                 "--json", str(js)]) == 0
    act = json.loads(js.read_text())["settings"]["actuator"]
    assert (act["n_bladders"], act["youngs"], act["r_bladder"]) == (6, 6e6, 9e-4)
    assert json.loads(js.read_text())["settings"]["gas"]["viscosity"] == 2e-5


def test_simulate_applies_the_solver_settings_of_a_file_and_of_set(tmp_path, capsys):
    """[env] rtol, cells_per_channel and fluid_model reach simulate (the example file's
    1e-3 and 2 cells), --set wins over the file, and a flag over both."""
    js = tmp_path / "s.json"
    assert main(["simulate", "--times", "0.05", "--config", str(EXAMPLE), "--json", str(js)]) == 0
    s = json.loads(js.read_text())["settings"]
    assert (s["solver"]["rtol"], s["grid"]["cells_per_channel"], s["grid"]["model"]) == (1e-3, 2, "resolved")
    capsys.readouterr()
    assert main(["simulate", "--times", "0.05", "--set", "rtol=1e-2", "--set", "env.fluid_model=longwave",
                 "--json", str(js)]) == 0
    s = json.loads(js.read_text())["settings"]
    assert (s["solver"]["rtol"], s["grid"]["model"]) == (1e-2, "longwave")
    assert capsys.readouterr().out.startswith("longwave:")
    assert main(["simulate", "--times", "0.05", "--set", "rtol=1e-2", "--rtol", "1e-5", "--json", str(js)]) == 0
    assert json.loads(js.read_text())["settings"]["solver"]["rtol"] == 1e-5


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--set", "mechanics=dynamic"], "--set env.mechanics: simulate does not use this setting"),
    (["simulate", "--set", "arm.actuation=antagonistic"], "--set arm.actuation: simulate does not use"),
    (["experiment", "valve", "--set", "p_max_pa=2e5"], "--set env.p_max_pa: experiment valve does not use"),
])
def test_a_set_item_a_command_would_ignore_is_refused_by_name(capsys, argv, words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


def test_experiment_valve_applies_the_compliance_of_set(tmp_path):
    """Eq. 19: the heading is c * (sum of bladder pressures), so doubling c doubles it."""
    headings = []
    for extra in ([], ["--set", "compliance_rad_per_pa=1.0471975511965977e-06"]):
        out = tmp_path / f"v{len(headings)}"
        assert main(["experiment", "valve", "--schedule", "supply:0.1", "--no-plots", "--out", str(out),
                     *extra]) == 0
        headings.append(json.loads((out / "valve.json").read_text())["summary"]["final_heading_deg"])
    assert headings[1] == pytest.approx(2 * headings[0], rel=1e-9)


def test_experiment_valve_takes_a_config_file(tmp_path):
    out = tmp_path / "v"
    assert main(["experiment", "valve", "--schedule", "supply:0.1", "--no-plots", "--out", str(out),
                 "--config", str(_six_bladders(tmp_path)), "--wall", "6e-6"]) == 0
    cfg = json.loads((out / "valve.json").read_text())["config"]
    assert cfg["bladders"] == 6 and cfg["youngs"] == 5e6 and cfg["wall"] == 6e-6


@pytest.mark.parametrize("item, words", [
    ("max_wall_s=abc", "max_wall_s must be a number >= 0 or null"),
    ("total_timesteps=1.5", "total_timesteps must be an integer >= 1"),
    ("num_envs=True", "num_envs must be an integer >= 1"),
])
def test_train_config_numbers_are_checked_naming_the_key(tmp_path, item, words):
    """A --set value of the wrong type is refused at load time, not deep inside training."""
    from pneugym.errors import ParameterError
    from pneugym.training import load_config

    cfg_path = tmp_path / "c.json"
    cfg_path.write_text("{}")
    with pytest.raises(ParameterError, match=re.escape(words)):
        load_config(cfg_path, [item])
    assert load_config(cfg_path, ["max_wall_s=null"])["max_wall_s"] is None
