"""Learning curves from the training logs (monitor.csv and eval.csv of each run).

    python train/plot_curve.py --run train/runs/bendreach_ppo --run train/runs/bendreach_sac \
        --baselines train/results/bendreach.json --out docs/training_curve.png
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np


def read_monitor(path: Path):
    rows = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    data = list(csv.DictReader(rows))
    r = np.array([float(d["r"]) for d in data])
    t = np.array([float(d["t"]) for d in data])
    length = np.array([float(d["l"]) for d in data])
    return np.cumsum(length), r, t


def read_eval(path: Path):
    data = list(csv.DictReader(path.read_text().splitlines()))
    return {k: np.array([float(d[k]) for d in data]) for k in data[0]}


def smooth(y, n):
    n = max(1, min(n, len(y)))
    return np.convolve(y, np.ones(n) / n, mode="valid")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--run", action="append", required=True)
    parser.add_argument("--baselines", default=None, help="evaluate.py JSON of the baselines")
    parser.add_argument("--out", default="docs/training_curve.png")
    args = parser.parse_args(argv)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    for j, run in enumerate(args.run):
        run = Path(run)
        c, name = f"C{j}", run.name
        steps, r, _ = read_monitor(run / "monitor.csv")
        if len(r) > 1:
            k = max(1, len(r) // 100)
            ax1.plot(steps[k - 1:], smooth(r, k), color=c, alpha=0.45, lw=1,
                     label=f"{name}: training episodes (moving mean of {k})")
        if (run / "eval.csv").is_file():
            ev = read_eval(run / "eval.csv")
            ax1.plot(ev["timesteps"], ev["return_mean"], color=c, lw=2, marker=".",
                     label=f"{name}: deterministic eval")
            ax2.plot(ev["timesteps"], ev["settle_time_median_capped_s"], color=c, lw=2, marker=".",
                     label=name)
    if args.baselines:
        base = json.loads(Path(args.baselines).read_text())["policies"]
        for j, name in enumerate(("static", "bangbang", "pid")):
            if name in base:
                ls = (":", "--", "-.")[j]
                ax1.axhline(base[name]["return_mean"], color="k", ls=ls, lw=1, label=f"{name} baseline")
                ax2.axhline(base[name]["settle_time_median_capped_s"], color="k", ls=ls, lw=1,
                            label=f"{name} baseline")
    ax1.set_xlabel("environment steps")
    ax1.set_ylabel("episode return")
    ax1.set_ylim(bottom=max(ax1.get_ylim()[0], -12))
    ax1.legend(fontsize=7)
    ax2.set_xlabel("environment steps")
    ax2.set_ylabel("median settle time (s), 2 % L band")
    ax2.legend(fontsize=7)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.suptitle("BendReach-v0 training (eval: 32 fixed episodes, seeds 100000..; baselines: 100 "
                 "episodes, seeds 0..99)", fontsize=9)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
