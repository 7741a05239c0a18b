"""Baselines for ``PneuGym/ArmReach-v0``: static inverse and per-segment PID with feed-forward.

Segment k's bend is c * sum(p_kn) (Eq. 19 over its N bladders), so its bend error in units
of N c p_max is the error of its mean bladder pressure: e_k = u*_k - mean_n(p_kn) / p_max,
with u*_k = the target's segment pressure / p_max (``info["target_pressure_pa"]``: the
pressures whose steady pose puts the tip on the target). The command of segment k is

    u_k = u*_k + Kp e_k + Ki int(e_k dt) + Kd de_k/dt,  clipped to [0, 1],

with conditional integration (the integral is frozen while the command saturates in the
error's direction). It is the controller an engineer would build with a bend sensor on each
segment and an inverse-kinematics solution of the target: more information than the
agent's observation (tip, target and pressures; no u*_k), so a learned policy that beats it
does so from less. One gain set for all segments; :func:`tune_arm` searches it on tuning
seeds disjoint from the evaluation seeds (``train/tune_pid.py --env PneuGym/ArmReach-v0``).
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from pneugym.control.pid import GAINS, PID, episode_scores
from pneugym.envs.arm import segment_actions  # noqa: F401  (the arm's action encoding, kept here too)
from pneugym.errors import ParameterError, check_int, check_nonnegative

#: (Kp, Ki [1/s], Kd [s]) from :func:`tune_arm` on seeds 5000..5029 (docs/arm.md): the "arm"
#: entry of the one gain table :data:`pneugym.control.pid.GAINS`.
ARM_GAINS = tuple(GAINS["arm"][:3])
#: The same for ``inverse="ik"`` (the set point from the target position): "arm_ik", by the
#: tuning protocol (``pneugym baselines tune --env PneuGym/ArmReach-v0 --policy pid_ik``).
ARM_IK_GAINS = tuple(GAINS["arm_ik"][:3])
#: The gains of the residual agents' base: the ``pid_ik`` they were trained on (the grid's),
#: kept when ``pid_ik`` itself is re-tuned ("residual_base").
RESIDUAL_BASE_GAINS = tuple(GAINS["residual_base"][:3])
#: Where :class:`ArmPID` takes its set point u*: the target's own segment pressures
#: (privileged) or the inverse kinematics of the target's position.
INVERSES = ("target_pressure", "ik")
#: The default search grid of :func:`tune_arm`.
ARM_GRID = {"kp": (0.0, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0), "ki": (0.0, 1.0, 4.0), "kd": (0.0, 0.05)}


def is_arm(env) -> bool:
    """Whether ``env`` is an ArmReach env."""
    return getattr(getattr(getattr(env.unwrapped, "_core", None), "task", None), "name", None) == "arm"


def arm_core(env):
    """The ArmCore of an ArmReach env whose actions are pressures (or an ArmCore itself);
    ParameterError naming the env otherwise."""
    from pneugym.envs.arm import ArmCore

    if isinstance(env, ArmCore):
        return env
    core = getattr(env.unwrapped, "_core", None)
    if not is_arm(env):
        raise ParameterError(f"env must be PneuGym/ArmReach, got {env.unwrapped!r}")
    if core.residual_scale is not None:
        raise ParameterError(f"the arm baselines command pressures; this env's actions are "
                             f"residuals (residual_scale={core.residual_scale:g}): make it "
                             f"without residual_scale")
    return core


def segment_bend(info, p_max: float, sides: int) -> np.ndarray:
    """(S,) mean (net) bladder pressure of each segment / p_max: its bend in N c p_max."""
    p = np.asarray(info["bladder_pressure_pa"], float)
    if sides == 2:
        p = p[0::2] - p[1::2]
    return p.mean(axis=1) / p_max


class ArmStatic:
    """Hold each segment at its target pressure from the first step (the static inverse)."""

    def __init__(self, env):
        core = arm_core(env)
        self.p_max, self.sides = core.config.p_max_pa, core.sides

    def reset(self, seed=None):
        pass

    def __call__(self, obs, info):
        from pneugym.envs.arm import static_inverse_actions

        return static_inverse_actions(info["target_pressure_pa"], self.p_max, self.sides)


class ArmPID:
    """Per-segment feed-forward + PID on the segment bend (see the module docstring);
    ``gains`` = (Kp, Ki 1/s, Kd s), default :data:`ARM_GAINS`."""

    def __init__(self, env, gains=None, inverse: str = "target_pressure"):
        core = arm_core(env)
        if inverse not in INVERSES:
            raise ParameterError(f"inverse must be one of {', '.join(INVERSES)}, got {inverse!r}")
        self.core, self.inverse = core, inverse
        kp, ki, kd = (ARM_IK_GAINS if inverse == "ik" else ARM_GAINS) if gains is None else gains
        self.kp = check_nonnegative("kp", kp)
        self.ki = check_nonnegative("ki", ki)
        self.kd = check_nonnegative("kd", kd, "s")
        self.p_max, self.dt = core.config.p_max_pa, core.config.control_period_s
        self.n_segments, self.sides = core.n_segments, core.sides
        self.low = 0.0 if self.sides == 1 else -1.0  # a pair can pull either way
        self.pid = PID(self.kp, self.ki, self.kd, self.dt, low=self.low, shape=(self.n_segments,))
        self.reset()

    # the law's memory, by name (the MPC saves and restores it around its rollouts)
    integral = property(lambda self: self.pid.integral, lambda self, v: setattr(self.pid, "integral", v))
    last_error = property(lambda self: self.pid.last_error, lambda self, v: setattr(self.pid, "last_error", v))

    def reset(self, seed=None):
        self.pid.reset()
        self._ik = None  # (target, u*) of the last inverse-kinematics solve

    def get_memory(self) -> tuple:
        """A copy of what the controller remembers between steps (integral, last error, the
        last inverse-kinematics solve)."""
        ik = None if self._ik is None else (self._ik[0].copy(), self._ik[1].copy())
        return (self.integral.copy(), None if self.last_error is None else self.last_error.copy(), ik)

    def set_memory(self, memory: tuple) -> None:
        """Restore a :meth:`get_memory` copy."""
        integral, last_error, ik = memory
        self.integral = integral.copy()
        self.last_error = None if last_error is None else last_error.copy()
        self._ik = None if ik is None else (ik[0].copy(), ik[1].copy())

    def set_point(self, info) -> np.ndarray:
        """u*_k: the target's segment pressures / p_max, or (``inverse="ik"``) the
        inverse kinematics of the target's position (:func:`solve_ik`, nominal c)."""
        if self.inverse == "target_pressure":
            return np.asarray(info["target_pressure_pa"], float) / self.p_max
        target = np.asarray(info["target_m"], float)
        if self._ik is None or not np.array_equal(self._ik[0], target):
            self._ik = (target.copy(), solve_ik(self.core, target, self.low))
        return self._ik[1]

    def command(self, info) -> np.ndarray:
        """(S,) set points u_k in [0, 1] (fractions of p_max) for this step."""
        u_star = self.set_point(info)
        bend = segment_bend(info, self.p_max, self.sides)
        return self.pid(u_star - bend, u_star)

    def __call__(self, obs, info):
        return segment_actions(self.command(info), self.sides)


def solve_ik(core, target_m, low: float = 0.0) -> np.ndarray:
    """Segment pressures u in [low, 1]^S (fractions of p_max) whose steady pose (Eq. 19,
    nominal c) puts the tip on ``target_m`` (x, y in m): least squares on the tip error
    over L plus (0.03 (u - 1/2))^2, which picks a solution near mid-range among the arm's
    many (3 bends for 2 coordinates), from three starts; the best is then polished
    without that term, so the tip lands on the target."""
    from scipy.optimize import least_squares

    p_max, length = core.config.p_max_pa, core.length_m
    target = np.asarray(target_m, float)

    def residual(u, weight):
        tip = core.steady_tip((u * p_max)[None, :])[0, :2]
        return np.concatenate([(tip - target) / length, weight * (u - 0.5)])

    best = None
    for start in (0.25, 0.5, 0.75):
        r = least_squares(residual, np.full(core.n_segments, start), bounds=(low, 1.0), args=(0.03,))
        if best is None or r.cost < best.cost:
            best = r
    # polish without the tie-breaker: the nearest exact solution (the tip on the target)
    return least_squares(residual, best.x, bounds=(low, 1.0), args=(0.0,), xtol=1e-12, ftol=1e-12).x


def tune_arm(env, episodes: int = 30, seed: int = 5000, grid=None, log=None, inverse="target_pressure"):
    """Grid search of (Kp, Ki, Kd) by mean return over episodes ``seed`` .. ``seed +
    episodes - 1`` (disjoint from the evaluation seeds 0..99). Returns (best row, rows)."""
    grid = {**ARM_GRID, **(grid or {})}
    rows = []
    for kp, ki, kd in itertools.product(grid["kp"], grid["ki"], grid["kd"]):
        policy = ArmPID(env, (kp, ki, kd), inverse)
        returns, distances = episode_scores(env, policy, episodes, seed)
        rows.append({"kp": kp, "ki": ki, "kd": kd, "return_mean": float(np.mean(returns)),
                     "distance_mean": float(np.mean(distances))})
        if log is not None:
            log(rows[-1])
    return max(rows, key=lambda r: r["return_mean"]), rows


class ArmMPC:
    """Shooting MPC with pneugym's solver as the model: a one-step policy improvement over
    :class:`ArmPID`, searched one segment at a time.

    At each control step it snapshots the plant (``get_state``, bit-exact) and, on a
    planning copy of the env, scores candidate commands u0 (S,) held for one step followed
    by the tuned :class:`ArmPID` for the rest of the ``horizon``: the PID's own command,
    the last chosen u0, and for each segment k a grid of ``grid`` values in [0, 1] ([-1, 1], net, for a pair) with the
    other segments at the PID's command (S grid + 2 candidates, not grid^S). The score is
    the task's reward summed over the horizon. ``step_ms`` records each decision's wall time.
    It is privileged: it reads the plant's exact state and the target's segment pressures.
    """

    def __init__(self, env, horizon: int = 6, grid: int = 11):
        arm_core(env)
        self.env = env.unwrapped
        self.horizon = check_int("horizon", horizon, 1, 200)
        core = arm_core(env)
        self.sides = core.sides
        self.grid = np.linspace(-1.0 if self.sides == 2 else 0.0, 1.0, check_int("grid", grid, 2, 101))
        self.model = type(self.env)(config=self.env.config, segment_lengths_m=core.lengths,
                                    actuation=core.actuation)
        self.pid = ArmPID(self.env)
        self.tail = ArmPID(self.model, (self.pid.kp, self.pid.ki, self.pid.kd))
        self.step_ms: list[float] = []
        self.reset()

    def reset(self, seed=None):
        self.pid.reset()
        self.last_u = None

    def _score(self, state, u0, info) -> float:
        model, tail = self.model, self.tail
        model.set_state(state)
        tail.integral, tail.last_error = self.pid.integral.copy(), self.pid.last_error
        total, now, u = 0.0, info, u0
        for j in range(self.horizon):
            if j == 0:
                tail.command(now)  # the tail's memory follows the held step
            else:
                u = tail.command(now)
            _, reward, _, _, now = model.step(segment_actions(u, self.sides))
            total += float(reward)
        return total

    def __call__(self, obs, info):
        t0 = time.perf_counter()
        saved = (self.pid.integral.copy(), self.pid.last_error)
        base = self.pid.command(info)  # the PID's command now (and its memory after it)
        after = (self.pid.integral.copy(), self.pid.last_error)
        self.pid.integral, self.pid.last_error = saved
        cands = [base] + ([self.last_u] if self.last_u is not None else [])
        for k in range(base.shape[0]):
            for v in self.grid:
                u = base.copy()
                u[k] = v
                cands.append(u)
        state = self.env.get_state()
        scores = [self._score(state, u, info) for u in cands]
        self.last_u = cands[int(np.argmax(scores))]
        self.pid.integral, self.pid.last_error = after
        self.step_ms.append(1e3 * (time.perf_counter() - t0))
        return segment_actions(self.last_u, self.sides)

    def close(self):
        self.model.close()
