"""The three-way valve (supply / hold / vent) as an inlet condition of the fluid stepper.

One mapping from a valve state to :meth:`pneugym.fluid.stepper.FluidStepper.set_inlet`,
shared by the experiments (``pneugym.experiments``) and the stress runs
(``pneugym.bench.stress``):

* ``supply``: a reservoir at the supply pressure (Pa gauge) behind the lumped valve
  conductance G (m^3; docs/model.md, boundary conditions), or, for an ideal valve (G = inf), the inlet face
  held at the supply pressure;
* ``hold``: the inlet sealed (no flow);
* ``vent``: as ``supply``, to the atmosphere (0 Pa gauge).

These are the positions of the network's 3/2 valve (``valve32``) too. The older name
``open`` for ``supply`` is still read, with a deprecation warning (:func:`valve_state`).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numba import njit

from pneugym.errors import ParameterError

#: The valve states, in the order of the ValveReach actions 0, 1, 2.
VALVE_STATES = ("supply", "hold", "vent")
#: Their positions (indices into VALVE_STATES), as an action or a schedule gives them.
SUPPLY, HOLD, VENT = range(3)
#: Older names of the states, still read (with a deprecation warning).
DEPRECATED_STATES = {"open": "supply"}


def valve_state(state):
    """``state`` as one of :data:`VALVE_STATES`: an older name (``open``) is translated, with
    a deprecation warning; anything else is returned as it is, for the caller to refuse."""
    if isinstance(state, str) and state in DEPRECATED_STATES:
        new = DEPRECATED_STATES[state]
        warnings.warn(f"valve state {state!r} is now called {new!r}; {state!r} will stop being accepted in "
                      f"a later release", FutureWarning, stacklevel=3)
        return new
    return state


def linear_valve_flow(p_from_abs: float, p_to_abs: float, g_over_mu: float) -> tuple[float, float, float]:
    """(q, dq/dp_from, dq/dp_to) of a lumped viscous conductance G (docs/model.md, boundary
    conditions; ``g_over_mu`` = G / mu, 1/(Pa s) m^3) between absolute pressures (Pa):
    q = G (p_from^2 - p_to^2) / (2 mu), Pa m^3/s. The difference of squares is factored:
    p_from - p_to is exact for close pressures, so q keeps its relative precision where
    p_from^2 - p_to^2 would cancel."""
    g = g_over_mu
    return 0.5 * g * ((p_from_abs - p_to_abs) * (p_from_abs + p_to_abs)), g * p_from_abs, -g * p_to_abs


#: :func:`linear_valve_flow` compiled (the network kernel's linear valve face).
linear_valve_flow_njit = njit(cache=True)(linear_valve_flow)


def valve_inlet(state: str, supply_pa: float, conductance_m3: float | None) -> tuple[str, dict]:
    """The stepper inlet condition ``(kind, keywords of set_inlet)`` of a three-way valve.

    ``supply_pa``: the supply pressure (Pa gauge) of ``open``; ``conductance_m3``: the valve
    conductance G (m^3), ``inf`` for an ideal valve (the inlet face held at the target), None
    for the stepper's default conductance.
    """
    state = valve_state(state)
    if state == "hold":
        return "sealed", {}
    if state not in VALVE_STATES:
        raise ParameterError(f"valve state must be one of {', '.join(VALVE_STATES)}, got {state!r}")
    target = supply_pa if state == "supply" else 0.0
    if conductance_m3 is not None and math.isinf(conductance_m3):
        return "pressure", {"pressure": target}
    return "valve", {"pressure": target, "conductance": conductance_m3}


def set_valve(stepper, state: str, supply_pa: float, conductance_m3: float | None) -> None:
    """Put ``stepper``'s inlet in valve ``state`` (:func:`valve_inlet`)."""
    kind, kw = valve_inlet(state, supply_pa, conductance_m3)
    stepper.set_inlet(kind, **kw)


def set_valves(stepper, positions, supply_pa: float, conductance_m3: float) -> None:
    """Put each channel's inlet at its valve position (SUPPLY, HOLD or VENT; int array (B,)),
    with one supply pressure (Pa gauge) and one finite conductance (m^3) for all channels.

    The batched form of :func:`set_valve` for the environments' control step: a batch whose
    channels share one position takes the stepper's one-setting fast path."""
    first = int(positions[0])
    if positions.shape[0] == 1 or (positions == first).all():
        kind = "sealed" if first == HOLD else "valve"
        pressure = supply_pa if first == SUPPLY else 0.0
        stepper.set_inlet(kind, pressure=pressure, conductance=conductance_m3)
    else:
        kinds = np.where(positions == HOLD, "sealed", "valve").tolist()
        pressure = np.where(positions == SUPPLY, supply_pa, 0.0)
        stepper.set_inlet(kinds, pressure=pressure, conductance=conductance_m3)


__all__ = ["DEPRECATED_STATES", "HOLD", "SUPPLY", "VALVE_STATES", "VENT", "linear_valve_flow", "set_valve",
           "set_valves", "valve_inlet", "valve_state"]
