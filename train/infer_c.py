"""Does a policy infer the unknown compliance c of PneuGym/BendReachUncertain-v0?

    python train/infer_c.py --policy train/models/bend_uncertain_ppo.zip --policy pid \
        --episodes 100 --seed 0 --json train/results/bend_uncertain_c.json

Each episode draws c = s c_nom, s log-uniform in [0.5, 2]. Holding the tip on the target
needs the steady pressure p_req = theta / (N s c_nom) (Eq. 19), while a policy that assumes
the nominal c would settle at p_nom = theta / (N c_nom) = s p_req. With p_f the mean inlet
pressure over the last ``--tail`` steps (the policy's steady command), the slope of
log(p_f / p_nom) against log(s) is -1 for a policy that has inferred c and 0 for one that
ignores it; the script reports that slope (least squares, with R^2), the return per third
of the s range, and the final distance.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

ENV = "PneuGym/BendReachUncertain-v0"


def run(policy_name: str, episodes: int, seed: int, tail: int) -> dict:
    import gymnasium as gym

    import pneugym.envs  # noqa: F401
    from pneugym.sb3 import make_policy, policy_env

    env_id, settings = policy_env(policy_name, ENV, {}, ENV)
    env = gym.make(env_id, **settings)
    policy = make_policy(policy_name, env)
    rows = []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        if hasattr(policy, "reset"):
            policy.reset(seed + i)
        s = float(info["domain_factors"][-1])
        p_req = float(info["target_pressure_pa"])
        inlet, ret, done = [], 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs, info))
            ret += float(reward)
            inlet.append(float(info["inlet_pressure_pa"]))
            done = terminated or truncated
        p_f = float(np.mean(inlet[-tail:]))
        rows.append({"seed": seed + i, "s": s, "p_req_pa": p_req, "p_nom_pa": s * p_req, "p_final_pa": p_f,
                     "return": ret, "final_distance": float(info["distance"])})
    env.close()
    if hasattr(policy, "close"):
        policy.close()
    return analyse(rows)


def analyse(rows) -> dict:
    s = np.array([r["s"] for r in rows])
    ratio = np.array([r["p_final_pa"] / r["p_nom_pa"] for r in rows])
    x, y = np.log(s), np.log(np.maximum(ratio, 1e-6))
    slope, icept = np.polyfit(x, y, 1)
    resid = y - (slope * x + icept)
    r2 = 1.0 - resid.var() / y.var() if y.var() > 0 else float("nan")
    ret = np.array([r["return"] for r in rows])
    edges = np.exp(np.linspace(math.log(0.5), math.log(2.0), 4))
    thirds = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (s >= lo) & (s <= hi)
        thirds.append({"s_range": [float(lo), float(hi)], "episodes": int(m.sum()),
                       "return_mean": float(ret[m].mean()) if m.any() else None})
    return {"episodes": len(rows), "slope_log_pfinal_vs_log_s": float(slope), "r2": float(r2),
            "return_mean": float(ret.mean()), "return_ci95": float(1.96 * ret.std(ddof=1) / math.sqrt(ret.size)),
            "final_distance_mean": float(np.mean([r["final_distance"] for r in rows])),
            "by_s": thirds, "per_episode": rows}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", action="append", required=True, metavar="NAME|PATH")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tail", type=int, default=10, help="steps averaged for the steady command")
    parser.add_argument("--json", default=None, metavar="FILE")
    args = parser.parse_args(argv)
    from pneugym.errors import ParameterError, check_int

    try:
        check_int("--episodes", args.episodes, low=2)  # a slope and an interval need two
        check_int("--seed", args.seed, low=0)
        check_int("--tail", args.tail, low=1, high=120)
    except ParameterError as exc:
        print(f"infer_c: {exc}", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(1)
    out = {"env": ENV, "episodes": args.episodes, "seed": args.seed, "tail": args.tail, "policies": {}}
    for name in args.policy:
        res = run(name, args.episodes, args.seed, args.tail)
        label = Path(name).stem if name.endswith(".zip") else name
        out["policies"][label] = res
        thirds = ", ".join(f"s {t['s_range'][0]:.2f}-{t['s_range'][1]:.2f}: {t['return_mean']:.3f}"
                           for t in res["by_s"])
        print(f"{label:28s} slope {res['slope_log_pfinal_vs_log_s']:+.3f} (R^2 {res['r2']:.2f})  "
              f"return {res['return_mean']:.3f} +- {res['return_ci95']:.3f}  final dist "
              f"{res['final_distance_mean']:.4f} L  [{thirds}]", flush=True)
    if args.json:
        from pneugym.outputs import write_text

        write_text(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
