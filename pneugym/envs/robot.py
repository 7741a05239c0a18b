"""``PneuGym/Robot-v0``: your own pneumatic network and MJCF as a Gymnasium environment.

A robot file (:mod:`pneugym.envs.robot_file`, docs/robot.md) names a network file, the
components the agent drives, the sensors it reads, the actuators that bend which joints
(of your MJCF, or of the built-in chain) and the task. :class:`RobotCore` is the batched
simulation: B copies of the network in one
:class:`~pneugym.network.BatchedNetworkStepper` (each copy takes its own adaptive steps,
so a copy gives bit for bit what a one-copy env gives), the joints posed by Eq. 19 with
MuJoCo's kinematics. :class:`RobotEnv` and :class:`RobotVectorEnv` wrap it with the
Gymnasium semantics of the other tasks (they reuse
:class:`~pneugym.envs.reach.PneuReachEnv`'s and
:class:`~pneugym.envs.vector.PneuReachVectorEnv`'s reset, render and state code).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from gymnasium import spaces, utils

from pneugym.chain.builder import ChainConfig, build_spec
from pneugym.chain.coupling import JointCoupling, load_spec
from pneugym.chain.render import LazyRenderer
from pneugym.envs.reach import PneuReachEnv
from pneugym.envs.rendering import check_render_mode
from pneugym.envs.robot_file import DEFAULT_ROBOT, RANDOM_SPECIAL, Robot, load_robot, scaled_network
from pneugym.envs.vector import PneuReachVectorEnv
from pneugym.errors import ParameterError, check_array, check_counts, check_int, check_table, show
from pneugym.network import FlowSensor, PressureSensor, PressureSource, Regulator, Tank, network_to_dict
from pneugym.network.batched import BatchedNetworkStepper

#: Observation bounds (after scaling; values are clipped to them).
PRESSURE_BOUNDS = (-1.5, 2.0)
POSITION_BOUND = 10.0
FLOW_BOUND = 10.0
#: The keys of every reset and step ``info`` (then, after a step, the reward terms).
ROBOT_INFO_KEYS = ("time_s", "site_m", "target_m", "distance_m", "sensors", "bladder_pressure_pa",
                   "gas_drawn_pa_m3", "domain_factors", "is_success")
ROBOT_REWARD_KEYS = ("reward_distance", "reward_gas")
#: The name of the target marker added to the model (a mocap body with a sphere of radius
#: tolerance_m, which collides with nothing).
TARGET_SITE = "pneugym_target"
_TARGET_RGBA = (0.86, 0.12, 0.12, 0.5)


class RobotActions:
    """The action space of the drives and the decoding of actions (see the manual).

    All drives discrete (valves, pressures with ``levels``): ``Discrete(n)`` for one,
    ``MultiDiscrete`` for several. Any continuous drive: ``Box(-1, 1, (D,))`` for all, a
    discrete drive's entry split into n equal bins. :meth:`check_action` gives a (B, D)
    float array: a valve's position index, a pressure drive's set pressure (Pa gauge).
    """

    def __init__(self, drives):
        self.drives = tuple(drives)
        self.n_drives = len(self.drives)
        self.discrete = all(d.discrete for d in self.drives)
        self.nvec = np.array([d.n if d.discrete else 0 for d in self.drives], dtype=np.int64)
        self.low = np.array([d.low_pa for d in self.drives])
        self.high = np.array([d.high_pa for d in self.drives])
        self.is_valve = np.array([d.kind == "valve" for d in self.drives])
        self.has_levels = np.array([d.kind == "pressure" and d.levels is not None for d in self.drives])

    def action_space(self) -> spaces.Space:
        if self.discrete:
            if self.n_drives == 1:
                return spaces.Discrete(int(self.nvec[0]))
            return spaces.MultiDiscrete(self.nvec)
        return spaces.Box(-1.0, 1.0, shape=(self.n_drives,), dtype=np.float32)

    def _integers(self, actions, want):
        if isinstance(actions, (bool, np.bool_)):
            raise ParameterError(f"action must be integers of shape {want}, got {actions!r}")
        arr = np.asarray(actions)
        if arr.dtype.kind not in "iu" or arr.shape != want:
            raise ParameterError(f"action must be integers of shape {want} (a {self.action_space()}), got "
                                 f"{show(actions)}")
        return arr.astype(np.int64)

    def check_action(self, actions, batch: int | None) -> np.ndarray:
        d = self.n_drives
        if self.discrete:
            if d == 1:
                idx = self._integers(actions, () if batch is None else (batch,)).reshape(-1, 1)
            else:
                idx = self._integers(actions, (d,) if batch is None else (batch, d)).reshape(-1, d)
            bad = (idx < 0) | (idx >= self.nvec)
            if bad.any():
                r, c = np.argwhere(bad)[0]
                raise ParameterError(f"action for drive {c} ({self.drives[c].component}) must be in "
                                     f"[0, {self.nvec[c] - 1}], got {idx[r, c]}")
            return self._values(idx.astype(float), np.ones(d, bool))
        want = (d,) if batch is None else (batch, d)
        try:
            a = np.asarray(actions, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"action must be numbers of shape {want}, got {show(actions)}") from None
        if a.shape != want:
            raise ParameterError(f"action must have shape {want}, got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ParameterError(f"action must be finite, got {show(actions)}")
        u = (np.clip(a.reshape(-1, d), -1.0, 1.0) + 1.0) * 0.5     # in [0, 1]
        binned = self.nvec > 0
        idx = np.minimum(np.floor(u * np.maximum(self.nvec, 1)), np.maximum(self.nvec - 1, 0))
        return self._values(np.where(binned, idx, u), binned)

    def _values(self, x, indexed) -> np.ndarray:
        """Position indices (valves) and set pressures (Pa) from indices or fractions ``x``."""
        levels = np.maximum(self.nvec - 1, 1)
        frac = np.where(indexed, x / levels, x)
        pressure = self.low + frac * (self.high - self.low)
        return np.where(self.is_valve, x, pressure)

    def normalized(self, values) -> np.ndarray:
        """(B, D) values in [0, 1]: index / (n - 1) of a valve, (p - low) / (high - low)."""
        levels = np.maximum(self.nvec - 1, 1)
        frac = (values - self.low) / np.where(self.is_valve, 1.0, self.high - self.low)
        return np.clip(np.where(self.is_valve, values / levels, frac), 0.0, 1.0)


class _Frames(LazyRenderer):
    """A lazy offscreen renderer that also takes MuJoCo's free camera (``camera=None``)."""

    def render(self, data, width: int, height: int, camera):
        if camera is not None:
            return super().render(data, width, height, camera)
        renderer = self._ensure(width, height)
        renderer.update_scene(data, camera=-1)
        return renderer.render()


class RobotView:
    """The MuJoCo model of a robot: your MJCF (or the built-in chain) with the coupled
    joints and a target marker; its ``model``/``data`` show the copy last asked for."""

    def __init__(self, robot: Robot):
        self.robot = robot
        acts = robot.actuators
        if robot.mjcf is None:
            a = acts[0]
            spec = build_spec(ChainConfig(n_links=a.n_bladders, link_length_m=a.length_m / a.n_bladders))
            self.origin = np.asarray(spec.body("base").pos, dtype=float).copy()
        else:
            spec = load_spec(robot.mjcf)
            self.origin = np.zeros(3)
            joints = {j.name for j in spec.joints}
            for k, a in enumerate(acts):
                for name in a.joints:
                    if name not in joints:
                        raise ParameterError(f"{robot.source}: actuators[{k}].joints: {robot.mjcf.name} has no joint "
                                             f"{name!r} (its joints: {', '.join(sorted(n for n in joints if n))})")
        sites = {s.name for s in spec.sites}
        if robot.site not in sites:
            raise ParameterError(f"{robot.source}: task.site: the model has no site {robot.site!r} (its sites: "
                                 f"{', '.join(sorted(n for n in sites if n)) or 'none'})")
        if robot.camera is not None and robot.camera not in {c.name for c in spec.cameras}:
            raise ParameterError(f"{robot.source}: render.camera: the model has no camera {robot.camera!r} (its "
                                 f"cameras: {', '.join(sorted(c.name for c in spec.cameras if c.name)) or 'none'})")
        body = spec.worldbody.add_body(name=TARGET_SITE, mocap=True, pos=list(self.origin))
        body.add_geom(name=TARGET_SITE, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[max(robot.tolerance_m, 1e-4), 0, 0],
                      rgba=list(_TARGET_RGBA), contype=0, conaffinity=0)
        try:
            self.coupling = JointCoupling(spec, {k: list(a.joints) for k, a in enumerate(acts)},
                                          compliance_rad_per_pa={k: a.compliance_rad_per_pa
                                                                 for k, a in enumerate(acts)})
        except ParameterError as exc:
            raise ParameterError(f"{robot.source}: {exc}") from None
        m = self.model = self.coupling.model
        self.data = self.coupling.data
        self._kin = mujoco.MjData(m)
        self._qadr = np.array([m.joint(name).qposadr[0] for a in acts for name in a.joints])
        self._site = m.site(robot.site).id
        self._marker = int(m.body(TARGET_SITE).mocapid[0])
        self._split = np.cumsum([a.n_bladders for a in acts])[:-1]
        self._frames = None

    def angles(self, bladder_p, compliance) -> np.ndarray:
        """Joint angles (rad) of one copy: (sum N,) bladder pressures, (K,) compliances."""
        reps = [a.n_bladders for a in self.robot.actuators]
        return np.repeat(compliance, reps) * bladder_p

    def site_positions(self, bladder_p, compliance) -> np.ndarray:
        """(M, 3) site positions (m, relative to the origin) of M copies' (M, sum N) bladder
        pressures and (M, K) compliances, by MuJoCo's kinematics of the coupled joints."""
        out = np.empty((len(bladder_p), 3))
        d, m = self._kin, self.model
        for k in range(len(bladder_p)):
            d.qpos[self._qadr] = self.angles(bladder_p[k], compliance[k])
            mujoco.mj_kinematics(m, d)
            out[k] = d.site_xpos[self._site] - self.origin
        return out

    def show(self, bladder_p, compliance, target, p_scale) -> "RobotView":
        """Pose ``model``/``data`` at one copy: joints, colours by pressure, the target marker."""
        m, d = self.model, self.data
        d.qpos[self._qadr] = self.angles(bladder_p, compliance)
        d.qvel[:] = 0.0
        d.mocap_pos[self._marker] = np.asarray(target) + self.origin
        self.coupling.set_pressure_colors(list(np.split(bladder_p, self._split)), p_scale)
        mujoco.mj_forward(m, d)
        return self

    def render(self, width, height, camera) -> np.ndarray:
        if self._frames is None:
            self._frames = _Frames(self.model)
        return self._frames.render(self.data, width, height, camera)

    @property
    def has_renderer(self) -> bool:
        return self._frames is not None and self._frames.created

    def close(self) -> None:
        frames, self._frames = self._frames, None
        if frames is not None:
            frames.close()


def _flow_scale(comp, gas, p_scale) -> float:
    """The flow (Pa m^3/s) a flow sensor's reading is divided by: the component's flow from
    p_scale to the atmosphere (a regulator: its max_flow)."""
    if isinstance(comp, Regulator):
        return comp.max_flow
    p_hi, p_lo = p_scale + gas.p_atm, gas.p_atm
    q = comp.path_flow(p_hi, p_lo, gas)[0] if hasattr(comp, "path_flow") else comp.flow(p_hi, p_lo, gas)[0]
    return float(q) if q > 0 else 1.0


class RobotCore:
    """B copies of a robot advanced together (see the module docstring and the manual).

    Arrays (B leading): ``bladder_p`` (B, sum N) Pa, the coupled actuators' bladders in
    file order; ``site`` and ``target`` (B, 3) m; ``distance`` (B,) m; ``sensors`` (B, S)
    every network sensor; ``values`` (B, D) the drives' last positions / set pressures;
    ``gas_drawn`` (B,) Pa m^3 this episode; ``steps`` (B,); ``factors`` (B, R) the
    episode's randomisation factors; ``compliance`` (B, K) rad/Pa; ``target_pressure``
    (B, K) Pa (target kind "pressures").
    """

    def __init__(self, robot: Robot, batch_size: int):
        self.robot = r = robot
        self.batch_size = b = check_int("batch_size", batch_size, 1, 4096)
        self.task = RobotActions(r.drives)
        self.view = RobotView(r)
        net = r.network
        self._plain = network_to_dict(net)
        self._net_keys = [k for k, _, _ in r.randomize if k not in RANDOM_SPECIAL]
        self.sensor_names = [s.name for s in net.of_type(PressureSensor, FlowSensor)]
        self._sources = [c.name for c in net.of_type(PressureSource, Regulator)]
        self._tanks = [c.name for c in net.of_type(Tank)]
        k = len(r.actuators)
        self.n_bladders = sum(a.n_bladders for a in r.actuators)
        self.nominal_compliance = np.array([a.compliance_rad_per_pa for a in r.actuators])
        self.compliance = np.tile(self.nominal_compliance, (b, 1))
        self.factors = np.ones((b, len(r.randomize)))
        self.bladder_p = np.zeros((b, self.n_bladders))
        self.site = np.zeros((b, 3))
        self.target = np.zeros((b, 3))
        self.target_pressure = np.zeros((b, k))
        self.distance = np.zeros(b)
        self.sensors = np.zeros((b, len(self.sensor_names)))
        self.values = np.zeros((b, self.task.n_drives))
        self.gas_drawn = np.zeros(b)
        self.inflow_seen = np.zeros((b, len(self._sources)))
        self.steps = np.zeros(b, dtype=np.int64)
        self.reward_distance = np.zeros(b)
        self.reward_gas = np.zeros(b)
        self.skipped_solves = 0
        self.stepper: BatchedNetworkStepper | None = None
        self._initial_values = self._network_values(net)
        self.rest_site = self.view.site_positions(np.zeros((1, self.n_bladders)), self.compliance[:1])[0]
        # one fill of the whole network from 0 to p_scale (the gas term's unit)
        full = BatchedNetworkStepper(net, batch=1, initial_pressure=r.pressure_scale_pa).total_gas()[0]
        empty = BatchedNetworkStepper(net, batch=1, initial_pressure=0.0).total_gas()[0]
        self.fill = max(full - empty, 1e-30)
        self._observation_setup()

    # -- layout ---------------------------------------------------------------------------
    def _observation_setup(self) -> None:
        r, net = self.robot, self.robot.network
        low, high, self._obs_parts = [], [], []
        scales = []
        for name in r.sensors:
            comp = net.components[name]
            if isinstance(comp, FlowSensor):
                scales.append(_flow_scale(net.components[comp.at], net.gas, r.pressure_scale_pa))
                low.append(-FLOW_BOUND)
                high.append(FLOW_BOUND)
            else:
                scales.append(r.pressure_scale_pa)
                low.append(PRESSURE_BOUNDS[0])
                high.append(PRESSURE_BOUNDS[1])
        self._sensor_index = np.array([self.sensor_names.index(s) for s in r.sensors], dtype=int)
        self._sensor_scale = np.array(scales)
        n = self.n_bladders
        if r.observe_bladders:
            low += [PRESSURE_BOUNDS[0]] * n
            high += [PRESSURE_BOUNDS[1]] * n
        for flag in (r.observe_site, r.observe_target):
            if flag:
                low += [-POSITION_BOUND] * 3
                high += [POSITION_BOUND] * 3
        if r.observe_last_action:
            low += [0.0] * self.task.n_drives
            high += [1.0] * self.task.n_drives
        if r.observe_time:
            low.append(0.0)
            high.append(1.0)
        self.bounds = (np.array(low, np.float32), np.array(high, np.float32))
        self.observation_size = len(low)

    def observation_bounds(self):
        return self.bounds

    def _network_values(self, net) -> np.ndarray:
        """(D,) the drives' values in a network as it is (initial positions, set pressures)."""
        out = []
        for d in self.robot.drives:
            comp = net.components[d.component]
            if d.kind == "valve":
                out.append(float(d.positions.index(comp.position)) if comp.position in d.positions else 0.0)
            else:
                p = comp.pressure_pa if isinstance(comp, PressureSource) else comp.set_pressure_pa
                out.append(float(p))
        return np.array(out)

    # -- the episode ----------------------------------------------------------------------
    def _draw(self, k: int, rng) -> None:
        """Copy k's target parameters, then its randomisation factors, from ``rng``."""
        t = self.robot.target
        if t.kind == "pressures":
            self.target_pressure[k] = rng.uniform(t.low[0], t.high[0], len(self.robot.actuators))
        elif t.kind == "box":
            self.target[k] = rng.uniform(t.low, t.high)
        else:
            r0, r1 = t.radius_m
            radius = math.sqrt(rng.uniform(r0 * r0, r1 * r1))      # uniform over the area
            angle = math.radians(rng.uniform(*t.angle_deg))
            a, b = ("xyz".index(t.plane[0]), "xyz".index(t.plane[1]))
            point = np.array(t.center_m, dtype=float)
            point[a] += radius * math.cos(angle)
            point[b] += radius * math.sin(angle)
            self.target[k] = point
        for j, (_, lo, hi) in enumerate(self.robot.randomize):
            self.factors[k, j] = math.exp(rng.uniform(math.log(lo), math.log(hi)))

    def _episode_networks(self) -> list:
        """Each copy's network with its factors (the file's own network if none is randomised)."""
        keys = [key for key, _, _ in self.robot.randomize]
        nets = []
        for k in range(self.batch_size):
            chosen = [(key, f) for key, f in zip(keys, self.factors[k]) if key in self._net_keys]
            nets.append(scaled_network(self._plain, chosen) if chosen else self.robot.network)
        return nets

    def _episode_compliance(self) -> None:
        self.compliance[:] = self.nominal_compliance
        for j, (key, _, _) in enumerate(self.robot.randomize):
            if key == "compliance":
                self.compliance *= self.factors[:, j:j + 1]

    def reset(self, copies, rngs) -> None:
        """New episodes in every copy (``copies`` must be all of them: the copies share one
        stepper and their episodes start and end together), drawn from ``rngs``."""
        idx = np.atleast_1d(np.asarray(copies, dtype=int))
        if sorted(idx.tolist()) != list(range(self.batch_size)):
            raise ParameterError("RobotCore.reset: every copy resets together (they share one stepper)")
        for k, rng in zip(idx, rngs):
            self._draw(int(k), rng)
        self._episode_compliance()
        if self.robot.target.kind == "pressures":
            rows = np.repeat(self.target_pressure, [a.n_bladders for a in self.robot.actuators], axis=1)
            self.target[:] = self.view.site_positions(rows, self.compliance)
        self.stepper = BatchedNetworkStepper(self._episode_networks(), rtol=self.robot.rtol)
        self.values[:] = self._initial_values
        self.gas_drawn[:] = 0.0
        self.inflow_seen[:] = 0.0
        self.steps[:] = 0
        self.reward_distance[:] = 0.0
        self.reward_gas[:] = 0.0
        self._read_out()

    def _read_out(self) -> None:
        st, r = self.stepper, self.robot
        self.bladder_p[:] = np.concatenate([st.bladder_pressures(a.name) for a in r.actuators], axis=1)
        if self.sensor_names:
            readings = st.read_sensors()
            self.sensors[:] = np.stack([readings[name] for name in self.sensor_names], axis=1)
        self.site[:] = self.view.site_positions(self.bladder_p, self.compliance)
        self.distance[:] = np.linalg.norm(self.site - self.target, axis=1)

    def step(self, values: np.ndarray, active=None):
        """One control period with (B, D) drive values (:meth:`RobotActions.check_action`);
        returns (reward_distance, reward_gas), each (B,)."""
        if active is not None and not np.all(active):
            raise ParameterError("RobotCore.step: every copy steps together (they share one stepper)")
        st, r = self.stepper, self.robot
        for j, d in enumerate(r.drives):
            column = values[:, j]
            if d.kind == "valve":
                st.set_position(d.component, [d.positions[int(i)] for i in column])
            else:
                st.set_pressure(d.component, column)
        tanks_before = self._tank_gas()
        st.advance(r.control_period_s)
        self.values[:] = values
        self.steps += 1
        self._read_out()
        flows = st.source_inflows()
        inflow = (np.stack([flows[name] for name in self._sources], axis=1) if self._sources
                  else np.zeros((self.batch_size, 0)))
        drawn = np.maximum(inflow - self.inflow_seen, 0.0).sum(axis=1)
        drawn += np.maximum(tanks_before - self._tank_gas(), 0.0).sum(axis=1)    # what tanks gave
        self.inflow_seen[:] = inflow
        self.gas_drawn += drawn
        self.reward_distance[:] = -r.distance_weight * self.distance / r.scale_m
        self.reward_gas[:] = -r.gas_weight * drawn / self.fill
        return self.reward_distance.copy(), self.reward_gas.copy()

    def _tank_gas(self) -> np.ndarray:
        """(B, T) the gas each tank's node holds now, Pa m^3."""
        st = self.stepper
        return (np.stack([st.node_gas(name) for name in self._tanks], axis=1) if self._tanks
                else np.zeros((self.batch_size, 0)))

    # -- read-outs ------------------------------------------------------------------------
    def observations(self) -> np.ndarray:
        r = self.robot
        parts = [self.sensors[:, self._sensor_index] / self._sensor_scale]
        if r.observe_bladders:
            parts.append(self.bladder_p / r.pressure_scale_pa)
        if r.observe_site:
            parts.append(self.site / r.scale_m)
        if r.observe_target:
            parts.append(self.target / r.scale_m)
        if r.observe_last_action:
            parts.append(self.task.normalized(self.values))
        if r.observe_time:
            parts.append(np.minimum(self.steps / r.episode_steps, 1.0)[:, None])
        obs = np.concatenate(parts, axis=1).astype(np.float32)
        return np.clip(obs, *self.bounds)

    def observation(self, k: int) -> np.ndarray:
        return self.observations()[k]

    def _bladders_of(self, k: int) -> dict:
        rows = np.split(self.bladder_p[k], np.cumsum([a.n_bladders for a in self.robot.actuators])[:-1])
        return {a.name: row.copy() for a, row in zip(self.robot.actuators, rows)}

    def info(self, k: int) -> dict:
        r = self.robot
        out = {"time_s": float(self.steps[k] * r.control_period_s), "site_m": self.site[k].copy(),
               "target_m": self.target[k].copy(), "distance_m": float(self.distance[k]),
               "sensors": {name: float(v) for name, v in zip(self.sensor_names, self.sensors[k])},
               "bladder_pressure_pa": self._bladders_of(k), "gas_drawn_pa_m3": float(self.gas_drawn[k]),
               "domain_factors": {key: float(f) for (key, _, _), f in zip(r.randomize, self.factors[k])},
               "is_success": bool(self.distance[k] <= r.tolerance_m)}
        if r.target.kind == "pressures":
            out["target_pressure_pa"] = self.target_pressure[k].copy()
        return out

    def infos(self) -> dict:
        r = self.robot
        splits = np.cumsum([a.n_bladders for a in r.actuators])[:-1]
        out = {"time_s": self.steps * r.control_period_s, "site_m": self.site.copy(),
               "target_m": self.target.copy(), "distance_m": self.distance.copy(),
               "sensors": {name: self.sensors[:, j].copy() for j, name in enumerate(self.sensor_names)},
               "bladder_pressure_pa": {a.name: part.copy() for a, part in
                                       zip(r.actuators, np.split(self.bladder_p, splits, axis=1))},
               "gas_drawn_pa_m3": self.gas_drawn.copy(),
               "domain_factors": {key: self.factors[:, j].copy() for j, (key, _, _) in enumerate(r.randomize)},
               "is_success": self.distance <= r.tolerance_m}
        if r.target.kind == "pressures":
            out["target_pressure_pa"] = self.target_pressure.copy()
        return out

    # -- frames ---------------------------------------------------------------------------
    def scene_for(self, k: int) -> RobotView:
        return self.view.show(self.bladder_p[k], self.compliance[k], self.target[k], self.robot.pressure_scale_pa)

    def render(self, k: int) -> np.ndarray:
        r = self.robot
        return self.scene_for(k).render(r.render_width, r.render_height, r.camera)

    @property
    def has_renderer(self) -> bool:
        return self.view.has_renderer

    def close(self) -> None:
        self.view.close()

    # -- state ----------------------------------------------------------------------------
    _ARRAYS = ("bladder_p", "site", "target", "target_pressure", "distance", "sensors", "values", "gas_drawn",
               "inflow_seen", "reward_distance", "reward_gas")

    def get_state(self) -> dict:
        """Everything :meth:`set_state` needs to go on bit for bit (plain data and arrays)."""
        if self.stepper is None:
            raise ParameterError("RobotCore.get_state: reset first")
        out = {name: getattr(self, name).copy() for name in self._ARRAYS}
        out.update(stepper=self.stepper.get_state(), factors=self.factors.copy(), steps=self.steps.copy())
        return out

    def set_state(self, state) -> None:
        """Restore a :meth:`get_state` of a core of the same robot and batch size, after
        checking every field (ParameterError naming it)."""
        names = self._ARRAYS
        check_table("state core", state, (*names, "stepper", "factors", "steps"))
        arrays = {n: check_array(f"state core {n}", state[n], getattr(self, n).shape) for n in names}
        b = self.batch_size
        factors = check_array("state core factors", state["factors"], self.factors.shape, 0.0, low_open=True)
        for j, (key, lo, hi) in enumerate(self.robot.randomize):
            bad = (factors[:, j] < lo * (1 - 1e-12)) | (factors[:, j] > hi * (1 + 1e-12))
            if bad.any():
                raise ParameterError(f"state core factors[{int(np.flatnonzero(bad)[0])}, {j}]: the factor of "
                                     f"{key} must be in [{lo:g}, {hi:g}]")
        steps = check_counts("state core steps", state["steps"], (b,))
        saved = self.factors.copy()
        self.factors[:] = factors
        try:
            stepper = BatchedNetworkStepper(self._episode_networks(), rtol=self.robot.rtol)
            stepper.set_state(state["stepper"])
        except ParameterError:
            self.factors[:] = saved
            raise
        self.stepper = stepper
        self._episode_compliance()
        for n in names:
            getattr(self, n)[:] = arrays[n]
        self.steps[:] = steps


def _robot(robot, overrides) -> Robot:
    return load_robot(robot, **overrides)


class RobotEnv(PneuReachEnv):
    __doc__ = r"""
    ## Description

    Your own pneumatic robot as an environment: a robot file (docs/robot.md) names a
    network file (docs/network.md: supply, regulators, tubes, valves, manifold, actuators,
    sensors), the components the agent drives, the sensors it reads, which actuator bends
    which joints of your MJCF (or of the built-in chain) with what compliance, and the
    task: put a named site on a target drawn at each reset. The network is simulated by
    the lubrication model (:class:`~pneugym.network.BatchedNetworkStepper`, adaptive
    steps at the file's `rtol`); each actuator's bladder n turns its joint n by c p_n
    (Eq. 19; kinematic: the joints take the angles of the pressures at the end of each
    control period). The default robot is the shipped example
    (`robot_arm.toml`: a two-segment arm on its own MJCF).

    ## Action Space

    One entry per `[[drive]]`, in file order:

    | drive                           | choices                                         | entry      |
    |---------------------------------|-------------------------------------------------|------------|
    | `valve32` / `valve22`           | its `positions` (default all, in its order)     | an index   |
    | `pressure_source` / `regulator` | a set pressure in [`low_pa`, `high_pa`], Pa     | continuous |
    | ... with `levels = K`           | K set pressures, evenly spaced from low to high | an index   |

    If every drive has choices (valves, and pressures with `levels`): `Discrete(n)` for one
    drive, `MultiDiscrete([n_1, ...])` for several. If any drive is continuous:
    `Box(-1, 1, (D,), float32)` for all of them -- a pressure is p = low + (a + 1) / 2
    (high - low); a drive with n choices takes choice min(n - 1, floor((a + 1) / 2 n)),
    the n equal bins of [-1, 1] in order. (Why: stable-baselines3 has no Dict or Tuple
    action spaces; one Box keeps the set pressures continuous and trains with PPO, A2C,
    SAC and TD3, and the bins give each valve position an equal share of the range.)
    A source steps to its new pressure; a regulator's output follows with its `lag_s`.
    Box actions are clipped; a non-finite or mis-shaped action, a float for a Discrete
    space or an index out of range raises ParameterError.

    ## Observation Space

    `Box(low, high, (F,), float32)`, in this order (each part only if observed):

    | part                  | entries                       | scaled by                   | bounds    |
    |-----------------------|-------------------------------|-----------------------------|-----------|
    | `observe.sensors`     | one per pressure sensor       | / `pressure_scale_pa`       | [-1.5, 2] |
    |                       | one per flow sensor           | / q_ref (below)             | [-10, 10] |
    | `observe.bladders`    | every coupled bladder (*)     | / `pressure_scale_pa`       | [-1.5, 2] |
    | `observe.site`        | site x, y, z (m)              | / `scale_m`                 | [-10, 10] |
    | `observe.target`      | target x, y, z (m)            | / `scale_m`                 | [-10, 10] |
    | `observe.last_action` | one per drive                 | index / (n - 1), or (p - low) / (high - low) | [0, 1] |
    | `observe.time`        | steps / `episode_steps`       |                             | [0, 1]    |

    (*) actuators in file order, each inlet first. q_ref is the flow of the sensor's valve
    from `pressure_scale_pa` to the atmosphere (a regulator: its `max_flow`), Pa m^3/s.
    Defaults: every sensor of the network, site, target and last action. Positions are in
    the model's world frame; the built-in chain's base is the origin (rest along +x,
    bending toward +z). `pressure_scale_pa` defaults to the highest pressure of the drives
    and of the network's sources and regulators. Values are clipped to the bounds.

    ## Rewards

    ***reward*** = *reward_distance* + *reward_gas* (both in `info` after a step):

    - *reward_distance* = -`distance_weight` * |site - target| / `scale_m`, after the step;
    - *reward_gas* = -`gas_weight` * G_step / G_fill: G_step the gas the network's
      pressure sources and regulators delivered during the step (each one's net inflow,
      counted when positive, Pa m^3) and the gas its tanks gave (each tank's loss over the
      step, counted when positive), G_fill the gas that fills the whole network (the
      file's, nominal) from 0 to `pressure_scale_pa`.

    Defaults: `distance_weight` 1, `gas_weight` 0.1; `scale_m` the chain's length (built-in)
    or 0.1 m. `info["is_success"]`: distance <= `tolerance_m` (default 0.02 `scale_m`).

    ## Starting State

    Gas at rest at 0 Pa gauge in every channel and node (tanks at their own pressure), the
    valves at their file positions, sources and regulators at their file pressures (the
    first action sets them). At each reset, from `self.np_random`: the target, then the
    `[randomize]` factors. Target kinds (`task.target.kind`):

    - `"pressures"` (default): each coupled actuator k a uniform pressure
      u_k ~ U(`low_pa`, `high_pa`) (default 0.1 and 0.9 of the highest drive or source
      pressure); the target is where the site sits when every bladder of actuator k holds
      u_k (the episode's compliance): every target is reachable (`info["target_pressure_pa"]`).
    - `"box"`: uniform in [`low_m`, `high_m`] (3 coordinates, m).
    - `"annulus"`: uniform over the area of radii `radius_m` = [r0, r1] and angles
      `angle_deg` about `center_m`, in `plane` ("xy", "xz" or "yz"; the built-in chain
      bends in "xz").

    ## Domain randomisation

    `[randomize]` maps `"NAME.FIELD"` (a number field of a network component:
    `"regulator.max_flow"`, `"valve_a.C"`, `"supply_line.length"`, `"finger_a.bladder.youngs"`;
    or `"gas.viscosity"`) or `"compliance"` (every actuator's c) to a factor range
    [low, high] within [0.01, 100]: each factor is drawn log-uniformly per copy and
    episode, multiplies the file's value, and is in `info["domain_factors"]`.

    ## Episode End

    Never terminates; truncated after `episode_steps` steps (the file's; `gym.make`'s own
    `max_episode_steps=` adds a TimeLimit).

    ## Info

    `time_s`, `site_m` (3,), `target_m` (3,), `distance_m`, `sensors` ({name: value}: Pa
    gauge or Pa m^3/s), `bladder_pressure_pa` ({actuator: (N,)}), `gas_drawn_pa_m3` (this
    episode), `domain_factors` ({key: factor}), `is_success`, `target_pressure_pa` (K,)
    (target kind "pressures") and after a step the reward terms.

    ## Arguments

    `gym.make("PneuGym/Robot-v0", robot="my_robot.toml", render_mode=None, **overrides)`:
    `robot` is a robot file (a path, or a shipped robot's name), a robot table (a dict) or
    a loaded :class:`~pneugym.envs.robot_file.Robot`; `overrides` replace top-level fields
    of the file (`episode_steps=50`, `task={...}`, `observe={...}`). Every field is checked
    at construction (ParameterError naming the file and the field).

    ## Rendering

    `render_mode="rgb_array"`: a uint8 (`render.height`, `render.width`, 3) frame of the
    MuJoCo model posed at the current pressures, the coupled links coloured by bladder
    pressure (viridis, 0 to `pressure_scale_pa`), the target as a red sphere of radius
    `tolerance_m`, from `render.camera` (default "bend" for the built-in chain, MuJoCo's
    free camera for your MJCF). `"human"` needs a display (its first frame raises
    `DisplayError` without one). `env.unwrapped.model` / `.data` are the MuJoCo model and
    data. `metadata["render_fps"]` = 1 / `control_period_s`.

    ## Version History

    * v0: initial release.
    """

    def __init__(self, robot=DEFAULT_ROBOT, render_mode: str | None = None, **overrides):
        utils.EzPickle.__init__(self, robot, render_mode, **overrides)
        self.robot = self.config = _robot(robot, overrides)
        self.render_mode = check_render_mode(render_mode)
        self._attach_core(RobotCore(self.robot, 1))

    def step(self, action):
        obs, reward, terminated, _, info = super().step(action)
        return obs, reward, terminated, bool(self._core.steps[0] >= self.robot.episode_steps), info


class RobotVectorEnv(PneuReachVectorEnv):
    """B :class:`RobotEnv` in one batch: the B copies of the network in one
    :class:`~pneugym.network.BatchedNetworkStepper`, with the semantics of
    :class:`~pneugym.envs.vector.PneuReachVectorEnv` (``reset(seed=s)`` seeds copy i with
    s + i, next-step autoreset, info a dict of arrays with ``_key`` masks).
    ``max_episode_steps`` defaults to the file's ``episode_steps``; every copy's episodes
    start and end together."""

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, render_mode: str | None = None,
                 robot=DEFAULT_ROBOT, **overrides):
        self.num_envs = check_int("num_envs", num_envs, low=1, high=4096)
        self.robot = self.config = _robot(robot, overrides)
        self.max_episode_steps = check_int("max_episode_steps", self.robot.episode_steps
                                           if max_episode_steps is None else max_episode_steps, low=1)
        self.render_mode = check_render_mode(render_mode, ("rgb_array",))
        self._use_core(RobotCore(self.robot, self.num_envs), self.robot.control_period_s)

    def __getstate__(self):
        out = {"args": (self.num_envs, self.max_episode_steps, self.render_mode, self.robot)}
        if not self._needs_reset:
            out["simulation_state"] = self.get_state()
        return out


__all__ = ["ROBOT_INFO_KEYS", "ROBOT_REWARD_KEYS", "RobotActions", "RobotCore", "RobotEnv", "RobotVectorEnv",
           "RobotView"]
