"""``PneuGym/Track-v0``: the tip of the BendReach actuator follows a moving target.

:class:`TrackTask` is :class:`~pneugym.envs.tasks.BendTask` (a pressure regulator at the
inlet) with a target that moves along the steady-pose curve: the target pressure u(t) p_max
is a smooth random signal (a sum of :data:`N_SINES` sinusoids, periods drawn in
``target_period_range_s``, rescaled into ``target_pressure_range``) and the target is the
steady tip of that uniform pressure, so it is always reachable. Two compiled functions do
the per-step work: :func:`track_targets` (the signal and its steady tips, now and at the
preview times) and :func:`track_observe` (the observation, frame stack included), called
after the shared post-step. :class:`TrackEnv` (the manual) and :class:`TrackVectorEnv` are
the Gymnasium shells.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneugym.envs import physics as ph
from pneugym.envs import tasks as tk
from pneugym.envs._poststep import DT, LENGTH, P_MAX
from pneugym.envs.config import PneuConfig, sample_domain
from pneugym.envs.reach import PneuReachEnv
from pneugym.envs.tasks import (
    FLOW_OBS_BOUND_FILLS,
    POSITION_OBS_BOUND,
    PRESSURE_OBS_BOUNDS,
    REWARD_KEYS,
    STATE_ARRAYS,
    BendTask,
)
from pneugym.envs.vector import PneuReachVectorEnv

#: Steps per episode of ``PneuGym/Track-v0``: 8 s at the default 0.05 s control period.
TRACK_EPISODE_STEPS = 160
#: Sinusoids in the target signal.
N_SINES = 3
#: Range of each sinusoid's amplitude before the sum is rescaled (uniform).
AMPLITUDE_RANGE = (0.5, 1.0)
#: How far ahead (s) the observation previews the target.
PREVIEW_S = (0.25, 0.5, 0.75, 1.0)
#: The observation sets of Track and the sensors each adds after the 13 position entries.
SENSOR_SETS = ("none", "end", "all", "tip", "supply")
_NONE, _END, _ALL, _TIP, _SUPPLY = range(5)
#: Size of one frame before the sensors: tip (3), target (2), preview (2 per time).
POSITION_SIZE = 5 + 2 * len(PREVIEW_S)


class TrackTask(BendTask):
    """Track a moving target with a regulator-fed actuator (see the module docstring).

    Per-channel arrays (B leading), in place only: ``signal`` (B, N_SINES, 3: amplitude,
    angular frequency rad/s, phase rad), ``preview`` (B, K, 2: the target at the
    :data:`PREVIEW_S` times ahead, m), ``mass_cubic`` (B, 4: the gas of a uniform pressure
    as a cubic in p / p_max, Pa m^3, exact for the thin-shell wall) and ``obs`` (B, k S).
    ``target_pressure`` and ``target`` follow the signal, ``mass_target`` is the gas at the
    current target pressure.
    """

    name = "track"
    observation_sets = SENSOR_SETS
    stacks_frames = True

    def __init__(self, config: PneuConfig, batch_size: int):
        super().__init__(config, batch_size)
        b, n, k = int(batch_size), config.n_bladders, config.frame_stack
        self.mode = SENSOR_SETS.index(config.observation)
        extra = (1, 2, 1 + n, 0, 2)[self.mode]
        self.frame_size = size = POSITION_SIZE + extra
        low = np.full(size, -POSITION_OBS_BOUND)
        high = np.full(size, POSITION_OBS_BOUND)
        low[2], high[2] = -self.heading_bound, self.heading_bound
        if extra:
            low[POSITION_SIZE:], high[POSITION_SIZE:] = PRESSURE_OBS_BOUNDS
        if self.mode == _SUPPLY:
            flow = FLOW_OBS_BOUND_FILLS / config.control_period_s
            low[-1], high[-1] = -flow, flow
        self.frame_bounds = np.stack([low, high])
        self.observation_size = k * size
        self.bounds = (np.tile(low, k).astype(np.float32), np.tile(high, k).astype(np.float32))
        self.signal = np.zeros((b, N_SINES, 3))
        self.preview = np.zeros((b, len(PREVIEW_S), 2))
        self.mass_cubic = np.zeros((b, 4))
        self.obs = np.zeros((b, self.observation_size), np.float32)
        self.offsets = np.array((0.0, *PREVIEW_S))
        self.u_range = np.array(config.target_pressure_range, dtype=float)
        self._all = np.ones(b, bool)
        self._times = np.zeros(b)

    # -- the target -----------------------------------------------------------------------
    def initialize_episode(self, physics, idx, rngs) -> None:
        """Draw the episodes of channels ``idx``: per channel the signal's periods
        (log-uniform in ``target_period_range_s``), phases (uniform in [0, 2 pi)) and
        amplitudes (uniform in :data:`AMPLITUDE_RANGE`), then the domain factors (only if
        the config randomises); the target starts at the signal's value at t = 0."""
        cfg = self.config
        lo, hi = np.log(cfg.target_period_range_s)
        x = np.linspace(0.0, 1.0, 4)
        for k, rng in zip(idx, rngs):
            periods = np.exp(rng.uniform(lo, hi, N_SINES))
            phases = rng.uniform(0.0, 2.0 * math.pi, N_SINES)
            amplitudes = rng.uniform(*AMPLITUDE_RANGE, N_SINES)
            physics.set_domain(k, sample_domain(cfg, rng))
            self.signal[k] = np.stack([amplitudes, 2.0 * math.pi / periods, phases], axis=1)
            masses = [physics.uniform_mass(k, v * cfg.p_max_pa) for v in x]
            self.mass_cubic[k] = np.polyfit(x, masses, 3)
        physics.restart(idx)
        active = np.zeros(self.channel.shape[1], bool)
        active[idx] = True
        self._update_targets(physics, active, 0.0)
        self.initial_inlet(physics.stepper, idx)

    def _update_targets(self, physics, active, ahead_s: float) -> None:
        np.add(physics.elapsed, ahead_s, out=self._times)
        track_targets(self.signal, self.u_range, self._times, self.offsets, physics.compliance,
                      self.config.n_bladders, physics.base_mech.link_length_m,
                      self.config.p_max_pa, active, self.target, self.preview,
                      self.target_pressure, self.mass_target, self.mass_cubic)

    def target_fraction(self, k: int, times_s) -> np.ndarray:
        """u(t) of channel ``k`` (target pressure / p_max) at episode times ``times_s`` (s)."""
        t = np.asarray(times_s, dtype=float)[..., None]
        a, w, phase = self.signal[k].T
        s = (a * np.sin(w * t + phase)).sum(axis=-1) / a.sum()
        lo, hi = self.u_range
        return lo + (hi - lo) * 0.5 * (1.0 + s)

    def apply(self, physics, p_cmd: np.ndarray, active) -> None:
        """The target moves to the end of the period, then the regulator acts (BendTask)."""
        self._update_targets(physics, self._all if active is None else active,
                             self.config.control_period_s)
        super().apply(physics, p_cmd, active)

    # -- the observation ------------------------------------------------------------------
    def finish_observation(self, arrays, physics, active, stepped: bool) -> bool:
        return track_observe(arrays, self.preview, self.mode, self.frame_bounds, self.obs,
                             active, stepped)

    def observation_array(self, arrays) -> np.ndarray:
        return self.obs

    # -- state ----------------------------------------------------------------------------
    _STATE = (*STATE_ARRAYS, "signal", "preview", "mass_cubic", "obs")

    def get_state(self) -> dict:
        return {name: getattr(self, name).copy() for name in self._STATE}

    def _state_names(self) -> tuple:
        return self._STATE



@njit(cache=True)
def track_targets(signal, u_range, times, offsets, compliance, n_links, link_length, p_max,
                  active, target, preview, target_pressure, mass_target, mass_cubic):
    """For each ``active`` channel: u at ``times`` + each of ``offsets`` (s; offsets[0] = 0
    is the current target), u = lo + (hi - lo)(1 + sum a sin(w t + phase) / sum a) / 2, and
    the steady tip of the uniform pressure u p_max (Eq. 19 with every joint at c u p_max):
    the current one to ``target`` (m), ``target_pressure`` (Pa), ``mass_target`` (the
    cubic, Pa m^3), the later ones to ``preview``."""
    lo, hi = u_range[0], u_range[1]
    for b in range(times.shape[0]):
        if not active[b]:
            continue
        total = 0.0
        for i in range(signal.shape[1]):
            total += signal[b, i, 0]
        for j in range(offsets.shape[0]):
            t = times[b] + offsets[j]
            s = 0.0
            for i in range(signal.shape[1]):
                s += signal[b, i, 0] * math.sin(signal[b, i, 1] * t + signal[b, i, 2])
            u = lo + (hi - lo) * 0.5 * (1.0 + s / total)
            step = compliance[b] * u * p_max
            phi = 0.0
            x = 0.0
            y = 0.0
            for _ in range(n_links):
                phi += step
                x += math.cos(phi)
                y += math.sin(phi)
            if j == 0:
                target[b, 0] = link_length * x
                target[b, 1] = link_length * y
                target_pressure[b] = u * p_max
                c = mass_cubic[b]
                mass_target[b] = ((c[0] * u + c[1]) * u + c[2]) * u + c[3]
            else:
                preview[b, j - 1, 0] = link_length * x
                preview[b, j - 1, 1] = link_length * y


@njit(cache=True)
def track_observe(a, preview, mode, frame_bounds, obs, active, stepped):
    """Track's observation of each ``active`` channel from the post-step's arrays ``a``:
    one frame (tip x, y / L, heading, target x, y / L, the preview points / L, then the
    sensors of ``mode``), clipped to ``frame_bounds`` (2, S); after a step (``stepped``)
    the stack ``obs`` (B, k S) shifts by one frame and the new one goes last, after a
    reset all k frames are the new one. False if an entry is not finite."""
    size = frame_bounds.shape[1]
    frames = obs.shape[1] // size
    length, p_max, dt = a.params[LENGTH], a.params[P_MAX], a.params[DT]
    inlet, end = a.task_channel[tk.INLET], a.task_channel[tk.END]
    last, full, rest = a.channel[ph.LAST_INFLOW], a.channel[ph.MASS_FULL], a.channel[ph.MASS_REST]
    vals = np.empty(size)
    n_preview = preview.shape[1]
    for b in range(obs.shape[0]):
        if not active[b]:
            continue
        vals[0] = a.tip[b, 0] / length
        vals[1] = a.tip[b, 1] / length
        vals[2] = a.tip[b, 2]
        vals[3] = a.target[b, 0] / length
        vals[4] = a.target[b, 1] / length
        for j in range(n_preview):
            vals[5 + 2 * j] = preview[b, j, 0] / length
            vals[6 + 2 * j] = preview[b, j, 1] / length
        s = 5 + 2 * n_preview
        if mode != 3:  # every set but "tip" has the inlet (supply) pressure
            vals[s] = inlet[b] / p_max
        if mode == 1:
            vals[s + 1] = end[b] / p_max
        elif mode == 2:
            for j in range(a.bladder_p.shape[1]):
                vals[s + 1 + j] = a.bladder_p[b, j] / p_max
        elif mode == 4:
            vals[s + 1] = last[b] / (dt * (full[b] - rest[b]))
        for j in range(size):
            if not math.isfinite(vals[j]):
                return False
            vals[j] = min(max(vals[j], frame_bounds[0, j]), frame_bounds[1, j])
        first = (frames - 1) * size if stepped else 0
        if stepped:
            for j in range(first):
                obs[b, j] = obs[b, j + size]
        for f in range(first, frames * size, size):
            for j in range(size):
                obs[b, f + j] = vals[j]
    return True


_MANUAL = r"""
    ## Description

    The actuator of :class:`~pneugym.envs.reach.BendReachEnv` (the paper's Fig. 4: a 10 cm
    channel of 10 bladders, far end sealed, a pressure regulator at the inlet), whose tip
    must follow a *moving* target. The target pressure u(t) p_max is a smooth random signal,
    the sum of 3 sinusoids with periods drawn log-uniformly in `target_period_range_s`
    (0.5-3 s), amplitudes in [0.5, 1] and phases in [0, 2 pi), rescaled into
    `target_pressure_range` (0.1-0.9): u = lo + (hi - lo)(1 + sum a sin(w t + phase) / sum a) / 2.
    The target is the steady tip of the uniform pressure u(t) p_max, so it moves along the
    steady-pose curve and is always reachable. The gas takes ~0.7 s to bring the tip half
    way after a pressure step, so a target with a period of 0.5-3 s cannot be followed by
    feedback alone: the controller must anticipate the delay, which the observation allows
    by previewing the target 0.25, 0.5, 0.75 and 1 s ahead.

    ## Action Space

    A `Box(-1, 1, (1,), float32)`: the regulator command, as BendReach: p_cmd = (a + 1) / 2 *
    p_max (Pa gauge), clipped to [-1, 1]; a non-finite action raises ValueError;
    `regulator_lag_s` as BendReach.

    ## Observation Space

    A `Box(low, high, (k F,), float32)`: the last k = `frame_stack` frames (default 1),
    oldest first; after a reset every frame is the reset one. One frame has F = 13 + S
    entries (positions in actuator lengths L, base at the origin, x along the straight
    actuator, y toward the bend; pressures gauge / `p_max_pa`):

    | Num   | Observation                                       | Min   | Max  | Unit          |
    |-------|---------------------------------------------------|-------|------|---------------|
    | 0, 1  | tip x, y                                          | -1.1  | 1.1  | L             |
    | 2     | tip heading (angle of the last link to +x)        | -h    | h    | rad           |
    | 3, 4  | target x, y now                                   | -1.1  | 1.1  | L             |
    | 5..12 | target x, y at t + 0.25, 0.5, 0.75, 1.0 s         | -1.1  | 1.1  | L             |
    | 13..  | sensors of `observation` (below)                  |       |      |               |

    | `observation` | S     | entries 13..                                                   |
    |---------------|-------|----------------------------------------------------------------|
    | `"all"`       | 1 + N | inlet (regulator output), every bladder centre (-0.5..1.5 p_max) |
    | `"end"`       | 2     | inlet, the sealed far end (-0.5..1.5 p_max)                     |
    | `"none"`      | 1     | inlet (-0.5..1.5 p_max): no sensor in the actuator             |
    | `"supply"`    | 2     | supply pressure (regulator output, p_max), inlet flow (+-1.5 / dt fills/s) |
    | `"tip"`       | 0     | nothing but the positions: no pressure sensor at all           |

    h = max(pi, 2.25 N c_max p_max) as in BendReach. The inlet flow is the net gas that
    entered during the last period over the period, in units of the gas that fills the
    actuator from 0 to p_max, per s. Values are clipped to the bounds.

    ## Rewards

    ***reward*** = *reward_distance* + *reward_gas*, both in `info["reward_terms"]` and in
    `info` itself, summing exactly to it: *reward_distance* = -`distance_weight` *
    |tip - target| / L with the target at the end of the step; *reward_gas* = -`gas_weight`
    * max(0, M_step) / (M(p_max) - M(0)), the gas drawn through the inlet during the step
    over the gas that fills the actuator (as BendReach).

    ## Starting State

    Gas at rest at 0 Pa gauge (straight actuator); the signal is drawn from
    `self.np_random` at each reset (periods, phases, amplitudes, then the domain factors if
    randomised). `info["target_pressure_pa"]` is u(t) p_max now, `info["target_m"]` the
    target now, `info["target_gas_mass_pa_m3"]` the gas of the uniform state u(t) p_max.
    `env.unwrapped.task.target_fraction(0, t)` gives u at any episode time t (what a
    model-based controller may use).

    ## Info

    As BendReach (`time_s`, `tip_m`, `tip_heading_rad`, `target_m`, `target_pressure_pa`,
    `distance`, pressures, gas, `domain_factors`, `fluid_work`), and after a step
    `reward_distance`, `reward_gas` and `reward_terms` (a dict of the two).

    ## Episode End

    Never terminates; truncated by `TimeLimit` after `max_episode_steps` = 160 (8 s).

    ## Arguments

    `gym.make("PneuGym/Track-v0", config=PneuConfig(...), render_mode=None, **settings)`: every
    :class:`~pneugym.envs.config.PneuConfig` field, as BendReach's table; Track also uses
    `frame_stack` (int in [1, 64], default `1`), `target_period_range_s` (default
    `(0.5, 3.0)` s) and `observation` `"tip"` or `"supply"`. Domain randomisation
    (`randomize_pi_e`, `randomize_pi_p`, `randomize_viscosity`, `randomize_compliance`)
    works as in BendReach, per episode; with it, `frame_stack` > 1 gives a policy the
    history it needs to adapt.

    ## Rendering

    `"rgb_array"`: the MuJoCo chain, links coloured by bladder pressure (viridis, 0 to
    p_max), the current target as a red ring; `"human"`: a viewer window (needs a display).

    ## Version History

    * v0: initial release (pneugym 0.2.0).
"""


class TrackEnv(PneuReachEnv):
    __doc__ = _MANUAL
    task_class = TrackTask

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        info["reward_terms"] = {key: info[key] for key in REWARD_KEYS}
        return obs, reward, terminated, truncated, info


class TrackVectorEnv(PneuReachVectorEnv):
    """B :class:`TrackEnv` in one batch (see :class:`~pneugym.envs.vector.PneuReachVectorEnv`;
    ``max_episode_steps`` defaults to :data:`TRACK_EPISODE_STEPS`)."""

    task_class = TrackTask

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = TRACK_EPISODE_STEPS,
                 render_mode: str | None = None, config: PneuConfig | None = None,
                 config_file=None, **settings):
        super().__init__(num_envs, max_episode_steps, render_mode, config, config_file, **settings)

    def step(self, actions):
        obs, rewards, terminated, truncated, info = super().step(actions)
        if "reward_distance" in info:
            info["reward_terms"] = {key: info[key] for key in REWARD_KEYS}
            info["_reward_terms"] = info["_reward_distance"].copy()
        return obs, rewards, terminated, truncated, info

