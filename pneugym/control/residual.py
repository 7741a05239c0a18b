"""Residual RL on ``PneuGym/ArmReach-v0``: a wrapper that makes the actions residuals on a
baseline, u_k = clip(u_pid,k + s a_k, low, 1).

:class:`ResidualArm` (one env) and :class:`ResidualArmVector` (a batched vector env) install
a :class:`ResidualBase` -- one ``pid_ik`` controller (:class:`~pneugym.control.arm.ArmPID`
with ``inverse="ik"``) per arm -- in the env's action path (:meth:`pneugym.envs.arm.ArmCore.use_residual`):
the action becomes one residual per segment, a in [-1, 1]^S, so a = 0 is exactly ``pid_ik``
and a policy learns only the correction. The base runs inside the batched step, so a vector
env stays one solver call per step, and its memory is part of ``get_state`` (a copy or a
pickle continues bit for bit).

``gym.make("PneuGym/ArmReach-v0", residual_scale=s)`` (and ``gym.make_vec``) still works: the
registered entry points are :func:`make_arm_reach` and :func:`make_arm_reach_vector`, which
build the wrapper for that deprecated argument (model records and settings files name it).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from pneugym.control.arm import RESIDUAL_BASE_GAINS, ArmPID, segment_actions
from pneugym.errors import ParameterError, check_range, show


def check_residual_scale(value) -> float | None:
    """``residual_scale``: None (actions are pressures) or a number in (0, 1]."""
    if value is None:
        return None
    try:
        return check_range("residual_scale", value, 0.0, 1.0, low_open=True, scalar=True)
    except ParameterError:  # (one message, which also names None)
        raise ParameterError(f"residual_scale must be None or a number in (0, 1] (a fraction of "
                             f"p_max), got {show(value)}") from None


class ResidualBase:
    """The base controller of :class:`ResidualArm`: one :class:`~pneugym.control.arm.ArmPID`
    with ``inverse="ik"`` (the "arm_ik" gains: the ``pid_ik`` baseline) per arm of an ArmCore.
    An action a in [-1, 1]^S becomes the segment set points

        u_k = clip(u_pid,k + s a_k, low, 1)   (fractions of p_max; a pair: net, low = -1),

    so a = 0 is exactly ``pid_ik`` and a policy learns only the correction to it.
    """

    def __init__(self, core, scale: float):
        self.core, self.scale = core, float(scale)
        self.pids = [ArmPID(core, RESIDUAL_BASE_GAINS, inverse="ik") for _ in range(core.batch_size)]

    def reset(self, arms) -> None:
        for k in arms:
            self.pids[k].reset()

    def commands(self, residual: np.ndarray) -> np.ndarray:
        """(B, C) regulator commands (Pa) of (B, S) residuals in [-1, 1]."""
        core, out = self.core, []
        for k, pid in enumerate(self.pids):
            u = pid.command({"target_m": core.target[k], "bladder_pressure_pa": core.bladder_p[k]})
            u = np.clip(u + self.scale * residual[k], pid.low, 1.0)
            out.append(segment_actions(u, core.sides))
        return (np.asarray(out, dtype=float) + 1.0) * (0.5 * core.config.p_max_pa)

    def get_state(self) -> list:
        return [p.get_memory() for p in self.pids]

    def set_state(self, state) -> None:
        for p, memory in zip(self.pids, state):
            p.set_memory(memory)


def _arm_target(env):
    """The ArmReach env (single or vector) under ``env``'s wrappers; ParameterError otherwise."""
    from pneugym.envs.arm import ArmReachEnv, ArmReachVectorEnv

    target = env.unwrapped
    if not isinstance(target, (ArmReachEnv, ArmReachVectorEnv)):
        raise ParameterError(f"residual actions are ArmReach's; got {target!r}")
    return target


def _install(env, scale) -> float:
    scale = check_residual_scale(scale)
    if scale is None:
        raise ParameterError("residual_scale must be None or a number in (0, 1] (a fraction of "
                             "p_max), got None for a residual wrapper")
    _arm_target(env).use_residual(ResidualBase, scale)
    return scale


class ResidualArm(gym.Wrapper):
    """ArmReach with residual actions on ``pid_ik`` (see the module docstring): ``scale`` s in
    (0, 1]; the action space becomes Box(-1, 1, (S,)). The wrapped env's actions are residuals
    from then on (the base sits in its action path, so its state and pickles keep it)."""

    def __init__(self, env, scale: float):
        self.scale = _install(env, scale)
        super().__init__(env)


class ResidualArmVector(gym.vector.VectorWrapper):
    """:class:`ResidualArm` for the batched vector env (one base controller per arm)."""

    def __init__(self, env, scale: float):
        self.scale = _install(env, scale)
        super().__init__(env)


def make_arm_reach(residual_scale=None, **kwargs):
    """The registered entry point of ``PneuGym/ArmReach-v0``: the env, wrapped in
    :class:`ResidualArm` when the deprecated ``residual_scale`` is given."""
    from pneugym.envs.arm import ArmReachEnv

    scale = check_residual_scale(residual_scale)
    env = ArmReachEnv(**kwargs)
    return env if scale is None else ResidualArm(env, scale)


def make_arm_reach_vector(residual_scale=None, **kwargs):
    """The registered vector entry point of ``PneuGym/ArmReach-v0`` (see :func:`make_arm_reach`)."""
    from pneugym.envs.arm import ArmReachVectorEnv

    scale = check_residual_scale(residual_scale)
    env = ArmReachVectorEnv(**kwargs)
    return env if scale is None else ResidualArmVector(env, scale)


__all__ = ["ResidualArm", "ResidualArmVector", "ResidualBase", "check_residual_scale", "make_arm_reach",
           "make_arm_reach_vector"]
