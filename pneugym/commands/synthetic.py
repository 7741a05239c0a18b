"""``pneugym synthetic``: a model's response with Gaussian noise, written as a fit data file.

    pneugym synthetic --set actuator.youngs=8e6 --duration 7 --rate 100 \\
        --inlet 0:1e5,3.5:3e4 --columns bladder_0_pa,bladder_9_pa --noise 300 --seed 1 --out run.csv

``--config FILE`` or ``--network FILE`` as for ``pneugym fit``; for a network, ``--positions
VALVE=0:closed,0.1:open`` drives an action-driven valve and ``--sources SOURCE=0:0,0.1:1e5`` a
pressure source, instead of ``--inlet``. The data come from :mod:`pneugym.fit.synthetic`.
"""

NAME = "synthetic"
HELP = "write synthetic measurements (a model's response with noise) as a data file for pneugym fit"


def add_arguments(p) -> None:
    p.add_argument("--config", default=None, help="actuator settings file (TOML)")
    p.add_argument("--network", default=None, help="network description instead")
    p.add_argument("--set", dest="set_items", action="append", default=[], help="KEY=VALUE (repeatable)")
    p.add_argument("--duration", type=float, default=7.0, help="s (default 7)")
    p.add_argument("--rate", type=float, default=100.0, help="samples per second (default 100)")
    p.add_argument("--inlet", default="0:1e5", help="inlet steps TIME:PA,... (default 0:1e5)")
    p.add_argument("--positions", action="append", default=[], help="VALVE=TIME:POSITION,... (network)")
    p.add_argument("--sources", action="append", default=[], help="SOURCE=TIME:PA,... (network pressure source)")
    p.add_argument("--columns", default="bladder_0_pa", help="measured columns, comma list")
    p.add_argument("--noise", action="append", default=[], help="VALUE or COLUMN=VALUE, Pa or rad (repeatable; "
                                                                   "default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")
    p.add_argument("--out", required=True, help="the CSV to write")


def _named_steps(items, option: str) -> dict:
    from pneugym.fit.synthetic import steps

    out = {}
    for item in items:
        name, _, text = item.partition("=")
        out[name.strip()] = steps(text, option)
    return out


def run(args) -> int:
    from pneugym.errors import ParameterError
    from pneugym.fit.data import write_experiment
    from pneugym.fit.models import ActuatorModel, NetworkModel
    from pneugym.fit.synthetic import steps, synthetic, template
    from pneugym.outputs import prepare_output

    out = prepare_output(args.out, "--out")
    if args.network:
        model = NetworkModel.from_file(args.network, args.set_items)
    else:
        model = ActuatorModel.from_file(args.config, args.set_items)
    noise = {}
    for item in args.noise:
        key, sep, value = item.partition("=")
        try:
            noise[key.strip() if sep else "*"] = float(value if sep else key)
        except ValueError:
            raise ParameterError(f"--noise {item!r}: must be VALUE or COLUMN=VALUE, a number") from None
    cols = [c.strip() for c in args.columns.split(",") if c.strip()]
    for c in cols:
        model.column_kind(c)
    noise = {c: noise.get(c, noise.get("*", 0.0)) for c in cols}
    exp = template(args.duration, args.rate, cols, inlet=None if args.network else steps(args.inlet),
                   positions=_named_steps(args.positions, "--positions"),
                   sources=_named_steps(args.sources, "--sources"))
    write_experiment(out, synthetic(model, exp, noise, args.seed))
    print(f"wrote {out}")
    return 0
