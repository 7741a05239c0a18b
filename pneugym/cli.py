"""The ``pneugym`` command (the console script ``pneugym = pneugym.cli:main``).

The parser and the subcommands are :mod:`pneugym.commands` (argparse lives only there);
this is the top layer, the entry point.
"""

from __future__ import annotations

import sys

from pneugym.commands._main import build_parser, main

__all__ = ["build_parser", "main"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
