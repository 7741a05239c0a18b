"""``PneuGym/ArmReach-v0``: a planar arm of S pneumatic actuators in series.

:class:`ArmCore` is the batched simulation (B arms, one :class:`~pneugym.fluid.FluidStepper`
of B x S channels: every segment's actuator has the same number of bladders, hence the same
cell count, so the segments of all arms advance in one batched solver call although their
lengths -- and so their delays -- differ). :class:`ArmReachEnv` and
:class:`ArmReachVectorEnv` wrap it like the single-actuator environments wrap
:class:`~pneugym.envs.core.ReachCore`, with the same Gymnasium semantics (they reuse
:class:`~pneugym.envs.reach.PneuReachEnv`'s and
:class:`~pneugym.envs.vector.PneuReachVectorEnv`'s step, reset, render and state code).
"""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces, utils
from gymnasium.vector.utils import batch_space

from pneugym.chain.arm import ArmScene, arm_tip_poses, check_segment_lengths
from pneugym.envs.config import DEFAULT_EPISODE_STEPS, OBSERVATION_SETS, PneuConfig, make_config
from pneugym.envs.physics import _copy_stepper, uniform_mass
from pneugym.envs.reach import PneuReachEnv, render_fps
from pneugym.envs.rendering import check_render_mode, draw_target
from pneugym.envs.tasks import POSITION_OBS_BOUND, PRESSURE_OBS_BOUNDS
from pneugym.envs.vector import PneuReachVectorEnv
from pneugym.errors import ParameterError, check_int
from pneugym.fluid import FluidStepper

#: Segment lengths of the registered arm, base first (m): 10, 7 and 5 cm actuators of 10
#: bladders each (the Fig. 4 cross-section), so the base segment is the slowest.
DEFAULT_SEGMENT_LENGTHS_M = (0.10, 0.07, 0.05)
#: The keys of every reset and step ``info`` (then, after a step, the reward terms).
ARM_INFO_KEYS = ("time_s", "tip_m", "tip_heading_rad", "target_m", "target_pressure_pa",
                 "distance", "inlet_pressure_pa", "end_pressure_pa", "bladder_pressure_pa",
                 "gas_mass_pa_m3")
ARM_REWARD_KEYS = ("reward_distance", "reward_gas")


class ArmTask:
    """The arm's actuators: S pressure regulators, one per segment inlet (far ends sealed).

    Action a in [-1, 1]^S -> command p_k = (a_k + 1) / 2 * p_max (Pa gauge), held over
    the control period (clipped; non-finite or mis-shaped actions raise ParameterError).
    """

    name = "arm"

    def __init__(self, n_segments: int, p_max_pa: float):
        self.n_segments, self.p_max_pa = n_segments, p_max_pa

    def action_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(self.n_segments,), dtype=np.float32)

    def check_action(self, actions, batch: int | None) -> np.ndarray:
        """(B, S) regulator commands (Pa) of checked actions."""
        s = self.n_segments
        want = (s,) if batch is None else (batch, s)
        try:
            a = np.asarray(actions, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"action must be numbers of shape {want}, got {actions!r}") from None
        if a.shape != want:
            raise ParameterError(f"action must have shape {want}, got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ParameterError(f"action must be finite, got {actions!r}")
        return (np.clip(a.reshape(-1, s), -1.0, 1.0) + 1.0) * (0.5 * self.p_max_pa)


class ArmCore:
    """B arms of S segments advanced together (see the module docstring and the manual).

    Arrays (B leading): ``bladder_p`` (B, S, N) Pa, ``tip`` (B, 3) m/m/rad, ``target``
    (B, 2) m, ``target_pressure`` (B, S) Pa, ``distance`` (B,) in L, ``inflow`` (B, S)
    gas drawn this episode (Pa m^3), ``elapsed`` (B,) s.
    """

    def __init__(self, config: PneuConfig, segment_lengths_m, batch_size: int):
        if config.randomized:
            raise ParameterError("ArmReach does not randomise the domain: the randomize_* "
                                 "ranges must stay (1, 1)")
        if config.regulator_lag_s != 0.0:
            raise ParameterError(f"regulator_lag_s must be 0 for ArmReach (ideal regulators), "
                                 f"got {config.regulator_lag_s:g} s")
        self.config = config
        self.lengths = check_segment_lengths(segment_lengths_m)
        self.length_m = float(sum(self.lengths))
        self.batch_size = b = int(batch_size)
        self.n_segments = s = len(self.lengths)
        self.n_bladders = n = config.n_bladders
        self.task = ArmTask(s, config.p_max_pa)
        kw = {"model": config.fluid_model, "cells_per_channel": config.cells_per_channel}
        self.segment_grids = [dataclasses.replace(config.actuator, length=L).grid(**kw)
                              for L in self.lengths]
        self.grids = self.segment_grids * b          # channel b * S + k is segment k of arm b
        self.c = config.compliance
        gas = config.gas
        self.mass_rest = np.array([uniform_mass(g, gas, 0.0) for g in self.segment_grids])
        self.mass_span = np.array([uniform_mass(g, gas, config.p_max_pa) for g in self.segment_grids]
                                  ) - self.mass_rest
        self.bladder_p = np.zeros((b, s, n))
        self.tip = np.zeros((b, 3))
        self.tip[:, 0] = self.length_m
        self.target = np.zeros((b, 2))
        self.target_pressure = np.zeros((b, s))
        self.distance = np.zeros(b)
        self.inflow = np.zeros((b, s))
        self._seen_inflow = np.zeros(b * s)
        self.elapsed = np.zeros(b)
        self.reward_distance = np.zeros(b)
        self.reward_gas = np.zeros(b)
        self.skipped_solves = 0
        self.stepper: FluidStepper | None = None
        self.scenes = ([ArmScene(self.lengths, n, compliance_rad_per_pa=self.c, mode="dynamic")
                        for _ in range(b)] if config.mechanics == "dynamic" else None)
        self.view = None
        self.sensors = OBSERVATION_SETS.index(config.observation)
        self.observation_size = 5 + s + (0, s, s * n)[self.sensors]
        self.heading_bound = max(math.pi, 1.5 * s * n * self.c * config.p_max_pa * PRESSURE_OBS_BOUNDS[1])
        high = np.full(self.observation_size, PRESSURE_OBS_BOUNDS[1])
        low = np.full(self.observation_size, PRESSURE_OBS_BOUNDS[0])
        low[[0, 1, 3, 4]], high[[0, 1, 3, 4]] = -POSITION_OBS_BOUND, POSITION_OBS_BOUND
        low[2], high[2] = -self.heading_bound, self.heading_bound
        self.bounds = (low.astype(np.float32), high.astype(np.float32))
        self.obs = np.zeros((b, self.observation_size), np.float32)

    # -- the episode ------------------------------------------------------------------------
    def steady_tip(self, segment_pressures) -> np.ndarray:
        """(M, 3) tip pose of M arms whose segment k holds the uniform pressure p_k (Pa)."""
        p = np.asarray(segment_pressures, dtype=float)
        return arm_tip_poses(np.repeat(p[:, :, None], self.n_bladders, axis=2), self.c, self.lengths)

    def reset(self, channels, rngs) -> None:
        """New episodes in arms ``channels``: target pressures u_k p_max, u_k ~ U(range),
        drawn from ``rngs`` (one per arm); the target is their steady tip."""
        idx = np.atleast_1d(np.asarray(channels, dtype=int))
        lo, hi = self.config.target_pressure_range
        for k, rng in zip(idx, rngs):
            self.target_pressure[k] = rng.uniform(lo, hi, self.n_segments) * self.config.p_max_pa
        self.target[idx] = self.steady_tip(self.target_pressure[idx])[:, :2]
        self._rebuild_stepper(idx)
        self.inflow[idx] = 0.0
        self.elapsed[idx] = 0.0
        self.reward_distance[idx] = 0.0
        self.reward_gas[idx] = 0.0
        if self.scenes is not None:
            for k in idx:
                self.scenes[k].reset()
        active = np.zeros(self.batch_size, bool)
        active[idx] = True
        self._read_out(active, advance_chain=False)

    def _rebuild_stepper(self, idx) -> None:
        """A fresh stepper; arms not in ``idx`` keep their gas and inlet settings."""
        s, old = self.n_segments, self.stepper
        keep = np.ones(self.batch_size, bool)
        keep[idx] = False
        rows = np.repeat(keep, s)
        p0 = 0.0 if old is None or not keep.any() else np.where(rows[:, None], old.p, 0.0)
        st = FluidStepper(self.grids, self.config.gas, rtol=self.config.rtol, initial_pressure=p0,
                          parallel=self.config.fluid_parallel)
        in_p = np.zeros(self.batch_size * s) if old is None else np.where(rows, old.in_p, 0.0)
        st.set_inlet("pressure", pressure=in_p)
        if old is not None and keep.any():
            st.t = old.t  # (a fresh batch starts at t = 0: the step sizes depend on t's bits)
        self.stepper = st
        self._seen_inflow[:] = 0.0

    def step(self, commands: np.ndarray, active: np.ndarray | None = None):
        """One control period with (B, S) regulator commands (Pa); inactive arms keep their
        inlets. Returns the reward terms (B,), (B,)."""
        st, cfg = self.stepper, self.config
        every = active is None or bool(active.all())
        act = np.ones(self.batch_size, bool) if every else active
        p_cmd = commands.reshape(-1) if every else np.where(np.repeat(act, self.n_segments),
                                                            commands.reshape(-1), st.in_p)
        if np.array_equal(p_cmd, st.in_p) and st.all_at_rest():
            st.t = st.t + cfg.control_period_s
            self.skipped_solves += 1
        else:
            st.set_inlet("pressure", pressure=p_cmd)
            st.advance(cfg.control_period_s)
        inflow = st.inflow
        drawn = (inflow - self._seen_inflow).reshape(self.batch_size, self.n_segments)
        self._seen_inflow[:] = inflow
        self.inflow[act] += drawn[act]
        self.elapsed[act] += cfg.control_period_s
        self._read_out(act, advance_chain=True)
        gas = np.maximum(drawn, 0.0).sum(axis=1) / self.mass_span.sum()
        self.reward_distance[act] = -cfg.distance_weight * self.distance[act]
        self.reward_gas[act] = -cfg.gas_weight * gas[act]
        return self.reward_distance, self.reward_gas

    def _read_out(self, active, advance_chain: bool) -> None:
        cfg, b, s = self.config, self.batch_size, self.n_segments
        p = self.stepper.probe_pressure().reshape(b, s, self.n_bladders)
        self.bladder_p[active] = p[active]
        if self.scenes is None:
            self.tip[active] = arm_tip_poses(self.bladder_p[active], self.c, self.lengths)
        else:
            for k in np.flatnonzero(active):
                if advance_chain:
                    self.scenes[k].follow(self.bladder_p[k], cfg.control_period_s)
                self.tip[k] = self.scenes[k].tip_pose()
        self.distance[active] = np.hypot(*(self.tip[active, :2] - self.target[active]).T) / self.length_m
        obs = np.empty((b, self.observation_size))
        obs[:, :3] = self.tip
        obs[:, :2] /= self.length_m
        obs[:, 3:5] = self.target / self.length_m
        obs[:, 5:5 + s] = self.stepper.in_p.reshape(b, s) / cfg.p_max_pa
        if self.sensors == 1:
            obs[:, 5 + s:] = self.stepper.end_pressure().reshape(b, s) / cfg.p_max_pa
        elif self.sensors == 2:
            obs[:, 5 + s:] = self.bladder_p.reshape(b, -1) / cfg.p_max_pa
        np.clip(obs, *self.bounds, out=obs)
        if not np.isfinite(obs).all():
            raise FloatingPointError(f"non-finite observation (bladder pressures {self.bladder_p})")
        self.obs[active] = obs[active]

    # -- read-outs --------------------------------------------------------------------------
    def observations(self) -> np.ndarray:
        return self.obs.copy()

    def observation(self, k: int) -> np.ndarray:
        return self.obs[k].copy()

    def observation_bounds(self):
        return self.bounds[0].copy(), self.bounds[1].copy()

    def info(self, k: int) -> dict:
        """The ``info`` of arm ``k`` (:data:`ARM_INFO_KEYS`)."""
        b, s = self.batch_size, self.n_segments
        rows = slice(k * s, (k + 1) * s)
        return {"time_s": float(self.elapsed[k]), "tip_m": self.tip[k, :2].copy(),
                "tip_heading_rad": float(self.tip[k, 2]), "target_m": self.target[k].copy(),
                "target_pressure_pa": self.target_pressure[k].copy(),
                "distance": float(self.distance[k]),
                "inlet_pressure_pa": self.stepper.in_p[rows].copy(),
                "end_pressure_pa": self.stepper.end_pressure().reshape(b, s)[k].copy(),
                "bladder_pressure_pa": self.bladder_p[k].copy(),
                "gas_mass_pa_m3": self.mass_rest + self.inflow[k]}

    def infos(self) -> dict:
        """Every key of :meth:`info` as an array over arms."""
        b, s = self.batch_size, self.n_segments
        return {"time_s": self.elapsed.copy(), "tip_m": self.tip[:, :2].copy(),
                "tip_heading_rad": self.tip[:, 2].copy(), "target_m": self.target.copy(),
                "target_pressure_pa": self.target_pressure.copy(), "distance": self.distance.copy(),
                "inlet_pressure_pa": self.stepper.in_p.reshape(b, s).copy(),
                "end_pressure_pa": self.stepper.end_pressure().reshape(b, s),
                "bladder_pressure_pa": self.bladder_p.copy(),
                "gas_mass_pa_m3": self.mass_rest[None, :] + self.inflow}

    # -- state ------------------------------------------------------------------------------
    _ARRAYS = ("bladder_p", "tip", "target", "target_pressure", "distance", "inflow",
               "_seen_inflow", "elapsed", "reward_distance", "reward_gas", "obs")

    def get_state(self) -> dict:
        """A snapshot to restore bit for bit (the stepper copied, arrays, MuJoCo arms)."""
        return {"task": "arm", "batch_size": self.batch_size, "lengths": self.lengths,
                "stepper": _copy_stepper(self.stepper), "skipped_solves": self.skipped_solves,
                "arrays": {k: getattr(self, k).copy() for k in self._ARRAYS},
                "scenes": None if self.scenes is None else [sc.get_state() for sc in self.scenes]}

    def set_state(self, state: dict) -> None:
        want = ("arm", self.batch_size, self.lengths)
        if not isinstance(state, dict) or (state.get("task"), state.get("batch_size"),
                                           state.get("lengths")) != want:
            raise ParameterError(f"state does not fit this arm simulation (task, batch, lengths) = {want}")
        self.stepper = _copy_stepper(state["stepper"])
        self.skipped_solves = state["skipped_solves"]
        for k in self._ARRAYS:
            np.copyto(getattr(self, k), state["arrays"][k])
        if self.scenes is not None:
            for sc, st in zip(self.scenes, state["scenes"]):
                sc.set_state(st)

    # -- frames -----------------------------------------------------------------------------
    def scene_for(self, k: int) -> ArmScene:
        """The MuJoCo arm showing arm ``k``, posed and coloured by its bladder pressures."""
        if self.scenes is not None:
            scene = self.scenes[k]
        else:
            if self.view is None:
                self.view = ArmScene(self.lengths, self.n_bladders, compliance_rad_per_pa=self.c)
            scene = self.view
            scene.set_pose(self.bladder_p[k])
        scene.set_pressure_colors(self.bladder_p[k], self.config.p_max_pa)
        return scene

    def render(self, k: int) -> np.ndarray:
        cfg = self.config
        frame = self.scene_for(k).render(cfg.render_width, cfg.render_height, camera=cfg.camera)
        return draw_target(frame, self.target[k], self.length_m, cfg.camera)

    @property
    def has_renderer(self) -> bool:
        return any(sc is not None and sc.has_renderer for sc in (self.scenes or []) + [self.view])

    def close(self) -> None:
        for sc in (self.scenes or []) + [self.view]:
            if sc is not None:
                sc.close()
        self.view = None


def _make(config, config_file, segment_lengths_m, settings):
    lengths = check_segment_lengths(segment_lengths_m)
    if not 2 <= len(lengths) <= 3:
        raise ParameterError(f"segment_lengths_m must hold 2 or 3 segment lengths (m), got {len(lengths)}")
    return make_config(config, config_file, **settings), lengths


class ArmReachEnv(PneuReachEnv):
    __doc__ = r"""
    ## Description

    A planar arm of S = 2 or 3 pneumatic bending actuators in series (default S = 3: 10, 7
    and 5 cm long, base first, each with the 10 bladders and cross-section of the paper's
    Fig. 4). Segment k starts where segment k-1 ends, at its tip heading; its bladders
    bend its own joints by c p (Eq. 19), so the headings add up along the arm. Each segment
    has its own pressure regulator at its inlet (far ends sealed). The segments differ in
    length and hence in delay (the pressure front needs ~L^2: 90 % of the bend after ~4 s
    for 10 cm, ~1 s for 5 cm): to put the tip on a target the agent must coordinate a slow
    base with fast distal segments. All S x B channels of a vector environment advance in
    one batched solver call (same bladder count -> same cell count).

    ## Action Space

    `Box(-1, 1, (S,), float32)`: a_k -> inlet pressure command of segment k,
    p_k = (a_k + 1) / 2 * `p_max_pa` (Pa gauge), held for the control period. Actions are
    clipped to [-1, 1]; a non-finite or mis-shaped action raises ParameterError.

    ## Observation Space

    `Box(low, high, (5 + S + K,), float32)`, K = 0, S or S N for `observation="none"`,
    `"end"` or `"all"` (default `"all"`: 38 values for S = 3, N = 10). Positions in total
    arm lengths L = sum L_k (0.22 m by default), base at the origin, x along the straight
    arm, y toward the side the pressure bends it; pressures gauge / `p_max_pa`.

    | Num      | Observation                                         | Min  | Max | Unit  |
    |----------|-----------------------------------------------------|------|-----|-------|
    | 0, 1     | tip x, y                                            | -1.1 | 1.1 | L     |
    | 2        | tip heading (sum of all joint angles)               | -h   | h   | rad   |
    | 3, 4     | target x, y                                         | -1.1 | 1.1 | L     |
    | 5..5+S-1 | inlet pressure of each segment (regulator output)   | -0.5 | 1.5 | p_max |
    | then     | `"end"`: each segment's sealed-end pressure (S)     | -0.5 | 1.5 | p_max |
    | then     | `"all"`: every bladder, segment by segment, inlet first (S N) | -0.5 | 1.5 | p_max |

    h = max(pi, 2.25 S N c p_max). Values are clipped to the bounds.

    ## Rewards

    ***reward*** = *reward_distance* + *reward_gas* (both in `info` after a step):

    - *reward_distance* = -`distance_weight` * |tip - target| / L;
    - *reward_gas* = -`gas_weight` * sum_k max(0, M_k) / sum_k (M_k(p_max) - M_k(0)): the
      gas drawn through the S inlets in the step, in units of the gas that fills the whole
      arm from 0 to p_max.

    ## Starting State

    Gas at rest at 0 Pa gauge (straight arm). Target: the steady tip of segment pressures
    u_k * p_max, u_k ~ U(`target_pressure_range`) = U(0.1, 0.9) drawn independently per
    segment from `self.np_random` at reset, so targets cover the workspace and each is
    reached by holding segment k at u_k p_max (`info["target_pressure_pa"]`, shape (S,)).

    ## Episode End

    Never terminates; truncated by `TimeLimit` after `max_episode_steps` = 120 (6 s).

    ## Info

    `time_s`, `tip_m` (2,), `tip_heading_rad`, `target_m` (2,), `target_pressure_pa` (S,),
    `distance` (in L), `inlet_pressure_pa` (S,), `end_pressure_pa` (S,),
    `bladder_pressure_pa` (S, N), `gas_mass_pa_m3` (S,) and after a step the reward terms.

    ## Arguments

    `gym.make("PneuGym/ArmReach-v0", segment_lengths_m=(0.10, 0.07, 0.05), **settings)`:
    `segment_lengths_m` holds 2 or 3 lengths (m, each within the actuator's length range);
    `settings` are :class:`~pneugym.envs.config.PneuConfig` fields as for BendReach
    (`actuator` gives every segment its cross-section and bladder count, its `length` is
    replaced by the segment's; `fluid_model`, `cells_per_channel`, `rtol`, `mechanics`,
    `compliance_rad_per_pa`, `observation`, `p_max_pa`, `control_period_s`,
    `target_pressure_range`, `distance_weight`, `gas_weight`, `render_width`,
    `render_height`, `camera`, `fluid_parallel`). Domain randomisation and
    `regulator_lag_s` are not supported (ParameterError). `mechanics="dynamic"` makes one
    MuJoCo arm per environment whose joints track the Eq. 19 angles through position
    actuators (inertia, gravity).

    ## Rendering

    `render_mode="rgb_array"`: the MuJoCo arm (:mod:`pneugym.chain.arm`), links coloured by
    bladder pressure (viridis, 0 to p_max), the target as a red ring. `"human"` needs a
    display. `metadata["render_fps"]` = 1 / `control_period_s`.

    ## Version History

    * v0: initial release.
    """

    def __init__(self, config: PneuConfig | None = None, render_mode: str | None = None,
                 config_file=None, segment_lengths_m=DEFAULT_SEGMENT_LENGTHS_M, **settings):
        utils.EzPickle.__init__(self, config, render_mode, config_file, segment_lengths_m, **settings)
        self.config, lengths = _make(config, config_file, segment_lengths_m, settings)
        self.render_mode = check_render_mode(render_mode)
        self._attach_core(ArmCore(self.config, lengths, 1))


class ArmReachVectorEnv(PneuReachVectorEnv):
    """B :class:`ArmReachEnv` in one batch: B x S channels in one solver call per step,
    with the semantics of :class:`~pneugym.envs.vector.PneuReachVectorEnv`."""

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = DEFAULT_EPISODE_STEPS,
                 render_mode: str | None = None, config: PneuConfig | None = None,
                 config_file=None, segment_lengths_m=DEFAULT_SEGMENT_LENGTHS_M, **settings):
        self.num_envs = check_int("num_envs", num_envs, low=1)
        self.max_episode_steps = (None if max_episode_steps is None
                                  else check_int("max_episode_steps", max_episode_steps, low=1))
        self.config, self.segment_lengths_m = _make(config, config_file, segment_lengths_m, settings)
        self.render_mode = check_render_mode(render_mode, ("rgb_array",))
        self._core = ArmCore(self.config, self.segment_lengths_m, self.num_envs)
        low, high = self._core.observation_bounds()
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = self._core.task.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**type(self).metadata, "render_fps": render_fps(self.config.control_period_s)}
        self._rngs = None
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._prev_done = np.zeros(self.num_envs, dtype=bool)
        self._needs_reset = True

    def __getstate__(self):
        out = {"args": (self.num_envs, self.max_episode_steps, self.render_mode, self.config, None,
                        self.segment_lengths_m)}
        if not self._needs_reset:
            out["simulation_state"] = self.get_state()
        return out


def static_inverse_actions(target_pressure_pa, p_max_pa: float) -> np.ndarray:
    """The scripted static baseline: hold each segment at its target pressure, as actions
    in [-1, 1] (float32, shape of ``target_pressure_pa``)."""
    p = np.asarray(target_pressure_pa, dtype=float)
    return (2.0 * p / p_max_pa - 1.0).astype(np.float32)


def static_baseline_returns(seeds=range(20), **settings) -> np.ndarray:
    """Returns of :func:`static_inverse_actions` over one 120-step episode per seed."""
    env = gym.make("PneuGym/ArmReach-v0", **settings)
    out = []
    for seed in seeds:
        _, info = env.reset(seed=int(seed))
        action = static_inverse_actions(info["target_pressure_pa"], env.unwrapped.config.p_max_pa)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(action)
            total += reward
            done = terminated or truncated
        out.append(total)
    env.close()
    return np.array(out)


__all__ = ["ArmCore", "ArmReachEnv", "ArmReachVectorEnv", "ArmTask", "DEFAULT_SEGMENT_LENGTHS_M",
           "static_baseline_returns", "static_inverse_actions"]
