"""Model-predictive control with pneugym's own solver as the model (Track, BendReach).

At each control step :class:`MPC` takes ``env.unwrapped.get_state()`` (a bit-exact
snapshot) and, on a second environment of the same config (the plant is never touched),
simulates each candidate command sequence over ``horizon`` control steps: hold u0 for
``hold`` steps, then a tail controller (``tail="pid"``, default: the tuned
:class:`~pneugym.control.pid.PIDFeedForward`; ``"feedforward"``: the target's static
pressure u*(t)), with u0 on a grid of ``grid`` values in [0, 1], the tail controller's own
command now, and a warm start (the last chosen u0 and +-``refine`` around it). The score
is the task's own reward summed over the horizon; the first command of the best sequence
is applied. ``step_ms`` records the wall time of each decision.

Defaults (horizon 6, hold 1, grid 11) from a sweep on the tuning seeds 5000..5007
(docs/tracking.md): holding u0 for a single step and letting the PID finish the horizon
is a one-step policy improvement over the PID, and beat every longer hold (4 or 10 steps
held lose to the PID itself); horizons of 6, 10, 20 and 30 steps scored alike.
"""

from __future__ import annotations

import time

import numpy as np

from pneugym.control.pid import PIDFeedForward, default_feedforward, regulated_task, target_fraction
from pneugym.errors import ParameterError, check_int, check_range


class MPC:
    """Shooting MPC over parametrised sequences (see the module docstring)."""

    TAILS = ("pid", "feedforward")
    #: It plans from the plant's exact state (see :class:`~pneugym.control.estimator.EstimatedMPC`
    #: for one that plans from the observation).
    privileged = True

    def __init__(self, env, horizon: int = 6, hold: int = 1, grid: int = 11, refine: float = 0.04,
                 tail: str = "pid"):
        self.task, self.config = regulated_task(env)
        self.env = env.unwrapped
        self.horizon = check_int("horizon", horizon, 1, 200)
        self.hold = check_int("hold", hold, 1, self.horizon)
        n = check_int("grid", grid, 2, 101)
        self.refine = check_range("refine", refine, 0.0, 0.5)
        self.grid = np.linspace(0.0, 1.0, n)
        if tail not in self.TAILS:
            raise ParameterError(f"tail must be one of {', '.join(self.TAILS)}, got {tail!r}")
        self.tail = tail
        self.model = type(self.env)(config=self.config)  # the planning copy
        # the tail: the tuned PID the plant's own baseline uses (nominal c where c is unknown)
        self.tail_pid = PIDFeedForward(self.model, feedforward=default_feedforward(env))
        self.step_ms: list[float] = []
        self.reset()

    def reset(self, seed=None):
        self.last_u = None
        self.tail_pid.reset()

    def candidates(self, info) -> np.ndarray:
        extra = []
        if self.tail == "pid":
            pid = self.tail_pid
            saved = (pid.integral, pid.last_error, pid.deriv)
            extra.append(pid.command(info))  # what the tail controller would do now
            pid.integral, pid.last_error, pid.deriv = saved
        if self.last_u is not None:
            extra.extend(np.clip(self.last_u + self.refine * np.array([-1.0, 0.0, 1.0]), 0.0, 1.0))
        return np.unique(np.concatenate([self.grid, extra]))

    def rollout_return(self, state, u0: float, info) -> float:
        """Return of holding u0 for ``hold`` steps, then the feed-forward, from ``state``."""
        model, dt, pid = self.model, self.config.control_period_s, self.tail_pid
        model.set_state(state)
        saved = (pid.integral, pid.last_error, pid.deriv)
        total, now = 0.0, info
        for j in range(self.horizon):
            if j < self.hold:
                u = u0
                pid.command(now)  # the tail controller follows along (its error memory)
            elif self.tail == "pid":
                u = pid.command(now)
            else:
                u = target_fraction(self.task, info, (j + 1) * dt)
            _, reward, _, _, now = model.step(np.array([2.0 * u - 1.0], dtype=np.float32))
            total += reward
        pid.integral, pid.last_error, pid.deriv = saved
        return total

    def __call__(self, obs, info):
        if self.model.task.name != self.task.name:
            raise ParameterError("the MPC model must be of the controlled task")  # pragma: no cover
        t0 = time.perf_counter()
        state = self.plan_state(obs, info)
        self.model.set_state(state)  # (the tail controller reads the model's target)
        cands = self.candidates(info)
        scores = [self.rollout_return(state, float(u0), info) for u0 in cands]
        self.last_u = float(cands[int(np.argmax(scores))])
        self.tail_pid.command(info)  # advance the tail controller's memory along the plant
        self.step_ms.append(1e3 * (time.perf_counter() - t0))
        return np.array([2.0 * self.last_u - 1.0], dtype=np.float32)

    def plan_state(self, obs, info) -> dict:
        """The state the plan starts from: the plant's own (privileged)."""
        return self.env.get_state()

    def close(self):
        self.model.close()
