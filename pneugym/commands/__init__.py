"""Subcommands of the ``pneugym`` command, one module each (see :mod:`pneugym.cli`)."""
