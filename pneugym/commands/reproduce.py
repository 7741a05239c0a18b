"""``pneugym reproduce FIG --out DIR``: recompute one of the paper's figures (or ``all``).

Writes ``FIG.json`` (the numbers, with the paper's statement beside them) and ``FIG.png``;
see :mod:`pneugym.experiments.reproduce` and ``docs/paper.md``.
"""

NAME = "reproduce"
HELP = "reproduce a figure of the paper (fig4, fig5, fig7, fig8, fig10, fig11 or all) as JSON + PNG"


def add_arguments(parser) -> None:
    parser.add_argument("figure", metavar="FIG",
                        help="fig4, fig5, fig7, fig8, fig10, fig11, or all")
    parser.add_argument("--out", default="out/paper", help="output folder (default out/paper)")
    parser.add_argument("--quick", action="store_true",
                        help="fewer times, points and cells (same keys and shapes; for tests)")
    parser.add_argument("--no-plot", action="store_true", help="write the JSON only")


def run(args) -> int:
    from pneugym.errors import ParameterError
    from pneugym.experiments.reproduce import FIGURES, headline, reproduce
    from pneugym.outputs import prepare_output

    figs = FIGURES if args.figure == "all" else (args.figure,)
    for fig in figs:
        if fig not in FIGURES:
            raise ParameterError(f"FIG must be one of {', '.join(FIGURES)} or all, got {fig!r}")
    out = prepare_output(args.out, "--out", kind="dir")
    for fig in figs:
        res = reproduce(fig, out, quick=args.quick, plot=not args.no_plot)
        wrote = ", ".join(str(res[k]) for k in ("json", "png") if k in res)
        print(f"{fig} ({res['seconds']:.1f} s): {headline(fig, res['data'])}; wrote {wrote}")
    return 0
