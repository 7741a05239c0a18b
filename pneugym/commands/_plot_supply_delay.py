"""The options of the supply-line delay figure (docs/network.md, "Supply-line delay"; private:
not a ``pneugym`` subcommand)::

    python -m pneugym.commands._plot_supply_delay docs/network_supply_delay.png [--json FILE]
        [--backend compiled|reference]

The work is :func:`pneugym.experiments.plot_supply_delay.run`.
"""

from __future__ import annotations

import argparse


def main(argv=None) -> int:
    from pneugym.experiments import plot_supply_delay

    p = argparse.ArgumentParser(description=(plot_supply_delay.__doc__ or "").split("::")[0])
    p.add_argument("out", help="the figure (e.g. docs/network_supply_delay.png)")
    p.add_argument("--json", default=None, help="also write the measured numbers here")
    p.add_argument("--backend", default="compiled", choices=("compiled", "reference"),
                   help="network stepper (default compiled: the ten tube runs as one batch)")
    args = p.parse_args(argv)
    plot_supply_delay.run(args.out, args.json, args.backend)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
