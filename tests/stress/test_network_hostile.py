"""Hostile network descriptions: whatever a file holds, loading it either gives a
valid network or a ParameterError that names the component (or connection) and the field;
never another exception, never a network that breaks a rule of Network.validate.

Descriptions are the random stress networks (pneugym.bench.stress_cases.random_network_case),
mutated: a field set to a hostile value, a connection broken, a valve loop closed, a node
left with one connection, an unknown field.
"""

from __future__ import annotations

import copy
import math

import numpy as np
from _stress_strategies import stress_settings
from hypothesis import given
from hypothesis import strategies as st

from pneugym.bench.stress_cases import random_network_case
from pneugym.errors import ParameterError
from pneugym.network import network_from_dict, network_to_dict

HOSTILE = st.sampled_from([None, [], {}, "x", "1e5", -1, 0, -1.0, 0.0, -1e-300, math.nan, math.inf, -math.inf,
                           1e308, 10**400, True, [1, 2], {"a": 1}, [[0.1]], [["a", "b"]], [[-1.0, "open"]]])
SEEDS = st.integers(0, 2**32 - 1)


def _case(seed: int) -> dict:
    return copy.deepcopy(random_network_case(np.random.default_rng(seed), 4).data)


def _error(data) -> str | None:
    """The ParameterError's message, or None when the description loads (any other
    exception fails the test)."""
    try:
        network_from_dict(data)
    except ParameterError as exc:
        return str(exc)
    return None


@stress_settings(40)
@given(SEEDS)
def test_random_descriptions_load_and_round_trip_exactly(seed):
    """Every stress network is valid and network_to_dict(network_from_dict(d)) is a fixed
    point (the dict form converts exactly both ways)."""
    data = _case(seed)
    once = network_to_dict(network_from_dict(data))
    assert network_to_dict(network_from_dict(once)) == once


@stress_settings(150)
@given(SEEDS, st.data(), HOSTILE)
def test_a_hostile_field_value_names_the_component_and_field(seed, data, value):
    """A field of a component (or of an actuator's bladder table) set to a hostile value
    loads only if the value is valid there; otherwise the error names the component and
    the field."""
    d = _case(seed)
    comp = data.draw(st.sampled_from([c for c in d["components"]]))
    table, fields = comp, [k for k in comp if k not in ("type", "name")]
    if comp["type"] == "actuator" and data.draw(st.booleans()):
        table, fields = comp["bladder"], ["length", "n_bladders", "r_channel", "r_bladder", "w_channel",
                                          "w_bladder", "youngs", "channel_fraction"]
    field = data.draw(st.sampled_from(fields + ["volume_m3", "schedule"]))
    table[field] = value
    msg = _error(d)
    if msg is None:
        return
    assert comp["name"] in msg, msg
    # a field that cannot be there is unknown; one that can is named (C and b are named
    # together when an ISO valve's pair is bad)
    assert field in msg or (field in ("C", "b", "conductance_m3") and "C" in msg), msg


@stress_settings(60)
@given(SEEDS, st.data(), HOSTILE | st.sampled_from(["act1", "act1.inlet", "manifold.x", "a.b.c", "nowhere"]))
def test_a_hostile_connection_names_the_connection(seed, data, value):
    """A connection's port or node set to anything (a bad type, a node where a port goes, a
    port of no component) is a ParameterError naming that connection."""
    d = _case(seed)
    k = data.draw(st.integers(0, len(d["connections"]) - 1))
    d["connections"][k][data.draw(st.sampled_from(["port", "node"]))] = value
    msg = _error(d)
    if msg is not None:
        assert f"connections[{k}]" in msg or "node '" in msg or "port '" in msg, msg


@stress_settings(40)
@given(SEEDS, st.data())
def test_a_node_left_with_one_connection_is_named(seed, data):
    """Dropping one connection of a node that has exactly two leaves a dangling port or a
    node with one connection: the error names the node or the component and port."""
    d = _case(seed)
    counts = {}
    for c in d["connections"]:
        counts[c["node"]] = counts.get(c["node"], 0) + 1
    node = data.draw(st.sampled_from(sorted(n for n, k in counts.items() if k == 2)))
    k = next(i for i, c in enumerate(d["connections"]) if c["node"] == node)
    port = d["connections"].pop(k)["port"]
    msg = _error(d)
    assert msg is not None
    assert f"node {node!r}: has 1 connection" in msg or f"port {port.split('.')[1]!r} is not joined" in msg, msg


@stress_settings(40)
@given(SEEDS)
def test_a_loop_of_valves_with_no_volume_is_refused(seed):
    """A second 2/2 valve beside the 3/2 valve's supply path, with both its nodes at zero
    volume, closes a loop of valves whose flows no gas balance decides: refused, naming the
    valve and its nodes."""
    d = _case(seed)
    for c in d["components"]:
        if c["name"] in ("valve_in", "manifold"):
            c["volume_m3"] = 0.0
    d["components"] = [c for c in d["components"] if c["name"] != "leak"]
    d["connections"] = [c for c in d["connections"] if not c["port"].startswith("leak.")]
    d["components"].append({"type": "valve22", "name": "bypass", "C": 1e-9})
    d["connections"] += [{"port": "bypass.in", "node": "valve_in"}, {"port": "bypass.out", "node": "manifold"}]
    msg = _error(d)
    assert msg is not None and "valve22 'bypass': closes a loop of valves" in msg, msg
    assert "'valve_in'" in msg and "'manifold'" in msg


@stress_settings(40)
@given(SEEDS, st.data(), st.sampled_from([-1.0, -1e-9, 0.0]))
def test_a_negative_or_zero_size_names_the_component_and_field(seed, data, value):
    """A tube length or radius, a bladder radius or wall, a tank volume <= 0, or a node
    volume < 0, is refused naming the component and the field."""
    d = _case(seed)
    sized = [(c, f) for c in d["components"] for f in ("length", "radius", "wall") if f in c]
    sized += [(c["bladder"], f) for c in d["components"] if c["type"] == "actuator" for f in ("r_bladder",)]
    sized += [(c, "volume_m3") for c in d["components"] if c["type"] in ("tank", "node") and value < 0]
    table, field = data.draw(st.sampled_from(sized))
    table[field] = value
    msg = _error(d)
    assert msg is not None and field in msg, msg


@stress_settings(40)
@given(SEEDS, st.data(), st.sampled_from(["lenght", "volume", "presure_pa", "Cv", "extra"]))
def test_an_unknown_field_is_named_with_the_valid_ones(seed, data, field):
    """An unknown field of any component is refused, named, with the valid fields listed."""
    d = _case(seed)
    comp = data.draw(st.sampled_from(d["components"]))
    comp[field] = 1.0
    msg = _error(d)
    assert msg is not None and f"unknown field {field!r}" in msg and comp["name"] in msg and "valid fields" in msg
