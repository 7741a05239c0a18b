"""The stepper against the paper's analytic results.

* steady state of Eq. 30 (Eq. 32-33, docs/model.md C2 orientation) from time stepping;
* the small-deformation limit (Eq. 35 with m = n = 1): an error-function profile;
* resolved (Eq. 17) vs long-wave (Eq. 20): closer for 30 bladders than for 10 (Fig. 4);
* the Fig. 4 run itself: delay of order seconds, monotone pressures, uniform end state.
"""

import numpy as np
import pytest
from scipy.special import erfc

from pneugym.fluid import BladderActuator, FluidStepper, Gas, SegmentedChannel
from pneugym.fluid.analytic import steady_profile
from pneugym.fluid.dimensionless import time_scale


def _uniform_tube(pi_E, pi_P, *, p_in=1e5, length=0.01, radius=50e-6, cells=40, wall=5e-6):
    """A uniform tube (the Eq. 26 form of the long-wave model) with the given Pi_E, Pi_P."""
    youngs = pi_E * p_in * radius / wall  # Pi_E = E w / (p_in r), Eq. 29
    gas = Gas(p_atm=pi_P * p_in)  # Pi_P = p_atm / p_in
    return SegmentedChannel.uniform(length, radius, wall, youngs, cells).grid(), gas, youngs


@pytest.mark.parametrize("pi_E,pi_P", [(100.0, 0.1), (1.0, 0.01), (10.0, 1.0), (1000.0, 0.01)])
def test_steady_state_matches_eq33(pi_E, pi_P):
    """Time-stepping to steady state with P(0)=1, P(1)=0 reproduces Eq. 33 to 1e-6."""
    p_in = 1e5
    grid, gas, E = _uniform_tube(pi_E, pi_P, p_in=p_in)
    s = FluidStepper(grid, gas, rtol=1e-8)
    s.set_inlet("pressure", p_in)
    s.set_outlet("pressure", 0.0)
    t_star = time_scale(gas.viscosity, pi_E, grid.length, p_in, 50e-6, 1.0, 1.0)
    for _ in range(60):  # march with growing intervals until the profile stops changing
        before = s.p.copy()
        s.advance(10 * t_star)
        if np.abs(s.p - before).max() < 1e-12 * p_in:
            break
    X = grid.centres / grid.length
    exact = steady_profile(X, pi_E, pi_P)
    assert np.abs(s.p[0] / p_in - exact).max() < 1e-6


def test_steady_state_printed_orientation_would_fail():
    """docs/model.md C2: the printed Eq. 33 (X_s not 1 - X_s) is far from the stepper's state."""
    grid, gas, _ = _uniform_tube(1.0, 0.01)
    X = grid.centres / grid.length
    exact = steady_profile(X, 1.0, 0.01)
    printed = steady_profile(1.0 - X, 1.0, 0.01)
    assert np.abs(exact - printed).max() > 0.3


@pytest.mark.parametrize("big", [1e3, 1e4])
def test_small_deformation_limit_is_erfc(big):
    """Pi_E, Pi_P >> 1: P(X, T) -> erfc(X / (2 sqrt(C T))), C = Pi_P Pi_E^3/(8(2 Pi_P + Pi_E)).

    The deviation is O(1/Pi) (the neglected P against Pi in Eq. 30), so it falls tenfold
    from Pi = 1e3 to 1e4; the grid error is held below that by 400 cells.
    """
    pi_E = pi_P = big
    p_in = 1e3
    grid, gas, _ = _uniform_tube(pi_E, pi_P, p_in=p_in, cells=400, length=0.01)
    s = FluidStepper(grid, gas, rtol=1e-8)
    s.set_inlet("pressure", p_in)
    C = pi_P * pi_E**3 / (8 * (2 * pi_P + pi_E))
    t_star = time_scale(gas.viscosity, pi_E, grid.length, p_in, 50e-6, 1.0, 1.0)
    T = 0.02 / C  # front at X ~ 2 sqrt(C T) ~ 0.3: far from the sealed end
    s.advance(T * t_star)
    X = grid.centres / grid.length
    err = np.abs(s.p[0] / p_in - erfc(X / (2 * np.sqrt(C * T)))).max()
    assert err < 3.0 / big, err


def _fig4_difference(n):
    act = BladderActuator(n_bladders=n)
    out = {}
    for model in ("resolved", "longwave"):
        s = FluidStepper(act.grid(model), rtol=1e-7)
        s.set_inlet("pressure", 1e5)
        rows = []
        for t in (0.25, 0.5, 1.0, 2.0, 5.0):
            s.advance(t - s.t)
            rows.append(s.probe_pressure()[0])
        out[model] = np.array(rows)
    return np.abs(out["resolved"] - out["longwave"]).max() / 1e5


def test_longwave_agrees_better_with_more_bladders():
    """Fig. 4: the long-wave model (Eq. 20) is closer to the resolved one (Eq. 17) for N = 30.

    Measured: max |p_resolved - p_longwave| / p_in over t = 0.25..5 s and all bladders is
    0.044 for N = 10 and 0.015 for N = 30 (rtol 1e-7, default grids).
    """
    d10, d30 = _fig4_difference(10), _fig4_difference(30)
    assert 0.035 < d10 < 0.055, d10
    assert 0.010 < d30 < 0.020, d30
    assert d30 < 0.5 * d10, (d10, d30)


def test_fig4_run_is_slow_monotone_and_settles():
    """Fig. 4 setup: pressures fall along the actuator, grow in time, reach p_in at rest."""
    s = FluidStepper(BladderActuator().grid("resolved"), rtol=1e-5)
    s.set_inlet("pressure", 1e5)
    s.advance(0.5)
    early = s.probe_pressure()[0]
    assert np.all(np.diff(early) < 0), early  # the front travels from the inlet
    assert early[-1] < 0.8e5  # "a time scale of the order of 10 seconds": still filling
    s.advance(4.5)
    late = s.probe_pressure()[0]
    assert np.all(late > early)
    s.advance(200.0)
    assert np.abs(s.probe_pressure()[0] - 1e5).max() < 1e-3 * 1e5
