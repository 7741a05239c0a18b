"""The analysis of ``pneugym bench fluid``: cost at an error target, speedups, headlines.

From the measured points (:mod:`pneugym.bench.fluid_measure`): the cheapest measured point
with error <= :data:`~pneugym.bench.fluid_problems.ERROR_TARGET` per method
(:func:`_cost_table`), the best-scipy / stepper speedups (:func:`_speedup`), the headlines
(:func:`_headlines`), the targets met, and the stepper's work split against cells.
"""

from __future__ import annotations

import math

import numpy as np

from pneugym.bench import _timing as tm
from pneugym.bench.fluid_problems import ERROR_TARGET, TARGETS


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
