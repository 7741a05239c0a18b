"""The robot file: a pneumatic network, the joints it bends, what an agent drives and sees.

``load_robot(path_or_table)`` reads a TOML robot file (docs/robot.md) and checks every field
before anything is built; a mistake is a :class:`~pneugym.errors.ParameterError` that names
the file, the field and what is allowed. The result, :class:`Robot`, is what
:mod:`pneugym.envs.robot` turns into ``PneuGym/Robot-v0``::

    network = "my_network.toml"        # a network file (docs/network.md), or a [network] table
    mjcf = "my_fingers.xml"            # optional: else the built-in chain of one actuator
    control_period_s = 0.05
    episode_steps = 100

    [[drive]]                          # a valve: its positions; a source/regulator: a range
    component = "valve_a"
    [[drive]]
    component = "regulator"
    low_pa = 0.0
    high_pa = 1e5

    [[actuators]]                      # which actuator bends which joints
    name = "finger_a"
    joints = ["a0", "a1", "a2"]
    compliance_rad_per_pa = 5.24e-7

    [task]
    site = "tip_a"
    target = { kind = "pressures", low_pa = 2e4, high_pa = 9e4 }

Paths are relative to the robot file's folder; a bare name that is not there is looked up
among pneugym's shipped models (:mod:`pneugym.resources`).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import tomllib

from pneugym.errors import ParameterError, check_choice, check_int, check_range, show
from pneugym.mechanics import DEFAULT_COMPLIANCE_RAD_PER_PA
from pneugym.network import (
    Actuator,
    FlowSensor,
    Network,
    PressureSensor,
    PressureSource,
    Regulator,
    Valve22,
    Valve32,
    load_network,
    network_from_dict,
    network_to_dict,
)
from pneugym.resources import resolve

FORMAT = "pneugym-robot"
VERSION = 1
#: The robot file shipped as the default of ``PneuGym/Robot-v0``.
DEFAULT_ROBOT = "robot_arm.toml"
#: Size limits of a robot file.
MAX_FILE_BYTES = 4 * 2**20
MAX_DRIVES = 32
MAX_ACTUATORS = 32
MAX_OBSERVED = 256
MAX_LEVELS = 1024
MAX_EPISODE_STEPS = 1_000_000
MAX_RENDER_PX = 4096
#: Ranges of the scalar fields.
CONTROL_PERIOD_RANGE_S = (1e-3, 10.0)
RTOL_RANGE = (1e-8, 0.1)
COMPLIANCE_RANGE = (1e-12, 1e-2)       # rad/Pa
SCALE_RANGE_M = (1e-6, 100.0)
WEIGHT_RANGE = (0.0, 1e6)
FACTOR_RANGE = (0.01, 100.0)           # randomisation factors
PRESSURE_RANGE_PA = (-1e5, 1e7)        # gauge; above -p_atm is checked by the network
TOP_LEVEL = ("format", "version", "name", "network", "mjcf", "control_period_s", "episode_steps", "rtol",
             "drive", "actuators", "observe", "task", "randomize", "render")
DRIVE_FIELDS = ("component", "positions", "low_pa", "high_pa", "levels")
ACTUATOR_FIELDS = ("name", "joints", "compliance_rad_per_pa")
OBSERVE_FIELDS = ("sensors", "bladders", "site", "target", "last_action", "time", "pressure_scale_pa")
TASK_FIELDS = ("kind", "site", "target", "tolerance_m", "scale_m", "distance_weight", "gas_weight")
TASK_KINDS = ("reach",)
TARGET_KINDS = {"pressures": ("kind", "low_pa", "high_pa"),
                "box": ("kind", "low_m", "high_m"),
                "annulus": ("kind", "center_m", "plane", "radius_m", "angle_deg")}
PLANES = ("xy", "xz", "yz")
RENDER_FIELDS = ("width", "height", "camera")
#: Randomisation keys other than ``NAME.FIELD`` of the network.
RANDOM_SPECIAL = ("compliance",)
DEFAULT_SUCCESS_FRACTION = 0.02        # tolerance_m default: 2 % of scale_m


@dataclasses.dataclass(frozen=True)
class Drive:
    """One input the agent sets: a switching valve (``positions``) or a pressure source or
    regulator (``low_pa``..``high_pa``, ``levels`` set pressures if discrete)."""

    component: str
    kind: str                          # "valve" or "pressure"
    positions: tuple[str, ...] = ()
    low_pa: float = 0.0
    high_pa: float = 0.0
    levels: int | None = None

    @property
    def discrete(self) -> bool:
        return self.kind == "valve" or self.levels is not None

    @property
    def n(self) -> int:
        """The number of choices of a discrete drive."""
        return len(self.positions) if self.kind == "valve" else int(self.levels or 0)


@dataclasses.dataclass(frozen=True)
class CoupledActuator:
    name: str
    n_bladders: int
    joints: tuple[str, ...]
    compliance_rad_per_pa: float
    length_m: float


@dataclasses.dataclass(frozen=True)
class Target:
    kind: str
    low: tuple[float, ...] = ()        # pressures: (low_pa,); box: low_m (3)
    high: tuple[float, ...] = ()
    center_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    plane: str = "xz"
    radius_m: tuple[float, float] = (0.0, 0.0)
    angle_deg: tuple[float, float] = (0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Robot:
    """A checked robot file (see the module docstring and docs/robot.md)."""

    source: str                        # the file (or "robot table") errors name
    network: Network
    mjcf: Path | None
    control_period_s: float
    episode_steps: int
    rtol: float
    drives: tuple[Drive, ...]
    actuators: tuple[CoupledActuator, ...]
    sensors: tuple[str, ...]
    observe_bladders: bool
    observe_site: bool
    observe_target: bool
    observe_last_action: bool
    observe_time: bool
    pressure_scale_pa: float
    site: str
    target: Target
    tolerance_m: float
    scale_m: float
    distance_weight: float
    gas_weight: float
    randomize: tuple[tuple[str, float, float], ...]
    render_width: int
    render_height: int
    camera: str | None
    name: str = "robot"

    @property
    def builtin_chain(self) -> bool:
        return self.mjcf is None


# --- helpers ----------------------------------------------------------------------------
def _table(where, value, fields, required=()) -> dict:
    if not isinstance(value, dict):
        raise ParameterError(f"{where} must be a table, got {show(value)}")
    for key in value:
        if key not in fields:
            raise ParameterError(f"{where}: unknown field {key!r}; valid fields: {', '.join(fields)}")
    for key in required:
        if key not in value:
            raise ParameterError(f"{where}: missing field {key!r}")
    return value


def _list(where, value, most, of=dict) -> list:
    if not isinstance(value, list) or not value:
        raise ParameterError(f"{where} must be a non-empty list, got {show(value)}")
    if len(value) > most:
        raise ParameterError(f"{where}: {len(value)} entries; at most {most}")
    for k, item in enumerate(value):
        if not isinstance(item, of):
            raise ParameterError(f"{where}[{k}] must be a {'table' if of is dict else of.__name__}, got {show(item)}")
    return value


def _bool(where, value) -> bool:
    if not isinstance(value, bool):
        raise ParameterError(f"{where} must be true or false, got {show(value)}")
    return value


def _name(where, value) -> str:
    if not isinstance(value, str) or not value or len(value) > 100:
        raise ParameterError(f"{where} must be a name (a non-empty string of at most 100 characters), "
                             f"got {show(value)}")
    return value


def _pair(where, value, low=-math.inf, high=math.inf, unit="", ordered=True) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ParameterError(f"{where} must be a pair [low, high]{' ' + unit if unit else ''}, got {show(value)}")
    a, b = (check_range(f"{where}[{i}]", v, low, high, unit=unit, scalar=True) for i, v in enumerate(value))
    if ordered and not a <= b:
        raise ParameterError(f"{where}: low must be <= high, got [{a:g}, {b:g}]")
    return a, b


def _vector3(where, value) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise ParameterError(f"{where} must be 3 coordinates [x, y, z] in m, got {show(value)}")
    return tuple(check_range(f"{where}[{i}]", v, -100.0, 100.0, unit="m", scalar=True) for i, v in enumerate(value))


def _file(where, value, base: Path | None) -> Path:
    """A path relative to ``base`` (the robot file's folder), else a shipped model's name."""
    if not isinstance(value, str) or not value:
        raise ParameterError(f"{where} must be a file name (a string), got {show(value)}")
    given = Path(value)
    if base is not None and not given.is_absolute() and (base / given).is_file():
        return base / given
    path = resolve(given, "model")
    if not path.is_file():
        raise ParameterError(f"{where}: no file {value!r}" + (f" (looked in {base})" if base is not None else ""))
    return path


def read_robot_table(path) -> tuple[dict, Path]:
    """The TOML table of robot file ``path`` (a path, or a shipped robot's name) and its folder."""
    path = resolve(path, "model", (".toml",))
    try:
        with Path(path).open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise ParameterError(f"{path}: a robot file holds at most {MAX_FILE_BYTES:,} bytes")
        data = tomllib.loads(raw.decode())
    except FileNotFoundError:
        raise ParameterError(f"robot file {str(path)!r} does not exist") from None
    except ParameterError:
        raise
    except (OSError, ValueError) as exc:  # TOMLDecodeError, UnicodeDecodeError
        raise ParameterError(f"{path}: not a readable robot file ({exc})") from None
    return data, Path(path).resolve().parent


def load_robot(robot=DEFAULT_ROBOT, **overrides) -> Robot:
    """A checked :class:`Robot` from a robot file (path or shipped name) or a robot table
    (a dict, paths relative to the working folder). ``overrides`` replace top-level fields
    (``episode_steps=50``, ``task={...}``) before the checks."""
    if isinstance(robot, Robot):
        if overrides:
            raise ParameterError("overrides need a robot file or table, not a loaded Robot")
        return robot
    if isinstance(robot, dict):
        data, base, source = dict(robot), Path.cwd(), "robot table"
    elif isinstance(robot, (str, Path)):
        data, base = read_robot_table(robot)
        source = str(robot)
    else:
        raise ParameterError(f"robot must be a robot file (path), a shipped robot's name or a table, "
                             f"got {show(robot)}")
    for key in overrides:
        if key not in TOP_LEVEL:
            raise ParameterError(f"unknown setting {key!r} of PneuGym/Robot-v0; give robot=FILE and, to "
                                 f"override the file, any of: {', '.join(TOP_LEVEL[2:])}")
    data.update(overrides)
    try:
        return dataclasses.replace(_check(data, base), source=source)
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None


# --- the checks -------------------------------------------------------------------------
def _check(data: dict, base: Path) -> Robot:
    _table("the robot file", data, TOP_LEVEL, required=("network", "drive", "actuators"))
    if data.get("format", FORMAT) != FORMAT:
        raise ParameterError(f"format must be {FORMAT!r}, got {show(data.get('format'))}")
    if "version" in data and (type(data["version"]) is not int or data["version"] != VERSION):
        raise ParameterError(f"version must be {VERSION}, got {show(data['version'])}")
    name = _name("name", data.get("name", "robot"))
    net = _network(data["network"], base)
    mjcf = None if data.get("mjcf") is None else _file("mjcf", data["mjcf"], base)
    period = check_range("control_period_s", data.get("control_period_s", 0.05), *CONTROL_PERIOD_RANGE_S,
                         unit="s", scalar=True)
    steps = check_int("episode_steps", data.get("episode_steps", 100), 1, MAX_EPISODE_STEPS)
    rtol = check_range("rtol", data.get("rtol", 1e-3), *RTOL_RANGE, scalar=True)
    drives = tuple(_drive(f"drive[{k}]", d, net)
                   for k, d in enumerate(_list("drive", data["drive"], MAX_DRIVES)))
    names = [d.component for d in drives]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ParameterError(f"drive: component {dup[0]!r} is driven twice")
    actuators = tuple(_actuator(f"actuators[{k}]", a, net, mjcf is not None)
                      for k, a in enumerate(_list("actuators", data["actuators"], MAX_ACTUATORS)))
    acts = [a.name for a in actuators]
    dup = sorted({n for n in acts if acts.count(n) > 1})
    if dup:
        raise ParameterError(f"actuators: {dup[0]!r} is listed twice")
    joints = [j for a in actuators for j in a.joints]
    dup = sorted({j for j in joints if joints.count(j) > 1})
    if dup:
        raise ParameterError(f"actuators: joint {dup[0]!r} is bent by two actuators")
    if mjcf is None and len(actuators) != 1:
        raise ParameterError(f"actuators: without mjcf the built-in chain follows exactly one actuator, got "
                             f"{len(actuators)} (give mjcf = \"my_robot.xml\" with joints to couple several)")
    obs = _table("observe", data.get("observe", {}), OBSERVE_FIELDS)
    all_sensors = [s.name for s in net.of_type(PressureSensor, FlowSensor)]
    sensors = obs.get("sensors", all_sensors)
    if not isinstance(sensors, list) or len(sensors) > MAX_OBSERVED:
        raise ParameterError(f"observe.sensors must be a list of at most {MAX_OBSERVED} sensor names, got "
                             f"{show(sensors)}")
    for k, s in enumerate(sensors):
        if s not in all_sensors:
            raise ParameterError(f"observe.sensors[{k}]: the network has no sensor {s!r} (its sensors: "
                                 f"{', '.join(all_sensors) or 'none'})")
    if len(set(sensors)) != len(sensors):
        raise ParameterError("observe.sensors: a sensor is listed twice")
    flags = {k: _bool(f"observe.{k}", obs.get(k, default))
             for k, default in (("bladders", False), ("site", True), ("target", True), ("last_action", True),
                                ("time", False))}
    if not sensors and not any(flags.values()):
        raise ParameterError("observe: the agent observes nothing (no sensors, bladders, site, target, "
                             "last_action or time)")
    p_scale = _pressure_scale(obs, net, drives)
    task = _table("task", data.get("task", {}), TASK_FIELDS)
    check_choice("task.kind", task.get("kind", "reach"), TASK_KINDS)
    if mjcf is None:
        site = task.get("site", "tip")
        if site != "tip":
            raise ParameterError(f"task.site: the built-in chain has the one site 'tip', got {show(site)}")
    else:
        if "site" not in task:
            raise ParameterError("task: missing field 'site' (the MJCF site that must reach the target)")
        site = _name("task.site", task["site"])
    target = _target(task.get("target", {"kind": "pressures"}), drives, net)
    default_scale = actuators[0].length_m if mjcf is None else 0.1
    scale = check_range("task.scale_m", task.get("scale_m", default_scale), *SCALE_RANGE_M, unit="m", scalar=True)
    tol = check_range("task.tolerance_m", task.get("tolerance_m", DEFAULT_SUCCESS_FRACTION * scale), 0.0,
                      SCALE_RANGE_M[1], low_open=True, unit="m", scalar=True)
    w_d = check_range("task.distance_weight", task.get("distance_weight", 1.0), *WEIGHT_RANGE, scalar=True)
    w_g = check_range("task.gas_weight", task.get("gas_weight", 0.1), *WEIGHT_RANGE, scalar=True)
    randomize = _randomize(data.get("randomize", {}), net)
    render = _table("render", data.get("render", {}), RENDER_FIELDS)
    width = check_int("render.width", render.get("width", 480), 16, MAX_RENDER_PX)
    height = check_int("render.height", render.get("height", 480), 16, MAX_RENDER_PX)
    camera = render.get("camera", "bend" if mjcf is None else None)
    if camera is not None:
        camera = _name("render.camera", camera)
    return Robot("", net, mjcf, period, steps, rtol, drives, actuators, tuple(sensors), flags["bladders"],
                 flags["site"], flags["target"], flags["last_action"], flags["time"], p_scale, site, target, tol,
                 scale, w_d, w_g, randomize, width, height, camera, name)


def _network(value, base: Path) -> Network:
    if isinstance(value, dict):
        return network_from_dict(value, "network")
    if not isinstance(value, str):
        raise ParameterError(f"network must be a network file (a string) or a table of one, got {show(value)}")
    path = _file("network", value, base)
    return load_network(path)


def _drive(where, entry, net: Network) -> Drive:
    _table(where, entry, DRIVE_FIELDS, required=("component",))
    name = entry["component"]
    comp = net.components.get(name) if isinstance(name, str) else None
    drivable = [c.name for c in net.components.values()
                if isinstance(c, (Valve22, Valve32, PressureSource, Regulator))]
    if comp is None or not isinstance(comp, (Valve22, Valve32, PressureSource, Regulator)):
        what = "no such component" if comp is None else f"a {comp.kind}, which cannot be driven"
        raise ParameterError(f"{where}.component: {show(name)} is {what}; the network's valve22, valve32, "
                             f"pressure_source and regulator components are: {', '.join(drivable) or 'none'}")
    where = f"{where} ({comp.kind} {name!r})"
    if isinstance(comp, (Valve22, Valve32)):
        for key in ("low_pa", "high_pa", "levels"):
            if key in entry:
                raise ParameterError(f"{where}: {key} is for a pressure_source or regulator; a valve takes "
                                     f"positions")
        if comp.driven_by != "action":
            raise ParameterError(f"{where}: the valve has a schedule; remove it so that the agent sets the "
                                 f"position")
        positions = entry.get("positions", list(comp.positions))
        if not isinstance(positions, list) or not 2 <= len(positions) <= len(comp.positions):
            raise ParameterError(f"{where}.positions must list 2 to {len(comp.positions)} of "
                                 f"{', '.join(comp.positions)}, got {show(positions)}")
        for k, p in enumerate(positions):
            check_choice(f"{where}.positions[{k}]", p, comp.positions)
        if len(set(positions)) != len(positions):
            raise ParameterError(f"{where}.positions: a position is listed twice")
        return Drive(name, "valve", positions=tuple(positions))
    if "positions" in entry:
        raise ParameterError(f"{where}: positions are for a valve; a {comp.kind} takes low_pa and high_pa")
    own = comp.pressure_pa if isinstance(comp, PressureSource) else comp.set_pressure_pa
    low = check_range(f"{where}.low_pa", entry.get("low_pa", 0.0), -net.gas.p_atm, PRESSURE_RANGE_PA[1],
                      low_open=True, unit="Pa gauge", scalar=True)
    high = check_range(f"{where}.high_pa", entry.get("high_pa", own), low, PRESSURE_RANGE_PA[1], low_open=True,
                       unit="Pa gauge", scalar=True)
    levels = None if entry.get("levels") is None else check_int(f"{where}.levels", entry["levels"], 2, MAX_LEVELS)
    return Drive(name, "pressure", low_pa=low, high_pa=high, levels=levels)


def _actuator(where, entry, net: Network, with_mjcf: bool) -> CoupledActuator:
    _table(where, entry, ACTUATOR_FIELDS, required=("name",))
    name = entry["name"]
    comp = net.components.get(name) if isinstance(name, str) else None
    if not isinstance(comp, Actuator):
        acts = [c.name for c in net.of_type(Actuator)]
        raise ParameterError(f"{where}.name: the network has no actuator {show(name)} (its actuators: "
                             f"{', '.join(acts) or 'none'})")
    channel = comp.channel
    if not hasattr(channel, "n_bladders"):
        raise ParameterError(f"{where}: actuator {name!r} must be a bladder actuator (bladder = {{...}}) to bend "
                             f"joints, not a segments list")
    n = int(channel.n_bladders)
    if with_mjcf:
        if "joints" not in entry:
            raise ParameterError(f"{where}: missing field 'joints' (one MJCF joint per bladder, {n} for "
                                 f"{name!r}, from the inlet)")
        joints = entry["joints"]
        if not isinstance(joints, list) or len(joints) != n or not all(isinstance(j, str) for j in joints):
            raise ParameterError(f"{where}.joints must list {n} joint names (one per bladder of {name!r}, "
                                 f"from the inlet), got {show(joints)}")
        joints = tuple(joints)
    else:
        if "joints" in entry:
            raise ParameterError(f"{where}: joints need an mjcf file; without one the built-in chain has one "
                                 f"joint per bladder")
        joints = tuple(f"joint{i}" for i in range(n))
    c = check_range(f"{where}.compliance_rad_per_pa", entry.get("compliance_rad_per_pa",
                                                                DEFAULT_COMPLIANCE_RAD_PER_PA),
                    *COMPLIANCE_RANGE, unit="rad/Pa", scalar=True)
    return CoupledActuator(name, n, joints, c, float(channel.length))


def _pressure_scale(obs: dict, net: Network, drives) -> float:
    if "pressure_scale_pa" in obs:
        return check_range("observe.pressure_scale_pa", obs["pressure_scale_pa"], 1.0, PRESSURE_RANGE_PA[1],
                           unit="Pa", scalar=True)
    tops = [d.high_pa for d in drives if d.kind == "pressure"]
    tops += [c.pressure_pa for c in net.of_type(PressureSource)]
    tops += [c.set_pressure_pa for c in net.of_type(Regulator)]
    top = max(tops, default=0.0)
    return top if top >= 1.0 else 1e5


def _target(value, drives, net: Network) -> Target:
    if not isinstance(value, dict):
        raise ParameterError(f"task.target must be a table, got {show(value)}")
    kind = check_choice("task.target.kind", value.get("kind", "pressures"), tuple(TARGET_KINDS))
    _table(f"task.target ({kind})", value, TARGET_KINDS[kind])
    where = "task.target"
    if kind == "pressures":
        tops = [d.high_pa for d in drives if d.kind == "pressure"] + [c.pressure_pa for c in
                                                                      net.of_type(PressureSource)]
        top = max(tops, default=1e5)
        lo = check_range(f"{where}.low_pa", value.get("low_pa", 0.1 * top), 0.0, PRESSURE_RANGE_PA[1],
                         unit="Pa gauge", scalar=True)
        hi = check_range(f"{where}.high_pa", value.get("high_pa", 0.9 * top), lo, PRESSURE_RANGE_PA[1],
                         unit="Pa gauge", scalar=True)
        return Target(kind, (lo,), (hi,))
    if kind == "box":
        for key in ("low_m", "high_m"):
            if key not in value:
                raise ParameterError(f"{where}: missing field {key!r}")
        lo, hi = _vector3(f"{where}.low_m", value["low_m"]), _vector3(f"{where}.high_m", value["high_m"])
        for i in range(3):
            if not lo[i] <= hi[i]:
                raise ParameterError(f"{where}: low_m[{i}] = {lo[i]:g} is above high_m[{i}] = {hi[i]:g}")
        return Target(kind, lo, hi)
    for key in ("center_m", "radius_m"):
        if key not in value:
            raise ParameterError(f"{where}: missing field {key!r}")
    center = _vector3(f"{where}.center_m", value["center_m"])
    plane = check_choice(f"{where}.plane", value.get("plane", "xz"), PLANES)
    radius = _pair(f"{where}.radius_m", value["radius_m"], 0.0, 100.0, "m")
    angle = _pair(f"{where}.angle_deg", value.get("angle_deg", [0.0, 360.0]), -720.0, 720.0, "deg")
    return Target(kind, center_m=center, plane=plane, radius_m=radius, angle_deg=angle)


def _field_value(table: dict, path: list[str]):
    for part in path[:-1]:
        table = table.get(part)
        if not isinstance(table, dict):
            return None
    return table.get(path[-1])


def _randomize(value, net: Network) -> tuple[tuple[str, float, float], ...]:
    if not isinstance(value, dict):
        raise ParameterError(f"randomize must be a table of \"NAME.FIELD\" = [low, high] factors, got {show(value)}")
    if len(value) > MAX_OBSERVED:
        raise ParameterError(f"randomize: {len(value)} entries; at most {MAX_OBSERVED}")
    plain = network_to_dict(net)
    by_name = {c["name"]: c for c in plain["components"]}
    out = []
    for key, rng in value.items():
        where = f"randomize.{key!r}" if "." in key else f"randomize.{key}"
        lo, hi = _pair(where, rng, *FACTOR_RANGE)
        if key not in RANDOM_SPECIAL:
            name, _, field = key.partition(".")
            table = plain["gas"] if name == "gas" else by_name.get(name)
            if table is None or not field:
                raise ParameterError(f"{where}: keys are \"NAME.FIELD\" of a network component (or gas.FIELD) or "
                                     f"one of {', '.join(RANDOM_SPECIAL)}; the network has no component {name!r}")
            current = _field_value(table, field.split("."))
            if isinstance(current, bool) or not isinstance(current, float):
                raise ParameterError(f"{where}: {name}.{field} is not a number field of the network (a factor "
                                     f"scales a float such as C, max_flow, length or bladder.youngs), got "
                                     f"{show(current)}")
            for factor in (lo, hi):  # the extremes build (each factor alone)
                try:
                    scaled_network(plain, ((key, factor),))
                except ParameterError as exc:
                    raise ParameterError(f"{where}: factor {factor:g} gives an invalid network ({exc})") from None
        out.append((key, lo, hi))
    return tuple(out)


def scaled_network(plain: dict, factors) -> Network:
    """The network of ``plain`` (:func:`~pneugym.network.network_to_dict`) with each
    ``(NAME.FIELD, factor)`` of ``factors`` applied (other keys are skipped)."""
    import copy

    data = copy.deepcopy(plain)
    by_name = {c["name"]: c for c in data["components"]}
    for key, factor in factors:
        if key in RANDOM_SPECIAL:
            continue
        name, _, field = key.partition(".")
        table = data["gas"] if name == "gas" else by_name[name]
        path = field.split(".")
        for part in path[:-1]:
            table = table[part]
        table[path[-1]] = table[path[-1]] * float(factor)
    return network_from_dict(data, "randomized network")


__all__ = ["DEFAULT_ROBOT", "Drive", "CoupledActuator", "Robot", "Target", "load_robot", "read_robot_table",
           "scaled_network"]
