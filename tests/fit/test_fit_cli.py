"""``pneugym fit`` end to end: FIT.json's fields, the plot, FITTED.toml usable as --config by
another command (and a fitted network by --network), one-line errors; and the layer rule:
pneugym.fit imports only errors, settings, fluid, network, mechanics, experiments (and
itself), and only the commands import it."""

import ast
import json
from pathlib import Path

import pytest

from pneugym.cli import main
from pneugym.fit import ActuatorModel
from pneugym.fit.data import write_experiment
from pneugym.fit.models import settings_toml
from pneugym.fit.synthetic import synthetic, template

CHEAP = {"actuator": {"n_bladders": 3, "length": 0.03}, "env": {"cells_per_channel": 1}}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("fitcli")
    (d / "act.toml").write_text(settings_toml({"actuator": {**CHEAP["actuator"], "youngs": 1.4e7},
                                               "env": CHEAP["env"]}))
    exp = template(1.0, 50, ["bladder_0_pa", "tip_angle_rad"], inlet=[(0.0, 1e5), (0.5, 2e4)])
    noise = {"bladder_0_pa": 400.0, "tip_angle_rad": 1e-3}
    write_experiment(d / "run.csv", synthetic(ActuatorModel(CHEAP), exp, noise, seed=5))
    return d


def test_fit_writes_json_plot_and_a_config_every_command_reads(files, capsys):
    d = files
    rc = main(["fit", "--config", str(d / "act.toml"), "--data", str(d / "run.csv"), "--free", "actuator.youngs",
               "--free", "actuator.r_channel=1e-5:2e-4", "--sigma", "bladder_0_pa=400", "--json", str(d / "fit.json"),
               "--plot", str(d / "fit.png"), "--save", str(d / "fitted.toml")])
    assert rc == 0
    out = json.loads((d / "fit.json").read_text())
    youngs = out["parameters"]["actuator.youngs"]
    assert abs(youngs["value"] - 1e7) <= 3 * youngs["std_error"]
    assert youngs["initial"] == 1.4e7 and youngs["bounds"] == [1.4e5, 1.4e9]
    assert out["parameters"]["actuator.r_channel"]["bounds"] == [1e-5, 2e-4]
    assert out["correlation"]["names"] == ["actuator.youngs", "actuator.r_channel"]
    assert {"chi2_per_dof", "residual_rms", "identifiability"} <= set(out)
    assert set(out["identifiability"]) >= {"condition_number", "warnings"}
    rms = out["residual_rms"][str(d / "run.csv")]
    assert set(rms) == {"bladder_0_pa", "tip_angle_rad"}
    assert out["sigma_estimated"][str(d / "run.csv")] == {"bladder_0_pa": False, "tip_angle_rad": True}
    assert (d / "fit.png").stat().st_size > 10_000
    from pneugym.envs.settings import config_from_settings, load_settings

    cfg = config_from_settings(load_settings(d / "fitted.toml"))
    assert cfg.actuator.youngs == youngs["value"] and cfg.actuator.n_bladders == 3
    assert "actuator.youngs" in capsys.readouterr().out
    rc = main(["simulate", "--config", str(d / "fitted.toml"), "--times", "0.1", "--json", str(d / "sim.json")])
    assert rc == 0
    assert json.loads((d / "sim.json").read_text())["settings"]["actuator"]["youngs"] == youngs["value"]


def test_fit_a_network_and_save_it(tmp_path):
    from test_fit_network import line_network

    from pneugym.fit import NetworkModel
    from pneugym.network import load_network, network_from_dict, save_network

    save_network(network_from_dict(line_network(1.0)), tmp_path / "net.toml")
    exp = template(0.5, 100, ["p_tank"], positions={"valve": [(0.0, "closed"), (0.1, "open")]})
    write_experiment(tmp_path / "run.csv", synthetic(NetworkModel(line_network(1.0)), exp, 300.0, seed=1))
    rc = main(["fit", "--network", str(tmp_path / "net.toml"), "--set", "supply_line.length=1.5", "--data",
               str(tmp_path / "run.csv"), "--free", "supply_line.length", "--sigma", "300",
               "--save", str(tmp_path / "fitted.toml")])
    assert rc == 0
    length = load_network(tmp_path / "fitted.toml").components["supply_line"].length
    assert length == pytest.approx(1.0, rel=0.02)


@pytest.mark.parametrize("args, words", [
    (["--free", "actuator.youngs"], "--data"),
    (["--data", "RUN"], "--free"),
    (["--data", "RUN", "--free", "actuator.n_bladders"], "not a free field"),
    (["--data", "RUN", "--free", "actuator.youngs=5:1"], "LOW < HIGH"),
    (["--data", "RUN", "--free", "actuator.youngs=1e8:1e9"], "outside the bounds"),
    (["--data", "RUN", "--free", "actuator.youngs=0:1e9"], "youngs"),
    (["--data", "RUN", "--free", "actuator.youngs", "--sigma", "-3"], "--sigma"),
    (["--data", "RUN", "--free", "actuator.youngs", "--sigma", "nowhere=3"], "no data file has a column"),
    (["--data", "RUN", "--free", "actuator.youngs", "--free", "actuator.youngs"], "twice"),
])
def test_bad_arguments_are_one_line_errors(files, capsys, args, words):
    args = [str(files / "run.csv") if a == "RUN" else a for a in args]
    assert main(["fit", "--config", str(files / "act.toml"), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pneugym fit: error:") and "\n" not in err and words in err, err


# "envs": the settings file is read through the env layer, which hands the loader its schema
ALLOWED = {"errors", "settings", "fluid", "network", "mechanics", "envs", "experiments", "fit"}


def _pneugym_imports(path: Path) -> set:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
            [node.module or ""] if isinstance(node, ast.ImportFrom) else []
        out |= {n.split(".")[1] for n in names if n.startswith("pneugym.")}
    return out


def test_fit_layer_imports_only_what_it_may_and_only_commands_import_it():
    root = Path(__file__).resolve().parents[2] / "pneugym"
    for path in (root / "fit").glob("*.py"):
        assert _pneugym_imports(path) <= ALLOWED, path
    for path in root.rglob("*.py"):
        if path.parent.name not in ("fit", "commands"):
            assert "fit" not in _pneugym_imports(path), path


def test_bench_fit_tiny_writes_its_tables(tmp_path, capsys):
    """``pneugym bench fit --size tiny``: the headline, parameter and experiment cases, each
    recovering the truth within 3 standard errors."""
    rc = main(["bench", "fit", "--size", "tiny", "--json", str(tmp_path / "b.json"), "--no-plot",
               "--no-progress"])
    assert rc == 0
    res = json.loads((tmp_path / "b.json").read_text())
    assert len(res["headline"]) == 2 and res["headline"][0]["sigma_given"]
    assert [len(c["parameters"]) for c in res["parameters"]] == [1, 2]
    assert [c["experiments"] for c in res["experiments"]] == [1, 2]
    assert all(all(c["within_3_std_errors"]) for c in res["parameters"] + res["experiments"])
    assert "machine" in res and "| free parameters |" in capsys.readouterr().out


def test_outputs_are_checked_before_the_fit(files, capsys, monkeypatch):
    import pneugym.fit

    monkeypatch.setattr(pneugym.fit, "fit", lambda *a, **k: (_ for _ in ()).throw(AssertionError("fitted")))
    (files / "afile").write_text("")
    for opt, path in (("--json", files / "afile" / "fit.json"), ("--plot", files / "fit.txt")):
        assert main(["fit", "--config", str(files / "act.toml"), "--data", str(files / "run.csv"), "--free",
                     "actuator.youngs", opt, str(path)]) == 2
        assert opt in capsys.readouterr().err
