"""The report kit, kept under its old name: it is :mod:`pneugym.report` (a low utility, so the
layers below the benchmarks can plot with it too)."""

from pneugym.report import figure, markdown_table, pyplot, save_figure, text_table

__all__ = ["figure", "markdown_table", "pyplot", "save_figure", "text_table"]
