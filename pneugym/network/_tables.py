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
from pneugym.network._assembly import FACE_PATH, REGULATOR_DROOP, build_layout
from pneugym.network._assembly import FACE_REGULATOR as FACE_REGULATOR_PATH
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
#: Parameters per node face (Params.face_par columns).
N_FACE_PAR = 4

#: Integer arrays shared by every copy: channel cell offset and count, inlet and far node
#: (-1: sealed) (K,); node-face law, from-node and to-node (E,); held-node kind (NH,); the
#: number of free nodes.
Topology = namedtuple("Topology", "ch_lo ch_n ch_in ch_far face_kind face_a face_b held_kind n_free")
#: Per-copy arrays (leading axis B): cell widths h (M,) m; cell laws A, S, R, T (M, J);
#: same (M,) bool (face i -> i+1 joins cells of one law); p_atm, viscosity (); the floor of
#: each channel (K,) Pa gauge; free-node volume (NF,) m^3; held pressure or regulator set
#: pressure (NH,) Pa gauge, the regulator's output when that was set (NH,) Pa gauge and the
#: time it was set (NH,) s, its lag (NH,) s; node-face
#: parameters (E, N_FACE_PAR): linear (G/mu), ISO (k, b), check (k, b, cracking, opening),
#: regulator (max_flow, droop scale REGULATOR_DROOP (p_set + p_atm) Pa).
Params = namedtuple("Params", "h A S R T same pa mu floor vol held_p held_p0 held_t0 held_lag face_par")


class Layout:
    """Names -> indices of one network topology (see the module docstring), read off the
    reference's :func:`~pneugym.network._assembly.build_layout`: node ``j`` here is entry
    ``n_cells + j`` of its P, and its lumped faces are the node faces, in the same order."""

    def __init__(self, net):
        net.validate()
        for c in net.components.values():
            if not isinstance(c, (Node, PressureSource, Atmosphere, Regulator, Tank, LinearValve, Orifice,
                                  CheckValve, Valve22, Valve32) + CHANNELS + SENSORS):
                raise ParameterError(f"BatchedNetworkStepper: {c.kind} {c.name!r} is not supported")
        ref = build_layout(net)
        m = self.n_cells = ref.n_cells
        self.channels = [(c.name, c.lo, c.n) for c in ref.channels]   # (name, lo, n)
        self.grids = {c.name: c.grid for c in ref.channels}
        self.floor = [c.floor for c in ref.channels]   # Pa gauge: no cell at or below
        self.free_nodes = list(ref.free_nodes)
        # (label, kind, component name): label is the node or the regulator
        self.held = [(h.name, HELD_REGULATOR if h.lag >= 0.0 else HELD_FIXED, h.source) for h in ref.held]
        self.node_id = {name: i - m for name, i in ref.index.items()}
        self.n_free, self.n_held = len(self.free_nodes), len(self.held)
        self.n_unknowns = ref.n_unknowns
        self.ch_in = [c.inlet - m for c in ref.channels]
        self.ch_far = [-1 if c.far is None else c.far - m for c in ref.channels]
        self.volume = ref.volume   # m^3 per free node (the node's plus its tanks')
        self.start = ref.start     # free node -> its tanks' initial pressure (Pa gauge)
        # node faces: (component, from port, to port, law)
        self.faces, self.switching = [], {}  # switching: valve name -> {(from, to): face index}
        for f in ref.lumped:
            comp = f.comp
            if f.kind == FACE_REGULATOR_PATH:
                self.faces.append((comp.name, "internal", "out", FACE_REGULATOR))
            elif f.kind == FACE_PATH:
                self.switching.setdefault(comp.name, {})[f.path] = len(self.faces)
                law = FACE_LINEAR if comp.conductance_m3 is not None else FACE_ISO
                self.faces.append((comp.name, *f.path, law))
            else:
                law = {LinearValve: FACE_LINEAR, Orifice: FACE_ISO, CheckValve: FACE_CHECK}[type(comp)]
                self.faces.append((comp.name, "in", "out", law))
        self.face_a = [f.a - m for f in ref.lumped]
        self.face_b = [f.b - m for f in ref.lumped]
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
    layouts = [Layout(net) for net in networks]
    layout = layouts[0]
    for k, other in enumerate(layouts[1:], start=1):
        if other.signature != layout.signature:
            raise ParameterError(f"network {k} of the batch has another topology than network 0 (components, "
                                 f"connections, cell counts, far ends, zero-volume nodes, switching-valve "
                                 f"laws and schedules must agree; parameters may differ)")
    b, m, nf, nh, ne = len(networks), layout.n_cells, layout.n_free, layout.n_held, len(layout.faces)
    grids = [lay.grids for lay in layouts]
    jmax = max([g.laws.area_coef.shape[1] for gs in grids for g in gs.values()] + [1])
    h = np.zeros((b, m))
    laws = np.zeros((4, b, m, jmax))
    same = np.ones((b, m), dtype=np.bool_)
    floor = np.zeros((b, len(layout.channels)))
    vol = np.zeros((b, nf))
    init = np.full((b, nf), np.nan)
    held_p, held_p0, held_t0, held_lag = (np.zeros((b, nh)) for _ in range(4))
    face_par = np.zeros((b, ne, N_FACE_PAR))
    pa, mu = np.zeros(b), np.zeros(b)
    for c, net in enumerate(networks):
        gas = net.gas
        pa[c], mu[c] = gas.p_atm, gas.viscosity
        for name, lo, n in layout.channels:
            g = grids[c][name]
            h[c, lo:lo + n] = g.widths
            for q, field in enumerate(("area_coef", "area_comp", "res_coef", "res_comp")):
                arr = getattr(g.laws, field)
                laws[q, c, lo:lo + n, :arr.shape[1]] = arr
            if n > 1:
                same[c, lo:lo + n - 1] = g.same_law
        floor[c] = layouts[c].floor
        vol[c] = layouts[c].volume
        for j, name in enumerate(layout.free_nodes):  # (a node with tanks starts at their pressure)
            init[c, j] = layouts[c].start.get(name, np.nan)
        for j, (_, kind, src) in enumerate(layout.held):
            comp = net.components[src]
            if kind == HELD_REGULATOR:
                held_p[c, j], held_lag[c, j] = comp.set_pressure_pa, comp.lag_s
            else:
                held_p[c, j] = comp.pressure_pa
        for e, (name, _, _, law) in enumerate(layout.faces):
            face_par[c, e] = _face_parameters(net.components[name], law, gas)
    params = Params(h, laws[0], laws[1], laws[2], laws[3], same, pa, mu, floor, vol, held_p, held_p0, held_t0,
                    held_lag,
                    face_par)
    return layout, layout.topology(), params, init, grids
