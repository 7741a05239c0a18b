"""The ``pneugym`` command's parser and loop (private; the entry point is :func:`pneugym.cli.main`).
Each subcommand is a module in :mod:`pneugym.commands` that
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


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser that never takes an abbreviation of a long option (``--out`` is
    not ``--outlet``); subcommand parsers inherit the class, so the rule holds everywhere."""

    def __init__(self, *args, **kwargs):
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    from pneugym import __version__

    parser = _Parser(
        prog="pneugym",
        description="Viscous-compressible gas in miniaturized pneumatic soft actuators: "
        "fluid simulation, Gymnasium rollouts, experiments, paper figures and benchmarks.",
    )
    parser.add_argument("--version", action="version", version=f"pneugym {__version__}")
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


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line on stderr (no source line, no file name)."""
    print(f"pneugym: warning: {message}", file=sys.stderr if file is None else file)


def _os_error_text(exc: OSError) -> str:
    """'cannot write PATH: reason' for an OSError (disk full, permissions, ...)."""
    names = [n for n in (exc.filename, exc.filename2) if n is not None]
    where = " -> ".join(str(n) for n in names) if names else "a file"
    return f"{where}: {exc.strerror or exc}"


def main(argv: list[str] | None = None) -> int:
    import warnings

    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    shown = warnings.showwarning
    warnings.showwarning = _one_line_warning
    try:
        return int(args._run(args) or 0)
    except (PneugymError, ValueError) as exc:
        # Bad input, or a run stopped on purpose: one line, no traceback. An error that
        # stands for a stop by a signal carries its own exit status.
        print(f"pneugym {args.command}: error: {exc}", file=sys.stderr)
        return int(getattr(exc, "exit_status", 2))
    except OSError as exc:
        # A file that could not be written or read (disk full, permissions): name it.
        print(f"pneugym {args.command}: error: {_os_error_text(exc)}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"pneugym {args.command}: error: out of memory; ask for fewer samples, cells or "
              f"points", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = shown
