"""Paired comparison of policies evaluated on the same seeded episodes.

    python train/compare.py train/results/arm_eval.json --reference arm_ppo
    python train/compare.py a.json b.json --reference track_sac --markdown out.md

Reads the JSON files of ``train/evaluate.py`` (same env, same seeds: refused otherwise)
and prints, per policy, the mean return with its 95 % interval, the mean tracking error
and settle numbers, and against ``--reference`` the paired difference per seed (reference
minus other: mean +- 1.96 s / sqrt(n)), its median, how many episodes the reference wins
and the verdict: the reference *beats* the other only where the paired 95 % interval
excludes zero and it wins most episodes, *loses* in the mirror case, and *ties* otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np


def load(paths) -> dict:
    """{policy: summary} of every file; ParameterError-like SystemExit on mismatched seeds."""
    policies, seeds = {}, None
    for path in paths:
        try:
            with open(path) as f:
                data = json.load(f)
            items = data["policies"].items()
        except OSError as exc:
            raise SystemExit(f"compare: {path}: cannot read it ({exc.strerror})") from None
        except (ValueError, KeyError, TypeError, AttributeError):
            raise SystemExit(f"compare: {path}: not a train/evaluate.py JSON file (no 'policies' table)") from None
        for name, summary in items:
            s = [e["seed"] for e in summary["per_episode"]]
            if seeds is None:
                seeds = s
            elif s != seeds:
                raise SystemExit(f"compare: {path}: policy {name!r} ran other seeds than the first")
            policies[name] = summary
    return policies


def paired(ref: dict, other: dict) -> tuple[float, float, int, int]:
    """(mean difference ref - other, its 95 % half-width, ref wins, episodes)."""
    a = np.array([e["return"] for e in ref["per_episode"]])
    b = np.array([e["return"] for e in other["per_episode"]])
    d = a - b
    ci = 1.96 * d.std(ddof=1) / math.sqrt(d.size) if d.size > 1 else math.inf
    return float(d.mean()), float(ci), int((d > 0).sum()), int(d.size)


def median_difference(ref: dict, other: dict) -> float:
    """The median over seeds of ref's return minus other's."""
    a = np.array([e["return"] for e in ref["per_episode"]])
    b = np.array([e["return"] for e in other["per_episode"]])
    return float(np.median(a - b))


def verdict(mean: float, ci: float, wins: int, n: int) -> str:
    """"beats" (interval above zero and most episodes won), "loses to" (the mirror), or
    "ties": the rule of :func:`pneugym.experiments.benchmark_report.verdict` (one rule for
    this table and docs/benchmark.md's)."""
    from pneugym.experiments.benchmark_report import verdict as rule

    v = rule(mean, ci, wins, n)
    return "loses to" if v == "loses" else v


def table(policies: dict, reference: str | None) -> str:
    head = ("| policy | mean return ± 95 % CI | tracking error (L) | final distance (L) | "
            "unsettled | compute (ms/step) |")
    if reference:
        head += (f" {reference} − policy (paired ± 95 % CI) | median | {reference} better in | "
                 f"{reference} ... policy |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for name, s in policies.items():
        ms = s.get("compute_ms_per_step")
        row = (f"| {name} | {s['return_mean']:.3f} ± {s['return_ci95']:.3f} | {s['tracking_error_mean']:.4f} | "
               f"{s['final_distance_mean']:.4f} | {s['unsettled_fraction']:.0%} | "
               f"{'-' if ms is None else f'{ms:.1f}'} |")
        if reference:
            if name == reference:
                row += " - | - | - | - |"
            else:
                m, ci, wins, n = paired(policies[reference], s)
                med = median_difference(policies[reference], s)
                row += f" {m:+.3f} ± {ci:.3f} | {med:+.3f} | {wins} / {n} | {verdict(m, ci, wins, n)} |"
        lines.append(row)
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", help="train/evaluate.py JSON files")
    parser.add_argument("--reference", default=None, help="the policy compared with every other")
    parser.add_argument("--markdown", default=None, metavar="FILE", help="also write the table here")
    args = parser.parse_args(argv)
    policies = load(args.files)
    if args.reference is not None and args.reference not in policies:
        raise SystemExit(f"compare: --reference {args.reference!r} is none of {', '.join(policies)}")
    text = table(policies, args.reference)
    print(text)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
