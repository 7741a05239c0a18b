"""Benchmarks and stress runs behind ``pneugym bench ...``: each writes JSON and a plot, and
measures its peer in the same run on the same problem."""
