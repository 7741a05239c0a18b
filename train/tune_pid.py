"""Grid search of the "pid" baseline's gains on tuning seeds disjoint from evaluation.

Superseded for the shipped gains by the continuous protocol of ``pneugym baselines tune``
(pneugym.control.tuning, docs/benchmark.md); kept for the ArmReach gains, which the
protocol does not cover yet, and to redo the earlier grids.

    python train/tune_pid.py --env PneuGym/BendReach-v0 --episodes 30 --seed 5000 \
        --json train/results/pid_tuning_bend.json
    python train/tune_pid.py --env PneuGym/Track-v0 --episodes 30 --seed 5000 \
        --json train/results/pid_tuning_track.json

On Track the controller is pneugym.control.PIDFeedForward and the grid also searches the
feed-forward's lead time (pneugym.control.pid.GRID; --kp/--ki/--kd/--lead override it). On
BendReachUncertain it is PIDFeedForward with the nominal-c feed-forward; on ArmReach
pneugym.control.arm.ArmPID (one gain set for every segment, pneugym.control.arm.ARM_GRID).

    python train/tune_pid.py --env PneuGym/ArmReach-v0 --json train/results/pid_tuning_arm.json

Objective: the mean return (the task's own criterion) over the tuning episodes; the median
settle time is reported beside it. Evaluation uses seeds 0..99, tuning 5000.. by default.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pneugym.seeds import TUNING  # noqa: E402

GRID = {"kp": (1.0, 2.0, 4.0, 8.0, 16.0, 32.0), "ki": (0.0, 1.0, 4.0), "kd": (0.0, 0.05, 0.2)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--env", default="PneuGym/BendReach-v0")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=TUNING.start)
    parser.add_argument("--json", default=None)
    for k, values in GRID.items():
        parser.add_argument(f"--{k}", type=float, nargs="+", default=list(values))
    parser.add_argument("--lead", type=float, nargs="+", default=None, help="Track: lead times (s)")
    parser.add_argument("--inverse", default="target_pressure", choices=("target_pressure", "ik"),
                        help="ArmReach: the set point from the target's pressures or from its position")
    args = parser.parse_args(argv)
    grid = {k: tuple(getattr(args, k)) for k in GRID}
    import gymnasium as gym

    if args.env in ("PneuGym/Track-v0", "PneuGym/BendReachUncertain-v0"):
        return tune_track(args, argv or sys.argv[1:])
    if args.env == "PneuGym/ArmReach-v0":
        return tune_arm(args, argv or sys.argv[1:])
    from evaluate import run_episodes, summarize

    import pneugym.envs  # noqa: F401
    from pneugym.control.pid import PIDPolicy

    env = gym.make(args.env)
    rows = []
    for kp, ki, kd in itertools.product(grid["kp"], grid["ki"], grid["kd"]):
        recs = run_episodes(env, PIDPolicy(env, (kp, ki, kd)), args.episodes, args.seed)
        s = summarize(recs, 6.0)
        rows.append({"kp": kp, "ki": ki, "kd": kd, "return_mean": s["return_mean"],
                     "settle_time_median_s": s["settle_time_median_s"],
                     "unsettled_fraction": s["unsettled_fraction"],
                     "final_distance_mean": s["final_distance_mean"]})
        print(json.dumps(rows[-1]), flush=True)
    best = max(rows, key=lambda r: r["return_mean"])
    print("best:", json.dumps(best))
    _write(args, grid, best, rows)
    return 0


def tune_track(args, argv) -> int:
    """Track and BendReachUncertain: pneugym.control.pid.tune (PIDFeedForward; nominal c
    where the env randomises it) over its grid (or the options given)."""
    import gymnasium as gym

    import pneugym.envs  # noqa: F401
    from pneugym.control.pid import GRID as TRACK_GRID
    from pneugym.control.pid import tune

    given = {k for k in ("kp", "ki", "kd", "lead") if any(a.startswith(f"--{k}") for a in argv)}
    grid = {k: tuple(getattr(args, k)) if k in given else TRACK_GRID[k] for k in TRACK_GRID}
    env = gym.make(args.env)
    best, rows = tune(env, args.episodes, args.seed, grid, log=lambda r: print(json.dumps(r), flush=True))
    env.close()
    print("best:", json.dumps(best))
    _write(args, grid, best, rows)
    return 0


def tune_arm(args, argv) -> int:
    """ArmReach: pneugym.control.arm.tune_arm (one gain set for every segment)."""
    import gymnasium as gym

    import pneugym.envs  # noqa: F401
    from pneugym.control.arm import ARM_GRID
    from pneugym.control.arm import tune_arm as search

    given = {k for k in ("kp", "ki", "kd") if any(a.startswith(f"--{k}") for a in argv)}
    grid = {k: tuple(getattr(args, k)) if k in given else ARM_GRID[k] for k in ARM_GRID}
    env = gym.make(args.env)
    best, rows = search(env, args.episodes, args.seed, grid, log=lambda r: print(json.dumps(r), flush=True),
                        inverse=args.inverse)
    env.close()
    print("best:", json.dumps(best))
    _write(args, grid, best, rows)
    return 0


def _write(args, grid, best, rows) -> None:
    """The tuning run as JSON (--json), if asked for."""
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"env": args.env, "episodes": args.episodes,
                                               "seed": args.seed, "grid": grid, "best": best,
                                               "rows": rows}, indent=1))


if __name__ == "__main__":
    sys.exit(main())
