"""Tune the valve baselines of a valve-driven Robot-v0 on the tuning seeds.

    python train/tune_valves.py --robot robot_tank_arm.toml --json train/results/tank_arm_baselines.json

For each policy (relay, relay_seq, schedule: pneugym.control.valves) scipy's bounded
Nelder--Mead in the unit box of its parameters, from several starts, scoring the mean
return over the first --episodes tuning seeds (pneugym.seeds.TUNING, 5000 ..; one batched
vector env, copy i = seed 5000 + i). Never a test or validation seed. Writes the tuned
parameters (best), each run's history and the wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import gymnasium as gym

import pneugym  # noqa: F401  (registers the ids)
from pneugym.control.valves import VALVE_POLICIES, tune_valves


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="robot_tank_arm.toml")
    parser.add_argument("--policy", action="append", choices=VALVE_POLICIES, default=None)
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--evaluations", type=int, default=120)
    parser.add_argument("--starts", type=int, default=3)
    parser.add_argument("--json", required=True)
    args = parser.parse_args(argv)
    venv = gym.make_vec("PneuGym/Robot-v0", num_envs=args.episodes, vectorization_mode="vector_entry_point",
                        robot=args.robot)
    out = {"robot": args.robot, "protocol": "bounded Nelder-Mead in the unit box, mean return over tuning seeds",
           "cpu_load_at_start": os.getloadavg()[0], "policies": {}}
    if os.path.exists(args.json):
        with open(args.json) as f:
            out["policies"] = json.load(f).get("policies", {})
    for name in args.policy or list(VALVE_POLICIES):
        res = tune_valves(venv, name, evaluations=args.evaluations, starts=args.starts,
                          log=lambda r: print(name, {k: round(v, 4) for k, v in r.items()}, flush=True))
        out["policies"][name] = res
        print(f"{name}: best {res['best']} (start {res['start']['return_mean']:.3f}; {res['wall_s']:.0f} s)",
              flush=True)
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
