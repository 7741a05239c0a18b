"""Flow through the network's components in the reference stepper (pneugym.network.stepper):
mass balance, closed-form steady flows, symmetry, check valves, junctions, regulators.
Each test names the law it checks."""

import math

import numpy as np
import pytest

from pneugym.errors import ParameterError
from pneugym.fluid import BladderActuator
from pneugym.fluid import scheme as sc
from pneugym.network import (
    Actuator,
    Atmosphere,
    CheckValve,
    FlowSensor,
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
)
from pneugym.network.stepper import NetworkStepper


def _draining_network():
    """A tank (2e-6 m^3 at 4 bar) empties through a choked orifice into a zero-volume
    junction, on through a check valve into a manifold and an actuator; a 2/2 dump valve
    (scheduled) and an action-driven 3/2 valve (a 2 bar supply, or a vent) on the way."""
    net = Network()
    net.add(Tank("tank", 2e-6, initial_pressure_pa=4e5), Node("tank_port"), Orifice("o1", C=1e-9, b=0.3),
            Node("junction"), CheckValve("cv", C=2e-9, b=0.3, cracking_pressure_pa=2e3),
            Node("manifold", 1e-6), Actuator("act", BladderActuator(n_bladders=3)),
            Valve22("dump", schedule=((0.03, "open"), (0.05, "closed")), C=5e-10),
            Node("exhaust"), Atmosphere("atm"), PressureSource("src", 2e5), Node("src_node"),
            Valve32("v", C=1e-9, b=0.3))
    for port, node in [("tank.out", "tank_port"), ("o1.in", "tank_port"), ("o1.out", "junction"),
                       ("cv.in", "junction"), ("cv.out", "manifold"), ("act.inlet", "manifold"),
                       ("dump.in", "manifold"), ("dump.out", "exhaust"), ("atm.out", "exhaust"),
                       ("src.out", "src_node"), ("v.supply", "src_node"), ("v.work", "junction"),
                       ("v.vent", "exhaust")]:
        net.connect(port, node)
    return net


def test_gas_minus_source_inflow_is_constant_through_switching_choking_and_a_tank_emptying():
    """Mass balance: gas in the network (tank, nodes, cells) minus the gas the sources and
    the atmosphere passed stays constant to <= 1e-10 of the gas, through a choked orifice
    (tank at 5 bar abs into 1 bar: ratio 0.2 < b), a check valve, a scheduled 2/2 and an
    action-driven 3/2 valve switching, while the tank runs empty -- with adaptive steps
    that converge (Newton iterations in stats())."""
    ns = NetworkStepper(_draining_network())
    choked = ns.node_pressure("tank") + ns.p_atm > (ns.node_pressure("junction") + ns.p_atm) / 0.3
    for pos, until in (("hold", 0.02), ("supply", 0.04), ("vent", 0.12)):
        ns.set_position("v", pos)
        while ns.t < until - 1e-12:
            ns.advance(5e-3)
            assert abs(ns.mass_balance_error()) <= 1e-10
            assert ns.valve_flows()["cv"] >= 0.0
    assert choked
    assert ns.node_pressure("tank") < 0.05 * 4e5                  # the tank ran empty
    inflows = ns.source_inflows()
    assert abs(inflows["src"]) > 1e-3 and inflows["atm"] < -0.5 * 2e-6 * 4e5  # both passed gas
    stats = ns.stats()
    assert stats["steps"] > 0 and 0 < stats["max_newton_per_step"] <= 2 * sc.NEWTON_MAX_ITER
    assert stats["newton_iterations"] >= 2 * stats["steps"]


def _poiseuille_q(p1, p2, gas, resistance):
    """q = pi (p1^2 - p2^2) / (16 mu R), R = L / r^4 of the path (series add, parallel add
    as conductances), p absolute: the drop of p^2 along a rigid tube is 16 mu L q / (pi r^4)."""
    return math.pi * (p1**2 - p2**2) / (16.0 * gas.viscosity * resistance)


def test_steady_flow_through_rigid_tubes_in_series_and_parallel_matches_poiseuille():
    """Two rigid tubes in parallel between a held 2 bar node and a zero-volume junction, then
    a third in series through a node with a volume to a held 0.2 bar: at steady state the
    flow is the closed form with the parallel resistance 1 / sum(r_i^4 / L_i) in series with
    L_3 / r_3^4, and the junction's p^2 lies where the closed form puts it (adaptive steps)."""
    tubes = {"t1": (0.2, 1e-3), "t2": (0.1, 0.6e-3), "t3": (0.15, 0.8e-3)}
    net = Network()
    net.add(PressureSource("high", 2e5), Node("a"), Node("j"), Node("mid", 1e-6), Node("b"),
            PressureSource("low", 2e4), Tube("t4", 0.05, 2e-3, rigid=True, cells=4),
            *[Tube(k, L, r, rigid=True, cells=8) for k, (L, r) in tubes.items()])
    for port, node in [("high.out", "a"), ("t1.inlet", "a"), ("t2.inlet", "a"), ("t1.far", "j"), ("t2.far", "j"),
                       ("t4.inlet", "j"), ("t4.far", "mid"), ("t3.inlet", "mid"), ("t3.far", "b"),
                       ("low.out", "b")]:
        net.connect(port, node)
    ns = NetworkStepper(net)
    ns.advance(0.05)
    gas = net.gas
    p1, p2 = 2e5 + gas.p_atm, 2e4 + gas.p_atm
    r_par = 1.0 / sum(r**4 / L for L, r in (tubes["t1"], tubes["t2"]))
    r_ser = tubes["t3"][0] / tubes["t3"][1] ** 4 + 0.05 / 2e-3**4
    q = _poiseuille_q(p1, p2, gas, r_par + r_ser)
    flows = ns.node_flows()
    assert flows["a"] == pytest.approx(q, rel=1e-9)
    assert flows["b"] == pytest.approx(-q, rel=1e-9)
    pj = ns.node_pressure("j") + gas.p_atm
    assert pj**2 == pytest.approx(p1**2 - q * 16 * gas.viscosity * r_par / math.pi, rel=1e-8)


def test_symmetric_branches_stay_identical():
    """Two identical actuators on a zero-volume manifold behind an orifice and a scheduled
    Valve22 (open, closed, open again): their pressures agree to round-off at every
    checkpoint with adaptive steps (symmetric data, symmetric solution)."""
    net = Network()
    net.add(PressureSource("src", 1e5), Node("supply"), Valve22("gate", position="open",
                                                                 schedule=((0.02, "closed"), (0.03, "open")),
                                                                 C=2e-9), Node("mid", 1e-7),
            Orifice("o", C=1e-9, b=0.4), Node("manifold"), Actuator("left", BladderActuator(n_bladders=3)),
            Actuator("right", BladderActuator(n_bladders=3)))
    for port, node in [("src.out", "supply"), ("gate.in", "supply"), ("gate.out", "mid"), ("o.in", "mid"),
                       ("o.out", "manifold"), ("left.inlet", "manifold"), ("right.inlet", "manifold")]:
        net.connect(port, node)
    ns = NetworkStepper(net)
    for _ in range(8):
        ns.advance(0.005)
        a, b = ns.channel_pressure("left"), ns.channel_pressure("right")
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * 2e5)
    assert a.max() > 1e3


def test_a_check_valve_never_lets_gas_back():
    """A check valve between a node whose supply switches between 2 bar and a vent every
    10 ms and a closed volume: its flow is >= 0 at every checkpoint, and the volume's gas
    never falls (no step lets gas back, not even through fluxes linearised across the
    valve's shutting), nor its pressure beyond Newton's tolerance, while upstream falls
    below it."""
    schedule = tuple((0.01 * k, "supply" if k % 2 == 0 else "vent") for k in range(8))
    net = Network()
    net.add(PressureSource("src", 2e5), Node("s"), Atmosphere("atm"), Node("e"),
            Valve32("up", C=2e-9, b=0.3, schedule=schedule), Node("u", 1e-7), CheckValve("cv", C=1e-9, b=0.3),
            Node("d", 2e-6), Tube("stub", 0.05, 1e-3, rigid=True, cells=4, far_end="sealed"))
    for port, node in [("src.out", "s"), ("up.supply", "s"), ("atm.out", "e"), ("up.vent", "e"),
                       ("up.work", "u"), ("cv.in", "u"), ("cv.out", "d"), ("stub.inlet", "d")]:
        net.connect(port, node)
    ns = NetworkStepper(net)
    closed = [ns.layout.index["d"]] + list(range(ns.layout.channels[0].lo, ns.layout.n_cells))
    last, last_gas, reversed_ = -math.inf, -math.inf, False
    while ns.t < 0.08 - 1e-12:
        ns.advance(1e-3)
        assert ns.valve_flows()["cv"] >= 0.0
        gas = math.fsum(ns._gas[closed]) + math.fsum(ns._gas_lo[closed])
        assert gas >= last_gas - 1e-12 * gas   # the closed side's carried gas: round-off
        pd = ns.node_pressure("d")
        # its pressure holds that gas to Newton's tolerance (a fraction of atol)
        assert pd >= last - 1e-7 * (pd + ns.p_atm)
        last, last_gas = pd, gas
        reversed_ |= ns.node_pressure("u") < pd - 1e4
    assert reversed_ and last > 5e4


def test_a_zero_volume_junctions_inflows_sum_to_zero():
    """A zero-volume junction fed by one orifice and drained by two into different volumes:
    at every checkpoint its inflow equals its outflows to round-off (the node's balance,
    an algebraic row, holds exactly), while the flows change several-fold."""
    net = Network()
    net.add(PressureSource("src", 3e5), Node("s"), Orifice("feed", C=2e-9, b=0.3), Node("j"),
            Orifice("o1", C=1e-9, b=0.5), Orifice("o2", C=3e-10, b=0.2), Node("v1", 1e-6), Node("v2", 3e-6),
            Tube("t1", 0.02, 1e-3, rigid=True, cells=3, far_end="sealed"),
            Tube("t2", 0.02, 1e-3, rigid=True, cells=3, far_end="sealed"))
    for port, node in [("src.out", "s"), ("feed.in", "s"), ("feed.out", "j"), ("o1.in", "j"), ("o2.in", "j"),
                       ("o1.out", "v1"), ("o2.out", "v2"), ("t1.inlet", "v1"), ("t2.inlet", "v2")]:
        net.connect(port, node)
    ns = NetworkStepper(net)
    seen = []
    for _ in range(10):
        ns.advance(4e-3)
        q = ns.valve_flows()
        assert abs(q["feed"] - q["o1"] - q["o2"]) <= 1e-13 * q["feed"]
        seen.append(q["feed"])
    assert max(seen) > 3 * min(seen)


def test_a_regulator_follows_its_lag_and_never_exceeds_its_flow_limit():
    """A regulator (1 bar, lag 20 ms, max_flow 40 Pa m^3/s) filling a 1e-4 m^3 tank: its
    output is p_set (1 - exp(-t / lag)) exactly, its flow never exceeds max_flow (a tanh
    saturation) and is near it while the tank lags far behind, the gas it passed is at
    most max_flow t, and the tank settles at the set pressure."""
    reg = Regulator("reg", 1e5, lag_s=0.02, max_flow=40.0)
    net = Network()
    net.add(reg, Node("out"), Tank("tank", 1e-4), Tube("stub", 0.02, 1e-3, rigid=True, cells=3, far_end="sealed"))
    net.connect("reg.out", "out").connect("tank.out", "out").connect("stub.inlet", "out")
    ns = NetworkStepper(net)
    saturated = False
    while ns.t < 0.6 - 1e-12:
        ns.advance(0.01)
        assert ns.node_pressure("reg") == pytest.approx(1e5 * -math.expm1(-ns.t / 0.02), rel=1e-14)
        q = ns.valve_flows()["reg"]
        assert q <= reg.max_flow
        assert ns.source_inflows()["reg"] <= reg.max_flow * ns.t
        saturated |= q > 0.95 * reg.max_flow
        assert abs(ns.mass_balance_error()) <= 1e-10
    assert saturated
    assert ns.node_pressure("tank") == pytest.approx(1e5, abs=5.0)
    assert 0 < ns.stats()["max_newton_per_step"] <= 2 * sc.NEWTON_MAX_ITER


def test_a_tank_on_a_held_node_is_refused():
    """A tank on a node a pressure source holds would never change: Network.validate says
    so, naming the tank and the source."""
    net = Network()
    net.add(Tank("k", 1e-3), PressureSource("src", 1e5), Node("n"), Tube("t", 0.1, 1e-3, rigid=True, far_end="sealed"))
    net.connect("k.out", "n").connect("src.out", "n").connect("t.inlet", "n")
    with pytest.raises(ParameterError, match="tank 'k'.*held by 'src'"):
        net.validate()


def test_sensors_read_what_they_name():
    """read_sensors: a pressure sensor at a bladder reads Grid.probe of the actuator's cells
    at that bladder's centre (bladder_pressures), one at a node its pressure, one at a
    channel without a bladder its far-end cell; a flow sensor at a Valve32 reads the net
    flow into its work port (valve_flows), which is the supply path's flow in "supply"."""
    net = Network.single_actuator(BladderActuator(n_bladders=4), PressureSource("src", 6e4),
                                  Valve32("v", position="supply", C=2e-9, b=0.3))
    net.add(PressureSensor("p_b2", "actuator", bladder=2), PressureSensor("p_tip", "actuator"),
            PressureSensor("p_in", "inlet"), FlowSensor("q_v", "v"))
    ns = NetworkStepper(net)
    ns.advance(0.03)
    read = ns.read_sensors()
    cells = ns.channel_pressure("actuator")
    grid = net.components["actuator"].grid()
    assert read["p_b2"] == ns.bladder_pressures("actuator")[2] == grid.probe(cells)[2]
    assert read["p_tip"] == cells[-1] and read["p_in"] == ns.node_pressure("inlet")
    assert read["q_v"] == ns.valve_flows()["v"] > 0.0
    assert cells[0] > read["p_b2"] > read["p_tip"] > 0.0     # filling from the inlet
