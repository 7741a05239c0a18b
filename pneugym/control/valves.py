"""Valve baselines for a Robot-v0 driven by 3/2 valves only (``robot_tank_arm.toml``).

Each actuator has one 3/2 valve (action 0 supply, 1 hold, 2 vent). The policies read only
the observation (the tip's site and the target, both observed) and the robot file (the
MJCF's kinematics and the *nominal* compliance): nothing of the episode's state, so they
are non-privileged, like the agent.

* **Inverse kinematics** (:class:`ArmInverse`): a tip position -> the *equivalent
  pressures* P_k: the uniform pressure of each actuator's bladders that puts the tip
  there at the nominal compliance (Gauss--Newton on MuJoCo's kinematics of the coupled
  joints). The episode's compliance factor f scales every angle, so P = f p: comparing
  the target's P* with the site's P compares angles, and f drops out of the sign.
* ``"relay"`` (:class:`ValveRelay`): per actuator, e_k = P*_k - (P_k + lead_k dP_k/dt)
  (dP/dt from the last two observations: the lead anticipates the gas still on its way
  in the actuator); supply if e_k > band, vent if e_k < -vent_band, else hold. Every
  actuator on its own: it ignores that the valves share the tank and the line.
* ``"relay_seq"``: the same relay, but the valves are sequenced: at most one actuator
  supplies at a time (the one with the largest e_k); the others hold until it is done.
* ``"relay_hys"``: the relay with hysteresis: an actuator that stopped supplying starts
  again only once e_k > band + rearm (a latch per actuator: fewer refills of a few kPa,
  each of which costs the gas in the port and the valve); at the start every actuator
  supplies while e_k > band.
* ``"schedule"`` (:class:`ValveSchedule`): open loop: from the first observation of the
  episode (target and tank pressure), supply actuator k for
  t_k = a_k + b_k P*_k / p_scale + g (p_tank,0 / p_scale - 1.5) seconds, then hold.

Parameters: :data:`DEFAULT_PARAMS` (tuned by :func:`tune_valves` on the tuning seeds,
docs/network_task.md; train/results/tank_arm_baselines.json). The policies work on one
observation (F,) or on a batch (B, F) of a vector env (one row per copy), which is how
:func:`tune_valves` and :func:`rollout` run them.
"""

from __future__ import annotations

import math
import time

import numpy as np

from pneugym.errors import ParameterError
from pneugym.seeds import TUNING

SUPPLY, HOLD, VENT = 0, 1, 2
#: The policies of this module (names for ``make_policy``).
VALVE_POLICIES = ("relay", "relay_seq", "relay_hys", "schedule")
#: Parameter names, their search boxes (low, high) and the shipped (tuned) values.
SPACES = {
    "relay": {"band": (0.0, 2e4), "vent_band": (0.0, 3e4), "lead_0": (0.0, 0.5), "lead_1": (0.0, 0.5)},
    "schedule": {"a_0": (-0.5, 1.0), "b_0": (0.0, 4.0), "a_1": (-0.5, 1.0), "b_1": (0.0, 4.0),
                 "g": (-2.0, 2.0)},
}
SPACES["relay_seq"] = SPACES["relay"]
SPACES["relay_hys"] = {**SPACES["relay"], "rearm": (0.0, 3e4)}
DEFAULT_PARAMS = {  # tuned on the tuning seeds (train/results/tank_arm_baselines.json)
    "relay": {"band": 4192.242931198184, "vent_band": 4444.721010700791, "lead_0": 0.0,
              "lead_1": 0.0006504875216430145},
    "relay_seq": {"band": 3905.6392392104917, "vent_band": 6926.394675579846, "lead_0": 0.0,
                  "lead_1": 0.0002567799243156782},
    "relay_hys": {"band": 105.04779329482189, "vent_band": 16089.049065718855,
                  "lead_0": 0.017041746617462713, "lead_1": 0.0, "rearm": 10875.6841197402},
    "schedule": {"a_0": -0.1335404349968785, "b_0": 0.5680674589619048, "a_1": 0.043632348897332696,
                 "b_1": 0.5992787812520697, "g": -0.21621403674004158},
}
IK_ITERATIONS = 6          # Gauss-Newton steps from the last solution (36 for a target)
IK_STEP_PA = 50.0
IK_RANGE_PA = (-5e4, 3e5)


def _robot_of(env):
    robot = getattr(env.unwrapped, "robot", None)
    if robot is None or not hasattr(env.unwrapped, "_core"):
        raise ParameterError("the valve baselines are for PneuGym/Robot-v0 (a robot file)")
    drives = robot.drives
    if not all(d.kind == "valve" and d.positions[:3] == ("supply", "hold", "vent") for d in drives):
        raise ParameterError(f"{robot.source}: the valve baselines need 3/2 valves (supply, hold, vent) as the "
                             f"only drives")
    if len(drives) != len(robot.actuators) or not (robot.observe_site and robot.observe_target):
        raise ParameterError(f"{robot.source}: the valve baselines need one valve per actuator and the site and "
                             f"target observed")
    return robot


class ObservationLayout:
    """Where the parts of a Robot-v0 observation are (docs/robot.md's order)."""

    def __init__(self, env):
        core = env.unwrapped._core
        r = core.robot
        i = len(r.sensors)
        self.sensors = {name: k for k, name in enumerate(r.sensors)}
        self.sensor_scale = core._sensor_scale
        if r.observe_bladders:
            i += core.n_bladders
        self.site = slice(i, i + 3)
        self.target = slice(i + 3, i + 6)
        self.scale_m = r.scale_m
        self.p_scale = r.pressure_scale_pa

    def sensor_pa(self, obs, name) -> np.ndarray:
        return obs[:, self.sensors[name]] * self.sensor_scale[self.sensors[name]]


class ArmInverse:
    """Equivalent pressures (see the module docstring) of tip positions, by Gauss--Newton."""

    def __init__(self, env):
        core = env.unwrapped._core
        self.view = core.view
        self.reps = [a.n_bladders for a in core.robot.actuators]
        self.k = len(self.reps)
        self.compliance = core.nominal_compliance

    def forward(self, p_eq) -> np.ndarray:
        """(M, 3) tip positions (m, from the origin) of (M, K) equivalent pressures."""
        rows = np.repeat(p_eq, self.reps, axis=1)
        return self.view.site_positions(rows, np.tile(self.compliance, (len(p_eq), 1)))

    def solve(self, tips, guess=None, iterations: int = IK_ITERATIONS) -> np.ndarray:
        """(M, K) equivalent pressures whose tips are nearest ``tips`` (M, 3), m."""
        m, k = len(tips), self.k
        p = np.full((m, k), 3e4) if guess is None else np.array(guess, dtype=float)
        for _ in range(iterations):
            probe = np.concatenate([p] + [p + IK_STEP_PA * np.eye(k)[j] for j in range(k)], axis=0)
            x = self.forward(probe).reshape(k + 1, m, 3)
            r = tips - x[0]
            jac = np.stack([(x[j + 1] - x[0]) / IK_STEP_PA for j in range(k)], axis=2)  # (M, 3, K)
            jt = np.swapaxes(jac, 1, 2)                           # the normal equations, per copy
            step = np.linalg.solve(jt @ jac + 1e-30 * np.eye(k), (jt @ r[:, :, None]))[:, :, 0]
            p = np.clip(p + step, *IK_RANGE_PA)   # a fixed count: a copy's answer is its own
        return p


class _ValvePolicy:
    name = "valves"

    def __init__(self, env, params=None):
        self.robot = _robot_of(env)
        self.layout = ObservationLayout(env)
        self.inverse = ArmInverse(env)
        self.dt = self.robot.control_period_s
        names = SPACES[self.name]
        given = DEFAULT_PARAMS[self.name] if params is None else dict(params)
        missing = [n for n in names if n not in given]
        if missing:
            raise ParameterError(f"policy {self.name}: missing parameters {', '.join(missing)}")
        self.params = {n: float(given[n]) for n in names}
        self.reset()

    def reset(self, seed=None):
        self.target_eq = None
        self.prev = None
        self.steps = 0

    def _batch(self, obs):
        obs = np.asarray(obs, dtype=float)
        single = obs.ndim == 1
        return (obs[None] if single else obs), single

    def _targets(self, obs):
        lay = self.layout
        if self.target_eq is None or len(self.target_eq) != len(obs):
            self.target_eq = self.inverse.solve(obs[:, lay.target] * lay.scale_m, iterations=6 * IK_ITERATIONS)
        return self.target_eq

    def __call__(self, obs, info=None):
        obs, single = self._batch(obs)
        actions = self.act(obs)
        self.steps += 1
        return actions[0] if single else actions


class ValveRelay(_ValvePolicy):
    """``"relay"`` / ``"relay_seq"`` (see the module docstring)."""

    name = "relay"

    def __init__(self, env, params=None, sequence: bool = False, hysteresis: bool = False):
        self.sequence = bool(sequence)
        self.hysteresis = bool(hysteresis)
        if self.sequence and self.hysteresis:
            raise ParameterError("ValveRelay: sequence or hysteresis, not both")
        if self.sequence:
            self.name = "relay_seq"
        if self.hysteresis:
            self.name = "relay_hys"
        super().__init__(env, params)

    def reset(self, seed=None):
        super().reset(seed)
        self.supplying = None

    def act(self, obs) -> np.ndarray:
        lay, p = self.layout, self.params
        target = self._targets(obs)
        now = self.inverse.solve(obs[:, lay.site] * lay.scale_m, guess=self.prev)
        rate = np.zeros_like(now) if self.prev is None else (now - self.prev) / self.dt
        self.prev = now
        lead = np.array([p[f"lead_{k}"] for k in range(now.shape[1])])
        error = target - (now + lead * rate)
        actions = np.full(now.shape, HOLD, dtype=np.int64)
        if self.hysteresis:
            if self.supplying is None:
                self.supplying = np.ones(now.shape, dtype=bool)
            threshold = np.where(self.supplying, p["band"], p["band"] + p["rearm"])
            self.supplying = error > threshold
            actions[self.supplying] = SUPPLY
        else:
            actions[error > p["band"]] = SUPPLY
        actions[error < -p["vent_band"]] = VENT
        if self.sequence:  # one supply at a time: the largest error first
            wants = actions == SUPPLY
            first = np.argmax(np.where(wants, error, -np.inf), axis=1)
            keep = np.zeros_like(wants)
            keep[np.arange(len(obs)), first] = True
            actions[wants & ~keep] = HOLD
        return actions


class ValveSchedule(_ValvePolicy):
    """``"schedule"``: open-loop supply durations (see the module docstring)."""

    name = "schedule"

    def reset(self, seed=None):
        super().reset(seed)
        self.durations = None

    def act(self, obs) -> np.ndarray:
        lay, p = self.layout, self.params
        if self.durations is None:
            target = self._targets(obs) / lay.p_scale
            tank = lay.sensor_pa(obs, "p_tank") / lay.p_scale if "p_tank" in lay.sensors else np.full(len(obs), 1.5)
            k = target.shape[1]
            a = np.array([p[f"a_{j}"] for j in range(k)])
            b = np.array([p[f"b_{j}"] for j in range(k)])
            self.durations = a + b * target + p["g"] * (tank[:, None] - 1.5)
        t = self.steps * self.dt
        # supply during [0, t_k): the steps that start before t_k (rounded to the nearest step)
        return np.where(t + 0.5 * self.dt < self.durations, SUPPLY, HOLD).astype(np.int64)


def make_valve_policy(name: str, env, params=None):
    """One of :data:`VALVE_POLICIES` on a valve-driven Robot-v0 ``env``."""
    if name == "relay":
        return ValveRelay(env, params)
    if name == "relay_seq":
        return ValveRelay(env, params, sequence=True)
    if name == "relay_hys":
        return ValveRelay(env, params, hysteresis=True)
    if name == "schedule":
        return ValveSchedule(env, params)
    raise ParameterError(f"valve policy must be one of {', '.join(VALVE_POLICIES)}, got {name!r}")


# -- batched rollouts and tuning --------------------------------------------------------------

def rollout(venv, policy, seed: int) -> dict:
    """One episode in every copy of a Robot-v0 vector env (copy i resets with seed + i).
    ``policy(obs) -> (B, D) actions``, with ``reset()``; returns per-copy arrays: return,
    reward_distance and reward_gas sums, the mean and final distance (in scale_m), the gas
    drawn (Pa m^3) and success at the end."""
    obs, info = venv.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(seed)
    scale = venv.unwrapped.robot.scale_m
    b = venv.num_envs
    ret, rd, rg, dist = np.zeros(b), np.zeros(b), np.zeros(b), []
    compute = 0.0
    for _ in range(venv.unwrapped.max_episode_steps):
        t0 = time.perf_counter()
        action = policy(obs)
        compute += time.perf_counter() - t0
        obs, reward, _, _, info = venv.step(action)
        ret += reward
        rd += info["reward_distance"]
        rg += info["reward_gas"]
        dist.append(np.asarray(info["distance_m"]) / scale)
    d = np.array(dist)
    return {"return": ret, "reward_distance": rd, "reward_gas": rg, "tracking_error": d.mean(axis=0),
            "final_distance": d[-1], "gas_drawn_pa_m3": np.asarray(info["gas_drawn_pa_m3"]),
            "is_success": np.asarray(info["is_success"]), "compute_ms_per_step": 1e3 * compute / len(d)}


def tune_valves(venv, name: str, evaluations: int = 150, starts: int = 3, log=None) -> dict:
    """Tune ``name``'s parameters on the tuning seeds: the mean return over the venv's
    copies (copy i resets with TUNING.start + i: common random numbers), by scipy's bounded
    Nelder--Mead in the unit box of :data:`SPACES` (first simplex: edges of a tenth of each
    range) from ``starts`` points (the shipped parameters, then fixed random ones), each
    with an equal share of ``evaluations``. The best evaluation wins."""
    from scipy.optimize import minimize

    from pneugym.control.tuning import _simplex

    space = SPACES[name]
    names = list(space)
    low = np.array([space[n][0] for n in names])
    high = np.array([space[n][1] for n in names])
    history = []
    cap = [0]

    class Spent(Exception):
        pass

    def objective(u):
        if len(history) >= cap[0]:
            raise Spent
        values = dict(zip(names, (float(v) for v in low + np.clip(u, 0, 1) * (high - low))))
        res = rollout(venv, make_valve_policy(name, venv, values), TUNING.start)
        score = float(res["return"].mean())
        history.append({**values, "return_mean": score})
        if log is not None:
            log(history[-1])
        return -score

    rng = np.random.default_rng(0)
    shipped = np.array([DEFAULT_PARAMS[name][n] for n in names])
    x0s = [np.clip((shipped - low) / (high - low), 0, 1)] + [rng.uniform(0, 1, len(names))
                                                             for _ in range(starts - 1)]
    t0 = time.time()
    per = evaluations // starts
    for k, x0 in enumerate(x0s):
        cap[0] = len(history) + per + (evaluations - per * starts if k == starts - 1 else 0)
        try:
            minimize(objective, x0, method="Nelder-Mead", bounds=[(0, 1)] * len(names),
                     options={"maxfev": cap[0] - len(history), "xatol": 1e-3, "fatol": 1e-4,
                              "initial_simplex": _simplex(x0)})
        except Spent:
            pass
    best = max(history, key=lambda r: r["return_mean"])
    return {"policy": name, "parameters": names, "bounds": {n: list(space[n]) for n in names},
            "seeds": [TUNING.start, TUNING.start + venv.num_envs - 1], "episodes": venv.num_envs,
            "evaluations": len(history), "starts": starts, "start": history[0], "best": best,
            "wall_s": time.time() - t0, "history": history}


def ci95(values) -> float:
    v = np.asarray(values, dtype=float)
    return 1.96 * v.std(ddof=1) / math.sqrt(v.size) if v.size > 1 else math.inf


__all__ = ["DEFAULT_PARAMS", "SPACES", "VALVE_POLICIES", "ArmInverse", "ObservationLayout", "ValveRelay",
           "ValveSchedule", "ci95", "make_valve_policy", "rollout", "tune_valves"]
