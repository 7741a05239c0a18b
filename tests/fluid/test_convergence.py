"""Convergence orders of the fluid stepper, measured by refinement.

Space: the finite volumes of Eq. 11/17 (resolved) and Eq. 20 (long-wave) are second order
(the Kirchhoff flux inside uniform segments makes the resolved grid close to third order).
Time: Alexander's SDIRK2 is second order, with fixed steps; the inlet step of Fig. 4 at
t = 0 does not spoil that at t = 1 s (L-stability damps the initial layer).
"""

import numpy as np
import pytest

from pneugym.fluid import BladderActuator, FluidStepper

T_END = 1.0
ACT = BladderActuator()


def _bladders_at_t_end(grid, *, fixed_step=None, ramp=False, rtol=1e-9):
    s = FluidStepper(grid, rtol=rtol, fixed_step=fixed_step)
    if ramp:  # smooth problem: inlet ramps 0 -> 1 bar over the run
        s.set_inlet("pressure", 0.0)
        s.advance(T_END, inlet_pressure_end=1e5)
    else:  # Fig. 4: inlet step to 1 bar at t = 0
        s.set_inlet("pressure", 1e5)
        s.advance(T_END)
    return s.probe_pressure()[0] / 1e5


def _orders(solutions):
    """Observed orders from successive differences of solutions on halved grids/steps."""
    d = [np.abs(a - b).max() for a, b in zip(solutions[:-1], solutions[1:])]
    return d, [np.log2(d[i] / d[i + 1]) for i in range(len(d) - 1)]


def test_space_order_resolved_fig4():
    """Eq. 17 on the Fig. 4 actuator: cells per channel 2, 4, 8, 16 (bladders 1, 2, 4, 8)."""
    sols = [_bladders_at_t_end(ACT.grid("resolved", cells_per_channel=2 * k, cells_per_bladder=k))
            for k in (1, 2, 4, 8)]
    d, orders = _orders(sols)
    assert min(orders) >= 1.8, (d, orders)
    assert d[-1] < 1e-6


def test_space_order_longwave_smooth():
    """Eq. 20 (long-wave, smooth coefficients) on 40, 80, 160, 320 cells, smooth inlet ramp."""
    sols = [_bladders_at_t_end(ACT.grid("longwave", longwave_cells=n), ramp=True) for n in (40, 80, 160, 320)]
    d, orders = _orders(sols)
    assert min(orders) >= 1.8, (d, orders)


@pytest.mark.parametrize("model,ramp", [("resolved", False), ("longwave", True)])
def test_time_order(model, ramp):
    """Fixed steps T/50 .. T/400 on one grid: the Fig. 4 step problem and the smooth ramp."""
    g = ACT.grid(model)
    sols = [_bladders_at_t_end(g, fixed_step=T_END / n, ramp=ramp) for n in (50, 100, 200, 400)]
    d, orders = _orders(sols)
    assert min(orders) >= 1.8, (d, orders)


def test_adaptive_error_follows_tolerance():
    """The adaptive stepper's error against a tight run shrinks with rtol and stays below it."""
    g = ACT.grid("resolved")
    ref = _bladders_at_t_end(g, rtol=1e-10)
    errs = [np.abs(_bladders_at_t_end(g, rtol=r) - ref).max() for r in (1e-3, 1e-4, 1e-5)]
    assert errs[0] > errs[1] > errs[2]
    for r, e in zip((1e-3, 1e-4, 1e-5), errs):
        assert e < r, (r, e)
