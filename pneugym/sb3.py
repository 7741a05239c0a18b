"""stable-baselines3 support: the vector-env adapter, the algorithms, and trusted model files.

Nothing in :mod:`pneugym` imports this module, so ``import pneugym`` (and ``pneugym.envs``)
never loads stable-baselines3 or torch; importing ``pneugym.sb3`` does.

* :func:`make_sb3_vec_env` -- a pneugym vector env (one batched fluid solve per step) as an
  SB3 ``VecEnv``: works with ``VecMonitor``, ``VecNormalize``, every algorithm of
  :data:`ALGORITHMS` and ``evaluate_policy``.
* :data:`ALGORITHMS` -- which SB3 algorithm fits which action space (:func:`check_algorithm`).
* :func:`load_model` -- a saved model zip loaded **without unpickling anything**: SB3 stores
  some entries of the zip's ``data`` JSON as cloudpickle (``":serialized:"``); each of them
  is rebuilt here (spaces from the environment, schedules from the recorded config) and
  handed to SB3 as ``custom_objects``, so SB3 never calls ``cloudpickle.loads``. A pickled
  entry that cannot be rebuilt is refused. The weights (``*.pth``) are read by SB3 with
  ``torch.load(weights_only=True)``: tensors and plain containers only.
* :func:`read_model_record` / :func:`write_model_record` -- ``<model>.env.json``: the env id
  and settings, the algorithm and the policy a model was trained with.
* :func:`read_normalization` / :func:`save_normalization` -- VecNormalize statistics as
  JSON (``<model>.vecnormalize.json``); a ``<model>.vecnormalize.pkl`` is refused unread.
* :func:`make_policy` -- a scripted baseline by name (:mod:`pneugym.control.policies`) or a
  saved model as a policy (:func:`load_model_policy`: :class:`ModelPolicy`, its
  normalisation applied); :func:`policy_env` -- the env (id and settings) to run it on,
  recorded beside a model (``<model>.env.json``). A model runs only on that env and with the
  spaces it was trained with. See docs/models.md.

See docs/models.md for what a model file contains and what is trusted.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import re
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3 import A2C, DDPG, DQN, PPO, SAC, TD3
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

import pneugym.envs  # noqa: F401  (registers the ids)
from pneugym.control.policies import ALGOS, DEFAULT_ENV, SCRIPTED, is_model
from pneugym.control.policies import make_policy as make_scripted_policy
from pneugym.envs import ENV_IDS
from pneugym.errors import ParameterError, PneugymError, show
from pneugym.resources import resolve, shipped_names
from pneugym.settings import merge_make_kwargs

# -- algorithms -------------------------------------------------------------------------------

#: name -> (SB3 class, action-space types it fits). PPO and A2C fit Box, Discrete and
#: MultiDiscrete (a Robot-v0 of valves only); SAC, TD3 and DDPG need a Box (BendReach);
#: DQN needs a Discrete (ValveReach).
ALGORITHMS: dict[str, tuple[type, tuple[type, ...]]] = {
    "ppo": (PPO, (spaces.Box, spaces.Discrete, spaces.MultiDiscrete)),
    "a2c": (A2C, (spaces.Box, spaces.Discrete, spaces.MultiDiscrete)),
    "sac": (SAC, (spaces.Box,)),
    "td3": (TD3, (spaces.Box,)),
    "ddpg": (DDPG, (spaces.Box,)),
    "dqn": (DQN, (spaces.Discrete,)),
}


def algorithm_table() -> str:
    """One line per algorithm: the action spaces it fits."""
    return "; ".join(f"{name}: {'/'.join(t.__name__ for t in fits)}"
                     for name, (_, fits) in ALGORITHMS.items())


def check_algorithm(name: str, action_space=None, parameter: str = "algo") -> type:
    """The SB3 class of ``name``, after checking that it fits ``action_space``."""
    if name not in ALGORITHMS:
        raise ParameterError(f"{parameter} must be one of {', '.join(ALGORITHMS)}; got {name!r}")
    cls, fits = ALGORITHMS[name]
    if action_space is not None and not isinstance(action_space, fits):
        fitting = [n for n, (_, f) in ALGORITHMS.items() if isinstance(action_space, f)]
        raise ParameterError(f"{parameter}={name} needs a {' or '.join(t.__name__ for t in fits)} "
                             f"action space; this environment's is {action_space} (fitting: "
                             f"{', '.join(fitting)})")
    return cls


# -- the VecEnv adapter -----------------------------------------------------------------------

def _check_env_id(env_id, parameter: str = "env_id") -> str:
    if env_id not in ENV_IDS:
        raise ParameterError(f"{parameter} must be one of {', '.join(ENV_IDS)}; got {env_id!r}")
    return env_id


def make_sb3_vec_env(env_id: str, num_envs: int, seed: int | None = None,
                     max_episode_steps: int | None = None, **env_kwargs) -> PneuSB3VecEnv:
    """``num_envs`` channels of a PneuGym task (one batched fluid solve per step) as an SB3
    ``VecEnv``. ``seed``: the first reset seeds channel i with seed + i (as SB3 and
    Gymnasium do); ``max_episode_steps``: None = the registration's 120;
    ``env_kwargs``: PneuConfig settings (``fluid_model="longwave"``, ...)."""
    _check_env_id(env_id)
    if max_episode_steps is not None:
        env_kwargs["max_episode_steps"] = max_episode_steps
    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **env_kwargs)
    out = PneuSB3VecEnv(venv)
    if seed is not None:
        out.seed(seed)
    return out


def _channel_info(info: dict, i: int) -> dict:
    """Channel ``i`` of a Gymnasium vector ``info`` (dict of arrays with ``_key`` masks)."""
    out = {}
    for key, value in info.items():
        if key.startswith("_") or not info.get(f"_{key}", np.ones(i + 1, bool))[i]:
            continue
        if isinstance(value, dict):
            out[key] = _channel_info(value, i)
        else:
            item = value[i]
            out[key] = item.copy() if isinstance(item, np.ndarray) else item.item()
    return out


class PneuSB3VecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a pneugym vector env (see :func:`make_sb3_vec_env`).

    The pneugym vector envs autoreset on the *next* step (Gymnasium's default); SB3 expects
    the step that ends an episode to return the reset observation, with the last one in
    ``info["terminal_observation"]``. The reach tasks never terminate and truncate every
    channel after the same number of steps, so all channels end together and the adapter
    resets the batch on that step (seed None: each channel's generator continues). Channels
    ending at different steps cannot be reset alone through the Gymnasium API: that raises.
    ``get_attr``/``env_method`` reach the one batched env (a method runs once for all).
    """

    def __init__(self, venv):
        self.venv = venv
        self.batch = venv.unwrapped
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions = None

    def reset(self):
        seeds = None if all(s is None for s in self._seeds) else [
            int(s) if s is not None else int(np.random.SeedSequence().generate_state(1)[0])
            for s in self._seeds]
        self._reset_seeds()
        obs, info = self.venv.reset(seed=seeds)
        self.reset_infos = [_channel_info(info, i) for i in range(self.num_envs)]
        return obs

    def step_async(self, actions) -> None:
        a = np.asarray(actions)
        if isinstance(self.action_space, spaces.Box):
            self._actions = a.reshape(self.num_envs, *self.action_space.shape).astype(np.float32)
        else:
            self._actions = a.reshape(self.num_envs, *self.action_space.shape).astype(np.int64)  # (B,) or (B, D)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = np.asarray(terminated | truncated)
        infos = [_channel_info(info, i) for i in range(self.num_envs)]
        if dones.any():
            if not dones.all():
                raise PneugymError(f"channels {np.flatnonzero(dones).tolist()} of "
                                   f"{self.num_envs} ended alone; the SB3 adapter resets all "
                                   f"channels together (every reach episode has the same length)")
            for i in range(self.num_envs):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            obs = self.reset()
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.batch, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self.batch, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        result = getattr(self.batch, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


# -- files beside a model ---------------------------------------------------------------------

RECORD_SUFFIX = ".env.json"
NORMALIZATION_SUFFIX = ".vecnormalize.json"
PICKLE_SUFFIX = ".vecnormalize.pkl"  # written by older versions: refused, never read
NORMALIZATION_FORMAT = "pneugym.vecnormalize/1"


def _beside(model_path, suffix: str) -> Path:
    p = Path(model_path)
    return p.with_name((p.stem if p.suffix == ".zip" else p.name) + suffix)


def record_path(model_path) -> Path:
    """``<model>.env.json`` of ``model_path`` (a .zip)."""
    return _beside(model_path, RECORD_SUFFIX)


def normalization_path(model_path) -> Path:
    """``<model>.vecnormalize.json`` of ``model_path`` (a .zip)."""
    return _beside(model_path, NORMALIZATION_SUFFIX)


def pickle_path(model_path) -> Path:
    """``<model>.vecnormalize.pkl``: the pickled statistics older versions wrote (refused)."""
    return _beside(model_path, PICKLE_SUFFIX)


@dataclasses.dataclass(frozen=True)
class ModelRecord:
    """What a model was trained on and with (``<model>.env.json``).

    ``algo`` None: an old file that does not say (detected from the zip);
    ``max_episode_steps`` None: the registration's; ``algo_kwargs``/``policy_kwargs``: the
    training config's (JSON), used to rebuild schedules without unpickling."""

    env_id: str
    env_kwargs: dict
    algo: str | None = None
    policy: str = "MlpPolicy"
    max_episode_steps: int | None = None
    algo_kwargs: dict = dataclasses.field(default_factory=dict)
    policy_kwargs: dict = dataclasses.field(default_factory=dict)


def write_model_record(model_path, record: ModelRecord) -> Path:
    path = record_path(model_path)
    path.write_text(json.dumps(dataclasses.asdict(record), indent=1) + "\n")
    return path


def read_model_record(model_path) -> ModelRecord | None:
    """The :class:`ModelRecord` beside ``model_path``; None if there is no ``.env.json``."""
    path = record_path(model_path)
    if not path.is_file():
        return None
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        why = "nested too deeply" if isinstance(exc, RecursionError) else exc
        raise ParameterError(f"{path}: not a JSON model record ({why})") from None
    fields = {f.name: f for f in dataclasses.fields(ModelRecord)}
    if not isinstance(raw, dict) or "env_id" not in raw or set(raw) - set(fields):
        raise ParameterError(f"{path}: a model record is a JSON object with env_id and any of "
                             f"{', '.join(fields)}; got {str(raw)[:200]}")
    record = ModelRecord(**raw)
    for name, typ in (("env_id", str), ("env_kwargs", dict), ("policy", str),
                      ("algo_kwargs", dict), ("policy_kwargs", dict)):
        if not isinstance(getattr(record, name), typ):
            raise ParameterError(f"{path}: {name} must be a {typ.__name__}, got "
                                 f"{getattr(record, name)!r}")
    # only the registered tasks: gym.make("module:Env") would import a module the file names
    _check_env_id(record.env_id, f"{path}: env_id")
    if record.algo is not None:
        check_algorithm(record.algo, parameter=f"{path}: algo")
    return record


# -- normalisation statistics -----------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class RunningStats:
    """Running mean, variance and count (of observations, or of the discounted return)."""

    mean: np.ndarray
    var: np.ndarray
    count: float


@dataclasses.dataclass(frozen=True)
class Normalization:
    """VecNormalize statistics and settings, as stored in ``<model>.vecnormalize.json``."""

    obs_rms: RunningStats
    ret_rms: RunningStats
    norm_obs: bool = True
    norm_reward: bool = True
    clip_obs: float = 10.0
    clip_reward: float = 10.0
    gamma: float = 0.99
    epsilon: float = 1e-8

    def normalize_obs(self, obs) -> np.ndarray:
        """``clip((obs - mean) / sqrt(var + epsilon), +-clip_obs)`` (as VecNormalize does)."""
        if not self.norm_obs:
            return obs
        z = (np.asarray(obs, dtype=np.float64) - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def to_vec_normalize(self, venv, training: bool = False) -> VecNormalize:
        """A ``VecNormalize`` around ``venv`` holding these statistics."""
        vec = VecNormalize(venv, training=training, norm_obs=self.norm_obs, norm_reward=self.norm_reward,
                           clip_obs=self.clip_obs, clip_reward=self.clip_reward, gamma=self.gamma,
                           epsilon=self.epsilon)
        for target, stats in ((vec.obs_rms, self.obs_rms), (vec.ret_rms, self.ret_rms)):
            if np.shape(target.mean) != stats.mean.shape:
                raise ParameterError(f"normalisation statistics of shape {stats.mean.shape} do not "
                                     f"fit observations of shape {np.shape(target.mean)}")
            target.mean, target.var, target.count = stats.mean.copy(), stats.var.copy(), stats.count
        return vec


def save_normalization(vec_normalize: VecNormalize, path) -> Path:
    """Write the statistics of ``vec_normalize`` as JSON (no pickle: a model can be shared)."""
    if not hasattr(vec_normalize.obs_rms, "mean"):
        raise ParameterError("only Box observations' VecNormalize statistics can be saved")

    def stats(rms) -> dict:
        return {"mean": np.asarray(rms.mean, float).tolist(), "var": np.asarray(rms.var, float).tolist(),
                "count": float(rms.count)}

    data = {"format": NORMALIZATION_FORMAT, "obs_rms": stats(vec_normalize.obs_rms),
            "ret_rms": stats(vec_normalize.ret_rms),
            **{k: getattr(vec_normalize, k) for k in ("norm_obs", "norm_reward")},
            **{k: float(getattr(vec_normalize, k)) for k in ("clip_obs", "clip_reward", "gamma", "epsilon")}}
    path = Path(path)
    path.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    return path


def _stats_of(raw, name: str, where: Path) -> RunningStats:
    if not isinstance(raw, dict) or set(raw) != {"mean", "var", "count"}:
        raise ParameterError(f"{where}: {name} must be an object with mean, var and count")
    try:
        mean = np.asarray(raw["mean"], dtype=np.float64)
        var = np.asarray(raw["var"], dtype=np.float64)
        count = float(raw["count"])
    except (TypeError, ValueError):
        raise ParameterError(f"{where}: {name} must hold numbers") from None
    if mean.shape != var.shape or mean.ndim > 1:
        raise ParameterError(f"{where}: {name}.mean and .var must be equal-length vectors or "
                             f"numbers, got shapes {mean.shape} and {var.shape}")
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)):
        raise ParameterError(f"{where}: {name} must be finite with var >= 0")
    if not (math.isfinite(count) and count > 0):
        raise ParameterError(f"{where}: {name}.count must be finite and > 0, got {count}")
    return RunningStats(mean, var, count)


def read_normalization(path) -> Normalization:
    """The statistics in ``path`` (JSON written by :func:`save_normalization`), validated."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        why = "nested too deeply" if isinstance(exc, RecursionError) else exc
        raise ParameterError(f"{path}: not JSON normalisation statistics ({why})") from None
    if not isinstance(raw, dict) or raw.get("format") != NORMALIZATION_FORMAT:
        raise ParameterError(f"{path}: format must be {NORMALIZATION_FORMAT!r}")
    fields = {"format", "obs_rms", "ret_rms", "norm_obs", "norm_reward", "clip_obs", "clip_reward",
              "gamma", "epsilon"}
    if set(raw) != fields:
        raise ParameterError(f"{path}: keys must be {sorted(fields)}, got {sorted(raw)}")
    for key in ("norm_obs", "norm_reward"):
        if not isinstance(raw[key], bool):
            raise ParameterError(f"{path}: {key} must be true or false, got {raw[key]!r}")
    for key, low in (("clip_obs", 0.0), ("clip_reward", 0.0), ("epsilon", 0.0), ("gamma", 0.0)):
        value = raw[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value > low):
            raise ParameterError(f"{path}: {key} must be a finite number > {low:g}, got {value!r}")
    if raw["gamma"] > 1:
        raise ParameterError(f"{path}: gamma must be in (0, 1], got {raw['gamma']!r}")
    obs_rms, ret_rms = _stats_of(raw["obs_rms"], "obs_rms", path), _stats_of(raw["ret_rms"], "ret_rms", path)
    if obs_rms.mean.ndim != 1 or ret_rms.mean.ndim != 0:
        raise ParameterError(f"{path}: obs_rms must hold vectors and ret_rms numbers")
    return Normalization(obs_rms, ret_rms, raw["norm_obs"], raw["norm_reward"], float(raw["clip_obs"]),
                         float(raw["clip_reward"]), float(raw["gamma"]), float(raw["epsilon"]))


def model_normalization(model_path) -> Normalization | None:
    """The statistics saved beside ``model_path``, None if none; a pickle is refused unread."""
    pkl = pickle_path(model_path)
    if pkl.exists():
        raise ParameterError(f"{pkl}: pickled normalisation statistics are refused (unpickling a "
                             f"shared file can run any code); pneugym reads {NORMALIZATION_SUFFIX} "
                             f"(JSON). If you made that file, convert it with "
                             f"pneugym.sb3.convert_trusted_pickle, then delete it (docs/models.md)")
    path = normalization_path(model_path)
    return read_normalization(path) if path.is_file() else None


def convert_trusted_pickle(pkl_path) -> Path:
    """Convert a ``<model>.vecnormalize.pkl`` YOU made to ``<model>.vecnormalize.json``.

    This unpickles the file, which runs whatever code it holds: never call it on a file you
    received. Delete the .pkl afterwards (a model with one beside it is refused)."""
    import pickle

    pkl_path = Path(pkl_path)
    if not pkl_path.name.endswith(PICKLE_SUFFIX):
        raise ParameterError(f"pkl_path must end in {PICKLE_SUFFIX}, got {str(pkl_path)!r}")
    with open(pkl_path, "rb") as fh:
        vec = pickle.load(fh)  # trusted by the caller, see the docstring
    return save_normalization(vec, pkl_path.with_name(pkl_path.name[: -len(PICKLE_SUFFIX)] + NORMALIZATION_SUFFIX))


# -- loading a model zip without unpickling ---------------------------------------------------

SERIALIZED = ":serialized:"
#: entries SB3 rebuilds in ``_setup_model`` or at the next ``learn``: None is safe for them
REBUILT_BY_SB3 = ("lr_schedule", "exploration_schedule", "_last_obs", "_last_episode_starts",
                  "_last_original_obs", "ep_info_buffer", "ep_success_buffer",
                  "rollout_buffer_class", "replay_buffer_class", "action_noise")
#: hyper-parameters that may be schedules: rebuilt from the record, else the saved constant
HYPER = ("learning_rate", "clip_range", "clip_range_vf", "train_freq")
_POLICY_MODULES = {"stable_baselines3.common.policies": ("ppo", "a2c"),
                   "stable_baselines3.sac.policies": ("sac",),
                   "stable_baselines3.td3.policies": ("td3", "ddpg"),
                   "stable_baselines3.dqn.policies": ("dqn",)}
_CONSTANT = re.compile(r"ConstantSchedule\(val=([-+0-9.eE]+)\)")


#: Bounds on a model zip, checked before anything in it is inflated: entries, the bytes of
#: each entry (declared, and read: a read stops one byte past the bound), of the ``data``
#: JSON and of all entries together. The shipped models are below 1 MB.
MAX_ZIP_ENTRIES = 64
MAX_ENTRY_BYTES = 256 * 2**20
MAX_DATA_BYTES = 16 * 2**20
MAX_ZIP_BYTES = 512 * 2**20


def check_model_zip(path) -> None:
    """ParameterError unless the zip ``path`` has at most :data:`MAX_ZIP_ENTRIES` entries,
    each declaring at most :data:`MAX_ENTRY_BYTES` (``data``: :data:`MAX_DATA_BYTES`),
    :data:`MAX_ZIP_BYTES` together, and each inflating to no more than it declares."""
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
            if len(infos) > MAX_ZIP_ENTRIES:
                raise ParameterError(f"policy {str(path)!r}: {len(infos)} zip entries; at most {MAX_ZIP_ENTRIES}")
            for info in infos:
                limit = MAX_DATA_BYTES if info.filename == "data" else MAX_ENTRY_BYTES
                if info.file_size > limit:
                    raise ParameterError(f"policy {str(path)!r}: zip entry {info.filename!r} inflates to "
                                         f"{info.file_size:,} bytes; at most {limit:,}")
            total = sum(i.file_size for i in infos)
            if total > MAX_ZIP_BYTES:
                raise ParameterError(f"policy {str(path)!r}: its zip entries inflate to {total:,} bytes; at most "
                                     f"{MAX_ZIP_BYTES:,}")
            for info in infos:
                _read_bounded(path, archive, info)
    except (zipfile.BadZipFile, OSError, EOFError, RuntimeError, NotImplementedError) as exc:
        raise ParameterError(f"policy {str(path)!r} is not a stable-baselines3 model zip ({exc})") from None


def _read_bounded(path, archive, info) -> bytes:
    """Entry ``info`` read in chunks, stopping at its declared size plus one byte (zipfile
    checks the CRC at the end, so a lying size is a BadZipFile)."""
    out, left = [], info.file_size + 1
    with archive.open(info) as fh:
        while left > 0:
            chunk = fh.read(min(left, 2**20))
            if not chunk:
                break
            out.append(chunk)
            left -= len(chunk)
    if left <= 0:
        raise ParameterError(f"policy {str(path)!r}: zip entry {info.filename!r} inflates past the "
                             f"{info.file_size:,} bytes it declares")
    return b"".join(out)


def read_model_data(path) -> dict:
    """The ``data`` JSON of an SB3 model zip (parsed only: nothing is unpickled), after
    :func:`check_model_zip`."""
    check_model_zip(path)
    try:
        with zipfile.ZipFile(path) as archive:
            if "data" not in archive.namelist():
                raise ParameterError(f"policy {str(path)!r} is a zip without SB3 'data'")
            data = json.loads(_read_bounded(path, archive, archive.getinfo("data")).decode())
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        why = "nested too deeply" if isinstance(exc, RecursionError) else exc
        raise ParameterError(f"policy {str(path)!r} is not a stable-baselines3 model zip ({why})") from None
    if not isinstance(data, dict):
        raise ParameterError(f"policy {str(path)!r}: its 'data' is not a JSON object")
    return data


#: data entries a saved model holds beyond the attributes SB3's constructor sets (those
#: its ``_setup_model`` sets: spaces, schedules, batch-norm statistics)
SET_UP_BY_SB3 = ("observation_space", "action_space", "n_envs", "lr_schedule", "exploration_schedule",
                 "batch_norm_stats", "batch_norm_stats_target", "actor_batch_norm_stats",
                 "actor_batch_norm_stats_target", "critic_batch_norm_stats", "critic_batch_norm_stats_target")


def check_data_keys(path, data: dict, cls: type) -> None:
    """ParameterError if a key of the model's ``data`` is not a plain attribute name,
    names a method or property of ``cls`` (SB3 sets each key on the model, so ``"predict":
    1`` would replace the method), or is none of the attributes a ``cls`` model has."""
    for key in data:
        if not isinstance(key, str) or not key.isidentifier() or key.startswith("__"):
            raise ParameterError(f"policy {str(path)!r}: data entry {show(key)} is not an attribute name")
        attr = inspect.getattr_static(cls, key, None)
        if callable(attr) or isinstance(attr, (property, staticmethod, classmethod)):
            raise ParameterError(f"policy {str(path)!r}: data entry {key!r} would replace {cls.__name__}."
                                 f"{key}, a method; a model's data holds no such entry")
    skeleton = cls(policy=next(iter(cls.policy_aliases.values())), env=None, device="cpu",
                   _init_setup_model=False)  # what SB3's load makes before it sets the data
    unknown = sorted(set(data) - set(vars(skeleton)) - set(SET_UP_BY_SB3) - set(REBUILT_BY_SB3))
    if unknown:
        raise ParameterError(f"policy {str(path)!r}: unknown data entr{'y' if len(unknown) == 1 else 'ies'} "
                             f"{', '.join(map(repr, unknown[:5]))} (not attributes of a {cls.__name__} model)")


def detected_algos(data: dict) -> tuple[str, ...]:
    """The algorithms the zip's readable fields allow (PPO/A2C by ``clip_range``)."""
    entry = data.get("policy_class")
    module = entry.get("__module__") if isinstance(entry, dict) else None
    found = _POLICY_MODULES.get(module, ())
    if found == ("ppo", "a2c"):
        return ("ppo",) if "clip_range" in data else ("a2c",)
    if found == ("td3", "ddpg") and data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0:
        return ("ddpg", "td3")  # DDPG is TD3 with these settings: either class predicts alike
    return found


def resolve_algo(path, algo: str, record: ModelRecord | None, data: dict) -> str:
    """The algorithm to load ``path`` with: asked, recorded and detected must agree."""
    if algo != "auto":
        check_algorithm(algo)
    recorded = record.algo if record else None
    found = detected_algos(data)
    if algo != "auto" and recorded is not None and algo != recorded:
        raise ParameterError(f"algo={algo}, but {record_path(path)} records {recorded}")
    chosen = algo if algo != "auto" else recorded or (found[0] if found else None)
    if chosen is None:
        raise ParameterError(f"cannot tell the algorithm of {str(path)!r}: pass algo (one of "
                             f"{', '.join(ALGORITHMS)})")
    if found and chosen not in found:
        raise ParameterError(f"could not load {str(path)!r} as {chosen}: it holds a {'/'.join(found)} model")
    return chosen


def _recorded_space(entry) -> dict:
    """Type, shape, dtype, n and bounds of a space as SB3 wrote it readably beside the pickle."""
    if not isinstance(entry, dict):
        return {}
    kind = re.search(r"\.(\w+)'>$", str(entry.get(":type:", "")))

    def bounds(text):
        if not isinstance(text, str) or "..." in text:
            return None
        try:
            return np.array(text.replace("[", " ").replace("]", " ").split(), dtype=float)
        except ValueError:
            return None

    return {"type": kind.group(1) if kind else None,
            "shape": tuple(entry["_shape"]) if isinstance(entry.get("_shape"), list) else None,
            "dtype": entry.get("dtype"), "n": entry.get("n"),
            "low": bounds(entry.get("low")), "high": bounds(entry.get("high"))}


def _space_mismatch(recorded: dict, space, with_bounds: bool) -> bool:
    if not recorded:
        return False
    if recorded["type"] is not None and recorded["type"] != type(space).__name__:
        return True
    if recorded["shape"] is not None and recorded["shape"] != tuple(space.shape):
        return True
    if recorded["dtype"] is not None and recorded["dtype"] != str(space.dtype):
        return True
    if isinstance(space, spaces.Discrete) and recorded["n"] is not None and int(recorded["n"]) != int(space.n):
        return True
    if with_bounds and isinstance(space, spaces.Box):
        for key in ("low", "high"):
            saved, want = recorded[key], np.ravel(getattr(space, key)).astype(float)
            if saved is not None and (saved.size != want.size or not np.allclose(saved, want)):
                return True
    return False


def check_spaces(path, data: dict, observation_space, action_space, env_name: str) -> None:
    """Refuse an env whose spaces differ from the model's (observation: type, shape, dtype;
    action: also the bounds, which scale the actions). The message names both."""
    for name, space, with_bounds in (("observation", observation_space, False),
                                     ("action", action_space, True)):
        recorded = _recorded_space(data.get(f"{name}_space"))
        if _space_mismatch(recorded, space, with_bounds):
            actual = {"type": type(space).__name__, "shape": tuple(space.shape), "dtype": str(space.dtype),
                      "n": int(space.n) if isinstance(space, spaces.Discrete) else None,
                      "low": getattr(space, "low", None), "high": getattr(space, "high", None)}
            raise ParameterError(f"policy {str(path)!r} was trained with {name} space "
                                 f"{_describe(recorded, with_bounds)}; {env_name} has "
                                 f"{_describe(actual, with_bounds)}")


def _describe(summary: dict, with_bounds: bool) -> str:
    """One line: ``Box shape (16,) float32`` (with the bounds for an action Box)."""
    text = f"{summary.get('type')} shape {summary.get('shape')} {summary.get('dtype')}"
    if summary.get("n") is not None:
        text += f" n={summary['n']}"
    if with_bounds and summary.get("low") is not None and summary.get("high") is not None:
        text += f" in [{np.ravel(summary['low']).tolist()}, {np.ravel(summary['high']).tolist()}]"
    return text


def _constant(entry) -> float | None:
    match = _CONSTANT.search(str(entry.get("value_schedule", ""))) if isinstance(entry, dict) else None
    return float(match.group(1)) if match else None


def _hyper_value(path, key: str, data: dict, cls: type, record: ModelRecord | None):
    """A schedule-valued hyper-parameter rebuilt from the record, else the saved constant,
    else the algorithm's default (they matter only to further training)."""
    recorded = (record.algo_kwargs if record else {}).get(key)
    if recorded is not None:
        if isinstance(recorded, str) and recorded.startswith("linear:"):
            return linear_schedule(_linear_start(record_path(path), key, recorded))
        return tuple(recorded) if key == "train_freq" and isinstance(recorded, list) else recorded
    saved = _constant(data.get("lr_schedule") if key == "learning_rate" else data.get(key))
    if saved is not None:
        return saved
    default = inspect.signature(cls.__init__).parameters.get(key)
    return None if default is None else default.default


def _linear_start(where, key: str, text: str) -> float:
    """The start value of a recorded ``"linear:<value>"`` schedule (a finite number)."""
    try:
        value = float(text.split(":", 1)[1])
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ParameterError(f"{where}: algo_kwargs.{key} = {show(text)}; a schedule is 'linear:<start "
                             f"value>', e.g. 'linear:3e-4'")
    return value


def linear_schedule(initial: float):
    """``progress_remaining -> initial * progress_remaining`` (1 at the start, 0 at the end)."""
    return LinearDecay(float(initial))


@dataclasses.dataclass(frozen=True)
class LinearDecay:
    """A learning rate decaying linearly from ``initial`` to 0 over training."""

    initial: float

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * progress_remaining


def _known_classes() -> dict[str, type]:
    """Classes a saved ``policy_kwargs`` may name, by their repr (SB3 writes it readably
    beside the pickle): torch optimisers and activations, SB3's feature extractors."""
    import torch
    from stable_baselines3.common import torch_layers

    classes = [torch.optim.Adam, torch.optim.AdamW, torch.optim.RMSprop, torch.optim.SGD,
               torch.nn.ReLU, torch.nn.Tanh, torch.nn.ELU, torch.nn.LeakyReLU, torch.nn.SiLU,
               torch.nn.GELU, torch.nn.Sigmoid, torch_layers.FlattenExtractor]
    return {str(c): c for c in classes}


def _readable_kwargs(path, entry: dict) -> dict:
    """A pickled ``policy_kwargs`` rebuilt from its readable items; a class is taken only
    from :func:`_known_classes`, anything else that is not plain JSON is refused."""
    known = _known_classes()

    def rebuilt(name, value):
        if isinstance(value, dict):
            return {k: rebuilt(f"{name}.{k}", v) for k, v in value.items()}
        if isinstance(value, str) and value.startswith("<") and value.endswith(">"):
            if value not in known:
                raise ParameterError(f"{str(path)!r}: {name} = {value} is not one of the classes "
                                     f"pneugym rebuilds ({', '.join(c.__name__ for c in known.values())})")
            return known[value]
        return value

    return {k: rebuilt(f"policy_kwargs.{k}", v) for k, v in entry.items() if not k.startswith(":")}


def safe_custom_objects(path, data: dict, cls: type, record: ModelRecord | None,
                        observation_space, action_space) -> dict[str, Any]:
    """A replacement for every pickled entry of ``data`` (so SB3 unpickles none of them);
    a pickled entry that cannot be rebuilt is refused."""
    policy = record.policy if record else "MlpPolicy"
    if policy not in cls.policy_aliases:
        raise ParameterError(f"policy name {policy!r} of {str(path)!r} must be one of "
                             f"{', '.join(cls.policy_aliases)}")
    out: dict[str, Any] = {"policy_class": cls.policy_aliases[policy],
                           "observation_space": observation_space, "action_space": action_space}
    for key, value in data.items():
        if key in out or not (isinstance(value, dict) and SERIALIZED in value):
            continue
        if key in REBUILT_BY_SB3:
            out[key] = None
        elif key in HYPER:
            out[key] = _hyper_value(path, key, data, cls, record)
        elif key == "policy_kwargs":
            out[key] = _readable_kwargs(path, value)
        else:
            raise ParameterError(f"{str(path)!r}: its data entry {key!r} is a pickled object, which "
                                 f"pneugym does not unpickle (it could run any code; docs/models.md)")
    return out


def load_model(path, observation_space, action_space, algo: str = "auto", env_name: str = "the env"):
    """Load the SB3 model zip ``path`` for an env with these spaces, unpickling nothing.

    ``algo``: one of :data:`ALGORITHMS` or "auto" (the record's, else detected from the
    zip). Spaces that differ from the model's are refused (:func:`check_spaces`)."""
    path = Path(path)
    data = read_model_data(path)
    record = read_model_record(path)
    name = resolve_algo(path, algo, record, data)
    cls = check_algorithm(name, action_space)
    check_spaces(path, data, observation_space, action_space, env_name)
    custom = safe_custom_objects(path, data, cls, record, observation_space, action_space)
    check_data_keys(path, data, cls)
    try:
        return cls.load(str(path), env=None, device="cpu", custom_objects=custom)
    except Exception as exc:  # noqa: BLE001  (a corrupt or foreign zip fails deep in SB3/torch)
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ParameterError(f"could not load {str(path)!r} as {cls.__name__}: "
                             f"{type(exc).__name__}: {first[:300]}") from None


# -- policies: a scripted name or a saved model -----------------------------------------------

class ModelPolicy:
    """A saved stable-baselines3 model (deterministic actions), with the VecNormalize
    statistics it was trained with (a :class:`Normalization`, or None)."""

    def __init__(self, model, normalization=None):
        self.model = model
        self.normalization = normalization

    @property
    def obs_rms(self):
        """The observation statistics applied (mean, var, count), None if none."""
        norm = self.normalization
        return norm.obs_rms if norm is not None and norm.norm_obs else None

    def reset(self, seed=None):
        pass

    def normalize(self, obs):
        return obs if self.normalization is None else self.normalization.normalize_obs(obs)

    def __call__(self, obs, info):
        action, _ = self.model.predict(self.normalize(obs), deterministic=True)
        return action


def model_file(path) -> Path:
    """The model zip named by ``path`` (``.zip`` may be left out), or the shipped agent of
    that name (``bendreach_ppo``: :mod:`pneugym.resources`)."""
    text = str(path)
    p = resolve(text, "agent", (".zip",)) if text.strip() else Path(text)
    if text.strip() and p.is_file():
        return p
    if text.strip() and p.name and p.with_suffix(".zip").is_file():
        return p.with_suffix(".zip")
    raise ParameterError(f"policy must be one of {', '.join(SCRIPTED)}, the path of a saved "
                         f"model zip or a shipped agent ({', '.join(shipped_names('agent', '.zip'))}); "
                         f"{text!r} is none of these")


def policy_env(name: str, env_id: str | None = None, settings: dict | None = None,
               default_env: str = DEFAULT_ENV) -> tuple[str, dict]:
    """``(env id, gym.make settings)`` to run policy ``name`` on.

    A saved model runs on the env recorded beside it (``<model>.env.json``), with its
    settings; ``settings`` override single ones. An ``env_id`` that differs from the
    recorded one is refused. A scripted policy (or a model without a record) runs on
    ``env_id``, else ``default_env``."""
    settings = dict(settings or {})
    if not is_model(name):
        return env_id or default_env, settings
    path = model_file(name)
    record = read_model_record(path)
    if record is None:
        return env_id or default_env, settings
    if env_id is not None and env_id != record.env_id:
        raise ParameterError(f"env {env_id!r} is not the env {record.env_id!r} that policy "
                             f"{name!r} was trained on ({record_path(path)}); leave env out to "
                             f"use the recorded one")
    return record.env_id, merge_make_kwargs(record.env_kwargs, settings)


def _env_spaces(path, env):
    """The observation and action spaces to load ``path`` for, and the env's name; with no
    env, those of the env recorded beside the model."""
    record = read_model_record(path)
    if env is None:
        if record is None:
            raise ParameterError(f"policy {str(path)!r} has no {record_path(path).name} beside it: "
                                 f"pass the env to load it for")
        made = gym.make(record.env_id, **record.env_kwargs)
        made.close()
        return made.observation_space, made.action_space, record.env_id
    spec_id = getattr(getattr(env, "spec", None), "id", None)
    if record is not None and spec_id is not None and spec_id != record.env_id:
        raise ParameterError(f"policy {str(path)!r} was trained on {record.env_id} "
                             f"({record_path(path).name}); refusing to run it on {spec_id}")
    return env.observation_space, env.action_space, spec_id or repr(env.unwrapped)


def load_model_for(path, algo: str = "auto", env=None):
    """Load a saved SB3 model without unpickling anything (:func:`load_model`), by path.

    ``algo``: one of :data:`ALGOS` ("auto": the one recorded beside the model, else detected
    from the zip). ``env``: the env to run it on (its spaces must be the model's); None =
    the env recorded beside the model."""
    if algo not in ALGOS:
        raise ParameterError(f"algo must be one of {', '.join(ALGOS)}; got {algo!r}")
    p = model_file(path)
    observation_space, action_space, env_name = _env_spaces(p, env)
    return load_model(p, observation_space, action_space, algo, env_name)


def load_model_policy(path, algo: str = "auto", env=None) -> ModelPolicy:
    """A :class:`ModelPolicy` of a saved model, with its normalisation statistics if saved
    (JSON; a pickle beside the model is refused unread)."""
    p = model_file(path)
    normalization = model_normalization(p)
    model = load_model_for(p, algo, env)
    if normalization is not None and normalization.obs_rms.mean.shape != model.observation_space.shape:
        raise ParameterError(f"the normalisation statistics beside {str(p)!r} have shape "
                             f"{normalization.obs_rms.mean.shape}; the model's observations "
                             f"{model.observation_space.shape}")
    return ModelPolicy(model, normalization)


def make_policy(name: str, env, algo: str = "auto"):
    """A policy for ``env``: a scripted one by name (:func:`pneugym.control.policies.make_policy`)
    or a saved model (path or shipped agent, :func:`load_model_policy`)."""
    if name in SCRIPTED:
        return make_scripted_policy(name, env, algo)
    return load_model_policy(name, algo, env)
