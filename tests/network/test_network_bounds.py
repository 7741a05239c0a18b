"""A network file is bounded before it costs time or memory: its size, components, nodes,
ports per node, schedule entries, name length and nesting each have a limit with a
one-line error, and validation is linear in the size of the network (a 2,000-component
chain validates in well under a second; it took 3.9 s when each port was a linear scan).
"""

import json
import time

import pytest

from pneugym.cli import main
from pneugym.errors import ParameterError
from pneugym.fluid import BladderActuator
from pneugym.network import Actuator, Network, Node, Orifice, PressureSource, Tank, Tube, Valve22, network_from_dict
from pneugym.network import description as ds
from pneugym.network.components import MAX_NAME_LENGTH, MAX_SCHEDULE_ENTRIES
from pneugym.network.simulate import NetworkRunSettings


def _chain(links: int) -> dict:
    """source -> (orifice -> node) x links -> actuator, as a network dict."""
    net = Network().add(PressureSource("src", 1e5), Node("n0"))
    net.connect("src.out", "n0")
    for k in range(links):
        net.add(Orifice(f"o{k}", C=1e-9), Node(f"n{k + 1}", 1e-7))
        net.connect(f"o{k}.in", f"n{k}").connect(f"o{k}.out", f"n{k + 1}")
    net.add(Actuator("act", BladderActuator(n_bladders=2)))
    net.connect("act.inlet", f"n{links}")
    return ds.network_to_dict(net)


def test_validation_is_linear_in_the_network_size():
    data = _chain(990)
    t0 = time.perf_counter()
    network_from_dict(data)
    assert time.perf_counter() - t0 < 2.0


def test_too_many_components_and_nodes_are_one_line():
    data = _chain(10)
    data["components"] += [{"type": "node", "name": f"x{k}"} for k in range(ds.MAX_NODES)]
    with pytest.raises(ParameterError, match=f"nodes; at most {ds.MAX_NODES}"):
        network_from_dict(data)
    data["components"] += [{"type": "orifice", "name": f"y{k}", "C": 1e-9} for k in range(ds.MAX_COMPONENTS)]
    with pytest.raises(ParameterError, match=f"components; at most {ds.MAX_COMPONENTS}"):
        network_from_dict(data)


def test_a_star_node_joins_at_most_max_ports_per_node():
    net = Network().add(PressureSource("src", 1e5), Node("hub", 1e-6))
    net.connect("src.out", "hub")
    with pytest.raises(ParameterError, match=f"node 'hub': joins at most {ds.MAX_PORTS_PER_NODE} ports"):
        for k in range(ds.MAX_PORTS_PER_NODE + 1):
            net.add(Tube(f"t{k}", 0.01, 1e-3, rigid=True, cells=2, far_end="sealed")).connect(f"t{k}.inlet", "hub")


def test_a_long_schedule_and_a_long_name_are_refused():
    with pytest.raises(ParameterError, match=f"at most {MAX_SCHEDULE_ENTRIES}"):
        Valve22("v", conductance_m3=1e-9, schedule=[(0.001 * k, "open") for k in range(MAX_SCHEDULE_ENTRIES + 1)])
    with pytest.raises(ParameterError, match=f"at most {MAX_NAME_LENGTH} characters"):
        Node("n" * (MAX_NAME_LENGTH + 1))


def test_a_big_or_deeply_nested_file_is_one_line(tmp_path, capsys):
    big = tmp_path / "big.json"
    big.write_text(" " * (ds.MAX_FILE_BYTES + 1))
    with pytest.raises(ParameterError, match="a network file holds at most"):
        ds.load_network(big)
    for name, text in (("deep.json", "[" * 100_000), ("deep.toml", "x = " + "[" * 100_000)):
        path = tmp_path / name
        path.write_text(text)
        assert main(["simulate", "--network", str(path)]) == 2
        assert capsys.readouterr().err.count("\n") == 1
    data = _chain(2)
    data["components"][0]["pressure_pa"] = [[[[[[[[[[[[[[[[[[[1.0]]]]]]]]]]]]]]]]]]]
    with pytest.raises(ParameterError, match="nest more than"):
        network_from_dict(data)


def test_a_deeply_nested_set_value_is_one_line(tmp_path, capsys):
    path = tmp_path / "net.json"
    path.write_text(json.dumps(_chain(2)))
    assert main(["simulate", "--network", str(path), "--set", "o0.C=" + "[" * 100_000]) == 2
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize("version", [True, 1.5, "1"])
def test_a_version_that_is_not_the_integer_1_is_refused(version):
    data = _chain(1)
    data["version"] = version
    with pytest.raises(ParameterError, match="version must be 1"):
        network_from_dict(data)


def test_a_tank_near_vacuum_is_refused():
    data = _chain(1)
    data["components"].append(ds.component_to_dict(Tank("tank", 1e-6, initial_pressure_pa=-99999.999)))
    data["connections"].append({"port": "tank.out", "node": "n1"})
    with pytest.raises(ParameterError, match="tank 'tank': initial_pressure_pa must be >= -99900 Pa gauge"):
        network_from_dict(data)


def test_the_initial_pressure_stops_where_sources_stop():
    with pytest.raises(ParameterError, match=r"initial_pressure must be in \[-1e\+10, 1e\+09\]"):
        NetworkRunSettings(initial_pressure=1e10)


def test_a_tank_below_a_joined_channels_collapse_pressure_is_refused_before_a_step():
    """A soft actuator joined to a tank at -90 kPa gauge (below its collapse pressure) failed
    with a SolverError in the first microseconds; the stepper now refuses it, naming both."""
    from pneugym.network.batched import BatchedNetworkStepper
    from pneugym.network.stepper import NetworkStepper

    data = _chain(1)
    data["components"].append(ds.component_to_dict(Tank("tank", 1e-6, initial_pressure_pa=-9e4)))
    data["connections"].append({"port": "tank.out", "node": "n1"})
    net = network_from_dict(data)
    for cls in (BatchedNetworkStepper, NetworkStepper):
        with pytest.raises(ParameterError, match="node 'n1' starts at -90000 Pa gauge, at or below the floor"):
            cls(net)


def test_errors_about_a_huge_name_or_file_stay_one_short_line(tmp_path):
    """The error names a 10^5-character name by its first and last characters, and a file
    over the size bound is named once."""
    data = _chain(1)
    data["components"][1]["name"] = "n" * 100_000
    with pytest.raises(ParameterError) as err:
        network_from_dict(data)
    assert len(str(err.value)) < 400
    big = tmp_path / "big.json"
    big.write_text(json.dumps(data) + " " * ds.MAX_FILE_BYTES)
    with pytest.raises(ParameterError) as err:
        ds.load_network(big)
    assert str(err.value) == f"{big}: a network file holds at most {ds.MAX_FILE_BYTES:,} bytes"
