"""``pneugym bench stress``: the options of the stress runs (pneugym.bench.stress does the work).

Registered by :mod:`pneugym.commands.bench` as its ``stress`` subcommand (private: not a
top-level command). Nothing here imports
the fluid layer: numba loads only when the run starts.
"""

from __future__ import annotations

import sys

HELP = "stress runs: every invariant of the fluid stepper over random cases, long runs, env rollouts"
DESCRIPTION = ("Numerical stability stress runs of the fluid stepper and the environments: "
               "random cases over the whole parameter space, 1e5-step runs and environment rollouts, "
               "each checked after every step (pneugym.testing.check_stepper; docs/stress.md).")


def add_arguments(parser) -> None:
    parser.add_argument("--cases", type=int, default=150,
                        help="random fluid cases over the whole parameter space (default 150)")
    parser.add_argument("--steps", type=int, default=20,
                        help="control steps per random case (default 20)")
    parser.add_argument("--long-cases", type=int, default=3,
                        help="long runs (small grids, random inlet actions held 1-200 steps; "
                             "from 2 on, the last is the through-flow run: 1 mm channels, 1 bar "
                             "to a far end held at 0; default 3)")
    parser.add_argument("--long-steps", type=int, default=100_000,
                        help="control steps per long run (default 100000)")
    parser.add_argument("--env-steps", type=int, default=10_000,
                        help="steps per environment scenario (each of pneugym.bench.stress.ENV_SCENARIOS; "
                             "default 10000, at most 100000; 0 skips the environments)")
    parser.add_argument("--networks", type=int, default=20,
                        help="random pneumatic networks (up to 8 actuators, tubes of 1 cm - 2 m, scheduled "
                             "valves, orifices, check valves, tanks; --steps control steps each; default 20, "
                             "0 skips them)")
    parser.add_argument("--max-cells", type=int, default=2000,
                        help="largest grid of a random case (default 2000)")
    parser.add_argument("--max-work", type=int, default=30_000,
                        help="stop a random case after this many internal solver steps "
                             "(default 30000; 2000 cells at rtol 1e-6 take 1e5 per control step)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--json", metavar="FILE", help="write the summary, every violation "
                                                       "and the failing cases here")
    parser.add_argument("--markdown", metavar="FILE",
                        help="also write the report as markdown (e.g. docs/stress.md)")


def run(args) -> int:
    """Run :func:`pneugym.bench.stress.run`; 1 with a message when it cannot be imported."""
    try:
        from pneugym.bench import stress
    except ImportError as exc:
        print("pneugym bench stress: the stress benchmark is not available: pneugym.bench.stress "
              f"could not be imported ({exc}).", file=sys.stderr)
        return 1
    return int(stress.run(args) or 0)
