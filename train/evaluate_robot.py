"""Evaluate valve baselines and saved agents on the same seeded episodes of a Robot-v0.

    python train/evaluate_robot.py --robot robot_tank_arm.toml \
        --params train/results/tank_arm_baselines.json \
        --policy relay --policy relay_seq --policy schedule --policy tank_arm_ppo \
        --json train/results/tank_arm_eval.json

Episode i (i = 0 .. episodes-1) resets with seed + i (default: the test seeds 0 .. 99), all
of them in one batched vector env (copy i is bit for bit what a one-copy env gives with
reset(seed=seed + i)). Policies: pneugym.control.valves' relay, relay_seq, relay_hys and
schedule (their tuned parameters from --params, the "best" entry of train/tune_valves.py's
JSON; else the shipped defaults, which are those), hold (every valve on hold), mpc
(pneugym.control.valves_mpc.ValveMPC: privileged, it copies the env's state), or a saved SB3
model (a path, or a shipped agent's name such as tank_arm_ppo; deterministic actions).
The JSON has train/evaluate.py's per-episode layout, so train/compare.py compares it: the
per-episode return, the final distance and the tracking error (the mean distance over the
steps) in scale_m, the gas drawn and its reward term.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import pneugym  # noqa: F401  (registers the ids)
from pneugym.control.valves import VALVE_POLICIES, ci95, make_valve_policy, rollout
from pneugym.seeds import TEST

UNSETTLED_L = 0.02      # an episode whose final distance exceeds this (in scale_m) is unsettled


class Hold:
    def reset(self, seed=None):
        pass

    def __call__(self, obs):
        return np.ones((len(obs), 2), dtype=np.int64)


class Agent:
    def __init__(self, path):
        import torch
        from stable_baselines3 import PPO

        torch.set_num_threads(1)
        self.model = PPO.load(path, device="cpu")

    def reset(self, seed=None):
        pass

    def __call__(self, obs):
        action, _ = self.model.predict(obs, deterministic=True)
        return action


def make(name, venv, params):
    if name in VALVE_POLICIES:
        return make_valve_policy(name, venv, params.get(name))
    if name == "hold":
        return Hold()
    if name == "mpc":  # privileged: it copies the plant's state
        from pneugym.control.valves_mpc import ValveMPC

        return ValveMPC(venv, tail_params=params.get("relay"))
    from pneugym.resources import resolve

    return Agent(str(resolve(name, "agent", (".zip",))))


def summary(res, seed) -> dict:
    n = len(res["return"])
    per = [{"seed": seed + i, "return": float(res["return"][i]), "reward_distance": float(res["reward_distance"][i]),
            "reward_gas": float(res["reward_gas"][i]), "final_distance": float(res["final_distance"][i]),
            "tracking_error": float(res["tracking_error"][i]), "gas_drawn_pa_m3": float(res["gas_drawn_pa_m3"][i]),
            "is_success": bool(res["is_success"][i])} for i in range(n)]
    r = res["return"]
    return {"return_mean": float(r.mean()), "return_std": float(r.std(ddof=1)), "return_ci95": ci95(r),
            "return_median": float(np.median(r)), "reward_distance_mean": float(res["reward_distance"].mean()),
            "reward_gas_mean": float(res["reward_gas"].mean()),
            "tracking_error_mean": float(res["tracking_error"].mean()),
            "final_distance_mean": float(res["final_distance"].mean()),
            "final_distance_median": float(np.median(res["final_distance"])),
            "unsettled_fraction": float(np.mean(res["final_distance"] > UNSETTLED_L)),
            "success_fraction": float(res["is_success"].mean()),
            "gas_drawn_mean_pa_m3": float(res["gas_drawn_pa_m3"].mean()),
            "compute_ms_per_step": float(res["compute_ms_per_step"]), "per_episode": per}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="robot_tank_arm.toml")
    parser.add_argument("--policy", action="append", required=True)
    parser.add_argument("--params", default=None, help="train/tune_valves.py's JSON (tuned parameters)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=TEST.start)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    params = {}
    if args.params:
        with open(args.params) as f:
            params = {name: {k: v for k, v in run["best"].items() if k != "return_mean"}
                      for name, run in json.load(f)["policies"].items()}
    venv = gym.make_vec("PneuGym/Robot-v0", num_envs=args.episodes, vectorization_mode="vector_entry_point",
                        robot=args.robot)
    out = {"env": "PneuGym/Robot-v0", "robot": args.robot, "episodes": args.episodes, "seed": args.seed,
           "cpu_load_at_start": os.getloadavg()[0], "params": params, "policies": {}}
    for name in args.policy:
        t0 = time.time()
        s = summary(rollout(venv, make(name, venv, params), args.seed), args.seed)
        s["wall_s"] = time.time() - t0
        label = Path(name).stem
        out["policies"][label] = s
        print(f"{label:16s} return {s['return_mean']:8.3f} +- {s['return_ci95']:.3f} (median {s['return_median']:.3f})"
              f"  distance {s['reward_distance_mean']:.3f} gas {s['reward_gas_mean']:.3f}  final dist "
              f"{s['final_distance_mean']:.4f} L  success {s['success_fraction']:.0%}  [{s['wall_s']:.0f} s]",
              flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
