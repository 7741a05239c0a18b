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

The same class is the ``"pid"`` baseline of BendReach and ValveReach (``measure="pressure"``:
the error of the mean bladder pressure, e = u* - mean(p_n) / p_max, read from the info, with
the static feed-forward u*; :class:`PIDPolicy` builds it from the older gain tuples). On
ValveReach (a 3-way valve) the output drives a relay instead of a regulator: v = Kp e + Ki
int(e dt) + Kd D (no feed-forward; the integral clipped to +-1 s) is supply if v > band,
vent if v < -band, hold otherwise.

The law itself -- feed-forward, P, I with conditional integration, filtered D, output
limits -- is :class:`PID` (scalar or one channel per array entry: ArmReach's per-segment
controller is the same law); every gain set is in the one table :data:`GAINS`.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import numpy as np

from pneugym.errors import ParameterError, check_nonnegative, check_range
from pneugym.seeds import TUNING


class Gains(NamedTuple):
    """One gain set: Kp, Ki [1/s], Kd [s], the feed-forward lead [s], the derivative filter's
    time constant tau_d [s] and, for a relay (ValveReach), its band (fraction of p_max)."""

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    lead: float = 0.0
    tau_d: float = 0.0
    band: float | None = None


#: The one gain table of every PID baseline, per controller and task.
#: "track": the tuning protocol (:mod:`pneugym.control.tuning`, ``pneugym baselines tune --env
#: PneuGym/Track-v0``, 320 evaluations of 32 tuning episodes, docs/tracking.md); "bend": heading
#: feedback on BendReach, the grid search of ``train/tune_pid.py`` on seeds 5000..5029;
#: "bend_nominal": the nominal-c controller on ``PneuGym/BendReachUncertain-v0``
#: (docs/uncertain.md); "bend_pressure" and "valve": the ``"pid"`` baselines of BendReach and
#: ValveReach (mean-bladder-pressure feedback; ValveReach's drives the relay), by the tuning
#: protocol (``pneugym baselines tune``, 200 evaluations of 32 tuning episodes;
#: docs/benchmark.md; the earlier grid search had Kp = 2 for both, band 1 %); "arm" and
#: "arm_ik": ArmReach's per-segment PID with the target's pressures or the inverse
#: kinematics as set point ("arm": :func:`pneugym.control.arm.tune_arm` on seeds 5000..5029,
#: docs/arm.md; "arm_ik": the tuning protocol, 226 evaluations of 32 tuning episodes, -1.604
#: -> -1.594 there, docs/benchmark.md); "residual_base": the ``pid_ik`` the shipped residual
#: agents were trained on (the grid's), kept as their base when ``pid_ik`` is re-tuned.
GAINS = {"track": Gains(4.90, 0.0, 0.529, 0.251, 0.0088), "bend": Gains(2.0),
         "bend_nominal": Gains(5.67, 197.0, 0.00387, 0.0, 0.217),
         "bend_pressure": Gains(2.5), "valve": Gains(3.9, band=0.0198),
         "arm": Gains(6.0), "arm_ik": Gains(6.53), "residual_base": Gains(6.0)}
#: The relay band of ValveReach's PID when its gains give none (fraction of p_max); also the
#: dead band of the ValveReach "constant" regulator.
VALVE_BAND = 0.01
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


class PID:
    """The PID law of every baseline: u = clip(ff + Kp e + Ki int(e dt) + Kd D, low, high).

    D is de/dt through a first-order filter of time constant ``tau_d`` (backward Euler,
    D_k = (tau_d D_{k-1} + e_k - e_{k-1}) / (tau_d + dt); 0 before the second error; tau_d = 0:
    the difference quotient). With limits (``low``, ``high``) the integral is conditional
    (frozen while the output saturates in the error's direction: anti-windup, as
    :func:`saturate`); with ``low=None`` the output is not clipped and the integral is always
    taken, clipped to +-``integral_limit`` if given (a relay's PID). ``error`` and ``ff`` may be
    floats or arrays (one channel per entry, e.g. per segment)."""

    def __init__(self, kp: float, ki: float, kd: float, dt: float, tau_d: float = 0.0,
                 low: float | None = 0.0, high: float = 1.0, integral_limit: float | None = None,
                 shape=None):
        self.kp = check_nonnegative("kp", kp)
        self.ki = check_nonnegative("ki", ki)
        self.kd = check_nonnegative("kd", kd, "s")
        self.tau_d = check_nonnegative("tau_d", tau_d, "s")
        self.dt, self.low, self.high = float(dt), low, high
        self.integral_limit, self.shape = integral_limit, shape
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0 if self.shape is None else np.zeros(self.shape)
        self.last_error = None
        self.deriv = 0.0

    def derivative(self, error):
        """The filtered D after ``error`` (and remember it)."""
        if self.last_error is not None:
            self.deriv = (self.tau_d * self.deriv + error - self.last_error) / (self.tau_d + self.dt)
        self.last_error = error
        return self.deriv

    def __call__(self, error, ff=None):
        """The output for ``error`` with feed-forward ``ff`` (None: none); updates the memory."""
        deriv = self.derivative(error)
        integral = self.integral + error * self.dt
        if self.integral_limit is not None:
            integral = np.clip(integral, -self.integral_limit, self.integral_limit)
            integral = float(integral) if self.shape is None else integral
        raw = self.kp * error if ff is None else ff + self.kp * error
        raw = raw + self.ki * integral + self.kd * deriv
        if self.low is None:
            self.integral = integral
            return raw
        if self.shape is None:
            u = float(np.clip(raw, self.low, self.high))
            if raw == u or (raw > self.high) != (error > 0.0):
                self.integral = integral
            return u
        u = np.clip(raw, self.low, self.high)
        free = (raw == u) | ((raw > self.high) != (error > 0.0))
        self.integral = np.where(free, integral, self.integral)
        return u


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


def reach_task(env):
    """The task and config of a PneuGym reach env (BendReach, ValveReach, Track);
    ParameterError naming the env otherwise."""
    from pneugym.envs.tasks import ReachTask

    unwrapped = env.unwrapped
    task = getattr(unwrapped, "task", None)
    if not isinstance(task, ReachTask):
        raise ParameterError(f"scripted policies need a PneuGym reach environment, got {unwrapped!r}")
    return task, unwrapped.config


def _is_valve(task) -> bool:
    from pneugym.envs.tasks import BendTask

    return not isinstance(task, BendTask)


class PIDFeedForward:
    """Feed-forward + PID of a reach task (see the module docstring); ``gains`` = a
    :class:`Gains` or (Kp, Ki 1/s, Kd s, lead s[, tau_d s]), default :data:`GAINS` of the
    env's task. ``measure``: "heading" (the tip heading; BendReach, Track) or "pressure" (the
    mean bladder pressure; BendReach, and ValveReach, whose PID drives the relay of half-width
    ``band``, default the gains' or :data:`VALVE_BAND`)."""

    MEASURES = ("heading", "pressure")

    def __init__(self, env, gains=None, feedforward: str = "target_pressure", measure: str | None = None,
                 band: float | None = None):
        self.task, self.config = reach_task(env)
        self.relay = _is_valve(self.task)
        if measure is None:
            measure = "pressure" if self.relay else "heading"
        if measure not in self.MEASURES:
            raise ParameterError(f"measure must be one of {', '.join(self.MEASURES)}, got {measure!r}")
        if self.relay and measure != "pressure":
            raise ParameterError("ValveReach has no heading feedback: measure must be 'pressure'")
        if feedforward not in FEEDFORWARDS:
            raise ParameterError(f"feedforward must be one of {', '.join(FEEDFORWARDS)}, got {feedforward!r}")
        if feedforward == "nominal" and (self.task.name != "bend" or measure != "heading"):
            raise ParameterError("feedforward='nominal' is for BendReach (a fixed target) with heading feedback")
        self.nominal = feedforward == "nominal"
        self.measure = measure
        if self.relay:
            key = "valve"
        elif measure == "pressure":
            key = "bend_pressure"
        else:
            key = "bend_nominal" if self.nominal else self.task.name
        gains = GAINS.get(key, GAINS["bend"]) if gains is None else gains
        if not isinstance(gains, Gains):
            gains = tuple(gains)
            if len(gains) not in (4, 5):
                raise ParameterError(f"gains must be (kp, ki, kd, lead[, tau_d]), got {gains!r}")
            gains = Gains(*gains)
        self.gains = gains
        self.tau_d = check_nonnegative("tau_d", gains.tau_d, "s")
        self.kp = check_nonnegative("kp", gains.kp)
        self.ki = check_nonnegative("ki", gains.ki)
        self.kd = check_nonnegative("kd", gains.kd)
        self.lead = check_nonnegative("lead", gains.lead, "s")
        if self.lead > MAX_LEAD_S:
            raise ParameterError(f"lead must be in [0, {MAX_LEAD_S}] s (the preview), got {gains.lead!r}")
        if (self.relay or measure == "pressure") and self.lead != 0.0:
            raise ParameterError("lead is the heading feed-forward's; the pressure PID has none")
        band = gains.band if band is None else band
        band = VALVE_BAND if band is None else band
        self.band = check_range("band", band, 0.0, 1.0, low_open=True)  # the relay's (ValveReach)
        cfg = self.config
        self.dt = cfg.control_period_s
        self.full_bend = cfg.n_bladders * cfg.compliance * cfg.p_max_pa  # rad at u = 1, nominal c
        self._physics = env.unwrapped.core.physics
        # a relay's PID: no output limits, the integral always taken and clipped to +-1 s
        limits = dict(low=None, integral_limit=1.0) if self.relay else {}
        self.pid = PID(self.kp, self.ki, self.kd, self.dt, self.tau_d, **limits)
        self.reset()

    # the law's memory, by name (the MPC saves and restores it around its rollouts)
    integral = property(lambda self: self.pid.integral, lambda self, v: setattr(self.pid, "integral", v))
    last_error = property(lambda self: self.pid.last_error, lambda self, v: setattr(self.pid, "last_error", v))
    deriv = property(lambda self: self.pid.deriv, lambda self, v: setattr(self.pid, "deriv", v))

    def reset(self, seed=None):
        self.pid.reset()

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

    def _error(self, info) -> float:
        """e: the set point u* less the measured bend, both in units of N c p_max."""
        if self.measure == "pressure":
            p_max = self.config.p_max_pa
            return info["target_pressure_pa"] / p_max - float(np.mean(info["bladder_pressure_pa"])) / p_max
        return self._feedforward(info, 0.0) - info["tip_heading_rad"] / self._bend_scale()

    def command(self, info) -> float:
        """The set point u in [0, 1] (fraction of p_max) for this step (regulator-fed tasks)."""
        if self.relay:
            raise ParameterError("ValveReach's PID drives a relay: use valve_action")
        error = self._error(info)
        return self.pid(error, self._feedforward(info, self.lead))

    def set_point(self, info) -> float:
        """The same as :meth:`command` (the name of the older pressure-feedback class)."""
        return self.command(info)

    def valve_action(self, info) -> int:
        """ValveReach: 0 supply, 1 hold, 2 vent, by the relay on the PID output."""
        v = self.pid(self._error(info))
        return 0 if v > self.band else (2 if v < -self.band else 1)

    def __call__(self, obs, info):
        if self.relay:
            return self.valve_action(info)
        return np.array([2.0 * self.command(info) - 1.0], dtype=np.float32)


class PIDPolicy(PIDFeedForward):
    """The ``"pid"`` baseline of BendReach and ValveReach: :class:`PIDFeedForward` with
    ``measure="pressure"``, built from a gain tuple (Kp, Ki 1/s, Kd s[, relay band]); default
    :data:`GAINS` ("bend_pressure", "valve")."""

    def __init__(self, env, gains=None):
        if gains is not None:
            gains = tuple(gains)
            if len(gains) not in (3, 4):
                raise ParameterError(f"gains must be (kp, ki, kd[, band]), got {gains!r}")
            band = gains[3] if len(gains) == 4 else None
            super().__init__(env, Gains(*gains[:3]), measure="pressure", band=band)
        else:
            super().__init__(env, measure="pressure")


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
