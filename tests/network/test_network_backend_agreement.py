"""Hostile networks on which the compiled kernel (BatchedNetworkStepper) once failed where the
reference (NetworkStepper) ran, though both take the same decisions (docs/network.md, "The
compiled kernel"): a zero-volume junction behind an almost always choked valve into a huge
linear conductance, and random networks whose 3/2 valve switches at every control step
while a check valve chatters. Each test runs both backends and names the law it guards.
"""

import copy

import numpy as np
import pytest

from pneugym.bench.stress_cases import random_network_case
from pneugym.network import (
    Atmosphere,
    Network,
    Node,
    Tank,
    Tube,
    Valve22,
    network_from_dict,
)
from pneugym.network.batched import BatchedNetworkStepper
from pneugym.network.stepper import NetworkStepper

SAME_WORK = ("steps", "rejected", "newton_iterations")
TANK_PA = 3e5


def _junction_network(b=0.9989):
    """tank (1 nL at 3 bar) -> node a (10 nL) -> 2/2 valve v1 (C 1e-4, critical ratio b) ->
    zero-volume node z -> 2/2 valve v2 (conductance 1 m^3, the largest allowed) -> node b
    (10 nL) -> rigid tube (0.5 m, 1 mm bore, 4 cells) -> atmosphere."""
    net = Network()
    net.add(Tank("tk", 1e-9, initial_pressure_pa=TANK_PA), Node("a", 1e-8),
            Valve22("v1", position="open", C=1e-4, b=b), Node("z", 0.0),
            Valve22("v2", position="open", conductance_m3=1.0), Node("b", 1e-8),
            Tube("t", 0.5, 1e-3, rigid=True, cells=4), Node("ex"), Atmosphere("atm"))
    net.connect("tk.out", "a").connect("v1.in", "a").connect("v1.out", "z").connect("v2.in", "z")
    net.connect("v2.out", "b").connect("t.inlet", "b").connect("t.far", "ex").connect("atm.out", "ex")
    return net


def _run_both(net, dt, n_calls, rtol=1e-4):
    """Both backends advanced by n_calls calls of dt s: {backend: (stats, pressures)}."""
    ref = NetworkStepper(net, rtol=rtol)
    comp = BatchedNetworkStepper(net, batch=1, rtol=rtol)
    for _ in range(n_calls):
        ref.advance(dt)
        comp.advance(dt)
    return {"reference": (ref.stats(), ref.x), "compiled": (comp.stats(), comp.get_state()["x"][0])}


def test_a_junction_behind_a_nearly_always_choked_valve_settles_on_both_backends():
    """Kirchhoff at a zero-volume node, settled by the same safeguarded Newton in both
    backends (sign brackets, bisection where Newton leaves them, stop at round-off): behind
    a valve choked above 0.11 % of pressure drop (b = 0.9989) into a 1 m^3 conductance, the
    compiled settle once left the node unbalanced and failed at 1 ms. Both now run the 3 ms
    and end at the same pressures (within 1e-9 of the tank's), each conserving gas."""
    ref = NetworkStepper(_junction_network(), rtol=1e-4)
    comp = BatchedNetworkStepper(_junction_network(), batch=1, rtol=1e-4)
    for _ in range(3):
        ref.advance(1e-3)
        comp.advance(1e-3)
    x_ref, x_comp = ref.x, np.asarray(comp.get_state()["x"][0])
    assert np.max(np.abs(x_ref - x_comp)) <= 1e-9 * TANK_PA
    assert abs(ref.mass_balance_error()) <= 1e-12
    assert abs(comp.mass_balance_error()[0]) <= 1e-12


def test_a_junction_behind_an_orifice_law_valve_takes_the_same_steps_on_both_backends():
    """The same network with b = 0.5 (the valve's laminar branch near zero drop): the
    kernel transcribes the reference's step loop, so over the first microsecond (the tank
    emptying, 31 steps) both take the same accepted and rejected steps and Newton
    corrections and agree to 1e-9 of the tank pressure."""
    out = _run_both(_junction_network(b=0.5), 5e-7, 2)
    (s_ref, x_ref), (s_comp, x_comp) = out["reference"], out["compiled"]
    assert {k: s_ref[k] for k in SAME_WORK} == {k: s_comp[k] for k in SAME_WORK}
    assert np.max(np.abs(np.asarray(x_ref) - np.asarray(x_comp))) <= 1e-9 * TANK_PA


def _switched_case(seed, n_steps):
    """A random stress network with a check valve branch whose 3/2 valve goes supply, vent,
    supply, ... at every control step (so the check valve opens and shuts each step): its
    description, control step and rtol."""
    rng = np.random.default_rng(seed)
    case = random_network_case(rng, n_steps, max_actuators=3)
    while not any(c["type"] == "check_valve" for c in case.data["components"]):
        case = random_network_case(rng, n_steps, max_actuators=3)
    data = copy.deepcopy(case.data)
    for c in data["components"]:
        if c["name"] == "valve":
            c["position"] = "supply"
            c["schedule"] = [[case.dt * (k + 1), ("vent", "supply")[k % 2]] for k in range(n_steps - 1)]
    return data, case.dt, case.rtol


#: the default suite runs the cheapest cases; the rest (seconds each) run with -m slow
SLOW = pytest.mark.slow


@pytest.mark.parametrize("seed, n_steps", [pytest.param(1, 12, marks=SLOW), (6, 20),
                                           pytest.param(8, 20, marks=SLOW)])
def test_a_valve_switched_every_control_step_takes_the_same_steps_on_both_backends(seed, n_steps):
    """Schedule times k dt against a clock summed over advance(dt) calls: they differ by an
    ulp, and the 1e-16 s sliver of an interval that left made Newton fail at every step size
    (on seed 1 in both backends, on seeds 6 and 8 in the compiled one). A switch within
    round-off of an interval's end acts at that end in both steppers, so both run, with the
    same accepted and rejected steps and Newton corrections, and agree to 1e-9 of the
    largest source pressure."""
    data, dt, rtol = _switched_case(seed, n_steps)
    net = network_from_dict(data)
    scale = max(abs(v) for v in _pressures(data))
    out = _run_both(net, dt, n_steps, rtol)
    (s_ref, x_ref), (s_comp, x_comp) = out["reference"], out["compiled"]
    assert {k: s_ref[k] for k in SAME_WORK} == {k: s_comp[k] for k in SAME_WORK}
    assert np.max(np.abs(np.asarray(x_ref) - np.asarray(x_comp))) <= 1e-9 * scale


def _pressures(data):
    """Every source, regulator and tank pressure of a description (Pa gauge)."""
    return [float(c[k]) for c in data["components"]
            for k in ("pressure_pa", "set_pressure_pa", "initial_pressure_pa") if k in c]


def _stress_network(k, n_steps=20):
    """Network k of ``pneugym bench stress --networks 10 --seed 0``."""
    rng = np.random.default_rng([0, 16])
    for _ in range(k + 1):
        case = random_network_case(rng, n_steps)
    return case


@pytest.mark.parametrize("k", [pytest.param(k, marks=SLOW) if k in (2, 3, 4, 6) else k for k in range(10)])
def test_every_stress_network_takes_the_same_steps_on_both_backends(k):
    """The ten networks of the stress run (scheduled valves, orifices, check valves, tanks,
    regulators): the same accepted and rejected steps and Newton corrections on both
    backends, and pressures within 1e-9 of the largest source pressure. On network 5 the
    compiled Newton once raised a division by zero: a solve whose first residual was zero
    left a zero residual in its contraction memory, which the reference never keeps."""
    case = _stress_network(k)
    out = _run_both(case.network(), case.dt, case.n_steps, case.rtol)
    (s_ref, x_ref), (s_comp, x_comp) = out["reference"], out["compiled"]
    assert {q: s_ref[q] for q in SAME_WORK} == {q: s_comp[q] for q in SAME_WORK}
    scale = max(abs(v) for v in case.bounds())
    assert np.max(np.abs(np.asarray(x_ref) - np.asarray(x_comp))) <= 1e-9 * scale
