"""The physics of B reach-task channels: one batched fluid stepper, the mechanics, the chains.

:class:`PneuPhysics` is what the tasks act on and read from (as dm_control's ``Physics``):
it owns the gas (one :class:`~pneugym.fluid.FluidStepper` for the whole batch, so one
:meth:`~PneuPhysics.advance` is one batched solver call), each channel's wall, gas and
mechanics (drawn per episode when the domain is randomised), the Eq. 19 read-out (bladder
pressures and tip poses; MuJoCo chains only in dynamic mode) and the bookkeeping of the
solver's work and of the gas that entered each channel. Tasks read it through named
queries (:meth:`bladder_pressures`, :meth:`tip_pose`, :meth:`regulator_pressure`,
:meth:`port_pressure`, :meth:`end_pressure`, :meth:`gas_mass`); how a command becomes an
inlet condition, the target, the rewards and the observation are the task's
(:mod:`pneugym.envs.tasks`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pneugym.envs.config import DOMAIN_FACTORS, PneuConfig
from pneugym.errors import MAX_COUNT, ParameterError, check_array, check_counts, check_int, check_table, show
from pneugym.fluid import FluidStepper
from pneugym.fluid import scheme as _sc
from pneugym.mechanics import Mechanics, linear_tip_poses

WORK_NAMES = _sc.COUNTER_NAMES
#: The per-channel arrays of a PneuPhysics that :meth:`PneuPhysics.get_state` snapshots.
STATE_ARRAYS = ("factors", "channel", "counts", "tip", "bladder_p")
#: The per-channel scalars of a PneuPhysics, the rows of its ``channel`` array (each
#: attribute of that name is its row): in one array, the compiled post-step takes them as one.
CHANNEL_ROWS = ("inflow", "last_inflow", "seen_inflow", "gas", "mass_rest", "mass_full",
                "elapsed", "compliance")
INFLOW, LAST_INFLOW, SEEN_INFLOW, GAS, MASS_REST, MASS_FULL, ELAPSED, COMPLIANCE = range(8)
_INLET_KINDS = {_sc.BC_PRESSURE: "pressure", _sc.BC_VALVE: "valve", _sc.BC_SEALED: "sealed"}


def uniform_mass(grid, gas, pressure_pa: float) -> float:
    """Gas in a channel at uniform gauge pressure (Pa m^3, the stepper's mass unit)."""
    return grid.gas_content(np.full(grid.n_cells, float(pressure_pa)), gas.p_atm)


class PneuPhysics:
    """B actuators advanced together (see the module docstring).

    Per-channel arrays (B leading): ``factors`` (the episode's domain factors, in the order
    of :data:`~pneugym.envs.config.DOMAIN_FACTORS`), ``compliance`` (c, rad/Pa),
    ``mass_rest`` / ``mass_full`` (gas at 0 Pa / at p_max, Pa m^3), ``inflow`` (net inflow
    this episode, Pa m^3), ``last_inflow`` (of the last control period), ``gas`` (gas in
    the actuator, mass_rest + inflow, Pa m^3), ``work`` (the solver's counters this
    episode), ``elapsed`` (episode time, s), ``bladder_p`` (Pa gauge), ``tip`` (x, y in m,
    heading in rad). These arrays are made once and only ever written in place, so the
    compiled post-step (:mod:`pneugym.envs._poststep`) can hold them from reset to reset;
    the (B,) ones are the rows of one array, ``channel`` (:data:`CHANNEL_ROWS`), and
    ``work`` and ``seen_work`` those of ``counts``, so that it holds few arrays.
    """

    def __init__(self, config: PneuConfig, batch_size: int):
        self.config = config
        self.batch_size = b = int(batch_size)
        self.n_bladders = n = config.n_bladders
        self._grid_kwargs = {"model": config.fluid_model, "cells_per_channel": config.cells_per_channel}
        self.base_grid = config.actuator.grid(**self._grid_kwargs)
        self._grid_cache = {1.0: self.base_grid}
        self.base_mech = Mechanics(n, config.length_m / n, config.compliance)
        self.grids = [self.base_grid] * b
        self.gases = [config.gas] * b
        self.mechs = [self.base_mech] * b
        self.factors = np.ones((b, len(DOMAIN_FACTORS)))
        self.channel = np.zeros((len(CHANNEL_ROWS), b))
        for row, name in enumerate(CHANNEL_ROWS):
            setattr(self, name, self.channel[row])
        self.compliance[:] = config.compliance
        self.mass_full[:] = 1.0
        # the solver's counters this episode, and the stepper's at the end of the last step
        # (seen_inflow likewise): counts[0] is work, counts[1] seen_work
        self.counts = np.zeros((2, b, len(WORK_NAMES)), dtype=np.int64)
        self.work, self.seen_work = self.counts
        self.tip = np.zeros((b, 3))
        self.bladder_p = np.zeros((b, n))
        self.skipped_solves = 0                    # advance calls skipped: all was at rest
        self.stepper: FluidStepper | None = None
        self.scenes = None                         # dynamic mode: one MuJoCo chain per channel
        if config.mechanics == "dynamic":
            from pneugym.chain import ChainScene

            self.scenes = [ChainScene(n_links=n, link_length_m=config.length_m / n, mode="dynamic")
                           for _ in range(b)]
        self._probe_out = np.zeros((b, n))         # scratch of the partial read-out
        self._pose_out = np.zeros((b, 3))

    # -- per-episode draws ------------------------------------------------------------------
    def _grid(self, youngs_factor: float):
        if youngs_factor not in self._grid_cache:
            act = self.config.actuator
            act = dataclasses.replace(act, youngs=act.youngs * youngs_factor)
            grid = act.grid(**self._grid_kwargs)
            base = self.base_grid
            if not (np.array_equal(grid.probe_left, base.probe_left)
                    and np.array_equal(grid.probe_weight, base.probe_weight)):
                raise AssertionError("a randomised wall changed the probe layout")  # pragma: no cover
            if len(self._grid_cache) > 256:
                self._grid_cache = {1.0: base}
            self._grid_cache[youngs_factor] = grid
        return self._grid_cache[youngs_factor]

    def set_domain(self, k: int, factors: np.ndarray) -> None:
        """Channel ``k``'s wall, gas and compliance for an episode with domain ``factors``
        (Pi_E, Pi_P, mu, c scale factors; used only when the config randomises)."""
        cfg = self.config
        self.factors[k] = factors
        if cfg.randomized:
            self.grids[k] = self._grid(float(factors[0]))
            self.gases[k] = dataclasses.replace(cfg.gas, p_atm=cfg.gas.p_atm * factors[1],
                                                viscosity=cfg.gas.viscosity * factors[2])
            self.mechs[k] = Mechanics(self.n_bladders, self.base_mech.link_length_m,
                                      cfg.episode_compliance(factors[0], factors[3]))
            self.compliance[k] = self.mechs[k].compliance_rad_per_pa
        g, gas = self.grids[k], self.gases[k]
        self.mass_rest[k] = uniform_mass(g, gas, 0.0)
        self.mass_full[k] = uniform_mass(g, gas, cfg.p_max_pa)

    def uniform_mass(self, k: int, pressure_pa: float) -> float:
        """Gas of channel ``k`` at a uniform gauge pressure, Pa m^3."""
        return uniform_mass(self.grids[k], self.gases[k], pressure_pa)

    def restart(self, idx: np.ndarray) -> None:
        """Start channels ``idx`` at rest: 0 Pa gauge, counters, inflow and clock at zero,
        their chains straight (the caller sets their inlets, :meth:`stepper`'s set_inlet)."""
        self._rebuild_stepper(idx)
        self.inflow[idx] = 0.0
        self.last_inflow[idx] = 0.0
        self.gas[idx] = self.mass_rest[idx]
        self.work[idx] = 0
        self.elapsed[idx] = 0.0
        self.bladder_p[idx] = 0.0
        if self.scenes is not None:
            for k in idx:
                self.scenes[k].reset()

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
            for k in np.flatnonzero(keep):
                kind = _INLET_KINDS[int(old.in_kind[k])]
                g = cfg.valve_conductance_m3 if kind == "valve" else None
                st.set_inlet(kind, pressure=old.in_p[k], conductance=g, channels=[k])
                st.in_p[k] = old.in_p[k]  # a sealed inlet keeps its last setting too
        self.stepper = st
        self.seen_work.fill(0)  # a new stepper counts from zero
        self.seen_inflow.fill(0.0)

    # -- stepping ---------------------------------------------------------------------------
    def advance(self, dt: float, inlet_pressure_end=None) -> None:
        """One batched solver call over ``dt`` s (skipped when every channel is at rest)."""
        st = self.stepper
        held = inlet_pressure_end is None or np.array_equal(inlet_pressure_end, st.in_p)
        if held and st.all_at_rest():
            st.t = st.t + dt  # the clock runs on, as the skipped call would have moved it
            self.skipped_solves += 1
            return
        st.advance(dt, inlet_pressure_end=inlet_pressure_end)

    @property
    def compiled_pose(self) -> bool:
        """Whether the post-step's compiled read-out can pose every channel (kinematic mode)."""
        return self.scenes is None

    def update_pose(self, active: np.ndarray, advance_chain: bool, every: bool) -> None:
        """Bladder pressures and tip poses of the ``active`` channels, in Python: for a
        partial reset, or with MuJoCo chains (which ``advance_chain`` moves one control
        period toward the new joint angles). The common case, every channel kinematic, is
        the compiled post-step's."""
        probe = self.base_grid.probe_into(self.stepper.p, self._probe_out)  # one layout for all
        np.copyto(self.bladder_p, probe, where=active[:, None])
        if self.scenes is not None:
            for k in np.flatnonzero(active):
                scene = self.scenes[k]
                if advance_chain:
                    scene.set_targets(self.mechs[k].joint_angles(self.bladder_p[k]))
                    scene.advance(self.config.control_period_s)
                self.tip[k] = scene.tip_pose()
        else:  # Eq. 19's linear law with each channel's compliance, the batch in one call
            pose = linear_tip_poses(self.bladder_p, self.compliance, self.base_mech.link_length_m,
                                    self._pose_out)
            np.copyto(self.tip, pose, where=active[:, None])

    # -- named queries ----------------------------------------------------------------------
    def bladder_pressures(self) -> np.ndarray:
        """(B, N) gauge pressure at each bladder centre, Pa (after the last step)."""
        return self.bladder_p.copy()

    def tip_pose(self) -> np.ndarray:
        """(B, 3) tip x, y (m, base at the origin) and heading (rad)."""
        return self.tip.copy()

    def regulator_pressure(self) -> np.ndarray:
        """(B,) the inlet's pressure setting (a regulator's output, a valve's reservoir), Pa."""
        return self.stepper.in_p.copy()

    def port_pressure(self) -> np.ndarray:
        """(B,) gauge pressure in each inlet's first cell (a port sensor), Pa."""
        return self.stepper.p[:, 0].copy()

    def end_pressure(self) -> np.ndarray:
        """(B,) gauge pressure at the sealed far end x = L, Pa."""
        return self.stepper.end_pressure()

    def gas_mass(self) -> np.ndarray:
        """(B,) gas in each actuator, (p + p_atm) * volume, Pa m^3."""
        return self.gas.copy()

    # -- state ------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """The stepper (a copy of its arrays), the per-channel arrays, grids, gases,
        mechanics and, in dynamic mode, each MuJoCo chain's state."""
        return {"n_cells": self.stepper.n_cells,
                "arrays": {name: getattr(self, name).copy() for name in STATE_ARRAYS},
                "grids": list(self.grids), "gases": list(self.gases), "mechs": list(self.mechs),
                "skipped_solves": self.skipped_solves, "stepper": _copy_stepper(self.stepper),
                "scenes": None if self.scenes is None else [s.get_state() for s in self.scenes]}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` (arrays copied in place: the post-step keeps them),
        after :meth:`check_state`."""
        self.check_state(state)
        self.restore(state)

    def restore(self, state: dict) -> None:
        """Restore a state that :meth:`check_state` passed."""
        for name in STATE_ARRAYS:
            np.copyto(getattr(self, name), state["arrays"][name])
        self.grids, self.gases, self.mechs = (list(state[k]) for k in ("grids", "gases", "mechs"))
        self.skipped_solves = int(state["skipped_solves"])
        self.stepper = _copy_stepper(state["stepper"])  # the state stays reusable
        if self.scenes is not None:
            for scene, s in zip(self.scenes, state["scenes"]):
                scene.set_state(s)

    def check_state(self, state: dict) -> None:
        """ParameterError naming the field unless ``state`` is a :meth:`get_state` of this
        physics' grid and batch: every array of its shape and finite, the counts
        non-negative integers, the domain factors within the config's ranges, one grid,
        gas and mechanics per channel and a sound stepper (FluidStepper.check_state)."""
        check_table("state physics", state, ("n_cells", "arrays", "grids", "gases", "mechs", "skipped_solves",
                                             "stepper", "scenes"))
        if state["n_cells"] != self.base_grid.n_cells:
            raise ParameterError(f"state of a {show(state['n_cells'])}-cell simulation does not fit "
                                 f"this {self.base_grid.n_cells}-cell one")
        arrays = check_table("state physics.arrays", state["arrays"], STATE_ARRAYS)
        for name in STATE_ARRAYS:
            ref = getattr(self, name)
            if name == "counts":
                check_counts("state counts", arrays[name], ref.shape)
            else:
                check_array(f"state {name}", arrays[name], ref.shape)
        self._check_factors(np.asarray(arrays["factors"], float))
        for key, cls in (("grids", type(self.base_grid)), ("gases", type(self.config.gas)), ("mechs", Mechanics)):
            items = state[key]
            if not isinstance(items, list) or len(items) != self.batch_size or not all(
                    isinstance(v, cls) for v in items):
                raise ParameterError(f"state {key} must be a list of {self.batch_size} {cls.__name__}, "
                                     f"got {show(items)}")
        check_int("state skipped_solves", state["skipped_solves"], 0, MAX_COUNT)
        st = state["stepper"]
        if not isinstance(st, FluidStepper) or (st.batch_size, st.n_cells) != (self.batch_size,
                                                                               self.base_grid.n_cells):
            raise ParameterError(f"state stepper must be a FluidStepper of {self.batch_size} channels of "
                                 f"{self.base_grid.n_cells} cells, got {show(st)}")
        st.check_state("state stepper")
        if (state["scenes"] is None) != (self.scenes is None) or (
                self.scenes is not None and len(state["scenes"]) != len(self.scenes)):
            raise ParameterError(f"state scenes must be {'None' if self.scenes is None else len(self.scenes)} "
                                 f"(mechanics {self.config.mechanics!r}), got {show(state['scenes'])}")

    def _check_factors(self, f: np.ndarray) -> None:
        """The domain factors (B, 4) within the config's randomize_* ranges (round-off aside)."""
        lo, hi = (np.array([getattr(self.config, f"randomize_{n}")[i] for n in DOMAIN_FACTORS]) for i in (0, 1))
        bad = np.argwhere(~((f >= lo * (1 - 1e-9)) & (f <= hi * (1 + 1e-9))))
        if bad.size:
            c, k = bad[0]
            raise ParameterError(f"state factors[{c}, {k}] ({DOMAIN_FACTORS[k]}) must be in the config's range "
                                 f"[{lo[k]:g}, {hi[k]:g}], got {f[c, k]:g}")


def _copy_stepper(stepper: FluidStepper) -> FluidStepper:
    """A copy of ``stepper`` that advances exactly as the original would, bit for bit."""
    return stepper.copy()
