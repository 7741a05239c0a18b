"""``pneugym simulate --network``: the run's JSON, CSV and plot, repeats, overrides, errors.

Each test names the law or contract it checks. The runs are small (one 3-bladder actuator
behind an orifice, 50 ms with fixed 1 ms steps) so the module stays fast.
"""

import csv
import json

import numpy as np
import pytest
from _nettools import P_SRC

from pneugym.cli import main
from pneugym.network import load_network, network_from_dict
from pneugym.network.stepper import NetworkStepper

RUN = ["--duration", "0.05", "--dt-out", "0.01", "--fixed-step", "1e-3"]


def _run(tmp_path, net_file, *extra, name="run"):
    js = tmp_path / f"{name}.json"
    assert main(["simulate", "--network", str(net_file), *RUN, "--json", str(js), *extra]) == 0
    return json.loads(js.read_text())


def test_the_json_holds_every_series_and_conserves_gas(tmp_path, net_file):
    """Every documented series is there, one value per sample; gas in the network minus the
    integrated source inflow is constant (mass balance <= 1e-10 of the gas at the start);
    every pressure lies between the rest state and the source (discrete maximum principle)."""
    d = _run(tmp_path, net_file)
    t = d["t"]
    assert t == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05], abs=1e-15) and t[-1] == 0.05
    k = len(t)
    assert set(d["nodes"]) == {"supply", "manifold", "fitting"}
    assert np.shape(d["bladders"]["act"]) == (k, 3)
    assert np.shape(d["channel_ends"]["line"]) == (k, 2)
    assert len(d["gas"]) == len(d["inflow"]) == len(d["valve_flows"]["orifice"]) == k
    assert set(d["sensors"]) == {"p_tip", "q_orifice"}
    gas, inflow = np.array(d["gas"]), np.array(d["inflow"])
    assert np.max(np.abs(gas - gas[0] - inflow)) <= 1e-10 * gas[0]
    assert d["mass_balance_error"] <= 1e-10
    assert inflow[-1] > 0.05 * gas[0]  # the balance is tested on a real fill
    for series in (d["nodes"]["manifold"], d["nodes"]["fitting"], np.ravel(d["bladders"]["act"])):
        assert np.all(np.asarray(series) >= -1e-9 * P_SRC) and np.all(np.asarray(series) <= P_SRC * (1 + 1e-9))
    # the sensors read what they name: the tip bladder, the orifice's flow
    assert d["sensors"]["p_tip"] == pytest.approx(np.asarray(d["bladders"]["act"])[:, 2].tolist(), rel=1e-12)
    assert d["sensors"]["q_orifice"] == pytest.approx(d["valve_flows"]["orifice"], rel=1e-12)
    assert d["stats"]["steps"] >= 50 and d["stats"]["newton_iterations"] > 0


def test_the_json_records_the_whole_network_and_a_rerun_is_bit_identical(tmp_path, net_file):
    """The recorded network is the file's network (exact dict round trip), and --rerun of the
    JSON repeats the run: every number the same bits (solver time aside)."""
    a = _run(tmp_path, net_file)
    assert network_from_dict(a["settings"]["network"]) == load_network(net_file)
    assert a["settings"]["run"] == {"duration": 0.05, "dt_out": 0.01, "rtol": 1e-4, "fixed_step": 1e-3,
                                    "initial_pressure": 0.0, "backend": "compiled"}
    b_path = tmp_path / "again.json"
    assert main(["simulate", "--rerun", str(tmp_path / "run.json"), "--json", str(b_path)]) == 0
    b = json.loads(b_path.read_text())
    a.pop("solver_seconds")
    b.pop("solver_seconds")
    assert a == b


def test_set_overrides_a_component_field(tmp_path, net_file):
    """--set NAME.FIELD=VALUE (and a path into the bladder table) changes the network that
    runs and is recorded; the longer supply line holds more gas at rest (volume = pi r^2 L)."""
    base = _run(tmp_path, net_file, name="base")
    d = _run(tmp_path, net_file, "--set", "act.bladder.n_bladders=4", "--set", "line.length=0.4", name="set")
    assert np.shape(d["bladders"]["act"]) == (6, 4)
    comps = {c["name"]: c for c in d["settings"]["network"]["components"]}
    assert comps["line"]["length"] == 0.4 and comps["act"]["bladder"]["n_bladders"] == 4
    # at rest: the extra 0.2 m of tube and the fourth bladder hold p_atm x their volume
    extra = np.pi * 1e-3**2 * 0.2 * 1e5
    assert d["gas"][0] - base["gas"][0] > extra


def test_csv_and_plot(tmp_path, net_file):
    """The CSV has one row per sample, a header naming each column; the plot is a PNG."""
    c, p = tmp_path / "r.csv", tmp_path / "r.png"
    d = _run(tmp_path, net_file, "--csv", str(c), "--plot", str(p))
    rows = list(csv.reader(c.open()))
    assert rows[0][:2] == ["t_s", "p_supply_pa"] and "p_act_b3_pa" in rows[0] and "gas_pa_m3" in rows[0]
    assert len(rows) == 1 + len(d["t"])
    col = rows[0].index("p_act_b3_pa")
    assert [float(r[col]) for r in rows[1:]] == pytest.approx(np.asarray(d["bladders"]["act"])[:, 2], rel=1e-9)
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _one_error(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.fixture
def no_network_run(monkeypatch):
    """Fail the test if a stepper is made: bad input must be refused before any work."""
    import pneugym.network.stepper as stepper

    def boom(*a, **k):
        raise AssertionError("the network ran before the input was checked")

    monkeypatch.setattr(stepper, "NetworkStepper", boom)


@pytest.mark.parametrize("argv, words", [
    (["--bladders", "3"], "--bladders do not apply with --network"),
    (["--times", "1,2"], "--times do not apply"),
    (["--set", "act.lenght=3"], "actuator 'act'): unknown field 'lenght'"),
    (["--set", "nozzle.C=1e-9"], "no component named 'nozzle'"),
    (["--set", "line.length=-1"], "tube 'line'): length must be in"),
    (["--set", "orifice.b=1.5"], "orifice 'orifice'"),
    (["--set", "act.name=x"], "name cannot be set"),
    (["--duration", "-1"], "duration must be in (0, 1e+06]"),
    (["--duration", "10", "--dt-out", "1e-9"], "at most 1000000 per run"),
    (["--dt-out", "0"], "dt_out must be > 0"),
    (["--json", "{tmp}"], "is a folder"),
    (["--plot", "{tmp}/p.txt"], "--plot must end in"),
    (["--state", "{tmp}/none.json"], "does not exist"),
])
def test_bad_input_is_one_line_before_any_work(tmp_path, net_file, capsys, no_network_run, argv, words):
    """Bounds, overrides and outputs are checked before the stepper is made: one line naming
    the option or the component and field, exit status 2."""
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(["simulate", "--network", str(net_file), *argv]) == 2
    assert words in _one_error(capsys)


def test_network_options_need_a_network_and_a_rerun_takes_no_changes(tmp_path, net_file, capsys):
    """--duration without --network, and --set with --rerun, are refused (one line)."""
    assert main(["simulate", "--duration", "1"]) == 2
    assert "--duration go with --network" in _one_error(capsys)
    _run(tmp_path, net_file)
    assert main(["simulate", "--rerun", str(tmp_path / "run.json"), "--set", "line.length=1"]) == 2
    assert "cannot change it" in _one_error(capsys)
    (tmp_path / "junk.json").write_text("[1, 2]")
    assert main(["simulate", "--rerun", str(tmp_path / "junk.json")]) == 2
    assert "not a pneugym simulate JSON" in _one_error(capsys)


def test_a_bad_network_file_is_one_line_naming_the_file(tmp_path, capsys):
    """A description the loader refuses (a node with one connection) is one line naming the
    file and the node."""
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"components": [{"type": "node", "name": "a"}], "connections": []}))
    assert main(["simulate", "--network", str(bad)]) == 2
    err = _one_error(capsys)
    assert str(bad) in err and "node 'a'" in err and "connection" in err


def test_a_saved_state_continues_the_run(tmp_path, net_file, capsys):
    """--state FILE starts from a run's final state: 0.03 s then 0.02 s from its state ends
    where one 0.05 s run ends (the same steps from the same state, to round-off). A stepper
    without get_state/set_state refuses --state with one line."""
    whole = _run(tmp_path, net_file, name="whole")
    first = tmp_path / "first.json"
    assert main(["simulate", "--network", str(net_file), "--duration", "0.03", "--dt-out", "0.01",
                 "--fixed-step", "1e-3", "--json", str(first)]) == 0
    argv = ["simulate", "--network", str(net_file), "--state", str(first), "--duration", "0.02",
            "--dt-out", "0.01", "--fixed-step", "1e-3", "--json", str(tmp_path / "second.json")]
    if not hasattr(NetworkStepper, "set_state"):
        assert json.loads(first.read_text())["final_state"] is None
        assert main(argv) == 2
        assert "state" in _one_error(capsys)
        return
    assert main(argv) == 0
    second = json.loads((tmp_path / "second.json").read_text())
    assert second["t"][-1] == pytest.approx(0.05, abs=1e-12)
    np.testing.assert_allclose(second["bladders"]["act"][-1], whole["bladders"]["act"][-1], rtol=1e-6,
                               atol=1e-6 * P_SRC)
    assert second["settings"]["initial_state"] == json.loads(first.read_text())["final_state"]
