"""The reach tasks: what an action does, what is sensed, what is rewarded.

A task (as in dm_control's ``suite``) acts on a :class:`~pneugym.envs.physics.PneuPhysics`
before the physics steps and reads it after: :class:`ReachTask` holds what every reach task
shares -- the episode's target (the steady tip of a uniform pressure), the reward terms, the
observation layout and the ``info`` keys (:data:`INFO_KEYS`) -- and a subclass adds its
actuator: its ``action_space``, :meth:`~ReachTask.check_action`, the command -> inlet
boundary condition of :meth:`~ReachTask.apply` and its inlet sensor. :class:`BendTask` is
a pressure regulator, :class:`ValveTask` a three-way valve. The single and the vector
environments take the task class (``task_class``); adding a task adds a class.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from numba import njit

from pneugym.envs import physics as ph
from pneugym.envs.config import PneuConfig, sample_domain
from pneugym.errors import ParameterError, check_array, check_table
from pneugym.fluid import valve
from pneugym.fluid.valve import set_valves

#: Most ramps per control period used to follow the regulator lag (see BendTask).
MAX_REGULATOR_RAMPS = 8
#: Bounds of normalised pressures in the observation (they stay in [0, 1] physically).
PRESSURE_OBS_BOUNDS = (-0.5, 1.5)
#: Bounds of tip / target coordinates in actuator lengths (|tip| <= L for a chain of length L).
POSITION_OBS_BOUND = 1.1
#: The ``info`` of every reset and step, in this order (the manual's Info section), then
#: after a step the reward terms :data:`REWARD_KEYS`.
INFO_KEYS = ("time_s", "tip_m", "tip_heading_rad", "target_m", "target_pressure_pa", "distance",
             "inlet_pressure_pa", "end_pressure_pa", "bladder_pressure_pa", "gas_mass_pa_m3",
             "target_gas_mass_pa_m3", "domain_factors", "fluid_work")
REWARD_KEYS = ("reward_distance", "reward_gas")
#: The success band: ``info["is_success"]`` while the tip is within this distance of the
#: target, in actuator lengths (the band of the training runs' settling time).
SUCCESS_DISTANCE = 0.02
#: The per-channel scalars of a task, the rows of its ``channel`` array (each attribute of
#: that name is its row): in one array, the compiled post-step takes them as one.
CHANNEL_ROWS = ("target_pressure", "mass_target", "distance", "inlet", "end", "reward_distance",
                "reward_gas")
TARGET_PRESSURE, MASS_TARGET, DISTANCE, INLET, END, REWARD_DISTANCE, REWARD_GAS = range(7)
#: The compiled post-step's ``SENSORS`` for each ``observation`` it writes itself.
POST_STEP_SENSORS = {"none": 0, "end": 1, "all": 2}
#: Bound of the inlet-flow observation ("supply"), in actuator fills (M(p_max) - M(0)) per
#: control period: one period cannot move much more than one fill (0 to p_max).
FLOW_OBS_BOUND_FILLS = 1.5
#: The task's per-channel arrays that :meth:`ReachTask.get_state` snapshots.
STATE_ARRAYS = ("channel", "target")


class ReachTask:
    """Reach a target with the tip of B actuators (the shared part; see the module docstring).

    Per-channel arrays (B leading), written in place only: ``target_pressure`` (u * p_max,
    Pa), ``target`` (x, y, m), ``mass_target`` (gas at the target's uniform pressure,
    Pa m^3), ``distance`` (tip to target, in lengths L), ``inlet`` and ``end`` (the inlet
    sensor and the far-end pressure, Pa), ``reward_distance``, ``reward_gas`` (of the last
    step); the (B,) ones are the rows of one array, ``channel`` (:data:`CHANNEL_ROWS`).
    """

    #: The name in ``get_state`` and in the scripted policies' gain tables.
    name = ""
    #: The ``observation`` settings the task accepts: "tip" (positions only, no pressure
    #: sensor) and "supply" (the inlet sensor and the inlet flow) are built here from the
    #: compiled post-step's "none" frame (see :meth:`finish_observation`).
    observation_sets = ("none", "end", "all", "tip", "supply")
    #: Whether the task stacks observations (``frame_stack`` > 1).
    stacks_frames = True

    def __init__(self, config: PneuConfig, batch_size: int):
        self.config = config
        b, n = int(batch_size), config.n_bladders
        self.channel = np.zeros((len(CHANNEL_ROWS), b))
        for row, name in enumerate(CHANNEL_ROWS):
            setattr(self, name, self.channel[row])
        self.target = np.zeros((b, 2))
        if config.observation not in self.observation_sets:
            raise ParameterError(f"observation must be one of {', '.join(self.observation_sets)} "
                                 f"for this task, got {config.observation!r}")
        if config.frame_stack != 1 and not self.stacks_frames:
            raise ParameterError(f"frame_stack must be 1 for this task (use Gymnasium's "
                                 f"FrameStackObservation), got {config.frame_stack}")
        # the compiled post-step's sensors: 0 none, 1 end, 2 all (others: the task's own)
        self.sensors = POST_STEP_SENSORS.get(config.observation, 0)
        self.observation_size = 6 + (0, 1, n)[self.sensors]
        # The heading bound of the observation: the largest bend the pressures can make.
        c_hi = config.largest_compliance()
        self.heading_bound = max(math.pi, 1.5 * n * c_hi * config.p_max_pa * PRESSURE_OBS_BOUNDS[1])
        self.bounds = self._make_bounds()
        # what the compiled post-step writes; a task with its own observation (a subclass)
        # keeps these and replaces observation_size and bounds with its own
        self.post_step_size, self.post_step_bounds = self.observation_size, self.bounds
        self._frames_setup(config, b)

    def _frames_setup(self, config: PneuConfig, b: int) -> None:
        """The framed observation ("tip", "supply" or ``frame_stack`` > 1): frames cut or
        extended from the post-step's, the last ``frame_stack`` of them, oldest first."""
        mode, k = config.observation, config.frame_stack
        self.framed = mode in ("tip", "supply") or k > 1
        if not self.framed:
            return
        low, high = (np.asarray(x, float) for x in self.post_step_bounds)
        if mode == "tip":  # tip and target only
            low, high = low[:5], high[:5]
        elif mode == "supply":  # + the inlet flow, in actuator fills per second
            flow = FLOW_OBS_BOUND_FILLS / config.control_period_s
            low, high = np.append(low, -flow), np.append(high, flow)
        self.frame_size = low.size
        self.frame_bounds = np.stack([low, high])
        self.observation_size = k * low.size
        self.bounds = (np.tile(low, k).astype(np.float32), np.tile(high, k).astype(np.float32))
        self.stack = np.zeros((b, self.observation_size), np.float32)

    # -- the actuator (a subclass's) ------------------------------------------------------
    def action_space(self) -> spaces.Space:  # pragma: no cover - overridden
        """The space of one channel's action."""
        raise NotImplementedError

    def check_action(self, actions, batch: int | None):  # pragma: no cover - overridden
        """Actions (one, ``batch=None``, or B) -> the task's command array; ParameterError
        naming the action if it is not one."""
        raise NotImplementedError

    def initial_inlet(self, stepper, channels) -> None:  # pragma: no cover - overridden
        """The inlet condition of a channel at rest, set at reset."""
        raise NotImplementedError

    def apply(self, physics, commands: np.ndarray, active) -> None:  # pragma: no cover
        """Set the inlets from ``commands`` and advance ``physics`` one control period
        (``active`` None: every channel; else the others keep a resting inlet)."""
        raise NotImplementedError

    def inlet_sensor(self, stepper) -> np.ndarray:  # pragma: no cover - overridden
        """(B,) observation 5 in Pa: what the task's inlet sensor reads (a view is fine)."""
        raise NotImplementedError

    # -- the observation (a subclass with its own observation overrides these) -------------
    def finish_observation(self, arrays, physics, active, stepped: bool) -> bool:
        """After the compiled post-step (``arrays``, a PostStepArrays): build the task's own
        observation of the ``active`` channels; False if an entry is not finite. A framed
        observation shifts the stack by one frame after a step (``stepped``) and puts the
        new frame last; after a reset every frame is the new one."""
        if not self.framed:
            return True
        rows = np.flatnonzero(active)
        frame = arrays.obs[rows].astype(float)
        if self.config.observation == "tip":
            frame = frame[:, :5]
        elif self.config.observation == "supply":
            ch = arrays.channel
            fill = self.config.control_period_s * (ch[ph.MASS_FULL, rows] - ch[ph.MASS_REST, rows])
            frame = np.concatenate([frame, (ch[ph.LAST_INFLOW, rows] / fill)[:, None]], axis=1)
        if not np.isfinite(frame).all():
            return False
        frame = np.clip(frame, self.frame_bounds[0], self.frame_bounds[1]).astype(np.float32)
        size, stack = self.frame_size, self.stack
        if stepped:
            stack[rows, :-size] = stack[rows, size:]
            stack[rows, -size:] = frame
        else:
            stack[rows] = np.tile(frame, self.config.frame_stack)
        return True

    def observation_array(self, arrays) -> np.ndarray:
        """(B, observation_size) float32: the live observation (the caller copies it)."""
        return self.stack if self.framed else arrays.obs

    # -- the episode ----------------------------------------------------------------------
    def initialize_episode(self, physics, idx, rngs) -> None:
        """Draw the episodes of channels ``idx`` from ``rngs`` (one each) and start them.

        Per channel: u ~ U(target_pressure_range) first, then the domain factors (only if
        the config randomises), so a seed gives the same target pressure with or without
        randomisation. The target is the steady tip of the uniform pressure u * p_max.
        """
        cfg = self.config
        lo, hi = cfg.target_pressure_range
        for k, rng in zip(idx, rngs):
            u = float(rng.uniform(lo, hi))
            physics.set_domain(k, sample_domain(cfg, rng))
            self.target_pressure[k] = u * cfg.p_max_pa
            tx, ty, _ = physics.mechs[k].steady_tip(self.target_pressure[k])
            self.target[k] = (tx, ty)
            self.mass_target[k] = physics.uniform_mass(k, self.target_pressure[k])
        physics.restart(idx)
        self.initial_inlet(physics.stepper, idx)

    def _make_bounds(self):
        """(low, high) float32 bounds of one observation (see the environments' manual)."""
        size = self.observation_size
        high = np.full(size, PRESSURE_OBS_BOUNDS[1])
        low = np.full(size, PRESSURE_OBS_BOUNDS[0])
        low[[0, 1, 3, 4]], high[[0, 1, 3, 4]] = -POSITION_OBS_BOUND, POSITION_OBS_BOUND
        low[2], high[2] = -self.heading_bound, self.heading_bound
        low, high = low.astype(np.float32), high.astype(np.float32)
        if not (np.isfinite(low).all() and np.isfinite(high).all()):  # the config bounds c and p_max
            raise AssertionError(f"non-finite observation bounds {low}, {high}")  # pragma: no cover
        return low, high

    def get_state(self) -> dict:
        names = STATE_ARRAYS + (("stack",) if self.framed else ())
        return {name: getattr(self, name).copy() for name in names}

    def set_state(self, state: dict) -> None:
        self.check_state(state)
        self.restore(state)

    def restore(self, state: dict) -> None:
        """Restore a state that :meth:`check_state` passed."""
        for name in self._state_names():
            np.copyto(getattr(self, name), state[name])

    def _state_names(self) -> tuple:
        return STATE_ARRAYS + (("stack",) if self.framed else ())

    def check_state(self, state: dict) -> None:
        """ParameterError naming the field unless ``state`` holds this task's arrays, each
        of its shape and finite, the targets within the observation's position bound (m)."""
        names = self._state_names()
        check_table("state task_state", state, names)
        for name in names:
            check_array(f"state {name}", state[name], getattr(self, name).shape)
        check_array("state target", state["target"], self.target.shape, -POSITION_OBS_BOUND, POSITION_OBS_BOUND,
                    unit="m")


class BendTask(ReachTask):
    """BendReach: a pressure regulator sets the inlet pressure, the far end is sealed.

    Action a in [-1, 1] -> command p_cmd = (a + 1) / 2 * p_max (Pa gauge). With
    ``regulator_lag_s`` tau = 0 the inlet holds p_cmd over the control period (zero-order
    hold). With tau > 0 the regulator output follows dp/dt = (p_cmd - p) / tau exactly at
    the ends of n = min(8, ceil(dt / tau)) equal sub-intervals, and linearly (the stepper's
    ``inlet_pressure_end`` ramp) within each. Its sensor is the regulator output.
    """

    name = "bend"

    def action_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def check_action(self, actions, batch: int | None) -> np.ndarray:
        """(B,) pressure commands (Pa) of checked actions (clipped to [-1, 1])."""
        return _regulator_commands(check_box_actions(actions, batch), 0.5 * self.config.p_max_pa)

    def initial_inlet(self, stepper, channels) -> None:
        stepper.set_inlet("pressure", pressure=0.0, channels=channels)

    def inlet_sensor(self, stepper) -> np.ndarray:
        return stepper.in_p  # the regulator output at the inlet face

    def apply(self, physics, p_cmd: np.ndarray, active) -> None:
        st, dt, tau = physics.stepper, self.config.control_period_s, self.config.regulator_lag_s
        every = active is None
        if not every:
            p_cmd = np.where(active, p_cmd, st.in_p)  # resetting channels keep their inlet
        if tau == 0.0:
            if every:
                st.set_inlet("pressure", pressure=p_cmd)
            else:
                st.set_inlet("pressure", pressure=p_cmd[active], channels=np.flatnonzero(active))
            physics.advance(dt)
            return
        n = min(MAX_REGULATOR_RAMPS, max(1, math.ceil(dt / tau - 1e-9)))
        h = dt / n
        decay = math.exp(-h / tau)
        for _ in range(n):
            physics.advance(h, p_cmd + (physics.stepper.in_p - p_cmd) * decay)


class ValveTask(ReachTask):
    """ValveReach: a three-way valve at the inlet, the far end is sealed.

    0 = supply (valve open to a reservoir at p_max through the conductance G), 1 = hold
    (inlet sealed), 2 = vent (valve open to the atmosphere, 0 Pa gauge, through G). Its
    sensor is a port sensor in the inlet's first cell.
    """

    name = "valve"
    SUPPLY, HOLD, VENT = valve.SUPPLY, valve.HOLD, valve.VENT  # the fluid layer's valve positions

    def __init__(self, config: PneuConfig, batch_size: int):
        if config.regulator_lag_s != 0.0:
            raise ParameterError("regulator_lag_s applies to BendReach only (ValveReach has a "
                                 f"valve, not a regulator); got {config.regulator_lag_s:g} s")
        super().__init__(config, batch_size)

    def action_space(self) -> spaces.Discrete:
        return spaces.Discrete(3)

    def check_action(self, actions, batch: int | None) -> np.ndarray:
        """(B,) int64 valve settings of checked actions."""
        return check_discrete_actions(actions, batch)

    def initial_inlet(self, stepper, channels) -> None:
        stepper.set_inlet("sealed", channels=channels)

    def inlet_sensor(self, stepper) -> np.ndarray:
        return stepper.p[:, 0]

    def apply(self, physics, actions: np.ndarray, active) -> None:
        st, cfg = physics.stepper, self.config
        act = actions if active is None else np.where(active, actions, self.HOLD)
        set_valves(st, act, cfg.p_max_pa, cfg.valve_conductance_m3)
        physics.advance(cfg.control_period_s)


#: The tasks by name (``get_state`` records the name).
TASKS = {cls.name: cls for cls in (BendTask, ValveTask)}


# -- action checks ------------------------------------------------------------------------------
def check_box_actions(actions, batch: int | None) -> np.ndarray:
    """BendReach actions -> float (B, 1); ValueError naming the action if not finite.

    ``batch=None`` checks one action (shape (1,) or a scalar). Values outside [-1, 1] are
    allowed here and clipped by the task.
    """
    if (batch is None and type(actions) is np.ndarray and actions.shape == (1,)
            and actions.dtype.kind == "f" and math.isfinite(actions[0])):
        return actions.astype(float).reshape(1, 1)  # the common case, e.g. Box.sample()
    want = (1,) if batch is None else (batch, 1)
    try:
        a = np.asarray(actions, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"action must be numbers of shape {want}, got {actions!r}") from None
    if batch is None and a.shape == ():
        a = a.reshape(1)
    if a.shape != want:
        raise ParameterError(f"action must have shape {want}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"action must be finite, got {actions!r}")
    return a.reshape(-1, 1)


_INTEGER_TYPES = (int, np.int64, np.int32)


def check_discrete_actions(actions, batch: int | None, n: int = 3) -> np.ndarray:
    """ValveReach actions -> int (B,); ValueError naming the action unless each is an
    integer 0..n-1 (Python or numpy integers; floats such as 1.0 or array([1.]) are refused,
    as ``Discrete.contains`` refuses them)."""
    if batch is None and type(actions) in _INTEGER_TYPES and 0 <= actions < n:
        return np.array([actions], dtype=np.int64)  # the common case, e.g. Discrete.sample()
    want = () if batch is None else (batch,)
    a = np.asarray(actions)
    if batch is None and a.shape == (1,):
        a = a.reshape(())
    where = '' if batch is None else f' for each of {batch} environments'
    if a.shape != want or a.dtype.kind not in "iu":
        kind = f" (got dtype {a.dtype})" if a.shape == want and a.dtype.kind == "f" else ""
        raise ParameterError(f"action must be an integer in 0..{n - 1}{where}, got {actions!r}{kind}")
    if not np.all((a >= 0) & (a < n)):
        raise ParameterError(f"action must be an integer in 0..{n - 1}{where}, got {actions!r}")
    return a.astype(np.int64).reshape(-1)


@njit(cache=True)
def _regulator_commands(actions, half_p_max):
    """(B, 1) actions in [-1, 1] (clipped) -> (B,) regulator commands (a + 1) p_max / 2, Pa."""
    out = np.empty(actions.shape[0])
    for b in range(actions.shape[0]):
        out[b] = (min(max(actions[b, 0], -1.0), 1.0) + 1.0) * half_p_max
    return out
