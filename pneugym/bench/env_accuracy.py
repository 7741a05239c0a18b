"""The reach tasks' fluid accuracy against its cost (part of ``pneugym bench env``).

A BendReach-v0 agent acting at random sets a new inlet pressure, uniform in [0, p_max], every
control period. This module drives one :class:`~pneugym.fluid.FluidStepper` per setting with
such a seeded stream (from rest, as after ``reset``) and records the bladder (probe)
pressures after every control step. Errors are max |p - p_ref| / p_max over the steps and
bladders:

* **total**: against the converged solution of the same model, the finest grid at rtol 1e-7;
  ``reference_check`` is that solution against the next coarser grid at the same rtol (an
  upper bound on the reference's own spatial error);
* **temporal**: against the same grid at rtol 1e-7; **spatial**: the same grid at rtol 1e-7
  against the converged solution;
* **model gap**: the converged long-wave solution (Eq. 20-23) against the converged resolved
  one (Eq. 11/17) -- how far apart the two models are, whatever the grid.

Cost: microseconds of solve per control step (``FluidStepper.advance`` alone, best of
``repeats``), and the stepper's work counters per control step. The env's settings come from
a :class:`~pneugym.envs.config.PneuConfig` (its defaults unless given) and
``default_longwave_cells``; the sweep always includes them, in the row marked ``default``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from pneugym.bench import _timing as tm

REFERENCE_RTOL = 1e-7


@dataclass(frozen=True)
class AccuracySize:
    episodes: int
    steps: int                          # control steps per episode
    rtols: tuple[float, ...]
    cells_per_channel: tuple[int, ...]  # resolved grids swept
    resolved_refs: tuple[int, int]      # (check, reference) cells per channel
    longwave_cells: tuple[int, ...]     # long-wave grids swept
    longwave_refs: tuple[int, int]      # (check, reference) cells
    repeats: int


class _Sweep(NamedTuple):
    """One model's grids: the setting's name, the values swept, (check, reference) values,
    the configuration's own value, and value -> Grid."""
    setting: str
    values: tuple[int, ...]
    refs: tuple[int, int]
    default: int
    make: Callable


ACCURACY_SIZES = {
    "full": AccuracySize(2, 120, (1e-2, 1e-3, 1e-4), (1, 2, 4), (8, 16), (20, 40, 80), (160, 320), 3),
    "quick": AccuracySize(1, 120, (1e-2, 1e-3, 1e-4), (1, 2, 4), (8, 16), (20, 40, 80), (160, 320), 3),
    "tiny": AccuracySize(1, 8, (1e-3,), (2,), (4, 8), (40,), (80, 160), 1),
}


def inlet_stream(p_max_pa: float, episodes: int, steps: int, seed: int = 0) -> np.ndarray:
    """(episodes, steps) inlet pressures (Pa): what random BendReach actions command."""
    return np.random.default_rng(seed).uniform(0.0, p_max_pa, size=(episodes, steps))


def run_stream(grid, gas, rtol: float, inlet: np.ndarray, period_s: float):
    """Drive one channel with ``inlet`` (episodes x steps, Pa), from rest at each episode.

    Returns (bladder pressures (episodes, steps, bladders) in Pa, seconds of solve per
    control step, work counters per control step as a dict)."""
    from pneugym.fluid import FluidStepper
    from pneugym.fluid.scheme import COUNTER_NAMES

    out = np.empty(inlet.shape + (grid.probe_x.size,))
    wall = 0.0
    work = np.zeros(len(COUNTER_NAMES))
    for e, stream in enumerate(inlet):
        st = FluidStepper(grid, gas, rtol=rtol)
        for k, p_in in enumerate(stream):
            st.set_inlet("pressure", pressure=float(p_in))
            t0 = time.perf_counter()
            st.advance(period_s)
            wall += time.perf_counter() - t0
            out[e, k] = st.probe_pressure()[0]
        work += st.counters[0]
    n = inlet.size
    return out, wall / n, {name: float(w) / n for name, w in zip(COUNTER_NAMES, work)}


def measure_accuracy(size: str = "quick", *, config=None, progress: bool = True) -> dict:
    """Error against cost of the reach tasks' fluid settings; see the module docstring."""
    from pneugym.envs.config import PneuConfig
    from pneugym.errors import ParameterError
    from pneugym.fluid.geometry import default_longwave_cells

    cfg = config if config is not None else PneuConfig()
    if not isinstance(cfg, PneuConfig):
        raise ParameterError(f"config must be a PneuConfig, got {type(cfg).__name__}")
    sz = ACCURACY_SIZES[tm.check_size(size)]
    act, gas, p_max, period = cfg.actuator, cfg.gas, cfg.p_max_pa, cfg.control_period_s
    inlet = inlet_stream(p_max, sz.episodes, sz.steps)
    sweeps = {
        "resolved": _Sweep("cells_per_channel", sz.cells_per_channel, sz.resolved_refs,
                           cfg.cells_per_channel,
                           lambda n: act.grid("resolved", cells_per_channel=n)),
        "longwave": _Sweep("longwave_cells", sz.longwave_cells, sz.longwave_refs,
                           default_longwave_cells(act.n_bladders),
                           lambda n: act.grid("longwave", longwave_cells=n)),
    }
    res = {"settings": {"episodes": sz.episodes, "steps_per_episode": sz.steps,
                        "control_period_s": period, "p_max_pa": p_max,
                        "reference_rtol": REFERENCE_RTOL, "inlet": "uniform in [0, p_max] each "
                        "control step (seeded 0), from rest each episode"},
           "references": {}, "points": []}
    converged, tight = {}, {}
    # the sweep always holds the configuration's own setting (its "default" row)
    rtols = sorted(set(sz.rtols) | {cfg.rtol}, reverse=True)
    tasks = [(m, None) for m in sweeps] + [(m, (n, rtol)) for m, sw in sweeps.items()
                                           for n in sorted(set(sw.values) | {sw.default})
                                           for rtol in rtols]
    for model, setting in tm.progress(tasks, desc="env accuracy", enabled=progress):
        sw = sweeps[model]
        if setting is None:  # the converged solution, and its check one grid coarser
            n_check, n_ref = sw.refs
            ref_grid = sw.make(n_ref)
            ref, _, _ = run_stream(ref_grid, gas, REFERENCE_RTOL, inlet, period)
            check, _, _ = run_stream(sw.make(n_check), gas, REFERENCE_RTOL, inlet, period)
            converged[model] = ref
            res["references"][model] = {"setting": sw.setting, "value": n_ref, "check_value": n_check,
                                        "cells": ref_grid.n_cells,
                                        "reference_check": float(np.abs(check - ref).max() / p_max)}
            continue
        n, rtol = setting
        grid = sw.make(n)
        p, cost, work = min((run_stream(grid, gas, rtol, inlet, period)
                             for _ in range(max(1, sz.repeats))), key=lambda r: r[1])
        if (model, n) not in tight:  # the same grid in time-converged form, once per grid
            tight[model, n] = run_stream(grid, gas, REFERENCE_RTOL, inlet, period)[0]
        exact_in_time, ref = tight[model, n], converged[model]
        res["points"].append({
            "model": model, "setting": sw.setting, "value": n, "cells": grid.n_cells, "rtol": rtol,
            "default": n == sw.default and rtol == cfg.rtol,
            "total_error": float(np.abs(p - ref).max() / p_max),
            "temporal_error": float(np.abs(p - exact_in_time).max() / p_max),
            "spatial_error": float(np.abs(exact_in_time - ref).max() / p_max),
            "us_per_control_step": 1e6 * cost, "work_per_control_step": work})
    gap = np.abs(converged["longwave"] - converged["resolved"]) / p_max
    res["model_gap"] = {"max": float(gap.max()), "mean": float(gap.mean()),
                        "max_per_bladder": gap.max(axis=(0, 1)).tolist()}
    return res


def accuracy_markdown(acc: dict) -> list[str]:
    """Lines of the accuracy table of docs/benchmarks.md."""
    s = acc["settings"]
    out = ["", f"Fluid accuracy of the reach tasks (bladder pressures, max over {s['episodes']} x "
           f"{s['steps_per_episode']} random-inlet control steps and every bladder, in p_max; "
           f"references at rtol {s['reference_rtol']:g}):", ""]
    for model, r in acc["references"].items():
        out.append(f"* {model} reference: {r['setting']} = {r['value']} ({r['cells']} cells); "
                   f"against {r['setting']} = {r['check_value']}: {r['reference_check']:.1e}")
    g = acc["model_gap"]
    out += [f"* model gap, converged long-wave against converged resolved: max {g['max']:.1e}, "
            f"mean {g['mean']:.1e}", "",
            "| model | cells | rtol | total error | temporal | spatial | us per control step | steps | Newton |",
            "|---|---|---|---|---|---|---|---|---|"]
    for p in acc["points"]:
        mark = " (default)" if p["default"] else ""
        w = p["work_per_control_step"]
        out.append(f"| {p['model']}{mark} | {p['cells']} | {p['rtol']:g} | {p['total_error']:.1e} | "
                   f"{p['temporal_error']:.1e} | {p['spatial_error']:.1e} | "
                   f"{p['us_per_control_step']:.0f} | {w['steps']:.1f} | {w['newton_iterations']:.1f} |")
    return out
