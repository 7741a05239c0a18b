"""The reference network stepper (pneugym.network.stepper): each test names what it checks."""

import math

import numpy as np
import pytest

from pneugym.errors import ParameterError
from pneugym.fluid import BladderActuator, FluidStepper
from pneugym.network import Actuator, Atmosphere, LinearValve, Network, Node, Orifice, PressureSource, Tube, Valve32
from pneugym.network.stepper import NetworkStepper


def test_one_actuator_behind_a_source_equals_fluidstepper_pressure_inlet():
    """(a) source -> node -> actuator is FluidStepper's "pressure" inlet: same face law
    (half-cell Kirchhoff), same SDIRK2 stages and predictors, so the same pressures to
    round-off (the Newton iterates differ only by the linear algebra, and by the fluid
    reference's linearised acceptance, both far below its 1e-12 tolerance), and the same
    integrated inflow."""
    net = Network.single_actuator(BladderActuator(n_bladders=3), PressureSource("src", 5e4))
    ns = NetworkStepper(net, fixed_step=1e-3)
    fs = FluidStepper(net.components["actuator"].grid(), fixed_step=1e-3, backend="reference")
    fs.set_inlet("pressure", pressure=5e4)
    for dt in (0.01, 0.0235, 0.05):
        ns.advance(dt)
        fs.advance(dt)
        np.testing.assert_allclose(ns.channel_pressure("actuator"), fs.p[0], rtol=0, atol=1e-9 * 1.5e5)
    assert ns.source_inflow() == pytest.approx(float(fs.inflow[0]), rel=1e-11)


def _orifice_network():
    """source -> orifice -> node (V) -> tube -> node (V) -> linear valve -> atmosphere."""
    net = Network()
    net.add(PressureSource("src", 3e5), Node("supply"), Orifice("orifice", C=2e-9, b=0.3),
            Node("manifold", 2e-7), Tube("line", 0.3, 1e-3, 3e-4, 5e7, cells=12), Node("end", 1e-7),
            LinearValve("leak", 2e-13), Node("exhaust"), Atmosphere("atm"))
    net.connect("src.out", "supply").connect("orifice.in", "supply").connect("orifice.out", "manifold")
    net.connect("line.inlet", "manifold").connect("line.far", "end").connect("leak.in", "end")
    net.connect("leak.out", "exhaust").connect("atm.out", "exhaust")
    return net


def test_mass_balance_through_an_orifice_and_a_channel():
    """(b) gas in the network minus the integrated flows from the source and to the
    atmosphere stays constant to <= 1e-10 relative through a filling run (choked, subsonic
    and laminar orifice flow), while the flows themselves move many times the initial gas."""
    ns = NetworkStepper(_orifice_network(), fixed_step=2e-4)
    g0 = ns.total_gas()
    for _ in range(10):
        ns.advance(0.01)
        assert abs(ns.mass_balance_error()) <= 1e-10
    assert ns.total_gas() > 1.5 * g0          # it did fill
    assert ns.node_pressure("manifold") > 5e4
    assert ns.gas_consistency_error() < 1e-9  # the pressures hold the carried gas


def test_steady_flow_through_two_rigid_tubes_matches_the_closed_form():
    """(c) two rigid tubes in series between two held pressures: at steady state the flow is
    q = pi (p1^2 - p2^2) / (16 mu sum L_i / r_i^4) (p absolute; p^2 drops linearly along a
    rigid tube, and the exact Kirchhoff face flux makes the discrete flux exact too)."""
    net = Network()
    l1, r1, l2, r2 = 0.2, 1e-3, 0.1, 0.7e-3
    net.add(PressureSource("high", 2e5), Node("a"), Tube("t1", l1, r1, rigid=True, cells=10),
            Node("mid", 1e-6), Tube("t2", l2, r2, rigid=True, cells=7), Node("b"), PressureSource("low", 2e4))
    net.connect("high.out", "a").connect("t1.inlet", "a").connect("t1.far", "mid")
    net.connect("t2.inlet", "mid").connect("t2.far", "b").connect("low.out", "b")
    ns = NetworkStepper(net, fixed_step=2e-3)
    ns.advance(0.5)
    gas = net.gas
    p1, p2 = 2e5 + gas.p_atm, 2e4 + gas.p_atm
    q = math.pi * (p1**2 - p2**2) / (16 * gas.viscosity * (l1 / r1**4 + l2 / r2**4))
    flows = ns.node_flows()
    assert flows["a"] == pytest.approx(q, rel=1e-8)
    assert flows["b"] == pytest.approx(-q, rel=1e-8)
    pm = ns.node_pressure("mid") + gas.p_atm
    assert pm**2 == pytest.approx(p1**2 - q * 16 * gas.viscosity * l1 / (math.pi * r1**4), rel=1e-8)


def test_two_identical_branches_stay_identical():
    """(d) two identical actuators fed from one node through one orifice: their pressures
    agree to round-off at every step of the filling."""
    net = Network()
    net.add(PressureSource("src", 1e5), Node("supply"), Orifice("o", C=1e-9, b=0.4), Node("manifold", 5e-7),
            Actuator("left", BladderActuator(n_bladders=3)), Actuator("right", BladderActuator(n_bladders=3)))
    net.connect("src.out", "supply").connect("o.in", "supply").connect("o.out", "manifold")
    net.connect("left.inlet", "manifold").connect("right.inlet", "manifold")
    ns = NetworkStepper(net, fixed_step=5e-4)
    for _ in range(5):
        ns.advance(0.01)
        a, b = ns.channel_pressure("left"), ns.channel_pressure("right")
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * 2e5)
    assert a.max() > 1e4


def test_bad_arguments_are_parameter_errors():
    """Bad settings and names are ParameterErrors naming the argument: a non-positive step,
    an rtol out of range, an unknown channel or node, set_position on a valve that follows a
    schedule or on something that is not a switching valve, a position the valve lacks."""
    net = Network.single_actuator(BladderActuator(n_bladders=2), 1e4, Valve32("v", conductance_m3=1e-12))
    ns = NetworkStepper(net)
    for call, match in ((lambda: ns.advance(0.0), "dt"), (lambda: ns.advance(0.01, fixed_step=-1.0), "fixed_step"),
                        (lambda: NetworkStepper(net, rtol=2.0), "rtol"), (lambda: ns.channel_pressure("x"), "x"),
                        (lambda: ns.node_pressure("nowhere"), "nowhere"), (lambda: ns.set_position("v", "open"),
                                                                           "position"),
                        (lambda: ns.set_position("actuator", "open"), "switching valve")):
        with pytest.raises(ParameterError, match=match):
            call()
    sched = Network.single_actuator(BladderActuator(n_bladders=2), 1e4,
                                    Valve32("v", conductance_m3=1e-12, schedule=((0.0, "supply"),)))
    with pytest.raises(ParameterError, match="schedule"):
        NetworkStepper(sched).set_position("v", "vent")
