"""One tuning protocol for every scripted baseline: a continuous search on the tuning seeds.

The protocol (``pneugym baselines tune``):

* **Space.** Each tunable policy has a box of parameters (:func:`space`), wide enough that
  no tuned value sits on a bound by construction; the bounds are in :data:`BOUNDS`.
  ``pid`` (:class:`~pneugym.control.pid.PIDFeedForward`): Kp, Ki, Kd, the derivative
  filter's tau_d and, on Track (the target moves; the observation previews it 1 s ahead),
  the feed-forward lead; anti-windup (conditional integration) is always on.
  ``identify`` (:class:`~pneugym.control.identify.IdentifyThenAct`): the switching share
  of the target's gas, Kp and Ki of the hold. On BendReach and ValveReach ``pid`` is what
  ``make_policy("pid")`` gives there, :class:`~pneugym.control.pid.PIDPolicy` (feedback on
  the mean bladder pressure): Kp, Ki, Kd, and on ValveReach the relay's threshold band.
* **Score.** The mean return over the first ``episodes`` seeds of
  :data:`pneugym.seeds.TUNING` (5000 ..), the same episodes for every candidate (common
  random numbers: the objective is deterministic). Never a test or validation seed.
* **Optimiser.** scipy's bounded Nelder--Mead in the unit box (first simplex: edges of a tenth
  of each range), from ``starts`` starting
  points -- the policy's shipped parameters, then points drawn from a fixed generator --
  each allowed an equal share of ``evaluations`` objective calls. The best of all
  evaluations wins.

Episodes run one env at a time: the policies keep per-episode state in Python, not per
channel of a vector env.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pneugym.errors import ParameterError, check_int
from pneugym.seeds import TUNING

#: name: (low, high, unit) of every tunable parameter.
BOUNDS = {"kp": (0.0, 30.0, ""), "ki": (0.0, 200.0, "1/s"), "kd": (0.0, 1.0, "s"),
          "tau_d": (0.0, 0.5, "s"), "lead": (0.0, 1.0, "s"), "share": (0.5, 1.5, ""),
          "band": (0.001, 0.1, "p_max")}
#: The policies :func:`tune` knows.
POLICIES = ("pid", "identify", "pid_ik")
#: Edge of the first simplex, as a fraction of each parameter's range.
SIMPLEX_STEP = 0.1
#: Draws of the extra starting points (fixed: a tuning run is reproducible).
START_SEED = 0


@dataclass(frozen=True)
class Space:
    """The parameters of one policy on one env and how to build it from a vector of them."""

    policy: str
    names: tuple
    start: tuple

    @property
    def low(self) -> np.ndarray:
        return np.array([BOUNDS[n][0] for n in self.names])

    @property
    def high(self) -> np.ndarray:
        return np.array([BOUNDS[n][1] for n in self.names])

    def values(self, unit_x) -> dict:
        """{name: value} of a point of the unit box."""
        x = self.low + np.clip(unit_x, 0.0, 1.0) * (self.high - self.low)
        return dict(zip(self.names, (float(v) for v in x)))

    def unit(self, values) -> np.ndarray:
        """The unit-box point of parameter values (clipped into the box)."""
        return np.clip((np.asarray(values, float) - self.low) / (self.high - self.low), 0.0, 1.0)


def space(env, policy: str) -> Space:
    """The search space of ``policy`` on ``env`` (ParameterError if it has none there)."""
    from pneugym.control.identify import PARAMS
    from pneugym.control.pid import GAINS, VALVE_BAND, default_feedforward, regulated_task

    if policy not in POLICIES:
        raise ParameterError(f"policy must be one of {', '.join(POLICIES)}, got {policy!r}")
    if policy == "pid_ik":  # ArmReach (pneugym.control.arm_tuning)
        from pneugym.control.arm_tuning import arm_space

        return arm_space(env)
    if policy == "pid" and _valve(env):
        g = GAINS["valve"]
        band = VALVE_BAND if g.band is None else g.band  # the band: 1 % unless the gains give one
        return Space("pid", ("kp", "ki", "kd", "band"), (g.kp, g.ki, g.kd, band))
    task, _ = regulated_task(env)
    nominal = default_feedforward(env) == "nominal"
    if policy == "pid" and task.name == "bend" and not nominal:  # make_policy's PIDPolicy
        g = GAINS["bend_pressure"]
        return Space("pid", ("kp", "ki", "kd"), (g.kp, g.ki, g.kd))
    if policy == "identify":
        return Space("identify", ("share", "kp", "ki"), tuple(PARAMS))
    kp, ki, kd, lead, tau_d = GAINS["bend_nominal" if nominal else task.name][:5]
    if task.name == "track":
        return Space("pid", ("kp", "ki", "kd", "tau_d", "lead"), (kp, ki, kd, tau_d, lead))
    return Space("pid", ("kp", "ki", "kd", "tau_d"), (kp, ki, kd, tau_d))


def _valve(env) -> bool:
    """Whether ``env`` is a valve-fed reach task (ValveReach)."""
    from pneugym.envs.tasks import ValveTask

    return isinstance(getattr(env.unwrapped, "task", None), ValveTask)


def build(env, sp: Space, values: dict):
    """The policy of ``sp`` with parameter ``values`` ({name: value}) on ``env``."""
    if sp.policy == "pid_ik":
        from pneugym.control.arm_tuning import build_arm

        return build_arm(env, values)
    if sp.policy == "identify":
        from pneugym.control.identify import IdentifyThenAct

        return IdentifyThenAct(env, (values["share"], values["kp"], values["ki"]))
    if "tau_d" not in values:  # PIDPolicy: BendReach (bladder pressures), ValveReach (relay)
        from pneugym.control.pid import PIDPolicy

        return PIDPolicy(env, tuple(values[n] for n in sp.names))
    from pneugym.control.pid import PIDFeedForward, default_feedforward

    gains = (values["kp"], values["ki"], values["kd"], values.get("lead", 0.0), values["tau_d"])
    return PIDFeedForward(env, gains, default_feedforward(env))


def tuning_seeds(episodes: int) -> range:
    """The reset seeds a tuning run scores on: the first ``episodes`` of TUNING."""
    return TUNING.seeds(episodes)


def mean_return(env, policy, seeds) -> float:
    """Mean return of ``policy`` over one episode per reset seed of ``seeds``."""
    total = 0.0
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        policy.reset(seed)
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs, info))
            total += float(reward)
            done = terminated or truncated
    return total / len(seeds)


def _starts(sp: Space, starts: int) -> list:
    """The shipped parameters' point, then ``starts - 1`` uniform points of the unit box."""
    rng = np.random.default_rng(START_SEED)
    return [sp.unit(sp.start)] + [rng.uniform(0.0, 1.0, len(sp.names)) for _ in range(starts - 1)]


def _simplex(x0, step: float = SIMPLEX_STEP) -> np.ndarray:
    """x0 and one vertex ``step`` along each axis of the unit box (inward at a bound)."""
    vertices = [np.asarray(x0, float)]
    for i in range(len(x0)):
        v = vertices[0].copy()
        v[i] = v[i] + step if v[i] + step <= 1.0 else v[i] - step
        vertices.append(v)
    return np.array(vertices)


class _Spent(Exception):
    """A start's share of the evaluations is used up."""


def tune(env, policy: str = "pid", evaluations: int = 200, episodes: int = 32, starts: int = 4,
         log=None) -> dict:
    """Tune ``policy`` on ``env`` by the protocol of the module docstring. Returns a dict:
    ``best`` ({name: value, "return_mean"}), ``start`` (the shipped parameters' score),
    ``history`` (every evaluation), the space, the seeds and the wall time (s)."""
    from scipy.optimize import minimize

    evaluations = check_int("evaluations", evaluations, 1)
    starts = check_int("starts", starts, 1, evaluations)
    seeds = tuning_seeds(episodes)
    sp = space(env, policy)
    history = []
    cap = [0]

    def objective(unit_x):
        if len(history) >= cap[0]:  # this start's share is spent (Nelder-Mead may overrun)
            raise _Spent
        values = sp.values(unit_x)
        score = mean_return(env, build(env, sp, values), seeds)
        history.append({**values, "return_mean": score})
        if log is not None:
            log(history[-1])
        return -score

    t0 = time.time()
    per_start = evaluations // starts
    bounds = [(0.0, 1.0)] * len(sp.names)
    for k, x0 in enumerate(_starts(sp, starts)):
        budget = per_start + (evaluations - per_start * starts if k == starts - 1 else 0)
        cap[0] = len(history) + budget
        try:
            minimize(objective, x0, method="Nelder-Mead", bounds=bounds,
                     options={"maxfev": budget, "xatol": 1e-3, "fatol": 1e-4,
                              "initial_simplex": _simplex(x0)})
        except _Spent:
            pass
    best = max(history, key=lambda r: r["return_mean"])
    return {"policy": policy, "parameters": list(sp.names),
            "bounds": {n: list(BOUNDS[n][:2]) for n in sp.names},
            "seeds": [seeds.start, seeds.stop - 1], "episodes": episodes,
            "evaluations": len(history), "starts": starts, "start": history[0],
            "best": best, "wall_s": time.time() - t0, "history": history}
