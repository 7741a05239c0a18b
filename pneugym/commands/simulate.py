"""``pneugym simulate``: one fluid simulation (default: the paper's Fig. 4 run) to JSON, CSV
and a plot. The JSON records every actuator, gas, grid and solver setting, so that
:func:`pneugym.fluid.simulate.simulate_from_settings` repeats the run from it.

``--network FILE`` runs a network description instead (:mod:`pneugym.network.simulate`):
from rest or ``--state FILE`` for ``--duration``, sampled every ``--dt-out``; ``--set
NAME.FIELD=VALUE`` then overrides a component's field; ``--backend compiled`` (default) or
``reference`` picks the network stepper. ``--rerun FILE`` repeats the run a JSON of either
kind records, on the backend it records."""

from pneugym.commands._options import add_actuator_options, add_grid_options

NAME = "simulate"
HELP = "run one fluid simulation (default: paper Fig. 4, inlet step to 1 bar); write JSON, CSV, plot"


def add_arguments(p):
    p.add_argument("--json", metavar="FILE", help="write the result and all settings here")
    p.add_argument("--csv", metavar="FILE", help="write one row per output time here")
    p.add_argument("--plot", metavar="FILE",
                   help="plot pressure profiles and bladder pressures against time here (PNG)")
    p.add_argument("--times", default=None,
                   help=f"output times, s: a comma list, lin:A,B,N or geom:A,B,N (default {DEFAULT_TIMES}, "
                        "every 25 ms to 5 s; the plot draws profiles at up to 8 of them)")
    add_actuator_options(p)
    p.add_argument("--p-in", type=float, default=None,
                   help="inlet gauge pressure after the step at t=0, Pa (default 1e5)")
    p.add_argument("--outlet", default=None, help="far end: 'sealed' or a gauge pressure in Pa (default sealed)")
    p.add_argument("--rtol", type=float, default=None,
                   help="relative tolerance per step (default: env.rtol of --config/--set, else 1e-4)")
    add_grid_options(p)
    n = p.add_argument_group("network (docs/network.md, 'Running a network')")
    n.add_argument("--network", metavar="FILE", default=None,
                   help="run this network description (.toml or .json) instead of one actuator; "
                        "--set NAME.FIELD=VALUE then sets a component's field (e.g. supply_line.length=0.5)")
    n.add_argument("--state", metavar="FILE", default=None,
                   help="start from this saved state (a simulate --network JSON: its final_state; or a "
                        "get_state() JSON) instead of rest")
    n.add_argument("--duration", type=float, default=None, help="network run time, s (default 1)")
    n.add_argument("--dt-out", type=float, default=None, help="network output interval, s (default 0.01)")
    n.add_argument("--fixed-step", type=float, default=None,
                   help="network stepper: fixed time step, s (default: adaptive steps)")
    n.add_argument("--initial-pressure", type=float, default=None,
                   help="network at rest at this gauge pressure, Pa (default 0; tanks start at their own)")
    p.add_argument("--rerun", metavar="FILE", default=None,
                   help="repeat the run recorded in this simulate JSON (its settings; bit-identical)")


DEFAULT_TIMES = "lin:0,5,201"
DEFAULT_RTOL = 1e-4
#: at most this many pressure profiles in the plot's left panel
PLOT_PROFILES = 8
#: options of the one-actuator run (dest, default) that a network run refuses when given
FLUID_ONLY = (("times", None), ("p_in", None), ("outlet", None), ("model", None), ("bladders", None),
              ("length", None), ("r_channel", None), ("r_bladder", None), ("wall", None), ("wall_channel", None),
              ("wall_bladder", None), ("channel_fraction", None), ("youngs", None), ("viscosity", None),
              ("p_atm", None), ("config_file", None), ("cells_per_channel", None), ("cells_per_bladder", 1),
              ("longwave_cells", None))
NETWORK_ONLY = ("state", "duration", "dt_out", "fixed_step", "initial_pressure")


def _given(args, names) -> list[str]:
    return ["--" + name.replace("_", "-").replace("config-file", "config") for name, default in names
            if getattr(args, name) != default]


def _outputs(args) -> dict:
    from pneugym.outputs import check_suffix, prepare_output

    outputs = {opt: prepare_output(getattr(args, opt), f"--{opt}")
               for opt in ("json", "csv", "plot") if getattr(args, opt) is not None}
    if "plot" in outputs:
        check_suffix(outputs["plot"], "--plot")
    return outputs


def run(args) -> int:
    from pneugym.errors import ParameterError

    if args.rerun is not None:
        return _rerun(args)
    if args.network is not None:
        return _run_network(args)
    extra = _given(args, [(n, None) for n in NETWORK_ONLY])
    if extra:
        raise ParameterError(f"{', '.join(extra)} go with --network (a one-actuator run takes --times)")
    return _run_fluid(args, _outputs(args))


def _run_fluid(args, outputs, res=None) -> int:
    import json

    from pneugym.commands._options import SOLVER_ENV_FIELDS, actuator_and_gas, fill_from_settings, warm_up_solver
    from pneugym.fluid.simulate import parse_times, simulate
    from pneugym.outputs import write_text

    if res is None:
        fill_from_settings(args, SOLVER_ENV_FIELDS, {"model": "resolved", "rtol": DEFAULT_RTOL,
                                                     "cells_per_channel": 4}, "simulate")
        act, gas = actuator_and_gas(args)
        times = parse_times(DEFAULT_TIMES if args.times is None else args.times)
        warm_up_solver(args.backend)
        res = _simulate_fluid(args, simulate, act, gas, times)
    out = res.to_json()
    if "json" in outputs:
        write_text(outputs["json"], json.dumps(out, indent=1))
    if "csv" in outputs:
        write_text(outputs["csv"], csv_text(res))
    if "plot" in outputs:
        plot(res, outputs["plot"])
    last = res.p_bladder[-1]
    wrote = ", ".join(str(p) for p in outputs.values())
    print(f"{res.settings['grid']['model']}: t = {res.t[-1]:g} s, bladder pressures {last.min():.4g}.."
          f"{last.max():.4g} Pa, far end {res.p_end[-1]:.4g} Pa; {out['steps']} steps, {out['rejected_steps']} "
          f"rejected, {out['newton_iterations']} Newton iterations; solver {1e3 * res.solver_seconds:.2f} ms; "
          f"mass balance error {out['mass_balance_error']:.1e}" + (f"; wrote {wrote}" if wrote else ""))
    return 0


def _simulate_fluid(args, simulate, act, gas, times):
    return simulate(act, model=args.model, gas=gas, times=times, p_in=1e5 if args.p_in is None else args.p_in,
                    outlet="sealed" if args.outlet is None else args.outlet, rtol=args.rtol,
                    cells_per_channel=args.cells_per_channel,
                    cells_per_bladder=args.cells_per_bladder, longwave_cells=args.longwave_cells,
                    backend=args.backend)


def _read_json(path, option: str):
    import json

    from pneugym.errors import ParameterError

    try:
        with open(path) as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"{option} {str(path)!r} does not exist") from None
    except (OSError, ValueError, RecursionError) as exc:
        raise ParameterError(f"{option} {str(path)!r}: not a readable JSON file ({exc})") from None


def _load_state(path):
    """The state in ``path``: a simulate --network JSON's final_state, or a state itself."""
    from pneugym.errors import ParameterError
    from pneugym.network.simulate import RESULT_KIND

    data = _read_json(path, "--state")
    if isinstance(data, dict) and data.get("kind") == RESULT_KIND:
        data = data.get("final_state")
        if data is None:
            raise ParameterError(f"--state {str(path)!r}: the run recorded no final_state")
    if not isinstance(data, dict):
        raise ParameterError(f"--state {str(path)!r}: must hold a state table, got {type(data).__name__}")
    return data


def _run_network(args) -> int:
    from pneugym.commands._options import warm_up_network_solver
    from pneugym.errors import ParameterError
    from pneugym.network.description import load_network, network_from_dict, network_to_dict
    from pneugym.network.simulate import NetworkRunSettings, apply_overrides, network_backend, simulate_network

    given = _given(args, FLUID_ONLY)
    if given:
        raise ParameterError(f"{', '.join(given)} do not apply with --network (the network file describes "
                             f"the actuators; --set NAME.FIELD=VALUE changes a field, --duration and "
                             f"--dt-out the output times)")
    net = load_network(args.network)
    if args.set_items:
        net = network_from_dict(apply_overrides(network_to_dict(net), args.set_items),
                                f"{args.network} with --set")
    kw = {k: getattr(args, k) for k in ("duration", "dt_out", "fixed_step", "initial_pressure")
          if getattr(args, k) is not None}
    rtol = DEFAULT_RTOL if args.rtol is None else args.rtol
    settings = NetworkRunSettings(rtol=rtol, backend=network_backend(args.backend, "--backend"), **kw)
    state = None if args.state is None else _load_state(args.state)
    outputs = _outputs(args)
    warm_up_network_solver(settings.backend)
    return _report_network(simulate_network(net, settings, initial_state=state), outputs)


def _report_network(res, outputs) -> int:
    import json

    from pneugym.network import simulate as ns
    from pneugym.outputs import write_text

    out = res.to_json()
    if "json" in outputs:
        write_text(outputs["json"], json.dumps(out, indent=1))
    if "csv" in outputs:
        write_text(outputs["csv"], ns.csv_text(res))
    if "plot" in outputs:
        ns.plot(res, outputs["plot"])
    wrote = ", ".join(str(p) for p in outputs.values())
    s = res.stats
    acts = "; ".join(f"{a} {p[-1].min():.4g}..{p[-1].max():.4g} Pa" for a, p in res.bladders.items())
    print(f"network ({res.settings.backend}): t = {res.t[-1]:g} s, {len(res.t)} samples"
          + (f"; bladders {acts}" if acts else "")
          + f"; {s.get('steps', 0)} steps, {s.get('rejected', 0)} rejected, {s.get('newton_iterations', 0)} "
          f"Newton iterations; solver {1e3 * res.solver_seconds:.1f} ms; mass balance error "
          f"{res.mass_balance_error:.1e}" + (f"; wrote {wrote}" if wrote else ""))
    return 0


def _rerun(args) -> int:
    """Repeat the run a simulate JSON records (a network run or a one-actuator run)."""
    from pneugym.commands._options import warm_up_network_solver
    from pneugym.errors import ParameterError
    from pneugym.fluid.simulate import simulate_from_settings
    from pneugym.network.simulate import RESULT_KIND, simulate_network_from_settings

    given = _given(args, FLUID_ONLY + tuple((n, None) for n in NETWORK_ONLY + ("network",))
                   + (("rtol", None), ("backend", "auto"))) + (["--set"] if args.set_items else [])
    if given:
        raise ParameterError(f"--rerun repeats the recorded run as it was; {', '.join(given)} cannot change it")
    data = _read_json(args.rerun, "--rerun")
    if not isinstance(data, dict) or not isinstance(data.get("settings"), dict):
        raise ParameterError(f"--rerun {str(args.rerun)!r}: not a pneugym simulate JSON (no settings table)")
    outputs = _outputs(args)
    if data.get("kind") == RESULT_KIND:
        run = data["settings"].get("run")
        warm_up_network_solver(run.get("backend", "reference") if isinstance(run, dict) else "reference")
        return _report_network(simulate_network_from_settings(data["settings"]), outputs)
    return _run_fluid(args, outputs, simulate_from_settings(data["settings"]))


def csv_text(res) -> str:
    """One row per output time: t_s, p1_pa..pN_pa (Pa gauge), p_end_pa, mass_pa_m3, inflow_pa_m3."""
    n = res.p_bladder.shape[1]
    header = ["t_s"] + [f"p{i + 1}_pa" for i in range(n)] + ["p_end_pa", "mass_pa_m3", "inflow_pa_m3"]
    rows = [",".join(header)]
    for k in range(res.t.size):
        vals = [res.t[k], *res.p_bladder[k], res.p_end[k], res.mass[k], res.inflow[k]]
        rows.append(",".join(f"{v:.10g}" for v in vals))
    return "\n".join(rows) + "\n"


def profile_rows(t, count: int) -> list[int]:
    """Rows of the output times ``t`` (s; row 0 at rest) whose profiles a plot draws: every
    row after the first when there are at most ``count``, else the rows nearest to
    ``count`` geometrically spaced times (a filling front moves as sqrt(t))."""
    import numpy as np

    t = np.asarray(t, dtype=float)
    if t.size - 1 <= count:
        return list(range(1, t.size)) or [0]
    wanted = np.geomspace(t[1], t[-1], count)
    return sorted({int(np.abs(t - w).argmin()) for w in wanted})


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
    rows = profile_rows(res.t, PLOT_PROFILES)
    for j, k in enumerate(rows):
        ax1.plot(x_cm, res.p_bladder[k] / 1e5, "o-", ms=3, color=cmap(j / max(1, len(rows) - 1)),
                 label=f"t = {res.t[k]:.3g} s")
    ax1.set_xlabel("bladder position x (cm)")
    ax1.set_ylabel("bladder pressure (bar gauge)")
    ax1.set_title("pressure profiles", fontsize=9)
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
