"""A network's supply-line length recovered from a pressure sensor behind it: a source, an
action-driven 2/2 valve (closed, then opened at 0.1 s: the data's position column), a rigid
1 m line of 0.25 mm bore and a 1 cm^3 tank with the sensor. The line's viscous resistance
(L / r^4) and volume set the tank's filling curve, so the data pin L."""

import numpy as np

from pneugym.fit import FitOptions, NetworkModel, fit, parse_free
from pneugym.fit.synthetic import synthetic, template
from pneugym.network import Network, Node, PressureSensor, PressureSource, Tank, Tube, Valve22, network_to_dict


def line_network(length=1.0):
    net = Network()
    net.add(PressureSource("src", 1e5), Node("supply"), Valve22("valve", position="closed", conductance_m3=1e-13),
            Node("inlet"), Tube("supply_line", length, 2.5e-4, rigid=True, cells=10), Node("end"),
            Tank("tank", 1e-6), PressureSensor("p_tank", "tank"))
    net.connect("src.out", "supply").connect("valve.in", "supply").connect("valve.out", "inlet")
    net.connect("supply_line.inlet", "inlet").connect("supply_line.far", "end").connect("tank.out", "end")
    return network_to_dict(net.validate())


def test_supply_line_length_recovered_from_the_sensor_behind_it():
    exp = template(1.0, 100, ["p_tank"], positions={"valve": [(0.0, "closed"), (0.1, "open")]})
    data = synthetic(NetworkModel(line_network(1.0)), exp, 300.0, seed=4)
    assert data.measured["p_tank"][5] < 1e3 < data.measured["p_tank"][-1]  # shut, then filled
    model = NetworkModel(line_network(2.0))
    free = [parse_free("supply_line.length", model)]
    res = fit(model, [data], free, FitOptions(sigma=300.0))
    value, se = res.value("supply_line.length"), res.std_error("supply_line.length")
    assert abs(value - 1.0) <= 3 * se
    assert abs(value - 1.0) < 0.01
    assert res.parameters[0].initial == 2.0 and res.warnings == []
    saved = res.to_json()["parameters"]["supply_line.length"]
    assert saved["unit"] == "" and saved["scale"] == "log"
    text = model.saved_text(res.names, res.values, ".toml")
    assert f"length = {value!r}" in text


def test_network_free_fields_that_set_the_layout_are_refused():
    model = NetworkModel(line_network())
    for name, words in (("supply_line.cells", "layout"), ("nothing.length", "no component"),
                        ("supply_line.lenght", "no field"), ("valve.position", "layout")):
        try:
            parse_free(name, model)
        except ValueError as exc:
            assert words in str(exc) and name.split(".")[0] in str(exc)
        else:
            raise AssertionError(name)
    assert np.isclose(parse_free("tank.volume_m3", model).initial, 1e-6)


def test_a_source_stepped_mid_run_equals_a_run_started_at_that_step():
    """A held source is a boundary condition: from rest, stepping it at t1 gives the response of
    a run that starts with it, t1 later (time invariance); set_source_pressure takes (B,) too."""
    from pneugym.network import BatchedNetworkStepper, network_from_dict

    data = line_network()
    data["components"][2]["position"] = "open"
    for c in data["components"]:
        if c["name"] == "src":
            c["pressure_pa"] = 0.0
    net = network_from_dict(data)
    late = BatchedNetworkStepper(net, batch=2)
    late.advance(0.1)
    late.set_source_pressure("src", [1e5, 5e4])
    late.advance(0.3)
    for c, p in enumerate((1e5, 5e4)):
        data["components"][0]["pressure_pa"] = p
        fresh = BatchedNetworkStepper(network_from_dict(data))
        fresh.advance(0.3)
        assert abs(late.read_sensors()["p_tank"][c] - fresh.read_sensors()["p_tank"][0]) < 1e-6 * p
    import pytest

    from pneugym.errors import ParameterError
    with pytest.raises(ParameterError, match="no pressure_source named 'tank'"):
        late.set_source_pressure("tank", 1e5)
    with pytest.raises(ParameterError, match="-p_atm"):
        late.set_source_pressure("src", -2e5)


def test_supply_line_length_from_a_source_column():
    """The data drive the network's pressure source (source_src_pa: 0, then 1 bar at 0.1 s). One
    noise draw (this one is 3.03 standard errors out): within 4, and the fit is the minimum
    (started at the truth it lands on the same length)."""
    data0 = line_network(1.0)
    data0["components"][2]["position"] = "open"
    exp = template(0.6, 100, ["p_tank"], sources={"src": [(0.0, 0.0), (0.1, 1e5)]})
    data = synthetic(NetworkModel(data0), exp, 300.0, seed=7)
    start = line_network(1.5)
    start["components"][2]["position"] = "open"
    model = NetworkModel(start)
    res = fit(model, [data], [parse_free("supply_line.length", model)], FitOptions(sigma=300.0))
    assert abs(res.value("supply_line.length") - 1.0) <= 4 * res.std_error("supply_line.length")
    at_truth = NetworkModel(data0)
    again = fit(at_truth, [data], [parse_free("supply_line.length", at_truth)], FitOptions(sigma=300.0))
    assert abs(again.value("supply_line.length") / res.value("supply_line.length") - 1) < 1e-5
