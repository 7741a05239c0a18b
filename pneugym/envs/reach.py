"""The single-actuator reach tasks: ``PneuGym/BendReach-v0`` and ``PneuGym/ValveReach-v0``.

Each environment is a thin Gymnasium shell around a one-channel
:class:`~pneugym.envs.core.ReachCore` of its task (``task_class``, :mod:`pneugym.envs.tasks`);
:mod:`pneugym.envs.vector` wraps the same core with B channels. ``step`` reads as: the task
checks the action, the core advances, observe, reward, info.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces, utils

from pneugym.envs.config import PneuConfig, make_config
from pneugym.envs.core import ReachCore
from pneugym.envs.rendering import HumanViewer, check_render_mode
from pneugym.envs.tasks import BendTask, ReachTask, ValveTask
from pneugym.errors import ParameterError, check_generator, check_table


def render_fps(control_period_s: float):
    """Frames per second of one frame per control period (an int when it is whole)."""
    fps = 1.0 / control_period_s
    return int(round(fps)) if abs(fps - round(fps)) < 1e-9 * fps else fps


def check_seed(seed) -> int | None:
    """A reset seed as a Python int >= 0 (numpy integers accepted), or None; ValueError
    naming the seed otherwise (Gymnasium's own check refuses numpy integers)."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"seed must be None or an integer >= 0, got {seed!r}")
    return int(seed)


class PneuReachEnv(gym.Env, utils.EzPickle):
    """Common machinery of the reach tasks (see :class:`BendReachEnv`, :class:`ValveReachEnv`)."""

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 20}
    #: The task (a :class:`~pneugym.envs.tasks.ReachTask` subclass) of this environment.
    task_class: type[ReachTask]

    def __init__(self, config: PneuConfig | None = None, render_mode: str | None = None,
                 config_file=None, **settings):
        utils.EzPickle.__init__(self, config, render_mode, config_file, **settings)
        self.config = make_config(config, config_file, **settings)
        self.render_mode = check_render_mode(render_mode)
        self._attach_core(ReachCore(self.config, self.task_class, 1))

    def _attach_core(self, core) -> None:
        """Take ``core`` (one channel) and derive the spaces, metadata and viewer from it."""
        self._core = core
        low, high = core.observation_bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = core.task.action_space()
        self.metadata = {**type(self).metadata, "render_fps": render_fps(self.config.control_period_s)}
        self._viewer = HumanViewer(self.metadata["render_fps"]) if self.render_mode == "human" else None
        self._needs_reset = True

    # -- the Gymnasium API ----------------------------------------------------------------------
    @property
    def model(self):
        """The MuJoCo model (``mujoco.MjModel``) of the scene: in dynamic mode the simulated
        chain, in kinematic mode the chain posed by Eq. 19 (made on first use)."""
        return self._core.scene_for(0).model

    @property
    def data(self):
        """The ``mujoco.MjData`` of :attr:`model`, posed at the current state."""
        return self._core.scene_for(0).data

    @property
    def dt(self) -> float:
        """Simulated seconds per ``step`` (= ``config.control_period_s``)."""
        return self.config.control_period_s

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=check_seed(seed))
        self._core.reset([0], [self.np_random])
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return self._core.observation(0), self._core.info(0)

    def step(self, action):
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before step()")
        core = self._core
        r_dist, r_gas = core.step(core.task.check_action(action, None))
        obs = core.observation(0)
        info = core.info(0)
        info["reward_distance"] = r_dist.item(0)
        info["reward_gas"] = r_gas.item(0)
        reward = info["reward_distance"] + info["reward_gas"]
        if self.render_mode == "human":
            self.render()
        # truncation is left to TimeLimit (max_episode_steps of the registration)
        return obs, reward, False, False, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; make the environment with "
                            "render_mode='rgb_array' to get frames")
            return None
        if self.render_mode == "rgb_array":
            return self._core.render(0)
        self._viewer.show(self._core.scene_for(0))
        return None

    def close(self):
        if self._viewer is not None:
            self._viewer.close()
        self._core.close()

    # -- state (planning, MPC) ----------------------------------------------------------------
    def get_state(self) -> dict:
        """A snapshot to restore with :meth:`set_state`, bit for bit: the whole simulation
        (:meth:`ReachCore.get_state`: fluid state with the integrator's memory, counters,
        target, regulator output, MuJoCo state in dynamic mode) and the env's random
        generator. A plain dict (``copy.deepcopy`` and ``pickle`` work). The step count of a
        ``TimeLimit`` wrapper is the wrapper's, not part of it (``info["time_s"]`` is)."""
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before get_state()")
        return {"env": type(self).__name__, "core": self._core.get_state(),
                "np_random": copy.deepcopy(self.np_random)}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` of an env of the same task and config shape."""
        if not isinstance(state, dict) or state.get("env") != type(self).__name__:
            raise ParameterError(f"state must come from {type(self).__name__}.get_state()")
        check_table("state", state, ("env", "core", "np_random"))
        check_generator("state np_random", state["np_random"])
        self._core.set_state(state["core"])
        self._np_random = copy.deepcopy(state["np_random"])
        self._needs_reset = False

    def __getstate__(self):
        """EzPickle's constructor arguments and, once reset, the simulation state: a copy
        or pickle continues exactly where this env is."""
        out = utils.EzPickle.__getstate__(self)
        if not self._needs_reset:
            out["simulation_state"] = self.get_state()
        return out

    def __setstate__(self, d):
        state = d.pop("simulation_state", None)
        utils.EzPickle.__setstate__(self, d)
        if state is not None:
            self.set_state(state)

    # -- extras ---------------------------------------------------------------------------------
    @property
    def task(self) -> ReachTask:
        """The task (actuator, sensors, rewards) of this environment."""
        return self._core.task

    @property
    def core(self) -> ReachCore:
        """The simulation (fluid stepper, mechanics, targets) behind this environment."""
        return self._core

    @property
    def skipped_solves(self) -> int:
        """Control periods in which the solver call was skipped (all gas at rest)."""
        return self._core.skipped_solves


_COMMON_DOC = r"""
    ## Observation Space

    A `Box(low, high, (6 + S,), float32)`; S = 0, 1 or N (= 10 by default) pressure sensors
    for `observation="none"`, `"end"` or `"all"` (default `"all"`). Positions are in actuator
    lengths L (0.1 m by default) in the chain plane, base at the origin, x along the straight
    actuator, y toward the side the pressure bends it; pressures are gauge, divided by
    `p_max_pa`.

    | Num   | Observation                                   | Min   | Max  | Unit            |
    |-------|-----------------------------------------------|-------|------|-----------------|
    | 0     | tip x                                         | -1.1  | 1.1  | L               |
    | 1     | tip y                                         | -1.1  | 1.1  | L               |
    | 2     | tip heading (angle of the last link to +x)    | -h    | h    | rad             |
    | 3     | target x                                      | -1.1  | 1.1  | L               |
    | 4     | target y                                      | -1.1  | 1.1  | L               |
    | 5     | inlet pressure (see Action Space)             | -0.5  | 1.5  | p_max           |
    | 6     | `"end"`: pressure at the sealed far end x = L | -0.5  | 1.5  | p_max           |
    | 6..6+N-1 | `"all"`: pressure at each bladder centre, inlet first | -0.5 | 1.5 | p_max  |

    h = max(pi, 2.25 N c_max p_max) with c_max the largest compliance randomisation allows.
    Values are clipped to the bounds; physically they stay inside (the tip within L of the
    base, pressures within [0, 1] by the solver's discrete maximum principle).
    `"none"` and `"end"` make the task partially observed: the pressure front that travels
    along the actuator (1-5 s) is then hidden from the agent. Two more sets have no
    pressure sensor in the actuator at all: `"tip"` (entries 0-4 only) and `"supply"`
    (entries 0-5, then the inlet flow of the last control period in actuator fills
    M(p_max) - M(0) per second, within +-1.5 / `control_period_s`). With `frame_stack` = k
    > 1 the observation is the last k such frames, oldest first (all k equal after a
    reset): the history a policy needs to infer what it cannot sense, e.g. an unknown
    compliance (`PneuGym/BendReachUncertain-v0`, docs/uncertain.md).

    ## Rewards

    ***reward*** = *reward_distance* + *reward_gas*, both in `info`, summing exactly to it:

    - *reward_distance* = -`distance_weight` * |tip - target| / L (default weight 1), after
      the step.
    - *reward_gas* = -`gas_weight` * max(0, M_step) / (M(p_max) - M(0)) (default weight 0.1):
      the gas drawn through the inlet during the step, M_step (net inflow, Pa m^3 = (p +
      p_atm) * volume), in units of the gas that fills the actuator from 0 to p_max. Gas
      that leaves through the inlet is not credited.

    ## Starting State

    Gas at rest at 0 Pa gauge everywhere (straight actuator). The target is the steady tip
    position of a uniform pressure u * p_max, u ~ U(`target_pressure_range`) = U(0.1, 0.9) by
    default, drawn from `self.np_random` at each reset (then, if configured, the domain
    factors); so every target is reachable, and u * p_max is given as
    `info["target_pressure_pa"]`.

    ## Episode End

    ### Termination
    The episode never terminates.

    ### Truncation
    By `TimeLimit`: `max_episode_steps` = 120 in the registration, i.e. 6 s at the default
    control period. Pass `gym.make(id, max_episode_steps=...)` with another
    `control_period_s` to keep the duration.

    ## Time scales (why these defaults)

    After an inlet pressure step of 0.1-1 bar on the default actuator
    (`fluid_model="resolved"`), the tip heading (the mean bladder pressure) reaches half of
    its final value after ~0.7 s and 90 % after 3.0-4.3 s; the bladder next to the inlet
    reaches 90 % after 0.7-0.85 s, the far-end bladder after 3.7-5.5 s (the long-wave model
    is ~10 % faster). The control period of 0.05 s (20 Hz) gives ~15 decisions within the
    fastest of these responses; 120 steps (6 s) let a constant command cover 95-98 % of the
    bend, so the task is solvable by the static inverse, yet a policy that overdrives and
    then holds earns a clearly better return.

    ## Info

    `time_s`, `tip_m` (x, y in m), `tip_heading_rad`, `target_m`, `target_pressure_pa`,
    `distance` (in L), `inlet_pressure_pa`, `end_pressure_pa`, `bladder_pressure_pa` (N,),
    `gas_mass_pa_m3` (gas in the actuator), `target_gas_mass_pa_m3` (gas at the target's
    uniform pressure), `domain_factors` (Pi_E, Pi_P, mu, c scale factors of the episode),
    `fluid_work` (the solver's counters this episode: steps, rejected_steps,
    newton_iterations, jacobians, flux_evaluations), `is_success` (the tip within
    `SUCCESS_DISTANCE` = 0.02 L of the target) and, after a step, the reward terms.

    ## Arguments

    `gym.make(id, config=PneuConfig(...), render_mode=None, **settings)`: `settings` override
    fields of :class:`~pneugym.envs.config.PneuConfig` (an unknown name raises a
    ParameterError listing the valid ones); every value is checked at construction.

    | Parameter               | Type             | Default        | Description                                      |
    |-------------------------|------------------|----------------|--------------------------------------------------|
    | `actuator`              | BladderActuator  | Fig. 4         | geometry and wall (Eq. 18)                       |
    | `gas`                   | Gas              | air, 1 bar     | viscosity (Pa s), p_atm (Pa)                     |
    | `fluid_model`           | str              | `"resolved"`   | `"resolved"` (Eq. 17) or `"longwave"` (Eq. 20)   |
    | `cells_per_channel`     | int              | `2`            | resolved grid: cells per connecting channel      |
    | `rtol`                  | float            | `1e-3`         | solver tolerance                                 |
    | `mechanics`             | str              | `"kinematic"`  | or `"dynamic"` (MuJoCo chain with inertia)       |
    | `compliance_rad_per_pa` | float            | 5.24e-7        | c of Eq. 19 (3 deg/bar)                          |
    | `compliance_scaling`    | str              | `"fixed"`      | or `"inverse_stiffness"`: c ~ 1 / (E w)          |
    | `observation`           | str              | `"all"`        | `"none"`, `"end"`, `"all"`, `"tip"`, `"supply"`  |
    | `p_max_pa`              | float            | `1e5`          | top of the pressure range, 1e2-1e6 Pa gauge      |
    | `control_period_s`      | float            | `0.05`         | seconds per step                                 |
    | `regulator_lag_s`       | float            | `0`            | BendReach: regulator time constant (s)           |
    | `valve_conductance_m3`  | float            | 3.18e-12       | ValveReach: valve conductance G (m^3)            |
    | `target_pressure_range` | (float, float)   | `(0.1, 0.9)`   | target pressures, fractions of p_max             |
    | `distance_weight`       | float            | `1`            | weight of *reward_distance*                      |
    | `gas_weight`            | float            | `0.1`          | weight of *reward_gas*                           |
    | `randomize_pi_e`        | (float, float)   | `(1, 1)`       | factor range on Pi_E (scales E)                  |
    | `randomize_pi_p`        | (float, float)   | `(1, 1)`       | factor range on Pi_P (scales p_atm)              |
    | `randomize_viscosity`   | (float, float)   | `(1, 1)`       | factor range on mu                               |
    | `randomize_compliance`  | (float, float)   | `(1, 1)`       | factor range on c                                |
    | `frame_stack`           | int              | `1`            | frames in the observation, 1-64, oldest first    |
    | `target_period_range_s` | (float, float)   | `(0.5, 3.0)`   | Track only: target signal periods (s)            |
    | `fluid_parallel`        | bool             | `False`        | numba threads over a batch's channels            |
    | `render_width`, `render_height` | int      | `480`, `480`   | frame size (px)                                  |
    | `camera`                | str              | `"bend"`       | `"bend"` or `"side"`                             |

    Domain randomisation: each factor is drawn log-uniformly in its range (Pi_E factors
    within [0.03, 100], the others within [0.01, 100]) at reset;
    Pi_E = E w / (p_in r) is scaled through Young's modulus, Pi_P = p_atm / p_in through the
    atmospheric pressure (p_max stays the same gauge pressure), mu and c directly.

    ## Rendering

    `render_mode="rgb_array"`: a uint8 (H, W, 3) frame of the MuJoCo chain, links coloured
    by bladder pressure (viridis, 0 to p_max), the target as a red ring; the MuJoCo scene and
    its GL context are made only when the first frame is asked for. `render_mode="human"`
    opens a MuJoCo viewer window and needs a display: without one (no DISPLAY or
    WAYLAND_DISPLAY) the env is made, and its first frame (`render()`, which `reset()` and
    `step()` call in this mode) raises `DisplayError`. Headless, Gymnasium's `check_env`
    needs `skip_render_check=True` (it makes an env of every declared mode and renders it).
    `env.unwrapped.model` and `env.unwrapped.data` are the MuJoCo scene's `MjModel` and
    `MjData`. `metadata["render_fps"]` =
    1 / `control_period_s` (20).

    ## Version History

    * v0: initial release. Since then the default resolved grid has 2 cells per connecting
      channel instead of 4 (`cells_per_channel`): the bladder pressures moved by at most
      3e-5 p_max, a fifth of the solver tolerance's 2e-4, for 30 % less solver time.
"""


class BendReachEnv(PneuReachEnv):
    __doc__ = r"""
    ## Description

    A miniature pneumatic bending actuator (the paper's Fig. 4: a 10 cm channel of 10
    bladders joined by 50 um channels, air at 1 bar) is fed by a pressure regulator at its
    inlet; its far end is sealed. Gas flows along the channel by the viscous-compressible
    lubrication model (Eq. 11/17, or long-wave Eq. 20), each bladder bends its joint by
    c * p (Eq. 19), and the tip of the resulting chain must reach a target. The pressure
    front takes seconds to travel: the agent must anticipate the delay.

    ## Action Space

    A `Box(-1, 1, (1,), float32)`: the regulator command.

    | Num | Action                  | Min | Max | Unit                                       |
    |-----|-------------------------|-----|-----|--------------------------------------------|
    | 0   | inlet pressure command  | -1  | 1   | p_cmd = (a + 1) / 2 * p_max (Pa gauge)     |

    -1 = 0 Pa gauge (atmosphere), +1 = `p_max_pa` (default 1e5 Pa = 1 bar). Actions outside
    [-1, 1] are clipped; a non-finite action raises ValueError. The regulator holds p_cmd
    at the inlet for the control period (`regulator_lag_s` = 0, default) or follows it with
    a first-order lag tau: dp/dt = (p_cmd - p) / tau, exact at the ends of
    n = min(8, ceil(dt / tau)) sub-intervals and linear within each (the fluid stepper's
    inlet-pressure ramp). Observation 5 is the regulator output p / p_max.
    """ + _COMMON_DOC

    task_class = BendTask


class ValveReachEnv(PneuReachEnv):
    __doc__ = r"""
    ## Description

    The actuator of :class:`BendReachEnv` (the paper's Fig. 4, far end sealed) behind a
    three-way valve instead of a regulator: the agent can only connect the inlet to a supply
    at `p_max_pa`, close it, or vent it to the atmosphere. To hold the tip at the target it
    must meter the right amount of gas and then close the valve, while the pressure front is
    still travelling.

    ## Action Space

    `Discrete(3)`:

    | Num | Action | Inlet boundary condition                                                 |
    |-----|--------|--------------------------------------------------------------------------|
    | 0   | supply | valve open to a reservoir at p_max through conductance G                  |
    | 1   | hold   | inlet sealed (no flow)                                                   |
    | 2   | vent   | valve open to the atmosphere (0 Pa gauge) through G                       |

    G = `valve_conductance_m3` (default: a 1 mm long, 0.3 mm radius restriction, fast next to
    the actuator's own channels). The valve starts closed. Anything but an integer 0, 1 or
    2 (a Python or numpy integer; not a float, not even 1.0) raises ValueError. Observation 5
    is the gauge pressure in the inlet's first cell (a port sensor), / p_max. `regulator_lag_s` must be 0.
    """ + _COMMON_DOC

    task_class = ValveTask
