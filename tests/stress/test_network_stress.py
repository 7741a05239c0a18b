"""The network family of ``pneugym bench stress``: random networks keep every
invariant, and the checker flags a stepper that breaks one."""

from __future__ import annotations

import numpy as np
import pytest
from _stress_strategies import stress_settings
from hypothesis import given
from hypothesis import strategies as st

from pneugym.bench.stress_cases import NETWORK_BRANCHES, NETWORK_SOURCES, random_network_case
from pneugym.bench.stress_measure import run_network_case
from pneugym.network.stepper import NetworkStepper


def _case(seed, n_steps=3, max_actuators=3):
    return random_network_case(np.random.default_rng(seed), n_steps, max_actuators=max_actuators)


def test_the_generator_draws_every_source_and_branch():
    """Over 60 draws every source kind and every branch kind appears, tubes span 1 cm - 2 m,
    and the valves get schedules (the family covers every component)."""
    rng = np.random.default_rng(0)
    cases = [random_network_case(rng, 10) for _ in range(60)]
    assert {c.source for c in cases} == set(NETWORK_SOURCES)
    kinds = {comp["type"] for c in cases for comp in c.data["components"]}
    assert {"tube", "orifice", "check_valve", "valve22", "valve32", "tank", "regulator"} <= kinds
    assert any(comp["name"].startswith("line") for c in cases for comp in c.data["components"])  # branch tubes
    assert len(NETWORK_BRANCHES) == 5
    lengths = [comp["length"] for c in cases for comp in c.data["components"] if comp["type"] == "tube"]
    assert 0.01 <= min(lengths) < 0.05 and 1.0 < max(lengths) <= 2.0
    assert max(c.data["components"].__len__() for c in cases) > 20
    assert any(c.schedule for c in cases)
    lo, hi = cases[0].bounds()
    assert lo == 0.0 and hi > 0


@stress_settings(6)
@given(st.integers(0, 2**32 - 1))
def test_random_networks_keep_every_invariant(seed):
    """No NaN, no gas lost (mass balance <= 1e-10), pressures inside the sources' and the
    rest state's range, Newton iterations per attempt bounded, only SolverError out of
    advance: over random networks of up to 3 actuators, 3 control steps each."""
    r = run_network_case(_case(seed))
    assert not r.violations, r.violations
    assert r.steps > 0 and r.newton > 0
    assert r.mass_balance <= 1e-10


def test_a_zero_first_residual_is_no_division_by_zero():
    """Regression (seed 728: a pressure source, a 3 cm supply line, 3 actuators, 0.12 s
    control steps): a stage whose first Newton residual is exactly zero once made the
    contraction ratio divide by zero; advance must raise nothing but SolverError."""
    r = run_network_case(_case(728))
    assert r.exception is None, r.exception
    assert not r.violations, r.violations


def test_the_checker_flags_lost_gas_and_an_excursion(monkeypatch):
    """A stepper that reports 1e-8 more gas than it carries breaks mass_balance; one whose
    node pressures sit 1 bar above every source breaks max_principle: the checker must see
    both (it is not a test that cannot fail)."""
    case = _case(3, n_steps=2, max_actuators=1)
    assert not run_network_case(case).violations
    gas = NetworkStepper.mass_balance_error
    monkeypatch.setattr(NetworkStepper, "mass_balance_error", lambda self: gas(self) + 1e-8)
    assert {v["invariant"] for v in run_network_case(case).violations} == {"mass_balance"}
    monkeypatch.setattr(NetworkStepper, "mass_balance_error", gas)
    node = NetworkStepper.node_pressure
    monkeypatch.setattr(NetworkStepper, "node_pressure", lambda self, name: node(self, name) + 1e5 + case.bounds()[1])
    assert {v["invariant"] for v in run_network_case(case).violations} == {"max_principle"}


@pytest.mark.slow
def test_many_random_networks_keep_every_invariant():
    """The command's family at its default size: 20 networks of up to 8 actuators, 20
    control steps each (pneugym bench stress --networks 20)."""
    rng = np.random.default_rng([0, 16])
    bad = [r for r in (run_network_case(random_network_case(rng, 20)) for _ in range(20)) if r.violations]
    assert not bad, [(r.label, r.violations[:2]) for r in bad]


def _stress_command_case(k, n_steps):
    """Network case k of ``pneugym bench stress --networks 40 --steps 20 --seed 0``, cut
    to n_steps control steps."""
    import dataclasses

    rng = np.random.default_rng([0, 16])
    cases = [random_network_case(rng, 20) for _ in range(k + 1)]
    return dataclasses.replace(cases[k], n_steps=n_steps)


def test_coupled_zero_volume_nodes_settle():
    """Regression (stress run, network 20: a regulator, a zero-volume manifold joined to the
    zero-volume node of act5 by an open 2/2 valve): the inflows of each zero-volume node sum
    to zero (Kirchhoff) only if settling does not bracket one node by the signs it saw
    before its neighbour moved; that stale bracket left them unsettled and Newton failed at
    every step size."""
    case = _stress_command_case(20, 4)
    assert "regulator actuators=6" in case.label()
    r = run_network_case(case)
    assert r.solver_error is None, r.solver_error
    assert not r.violations, r.violations
    assert r.steps_run == 4 and r.mass_balance <= 1e-10


def test_a_shut_zero_volume_node_keeps_its_round_off_gas():
    """Regression (stress run, network 27: the 3/2 valve goes to hold, so the zero-volume
    manifold's only open face is a check valve that shuts): the node's carried gas is
    round-off (-5e-25 Pa m^3) that no pressure can pass on, so its row must count in the
    Newton norm with weight 1, not its vanishing diagonal (an unsatisfiable 1/round-off
    residual); the gas balance stays exact (<= 1e-10)."""
    case = _stress_command_case(27, 16)
    assert "pressure actuators=1" in case.label()
    r = run_network_case(case)
    assert r.solver_error is None, r.solver_error
    assert not r.violations, r.violations
    assert r.steps_run == 16 and r.mass_balance <= 1e-10
