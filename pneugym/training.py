"""Train a stable-baselines3 agent on a PneuGym task from a config file (``pneugym train``).

    pneugym train --config bendreach_ppo          # a shipped config (train/configs/ in a clone)
    pneugym train --config train/configs/smoke.json --set total_timesteps=512

The config (JSON, TOML when ``tomllib`` is available: Python >= 3.11, or an RL Baselines3
Zoo hyperparameter file ``ppo.yml``, see :mod:`pneugym.zoo`) holds:

  algo               ppo, a2c (any action space), sac, td3, ddpg (Box: BendReach) or
                     dqn (Discrete: ValveReach); a mismatch is refused before training
  env_id             e.g. "PneuGym/BendReach-v0"
  env_kwargs         PneuConfig overrides passed to gym.make_vec (e.g. {"observation": "all"};
                     "actuator" and "gas" may be tables of their fields)
  env_config         null, or a TOML file of [actuator], [gas], [env] tables
                     (docs/configuration.md) under env_kwargs; `--set actuator.n_bladders=6`
                     (or gas.*, env.*) sets one of its fields
  max_episode_steps  null = the registration's 120
  num_envs           channels of the pneugym vector env (one batched fluid solve per step)
  seed               seeds torch/SB3 and the training env (channel i resets first with
                     pneugym.seeds.training_reset_seed(seed) + i: training seeds, disjoint
                     from the test, tuning and validation episodes)
  total_timesteps    environment steps (all channels together)
  max_wall_s         stop early after this many seconds (null = no limit); the run's
                     summary says whether it stopped early
  policy             SB3 policy name, default "MlpPolicy"
  algo_kwargs        keyword arguments of the algorithm (learning_rate, n_steps, ...; JSON)
  policy_kwargs      e.g. {"net_arch": [64, 64]}
  vecnormalize       null (none), or VecNormalize kwargs ({} for its defaults, or
                     {"norm_obs": true, "norm_reward": true});
                     the statistics are saved beside the model as JSON
                     (<model>.vecnormalize.json, never a pickle: models are shared files)
  checkpoint_freq    environment steps between checkpoints (0 = none)
  eval_freq          environment steps between evaluations (0 = none): the deterministic
                     policy on eval_episodes fixed episodes (seeds eval_seed + i, disjoint
                     from the training seeds) -> eval.csv and TensorBoard "eval/*"
  eval_episodes, eval_seed
  log_dir            TensorBoard logs, monitor.csv, eval.csv, checkpoints, summary.json
  output             the model (.zip; null = <log_dir>/model.zip); a shipped agent's file
                     (train/models/ in a clone) is overwritten only with --force;
                     <output>.env.json records env_id, env_kwargs, algo,
                     policy, algo_kwargs and policy_kwargs (what loading needs, see
                     docs/models.md)
  keep               "last" (the model at the end of training) or "best" (the evaluation
                     with the highest mean return on the eval_seed episodes, which are
                     disjoint from train/evaluate.py's seeds 0..99; needs eval_freq > 0)
  algo_kwargs.learning_rate may be a number or "linear:<lr0>" (decays linearly to 0)

Output: the model zip, <model>.env.json, <model>.vecnormalize.json (if used), and
<log_dir>/summary.json (steps, wall time, final eval). A bad config is one line naming the
key (exit status 2). Ctrl-C or SIGTERM stops training after the current step and still
writes all of these (the summary names the signal); a second Ctrl-C stops at once.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from pneugym.errors import ParameterError
from pneugym.resources import folder, resolve
from pneugym.seeds import TEST, VALIDATION, training_reset_seed
from pneugym.zoo import config_from_zoo, is_zoo_file

DEFAULTS = {
    "algo": "ppo", "env_id": "PneuGym/BendReach-v0", "env_kwargs": {}, "max_episode_steps": None,
    "num_envs": 16, "seed": 0, "total_timesteps": 100_000, "max_wall_s": None,
    "policy": "MlpPolicy", "algo_kwargs": {}, "policy_kwargs": {}, "vecnormalize": None,
    "checkpoint_freq": 0, "eval_freq": 0, "eval_episodes": 16, "eval_seed": VALIDATION.start,
    "log_dir": "train/runs/default", "output": None, "progress_bar": True,
    "keep": "last", "env_config": None,
}
BAND = 0.02
#: the algorithms of pneugym.sb3.ALGORITHMS (named here so that load_config needs no SB3)
ALGOS = ("ppo", "a2c", "sac", "td3", "ddpg", "dqn")


def _read_config_file(path: Path) -> dict:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f"--config {str(path)!r}: cannot read it ({exc.strerror})") from None
    if path.suffix == ".toml":
        try:
            import tomllib
        except ImportError:  # Python 3.10
            raise ParameterError(f"--config {path}: TOML configs need Python >= 3.11 (tomllib); "
                                 f"use the JSON config instead") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"--config {path}: not valid TOML ({exc})") from None
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ParameterError(f"--config {path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ParameterError(f"--config {path}: must be a JSON object of config keys, got "
                             f"{type(data).__name__}")
    return data


#: numeric config keys: (lowest allowed, None allowed)
NUMBERS = {"num_envs": (1, False), "seed": (0, False), "total_timesteps": (1, False),
           "max_wall_s": (0, True), "checkpoint_freq": (0, False), "eval_freq": (0, False),
           "eval_episodes": (1, False), "eval_seed": (0, False), "max_episode_steps": (1, True)}


def _check_numbers(cfg) -> None:
    """ParameterError naming the key unless each numeric key holds a number in its range
    (a string such as "null" from a --set would otherwise fail deep inside training)."""
    for key, (low, nullable) in NUMBERS.items():
        value = cfg[key]
        if value is None and nullable:
            continue
        integral = key != "max_wall_s"
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
              and (not integral or float(value).is_integer()) and value >= low)
        if not ok:
            kind = "an integer" if integral else "a number"
            raise ParameterError(f"{key} must be {kind} >= {low}{' or null' if nullable else ''}, "
                                 f"got {value!r}")
        cfg[key] = int(value) if integral else float(value)


def output_path(cfg: dict) -> Path:
    """Where the run writes its model: ``output``, else ``<log_dir>/model.zip``."""
    return Path(cfg["log_dir"]) / "model.zip" if cfg["output"] is None else Path(cfg["output"])


def check_output(cfg: dict, force: bool = False) -> Path:
    """The model path of ``cfg`` after refusing, unless ``force``, to overwrite a shipped
    agent (:mod:`pneugym.resources`; the clone's train/models/)."""
    out = output_path(cfg)
    if out.suffix != ".zip":
        raise ParameterError(f"output must be a .zip path, got {str(out)!r}")
    shipped = folder("agent")
    if not force and out.exists() and out.resolve().parent == shipped:
        raise ParameterError(f"output {str(out)!r} is a shipped agent; pass --force to overwrite it, "
                             f"or set output to another path (--set output=runs/my_model.zip)")
    return out


def load_config(path, overrides=()) -> dict:
    """The config in ``path`` (JSON/TOML, an RL Zoo ``.yml`` file: :mod:`pneugym.zoo`; or a
    shipped config by name, ``bendreach_ppo``) over DEFAULTS, with ``KEY=VALUE`` overrides,
    checked."""
    path = resolve(path, "train_config", (".json",))
    if is_zoo_file(path):  # the env id may come from a --set, before the others are applied
        chosen = [item.partition("=")[2].strip().strip("'\"") for item in overrides
                  if item.partition("=")[0].strip() == "env_id"]
        data = config_from_zoo(path, chosen[-1] if chosen else None)
    else:
        data = _read_config_file(path)
    unknown = sorted(set(data) - set(DEFAULTS))
    if unknown:
        raise ParameterError(f"--config {path}: unknown config key(s) {unknown}; valid: {sorted(DEFAULTS)}")
    cfg = {**DEFAULTS, **data}
    import ast

    from pneugym.envs.settings import SECTIONS, make_kwargs, merge_make_kwargs, parse_value, settings_from_cli

    env_items = [item for item in overrides if item.partition("=")[0].partition(".")[0] in SECTIONS]
    for item in overrides:
        if item in env_items:
            continue
        key, sep, text = item.partition("=")
        if not sep or key not in DEFAULTS:
            raise ParameterError(f"--set {item!r}: needs KEY=VALUE with KEY one of {sorted(DEFAULTS)}")
        try:
            cfg[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            cfg[key] = parse_value(text)  # JSON/TOML literals (null, true, ...), else the text
    _check_numbers(cfg)
    training_reset_seed(cfg["seed"], cfg["num_envs"])  # in range
    if cfg["eval_seed"] < TEST.stop and cfg["eval_freq"]:
        raise ParameterError(f"eval_seed {cfg['eval_seed']}: the evaluation episodes during training must not be "
                             f"test episodes (seeds {TEST.start}..{TEST.stop - 1}); use the validation seeds "
                             f"from {VALIDATION.start}")
    if cfg["keep"] not in ("last", "best"):
        raise ParameterError(f"keep must be last or best, got {cfg['keep']!r}")
    if cfg["algo"] not in ALGOS:
        raise ParameterError(f"algo must be one of {', '.join(ALGOS)}, got {cfg['algo']!r}")
    for key in ("env_kwargs", "algo_kwargs", "policy_kwargs"):
        if not isinstance(cfg[key], dict):
            raise ParameterError(f"{key} must be a JSON object, got {cfg[key]!r}")
    if cfg["vecnormalize"] is not None and not isinstance(cfg["vecnormalize"], dict):
        raise ParameterError(f"vecnormalize must be null or a JSON object, got {cfg['vecnormalize']!r}")
    if cfg["env_config"] is not None or env_items:
        # the file's tables go into env_kwargs, so the model's record holds the whole env
        settings = make_kwargs(settings_from_cli(cfg["env_config"], env_items))
        cfg["env_kwargs"] = merge_make_kwargs(settings, cfg["env_kwargs"])
    return cfg


def _distance(venv, info) -> np.ndarray:
    """(n,) tip-target distances in the task's length unit (Robot-v0: distance_m / scale_m)."""
    if "distance" in info:
        return np.array(info["distance"], dtype=float)
    return np.array(info["distance_m"], dtype=float) / venv.unwrapped.robot.scale_m


def fixed_eval(model, cfg, obs_normalizer=None) -> dict:
    """Deterministic policy on eval_episodes fixed episodes, in one batched vector env."""
    import gymnasium as gym

    n = int(cfg["eval_episodes"])
    kwargs = dict(cfg["env_kwargs"])
    if cfg["max_episode_steps"] is not None:
        kwargs["max_episode_steps"] = cfg["max_episode_steps"]
    venv = gym.make_vec(cfg["env_id"], num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    obs, info = venv.reset(seed=int(cfg["eval_seed"]))
    steps = venv.unwrapped.max_episode_steps
    dists = [_distance(venv, info)]
    ret = np.zeros(n)
    for _ in range(steps):
        o = obs if obs_normalizer is None else obs_normalizer(obs)
        action, _ = model.predict(o, deterministic=True)
        obs, r, _, _, info = venv.step(action)
        ret += r
        dists.append(_distance(venv, info))
    venv.close()
    d = np.array(dists)  # (steps+1, n)
    dt = venv.unwrapped.config.control_period_s
    settle = np.empty(n)
    for i in range(n):
        out = np.flatnonzero(d[:, i] > BAND)
        settle[i] = 0.0 if out.size == 0 else (steps * dt if out[-1] == steps else (out[-1] + 1) * dt)
    return {"return_mean": float(ret.mean()), "settle_time_median_capped_s": float(np.median(settle)),
            "unsettled_fraction": float(np.mean(d[-1] > BAND)),
            "final_distance_mean": float(d[-1].mean())}


def make_callbacks(cfg, log_dir: Path, vec_norm):
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

    from pneugym.sb3 import normalization_path, save_normalization

    class Checkpoint(CheckpointCallback):
        """SB3's checkpoints, with the normalisation statistics as JSON (not a pickle)."""

        def _on_step(self):
            if vec_norm is not None and self.n_calls % self.save_freq == 0:
                save_normalization(vec_norm, normalization_path(self._checkpoint_path(extension="zip")))
            return super()._on_step()

    num_envs = int(cfg["num_envs"])

    class TqdmBar(BaseCallback):
        """Steps done and the ETA; with max_wall_s, the total is what the wall clock will
        let the run reach at its current rate, so the ETA never passes the limit."""

        def _on_training_start(self):
            from tqdm.auto import tqdm

            self.total, self.t0 = int(self.locals["total_timesteps"]), time.time()
            self.bar = tqdm(total=self.total, unit="step", smoothing=0.1, mininterval=2.0,
                            dynamic_ncols=True, desc="train")

        def _on_step(self):
            self.bar.update(self.training_env.num_envs)
            limit = cfg["max_wall_s"]
            elapsed = time.time() - self.t0
            if limit is not None and elapsed > 1.0:
                reachable = self.bar.n + self.bar.n / elapsed * max(0.0, limit - elapsed)
                self.bar.total = int(min(self.total, max(self.bar.n, reachable)))
            return True

        def _on_training_end(self):
            self.bar.close()

    class WallClock(BaseCallback):
        def __init__(self, limit_s):
            super().__init__()
            self.limit_s, self.t0, self.stopped = limit_s, None, False

        def _on_training_start(self):
            self.t0 = time.time()

        def _on_step(self):
            if self.limit_s is not None and time.time() - self.t0 > self.limit_s:
                self.stopped = True
                return False
            return True

    class Interrupt(BaseCallback):
        """SIGINT (Ctrl-C) or SIGTERM stops training after the current step, so the model
        and its record are still written (a second Ctrl-C stops at once)."""

        def __init__(self):
            super().__init__()
            self.signal, self._previous = None, {}

        def _on_training_start(self):
            import signal

            def request(signum, frame):
                self.signal = signal.Signals(signum).name
                signal.signal(signal.SIGINT, signal.default_int_handler)  # the second Ctrl-C

            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, request)

        def _on_step(self):
            return self.signal is None

        def _on_training_end(self):
            import signal

            for sig, handler in self._previous.items():
                signal.signal(sig, handler)

    class FixedEval(BaseCallback):
        def __init__(self, freq):
            super().__init__()
            self.freq, self.next_at, self.rows, self.best = freq, 0, [], -np.inf
            self.t0 = time.time()

        def _on_step(self):
            if self.freq and self.num_timesteps >= self.next_at:
                self.next_at = self.num_timesteps + self.freq
                self.evaluate()
            return True

        def evaluate(self):
            norm = None if vec_norm is None else vec_norm.normalize_obs
            res = fixed_eval(self.model, cfg, norm)
            res["timesteps"], res["wall_s"] = int(self.num_timesteps), time.time() - self.t0
            self.rows.append(res)
            for k in ("return_mean", "settle_time_median_capped_s", "unsettled_fraction",
                      "final_distance_mean"):
                self.logger.record(f"eval/{k}", res[k])
            with open(log_dir / "eval.csv", "a") as fh:
                if len(self.rows) == 1:
                    fh.write(",".join(res) + "\n")
                fh.write(",".join(f"{v:.6g}" for v in res.values()) + "\n")
            if res["return_mean"] > self.best:
                self.best = res["return_mean"]
                self.model.save(log_dir / "best_model.zip")
                if vec_norm is not None:
                    save_normalization(vec_norm, normalization_path(log_dir / "best_model.zip"))

    cbs = {"wall": WallClock(cfg["max_wall_s"]), "eval": FixedEval(int(cfg["eval_freq"])),
           "interrupt": Interrupt()}
    if cfg["progress_bar"]:
        cbs["bar"] = TqdmBar()
    if cfg["checkpoint_freq"]:
        cbs["ckpt"] = Checkpoint(max(1, int(cfg["checkpoint_freq"]) // num_envs),
                                 str(log_dir / "checkpoints"), name_prefix="model")
    return cbs


def learning_rate(value, linear_schedule):
    """A number, or "linear:<lr0>" (lr0 decaying linearly to 0 over training)."""
    if isinstance(value, str):
        head, _, lr0 = value.partition(":")
        try:
            rate = float(lr0)
        except ValueError:
            rate = math.nan
        if head != "linear" or not rate > 0:
            raise ParameterError(f"algo_kwargs.learning_rate must be a number or 'linear:<lr0>' "
                                 f"(lr0 > 0), got {value!r}")
        return linear_schedule(rate)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ParameterError(f"algo_kwargs.learning_rate must be > 0, got {value!r}")
    return float(value)


def train(cfg: dict) -> dict:
    import torch

    torch.set_num_threads(1)
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from pneugym.sb3 import (
        ModelRecord,
        check_algorithm,
        linear_schedule,
        make_sb3_vec_env,
        normalization_path,
        save_normalization,
        write_model_record,
    )

    log_dir = Path(cfg["log_dir"])
    log_dir.mkdir(parents=True, exist_ok=True)
    (log_dir / "eval.csv").unlink(missing_ok=True)
    (log_dir / "config.json").write_text(json.dumps(cfg, indent=1))
    seed = int(cfg["seed"])
    set_random_seed(seed)
    venv = make_sb3_vec_env(cfg["env_id"], int(cfg["num_envs"]), seed=training_reset_seed(seed, cfg["num_envs"]),
                            max_episode_steps=cfg["max_episode_steps"], **cfg["env_kwargs"])
    cls = check_algorithm(cfg["algo"], venv.action_space)  # before any training: dqn needs Discrete
    env = VecMonitor(venv, str(log_dir / "monitor.csv"))
    vec_norm = None
    if cfg["vecnormalize"] is not None:  # {} is VecNormalize with its defaults
        env = vec_norm = VecNormalize(env, **cfg["vecnormalize"])
    algo_kwargs = dict(cfg["algo_kwargs"])
    algo_kwargs["learning_rate"] = learning_rate(algo_kwargs.get("learning_rate", 3e-4), linear_schedule)
    model = cls(cfg["policy"], env, seed=seed, device="cpu", verbose=0,
                tensorboard_log=str(log_dir / "tb"), policy_kwargs=cfg["policy_kwargs"] or None,
                **algo_kwargs)
    cbs = make_callbacks(cfg, log_dir, vec_norm)
    t0 = time.time()
    model.learn(total_timesteps=int(cfg["total_timesteps"]), callback=list(cbs.values()),
                tb_log_name=cfg["algo"])
    wall = time.time() - t0
    if cfg["eval_freq"] and cbs["interrupt"].signal is None:  # (a signal asks for a quick exit)
        cbs["eval"].evaluate()
    out = output_path(cfg)
    out.parent.mkdir(parents=True, exist_ok=True)
    kept = "last"
    if cfg["keep"] == "best" and (log_dir / "best_model.zip").is_file():
        import shutil

        shutil.copyfile(log_dir / "best_model.zip", out)
        if vec_norm is not None:
            shutil.copyfile(normalization_path(log_dir / "best_model.zip"), normalization_path(out))
        kept = "best"
    else:
        model.save(out)
        if vec_norm is not None:
            save_normalization(vec_norm, normalization_path(out))
    write_model_record(out, ModelRecord(
        env_id=cfg["env_id"], env_kwargs=cfg["env_kwargs"], algo=cfg["algo"], policy=cfg["policy"],
        max_episode_steps=cfg["max_episode_steps"], algo_kwargs=cfg["algo_kwargs"],
        policy_kwargs=cfg["policy_kwargs"]))
    summary = {"timesteps": int(model.num_timesteps), "wall_s": wall,
               "steps_per_s": model.num_timesteps / max(wall, 1e-9),
               "stopped_by_wall_clock": cbs["wall"].stopped, "stopped_by_signal": cbs["interrupt"].signal,
               "output": str(out), "kept": kept,
               "best_eval_timesteps": None if not cbs["eval"].rows else max(
                   cbs["eval"].rows, key=lambda r: r["return_mean"])["timesteps"],
               "final_eval": cbs["eval"].rows[-1] if cbs["eval"].rows else None,
               "best_eval_return": None if not cbs["eval"].rows else cbs["eval"].best}
    (log_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    env.close()
    return summary
