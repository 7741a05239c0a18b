"""Bounds of the stepper: step counts, interruptible compiled
work, the atol range, the rest test, the cells' floor, and what a SolverError says."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from pneugym.errors import ParameterError, SolverError
from pneugym.fluid import BladderActuator, FluidStepper, Gas, SegmentedChannel
from pneugym.fluid import scheme as sc


def _snapshot(st):
    return (st.t, st.p.copy(), st._cell_gas.copy(), st._cell_lo.copy(), st._state.copy(),
            st.inlet_pressure())


def _same(a, b):
    return a[0] == b[0] and all(np.array_equal(x, y) for x, y in zip(a[1:], b[1:]))


# --- item 3: step counts and Ctrl-C --------------------------------------------------------

@pytest.mark.parametrize("fixed_step", [1e-300, 1e-9])
def test_a_fixed_step_too_small_for_the_interval_is_refused_up_front(fixed_step):
    st = FluidStepper(BladderActuator().grid(), fixed_step=fixed_step)
    st.set_inlet("pressure", 1e5)
    t = time.perf_counter()
    with pytest.raises(ParameterError, match=r"fixed_step=.*max_steps=1,000,000.*fixed_step >= 5e-08 s"):
        st.advance(0.05)  # never returned before (5e298 steps; 5e7 for 1e-9)
    assert time.perf_counter() - t < 1.0
    assert st.t == 0.0
    if fixed_step == 1e-9:
        st.advance(1e-5)  # 1e4 steps of 1e-9 s: within the bound
        assert st.t == 1e-5


def test_max_steps_bounds_an_adaptive_call_and_leaves_the_state_as_it_was():
    st = FluidStepper(BladderActuator().grid(), max_steps=50)
    st.set_inlet("pressure", 1e5)
    before = _snapshot(st)
    with pytest.raises(SolverError, match=r"more than max_steps=50 steps.*larger max_steps"):
        st.advance(1.0)
    assert _same(before, _snapshot(st))
    st.max_steps = sc.MAX_STEPS_PER_CALL
    st.advance(1.0)  # the same call, with the default bound
    assert st.t == 1.0


@pytest.mark.parametrize("bad", [0, -1, 2.5, "many", 10**13])
def test_max_steps_is_checked(bad):
    with pytest.raises(ParameterError, match="max_steps"):
        FluidStepper(BladderActuator().grid(), max_steps=bad)


@pytest.mark.parametrize("parallel,batch", [(False, 1), (True, 3)])
def test_chunked_calls_give_the_same_numbers_bit_for_bit(parallel, batch):
    def run(chunk):
        st = FluidStepper([BladderActuator().grid()] * batch, rtol=1e-6, parallel=parallel)
        if chunk:
            st._chunk = chunk  # return to Python every `chunk` step attempts
        st.set_outlet("pressure", 2e4)
        rng = np.random.default_rng(1)
        for k in range(8):
            st.set_inlet("pressure" if k % 3 else "valve", float(rng.uniform(0, 1e5)))
            st.advance(0.3)
        return st

    a, b = run(None), run(3)
    assert a.work()["steps"] > 100 * 3  # many chunks
    assert np.array_equal(a.p, b.p) and np.array_equal(a.mass(), b.mass())
    assert np.array_equal(a.inflow, b.inflow) and np.array_equal(a._state, b._state)
    assert a.work() == b.work()


def _interrupt_after(seconds):
    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    return old


@pytest.mark.parametrize("backend", ["numba", "reference"])
def test_ctrl_c_interrupts_a_long_call_and_leaves_the_state_as_it_was(backend):
    cells = 1000 if backend == "numba" else 60

    def stepper():
        st = FluidStepper(SegmentedChannel.uniform(0.1, 50e-6, 5e-6, 1e7, cells).grid(),
                          fixed_step=1e-5, backend=backend)
        st.set_inlet("pressure", 1e5)
        st.advance(1e-4)
        st.set_inlet("pressure", 3e5)
        return st

    st = stepper()
    before = _snapshot(st)
    old = _interrupt_after(0.3)
    t = time.perf_counter()
    try:
        with pytest.raises(KeyboardInterrupt):
            st.advance(9.0)  # 9e5 fixed steps: tens of seconds of work
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert time.perf_counter() - t < 3.0  # a chunk is ~0.1 s of work
    assert _same(before, _snapshot(st))
    # and the stepper goes on as if the call had never been made
    fresh = stepper()
    for s in (st, fresh):
        s.advance(1e-4)
    assert np.array_equal(st.p, fresh.p) and np.array_equal(st.inflow, fresh.inflow)


# --- item 6a: atol and the rest test ---------------------------------------------------------

@pytest.mark.parametrize("atol", [1e8, 1e-300, 2e3])
def test_atol_outside_its_range_is_a_parameter_error(atol):
    with pytest.raises(ParameterError, match=r"atol must be in \[1e-07, 1000\] Pa"):
        FluidStepper(BladderActuator().grid(), atol=atol)


def test_atol_range_follows_p_atm():
    FluidStepper(BladderActuator().grid(), Gas(p_atm=1e6), atol=5e3)
    with pytest.raises(ParameterError, match="atol"):
        FluidStepper(BladderActuator().grid(), Gas(p_atm=1e3), atol=50.0)


@pytest.mark.parametrize("backend", ["numba", "reference"])
def test_a_large_atol_does_not_hide_an_inlet_jump(backend):
    # atol = 1 % of p_atm and rest_tolerance 1: the rest test allowed a 1000 Pa
    # disagreement, so a 500 Pa inlet step took 0 steps and left the pressure at 0
    st = FluidStepper(BladderActuator().grid(), atol=1e3, rest_tolerance=1.0, backend=backend)
    st.set_inlet("pressure", 500.0)
    assert not st.at_rest()[0] and not st.all_at_rest()
    st.advance(10.0)
    assert st.work()["steps"] > 0
    assert st.p.min() > 450.0


def test_the_rest_test_is_unchanged_with_the_automatic_atol():
    st = FluidStepper(BladderActuator().grid())
    st.set_inlet("pressure", 1e5)
    st.advance(300.0)
    assert st.all_at_rest() and st.at_rest()[0]
    steps = st.work()["steps"]
    st.advance(0.05)
    assert st.work()["steps"] == steps  # skipped


# --- item 6b: the cells' floor ----------------------------------------------------------------

@pytest.mark.parametrize("backend", ["numba", "reference"])
def test_no_cell_goes_below_the_collapse_pressure(backend):
    # The reported case was youngs=1e-3 (collapse at -5e-6 Pa; E below 1 Pa is now refused at
    # construction). With youngs=1 the bladders collapse at -5e-3 Pa, still far inside the
    # maximum-principle slack (atol = 20 Pa): hold -4.5e-3 Pa, then a valve to 2 bar. A step
    # that leaves a cell below the floor is retried smaller.
    st = FluidStepper(BladderActuator(youngs=1.0).grid(), backend=backend)
    assert st.cell_floor[0] == pytest.approx(-5e-3)
    st.set_inlet("pressure", -4.5e-3)
    for _ in range(5):
        st.advance(0.05)
    st.set_inlet("valve", 2e5)
    for _ in range(5):
        try:
            st.advance(0.05)
        except SolverError as exc:  # the documented answer when no step can keep it
            assert "floor" in str(exc)
            break
        assert st.p.min() > st.cell_floor[0]


# --- item 8: what a SolverError says -----------------------------------------------------------

def test_a_viscosity_no_solver_can_follow_is_refused_before_any_step():
    # A hostile run drove the solver into a SolverError with a viscosity of 1e-300 Pa s (a
    # relaxation time far below the time resolution). Gas now refuses it, naming the range;
    # the lowest allowed viscosity still advances.
    with pytest.raises(ParameterError, match=r"viscosity must be in \[1e-07, 1\] Pa s"):
        Gas(viscosity=1e-300)
    st = FluidStepper(BladderActuator().grid(), Gas(viscosity=1e-7))
    st.set_inlet("pressure", 1e5)
    st.advance(0.05)
    assert 0.0 < st.p.max() <= 1e5


def test_solver_error_names_the_inlet_jump_that_drove_it():
    st = FluidStepper(BladderActuator().grid())
    st.set_inlet("pressure", 1e8)  # 1000 bar at once
    with pytest.raises(SolverError) as info:
        st.advance(0.05)
    msg = str(info.value)
    for part in ("a jump of 1e+08 Pa", "1e+03 p_atm at once", "ramp", "a larger rtol"):
        assert part in msg, (part, msg)
