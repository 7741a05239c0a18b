"""``pneugym bench fluid|env|stress``: benchmarks that write JSON and a plot and measure their
peer (scipy's solve_ivp, Gymnasium's MuJoCo envs) in the same run on the same problem.

The work lives in :mod:`pneugym.bench.fluid`, :mod:`pneugym.bench.env` and
:mod:`pneugym.bench.stress` (each importable); this module only parses arguments (the
stress options are :mod:`pneugym.commands._bench_stress`'s).
"""

from __future__ import annotations

NAME = "bench"
HELP = "benchmarks: fluid stepper vs scipy, env steps/s vs Gymnasium MuJoCo envs, stress runs, fit time"


def _common(p, what: str) -> None:
    p.add_argument("--json", metavar="FILE", default=f"bench_{what}.json",
                   help=f"write every measured point here (default bench_{what}.json)")
    p.add_argument("--plot", metavar="FILE", default=f"bench_{what}.png",
                   help=f"write the plot here, PNG (default bench_{what}.png)")
    p.add_argument("--no-plot", action="store_true", help="write no plot")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", dest="size", action="store_const", const="quick",
                      help="a smaller sweep (minutes under load) for smoke runs")
    size.add_argument("--size", dest="size", choices=("tiny", "quick", "full"),
                      help="sweep size: tiny (seconds, used by the tests), quick, full (default)")
    p.set_defaults(size="full")
    p.add_argument("--markdown", metavar="FILE", default=None,
                   help="also write the tables (as in docs/benchmarks.md) here")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no tqdm progress bars")


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="bench", metavar="BENCH")
    sub.required = True
    fl = sub.add_parser("fluid", help="wall time vs error: stepper vs scipy BDF/Radau/LSODA, "
                        "control loop, cost vs cells",
                        description="Fluid stepper vs scipy solve_ivp on the same discretisation "
                        "(Fig. 4 problems, a smooth ramp, a 200-step control loop, cost vs cells).")
    _common(fl, "fluid")
    fl.set_defaults(_bench=_run_fluid)
    en = sub.add_parser("env", help="env steps/s (single and vector) vs Reacher-v5 and "
                        "InvertedPendulum-v5, memory, cost vs bladders, profile, fluid error vs cost",
                        description="Steps/s of PneuGym/BendReach-v0 and ValveReach-v0 against "
                        "Gymnasium's Reacher-v5 and InvertedPendulum-v5 in the same run, and the "
                        "envs' fluid error against its cost (both models, tolerances, grids).")
    _common(en, "env")
    en.set_defaults(_bench=_run_env)
    fi = sub.add_parser("fit", help="seconds per fit: 2 parameters from a 7 s run at 100 Hz, and the time "
                        "against free parameters and experiments",
                        description="Wall time of pneugym fit on synthetic data of the Fig. 4 actuator: the "
                        "headline case, then 1-5 free parameters and 1-4 experiments.")
    _common(fi, "fit")
    fi.set_defaults(_bench=_run_fit)
    from pneugym.commands import _bench_stress as stress

    st = sub.add_parser("stress", help=stress.HELP, description=stress.DESCRIPTION)
    stress.add_arguments(st)
    st.set_defaults(_bench=stress.run)


def run(args) -> int:
    return int(args._bench(args) or 0)


def _outputs(args) -> dict:
    """{kind: Path} of the files this benchmark will write, checked before it runs."""
    from pneugym.outputs import check_suffix, prepare_output

    outs = {"json": prepare_output(args.json, "--json")}
    if not args.no_plot:
        outs["plot"] = check_suffix(prepare_output(args.plot, "--plot"), "--plot")
    if args.markdown is not None:
        outs["markdown"] = prepare_output(args.markdown, "--markdown")
    return outs


def _finish(results, summary_text, outs, module) -> int:
    from pneugym.bench._timing import write_json
    from pneugym.outputs import atomic_output, write_text

    with atomic_output(outs["json"]) as tmp:
        write_json(tmp, results)
    if "plot" in outs:
        with atomic_output(outs["plot"]) as tmp:
            module.plot(results, tmp)
    if "markdown" in outs:
        write_text(outs["markdown"], module.markdown(results) + "\n")
    print(summary_text)
    if results.get("size") != "full":
        print(f"(size {results.get('size')}: fewer steps and rounds than the full run, so its ratios "
              f"are noisier and not the figures of docs/benchmarks.md, which come from the full size)")
    print("wrote " + ", ".join(str(p) for p in outs.values()))
    return 0


def _run_fluid(args) -> int:
    outs = _outputs(args)
    from pneugym.bench import fluid

    res = fluid.measure(args.size, progress=args.progress)
    return _finish(res, fluid.summary(res), outs, fluid)


def _run_env(args) -> int:
    outs = _outputs(args)
    from pneugym.bench import env

    res = env.measure(args.size, progress=args.progress)
    return _finish(res, env.summary(res), outs, env)


def _run_fit(args) -> int:
    outs = _outputs(args)
    import sys

    from pneugym.bench._timing import machine_info
    from pneugym.commands._options import warm_up_solver
    from pneugym.fit import bench

    warm_up_solver("auto")
    say = (lambda text: print(f"bench fit: {text}", file=sys.stderr, flush=True)) if args.progress else None
    res = bench.measure(args.size, progress=say)
    res["machine"] = machine_info()
    return _finish(res, bench.summary(res), outs, bench)
