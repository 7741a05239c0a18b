"""The description of a network: components joined at nodes, a Python builder and files.

::

    net = Network()
    net.add(Regulator("reg", 1.5e5, lag_s=0.05, max_flow=2.0), Node("manifold", 2e-6), ...)
    net.connect("reg.out", "n_supply")     # "component.port" -> node
    net.validate()

A file (TOML or JSON; docs/network.md) holds ``format``/``version``, a ``[gas]`` table,
``[[components]]`` (each with its ``type``) and ``[[connections]]`` (``port``, ``node``).
:func:`network_to_dict` / :func:`network_from_dict` convert exactly both ways, so the
output JSON of a run records the whole network and the run can be repeated from it.

Every error is a :class:`~pneugym.errors.ParameterError` naming the component and field
(or the node and its connections): a node with one connection, a loop of valves with no
node volume on it, a dangling port, a non-positive size, an unknown type or field, a
duplicate name.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
from pathlib import Path

from pneugym.errors import ParameterError, show
from pneugym.fluid.geometry import BladderActuator, Segment, SegmentedChannel
from pneugym.fluid.stepper import Gas
from pneugym.network.components import (
    CHANNELS,
    COMPONENT_TYPES,
    SENSORS,
    VALVES,
    Actuator,
    Atmosphere,
    Component,
    FlowSensor,
    LinearValve,
    Node,
    PressureSource,
    Regulator,
    Tank,
    Valve22,
    Valve32,
)
from pneugym.resources import resolve

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

FORMAT = "pneugym-network"
VERSION = 1
#: Bounds of a network, checked as it is read: the file's size (bytes), components (nodes
#: included), nodes, ports joined to one node and the nesting of the file's values. The
#: steppers' node solve is dense in the nodes (docs/network.md): a 991-node chain takes
#: about 0.02 s a step.
MAX_FILE_BYTES = 4 * 2**20
MAX_COMPONENTS = 2000
MAX_NODES = 1000
MAX_PORTS_PER_NODE = 64
MAX_NESTING = 16
#: The lowest absolute pressure of a source, regulator or tank, as a fraction of p_atm.
MIN_ABSOLUTE_FRACTION = 1e-3
TOP_LEVEL = ("format", "version", "gas", "components", "connections")
#: Sources that hold their node at a pressure (two on one node contradict each other).
_HOLDING = (PressureSource, Atmosphere, Regulator)


class Network:
    """Components (nodes included) and the connections of their ports to nodes."""

    def __init__(self, gas: Gas | None = None):
        if gas is not None and not isinstance(gas, Gas):
            raise ParameterError(f"gas must be a pneugym.fluid.Gas, got {show(gas)}")
        self.gas = Gas() if gas is None else gas
        self.components: dict[str, Component] = {}
        #: (component name, port, node name), in the order they were made
        self.connections: list[tuple[str, str, str]] = []

    # --- building ------------------------------------------------------------------
    def add(self, *components: Component) -> "Network":
        """Add components (each a pneugym.network component; names unique)."""
        for comp in components:
            if not isinstance(comp, Component):
                raise ParameterError(f"Network.add takes network components, got {show(comp)}")
            if len(self.components) >= MAX_COMPONENTS:
                raise ParameterError(f"network: at most {MAX_COMPONENTS} components (nodes included)")
            if comp.name in self.components:
                other = self.components[comp.name]
                raise ParameterError(f"{comp.kind} {comp.name!r}: name already used by {other.kind} "
                                     f"{comp.name!r}; names must be unique")
            self.components[comp.name] = comp
        return self

    def connect(self, port: str, node: str) -> "Network":
        """Join ``port`` ("component.port", e.g. "reg.out") to the node named ``node``."""
        if not isinstance(port, str) or port.count(".") != 1:
            raise ParameterError(f"connection port must be 'component.port', got {show(port)}")
        if not isinstance(node, str):
            raise ParameterError(f"connection {port!r}: node must be a node's name, got {show(node)}")
        name, end = port.split(".")
        comp = self.components.get(name)
        if comp is None or isinstance(comp, Node):
            raise ParameterError(f"connection {port!r}: no component named {name!r}"
                                 + (" (it is a node; join component ports to nodes)" if comp else ""))
        if end not in comp.ports:
            valid = ", ".join(comp.ports) or "none"
            raise ParameterError(f"{comp.kind} {name!r}: no port {end!r} (its ports: {valid})")
        target = self.components.get(node)
        if not isinstance(target, Node):
            raise ParameterError(f"connection {port!r} -> {show(node)}: no node named {show(node)}")
        joined, at = self._index()
        if (name, end) in joined:
            raise ParameterError(f"{comp.kind} {name!r}: port {end!r} is already joined to node "
                                 f"{joined[(name, end)]!r}")
        if len(at.get(node, ())) >= MAX_PORTS_PER_NODE:
            raise ParameterError(f"node {node!r}: joins at most {MAX_PORTS_PER_NODE} ports (join more through "
                                 f"another node)")
        self.connections.append((name, end, node))
        joined[(name, end)] = node
        at.setdefault(node, []).append((name, end))
        self._indexed = (id(self.connections), len(self.connections))
        return self

    # --- queries ---------------------------------------------------------------------
    def of_type(self, *classes) -> list:
        return [c for c in self.components.values() if isinstance(c, classes)]

    @property
    def nodes(self) -> list[Node]:
        return self.of_type(Node)

    def _index(self):
        """({(component, port): node}, {node: [(component, port), ...]}) of the connections,
        rebuilt (once, linear) when the connections list was replaced or changed length."""
        key = (id(self.connections), len(self.connections))
        if getattr(self, "_indexed", None) != key:
            joined, at = {}, {}
            for c, e, n in self.connections:
                joined.setdefault((c, e), n)
                at.setdefault(n, []).append((c, e))
            self._joined, self._at, self._indexed = joined, at, key
        return self._joined, self._at

    def node_of(self, name: str, port: str) -> str | None:
        """The node that port ``name.port`` is joined to (None if none)."""
        return self._index()[0].get((name, port))

    def ports_at(self, node: str) -> list[tuple[str, str]]:
        """The (component, port) pairs joined to ``node``."""
        return list(self._index()[1].get(node, ()))

    # --- validation ------------------------------------------------------------------
    def validate(self) -> "Network":
        """Check the whole network once (see the module docstring); returns self."""
        for comp in self.components.values():
            for end in comp.ports:
                if self.node_of(comp.name, end) is None:
                    hint = " (or set far_end = \"sealed\")" if end == "far" else ""
                    raise ParameterError(f"{comp.kind} {comp.name!r}: port {end!r} is not joined to a node{hint}")
        for node in self.nodes:
            joined = self.ports_at(node.name)
            if len(joined) < 2:
                what = ", ".join(f"{c}.{e}" for c, e in joined) or "nothing"
                raise ParameterError(f"node {node.name!r}: has {len(joined)} connection ({what}); a node joins "
                                     f"at least two ports")
            holders = [c for c, _ in joined if isinstance(self.components[c], _HOLDING)]
            if len(holders) > 1:
                raise ParameterError(f"node {node.name!r}: held by two sources ({holders[0]!r} and "
                                     f"{holders[1]!r}); join them through a valve or a tube")
        self._check_tanks()
        self._check_valve_loops()
        self._check_pressures()
        self._check_sensors()
        if not self.of_type(*CHANNELS, Node):
            raise ParameterError("network: holds no node, tube or actuator")
        return self

    def _valve_edges(self):
        """(valve, node a, node b) for every path a valve can open."""
        for v in self.of_type(*VALVES):
            pairs = (("supply", "work"), ("work", "vent")) if isinstance(v, Valve32) else (("in", "out"),)
            for a, b in pairs:
                yield v, self.node_of(v.name, a), self.node_of(v.name, b)

    def _check_valve_loops(self) -> None:
        """No loop of valves whose nodes all have zero volume (its flows would be undetermined
        by any gas balance): union-find over the zero-volume nodes."""
        volume = {n.name: n.volume_m3 for n in self.nodes}
        parent = {n: n for n, vol in volume.items() if vol == 0.0}

        def root(n):
            while parent[n] != n:
                parent[n] = parent[parent[n]]
                n = parent[n]
            return n

        for v, a, b in self._valve_edges():
            if a == b:
                raise ParameterError(f"{v.kind} {v.name!r}: both ends are joined to node {a!r}")
            if a in parent and b in parent:
                ra, rb = root(a), root(b)
                if ra == rb:
                    raise ParameterError(f"{v.kind} {v.name!r}: closes a loop of valves through nodes with no "
                                         f"volume (between {a!r} and {b!r}); give one of its nodes a volume_m3 "
                                         f"> 0")
                parent[ra] = rb

    def _check_tanks(self) -> None:
        """A tank's gas is part of the network: not on a node a source holds (it would never
        change there)."""
        for t in self.of_type(Tank):
            node = self.node_of(t.name, "out")
            held = [c for c, _ in self.ports_at(node) if isinstance(self.components[c], (PressureSource, Atmosphere))]
            if held:
                raise ParameterError(f"tank {t.name!r}: its node {node!r} is held by {held[0]!r}, so the tank's gas "
                                     f"would never change; join it through a valve or a tube")

    def _check_pressures(self) -> None:
        """Sources, regulators and tanks hold at least MIN_ABSOLUTE_FRACTION of p_atm
        absolute (the solver cannot follow gas near vacuum: at 1e-8 of p_atm a tank failed
        in microseconds)."""
        floor = -self.gas.p_atm * (1.0 - MIN_ABSOLUTE_FRACTION)
        for comp in self.of_type(PressureSource, Regulator, Tank):
            field = {PressureSource: "pressure_pa", Regulator: "set_pressure_pa", Tank: "initial_pressure_pa"}[
                type(comp)]
            if not getattr(comp, field) >= floor:
                raise ParameterError(f"{comp.kind} {comp.name!r}: {field} must be >= {floor:g} Pa gauge (an "
                                     f"absolute pressure of at least {MIN_ABSOLUTE_FRACTION:g} p_atm), got "
                                     f"{getattr(comp, field)!r}")

    def _check_sensors(self) -> None:
        for s in self.of_type(*SENSORS):
            target = self.components.get(s.at)
            if isinstance(s, FlowSensor):
                if not isinstance(target, VALVES):
                    raise ParameterError(f"{s.kind} {s.name!r}: at must name a valve, got {s.at!r}")
                continue
            if not isinstance(target, (Node, Tank) + CHANNELS):
                raise ParameterError(f"{s.kind} {s.name!r}: at must name a node, tank, tube or actuator, "
                                     f"got {s.at!r}")
            if s.bladder is not None:
                if not (isinstance(target, Actuator) and isinstance(target.channel, BladderActuator)):
                    raise ParameterError(f"{s.kind} {s.name!r}: bladder needs at to name a BladderActuator")
                n = target.channel.n_bladders
                if s.bladder >= n:
                    raise ParameterError(f"{s.kind} {s.name!r}: bladder must be in [0, {n - 1}] (actuator "
                                         f"{s.at!r} has {n} bladders), got {s.bladder}")

    # --- comparison --------------------------------------------------------------------
    def __eq__(self, other) -> bool:
        if not isinstance(other, Network):
            return NotImplemented
        return (self.gas == other.gas and self.components == other.components
                and self.connections == other.connections)

    def __repr__(self) -> str:
        return (f"Network({len(self.components)} components, {len(self.connections)} connections, "
                f"{len(self.of_type(*CHANNELS))} channels)")

    # --- the network of one actuator ---------------------------------------------------
    @classmethod
    def single_actuator(cls, actuator, source=0.0, valve=None, *, gas: Gas | None = None) -> "Network":
        """The network of one actuator behind a source: ``actuator`` a BladderActuator,
        SegmentedChannel or :class:`Actuator`; ``source`` a PressureSource, an Atmosphere or
        a gauge pressure (Pa); ``valve`` None (the inlet held at the source: stepper
        "pressure"), a LinearValve (stepper "valve"), a Valve22 or a Valve32 (with an
        atmosphere on its vent port). :func:`stepper_boundary` gives the FluidStepper
        conditions it corresponds to."""
        act = actuator if isinstance(actuator, Actuator) else Actuator("actuator", actuator)
        if act.far_end == "open":
            raise ParameterError(f"actuator {act.name!r}: far_end must be 'sealed' in single_actuator")
        if not isinstance(source, (PressureSource, Atmosphere)):
            source = PressureSource("supply_source", source)
        net = cls(gas).add(act, source, Node("inlet"))
        if valve is None:
            net.connect(f"{source.name}.out", "inlet")
        elif isinstance(valve, VALVES) and not isinstance(valve, Valve32):
            net.add(valve, Node("supply")).connect(f"{source.name}.out", "supply")
            net.connect(f"{valve.name}.in", "supply").connect(f"{valve.name}.out", "inlet")
        elif isinstance(valve, Valve32):
            net.add(valve, Node("supply"), Node("exhaust"), Atmosphere("atmosphere"))
            net.connect(f"{source.name}.out", "supply").connect("atmosphere.out", "exhaust")
            net.connect(f"{valve.name}.supply", "supply").connect(f"{valve.name}.vent", "exhaust")
            net.connect(f"{valve.name}.work", "inlet")
        else:
            raise ParameterError(f"valve must be None or a network valve, got {show(valve)}")
        net.connect(f"{act.name}.inlet", "inlet")
        return net.validate()


# --- the FluidStepper channel a network is ------------------------------------------
def _held_pressure(net: Network, node: str, skip: tuple[str, str]) -> float:
    """The pressure (Pa gauge) of a zero-volume node that joins only ``skip`` and one ideal
    pressure source; ParameterError otherwise."""
    n = net.components[node]
    others = [p for p in net.ports_at(node) if p != skip]
    if n.volume_m3 != 0.0 or len(others) != 1 or not isinstance(net.components[others[0][0]],
                                                               (PressureSource, Atmosphere)):
        raise ParameterError(f"network: node {node!r} is not an ideal source for a FluidStepper boundary "
                             f"(it needs volume_m3 = 0 and one pressure source or atmosphere besides "
                             f"{skip[0]}.{skip[1]})")
    return net.components[others[0][0]].pressure_pa


def stepper_boundary(net: Network, position: str | None = None) -> dict:
    """The FluidStepper channel that a one-channel network is: ``{"channel": Tube or
    Actuator, "gas": Gas, "inlet": (kind, set_inlet keywords), "outlet": (kind,
    set_outlet keywords)}``. ``position`` sets a switching valve (default its
    ``position``). ParameterError when the network is not one stepper channel."""
    net.validate()
    channels = net.of_type(*CHANNELS)
    if len(channels) != 1:
        raise ParameterError(f"network: a FluidStepper channel is one tube or actuator, got {len(channels)}")
    ch = channels[0]
    inlet_node = net.node_of(ch.name, "inlet")
    others = [p for p in net.ports_at(inlet_node) if p != (ch.name, "inlet")]
    node = net.components[inlet_node]
    if node.volume_m3 != 0.0 or len(others) != 1:
        raise ParameterError(f"network: the inlet node {inlet_node!r} must have volume_m3 = 0 and join one "
                             f"source or valve besides {ch.name}.inlet")
    comp, port = net.components[others[0][0]], others[0][1]
    if isinstance(comp, (PressureSource, Atmosphere)):
        inlet = ("pressure", {"pressure": comp.pressure_pa})
    elif isinstance(comp, (LinearValve, Valve22, Valve32)) and (
            isinstance(comp, LinearValve) or comp.conductance_m3 is not None):
        pos = position if position is not None else getattr(comp, "position", None)
        if isinstance(comp, LinearValve):  # symmetric: either end may face the channel
            upstream = "out" if port == "in" else "in"
        else:
            paths = [a for a, b in comp.open_paths(pos) if b == port] + [
                b for a, b in comp.open_paths(pos) if a == port]
            upstream = paths[0] if paths else None
        if upstream is None:
            inlet = ("sealed", {})
        else:
            p = _held_pressure(net, net.node_of(comp.name, upstream), (comp.name, upstream))
            inlet = ("valve", {"pressure": p, "conductance": comp.conductance_m3})
    else:
        raise ParameterError(f"network: {comp.kind} {comp.name!r} at the inlet has no FluidStepper boundary "
                             f"(one is a pressure source, a linear valve, or a switching valve with "
                             f"conductance_m3)")
    if ch.far_end == "sealed":
        outlet = ("sealed", {})
    else:
        far = net.node_of(ch.name, "far")
        outlet = ("pressure", {"pressure": _held_pressure(net, far, (ch.name, "far"))})
    return {"channel": ch, "gas": net.gas, "inlet": inlet, "outlet": outlet}


# --- dicts and files -----------------------------------------------------------------
def _plain(value):
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def component_to_dict(comp: Component) -> dict:
    """One component as a file entry: ``type``, ``name`` and its fields (None left out)."""
    out = {"type": comp.kind}
    for name, value in comp.values().items():
        if value is None:
            continue
        if isinstance(comp, Actuator) and name == "channel":
            if isinstance(value, BladderActuator):
                out["bladder"] = dataclasses.asdict(value)
            else:
                out["segments"] = [dataclasses.asdict(s) for s in value.segments]
            continue
        out[name] = _plain(value)
    return out


def network_to_dict(net: Network) -> dict:
    """The network as plain data (JSON- and TOML-ready); :func:`network_from_dict` inverts it."""
    return {"format": FORMAT, "version": VERSION, "gas": dataclasses.asdict(net.gas),
            "components": [component_to_dict(c) for c in net.components.values()],
            "connections": [{"port": f"{c}.{e}", "node": n} for c, e, n in net.connections]}


def _fields_of(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def _unknown(where: str, table: dict, valid) -> None:
    for key in table:
        if key not in valid:
            raise ParameterError(f"{where}: unknown field {key!r}; valid fields: {', '.join(valid)}")


def component_from_dict(entry, where: str = "component") -> Component:
    """A component from a file entry (``type``, ``name``, fields); errors name both."""
    if not isinstance(entry, dict):
        raise ParameterError(f"{where}: must be a table of fields, got {show(entry)}")
    kind = entry.get("type")
    cls = COMPONENT_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ParameterError(f"{where}: unknown component type {show(kind)}; valid types: "
                             f"{', '.join(COMPONENT_TYPES)}")
    if "name" in entry:
        where = f"{where} ({kind} {show(entry['name'])})"
    table = {k: v for k, v in entry.items() if k != "type"}
    if cls is Actuator:
        valid = tuple(f for f in _fields_of(Actuator) if f != "channel") + ("bladder", "segments")
        _unknown(where, table, valid)
        if ("bladder" in table) == ("segments" in table):
            raise ParameterError(f"{where}: give either bladder (a BladderActuator table) or segments "
                                 f"(a list of Segment tables)")
        if "bladder" in table:
            spec = table.pop("bladder")
            if not isinstance(spec, dict):
                raise ParameterError(f"{where}: bladder must be a table, got {show(spec)}")
            _unknown(f"{where} bladder", spec, _fields_of(BladderActuator))
            channel = _built(where, BladderActuator, spec)
        else:
            specs = table.pop("segments")
            if not isinstance(specs, list) or not specs:
                raise ParameterError(f"{where}: segments must be a non-empty list of tables, got {show(specs)}")
            segs = []
            for k, spec in enumerate(specs):
                if not isinstance(spec, dict):
                    raise ParameterError(f"{where} segments[{k}]: must be a table, got {show(spec)}")
                _unknown(f"{where} segments[{k}]", spec, _fields_of(Segment))
                segs.append(_built(f"{where} segments[{k}]", Segment, spec))
            channel = SegmentedChannel(tuple(segs))
        table["channel"] = channel
    else:
        _unknown(where, table, _fields_of(cls))
    if "schedule" in table and isinstance(table["schedule"], list):
        table["schedule"] = tuple(tuple(item) if isinstance(item, list) else item for item in table["schedule"])
    return _built(where, cls, table)


#: A valid table of each class whose own errors name a field in words ("bladder radius"):
#: trying each given field on it finds the field an error is about.
_BASELINES = {BladderActuator: {}, Gas: {}, Segment: {"length": 0.01, "radius": 1e-3, "wall": 1e-4, "youngs": 1e7}}


def _culprit(cls, table: dict) -> str | None:
    """The first field of ``table`` that alone, on :data:`_BASELINES`, is refused."""
    for key, value in table.items():
        try:
            cls(**{**_BASELINES[cls], key: value})
        except (ParameterError, TypeError):
            return key
    return None


def _built(where: str, cls, table: dict):
    try:
        return cls(**table)
    except TypeError as exc:  # a required field left out
        missing = re.search(r"missing \d+ required positional arguments?: (.*)", str(exc))
        what = f"missing required field {missing.group(1)}" if missing else str(exc)
        raise ParameterError(f"{where}: {what}") from None
    except ParameterError as exc:  # "kind 'name': " is in ``where`` already: say it once
        msg, own = str(exc), f"{getattr(cls, 'kind', '')} {table.get('name')!r}: "
        msg = msg[len(own):] if msg.startswith(own) else msg
        key = _culprit(cls, table) if cls in _BASELINES else None
        if key is not None and not re.search(rf"\b{re.escape(key)}\b", msg):
            msg = f"{key}: {msg}"  # name the field, not only its description
        raise ParameterError(f"{where}: {msg}") from None


def network_from_dict(data, where: str = "network") -> Network:
    """A validated :class:`Network` from :func:`network_to_dict`'s form."""
    if not isinstance(data, dict):
        raise ParameterError(f"{where}: must be a table, got {show(data)}")
    check_nesting(data, where)
    _unknown(where, data, TOP_LEVEL)
    if data.get("format", FORMAT) != FORMAT:
        raise ParameterError(f"{where}: format must be {FORMAT!r}, got {show(data.get('format'))}")
    version = data.get("version", VERSION)
    if type(version) is not int or version != VERSION:
        raise ParameterError(f"{where}: version must be {VERSION}, got {show(data.get('version'))}")
    gas_table = data.get("gas", {})
    if not isinstance(gas_table, dict):
        raise ParameterError(f"{where}: gas must be a table, got {show(gas_table)}")
    _unknown(f"{where} gas", gas_table, _fields_of(Gas))
    net = Network(_built(f"{where} gas", Gas, gas_table))
    comps = data.get("components", [])
    if not isinstance(comps, list):
        raise ParameterError(f"{where}: components must be a list of tables, got {show(comps)}")
    if len(comps) > MAX_COMPONENTS:
        raise ParameterError(f"{where}: {len(comps)} components; at most {MAX_COMPONENTS} (nodes included)")
    nodes = sum(isinstance(c, dict) and c.get("type") == Node.kind for c in comps)
    if nodes > MAX_NODES:
        raise ParameterError(f"{where}: {nodes} nodes; at most {MAX_NODES} (the node solve is dense)")
    for k, entry in enumerate(comps):
        try:
            net.add(component_from_dict(entry, f"components[{k}]"))
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None
    conns = data.get("connections", [])
    if not isinstance(conns, list):
        raise ParameterError(f"{where}: connections must be a list of tables, got {show(conns)}")
    most = MAX_PORTS_PER_NODE * MAX_NODES + 2 * MAX_COMPONENTS
    if len(conns) > most:
        raise ParameterError(f"{where}: {len(conns)} connections; at most {most}")
    for k, entry in enumerate(conns):
        if not isinstance(entry, dict) or set(entry) != {"port", "node"}:
            raise ParameterError(f"{where}: connections[{k}] must be a table with port and node, got {show(entry)}")
        try:
            net.connect(entry["port"], entry["node"])
        except ParameterError as exc:
            raise ParameterError(f"{where}: connections[{k}]: {exc}") from None
    try:
        return net.validate()
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None


def load_network(path) -> Network:
    """The network of a TOML (``.toml``) or JSON (any other suffix) file, or of the shipped
    example of that name (``network_manifold.toml``: :mod:`pneugym.resources`)."""
    path = resolve(path, "model")
    try:
        with path.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise ParameterError(f"{path}: a network file holds at most {MAX_FILE_BYTES:,} bytes")
        text = raw.decode()
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except FileNotFoundError:
        raise ParameterError(f"network file {str(path)!r} does not exist") from None
    except RecursionError:
        raise ParameterError(f"{path}: not a readable network file (nested too deeply)") from None
    except ParameterError:
        raise
    except (OSError, ValueError) as exc:  # TOMLDecodeError, JSONDecodeError, UnicodeDecodeError
        raise ParameterError(f"{path}: not a readable network file ({exc})") from None
    return network_from_dict(data, str(path))


def check_nesting(value, where: str, depth: int = 0) -> None:
    """ParameterError if ``value`` nests lists or tables more than :data:`MAX_NESTING` deep."""
    if depth > MAX_NESTING:
        raise ParameterError(f"{where}: values nest more than {MAX_NESTING} lists or tables deep")
    items = value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
    for item in items:
        if isinstance(item, (dict, list)):
            check_nesting(item, where, depth + 1)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise ParameterError(f"cannot write {show(value)} to TOML")


def network_to_toml(net: Network) -> str:
    """The network as TOML text (the form of models/network_*.toml)."""
    data = network_to_dict(net)
    lines = [f"format = {_toml_value(data['format'])}", f"version = {data['version']}", "", "[gas]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in data["gas"].items()]
    for entry in data["components"]:
        lines += ["", "[[components]]"] + [f"{k} = {_toml_value(v)}" for k, v in entry.items()]
    for entry in data["connections"]:
        lines += ["", "[[connections]]"] + [f"{k} = {_toml_value(v)}" for k, v in entry.items()]
    return "\n".join(lines) + "\n"


def save_network(net: Network, path) -> Path:
    """Write ``net`` to ``path``: TOML for a ``.toml`` suffix, JSON otherwise."""
    path = Path(path)
    if path.suffix == ".toml":
        path.write_text(network_to_toml(net))
    else:
        path.write_text(json.dumps(network_to_dict(net), indent=1) + "\n")
    return path


__all__ = ["FORMAT", "VERSION", "Network", "component_from_dict", "component_to_dict", "load_network",
           "network_from_dict", "network_to_dict", "network_to_toml", "save_network", "stepper_boundary"]
