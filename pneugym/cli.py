"""The ``pneugym`` command. Each subcommand is a module in :mod:`pneugym.commands` that
defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; modules are
found automatically, so adding a command never touches this file. Command modules import
their heavy dependencies inside ``run`` so that ``pneugym --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import sys

import pneugym.commands as _commands
from pneugym.errors import PneugymError


def _command_modules():
    for info in sorted(pkgutil.iter_modules(_commands.__path__), key=lambda i: i.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"pneugym.commands.{info.name}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pneugym",
        description="Viscous-compressible gas in miniaturized pneumatic soft actuators: "
        "fluid simulation, Gymnasium rollouts, experiments, paper figures and benchmarks.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in _command_modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _join_negative_values(argv: list[str]) -> list[str]:
    """argparse takes '--p-in -1e4' for two options; pass it as '--p-in=-1e4'."""
    out: list[str] = []
    for tok in argv:
        if out and _NEGATIVE_NUMBER.match(tok) and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={tok}"
        else:
            out.append(tok)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    try:
        return int(args._run(args) or 0)
    except (PneugymError, ValueError) as exc:
        # Bad input: one line naming the parameter, no traceback.
        print(f"pneugym {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
