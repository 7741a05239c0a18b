"""One fluid simulation from rest, sampled at output times (what ``pneugym simulate`` runs).

The default problem is the paper's Fig. 4: the Eq. 18 actuator (:class:`BladderActuator`
defaults), far end sealed, inlet stepped to 1 bar gauge at t = 0 from rest at 0 gauge.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pneugym.errors import ParameterError, check_finite
from pneugym.fluid.geometry import BladderActuator
from pneugym.fluid.stepper import FluidStepper, Gas

#: output times of the default run, s (the paper's Fig. 4 covers 5 s)
DEFAULT_TIMES = (0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0)


@dataclass
class SimulationResult:
    """Bladder and far-end pressures (Pa gauge), gas mass and inflow at the output times."""

    t: np.ndarray
    x_bladder: np.ndarray
    p_bladder: np.ndarray
    p_end: np.ndarray
    mass: np.ndarray
    inflow: np.ndarray
    work: dict
    solver_seconds: float
    mass_units: str = "Pa*m^3 ((p + p_atm) * volume; divide by R*T for kg)"
    settings: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        out = {
            "t": self.t.tolist(),
            "x_bladder": self.x_bladder.tolist(),
            "p_bladder": self.p_bladder.tolist(),
            "p_end": self.p_end.tolist(),
            "mass": self.mass.tolist(),
            "inflow": self.inflow.tolist(),
            "mass_units": self.mass_units,
            "mass_balance_error": float(np.max(np.abs(self.mass - self.mass[0] - (self.inflow - self.inflow[0])))
                                        / self.mass[0]),
            "solver_seconds": self.solver_seconds,
            "units": {"t": "s", "x_bladder": "m", "p_bladder": "Pa gauge", "p_end": "Pa gauge"},
        }
        out.update(self.work)
        out["work"] = dict(self.work)
        out["settings"] = self.settings
        return out


def simulate(actuator: BladderActuator = BladderActuator(), *, model: str = "resolved",
             gas: Gas = Gas(), times=DEFAULT_TIMES, p_in: float = 1e5, outlet="sealed",
             rtol: float = 1e-4, cells_per_channel: int = 4, cells_per_bladder: int = 1,
             longwave_cells: int | None = None, longwave_form: str = "full",
             backend: str = "auto") -> SimulationResult:
    """Step the inlet to ``p_in`` (Pa gauge) at t = 0 and record the output ``times`` (s).

    ``outlet`` is "sealed" or a far-end gauge pressure in Pa. The first output row is
    the state at t = 0 (rest), so ``inflow`` and ``mass`` start there.
    """
    times = np.atleast_1d(np.asarray(times, float))
    if times.size == 0 or not np.all(np.isfinite(times)) or np.any(times <= 0) or np.any(np.diff(times) <= 0):
        raise ParameterError(f"times must be positive, finite and increasing (s), got {times.tolist()}")
    check_finite("p_in", p_in)
    grid = actuator.grid(model, cells_per_channel=cells_per_channel,
                         cells_per_bladder=cells_per_bladder, longwave_cells=longwave_cells,
                         longwave_form=longwave_form)
    stepper = FluidStepper(grid, gas, rtol=rtol, backend=backend)
    if isinstance(outlet, str) and outlet == "sealed":
        stepper.set_outlet("sealed")
    else:
        try:
            p_out = float(outlet)
        except (TypeError, ValueError):
            raise ParameterError(f"outlet must be 'sealed' or a gauge pressure in Pa, got {outlet!r}") from None
        stepper.set_outlet("pressure", p_out)
    stepper.set_inlet("pressure", p_in)
    if stepper.backend == "numba":
        from pneugym.fluid._kernel import warm_up

        warm_up()
    rows = [(0.0, stepper.probe_pressure()[0], stepper.end_pressure()[0], stepper.mass()[0], 0.0)]
    solver = 0.0
    for t in times:
        c0 = time.perf_counter()
        stepper.advance(t - stepper.t)
        solver += time.perf_counter() - c0
        rows.append((t, stepper.probe_pressure()[0], stepper.end_pressure()[0],
                     stepper.mass()[0], stepper.inflow[0]))
    t, pb, pe, m, q = zip(*rows)
    return SimulationResult(np.array(t), grid.probe_x.copy(), np.array(pb), np.array(pe),
                            np.array(m), np.array(q), stepper.work(), solver,
                            settings={"model": model, "rtol": rtol, "cells": grid.n_cells,
                                      "p_in": p_in, "outlet": outlet, "backend": stepper.backend})


def parse_times(text: str) -> list[float]:
    """'0.5,1,2' -> [0.5, 1.0, 2.0] with a clear error for anything else."""
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ParameterError(f"times must be a comma list of seconds, got {text!r}") from None
    return vals


__all__ = ["DEFAULT_TIMES", "SimulationResult", "parse_times", "simulate"]
