"""Many fits as one sweep (``pneugym fit --each/--starts --out``) on the sweep back end: one
JSON line per finished fit, a second run of the same command resumes (computes only what is
missing), each fit gives what the single fit of its data gives, and a bad data file is one
failed point, not a failed sweep."""

import json

from pneugym.cli import main
from pneugym.fit import ActuatorModel
from pneugym.fit.data import write_experiment
from pneugym.fit.models import settings_toml
from pneugym.fit.synthetic import synthetic, template

CHEAP = {"actuator": {"n_bladders": 3, "length": 0.03}, "env": {"cells_per_channel": 1}}


def _files(d, youngs_values):
    (d / "act.toml").write_text(settings_toml(CHEAP))
    exp = template(1.0, 50, ["bladder_0_pa", "bladder_2_pa"], inlet=[(0.0, 1e5), (0.5, 2e4)])
    paths = []
    for k, e in enumerate(youngs_values):
        truth = ActuatorModel({**CHEAP, "actuator": {**CHEAP["actuator"], "youngs": e}})
        paths.append(str(write_experiment(d / f"act{k}.csv", synthetic(truth, exp, 500.0, seed=k))))
    return paths


def test_one_fit_per_actuator_resumes_and_matches_the_single_fit(tmp_path, capsys):
    paths = _files(tmp_path, [8e6, 1e7, 1.25e7])
    base = ["fit", "--config", str(tmp_path / "act.toml"), "--free", "actuator.youngs", "--sigma", "500",
            "--out", str(tmp_path / "sweep")]
    assert main(base + ["--each", paths[0], "--each", paths[1], "--workers", "2"]) == 0
    lines = (tmp_path / "sweep" / "fits.jsonl").read_text().splitlines()
    assert len(lines) == 2
    capsys.readouterr()
    assert main(base + sum((["--each", p] for p in paths), [])) == 0
    assert "1 fit(s) computed, 2 already in" in capsys.readouterr().out
    table = json.loads((tmp_path / "sweep" / "fits.json").read_text())
    assert [f["data"] for f in table["fits"]] == [[p] for p in paths]
    for fitted, truth in zip(table["fits"], [8e6, 1e7, 1.25e7]):
        p = fitted["parameters"]["actuator.youngs"]
        assert abs(p["value"] - truth) <= 3 * p["std_error"]
    assert main(["fit", "--config", str(tmp_path / "act.toml"), "--free", "actuator.youngs", "--sigma", "500",
                 "--data", paths[1], "--json", str(tmp_path / "one.json")]) == 0
    one = json.loads((tmp_path / "one.json").read_text())["parameters"]["actuator.youngs"]["value"]
    assert one == table["fits"][1]["parameters"]["actuator.youngs"]["value"]


def test_sweep_of_starts_and_a_bad_file_is_one_failed_point(tmp_path, capsys):
    paths = _files(tmp_path, [1e7])
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.5,1e5,nan\n1,1e5,1\n")
    args = ["fit", "--config", str(tmp_path / "act.toml"), "--free", "actuator.youngs", "--sigma", "500",
            "--starts", "actuator.youngs=3e6,3e7", "--each", paths[0], "--each", str(bad),
            "--out", str(tmp_path / "s")]
    assert main(args) == 0
    fits = json.loads((tmp_path / "s" / "fits.json").read_text())["fits"]
    assert [f["start"]["actuator.youngs"] for f in fits] == [3e6, 3e7, 3e6, 3e7]
    good = [f["parameters"]["actuator.youngs"]["value"] for f in fits[:2]]
    assert abs(good[0] / good[1] - 1) < 1e-4  # both starts reach the same minimum
    assert all("row 2" in f["error"] and "bladder_0_pa" in f["error"] for f in fits[2:])
    assert main(args[:-6] + ["--starts", "actuator.youngs=1e20", "--data", paths[0], "--out",
                             str(tmp_path / "t")]) == 2
    assert "outside the bounds" in capsys.readouterr().err
