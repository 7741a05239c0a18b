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
  v = Kp e + Ki int(e dt) + Kd de/dt, drives a relay: supply if v > band (default 1 % of
  p_max), vent if v < -band, hold otherwise (the integral is clipped to +-1 s). Default gains
  :data:`PID_GAINS` (by the tuning protocol on the tuning seeds, docs/benchmark.md).

On ``PneuGym/Track-v0`` (the target moves) ``"constant"``/``"static"`` commands the
target's pressure now, ``"pid"`` is :class:`pneugym.control.PIDFeedForward` (lead
feed-forward + PID on the tip heading, gains tuned on seeds 5000..5029 for Track) and
``"bangbang"`` is refused. ``"mpc"`` (BendReach, Track) is :class:`pneugym.control.MPC`:
shooting over candidate command sequences with pneugym's own solver as the model, from the
plant's exact state (privileged); ``"mpc_estimated"`` is the same MPC from the state of
:class:`pneugym.control.estimator.StateEstimator`, which reads the observation only.

Where the compliance is randomised (``PneuGym/BendReachUncertain-v0``) the target pressure
would give the episode's c away, so ``"static"`` is the inverse of the *nominal* c and
``"pid"`` is PIDFeedForward with the nominal-c feed-forward (docs/uncertain.md); ``"mpc"``
keeps its privileged copy of the plant (c included), and ``"identify"`` is
:class:`pneugym.control.identify.IdentifyThenAct`: fill at full supply while estimating c
from the tip's response, switch at a tuned share of the target's gas, hold with PI. On ``PneuGym/ArmReach-v0``
``"static"``, ``"pid"`` and ``"mpc"`` are :mod:`pneugym.control.arm`'s (privileged: they read
the target's segment pressures), and ``"pid_ik"`` is the PID whose set point is the inverse
kinematics of the target's position (what the agent also sees).

``make_policy(name_or_path, env)`` builds any of them, or wraps a saved model (a zip of any
algorithm of :data:`ALGOS`, loaded by :mod:`pneugym.sb3` without unpickling anything; its
``<model>.vecnormalize.json`` statistics are applied to the observations when present, a
``<model>.vecnormalize.pkl`` is refused unread). A model runs only on the env recorded
beside it (``<model>.env.json``, :func:`policy_env`) and with the spaces it was trained
with. See docs/models.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pneugym.errors import ParameterError, check_range
from pneugym.resources import resolve, shipped_names

SCRIPTED = ("random", "constant", "static", "bangbang", "pid", "pid_ik", "mpc", "identify",
            "mpc_estimated")
#: "auto" and the SB3 algorithms of :data:`pneugym.sb3.ALGORITHMS` (kept here: no SB3 import)
ALGOS = ("auto", "ppo", "a2c", "sac", "td3", "ddpg", "dqn")
DEFAULT_ENV = "PneuGym/BendReach-v0"
VALVE_BAND = 0.01  # the ValveReach "constant" regulator's dead band, fraction of p_max
#: (Kp, Ki [1/s], Kd [s][, relay band, fraction of p_max]) of the "pid" baseline per task:
#: the tuning protocol (``pneugym baselines tune``, 200 evaluations of 32 tuning episodes;
#: docs/benchmark.md). The earlier grid search had Kp = 2 for both, band 1 %.
PID_GAINS = {"bend": (2.5, 0.0, 0.0), "valve": (3.9, 0.0, 0.0, 0.0198)}
#: Suffix of the VecNormalize statistics saved beside a model zip (JSON, never a pickle).
VECNORMALIZE_SUFFIX = ".vecnormalize.json"


def _task_of(env):
    """The task (a ReachTask) and the config of a reach environment."""
    from pneugym.envs.tasks import ReachTask

    unwrapped = env.unwrapped
    task = getattr(unwrapped, "task", None)
    if not isinstance(task, ReachTask):
        raise ParameterError(f"scripted policies need a PneuGym reach environment, got {unwrapped!r}")
    return task, unwrapped.config


def _regulated(task) -> bool:
    """Whether the task commands the inlet pressure (BendReach) rather than a valve."""
    from pneugym.envs.tasks import BendTask

    return isinstance(task, BendTask)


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
        self.regulated = _regulated(self.task)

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
        if self.regulated:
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
        if self.regulated:
            return self._bend(self.config.p_max_pa if filling else info["target_pressure_pa"])
        return 0 if filling else 1


class PIDPolicy(ConstantPolicy):
    """Static feed-forward + PID on the mean-bladder-pressure (= heading) error."""

    def __init__(self, env, gains=None):
        super().__init__(env)
        gains = PID_GAINS[self.task.name] if gains is None else tuple(gains)
        if len(gains) not in (3, 4):
            raise ParameterError(f"gains must be (kp, ki, kd[, band]), got {gains!r}")
        kp, ki, kd = gains[:3]
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        band = gains[3] if len(gains) == 4 else VALVE_BAND
        self.band = check_range("band", band, 0.0, 1.0, low_open=True)  # ValveReach relay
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
        return 0 if v > self.band else (2 if v < -self.band else 1)

    def __call__(self, obs, info):
        if self.regulated:
            return self._bend(self.set_point(info) * self.config.p_max_pa)
        return self.valve_action(info)


class ModelPolicy:
    """A saved stable-baselines3 model (deterministic actions), with the VecNormalize
    statistics it was trained with (a :class:`pneugym.sb3.Normalization`, or None)."""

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


def vecnormalize_path(model_path) -> Path:
    """Where the VecNormalize statistics of ``model_path`` (a .zip) are kept (JSON)."""
    from pneugym.sb3 import normalization_path

    return normalization_path(model_path)


def is_model(name: str) -> bool:
    """Whether ``name`` is a saved model's path rather than a scripted policy's name."""
    return name not in SCRIPTED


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
    from pneugym.sb3 import read_model_record, record_path

    path = model_file(name)
    record = read_model_record(path)
    if record is None:
        return env_id or default_env, settings
    if env_id is not None and env_id != record.env_id:
        raise ParameterError(f"env {env_id!r} is not the env {record.env_id!r} that policy "
                             f"{name!r} was trained on ({record_path(path)}); leave env out to "
                             f"use the recorded one")
    from pneugym.settings import merge_make_kwargs

    return record.env_id, merge_make_kwargs(record.env_kwargs, settings)


def _env_spaces(path, env):
    """The observation and action spaces to load ``path`` for, and the env's name; with no
    env, those of the env recorded beside the model."""
    from pneugym.sb3 import read_model_record, record_path

    record = read_model_record(path)
    if env is None:
        if record is None:
            raise ParameterError(f"policy {str(path)!r} has no {record_path(path).name} beside it: "
                                 f"pass the env to load it for")
        import gymnasium as gym

        made = gym.make(record.env_id, **record.env_kwargs)
        made.close()
        return made.observation_space, made.action_space, record.env_id
    spec_id = getattr(getattr(env, "spec", None), "id", None)
    if record is not None and spec_id is not None and spec_id != record.env_id:
        raise ParameterError(f"policy {str(path)!r} was trained on {record.env_id} "
                             f"({record_path(path).name}); refusing to run it on {spec_id}")
    return env.observation_space, env.action_space, spec_id or repr(env.unwrapped)


def load_model(path, algo: str = "auto", env=None):
    """Load a saved SB3 model without unpickling anything (see :mod:`pneugym.sb3`).

    ``algo``: one of :data:`ALGOS` ("auto": the one recorded beside the model, else detected
    from the zip). ``env``: the env to run it on (its spaces must be the model's); None =
    the env recorded beside the model."""
    if algo not in ALGOS:
        raise ParameterError(f"algo must be one of {', '.join(ALGOS)}; got {algo!r}")
    p = model_file(path)
    from pneugym import sb3

    observation_space, action_space, env_name = _env_spaces(p, env)
    return sb3.load_model(p, observation_space, action_space, algo, env_name)


def load_model_policy(path, algo: str = "auto", env=None) -> ModelPolicy:
    """A :class:`ModelPolicy` of a saved model, with its normalisation statistics if saved
    (JSON; a pickle beside the model is refused unread)."""
    from pneugym.sb3 import model_normalization

    p = model_file(path)
    normalization = model_normalization(p)
    model = load_model(p, algo, env)
    if normalization is not None and normalization.obs_rms.mean.shape != model.observation_space.shape:
        raise ParameterError(f"the normalisation statistics beside {str(p)!r} have shape "
                             f"{normalization.obs_rms.mean.shape}; the model's observations "
                             f"{model.observation_space.shape}")
    return ModelPolicy(model, normalization)


#: The scripted policies ArmReach has (pneugym.control.arm).
ARM_POLICIES = ("static", "constant", "pid", "pid_ik", "mpc")


def make_policy(name: str, env, algo: str = "auto"):
    """A policy for ``env`` by name (see the module docstring) or from a saved model path."""
    if name == "random":
        return RandomPolicy(env)
    from pneugym.control import arm

    if arm.is_arm(env) and name in ARM_POLICIES:
        if name == "pid_ik":  # the set point from the target's position, not its pressures
            return arm.ArmPID(env, inverse="ik")
        return {"static": arm.ArmStatic, "constant": arm.ArmStatic, "pid": arm.ArmPID,
                "mpc": arm.ArmMPC}[name](env)
    if name == "pid_ik":
        raise ParameterError("policy pid_ik is ArmReach's (the inverse kinematics of an arm); use pid")
    if name in ("constant", "static"):
        from pneugym.control.pid import PIDFeedForward, default_feedforward

        if default_feedforward(env) == "nominal":  # c unknown: the inverse of the nominal c
            return PIDFeedForward(env, (0.0, 0.0, 0.0, 0.0), "nominal")
        return ConstantPolicy(env)
    track = getattr(getattr(env.unwrapped, "task", None), "name", None) == "track"
    if name == "bangbang":
        if track:
            raise ParameterError("policy bangbang needs a fixed target; Track's moves (use pid or mpc)")
        return BangBangPolicy(env)
    if name == "pid":
        from pneugym.control.pid import PIDFeedForward, default_feedforward

        feedforward = default_feedforward(env)
        if track or feedforward == "nominal":  # c unknown: the target pressure would give it away
            return PIDFeedForward(env, feedforward=feedforward)
        return PIDPolicy(env)
    if name == "identify":
        from pneugym.control.identify import IdentifyThenAct

        return IdentifyThenAct(env)
    if name == "mpc":
        from pneugym.control import MPC

        return MPC(env)
    if name == "mpc_estimated":  # non-privileged: plans from pneugym.control.estimator's state
        from pneugym.control.estimator import EstimatedMPC

        return EstimatedMPC(env)
    return load_model_policy(name, algo, env)
