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
from pneugym.envs.config import (
    ARM_ARGUMENTS,
    DEFAULT_EPISODE_STEPS,
    DOMAIN_FACTORS,
    PneuConfig,
    make_config,
    sample_domain,
)
from pneugym.envs.physics import _copy_stepper, uniform_mass
from pneugym.envs.reach import PneuReachEnv
from pneugym.envs.rendering import check_render_mode, draw_target
from pneugym.envs.tasks import FLOW_OBS_BOUND_FILLS, POSITION_OBS_BOUND, PRESSURE_OBS_BOUNDS, SUCCESS_DISTANCE
from pneugym.envs.vector import PneuReachVectorEnv
from pneugym.errors import (
    MAX_COUNT,
    ParameterError,
    check_array,
    check_choice,
    check_int,
    check_table,
    show,
)
from pneugym.fluid import FluidStepper

#: Segment lengths of the registered arm, base first (m): 10, 7 and 5 cm actuators of 10
#: bladders each (the Fig. 4 cross-section), so the base segment is the slowest.
DEFAULT_SEGMENT_LENGTHS_M = (0.10, 0.07, 0.05)
#: The keys of every reset and step ``info`` (then, after a step, the reward terms).
ARM_INFO_KEYS = ("time_s", "tip_m", "tip_heading_rad", "target_m", "target_pressure_pa",
                 "distance", "inlet_pressure_pa", "end_pressure_pa", "bladder_pressure_pa",
                 "gas_mass_pa_m3", "domain_factors", "is_success")
ARM_REWARD_KEYS = ("reward_distance", "reward_gas")
#: ``actuation``: one channel per segment, or an antagonistic pair (one per side).
ACTUATIONS = ("single", "antagonistic")


class ArmTask:
    """The arm's actuators: one pressure regulator per channel inlet (far ends sealed);
    ``sides`` = 1 channel per segment, or 2 (an antagonistic pair, side a then side b).

    Action a in [-1, 1]^(S sides) -> command p_j = (a_j + 1) / 2 * p_max (Pa gauge), held
    over the control period (clipped; non-finite or mis-shaped actions raise ParameterError).
    With a ``residual`` base controller installed (:meth:`ArmCore.use_residual`; the control
    layer's :class:`~pneugym.control.residual.ResidualBase`) the action is instead one
    residual per segment, a in [-1, 1]^S, added to the base's command.
    """

    name = "arm"

    def __init__(self, n_segments: int, p_max_pa: float, sides: int = 1, residual=None):
        self.n_segments, self.p_max_pa, self.sides = n_segments, p_max_pa, sides
        self.n_channels = n_segments * sides
        self.residual = residual
        self.n_actions = self.n_channels if residual is None else n_segments

    def action_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(self.n_actions,), dtype=np.float32)

    def check_action(self, actions, batch: int | None) -> np.ndarray:
        """(B, S sides) regulator commands (Pa) of checked actions."""
        s = self.n_actions
        want = (s,) if batch is None else (batch, s)
        try:
            a = np.asarray(actions, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"action must be numbers of shape {want}, got {actions!r}") from None
        if a.shape != want:
            raise ParameterError(f"action must have shape {want}, got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ParameterError(f"action must be finite, got {actions!r}")
        a = np.clip(a.reshape(-1, s), -1.0, 1.0)
        if self.residual is not None:
            return self.residual.commands(a)
        return (a + 1.0) * (0.5 * self.p_max_pa)


class ArmCore:
    """B arms of S segments advanced together (see the module docstring and the manual).

    Channel j = k * sides + side of an arm is side ``side`` of segment k (sides = 1, or 2
    for ``actuation="antagonistic"``); C = S sides channels per arm, row b C + j of the
    stepper. Arrays (B leading): ``bladder_p`` (B, C, N) Pa, ``tip`` (B, 3) m/m/rad,
    ``target`` (B, 2) m, ``target_pressure`` (B, S) Pa (net, p_a - p_b for a pair),
    ``distance`` (B,) in L, ``inflow`` (B, C) gas drawn this episode (Pa m^3),
    ``last_flow`` (B, C) of the last period, ``elapsed`` (B,) s, ``factors`` (B, 4) the
    episode's domain factors (:data:`~pneugym.envs.config.DOMAIN_FACTORS`),
    ``compliance`` (B,) the episode's c (rad/Pa), ``mass_rest`` / ``mass_span`` (B, C)
    gas at 0 Pa and from 0 to p_max (Pa m^3, the episode's grids and gas).
    """

    def __init__(self, config: PneuConfig, segment_lengths_m, batch_size: int,
                 actuation: str = "single"):
        if config.regulator_lag_s != 0.0:
            raise ParameterError(f"regulator_lag_s must be 0 for ArmReach (ideal regulators), "
                                 f"got {config.regulator_lag_s:g} s")
        self.config = config
        self.actuation = check_choice("actuation", actuation, ACTUATIONS)
        self.sides = sides = ACTUATIONS.index(self.actuation) + 1
        self.lengths = check_segment_lengths(segment_lengths_m)
        self.length_m = float(sum(self.lengths))
        self.batch_size = b = int(batch_size)
        self.n_segments = s = len(self.lengths)
        self.n_channels = ch = s * sides
        self.n_bladders = n = config.n_bladders
        self.residual_scale = self.residual_factory = None
        self.task = ArmTask(s, config.p_max_pa, sides)
        self._grid_kwargs = {"model": config.fluid_model, "cells_per_channel": config.cells_per_channel}
        self.segment_grids = [dataclasses.replace(config.actuator, length=L).grid(**self._grid_kwargs)
                              for L in self.lengths]
        self._grid_cache = {}
        self.channel_grids = [self.segment_grids[j // sides] for j in range(ch)]
        self.grids = self.channel_grids * b          # row b * C + j is channel j of arm b
        self.gases = [config.gas] * (b * ch)
        self.c = config.compliance                   # the nominal c (rad/Pa)
        self.compliance = np.full(b, self.c)
        self.factors = np.ones((b, len(DOMAIN_FACTORS)))
        gas = config.gas
        rest = np.array([uniform_mass(g, gas, 0.0) for g in self.channel_grids])
        span = np.array([uniform_mass(g, gas, config.p_max_pa) for g in self.channel_grids]) - rest
        self.mass_rest, self.mass_span = np.tile(rest, (b, 1)), np.tile(span, (b, 1))
        self.bladder_p = np.zeros((b, ch, n))
        self.tip = np.zeros((b, 3))
        self.tip[:, 0] = self.length_m
        self.target = np.zeros((b, 2))
        self.target_pressure = np.zeros((b, s))
        self.distance = np.zeros(b)
        self.inflow = np.zeros((b, ch))
        self.last_flow = np.zeros((b, ch))
        self._seen_inflow = np.zeros(b * ch)
        self.elapsed = np.zeros(b)
        self.reward_distance = np.zeros(b)
        self.reward_gas = np.zeros(b)
        self.skipped_solves = 0
        self.stepper: FluidStepper | None = None
        self.scenes = ([ArmScene(self.lengths, n, compliance_rad_per_pa=self.c, mode="dynamic")
                        for _ in range(b)] if config.mechanics == "dynamic" else None)
        self.view = None
        self._observation_setup(config)

    def _observation_setup(self, config: PneuConfig) -> None:
        """Frame layout (the manual's table) and bounds; the observation is the last
        ``frame_stack`` frames, oldest first."""
        ch, n = self.n_channels, self.n_bladders
        mode = config.observation
        # the pressure sensors after the inlet settings: 0 none, 1 end, 2 all; "tip" and
        # "supply" cut or extend the "none" frame
        self.sensors = {"end": 1, "all": 2}.get(mode, 0)
        base = 5 + ch + (0, ch, ch * n)[self.sensors]
        c_hi = config.largest_compliance()
        self.heading_bound = max(math.pi, 1.5 * self.n_segments * n * c_hi * config.p_max_pa
                                 * PRESSURE_OBS_BOUNDS[1])
        high = np.full(base, PRESSURE_OBS_BOUNDS[1])
        low = np.full(base, PRESSURE_OBS_BOUNDS[0])
        low[[0, 1, 3, 4]], high[[0, 1, 3, 4]] = -POSITION_OBS_BOUND, POSITION_OBS_BOUND
        low[2], high[2] = -self.heading_bound, self.heading_bound
        if mode == "tip":
            low, high = low[:5], high[:5]
        elif mode == "supply":
            flow = FLOW_OBS_BOUND_FILLS / config.control_period_s
            low, high = np.append(low, np.full(ch, -flow)), np.append(high, np.full(ch, flow))
        low, high = low.astype(np.float32), high.astype(np.float32)
        self.frame_bounds = (low, high)  # (clipping at the float32 bounds keeps obs inside)
        self.frame_size = low.size
        k = config.frame_stack
        self.observation_size = k * low.size
        self.bounds = (np.tile(low, k), np.tile(high, k))
        self.obs = np.zeros((self.batch_size, self.observation_size), np.float32)

    # -- the episode ------------------------------------------------------------------------
    def net_pressure(self, p) -> np.ndarray:
        """(M, S, N) pressure that bends each joint, from (M, C, N) bladder pressures (Pa):
        the bladder's own, or p_a - p_b of an antagonistic pair."""
        if self.sides == 1:
            return p
        return p[:, 0::2] - p[:, 1::2]

    def steady_tip(self, segment_pressures, compliance=None) -> np.ndarray:
        """(M, 3) tip pose of M arms whose segment k holds the uniform (net) pressure p_k
        (Pa), with compliance c (rad/Pa; (M,) or a scalar, default the nominal c)."""
        p = np.asarray(segment_pressures, dtype=float)
        c = self.c if compliance is None else np.asarray(compliance, dtype=float).reshape(-1, 1)
        return arm_tip_poses(np.repeat(p[:, :, None], self.n_bladders, axis=2), c, self.lengths)

    def _segment_grid(self, k: int, youngs_factor: float):
        """Segment k's grid with its wall's Young's modulus scaled by ``youngs_factor``."""
        key = (k, youngs_factor)
        if key not in self._grid_cache:
            if len(self._grid_cache) > 256:
                self._grid_cache = {}
            act = dataclasses.replace(self.config.actuator, length=self.lengths[k],
                                      youngs=self.config.actuator.youngs * youngs_factor)
            self._grid_cache[key] = act.grid(**self._grid_kwargs)
        return self._grid_cache[key]

    def set_domain(self, k: int, factors) -> None:
        """Arm ``k``'s walls, gas and compliance for an episode with domain ``factors``
        (Pi_E, Pi_P, mu, c scale factors), the same for all its segments."""
        cfg, ch, sides = self.config, self.n_channels, self.sides
        self.factors[k] = factors
        if not cfg.randomized:
            return
        grids = [self._segment_grid(j // sides, float(factors[0])) for j in range(ch)]
        gas = dataclasses.replace(cfg.gas, p_atm=cfg.gas.p_atm * factors[1],
                                  viscosity=cfg.gas.viscosity * factors[2])
        self.grids[k * ch:(k + 1) * ch] = grids
        self.gases[k * ch:(k + 1) * ch] = [gas] * ch
        self.compliance[k] = cfg.episode_compliance(float(factors[0]), float(factors[3]))
        self.mass_rest[k] = [uniform_mass(g, gas, 0.0) for g in grids]
        self.mass_span[k] = [uniform_mass(g, gas, cfg.p_max_pa) for g in grids] - self.mass_rest[k]
        if self.scenes is not None:
            self.scenes[k].set_compliance(self.compliance[k])

    def reset(self, channels, rngs) -> None:
        """New episodes in arms ``channels``, drawn from ``rngs`` (one per arm): segment
        pressures u_k p_max, u_k ~ U(range) (a pair: then a sign each, + bends toward +y),
        then the domain factors (only if the config randomises: a seed gives the same
        target pressures either way); the target is their steady tip under the episode's c."""
        idx = np.atleast_1d(np.asarray(channels, dtype=int))
        cfg = self.config
        lo, hi = cfg.target_pressure_range
        for k, rng in zip(idx, rngs):
            u = rng.uniform(lo, hi, self.n_segments)
            if self.sides == 2:
                u = np.where(rng.random(self.n_segments) < 0.5, -u, u)
            self.target_pressure[k] = u * cfg.p_max_pa
            self.set_domain(k, sample_domain(cfg, rng))
        c = None if not cfg.randomized else self.compliance[idx]
        self.target[idx] = self.steady_tip(self.target_pressure[idx], c)[:, :2]
        self._rebuild_stepper(idx)
        self.inflow[idx] = 0.0
        self.last_flow[idx] = 0.0
        self.elapsed[idx] = 0.0
        self.reward_distance[idx] = 0.0
        self.reward_gas[idx] = 0.0
        if self.scenes is not None:
            for k in idx:
                self.scenes[k].reset()
        if self.task.residual is not None:
            self.task.residual.reset(idx)
        active = np.zeros(self.batch_size, bool)
        active[idx] = True
        self._read_out(active, advance_chain=False)

    def _rebuild_stepper(self, idx) -> None:
        """A fresh stepper; arms not in ``idx`` keep their gas and inlet settings."""
        ch, old = self.n_channels, self.stepper
        keep = np.ones(self.batch_size, bool)
        keep[idx] = False
        rows = np.repeat(keep, ch)
        p0 = 0.0 if old is None or not keep.any() else np.where(rows[:, None], old.p, 0.0)
        gas = self.gases if self.config.randomized else self.config.gas
        st = FluidStepper(self.grids, gas, rtol=self.config.rtol, initial_pressure=p0,
                          parallel=self.config.fluid_parallel)
        in_p = np.zeros(self.batch_size * ch) if old is None else np.where(rows, old.in_p, 0.0)
        st.set_inlet("pressure", pressure=in_p)
        if old is not None and keep.any():
            st.t = old.t  # (a fresh batch starts at t = 0: the step sizes depend on t's bits)
        self.stepper = st
        self._seen_inflow[:] = 0.0

    def step(self, commands: np.ndarray, active: np.ndarray | None = None):
        """One control period with (B, C) regulator commands (Pa); inactive arms keep their
        inlets. Returns the reward terms (B,), (B,)."""
        st, cfg = self.stepper, self.config
        every = active is None or bool(active.all())
        act = np.ones(self.batch_size, bool) if every else active
        p_cmd = commands.reshape(-1) if every else np.where(np.repeat(act, self.n_channels),
                                                            commands.reshape(-1), st.in_p)
        if np.array_equal(p_cmd, st.in_p) and st.all_at_rest():
            st.t = st.t + cfg.control_period_s
            self.skipped_solves += 1
        else:
            st.set_inlet("pressure", pressure=p_cmd)
            st.advance(cfg.control_period_s)
        inflow = st.inflow
        drawn = (inflow - self._seen_inflow).reshape(self.batch_size, self.n_channels)
        self._seen_inflow[:] = inflow
        self.inflow[act] += drawn[act]
        self.last_flow[act] = drawn[act]
        self.elapsed[act] += cfg.control_period_s
        self._read_out(act, advance_chain=True)
        gas = np.maximum(drawn, 0.0).sum(axis=1) / self.mass_span.sum(axis=1)
        self.reward_distance[act] = -cfg.distance_weight * self.distance[act]
        self.reward_gas[act] = -cfg.gas_weight * gas[act]
        return self.reward_distance, self.reward_gas

    def _read_out(self, active, advance_chain: bool) -> None:
        cfg, b, ch = self.config, self.batch_size, self.n_channels
        p = self.stepper.probe_pressure().reshape(b, ch, self.n_bladders)
        self.bladder_p[active] = p[active]
        if self.scenes is None:
            c = self.c if not cfg.randomized else self.compliance[active, None]
            self.tip[active] = arm_tip_poses(self.net_pressure(self.bladder_p[active]), c, self.lengths)
        else:
            for k in np.flatnonzero(active):
                if advance_chain:
                    self.scenes[k].follow(self.net_pressure(self.bladder_p[k][None])[0],
                                          cfg.control_period_s)
                self.tip[k] = self.scenes[k].tip_pose()
        self.distance[active] = np.hypot(*(self.tip[active, :2] - self.target[active]).T) / self.length_m
        base = 5 + ch + (0, ch, ch * self.n_bladders)[self.sensors]
        obs = np.empty((b, base))
        obs[:, :3] = self.tip
        obs[:, :2] /= self.length_m
        obs[:, 3:5] = self.target / self.length_m
        obs[:, 5:5 + ch] = self.stepper.in_p.reshape(b, ch) / cfg.p_max_pa
        if self.sensors == 1:
            obs[:, 5 + ch:] = self.stepper.end_pressure().reshape(b, ch) / cfg.p_max_pa
        elif self.sensors == 2:
            obs[:, 5 + ch:] = self.bladder_p.reshape(b, -1) / cfg.p_max_pa
        if cfg.observation == "tip":
            obs = obs[:, :5]
        elif cfg.observation == "supply":  # + the inlet flows, in channel fills per second
            flow = self.last_flow / (cfg.control_period_s * self.mass_span)
            obs = np.concatenate([obs, flow], axis=1)
        np.clip(obs, *self.frame_bounds, out=obs)
        if not np.isfinite(obs).all():
            raise FloatingPointError(f"non-finite observation (bladder pressures {self.bladder_p})")
        size = self.frame_size
        if self.observation_size == size:
            self.obs[active] = obs[active]
        elif advance_chain:  # a step: the oldest frame out, the new one last
            self.obs[active, :-size] = self.obs[active, size:]
            self.obs[active, -size:] = obs[active]
        else:  # a reset: every frame is the first
            self.obs[active] = np.tile(obs[active], self.config.frame_stack)

    # -- read-outs --------------------------------------------------------------------------
    def observations(self) -> np.ndarray:
        return self.obs.copy()

    def observation(self, k: int) -> np.ndarray:
        return self.obs[k].copy()

    def observation_bounds(self):
        return self.bounds[0].copy(), self.bounds[1].copy()

    def info(self, k: int) -> dict:
        """The ``info`` of arm ``k`` (:data:`ARM_INFO_KEYS`)."""
        b, ch = self.batch_size, self.n_channels
        rows = slice(k * ch, (k + 1) * ch)
        return {"time_s": float(self.elapsed[k]), "tip_m": self.tip[k, :2].copy(),
                "tip_heading_rad": float(self.tip[k, 2]), "target_m": self.target[k].copy(),
                "target_pressure_pa": self.target_pressure[k].copy(),
                "distance": float(self.distance[k]),
                "inlet_pressure_pa": self.stepper.in_p[rows].copy(),
                "end_pressure_pa": self.stepper.end_pressure().reshape(b, ch)[k].copy(),
                "bladder_pressure_pa": self.bladder_p[k].copy(),
                "gas_mass_pa_m3": self.mass_rest[k] + self.inflow[k],
                "domain_factors": self.factors[k].copy(),
                "is_success": bool(self.distance[k] < SUCCESS_DISTANCE)}

    def infos(self) -> dict:
        """Every key of :meth:`info` as an array over arms."""
        b, ch = self.batch_size, self.n_channels
        return {"time_s": self.elapsed.copy(), "tip_m": self.tip[:, :2].copy(),
                "tip_heading_rad": self.tip[:, 2].copy(), "target_m": self.target.copy(),
                "target_pressure_pa": self.target_pressure.copy(), "distance": self.distance.copy(),
                "inlet_pressure_pa": self.stepper.in_p.reshape(b, ch).copy(),
                "end_pressure_pa": self.stepper.end_pressure().reshape(b, ch),
                "bladder_pressure_pa": self.bladder_p.copy(),
                "gas_mass_pa_m3": self.mass_rest + self.inflow, "domain_factors": self.factors.copy(),
                "is_success": self.distance < SUCCESS_DISTANCE}

    def use_residual(self, factory, scale: float) -> None:
        """Make the actions residuals on a base controller: ``factory(self, scale)`` (the
        control layer's :class:`~pneugym.control.residual.ResidualBase`; this layer knows
        only its interface: ``scale``, ``reset(arms)``, ``commands(residuals)`` -> (B, C)
        regulator commands in Pa, ``get_state()``, ``set_state(state)``)."""
        if self.residual_scale is not None:
            raise ParameterError(f"the actions are already residuals (residual_scale={self.residual_scale:g})")
        base = factory(self, scale)
        self.residual_scale, self.residual_factory = float(base.scale), factory
        self.task = ArmTask(self.n_segments, self.config.p_max_pa, self.sides, base)

    # -- state ------------------------------------------------------------------------------
    _ARRAYS = ("bladder_p", "tip", "target", "target_pressure", "distance", "inflow", "last_flow",
               "_seen_inflow", "elapsed", "reward_distance", "reward_gas", "obs", "factors",
               "compliance", "mass_rest", "mass_span")

    _STATE_KEYS = ("task", "batch_size", "lengths", "actuation", "observation_size", "residual_scale", "residual",
                   "stepper", "skipped_solves", "arrays", "grids", "gases", "scenes")

    def get_state(self) -> dict:
        """A snapshot to restore bit for bit (the stepper copied, arrays, the episode's
        grids and gases, MuJoCo arms)."""
        return {"task": "arm", "batch_size": self.batch_size, "lengths": self.lengths,
                "actuation": self.actuation, "observation_size": self.observation_size,
                "residual_scale": self.residual_scale,
                "residual": None if self.task.residual is None else self.task.residual.get_state(),
                "stepper": _copy_stepper(self.stepper), "skipped_solves": self.skipped_solves,
                "arrays": {k: getattr(self, k).copy() for k in self._ARRAYS},
                "grids": list(self.grids), "gases": list(self.gases),
                "scenes": None if self.scenes is None else [sc.get_state() for sc in self.scenes]}

    def set_state(self, state: dict) -> None:
        want = ("arm", self.batch_size, self.lengths, self.actuation, self.observation_size,
                self.residual_scale)
        keys = ("task", "batch_size", "lengths", "actuation", "observation_size", "residual_scale")
        if not isinstance(state, dict) or tuple(state.get(k) for k in keys) != want:
            raise ParameterError(f"state does not fit this arm simulation ({', '.join(keys)}) = {want}")
        self._check_state(state)
        self.stepper = _copy_stepper(state["stepper"])
        self.skipped_solves = state["skipped_solves"]
        for k in self._ARRAYS:
            np.copyto(getattr(self, k), state["arrays"][k])
        self.grids, self.gases = list(state["grids"]), list(state["gases"])
        if self.task.residual is not None:
            self.task.residual.set_state(state["residual"])
        if self.scenes is not None:
            for sc, st, c in zip(self.scenes, state["scenes"], self.compliance):
                sc.set_compliance(float(c))
                sc.set_state(st)

    def _check_state(self, state: dict) -> None:
        """ParameterError naming the field unless the arrays have this simulation's shapes
        and are finite, and the stepper is a sound FluidStepper of its shape."""
        check_table("state", state, self._STATE_KEYS)
        arrays = check_table("state arrays", state["arrays"], self._ARRAYS)
        for k in self._ARRAYS:
            check_array(f"state {k}", arrays[k], getattr(self, k).shape)
        st = state["stepper"]
        if not isinstance(st, FluidStepper) or st.batch_size != len(self.grids):
            raise ParameterError(f"state stepper must be a FluidStepper of {len(self.grids)} channels, got "
                                 f"{show(st)}")
        st.check_state("state stepper")
        check_int("state skipped_solves", state["skipped_solves"], 0, MAX_COUNT)

    # -- frames -----------------------------------------------------------------------------
    def scene_for(self, k: int) -> ArmScene:
        """The MuJoCo arm showing arm ``k``, posed by its (net) bladder pressures and
        coloured by them (a pair: the net pressure, side a positive)."""
        net = self.net_pressure(self.bladder_p[k][None])[0]
        if self.scenes is not None:
            scene = self.scenes[k]
        else:
            if self.view is None:
                self.view = ArmScene(self.lengths, self.n_bladders, compliance_rad_per_pa=self.c)
            scene = self.view
            scene.set_compliance(float(self.compliance[k]))
            scene.set_pose(net)
        scene.set_pressure_colors(net, self.config.p_max_pa)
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
    if "residual_scale" in settings:
        raise ParameterError("residual_scale is the residual wrapper's, not the env's: "
                             "pneugym.control.residual.ResidualArm(env, scale), or "
                             "gym.make('PneuGym/ArmReach-v0', residual_scale=scale)")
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

    `Box(-1, 1, (C,), float32)`, C = S channels (`actuation="single"`, default) or 2 S
    (`actuation="antagonistic"`: channel 2k is side a of segment k, 2k+1 side b). a_j ->
    inlet pressure command of channel j, p_j = (a_j + 1) / 2 * `p_max_pa` (Pa gauge), held
    for the control period. Actions are clipped to [-1, 1]; a non-finite or mis-shaped
    action raises ParameterError.

    With an antagonistic pair each segment has two actuators of the same length, one per
    side of its links; bladder n of side a and bladder n of side b pull joint n opposite
    ways, joint angle = c (p_a,n - p_b,n) (Eq. 19 of the pressure difference). Equal
    pressures leave the segment straight; side b alone mirrors side a alone. All 2 S B
    channels advance in the same batched solver call.

    Residual RL is a wrapper of the control layer, `pneugym.control.residual.ResidualArm(env,
    s)` (and `ResidualArmVector`; `gym.make(..., residual_scale=s)` builds it, s a number in
    (0, 1]): the action is then `Box(-1, 1, (S,), float32)`, one residual per segment on top
    of the `pid_ik` baseline (`pneugym.control.residual.ResidualBase`): segment k's set point
    is u_k = clip(u_pid,k + s a_k, 0, 1) (a pair: net, in [-1, 1]), where u_pid,k is the
    per-segment P controller Kp = 6 around the inverse kinematics of the target's position
    (`RESIDUAL_BASE_GAINS`: the `pid_ik` the shipped residual agents were trained on; the
    `pid_ik` baseline itself is re-tuned, Kp = 6.53). a = 0 is exactly that controller, so
    a policy learns only the correction (residual RL).

    ## Observation Space

    `Box(low, high, (k F,), float32)`: the last k = `frame_stack` frames of F values,
    oldest first (default k = 1; after a reset all k frames are the first one). A frame, by
    `observation` (default `"all"`: F = 38 for S = 3, N = 10):

    | `observation` | frame                                                   | F           |
    |---------------|---------------------------------------------------------|-------------|
    | `"all"`       | tip, target, C inlet pressures, every bladder (C N)     | 5 + C + C N |
    | `"end"`       | tip, target, C inlet pressures, C sealed-end pressures  | 5 + 2 C     |
    | `"none"`      | tip, target, C inlet pressures                          | 5 + C       |
    | `"tip"`       | tip, target (no pressure sensor at all)                 | 5           |
    | `"supply"`    | tip, target, C inlet pressures, C inlet flows           | 5 + 2 C     |

    Positions in total arm lengths L = sum L_k (0.22 m by default), base at the origin, x
    along the straight arm, y toward the side the pressure (side a) bends it; pressures
    gauge / `p_max_pa`.

    | Num      | Observation                                         | Min  | Max | Unit  |
    |----------|-----------------------------------------------------|------|-----|-------|
    | 0, 1     | tip x, y                                            | -1.1 | 1.1 | L     |
    | 2        | tip heading (sum of all joint angles)               | -h   | h   | rad   |
    | 3, 4     | target x, y                                         | -1.1 | 1.1 | L     |
    | 5..5+C-1 | inlet pressure of each channel (regulator output)   | -0.5 | 1.5 | p_max |
    | then     | `"end"`: each channel's sealed-end pressure (C)     | -0.5 | 1.5 | p_max |
    | then     | `"all"`: every bladder, channel by channel, inlet first (C N) | -0.5 | 1.5 | p_max |
    | then     | `"supply"`: each inlet's net inflow over the last period (C) | -1.5/dt | 1.5/dt | fills/s |

    A fill is the gas that takes the channel from 0 to p_max (M_j(p_max) - M_j(0) with
    the episode's wall and gas); dt = `control_period_s`. "supply" is what a sensor at
    the supply line sees (pressure and flow meter), "tip" what a camera on the tip sees.
    h = max(pi, 2.25 S N c_max p_max), c_max the largest c the randomisation can draw.
    Values are clipped to the bounds.

    ## Rewards

    ***reward*** = *reward_distance* + *reward_gas* (both in `info` after a step):

    - *reward_distance* = -`distance_weight` * |tip - target| / L;
    - *reward_gas* = -`gas_weight` * sum_j max(0, M_j) / sum_j (M_j(p_max) - M_j(0)): the
      gas drawn through the C inlets in the step, in units of the gas that fills the whole
      arm from 0 to p_max (with the episode's walls and gas).

    ## Domain randomisation

    The `randomize_pi_e`, `randomize_pi_p`, `randomize_viscosity` and
    `randomize_compliance` ranges (log-uniform factors, default (1, 1): off) are drawn
    once per arm and episode and apply to all its segments: Young's modulus of every wall
    (E -> s E, hence Pi_E; a softer wall swells more, holds more gas and fills later), the
    atmospheric pressure (p_atm -> s p_atm, hence Pi_P), the gas viscosity (mu -> s mu:
    every pressure history stretches in time by s) and the compliance of Eq. 19 (c -> s c,
    with `compliance_scaling="inverse_stiffness"` also c / s_E). The factors are in
    `info["domain_factors"]` (pi_e, pi_p, viscosity, compliance). The target and the
    dynamic MuJoCo arm use the episode's c, the gas term the episode's fills. With
    `observation="tip"` or `"supply"` and a `frame_stack` the agent can only infer the
    factors from how the arm responds.

    ## Starting State

    Gas at rest at 0 Pa gauge (straight arm). Target: the steady tip of segment pressures
    u_k * p_max, u_k ~ U(`target_pressure_range`) = U(0.1, 0.9) drawn independently per
    segment from `self.np_random` at reset (an antagonistic pair: then a sign per segment,
    each side equally likely: the net pressure p_a - p_b is u_k p_max), then the domain
    factors (only when randomised, so a seed gives the same target pressures either way);
    the target is their steady tip under the episode's c. Each target is reached by
    holding segment k at u_k p_max (`info["target_pressure_pa"]`, shape (S,), net).

    ## Episode End

    Never terminates; truncated by `TimeLimit` after `max_episode_steps` = 120 (6 s).

    ## Info

    `time_s`, `tip_m` (2,), `tip_heading_rad`, `target_m` (2,), `target_pressure_pa` (S,),
    `distance` (in L), `inlet_pressure_pa` (C,), `end_pressure_pa` (C,),
    `bladder_pressure_pa` (C, N), `gas_mass_pa_m3` (C,), `domain_factors` (4,) and after a
    step the reward terms.

    ## Arguments

    `gym.make("PneuGym/ArmReach-v0", segment_lengths_m=(0.10, 0.07, 0.05),
    actuation="single", residual_scale=None, **settings)`: `segment_lengths_m` holds 2 or
    3 lengths (m, each within the actuator's length range); `actuation` is `"single"` (one
    channel per segment) or `"antagonistic"` (a pair); `residual_scale` (deprecated alias,
    kept for model records and settings files) wraps the env in the residual wrapper (see
    Action Space); `settings` are
    :class:`~pneugym.envs.config.PneuConfig` fields as for BendReach (`actuator` gives
    every segment its cross-section and bladder count, its `length` is replaced by the
    segment's; `fluid_model`, `cells_per_channel`, `rtol`, `mechanics`,
    `compliance_rad_per_pa`, `compliance_scaling`, `observation`, `frame_stack`,
    `p_max_pa`, `control_period_s`, `target_pressure_range`, `distance_weight`,
    `gas_weight`, the four `randomize_*` ranges, `render_width`, `render_height`,
    `camera`, `fluid_parallel`). `regulator_lag_s` is not supported (ParameterError).
    `mechanics="dynamic"` makes one MuJoCo arm per environment whose joints track the
    Eq. 19 angles through position actuators (inertia, gravity).

    ## Rendering

    `render_mode="rgb_array"`: the MuJoCo arm (:mod:`pneugym.chain.arm`), links coloured by
    bladder pressure (viridis, 0 to p_max; a pair: by p_a - p_b), the target as a red ring. `"human"` needs a
    display (its first frame raises `DisplayError` without one). `metadata["render_fps"]` = 1 / `control_period_s`.

    ## Version History

    * v0: initial release; later, with the same default trajectories (bit for bit,
      tests/envs/test_arm_options.py): domain randomisation, the "tip" and "supply"
      observation sets, `frame_stack`, `actuation="antagonistic"`, `info["domain_factors"]`,
      `residual_scale`.
    """

    def __init__(self, config: PneuConfig | None = None, render_mode: str | None = None,
                 config_file=None, segment_lengths_m=DEFAULT_SEGMENT_LENGTHS_M,
                 actuation: str = "single", **settings):
        utils.EzPickle.__init__(self, config, render_mode, config_file, segment_lengths_m,
                                actuation, **settings)
        self.config, lengths = _make(config, config_file, segment_lengths_m, settings)
        self.render_mode = check_render_mode(render_mode)
        self._attach_core(ArmCore(self.config, lengths, 1, actuation))

    def use_residual(self, factory, scale: float) -> None:
        """Residual actions on a base controller (:meth:`ArmCore.use_residual`); what
        :class:`~pneugym.control.residual.ResidualArm` calls."""
        self._core.use_residual(factory, scale)
        self.action_space = self._core.task.action_space()

    def __getstate__(self):
        out = super().__getstate__()
        if self._core.residual_scale is not None:  # the base's class pickles by reference
            out["residual"] = (self._core.residual_factory, self._core.residual_scale)
        return out

    def __setstate__(self, d):
        residual, state = d.pop("residual", None), d.pop("simulation_state", None)
        utils.EzPickle.__setstate__(self, d)
        if residual is not None:
            self.use_residual(*residual)
        if state is not None:
            self.set_state(state)


class ArmReachVectorEnv(PneuReachVectorEnv):
    """B :class:`ArmReachEnv` in one batch: B x S channels in one solver call per step,
    with the semantics of :class:`~pneugym.envs.vector.PneuReachVectorEnv`."""

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = DEFAULT_EPISODE_STEPS,
                 render_mode: str | None = None, config: PneuConfig | None = None,
                 config_file=None, segment_lengths_m=DEFAULT_SEGMENT_LENGTHS_M,
                 actuation: str = "single", **settings):
        self.num_envs = check_int("num_envs", num_envs, low=1)
        self.max_episode_steps = (None if max_episode_steps is None
                                  else check_int("max_episode_steps", max_episode_steps, low=1))
        self.config, self.segment_lengths_m = _make(config, config_file, segment_lengths_m, settings)
        self.render_mode = check_render_mode(render_mode, ("rgb_array",))
        self._use_core(ArmCore(self.config, self.segment_lengths_m, self.num_envs, actuation),
                       self.config.control_period_s)

    def __getstate__(self):
        out = {"args": (self.num_envs, self.max_episode_steps, self.render_mode, self.config, None,
                        self.segment_lengths_m, self._core.actuation)}
        if self._core.residual_scale is not None:  # the base's class pickles by reference
            out["residual"] = (self._core.residual_factory, self._core.residual_scale)
        if not self._needs_reset:
            out["simulation_state"] = self.get_state()
        return out

    def __setstate__(self, d):
        type(self).__init__(self, *d["args"])
        if d.get("residual") is not None:
            self.use_residual(*d["residual"])
        if d.get("simulation_state") is not None:
            self.set_state(d["simulation_state"])

    def use_residual(self, factory, scale: float) -> None:
        """Residual actions on a base controller (:meth:`ArmCore.use_residual`); what
        :class:`~pneugym.control.residual.ResidualArmVector` calls."""
        self._core.use_residual(factory, scale)
        self.single_action_space = self._core.task.action_space()
        self.action_space = batch_space(self.single_action_space, self.num_envs)


def segment_actions(u, sides: int) -> np.ndarray:
    """Actions (float32) of segment set points u_k (fractions of p_max, net for a pair):
    one channel: p_k = u_k p_max; an antagonistic pair: side a at max(u_k, 0) p_max,
    side b at max(-u_k, 0) p_max."""
    u = np.asarray(u, float)
    if sides == 2:
        u = np.stack([np.maximum(u, 0.0), np.maximum(-u, 0.0)], axis=-1).reshape(-1)
    return (2.0 * u - 1.0).astype(np.float32)


def static_inverse_actions(target_pressure_pa, p_max_pa: float, sides: int = 1) -> np.ndarray:
    """The scripted static baseline: hold each segment at its target pressure, as actions
    in [-1, 1] (float32; ``sides`` = 2: an antagonistic pair, the net target pressure on
    side a if positive, on side b if negative, the other side vented)."""
    p = np.asarray(target_pressure_pa, dtype=float)
    if sides == 1:
        return (2.0 * p / p_max_pa - 1.0).astype(np.float32)
    return segment_actions(np.clip(p / p_max_pa, -1.0, 1.0), sides)


def static_baseline_returns(seeds=range(20), **settings) -> np.ndarray:
    """Returns of :func:`static_inverse_actions` over one 120-step episode per seed."""
    env = gym.make("PneuGym/ArmReach-v0", **settings)
    sides = env.unwrapped.core.sides
    out = []
    for seed in seeds:
        _, info = env.reset(seed=int(seed))
        action = static_inverse_actions(info["target_pressure_pa"], env.unwrapped.config.p_max_pa, sides)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(action)
            total += reward
            done = terminated or truncated
        out.append(total)
    env.close()
    return np.array(out)


__all__ = ["ARM_ARGUMENTS", "ArmCore", "ArmReachEnv", "ArmReachVectorEnv", "ArmTask", "DEFAULT_SEGMENT_LENGTHS_M",
           "segment_actions", "static_baseline_returns", "static_inverse_actions"]
