"""Command-line options shared by several commands: the actuator geometry and the gas.

The defaults are the paper's Fig. 4 values held by :class:`pneugym.fluid.BladderActuator`
and :class:`pneugym.fluid.Gas`; they are written out here so that ``--help`` needs no
import of the solver, and ``tests/test_cli.py`` checks that they agree.
"""

import sys
import threading

ACTUATOR_DEFAULTS = dict(length=0.10, bladders=10, r_channel=50e-6, r_bladder=1e-3, wall=5e-6,
                         youngs=10e6, viscosity=18.5e-6, p_atm=1e5, channel_fraction=0.5)
#: seconds the solver's warm-up may take before the command says it is compiling
COMPILE_NOTICE_AFTER_S = 1.0


#: actuator flag (argparse dest) -> BladderActuator field; --wall sets both walls
ACTUATOR_FLAGS = {"length": "length", "bladders": "n_bladders", "r_channel": "r_channel",
                  "r_bladder": "r_bladder", "channel_fraction": "channel_fraction", "youngs": "youngs",
                  "wall": ("w_channel", "w_bladder"), "wall_channel": "w_channel",
                  "wall_bladder": "w_bladder"}
#: gas flag -> Gas field
GAS_FLAGS = {"viscosity": "viscosity", "p_atm": "p_atm"}


def add_actuator_options(p, wall_help="wall thickness of channels and bladders, m (default 5e-6)"):
    """--model, the actuator and gas flags, --config FILE and --set KEY=VALUE.

    The flags default to None: a given flag wins over ``--set``, which wins over the
    ``--config`` file, which wins over the Fig. 4 defaults (:func:`actuator_and_gas`)."""
    d = ACTUATOR_DEFAULTS
    p.add_argument("--model", default=None,
                   help="resolved (Eq. 11/17) or longwave (Eq. 20); default: env.fluid_model of "
                        "--config/--set, else resolved")
    p.add_argument("--bladders", type=int, default=None,
                   help=f"number of bladders N (default {d['bladders']})")
    p.add_argument("--length", type=float, default=None,
                   help=f"actuator length L, m (default {d['length']:g})")
    p.add_argument("--r-channel", type=float, default=None,
                   help=f"connecting-channel radius r_1, m (default {d['r_channel']:g})")
    p.add_argument("--r-bladder", type=float, default=None,
                   help=f"bladder radius r_2, m (default {d['r_bladder']:g})")
    p.add_argument("--wall", type=float, default=None, help=wall_help)
    p.add_argument("--wall-channel", type=float, default=None,
                   help="wall thickness of the connecting channels w_1, m (default: --wall)")
    p.add_argument("--wall-bladder", type=float, default=None,
                   help="wall thickness of the bladders w_2, m (default: --wall)")
    p.add_argument("--channel-fraction", type=float, default=None,
                   help="length of a connecting channel over the cell length, l_1 / (L/N), in (0, 1) "
                        f"(default {d['channel_fraction']:g})")
    p.add_argument("--youngs", type=float, default=None,
                   help=f"Young's modulus E, Pa (default {d['youngs']:g})")
    p.add_argument("--viscosity", type=float, default=None,
                   help=f"gas viscosity mu, Pa s (default {d['viscosity']:g})")
    p.add_argument("--p-atm", type=float, default=None,
                   help=f"atmospheric pressure, Pa absolute (default {d['p_atm']:g})")
    add_config_options(p)


def actuator_and_gas(args):
    """(BladderActuator, Gas) of ``--config``, ``--set`` and the flags given (in rising order
    of precedence); whatever none of them sets keeps its Fig. 4 default."""
    from pneugym.envs.settings import actuator_from_dict, gas_from_dict

    settings = cli_settings(args)
    tables = {"actuator": dict(settings.get("actuator", {})), "gas": dict(settings.get("gas", {}))}
    for section, flags in (("actuator", ACTUATOR_FLAGS), ("gas", GAS_FLAGS)):
        for flag, fields in flags.items():  # --wall before --wall-channel/--wall-bladder
            value = getattr(args, flag)
            if value is not None:
                for name in (fields,) if isinstance(fields, str) else fields:
                    tables[section][name] = value
    return (actuator_from_dict(tables["actuator"], "--config/--set/flags"),
            gas_from_dict(tables["gas"], "--config/--set/flags"))


def add_grid_options(p):
    """--cells-per-channel, --cells-per-bladder, --longwave-cells, --backend."""
    p.add_argument("--cells-per-channel", type=int, default=None,
                   help="resolved model: cells per connecting channel (default: env.cells_per_channel of "
                        "--config/--set, else 4)")
    p.add_argument("--cells-per-bladder", type=int, default=1, help="resolved model: cells per bladder (default 1)")
    p.add_argument("--longwave-cells", type=int, default=None,
                   help="long-wave model: number of cells (default max(40, 4N))")
    p.add_argument("--backend", default="auto",
                   help="auto, numba or reference (default auto); with --network: compiled (the default; "
                        "auto and numba mean it) or reference")


def add_config_options(p, config_flag: str = "--config") -> None:
    """``--config FILE`` (a TOML file of [actuator], [gas], [env] tables) and repeatable
    ``--set KEY=VALUE`` (``actuator.n_bladders=6``; a bare KEY is an [env] field)."""
    p.add_argument(config_flag, dest="config_file", default=None, metavar="FILE",
                   help="TOML file with [actuator], [gas] and [env] tables (docs/configuration.md; "
                        "example: models/fig4_actuator.toml)")
    p.add_argument("--set", dest="set_items", action="append", default=[], metavar="KEY=VALUE",
                   help="override one setting (repeatable), e.g. --set actuator.n_bladders=6 "
                        "--set env.p_max_pa=2e5; a bare KEY is an [env] field (--set rtol=1e-4)")


def cli_settings(args) -> dict:
    """The settings of ``--config`` with the ``--set`` items on top (checked names)."""
    from pneugym.envs.settings import settings_from_cli

    return settings_from_cli(args.config_file, args.set_items)


#: The [env] fields of a configuration file that a one-actuator fluid command takes, each
#: with the flag (argparse dest) it fills when the flag is not given.
SOLVER_ENV_FIELDS = {"fluid_model": "model", "rtol": "rtol", "cells_per_channel": "cells_per_channel"}


def fill_from_settings(args, fields: dict, defaults: dict, command: str) -> dict:
    """Give each flag of ``fields`` ({[env] field: argparse dest}) that the command line left
    out (None) its value from ``--config``/``--set``, else from ``defaults`` ({dest: value});
    a field whose dest is None is taken, but read by the caller (it needs a conversion).

    A ``--set`` of an [env] or [arm] field that ``command`` does not take is refused by name
    (it would be ignored); a configuration file's other [env] fields are the envs' and are
    left alone. Returns the [env] table, for the fields the caller reads itself."""
    from pneugym.envs.settings import apply_overrides
    from pneugym.errors import ParameterError

    touched = apply_overrides({}, args.set_items)
    unused = [f"env.{name}" for name in touched.get("env", {}) if name not in fields]
    unused += [f"arm.{name}" for name in touched.get("arm", {})]
    if unused:
        takes = ", ".join(f"env.{name}" for name in fields)
        raise ParameterError(f"--set {', '.join(unused)}: {command} does not use "
                             f"{'this setting' if len(unused) == 1 else 'these settings'}; it takes "
                             f"the [actuator] and [gas] fields and {takes}")
    env = cli_settings(args).get("env", {})
    for name, dest in fields.items():
        if dest is not None and getattr(args, dest) is None:
            setattr(args, dest, env.get(name, defaults[dest]))
    return env


def _compile_with_notice(warm_up, message: str) -> None:
    """Run ``warm_up`` (compile, or load from numba's cache), printing ``message`` on
    stderr once if it takes longer than :data:`COMPILE_NOTICE_AFTER_S`."""
    notice = threading.Timer(COMPILE_NOTICE_AFTER_S, lambda: print(message, file=sys.stderr, flush=True))
    notice.daemon = True
    notice.start()
    try:
        warm_up()
    finally:
        notice.cancel()


def warm_up_solver(backend: str) -> None:
    """Compile (or load from numba's cache) the solver kernel before a timed run, and say so
    on stderr, once, when that takes long: the first run compiles for ~20 s."""
    if backend == "reference":
        return
    try:
        from pneugym.fluid._kernel import warm_up
    except ImportError:  # no numba: the reference backend runs, nothing to compile
        return
    _compile_with_notice(warm_up, "compiling the solver (first run only, ~20 s)...")


def warm_up_network_solver(backend: str) -> None:
    """Compile (or load from numba's cache) the network kernel before a timed run, saying so
    on stderr when that takes long (the first run compiles for about a minute)."""
    if backend != "compiled":
        return
    from pneugym.network.batched import warm_up

    _compile_with_notice(warm_up, "compiling the network solver (first run only, about a minute)...")
