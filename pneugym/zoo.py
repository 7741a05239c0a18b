"""RL Baselines3 Zoo hyperparameter files as ``pneugym train`` configs.

A Zoo file (``hyperparams/ppo.yml``) maps env ids to tables of hyperparameters::

    PneuGym/BendReach-v0:
      n_envs: 16
      n_timesteps: !!float 3e6
      policy: 'MlpPolicy'
      normalize: true                     # or "{'norm_obs': True, 'norm_reward': False}"
      n_steps: 120
      learning_rate: lin_3e-4             # linear decay from 3e-4
      policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1)"

:func:`config_from_zoo` turns the table of one env id into the keys of
:mod:`pneugym.training`: ``n_envs`` -> ``num_envs``, ``n_timesteps`` -> ``total_timesteps``,
``normalize`` -> ``vecnormalize``, ``frame_stack`` -> the env's own ``frame_stack``, the rest
into ``algo_kwargs``. The algorithm is the file's name (``ppo.yml``) unless the config sets
``algo``. Python in a string is never run: ``policy_kwargs`` and ``normalize`` strings are read
as literals (``dict(...)`` of literals); a Zoo key pneugym has no equivalent for
(``env_wrapper``, ``callback``, ...) is refused by name.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

from pneugym.errors import ParameterError

ZOO_SUFFIXES = (".yml", ".yaml")
#: Zoo key -> pneugym training config key, for the keys taken as they are (n_timesteps,
#: normalize, policy_kwargs and frame_stack are converted, see config_from_zoo)
RENAMED = {"n_envs": "num_envs", "policy": "policy"}
#: Zoo keys that wrap the env or the run in code pneugym does not load
REFUSED = ("env_wrapper", "vec_env_wrapper", "callback", "normalize_kwargs", "eval_env_wrapper",
           "env_kwargs", "replay_buffer_class", "replay_buffer_kwargs", "noise_type", "noise_std")
#: at most this many characters in a Zoo file (they are a few hundred lines)
MAX_ZOO_BYTES = 1_000_000


def is_zoo_file(path) -> bool:
    return Path(path).suffix in ZOO_SUFFIXES


def _yaml(path: Path):
    try:
        import yaml
    except ImportError:  # pragma: no cover - pyyaml comes with the train extra
        raise ParameterError(f"--config {path}: a Zoo .yml file needs pyyaml (pip install pyyaml)") from None
    try:
        if path.stat().st_size > MAX_ZOO_BYTES:
            raise ParameterError(f"--config {path}: a Zoo file holds at most {MAX_ZOO_BYTES} bytes")
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ParameterError(f"--config {str(path)!r}: cannot read it ({exc.strerror})") from None
    except (yaml.YAMLError, RecursionError) as exc:
        raise ParameterError(f"--config {path}: not a readable YAML file ({str(exc).splitlines()[0]})") from None


def _literal(where: str, text: str):
    """A Python literal, or ``dict(key=literal, ...)``, read without running anything."""
    try:
        node = ast.parse(text.strip(), mode="eval").body
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" \
                and not node.args:
            return {kw.arg: ast.literal_eval(kw.value) for kw in node.keywords}
        return ast.literal_eval(node)
    except (ValueError, SyntaxError, TypeError, RecursionError, MemoryError):
        raise ParameterError(f"{where}: {text!r} is not a literal pneugym can read (numbers, strings, "
                             f"lists and dict(...) of them; classes such as nn.ReLU are not loaded)") from None


def _schedule(where: str, value):
    """Zoo's ``lin_<v>`` (linear decay from v) as pneugym's ``linear:<v>``."""
    if isinstance(value, str) and value.startswith("lin_"):
        return "linear:" + value[4:]
    return value


def _table(data, path: Path, env_id) -> tuple[str, dict]:
    if not isinstance(data, dict) or not data:
        raise ParameterError(f"--config {path}: a Zoo file maps env ids to hyperparameter tables")
    if env_id is None:
        if len(data) != 1:
            raise ParameterError(f"--config {path}: it has tables for {', '.join(map(str, data))}; pick one "
                                 f"with --set env_id=ID")
        env_id = next(iter(data))
    if env_id not in data:
        raise ParameterError(f"--config {path}: no table for env {env_id!r}; it has {', '.join(map(str, data))}")
    table = data[env_id]
    if not isinstance(table, dict):
        raise ParameterError(f"--config {path}: {env_id}: must be a table of hyperparameters")
    return env_id, table


def config_from_zoo(path, env_id: str | None = None) -> dict:
    """The ``pneugym train`` config keys of the Zoo file ``path``'s table for ``env_id``
    (None: the file's only table); see the module docstring."""
    path = Path(path)
    env_id, table = _table(_yaml(path), path, env_id)
    out: dict = {"env_id": env_id, "algo_kwargs": {}, "env_kwargs": {}}
    if path.stem in ("ppo", "a2c", "sac", "td3", "ddpg", "dqn"):
        out["algo"] = path.stem
    for key, value in table.items():
        where = f"--config {path}: {env_id}.{key}"
        if key in REFUSED:
            raise ParameterError(f"{where}: pneugym has no equivalent of this Zoo key (its envs take "
                                 f"their settings as env_kwargs in a JSON config, docs/training.md)")
        if key == "frame_stack":
            out["env_kwargs"]["frame_stack"] = value
        elif key == "normalize":
            value = _literal(where, value) if isinstance(value, str) else value
            out["vecnormalize"] = ({} if value is True else None if value is False else value)
        elif key == "policy_kwargs":
            out["policy_kwargs"] = _literal(where, value) if isinstance(value, str) else value
        elif key == "n_timesteps":
            if not (isinstance(value, (int, float)) and math.isfinite(value) and float(value).is_integer()):
                raise ParameterError(f"{where}: must be a whole number of steps, got {value!r}")
            out["total_timesteps"] = int(value)
        elif key in RENAMED:
            out[RENAMED[key]] = value
        else:
            value = _schedule(where, value)
            if isinstance(value, str) and value.startswith("linear:") and key != "learning_rate":
                raise ParameterError(f"{where}: a linear schedule is read for learning_rate only")
            out["algo_kwargs"][key] = value
    return out
