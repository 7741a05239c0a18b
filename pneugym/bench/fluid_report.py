"""The report of ``pneugym bench fluid``: the plot, the terminal summary, the markdown tables.

All three read only the results dict of :func:`pneugym.bench.fluid_measure.measure`; the
tables and the figure go through :mod:`pneugym.report`.
"""

from __future__ import annotations

import math

from pneugym.bench.fluid_analysis import _label, stepper_work_split
from pneugym.bench.fluid_network import markdown_lines as network_markdown_lines
from pneugym.bench.fluid_network import summary_lines as network_summary_lines
from pneugym.bench.fluid_problems import ERROR_TARGET
from pneugym.report import figure, markdown_table, save_figure

_COLORS = {"BDF": "tab:blue", "Radau": "tab:orange", "LSODA": "tab:green"}
_STYLES = {("analytic", "numpy"): "-", ("fd", "numpy"): "--", ("analytic", "compiled"): ":"}


def plot(results: dict, path) -> None:
    """Wall time against error (one panel per problem, the control loop) and cost vs cells."""
    names = list(results["problems"])
    n_panels = len(names) + 2
    cols = 4 if n_panels > 4 else n_panels
    rows = math.ceil(n_panels / cols)
    fig, axes = figure(rows, cols, figsize=(4.0 * cols, 3.3 * rows), squeeze=False)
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
    save_figure(fig, path, dpi=64, tight=True)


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
    if "network" in results:
        lines += network_summary_lines(results["network"])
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
    out.append(markdown_table(("headline", "measured", "target"), rows))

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
    out.append(markdown_table(("problem", "cells", "pneugym", "best scipy, numpy rhs", "speedup",
                               "best scipy, compiled rhs", "speedup", "Radau check",
                               "total-error ref. (order)"), rows))

    rows = []
    for name, pp in h["per_problem"].items():
        s = pp["stepper_default_settings"] or {}
        w = s.get("work") or {}
        rows.append((name, s.get("cells"), _wall(s.get("wall_s")), w.get("steps"),
                     w.get("newton_iterations"), _e(s.get("error_temporal")), _e(s.get("error_total"))))
    out += ["", "The stepper at the default rtol 1e-4 on each default grid:", ""]
    out.append(markdown_table(("problem", "cells", "wall", "steps", "Newton iterations", "temporal error",
                               "total error"), rows))

    table = sorted(h["control_loop_cost_table"].items(),
                   key=lambda kv: kv[1]["cheapest_wall_s"] or math.inf)
    rows = [tuple((lab.split("/") + ["-", "-"])[:3]) + (_wall(v["cheapest_wall_s"]), _g(v["rtol"]))
            for lab, v in table]
    out += ["", f"Control loop ({results['control_loop']['steps']} x 25 ms, random inlet): cheapest "
            "measured point with error <= 1e-4 of p_in, per method:", ""]
    out.append(markdown_table(("method", "jacobian", "rhs", "wall", "rtol"), rows))

    bad = [p for p in results["points"] + results["control_loop"]["points"] if p["status"] != "ok"]
    if bad:
        out += ["", f"Runs that did not finish (budget: {results['settings']['scipy_budget_s']:g} s "
                "per single run, twice that per control loop):", ""]
        out.append(markdown_table(("problem", "method", "jacobian", "rhs", "rtol", "status"),
                                  [(p.get("problem", "control loop"), p["method"], p.get("jacobian", "-"),
                                    p.get("rhs", "-"), _g(p["rtol"]), p["status"]) for p in bad]))

    cv = results["cost_vs_cells"]
    variants = results["settings"]["cells_variants"]
    labels = ["pneugym"] + [f"scipy-{mm}/{j}/{r}" for mm, j, r in variants]
    by = {}
    for p in cv["points"]:
        by.setdefault((p["model"], p["cells"]), {})[_label(p)] = p.get("seconds_per_simulated_second")
    out += ["", "Cost against cells (rtol 1e-4, wall seconds per simulated second):", ""]
    out.append(markdown_table(("model", "cells", "pneugym") + tuple(f"{mm} {j} {r}" for mm, j, r in variants),
                              [(model, cells) + tuple(_e(v.get(lab)) for lab in labels)
                               for (model, cells), v in by.items()]))
    out += ["", "Log-log slopes (largest 4 sizes): " + ", ".join(
        f"{k} {v.get('largest_4', v['all']):.2f}" for k, v in cv["loglog_slope"].items())]
    for model, w in stepper_work_split(cv["points"]).items():
        out += ["", f"pneugym {model}: internal steps " + ", ".join(map(str, w["steps"]))
                + f" at {w['cells'][0]}-{w['cells'][-1]} cells ({w['steps_per_doubling']:+.1f} per "
                f"doubling); wall time per flux evaluation, log-log slope "
                f"{w['slope_per_flux_evaluation']:.2f}"]
    if "network" in results:
        out += network_markdown_lines(results["network"])
    return "\n".join(out)
