"""The components of a pneumatic network: frozen, validated dataclasses (SI units).

Pressures are Pa gauge unless named absolute; gas amounts and flows are in pneugym's mass
unit, absolute pressure × volume (Pa·m³, Pa·m³/s; × 1/(R T) gives kg, kg/s).

* :class:`Node` -- a small gas volume (junction, manifold, dead volume) joining ports;
* :class:`Tube`, :class:`Actuator` -- distributed channels (today's stepper channel), ports
  ``inlet`` and ``far`` (none at a sealed far end);
* sources :class:`PressureSource`, :class:`Atmosphere`, :class:`Regulator`, :class:`Tank`
  (port ``out``);
* valves :class:`LinearValve`, :class:`Orifice`, :class:`CheckValve`, :class:`Valve22`
  (ports ``in``, ``out``) and :class:`Valve32` (``supply``, ``work``, ``vent``);
* sensors :class:`PressureSensor`, :class:`FlowSensor` (no ports: they read a component).

Every bad value raises a :class:`~pneugym.errors.ParameterError` naming the component, the
field and the allowed range. docs/network.md lists every field with its unit and default.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, fields
from typing import ClassVar

from pneugym.errors import ParameterError, check_choice, check_int, check_range, show
from pneugym.fluid.geometry import LENGTH_RANGE_M, MAX_CELLS, BladderActuator, Segment, SegmentedChannel
from pneugym.fluid.laws import MAX_GAUGE_PRESSURE_PA, RADIUS_RANGE_M, WALL_RANGE_M, YOUNGS_RANGE_PA
from pneugym.fluid.valve import linear_valve_flow
from pneugym.network.iso6358 import (
    R_LAMINAR,
    check_critical_ratio,
    check_valve_flow_scalar,
    flow_coefficient,
    iso6358_flow_scalar,
)

#: Names: letters, digits, "_" and "-" (a port is written "name.port", so no dots).
NAME_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*\Z")
#: Largest node or tank volume, m³ (a 1000 litre receiver, with room).
VOLUME_MAX_M3 = 1e3
#: Young's modulus a rigid tube is given, Pa (the top of the accepted range).
RIGID_YOUNGS_PA = YOUNGS_RANGE_PA[1]
#: Longest first-order lag of a regulator, s.
LAG_MAX_S = 1e4
#: Accepted sonic conductance, m³/(s·Pa) (a 1e-12 micro-orifice to a 1e-3 pipe).
SONIC_CONDUCTANCE_RANGE = (1e-14, 1e-3)
#: Accepted linear valve conductance, m³ (as the stepper's valve G).
CONDUCTANCE_RANGE_M3 = (1e-30, 1.0)
#: Accepted gas flow limit, Pa·m³/s.
FLOW_RANGE = (1e-15, 1e9)
#: Default pressure rise from cracking to fully open of a check valve, Pa.
CHECK_VALVE_OPENING_PA = 1e4
#: Longest component name (characters) and most entries of a valve's schedule.
MAX_NAME_LENGTH = 100
MAX_SCHEDULE_ENTRIES = 10_000
#: Valve positions.
POSITIONS_22 = ("open", "closed")
POSITIONS_32 = ("supply", "hold", "vent")
FAR_ENDS = ("open", "sealed")
MODELS = ("resolved", "longwave")


def _check_name(kind: str, name) -> str:
    if not isinstance(name, str) or not NAME_PATTERN.match(name) or len(name) > MAX_NAME_LENGTH:
        raise ParameterError(f"{kind} name must be a string of letters, digits, '_' and '-' that starts "
                             f"with a letter or '_', at most {MAX_NAME_LENGTH} characters, got {show(name)}")
    return name


class Component:
    """Shared behaviour: the ``kind`` written in files, the name check and the error prefix."""

    kind: ClassVar[str] = ""

    @property
    def ports(self) -> tuple[str, ...]:
        """The ends this component joins to nodes."""
        return ()

    def _where(self) -> str:
        return f"{self.kind} {self.name!r}"

    def _set(self, field: str, check, *args, **kw) -> None:
        """Check field ``field`` with ``check(label, value, *args)``, store the result, and
        prefix any error with the component."""
        try:
            value = check(field, getattr(self, field), *args, **kw)
        except ParameterError as exc:
            raise ParameterError(f"{self._where()}: {exc}") from None
        object.__setattr__(self, field, value)

    def _begin(self) -> None:
        _check_name(self.kind, self.name)

    def values(self) -> dict:
        """The fields as a dict (what a file holds for this component, less its type)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _scalar_positive(label, value, high, unit):
    return check_range(label, value, 0.0, high, low_open=True, unit=unit, scalar=True)


def _gauge(label, value):
    return check_range(label, value, -1e10, MAX_GAUGE_PRESSURE_PA, unit="Pa gauge", scalar=True)


def _schedule(label, value, positions):
    """A schedule ((t, position), ...) with times >= 0 s, strictly increasing."""
    if hasattr(value, "__len__") and len(value) > MAX_SCHEDULE_ENTRIES:
        raise ParameterError(f"{label}: at most {MAX_SCHEDULE_ENTRIES} (time_s, position) entries, got {len(value)}")
    try:
        items = tuple(tuple(item) for item in value)
    except TypeError:
        raise ParameterError(f"{label} must be a sequence of (time_s, position) pairs, got {show(value)}") from None
    if len(items) > MAX_SCHEDULE_ENTRIES:
        raise ParameterError(f"{label}: at most {MAX_SCHEDULE_ENTRIES} (time_s, position) entries, got {len(items)}")
    last = -1.0
    for k, item in enumerate(items):
        if len(item) != 2:
            raise ParameterError(f"{label}[{k}] must be a (time_s, position) pair, got {show(item)}")
        t = check_range(f"{label}[{k}] time", item[0], 0.0, unit="s", scalar=True)
        if t <= last:
            raise ParameterError(f"{label} times must increase strictly, got {last:g} s then {t:g} s")
        check_choice(f"{label}[{k}] position", item[1], positions)
        last = t
    return tuple((float(t), p) for t, p in items)


@dataclass(frozen=True)
class Node(Component):
    """A lumped gas volume joining ports at one pressure: volume_m3 (m³, >= 0; 0 is an ideal
    junction, whose inflows sum to zero)."""

    name: str
    volume_m3: float = 0.0
    kind: ClassVar[str] = "node"

    def __post_init__(self):
        self._begin()
        self._set("volume_m3", check_range, 0.0, VOLUME_MAX_M3, unit="m^3", scalar=True)


def _far_end_ports(far_end: str) -> tuple[str, ...]:
    return ("inlet", "far") if far_end == "open" else ("inlet",)


@dataclass(frozen=True)
class Tube(Component):
    """A uniform tube (supply line): length, radius, wall (m), youngs (Pa), ``cells`` finite
    volumes. ``rigid=True`` takes no wall or modulus (a modulus of RIGID_YOUNGS_PA is used).
    ``far_end`` "open" (port ``far``) or "sealed"."""

    name: str
    length: float
    radius: float
    wall: float | None = None
    youngs: float | None = None
    cells: int = 20
    rigid: bool = False
    far_end: str = "open"
    kind: ClassVar[str] = "tube"

    def __post_init__(self):
        self._begin()
        if not isinstance(self.rigid, bool):
            raise ParameterError(f"{self._where()}: rigid must be true or false, got {show(self.rigid)}")
        self._set("length", check_range, *LENGTH_RANGE_M, unit="m", scalar=True)
        self._set("radius", check_range, *RADIUS_RANGE_M, unit="m", scalar=True)
        if self.rigid:
            for f in ("wall", "youngs"):
                if getattr(self, f) is not None:
                    raise ParameterError(f"{self._where()}: a rigid tube takes no {f} (leave it out), "
                                         f"got {show(getattr(self, f))}")
        else:
            for f in ("wall", "youngs"):
                if getattr(self, f) is None:
                    raise ParameterError(f"{self._where()}: {f} is needed for an elastic tube "
                                         f"(or set rigid = true)")
            self._set("wall", check_range, *WALL_RANGE_M, unit="m", scalar=True)  # validate_shell's ranges,
            self._set("youngs", check_range, *YOUNGS_RANGE_PA, unit="Pa", scalar=True)  # by field name
        self._set("cells", check_int, 1, MAX_CELLS)
        self._set("far_end", check_choice, FAR_ENDS)

    @property
    def ports(self) -> tuple[str, ...]:
        return _far_end_ports(self.far_end)

    def channel(self) -> SegmentedChannel:
        """The tube as one uniform segment (a rigid tube: wall = radius, E = RIGID_YOUNGS_PA)."""
        if self.rigid:
            return SegmentedChannel((Segment(self.length, self.radius, min(self.radius, 1.0), RIGID_YOUNGS_PA,
                                             self.cells),))
        return SegmentedChannel((Segment(self.length, self.radius, self.wall, self.youngs, self.cells),))

    def grid(self):
        """The tube's finite-volume :class:`~pneugym.fluid.Grid`."""
        return self.channel().grid()


@dataclass(frozen=True)
class Actuator(Component):
    """An actuator: a :class:`~pneugym.fluid.BladderActuator` (any model of its ``grid``) or
    any :class:`~pneugym.fluid.SegmentedChannel` (resolved only). ``far_end`` defaults to
    "sealed" (the paper's actuator)."""

    name: str
    channel: BladderActuator | SegmentedChannel
    model: str = "resolved"
    cells_per_channel: int = 4
    cells_per_bladder: int = 1
    longwave_cells: int | None = None
    longwave_form: str = "full"
    far_end: str = "sealed"
    kind: ClassVar[str] = "actuator"

    def __post_init__(self):
        self._begin()
        if not isinstance(self.channel, (BladderActuator, SegmentedChannel)):
            raise ParameterError(f"{self._where()}: channel must be a BladderActuator or a SegmentedChannel, "
                                 f"got {show(self.channel)}")
        self._set("model", check_choice, MODELS)
        if isinstance(self.channel, SegmentedChannel) and self.model != "resolved":
            raise ParameterError(f"{self._where()}: model must be 'resolved' for a SegmentedChannel "
                                 f"(the long-wave laws are a BladderActuator's), got {self.model!r}")
        self._set("far_end", check_choice, FAR_ENDS)
        try:
            self.grid()  # checks the grid fields (cells, long-wave form) once
        except ParameterError as exc:
            raise ParameterError(f"{self._where()}: {exc}") from None

    @property
    def ports(self) -> tuple[str, ...]:
        return _far_end_ports(self.far_end)

    def grid(self):
        """The actuator's :class:`~pneugym.fluid.Grid` (probing at the bladder centres for a
        BladderActuator)."""
        if isinstance(self.channel, SegmentedChannel):
            return self.channel.grid()
        return self.channel.grid(self.model, cells_per_channel=self.cells_per_channel,
                                 cells_per_bladder=self.cells_per_bladder, longwave_cells=self.longwave_cells,
                                 longwave_form=self.longwave_form)


@dataclass(frozen=True)
class PressureSource(Component):
    """An ideal pressure source: its port is held at pressure_pa (Pa gauge)."""

    name: str
    pressure_pa: float
    kind: ClassVar[str] = "pressure_source"

    def __post_init__(self):
        self._begin()
        self._set("pressure_pa", _gauge)

    @property
    def ports(self):
        return ("out",)


@dataclass(frozen=True)
class Atmosphere(Component):
    """The ambient: a pressure source at 0 Pa gauge (where vents exhaust)."""

    name: str
    kind: ClassVar[str] = "atmosphere"

    def __post_init__(self):
        self._begin()

    @property
    def ports(self):
        return ("out",)

    @property
    def pressure_pa(self) -> float:
        return 0.0


@dataclass(frozen=True)
class Regulator(Component):
    """A pressure regulator: its output pressure follows set_pressure_pa (Pa gauge) with a
    first-order lag lag_s (s, >= 0; 0 is no lag), its delivered flow limited to max_flow
    (Pa·m³/s)."""

    name: str
    set_pressure_pa: float
    lag_s: float = 0.0
    max_flow: float = 100.0
    kind: ClassVar[str] = "regulator"

    def __post_init__(self):
        self._begin()
        self._set("set_pressure_pa", _gauge)
        self._set("lag_s", check_range, 0.0, LAG_MAX_S, unit="s", scalar=True)
        self._set("max_flow", check_range, *FLOW_RANGE, unit="Pa m^3/s", scalar=True)

    @property
    def ports(self):
        return ("out",)


@dataclass(frozen=True)
class Tank(Component):
    """A finite rigid tank: volume_m3 (m³, > 0) filled to initial_pressure_pa (Pa gauge)."""

    name: str
    volume_m3: float
    initial_pressure_pa: float = 0.0
    kind: ClassVar[str] = "tank"

    def __post_init__(self):
        self._begin()
        self._set("volume_m3", _scalar_positive, VOLUME_MAX_M3, "m^3")
        self._set("initial_pressure_pa", _gauge)

    @property
    def ports(self):
        return ("out",)


class _TwoPort(Component):
    @property
    def ports(self):
        return ("in", "out")


@dataclass(frozen=True)
class LinearValve(_TwoPort):
    """Today's stepper valve: flow G ((p_in + p_atm)² - (p_out + p_atm)²) / (2 μ) from
    ``in`` to ``out``, G = conductance_m3 (m³)."""

    name: str
    conductance_m3: float
    kind: ClassVar[str] = "linear_valve"

    def __post_init__(self):
        self._begin()
        self._set("conductance_m3", check_range, *CONDUCTANCE_RANGE_M3, unit="m^3", scalar=True)

    def flow(self, p_in_abs: float, p_out_abs: float, gas) -> tuple[float, float, float]:
        """(q, ∂q/∂p_in, ∂q/∂p_out) at absolute pressures (Pa): Pa·m³/s and m³/s."""
        return linear_valve_flow(p_in_abs, p_out_abs, self.conductance_m3 / gas.viscosity)


def _iso_fields(self, c_field="C", b_field="b"):
    self._set(c_field, check_range, *SONIC_CONDUCTANCE_RANGE, unit="m^3/(s Pa)", scalar=True)
    self._set(b_field, lambda label, v: check_critical_ratio(v, R_LAMINAR))


@dataclass(frozen=True)
class Orifice(_TwoPort):
    """An ISO 6358 element: sonic conductance C (m³/(s·Pa)) and critical pressure ratio b
    (0 <= b < 0.999), flow from ``in`` to ``out`` (:mod:`pneugym.network.iso6358`)."""

    name: str
    C: float
    b: float = 0.5
    kind: ClassVar[str] = "orifice"

    def __post_init__(self):
        self._begin()
        _iso_fields(self)

    def flow(self, p_in_abs: float, p_out_abs: float, gas) -> tuple[float, float, float]:
        """(q, ∂q/∂p_in, ∂q/∂p_out) at absolute pressures (Pa): Pa·m³/s and m³/s."""
        return iso6358_flow_scalar(p_in_abs, p_out_abs, flow_coefficient(self.C, gas), self.b)


@dataclass(frozen=True)
class CheckValve(_TwoPort):
    """A check valve: ISO 6358 flow (C, b) from ``in`` to ``out`` only, scaled by a C¹
    smoothstep from 0 at cracking_pressure_pa (Pa, >= 0) to 1 at cracking + opening_pa
    (Pa, > 0) of pressure drop; no reverse flow."""

    name: str
    C: float
    b: float = 0.5
    cracking_pressure_pa: float = 0.0
    opening_pa: float = CHECK_VALVE_OPENING_PA
    kind: ClassVar[str] = "check_valve"

    def __post_init__(self):
        self._begin()
        _iso_fields(self)
        self._set("cracking_pressure_pa", check_range, 0.0, MAX_GAUGE_PRESSURE_PA, unit="Pa", scalar=True)
        self._set("opening_pa", _scalar_positive, MAX_GAUGE_PRESSURE_PA, "Pa")

    def flow(self, p_in_abs: float, p_out_abs: float, gas) -> tuple[float, float, float]:
        """(q, ∂q/∂p_in, ∂q/∂p_out) at absolute pressures (Pa): Pa·m³/s and m³/s."""
        return check_valve_flow_scalar(p_in_abs, p_out_abs, flow_coefficient(self.C, gas), self.b,
                                       self.cracking_pressure_pa, self.opening_pa)


class _Switching(Component):
    """A switching valve: each open path is an ISO 6358 element (C, b) or, with
    conductance_m3 instead, today's linear valve; its position comes from the schedule
    when one is given, else from the action (``position`` is the initial one)."""

    positions: ClassVar[tuple[str, ...]] = ()

    def _switching_fields(self):
        self._set("position", check_choice, self.positions)
        self._set("schedule", _schedule, self.positions)
        iso = self.C is not None or self.b is not None
        if iso == (self.conductance_m3 is not None):
            raise ParameterError(f"{self._where()}: give either C (and b) for an ISO 6358 valve or "
                                 f"conductance_m3 for a linear one, not both or neither")
        if iso:
            if self.C is None:
                raise ParameterError(f"{self._where()}: C is needed with b")
            if self.b is None:
                object.__setattr__(self, "b", 0.5)
            _iso_fields(self)
        else:
            self._set("conductance_m3", check_range, *CONDUCTANCE_RANGE_M3, unit="m^3", scalar=True)

    @property
    def driven_by(self) -> str:
        """"schedule" or "action": who sets the position during a run."""
        return "schedule" if self.schedule else "action"

    def position_at(self, t: float) -> str:
        """The scheduled position at time t (s): the last entry at or before t, else the
        initial ``position``."""
        out = self.position
        for time, pos in self.schedule:
            if time <= t:
                out = pos
        return out

    def path_flow(self, p_from_abs: float, p_to_abs: float, gas) -> tuple[float, float, float]:
        """(q, ∂q/∂p_from, ∂q/∂p_to) through one open path (absolute Pa; Pa·m³/s, m³/s)."""
        if self.conductance_m3 is not None:
            return linear_valve_flow(p_from_abs, p_to_abs, self.conductance_m3 / gas.viscosity)
        return iso6358_flow_scalar(p_from_abs, p_to_abs, flow_coefficient(self.C, gas), self.b)


@dataclass(frozen=True)
class Valve22(_Switching, _TwoPort):
    """A 2/2 valve, ``in`` to ``out``: position "open" or "closed"."""

    name: str
    position: str = "closed"
    schedule: tuple = ()
    C: float | None = None
    b: float | None = None
    conductance_m3: float | None = None
    kind: ClassVar[str] = "valve22"
    positions: ClassVar[tuple[str, ...]] = POSITIONS_22

    def __post_init__(self):
        self._begin()
        self._switching_fields()

    def open_paths(self, position: str) -> tuple[tuple[str, str], ...]:
        """The (from port, to port) pairs that pass gas in ``position``."""
        return (("in", "out"),) if check_choice("valve22 position", position, POSITIONS_22) == "open" else ()


@dataclass(frozen=True)
class Valve32(_Switching):
    """A 3/2 valve with a hold position (today's three-way valve): "supply" joins ``supply``
    to ``work``, "vent" joins ``work`` to ``vent``, "hold" closes all three."""

    name: str
    position: str = "hold"
    schedule: tuple = ()
    C: float | None = None
    b: float | None = None
    conductance_m3: float | None = None
    kind: ClassVar[str] = "valve32"
    positions: ClassVar[tuple[str, ...]] = POSITIONS_32

    def __post_init__(self):
        self._begin()
        self._switching_fields()

    @property
    def ports(self):
        return ("supply", "work", "vent")

    def open_paths(self, position: str) -> tuple[tuple[str, str], ...]:
        """The (from port, to port) pairs that pass gas in ``position``."""
        position = check_choice("valve32 position", position, POSITIONS_32)
        return {"supply": (("supply", "work"),), "hold": (), "vent": (("work", "vent"),)}[position]


@dataclass(frozen=True)
class PressureSensor(Component):
    """Reads the pressure (Pa gauge) of a node, a tank or a channel: ``at`` names it; for an
    actuator, ``bladder`` (0-based) picks a bladder centre, else the far-end cell is read."""

    name: str
    at: str
    bladder: int | None = None
    kind: ClassVar[str] = "pressure_sensor"

    def __post_init__(self):
        self._begin()
        try:
            _check_name("pressure_sensor at", self.at)
        except ParameterError as exc:
            raise ParameterError(f"{self._where()}: {exc}") from None
        if self.bladder is not None:
            self._set("bladder", check_int, 0)


@dataclass(frozen=True)
class FlowSensor(Component):
    """Reads the flow (Pa·m³/s, forward positive) through the valve ``at`` names."""

    name: str
    at: str
    kind: ClassVar[str] = "flow_sensor"

    def __post_init__(self):
        self._begin()
        try:
            _check_name("flow_sensor at", self.at)
        except ParameterError as exc:
            raise ParameterError(f"{self._where()}: {exc}") from None


#: Every component class, by the ``type`` a file gives it.
COMPONENT_TYPES = {cls.kind: cls for cls in (Node, Tube, Actuator, PressureSource, Atmosphere, Regulator, Tank,
                                             LinearValve, Orifice, CheckValve, Valve22, Valve32, PressureSensor,
                                             FlowSensor)}
CHANNELS = (Tube, Actuator)
SOURCES = (PressureSource, Atmosphere, Regulator, Tank)
VALVES = (LinearValve, Orifice, CheckValve, Valve22, Valve32)
SENSORS = (PressureSensor, FlowSensor)

__all__ = ["COMPONENT_TYPES", "Actuator", "Atmosphere", "CheckValve", "FlowSensor", "LinearValve", "Node",
           "Orifice", "PressureSensor", "PressureSource", "Regulator", "Tank", "Tube", "Valve22", "Valve32"]
