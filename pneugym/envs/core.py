"""The batched simulation behind every reach environment: a task acting on B actuators.

:class:`ReachCore` is the Gymnasium-free part of an environment, laid out as dm_control's
``Environment.step``: the task turns the commands into inlet conditions and advances the
physics one control period (:meth:`~pneugym.envs.tasks.ReachTask.apply`), then one
compiled post-step (:mod:`pneugym.envs._poststep`) accounts the solver's work and the
inflow, reads out the pose and computes the reward terms and the observation. It owns

* the physics, :class:`~pneugym.envs.physics.PneuPhysics` (fluid stepper, mechanics,
  MuJoCo chains in dynamic mode),
* the task, a :class:`~pneugym.envs.tasks.ReachTask` (target, actuator, sensors, rewards),
* the frames, :class:`~pneugym.envs.rendering.Frames`.

:mod:`pneugym.envs.reach` (one channel) and :mod:`pneugym.envs.vector` (B channels) wrap
the same object, which is why a vector environment equals B single ones number for number.
"""

from __future__ import annotations

import numpy as np

from pneugym.envs import _poststep
from pneugym.envs.config import PneuConfig
from pneugym.envs.physics import WORK_NAMES, PneuPhysics
from pneugym.envs.rendering import Frames, draw_target, project_to_pixels  # noqa: F401 - re-exported
from pneugym.envs.tasks import INFO_KEYS, SUCCESS_DISTANCE, TASKS, ReachTask
from pneugym.errors import ParameterError, check_array, check_table, show

#: How :meth:`ReachCore.info` reads an ``info`` entry of channel k from its array.
SCALAR, ROW, COUNTERS = "scalar", "row", "counters"


class ReachCore:
    """B reach-task channels advanced together (see the module docstring).

    ``task``: a :class:`~pneugym.envs.tasks.ReachTask` subclass (or its ``name``).
    """

    def __init__(self, config: PneuConfig, task: type[ReachTask] | str, batch_size: int):
        self.config = config
        task_class = TASKS[task] if isinstance(task, str) else task
        self.batch_size = b = int(batch_size)
        self.task = task_class(config, b)
        self.physics = PneuPhysics(config, b)
        self.frames = Frames(config, self.physics, self.task)
        self._all_active = np.ones(b, bool)
        self._arrays = self._bundle()
        self._info_fields = self._make_info_fields()

    def _bundle(self) -> _poststep.PostStepArrays:
        """The post-step's arrays (all written in place only, so bundled once)."""
        cfg, ph, t = self.config, self.physics, self.task
        g = ph.base_grid
        params = np.zeros(7)
        params[[_poststep.DT, _poststep.LENGTH, _poststep.P_MAX, _poststep.LINK_LENGTH,
                _poststep.DISTANCE_WEIGHT, _poststep.GAS_WEIGHT, _poststep.SENSORS]] = (
            cfg.control_period_s, cfg.length_m, cfg.p_max_pa, ph.base_mech.link_length_m,
            cfg.distance_weight, cfg.gas_weight, t.sensors)
        return _poststep.bundle(
            counts=ph.counts, channel=ph.channel, bladder_p=ph.bladder_p, tip=ph.tip,
            probe_cells=np.stack([g.probe_left, g.probe_right]).astype(np.int64),
            probe_weight=np.array(g.probe_weight, dtype=float),
            task_channel=t.channel, target=t.target,
            obs=np.zeros((self.batch_size, t.post_step_size), np.float32),
            bounds=np.stack(t.post_step_bounds).astype(float), params=params)

    def _make_info_fields(self) -> tuple:
        """(key, array, how to read it) for each of :data:`~pneugym.envs.tasks.INFO_KEYS`."""
        ph, t = self.physics, self.task
        source = {
            "time_s": (ph.elapsed, SCALAR), "tip_m": (ph.tip[:, :2], ROW),
            "tip_heading_rad": (ph.tip[:, 2], SCALAR), "target_m": (t.target, ROW),
            "target_pressure_pa": (t.target_pressure, SCALAR), "distance": (t.distance, SCALAR),
            "inlet_pressure_pa": (t.inlet, SCALAR), "end_pressure_pa": (t.end, SCALAR),
            "bladder_pressure_pa": (ph.bladder_p, ROW), "gas_mass_pa_m3": (ph.gas, SCALAR),
            "target_gas_mass_pa_m3": (t.mass_target, SCALAR), "domain_factors": (ph.factors, ROW),
            "fluid_work": (ph.work, COUNTERS)}
        return tuple((key, *source[key]) for key in INFO_KEYS)

    # -- the episode --------------------------------------------------------------------------
    def reset(self, channels, rngs) -> None:
        """Start new episodes in ``channels`` (index array), drawing from ``rngs`` (one each)
        (see :meth:`~pneugym.envs.tasks.ReachTask.initialize_episode`)."""
        idx = np.atleast_1d(np.asarray(channels, dtype=int))
        self.task.initialize_episode(self.physics, idx, rngs)
        at_rest = np.zeros(self.batch_size, bool)
        at_rest[idx] = True
        self._post_step(at_rest, bool(at_rest.all()), account=False, advance_chain=False)

    def step(self, commands: np.ndarray, active: np.ndarray | None = None):
        """Advance every active channel by one control period; returns the reward terms
        (B,), (B,) (arrays the next step overwrites).

        ``commands`` come from ``task.check_action``. Inactive channels (just reset by the
        vector environment) keep their resting inlet, so the solver leaves them alone.
        """
        every = active is None or bool(active.all())
        if every:
            active = self._all_active
        self.task.apply(self.physics, commands, None if every else active)
        self._post_step(active, every, account=True, advance_chain=True)
        return self.task.reward_distance, self.task.reward_gas

    def _post_step(self, active, every: bool, account: bool, advance_chain: bool) -> None:
        ph = self.physics
        readout = every and ph.compiled_pose  # else the pose is read out here, in Python
        if not readout:
            ph.update_pose(active, advance_chain, every)
        st = ph.stepper
        if not _poststep.post_step(self._arrays, st.p, st.counters, st.inflow,
                                   self.task.inlet_sensor(st), st.end_pressure(), active,
                                   account, readout) or not self.task.finish_observation(
                                       self._arrays, ph, active, account):
            raise FloatingPointError(f"non-finite observation (tip {ph.tip}, bladder pressures "
                                     f"{ph.bladder_p}): the fluid state is corrupt")

    # -- state --------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """A snapshot of the whole simulation, to restore bit for bit with :meth:`set_state`:
        the fluid stepper (cell gas and pressures, time, integrator memory, counters, inlet
        settings), the episode's draws (targets, domain factors, per-channel grids, gases
        and mechanics), the read-outs and, in dynamic mode, each MuJoCo chain's state.
        A plain dict of numpy arrays and frozen objects (copyable, picklable)."""
        return {"task": self.task.name, "batch_size": self.batch_size, "observation": self._layout(),
                "physics": self.physics.get_state(), "task_state": self.task.get_state(),
                "obs": self._arrays.obs.copy(), "rewards": (self.task.reward_distance.copy(),
                                                            self.task.reward_gas.copy())}

    def _layout(self) -> dict:
        """What decides the shape of the state: the observation mode and frames."""
        cfg = self.config
        return {"observation": cfg.observation, "frame_stack": cfg.frame_stack,
                "observation_size": self.task.observation_size}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` of a core of the same task, batch size, grid and
        observation, after checking every field (ParameterError naming it)."""
        want = (self.task.name, self.batch_size)
        try:
            got = (state["task"], state["batch_size"])
        except (TypeError, KeyError):
            raise ParameterError("state must be a dict made by get_state()") from None
        if got != want:
            raise ParameterError(f"state of a (task, batch) = {got} simulation does not fit "
                                 f"this {want} one")
        check_table("state core", state, ("task", "batch_size", "observation", "physics", "task_state", "obs",
                                          "rewards"))
        if state["observation"] != self._layout():
            raise ParameterError(f"state of an env with observation {show(state['observation'])} does not fit "
                                 f"this one's {self._layout()}")
        self.physics.check_state(state["physics"])
        self.task.check_state(state["task_state"])
        b = self.batch_size
        obs = check_array("state obs", state["obs"], self._arrays.obs.shape)
        rewards = state["rewards"]
        if not isinstance(rewards, (tuple, list)) or len(rewards) != 2:
            raise ParameterError(f"state rewards must be (distance, gas) reward arrays, got {show(rewards)}")
        rewards = [check_array(f"state rewards[{i}]", r, (b,)) for i, r in enumerate(rewards)]
        self.physics.restore(state["physics"])
        self.task.restore(state["task_state"])
        np.copyto(self._arrays.obs, obs)
        np.copyto(self.task.reward_distance, rewards[0])
        np.copyto(self.task.reward_gas, rewards[1])

    # -- read-outs ----------------------------------------------------------------------------
    def observations(self) -> np.ndarray:
        """(B, size) float32 observations (layout in the environments' docstrings)."""
        return self.task.observation_array(self._arrays).copy()

    def observation(self, k: int) -> np.ndarray:
        """Channel ``k``'s observation, (size,) float32."""
        return self.task.observation_array(self._arrays)[k].copy()

    def observation_bounds(self):
        """(low, high) float32 bounds of one observation (see the environments' docstrings)."""
        return self.task.bounds[0].copy(), self.task.bounds[1].copy()

    def info(self, k: int) -> dict:
        """The per-channel ``info`` (reset and step; the step adds the reward terms)."""
        out = {}
        for key, values, how in self._info_fields:
            if how is SCALAR:  # (ndarray.item: a Python float without a numpy scalar)
                out[key] = values.item(k)
            elif how is ROW:
                out[key] = values[k].copy()
            else:
                out[key] = dict(zip(WORK_NAMES, values[k].tolist()))
        out["is_success"] = bool(self.task.distance[k] < SUCCESS_DISTANCE)
        return out

    def infos(self) -> dict:
        """The batched ``info``: every key of :meth:`info` as an array over channels."""
        out = {}
        for key, values, how in self._info_fields:
            if how is COUNTERS:
                out[key] = {name: values[:, j].copy() for j, name in enumerate(WORK_NAMES)}
            else:
                out[key] = values.copy()
        out["is_success"] = self.task.distance < SUCCESS_DISTANCE
        return out

    def distance(self) -> np.ndarray:
        """Tip-to-target distance in actuator lengths, (B,)."""
        return self.task.distance.copy()

    def inlet_pressure(self) -> np.ndarray:
        """(B,) what the task's inlet sensor reads now, Pa."""
        return np.array(self.task.inlet_sensor(self.physics.stepper), copy=True)

    def end_pressure(self) -> np.ndarray:
        return self.physics.end_pressure()

    def observation_size(self) -> int:
        return self.task.observation_size

    # -- the physics and the episode by name (what the tests, benchmarks and tools read) ---
    stepper = property(lambda self: self.physics.stepper, doc="The batched FluidStepper.")
    n_bladders = property(lambda self: self.physics.n_bladders)
    grids = property(lambda self: self.physics.grids, doc="Each channel's grid.")
    gases = property(lambda self: self.physics.gases, doc="Each channel's gas.")
    mechs = property(lambda self: self.physics.mechs, doc="Each channel's Mechanics.")
    scenes = property(lambda self: self.physics.scenes, doc="Dynamic mode: the MuJoCo chains.")
    skipped_solves = property(lambda self: self.physics.skipped_solves,
                              doc="advance calls skipped because all gas was at rest")
    _base_grid = property(lambda self: self.physics.base_grid)
    mass_rest = property(lambda self: self.physics.mass_rest, doc="(B,) gas at 0 Pa, Pa m^3.")
    mass_full = property(lambda self: self.physics.mass_full, doc="(B,) gas at p_max, Pa m^3.")
    bladder_p = property(lambda self: self.physics.bladder_p, doc="(B, N) bladder pressures, Pa.")
    tip = property(lambda self: self.physics.tip, doc="(B, 3) tip x, y (m), heading (rad).")
    elapsed = property(lambda self: self.physics.elapsed, doc="(B,) episode time, s.")
    target = property(lambda self: self.task.target, doc="(B, 2) target x, y, m.")
    target_pressure = property(lambda self: self.task.target_pressure)

    # -- frames -------------------------------------------------------------------------------
    def scene_for(self, k: int):
        """The MuJoCo chain showing channel ``k`` (see :class:`~pneugym.envs.rendering.Frames`)."""
        return self.frames.scene_for(k)

    def render(self, k: int) -> np.ndarray:
        """uint8 (H, W, 3) frame of channel ``k``: links coloured by pressure, target marked."""
        return self.frames.render(k)

    @property
    def has_renderer(self) -> bool:
        return self.frames.has_renderer

    @property
    def _view(self):
        return self.frames.view

    def close(self) -> None:
        self.frames.close()
