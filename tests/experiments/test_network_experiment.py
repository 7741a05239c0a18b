"""Valve experiments and sweeps on a network (pneugym.experiments.network, ``--network``)."""

import json
import math

import numpy as np
import pytest

from pneugym.cli import main
from pneugym.errors import ParameterError
from pneugym.experiments.network import NetworkValveConfig, response_time
from pneugym.experiments.schedule import Schedule
from pneugym.fluid import BladderActuator
from pneugym.network import (
    Actuator,
    Atmosphere,
    Network,
    Node,
    Orifice,
    PressureSource,
    Valve22,
    Valve32,
    network_to_dict,
    save_network,
)

FAST = ["--fixed-step", "1e-3", "--dt-out", "0.01"]


def _fill_network():
    """source (1 bar) -> orifice -> manifold (2 uL) -> two identical 3-bladder actuators."""
    net = Network()
    net.add(PressureSource("src", 1e5), Node("supply"), Orifice("orifice", C=2e-9, b=0.3), Node("manifold", 2e-6),
            Actuator("a", BladderActuator(n_bladders=3)), Actuator("b", BladderActuator(n_bladders=3)))
    net.connect("src.out", "supply").connect("orifice.in", "supply").connect("orifice.out", "manifold")
    net.connect("a.inlet", "manifold").connect("b.inlet", "manifold")
    return net


def _valve_network(*valves):
    """source -> [supply] -> valves (Valve32 / Valve22 side by side) -> [work, 0.1 uL] -> actuator;
    a Valve32 vents to [exhaust] <- atmosphere."""
    net = Network()
    net.add(PressureSource("src", 1e5), Node("supply"), Node("work", 1e-7),
            Actuator("a", BladderActuator(n_bladders=3)), *valves)
    net.connect("src.out", "supply").connect("a.inlet", "work")
    for v in valves:
        if isinstance(v, Valve32):
            net.add(Node("exhaust"), Atmosphere("atm")).connect("atm.out", "exhaust")
            net.connect(f"{v.name}.supply", "supply").connect(f"{v.name}.work", "work")
            net.connect(f"{v.name}.vent", "exhaust")
        else:
            net.connect(f"{v.name}.in", "supply").connect(f"{v.name}.out", "work")
    return net


def test_response_time_of_a_first_order_rise_is_tau_ln_10():
    """A first-order rise v = 1 - exp(-t/tau) reaches 90 % of its final value (~1) at
    tau ln 10 after the start; starting later shifts nothing but the origin."""
    tau, t = 0.2, np.linspace(0.0, 5.0, 50_001)
    v = np.where(t < 1.0, 0.0, 1.0 - np.exp(-(t - 1.0) / tau))
    resp, final = response_time(t, v, 1.0, 5.0)
    level = 0.9 * final  # 90 % of the final value reached at tau ln(1 / (1 - 0.9 final))
    assert resp == pytest.approx(-tau * math.log(1 - level), rel=1e-6)
    assert resp == pytest.approx(tau * math.log(10), rel=1e-6)
    assert response_time(t, np.zeros_like(t), 1.0, 5.0) == (None, 0.0)  # no change: no response


def test_the_schedule_drives_the_valve_through_its_positions():
    """supply/hold/vent become the 3/2 valve's supply/hold/vent at the phases' start times;
    a 2/2 valve has no vent; two action-driven valves need --valve."""
    net = _valve_network(Valve32("v", C=2e-9))
    cfg = NetworkValveConfig(network_to_dict(net))
    run = cfg.scheduled_network(Schedule.parse("supply:0.2,hold:0.1,vent:0.2"))
    v = run.components["v"]
    assert v.position == "supply" and v.schedule == ((0.2, "hold"), (0.30000000000000004, "vent"))
    assert [v.position_at(t) for t in (0.0, 0.25, 0.4)] == ["supply", "hold", "vent"]
    two = NetworkValveConfig(network_to_dict(_valve_network(Valve22("v", C=2e-9))))
    assert two.scheduled_network(Schedule.parse("hold:0.1,supply:0.1")).components["v"].schedule == ((0.1, "open"),)
    with pytest.raises(ParameterError, match="valve22 'v' has no position for the state 'vent'"):
        two.scheduled_network(Schedule.parse("supply:0.1,vent:0.1"))
    both = network_to_dict(_valve_network(Valve32("v", C=2e-9), Valve22("w", C=1e-9)))
    with pytest.raises(ParameterError, match="2 switching valves without a schedule .*--valve"):
        NetworkValveConfig(both)
    assert NetworkValveConfig(both, valve="w").driven_valve().name == "w"
    with pytest.raises(ParameterError, match="valve 'src': not a switching valve"):
        NetworkValveConfig(both, valve="src")
    with pytest.raises(ParameterError, match="no switching valve for the schedule to drive"):
        NetworkValveConfig(network_to_dict(_fill_network())).scheduled_network(Schedule.parse("supply:1,vent:1"))


def test_experiment_valve_on_a_network_reports_each_actuators_response(tmp_path):
    """The run's JSON holds each actuator's response time, and it is the 90 % crossing of
    its mean bladder pressure in the JSON's own series; two identical branches on one
    manifold respond at the same time (symmetry, to round-off); gas is conserved."""
    f = save_network(_fill_network(), tmp_path / "net.toml")
    out = tmp_path / "v"
    assert main(["experiment", "valve", "--network", str(f), "--schedule", "supply:0.1", *FAST,
                 "--out", str(out), "--no-plots"]) == 0
    d = json.loads((out / "valve.json").read_text())
    s = d["summary"]
    for name in ("a", "b"):
        mean = np.asarray(d["bladders"][name]).mean(axis=1)
        assert s[f"response_{name}_s"] == pytest.approx(response_time(d["t"], mean, 0.0, 0.1)[0], rel=1e-12)
        assert s[f"final_pressure_{name}_pa"] == pytest.approx(mean[-1], rel=1e-12)
    assert 0 < s["response_a_s"] < 0.1 and s["final_pressure_a_pa"] > 0
    assert s["response_b_s"] == pytest.approx(s["response_a_s"], rel=1e-9)
    assert s["response_s"] == max(s["response_a_s"], s["response_b_s"])
    assert s["mass_balance_error"] <= 1e-10
    assert (out / "valve.csv").exists() and not (out / "valve.png").exists()


def test_a_sweep_of_a_network_field_changes_the_response(tmp_path):
    """Sweeping the orifice's sonic conductance C (NAME.FIELD): a larger C feeds the same
    actuators faster, so the response time falls; the sweep records each point's network."""
    f = save_network(_fill_network(), tmp_path / "net.toml")
    out = tmp_path / "sw"
    assert main(["experiment", "sweep", "--network", str(f), "--schedule", "supply:0.1", *FAST,
                 "--param", "orifice.C", "--values", "5e-10,4e-9", "--out", str(out), "--workers", "1",
                 "--no-progress", "--no-plots"]) == 0
    d = json.loads((out / "sweep.json").read_text())
    assert d["metric"] == "response_s" and [p["error"] for p in d["points"]] == [None, None]
    slow, fast = (p["metrics"]["response_s"] for p in d["points"])
    assert fast < slow


@pytest.mark.parametrize("argv, words", [
    (["valve", "--bladders", "3"], "--bladders do not apply with --network"),
    (["valve", "--supply", "2e5"], "--supply do not apply"),
    (["valve", "--set", "orifice.b=2"], "orifice 'orifice'"),
    (["sweep", "--param", "bladders", "--values", "1,2"], "unknown parameter(s) bladders of a network"),
    (["sweep", "--param", "orifice.C", "--values", "1e-9", "--metric", "delay_s"],
     "unknown metric 'delay_s'; allowed: response_s"),
])
def test_network_experiment_errors_are_one_line(tmp_path, capsys, argv, words):
    f = save_network(_fill_network(), tmp_path / "net.toml")
    assert main(["experiment", *argv, "--network", str(f), "--schedule", "supply:0.1",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


def test_the_supply_delay_figure_runs_todays_fig4_channel_without_a_tube():
    """The figure's reference network (source at the inlet, no tube) is FluidStepper's held
    "pressure" inlet on the Fig. 4 actuator, so its baseline is the paper's Fig. 4 run; the
    tube variants put exactly one 4 mm bore tube of the given length in between."""
    from pneugym.experiments.plot_supply_delay import RADIUS_M, supply_network
    from pneugym.network import stepper_boundary

    b = stepper_boundary(supply_network(None))
    assert b["inlet"] == ("pressure", {"pressure": 1e5}) and b["outlet"] == ("sealed", {})
    assert b["channel"].channel == BladderActuator()
    for rigid in (True, False):
        tube = supply_network(1.5, rigid).components["supply_line"]
        assert (tube.length, tube.radius, tube.rigid) == (1.5, RADIUS_M, rigid)
