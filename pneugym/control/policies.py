"""Scripted baselines for the reach tasks, made by name.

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
  p_max), vent if v < -band, hold otherwise (the integral is clipped to +-1 s). Both are
  :class:`~pneugym.control.pid.PIDFeedForward` with ``measure="pressure"``
  (:class:`~pneugym.control.pid.PIDPolicy`); default gains: the "bend_pressure" and "valve"
  entries of :data:`pneugym.control.pid.GAINS` (by the tuning protocol on the tuning seeds,
  docs/benchmark.md).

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

On a ``PneuGym/Robot-v0`` driven by 3/2 valves only (``robot_tank_arm.toml``), ``"relay"``,
``"relay_seq"``, ``"relay_hys"`` and ``"schedule"`` are :mod:`pneugym.control.valves`' (docs/network_task.md).

``make_policy(name, env)`` builds any of them. A saved model (a zip, or a shipped agent) is
the model layer's: :func:`pneugym.sb3.make_policy` takes a scripted name or a model path.
"""

from __future__ import annotations

import numpy as np

from pneugym.control.pid import VALVE_BAND, PIDPolicy, reach_task
from pneugym.errors import ParameterError

SCRIPTED = ("random", "constant", "static", "bangbang", "pid", "pid_ik", "mpc", "identify",
            "mpc_estimated", "relay", "relay_seq", "relay_hys", "schedule")
#: "auto" and the SB3 algorithms of :data:`pneugym.sb3.ALGORITHMS` (kept here: no SB3 import)
ALGOS = ("auto", "ppo", "a2c", "sac", "td3", "ddpg", "dqn")
DEFAULT_ENV = "PneuGym/BendReach-v0"
#: The scripted policies ArmReach has (pneugym.control.arm).
ARM_POLICIES = ("static", "constant", "pid", "pid_ik", "mpc")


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
        self.task, self.config = reach_task(env)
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


def is_model(name: str) -> bool:
    """Whether ``name`` is a saved model's path rather than a scripted policy's name."""
    return name not in SCRIPTED


def make_policy(name: str, env, algo: str = "auto"):
    """A scripted policy for ``env`` by name (see the module docstring); a saved model's path
    is :func:`pneugym.sb3.make_policy`'s (``algo`` is accepted for the same signature)."""
    if name == "random":
        return RandomPolicy(env)
    if name in ("relay", "relay_seq", "relay_hys", "schedule"):  # 3/2 valves (pneugym.control.valves)
        from pneugym.control.valves import make_valve_policy

        return make_valve_policy(name, env)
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
    raise ParameterError(f"policy must be one of {', '.join(SCRIPTED)}, got {name!r}; a saved model "
                         f"(or a shipped agent) loads with pneugym.sb3.make_policy")


__all__ = ["ALGOS", "ARM_POLICIES", "DEFAULT_ENV", "SCRIPTED", "BangBangPolicy", "ConstantPolicy",
           "RandomPolicy", "is_model", "make_policy"]
