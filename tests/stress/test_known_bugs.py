"""Minimal reproducers of the stepper bugs the stress runs found.

Each test asserts the documented behaviour. Bugs 1-10 failed on the code as the stress
work found it (fluid at fe06e09, envs at a0984e4; the comments give the numbers measured
then) and pass since 9a626d1 / bd8caaa: they stay as regression tests. Bugs 11 and 12
were found later and are fixed too (bug 12: gas carried as the state, after 3e777cb);
bugs 13 and 14 are stress findings on b1e1d0c and 48db452, fixed in the commits after them.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneugym.errors import ParameterError, SolverError
from pneugym.fluid import BladderActuator, FluidStepper, Gas, SegmentedChannel


def _advance_documented(st: FluidStepper, dt: float) -> str:
    """Advance; return "ok" or "SolverError"; fail on any other exception."""
    try:
        st.advance(dt)
    except SolverError:
        return "SolverError"
    except Exception as exc:  # noqa: BLE001
        pytest.fail(f"advance raised {type(exc).__name__} ({exc}); only SolverError is "
                    "documented. Newton diverged (iterates of 1e11..1e33 Pa from a "
                    "near-vacuum soft tube) and the singular Jacobian was not treated as a "
                    "failed Newton solve.")
    return "ok"


@pytest.mark.parametrize("backend", ["numba", "reference"])
def test_bug1_step_into_evacuated_soft_tube_raises_undocumented_exception(backend):
    # p_atm 2 kPa, tube half evacuated (-1 kPa gauge), Π_E = E w / (p_in r) = 0.04,
    # inlet stepped to 75 kPa: numba -> ZeroDivisionError, reference -> LinAlgError.
    g = SegmentedChannel.uniform(0.1, 50e-6, 5e-6, 3e4, 200).grid()
    st = FluidStepper(g, Gas(p_atm=2000.0), rtol=1e-4, initial_pressure=-1000.0,
                      backend=backend)
    st.set_inlet("pressure", pressure=7.5e4)
    with np.errstate(all="ignore"):  # the reference relies on inf/nan checks
        _advance_documented(st, 0.05)
    assert np.all(np.isfinite(st.p))


def test_bug2_long_control_interval_turns_a_plain_step_into_solver_error():
    # A 1 bar step into a rigid 1000-cell tube at rtol 1e-6: ten advance(1.0) calls work,
    # one advance(10.0) raises SolverError -- the smallest step is 1e-13 of the
    # *interval*, and the first step after the jump needs ~3e-13 s.
    def run(n, dt):
        g = SegmentedChannel.uniform(0.1, 50e-6, 5e-6, 1e13, 1000).grid()
        st = FluidStepper(g, Gas(), rtol=1e-6, initial_pressure=1e6)
        st.set_inlet("pressure", pressure=0.0)
        return [_advance_documented(st, dt) for _ in range(n)]

    assert run(1, 10.0) == ["ok"], ("advance(10.0) raised SolverError on a vent from 10 bar "
                                    "to 0 that the stepper handles as advance(1.0) x 10")


def test_bug3_solver_error_in_a_batch_leaves_every_channel_as_it_was():
    # Channel 0 fills fine; channel 1 (a 1000 bar step, Π_E = 5e-4) raises SolverError.
    # Found: channel 0's pressures moved on to t1 while st.t and st.inflow did not
    # (mass_balance_error 1.42 for the healthy channel). Documented now: a call advances
    # all channels or none.
    g = BladderActuator().grid()
    st = FluidStepper([g, g], Gas(), rtol=1e-3)
    st.set_inlet("pressure", pressure=[1e5, 1e8])
    with pytest.raises(SolverError, match="channel 1"):
        st.advance(0.05)
    assert st.t == 0.0
    np.testing.assert_array_equal(st.p, 0.0)
    np.testing.assert_array_equal(st.inflow, 0.0)
    err = st.mass_balance_error()
    assert np.all(np.abs(err) <= 1e-10), (
        f"after a SolverError in channel 1, mass_balance_error = {err} (pressures moved on, "
        f"st.t = {st.t} and st.inflow = {st.inflow} did not)")
    st.set_inlet("pressure", pressure=[1e5, 1e5])   # the batch goes on after the error
    st.advance(0.05)
    assert np.all(np.abs(st.mass_balance_error()) <= 1e-10)


def test_bug4_ramp_end_on_a_sealed_inlet_bypasses_the_floor_check():
    # advance(inlet_pressure_end=...) checks the ramp end only for live inlets but stores
    # it; set_inlet("pressure") without a pressure then holds -10 bar at the inlet and the
    # next advance returns garbage (pressures rise to 0.77 bar from a -10 bar boundary).
    st = FluidStepper(BladderActuator().grid())
    with pytest.raises(ParameterError):
        st.set_inlet("sealed")
        st.advance(0.1, inlet_pressure_end=-1e6)
        st.set_inlet(["pressure"])  # keep the last setting (a list: see bug 9)
        st.advance(0.1)
    assert st.p.max() <= 1.0, f"garbage state: p in [{st.p.min():.4g}, {st.p.max():.4g}] Pa"


def test_bug5_outlet_pressure_error_names_the_inlet():
    st = FluidStepper(BladderActuator().grid())
    with pytest.raises(ParameterError, match="outlet"):
        st.set_outlet("pressure", pressure=-2e5)


def test_bug6_bad_channel_index_is_not_a_parameter_error():
    st = FluidStepper(BladderActuator().grid())
    with pytest.raises(ParameterError, match="channel"):
        st.set_inlet("pressure", pressure=1e5, channels=[5])


def test_bug7_nan_pressure_for_a_sealed_inlet_is_silently_accepted():
    st = FluidStepper(BladderActuator().grid())
    with pytest.raises(ParameterError, match="pressure"):
        st.set_inlet("sealed", pressure=float("nan"))


def test_bug8_valve_flux_cancellation_breaks_the_mass_balance():
    # A valve from a 22.5 kPa supply into a soft 10-cell tube (p_atm 1.1 bar): 95 steps
    # give |mass_balance_error| = 5.7e-10. The valve flux G ((p_r + p_atm)^2 - (p_0 +
    # p_atm)^2) / (2 mu) cancels near equilibrium; written (p_r - p_0)(p_r + p_0 + 2 p_atm)
    # the same run gives 6.8e-11 (checked on the reference backend).
    g = SegmentedChannel.uniform(0.1, 50e-6, 5e-6, 3.2e4, 10).grid()
    st = FluidStepper(g, Gas(p_atm=1.1e5), rtol=1e-3)
    st.set_inlet("valve", pressure=2.25e4)
    st.advance(5.5)
    assert abs(st.mass_balance_error()[0]) <= 1e-10, st.mass_balance_error()


def test_bug9_set_inlet_pressure_without_a_pressure_raises_type_error():
    # The uniform-pressure fast path calls float(None): set_inlet("pressure") (keep the
    # last setting, as set_inlet(["pressure"]) and set_inlet("sealed") do) raises TypeError.
    st = FluidStepper(BladderActuator().grid())
    st.set_inlet("pressure", pressure=1e4)
    try:
        st.set_inlet("pressure")
    except TypeError as exc:
        pytest.fail(f"set_inlet('pressure') raised TypeError: {exc}")
    assert st.inlet_pressure()[0] == 1e4


def test_bug11_filling_a_partly_collapsed_soft_tube_fails_later_in_time():
    # A very soft tube (collapse at -1.3 kPa, Π_E ~ 0.01), 1.2 kPa above collapse, p_atm
    # 1.8 kPa, inlet stepped to 1.2 bar. From t = 0, advance(0.01) succeeds after 117
    # rejections (the first accepted step is ~1e-16 s: undamped Newton from the
    # near-collapse state overshoots unless the step is tiny). The step floor is 16 eps |t|,
    # so the same call from t = 1 s raised SolverError for any dt. Fixed by a damped Newton
    # (iterates kept in a box around the step's max-principle range) and a step floor tied
    # to the interval, not the clock.
    def fill(t_start):
        g = SegmentedChannel.uniform(0.1, 50e-6, 5e-6, 1.3e4, 150).grid()
        st = FluidStepper(g, Gas(p_atm=1800.0), rtol=1e-4, initial_pressure=-1200.0)
        if t_start:
            st.set_inlet("sealed")
            st.advance(t_start)          # at rest: nothing moves
        st.set_inlet("pressure", pressure=1.2e5)
        return _advance_documented(st, 0.01)

    assert fill(0.0) == "ok"
    assert fill(1.0) == "ok", ("the fill that works from t = 0 raises SolverError from "
                               "t = 1 s (step floor 16 eps t above the ~1e-16 s first step)")


@pytest.mark.parametrize("backend", ["numba", "reference"])
def test_bug12_newton_residual_adds_up_in_the_mass_balance(backend):
    # A soft tube (Π_E = 0.05) at near-vacuum ambient (p_atm 1.5 kPa), filled to 5 kPa and
    # vented, five times: the gas content swings 400-fold. The cell gas was recomputed from
    # the pressures after every step, so each step's Newton residual (round-off of the
    # stiff face fluxes, c F >> m) stayed in the books: |mass_balance_error| = 8.3e-8
    # after 30 control steps (6180 internal steps). The gas is now the carried state,
    # updated with the fluxes that enter the inflow: 1.5e-12.
    g = SegmentedChannel.uniform(0.1, 50e-6, 5e-6, 0.05 * 5e3 * 50e-6 / 5e-6, 200).grid()
    st = FluidStepper(g, Gas(p_atm=1.5e3), rtol=1e-4, backend=backend)
    worst = 0.0
    for k in range(10 if backend == "numba" else 2):
        st.set_inlet("pressure", pressure=5e3 if k % 2 == 0 else 0.0)
        for _ in range(3):
            st.advance(0.9)
            worst = max(worst, abs(st.mass_balance_error()[0]))
    assert worst <= 1e-10, worst
    # the pressures still hold the carried gas (to Newton's tolerance, under a tenth of rtol)
    assert st.gas_consistency_error()[0] <= 0.1 * 1e-4 * 5e3


def test_bug12_through_flow_with_a_held_far_end_keeps_the_balance():
    # Gas flows through the Fig. 4 actuator from 1 bar to a far end held at 0.2 bar, rtol
    # 1e-6: the same residual gave |mass_balance_error| = 9.6e-11 after 20 s, growing
    # linearly (1.1e-7 in the stress run's worst such case). Now 5e-16.
    st = FluidStepper(BladderActuator().grid(), rtol=1e-6)
    st.set_outlet("pressure", pressure=2e4)
    st.set_inlet("pressure", pressure=1e5)
    for _ in range(20):
        st.advance(1.0)
    assert abs(st.mass_balance_error()[0]) <= 1e-13, st.mass_balance_error()


@pytest.mark.parametrize("backend", ["numba", "reference"])
def test_bug13_newton_hint_from_the_last_solve_leaves_the_gas_gap_open(backend):
    # Accepting a stage after its first Newton correction on the contraction the previous
    # solve observed (b1e1d0c, before the quadratic scaling) left pressures
    # 0.815 of the tolerance from the ones that hold the carried gas (limit 0.2) in this
    # stress case: 20 control steps of 2e-5 s with jumps between valve, pressure and
    # suction actions, where a stage began far from its solution. The hint is now scaled
    # by max(1, residual / the residual it was seen from): 0.071.
    from pneugym.bench.stress import StressCase, run_case

    schedule = (("supply", 0.0), ("sealed", 0.0), ("pressure", 0.1506312452155365),
                ("pressure", 0.37329888023476876), ("supply", 0.0), ("sealed", 0.0),
                ("pressure", 0.0), ("suction", 1.608052975181022e-07), ("sealed", 0.0),
                ("pressure", 0.6260097898081132), ("vent", 0.0), ("pressure", 1.0),
                ("pressure", 0.39635525239483294), ("suction", 4.24277626856782e-05),
                ("supply", 0.0), ("pressure", 0.0), ("sealed", 0.0), ("supply", 0.0),
                ("vent", 0.0), ("sealed", 0.0))
    case = StressCase(model="resolved", n_bladders=11, cells=72, pi_E=0.6280578683186557,
                      pi_P=2.178012069758308, p_in=1838.0935611887012,
                      dt=2.0546031748987614e-05, schedule=schedule,
                      outlet=("pressure", 0.001264038548358215), backend=backend, rtol=1e-3,
                      conductance=9.474333391203303e-13, ramp=True)
    result = run_case(case)
    assert result.violations == [] and result.gas_gap_rel <= 0.2, result.violations


def test_bug14_end_point_derivatives_of_a_long_wave_face_near_collapse():
    # 48db452 took the long-wave (rational K) face derivatives from the integrand at the two
    # ends, the exact integral's, instead of the 3-point rule's. Near collapse (suction a
    # few 1e-9 of the range above the floor) K changes by orders of magnitude across a
    # face, the rule is far from exact, and the linearised Newton acceptance then left
    # pressures 0.267 of the tolerance from the ones that hold the carried gas (limit
    # 0.2). The rule's own derivatives again (one-division two-tube K): 0.005.
    from pneugym.bench.stress import StressCase, run_case

    schedule = (("pressure", 0.35653444512554), ("pressure", 0.5016447952209653),
                ("suction", 0.07528901995672134), ("suction", 0.003147619520118656),
                ("suction", 1.5965572353601167e-09), ("suction", 8.21127303952226e-05),
                ("pressure", 0.9558064047948812), ("suction", 5.2980886343156406e-08),
                ("suction", 4.082910335062093e-05), ("suction", 0.06637353331656945),
                ("pressure", 0.45266317465708894), ("suction", 1.8598402842489092e-09),
                ("suction", 0.01003569530331551), ("suction", 0.011958306192886457),
                ("suction", 0.13739403713957674), ("suction", 7.851024692621946e-07),
                ("suction", 0.9524426924471195), ("suction", 0.004960000084767539),
                ("suction", 1.3534631729362114e-05), ("suction", 3.9642507809863574e-05))
    case = StressCase(model="longwave", n_bladders=14, cells=1794, pi_E=1.506327793593328,
                      pi_P=700.5391814776227, p_in=1476.6476433022822,
                      dt=0.00020167799835641356, schedule=schedule, backend="numba",
                      rtol=1e-3, conductance=3.0095034706138066e-12, ramp=True)
    result = run_case(case)
    assert result.violations == [] and result.gas_gap_rel <= 0.2, result.violations


# --- numerics robustness, found on 9a2ff9e; more in tests/fluid/test_solver_bounds.py
# and tests/fluid/test_mass_balance_long.py


def test_bug15_tiny_fixed_step_never_returns():
    # FluidStepper(grid, fixed_step=1e-300).advance(0.05) looped forever in compiled code
    # (steps below the time resolution, no bound, Ctrl-C not seen); now refused up front.
    st = FluidStepper(BladderActuator().grid(), fixed_step=1e-300)
    st.set_inlet("pressure", 1e5)  # (at rest the call was skipped and returned)
    with pytest.raises(ParameterError, match="fixed_step"):
        st.advance(0.05)


def test_bug15_through_flow_mass_balance_drifts():
    # Inlet 1 bar, far end held at 0, 1 mm channels: -4.5e-10 after 2,048 control steps,
    # growing linearly (the linearised Newton correction of the inlet flux, ~1e-8 on
    # ~9e4 Pa m^3/s, was rounded away every step). Now 8e-18.
    st = FluidStepper(BladderActuator(r_channel=1e-3).grid())
    st.set_inlet("pressure", 1e5)
    st.set_outlet("pressure", 0.0)
    for _ in range(2048):
        st.advance(0.05)
    assert abs(st.mass_balance_error()[0]) <= 1e-14, st.mass_balance_error()


def test_bug15_large_atol_swallows_an_inlet_jump():
    # atol=1e8 with 1 bar at the inlet took 0 steps and left the pressure at 0 for 10 s
    # (the rest test's tolerance rest_tolerance * atol hid the jump). atol is now bounded
    # (1e-12 .. 1e-2 of p_atm) and the rest test uses at most rtol times the pressures.
    with pytest.raises(ParameterError, match="atol must be in"):
        FluidStepper(BladderActuator().grid(), atol=1e8)
    st = FluidStepper(BladderActuator().grid(), atol=1e3, rest_tolerance=1.0)
    st.set_inlet("pressure", 500.0)
    st.advance(10.0)
    assert st.p.min() > 450.0


@pytest.mark.parametrize("backend", ["numba", "reference"])
def test_bug15_cell_below_the_collapse_pressure(backend):
    # BladderActuator(youngs=1e-3): hold -4.5e-6 Pa, then a valve to 2 bar -> a cell at
    # -6.8e-5 Pa, below the -5e-6 Pa collapse pressure (the max-principle slack, 20 Pa,
    # was wider than the floor). E below 1 Pa is now refused; with E = 1 Pa (collapse at
    # -5e-3 Pa) the old code still went to -0.1 Pa. Such steps are now retried smaller.
    st = FluidStepper(BladderActuator(youngs=1.0).grid(), backend=backend)
    st.set_inlet("pressure", -4.5e-3)
    st.advance(0.25)
    st.set_inlet("valve", 2e5)
    st.advance(0.05)
    assert st.p.min() > -5e-3, st.p.min()


def test_bug15_solver_error_names_no_input():
    # A 1000-bar inlet step raised "the step size fell below the time resolution ... check
    # the inputs", naming no input. Now the message says where, why, the numbers that drove
    # it and what would help.
    st = FluidStepper(BladderActuator().grid())
    st.set_inlet("pressure", 1e8)
    with pytest.raises(SolverError, match=r"(?s)inlet held at 1e\+08 Pa.*relaxes in.*p_atm.*What may help"):
        st.advance(0.05)


# --- found on 71544c9 by tests/stress/test_fluid_invariants.py


@pytest.mark.parametrize("backend", ["numba", "reference"])
def test_bug16_linearised_newton_acceptance_near_collapse_leaves_the_gas_gap_open(backend):
    # Suction to 1e-3 of the range above the collapse pressure of a long-wave channel
    # (p_atm ~ 940 p_in, so the mass law bends hard near collapse): Newton accepted a stage
    # after one correction on the contraction the previous solve had seen, with the fluxes
    # linearised, and the carried gas then held pressures 206 Pa away (0.347 of the
    # tolerance, limit 0.2; 9.8 times Newton's own tolerance). The acceptance now checks
    # the gap m(p) - psi - c f at the new pressures (no flux evaluation) and iterates on
    # when it is too wide: 0.04.
    from pneugym.bench.stress import StressCase, run_case

    case = StressCase(model="longwave", n_bladders=100, cells=28, pi_E=1.0, pi_P=938.6258442263694,
                      p_in=594129.2261363876, dt=1.0, schedule=(("pressure", 0.0), ("suction", 0.001)),
                      outlet=("sealed", 0.0), backend=backend, rtol=0.001,
                      conductance=1.2033100489244367e-13, ramp=True, initial=-0.045835989451842966)
    result = run_case(case)
    assert result.violations == [] and result.gas_gap_rel <= 0.2, (result.violations, result.gas_gap_rel)
