"""Scripted baselines for the reach tasks, and loading a saved stable-baselines3 model.

Every policy is called as ``policy(obs, info) -> action`` with the observation and ``info``
of the last ``reset``/``step``, and has ``reset(seed)``:

* ``"random"`` -- uniform samples of the action space (seeded);
* ``"constant"`` -- the static inverse: the command whose steady state puts the tip on the
  target, read from ``info["target_pressure_pa"]``. BendReach: p_cmd = target pressure
  throughout. ValveReach (no static command exists): a switching regulator that keeps
  the inlet port at the target pressure (supply below it, vent above it, hold within
  +-1 % of p_max);
* ``"bangbang"`` -- full supply until the actuator holds the gas of the target's uniform
  state (``info["gas_mass_pa_m3"] >= info["target_gas_mass_pa_m3"]``: the switching time is
  found online), then -- latched until the next reset -- the static pressure (BendReach)
  or hold (ValveReach: sealed, the gas then settles at the target pressure exactly, up to
  one control period's inflow).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pneugym.errors import ParameterError

SCRIPTED = ("random", "constant", "bangbang")
ALGOS = ("auto", "ppo", "sac")
VALVE_BAND = 0.01  # the ValveReach "constant" regulator's dead band, fraction of p_max


def _task_of(env):
    unwrapped = env.unwrapped
    task = getattr(unwrapped, "task", None)
    if task not in ("bend", "valve"):
        raise ParameterError(f"scripted policies need a PneuGym reach environment, got {unwrapped!r}")
    return task, unwrapped.config


class RandomPolicy:
    def __init__(self, env):
        self.space = env.action_space

    def reset(self, seed=None):
        self.space.seed(seed)

    def __call__(self, obs, info):
        return self.space.sample()


class ConstantPolicy:
    def __init__(self, env):
        self.task, self.config = _task_of(env)

    def reset(self, seed=None):
        pass

    def _bend(self, pressure_pa):
        u = pressure_pa / self.config.p_max_pa
        return np.array([2.0 * u - 1.0], dtype=np.float32)

    def __call__(self, obs, info):
        target = info["target_pressure_pa"]
        if self.task == "bend":
            return self._bend(target)
        band = VALVE_BAND * self.config.p_max_pa
        inlet = info["inlet_pressure_pa"]
        return 0 if inlet < target - band else (2 if inlet > target + band else 1)


class BangBangPolicy(ConstantPolicy):
    def reset(self, seed=None):
        self.switched = False

    def __call__(self, obs, info):
        # latched: once switched it stays (the gas that flows back out through a regulator
        # at the static pressure must not trigger a refill)
        self.switched = getattr(self, "switched", False) or (
            info["gas_mass_pa_m3"] >= info["target_gas_mass_pa_m3"])
        filling = not self.switched
        if self.task == "bend":
            return self._bend(self.config.p_max_pa if filling else info["target_pressure_pa"])
        return 0 if filling else 1


class ModelPolicy:
    """A saved stable-baselines3 model (deterministic actions)."""

    def __init__(self, model):
        self.model = model

    def reset(self, seed=None):
        pass

    def __call__(self, obs, info):
        action, _ = self.model.predict(obs, deterministic=True)
        return action


def load_model(path, algo: str = "auto", env=None):
    """Load a saved SB3 model: PPO or SAC (``algo="auto"`` tries PPO, then SAC)."""
    if algo not in ALGOS:
        raise ParameterError(f"algo must be one of {', '.join(ALGOS)}; got {algo!r}")
    p = Path(path)
    if not (p.is_file() or p.with_suffix(".zip").is_file()):
        raise ParameterError(f"policy must be one of {', '.join(SCRIPTED)} or the path of a saved "
                             f"model; {str(path)!r} is neither")
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": [PPO], "sac": [SAC], "auto": [PPO, SAC]}[algo]
    errors = []
    for cls in classes:
        try:
            return cls.load(str(p), env=env, device="cpu")
        except Exception as exc:  # the wrong algorithm fails while rebuilding the policy
            errors.append(f"{cls.__name__}: {exc}")
    raise ParameterError(f"could not load {str(path)!r} as {' or '.join(c.__name__ for c in classes)} "
                         f"({'; '.join(errors)})")


def make_policy(name: str, env, algo: str = "auto"):
    """A policy for ``env`` by name (see the module docstring) or from a saved model path."""
    if name == "random":
        return RandomPolicy(env)
    if name == "constant":
        return ConstantPolicy(env)
    if name == "bangbang":
        return BangBangPolicy(env)
    return ModelPolicy(load_model(name, algo))
