"""The report kit of the benchmarks, experiments and plots: markdown tables and matplotlib figures.

A low utility (it needs only :mod:`pneugym.outputs`), so every layer that writes a table or
a figure -- the network plots, the experiments, the benchmarks -- uses this one.

* :func:`markdown_table` -- a GitHub markdown table from a header and rows;
* :func:`text_table` -- the same as aligned plain text (for a terminal);
* :func:`pyplot` -- matplotlib.pyplot on the Agg backend (no display needed);
* :func:`figure` -- a new figure and its axes (``plt.subplots``);
* :func:`save_figure` -- write a figure atomically (an interrupted or failed save leaves no
  half file; the format follows the suffix) and close it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

from pneugym.outputs import atomic_output


def markdown_table(header: Sequence, rows: Iterable[Sequence]) -> str:
    """``| a | b |`` lines: the header, the ``|---|`` rule and one line per row (cells by str;
    a ``|`` inside a cell is escaped, so ``|x|`` stays one cell)."""
    def line(cells):
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(header), "|" + "---|" * len(header)] + [line(r) for r in rows])


def text_table(header: Sequence, rows: Iterable[Sequence]) -> str:
    """Aligned plain-text table: the first column left-justified, the others right-justified,
    two spaces apart (cells by str)."""
    table = [[str(c) for c in header]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in table) for i in range(len(table[0]))]
    return "\n".join("  ".join(c.rjust(widths[i]) if i else c.ljust(widths[i]) for i, c in enumerate(r))
                     for r in table)


def pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def figure(nrows: int = 1, ncols: int = 1, **kwargs):
    """``(fig, axes)`` of ``plt.subplots(nrows, ncols, **kwargs)`` on the Agg backend
    (``figsize`` in inches, ``squeeze``, ``sharex``, ``gridspec_kw``, ... as there)."""
    return pyplot().subplots(nrows, ncols, **kwargs)


def save_figure(fig, path, *, dpi: float = 100, tight: bool = False) -> Path:
    """Save ``fig`` to ``path`` atomically (``tight``: ``fig.tight_layout()`` first), close it,
    and return ``path``."""
    if tight:
        fig.tight_layout()
    path = Path(path)
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        pyplot().close(fig)
    return path


__all__ = ["figure", "markdown_table", "pyplot", "save_figure", "text_table"]
