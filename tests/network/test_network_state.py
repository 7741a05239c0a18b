"""A saved network state is checked before a stepper takes it: every field finite, of its
network's shape and range (pressures above the floor, t >= 0, counters non-negative
integers, numbers not texts or booleans), its carried gas held by its pressures and equal
to the gas at the start plus the inflow; a state that fails is a ParameterError naming the
field, for both steppers and through ``simulate --state`` and ``--rerun``.
"""

import copy
import json
import math

import pytest
from _nettools import small_network

from pneugym.cli import main
from pneugym.errors import ParameterError
from pneugym.network import save_network
from pneugym.network.batched import BatchedNetworkStepper
from pneugym.network.stepper import NetworkStepper

STEPPERS = {"compiled": BatchedNetworkStepper, "reference": NetworkStepper}


@pytest.fixture(scope="module")
def saved():
    """Each stepper's state after 20 ms of the small network, through JSON."""
    net, out = small_network(), {}
    for name, cls in STEPPERS.items():
        st = cls(net, fixed_step=1e-3)
        st.advance(0.02)
        out[name] = json.loads(json.dumps(st.get_state()))
    return net, out


def _cell(state, name):
    """The (list, index) of the fourth entry of ``name`` (a row per copy when compiled)."""
    arr = state[name]
    return (arr[0], 3) if isinstance(arr[0], list) else (arr, 3)


def _set(field, value):
    def change(state):
        if field in ("x", "gas", "gas_lo"):
            row, k = _cell(state, field)
            row[k] = value if not callable(value) else value(row[k])
        else:
            state[field] = value
    return change


TAMPERED = {
    "x inf": (_set("x", math.inf), "state x["),
    "x nan": (_set("x", math.nan), "state x["),
    "x below -p_atm": (_set("x", -2e5), "state x["),
    "x string": (_set("x", "1e5"), "state x must be an array of real numbers"),
    "x moved from its gas": (_set("x", lambda v: v + 1e3), "does not match its pressures"),
    "gas zero": (_set("gas", 0.0), "state gas["),
    "gas_lo not round-off": (_set("gas_lo", 1e-3), "compensation terms must be below 1e-06"),
    "t nan": (_set("t", math.nan), "state t must be finite"),
    "t 1e300": (_set("t", 1e300), "state t must be in [0, 1e+09] s"),
    "t negative": (_set("t", -1.0), "state t must be in"),
    "t text": (_set("t", "0.1"), "state t must be a real number"),
    "t bool": (_set("t", True), "state t must be a real number"),
    "unknown field": (lambda s: s.update(extra=1), "unknown field(s) 'extra'"),
    "missing field": (lambda s: s.pop("gas_lo"), "missing field(s) gas_lo"),
}


@pytest.mark.parametrize("backend", STEPPERS)
@pytest.mark.parametrize("case", TAMPERED)
def test_a_tampered_state_is_refused_naming_the_field(saved, backend, case):
    net, states = saved
    change, words = TAMPERED[case]
    state = copy.deepcopy(states[backend])
    change(state)
    st = STEPPERS[backend](net, fixed_step=1e-3)
    with pytest.raises(ParameterError) as err:
        st.set_state(state)
    assert words in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("backend", STEPPERS)
def test_the_untouched_state_is_taken_and_continues_bit_for_bit(saved, backend):
    net, states = saved
    a, b = STEPPERS[backend](net, fixed_step=1e-3), STEPPERS[backend](net, fixed_step=1e-3)
    a.advance(0.02)
    b.set_state(copy.deepcopy(states[backend]))
    a.advance(0.01)
    b.advance(0.01)
    assert a.get_state() == b.get_state()


@pytest.mark.parametrize("field, value, words", [
    ("gas0", [0.0], "state gas0[0] must be finite and > 0"),
    ("gas0", [math.nan], "state gas0[0] must be finite"),
    ("inflow", None, "gas0 or inflow was changed"),
    ("counters", -1, "state counters[0, 0] must be an integer in [0, 2^63 - 1], got -1"),
    ("counters", 10**30, "state counters[0, 0] must be an integer"),
    ("counters", True, "state counters[0, 0] must be an integer"),
])
def test_counters_and_gas_totals_of_the_compiled_state_are_checked(saved, field, value, words):
    net, states = saved
    state = copy.deepcopy(states["compiled"])
    if field == "counters":
        state["counters"][0][0] = value
    elif field == "inflow":
        state["inflow"][0][0][0] *= 2.0
    else:
        state[field] = value
    with pytest.raises(ParameterError, match=None) as err:
        BatchedNetworkStepper(net, fixed_step=1e-3).set_state(state)
    assert words in str(err.value)


@pytest.mark.parametrize("field, value, words", [
    ("stats", {"steps": -1}, "state stats.steps must be an integer"),
    ("stats", {"steps": 10**30}, "state stats.steps must be an integer"),
    ("h_last", math.nan, "state h_last must be finite"),
    ("gas0", 0.0, "state gas0 must be > 0"),
    ("total_inflow", [1.0, 0.0], "gas0 or total_inflow was changed"),
])
def test_counts_and_gas_totals_of_the_reference_state_are_checked(saved, field, value, words):
    net, states = saved
    state = copy.deepcopy(states["reference"])
    state[field] = value
    with pytest.raises(ParameterError) as err:
        NetworkStepper(net, fixed_step=1e-3).set_state(state)
    assert words in str(err.value)


def test_simulate_state_and_rerun_refuse_a_tampered_state(tmp_path, capsys):
    """``--state`` from a run whose final_state was changed, and ``--rerun`` of a JSON whose
    initial_state was changed, exit 2 with one line naming the field."""
    net_file = save_network(small_network(), tmp_path / "net.toml")
    run = ["--duration", "0.02", "--dt-out", "0.01", "--fixed-step", "1e-3"]
    first = tmp_path / "first.json"
    assert main(["simulate", "--network", str(net_file), *run, "--json", str(first)]) == 0
    data = json.loads(first.read_text())
    data["final_state"]["x"][0][2] = math.inf
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["simulate", "--network", str(net_file), *run, "--state", str(bad)]) == 2
    assert "state x[0, 2] must be finite" in capsys.readouterr().err
    second = tmp_path / "second.json"
    assert main(["simulate", "--network", str(net_file), *run, "--state", str(first), "--json", str(second)]) == 0
    data = json.loads(second.read_text())
    data["settings"]["initial_state"]["x"] = [[math.nan] * len(data["settings"]["initial_state"]["x"][0])]
    bad.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["simulate", "--rerun", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "state x[0, 0] must be finite" in err and err.count("\n") == 1


def test_a_network_rerun_refuses_unknown_settings(tmp_path, capsys):
    net_file = save_network(small_network(), tmp_path / "net.toml")
    js = tmp_path / "run.json"
    assert main(["simulate", "--network", str(net_file), "--duration", "0.01", "--json", str(js)]) == 0
    data = json.loads(js.read_text())
    data["settings"]["extra"] = 1
    js.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["simulate", "--rerun", str(js)]) == 2
    assert "settings: unknown field(s) 'extra'" in capsys.readouterr().err


def test_a_shut_zero_volume_nodes_round_off_gas_passes_the_compensation_check():
    """A zero-volume node keeps ~1e-28 Pa m^3 of round-off gas with a compensation term of
    the same order: round-off of the whole gas, not of that node's, and a valid state."""
    from pneugym.fluid.scheme import compensation_is_round_off

    gas, lo = [9.8e-6, 9.2e-3, 1.2e-28], [4e-22, -1.5e-18, -1.1e-33]
    assert compensation_is_round_off(gas, lo)
    assert not compensation_is_round_off(gas, [4e-22, -1.5e-18, 1e-15])
    assert not compensation_is_round_off(gas, [1e-9, 0.0, 0.0])


def test_a_state_whose_fields_are_texts_is_named_not_taken_for_the_other_backend(tmp_path, capsys):
    """The backend that saved a state is told by its own fields, so a state whose x is a
    text is refused naming x (it was read as a reference stepper's state)."""
    net_file = save_network(small_network(), tmp_path / "net.toml")
    js = tmp_path / "run.json"
    assert main(["simulate", "--network", str(net_file), "--duration", "0.01", "--json", str(js)]) == 0
    data = json.loads(js.read_text())
    data["final_state"]["x"] = "1e5"
    js.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["simulate", "--network", str(net_file), "--duration", "0.01", "--state", str(js)]) == 2
    assert "state x must be an array of real numbers" in capsys.readouterr().err


def test_a_failed_reference_advance_leaves_the_stepper_as_it_was():
    """The reference stepper puts its own state back when an advance fails (without the
    checks a foreign state gets), so the state after equals the state before."""
    from pneugym.errors import SolverError

    st = NetworkStepper(small_network())
    st.advance(1e-4)
    st.max_steps = 3
    before = st.get_state()
    with pytest.raises(SolverError):
        st.advance(0.05)
    assert st.get_state() == before
