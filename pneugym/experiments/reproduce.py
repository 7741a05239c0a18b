"""The paper's figures, recomputed: ``pneugym reproduce FIG --out DIR`` -> FIG.json, FIG.png.

========  ==========================================================================
fig4      pressure profiles, 10 and 30 bladders, resolved (Eq. 17) vs long-wave (Eq. 20)
fig5      the chain shapes of the same runs (Eq. 19, 3 deg/bar)
fig7      steady compressible vs incompressible pressure and deflection, 25 bladders,
          (Π_E, Π_P) = (1, 0.01) and (1000, 0.01) (Eq. 33, 31, 34), cross-checked by
          time-stepping a uniform channel (Eq. 26) to steady state
fig8      ΔD_tip (%) against Π_E and Π_P (Eq. 34)
fig10     the FEM comparison case Π_P = 0.1, Π_E = 100 in dimensional form
fig11     the four self-similar profiles (Eq. 35-39) and their front constants, from the
          similarity ODE and from a direct solution of the PDE
========  ==========================================================================

Each ``figN(quick=False)`` returns the JSON-able dict that is written to ``figN.json``;
``plot_figN(data, path)`` draws ``figN.png`` from it. ``quick=True`` uses fewer times,
points or cells (for the tests); the keys and shapes are the same.

Sign convention: pneugym bends toward +y for positive pressure (:mod:`pneugym.mechanics`);
the paper's Θ = -P (Eq. 31) is the mirror image, so its beams bend the other way.
"""

from __future__ import annotations

import functools
import json
import math
import time
from pathlib import Path

import numpy as np

from pneugym.errors import ParameterError, check_choice
from pneugym.fluid import BladderActuator, FluidStepper, Gas, SegmentedChannel
from pneugym.fluid import analytic as an
from pneugym.fluid import dimensionless as dl
from pneugym.mechanics import (
    DEFAULT_COMPLIANCE_DEG_PER_BAR,
    Mechanics,
    beam_shape,
    compliance_from_deg_per_bar,
    d_tip,
)
from pneugym.outputs import write_text
from pneugym.report import figure, pyplot, save_figure

FIGURES = ("fig4", "fig5", "fig7", "fig8", "fig10", "fig11")

#: Output times of the Fig. 4/5 run, s (the paper's run lasts 5 s).
FIG4_TIMES = (0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
FIG4_TIMES_QUICK = (0.5, 2.0, 5.0)
FIG4_BLADDERS = (10, 30)
FIG4_MODELS = ("resolved", "longwave")
FIG4_P_IN = 1e5     # 1 bar gauge step (docs/model.md C4)
FIG4_RTOL = 1e-6

#: Per-bladder bend at the inlet pressure for the dimensionless Figs. 7 and 8: θ* = c p_in
#: (Eq. 31). 3 deg is the Fig. 5 actuator's bend per bladder at its 1 bar inlet pressure.
THETA_STAR_DEG = 3.0
FIG7_BLADDERS = 25
FIG7_CASES = ((1.0, 0.01), (1000.0, 0.01))
#: Uniform channel of the Fig. 7 cross-check (Eq. 26): radius, wall (the Fig. 4 connecting
#: channel's), length (m), p_atm (Pa, the default gas's).
CROSS_CHECK_CHANNEL = dict(radius=BladderActuator().r_channel, wall=BladderActuator().w_channel,
                           length=0.01, p_atm=Gas().p_atm)

#: Fig. 10: the FEM case of the paper (Fig. 9/10).
FIG10 = dict(p_in=1.01e6, p_atm=1.01e5, youngs=101e6, r_c=1e-6, w_c=1e-6, l_s=1.4e-4)

#: Linear regime of Fig. 11: no finite front; the front is where f = Q drops to this level.
LINEAR_FRONT_LEVEL = 0.05
#: C of the linearized regime after rescaling time by Π_P Π_E^2 (the Π_E >> Π_P branch of
#: C = Π_P Π_E^3 / (8 (2Π_P + Π_E))), as in :data:`pneugym.fluid.analytic.PAPER_FRONT_CONSTANTS`.
LINEAR_C = 1.0 / 8.0


def _r(x, digits=3):
    return float(f"{x:.{digits}g}") if math.isfinite(x) else None


# --------------------------------------------------------------------------------------
# Fig. 4 and 5: the transient of the paper's actuator
# --------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=16)
def _transient(n_bladders: int, model: str, times: tuple, rtol: float = FIG4_RTOL,
               cells_per_channel: int = 4, cells_per_bladder: int = 1,
               longwave_cells: int | None = None, longwave_form: str = "full"):
    """Inlet step to 1 bar gauge at t = 0, far end sealed: probes and full profiles."""
    act = BladderActuator(n_bladders=n_bladders)
    grid = act.grid(model, cells_per_channel=cells_per_channel, cells_per_bladder=cells_per_bladder,
                    longwave_cells=longwave_cells, longwave_form=longwave_form)
    st = FluidStepper(grid, Gas(), rtol=rtol)
    st.set_inlet("pressure", FIG4_P_IN)
    st.set_outlet("sealed")
    probes, cells = [], []
    for t in times:
        st.advance(t - st.t)
        probes.append(st.probe_pressure()[0].copy())
        cells.append(st.p[0].copy())
    return dict(x_bladder=grid.probe_x.copy(), p_bladder=np.array(probes), x_cells=grid.centres,
                p_cells=np.array(cells), mass_balance_error=float(abs(st.mass_balance_error()[0])),
                steps=st.work()["steps"])


def _case_name(n, model):
    return f"N{n}_{model}"


def _fig4_runs(quick):
    times = FIG4_TIMES_QUICK if quick else FIG4_TIMES
    return times, {(n, m): _transient(n, m, times) for n in FIG4_BLADDERS for m in FIG4_MODELS}


def _difference(a, b, times, x):
    d = np.abs(a - b)
    k, i = np.unravel_index(int(np.argmax(d)), d.shape)
    return {"max_abs_diff_pa": float(d.max()), "max_rel_diff": float(d.max() / FIG4_P_IN),
            "at_t_s": float(times[k]), "at_x_m": float(x[i]), "at_bladder": int(i + 1),
            "rms_diff_pa": float(np.sqrt(np.mean(d ** 2)))}


def fig4(quick: bool = False) -> dict:
    """Pressure at the bladder centres (and in every cell) for N = 10, 30, both models."""
    times, runs = _fig4_runs(quick)
    out = {"figure": "fig4",
           "paper": "Fig. 4: pressure profiles from Eq. 17 (dashed) and the long-wave Eq. 20 "
                    "(solid) for 10 and 30 bladders; long-wave agrees better for 30 bladders.",
           "t": list(times),
           "units": {"t": "s", "x_bladder": "m", "p_bladder": "Pa gauge", "x_cells": "m",
                     "p_cells": "Pa gauge"},
           "settings": {"p_in_pa": FIG4_P_IN, "p_atm_pa": Gas().p_atm, "outlet": "sealed",
                        "rtol": FIG4_RTOL, "actuator": "BladderActuator() defaults (paper Fig. 4)",
                        "resolved_grid": "4 cells per channel, 1 per bladder",
                        "longwave": "Eq. 21-23 ('full'), max(40, 4N) cells"}}
    for (n, m), r in runs.items():
        out[_case_name(n, m)] = {"x_bladder": r["x_bladder"].tolist(),
                                 "p_bladder": r["p_bladder"].tolist(),
                                 "x_cells": r["x_cells"].tolist(), "p_cells": r["p_cells"].tolist(),
                                 "mass_balance_error": r["mass_balance_error"], "steps": r["steps"]}
    comp = {}
    for n in FIG4_BLADDERS:
        res, lw = runs[(n, "resolved")], runs[(n, "longwave")]
        comp[f"N{n}"] = _difference(lw["p_bladder"], res["p_bladder"], times, res["x_bladder"])
        if not quick:  # how far the two models' own discretisations are from converged
            fine = _transient(n, "resolved", times, cells_per_channel=16, cells_per_bladder=4)
            comp[f"N{n}"]["resolved_vs_4x_finer_grid_pa"] = float(
                np.max(np.abs(fine["p_bladder"] - res["p_bladder"])))
            lwf = _transient(n, "longwave", times, longwave_cells=16 * n)
            comp[f"N{n}"]["longwave_vs_finer_grid_pa"] = float(
                np.max(np.abs(lwf["p_bladder"] - lw["p_bladder"])))
            dom = _transient(n, "longwave", times, longwave_form="dominant")
            comp[f"N{n}"]["longwave_eq25_dominant_max_abs_diff_pa"] = float(
                np.max(np.abs(dom["p_bladder"] - res["p_bladder"])))
    out["comparison"] = comp
    out["longwave_better_for_30"] = comp["N30"]["max_abs_diff_pa"] < comp["N10"]["max_abs_diff_pa"]
    return out


def _time_colors(n):
    return pyplot().cm.viridis(np.linspace(0.0, 0.9, n))


def plot_fig4(data: dict, path) -> Path:
    t = data["t"]
    fig, axes = figure(1, 2, figsize=(10, 3.8), sharey=True)
    colors = _time_colors(len(t))
    for ax, n in zip(axes, FIG4_BLADDERS):
        res, lw = data[_case_name(n, "resolved")], data[_case_name(n, "longwave")]
        for k, tk in enumerate(t):
            ax.plot(np.array(res["x_cells"]) * 100, np.array(res["p_cells"][k]) / 1e5, "--",
                    color=colors[k], lw=1.2, label=f"t = {tk:g} s")
            ax.plot(np.array(lw["x_cells"]) * 100, np.array(lw["p_cells"][k]) / 1e5, "-",
                    color="k", lw=0.9)
        c = data["comparison"][f"N{n}"]
        ax.set_title(f"({'ab'[FIG4_BLADDERS.index(n)]}) N = {n}: max |LW - resolved| at bladders "
                     f"= {c['max_abs_diff_pa']:.0f} Pa", fontsize=9)
        ax.set_xlabel("x (cm)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("p (bar gauge)")
    axes[0].plot([], [], "k-", lw=0.9, label="long-wave (Eq. 20)")
    axes[0].plot([], [], "--", color="0.4", lw=1.2, label="resolved (Eq. 17)")
    axes[0].legend(fontsize=7, ncol=2, loc="lower left")
    return save_figure(fig, path, dpi=90, tight=True)


def fig5(quick: bool = False) -> dict:
    """Chain shapes (Eq. 19 with 3 deg/bar) of the Fig. 4 runs, and the actuation delay."""
    times, runs = _fig4_runs(quick)
    out = {"figure": "fig5",
           "paper": "Fig. 5: actuator deformation for 10 and 30 bladders from Eq. 17 (dashed) and "
                    "the long-wave Eq. 20 (solid), c = 3 deg/bar; a time scale of order 10 s.",
           "t": list(times),
           "units": {"t": "s", "x_bladder": "m", "p_bladder": "Pa gauge", "chain_x": "m",
                     "chain_y": "m", "tip.heading": "rad", "actuation_delay_s": "s"},
           "settings": {"compliance_deg_per_bar": DEFAULT_COMPLIANCE_DEG_PER_BAR,
                        "link_length_m": f"L / N, L = {BladderActuator().length:g} m",
                        "sign": "positive pressure bends toward +y (the paper's Θ = -P mirrors it)"}}
    tips = {}
    for (n, m), r in runs.items():
        act = BladderActuator(n_bladders=n)
        mech = Mechanics(n, act.cell_length, compliance_from_deg_per_bar(DEFAULT_COMPLIANCE_DEG_PER_BAR))
        pts = mech.chain_points(r["p_bladder"])
        x, y, h = mech.tip_pose(r["p_bladder"])
        tips[(n, m)] = (np.asarray(x), np.asarray(y), np.asarray(h))
        out[_case_name(n, m)] = {"x_bladder": r["x_bladder"].tolist(),
                                 "p_bladder": r["p_bladder"].tolist(),
                                 "chain_x": pts[..., 0].tolist(), "chain_y": pts[..., 1].tolist(),
                                 "tip": {"x": np.asarray(x).tolist(), "y": np.asarray(y).tolist(),
                                         "heading": np.asarray(h).tolist()}}
    comp = {}
    for n in FIG4_BLADDERS:
        xr, yr, hr = tips[(n, "resolved")]
        xl, yl, hl = tips[(n, "longwave")]
        dist = np.hypot(xl - xr, yl - yr)
        steady_heading = n * compliance_from_deg_per_bar(DEFAULT_COMPLIANCE_DEG_PER_BAR) * FIG4_P_IN
        comp[f"N{n}"] = {"max_tip_distance_m": float(dist.max()),
                         "max_tip_distance_over_L": float(dist.max() / BladderActuator().length),
                         "max_heading_diff_deg": float(np.degrees(np.max(np.abs(hl - hr)))),
                         "max_heading_diff_over_steady": float(np.max(np.abs(hl - hr)) / steady_heading)}
    out["comparison"] = comp
    out["actuation_delay_s"], out["far_bladder_rise_s"] = _actuation_delays(quick)
    out["actuation_delay_definition"] = ("time for the tip deflection y to reach 90 % of its steady "
                                         "value (every bladder at 1 bar), inlet held at 1 bar from "
                                         "t = 0 (ideal valve), sampled every 0.02 s; "
                                         "far_bladder_rise_s: when the last bladder reaches 50, 90 "
                                         "and 99 % of the inlet pressure")
    return out


def _actuation_delays(quick):
    """Tip 90 % delay and far-bladder rise times of a 30 s step (ideal valve = Eq. 24's inlet)."""
    from pneugym.experiments.schedule import Schedule
    from pneugym.experiments.valve import ValveConfig, crossing_time, run_valve

    delay, rise = {}, {}
    cases = [(10, "resolved")] if quick else [(n, m) for n in FIG4_BLADDERS for m in FIG4_MODELS]
    for n, m in cases:
        cfg = ValveConfig.from_params(bladders=n, model=m, conductance_m3="ideal", dt_out=0.02, rtol=1e-5)
        res = run_valve(Schedule.parse("supply:30"), cfg)
        delay[_case_name(n, m)] = res.summary()["delay_s"]
        far = res.p_bladder[:, -1]
        rise[_case_name(n, m)] = {f"{round(100 * f)}%": crossing_time(res.t, far, f * FIG4_P_IN)
                                  for f in (0.5, 0.9, 0.99)}
    return delay, rise


def plot_fig5(data: dict, path) -> Path:
    t = data["t"]
    fig, axes = figure(1, 2, figsize=(10, 3.7), sharey=True)
    colors = _time_colors(len(t))
    for ax, n in zip(axes, FIG4_BLADDERS):
        res, lw = data[_case_name(n, "resolved")], data[_case_name(n, "longwave")]
        for k, tk in enumerate(t):
            ax.plot(np.array(res["chain_x"][k]) * 100, np.array(res["chain_y"][k]) * 100, "--",
                    color=colors[k], lw=1.2, label=f"t = {tk:g} s")
            ax.plot(np.array(lw["chain_x"][k]) * 100, np.array(lw["chain_y"][k]) * 100, "-",
                    color="k", lw=0.8)
        c = data["comparison"][f"N{n}"]
        ax.set_title(f"({'ab'[FIG4_BLADDERS.index(n)]}) N = {n}: max |LW - resolved|:\ntip "
                     f"{c['max_tip_distance_m'] * 1e3:.2f} mm, heading "
                     f"{c['max_heading_diff_deg']:.2f} deg "
                     f"({100 * c['max_heading_diff_over_steady']:.1f} % of steady)", fontsize=9)
        ax.set_xlabel("x (cm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y (cm)")
    axes[0].plot([], [], "k-", lw=0.8, label="long-wave")
    axes[0].legend(fontsize=7, ncol=2, loc="upper left")
    return save_figure(fig, path, dpi=90, tight=True)


# --------------------------------------------------------------------------------------
# Fig. 7, 8, 10: steady states
# --------------------------------------------------------------------------------------

def _kappa(n_bladders=FIG7_BLADDERS, theta_star_deg=THETA_STAR_DEG):
    """Tip heading (rad) per unit dimensionless pressure P: N θ* (Eq. 19/31, long-wave)."""
    return n_bladders * math.radians(theta_star_deg)


def delta_d_tip_percent(pi_E, pi_P, kappa=None, n_quad=4097) -> float:
    """ΔD_tip (%) = 100 (D_tip,compressible - D_tip,incompressible) / D_tip,incompressible.

    D_tip = ∫_0^1 sin Θ(X) dX (Eq. 34) with Θ(X) = κ ∫_0^X P(X') dX' the bend angle of the
    long-wave beam (:func:`pneugym.mechanics.d_tip`), P the steady profile of Eq. 33
    (compressible) or its Π_P -> ∞ limit (incompressible) at the same Π_E. ``kappa`` (rad)
    is the tip heading at uniform P = 1, N θ*; default 25 bladders x 3 deg. ``kappa=0``
    gives the small-angle limit, which does not depend on κ:
    ΔD = ∫(1-X)(P_c - P_i) dX / ∫(1-X) P_i dX.
    """
    kappa = _kappa() if kappa is None else float(kappa)
    if kappa == 0.0:
        X = np.linspace(0.0, 1.0, n_quad)
        from scipy.integrate import simpson

        pc, pi = an.steady_profile(X, pi_E, pi_P), an.incompressible_steady_profile(X, pi_E)
        return float(100.0 * simpson((1 - X) * (pc - pi), x=X) / simpson((1 - X) * pi, x=X))
    dc = d_tip(lambda X: an.steady_profile(X, pi_E, pi_P), kappa, n_quad=n_quad)
    di = d_tip(lambda X: an.incompressible_steady_profile(X, pi_E), kappa, n_quad=n_quad)
    return float(100.0 * (dc - di) / di)


def steady_cross_check(pi_E: float, pi_P: float, cells: int = 100, rtol: float = 1e-7) -> dict:
    """Time-step a uniform channel (Eq. 26 form) to steady state and compare with Eq. 33.

    Channel: :data:`CROSS_CHECK_CHANNEL` radius, wall and length, p_atm; p_in = p_atm / Π_P
    gauge at the inlet, 0 gauge held at the outlet, E = Π_E p_in r / w. Advanced from rest
    in chunks of doubling length (starting at t* of Eq. 28) until the largest change over a
    chunk is below 1e-11 p_in.
    """
    ch = CROSS_CHECK_CHANNEL
    p_atm, r, w, L = ch["p_atm"], ch["radius"], ch["wall"], ch["length"]
    p_in = dl.p_in_for_pi_P(pi_P, p_atm)
    E = dl.youngs_for_pi_E(pi_E, p_in, r, w)
    grid = SegmentedChannel.uniform(L, r, w, E, cells=cells).grid()
    gas = Gas(p_atm=p_atm)
    st = FluidStepper(grid, gas, rtol=rtol)
    st.set_inlet("pressure", p_in)
    st.set_outlet("pressure", 0.0)
    t_star = dl.time_scale(gas.viscosity, pi_E, L, p_in, r, 1.0, 1.0)
    c0 = time.perf_counter()
    prev = st.p.copy()
    change = math.inf
    for _ in range(60):
        st.advance(max(t_star, st.t))
        change = float(np.max(np.abs(st.p - prev)) / p_in)
        prev = st.p.copy()
        if change < 1e-11:
            break
    X = grid.centres / L
    P_num = st.p[0] / p_in
    P_an = an.steady_profile(X, pi_E, pi_P)
    return {"pi_E": pi_E, "pi_P": pi_P,
            "channel": {"radius_m": r, "wall_m": w, "length_m": L, "youngs_pa": E, "cells": cells,
                        "p_in_pa": p_in, "p_atm_pa": p_atm, "outlet_pa": 0.0},
            "model": "long-wave Eq. 30 on SegmentedChannel.uniform (Eq. 26: l_1 + l_2 = l_cell)",
            "t_end_s": st.t, "t_end_over_t_star": st.t / t_star, "last_chunk_change": change,
            "steps": st.work()["steps"], "seconds": time.perf_counter() - c0,
            "X": X.tolist(), "P_numeric": P_num.tolist(), "P_analytic": P_an.tolist(),
            "max_abs_diff_P": float(np.max(np.abs(P_num - P_an)))}


def _fig7_key(pe, pp):
    return f"PiE{pe:g}_PiP{pp:g}"


def fig7(quick: bool = False) -> dict:
    X = np.linspace(0.0, 1.0, 201 if quick else 1001)
    kappa = _kappa()
    mech = Mechanics(FIG7_BLADDERS, 1.0 / FIG7_BLADDERS, math.radians(THETA_STAR_DEG))
    Xb = mech.bladder_positions()
    out = {"figure": "fig7",
           "paper": "Fig. 7: beam displacement for gas (dashed) and incompressible fluid (solid), "
                    "25 bladders, (Π_E, Π_P) = (1, 0.01) and (1000, 0.01); compressible flow "
                    "creates larger deflections.",
           "definition": {"P": "steady Eq. 33 (docs/model.md C2 orientation), P(0) = 1, P(1) = 0; "
                               "incompressible: Π_P -> ∞",
                          "chain": f"Mechanics({FIG7_BLADDERS} links of length 1/{FIG7_BLADDERS}), "
                                   f"relative bend θ* P_n per bladder (Eq. 19/31), "
                                   f"θ* = {THETA_STAR_DEG:g} deg; lengths in beam lengths",
                          "beam": "continuous: Θ(X) = κ ∫_0^X P, y = ∫ sin Θ, κ = N θ*",
                          "D_tip": "Eq. 34: ∫_0^1 sin Θ dX (beam lengths)"},
           "theta_star_deg": THETA_STAR_DEG, "kappa_rad": kappa, "cases": []}
    for pe, pp in FIG7_CASES:
        Pc = an.steady_profile(X, pe, pp)
        Pi = an.incompressible_steady_profile(X, pe)
        Pbc, Pbi = an.steady_profile(Xb, pe, pp), an.incompressible_steady_profile(Xb, pe)
        ch_c, ch_i = mech.chain_points(Pbc), mech.chain_points(Pbi)
        bx_c, by_c = beam_shape(Pc, X, kappa)
        bx_i, by_i = beam_shape(Pi, X, kappa)
        dc = d_tip(lambda x: an.steady_profile(x, pe, pp), kappa)
        di = d_tip(lambda x: an.incompressible_steady_profile(x, pe), kappa)
        key = _fig7_key(pe, pp)
        out["cases"].append(key)
        out[key] = {"pi_E": pe, "pi_P": pp, "X": X.tolist(),
                    "P_compressible": Pc.tolist(), "P_incompressible": Pi.tolist(),
                    "X_bladder": Xb.tolist(), "P_bladder_compressible": Pbc.tolist(),
                    "P_bladder_incompressible": Pbi.tolist(),
                    "chain_compressible": ch_c.tolist(), "chain_incompressible": ch_i.tolist(),
                    "beam_x_compressible": bx_c.tolist(), "beam_y_compressible": by_c.tolist(),
                    "beam_x_incompressible": bx_i.tolist(), "beam_y_incompressible": by_i.tolist(),
                    "D_tip_compressible": dc, "D_tip_incompressible": di,
                    "chain_tip_y_compressible": float(ch_c[-1, 1]),
                    "chain_tip_y_incompressible": float(ch_i[-1, 1]),
                    "delta_D_tip_percent": 100.0 * (dc - di) / di,
                    "max_P_difference": float(np.max(Pc - Pi)),
                    "compressible_bends_more": bool(dc > di)}
    pe, pp = FIG7_CASES[0]
    out["cross_check"] = steady_cross_check(pe, pp, cells=50 if quick else 100)
    return out


def plot_fig7(data: dict, path) -> Path:
    fig, axes = figure(2, 2, figsize=(10, 5.6), gridspec_kw={"height_ratios": [1, 1.1]})
    for j, key in enumerate(data["cases"]):
        c = data[key]
        ax = axes[0, j]
        ax.plot(c["X"], c["P_compressible"], "--", color="C3", label="compressible (Eq. 33)")
        ax.plot(c["X"], c["P_incompressible"], "-", color="C0", label="incompressible")
        cc = data["cross_check"]
        if cc["pi_E"] == c["pi_E"] and cc["pi_P"] == c["pi_P"]:
            step = max(1, len(cc["X"]) // 25)
            ax.plot(cc["X"][::step], cc["P_numeric"][::step], "o", ms=3, mfc="none", color="k",
                    label=f"time-stepped to steady (max diff {cc['max_abs_diff_P']:.0e})")
        ax.set_title(f"({'ab'[j]}) Π_E = {c['pi_E']:g}, Π_P = {c['pi_P']:g}: pressure", fontsize=9)
        ax.set_xlabel("X")
        ax.set_ylabel("P")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        ax = axes[1, j]
        for kind, style, col in (("compressible", "--", "C3"), ("incompressible", "-", "C0")):
            ax.plot(c[f"beam_x_{kind}"], c[f"beam_y_{kind}"], style, color=col, lw=1.2,
                    label=f"{kind}: D_tip = {c['D_tip_' + kind]:.4f}")
            ch = np.array(c[f"chain_{kind}"])
            ax.plot(ch[:, 0], ch[:, 1], ".", color=col, ms=4)
        ax.set_title(f"deflection, 25 bladders (dots), θ* = {data['theta_star_deg']:g} deg; "
                     f"ΔD_tip = {c['delta_D_tip_percent']:.1f} %", fontsize=9)
        ax.set_xlabel("x / l_s")
        ax.set_ylabel("y / l_s")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7, loc="upper left")
        ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=90, tight=True)


FIG8_PI_P_CURVES = (0.01, 0.1, 1.0, 10.0, 100.0)
FIG8_PI_E_CURVES = (0.1, 1.0, 10.0, 100.0, 1000.0)


def fig8(quick: bool = False) -> dict:
    n = 9 if quick else 41
    pe_grid = np.geomspace(0.01, 1e4, n)
    pp_grid = np.geomspace(0.01, 100.0, n)
    kappa = _kappa()
    nq = 1025 if quick else 4097

    def curves(fixed, grid, fixed_is_pp, k):
        rows = []
        for f in fixed:
            rows.append([delta_d_tip_percent(g, f, k, nq) if fixed_is_pp else
                         delta_d_tip_percent(f, g, k, nq) for g in grid])
        return rows

    a = curves(FIG8_PI_P_CURVES, pe_grid, True, kappa)
    b = curves(FIG8_PI_E_CURVES, pp_grid, False, kappa)
    a0 = curves(FIG8_PI_P_CURVES, pe_grid, True, 0.0)
    b0 = curves(FIG8_PI_E_CURVES, pp_grid, False, 0.0)
    A, B = np.array(a), np.array(b)
    return {"figure": "fig8",
            "paper": "Fig. 8: ΔD_tip (%) against Π_E (a, one curve per Π_P, lower curves larger Π_P) "
                     "and against Π_P (b, one curve per Π_E, lower curves smaller Π_E).",
            "definition": ("ΔD_tip = 100 (D_c - D_i) / D_i percent, D = ∫_0^1 sin Θ dX (Eq. 34), "
                           "Θ(X) = κ ∫_0^X P dX' the long-wave bend angle, P the steady profile of "
                           "Eq. 33 (D_c) or its incompressible limit Π_P -> ∞ at the same Π_E (D_i); "
                           "κ = N θ* = 25 x 3 deg. 'small_angle' curves: κ -> 0, where "
                           "ΔD = ∫(1-X)(P_c - P_i) / ∫(1-X) P_i, independent of κ."),
            "kappa_rad": kappa,
            "a": {"pi_E": pe_grid.tolist(), "pi_P_curves": list(FIG8_PI_P_CURVES),
                  "delta_D_tip_percent": a, "small_angle_percent": a0},
            "b": {"pi_P": pp_grid.tolist(), "pi_E_curves": list(FIG8_PI_E_CURVES),
                  "delta_D_tip_percent": b, "small_angle_percent": b0},
            "checks": {"all_positive (compressible bends more)": bool((A > 0).all() and (B > 0).all()),
                       "a: lower curves larger Π_P": bool(np.all(np.diff(A, axis=0) < 0)),
                       "b: lower curves smaller Π_E": bool(np.all(np.diff(B, axis=0) > 0)),
                       "a: ΔD grows with Π_E (softer = smaller difference)":
                           bool(np.all(np.diff(A, axis=1) > -1e-9)),
                       "b: ΔD falls with Π_P": bool(np.all(np.diff(B, axis=1) < 1e-9)),
                       "max_percent": float(max(A.max(), B.max()))}}


def plot_fig8(data: dict, path) -> Path:
    fig, (ax1, ax2) = figure(1, 2, figsize=(10, 3.8))
    a, b = data["a"], data["b"]
    for k, pp in enumerate(a["pi_P_curves"]):
        line, = ax1.semilogx(a["pi_E"], a["delta_D_tip_percent"][k], "-", label=f"Π_P = {pp:g}")
        ax1.semilogx(a["pi_E"], a["small_angle_percent"][k], ":", color=line.get_color(), lw=1)
    for k, pe in enumerate(b["pi_E_curves"]):
        line, = ax2.semilogx(b["pi_P"], b["delta_D_tip_percent"][k], "-", label=f"Π_E = {pe:g}")
        ax2.semilogx(b["pi_P"], b["small_angle_percent"][k], ":", color=line.get_color(), lw=1)
    ax1.set_xlabel("Π_E")
    ax2.set_xlabel("Π_P")
    for ax, t in ((ax1, "(a)"), (ax2, "(b)")):
        ax.set_ylabel("ΔD_tip (%)")
        ax.set_title(f"{t} solid: κ = 25 x 3 deg; dotted: small-angle limit", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
    return save_figure(fig, path, dpi=90, tight=True)


def fig10(quick: bool = False) -> dict:
    c = FIG10
    pe = float(dl.pi_E(c["youngs"], c["w_c"], c["p_in"], c["r_c"]))
    pp = float(dl.pi_P(c["p_atm"], c["p_in"]))
    X = np.linspace(0.0, 1.0, 101 if quick else 501)
    Pc = an.steady_profile(X, pe, pp)
    Pi = an.incompressible_steady_profile(X, pe)
    d = Pc - Pi
    k = int(np.argmax(d))
    return {"figure": "fig10",
            "paper": "Fig. 10a: steady pressure of the long-wave model (dimensional, Eq. 28) for "
                     "the FEM case Π_P = 0.1, Π_E = 100, compressible (dashed) and incompressible "
                     "(solid), against FEM; good agreement for both.",
            "parameters": dict(c), "pi_E": pe, "pi_P": pp,
            "x_m": (X * c["l_s"]).tolist(), "X": X.tolist(),
            "p_compressible_pa": (Pc * c["p_in"]).tolist(),
            "p_incompressible_pa": (Pi * c["p_in"]).tolist(),
            "max_difference_pa": float(d[k] * c["p_in"]), "max_difference_at_X": float(X[k]),
            "p_mid_compressible_pa": float(an.steady_profile(0.5, pe, pp) * c["p_in"]),
            "p_mid_incompressible_pa": float(an.incompressible_steady_profile(0.5, pe) * c["p_in"]),
            "note": "x along the beam, l_s = 1.4e-4 m; the FEM points of the paper are not "
                    "available and are not reproduced (nor Fig. 10b, the curvature)."}


def plot_fig10(data: dict, path) -> Path:
    fig, ax = figure(figsize=(6.0, 3.8))
    x = np.array(data["x_m"]) * 1e6
    ax.plot(x, np.array(data["p_compressible_pa"]) / 1e6, "--", color="C3", label="compressible")
    ax.plot(x, np.array(data["p_incompressible_pa"]) / 1e6, "-", color="C0", label="incompressible")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("p (MPa gauge)")
    ax.set_title(f"Π_P = {data['pi_P']:g}, Π_E = {data['pi_E']:g}: max difference "
                 f"{data['max_difference_pa'] / 1e3:.0f} kPa at X = {data['max_difference_at_X']:.2f}",
                 fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=90, tight=True)


# --------------------------------------------------------------------------------------
# Fig. 11: self-similar solutions
# --------------------------------------------------------------------------------------

def heat_front_pde(C: float, level: float, T_end: float = 1.0, cells: int = 800,
                   growth: float = 0.003, *, profile: bool = False):
    """η where Q = ``level`` at T_end, from a direct solution of Q_T = C Q_XX (Eq. 35, m = 1).

    Q(0, T) = 1, Q(L, T) = 0, Q(X, 0) = 0 on L = 8 sqrt(C T_end) (the far boundary is then
    invisible: erfc(4) ~ 1e-8), solved by the porous-medium solver of
    :func:`pneugym.fluid.analytic.pme_front_pde` at m = 1 (second-order differences,
    variable-step BDF2 with steps growing as dT = ``growth`` T from T0 = 0.1 h^2/C, backward
    Euler first). Linear interpolation of the level crossing. Returns X_level / sqrt(T_end)
    (and, with ``profile``, the nodes and Q at T_end). Dimensionless.
    """
    X, Q = an.pme_solve(C, 1.0, T_end, cells, growth, 8.0 * math.sqrt(C * T_end))
    i = int(np.flatnonzero(Q < level)[0])
    x = X[i - 1] + (X[i] - X[i - 1]) * (Q[i - 1] - level) / (Q[i - 1] - Q[i])
    eta = float(x / math.sqrt(T_end))
    return (eta, X, Q) if profile else eta


def fig11(quick: bool = False) -> dict:
    regimes = []
    pde_kw = dict(cells=200, growth=0.01) if quick else {}
    for name in dl.REGIMES:
        lim = dl.porous_medium_limit(name, pi_E=1.0, pi_P=1.0)
        C, m, n = (LINEAR_C, 1.0, 1.0) if name == "linearized" else (lim.C, lim.m, lim.n)
        paper = an.PAPER_FRONT_CONSTANTS[name].paper
        entry = {"name": name, "C": C, "m": m, "n": n, "paper_eta_front": paper}
        c0 = time.perf_counter()
        if m == 1.0:
            ode = an.front_eta_threshold(C, m, n, LINEAR_FRONT_LEVEL)
            pde, Xh, Qh = heat_front_pde(C, LINEAR_FRONT_LEVEL, profile=True,
                                         **({"cells": 200, "growth": 0.01} if quick else {}))
            entry["front_definition"] = (f"no finite front (erfc): η where Q = P drops to "
                                         f"{LINEAR_FRONT_LEVEL:g}; the paper's 0.99 is the level "
                                         f"{float(an.erf_profile(paper, C)):.3f}")
            eta_max = 2.2 * ode
            sel = np.flatnonzero(Xh <= eta_max)[:: max(1, Xh.size // 200)]
            pde_profile = {"eta": Xh[sel].tolist(), "Q": Qh[sel].tolist()}
        else:
            ode = an.front_eta(C, m, n)
            res = an.pme_front_pde(C, m, n, **pde_kw)
            pde = res.eta_f
            entry["front_definition"] = "finite front: Q = P^n = 0 beyond η_f"
            eta_max = 1.15 * ode
            sel = np.flatnonzero(res.X <= eta_max)[:: max(1, res.X.size // 200)]
            pde_profile = {"eta": res.X[sel].tolist(), "Q": res.Q[sel].tolist()}
        entry["seconds"] = time.perf_counter() - c0
        entry["eta_front_similarity"] = round(ode, 3)
        entry["eta_front_pde"] = round(pde, 3)
        entry["eta_front_similarity_full"] = ode
        entry["eta_front_pde_full"] = pde
        entry["ode_minus_pde"] = ode - pde
        entry["agree_to_3_digits"] = bool(round(ode, 3) == round(pde, 3) and abs(ode - pde) < 5e-4)
        entry["ode_minus_paper"] = ode - paper
        eta = np.linspace(0.0, eta_max, 301)
        Q = an.similarity_profile(C, m, n, eta, "Q")
        entry["profile"] = {"eta": eta.tolist(), "Q": np.asarray(Q).tolist(),
                            "P": np.asarray(an.similarity_profile(C, m, n, eta, "P")).tolist()}
        entry["pde_profile"] = pde_profile
        regimes.append(entry)
    return {"figure": "fig11",
            "paper": "Fig. 11: Barenblatt self-similar profiles for the four regimes; front "
                     "constants η_f ≈ 0.34, 0.32, 0.58, 0.99 (Eq. 40).",
            "similarity": "Q = P^n = f(η), η = X T^(-1/2); (f^m)'' + η f' / (2C) = 0, f(0) = 1 (Eq. 38)",
            "rescaling": "viscous-compressible at time T Π_E^2 (C = 1/16); linearized at time "
                         "T Π_P Π_E^2 (C = 1/8) (docs/model.md C8)",
            "linear_front_level": LINEAR_FRONT_LEVEL,
            "regimes": regimes}


def plot_fig11(data: dict, path) -> Path:
    fig, axes = figure(2, 4, figsize=(12, 5.4), gridspec_kw={"height_ratios": [1.5, 1]})
    letters = "abcd"
    for j, r in enumerate(data["regimes"]):
        ax, ins = axes[0, j], axes[1, j]
        pr = r["profile"]
        ax.plot(pr["eta"], pr["Q"], "-", color="C0", label="Q = f (ODE, Eq. 38)")
        ax.plot(pr["eta"], pr["P"], "--", color="C1", label="P = f^(1/n)")
        pp = r["pde_profile"]
        step = max(1, len(pp["eta"]) // 30)
        ax.plot(pp["eta"][::step], pp["Q"][::step], "o", ms=2.5, mfc="none", color="k",
                label="Q from the PDE (Eq. 35), T = 1")
        ax.axvline(r["eta_front_similarity_full"], color="0.5", ls=":", lw=1)
        ax.set_title(f"({letters[j]}) {r['name']}\nC = {r['C']:.4g}, m = {r['m']:g}, n = {r['n']:g}\n"
                     f"η_f = {r['eta_front_similarity']:.3f} ODE, {r['eta_front_pde']:.3f} PDE "
                     f"(paper {r['paper_eta_front']:g})", fontsize=8)
        ax.set_xlabel("η = X / √T", fontsize=8)
        ax.grid(alpha=0.3)
        eta_f = r["eta_front_similarity_full"]
        X = np.linspace(0.0, 1.0, 300)
        for xf in (0.25, 0.5, 0.75, 1.0):
            T = (xf / eta_f) ** 2
            ins.plot(X, an.similarity_profile(r["C"], r["m"], r["n"], X / math.sqrt(T), "P"),
                     lw=1, label=f"T = {T:.3g}")
        ins.set_xlabel("X", fontsize=8)
        ins.legend(fontsize=6, loc="upper right")
        ins.grid(alpha=0.3)
    axes[0, 0].set_ylabel("f")
    axes[1, 0].set_ylabel("P(X, T)")
    axes[0, 0].legend(fontsize=6, loc="upper right")
    return save_figure(fig, path, dpi=85, tight=True)


# --------------------------------------------------------------------------------------

_BUILDERS = {"fig4": (fig4, plot_fig4), "fig5": (fig5, plot_fig5), "fig7": (fig7, plot_fig7),
             "fig8": (fig8, plot_fig8), "fig10": (fig10, plot_fig10), "fig11": (fig11, plot_fig11)}


def reproduce(fig: str, out_dir, *, quick: bool = False, plot: bool = True) -> dict:
    """Compute ``fig`` (one of :data:`FIGURES`), write ``fig.json`` and ``fig.png`` into
    ``out_dir``; returns {"json": path, "png": path, "data": dict, "seconds": float}."""
    fig = check_choice("figure", fig, FIGURES)
    make, draw = _BUILDERS[fig]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    data = make(quick=quick)
    data["quick"] = bool(quick)
    data["seconds"] = time.perf_counter() - t0
    paths = {"json": write_text(out / f"{fig}.json", json.dumps(data, indent=1, allow_nan=False))}
    if plot:  # atomic (save_figure): an interrupted or failed plot leaves no half file
        paths["png"] = draw(data, out / f"{fig}.png")
    paths["data"] = data
    paths["seconds"] = data["seconds"]
    return paths


def headline(fig: str, data: dict) -> str:
    """One line of the numbers that matter for ``fig``."""
    if fig == "fig4":
        c = data["comparison"]
        return (f"max |long-wave - resolved| at bladders: N=10 {c['N10']['max_abs_diff_pa']:.0f} Pa, "
                f"N=30 {c['N30']['max_abs_diff_pa']:.0f} Pa (of {FIG4_P_IN:g})")
    if fig == "fig5":
        c = data["comparison"]
        d = data["actuation_delay_s"]
        return (f"max tip distance LW-resolved: N=10 {c['N10']['max_tip_distance_m'] * 1e3:.3f} mm, "
                f"N=30 {c['N30']['max_tip_distance_m'] * 1e3:.3f} mm; 90% delays "
                + ", ".join(f"{k} {v:.2f} s" for k, v in d.items() if v is not None))
    if fig == "fig7":
        parts = [f"{k}: ΔD_tip {data[k]['delta_D_tip_percent']:.2f} %" for k in data["cases"]]
        cc = data["cross_check"]
        return "; ".join(parts) + (f"; time-stepped steady state vs Eq. 33 (Π_E={cc['pi_E']:g}, "
                                   f"Π_P={cc['pi_P']:g}): max |ΔP| = {cc['max_abs_diff_P']:.1e}")
    if fig == "fig8":
        return f"max ΔD_tip {data['checks']['max_percent']:.2f} %; checks " + ", ".join(
            f"{k}: {v}" for k, v in data["checks"].items() if k != "max_percent")
    if fig == "fig10":
        return (f"Π_E = {data['pi_E']:g}, Π_P = {data['pi_P']:g}; max compressible - incompressible "
                f"{data['max_difference_pa'] / 1e3:.1f} kPa at X = {data['max_difference_at_X']:.2f}")
    if fig == "fig11":
        return "; ".join(f"{r['name']}: ODE {r['eta_front_similarity']:.3f}, PDE "
                         f"{r['eta_front_pde']:.3f} (paper {r['paper_eta_front']:g})"
                         for r in data["regimes"])
    raise ParameterError(f"unknown figure {fig!r}")  # pragma: no cover


__all__ = ["FIGURES", "delta_d_tip_percent", "fig4", "fig5", "fig7", "fig8", "fig10", "fig11",
           "headline", "heat_front_pde", "plot_fig4", "plot_fig5", "plot_fig7", "plot_fig8",
           "plot_fig10", "plot_fig11", "reproduce", "steady_cross_check"]
