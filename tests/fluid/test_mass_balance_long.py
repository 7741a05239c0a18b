"""The mass balance over long runs with gas flowing through.

Inlet held at 1 bar, far end held at 0, ``BladderActuator(r_channel=1e-3)``: about 10^4
times the gas in the channel passes it every 50 ms control step. Before the fix the
figure drifted linearly with the steps (-4.4e-10 after 2,000 control steps, -4.4e-9 after
20,000, -3.3e-7 after 1.5 M): a Newton update accepted on linearised fluxes added its
boundary correction to the inlet flux, ~9e4 Pa m^3/s, where it was rounded away. Now the
corrections are handed on apart, and the cell gas and the inflow are double-double sums.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneugym.fluid import BladderActuator, FluidStepper, Gas
from pneugym.fluid import scheme as sc


def _through_flow(backend="numba"):
    st = FluidStepper(BladderActuator(r_channel=1e-3).grid(), backend=backend)
    st.set_inlet("pressure", 1e5)
    st.set_outlet("pressure", 0.0)
    return st


def test_through_flow_keeps_the_balance_over_2e4_control_steps():
    st = _through_flow()
    worst = 0.0
    for k in range(20_000):
        st.advance(0.05)
        if k % 1000 == 999:
            worst = max(worst, abs(st.mass_balance_error()[0]))
    # about 10^4 channel contents pass per control step: 2e8 in all
    assert st.inflow[0] < st.mass()[0]  # net inflow: what stayed, not what passed
    assert worst <= 1e-10, worst  # 4.4e-9 before the fix; 8e-18 after
    assert worst <= 1e-14, worst


def test_through_flow_reference_backend_keeps_the_balance():
    st = _through_flow("reference")
    for _ in range(300):
        st.advance(0.05)
    assert abs(st.mass_balance_error()[0]) <= 1e-14, st.mass_balance_error()  # 2.4e-12 before


def test_fill_against_a_held_far_end_keeps_the_balance():
    # The fuzzer's kind of case: four operations with the far end held; the last an
    # 810-bar inlet step into a soft 1.2 mm channel (its gas grows 3e10-fold). The lost
    # boundary corrections gave |mass_balance_error| = 6.0e-4 (2.5e-3 of the gas handled
    # in a run like it); now 4e-12, the round-off of the flux arithmetic of a channel whose
    # first cell relaxes in 1e-21 s at that pressure.
    st = FluidStepper(BladderActuator(r_channel=1.2e-3, youngs=3.1e5).grid(), Gas(p_atm=2.67e5),
                      rtol=1e-3)
    st.set_outlet("pressure", pressure=6.5e3)
    for kind, p, dt in [("sealed", 3.5e4, 0.0015), ("sealed", 1.8e5, 0.13),
                        ("pressure", 474.0, 0.06), ("pressure", 8.1e7, 0.35)]:
        st.set_inlet(kind, pressure=p)
        st.advance(dt)
        assert abs(st.mass_balance_error()[0]) <= 1e-10, (kind, p, st.mass_balance_error())


@pytest.mark.parametrize("add", [sc.dd_add, sc.dd_add.py_func], ids=["compiled", "python"])
def test_double_double_sum_is_exact(add):
    """A total of 1 plus 10^5 increments of 1e-17 (each below half an ulp of 1): a plain
    sum stays at 1; the compensated one holds 1 + 1e-12 to round-off (the one sum that
    kernel and reference share, compiled and as plain Python)."""
    hi, lo = 1.0, 0.0
    plain = 1.0
    for _ in range(100_000):
        hi, lo = add(hi, lo, 1e-17)
        plain += 1e-17
    assert plain == 1.0
    assert abs((hi - 1.0) + lo - 1e-12) <= 1e-24
    assert abs(lo) <= np.spacing(hi) / 2


def test_mass_and_inflow_read_outs_carry_the_compensated_sums():
    st = _through_flow()
    for _ in range(100):
        st.advance(0.05)
    # inflow: the correctly rounded record; mass: the cells' compensated sums
    assert st.inflow[0] == st._state[0, 1]
    assert abs(st._state[0, 6]) <= np.spacing(st.inflow[0]) / 2
    assert st.mass()[0] == pytest.approx(st._cell_gas.sum() + st._cell_lo.sum(), rel=1e-15)
    assert np.any(st._cell_lo != 0.0)  # the cells' rounding errors are kept
    assert np.all(np.abs(st._cell_lo) <= 1e3 * np.spacing(st._cell_gas))


def test_stress_through_flow_case_is_clean():
    from pneugym.bench.stress import run_case, through_flow_case

    res = run_case(through_flow_case(2000))
    assert res.violations == [] and res.steps_run == 2000, res.violations
    assert res.mass_balance <= 1e-14


@pytest.mark.slow
def test_through_flow_keeps_the_balance_over_1e6_control_steps():
    # 10^6 control steps (about 10^6 accepted steps, ~15 s): the required bound, 1e-10 of
    # the gas in the channel (before the fix: -3.3e-7 after 1.5 M)
    st = _through_flow()
    for k in range(1_000_000):
        st.advance(0.05)
    assert st.work()["steps"] >= 1_000_000
    assert abs(st.mass_balance_error()[0]) <= 1e-10, st.mass_balance_error()
