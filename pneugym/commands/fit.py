"""``pneugym fit``: the model of a real actuator (or network) from its measured responses.

``--config FILE`` (an actuator's settings; ``--set`` on top) or ``--network FILE`` (``--set
NAME.FIELD=VALUE`` on top), one or more ``--data RUN.csv`` (docs/fit.md, the data format),
the fields to fit (``--free NAME[=LOW:HIGH]``); writes the estimate (``--json``), a plot of
data, fit and residuals (``--plot``) and the input file with the fitted values (``--save``).
The work is :mod:`pneugym.fit`'s."""

NAME = "fit"
HELP = "fit free model parameters (E, radii, c, a supply line, ...) to measured responses (CSV)"


def add_arguments(p):
    from pneugym.commands._options import add_config_options

    add_config_options(p)
    p.add_argument("--network", metavar="FILE", default=None,
                   help="fit a network description (.toml or .json) instead of an actuator; --set NAME.FIELD=VALUE "
                        "then sets a component's field")
    p.add_argument("--data", metavar="CSV", action="append", default=[],
                   help="a measured run (repeatable: several runs are fitted together); columns time_s, inlet_pa, "
                        "bladder_K_pa, tip_angle_rad, or a network's sensors and position_VALVE (docs/fit.md)")
    p.add_argument("--free", metavar="NAME[=LOW:HIGH]", action="append", default=[],
                   help="a field to fit (repeatable), e.g. actuator.youngs, actuator.r_channel=1e-5:2e-4, "
                        "env.compliance_rad_per_pa, or with --network supply_line.length; default bounds: the "
                        "initial value / 100 to x 100; positive parameters are fitted on a log scale")
    p.add_argument("--sigma", metavar="VALUE|COLUMN=VALUE", action="append", default=[],
                   help="measurement noise (one standard deviation, in the column's unit: Pa, rad, Pa m^3/s) of "
                        "every column, or of one column (repeatable); default: estimated per column")
    p.add_argument("--inlet", choices=("hold", "linear"), default="hold",
                   help="inlet_pa between samples: held until the next sample (default) or linear")
    p.add_argument("--initial-pressure", type=float, default=0.0,
                   help="the model starts at rest at this gauge pressure, Pa (default 0)")
    p.add_argument("--rtol", type=float, default=None,
                   help="solver tolerance of the fit's runs (default 1e-5)")
    p.add_argument("--fd-step", type=float, default=1e-3,
                   help="finite-difference step of the Jacobian in the fit variables (relative for log-scale "
                        "parameters; default 1e-3)")
    p.add_argument("--max-evaluations", type=int, default=200,
                   help="model evaluations the optimiser may make per fit (default 200)")
    p.add_argument("--json", metavar="FILE", default=None, help="write the estimate here (FIT.json)")
    p.add_argument("--plot", metavar="FILE", default=None, help="plot data, fit and residuals here (PNG)")
    p.add_argument("--save", metavar="FILE", default=None,
                   help="write the input file with the fitted values here (TOML; a network: .toml or .json), "
                        "usable as --config (or --network) by every command")
    s = p.add_argument_group("many fits as one sweep (resumable; docs/fit.md)")
    s.add_argument("--each", metavar="CSV", action="append", default=[],
                   help="one fit per file (repeatable): e.g. one run of each actuator of a batch")
    s.add_argument("--starts", metavar="NAME=V1,V2,...", action="append", default=[],
                   help="one fit from each starting value of a free NAME (repeatable: the values are crossed, "
                        "and crossed with --each)")
    s.add_argument("--out", metavar="DIR", default=None,
                   help="the sweep's folder: DIR/fits.jsonl (one line per finished fit; the same command again "
                        "resumes), DIR/fits.json (the table)")
    s.add_argument("--workers", type=int, default=1, help="fits in parallel, process pool (default 1)")
    s.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run the fits on Ray: local, auto or HOST:PORT (optional dependency)")
    s.add_argument("--fresh", action="store_true", help="discard the folder's earlier fits")
    s.add_argument("--retry-failed", action="store_true", help="fit again the points whose line holds an error")


def _sigma(items):
    """--sigma items as None, a number, or {column: number} (a bare number: every other column)."""
    from pneugym.errors import ParameterError, check_positive

    out, every = {}, None
    for item in items:
        key, sep, text = item.partition("=")
        try:
            value = float(text if sep else key)
        except ValueError:
            raise ParameterError(f"--sigma {item!r}: expected a number or COLUMN=NUMBER") from None
        check_positive(f"--sigma {item}", value, scalar=True)
        if sep:
            out[key.strip()] = value
        else:
            every = value
    if not out:
        return every
    return out if every is None else {"*": every, **out}


def run(args) -> int:
    import json
    from pathlib import Path

    from pneugym.commands._options import warm_up_network_solver, warm_up_solver
    from pneugym.errors import ParameterError
    from pneugym.fit import ActuatorModel, FitOptions, NetworkModel, fit, parse_free, read_experiment
    from pneugym.fit.models import DEFAULT_RTOL
    from pneugym.fit.report import parameter_table, plot
    from pneugym.outputs import atomic_output, check_suffix, prepare_output, write_text

    if args.each or args.starts or args.out is not None:
        return _run_sweep(args)
    if not args.data:
        raise ParameterError("give at least one --data RUN.csv")
    if not args.free:
        raise ParameterError("give at least one --free NAME (e.g. --free actuator.youngs)")
    if args.network is not None and args.config_file is not None:
        raise ParameterError("--config and --network exclude each other (an actuator or a network)")
    outs = {opt: prepare_output(getattr(args, opt), f"--{opt}") for opt in ("json", "plot", "save")
            if getattr(args, opt) is not None}
    if "plot" in outs:
        check_suffix(outs["plot"], "--plot")
    rtol = DEFAULT_RTOL if args.rtol is None else args.rtol
    if args.network is not None:
        model = NetworkModel.from_file(args.network, args.set_items, rtol=rtol)
        warm_up_network_solver("compiled")
    else:
        model = ActuatorModel.from_file(args.config_file, args.set_items, rtol=rtol)
        warm_up_solver("auto")
    free = [parse_free(text, model) for text in args.free]
    experiments = [read_experiment(path, model, inlet=args.inlet, initial_pressure_pa=args.initial_pressure)
                   for path in args.data]
    options = FitOptions(sigma=_sigma(args.sigma), fd_step=args.fd_step, max_evaluations=args.max_evaluations)
    res = fit(model, experiments, free, options)
    out = res.to_json()
    out["model"] = {"network" if args.network else "config": args.network or args.config_file,
                    "set": list(args.set_items), "rtol": rtol, "inlet": args.inlet,
                    "initial_pressure_pa": args.initial_pressure}
    if "json" in outs:
        write_text(outs["json"], json.dumps(out, indent=1) + "\n")
    if "plot" in outs:
        with atomic_output(outs["plot"]) as tmp:
            plot(res, tmp)
    if "save" in outs:
        write_text(outs["save"], model.saved_text(res.names, res.values, Path(outs["save"]).suffix))
    print(parameter_table(res))
    if outs:
        print("wrote " + ", ".join(str(p) for p in outs.values()))
    return 0


def _starts(items) -> dict:
    from pneugym.errors import ParameterError

    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            values = []
        if not sep or not values:
            raise ParameterError(f"--starts {item!r}: expected NAME=V1,V2,... (numbers)")
        out[name.strip()] = values
    return out


def _run_sweep(args) -> int:
    """--each / --starts: many fits as one resumable sweep (pneugym.fit.sweep)."""
    import json
    import sys
    from pathlib import Path

    from pneugym.errors import ParameterError
    from pneugym.experiments.sweep import run_sweep
    from pneugym.fit.models import DEFAULT_RTOL, ActuatorModel, NetworkModel
    from pneugym.fit.sweep import START, FitTask, sweep_points
    from pneugym.outputs import DIR, prepare_output, write_text

    if args.out is None:
        raise ParameterError("--each and --starts run many fits as a sweep: give its folder, --out DIR")
    given = [o for o in ("json", "plot", "save") if getattr(args, o) is not None]
    if given:
        raise ParameterError(f"--{', --'.join(given)}: one fit's outputs; a sweep writes DIR/fits.jsonl and "
                             f"DIR/fits.json (--out)")
    if not args.free:
        raise ParameterError("give at least one --free NAME (e.g. --free actuator.youngs)")
    out = prepare_output(args.out, "--out", DIR)
    rtol = DEFAULT_RTOL if args.rtol is None else args.rtol
    if args.network is not None:
        kind, source = "network", NetworkModel.from_file(args.network, args.set_items, rtol=rtol).data
    else:
        kind, source = "actuator", ActuatorModel.from_file(args.config_file, args.set_items, rtol=rtol).settings
    task = FitTask(kind, source, tuple(args.free), _sigma(args.sigma), args.inlet, args.initial_pressure, rtol,
                   args.fd_step, args.max_evaluations)
    names = [p.name for p in task.parameters()]
    starts = _starts(args.starts)
    for n in starts:
        if n not in names:
            raise ParameterError(f"--starts {n}: not a --free parameter ({', '.join(names)})")
    points = sweep_points(args.each, args.data, starts)
    report = run_sweep(points, task, None, out / "fits.jsonl", workers=args.workers, ray=args.ray,
                       progress=sys.stderr.isatty(), fresh=args.fresh, retry_failed=args.retry_failed)
    rows = []
    for rec in report.records:
        m = rec.get("metrics") or {}
        rows.append({"data": rec["params"]["data"],
                     "start": {k[len(START):]: v for k, v in rec["params"].items() if k.startswith(START)},
                     "parameters": {n: {"value": m.get(f"value.{n}"), "std_error": m.get(f"std_error.{n}")}
                                    for n in names},
                     "chi2_per_dof": m.get("chi2_per_dof"), "condition_number": m.get("condition_number"),
                     "warnings": m.get("warnings"), "seconds": m.get("solver_seconds"), "error": rec.get("error")})
    table = {"kind": "pneugym-fit-sweep", "task": task.to_json(), "fits": rows, "computed": report.computed,
             "skipped": report.skipped, "backend": report.backend, "workers": report.workers,
             "seconds": report.seconds}
    write_text(Path(out) / "fits.json", json.dumps(table, indent=1) + "\n")
    for row in rows:
        where = ", ".join(Path(d).name for d in row["data"])
        start = "".join(f" from {k}={v:g}" for k, v in row["start"].items())
        if row["error"]:
            print(f"{where}{start}: error: {row['error']}")
            continue
        vals = ", ".join(f"{n} = {p['value']:.6g} +- {p['std_error']:.3g}" for n, p in row["parameters"].items())
        warn = f"; {len(row['warnings'])} warning(s)" if row["warnings"] else ""
        print(f"{where}{start}: {vals}; chi2/dof {row['chi2_per_dof']:.4g}{warn}")
    print(f"{report.computed} fit(s) computed, {report.skipped} already in {out / 'fits.jsonl'} "
          f"({report.backend}, {report.seconds:.3g} s); wrote {out / 'fits.json'}")
    return 0
