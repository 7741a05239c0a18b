"""Scripted baselines for the reach tasks, and loading a saved stable-baselines3 model.

Every policy is called as ``policy(obs, info) -> action`` with the observation and ``info``
of the last ``reset``/``step``, and has ``reset(seed)`` (call it after each ``env.reset``):

* ``"random"`` -- uniform samples of the action space (seeded);
* ``"constant"`` (alias ``"static"``) -- the static inverse: the command whose steady state
  puts the tip on the target. The target is the steady tip of a uniform pressure, and the
  steady pose is monotonic in that pressure (Mechanics.steady_tip), so the inverse is
  ``info["target_pressure_pa"]``. BendReach: p_cmd = target pressure throughout.
  ValveReach (no static command exists): a switching regulator that keeps the inlet port
  at the target pressure (supply below it, vent above it, hold within +-1 % of p_max);
* ``"bangbang"`` -- full supply until the actuator holds the gas of the target's uniform
  state (``info["gas_mass_pa_m3"] >= info["target_gas_mass_pa_m3"]``: the switching time is
  found online from the mass balance, the model-based rule), then -- latched until the
  next reset -- the static pressure (BendReach) or hold (ValveReach: sealed, the gas then
  settles at the target pressure exactly, up to one control period's inflow);
* ``"pid"`` -- feedback with static feed-forward on the heading error. The tip heading is
  c * sum(p_n) (Eq. 19), so the heading error in units of N c p_max is the error of the
  mean bladder pressure, e = u* - mean(p_n) / p_max (u* = target pressure / p_max).
  BendReach: command u = u* + Kp e + Ki int(e dt) + Kd de/dt, clipped to [0, 1]
  (conditional integration: the integral is frozen while the command saturates in the
  error's direction), p_cmd = u p_max. ValveReach: the same PID without feed-forward,
  v = Kp e + Ki int(e dt) + Kd de/dt, drives a relay: supply if v > 1 % (of p_max), vent
  if v < -1 %, hold otherwise (the integral is clipped to +-1 s). Default gains
  :data:`PID_GAINS` (grid-searched by ``train/tune_pid.py`` on seeds 5000..5029, see
  docs/training.md).

``make_policy(name_or_path, env)`` builds any of them, or wraps a saved model (PPO or SAC
zip; a VecNormalize statistics file ``<model>.vecnormalize.pkl`` beside it is applied to the
observations when present).
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

from pneugym.errors import ParameterError

SCRIPTED = ("random", "constant", "static", "bangbang", "pid")
ALGOS = ("auto", "ppo", "sac")
VALVE_BAND = 0.01  # the ValveReach "constant" regulator's dead band, fraction of p_max
#: (Kp, Ki [1/s], Kd [s]) of the "pid" baseline per task (tuned by train/tune_pid.py).
PID_GAINS = {"bend": (2.0, 0.0, 0.0), "valve": (2.0, 0.0, 0.0)}
#: Suffix of the VecNormalize statistics saved beside a model zip.
VECNORMALIZE_SUFFIX = ".vecnormalize.pkl"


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
    """The static inverse (see the module docstring)."""

    def __init__(self, env):
        self.task, self.config = _task_of(env)

    def reset(self, seed=None):
        pass

    def _bend(self, pressure_pa):
        u = float(np.clip(pressure_pa / self.config.p_max_pa, 0.0, 1.0))
        return np.array([2.0 * u - 1.0], dtype=np.float32)

    def _valve_to(self, set_point_pa, info):
        band = VALVE_BAND * self.config.p_max_pa
        inlet = info["inlet_pressure_pa"]
        return 0 if inlet < set_point_pa - band else (2 if inlet > set_point_pa + band else 1)

    def __call__(self, obs, info):
        target = info["target_pressure_pa"]
        if self.task == "bend":
            return self._bend(target)
        return self._valve_to(target, info)


class BangBangPolicy(ConstantPolicy):
    """Full supply until the actuator holds the target's gas, then static (see above)."""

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


class PIDPolicy(ConstantPolicy):
    """Static feed-forward + PID on the mean-bladder-pressure (= heading) error."""

    def __init__(self, env, gains=None):
        super().__init__(env)
        kp, ki, kd = PID_GAINS[self.task] if gains is None else gains
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.dt = self.config.control_period_s
        self.reset()

    def reset(self, seed=None):
        self.integral = 0.0
        self.last_error = None

    def _error(self, info):
        p_max = self.config.p_max_pa
        u_target = info["target_pressure_pa"] / p_max
        error = u_target - float(np.mean(info["bladder_pressure_pa"])) / p_max
        deriv = 0.0 if self.last_error is None else (error - self.last_error) / self.dt
        self.last_error = error
        return u_target, error, deriv

    def set_point(self, info) -> float:
        """BendReach: the PID output u (fraction of p_max, in [0, 1]) for this step."""
        u_target, error, deriv = self._error(info)
        raw = u_target + self.kp * error + self.ki * (self.integral + error * self.dt) + self.kd * deriv
        u = float(np.clip(raw, 0.0, 1.0))
        if raw == u or (raw > 1.0) != (error > 0.0):  # conditional integration (anti-windup)
            self.integral += error * self.dt
        return u

    def valve_action(self, info) -> int:
        """ValveReach: 0 supply, 1 hold, 2 vent, by the relay on the PID output."""
        _, error, deriv = self._error(info)
        self.integral = float(np.clip(self.integral + error * self.dt, -1.0, 1.0))
        v = self.kp * error + self.ki * self.integral + self.kd * deriv
        return 0 if v > VALVE_BAND else (2 if v < -VALVE_BAND else 1)

    def __call__(self, obs, info):
        if self.task == "bend":
            return self._bend(self.set_point(info) * self.config.p_max_pa)
        return self.valve_action(info)


class ModelPolicy:
    """A saved stable-baselines3 model (deterministic actions), with optional VecNormalize
    observation statistics (``obs_rms``: an object with ``mean`` and ``var``)."""

    def __init__(self, model, obs_rms=None, clip_obs: float = 10.0, epsilon: float = 1e-8):
        self.model = model
        self.obs_rms, self.clip_obs, self.epsilon = obs_rms, float(clip_obs), float(epsilon)

    def reset(self, seed=None):
        pass

    def normalize(self, obs):
        if self.obs_rms is None:
            return obs
        z = (np.asarray(obs, dtype=np.float64) - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def __call__(self, obs, info):
        action, _ = self.model.predict(self.normalize(obs), deterministic=True)
        return action


def _model_file(path) -> Path:
    p = Path(path)
    if p.is_file():
        return p
    if p.with_suffix(".zip").is_file():
        return p.with_suffix(".zip")
    raise ParameterError(f"policy must be one of {', '.join(SCRIPTED)} or the path of a saved "
                         f"model; {str(path)!r} is neither")


def vecnormalize_path(model_path) -> Path:
    """Where the VecNormalize statistics of ``model_path`` (a .zip) are kept."""
    p = Path(model_path)
    if p.suffix == ".zip":
        p = p.with_suffix("")
    return p.with_name(p.name + VECNORMALIZE_SUFFIX)


def load_model(path, algo: str = "auto", env=None):
    """Load a saved SB3 model: PPO or SAC (``algo="auto"`` tries PPO, then SAC)."""
    if algo not in ALGOS:
        raise ParameterError(f"algo must be one of {', '.join(ALGOS)}; got {algo!r}")
    p = _model_file(path)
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


def load_model_policy(path, algo: str = "auto") -> ModelPolicy:
    """A :class:`ModelPolicy` of a saved model, with its VecNormalize statistics if saved."""
    model = load_model(path, algo)
    stats = vecnormalize_path(_model_file(path))
    if not stats.is_file():
        return ModelPolicy(model)
    with open(stats, "rb") as fh:  # a pickled VecNormalize (its venv is not pickled)
        vecnorm = pickle.load(fh)
    if not getattr(vecnorm, "norm_obs", True):
        return ModelPolicy(model)
    return ModelPolicy(model, vecnorm.obs_rms, vecnorm.clip_obs, vecnorm.epsilon)


def make_policy(name: str, env, algo: str = "auto"):
    """A policy for ``env`` by name (see the module docstring) or from a saved model path."""
    if name == "random":
        return RandomPolicy(env)
    if name in ("constant", "static"):
        return ConstantPolicy(env)
    if name == "bangbang":
        return BangBangPolicy(env)
    if name == "pid":
        return PIDPolicy(env)
    return load_model_policy(name, algo)
