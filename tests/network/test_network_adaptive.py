"""The network stepper's adaptive steps and valve switching (pneugym.network.stepper):
each test names what it checks."""

import json

import numpy as np
import pytest

from pneugym.fluid import BladderActuator, FluidStepper
from pneugym.network import LinearValve, Network, Node, PressureSource, Tube, Valve32
from pneugym.network.stepper import NetworkStepper

P_SUPPLY = 5e4
G = 2e-12  # m^3, the valve conductance
ROUND_OFF = 1e-12 * 1.5e5  # Pa: 1e-12 of the absolute pressure scale


def _single(kind: str) -> Network:
    act = BladderActuator(n_bladders=3)
    if kind == "pressure":
        return Network.single_actuator(act, PressureSource("src", P_SUPPLY))
    if kind == "linear":
        return Network.single_actuator(act, PressureSource("src", P_SUPPLY), LinearValve("v", G))
    return Network.single_actuator(act, PressureSource("src", P_SUPPLY), Valve32("v", conductance_m3=G))


def _set_fluid_inlet(fs, kind, position):
    """FluidStepper's inlet for each network of _single (docs/network.md, stepper_boundary)."""
    if kind == "pressure":
        fs.set_inlet("pressure", pressure=P_SUPPLY)
    elif kind == "linear" or position == "supply":
        fs.set_inlet("valve", pressure=P_SUPPLY, conductance=G)
    elif position == "vent":
        fs.set_inlet("valve", pressure=0.0, conductance=G)
    else:
        fs.set_inlet("sealed")


def _compare(kind, positions, fixed_step=None):
    """Run the network and FluidStepper through the same intervals; the largest pressure
    difference over the checkpoints, and both steppers."""
    net = _single(kind)
    ns = NetworkStepper(net, fixed_step=fixed_step)
    fs = FluidStepper(net.components["actuator"].grid(), fixed_step=fixed_step, backend="reference")
    worst = 0.0
    for k, pos in enumerate(positions):
        if kind == "v32":
            ns.set_position("v", pos)
        _set_fluid_inlet(fs, kind, pos)
        dt = 0.0137 * (k + 1)
        ns.advance(dt)
        fs.advance(dt)
        worst = max(worst, float(np.max(np.abs(ns.channel_pressure("actuator") - fs.p[0]))))
    return worst, ns, fs


@pytest.mark.parametrize("kind, positions", [
    ("pressure", ["-"] * 3),
    ("linear", ["-"] * 3),
    ("v32", ["supply", "hold", "vent", "hold", "supply"]),
])
def test_one_actuator_network_equals_fluidstepper_adaptive(kind, positions):
    """A one-actuator network (pressure source; linear valve; Valve32 through supply, hold,
    vent) is FluidStepper's pressure / valve / sealed inlet with adaptive steps at the same
    rtol: the same steps and rejections, the same pressures and inflow to round-off. (The
    valve enters through a zero-volume node settled to round-off, so the network's Newton
    steps are FluidStepper's with that node eliminated.)"""
    worst, ns, fs = _compare(kind, positions)
    assert worst <= ROUND_OFF
    assert ns.stats()["steps"] == fs.work()["steps"]
    assert ns.stats()["rejected"] == fs.work()["rejected_steps"]
    assert ns.source_inflow() == pytest.approx(float(fs.inflow[0]), rel=1e-11)
    assert ns.stats()["steps"] > 10  # it did step (not a skipped rest)


def test_one_actuator_network_equals_fluidstepper_fixed_steps():
    """With fixed steps (Newton to 1e-12) the Valve32 network is FluidStepper's channel to
    round-off, through direct supply -> vent -> supply switches as well."""
    worst, ns, fs = _compare("v32", ["supply", "vent", "supply"], fixed_step=4e-4)
    assert worst <= ROUND_OFF
    assert ns.stats()["steps"] == fs.work()["steps"]
    assert ns.source_inflow() == pytest.approx(float(fs.inflow[0]), rel=1e-11)


def _through_flow_node():
    """docs/network.md's finding: a 1e-8 m^3 node between two rigid tubes passing 1.6e4 Pa m^3/s,
    on which the fixed-step version without linearised acceptance failed (Newton stalled at
    t = 1 ms; measured on commit b285940)."""
    net = Network()
    net.add(PressureSource("high", 3e5), Node("a"), Tube("t1", 0.05, 1e-3, rigid=True, cells=10),
            Node("small", 1e-8), Tube("t2", 0.05, 1e-3, rigid=True, cells=10), Node("b"),
            PressureSource("low", 0.0))
    net.connect("high.out", "a").connect("t1.inlet", "a").connect("t1.far", "small")
    net.connect("t2.inlet", "small").connect("t2.far", "b").connect("low.out", "b")
    return net


@pytest.mark.parametrize("fixed_step", [None, 1e-3])
def test_small_node_with_large_through_flow_converges(fixed_step):
    """The stall of the fixed-step version (Newton stopped at the round-off floor at a small
    node with a large through-flow) is gone: with linearised acceptance the run reaches the
    steady through-flow q = pi (p1^2 - p2^2) / (16 mu (L1 + L2) / r^4), adaptive or fixed,
    with gas minus inflow constant to round-off."""
    ns = NetworkStepper(_through_flow_node(), fixed_step=fixed_step)
    ns.advance(0.1)
    flows = ns.node_flows()
    gas = ns.network.gas
    q = np.pi * ((3e5 + gas.p_atm) ** 2 - gas.p_atm**2) / (16 * gas.viscosity * 0.1 / 1e-3**4)
    assert flows["a"] == pytest.approx(q, rel=1e-6)             # Poiseuille through both tubes
    assert flows["a"] == pytest.approx(-flows["b"], rel=1e-6)   # steady: in = out
    assert abs(ns.mass_balance_error()) <= 1e-12
    assert ns.stats()["max_newton_per_step"] <= 2 * 10


def _switching_net(schedule=()):
    net = Network.single_actuator(BladderActuator(n_bladders=2), PressureSource("src", 8e4),
                                  Valve32("v", C=3e-9, b=0.3, schedule=schedule))
    return net


def test_a_schedule_equals_the_same_positions_set_between_calls():
    """Schedule switch times end intervals: a Valve32 scheduled supply (0.013 s) -> hold
    (0.031 s) -> vent gives bit for bit what set_position gives when called at those
    times."""
    times = ((0.0, "supply"), (0.013, "hold"), (0.031, "vent"))
    a = NetworkStepper(_switching_net(times))
    a.advance(0.06)
    b = NetworkStepper(_switching_net())
    for (t, pos), t_next in zip(times, [0.013, 0.031, 0.06]):
        b.set_position("v", pos)
        b.advance(t_next - b.t)
    assert a.t == b.t == 0.06
    np.testing.assert_array_equal(a.channel_pressure("actuator"), b.channel_pressure("actuator"))
    assert a.positions() == {"v": "vent"}
    assert a.source_inflows() == b.source_inflows()


def test_get_state_set_state_round_trips_through_json():
    """get_state is JSON-able, and a stepper restored from it (through json) continues bit
    for bit as the original (the integrator memory, positions and inflows all carried)."""
    a = NetworkStepper(_switching_net())
    a.set_position("v", "supply")
    a.advance(0.02)
    state = json.loads(json.dumps(a.get_state()))
    b = NetworkStepper(_switching_net())
    b.set_state(state)
    for stepper in (a, b):
        stepper.set_position("v", "vent")
        stepper.advance(0.015)
    np.testing.assert_array_equal(a.channel_pressure("actuator"), b.channel_pressure("actuator"))
    assert a.source_inflows() == b.source_inflows() and a.stats() == b.stats()
    assert a.mass_balance_error() == b.mass_balance_error()
