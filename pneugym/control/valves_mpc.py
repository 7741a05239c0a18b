"""A privileged MPC for a Robot-v0 of 3/2 valves (``robot_tank_arm.toml``).

At each control step :class:`ValveMPC` copies the plant's exact simulation state (the
tank, every cell, the episode's compliance and target: what no observation gives, hence
*privileged*) into a planning core of ``3**K`` copies per plant copy, tries every joint
first action of the K valves (supply / hold / vent each), lets the tuned ``relay``
(:mod:`pneugym.control.valves`) finish the horizon, scores each by the task's own reward
summed over the horizon (cut at the episode's end) and applies the best first action.
The plant is never touched. It runs on a vector env of B copies (all planned at once, in
one batched core of B 3**K copies); ``step_ms`` records the compute of each decision.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from pneugym.control.valves import ValveRelay
from pneugym.errors import check_int

#: planning horizon (control steps) by default
HORIZON = 6


def _repeat_rows(value, m: int):
    """Every per-copy row of a state (arrays, nested lists, dicts of them) repeated m times."""
    if isinstance(value, dict):
        return {k: _repeat_rows(v, m) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return np.repeat(value, m, axis=0)
    if isinstance(value, list):
        return [row for row in value for _ in range(m)]
    return value


def replicate_core_state(state: dict, m: int) -> dict:
    """A RobotCore state of B copies as one of B m copies (each copy m times, in order)."""
    out = {k: _repeat_rows(v, m) for k, v in state.items() if k != "stepper"}
    st = state["stepper"]
    out["stepper"] = {k: (v if k == "t" else _repeat_rows(v, m)) for k, v in st.items()}
    return out


class ValveMPC:
    """Shooting over the first joint valve action, the relay as the tail (privileged)."""

    def __init__(self, venv, horizon: int = HORIZON, tail_params=None):
        from pneugym.envs.robot import RobotCore

        self.plant = venv.unwrapped
        self.robot = self.plant.robot
        self.horizon = check_int("horizon", horizon, 1, 200)
        k = len(self.robot.drives)
        self.choices = np.array(list(itertools.product(range(3), repeat=k)), dtype=np.int64)  # (3^K, K)
        self.m = len(self.choices)
        b = self.plant.num_envs
        self.model = RobotCore(self.robot, b * self.m)
        self.tail = ValveRelay(_CoreView(self.model), tail_params)
        self.step_ms: list[float] = []

    def reset(self, seed=None):
        self.tail.reset(seed)
        self._target_eq = None

    def __call__(self, obs):
        t0 = time.perf_counter()
        core, model, m = self.plant._core, self.model, self.m
        b = core.batch_size
        state = replicate_core_state(core.get_state(), m)
        if self._target_eq is None:  # a new episode: new networks (the episode's factors)
            model.set_state(state)
        else:  # the same networks: only the simulation state changes
            model.stepper.set_state(state["stepper"])
            for name in model._ARRAYS:
                getattr(model, name)[:] = state[name]
            model.steps[:] = state["steps"]
        obs_rows = np.repeat(np.asarray(obs, dtype=float), m, axis=0)
        if self._target_eq is None:  # the tail relay's targets: once per episode
            self.tail.reset()
            self.tail._targets(obs_rows)
            self._target_eq = self.tail.target_eq.copy()
        self.tail.target_eq = self._target_eq
        self.tail.prev = None
        remaining = self.robot.episode_steps - int(core.steps[0])
        score = np.zeros(b * m)
        actions = np.tile(self.choices, (b, 1))
        for j in range(max(1, min(self.horizon, remaining))):
            if j:
                actions = self.tail(model.observations())
            else:
                self.tail(obs_rows)  # the relay's rate memory follows the plant's observation
            rd, rg = model.step(model.task.check_action(actions, b * m))
            score += rd + rg
        best = np.argmax(score.reshape(b, m), axis=1)
        self.step_ms.append(1e3 * (time.perf_counter() - t0))
        return self.choices[best]


class _CoreView:
    """What ValveRelay reads of an env (``unwrapped.robot``, ``unwrapped._core``), of a core."""

    def __init__(self, core):
        self._core = core
        self.robot = core.robot

    @property
    def unwrapped(self):
        return self


__all__ = ["HORIZON", "ValveMPC", "replicate_core_state"]
