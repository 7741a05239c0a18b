"""The three-way valve (open / hold / vent) as an inlet condition of the fluid stepper.

One mapping from a valve state to :meth:`pneugym.fluid.stepper.FluidStepper.set_inlet`,
shared by the experiments (``pneugym.experiments``) and the stress runs
(``pneugym.bench.stress``):

* ``open``: a reservoir at the supply pressure (Pa gauge) behind the lumped valve
  conductance G (m^3; docs/model.md, boundary conditions), or, for an ideal valve (G = inf), the inlet face
  held at the supply pressure;
* ``hold``: the inlet sealed (no flow);
* ``vent``: as ``open``, to the atmosphere (0 Pa gauge).
"""

from __future__ import annotations

import math

from pneugym.errors import ParameterError

#: The valve states, in the order of the ValveReach actions 0, 1, 2.
VALVE_STATES = ("open", "hold", "vent")


def valve_inlet(state: str, supply_pa: float, conductance_m3: float | None) -> tuple[str, dict]:
    """The stepper inlet condition ``(kind, keywords of set_inlet)`` of a three-way valve.

    ``supply_pa``: the supply pressure (Pa gauge) of ``open``; ``conductance_m3``: the valve
    conductance G (m^3), ``inf`` for an ideal valve (the inlet face held at the target), None
    for the stepper's default conductance.
    """
    if state == "hold":
        return "sealed", {}
    if state not in VALVE_STATES:
        raise ParameterError(f"valve state must be one of {', '.join(VALVE_STATES)}, got {state!r}")
    target = supply_pa if state == "open" else 0.0
    if conductance_m3 is not None and math.isinf(conductance_m3):
        return "pressure", {"pressure": target}
    return "valve", {"pressure": target, "conductance": conductance_m3}


def set_valve(stepper, state: str, supply_pa: float, conductance_m3: float | None) -> None:
    """Put ``stepper``'s inlet in valve ``state`` (:func:`valve_inlet`)."""
    kind, kw = valve_inlet(state, supply_pa, conductance_m3)
    stepper.set_inlet(kind, **kw)


__all__ = ["VALVE_STATES", "set_valve", "valve_inlet"]
