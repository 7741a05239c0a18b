"""Physics the experiments need that belongs to the fluid layer or to the mechanics.

Each function here has one home planned elsewhere (its ``TODO(lead)`` says where); until it
moves, this is the only copy the experiments and benchmarks use:

* :func:`youngs_for_pi_E`, :func:`p_atm_for_pi_P`, :func:`p_in_for_pi_P` -- the inverses of
  the Π groups of Eq. 29 (:func:`pneugym.fluid.dimensionless.pi_E`, ``pi_P``);
* :func:`valve_inlet`, :func:`set_valve` -- the three-way valve (open / hold / vent) as a
  stepper inlet condition;
* :func:`beam_shape` -- the continuous beam of Eq. 34 (shape, beside
  :func:`pneugym.mechanics.d_tip`, its tip deflection).

Units: SI (Pa gauge for p_in and the supply, Pa absolute for p_atm, m, rad).
"""

from __future__ import annotations

import math

import numpy as np

from pneugym.errors import ParameterError, check_positive

#: The valve states of a schedule (the order of the ValveReach actions 0, 1, 2).
VALVE_STATES = ("open", "hold", "vent")


# TODO(lead): move to pneugym/fluid/dimensionless.py (inverse of pi_E).
def youngs_for_pi_E(pi_E, p_in, r, w):
    """Young's modulus E (Pa) that gives Π_E = E w / (p_in r) (Eq. 29): E = Π_E p_in r / w.

    p_in in Pa (gauge), tube radius r and wall w in m; Π_E dimensionless.
    """
    return (check_positive("pi_E", pi_E) * check_positive("p_in", p_in, "Pa")
            * check_positive("r", r, "m") / check_positive("w", w, "m"))


# TODO(lead): move to pneugym/fluid/dimensionless.py (inverse of pi_P for p_atm).
def p_atm_for_pi_P(pi_P, p_in):
    """Atmospheric pressure p_atm (Pa absolute) that gives Π_P = p_atm / p_in: Π_P p_in."""
    return check_positive("pi_P", pi_P) * check_positive("p_in", p_in, "Pa")


# TODO(lead): move to pneugym/fluid/dimensionless.py (inverse of pi_P for p_in).
def p_in_for_pi_P(pi_P, p_atm):
    """Inlet pressure p_in (Pa gauge) that gives Π_P = p_atm / p_in: p_atm / Π_P."""
    return check_positive("p_atm", p_atm, "Pa") / check_positive("pi_P", pi_P)


# TODO(lead): move to the fluid layer (pneugym/fluid/stepper.py or a fluid/valve.py), with
# the copies in pneugym/envs/core.py (ValveReach actions) and pneugym/bench/stress.py
# (apply_action "supply"/"vent"/"sealed").
def valve_inlet(state: str, supply_pa: float, conductance_m3: float) -> tuple[str, dict]:
    """The stepper inlet condition ``(kind, keywords of set_inlet)`` of a three-way valve.

    ``open``: connected to a reservoir at ``supply_pa`` (Pa gauge) through the lumped
    conductance G = ``conductance_m3`` (m^3), or, with G = inf (an ideal valve), the inlet
    face held at ``supply_pa``; ``hold``: sealed; ``vent``: as ``open``, to 0 Pa gauge.
    """
    if state == "hold":
        return "sealed", {}
    if state not in VALVE_STATES:
        raise ParameterError(f"valve state must be one of {', '.join(VALVE_STATES)}, got {state!r}")
    target = supply_pa if state == "open" else 0.0
    if math.isinf(conductance_m3):
        return "pressure", {"pressure": target}
    return "valve", {"pressure": target, "conductance": conductance_m3}


def set_valve(stepper, state: str, supply_pa: float, conductance_m3: float) -> None:
    """Put ``stepper``'s inlet in valve ``state`` (:func:`valve_inlet`)."""
    kind, kw = valve_inlet(state, supply_pa, conductance_m3)
    stepper.set_inlet(kind, **kw)


# TODO(lead): move to pneugym/mechanics.py (beside d_tip: the shape of the same beam).
def beam_shape(P, X, kappa):
    """The continuous beam of Eq. 34 through samples P(X): (x(X), y(X)) in beam lengths.

    Θ(X) = κ ∫_0^X P dX', x = ∫_0^X cos Θ, y = ∫_0^X sin Θ, by the trapezoidal rule on the
    nodes X (in [0, 1], increasing); κ (rad) is the tip heading at uniform P = 1 (N θ*).
    Sign as in :mod:`pneugym.mechanics`: positive P bends toward +y.
    """
    from scipy.integrate import cumulative_trapezoid

    X = np.asarray(X, float)
    theta = float(kappa) * cumulative_trapezoid(np.asarray(P, float), X, initial=0.0)
    return (cumulative_trapezoid(np.cos(theta), X, initial=0.0),
            cumulative_trapezoid(np.sin(theta), X, initial=0.0))


__all__ = ["VALVE_STATES", "beam_shape", "p_atm_for_pi_P", "p_in_for_pi_P", "set_valve",
           "valve_inlet", "youngs_for_pi_E"]
