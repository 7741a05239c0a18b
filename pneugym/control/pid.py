"""PID with feed-forward on the tip heading, for the regulator-fed tasks (Track, BendReach).

The tip heading is c * sum(p_n) (Eq. 19), so the heading error in units of N c p_max is the
error of the mean bladder pressure, read here from the tip alone (every observation set
has it): e = u*(t) - heading / (N c p_max), u*(t) = target pressure / p_max. The command is

    u = u*(t + lead) + Kp e + Ki int(e dt) + Kd D,  clipped to [0, 1],

where D is de/dt through a first-order filter of time constant tau_d (backward Euler:
D_k = (tau_d D_{k-1} + e_k - e_{k-1}) / (tau_d + dt); tau_d = 0 is the raw difference
quotient), with conditional integration (the integral is frozen while the command saturates in the
error's direction). The feed-forward u*(t + lead) is the target's static pressure a lead
time ahead (on Track, the task's own signal, which the observation previews up to 1 s
ahead: lead is at most :data:`MAX_LEAD_S`; on BendReach it is constant).

Where the compliance c is unknown (``randomize_compliance``, as in
``PneuGym/BendReachUncertain-v0``) the target's pressure gives c away, so the controller
uses ``feedforward="nominal"``: the target's heading from its position alone (a chain of N
equal joint angles phi has its tip at angle (N + 1) phi / 2 from the base, so phi = 2
atan2(y, x) / (N + 1) and the heading is N phi, whatever c is), the error is the heading
error over N c_nom p_max, and the feed-forward is the target heading over N c_nom p_max with
the *nominal* c_nom: wrong by the unknown factor, which only the feedback (Ki) removes.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from pneugym.errors import ParameterError, check_nonnegative
from pneugym.seeds import TUNING

#: (Kp, Ki [1/s], Kd [s], lead [s]) per task (a fifth entry, if any: the derivative
#: filter's time constant tau_d [s], default 0). "track": the tuning protocol
#: (:mod:`pneugym.control.tuning`, ``pneugym baselines tune --env PneuGym/Track-v0``, 320
#: evaluations of 32 tuning episodes, docs/tracking.md); "bend": the grid search of
#: ``train/tune_pid.py`` on seeds 5000..5029; "bend_nominal": the nominal-c controller on
#: ``PneuGym/BendReachUncertain-v0`` (docs/uncertain.md).
GAINS = {"track": (4.90, 0.0, 0.529, 0.251, 0.0088), "bend": (2.0, 0.0, 0.0, 0.0),
         "bend_nominal": (5.67, 197.0, 0.00387, 0.0, 0.217)}
#: The feed-forward modes of :class:`PIDFeedForward`.
FEEDFORWARDS = ("target_pressure", "nominal")
#: The observation's preview horizon (s): the feed-forward looks no further ahead.
MAX_LEAD_S = 1.0
#: The default search grid of :func:`tune`.
GRID = {"kp": (0.0, 1.0, 2.0, 4.0, 8.0, 16.0), "ki": (0.0, 1.0, 4.0), "kd": (0.0, 0.05),
        "lead": (0.0, 0.1, 0.25, 0.5, 1.0)}


def saturate(raw: float, error: float, integral: float, dt: float) -> tuple[float, float]:
    """(the command ``raw`` clipped to [0, 1], the integral of the error after this step):
    conditional integration, so the integral is frozen while the command saturates in the
    error's direction (anti-windup)."""
    u = float(np.clip(raw, 0.0, 1.0))
    if raw == u or (raw > 1.0) != (error > 0.0):
        integral += error * dt
    return u, integral


def regulated_task(env):
    """The task and config of a regulator-fed PneuGym env (BendReach, Track); ParameterError
    naming the env otherwise."""
    from pneugym.envs.tasks import BendTask

    unwrapped = env.unwrapped
    task = getattr(unwrapped, "task", None)
    if not isinstance(task, BendTask):
        raise ParameterError(f"env must be a regulator-fed PneuGym env (BendReach, Track), got "
                             f"{unwrapped!r}")
    return task, unwrapped.config


def target_fraction(task, info, ahead_s: float = 0.0) -> float:
    """u* (target pressure / p_max) ``ahead_s`` s after ``info["time_s"]``."""
    if hasattr(task, "target_fraction"):
        return float(task.target_fraction(0, info["time_s"] + ahead_s))
    return info["target_pressure_pa"] / task.config.p_max_pa


class PIDFeedForward:
    """Feed-forward + PID on the heading error (see the module docstring); ``gains`` =
    (Kp, Ki 1/s, Kd s, lead s[, tau_d s]), default :data:`GAINS` of the env's task."""

    def __init__(self, env, gains=None, feedforward: str = "target_pressure"):
        self.task, self.config = regulated_task(env)
        if feedforward not in FEEDFORWARDS:
            raise ParameterError(f"feedforward must be one of {', '.join(FEEDFORWARDS)}, got {feedforward!r}")
        if feedforward == "nominal" and self.task.name != "bend":
            raise ParameterError("feedforward='nominal' is for BendReach (a fixed target)")
        self.nominal = feedforward == "nominal"
        key = "bend_nominal" if self.nominal else self.task.name
        gains = GAINS.get(key, GAINS["bend"]) if gains is None else tuple(gains)
        if len(gains) not in (4, 5):
            raise ParameterError(f"gains must be (kp, ki, kd, lead[, tau_d]), got {gains!r}")
        kp, ki, kd, lead = gains[:4]
        self.tau_d = check_nonnegative("tau_d", gains[4] if len(gains) == 5 else 0.0, "s")
        self.kp = check_nonnegative("kp", kp)
        self.ki = check_nonnegative("ki", ki)
        self.kd = check_nonnegative("kd", kd)
        self.lead = check_nonnegative("lead", lead, "s")
        if self.lead > MAX_LEAD_S:
            raise ParameterError(f"lead must be in [0, {MAX_LEAD_S}] s (the preview), got {lead!r}")
        cfg = self.config
        self.dt = cfg.control_period_s
        self.full_bend = cfg.n_bladders * cfg.compliance * cfg.p_max_pa  # rad at u = 1, nominal c
        self._physics = env.unwrapped.core.physics
        self.reset()

    def reset(self, seed=None):
        self.integral = 0.0
        self.last_error = None
        self.deriv = 0.0

    def _bend_scale(self) -> float:
        """N c p_max (rad) of the heading error: with the episode's c where the feed-forward
        is the target's pressure (consistent with it: zero error on the target), with the
        nominal c otherwise."""
        if self.nominal:
            return self.full_bend
        cfg = self.config
        return cfg.n_bladders * float(self._physics.compliance[0]) * cfg.p_max_pa

    def _feedforward(self, info, ahead_s: float) -> float:
        """u* a lead ``ahead_s`` ahead: the target's pressure fraction, or (nominal) its
        geometric heading over N c_nom p_max."""
        if not self.nominal:
            return target_fraction(self.task, info, ahead_s)
        x, y = info["target_m"]
        n = self.config.n_bladders
        return 2.0 * n * math.atan2(y, x) / (n + 1) / self.full_bend

    def command(self, info) -> float:
        """The set point u in [0, 1] (fraction of p_max) for this step."""
        error = self._feedforward(info, 0.0) - info["tip_heading_rad"] / self._bend_scale()
        if self.last_error is not None:  # first-order filtered difference quotient
            self.deriv = (self.tau_d * self.deriv + error - self.last_error) / (self.tau_d + self.dt)
        self.last_error = error
        raw = (self._feedforward(info, self.lead) + self.kp * error
               + self.ki * (self.integral + error * self.dt) + self.kd * self.deriv)
        u, self.integral = saturate(raw, error, self.integral, self.dt)
        return u

    def __call__(self, obs, info):
        return np.array([2.0 * self.command(info) - 1.0], dtype=np.float32)


def default_feedforward(env) -> str:
    """"nominal" where the env randomises the compliance (its target pressure would give c
    away), else "target_pressure"."""
    return "nominal" if tuple(env.unwrapped.config.randomize_compliance) != (1.0, 1.0) else "target_pressure"


def episode_scores(env, policy, episodes: int, seed: int):
    """(returns, mean distances) of ``policy`` over episodes ``seed`` .. ``seed + episodes - 1``
    (one reset seed each): what the gain searches score."""
    returns, distances = [], []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        policy.reset(seed + i)
        ret, dist, done = 0.0, [], False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs, info))
            ret += float(reward)
            dist.append(info["distance"])
            done = terminated or truncated
        returns.append(ret)
        distances.append(float(np.mean(dist)))
    return returns, distances


def tune(env, episodes: int = 30, seed: int = TUNING.start, grid=None, log=None):
    """Grid search of (Kp, Ki, Kd, lead) by mean return over episodes ``seed`` ..
    ``seed + episodes - 1`` (disjoint from the evaluation seeds 0..99). Returns (best row,
    rows), each row a dict of the gains and ``return_mean``, ``distance_mean``."""
    grid = {**GRID, **(grid or {})}
    rows = []
    for kp, ki, kd, lead in itertools.product(grid["kp"], grid["ki"], grid["kd"], grid["lead"]):
        policy = PIDFeedForward(env, (kp, ki, kd, lead), default_feedforward(env))
        returns, distances = episode_scores(env, policy, episodes, seed)
        rows.append({"kp": kp, "ki": ki, "kd": kd, "lead": lead,
                     "return_mean": float(np.mean(returns)), "distance_mean": float(np.mean(distances))})
        if log is not None:
            log(rows[-1])
    return max(rows, key=lambda r: r["return_mean"]), rows
