"""The network description (pneugym.network.description): builder, files, validation."""

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pneugym.errors import ParameterError
from pneugym.fluid import DEFAULT_VALVE_CONDUCTANCE, BladderActuator, Gas, SegmentedChannel
from pneugym.fluid.valve import VALVE_STATES, valve_inlet
from pneugym.network import (
    Actuator,
    Atmosphere,
    CheckValve,
    FlowSensor,
    LinearValve,
    Network,
    Node,
    Orifice,
    PressureSensor,
    PressureSource,
    Regulator,
    Tank,
    Tube,
    Valve22,
    Valve32,
    load_network,
    network_from_dict,
    network_to_dict,
    save_network,
    stepper_boundary,
)
from pneugym.network.description import network_to_toml

MODELS = Path(__file__).resolve().parents[2] / "models"


def manifold_network() -> Network:
    """models/network_manifold.toml, built in Python."""
    net = Network(Gas())
    net.add(Node("regulator_out", 0.0), Node("valve_supply", 5e-7), Node("manifold", 2e-6), Node("exhaust"),
            Regulator("regulator", 1e5, lag_s=0.02, max_flow=100.0), Atmosphere("atmosphere"),
            Tube("supply_line", 1.0, 1.25e-3, 7.5e-4, 5e7, cells=40),
            Valve32("valve", position="hold", C=2e-9, b=0.3),
            *(Actuator(f"act{k}", BladderActuator(n_bladders=10)) for k in (1, 2, 3)),
            PressureSensor("p_manifold", "manifold"), PressureSensor("p_act1_tip", "act1", bladder=9),
            FlowSensor("q_valve", "valve"))
    for port, node in [("regulator.out", "regulator_out"), ("supply_line.inlet", "regulator_out"),
                       ("supply_line.far", "valve_supply"), ("valve.supply", "valve_supply"),
                       ("valve.vent", "exhaust"), ("atmosphere.out", "exhaust"), ("valve.work", "manifold"),
                       ("act1.inlet", "manifold"), ("act2.inlet", "manifold"), ("act3.inlet", "manifold")]:
        net.connect(port, node)
    return net.validate()


def rich_network() -> Network:
    """Every component type at least once, with non-default fields."""
    seg = SegmentedChannel.uniform(0.05, 8e-4, 1e-4, 2e6, cells=7)
    net = Network(Gas(viscosity=1.8e-5, temperature=300.0))
    net.add(Tank("tank", 2e-3, initial_pressure_pa=4e5), PressureSource("wall_supply", 6e5), Atmosphere("atm"),
            Node("a", 1e-6), Node("b", 0.0), Node("c", 3e-7), Node("d", 0.0), Node("e", 0.0),
            CheckValve("check", 1e-9, 0.4, cracking_pressure_pa=5e3, opening_pa=2e3),
            Orifice("orifice", 3e-9, 0.25), LinearValve("bleed", 1e-13),
            Valve22("v22", position="open", schedule=((0.0, "open"), (0.25, "closed")), C=1e-9, b=0.2),
            Tube("line", 0.3, 1e-3, rigid=True, cells=5),
            Actuator("soft", seg), Actuator("finger", BladderActuator(n_bladders=4, youngs=2e6), model="longwave",
                                            longwave_cells=40, longwave_form="dominant"),
            PressureSensor("p_tank", "tank"), FlowSensor("q_check", "check"))
    net.add(Node("f", 0.0))
    for port, node in [("wall_supply.out", "b"), ("check.in", "b"), ("check.out", "a"), ("tank.out", "a"),
                       ("orifice.in", "a"), ("orifice.out", "c"), ("line.inlet", "c"), ("line.far", "d"),
                       ("v22.in", "d"), ("v22.out", "e"), ("soft.inlet", "e"), ("finger.inlet", "c"),
                       ("bleed.in", "a"), ("bleed.out", "f"), ("atm.out", "f")]:
        net.connect(port, node)
    return net.validate()


def test_the_example_file_is_the_python_builder():
    assert load_network(MODELS / "network_manifold.toml") == manifold_network()


@pytest.mark.parametrize("make", [manifold_network, rich_network,
                                  lambda: load_network(MODELS / "network_single.toml")])
def test_dict_json_and_toml_round_trips_are_exact(make, tmp_path):
    net = make()
    data = network_to_dict(net)
    again = network_from_dict(copy.deepcopy(data))
    assert again == net and network_to_dict(again) == data
    assert network_from_dict(json.loads(json.dumps(data))) == net
    for suffix in (".json", ".toml"):
        path = save_network(net, tmp_path / f"net{suffix}")
        loaded = load_network(path)
        assert loaded == net and network_to_dict(loaded) == data
    assert network_to_toml(load_network(tmp_path / "net.toml")) == network_to_toml(net)


def test_round_trip_keeps_every_float_bit(tmp_path):
    net = Network().add(PressureSource("s", 0.1 + 0.2), Node("n", 1e-7 / 3),
                        Tube("t", 1 / 3, 1e-3, rigid=True, far_end="sealed"))
    net.connect("s.out", "n").connect("t.inlet", "n").validate()
    for suffix in (".json", ".toml"):
        back = load_network(save_network(net, tmp_path / f"bits{suffix}"))
        assert back.components["s"].pressure_pa == 0.1 + 0.2
        assert back.components["n"].volume_m3 == 1e-7 / 3 and back.components["t"].length == 1 / 3


# --- the network of one actuator and its FluidStepper boundary ---------------------------
def test_single_actuator_behind_an_ideal_source_is_a_held_inlet():
    net = Network.single_actuator(BladderActuator(), 1e5)
    b = stepper_boundary(net)
    assert b["inlet"] == ("pressure", {"pressure": 1e5}) and b["outlet"] == ("sealed", {})
    grid, ref = b["channel"].grid(), BladderActuator().grid()
    np.testing.assert_array_equal(grid.widths, ref.widths)
    np.testing.assert_array_equal(grid.probe_x, ref.probe_x)
    assert b["gas"] == Gas()


def test_single_actuator_behind_a_linear_valve_is_the_stepper_valve():
    net = Network.single_actuator(BladderActuator(), PressureSource("reservoir", 7e4), LinearValve("v", 2e-12))
    assert stepper_boundary(net)["inlet"] == ("valve", {"pressure": 7e4, "conductance": 2e-12})


def test_a_linear_valve_faces_either_way():
    net = Network().add(PressureSource("s", 5e4), Node("up"), Node("in"), LinearValve("v", 1e-12),
                        Actuator("a", BladderActuator()))
    net.connect("s.out", "up").connect("v.out", "up").connect("v.in", "in").connect("a.inlet", "in")
    assert stepper_boundary(net)["inlet"] == ("valve", {"pressure": 5e4, "conductance": 1e-12})


def test_import_pneugym_leaves_the_network_package_alone():
    code = "import sys, pneugym; print('pneugym.network' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_single_actuator_behind_a_2_2_valve():
    closed = Network.single_actuator(BladderActuator(), 1e5, Valve22("v", conductance_m3=1e-12))
    assert stepper_boundary(closed)["inlet"] == ("sealed", {})
    assert stepper_boundary(closed, "open")["inlet"] == ("valve", {"pressure": 1e5, "conductance": 1e-12})
    iso = Network.single_actuator(BladderActuator(), 1e5, Valve22("v", position="open", C=1e-9))
    with pytest.raises(ParameterError, match="no FluidStepper boundary"):
        stepper_boundary(iso)


@pytest.mark.parametrize("state", VALVE_STATES)
def test_the_3_2_valve_network_is_todays_three_way_valve(state):
    """Each position of models/network_single.toml gives the inlet condition that
    pneugym.fluid.valve.valve_inlet gives the ValveReach environment's valve state of that
    name (one vocabulary)."""
    net = load_network(MODELS / "network_single.toml")
    assert net == Network.single_actuator(BladderActuator(), 1e5,
                                          Valve32("valve", "supply", conductance_m3=DEFAULT_VALVE_CONDUCTANCE))
    assert stepper_boundary(net, state)["inlet"] == valve_inlet(state, 1e5, DEFAULT_VALVE_CONDUCTANCE)


def test_an_open_far_end_held_by_a_source_is_a_held_outlet():
    net = Network().add(PressureSource("s", 2e4), Atmosphere("atm"), Node("in"), Node("out"),
                        Tube("t", 0.5, 1e-3, 2e-4, 1e7, cells=9))
    net.connect("s.out", "in").connect("t.inlet", "in").connect("t.far", "out").connect("atm.out", "out")
    b = stepper_boundary(net)
    assert b["inlet"] == ("pressure", {"pressure": 2e4}) and b["outlet"] == ("pressure", {"pressure": 0.0})


def test_networks_that_are_not_one_stepper_channel_are_refused():
    with pytest.raises(ParameterError, match="one tube or actuator, got 4"):
        stepper_boundary(manifold_network())
    net = Network().add(PressureSource("s", 1e5), Node("n", 1e-6), Actuator("a", BladderActuator()))
    net.connect("s.out", "n").connect("a.inlet", "n")
    with pytest.raises(ParameterError, match="inlet node 'n' must have volume_m3 = 0"):
        stepper_boundary(net)


# --- bad descriptions ------------------------------------------------------------------
def _base() -> Network:
    return Network().add(PressureSource("s", 1e5), Node("n"), Actuator("a", BladderActuator()))


def test_a_node_with_one_connection_is_named():
    net = _base().connect("s.out", "n").connect("a.inlet", "n").add(Node("lonely", 1e-6), Orifice("o", 1e-9))
    net.connect("o.in", "n").connect("o.out", "lonely")
    with pytest.raises(ParameterError, match=r"node 'lonely': has 1 connection \(o.out\)"):
        net.validate()


def test_a_dangling_port_is_named():
    net = _base().connect("s.out", "n")
    with pytest.raises(ParameterError, match="actuator 'a': port 'inlet' is not joined to a node"):
        net.validate()


def test_a_loop_of_valves_with_no_volume_is_refused():
    net = _base().add(Node("m"), Node("k"), Orifice("o1", 1e-9), Orifice("o2", 1e-9), LinearValve("lv", 1e-12))
    net.connect("s.out", "n").connect("o1.in", "n").connect("o1.out", "m").connect("o2.in", "m")
    net.connect("o2.out", "k").connect("lv.in", "k").connect("lv.out", "n").connect("a.inlet", "k")
    with pytest.raises(ParameterError, match="linear_valve 'lv': closes a loop of valves through nodes with no "
                                             "volume"):
        net.validate()
    # one node with a volume on the loop makes it well posed
    fixed = network_to_dict(net)
    fixed["components"][[c["name"] for c in fixed["components"]].index("m")]["volume_m3"] = 1e-7
    network_from_dict(fixed)


def test_a_valve_joined_to_one_node_at_both_ends_is_refused():
    net = _base().add(Orifice("o", 1e-9)).connect("s.out", "n").connect("a.inlet", "n")
    net.connect("o.in", "n").connect("o.out", "n")
    with pytest.raises(ParameterError, match="orifice 'o': both ends are joined to node 'n'"):
        net.validate()


def test_two_sources_on_one_node_are_refused():
    net = _base().add(Atmosphere("atm")).connect("s.out", "n").connect("atm.out", "n").connect("a.inlet", "n")
    with pytest.raises(ParameterError, match="node 'n': held by two sources"):
        net.validate()


def test_a_source_below_vacuum_is_refused():
    net = Network(Gas(p_atm=1e5)).add(PressureSource("s", -1.5e5), Node("n"), Actuator("a", BladderActuator()))
    net.connect("s.out", "n").connect("a.inlet", "n")
    with pytest.raises(ParameterError, match=r"pressure_source 's': pressure_pa must be >= -99900 Pa gauge"):
        net.validate()


@pytest.mark.parametrize("sensor, match", [
    (PressureSensor("p", "nowhere"), "pressure_sensor 'p': at must name a node, tank, tube or actuator"),
    (PressureSensor("p", "a", bladder=10), r"pressure_sensor 'p': bladder must be in \[0, 9\]"),
    (PressureSensor("p", "n", bladder=0), "pressure_sensor 'p': bladder needs at to name a BladderActuator"),
    (FlowSensor("q", "a"), "flow_sensor 'q': at must name a valve"),
])
def test_sensors_must_read_something_real(sensor, match):
    net = _base().connect("s.out", "n").connect("a.inlet", "n").add(sensor)
    with pytest.raises(ParameterError, match=match):
        net.validate()


def test_builder_errors_name_the_component():
    net = _base()
    with pytest.raises(ParameterError, match="node 'n': name already used by node 'n'"):
        net.add(Node("n"))
    with pytest.raises(ParameterError, match="actuator 'a': name already used by pressure_source"):
        Network().add(PressureSource("a", 0.0), Actuator("a", BladderActuator()))
    with pytest.raises(ParameterError, match=r"actuator 'a': no port 'far' \(its ports: inlet\)"):
        net.connect("a.far", "n")
    with pytest.raises(ParameterError, match="no component named 'b'"):
        net.connect("b.out", "n")
    with pytest.raises(ParameterError, match="no node named 'x'"):
        net.connect("s.out", "x")
    with pytest.raises(ParameterError, match="must be 'component.port'"):
        net.connect("s", "n")
    net.connect("s.out", "n")
    with pytest.raises(ParameterError, match="pressure_source 's': port 'out' is already joined to node 'n'"):
        net.connect("s.out", "n")
    with pytest.raises(ParameterError, match="Network.add takes network components"):
        net.add(BladderActuator())


def _entry(data, name):
    return data["components"][[c["name"] for c in data["components"]].index(name)]


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["components"].append({"type": "pump", "name": "p"}),
     r"components\[14\]: unknown component type 'pump'; valid types: node, tube"),
    (lambda d: _entry(d, "supply_line").update(lenght=1.0),
     r"components\[6\] \(tube 'supply_line'\): unknown field 'lenght'; valid fields: name, length"),
    (lambda d: _entry(d, "supply_line").update(length=-1.0),
     r"components\[6\] \(tube 'supply_line'\): length must be in"),
    (lambda d: _entry(d, "manifold").update(volume_m3=-2e-6),
     r"\(node 'manifold'\): volume_m3 must be in \[0, 1000\]"),
    (lambda d: _entry(d, "act1")["bladder"].update(n_bladers=3),
     r"\(actuator 'act1'\) bladder: unknown field 'n_bladers'"),
    (lambda d: _entry(d, "act1")["bladder"].update(r_bladder=0.0),
     r"\(actuator 'act1'\): r_bladder: bladder radius must be in"),
    (lambda d: _entry(d, "act1").update(segments=[]), r"\(actuator 'act1'\): give either bladder"),
    (lambda d: _entry(d, "valve").pop("C"), r"\(valve32 'valve'\): C is needed with b"),
    (lambda d: _entry(d, "regulator").pop("set_pressure_pa"),
     r"\(regulator 'regulator'\): missing required field 'set_pressure_pa'"),
    (lambda d: d.update(wires=[]), r"unknown field 'wires'; valid fields: format, version"),
    (lambda d: d.update(version=2), r"version must be 1"),
    (lambda d: d["gas"].update(viscosity=-1.0), r"gas: viscosity must be in"),
    (lambda d: d["gas"].update(temp=300.0), r"gas: unknown field 'temp'"),
    (lambda d: d["connections"].append({"port": "act1.far", "node": "manifold"}),
     r"connections\[10\]: actuator 'act1': no port 'far'"),
    (lambda d: d["connections"].append({"port": "act1.inlet"}), r"connections\[10\] must be a table with port"),
    (lambda d: d["components"].append({"type": "node", "name": "manifold"}),
     r"node 'manifold': name already used by node 'manifold'"),
])
def test_bad_files_name_the_component_and_field(edit, match):
    data = network_to_dict(manifold_network())
    edit(data)
    with pytest.raises(ParameterError, match=match):
        network_from_dict(data)


def test_file_errors_name_the_file(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        load_network(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("format = \n")
    with pytest.raises(ParameterError, match="bad.toml: not a readable network file"):
        load_network(bad)
    text = (MODELS / "network_manifold.toml").read_text().replace("cells = 40", "cells = 40\ncell = 3")
    typo = tmp_path / "typo.toml"
    typo.write_text(text)
    with pytest.raises(ParameterError, match=r"typo.toml: components\[6\] \(tube 'supply_line'\): unknown field "
                                             r"'cell'"):
        load_network(typo)
