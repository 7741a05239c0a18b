"""The batched simulation behind every reach environment: B actuators, one fluid stepper.

:class:`ReachCore` owns, for B channels at once: the fluid state (one
:class:`~pneugym.fluid.FluidStepper` for the whole batch, so one ``step`` is one batched
solver call), the mechanics (Eq. 19 tip pose, numpy over the batch; MuJoCo chains only in
dynamic mode), the episode's target and domain factors, the reward terms and the
observation. It knows nothing of Gymnasium: :mod:`pneugym.envs.reach` (one channel) and
:mod:`pneugym.envs.vector` (B channels) wrap the same object, which is why a vector
environment equals B single ones number for number.

The task-specific part -- how an action becomes an inlet boundary condition -- is a small
:class:`BendTask` (pressure regulator) or :class:`ValveTask` (three-way valve).
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
from numba import njit

from pneugym.envs.config import DOMAIN_FACTORS, OBSERVATION_SETS, PneuConfig, sample_domain
from pneugym.errors import ParameterError
from pneugym.fluid import FluidStepper
from pneugym.fluid import scheme as _sc
from pneugym.fluid.geometry import interpolate_rows
from pneugym.mechanics import Mechanics, chain_tip, linear_tip_poses

WORK_NAMES = _sc.COUNTER_NAMES
#: The per-channel arrays of a ReachCore that :meth:`ReachCore.get_state` snapshots.
STATE_ARRAYS = ("factors", "target_pressure", "target", "mass_rest", "mass_full", "mass_target",
                "inflow", "last_inflow", "work", "elapsed", "tip", "bladder_p", "_seen_work",
                "_seen_inflow", "_distance", "_compliance", "_inlet", "_end")
#: Most ramps per control period used to follow the regulator lag (see BendTask).
MAX_REGULATOR_RAMPS = 8
#: Bounds of normalised pressures in the observation (they stay in [0, 1] physically).
PRESSURE_OBS_BOUNDS = (-0.5, 1.5)
#: Bounds of tip / target coordinates in actuator lengths (|tip| <= L for a chain of length L).
POSITION_OBS_BOUND = 1.1


def uniform_mass(grid, gas, pressure_pa: float) -> float:
    """Gas in a channel at uniform gauge pressure (Pa m^3, the stepper's mass unit)."""
    return grid.gas_content(np.full(grid.n_cells, float(pressure_pa)), gas.p_atm)


class BendTask:
    """BendReach: a pressure regulator sets the inlet pressure, the far end is sealed.

    Action a in [-1, 1] -> command p_cmd = (a + 1) / 2 * p_max (Pa gauge). With
    ``regulator_lag_s`` tau = 0 the inlet holds p_cmd over the control period (zero-order
    hold). With tau > 0 the regulator output follows dp/dt = (p_cmd - p) / tau exactly at
    the ends of n = min(8, ceil(dt / tau)) equal sub-intervals, and linearly (the stepper's
    ``inlet_pressure_end`` ramp) within each.
    """

    name = "bend"

    def __init__(self, config: PneuConfig):
        self.config = config

    def initial_inlet(self, stepper: FluidStepper, channels) -> None:
        stepper.set_inlet("pressure", pressure=0.0, channels=channels)

    def inlet_pressure(self, stepper: FluidStepper) -> np.ndarray:
        return stepper.in_p.copy()  # the regulator output at the inlet face

    def commands(self, actions) -> np.ndarray:
        """(B, 1) float actions -> (B,) pressure commands (Pa); clipped to [-1, 1] first."""
        return _regulator_commands(np.asarray(actions, dtype=float), 0.5 * self.config.p_max_pa)

    def apply(self, core: "ReachCore", p_cmd: np.ndarray, active: np.ndarray | None) -> None:
        """Set the inlet from the commands and advance (``active`` None: every channel)."""
        st, dt, tau = core.stepper, self.config.control_period_s, self.config.regulator_lag_s
        every = active is None
        if not every:
            p_cmd = np.where(active, p_cmd, st.in_p)  # resetting channels keep their inlet
        if tau == 0.0:
            if every:
                st.set_inlet("pressure", pressure=p_cmd)
            else:
                st.set_inlet("pressure", pressure=p_cmd[active], channels=np.flatnonzero(active))
            core.advance(dt)
            return
        n = min(MAX_REGULATOR_RAMPS, max(1, math.ceil(dt / tau - 1e-9)))
        h = dt / n
        decay = math.exp(-h / tau)
        for _ in range(n):
            core.advance(h, p_cmd + (st.in_p - p_cmd) * decay)


class ValveTask:
    """ValveReach: a three-way valve at the inlet, the far end is sealed.

    0 = supply (valve open to a reservoir at p_max through the conductance G), 1 = hold
    (inlet sealed), 2 = vent (valve open to the atmosphere, 0 Pa gauge, through G).
    """

    name = "valve"
    SUPPLY, HOLD, VENT = 0, 1, 2

    def __init__(self, config: PneuConfig):
        self.config = config
        if config.regulator_lag_s != 0.0:
            raise ParameterError("regulator_lag_s applies to BendReach only (ValveReach has a "
                                 f"valve, not a regulator); got {config.regulator_lag_s:g} s")

    def initial_inlet(self, stepper: FluidStepper, channels) -> None:
        stepper.set_inlet("sealed", channels=channels)

    def inlet_pressure(self, stepper: FluidStepper) -> np.ndarray:
        return stepper.p[:, 0].copy()  # a sensor at the inlet port: the first cell

    def commands(self, actions) -> np.ndarray:
        return np.asarray(actions, dtype=np.int64)

    def apply(self, core: "ReachCore", actions: np.ndarray, active: np.ndarray | None) -> None:
        """Set the valves from the actions and advance (``active`` None: every channel)."""
        st, cfg = core.stepper, self.config
        act = actions if active is None else np.where(active, actions, self.HOLD)
        first = int(act[0])
        if act.shape[0] == 1 or (act == first).all():  # one setting for the batch (always, for a single env)
            kind = "sealed" if first == self.HOLD else "valve"
            pressure = cfg.p_max_pa if first == self.SUPPLY else 0.0
            st.set_inlet(kind, pressure=pressure, conductance=cfg.valve_conductance_m3)
        else:
            kinds = np.where(act == self.HOLD, "sealed", "valve").tolist()
            pressure = np.where(act == self.SUPPLY, cfg.p_max_pa, 0.0)
            st.set_inlet(kinds, pressure=pressure, conductance=cfg.valve_conductance_m3)
        core.advance(cfg.control_period_s)


class ReachCore:
    """B reach-task channels advanced together (see the module docstring)."""

    def __init__(self, config: PneuConfig, task: str, batch_size: int):
        self.config = config
        self.task = BendTask(config) if task == "bend" else ValveTask(config)
        self.batch_size = b = int(batch_size)
        n, length = config.n_bladders, config.length_m
        self.n_bladders = n
        self._grid_kwargs = {"model": config.fluid_model, "cells_per_channel": config.cells_per_channel}
        self._base_grid = config.actuator.grid(**self._grid_kwargs)
        self._grid_cache = {1.0: self._base_grid}
        self._base_mech = Mechanics(n, length / n, config.compliance)
        self.grids = [self._base_grid] * b
        self.gases = [config.gas] * b
        self.mechs = [self._base_mech] * b
        self.factors = np.ones((b, len(DOMAIN_FACTORS)))
        self.target_pressure = np.zeros(b)
        self.target = np.zeros((b, 2))
        self.mass_rest = np.zeros(b)
        self.mass_full = np.ones(b)
        self.mass_target = np.zeros(b)
        self.inflow = np.zeros(b)          # cumulative net inflow this episode, Pa m^3
        self.last_inflow = np.zeros(b)     # net inflow of the last step
        self.work = np.zeros((b, len(WORK_NAMES)), dtype=np.int64)
        self.elapsed = np.zeros(b)         # episode time, s
        self.tip = np.zeros((b, 3))        # x (m), y (m), heading (rad)
        self.bladder_p = np.zeros((b, n))
        self.skipped_solves = 0            # advance calls skipped because all was at rest
        self._seen_work = np.zeros_like(self.work)  # the stepper's counters and inflow at
        self._seen_inflow = np.zeros(b)             # the end of the last step (or its making)
        self._all_active = np.ones(b, bool)
        self._distance = np.zeros(b)       # tip-to-target distance after the last pose update
        self.stepper: FluidStepper | None = None
        self.scenes = None                 # dynamic mode: one MuJoCo chain per channel
        self._view = None                  # kinematic mode: one scene for frames, lazily
        if config.mechanics == "dynamic":
            from pneugym.chain import ChainScene

            self.scenes = [ChainScene(n_links=n, link_length_m=length / n, mode="dynamic")
                           for _ in range(b)]
        # The heading bound of the observation: the largest bend the pressures can make.
        c_hi = config.largest_compliance()
        self.heading_bound = max(math.pi, 1.5 * n * c_hi * config.p_max_pa * PRESSURE_OBS_BOUNDS[1])
        self._bounds = self._make_bounds()
        self._bounds_64 = tuple(b_.astype(float) for b_ in self._bounds)
        self._obs_shape = (b, self.observation_size())
        self._obs_code = OBSERVATION_SETS.index(config.observation)  # 0 none, 1 end, 2 all
        self._compliance = np.full(b, config.compliance)  # c of each channel, rad/Pa
        self._inlet = np.zeros(b)          # inlet sensor and far-end pressure after the last
        self._end = np.zeros(b)            # pose update, Pa gauge
        # scratch of the per-step read-out
        self._probe_out = np.zeros((b, n))
        self._pose_out = np.zeros((b, 3))

    # -- per-episode draws ------------------------------------------------------------------
    def _grid(self, youngs_factor: float):
        if youngs_factor not in self._grid_cache:
            act = self.config.actuator
            act = dataclasses.replace(act, youngs=act.youngs * youngs_factor)
            grid = act.grid(**self._grid_kwargs)
            base = self._base_grid
            if not (np.array_equal(grid.probe_left, base.probe_left)
                    and np.array_equal(grid.probe_weight, base.probe_weight)):
                raise AssertionError("a randomised wall changed the probe layout")  # pragma: no cover
            if len(self._grid_cache) > 256:
                self._grid_cache = {1.0: base}
            self._grid_cache[youngs_factor] = grid
        return self._grid_cache[youngs_factor]

    def reset(self, channels, rngs) -> None:
        """Start new episodes in ``channels`` (index array), drawing from ``rngs`` (one each).

        Per channel: u ~ U(target_pressure_range) first, then the domain factors (only if
        the config randomises), so a seed gives the same target pressure with or without
        randomisation.
        """
        cfg = self.config
        idx = np.atleast_1d(np.asarray(channels, dtype=int))
        lo, hi = cfg.target_pressure_range
        for k, rng in zip(idx, rngs):
            u = float(rng.uniform(lo, hi))
            f = sample_domain(cfg, rng)
            self.factors[k] = f
            if cfg.randomized:
                self.grids[k] = self._grid(float(f[0]))
                self.gases[k] = dataclasses.replace(cfg.gas, p_atm=cfg.gas.p_atm * f[1],
                                                    viscosity=cfg.gas.viscosity * f[2])
                self.mechs[k] = Mechanics(self.n_bladders, self._base_mech.link_length_m,
                                          cfg.episode_compliance(f[0], f[3]))
                self._compliance[k] = self.mechs[k].compliance_rad_per_pa
            self.target_pressure[k] = u * cfg.p_max_pa
            tx, ty, _ = self.mechs[k].steady_tip(self.target_pressure[k])
            self.target[k] = (tx, ty)
            g, gas = self.grids[k], self.gases[k]
            self.mass_rest[k] = uniform_mass(g, gas, 0.0)
            self.mass_full[k] = uniform_mass(g, gas, cfg.p_max_pa)
            self.mass_target[k] = uniform_mass(g, gas, self.target_pressure[k])
        self._rebuild_stepper(idx)
        self.inflow[idx] = 0.0
        self.last_inflow[idx] = 0.0
        self.work[idx] = 0
        self.elapsed[idx] = 0.0
        self.bladder_p[idx] = 0.0
        if self.scenes is not None:
            for k in idx:
                self.scenes[k].reset()
        at_rest = np.zeros(self.batch_size, bool)
        at_rest[idx] = True
        self._update_pose(at_rest, advance_chain=False)

    def _rebuild_stepper(self, idx) -> None:
        """A fresh stepper; channels not in ``idx`` keep their gas and boundary conditions.

        (Their adaptive step-size memory restarts, so a partial reset is physically, not
        bitwise, continuous for them; the environments reset all channels together.)
        """
        cfg, old, b = self.config, self.stepper, self.batch_size
        keep = np.ones(b, bool)
        keep[idx] = False
        p0 = 0.0 if old is None or not keep.any() else np.where(keep[:, None], old.p, 0.0)
        st = FluidStepper(self.grids, self.gases, rtol=cfg.rtol, initial_pressure=p0,
                          parallel=cfg.fluid_parallel)
        if old is not None and keep.any():
            st.t = old.t
            names = {v: k for k, v in {"pressure": _sc.BC_PRESSURE, "valve": _sc.BC_VALVE,
                                       "sealed": _sc.BC_SEALED}.items()}
            for k in np.flatnonzero(keep):
                kind = names[int(old.in_kind[k])]
                g = cfg.valve_conductance_m3 if kind == "valve" else None
                st.set_inlet(kind, pressure=old.in_p[k], conductance=g, channels=[k])
                st.in_p[k] = old.in_p[k]  # a sealed inlet keeps its last setting too
        self.stepper = st
        self._seen_work.fill(0)  # a new stepper counts from zero
        self._seen_inflow.fill(0.0)
        self.task.initial_inlet(st, idx)

    # -- stepping ---------------------------------------------------------------------------
    def advance(self, dt: float, inlet_pressure_end=None) -> None:
        """One batched solver call over ``dt`` (skipped when every channel is at rest)."""
        st = self.stepper
        held = inlet_pressure_end is None or np.array_equal(inlet_pressure_end, st.in_p)
        if held and st.all_at_rest():
            st.t = st.t + dt  # the clock runs on, as the skipped call would have moved it
            self.skipped_solves += 1
            return
        st.advance(dt, inlet_pressure_end=inlet_pressure_end)

    def step(self, commands: np.ndarray, active: np.ndarray | None = None):
        """Advance every active channel by one control period; returns the reward terms.

        ``commands`` come from ``task.commands``. Inactive channels (just reset by the
        vector environment) keep their resting inlet, so the solver leaves them alone.
        """
        cfg = self.config
        every = active is None or bool(active.all())
        if every:
            active = self._all_active
        self.task.apply(self, commands, None if every else active)
        st = self.stepper
        _account_step(st.counters, st.inflow, active, cfg.control_period_s, self._seen_work,
                      self._seen_inflow, self.work, self.last_inflow, self.inflow, self.elapsed)
        self._update_pose(active, every=every)
        return _rewards(self._distance, self.last_inflow, self.mass_rest, self.mass_full,
                        cfg.distance_weight, cfg.gas_weight)

    def _update_pose(self, active: np.ndarray, advance_chain: bool = True,
                     every: bool | None = None) -> None:
        """Bladder pressures, tip poses, distances and sensors of the ``active`` channels."""
        every = bool(active.all()) if every is None else every
        if every and self.scenes is None:  # the hot path: one compiled read-out for the batch
            g = self._base_grid
            _kinematic_readout(self.stepper.p, g.probe_left, g.probe_right, g.probe_weight,
                               self._compliance, self._base_mech.link_length_m, self.target,
                               self.config.length_m, self.bladder_p, self.tip, self._distance)
        else:
            self._partial_or_dynamic_pose(active, advance_chain, every)
        self._inlet = self.task.inlet_pressure(self.stepper)
        self._end = self.stepper.end_pressure()

    def _partial_or_dynamic_pose(self, active, advance_chain: bool, every: bool) -> None:
        """:meth:`_update_pose` for some channels, or with MuJoCo chains (dynamic mode)."""
        probe = self._base_grid.probe_into(self.stepper.p, self._probe_out)  # one layout for all
        if every:
            np.copyto(self.bladder_p, probe)
        else:
            self.bladder_p = np.where(active[:, None], probe, self.bladder_p)
        if self.scenes is not None:
            for k in np.flatnonzero(active):
                scene = self.scenes[k]
                if advance_chain:
                    scene.set_targets(self.mechs[k].joint_angles(self.bladder_p[k]))
                    scene.advance(self.config.control_period_s)
                self.tip[k] = scene.tip_pose()
        else:  # Eq. 19's linear law with each channel's compliance, the batch in one call
            pose = linear_tip_poses(self.bladder_p, self._compliance, self._base_mech.link_length_m,
                                    self._pose_out)
            if every:
                np.copyto(self.tip, pose)
            else:
                self.tip = np.where(active[:, None], pose, self.tip)
        _distances(self.tip, self.target, self.config.length_m, self._distance)

    # -- state ------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """A snapshot of the whole simulation, to restore bit for bit with :meth:`set_state`:
        the fluid stepper (cell gas and pressures, time, integrator memory, counters, inlet
        settings), the episode's draws (targets, domain factors, per-channel grids, gases
        and mechanics), the read-outs and, in dynamic mode, each MuJoCo chain's state.
        A plain dict of numpy arrays and frozen objects (copyable, picklable)."""
        return {"task": self.task.name, "batch_size": self.batch_size,
                "n_cells": self.stepper.n_cells,
                "arrays": {name: getattr(self, name).copy() for name in STATE_ARRAYS},
                "grids": list(self.grids), "gases": list(self.gases), "mechs": list(self.mechs),
                "skipped_solves": self.skipped_solves, "stepper": _copy_stepper(self.stepper),
                "scenes": None if self.scenes is None else [s.get_state() for s in self.scenes]}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` of a core of the same task, batch size and grid."""
        want = (self.task.name, self.batch_size, self._base_grid.n_cells)
        try:
            got = (state["task"], state["batch_size"], state["n_cells"])
        except (TypeError, KeyError):
            raise ParameterError("state must be a dict made by get_state()") from None
        if got != want:
            raise ParameterError(f"state of a (task, batch, cells) = {got} simulation does not fit "
                                 f"this {want} one")
        for name in STATE_ARRAYS:
            setattr(self, name, np.array(state["arrays"][name], copy=True))
        self.grids, self.gases, self.mechs = (list(state[k]) for k in ("grids", "gases", "mechs"))
        self.skipped_solves = state["skipped_solves"]
        self.stepper = _copy_stepper(state["stepper"])  # the state stays reusable
        if self.scenes is not None:
            for scene, s in zip(self.scenes, state["scenes"]):
                scene.set_state(s)

    # -- read-outs --------------------------------------------------------------------------
    def distance(self) -> np.ndarray:
        """Tip-to-target distance in actuator lengths, (B,)."""
        return self._distance.copy()

    def inlet_pressure(self) -> np.ndarray:
        return self.task.inlet_pressure(self.stepper)

    def end_pressure(self) -> np.ndarray:
        return self.stepper.end_pressure()

    def observation_size(self) -> int:
        return 6 + {"none": 0, "end": 1, "all": self.n_bladders}[self.config.observation]

    def observation_bounds(self):
        """(low, high) float32 bounds of one observation (see the environments' docstrings)."""
        return self._bounds[0].copy(), self._bounds[1].copy()

    def _make_bounds(self):
        size = self.observation_size()
        high = np.full(size, PRESSURE_OBS_BOUNDS[1])
        low = np.full(size, PRESSURE_OBS_BOUNDS[0])
        low[[0, 1, 3, 4]], high[[0, 1, 3, 4]] = -POSITION_OBS_BOUND, POSITION_OBS_BOUND
        low[2], high[2] = -self.heading_bound, self.heading_bound
        low, high = low.astype(np.float32), high.astype(np.float32)
        if not (np.isfinite(low).all() and np.isfinite(high).all()):  # the config bounds c and p_max
            raise AssertionError(f"non-finite observation bounds {low}, {high}")  # pragma: no cover
        return low, high

    def observations(self) -> np.ndarray:
        """(B, size) float32 observations (layout in the environments' docstrings)."""
        cfg = self.config
        out = np.empty(self._obs_shape, np.float32)
        if not _fill_observations(self.tip, self.target, self._inlet, self._end, self.bladder_p,
                                  cfg.length_m, cfg.p_max_pa, self._obs_code, self._bounds_64[0],
                                  self._bounds_64[1], out):
            raise FloatingPointError(f"non-finite observation (tip {self.tip}, bladder pressures "
                                     f"{self.bladder_p}): the fluid state is corrupt")
        return out

    def info(self, k: int) -> dict:
        """The per-channel ``info`` (reset and step; the step adds the reward terms)."""
        tip = self.tip[k]
        return {  # (ndarray.item: a Python float without an intermediate numpy scalar)
            "time_s": self.elapsed.item(k),
            "tip_m": tip[:2].copy(),
            "tip_heading_rad": tip.item(2),
            "target_m": self.target[k].copy(),
            "target_pressure_pa": self.target_pressure.item(k),
            "distance": self._distance.item(k),
            "inlet_pressure_pa": self._inlet.item(k),
            "end_pressure_pa": self._end.item(k),
            "bladder_pressure_pa": self.bladder_p[k].copy(),
            "gas_mass_pa_m3": self.mass_rest.item(k) + self.inflow.item(k),
            "target_gas_mass_pa_m3": self.mass_target.item(k),
            "domain_factors": self.factors[k].copy(),
            "fluid_work": dict(zip(WORK_NAMES, self.work[k].tolist())),
        }

    def infos(self) -> dict:
        """The batched ``info``: every key of :meth:`info` as an array over channels."""
        dist = self._distance.copy()
        return {
            "time_s": self.elapsed.copy(),
            "tip_m": self.tip[:, :2].copy(),
            "tip_heading_rad": self.tip[:, 2].copy(),
            "target_m": self.target.copy(),
            "target_pressure_pa": self.target_pressure.copy(),
            "distance": dist,
            "inlet_pressure_pa": self._inlet.copy(),
            "end_pressure_pa": self._end.copy(),
            "bladder_pressure_pa": self.bladder_p.copy(),
            "gas_mass_pa_m3": self.mass_rest + self.inflow,
            "target_gas_mass_pa_m3": self.mass_target.copy(),
            "domain_factors": self.factors.copy(),
            "fluid_work": {name: self.work[:, j].copy() for j, name in enumerate(WORK_NAMES)},
        }

    # -- frames -----------------------------------------------------------------------------
    def scene_for(self, k: int):
        """The MuJoCo chain showing channel ``k`` (posed and coloured by its pressures).

        Dynamic mode: the channel's own chain. Kinematic mode: one scene shared by all
        channels, made on the first request (so no MuJoCo model exists until a frame is asked).
        """
        cfg = self.config
        if self.scenes is not None:
            scene = self.scenes[k]
        else:
            if self._view is None:
                from pneugym.chain import ChainScene

                n = self.n_bladders
                self._view = ChainScene(n_links=n, link_length_m=cfg.length_m / n)
            scene = self._view
            scene.set_pose(self.mechs[k].joint_angles(self.bladder_p[k]))
        scene.set_pressure_colors(self.bladder_p[k], cfg.p_max_pa)
        return scene

    def render(self, k: int) -> np.ndarray:
        """uint8 (H, W, 3) frame of channel ``k``: links coloured by pressure, target marked."""
        cfg = self.config
        frame = self.scene_for(k).render(cfg.render_width, cfg.render_height, camera=cfg.camera)
        return draw_target(frame, self.target[k], cfg.length_m, cfg.camera)

    @property
    def has_renderer(self) -> bool:
        scenes = self.scenes if self.scenes is not None else [self._view]
        return any(s is not None and s.has_renderer for s in scenes)

    def close(self) -> None:
        for s in (self.scenes or []) + [self._view]:
            if s is not None:
                s.close()
        self._view = None


def _copy_stepper(stepper: FluidStepper) -> FluidStepper:
    """A copy of ``stepper`` whose arrays are its own (its grids and gases are immutable and
    shared): it advances exactly as the original would, bit for bit."""
    out = copy.copy(stepper)
    for name, value in vars(stepper).items():
        if isinstance(value, np.ndarray):
            setattr(out, name, value.copy())
    return out


def project_to_pixels(xy, length_m: float, camera: str, width: int, height: int):
    """Chain-plane point (m, relative to the base) -> (column, row) in a frame of ``camera``.

    Both fixed cameras look along the chain plane's normal, so the projection is affine:
    the camera's view centre maps to the image centre and its half-height to height / 2.
    """
    from pneugym.chain import builder as b

    if camera == "bend":
        centre = np.array(b.BEND_VIEW_CENTER) * length_m
        half = b.BEND_VIEW_HALF * length_m
    else:
        centre, half = np.zeros(2), b.CAMERA_MARGIN * length_m
    px_per_m = 0.5 * height / half
    col = 0.5 * width + (xy[0] - centre[0]) * px_per_m
    row = 0.5 * height - (xy[1] - centre[1]) * px_per_m
    return col, row


def draw_target(frame: np.ndarray, target_m, length_m: float, camera: str) -> np.ndarray:
    """``frame`` with a red ring at the target (a copy; the scene has no target body)."""
    h, w = frame.shape[:2]
    col, row = project_to_pixels(target_m, length_m, camera, w, h)
    radius = max(3.0, 0.02 * min(h, w))
    rr, cc = np.ogrid[:h, :w]
    dist = np.hypot(rr + 0.5 - row, cc + 0.5 - col)
    ring = np.abs(dist - radius) <= max(1.0, radius / 5)
    out = frame.copy()
    out[ring] = (220, 30, 30)
    return out


@njit(cache=True)
def _kinematic_readout(p, left, right, weight, compliance, link_length, target, length,
                       bladder_out, tip_out, distance_out):
    """Cell pressures (B, cells) -> bladder pressures (probe interpolation), Eq. 19 tip poses
    (each channel's compliance) and tip-to-target distances, in one compiled call."""
    interpolate_rows(p, left, right, weight, bladder_out)
    chain_tip(bladder_out, compliance, link_length, tip_out)
    _distances(tip_out, target, length, distance_out)


@njit(cache=True)
def _regulator_commands(actions, half_p_max):
    """(B, 1) actions in [-1, 1] (clipped) -> (B,) regulator commands (a + 1) p_max / 2, Pa."""
    out = np.empty(actions.shape[0])
    for b in range(actions.shape[0]):
        out[b] = (min(max(actions[b, 0], -1.0), 1.0) + 1.0) * half_p_max
    return out


@njit(cache=True)
def _account_step(counters, inflow, active, dt, seen_work, seen_inflow, work, last_inflow,
                  total_inflow, elapsed):
    """After a control step: the solver work and net inflow (Pa m^3) of each channel since
    the last step (the stepper's totals minus those seen then), added to the episode's;
    channels not ``active`` (just reset) take no inflow and no time."""
    for b in range(counters.shape[0]):
        for j in range(counters.shape[1]):
            work[b, j] += counters[b, j] - seen_work[b, j]
            seen_work[b, j] = counters[b, j]
        step = inflow[b] - seen_inflow[b]
        seen_inflow[b] = inflow[b]
        last_inflow[b] = step if active[b] else 0.0
        total_inflow[b] += last_inflow[b]
        if active[b]:
            elapsed[b] += dt


@njit(cache=True)
def _rewards(distance, last_inflow, mass_rest, mass_full, distance_weight, gas_weight):
    """The reward terms (B,), (B,): -w_d * distance (in lengths) and -w_g * max(0, step
    inflow) over the gas that fills the actuator from 0 to p_max (mass_full - mass_rest, Pa m^3)."""
    r_dist = np.empty(distance.shape[0])
    r_gas = np.empty(distance.shape[0])
    for b in range(distance.shape[0]):
        r_dist[b] = -distance_weight * distance[b]
        r_gas[b] = -gas_weight * max(last_inflow[b], 0.0) / (mass_full[b] - mass_rest[b])
    return r_dist, r_gas


@njit(cache=True)
def _distances(tip, target, length, out):
    """out[b] = |tip_b - target_b| / length (tip and target in m, out in lengths)."""
    for b in range(tip.shape[0]):
        out[b] = math.hypot(tip[b, 0] - target[b, 0], tip[b, 1] - target[b, 1]) / length
    return out


@njit(cache=True)
def _fill_observations(tip, target, inlet, end, bladder, length, p_max, sensors, low, high, out):
    """Fill the float32 observations ``out`` (B, size), clipped to [low, high]; False if any
    entry is not finite. Layout: tip x, y / L, heading (rad), target x, y / L, inlet / p_max,
    then (sensors 1) the far end / p_max or (sensors 2) every bladder / p_max."""
    for b in range(out.shape[0]):
        row = out[b]
        vals = np.empty(out.shape[1])
        vals[0] = tip[b, 0] / length
        vals[1] = tip[b, 1] / length
        vals[2] = tip[b, 2]
        vals[3] = target[b, 0] / length
        vals[4] = target[b, 1] / length
        vals[5] = inlet[b] / p_max
        if sensors == 1:
            vals[6] = end[b] / p_max
        elif sensors == 2:
            for j in range(bladder.shape[1]):
                vals[6 + j] = bladder[b, j] / p_max
        for j in range(out.shape[1]):
            v = vals[j]
            if not math.isfinite(v):
                return False
            row[j] = min(max(v, low[j]), high[j])
    return True
