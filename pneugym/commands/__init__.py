"""Subcommands of the ``pneugym`` command, one module each (see :mod:`pneugym.commands._main`;
the entry point is :mod:`pneugym.cli`)."""
