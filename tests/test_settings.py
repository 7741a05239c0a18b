"""The configuration file (TOML), --set overrides and dict actuators/gases."""

import dataclasses
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pneugym  # noqa: F401 - registers the ids
from pneugym.envs import PneuConfig, settings
from pneugym.errors import ParameterError
from pneugym.fluid import BladderActuator, Gas

EXAMPLE = Path(__file__).resolve().parents[1] / "models" / "fig4_actuator.toml"


def test_the_shipped_example_is_exactly_the_defaults_and_lists_every_field():
    """models/fig4_actuator.toml documents every field, each at its default."""
    loaded = settings.load_settings(EXAMPLE)
    assert settings.config_from_settings(loaded) == PneuConfig() == PneuConfig.from_file(EXAMPLE)
    for section in settings.CONFIG_SECTIONS:
        assert tuple(loaded[section]) == settings.section_fields(section), section
    assert loaded == settings.settings_of(PneuConfig())


def test_a_file_changes_only_what_it_names(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[actuator]\nn_bladders = 6\nyoungs = 5e6\n[gas]\nviscosity = 2e-5\n'
                    '[env]\np_max_pa = 2e5\ntarget_pressure_range = [0.2, 0.8]\n')
    cfg = PneuConfig.from_file(path)
    assert cfg.actuator == BladderActuator(n_bladders=6, youngs=5e6)
    assert cfg.gas == Gas(viscosity=2e-5)
    assert cfg == PneuConfig(actuator=cfg.actuator, gas=cfg.gas, p_max_pa=2e5,
                             target_pressure_range=(0.2, 0.8))


@pytest.mark.parametrize("text, words", [
    ("[actuatr]\nn_bladders = 6\n", ["mine.toml", "[actuatr]", "valid sections: actuator, gas, env"]),
    ("[actuator]\nn_bladder = 6\n", ["mine.toml", "'n_bladder'", "[actuator]", "n_bladders, r_channel"]),
    ("[env]\np_max = 1\n", ["mine.toml", "'p_max'", "[env]", "p_max_pa"]),
    ("[env]\nactuator = 1\n", ["'actuator'", "own [actuator] section"]),
    ("[gas]\nviscosity = -1.0\n", ["mine.toml", "[gas]", "viscosity must be in [1e-07, 1] Pa s"]),
    ("[actuator]\nn_bladders = 'six'\n", ["mine.toml", "[actuator]", "n_bladders must be an integer"]),
    ("[env]\np_max_pa = 1e9\n", ["mine.toml", "[env]", "p_max_pa must be in [100, 1e+06]"]),
    ("n_bladders = 6\n", ["mine.toml", "unknown section [n_bladders]"]),
    ("[actuator]\nn_bladders = 6\n[env]\n[env.x]\n", ["mine.toml", "'x'", "[env]"]),
    ("[actuator\n", ["mine.toml", "not a readable TOML file"]),
])
def test_bad_files_name_the_file_section_and_field(tmp_path, text, words):
    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(ParameterError) as err:
        PneuConfig.from_file(path)
    for word in words:
        assert word in str(err.value), (word, str(err.value))


def test_missing_file_is_a_parameter_error(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        settings.load_settings(tmp_path / "nope.toml")


def test_overrides_parse_toml_and_json_literals_and_plain_strings():
    got = settings.apply_overrides({}, [
        "actuator.n_bladders=6", "gas.viscosity=2e-5", "env.target_pressure_range=[0.2, 0.8]",
        "fluid_model=longwave", "env.camera=\"side\"", "env.fluid_parallel=true",
        'actuator={"youngs": 5e6}', "gas={p_atm = 9e4}"])
    assert got == {"actuator": {"n_bladders": 6, "youngs": 5e6}, "gas": {"viscosity": 2e-5, "p_atm": 9e4},
                   "env": {"target_pressure_range": [0.2, 0.8], "fluid_model": "longwave",
                           "camera": "side", "fluid_parallel": True}}
    cfg = settings.config_from_settings(got)
    assert cfg.n_bladders == 6 and cfg.gas.p_atm == 9e4 and cfg.fluid_parallel is True


def test_settings_from_cli_puts_sets_on_top_of_the_file():
    got = settings.settings_from_cli(EXAMPLE, ["actuator.n_bladders=6"])
    assert got["actuator"]["n_bladders"] == 6 and got["actuator"]["youngs"] == 1e7
    assert settings.settings_from_cli(None, None) == {}
    assert settings.load_settings(EXAMPLE)["actuator"]["n_bladders"] == 10  # the file's dict untouched


@pytest.mark.parametrize("item, words", [
    ("actuator.n_bladder=6", ["'n_bladder'", "valid fields"]),
    ("nosuch=1", ["'nosuch'", "[env]", "valid fields"]),
    ("foo.bar=1", ["[foo]", "valid sections"]),
    ("a.b.c=1", ["section.field"]),
    ("n_bladders", ["expected section.field=value"]),
])
def test_bad_overrides_name_the_key(item, words):
    with pytest.raises(ParameterError) as err:
        settings.apply_overrides({}, [item])
    for word in words:
        assert word in str(err.value)


def test_pneuconfig_and_gym_make_take_tables_for_actuator_and_gas():
    """The failure this guards: 'actuator must be a BladderActuator, got dict'."""
    cfg = PneuConfig(actuator={"n_bladders": 6}, gas={"viscosity": 2e-5})
    assert cfg.actuator == BladderActuator(n_bladders=6) and cfg.gas == Gas(viscosity=2e-5)
    env = gym.make("PneuGym/BendReach-v0", actuator={"n_bladders": 6}, gas={"viscosity": 2e-5})
    obs, _ = env.reset(seed=0)
    assert obs.shape == (6 + 6,)
    assert env.unwrapped.config == cfg
    env.close()
    with pytest.raises(ParameterError, match="'n_bladder'.*valid fields: length, n_bladders"):
        PneuConfig(actuator={"n_bladder": 6})
    with pytest.raises(ParameterError, match=r"PneuConfig: \[actuator\] bladder radius must be in \[1e-09, 1\] m"):
        PneuConfig(actuator={"r_bladder": -1.0})


def test_a_table_override_in_gym_make_changes_fields_of_the_file_not_all(tmp_path):
    path = tmp_path / "soft.toml"
    path.write_text("[actuator]\nyoungs = 5e6\n")
    env = gym.make("PneuGym/ValveReach-v0", config_file=str(path), actuator={"n_bladders": 6})
    assert env.unwrapped.config.actuator == BladderActuator(n_bladders=6, youngs=5e6)
    clone = pickle.loads(pickle.dumps(env.unwrapped))  # EzPickle keeps config_file
    assert clone.config == env.unwrapped.config
    env.close()
    venv = gym.make_vec("PneuGym/BendReach-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        config_file=path)
    assert venv.unwrapped.config.actuator.youngs == 5e6
    venv.close()
    with pytest.raises(ParameterError, match="config or config_file"):
        gym.make("PneuGym/BendReach-v0", config=PneuConfig(), config_file=str(path))


def test_a_config_round_trips_through_its_tables():
    cfg = PneuConfig(actuator=BladderActuator(n_bladders=4), observation="end",
                     randomize_viscosity=(0.5, 2.0))
    assert settings.config_from_settings(settings.settings_of(cfg)) == cfg
    assert dataclasses.asdict(cfg)["actuator"]["n_bladders"] == 4
    assert np.isfinite(cfg.compliance)


def test_the_arm_table_passes_armreach_its_own_arguments(tmp_path):
    """[arm] (segment_lengths_m, actuation, residual_scale) reaches ArmReach's constructor
    from a file or --set; a bare field names the table; another task refuses it by name."""
    path = tmp_path / "arm.toml"
    path.write_text('[arm]\nsegment_lengths_m = [0.10, 0.05]\nactuation = "antagonistic"\n')
    kwargs = settings.make_kwargs(settings.settings_from_cli(path, ["arm.residual_scale=0.5"]))
    assert kwargs == {"segment_lengths_m": [0.10, 0.05], "actuation": "antagonistic", "residual_scale": 0.5}
    env = gym.make("PneuGym/ArmReach-v0", **kwargs)
    assert env.unwrapped._core.lengths == (0.10, 0.05) and env.unwrapped._core.sides == 2
    assert env.action_space.shape == (2,)  # one residual per segment
    with pytest.raises(ParameterError, match=r"\[arm\] actuation, --set arm.actuation"):
        settings.apply_overrides({}, ["actuation=antagonistic"])
    with pytest.raises(ParameterError, match="actuation: an argument of PneuGym/ArmReach only"):
        gym.make("PneuGym/BendReach-v0", actuation="antagonistic")


def test_a_deeply_nested_set_value_is_a_parameter_error_not_a_recursion_error():
    from pneugym.settings import parse_value

    with pytest.raises(ParameterError, match="nests lists or tables too deeply"):
        parse_value("[" * 100_000)
    assert parse_value("[[1, 2]]") == [[1, 2]]


def test_a_deeply_nested_config_file_is_a_parameter_error(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("x = " + "[" * 100_000)
    with pytest.raises(ParameterError, match="nested too deeply"):
        settings.load_settings(path)


def test_the_loader_has_no_schema_of_its_own(tmp_path):
    """pneugym.settings checks a file against the schema it is handed (here a toy one), so
    the layer below the envs knows nothing of PneuConfig."""
    import dataclasses as dc

    from pneugym import settings as loader

    @dc.dataclass(frozen=True)
    class Toy:
        a: int = 1
        b: str = "x"

    toy = loader.Schema(fields={"toy": ("a", "b")}, builders={"toy": Toy}, main="toy")
    path = tmp_path / "toy.toml"
    path.write_text("[toy]\na = 3\n")
    got = loader.apply_overrides(loader.load_settings(path, toy), ["b=y"], toy)
    assert loader.build(toy, "toy", got["toy"], "toy.toml") == Toy(3, "y")
    with pytest.raises(ParameterError, match=r"unknown setting 'c' \(no such field in \[toy\]\); valid fields: a, b"):
        loader.apply_overrides({}, ["toy.c=1"], toy)
    with pytest.raises(ParameterError, match="unknown section"):
        loader.check_settings({"env": {}}, toy)
