"""``pneugym simulate``: one fluid simulation (default: the paper's Fig. 4 run) to JSON, CSV
and a plot. The JSON records every actuator, gas, grid and solver setting, so that
:func:`pneugym.fluid.simulate.simulate_from_settings` repeats the run from it."""

from pneugym.commands._options import add_actuator_options, add_grid_options

NAME = "simulate"
HELP = "run one fluid simulation (default: paper Fig. 4, inlet step to 1 bar); write JSON, CSV, plot"


def add_arguments(p):
    p.add_argument("--json", metavar="FILE", help="write the result and all settings here")
    p.add_argument("--csv", metavar="FILE", help="write one row per output time here")
    p.add_argument("--plot", metavar="FILE",
                   help="plot pressure profiles and bladder pressures against time here (PNG)")
    p.add_argument("--times", default="0.1,0.25,0.5,1,2,3,4,5", help="output times, s, comma list")
    add_actuator_options(p)
    p.add_argument("--p-in", type=float, default=1e5,
                   help="inlet gauge pressure after the step at t=0, Pa (default 1e5)")
    p.add_argument("--outlet", default="sealed", help="far end: 'sealed' or a gauge pressure in Pa (default sealed)")
    p.add_argument("--rtol", type=float, default=1e-4, help="relative tolerance per step (default 1e-4)")
    add_grid_options(p)


def run(args) -> int:
    import json

    from pneugym.commands._options import actuator_and_gas, warm_up_solver
    from pneugym.fluid.simulate import parse_times, simulate
    from pneugym.outputs import check_suffix, prepare_output, write_text

    outputs = {opt: prepare_output(getattr(args, opt), f"--{opt}")
               for opt in ("json", "csv", "plot") if getattr(args, opt) is not None}
    if "plot" in outputs:
        check_suffix(outputs["plot"], "--plot")
    act, gas = actuator_and_gas(args)
    times = parse_times(args.times)
    warm_up_solver(args.backend)
    res = simulate(act, model=args.model, gas=gas, times=times, p_in=args.p_in,
                   outlet=args.outlet, rtol=args.rtol, cells_per_channel=args.cells_per_channel,
                   cells_per_bladder=args.cells_per_bladder, longwave_cells=args.longwave_cells,
                   backend=args.backend)
    out = res.to_json()
    if "json" in outputs:
        write_text(outputs["json"], json.dumps(out, indent=1))
    if "csv" in outputs:
        write_text(outputs["csv"], csv_text(res))
    if "plot" in outputs:
        plot(res, outputs["plot"])
    last = res.p_bladder[-1]
    wrote = ", ".join(str(p) for p in outputs.values())
    print(f"{args.model}: t = {res.t[-1]:g} s, bladder pressures {last.min():.4g}..{last.max():.4g} Pa, "
          f"far end {res.p_end[-1]:.4g} Pa; {out['steps']} steps, {out['rejected_steps']} rejected, "
          f"{out['newton_iterations']} Newton iterations; solver {1e3 * res.solver_seconds:.2f} ms; "
          f"mass balance error {out['mass_balance_error']:.1e}" + (f"; wrote {wrote}" if wrote else ""))
    return 0


def csv_text(res) -> str:
    """One row per output time: t_s, p1_pa..pN_pa (Pa gauge), p_end_pa, mass_pa_m3, inflow_pa_m3."""
    n = res.p_bladder.shape[1]
    header = ["t_s"] + [f"p{i + 1}_pa" for i in range(n)] + ["p_end_pa", "mass_pa_m3", "inflow_pa_m3"]
    rows = [",".join(header)]
    for k in range(res.t.size):
        vals = [res.t[k], *res.p_bladder[k], res.p_end[k], res.mass[k], res.inflow[k]]
        rows.append(",".join(f"{v:.10g}" for v in vals))
    return "\n".join(rows) + "\n"


def plot(res, path) -> None:
    """Left: pressure along the actuator at each output time; right: each bladder's pressure
    against time (bar gauge)."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from pneugym.outputs import atomic_output

    fig = Figure(figsize=(10.0, 3.8))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    x_cm = res.x_bladder * 100.0
    cmap = colormaps["viridis"]
    for k in range(res.t.size):
        ax1.plot(x_cm, res.p_bladder[k] / 1e5, "o-", ms=3, color=cmap(k / max(1, res.t.size - 1)),
                 label=f"t = {res.t[k]:g} s" if res.t.size <= 10 else None)
    ax1.set_xlabel("bladder position x (cm)")
    ax1.set_ylabel("bladder pressure (bar gauge)")
    ax1.set_title("pressure profiles", fontsize=9)
    if res.t.size <= 10:
        ax1.legend(fontsize=7)
    n = res.p_bladder.shape[1]
    for i in range(n):
        ax2.plot(res.t, res.p_bladder[:, i] / 1e5, "-", color=cmap(i / max(1, n - 1)),
                 label=f"bladder {i + 1}" if i in (0, n - 1) else None)
    ax2.plot(res.t, res.p_end / 1e5, "k:", label="far end")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("pressure (bar gauge)")
    ax2.set_title("bladder pressures against time", fontsize=9)
    ax2.legend(fontsize=7)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=90)
