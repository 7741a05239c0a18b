"""Scripted valve experiments: a :class:`~pneugym.experiments.schedule.Schedule` run on an actuator.

:class:`ValveConfig` (frozen) holds the actuator (Eq. 18 geometry, thin-shell walls), the gas,
the fluid model, the valve (supply pressure, conductance) and the output interval;
:func:`run_valve` runs a schedule on it and returns a :class:`ValveResult`: bladder pressures,
far-end pressure, gas mass, cumulative inflow, valve state and tip pose (Eq. 19 through
:class:`~pneugym.mechanics.Mechanics`) sampled every ``dt_out`` seconds from t = 0 to the end
of the schedule (the last sample is the end, even when it is not a multiple of ``dt_out``).

The valve (at the inlet, x = 0; the far end x = L is sealed):

* ``supply``: the inlet connects to a reservoir at ``supply_pa`` through a lumped viscous
  conductance G (``conductance_m3``; the stepper's valve law, flux = G ((p_r + p_atm)^2 -
  (p_0 + p_atm)^2) / (2 mu)), or, with ``conductance_m3 = inf`` ("ideal"), the inlet face is
  held at ``supply_pa``;
* ``hold``: the inlet is sealed (no flux; the gas mass is constant);
* ``vent``: as ``supply``, to the atmosphere (0 Pa gauge).

Switching times are honoured exactly (the stepper is advanced to each switch); the valve
state recorded at a sample time is the one in effect from that time on.

Units: SI inside (Pa gauge, m, s, rad); the CSV/JSON say the unit of every column.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pneugym.errors import (
    ParameterError,
    check_choice,
    check_int,
    check_positive,
    check_range,
)
from pneugym.experiments.schedule import Schedule
from pneugym.fluid import DEFAULT_VALVE_CONDUCTANCE, BladderActuator, FluidStepper, Gas
from pneugym.fluid.dimensionless import p_atm_for_pi_P, youngs_for_pi_E
from pneugym.fluid.geometry import LONGWAVE_FORMS, MODELS
from pneugym.fluid.laws import MAX_GAUGE_PRESSURE_PA
from pneugym.fluid.simulate import MAX_OUTPUT_TIMES, MAX_TIME_S, check_cell_count, sample_count
from pneugym.fluid.simulate import sample_times as _sample_times
from pneugym.fluid.valve import set_valve
from pneugym.mechanics import (
    DEFAULT_COMPLIANCE_DEG_PER_BAR,
    Mechanics,
    compliance_from_deg_per_bar,
)
from pneugym.outputs import atomic_output, write_text
from pneugym.report import figure, save_figure

#: The valve states' colours in the plots (supply, hold, vent).
STATE_COLORS = {"supply": "#2ca02c", "hold": "#9e9e9e", "vent": "#d62728"}
STATE_CODES = {"supply": 0, "hold": 1, "vent": 2}
DELAY_FRACTION = 0.9
#: Bounds checked before anything is allocated: samples per run (t = 0 to the end every
#: dt_out), stored pressures (samples x bladders, MAX_OUTPUT_VALUES = 10^7, 80 MB per
#: array) and the run time, s (11.6 days of simulated time); declared once, in
#: pneugym.fluid.simulate.
MAX_OUTPUT_SAMPLES, MAX_DURATION_S = MAX_OUTPUT_TIMES, MAX_TIME_S
#: The scalar results of :meth:`ValveResult.summary` (what a sweep can plot).
METRICS = ("final_heading_deg", "final_tip_x_m", "final_tip_y_m", "max_heading_deg",
           "final_mean_pressure_pa", "final_mass_kg", "steady_heading_deg", "steady_tip_y_m",
           "delay_s", "delay_heading_s", "mass_balance_error", "pi_E_bladder", "pi_E_channel",
           "pi_P", "steps")


#: The flat parameter names (CLI flags, sweep parameters, the JSON ``config``) of the actuator
#: and the gas -> (part, field of :class:`~pneugym.fluid.BladderActuator` or
#: :class:`~pneugym.fluid.Gas`). ``wall`` sets both walls; ``wall_channel`` / ``wall_bladder``
#: (applied after it) set one. In this order in :data:`CONFIG_PARAMETERS`.
FLAT_PARAMETERS = {
    "length": ("actuator", ("length",)),
    "bladders": ("actuator", ("n_bladders",)),
    "r_channel": ("actuator", ("r_channel",)),
    "r_bladder": ("actuator", ("r_bladder",)),
    "wall": ("actuator", ("w_channel", "w_bladder")),
    "wall_channel": ("actuator", ("w_channel",)),
    "wall_bladder": ("actuator", ("w_bladder",)),
    "youngs": ("actuator", ("youngs",)),
    "channel_fraction": ("actuator", ("channel_fraction",)),
    "viscosity": ("gas", ("viscosity",)),
    "p_atm": ("gas", ("p_atm",)),
}


@dataclass(frozen=True)
class ValveConfig:
    """Everything that defines a valve experiment except the schedule (SI; paper Fig. 4 defaults).

    ``actuator``: the Eq. 18 geometry and thin-shell walls (:class:`~pneugym.fluid.BladderActuator`);
    ``gas``: viscosity and p_atm (:class:`~pneugym.fluid.Gas`); both default to the paper's
    Fig. 4. Model: ``model`` "resolved" (Eq. 11/17) or "longwave" (Eq. 20), with its grid
    options. Valve: ``supply_pa`` (Pa gauge), ``conductance_m3`` (m^3; ``inf`` = ideal valve).
    Mechanics: ``compliance_deg_per_bar`` (relative bend per bladder, Eq. 19; docs/model.md C5).
    Output: ``dt_out`` (s). Solver: ``rtol``, ``backend``.

    :meth:`from_params` and :meth:`with_params` take the flat names of :data:`FLAT_PARAMETERS`
    (``bladders``, ``wall``, ``youngs``, ...; the CLI's and the sweep's vocabulary), and
    :meth:`to_json` writes them.
    """

    actuator: BladderActuator = field(default_factory=BladderActuator)
    gas: Gas = field(default_factory=Gas)
    model: str = "resolved"
    supply_pa: float = 1e5
    conductance_m3: float = DEFAULT_VALVE_CONDUCTANCE
    compliance_deg_per_bar: float = DEFAULT_COMPLIANCE_DEG_PER_BAR
    dt_out: float = 0.01
    rtol: float = 1e-4
    cells_per_channel: int = 4
    cells_per_bladder: int = 1
    longwave_cells: int | None = None
    longwave_form: str = "full"
    backend: str = "auto"

    def __post_init__(self):
        set_ = object.__setattr__
        if not isinstance(self.actuator, BladderActuator):
            raise ParameterError(f"actuator must be a BladderActuator, got {type(self.actuator).__name__}")
        if not isinstance(self.gas, Gas):
            raise ParameterError(f"gas must be a Gas, got {type(self.gas).__name__}")
        check_choice("model", self.model, MODELS)
        check_choice("longwave_form", self.longwave_form, LONGWAVE_FORMS)
        set_(self, "supply_pa", check_range("supply_pa", self.supply_pa, 0.0, MAX_GAUGE_PRESSURE_PA,
                                            low_open=True, unit="Pa gauge", scalar=True))
        g = self.conductance_m3
        if isinstance(g, str) and g.strip().lower() in ("ideal", "inf"):
            g = math.inf
        try:
            g = float(g)
        except (TypeError, ValueError):
            raise ParameterError(f"conductance_m3 must be a number > 0 (m^3) or 'ideal', got {g!r}") from None
        if not g > 0 or math.isnan(g):
            raise ParameterError(f"conductance_m3 must be > 0 m^3 (or 'ideal'), got {g!r}")
        set_(self, "conductance_m3", g)
        set_(self, "compliance_deg_per_bar",
             check_positive("compliance_deg_per_bar", self.compliance_deg_per_bar, "deg/bar", scalar=True))
        set_(self, "dt_out", check_positive("dt_out", self.dt_out, "s", scalar=True))
        set_(self, "rtol", check_range("rtol", self.rtol, 1e-12, 1.0, scalar=True))
        set_(self, "cells_per_channel", check_int("cells_per_channel", self.cells_per_channel, 1))
        set_(self, "cells_per_bladder", check_int("cells_per_bladder", self.cells_per_bladder, 1))
        if self.longwave_cells is not None:
            set_(self, "longwave_cells", check_int("longwave_cells", self.longwave_cells, 2))
        check_cell_count(self.actuator, self.model, self.cells_per_channel,
                         self.cells_per_bladder, self.longwave_cells)

    # -- flat parameters --------------------------------------------------------------------
    @classmethod
    def from_params(cls, **params) -> ValveConfig:
        """The Fig. 4 defaults with :meth:`with_params` applied (flat names, ``pi_E``, ``pi_P``)."""
        return cls().with_params(**params)

    def with_params(self, **params) -> ValveConfig:
        """A copy with parameters replaced: the flat names of :data:`FLAT_PARAMETERS`, the
        other fields, ``pi_E`` (sets E so that the bladders' Π_E has the value at this supply
        and wall) and ``pi_P`` (sets p_atm = Π_P * supply; the two are independent). A
        ``wall_channel`` or ``wall_bladder`` of None leaves that wall as it is."""
        params = dict(params)
        pi_e = params.pop("pi_E", None)
        pi_p = params.pop("pi_P", None)
        bad = sorted(set(params) - set(CONFIG_PARAMETERS))
        if bad:
            raise ParameterError(f"unknown parameter(s) {', '.join(bad)}; allowed: "
                                 f"{', '.join(sorted(set(CONFIG_PARAMETERS) | {'pi_E', 'pi_P'}))}")
        if "bladders" in params:
            params["bladders"] = check_int("bladders", params["bladders"], 1, 10_000)
        parts = {"actuator": {}, "gas": {}}
        for name, (part, targets) in FLAT_PARAMETERS.items():  # ``wall`` before the single walls
            value = params.pop(name, None)
            if value is None:
                continue
            parts[part].update(dict.fromkeys(targets, value))
        cfg = dataclasses.replace(self, actuator=dataclasses.replace(self.actuator, **parts["actuator"]),
                                  gas=dataclasses.replace(self.gas, **parts["gas"]), **params)
        if pi_e is not None:
            youngs = youngs_for_pi_E(pi_e, cfg.supply_pa, cfg.actuator.r_bladder, cfg.actuator.w_bladder)
            cfg = dataclasses.replace(cfg, actuator=dataclasses.replace(cfg.actuator, youngs=youngs))
        if pi_p is not None:
            p_atm = p_atm_for_pi_P(pi_p, cfg.supply_pa)
            cfg = dataclasses.replace(cfg, gas=dataclasses.replace(cfg.gas, p_atm=p_atm))
        return cfg

    # -- the parts ------------------------------------------------------------------------
    @property
    def bladders(self) -> int:
        """N, the number of bladders (``actuator.n_bladders``)."""
        return self.actuator.n_bladders

    def mechanics(self) -> Mechanics:
        return Mechanics(self.bladders, self.actuator.cell_length,
                         compliance_from_deg_per_bar(self.compliance_deg_per_bar))

    def grid(self):
        return self.actuator.grid(self.model, cells_per_channel=self.cells_per_channel,
                                  cells_per_bladder=self.cells_per_bladder,
                                  longwave_cells=self.longwave_cells,
                                  longwave_form=self.longwave_form)

    @property
    def ideal_valve(self) -> bool:
        return math.isinf(self.conductance_m3)

    # -- dimensionless groups (Eq. 29) with p_in = the supply -------------------------------
    @property
    def pi_E(self) -> float:
        """Π_E = E w / (p_in r) of the bladders (the tubes that hold the gas), p_in = supply."""
        a = self.actuator
        return a.youngs * a.w_bladder / (self.supply_pa * a.r_bladder)

    @property
    def pi_E_channel(self) -> float:
        """Π_E of the connecting channels (the tubes that make the resistance)."""
        a = self.actuator
        return a.youngs * a.w_channel / (self.supply_pa * a.r_channel)

    @property
    def pi_P(self) -> float:
        """Π_P = p_atm / p_in with p_in = the supply pressure."""
        return self.gas.p_atm / self.supply_pa

    def flat_params(self) -> dict:
        """The actuator and gas as the flat names of :data:`FLAT_PARAMETERS`. Equal walls
        are ``wall`` (with ``wall_channel`` = ``wall_bladder`` = None); unequal ones are
        ``wall`` = the channel wall and ``wall_bladder`` = the bladder wall."""
        a, g = self.actuator, self.gas
        split = a.w_channel != a.w_bladder
        return {"length": a.length, "bladders": a.n_bladders, "r_channel": a.r_channel,
                "r_bladder": a.r_bladder, "wall": a.w_channel, "wall_channel": None,
                "wall_bladder": a.w_bladder if split else None, "youngs": a.youngs,
                "channel_fraction": a.channel_fraction, "viscosity": g.viscosity, "p_atm": g.p_atm}

    def to_json(self) -> dict:
        out = self.flat_params()
        out.update((f.name, getattr(self, f.name)) for f in dataclasses.fields(self)
                   if f.name not in ("actuator", "gas"))
        if self.ideal_valve:
            out["conductance_m3"] = "ideal"
        for name in ("specific_gas_constant", "temperature"):  # no flat name: written when not default
            if getattr(self.gas, name) != getattr(Gas(), name):
                out[name] = getattr(self.gas, name)
        out["pi_E_bladder"] = self.pi_E
        out["pi_E_channel"] = self.pi_E_channel
        out["pi_P"] = self.pi_P
        return out


#: Every parameter :meth:`ValveConfig.with_params` takes by name (besides ``pi_E``, ``pi_P``),
#: in the order of the JSON ``config``.
CONFIG_PARAMETERS = tuple(FLAT_PARAMETERS) + tuple(
    f.name for f in dataclasses.fields(ValveConfig) if f.name not in ("actuator", "gas"))


@dataclass
class ValveResult:
    """Samples of one valve run (first row t = 0, last row the end of the schedule)."""

    config: ValveConfig
    schedule: Schedule
    t: np.ndarray            #: (K,) s
    valve: list              #: (K,) state in effect from t on
    x_bladder: np.ndarray    #: (N,) bladder centres, m
    p_bladder: np.ndarray    #: (K, N) Pa gauge
    p_end: np.ndarray        #: (K,) far-end pressure, Pa gauge
    mass: np.ndarray         #: (K,) gas in the channel, Pa m^3 ((p + p_atm) * volume)
    mass_kg: np.ndarray      #: (K,) kg
    inflow: np.ndarray       #: (K,) cumulative inflow through the valve, Pa m^3
    tip_x: np.ndarray        #: (K,) m
    tip_y: np.ndarray        #: (K,) m (positive pressure bends toward +y)
    tip_heading: np.ndarray  #: (K,) rad
    work: dict
    solver_seconds: float

    @property
    def mass_balance_error(self) -> float:
        """max |mass - mass(0) - inflow| / mass(0): zero up to round-off (conservation)."""
        return float(np.max(np.abs(self.mass - self.mass[0] - self.inflow)) / self.mass[0])

    def steady_tip(self) -> tuple[float, float, float]:
        """Tip pose with every bladder at the supply pressure (the open valve's steady state)."""
        return self.config.mechanics().steady_tip(self.config.supply_pa)

    def summary(self) -> dict:
        """Scalar results: the final (e.g. sealed) bend, the actuation delay, conservation."""
        sx, sy, sh = self.steady_tip()
        return {
            "final_heading_deg": float(np.degrees(self.tip_heading[-1])),
            "final_tip_x_m": float(self.tip_x[-1]),
            "final_tip_y_m": float(self.tip_y[-1]),
            "max_heading_deg": float(np.degrees(np.max(self.tip_heading))),
            "final_mean_pressure_pa": float(np.mean(self.p_bladder[-1])),
            "final_mass_kg": float(self.mass_kg[-1]),
            "steady_heading_deg": float(np.degrees(sh)),
            "steady_tip_y_m": float(sy),
            "delay_s": crossing_time(self.t, self.tip_y, DELAY_FRACTION * sy),
            "delay_heading_s": crossing_time(self.t, self.tip_heading, DELAY_FRACTION * sh),
            "mass_balance_error": self.mass_balance_error,
            "pi_E_bladder": self.config.pi_E,
            "pi_E_channel": self.config.pi_E_channel,
            "pi_P": self.config.pi_P,
            "steps": int(self.work.get("steps", 0)),
            "solver_seconds": self.solver_seconds,
        }

    # -- output ---------------------------------------------------------------------------
    def to_json(self) -> dict:
        return {
            "config": self.config.to_json(),
            "schedule": self.schedule.to_json(),
            "t": self.t.tolist(),
            "valve": list(self.valve),
            "x_bladder": self.x_bladder.tolist(),
            "p_bladder": self.p_bladder.tolist(),
            "p_end": self.p_end.tolist(),
            "mass": self.mass.tolist(),
            "mass_kg": self.mass_kg.tolist(),
            "inflow": self.inflow.tolist(),
            "tip": {"x": self.tip_x.tolist(), "y": self.tip_y.tolist(),
                    "heading": self.tip_heading.tolist()},
            "summary": _jsonable(self.summary()),
            "work": dict(self.work),
            "units": {"t": "s", "x_bladder": "m", "p_bladder": "Pa gauge", "p_end": "Pa gauge",
                      "mass": "Pa m^3 ((p + p_atm) * volume)", "mass_kg": "kg",
                      "inflow": "Pa m^3", "tip.x": "m", "tip.y": "m", "tip.heading": "rad"},
            "delay_definition": f"first time the tip deflection y reaches {DELAY_FRACTION:g} of "
                                f"its steady value at the supply pressure (linear interpolation "
                                f"between samples); null if never",
        }

    def csv_header(self) -> list[str]:
        n = self.p_bladder.shape[1]
        return (["t_s", "valve"] + [f"p{i + 1}_pa" for i in range(n)]
                + ["p_end_pa", "mass_pa_m3", "mass_kg", "inflow_pa_m3", "tip_x_m", "tip_y_m",
                   "tip_heading_rad"])

    def write_csv(self, path) -> Path:
        """Write the samples as CSV (atomically: a full disk leaves no half file)."""
        path = Path(path)
        with atomic_output(path) as tmp, tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.csv_header())
            for k in range(self.t.size):
                w.writerow([f"{self.t[k]:.10g}", self.valve[k]]
                           + [f"{v:.10g}" for v in self.p_bladder[k]]
                           + [f"{v:.10g}" for v in (self.p_end[k], self.mass[k], self.mass_kg[k],
                                                    self.inflow[k], self.tip_x[k], self.tip_y[k],
                                                    self.tip_heading[k])])
        return path

    def write_json(self, path) -> Path:
        return write_text(path, json.dumps(self.to_json(), indent=1))

    def save(self, out_dir, *, plots: bool = True, stem: str = "valve") -> dict:
        """Write ``stem.csv``, ``stem.json`` and (``plots``) ``stem_heatmap.png`` and
        ``stem_tip.png`` into ``out_dir``; returns {kind: path}."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"csv": self.write_csv(out / f"{stem}.csv"),
                 "json": self.write_json(out / f"{stem}.json")}
        if plots:
            paths["heatmap"] = plot_heatmap(self, out / f"{stem}_heatmap.png")
            paths["tip"] = plot_tip(self, out / f"{stem}_tip.png")
        return paths


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def crossing_time(t, values, level) -> float | None:
    """First time at which ``values`` reaches ``level`` (from below for level > 0, from above
    for level < 0), linearly interpolated between samples; None if it never does."""
    t = np.asarray(t, float)
    v = np.asarray(values, float)
    if level == 0:
        return float(t[0])
    s = np.sign(level)
    reached = np.flatnonzero(s * v >= s * level)
    if reached.size == 0:
        return None
    k = int(reached[0])
    if k == 0:
        return float(t[0])
    v0, v1 = v[k - 1], v[k]
    return float(t[k - 1] + (t[k] - t[k - 1]) * (level - v0) / (v1 - v0))


def check_sampling(duration: float, dt_out: float, bladders: int = 1) -> int:
    """The number of samples of a run (t = 0 to ``duration`` every ``dt_out`` s), after
    checking it and the duration against :data:`MAX_OUTPUT_SAMPLES`, :data:`MAX_OUTPUT_VALUES`
    and :data:`MAX_DURATION_S` (before anything is allocated)."""
    duration = check_positive("duration", duration, "s")
    dt_out = check_positive("dt_out", dt_out, "s")
    if duration > MAX_DURATION_S:
        raise ParameterError(f"the schedule lasts {duration:g} s; at most {MAX_DURATION_S:g} s per run")
    return sample_count(duration, dt_out, bladders, ("bladders", "pressures"))


def sample_times(duration: float, dt_out: float) -> np.ndarray:
    """0, dt_out, 2 dt_out, ... up to ``duration``, with ``duration`` itself last."""
    check_sampling(duration, dt_out)
    return _sample_times(duration, dt_out)


def run_valve(schedule: Schedule, config: ValveConfig = ValveConfig()) -> ValveResult:
    """Run ``schedule`` on the actuator of ``config`` from rest (0 Pa gauge everywhere)."""
    if not isinstance(schedule, Schedule):
        raise ParameterError(f"schedule must be a Schedule, got {type(schedule).__name__}")
    if not isinstance(config, ValveConfig):
        raise ParameterError(f"config must be a ValveConfig, got {type(config).__name__}")
    check_sampling(schedule.duration, config.dt_out, config.bladders)
    grid = config.grid()
    gas = config.gas
    stepper = FluidStepper(grid, gas, rtol=config.rtol, backend=config.backend)
    stepper.set_outlet("sealed")
    if stepper.backend == "numba":
        from pneugym.fluid._kernel import warm_up

        warm_up()

    duration = schedule.duration
    samples = sample_times(duration, config.dt_out)
    tol = 1e-9 * max(1.0, duration)
    # Merge sample and switch times: (time, phase index or -1, is sample)
    marks = {}
    for k, ts in enumerate(samples):
        marks[k] = [float(ts), -1, True]
    extra = []
    for j, ts in enumerate(schedule.switch_times()):
        near = np.flatnonzero(np.abs(samples - ts) <= tol)
        if near.size:
            marks[int(near[0])][1] = j
        else:
            extra.append([float(ts), j, False])
    timeline = sorted(list(marks.values()) + extra, key=lambda m: m[0])

    rows_p, rows_end, rows_mass, rows_in, states = [], [], [], [], []
    state = schedule.phases[0].state
    solver = 0.0
    for ts, phase, is_sample in timeline:
        if ts > stepper.t + tol:
            c0 = time.perf_counter()
            stepper.advance(ts - stepper.t)
            solver += time.perf_counter() - c0
        if phase >= 0:
            state = schedule.phases[phase].state
            set_valve(stepper, state, config.supply_pa, config.conductance_m3)
        if is_sample:
            rows_p.append(stepper.probe_pressure()[0].copy())
            rows_end.append(float(stepper.end_pressure()[0]))
            rows_mass.append(float(stepper.mass()[0]))
            rows_in.append(float(stepper.inflow[0]))
            states.append(state)
    p = np.array(rows_p)
    mass = np.array(rows_mass)
    tip_x, tip_y, heading = config.mechanics().tip_pose(p)
    return ValveResult(config, schedule, samples.copy(), states, grid.probe_x.copy(), p,
                       np.array(rows_end), mass, mass / gas.rt, np.array(rows_in),
                       np.asarray(tip_x), np.asarray(tip_y), np.asarray(heading),
                       stepper.work(), solver)


# --------------------------------------------------------------------------------------
# Plots and video
# --------------------------------------------------------------------------------------

def _shade_states(ax, t, states, alpha=0.12):
    """Background bands in the valve-state colours."""
    start = 0
    for k in range(1, len(states) + 1):
        if k == len(states) or states[k] != states[start]:
            t1 = t[k] if k < len(states) else t[-1]
            ax.axvspan(t[start], t1, color=STATE_COLORS[states[start]], alpha=alpha, lw=0)
            start = k


def _state_legend(ax, states):
    import matplotlib.patches as mpatches

    seen = [s for s in STATE_CODES if s in states]
    handles = [mpatches.Patch(color=STATE_COLORS[s], alpha=0.35, label=s) for s in seen]
    return handles


def plot_heatmap(result: ValveResult, path) -> Path:
    """Pressure-position-time heat map (bar gauge) with the valve state above it."""
    fig, (ax_v, ax) = figure(2, 1, figsize=(7.5, 4.6), sharex=True,
                                   gridspec_kw={"height_ratios": [1, 9]})
    t, x = result.t, result.x_bladder * 100.0
    codes = np.array([STATE_CODES[s] for s in result.valve])
    from matplotlib.colors import ListedColormap

    ax_v.pcolormesh(_edges(t), [0, 1], codes[None, :], vmin=-0.5, vmax=2.5, shading="flat",
                    cmap=ListedColormap([STATE_COLORS[s] for s in STATE_CODES]))
    ax_v.set_yticks([])
    ax_v.set_ylabel("valve", rotation=0, ha="right", va="center")
    span = t[-1] - t[0] if t[-1] > t[0] else 1.0
    start = 0
    for k in range(1, len(result.valve) + 1):  # name each phase on the bar where it fits
        if k == len(result.valve) or result.valve[k] != result.valve[start]:
            t1 = t[min(k, len(t) - 1)]
            if (t1 - t[start]) / span > 0.06:
                ax_v.text(0.5 * (t[start] + t1), 0.5, result.valve[start], ha="center",
                          va="center", color="white", fontsize=8, fontweight="bold")
            start = k
    mesh = ax.pcolormesh(_edges(t), _edges(x), result.p_bladder.T / 1e5, shading="flat",
                         cmap="viridis", vmin=min(0.0, result.p_bladder.min() / 1e5),
                         vmax=max(result.config.supply_pa / 1e5, result.p_bladder.max() / 1e5))
    fig.colorbar(mesh, ax=[ax_v, ax], label="bladder pressure (bar gauge)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("bladder position x (cm)")
    cfg = result.config
    ax_v.set_title(f"{cfg.model}, N = {cfg.bladders}, supply {cfg.supply_pa / 1e5:g} bar gauge, "
                   f"{result.schedule.duration:g} s", fontsize=9)
    return save_figure(fig, path, dpi=100)


def _edges(c):
    c = np.asarray(c, float)
    if c.size == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def plot_tip(result: ValveResult, path) -> Path:
    """Tip trajectory in the chain plane (coloured by time) and tip heading against time."""
    fig, (ax1, ax2) = figure(1, 2, figsize=(10.0, 3.6),
                                   gridspec_kw={"width_ratios": [1.6, 1.0]})
    mech = result.config.mechanics()
    L = mech.chain_length_m
    sel = np.unique(np.linspace(0, result.t.size - 1, 6).round().astype(int))
    for k in sel:
        pts = mech.chain_points(result.p_bladder[k]) / L
        ax1.plot(pts[:, 0], pts[:, 1], "-", color="0.7", lw=1)
    sc = ax1.scatter(result.tip_x / L, result.tip_y / L, c=result.t, s=5, cmap="plasma", zorder=3)
    fig.colorbar(sc, ax=ax1, label="time (s)", shrink=0.8)
    ax1.set_xlabel("x / L")
    ax1.set_ylabel("y / L")
    ymin = min(0.0, float(np.min(result.tip_y / L)))
    ymax = max(0.0, float(np.max(result.tip_y / L)))
    pad = 0.05
    ax1.set_xlim(min(-pad, float(np.min(result.tip_x / L)) - pad), 1.0 + pad)
    ax1.set_ylim(ymin - pad, ymax + pad)
    ax1.set_aspect("equal", adjustable="box")
    ax1.set_title("tip trajectory (dots, by time); grey: chain at 6 times", fontsize=9)
    _shade_states(ax2, result.t, result.valve)
    ax2.plot(result.t, np.degrees(result.tip_heading), "k-", lw=1.5, label="tip heading")
    ax2.axhline(np.degrees(result.steady_tip()[2]), color="k", ls=":", lw=1,
                label="steady (all at supply)")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("tip heading (deg)")
    ax2.legend(handles=ax2.get_legend_handles_labels()[0] + _state_legend(ax2, result.valve),
               fontsize=7, loc="best")
    return save_figure(fig, path, dpi=100, tight=True)


def render_video(result: ValveResult, path, *, fps: float = 25.0, speed: float = 1.0,
                 size: tuple[int, int] = (320, 240), camera: str = "bend") -> Path:
    """MuJoCo frames of the chain (kinematic, coloured by pressure) with the pressure panel.

    ``speed`` is the playback speed relative to real time; frames are taken every
    ``round(speed / (fps dt_out))`` samples (at least one).
    """
    from pneugym.chain import ChainScene
    from pneugym.video import frames_with_panel, write_video

    fps = check_positive("fps", fps, "frames/s")
    speed = check_positive("speed", speed)
    width, height = (check_int("video width", size[0], 16), check_int("video height", size[1], 16))
    cfg = result.config
    stride = max(1, int(round(speed / (fps * cfg.dt_out))))
    idx = np.arange(0, result.t.size, stride)
    mech = cfg.mechanics()
    p_max = cfg.supply_pa
    scene = ChainScene(n_links=cfg.bladders, link_length_m=cfg.actuator.cell_length)
    try:
        def frames():
            for k in idx:
                scene.set_targets(mech.joint_angles(result.p_bladder[k]))
                scene.advance()
                scene.set_pressure_colors(result.p_bladder[k], p_max)
                yield scene.render(width, height, camera)

        pressures = (result.p_bladder[k] for k in idx)
        with atomic_output(path) as tmp:
            write_video(tmp, frames_with_panel(frames(), pressures, p_max), fps=fps)
    finally:
        scene.close()
    return Path(path)


__all__ = ["CONFIG_PARAMETERS", "DELAY_FRACTION", "FLAT_PARAMETERS", "MAX_DURATION_S", "MAX_OUTPUT_SAMPLES",
           "METRICS", "ValveConfig", "ValveResult", "check_sampling", "crossing_time", "plot_heatmap",
           "plot_tip", "render_video", "run_valve", "sample_times"]
