"""Network components (pneugym.network.components): validation, ports, valve flows."""

import dataclasses

import numpy as np
import pytest

from pneugym.errors import ParameterError
from pneugym.fluid import BladderActuator, Gas, SegmentedChannel
from pneugym.network.components import (
    RIGID_YOUNGS_PA,
    Actuator,
    Atmosphere,
    CheckValve,
    FlowSensor,
    LinearValve,
    Node,
    Orifice,
    PressureSensor,
    PressureSource,
    Regulator,
    Tank,
    Tube,
    Valve22,
    Valve32,
)
from pneugym.network.iso6358 import flow_coefficient, iso6358_flow_scalar

GAS = Gas()


def test_every_component_knows_its_ports():
    assert Node("n", 1e-6).ports == ()
    assert Tube("t", 1.0, 1e-3, 5e-4, 5e7).ports == ("inlet", "far")
    assert Tube("t", 1.0, 1e-3, 5e-4, 5e7, far_end="sealed").ports == ("inlet",)
    assert Actuator("a", BladderActuator()).ports == ("inlet",)
    for source in (PressureSource("s", 1e5), Atmosphere("atm"), Regulator("r", 1e5, 0.05, 1.0), Tank("k", 1e-3)):
        assert source.ports == ("out",)
    for valve in (LinearValve("v", 1e-12), Orifice("o", 1e-8), CheckValve("c", 1e-8), Valve22("v", C=1e-8)):
        assert valve.ports == ("in", "out")
    assert Valve32("v", conductance_m3=1e-12).ports == ("supply", "work", "vent")
    assert PressureSensor("p", "n").ports == () and FlowSensor("f", "v").ports == ()


def test_components_are_frozen():
    node = Node("n", 1e-6)
    with pytest.raises(dataclasses.FrozenInstanceError):
        node.volume_m3 = 2.0


@pytest.mark.parametrize("make, match", [
    (lambda: Node("n", -1e-6), r"node 'n': volume_m3 must be in \[0, 1000\] m\^3"),
    (lambda: Tube("t", 0.0, 1e-3, rigid=True), r"tube 't': length must be in"),
    (lambda: Tube("t", 1.0, -1e-3, rigid=True), r"tube 't': radius must be in"),
    (lambda: Tube("t", 1.0, 1e-3, 0.0, 5e7), r"tube 't': wall must be in"),
    (lambda: Tube("t", 1.0, 1e-3), r"tube 't': wall is needed"),
    (lambda: Tube("t", 1.0, 1e-3, 1e-4, 5e7, rigid=True), r"tube 't': a rigid tube takes no wall"),
    (lambda: Tube("t", 1.0, 1e-3, rigid=True, cells=0), r"tube 't': cells must be an integer"),
    (lambda: Tube("t", 1.0, 1e-3, rigid=True, far_end="open-ish"), r"tube 't': far_end must be one of"),
    (lambda: Actuator("a", "fig4"), r"actuator 'a': channel must be a BladderActuator"),
    (lambda: Actuator("a", SegmentedChannel.uniform(0.1, 1e-3, 5e-6, 1e7), model="longwave"),
     r"actuator 'a': model must be 'resolved'"),
    (lambda: Actuator("a", BladderActuator(), model="longwave", longwave_cells=1), r"actuator 'a': longwave_cells"),
    (lambda: PressureSource("s", "1e5"), r"pressure_source 's': pressure_pa must be a real number"),
    (lambda: Regulator("r", 1e5, lag_s=-0.1), r"regulator 'r': lag_s must be in \[0, 10000\] s"),
    (lambda: Regulator("r", 1e5, max_flow=0.0), r"regulator 'r': max_flow must be in"),
    (lambda: Tank("k", 0.0), r"tank 'k': volume_m3 must be in \(0, 1000\] m\^3"),
    (lambda: LinearValve("v", -1.0), r"linear_valve 'v': conductance_m3 must be in"),
    (lambda: Orifice("o", 0.0), r"orifice 'o': C must be in"),
    (lambda: Orifice("o", 1e-8, b=1.0), r"orifice 'o': critical pressure ratio b must be in \[0, 0.999\)"),
    (lambda: CheckValve("c", 1e-8, cracking_pressure_pa=-1.0), r"check_valve 'c': cracking_pressure_pa"),
    (lambda: CheckValve("c", 1e-8, opening_pa=0.0), r"check_valve 'c': opening_pa must be in \(0"),
    (lambda: Valve22("v"), r"valve22 'v': give either C \(and b\)"),
    (lambda: Valve22("v", C=1e-8, conductance_m3=1e-12), r"valve22 'v': give either"),
    (lambda: Valve22("v", C=1e-8, position="half"), r"valve22 'v': position must be one of open, closed"),
    (lambda: Valve32("v", C=1e-8, schedule=[(1.0, "supply"), (0.5, "vent")]), r"valve32 'v': schedule times"),
    (lambda: Valve32("v", C=1e-8, schedule=[(0.0, "open")]), r"valve32 'v': schedule\[0\] position"),
    (lambda: PressureSensor("p", "n", bladder=-1), r"pressure_sensor 'p': bladder must be an integer >= 0"),
    (lambda: Node("a.b"), r"node name must be a string"),
    (lambda: Node(""), r"node name must be a string"),
])
def test_bad_values_name_the_component_field_and_range(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


def test_rigid_tube_uses_the_stiffest_wall():
    grid = Tube("t", 1.0, 1e-3, rigid=True, cells=8).grid()
    assert grid.n_cells == 8 and grid.length == pytest.approx(1.0)
    assert float(np.max(grid.laws.collapse_limit())) <= -1e14  # practically never collapses
    assert RIGID_YOUNGS_PA == 1e18


def test_actuator_grid_is_the_bladder_actuators():
    act = BladderActuator(n_bladders=6)
    a = Actuator("a", act, model="longwave", longwave_cells=40)
    g, ref = a.grid(), act.grid("longwave", longwave_cells=40)
    assert g.n_cells == ref.n_cells == 40
    np.testing.assert_array_equal(g.probe_x, ref.probe_x)


def test_linear_valve_flow_is_the_stepper_law():
    """G ((p_in + p_atm)^2 - (p_out + p_atm)^2) / (2 mu), with its derivatives."""
    v = LinearValve("v", 2e-12)
    p1, p2 = 2e5, 1.2e5
    q, d1, d2 = v.flow(p1, p2, GAS)
    assert q == pytest.approx(2e-12 * (p1**2 - p2**2) / (2 * GAS.viscosity), rel=1e-15)
    assert d1 == pytest.approx(2e-12 * p1 / GAS.viscosity) and d2 == pytest.approx(-2e-12 * p2 / GAS.viscosity)


def test_orifice_and_check_valve_flow_are_iso6358():
    k = flow_coefficient(1e-8, GAS)
    assert Orifice("o", 1e-8, 0.3).flow(5e5, 1e5, GAS) == iso6358_flow_scalar(5e5, 1e5, k, 0.3)
    c = CheckValve("c", 1e-8, 0.3, cracking_pressure_pa=1e4, opening_pa=1e4)
    assert c.flow(5e5, 1e5, GAS) == iso6358_flow_scalar(5e5, 1e5, k, 0.3)
    assert c.flow(1e5, 5e5, GAS) == (0.0, 0.0, 0.0)


def test_switching_valve_positions_and_schedule():
    v = Valve32("v", conductance_m3=1e-12, schedule=[(0.0, "supply"), (0.5, "hold"), (1.0, "vent")])
    assert v.driven_by == "schedule"
    assert [v.position_at(t) for t in (0.0, 0.49, 0.5, 2.0)] == ["supply", "supply", "hold", "vent"]
    assert v.open_paths("supply") == (("supply", "work"),)
    assert v.open_paths("hold") == ()
    assert v.open_paths("vent") == (("work", "vent"),)
    w = Valve22("w", position="open", C=1e-8)
    assert w.driven_by == "action" and w.position_at(5.0) == "open" and w.b == 0.5
    assert w.open_paths("open") == (("in", "out"),) and w.open_paths("closed") == ()
    assert w.path_flow(3e5, 1e5, GAS) == Orifice("o", 1e-8, 0.5).flow(3e5, 1e5, GAS)
