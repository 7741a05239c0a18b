"""``pneugym bench fluid``: wall time against error for the fluid stepper and its scipy peer.

What is measured (every timing is the best of ``repeats`` runs of the solve alone; set-up,
numba compilation and probing are outside the timer):

* **Single runs** of 5 s from rest, outputs at :data:`OUTPUT_TIMES`, on five problems:
  the paper's Fig. 4 actuator (inlet stepped to 1 bar gauge at t = 0, far end sealed) with
  10 and 30 bladders, resolved (Eq. 11/17) and long-wave (Eq. 20-23); and a *smooth*
  problem, the long-wave 10-bladder channel (a uniform tube with the averaged laws) with the
  inlet ramped linearly from 0 to 1 bar over the first second and then held (no jump, so
  the solution is smooth in space and time and the schemes show their nominal orders).
  The stepper runs over a range of rtol on several grids; scipy's ``solve_ivp`` (BDF,
  Radau, LSODA; atol = rtol * p_in; outputs by ``t_eval``) over a range of rtol on the
  default grid of each problem, on the same discretisation (:mod:`pneugym.bench._peer`).
* **Errors**: max over output times and bladders of |p - p_ref| / p_in. *Temporal*: against
  the stepper at rtol :attr:`Size.ref_rtol_temporal` on the same grid, itself checked against
  scipy Radau at rtol :attr:`Size.radau_rtol` (difference reported). *Total*: against the
  stepper (rtol :attr:`Size.ref_rtol_total`) on the finest of three grids refined by 2; the
  error of that reference is estimated by Richardson, |p_f - p_m| / (2^q - 1), with the order
  q observed on the three grids.
* **Control loop**: 200 control steps of 25 ms (5 s) on the default Fig. 4 grid, the inlet
  pressure drawn uniformly in [0, 1 bar] (seeded) and held over each step; the stepper with
  one ``advance`` per step against one ``solve_ivp`` restart per step; error at the 200
  step ends against the stepper at rtol ``ref_rtol_temporal`` on the same sequence.
* **Cost against cells** at rtol 1e-4: wall seconds per simulated second as the resolved
  grid (cells per connecting channel) and the long-wave grid are refined; log-log slopes.

Headlines (``results["headline"]``): ``speedup_vs_scipy_at_1e-4`` = best scipy variant's wall
time / the stepper's, each at the *cheapest measured point* with temporal error <= 1e-4 p_in
(log-log interpolated figures are given beside them), on the Fig. 4 default grid (N = 10,
resolved); the same for the control loop; and the cost slope.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from pneugym.bench import _timing as tm

OUTPUT_TIMES = (0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
P_IN = 1.0e5            # Pa gauge, the Fig. 4 inlet step (ERRATA 4)
ERROR_TARGET = 1e-4     # of p_in
CONTROL_DT = 0.025      # s
TARGETS = {
    "fig4_solver_seconds_at_1e-4": 7e-3,
    "speedup_vs_scipy_at_1e-4": 20.0,
    "control_loop_speedup_more_than_single_run": True,
    "cost_slope_cells": 1.0,
}
#: scipy variants: (method, jacobian, rhs)
ALL_VARIANTS = tuple((m, j, r) for m in ("BDF", "Radau", "LSODA")
                     for j, r in (("analytic", "numpy"), ("fd", "numpy"), ("analytic", "compiled")))


@dataclass(frozen=True)
class Problem:
    """One benchmark problem: actuator, model, inlet history and the grid levels.

    A grid *level* is ``cells_per_channel`` for the resolved model and the number of cells
    for the long-wave model.
    """

    name: str
    description: str
    n_bladders: int
    model: str
    ramp_s: float | None      # None: inlet stepped at t = 0; else linear ramp over ramp_s
    default: int
    levels: tuple[int, ...]
    ref_levels: tuple[int, int, int]

    def grid(self, level: int):
        from pneugym.fluid import BladderActuator

        act = BladderActuator(n_bladders=self.n_bladders)
        if self.model == "resolved":
            return act.grid("resolved", cells_per_channel=level)
        return act.grid("longwave", longwave_cells=level)

    def grid_label(self, level: int) -> dict:
        return {"cells_per_channel": level, "cells_per_bladder": 1} if self.model == "resolved" \
            else {"longwave_cells": level}

    def inlet(self, t: float) -> float:
        if self.ramp_s is None:
            return P_IN
        return P_IN * min(t / self.ramp_s, 1.0)

    def knots(self) -> list[float]:
        """Times where the inlet history has a kink (scipy restarts there)."""
        return [] if self.ramp_s is None else [self.ramp_s]


def _fig4(n, model, default, levels, refs):
    what = "resolved (Eq. 11/17)" if model == "resolved" else "long-wave (Eq. 20-23)"
    return Problem(f"fig4_N{n}_{model}", f"Fig. 4 actuator, {n} bladders, {what}, inlet step "
                   "to 1 bar gauge at t = 0, far end sealed", n, model, None, default, levels, refs)


SMOOTH_DESCRIPTION = ("smooth problem: the 10-bladder long-wave channel (a uniform tube with the "
                      "Eq. 22/23 averaged laws), inlet ramped linearly 0 -> 1 bar gauge over "
                      "0-1 s then held, far end sealed")


@dataclass(frozen=True)
class Size:
    problems: tuple[Problem, ...]
    stepper_rtols: tuple[float, ...]
    scipy_rtols: tuple[float, ...]
    variants: tuple[tuple[str, str, str], ...]
    ref_rtol_temporal: float
    ref_rtol_total: float
    radau_rtol: float
    repeats: int
    budget_s: float
    control_steps: int
    control_stepper_rtols: tuple[float, ...]
    control_scipy_rtols: tuple[float, ...]
    control_variants: tuple[tuple[str, str, str], ...]
    control_check_rtol: float
    cells_resolved: tuple[int, ...]
    cells_longwave: tuple[int, ...]
    cells_variants: tuple[tuple[str, str, str], ...] = (("LSODA", "analytic", "numpy"),
                                                        ("LSODA", "analytic", "compiled"))
    radau_budget_s: float = 600.0
    headline_rounds: int = 5
    headline_pause_s: float = 2.0


_HALF_DECADES = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6)

SIZES = {
    "full": Size(
        problems=(_fig4(10, "resolved", 4, (1, 2, 4, 8), (8, 16, 32)),
                  _fig4(30, "resolved", 4, (1, 2, 4, 8), (8, 16, 32)),
                  _fig4(10, "longwave", 40, (20, 40, 80, 160), (160, 320, 640)),
                  _fig4(30, "longwave", 120, (30, 60, 120, 240), (240, 480, 960)),
                  Problem("smooth_ramp_longwave", SMOOTH_DESCRIPTION, 10, "longwave", 1.0, 40,
                          (20, 40, 80, 160), (160, 320, 640))),
        stepper_rtols=_HALF_DECADES,
        scipy_rtols=(1e-2, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6),
        variants=ALL_VARIANTS,
        ref_rtol_temporal=1e-10, ref_rtol_total=1e-9, radau_rtol=1e-12,
        repeats=3, budget_s=10.0,
        control_steps=200,
        control_stepper_rtols=_HALF_DECADES,
        control_scipy_rtols=(1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 1e-6),
        control_variants=ALL_VARIANTS,
        control_check_rtol=1e-10,
        cells_resolved=(2, 4, 8, 16, 32, 64),
        cells_longwave=(40, 80, 160, 320, 640, 1280, 2560),
    ),
    "quick": Size(
        problems=(_fig4(10, "resolved", 4, (2, 4), (4, 8, 16)),
                  _fig4(30, "resolved", 4, (2, 4), (4, 8, 16)),
                  _fig4(10, "longwave", 40, (20, 40), (80, 160, 320)),
                  _fig4(30, "longwave", 120, (60, 120), (120, 240, 480)),
                  Problem("smooth_ramp_longwave", SMOOTH_DESCRIPTION, 10, "longwave", 1.0, 40,
                          (20, 40), (80, 160, 320))),
        stepper_rtols=(1e-3, 3e-4, 1e-4, 1e-5),
        scipy_rtols=(1e-3, 1e-4, 1e-5),
        variants=(("BDF", "analytic", "numpy"), ("Radau", "analytic", "numpy"),
                  ("LSODA", "analytic", "numpy"), ("LSODA", "fd", "numpy"),
                  ("LSODA", "analytic", "compiled")),
        ref_rtol_temporal=1e-9, ref_rtol_total=1e-8, radau_rtol=1e-10,
        repeats=3, budget_s=5.0,
        control_steps=80,
        control_stepper_rtols=(1e-3, 3e-4, 1e-4, 1e-5),
        control_scipy_rtols=(1e-3, 1e-4, 1e-5),
        control_variants=(("BDF", "analytic", "numpy"), ("LSODA", "analytic", "numpy"),
                          ("LSODA", "analytic", "compiled")),
        control_check_rtol=1e-9,
        cells_resolved=(2, 4, 8, 16),
        cells_longwave=(40, 80, 160, 320),
        radau_budget_s=120.0,
        headline_rounds=2,
        headline_pause_s=0.5,
    ),
    "tiny": Size(
        problems=(_fig4(10, "resolved", 2, (1, 2), (2, 4, 8)),
                  Problem("smooth_ramp_longwave", SMOOTH_DESCRIPTION, 10, "longwave", 1.0, 20,
                          (20,), (20, 40, 80))),
        stepper_rtols=(1e-3, 1e-4),
        scipy_rtols=(1e-3, 1e-5),
        variants=(("LSODA", "analytic", "numpy"), ("BDF", "analytic", "compiled")),
        ref_rtol_temporal=1e-6, ref_rtol_total=1e-6, radau_rtol=1e-6,
        repeats=1, budget_s=5.0,
        control_steps=6,
        control_stepper_rtols=(1e-3, 1e-4),
        control_scipy_rtols=(1e-5,),
        control_variants=(("LSODA", "analytic", "numpy"),),
        control_check_rtol=1e-6,
        cells_resolved=(1, 2),
        cells_longwave=(20, 40),
        radau_budget_s=30.0,
        headline_rounds=1,
        headline_pause_s=0.0,
    ),
}


# --- runners -----------------------------------------------------------------------------
def _gas():
    from pneugym.fluid import Gas

    return Gas()


def _stepper_factory(grid, gas, problem: Problem, rtol: float):
    from pneugym.fluid import FluidStepper

    def make():
        st = FluidStepper(grid, gas, rtol=rtol)
        st.set_outlet("sealed")
        st.set_inlet("pressure", pressure=problem.inlet(0.0))
        return st

    return make


def _stepper_single(st, problem: Problem, times):
    """Advance through the output times; returns the cell pressures there (len(times), cells)."""
    out = np.empty((len(times), st.n_cells))
    ramp = problem.ramp_s is not None
    for k, t in enumerate(times):
        if ramp:
            st.advance(t - st.t, inlet_pressure_end=problem.inlet(t))
        else:
            st.advance(t - st.t)
        out[k] = st.p[0]
    return out


def _scipy_single(peer, problem: Problem, times, method, jac, rtol, budget_s):
    """solve_ivp through the output times, restarting at the inlet knots."""
    peer.set_inlet(problem.inlet)
    edges = [0.0] + [k for k in problem.knots() if k < times[-1]] + [times[-1]]
    y = np.zeros(peer.n)
    out = []
    work = {"nfev": 0, "njev": 0, "nlu": 0}
    deadline = time.perf_counter() + budget_s
    for a, b in zip(edges[:-1], edges[1:]):
        te = [t for t in times if a < t <= b]
        sol = peer.solve((a, b), y, method=method, rtol=rtol, atol=rtol * P_IN, jac=jac,
                         t_eval=te, budget_s=max(deadline - time.perf_counter(), 0.0))
        if sol.status != 0:
            raise _Failed(sol.message)
        out.append(sol.y.T)
        y = sol.y[:, -1]
        for key in work:
            work[key] += int(getattr(sol, key))
    return np.concatenate(out), work


class _Failed(Exception):
    pass


def _error(p_cells, grid, ref_probe) -> float:
    return float(np.max(np.abs(grid.probe(p_cells) - ref_probe)) / P_IN)


def _time_stepper(make, body, repeats):
    from pneugym.errors import SolverError

    try:
        wall, (out, st), runs = tm.best_of(lambda st: (body(st), st), repeats, setup=make)
    except SolverError as exc:
        return None, None, {"status": "failed", "message": str(exc)}
    return wall, out, {"status": "ok", "repeats": runs, "work": st.work()}


def _time_scipy(fn, repeats, budget_s):
    try:
        wall, (out, work), runs = tm.best_of(fn, repeats)
    except tm.BudgetExceeded:
        return None, None, {"status": "budget", "message": f"aborted after {budget_s:g} s"}
    except (_Failed, FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
        return None, None, {"status": "failed", "message": str(exc)[:200]}
    return wall, out, {"status": "ok", "repeats": runs, "work": work}


def _richardson(coarse, mid, fine):
    """Observed order q and the error estimate |fine - mid| / (2^q - 1) (of p_in)."""
    d1 = float(np.max(np.abs(mid - coarse))) / P_IN
    d2 = float(np.max(np.abs(fine - mid))) / P_IN
    if d2 <= 0 or d1 <= 0:
        return None, d2
    q = math.log2(d1 / d2)
    est = d2 / (2.0 ** q - 1.0) if q > 0.1 else d2
    return q, est


# --- the benchmark -----------------------------------------------------------------------
def measure(size: str = "quick", *, progress: bool = True) -> dict:
    """Run the fluid benchmark at ``size`` ("tiny", "quick" or "full"); returns the results."""
    from pneugym.bench._peer import ScipyPeer
    from pneugym.fluid._kernel import warm_up

    cfg = SIZES[tm.check_size(size)]
    gas = _gas()
    warm_up()
    times = np.asarray(OUTPUT_TIMES)
    results = {
        "benchmark": "fluid", "size": size, "machine": tm.machine_info(),
        "settings": {
            "output_times_s": list(OUTPUT_TIMES), "p_in_pa": P_IN, "error_target": ERROR_TARGET,
            "error_metric": "max over output times and bladders of |p - p_ref| / p_in",
            "scipy_atol": "rtol * p_in", "repeats": cfg.repeats,
            "timing": "best of `repeats` runs of the solve alone (runs slower than 3 s are not repeated)",
            "scipy_budget_s": cfg.budget_s,
            "cost_at_error": "cheapest measured point with error <= target (log-log interpolation "
                             "on the Pareto front is reported beside it)",
            **{k: v for k, v in asdict(cfg).items() if k not in ("problems",)},
        },
        "targets": TARGETS, "problems": {}, "points": [],
    }
    points = results["points"]
    started = time.perf_counter()

    for prob in tm.progress(cfg.problems, desc="fluid problems", enabled=progress):
        info = {"description": prob.description, "model": prob.model,
                "n_bladders": prob.n_bladders, "default_grid": prob.grid_label(prob.default)}
        levels = sorted(set(prob.levels) | {prob.default})
        # total-error reference: three refined grids, Richardson estimate of its error
        ref_runs = {}
        for lev in prob.ref_levels:
            g = prob.grid(lev)
            st = _stepper_factory(g, gas, prob, cfg.ref_rtol_total)()
            ref_runs[lev] = g.probe(_stepper_single(st, prob, times))
        q, est = _richardson(*(ref_runs[lev] for lev in prob.ref_levels))
        total_ref = ref_runs[prob.ref_levels[-1]]
        info["total_reference"] = {
            "grid": prob.grid_label(prob.ref_levels[-1]), "cells": prob.grid(prob.ref_levels[-1]).n_cells,
            "rtol": cfg.ref_rtol_total, "richardson_grids": [prob.grid_label(lev) for lev in prob.ref_levels],
            "observed_order": q, "estimated_error": est,
        }
        temporal_refs = {}
        for lev in levels:
            g = prob.grid(lev)
            st = _stepper_factory(g, gas, prob, cfg.ref_rtol_temporal)()
            c0 = time.perf_counter()
            temporal_refs[lev] = g.probe(_stepper_single(st, prob, times))
            info.setdefault("temporal_reference_seconds", {})[str(lev)] = time.perf_counter() - c0
        # check the temporal reference on the default grid against scipy Radau
        g = prob.grid(prob.default)
        peer = ScipyPeer(g, gas, rhs="compiled")
        peer.warm_up()
        c0 = time.perf_counter()
        try:
            out, _ = _scipy_single(peer, prob, times, "Radau", "analytic", cfg.radau_rtol,
                                   cfg.radau_budget_s)
            diff = float(np.max(np.abs(g.probe(out) - temporal_refs[prob.default]))) / P_IN
            status = "ok"
        except (tm.BudgetExceeded, _Failed) as exc:
            diff, status = None, f"not finished: {type(exc).__name__} {exc}"
        info["radau_check"] = {"rtol": cfg.radau_rtol, "jacobian": "analytic", "rhs": "compiled",
                               "stepper_reference_rtol": cfg.ref_rtol_temporal,
                               "max_difference": diff, "status": status,
                               "wall_s": time.perf_counter() - c0}
        info["total_vs_temporal_reference_default_grid"] = float(
            np.max(np.abs(temporal_refs[prob.default] - total_ref))) / P_IN
        results["problems"][prob.name] = info

        # the stepper: every grid, every rtol
        for lev in levels:
            g = prob.grid(lev)
            for rtol in cfg.stepper_rtols:
                make = _stepper_factory(g, gas, prob, rtol)
                wall, out, rec = _time_stepper(make, lambda st: _stepper_single(st, prob, times),
                                               cfg.repeats)
                rec.update(problem=prob.name, kind="single_run", method="pneugym",
                           grid=prob.grid_label(lev), cells=g.n_cells, rtol=rtol,
                           default_grid=lev == prob.default, wall_s=wall)
                if out is not None:
                    rec["error_temporal"] = _error(out, g, temporal_refs[lev])
                    rec["error_total"] = _error(out, g, total_ref)
                points.append(rec)
        # scipy on the default grid
        g = prob.grid(prob.default)
        peers = {}
        for method, jac, rhs in cfg.variants:
            if rhs not in peers:
                peers[rhs] = ScipyPeer(g, gas, rhs=rhs)
                peers[rhs].warm_up()
            peer = peers[rhs]
            gave_up = None
            for rtol in cfg.scipy_rtols:
                rec = {"problem": prob.name, "kind": "single_run", "method": f"scipy-{method}",
                       "jacobian": jac, "rhs": rhs, "grid": prob.grid_label(prob.default),
                       "cells": g.n_cells, "rtol": rtol, "atol": rtol * P_IN, "default_grid": True}
                if gave_up is not None:
                    rec.update(status="skipped", message=f"a looser rtol ({gave_up:g}) exceeded the budget",
                               wall_s=None)
                    points.append(rec)
                    continue
                wall, out, r = _time_scipy(
                    lambda: _scipy_single(peer, prob, times, method, jac, rtol, cfg.budget_s),
                    cfg.repeats, cfg.budget_s)
                rec.update(r, wall_s=wall)
                if out is not None:
                    rec["error_temporal"] = _error(out, g, temporal_refs[prob.default])
                    rec["error_total"] = _error(out, g, total_ref)
                elif r["status"] == "budget":
                    gave_up = rtol
                points.append(rec)

    results["control_loop"] = _control_loop(cfg, gas, progress)
    results["cost_vs_cells"] = _cost_vs_cells(cfg, gas, progress)
    results["headline"] = head = _headlines(results)
    head["reruns"] = rr = _rerun_headlines(results, cfg, gas, progress)
    # the headline figures: best over the sweep and every rerun, for both sides
    for name, key in (("speedup_vs_scipy_at_1e-4", "single_run_numpy_rhs"),
                      ("speedup_vs_scipy_compiled_rhs_at_1e-4", "single_run_compiled_rhs"),
                      ("control_loop_speedup_vs_scipy_at_1e-4", "control_loop_numpy_rhs"),
                      ("control_loop_speedup_vs_scipy_compiled_rhs_at_1e-4", "control_loop_compiled_rhs")):
        head[name + "_sweep_only"] = head[name]
        if key in rr:
            head[name] = rr[key]["speedup"]
    default = head.get("fig4_stepper_default_settings")
    if default:
        default["wall_s_sweep_only"] = default["wall_s"]
        default["wall_s"] = rr["fig4_default_settings"]["stepper_best_s"]
    head["targets_met"] = _targets_met(head)
    results["speedup_vs_scipy_at_1e-4"] = head["speedup_vs_scipy_at_1e-4"]
    results["elapsed_s"] = time.perf_counter() - started
    results["machine"]["load_average_at_end"] = tm.load_average()
    return results


class _ControlLoop:
    """The control-loop problem: ``steps`` periods of 25 ms on the Fig. 4 default grid, a
    seeded random inlet pressure held over each period."""

    def __init__(self, steps: int, gas):
        from pneugym.fluid import BladderActuator

        self.grid = BladderActuator(n_bladders=10).grid("resolved")
        self.gas = gas
        self.n = steps
        self.seq = np.random.default_rng(0).uniform(0.0, P_IN, steps)

    def make(self, rtol):
        from pneugym.fluid import FluidStepper

        def _m():
            st = FluidStepper(self.grid, self.gas, rtol=rtol)
            st.set_outlet("sealed")
            return st
        return _m

    def stepper_loop(self, st):
        out = np.empty((self.n, st.n_cells))
        seq = self.seq
        for k in range(self.n):
            st.set_inlet("pressure", pressure=seq[k])
            st.advance(CONTROL_DT)
            out[k] = st.p[0]
        return out

    def scipy_loop(self, peer, method, jac, rtol, budget_s):
        y = np.zeros(peer.n)
        out = np.empty((self.n, peer.n))
        work = {"nfev": 0, "njev": 0, "nlu": 0}
        deadline = time.perf_counter() + budget_s
        for k in range(self.n):
            peer.set_inlet(self.seq[k])
            t0 = k * CONTROL_DT
            sol = peer.solve((t0, t0 + CONTROL_DT), y, method=method, rtol=rtol, atol=rtol * P_IN,
                             jac=jac, budget_s=max(deadline - time.perf_counter(), 0.0))
            if sol.status != 0:
                raise _Failed(sol.message)
            y = sol.y[:, -1]
            out[k] = y
            for key in work:
                work[key] += int(getattr(sol, key))
        return out, work


def _control_loop(cfg: Size, gas, progress: bool) -> dict:
    from pneugym.bench._peer import ScipyPeer

    loop = _ControlLoop(cfg.control_steps, gas)
    g = loop.grid
    res = {"problem": "fig4_N10_resolved", "grid": {"cells_per_channel": 4, "cells_per_bladder": 1},
           "cells": g.n_cells, "steps": loop.n, "control_period_s": CONTROL_DT,
           "inlet": "uniform random in [0, p_in] per step (numpy default_rng(0)), held over the step",
           "error_metric": "max over step ends and bladders of |p - p_ref| / p_in",
           "scipy": "one solve_ivp per control step, started from the previous end state",
           "reference_rtol": cfg.ref_rtol_temporal, "points": []}
    ref = g.probe(loop.stepper_loop(loop.make(cfg.ref_rtol_temporal)()))
    peer = ScipyPeer(g, gas, rhs="compiled")
    peer.warm_up()
    c0 = time.perf_counter()
    try:
        out, _ = loop.scipy_loop(peer, "Radau", "analytic", cfg.control_check_rtol, cfg.radau_budget_s)
        res["radau_check"] = {"rtol": cfg.control_check_rtol, "rhs": "compiled", "status": "ok",
                              "max_difference": float(np.max(np.abs(g.probe(out) - ref))) / P_IN}
    except (tm.BudgetExceeded, _Failed) as exc:
        res["radau_check"] = {"rtol": cfg.control_check_rtol, "status": f"not finished: {exc!r}"}
    res["radau_check"]["wall_s"] = time.perf_counter() - c0
    tasks = [("pneugym", None, None, r) for r in cfg.control_stepper_rtols]
    tasks += [(m, j, rh, r) for m, j, rh in cfg.control_variants for r in cfg.control_scipy_rtols]
    peers = {}
    gave_up = {}
    for method, jac, rhs, rtol in tm.progress(tasks, desc="control loop", enabled=progress):
        if method == "pneugym":
            wall, out, rec = _time_stepper(loop.make(rtol), loop.stepper_loop, cfg.repeats)
            rec.update(method="pneugym", rtol=rtol, wall_s=wall)
        else:
            key = (method, jac, rhs)
            rec = {"method": f"scipy-{method}", "jacobian": jac, "rhs": rhs, "rtol": rtol,
                   "atol": rtol * P_IN}
            if key in gave_up:
                rec.update(status="skipped", wall_s=None,
                           message=f"a looser rtol ({gave_up[key]:g}) exceeded the budget")
                res["points"].append(rec)
                continue
            if rhs not in peers:
                peers[rhs] = ScipyPeer(g, gas, rhs=rhs)
                peers[rhs].warm_up()
            budget = 2 * cfg.budget_s
            wall, out, r = _time_scipy(
                lambda: loop.scipy_loop(peers[rhs], method, jac, rtol, budget), cfg.repeats, budget)
            rec.update(r, wall_s=wall)
            if r["status"] == "budget":
                gave_up[key] = rtol
        if out is not None:
            rec["error"] = float(np.max(np.abs(g.probe(out) - ref))) / P_IN
        res["points"].append(rec)
    return res


def _rerun_headlines(results, cfg: Size, gas, progress: bool) -> dict:
    """Time the points behind the headline speedups again, ``cfg.headline_rounds`` rounds
    spread over time (a pause between rounds), each round best of ``cfg.repeats``. Under a
    shared, bursty load the best over all rounds is the least disturbed measurement."""
    from pneugym.bench._peer import ScipyPeer

    head = results["headline"]
    prob = next(p for p in cfg.problems if p.name == head["problem"])
    g = prob.grid(prob.default)
    times = np.asarray(OUTPUT_TIMES)
    loop = _ControlLoop(cfg.control_steps, gas)
    jobs = []  # (key, side, timing function)
    for key, detail in (("single_run_numpy_rhs", head["speedup_vs_scipy_at_1e-4_detail"]),
                        ("single_run_compiled_rhs", head["speedup_vs_scipy_compiled_rhs_at_1e-4_detail"]),
                        ("control_loop_numpy_rhs", head["control_loop_detail"]),
                        ("control_loop_compiled_rhs", head["control_loop_compiled_rhs_detail"])):
        if detail.get("stepper_rtol") is None or detail.get("best_scipy") is None:
            continue
        method, jac, rhs = detail["best_scipy"][len("scipy-"):].split("/")
        peer = ScipyPeer(loop.grid if key.startswith("control") else g, gas, rhs=rhs)
        peer.warm_up()
        srt, prt = detail["stepper_rtol"], detail["best_scipy_rtol"]
        if key.startswith("control"):
            st_fn = (loop.make(srt), loop.stepper_loop)
            sc_fn = (lambda peer=peer, m=method, j=jac, r=prt:
                     loop.scipy_loop(peer, m, j, r, np.inf))
        else:
            st_fn = (_stepper_factory(g, gas, prob, srt), lambda st: _stepper_single(st, prob, times))
            sc_fn = (lambda peer=peer, m=method, j=jac, r=prt:
                     _scipy_single(peer, prob, times, m, j, r, np.inf))
        jobs.append((key, detail, st_fn, sc_fn))
    out = {"rounds": cfg.headline_rounds, "repeats_per_round": cfg.repeats,
           "fig4_default_settings": {"rtol": 1e-4, "grid": prob.grid_label(prob.default),
                                     "stepper_rounds_s": []}}
    default_fn = (_stepper_factory(g, gas, prob, 1e-4), lambda st: _stepper_single(st, prob, times))
    for key, detail, _, _ in jobs:
        out[key] = {"stepper_rtol": detail["stepper_rtol"], "scipy": detail["best_scipy"],
                    "scipy_rtol": detail["best_scipy_rtol"], "stepper_rounds_s": [],
                    "scipy_rounds_s": [], "load_average": []}
    for r in tm.progress(range(cfg.headline_rounds), desc="headline reruns", enabled=progress):
        if r:
            time.sleep(cfg.headline_pause_s)
        w, _, _ = tm.best_of(default_fn[1], cfg.repeats, setup=default_fn[0])
        out["fig4_default_settings"]["stepper_rounds_s"].append(w)
        for key, detail, (make, body), sc in jobs:
            w_st, _, _ = tm.best_of(body, cfg.repeats, setup=make)
            w_sc, _, _ = tm.best_of(sc, cfg.repeats)
            out[key]["stepper_rounds_s"].append(w_st)
            out[key]["scipy_rounds_s"].append(w_sc)
            out[key]["load_average"].append(tm.load_average())
    d = out["fig4_default_settings"]
    sweep = (head.get("fig4_stepper_default_settings") or {}).get("wall_s")
    d["stepper_best_s"] = min(d["stepper_rounds_s"] + ([sweep] if sweep else []))
    for key, detail, _, _ in jobs:
        o = out[key]
        o["stepper_best_s"] = min(o["stepper_rounds_s"] + [detail["stepper_wall_s"]])
        o["scipy_best_s"] = min(o["scipy_rounds_s"] + [detail["best_scipy_wall_s"]])
        o["speedup"] = o["scipy_best_s"] / o["stepper_best_s"]
        o["speedup_per_round"] = [b / a for a, b in zip(o["stepper_rounds_s"], o["scipy_rounds_s"])]
    return out


def _cost_vs_cells(cfg: Size, gas, progress: bool) -> dict:
    from pneugym.bench._peer import ScipyPeer

    rtol = 1e-4
    times = np.asarray(OUTPUT_TIMES)
    out = {"rtol": rtol, "problem": "Fig. 4, 10 bladders, 5 s from the inlet step",
           "cost": "wall seconds per simulated second (best of repeats)", "points": []}
    base = SIZES["full"].problems
    series = [(base[0], lev) for lev in cfg.cells_resolved] + [(base[2], lev) for lev in cfg.cells_longwave]
    for prob, lev in tm.progress(series, desc="cost vs cells", enabled=progress):
        g = prob.grid(lev)
        make = _stepper_factory(g, gas, prob, rtol)
        wall, _, rec = _time_stepper(make, lambda st: _stepper_single(st, prob, times), cfg.repeats)
        rec.update(model=prob.model, method="pneugym", grid=prob.grid_label(lev), cells=g.n_cells,
                   wall_s=wall, seconds_per_simulated_second=None if wall is None else wall / times[-1])
        out["points"].append(rec)
        for method, jac, rhs in cfg.cells_variants:
            peer = ScipyPeer(g, gas, rhs=rhs)
            peer.warm_up()
            wall, _, r = _time_scipy(lambda: _scipy_single(peer, prob, times, method, jac, rtol,
                                                           cfg.budget_s), cfg.repeats, cfg.budget_s)
            r.update(model=prob.model, method=f"scipy-{method}", jacobian=jac, rhs=rhs,
                     grid=prob.grid_label(lev), cells=g.n_cells, wall_s=wall,
                     seconds_per_simulated_second=None if wall is None else wall / times[-1])
            out["points"].append(r)
    slopes = {}
    for model in ("resolved", "longwave"):
        for name in ["pneugym"] + [f"scipy-{m}/{j}/{r}" for m, j, r in cfg.cells_variants]:
            pts = [p for p in out["points"] if p["model"] == model and p["wall_s"] is not None
                   and _label(p) == name]
            if len(pts) >= 2:
                x = [p["cells"] for p in pts]
                y = [p["wall_s"] for p in pts]
                s = {"all": tm.loglog_slope(x, y), "cells": [min(x), max(x)]}
                if len(pts) >= 4:
                    s["largest_4"] = tm.loglog_slope(x[-4:], y[-4:])
                slopes[f"{model}/{name}"] = s
    out["loglog_slope"] = slopes
    out["stepper_work_split"] = stepper_work_split(out["points"])
    return out


def stepper_work_split(points) -> dict:
    """Per model, from the cost-against-cells points: the stepper's internal steps and flux
    evaluations at each size, the log-log slope of its wall time per flux evaluation (largest
    4 sizes, or all), and the internal steps added per doubling of the cells (a least-squares
    line in log2 cells). It splits the cost's growth into work per evaluation, linear in the
    cells when the slope is 1, and the step count."""
    out = {}
    for model in ("resolved", "longwave"):
        pts = sorted((p for p in points if p["model"] == model and p["method"] == "pneugym"
                      and p.get("wall_s") and p.get("work")), key=lambda p: p["cells"])
        if len(pts) < 2:
            continue
        cells = [p["cells"] for p in pts]
        steps = [p["work"]["steps"] for p in pts]
        evals = [p["work"]["flux_evaluations"] for p in pts]
        per_eval = [p["wall_s"] / e for p, e in zip(pts, evals)]
        k = min(4, len(pts))
        out[model] = {"cells": cells, "steps": steps, "flux_evaluations": evals,
                      "slope_per_flux_evaluation": tm.loglog_slope(cells[-k:], per_eval[-k:]),
                      "steps_per_doubling": float(np.polyfit(np.log2(cells), steps, 1)[0])}
    return out


def _label(p) -> str:
    if p["method"] == "pneugym":
        return "pneugym"
    return f"{p['method']}/{p['jacobian']}/{p['rhs']}"


def _cost_table(points, err_key, tol=ERROR_TARGET):
    """{label: (cheapest measured wall meeting tol, interpolated wall, rtol of the cheapest)}."""
    by = {}
    for p in points:
        if p.get("wall_s") is None or p.get(err_key) is None:
            continue
        by.setdefault(_label(p), []).append(p)
    table = {}
    for lab, pts in by.items():
        pairs = [(p["wall_s"], p[err_key]) for p in pts]
        cheapest = tm.cheapest_meeting(pairs, tol)
        rtol = next((p["rtol"] for p in pts if p["wall_s"] == cheapest), None)
        table[lab] = {"cheapest_wall_s": cheapest, "rtol": rtol,
                      "interpolated_wall_s": tm.interpolated_cost(pairs, tol)}
    return table


def _speedup(table, rhs_kinds=("numpy",)):
    """Best scipy wall / stepper wall, each cheapest at error <= target; with the winner."""
    st = table.get("pneugym", {})
    out = {"stepper_wall_s": st.get("cheapest_wall_s"), "stepper_rtol": st.get("rtol")}
    sc = {k: v for k, v in table.items() if k != "pneugym" and k.split("/")[-1] in rhs_kinds
          and v["cheapest_wall_s"] is not None}
    if sc:
        best = min(sc, key=lambda k: sc[k]["cheapest_wall_s"])
        out.update(best_scipy=best, best_scipy_wall_s=sc[best]["cheapest_wall_s"],
                   best_scipy_rtol=sc[best]["rtol"])
        if out["stepper_wall_s"]:
            out["speedup"] = sc[best]["cheapest_wall_s"] / out["stepper_wall_s"]
        interp = {k: v["interpolated_wall_s"] for k, v in sc.items() if v["interpolated_wall_s"]}
        if interp and st.get("interpolated_wall_s"):
            b = min(interp, key=interp.get)
            out["speedup_interpolated"] = interp[b] / st["interpolated_wall_s"]
            out["best_scipy_interpolated"] = b
    return out


def _headlines(results) -> dict:
    pts = results["points"]
    per_problem = {}
    for name in results["problems"]:
        mine = [p for p in pts if p["problem"] == name and p.get("default_grid")]
        table = _cost_table(mine, "error_temporal")
        per_problem[name] = {
            "cost_at_1e-4_temporal": table,
            "speedup_numpy_rhs": _speedup(table, ("numpy",)),
            "speedup_compiled_rhs": _speedup(table, ("compiled",)),
        }
        allgrids = [p for p in pts if p["problem"] == name and p["method"] == "pneugym"]
        tot = [(p["wall_s"], p["error_total"]) for p in allgrids if p.get("error_total") is not None]
        c = tm.cheapest_meeting(tot, ERROR_TARGET)
        best = next((p for p in allgrids if p.get("wall_s") == c), None)
        per_problem[name]["stepper_cheapest_total_error_1e-4"] = None if best is None else {
            "wall_s": best["wall_s"], "grid": best["grid"], "rtol": best["rtol"],
            "error_total": best["error_total"]}
        default = next((p for p in mine if p["method"] == "pneugym" and p["rtol"] == 1e-4), None)
        per_problem[name]["stepper_default_settings"] = None if default is None else {
            k: default.get(k) for k in ("wall_s", "error_temporal", "error_total", "cells", "work")}
    cl = results["control_loop"]
    cl_table = _cost_table([dict(p, error=p.get("error")) for p in cl["points"]], "error")
    cl_speed = _speedup(cl_table, ("numpy",))
    cl_speed_c = _speedup(cl_table, ("compiled",))
    fig4 = per_problem.get("fig4_N10_resolved") or next(iter(per_problem.values()))
    slopes = results["cost_vs_cells"]["loglog_slope"]
    head = {
        "problem": "fig4_N10_resolved" if "fig4_N10_resolved" in per_problem else next(iter(per_problem)),
        "speedup_vs_scipy_at_1e-4": fig4["speedup_numpy_rhs"].get("speedup"),
        "speedup_vs_scipy_at_1e-4_detail": fig4["speedup_numpy_rhs"],
        "speedup_vs_scipy_compiled_rhs_at_1e-4": fig4["speedup_compiled_rhs"].get("speedup"),
        "speedup_vs_scipy_compiled_rhs_at_1e-4_detail": fig4["speedup_compiled_rhs"],
        "control_loop_speedup_vs_scipy_at_1e-4": cl_speed.get("speedup"),
        "control_loop_detail": cl_speed,
        "control_loop_speedup_vs_scipy_compiled_rhs_at_1e-4": cl_speed_c.get("speedup"),
        "control_loop_compiled_rhs_detail": cl_speed_c,
        "control_loop_cost_table": cl_table,
        "cost_slope_cells": {k: v.get("largest_4", v["all"]) for k, v in slopes.items()},
        "fig4_stepper_default_settings": fig4["stepper_default_settings"],
        "fig4_stepper_cheapest_total_error_1e-4": fig4["stepper_cheapest_total_error_1e-4"],
        "per_problem": per_problem,
        "error_kind": "temporal (same discretisation) for the speedups; total for the stepper's "
                      "cheapest-at-total-error figure",
    }
    head["targets_met"] = _targets_met(head)
    return head


def _targets_met(head) -> dict:
    d = head["fig4_stepper_default_settings"] or {}
    return {
        "fig4_solver_seconds_at_1e-4": (d.get("wall_s") is not None and d.get("error_total") is not None
                                        and d["wall_s"] <= TARGETS["fig4_solver_seconds_at_1e-4"]
                                        and d["error_total"] <= ERROR_TARGET),
        "speedup_vs_scipy_at_1e-4": ((head["speedup_vs_scipy_at_1e-4"] or 0)
                                     >= TARGETS["speedup_vs_scipy_at_1e-4"]),
        "control_loop_further_ahead": ((head["control_loop_speedup_vs_scipy_at_1e-4"] or 0)
                                       > (head["speedup_vs_scipy_at_1e-4"] or math.inf)),
        "cost_slope_cells_linear": all(abs(v - 1.0) <= 0.15 for k, v in head["cost_slope_cells"].items()
                                       if k.endswith("/pneugym")),
    }


# --- plot --------------------------------------------------------------------------------
_COLORS = {"BDF": "tab:blue", "Radau": "tab:orange", "LSODA": "tab:green"}
_STYLES = {("analytic", "numpy"): "-", ("fd", "numpy"): "--", ("analytic", "compiled"): ":"}


def plot(results: dict, path) -> None:
    """Wall time against error (one panel per problem, the control loop) and cost vs cells."""
    plt = tm.pyplot()
    names = list(results["problems"])
    n_panels = len(names) + 2
    cols = 4 if n_panels > 4 else n_panels
    rows = math.ceil(n_panels / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 3.3 * rows), squeeze=False)
    axes = axes.ravel()
    tiny = 1e-16

    def scipy_lines(ax, pts, err_key):
        by = {}
        for p in pts:
            if p["method"].startswith("scipy") and p.get("wall_s") is not None and p.get(err_key) is not None:
                by.setdefault((p["method"][6:], p["jacobian"], p["rhs"]), []).append(p)
        for (m, j, r), ps in by.items():
            ps = sorted(ps, key=lambda p: p["rtol"], reverse=True)
            ax.loglog([p["wall_s"] for p in ps], [max(p[err_key], tiny) for p in ps],
                      _STYLES.get((j, r), "-"), color=_COLORS.get(m, "k"), marker=".", lw=1.2,
                      label=f"scipy {m} ({'FD' if j == 'fd' else 'exact'} jac, {r} rhs)")

    for ax, name in zip(axes, names):
        pts = [p for p in results["points"] if p["problem"] == name]
        st = [p for p in pts if p["method"] == "pneugym" and p.get("wall_s") is not None]
        for lev_key in sorted({tuple(p["grid"].items()) for p in st}):
            ps = sorted([p for p in st if tuple(p["grid"].items()) == lev_key], key=lambda p: -p["rtol"])
            ax.loglog([p["wall_s"] for p in ps], [max(p["error_total"], tiny) for p in ps],
                      "-", color="0.65", lw=0.8, marker=".", ms=3,
                      label="pneugym, total error, each grid")
        ps = sorted([p for p in st if p.get("default_grid")], key=lambda p: -p["rtol"])
        ax.loglog([p["wall_s"] for p in ps], [max(p["error_temporal"], tiny) for p in ps],
                  "-o", color="k", lw=2, ms=4, label="pneugym (temporal error)")
        scipy_lines(ax, pts, "error_temporal")
        ax.axhline(ERROR_TARGET, color="r", lw=0.8, ls="--")
        ax.set_title(name.replace("_", " "), fontsize=9)
        ax.set_xlabel("wall s (solve)", fontsize=8)
        ax.set_ylabel("max |p - p_ref| / p_in", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="major", lw=0.3)

    ax = axes[len(names)]
    cl = results["control_loop"]["points"]
    ps = sorted([p for p in cl if p["method"] == "pneugym" and p.get("wall_s")], key=lambda p: -p["rtol"])
    ax.loglog([p["wall_s"] for p in ps], [max(p["error"], tiny) for p in ps], "-o", color="k", lw=2, ms=4)
    scipy_lines(ax, cl, "error")
    ax.axhline(ERROR_TARGET, color="r", lw=0.8, ls="--")
    ax.set_title(f"control loop: {results['control_loop']['steps']} steps x 25 ms", fontsize=9)
    ax.set_xlabel("wall s (whole loop)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, which="major", lw=0.3)

    ax = axes[len(names) + 1]
    cv = results["cost_vs_cells"]
    for model, marker in (("resolved", "o"), ("longwave", "s")):
        by = {}
        for p in cv["points"]:
            if p["model"] == model and p.get("seconds_per_simulated_second"):
                by.setdefault(_label(p), []).append(p)
        for lab, ps in by.items():
            color = "k" if lab == "pneugym" else _COLORS.get(lab.split("/")[0][6:], "0.4")
            ls = "-" if lab == "pneugym" else (":" if lab.endswith("compiled") else "-")
            slope = cv["loglog_slope"].get(f"{model}/{lab}", {})
            s = slope.get("largest_4", slope.get("all"))
            ax.loglog([p["cells"] for p in ps], [p["seconds_per_simulated_second"] for p in ps],
                      ls, marker=marker, color=color, ms=3, lw=1,
                      label=f"{model} {lab.replace('scipy-', '')} (slope {s:.2f})" if s else lab)
    from matplotlib.ticker import NullFormatter

    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_title("cost vs cells (rtol 1e-4)", fontsize=9)
    ax.set_xlabel("cells", fontsize=8)
    ax.set_ylabel("wall s / simulated s", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=5.5, loc="upper left")
    ax.grid(True, which="major", lw=0.3)

    handles, labels = axes[0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    if len(axes) > n_panels:
        leg_ax = axes[n_panels]
        leg_ax.axis("off")
        leg_ax.legend(uniq.values(), uniq.keys(), fontsize=7, loc="center")
        for extra in axes[n_panels + 1:]:
            extra.axis("off")
    else:
        axes[0].legend(uniq.values(), uniq.keys(), fontsize=5.5)
    h = results.get("headline", {})
    fig.suptitle("pneugym fluid stepper vs scipy solve_ivp on the same discretisation (red: error "
                 f"1e-4 of p_in). Speedup at error <= 1e-4, Fig. 4 N=10: "
                 f"{_fmt(h.get('speedup_vs_scipy_at_1e-4'))} vs numpy-rhs scipy, "
                 f"{_fmt(h.get('speedup_vs_scipy_compiled_rhs_at_1e-4'))} vs compiled-rhs scipy; control "
                 f"loop {_fmt(h.get('control_loop_speedup_vs_scipy_at_1e-4'))} / "
                 f"{_fmt(h.get('control_loop_speedup_vs_scipy_compiled_rhs_at_1e-4'))}. Load average "
                 f"{results['machine'].get('load_average_1_5_15min')}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=64)
    plt.close(fig)


def _fmt(v):
    return "n/a" if v is None else f"{v:.1f}x"


def summary(results: dict) -> str:
    """A few lines for the terminal."""
    h = results["headline"]
    d = h.get("fig4_stepper_default_settings") or {}
    lines = [
        f"fluid benchmark ({results['size']}), load average "
        f"{results['machine'].get('load_average_1_5_15min')}",
        f"  Fig. 4 (N=10, resolved, default grid, rtol 1e-4): {_ms(d.get('wall_s'))}, temporal error "
        f"{_e(d.get('error_temporal'))}, total error {_e(d.get('error_total'))}",
        f"  speedup vs best scipy at error <= 1e-4: {_fmt(h['speedup_vs_scipy_at_1e-4'])} "
        f"({h['speedup_vs_scipy_at_1e-4_detail'].get('best_scipy')}); vs scipy with the compiled rhs: "
        f"{_fmt(h['speedup_vs_scipy_compiled_rhs_at_1e-4'])}",
        f"  control loop ({results['control_loop']['steps']} x 25 ms): "
        f"{_fmt(h['control_loop_speedup_vs_scipy_at_1e-4'])} "
        f"({h['control_loop_detail'].get('best_scipy')}); compiled rhs: "
        f"{_fmt(h['control_loop_speedup_vs_scipy_compiled_rhs_at_1e-4'])}",
        "  cost slope vs cells: " + ", ".join(f"{k} {v:.2f}" for k, v in h["cost_slope_cells"].items()
                                               if k.endswith("pneugym")),
    ]
    return "\n".join(lines)


def _ms(v):
    return "n/a" if v is None else f"{1e3 * v:.2f} ms"


def _e(v):
    return "n/a" if v is None else f"{v:.2e}"


# --- markdown ----------------------------------------------------------------------------
def _wall(v):
    if v is None:
        return "-"
    return f"{1e3 * v:.2f} ms" if v < 1 else f"{v:.2f} s"


def _g(v):
    return "-" if v is None else f"{v:g}"


def _row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(header, rows) -> list[str]:
    return [_row(*header), "|" + "---|" * len(header)] + [_row(*r) for r in rows]


def _short(label) -> str:
    return (label or "-").replace("scipy-", "")


_HEADLINE_ROWS = (
    ("speedup_vs_scipy_at_1e-4", "single_run_numpy_rhs",
     "single run, vs best scipy (numpy rhs)", ">= 20x"),
    ("speedup_vs_scipy_compiled_rhs_at_1e-4", "single_run_compiled_rhs",
     "single run, vs best scipy with the compiled rhs", "(not a target)"),
    ("control_loop_speedup_vs_scipy_at_1e-4", "control_loop_numpy_rhs",
     "control loop, vs best scipy (numpy rhs)", "> single-run speedup"),
    ("control_loop_speedup_vs_scipy_compiled_rhs_at_1e-4", "control_loop_compiled_rhs",
     "control loop, vs best scipy with the compiled rhs", "(not a target)"),
)


def markdown(results: dict) -> str:
    """The tables of docs/benchmarks.md (fluid part), from a results dict."""
    h, m = results["headline"], results["machine"]
    out = [f"Measured {m.get('time_utc')} on {m.get('cpu')} ({m.get('cpu_count')} cores), "
           f"load average {m.get('load_average_1_5_15min')} at the start and "
           f"{m.get('load_average_at_end')} at the end (1, 5, 15 min); size `{results['size']}`, "
           f"{results.get('elapsed_s', 0) / 60:.1f} min.", ""]
    d = h.get("fig4_stepper_default_settings") or {}
    rr = h.get("reruns", {})
    rows = [(f"Fig. 4 (N=10, resolved, {d.get('cells')} cells) 5 s run at default rtol 1e-4: "
             "solver time", f"{_wall(d.get('wall_s'))} (temporal error {_e(d.get('error_temporal'))}, "
             f"total {_e(d.get('error_total'))} of p_in)", "<= 7 ms at error <= 1e-4")]
    for name, key, label, target in _HEADLINE_ROWS:
        r = rr.get(key, {})
        extra = (f" ({_wall(r['stepper_best_s'])} at rtol {_g(r['stepper_rtol'])} vs "
                 f"{_short(r['scipy'])} {_wall(r['scipy_best_s'])} at rtol {_g(r['scipy_rtol'])})"
                 if r else "")
        rows.append((f"{label}, at error <= 1e-4", f"{_fmt(h.get(name))}{extra}", target))
    rows += [(f"cost vs cells, log-log slope ({k.split('/')[0]})", f"{v:.2f}", "1 (linear)")
             for k, v in h["cost_slope_cells"].items() if k.endswith("pneugym")]
    out += _table(("headline", "measured", "target"), rows)

    rows = []
    for name, pp in h["per_problem"].items():
        prob = results["problems"][name]
        a, b = pp["speedup_numpy_rhs"], pp["speedup_compiled_rhs"]
        cells = next((p["cells"] for p in results["points"]
                      if p["problem"] == name and p.get("default_grid")), "-")
        q = prob["total_reference"]["observed_order"]
        rows.append((name, cells, f"{_wall(a.get('stepper_wall_s'))} (rtol {_g(a.get('stepper_rtol'))})",
                     f"{_short(a.get('best_scipy'))} {_wall(a.get('best_scipy_wall_s'))} "
                     f"(rtol {_g(a.get('best_scipy_rtol'))})", _fmt(a.get("speedup")),
                     f"{_short(b.get('best_scipy'))} {_wall(b.get('best_scipy_wall_s'))}",
                     _fmt(b.get("speedup")), _e(prob["radau_check"]["max_difference"]),
                     f"{_e(prob['total_reference']['estimated_error'])} "
                     f"({'-' if q is None else f'{q:.2f}'})"))
    out += ["", "Per problem (default grid; temporal error; cheapest measured point with error "
            "<= 1e-4 of p_in):", ""]
    out += _table(("problem", "cells", "pneugym", "best scipy, numpy rhs", "speedup",
                   "best scipy, compiled rhs", "speedup", "Radau check", "total-error ref. (order)"), rows)

    rows = []
    for name, pp in h["per_problem"].items():
        s = pp["stepper_default_settings"] or {}
        w = s.get("work") or {}
        rows.append((name, s.get("cells"), _wall(s.get("wall_s")), w.get("steps"),
                     w.get("newton_iterations"), _e(s.get("error_temporal")), _e(s.get("error_total"))))
    out += ["", "The stepper at the default rtol 1e-4 on each default grid:", ""]
    out += _table(("problem", "cells", "wall", "steps", "Newton iterations", "temporal error",
                   "total error"), rows)

    table = sorted(h["control_loop_cost_table"].items(),
                   key=lambda kv: kv[1]["cheapest_wall_s"] or math.inf)
    rows = [tuple((lab.split("/") + ["-", "-"])[:3]) + (_wall(v["cheapest_wall_s"]), _g(v["rtol"]))
            for lab, v in table]
    out += ["", f"Control loop ({results['control_loop']['steps']} x 25 ms, random inlet): cheapest "
            "measured point with error <= 1e-4 of p_in, per method:", ""]
    out += _table(("method", "jacobian", "rhs", "wall", "rtol"), rows)

    bad = [p for p in results["points"] + results["control_loop"]["points"] if p["status"] != "ok"]
    if bad:
        out += ["", f"Runs that did not finish (budget: {results['settings']['scipy_budget_s']:g} s "
                "per single run, twice that per control loop):", ""]
        out += _table(("problem", "method", "jacobian", "rhs", "rtol", "status"),
                      [(p.get("problem", "control loop"), p["method"], p.get("jacobian", "-"),
                        p.get("rhs", "-"), _g(p["rtol"]), p["status"]) for p in bad])

    cv = results["cost_vs_cells"]
    variants = results["settings"]["cells_variants"]
    labels = ["pneugym"] + [f"scipy-{mm}/{j}/{r}" for mm, j, r in variants]
    by = {}
    for p in cv["points"]:
        by.setdefault((p["model"], p["cells"]), {})[_label(p)] = p.get("seconds_per_simulated_second")
    out += ["", "Cost against cells (rtol 1e-4, wall seconds per simulated second):", ""]
    out += _table(("model", "cells", "pneugym") + tuple(f"{mm} {j} {r}" for mm, j, r in variants),
                  [(model, cells) + tuple(_e(v.get(lab)) for lab in labels)
                   for (model, cells), v in by.items()])
    out += ["", "Log-log slopes (largest 4 sizes): " + ", ".join(
        f"{k} {v.get('largest_4', v['all']):.2f}" for k, v in cv["loglog_slope"].items())]
    for model, w in stepper_work_split(cv["points"]).items():
        out += ["", f"pneugym {model}: internal steps " + ", ".join(map(str, w["steps"]))
                + f" at {w['cells'][0]}-{w['cells'][-1]} cells ({w['steps_per_doubling']:+.1f} per "
                f"doubling); wall time per flux evaluation, log-log slope "
                f"{w['slope_per_flux_evaluation']:.2f}"]
    return "\n".join(out)
