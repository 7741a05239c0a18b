"""Evaluate policies on a fixed set of seeded episodes of a PneuGym reach task.

    python train/evaluate.py --policy static --episodes 100 --seed 0 --json out.json --plot out.png
    python train/evaluate.py --policy static --policy bangbang --policy pid \
        --policy train/models/bendreach_ppo.zip --json train/results/bendreach.json

Episode i (i = 0 .. episodes-1) is ``env.reset(seed=seed + i)``, so every policy sees the
same targets. Per episode: the return, the final tip-target distance (in actuator lengths
L), and the *settle time*: the first time t (s, 0 = reset) from which the tip stays within
``band`` (default 0.02 L) of the target until the episode ends. An episode whose final
distance is outside the band never settles: its settle time is +inf (so it counts above
every settled one in the median), and the fraction of such episodes is reported. Policies:
random, constant/static, bangbang, pid, mpc, mpc_estimated, identify, pid_ik
(pneugym.control.policies) or the path of a saved SB3
model (with its VecNormalize statistics if saved beside it). A saved model runs on the env
id and settings recorded beside it (<model>.env.json; --set overrides single settings); an
--env that differs from the recorded one is refused, as are spaces that differ from the
model's. Also reported: the mean return's 95 % interval (1.96 s / sqrt(n)), the *tracking
error* (the mean over an episode's steps of the tip-target distance, L; what Track is
about) and, for the MPCs, their compute per control step (ms). Bad input is one line
naming the parameter (exit status 2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from pneugym.commands._options import add_config_options
from pneugym.control.policies import ALGOS
from pneugym.errors import PneugymError, check_int, check_positive
from pneugym.seeds import TEST

DEFAULT_ENV = "PneuGym/BendReach-v0"
DEFAULT_BAND = 0.02


def settle_time(distances, times, band: float = DEFAULT_BAND) -> float:
    """First time from which every later distance is <= band; +inf if the last one is not."""
    d = np.asarray(distances, dtype=float)
    outside = np.flatnonzero(d > band)
    if outside.size == 0:
        return float(times[0])
    last = outside[-1]
    return math.inf if last == d.size - 1 else float(times[last + 1])


def run_episodes(env, policy, episodes: int, seed: int, band: float = DEFAULT_BAND):
    """Per-episode records: return, settle time, final distance, traces of t and distance."""
    records = []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        policy.reset(seed + i)
        times, dists, actions, ret = [info["time_s"]], [info["distance"]], [], 0.0
        while True:
            action = policy(obs, info)
            obs, reward, terminated, truncated, info = env.step(action)
            ret += float(reward)
            times.append(info["time_s"])
            dists.append(info["distance"])
            actions.append(np.asarray(action, dtype=float).reshape(-1)[0])
            if terminated or truncated:
                break
        records.append({"seed": seed + i, "target_pressure_pa": info["target_pressure_pa"],
                        "return": ret, "settle_time_s": settle_time(dists, times, band),
                        "final_distance": float(dists[-1]),
                        "tracking_error": float(np.mean(dists[1:])), "t": np.array(times),
                        "distance": np.array(dists), "action": np.array(actions)})
    return records


def summarize(records, episode_s: float) -> dict:
    ret = np.array([r["return"] for r in records])
    settle = np.array([r["settle_time_s"] for r in records])
    final = np.array([r["final_distance"] for r in records])
    settled = np.isfinite(settle)
    capped = np.where(settled, settle, episode_s)
    track = np.array([r["tracking_error"] for r in records])
    ci = 1.96 * ret.std(ddof=1) / math.sqrt(ret.size) if ret.size > 1 else math.inf
    return {
        "episodes": len(records),
        "return_mean": float(ret.mean()), "return_std": float(ret.std()),
        "return_ci95": _finite_or_none(ci),  # half-width of the normal 95 % interval
        "tracking_error_mean": float(track.mean()),  # mean over steps of |tip - target| / L
        "settle_time_median_s": _finite_or_none(np.median(settle)),  # unsettled = +inf -> null
        "settle_time_median_capped_s": float(np.median(capped)),  # unsettled = episode length
        "settle_time_mean_capped_s": float(capped.mean()),
        "unsettled_fraction": float(1.0 - settled.mean()),
        "final_distance_mean": float(final.mean()), "final_distance_median": float(np.median(final)),
        "per_episode": [{"seed": r["seed"], "target_pressure_pa": r["target_pressure_pa"],
                         "return": r["return"],
                         "settle_time_s": r["settle_time_s"] if math.isfinite(r["settle_time_s"]) else None,
                         "final_distance": r["final_distance"],
                         "tracking_error": r["tracking_error"]} for r in records],
    }


def plot(all_records: dict, path, band: float, title: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    for j, (name, recs) in enumerate(all_records.items()):
        c = f"C{j}"
        t = recs[0]["t"]
        d = np.array([r["distance"] for r in recs])
        ax1.plot(t, np.median(d, axis=0), color=c, label=name)
        ax1.fill_between(t, np.percentile(d, 25, axis=0), np.percentile(d, 75, axis=0), color=c, alpha=0.2)
        u = np.array([r["target_pressure_pa"] for r in recs])
        s = np.array([r["settle_time_s"] for r in recs])
        s = np.where(np.isfinite(s), s, t[-1] + 0.3)
        ax2.scatter(u / 1e5, s, s=8, color=c, label=name)
        k = int(np.argmin(np.abs(u - np.median(u))))
        ax3.plot(recs[k]["t"][1:], recs[k]["action"], color=c, label=name)
    ax1.axhline(band, color="k", ls=":", lw=1)
    ax1.set_yscale("log")
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("tip-target distance (L): median, IQR")
    ax1.legend(fontsize=8)
    ax2.set_xlabel("target pressure (bar)")
    ax2.set_ylabel(f"settle time (s), {band:g} L band (top = never)")
    ax3.set_xlabel("time (s)")
    ax3.set_ylabel(f"action (episode seed {recs[k]['seed']})")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    from pneugym.outputs import atomic_output

    with atomic_output(Path(path)) as tmp:
        fig.savefig(tmp, dpi=100)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", action="append", required=True, metavar="NAME|PATH",
                        help="static|constant|bangbang|pid|mpc|mpc_estimated|identify|pid_ik|random or a "
                        "model zip (repeatable)")
    parser.add_argument("--env", default=None, metavar="ID",
                        help=f"environment id (default: a model's recorded one, else {DEFAULT_ENV})")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=TEST.start,
                        help="episode i uses reset seed seed+i (default: the test episodes, pneugym.seeds)")
    parser.add_argument("--band", type=float, default=DEFAULT_BAND, help="settle band (L)")
    parser.add_argument("--algo", default="auto", choices=ALGOS,
                        help="algorithm of a saved model (auto: the one recorded beside it)")
    add_config_options(parser)
    parser.add_argument("--model-set", dest="model_set", action="append", default=[], metavar="KEY=VALUE",
                        help="mpc_estimated only: an [env] setting of the model its observer and "
                             "plan assume where it differs from the env's (a model error), e.g. "
                             "--model-set regulator_lag_s=0 (repeatable)")
    parser.add_argument("--json", default=None, metavar="FILE")
    parser.add_argument("--plot", default=None, metavar="FILE")
    args = parser.parse_args(argv)
    try:
        return evaluate(args)
    except PneugymError as exc:  # bad input (or no display for render_mode human): one line
        print(f"evaluate.py: error: {exc}", file=sys.stderr)
        return 2


def evaluate(args) -> int:
    import gymnasium as gym
    import torch

    torch.set_num_threads(1)
    from pneugym.commands.rollout import check_env_id, env_settings
    from pneugym.sb3 import make_policy, policy_env

    check_int("--episodes", args.episodes, low=1)
    check_int("--seed", args.seed, low=0)
    check_positive("--band", args.band, "L")
    if args.env is not None:
        check_env_id(args.env)
    settings = env_settings(args)
    model_settings = _model_settings(args)
    from pneugym.outputs import check_suffix, prepare_output

    if args.json is not None:  # outputs are checked before the episodes run
        prepare_output(args.json, "--json")
    if args.plot is not None:
        check_suffix(args.plot, "--plot")
        prepare_output(args.plot, "--plot")
    out = {"env": args.env or DEFAULT_ENV, "episodes": args.episodes, "seed": args.seed, "band_L": args.band,
           "unsettled_rule": ("an episode that ends outside the band never settles: +inf in "
                              "settle_time_median_s (null when the median itself is inf) and "
                              "per_episode settle_time_s = null; the episode length in *_capped_s"),
           "policies": {}}
    all_records = {}
    for name in args.policy:
        env_id, env_settings = policy_env(name, args.env, settings, DEFAULT_ENV)
        env = gym.make(env_id, **env_settings)
        try:
            if name == "mpc_estimated" and model_settings:
                from pneugym.control.estimator import EstimatedMPC

                policy = EstimatedMPC(env, model_settings)
            else:
                policy = make_policy(name, env, args.algo)
        except PneugymError:
            env.close()
            raise
        t0 = time.time()
        records = run_episodes(env, policy, args.episodes, args.seed, args.band)
        episode_s = env.unwrapped.config.control_period_s * len(records[0]["t"][1:])
        env.close()
        if hasattr(policy, "close"):
            policy.close()
        summary = summarize(records, episode_s)
        summary["env"], summary["settings"] = env_id, env_settings
        if name == "mpc_estimated" and model_settings:
            summary["model_settings"] = model_settings
        summary["wall_s"] = time.time() - t0
        step_ms = getattr(policy, "step_ms", None)  # MPC: its compute per control step
        summary["compute_ms_per_step"] = float(np.mean(step_ms)) if step_ms else None
        label = Path(name).stem if name.endswith(".zip") else name
        out["policies"][label] = summary
        all_records[label] = records
        print(f"{label:24s} return {summary['return_mean']:8.3f} +- {summary['return_std']:.3f}  "
              f"settle median {_fmt(summary['settle_time_median_s'])} s (capped mean "
              f"{summary['settle_time_mean_capped_s']:.2f} s, unsettled {summary['unsettled_fraction']:.0%})  "
              f"final dist mean {summary['final_distance_mean']:.4f} median "
              f"{summary['final_distance_median']:.4f} L  tracking error "
              f"{summary['tracking_error_mean']:.4f} L  (95 % CI of return +- "
              f"{_fmt(summary['return_ci95'])}; compute {_fmt(summary['compute_ms_per_step'], '-')} "
              f"ms/step)  [{summary['wall_s']:.0f} s]", flush=True)
    if args.json:
        from pneugym.outputs import write_text

        write_text(args.json, json.dumps(out, indent=1, allow_nan=False, default=_jsonable))
    if args.plot:
        plot(all_records, args.plot, args.band,
             f"{out['env']}: {args.episodes} episodes, seeds {args.seed}..{args.seed + args.episodes - 1}")
    return 0


def _model_settings(args) -> dict | None:
    """The ``--model-set`` items as PneuConfig fields (None without any)."""
    if not args.model_set:
        return None
    from pneugym.envs.settings import make_kwargs, settings_from_cli
    from pneugym.errors import ParameterError

    if "mpc_estimated" not in args.policy:
        raise ParameterError("--model-set is for --policy mpc_estimated (the model it assumes)")
    out = make_kwargs(settings_from_cli(None, args.model_set))
    nested = [k for k, v in out.items() if isinstance(v, dict)]
    if nested:
        raise ParameterError(f"--model-set takes [env] fields only, got {', '.join(nested)}")
    return out


def _fmt(value, none="inf"):
    return none if value is None else f"{value:.2f}"


def _finite_or_none(value):
    value = float(value)
    return value if math.isfinite(value) else None


def _jsonable(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


if __name__ == "__main__":
    sys.exit(main())
