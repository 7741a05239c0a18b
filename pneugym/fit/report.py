"""What a fit shows: the parameter table (text) and the plot of data, fit and residuals."""

from __future__ import annotations

import math

import numpy as np

from pneugym.fit.estimate import FitResult


def parameter_table(res: FitResult) -> str:
    """The estimate as aligned text: value +- standard error, relative error, initial, bounds."""
    rows = [("parameter", "value", "std error", "rel.", "initial", "bounds")]
    for p, v, s in zip(res.parameters, res.values, res.std_errors):
        unit = f" {p.unit}" if p.unit else ""
        rel = f"{s / abs(v):.2%}" if v and math.isfinite(s) else "-"
        rows.append((p.name, f"{v:.6g}{unit}", f"{s:.3g}{unit}", rel, f"{p.initial:.6g}",
                     f"[{p.bounds[0]:.3g}, {p.bounds[1]:.3g}]" + (" log" if p.log else "")))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(widths[i]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(r)) for r in rows]
    lines.append(f"chi2 per degree of freedom {res.chi2_per_dof:.4g} ({res.dof} dof); Jacobian condition number "
                 f"{res.condition_number:.3g}; {res.evaluations} evaluations, {res.jacobians} Jacobians, "
                 f"{res.seconds:.3g} s")
    for name, cols in res.residual_rms.items():
        parts = [f"{c} {v:.4g} (sigma {res.sigma[name][c]:.4g}{' est.' if res.sigma_estimated[name][c] else ''})"
                 for c, v in cols.items()]
        lines.append(f"residual RMS, {name}: " + ", ".join(parts))
    lines += [f"warning: {w}" for w in res.warnings]
    return "\n".join(lines)


def plot(res: FitResult, path, *, title: str | None = None) -> None:
    """Data (dots), fit (lines) and residuals / sigma of every experiment, one column each,
    written to ``path`` (format by suffix)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    n = len(res.experiments)
    kind = {c: res.kinds.get(c, "pressure") for e in res.experiments for c in e.columns}
    has_angle = any(k != "pressure" for k in kind.values())
    rows = 3 if has_angle else 2
    fig, axes = plt.subplots(rows, n, figsize=(max(7.0, 5.5 * n), 2.6 * rows + 1.2), squeeze=False, sharex="col",
                             gridspec_kw={"height_ratios": [2] * (rows - 1) + [1]})
    for j, (exp, pred) in enumerate(zip(res.experiments, res.predictions)):
        t = exp.t
        for k, (c, y) in enumerate(exp.measured.items()):
            ax = axes[0, j] if kind[c] == "pressure" else axes[1, j]
            colour = f"C{k % 10}"
            scale = 1e-3 if kind[c] == "pressure" else 1.0
            step = max(1, t.size // 400)
            ax.plot(t[::step], y[::step] * scale, ".", ms=2.5, color=colour, alpha=0.5)
            ax.plot(t, pred[c] * scale, "-", lw=1.3, color=colour, label=c)
            sigma = res.sigma[exp.name][c]
            axes[-1, j].plot(t[::step], ((y - pred[c]) / sigma)[::step], ".", ms=2, color=colour)
        if exp.inlet_pa is not None:
            axes[0, j].plot(t, exp.inlet_pa * 1e-3, "--", lw=0.8, color="0.5", label="inlet_pa (applied)",
                            drawstyle="steps-post" if exp.inlet == "hold" else "default")
        axes[0, j].set_ylabel("pressure, kPa gauge")
        axes[0, j].set_title(exp.name.split("/")[-1], fontsize=9)
        axes[0, j].legend(fontsize=7, ncol=2)
        if has_angle:
            others = {kind[c] for c in exp.columns if kind[c] != "pressure"}
            axes[1, j].set_ylabel(", ".join(sorted({"angle": "tip heading, rad", "flow": "flow, Pa m^3/s"}[k]
                                                   for k in others)))
            axes[1, j].legend(fontsize=7)
        axes[-1, j].axhline(0.0, color="k", lw=0.6)
        axes[-1, j].set_ylabel("residual / sigma")
        axes[-1, j].set_xlabel("t, s")
    lines = [f"{p.name} = {v:.5g} ± {s:.2g} {p.unit}" for p, v, s in zip(res.parameters, res.values, res.std_errors)]
    head = title or "pneugym fit: data (dots), fit (lines), residuals"
    fig.suptitle("\n".join([head] + lines + [f"chi2 per dof = {res.chi2_per_dof:.3g}"]), fontsize=9)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)


def residual_range(res: FitResult) -> float:
    """Largest |residual| / sigma over every experiment and column."""
    out = 0.0
    for exp, pred in zip(res.experiments, res.predictions):
        for c, y in exp.measured.items():
            out = max(out, float(np.max(np.abs(y - pred[c]))) / res.sigma[exp.name][c])
    return out


__all__ = ["parameter_table", "plot", "residual_range"]
