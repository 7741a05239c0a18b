"""The measurements of ``pneugym bench fluid``: timed stepper and scipy runs, their errors.

:func:`measure` runs the sweep of a :data:`~pneugym.bench.fluid_problems.SIZES` entry and
returns the results dict (points, references, control loop, cost against cells, and the
headlines of :mod:`pneugym.bench.fluid_analysis`, timed again by :func:`_rerun_headlines`).
Every timing is the best of ``repeats`` runs of the solve alone.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict

import numpy as np

from pneugym.bench import _timing as tm
from pneugym.bench.fluid_analysis import (
    _headlines,
    _label,
    _targets_met,
    stepper_work_split,
)
from pneugym.bench.fluid_problems import (
    CONTROL_DT,
    ERROR_TARGET,
    OUTPUT_TIMES,
    P_IN,
    SIZES,
    TARGETS,
    Problem,
    Size,
)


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
    from pneugym.bench.fluid_network import measure_network

    results["network"] = measure_network(size, progress=progress)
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
            def sc_fn(peer=peer, m=method, j=jac, r=prt):
                return loop.scipy_loop(peer, m, j, r, np.inf)
        else:
            st_fn = (_stepper_factory(g, gas, prob, srt), lambda st: _stepper_single(st, prob, times))
            def sc_fn(peer=peer, m=method, j=jac, r=prt):
                return _scipy_single(peer, prob, times, m, j, r, np.inf)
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
