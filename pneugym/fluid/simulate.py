"""One fluid simulation from rest, sampled at output times (what ``pneugym simulate`` runs).

The default problem is the paper's Fig. 4: the Eq. 18 actuator (:class:`BladderActuator`
defaults), far end sealed, inlet stepped to 1 bar gauge at t = 0 from rest at 0 gauge.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from pneugym.errors import (
    VALUE_LIST_FORMS,
    ParameterError,
    check_finite,
    check_int,
    check_table,
    parse_value_list,
    show,
)
from pneugym.fluid.geometry import BladderActuator, default_longwave_cells
from pneugym.fluid.stepper import FluidStepper, Gas

#: output times of the default run, s (the paper's Fig. 4 covers 5 s)
DEFAULT_TIMES = (0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
#: Bounds checked before anything is allocated: output times per run, the last output
#: time (s; 11.6 days of simulated time), cells of the grid, and stored output values
#: (times x bladders; 8 bytes each, so 80 MB per array).
MAX_OUTPUT_TIMES = 1_000_000
MAX_TIME_S = 1e6
MAX_CELLS = 100_000
MAX_OUTPUT_VALUES = 10_000_000



def sample_count(duration: float, dt_out: float, per_sample: int = 1, what=("values", "stored values")) -> int:
    """Samples of a run sampled at t = 0, every ``dt_out`` s and at ``duration`` (the end
    may add one), after checking them against :data:`MAX_OUTPUT_TIMES` and the stored
    values (samples x ``per_sample``, named by ``what``: (per-sample name, total name))
    against :data:`MAX_OUTPUT_VALUES`, before anything is allocated."""
    count = math.floor(duration / dt_out * (1 + 1e-12)) + 2
    if count > MAX_OUTPUT_TIMES:
        raise ParameterError(f"dt_out = {dt_out:g} s over {duration:g} s gives {count} samples; at most "
                             f"{MAX_OUTPUT_TIMES} per run (dt_out >= {duration / (MAX_OUTPUT_TIMES - 2):.3g} s)")
    if count * per_sample > MAX_OUTPUT_VALUES:
        raise ParameterError(f"{count} samples x {per_sample} {what[0]} = {count * per_sample} {what[1]}; at "
                             f"most {MAX_OUTPUT_VALUES} per run (raise dt_out)")
    return int(count)


def sample_times(duration: float, dt_out: float) -> np.ndarray:
    """0, dt_out, 2 dt_out, ... up to ``duration``, with ``duration`` itself last (s)."""
    n = int(math.floor(duration / dt_out * (1 + 1e-12)))
    t = np.arange(n + 1) * dt_out
    if duration - t[-1] > 1e-9 * max(1.0, duration):
        t = np.append(t, duration)
    else:
        t[-1] = duration
    return t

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
    if not isinstance(actuator, BladderActuator):
        raise ParameterError(f"actuator must be a BladderActuator, got {type(actuator).__name__}")
    if not isinstance(gas, Gas):
        raise ParameterError(f"gas must be a Gas, got {type(gas).__name__}")
    times = check_output_times(times, actuator.n_bladders)
    check_finite("p_in", p_in)
    check_cell_count(actuator, model, cells_per_channel, cells_per_bladder, longwave_cells)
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
        outlet = p_out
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
    settings = {
        "actuator": dataclasses.asdict(actuator),
        "gas": dataclasses.asdict(gas),
        "grid": {"model": model, "cells_per_channel": cells_per_channel,
                 "cells_per_bladder": cells_per_bladder, "longwave_cells": longwave_cells,
                 "longwave_form": longwave_form, "cells": grid.n_cells},
        "solver": {"rtol": rtol, "backend": backend, "backend_used": stepper.backend},
        "p_in": p_in, "outlet": outlet, "times": times.tolist(),
        "units": {"actuator": "m, Pa (youngs); n_bladders and channel_fraction without unit",
                  "gas": "viscosity Pa s, p_atm Pa absolute, R J/(kg K), T K",
                  "p_in": "Pa gauge", "outlet": "'sealed' or Pa gauge", "times": "s"},
    }
    return SimulationResult(np.array(t), grid.probe_x.copy(), np.array(pb), np.array(pe),
                            np.array(m), np.array(q), stepper.work(), solver, settings=settings)


#: The tables of a run's recorded ``settings`` and their fields (``units`` only describes them).
SETTINGS_FIELDS = ("actuator", "gas", "grid", "solver", "p_in", "outlet", "times")
GRID_FIELDS = ("model", "cells_per_channel", "cells_per_bladder", "longwave_cells", "longwave_form")
SOLVER_FIELDS = ("rtol", "backend")


def simulate_from_settings(settings: dict) -> SimulationResult:
    """Repeat a run from the ``settings`` recorded in its JSON (``to_json()["settings"]``),
    after checking them: an unknown or missing field, or a recorded ``grid.cells`` or
    ``solver.backend_used`` that this run would not give, is a ParameterError naming it."""
    check_table("settings", settings, SETTINGS_FIELDS, ("units",))
    grid = check_table("settings.grid", settings["grid"], GRID_FIELDS, ("cells",))
    solver = check_table("settings.solver", settings["solver"], SOLVER_FIELDS, ("backend_used",))
    actuator = BladderActuator(**check_table("settings.actuator", settings["actuator"], (),
                                             tuple(f.name for f in dataclasses.fields(BladderActuator))))
    gas = Gas(**check_table("settings.gas", settings["gas"], (), tuple(f.name for f in dataclasses.fields(Gas))))
    units = settings.get("units", {})
    if not isinstance(units, dict) or not all(isinstance(v, str) for v in units.values()):
        raise ParameterError(f"settings.units must be a table of texts, got {show(units)}")
    kw = {"cells_per_channel": grid["cells_per_channel"], "cells_per_bladder": grid["cells_per_bladder"],
          "longwave_cells": grid["longwave_cells"]}
    if "cells" in grid:
        cells = check_int("settings.grid.cells", grid["cells"], 1, MAX_CELLS)
        check_cell_count(actuator, grid["model"], **kw)
        made = actuator.grid(grid["model"], longwave_form=grid["longwave_form"], **kw).n_cells
        if cells != made:
            raise ParameterError(f"settings.grid.cells = {cells} but the recorded grid has {made} cells")
    res = simulate(actuator, model=grid["model"], gas=gas, times=settings["times"], p_in=settings["p_in"],
                   outlet=settings["outlet"], rtol=solver["rtol"], longwave_form=grid["longwave_form"],
                   backend=solver["backend"], **kw)
    used = solver.get("backend_used", res.settings["solver"]["backend_used"])
    if used != res.settings["solver"]["backend_used"]:
        raise ParameterError(f"settings.solver.backend_used = {show(used)} but this run used "
                             f"{res.settings['solver']['backend_used']!r}")
    return res


def check_output_times(times, n_bladders: int = 1) -> np.ndarray:
    """``times`` (s) as a float array after checking it: positive, finite, increasing, at most
    :data:`MAX_OUTPUT_TIMES` of them up to :data:`MAX_TIME_S`."""
    if isinstance(times, (str, bytes)):
        raise ParameterError(f"times must be a sequence of seconds, e.g. [0.5, 1.0], got the text "
                             f"{times!r} (parse_times turns '0.5,1' into a list)")
    try:
        size = np.size(times)
    except Exception:  # a generator or another object numpy cannot size
        size = None
    if size is not None and size > MAX_OUTPUT_TIMES:
        raise ParameterError(f"times: at most {MAX_OUTPUT_TIMES} output times per run, got {size}")
    try:
        arr = np.atleast_1d(np.asarray(times, float))
    except (TypeError, ValueError):
        raise ParameterError(f"times must be a sequence of seconds, got {times!r}") from None
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)) or np.any(arr <= 0) \
            or np.any(np.diff(arr) <= 0):
        raise ParameterError(f"times must be positive, finite and increasing (s), got {arr.tolist()[:20]}")
    if arr.size > MAX_OUTPUT_TIMES:
        raise ParameterError(f"times: at most {MAX_OUTPUT_TIMES} output times per run, got {arr.size}")
    if arr[-1] > MAX_TIME_S:
        raise ParameterError(f"times must be <= {MAX_TIME_S:g} s, got {arr[-1]:g} s")
    if (arr.size + 1) * n_bladders > MAX_OUTPUT_VALUES:
        raise ParameterError(f"times: {arr.size + 1} output rows x {n_bladders} bladders = "
                             f"{(arr.size + 1) * n_bladders} pressures; at most {MAX_OUTPUT_VALUES}")
    return arr


def check_cell_count(actuator: BladderActuator, model: str, cells_per_channel, cells_per_bladder,
                     longwave_cells) -> int:
    """The grid's cell count, after checking it is at most :data:`MAX_CELLS` (before any
    array is made)."""
    if model == "longwave":
        cells = default_longwave_cells(actuator.n_bladders) if longwave_cells is None else longwave_cells
        cells = check_int("longwave_cells", cells, 2, MAX_CELLS)
    elif model == "resolved":
        per = (check_int("cells_per_channel", cells_per_channel, 1, MAX_CELLS)
               + check_int("cells_per_bladder", cells_per_bladder, 1, MAX_CELLS))
        cells = actuator.n_bladders * per
        if cells > MAX_CELLS:
            raise ParameterError(f"the resolved grid would have {actuator.n_bladders} bladders x {per} "
                                 f"cells = {cells} cells; at most {MAX_CELLS}")
    else:
        cells = 0  # the grid names the allowed models
    return cells


def parse_times(text: str) -> list[float]:
    """Output times, s, in the value-list grammar of every command: ``'0.5,1,2'``,
    ``'lin:0,5,201'`` or ``'geom:1e-3,5,50'`` (:func:`pneugym.errors.parse_value_list`).
    A time 0 is left out: the first output row of a run is its state at t = 0 anyway."""
    vals = parse_value_list("times", text, MAX_OUTPUT_TIMES)
    try:
        return [t for t in map(float, vals) if t != 0.0]
    except ValueError:
        raise ParameterError(f"times must be seconds ({VALUE_LIST_FORMS}), got {show(text)}") from None


__all__ = ["DEFAULT_TIMES", "MAX_CELLS", "MAX_OUTPUT_TIMES", "MAX_OUTPUT_VALUES", "MAX_TIME_S",
           "SimulationResult", "check_cell_count", "check_output_times", "parse_times", "simulate",
           "simulate_from_settings"]
