"""Set points driven during a run: ``set_pressure`` of a pressure source (a step in its
boundary pressure) and of a regulator (a first-order lag toward the new set pressure from
what it gives at that moment, p(t) = p0 + (p_set - p0)(1 - exp(-(t - t0)/lag))), in both
steppers, one value or one per copy; the set points travel with the state, and a bad one is
a ParameterError naming the component and the range.
"""

import json
import math

import numpy as np
import pytest
from _nettools import small_network

from pneugym.errors import ParameterError
from pneugym.fluid import BladderActuator
from pneugym.network import Actuator, Network, Node, PressureSensor, Regulator, Tube
from pneugym.network.batched import BatchedNetworkStepper
from pneugym.network.stepper import NetworkStepper

LAG_S = 0.05


def regulator_network():
    """regulator (2 bar, lag 50 ms) -> 0.3 m line -> 3-bladder actuator."""
    net = Network()
    net.add(Regulator("reg", 2e5, lag_s=LAG_S, max_flow=10.0), Node("out"),
            Tube("line", 0.3, 1e-3, 3e-4, 5e7, cells=6), Node("fitting", 1e-7),
            Actuator("act", BladderActuator(n_bladders=3)), PressureSensor("p_out", "out"))
    net.connect("reg.out", "out").connect("line.inlet", "out").connect("line.far", "fitting")
    return net.connect("act.inlet", "fitting").validate()


def test_regulator_output_follows_its_lag_from_where_it_was():
    """Eq. of a first-order lag: after set_pressure at t0 the regulator's held output is
    p0 + (p_new - p0)(1 - exp(-(t - t0)/lag)), continuous at t0, in both steppers."""
    for cls in (BatchedNetworkStepper, NetworkStepper):
        st = cls(regulator_network())
        st.advance(0.03)
        before = float(np.asarray(st.node_pressure("reg")).ravel()[0])
        assert math.isclose(before, 2e5 * -math.expm1(-0.03 / LAG_S), rel_tol=1e-12)
        st.set_pressure("reg", 5e4)
        assert math.isclose(float(np.asarray(st.node_pressure("reg")).ravel()[0]), before, rel_tol=1e-12)
        st.advance(0.04)
        want = before + (5e4 - before) * -math.expm1(-0.04 / LAG_S)
        assert math.isclose(float(np.asarray(st.node_pressure("reg")).ravel()[0]), want, rel_tol=1e-12)


def test_compiled_and_reference_agree_with_set_points_driven_every_step():
    """The same regulator and source set points, changed every 20 ms: both steppers give the
    same pressures (to round-off) and each conserves the gas (mass balance)."""
    rng = np.random.default_rng(3)
    nets = {"reg": regulator_network(), "src": small_network()}
    for name, net in nets.items():
        fast, ref = BatchedNetworkStepper(net, rtol=1e-5), NetworkStepper(net, rtol=1e-5)
        for _ in range(8):
            p = float(rng.uniform(0.0, 2e5))
            fast.set_pressure(name, p)
            ref.set_pressure(name, p)
            fast.advance(0.02)
            ref.advance(0.02)
        gap = np.max(np.abs(fast.channel_pressure("act")[0] - ref.channel_pressure("act")))
        assert gap < 1e-6 * 2e5, (name, gap)
        assert abs(fast.mass_balance_error()[0]) < 1e-12 and abs(ref.mass_balance_error()) < 1e-12


def test_one_set_pressure_per_copy_equals_one_stepper_each():
    """(B,) set pressures: copy c gives what a one-copy stepper given p[c] gives, bit for bit."""
    net = regulator_network()
    values = [3e4, 1.5e5, 2.5e5]
    batch = BatchedNetworkStepper(net, batch=3)
    batch.advance(0.01)
    batch.set_pressure("reg", values)
    batch.advance(0.05)
    for c, p in enumerate(values):
        one = BatchedNetworkStepper(net)
        one.advance(0.01)
        one.set_pressure("reg", p)
        one.advance(0.05)
        assert np.array_equal(batch.channel_pressure("act")[c], one.channel_pressure("act")[0])
    assert batch.set_points()["reg"].tolist() == values


def test_set_points_travel_with_the_state():
    """A state saved after set_pressure (through JSON) goes on bit for bit in a fresh stepper;
    a state without the held table (older files) takes the network's own set points."""
    net = regulator_network()
    for cls in (BatchedNetworkStepper, NetworkStepper):
        a = cls(net)
        a.advance(0.02)
        a.set_pressure("reg", 7e4)
        a.advance(0.01)
        saved = json.loads(json.dumps(a.get_state()))
        b = cls(net)
        b.set_state(saved)
        a.advance(0.03)
        b.advance(0.03)
        assert np.array_equal(a.channel_pressure("act"), b.channel_pressure("act"))
        old = {k: v for k, v in saved.items() if k != "held"}
        c = cls(net)
        c.set_state(old)
        assert np.ravel(c.set_points()["reg"])[0] == 2e5
    for cls in (BatchedNetworkStepper, NetworkStepper):  # a stepped source travels too
        a = cls(small_network())
        a.advance(0.01)
        a.set_pressure("src", 5e4)
        a.advance(0.01)
        b = cls(small_network())
        b.set_state(json.loads(json.dumps(a.get_state())))
        a.advance(0.01)
        b.advance(0.01)
        assert np.array_equal(a.channel_pressure("act"), b.channel_pressure("act"))


@pytest.mark.parametrize("cls", [BatchedNetworkStepper, NetworkStepper])
def test_bad_set_points_are_refused_by_name(cls):
    st = cls(regulator_network())
    with pytest.raises(ParameterError, match="no pressure_source or regulator named 'line'"):
        st.set_pressure("line", 1e5)
    with pytest.raises(ParameterError, match="regulator 'reg' set_pressure_pa must be"):
        st.set_pressure("reg", -3e5)
    with pytest.raises(ParameterError, match="regulator 'reg' set_pressure_pa"):
        st.set_pressure("reg", math.nan)
    state = json.loads(json.dumps(st.get_state()))
    state["held"]["t0"] = [1.0] if cls is NetworkStepper else [[1.0]]
    with pytest.raises(ParameterError, match="state held.t0"):
        cls(regulator_network()).set_state(state)


def test_a_batch_refuses_the_wrong_number_of_set_pressures():
    st = BatchedNetworkStepper(small_network(), batch=2)
    with pytest.raises(ParameterError, match=r"shape \(2,\)"):
        st.set_pressure("src", [1e5, 1e5, 1e5])
