"""B networks of one topology, flattened into the compiled kernel's index and parameter arrays.

The unknowns of a copy are ``x = [cells of every channel, in component order; free nodes]``
(M cells, NF free nodes). Nodes are numbered ``0 .. NF-1`` (free: their pressure is an
unknown) then ``NF .. NF+NH-1`` (held: a pressure source, the atmosphere, each regulator's
internal output node), so node ``j``'s row in the kernel's flux array is ``M + j`` either
way. Every flux is a *face* from one end to the other:

* a channel's inner faces (the fluid layer's face laws), its inlet face (node -> first
  cell) and, at an open far end, its far face (last cell -> node): FluidStepper's
  pressure-inlet half-cell flux;
* a *node face* between two nodes: a linear valve, an ISO 6358 orifice, a check valve, one
  path of a switching valve (with an open flag from its position), or a regulator's face
  from its internal held node to its ``out`` node.

This is the layout of the reference's :mod:`pneugym.network._assembly` (the same order of
unknowns, held entries and node faces), as integer and float arrays.

:class:`Layout` is the Python-side map (names -> indices) of one topology; :func:`build`
makes it from B networks and fills :class:`Topology` (shared integer arrays) and
:class:`Params` (per-copy float arrays, leading axis B). Tanks join their ``out`` node: that
node is free, its volume is the node's plus the tank's, and it starts at the tank's
pressure.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from pneugym.errors import ParameterError
from pneugym.network.components import (
    CHANNELS,
    SENSORS,
    Atmosphere,
    CheckValve,
    LinearValve,
    Node,
    Orifice,
    PressureSource,
    Regulator,
    Tank,
    Valve22,
    Valve32,
)
from pneugym.network.iso6358 import flow_coefficient

#: Node-face laws (Topology.face_kind).
FACE_LINEAR, FACE_ISO, FACE_CHECK, FACE_REGULATOR = 0, 1, 2, 3
#: Held-node kinds (Topology.held_kind): a fixed pressure, or a regulator's lagged set point.
HELD_FIXED, HELD_REGULATOR = 0, 1
#: Droop of a regulator at full flow, as a fraction of its absolute set pressure (spec).
REGULATOR_DROOP = 0.01
#: Parameters per node face (Params.face_par columns).
N_FACE_PAR = 4

#: Integer arrays shared by every copy: channel cell offset and count, inlet and far node
#: (-1: sealed) (K,); node-face law, from-node and to-node (E,); held-node kind (NH,); the
#: number of free nodes.
Topology = namedtuple("Topology", "ch_lo ch_n ch_in ch_far face_kind face_a face_b held_kind n_free")
#: Per-copy arrays (leading axis B): cell widths h (M,) m; cell laws A, S, R, T (M, J);
#: same (M,) bool (face i -> i+1 joins cells of one law); p_atm, viscosity (); the floor of
#: each channel (K,) Pa gauge; free-node volume (NF,) m^3; held pressure or regulator set
#: pressure (NH,) Pa gauge, the regulator's output at t = 0 (NH,), its lag (NH,) s; node-face
#: parameters (E, N_FACE_PAR): linear (G/mu), ISO (k, b), check (k, b, cracking, opening),
#: regulator (max_flow, droop scale REGULATOR_DROOP (p_set + p_atm) Pa).
Params = namedtuple("Params", "h A S R T same pa mu floor vol held_p held_p0 held_lag face_par")


class Layout:
    """Names -> indices of one network topology (see the module docstring)."""

    def __init__(self, net):
        net.validate()
        comps = net.components
        for c in comps.values():
            if not isinstance(c, (Node, PressureSource, Atmosphere, Regulator, Tank, LinearValve, Orifice,
                                  CheckValve, Valve22, Valve32) + CHANNELS + SENSORS):
                raise ParameterError(f"BatchedNetworkStepper: {c.kind} {c.name!r} is not supported")
        held_by = {}
        for c in net.of_type(PressureSource, Atmosphere):
            held_by[net.node_of(c.name, "out")] = c
        tank_at = {}  # (a tank on a held node is refused by net.validate())
        for c in net.of_type(Tank):
            tank_at.setdefault(net.node_of(c.name, "out"), []).append(c.name)
        self.tank_at = tank_at
        # channels
        self.channels = []          # (name, lo, n)
        m = 0
        for c in net.of_type(*CHANNELS):
            n = c.grid().n_cells
            self.channels.append((c.name, m, n))
            m += n
        self.n_cells = m
        # nodes
        self.free_nodes = [n.name for n in net.nodes if n.name not in held_by]
        self.held = []              # (label, kind, component name): label is the node or the regulator
        for c in net.of_type(PressureSource, Atmosphere):
            self.held.append((net.node_of(c.name, "out"), HELD_FIXED, c.name))
        for r in net.of_type(Regulator):
            self.held.append((r.name, HELD_REGULATOR, r.name))
        self.node_id = {name: j for j, name in enumerate(self.free_nodes)}
        nf = len(self.free_nodes)
        for j, (label, _, _) in enumerate(self.held):
            self.node_id[label] = nf + j
        for node, tanks in tank_at.items():
            for t in tanks:
                self.node_id[t] = self.node_id[node]
        self.n_free, self.n_held = nf, len(self.held)
        self.n_unknowns = m + nf
        self.ch_in = [self.node_id[net.node_of(name, "inlet")] for name, _, _ in self.channels]
        self.ch_far = [self.node_id[net.node_of(name, "far")] if "far" in comps[name].ports else -1
                       for name, _, _ in self.channels]
        # node faces: (component, from port, to port, law)
        self.faces = []
        self.switching = {}         # valve name -> {(from, to): face index}
        for v in net.of_type(LinearValve, Orifice, CheckValve, Valve22, Valve32, Regulator):
            if isinstance(v, Regulator):
                self.faces.append((v.name, "internal", "out", FACE_REGULATOR))
                continue
            law = {LinearValve: FACE_LINEAR, Orifice: FACE_ISO, CheckValve: FACE_CHECK}.get(type(v))
            if law is not None:
                self.faces.append((v.name, "in", "out", law))
                continue
            law = FACE_LINEAR if v.conductance_m3 is not None else FACE_ISO
            pairs = (("supply", "work"), ("work", "vent")) if isinstance(v, Valve32) else (("in", "out"),)
            self.switching[v.name] = {}
            for a, b in pairs:
                self.switching[v.name][(a, b)] = len(self.faces)
                self.faces.append((v.name, a, b, law))
        self.face_a, self.face_b = [], []
        for name, a, b, _ in self.faces:
            for port, out in ((a, self.face_a), (b, self.face_b)):
                out.append(self.node_id[name] if port == "internal" else self.node_id[net.node_of(name, port)])
        self.signature = self._signature(net)

    @staticmethod
    def _signature(net):
        """What must agree between the copies of one batch: components (types, names, far
        ends, cell counts, whether a switching valve is linear, its schedule), connections."""
        parts = []
        for c in net.components.values():
            item = [type(c).__name__, c.name]
            if isinstance(c, CHANNELS):
                item += [c.far_end, c.grid().n_cells]
            if isinstance(c, (Valve22, Valve32)):
                item += [c.conductance_m3 is None, c.schedule]
            if isinstance(c, Node):
                item += [c.volume_m3 == 0.0]
            parts.append(tuple(item))
        return tuple(parts), tuple(net.connections)

    def topology(self) -> Topology:
        i64 = lambda v: np.asarray(v, dtype=np.int64)  # noqa: E731
        return Topology(i64([lo for _, lo, _ in self.channels]), i64([n for _, _, n in self.channels]),
                        i64(self.ch_in), i64(self.ch_far), i64([f[3] for f in self.faces]), i64(self.face_a),
                        i64(self.face_b), i64([k for _, k, _ in self.held]), self.n_free)

    def channel(self, name):
        """(lo, n) of channel ``name``; ParameterError if there is none."""
        for c, lo, n in self.channels:
            if c == name:
                return lo, n
        raise ParameterError(f"no channel (tube or actuator) named {name!r}; channels: "
                             f"{', '.join(c for c, _, _ in self.channels) or 'none'}")


def _face_parameters(comp, law, gas) -> list:
    if isinstance(comp, Regulator):
        return [comp.max_flow, REGULATOR_DROOP * (comp.set_pressure_pa + gas.p_atm), 0.0, 0.0]
    if law == FACE_LINEAR:
        return [comp.conductance_m3 / gas.viscosity, 0.0, 0.0, 0.0]
    k = flow_coefficient(comp.C, gas)
    if isinstance(comp, CheckValve):
        return [k, comp.b, comp.cracking_pressure_pa, comp.opening_pa]
    return [k, comp.b, 0.0, 0.0]


def build(networks):
    """(Layout, Topology, Params, node initial pressures (B, NF) with NaN where none is set,
    grids per copy: a list of {channel name: Grid}) for a list of networks of one topology."""
    layout = Layout(networks[0])
    for k, net in enumerate(networks[1:], start=1):
        other = Layout(net)
        if other.signature != layout.signature:
            raise ParameterError(f"network {k} of the batch has another topology than network 0 (components, "
                                 f"connections, cell counts, far ends, zero-volume nodes, switching-valve "
                                 f"laws and schedules must agree; parameters may differ)")
    b, m, nf, nh, ne = len(networks), layout.n_cells, layout.n_free, layout.n_held, len(layout.faces)
    grids = [{name: net.components[name].grid() for name, _, _ in layout.channels} for net in networks]
    jmax = max([g.laws.area_coef.shape[1] for gs in grids for g in gs.values()] + [1])
    h = np.zeros((b, m))
    laws = np.zeros((4, b, m, jmax))
    same = np.ones((b, m), dtype=np.bool_)
    floor = np.zeros((b, len(layout.channels)))
    vol = np.zeros((b, nf))
    init = np.full((b, nf), np.nan)
    held_p, held_p0, held_lag = np.zeros((b, nh)), np.zeros((b, nh)), np.zeros((b, nh))
    face_par = np.zeros((b, ne, N_FACE_PAR))
    pa, mu = np.zeros(b), np.zeros(b)
    for c, net in enumerate(networks):
        gas = net.gas
        pa[c], mu[c] = gas.p_atm, gas.viscosity
        for k, (name, lo, n) in enumerate(layout.channels):
            g = grids[c][name]
            h[c, lo:lo + n] = g.widths
            for q, field in enumerate(("area_coef", "area_comp", "res_coef", "res_comp")):
                arr = getattr(g.laws, field)
                laws[q, c, lo:lo + n, :arr.shape[1]] = arr
            if n > 1:
                same[c, lo:lo + n - 1] = g.same_law
            floor[c, k] = max(-gas.p_atm, g.laws.collapse_limit())
        for j, name in enumerate(layout.free_nodes):
            vol[c, j] = net.components[name].volume_m3
            tanks = [net.components[t] for t in layout.tank_at.get(name, ())]
            if tanks:  # the node starts at its tanks' volume-weighted pressure
                v = sum(t.volume_m3 for t in tanks)
                vol[c, j] += v
                init[c, j] = sum(t.volume_m3 * t.initial_pressure_pa for t in tanks) / v
        for j, (_, kind, src) in enumerate(layout.held):
            comp = net.components[src]
            if kind == HELD_REGULATOR:
                held_p[c, j], held_lag[c, j] = comp.set_pressure_pa, comp.lag_s
            else:
                held_p[c, j] = comp.pressure_pa
        for e, (name, _, _, law) in enumerate(layout.faces):
            face_par[c, e] = _face_parameters(net.components[name], law, gas)
    params = Params(h, laws[0], laws[1], laws[2], laws[3], same, pa, mu, floor, vol, held_p, held_p0, held_lag,
                    face_par)
    return layout, layout.topology(), params, init, grids
