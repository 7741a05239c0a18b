"""``pneugym experiment``: scripted valve-timing runs and parameter sweeps.

* ``pneugym experiment valve --schedule supply:0.5,hold:1,vent:0.5 --out DIR [--video F]``
* ``pneugym experiment sweep --param supply_time --values 0.1,0.2,0.5 --out DIR [--workers N]``
* either on a network: ``--network FILE [--valve NAME]``; sweep ``--param supply_line.length``

The code lives in :mod:`pneugym.experiments`; this module only parses arguments.
"""

from pneugym.commands._options import (
    ACTUATOR_DEFAULTS,
    SOLVER_ENV_FIELDS,
    actuator_and_gas,
    add_actuator_options,
    add_grid_options,
    fill_from_settings,
)

#: the paper's c, degrees per bar per bladder (pneugym.mechanics.DEFAULT_COMPLIANCE_DEG_PER_BAR;
#: written out so that --help imports no solver, tests/test_cli.py checks they agree)
DEFAULT_COMPLIANCE_DEG_PER_BAR = 3.0

NAME = "experiment"
HELP = "valve-timing experiments (valve) and parallel, resumable parameter sweeps (sweep)"

_DEFAULTS = dict(ACTUATOR_DEFAULTS, supply=1e5, compliance=DEFAULT_COMPLIANCE_DEG_PER_BAR, dt_out=0.01,
                 rtol=1e-4)


def _valve_arguments(p):
    d = _DEFAULTS
    g = p.add_argument_group("schedule")
    g.add_argument("--schedule", default=None,
                   help="phases STATE:SECONDS, comma separated; states supply (valve to the supply), "
                        "hold (sealed), vent (valve to atmosphere); default supply:0.5,hold:1,vent:0.5")
    g.add_argument("--events", metavar="FILE", default=None,
                   help="switching events (time_s, state) from a .json or .csv file instead of "
                        "--schedule; end with (T, end) or give --duration")
    g.add_argument("--duration", type=float, default=None,
                   help="total run time, s, for an --events file without an 'end' event")
    g.add_argument("--repeat", type=int, default=1, help="run the schedule N times (default 1)")
    a = p.add_argument_group("actuator and valve")
    add_actuator_options(a, wall_help="wall thickness, m (default 5e-6)")
    a.add_argument("--supply", type=float, default=d["supply"], help="supply pressure, Pa gauge (default 1e5)")
    a.add_argument("--conductance", default=None,
                   help="valve conductance, m^3 (default: pneugym.fluid.DEFAULT_VALVE_CONDUCTANCE, "
                        "a 1 mm x 0.3 mm tube), or 'ideal' (the inlet face takes the valve pressure)")
    a.add_argument("--compliance", type=float, default=None,
                   help="bend per bladder, degrees per bar (Eq. 19; default: env.compliance_rad_per_pa of "
                        "--config/--set, else 3)")
    n = p.add_argument_group("network (docs/network.md, 'Running a network')")
    n.add_argument("--network", metavar="FILE", default=None,
                   help="run the schedule on this network description instead of one actuator: it drives "
                        "the network's switching valve (supply/hold/vent; a valve22 opens at supply); --set "
                        "NAME.FIELD=VALUE sets a component's field")
    n.add_argument("--valve", metavar="NAME", default=None,
                   help="the switching valve the schedule drives (default: the network's only one without "
                        "a schedule of its own)")
    n.add_argument("--fixed-step", type=float, default=None,
                   help="network stepper: fixed time step, s (default: adaptive steps)")
    o = p.add_argument_group("solver and output")
    o.add_argument("--dt-out", type=float, default=d["dt_out"], help="output interval, s (default 0.01)")
    o.add_argument("--rtol", type=float, default=None,
                   help="solver relative tolerance (default: env.rtol of --config/--set, else 1e-4)")
    add_grid_options(o)


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    sub.required = True
    v = sub.add_parser("valve", help="run a valve schedule; write CSV, JSON, plots and a video",
                       description="Run a valve schedule on the actuator (far end sealed) and write "
                                   "valve.csv, valve.json, valve_heatmap.png and valve_tip.png.")
    _valve_arguments(v)
    v.add_argument("--out", default="out/valve", help="output folder (default out/valve)")
    v.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    v.add_argument("--video", metavar="FILE", default=None, help="also render a .mp4 or .gif of the chain")
    v.add_argument("--video-fps", type=float, default=25.0, help="video frame rate (default 25)")
    v.add_argument("--video-speed", type=float, default=1.0, help="playback speed vs real time (default 1)")
    v.add_argument("--video-size", default="320x240", help="frame size WxH (default 320x240)")
    v.set_defaults(_experiment=_run_valve)

    s = sub.add_parser("sweep", help="the same schedule over a grid of parameter values, in parallel",
                       description="Run the schedule at every point of a parameter grid; one JSON "
                                   "line per finished point in OUT/sweep.jsonl (rerun to resume), "
                                   "then OUT/sweep.json and OUT/sweep.png.")
    s.add_argument("--param", required=True,
                   help="parameter: supply_time, hold_time, vent_time (every phase of that state), "
                        "repeat, pi_E (sets E so that the bladders' E w / (p_in r) has the value, "
                        "p_in = supply), pi_P (sets p_atm = value x supply), bladders (N), length, "
                        "r_channel, r_bladder, wall, youngs, supply_pa, conductance_m3, model, ... "
                        "(any ValveConfig parameter by its flat name); with --network: NAME.FIELD of a component "
                        "(e.g. supply_line.length), dt_out, rtol, fixed_step, and the schedule durations")
    s.add_argument("--values", required=True, help="comma list, lin:A,B,N or geom:A,B,N")
    s.add_argument("--param2", default=None, help="a second parameter (grid = product)")
    s.add_argument("--values2", default=None, help="values of --param2")
    _valve_arguments(s)
    s.add_argument("--out", default="out/sweep", help="output folder (default out/sweep)")
    s.add_argument("--metric", default=None,
                   help="metric to plot (default final_heading_deg when --param is a schedule "
                        "duration, delay_s otherwise); a key of ValveResult.summary(): final_heading_deg, "
                        "max_heading_deg, delay_s, delay_heading_s, final_tip_y_m, final_mean_pressure_pa, "
                        "... (a wrong name lists them all)")
    s.add_argument("--workers", type=int, default=None, help="parallel workers (default: all cores)")
    s.add_argument("--ray", default=None, metavar="MODE",
                   help="run on Ray: local (start one with --workers CPUs), auto, or HOST:PORT")
    s.add_argument("--fresh", action="store_true",
                   help="discard earlier results in OUT/sweep.jsonl (unreadable lines need no --fresh: "
                        "they are moved to OUT/sweep.jsonl.bad and their points computed again)")
    s.add_argument("--retry-failed", action="store_true",
                   help="compute the points whose earlier result is an error again")
    s.add_argument("--max-points", type=int, default=None, help="stop after this many new points")
    s.add_argument("--no-batch", action="store_true",
                   help="with --network: run every point on its own (default: points that differ only in "
                        "parameters, not in topology or cell counts, run as one compiled batch)")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.add_argument("--no-plots", action="store_true", help="skip sweep.png")
    s.set_defaults(_experiment=_run_sweep)


def _schedule(args):
    from pneugym.errors import ParameterError
    from pneugym.experiments.schedule import DEFAULT_SCHEDULE, Schedule

    if args.schedule is not None and args.events is not None:
        raise ParameterError("give either --schedule or --events, not both")
    if args.events is not None:
        sched = Schedule.load(args.events, args.duration)
    else:
        if args.duration is not None:
            raise ParameterError("--duration goes with --events (a --schedule sets its own duration)")
        sched = Schedule.parse(DEFAULT_SCHEDULE if args.schedule is None else args.schedule)
    return sched.repeated(args.repeat)


#: options (dest, default) of the one-actuator experiment that a network run refuses when given
FLUID_ONLY = (("model", None), ("bladders", None), ("length", None), ("r_channel", None),
              ("r_bladder", None), ("wall", None), ("wall_channel", None), ("wall_bladder", None),
              ("channel_fraction", None), ("youngs", None), ("viscosity", None), ("p_atm", None),
              ("config_file", None), ("supply", _DEFAULTS["supply"]), ("conductance", None),
              ("compliance", None), ("cells_per_channel", None), ("cells_per_bladder", 1),
              ("longwave_cells", None), ("video", None))


def _network_config(args):
    from pneugym.errors import ParameterError
    from pneugym.experiments.network import NetworkValveConfig
    from pneugym.network.simulate import network_backend

    given = ["--" + n.replace("_", "-").replace("config-file", "config") for n, d in FLUID_ONLY
             if getattr(args, n, d) != d]
    if given:
        raise ParameterError(f"{', '.join(given)} do not apply with --network (the network file describes "
                             f"the actuators, sources and valves; --set NAME.FIELD=VALUE changes a field)")
    return NetworkValveConfig.load(args.network, args.set_items, valve=args.valve, dt_out=args.dt_out,
                                   rtol=_DEFAULTS["rtol"] if args.rtol is None else args.rtol,
                                   fixed_step=args.fixed_step,
                                   backend=network_backend(args.backend, "--backend"))


def _config(args):
    from pneugym.errors import ParameterError
    from pneugym.experiments.valve import ValveConfig

    if args.network is not None:
        return _network_config(args)
    extra = [f for f, v in (("--valve", args.valve), ("--fixed-step", args.fixed_step)) if v is not None]
    if getattr(args, "no_batch", False):
        extra.append("--no-batch")
    if extra:
        raise ParameterError(f"{', '.join(extra)} go with --network")
    fields = {**SOLVER_ENV_FIELDS, "compliance_rad_per_pa": None, "valve_conductance_m3": "conductance"}
    env = fill_from_settings(args, fields, {"model": "resolved", "rtol": _DEFAULTS["rtol"], "cells_per_channel": 4,
                                            "conductance": None}, f"experiment {args.experiment}")
    kw = {}
    if args.conductance is not None:
        kw["conductance_m3"] = args.conductance
    import numpy as np

    from pneugym.errors import check_positive
    from pneugym.mechanics import PA_PER_BAR

    rad_per_pa = env.get("compliance_rad_per_pa")
    if args.compliance is None and rad_per_pa is not None:  # [env]'s rad/Pa in degrees per bar
        args.compliance = float(np.rad2deg(check_positive("env.compliance_rad_per_pa", rad_per_pa,
                                                          "rad/Pa", scalar=True))) * PA_PER_BAR
    elif args.compliance is None:
        args.compliance = DEFAULT_COMPLIANCE_DEG_PER_BAR
    actuator, gas = actuator_and_gas(args)
    return ValveConfig(actuator=actuator, gas=gas).with_params(
                                   model=args.model, supply_pa=args.supply,
                                   compliance_deg_per_bar=args.compliance, dt_out=args.dt_out, rtol=args.rtol,
                                   cells_per_channel=args.cells_per_channel,
                                   cells_per_bladder=args.cells_per_bladder,
                                   longwave_cells=args.longwave_cells, backend=args.backend, **kw)


def _size(text):
    from pneugym.errors import ParameterError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ParameterError(f"--video-size must be WxH, e.g. 320x240, got {text!r}") from None
    return w, h


def _run_valve(args) -> int:
    from pneugym.commands._options import warm_up_solver
    from pneugym.experiments.valve import check_sampling, render_video, run_valve
    from pneugym.outputs import check_suffix, prepare_output
    from pneugym.video import VIDEO_SUFFIXES

    sched, cfg = _schedule(args), _config(args)
    if args.network is not None:
        return _run_network_valve(args, sched, cfg)
    check_sampling(sched.duration, cfg.dt_out, cfg.bladders)
    out = prepare_output(args.out, "--out", kind="dir")
    size = None
    if args.video is not None:
        check_suffix(args.video, "--video", VIDEO_SUFFIXES)
        prepare_output(args.video, "--video")
        size = _size(args.video_size)
    warm_up_solver(cfg.backend)
    res = run_valve(sched, cfg)
    paths = res.save(out, plots=not args.no_plots)
    if args.video is not None:
        paths["video"] = render_video(res, args.video, fps=args.video_fps, speed=args.video_speed,
                                      size=size)
    s = res.summary()
    delay = "not reached" if s["delay_s"] is None else f"{s['delay_s']:.3g} s"
    print(f"{cfg.model}, N = {cfg.bladders}: {sched.to_text()} ({sched.duration:g} s, {res.t.size} samples); "
          f"final heading {s['final_heading_deg']:.3f} deg (steady {s['steady_heading_deg']:.3g}), "
          f"90% delay {delay}; mass balance error {s['mass_balance_error']:.1e}; "
          f"solver {1e3 * res.solver_seconds:.1f} ms")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def _run_network_valve(args, sched, cfg) -> int:
    from pneugym.commands._options import warm_up_network_solver
    from pneugym.network.simulate import check_network_size, sample_count, values_per_sample
    from pneugym.outputs import prepare_output

    net = cfg.scheduled_network(sched)
    check_network_size(net)
    sample_count(sched.duration, cfg.dt_out, values_per_sample(net))
    out = prepare_output(args.out, "--out", kind="dir")
    warm_up_network_solver(cfg.backend)
    res = cfg.run(sched)
    paths = res.save(out, plots=not args.no_plots)
    s = res.summary()
    acts = ", ".join(f"{k[9:-2]} {'not reached' if v is None else f'{v:.4g} s'}" for k, v in s.items()
                     if k.startswith("response_") and k != "response_s")
    print(f"network {args.network}: {sched.to_text()} ({sched.duration:g} s, {res.run.t.size} samples); "
          f"response time (90 %) {acts or 'no actuators'}; {s['steps']} steps, {s['newton_iterations']} "
          f"Newton iterations; mass balance error {s['mass_balance_error']:.1e}; solver ({cfg.backend}) "
          f"{1e3 * res.solver_seconds:.1f} ms")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def _run_sweep(args) -> int:
    from pneugym.commands._options import warm_up_network_solver, warm_up_solver
    from pneugym.errors import ParameterError
    from pneugym.experiments.sweep import check_metric, grid_points, parse_values, run_sweep, write_summary
    from pneugym.outputs import prepare_output

    axes = [(args.param, parse_values(args.param, args.values))]
    if (args.param2 is None) != (args.values2 is None):
        raise ParameterError("--param2 and --values2 go together")
    if args.param2:
        axes.append((args.param2, parse_values(args.param2, args.values2)))
    points = grid_points(axes)
    sched, cfg = _schedule(args), _config(args)
    if args.metric is not None:
        check_metric(args.metric, cfg)
    out = prepare_output(args.out, "--out", kind="dir")
    if not args.ray:  # once here, not in every worker (they fork from here)
        if args.network is not None:
            warm_up_network_solver(cfg.backend)
        elif args.backend != "reference":
            warm_up_solver(args.backend)
    rep = run_sweep(points, cfg, sched, out / "sweep.jsonl", workers=args.workers, ray=args.ray,
                    progress=not args.no_progress, fresh=args.fresh, max_points=args.max_points,
                    retry_failed=args.retry_failed, batch=not args.no_batch)
    paths = write_summary(rep, cfg, sched, out, args.metric, plot=not args.no_plots)
    errors = sum(1 for r in rep.records if r.get("error"))
    how = ""
    if args.network is not None:
        alone = rep.computed - rep.batched
        how = (f"{cfg.backend}: {rep.batched} in {len(rep.batches)} compiled batch(es) of "
               f"{', '.join(map(str, rep.batches))}, {alone} one by one; " if rep.batched
               else f"{cfg.backend}: one by one; ")
    print(f"sweep of {len(points)} points: {rep.computed} computed ({how}{rep.backend}, {rep.workers} "
          f"workers, {rep.seconds:.2f} s), {rep.skipped} already done"
          + (f", {errors} failed (see 'error' in the lines; --retry-failed computes them again)"
             if errors else "")
          + f"; wrote {rep.path}, " + ", ".join(str(p) for p in paths.values()))
    return 0


def run(args) -> int:
    return args._experiment(args)
