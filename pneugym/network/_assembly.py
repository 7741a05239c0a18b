"""Index and face tables of a network: what the reference stepper and a compiled kernel share.

:func:`build_layout` turns a validated :class:`~pneugym.network.Network` into a
:class:`Layout`: where every unknown sits in the pressure vector, which entries are held,
and one flat list of **faces** a -> b over ``P = [x, held]`` (Pa gauge). Each face carries a
flux F (Pa m^3/s, from a to b) with dF/dp_a and dF/dp_b (m^3/s); F is subtracted from a
and added to b, so the fluxes telescope and only held entries change the network's gas.

Unknowns x (docs/network.md, "The network stepper"): every channel's cell pressures,
channel after channel in component order, then every free node (nodes with a volume,
zero-volume nodes, nodes with tanks) in the network's node order. Held entries after x:
each node joined to a PressureSource or an Atmosphere, then one internal node per
Regulator (its lagged output pressure).

Faces, in this order: each channel's inner faces (the fluid layer's laws), its inlet end,
its far end (if open); then the lumped faces in component order: a LinearValve, Orifice or
CheckValve (in -> out), a Valve22 (in -> out), a Valve32 (supply -> work, work -> vent),
a Regulator (internal node -> out). A channel end on a **held** node is the half-cell
Kirchhoff flux of FluidStepper's "pressure" boundary; on a **free** node it is the
half-cell conductance at the end cell's permeability, linear in p^2/2 -- the face law of
FluidStepper's "valve" boundary, so a valve -> zero-volume node -> channel is exactly that
boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pneugym.errors import ParameterError
from pneugym.fluid._reference import _Channel
from pneugym.network.components import (
    CHANNELS,
    Atmosphere,
    CheckValve,
    LinearValve,
    Orifice,
    PressureSource,
    Regulator,
    Tank,
    Valve22,
    Valve32,
)

#: Droop of a regulator at its full flow, as a fraction of its absolute set pressure.
REGULATOR_DROOP = 0.01

# lumped face kinds
FACE_VALVE = 0      # a two-port valve's own ``flow`` (LinearValve, Orifice, CheckValve)
FACE_PATH = 1       # one path of a switching valve (``path_flow``), times its open flag
FACE_REGULATOR = 2  # the regulator's saturating flow from its internal node


@dataclass
class ChannelBlock:
    """One channel's cells: x[lo:lo + n]; its end entries in P (far None: sealed)."""

    name: str
    grid: object
    op: _Channel
    lo: int
    n: int
    inlet: int
    far: int | None
    inlet_held: bool
    far_held: bool
    floor: float          # Pa gauge: no cell at or below (-p_atm or the collapse pressure)


@dataclass
class LumpedFace:
    """A valve path or a regulator face a -> b (P indices) of component ``comp``."""

    kind: int
    comp: object
    a: int
    b: int
    path: tuple[str, str] | None = None
    reg: int | None = None   # index of the regulator among the held entries


@dataclass
class HeldEntry:
    """A held entry of P: a source's node, or a regulator's internal output node."""

    name: str             # the node (or, for a regulator, the regulator's own name)
    source: str           # the component whose gas it passes (source_inflows key)
    pressure: float       # Pa gauge (a regulator: its set pressure)
    lag: float = -1.0     # s; >= 0 marks a regulator (its output lags by this)
    p0: float = 0.0       # Pa gauge: a regulator's output when its set pressure was set
    t0: float = 0.0       # s: when it was set


@dataclass
class Layout:
    """The index tables of one network (see the module docstring)."""

    p_atm: float
    mu: float
    gas: object
    channels: list
    n_cells: int
    free_nodes: list          # names, in x order after the cells
    volume: np.ndarray        # m^3 per free node (node volume plus its tanks)
    start: dict               # free node -> initial gauge pressure from its tanks (Pa)
    held: list                # HeldEntry per held entry of P
    index: dict               # node name (and tank, regulator name) -> index in P
    lumped: list              # LumpedFace, in component order
    face_a: np.ndarray = field(default=None)   # every face's ends in P, in face order
    face_b: np.ndarray = field(default=None)
    n_inner: int = 0          # the channels' faces come first: this many
    switching: list = field(default_factory=list)  # Valve22 / Valve32 components

    @property
    def n_unknowns(self) -> int:
        return self.n_cells + len(self.free_nodes)

    @property
    def n_held(self) -> int:
        return len(self.held)

    @property
    def zero_volume(self) -> np.ndarray:
        """Mask over x of the free nodes with no volume (algebraic rows)."""
        return np.concatenate([np.zeros(self.n_cells, bool), self.volume == 0.0])

    @property
    def floor(self) -> np.ndarray:
        """Per unknown, the pressure (Pa gauge) it must stay above."""
        out = np.full(self.n_unknowns, -self.p_atm)
        for c in self.channels:
            out[c.lo:c.lo + c.n] = c.floor
        return out


def _holders(net) -> dict:
    """node name -> HeldEntry for each node held by a PressureSource or an Atmosphere."""
    out = {}
    for c in net.of_type(PressureSource, Atmosphere):
        node = net.node_of(c.name, "out")
        out[node] = HeldEntry(node, c.name, float(c.pressure_pa))
    return out


def _free_nodes(net, holders):
    """Free node names, their volumes (node plus tanks, m^3) and tank start pressures."""
    names, volumes, start = [], [], {}
    tanks = {}
    for t in net.of_type(Tank):
        tanks.setdefault(net.node_of(t.name, "out"), []).append(t)
    for node in net.nodes:
        if node.name in holders:
            continue
        names.append(node.name)
        here = tanks.get(node.name, [])
        volumes.append(node.volume_m3 + sum(t.volume_m3 for t in here))
        if here:  # the gas of the tanks (and the node's own volume at the tanks' pressure)
            v = sum(t.volume_m3 for t in here)
            start[node.name] = sum(t.volume_m3 * t.initial_pressure_pa for t in here) / v
    return names, np.array(volumes, float), start


def build_layout(net) -> Layout:
    """The :class:`Layout` of a validated network."""
    gas = net.gas
    p_atm, mu = float(gas.p_atm), float(gas.viscosity)
    holders = _holders(net)
    free, volume, start = _free_nodes(net, holders)
    channels, offset = [], 0
    for c in net.of_type(*CHANNELS):
        g = c.grid()
        op = _Channel(g.widths, g.laws, g.same_law, p_atm, mu)
        floor = max(-p_atm, float(g.laws.collapse_limit()))
        channels.append(ChannelBlock(c.name, g, op, offset, g.n_cells, -1, None, False, False, floor))
        offset += g.n_cells
    index = {name: offset + k for k, name in enumerate(free)}
    n = offset + len(free)
    held = list(holders.values())
    for j, h in enumerate(held):
        index[h.name] = n + j
    for r in net.of_type(Regulator):
        index[r.name] = n + len(held)
        held.append(HeldEntry(r.name, r.name, float(r.set_pressure_pa), float(r.lag_s)))
    for t in net.of_type(Tank):
        index[t.name] = index[net.node_of(t.name, "out")]
    for c, comp in zip(channels, net.of_type(*CHANNELS)):
        c.inlet = index[net.node_of(comp.name, "inlet")]
        c.inlet_held = c.inlet >= n
        if "far" in comp.ports:
            c.far = index[net.node_of(comp.name, "far")]
            c.far_held = c.far >= n
    lumped = _lumped_faces(net, index, n)
    layout = Layout(p_atm, mu, gas, channels, offset, free, volume, start, held, index, lumped,
                    switching=net.of_type(Valve22, Valve32))
    _face_ends(layout)
    _check_channel_ends(layout)
    return layout


def _check_channel_ends(layout: Layout) -> None:
    """ParameterError if a channel end starts joined to a source, regulator or tank whose
    pressure is at or below the channel's floor (its collapse pressure, docs/model.md C9):
    the channel's end cell would be drawn below it at once."""
    n, m = layout.n_unknowns, layout.n_cells
    for c in layout.channels:
        for end in (c.inlet, c.far):
            if end is None or end < 0:
                continue
            if end >= n:
                name, p = layout.held[end - n].name, layout.held[end - n].pressure
            else:
                name = layout.free_nodes[end - m]
                p = layout.start.get(name)
            if p is not None and not p > c.floor:
                raise ParameterError(f"network: node {name!r} starts at {p:g} Pa gauge, at or below the floor "
                                     f"{c.floor:g} Pa gauge of {c.name!r} joined to it (its collapse "
                                     f"pressure, docs/model.md C9)")


def _lumped_faces(net, index, n) -> list:
    out = []
    for comp in net.components.values():
        at = lambda port: index[net.node_of(comp.name, port)]  # noqa: E731
        if isinstance(comp, (LinearValve, Orifice, CheckValve)):
            out.append(LumpedFace(FACE_VALVE, comp, at("in"), at("out")))
        elif isinstance(comp, Valve22):
            out.append(LumpedFace(FACE_PATH, comp, at("in"), at("out"), ("in", "out")))
        elif isinstance(comp, Valve32):
            out.append(LumpedFace(FACE_PATH, comp, at("supply"), at("work"), ("supply", "work")))
            out.append(LumpedFace(FACE_PATH, comp, at("work"), at("vent"), ("work", "vent")))
        elif isinstance(comp, Regulator):
            out.append(LumpedFace(FACE_REGULATOR, comp, index[comp.name], at("out"),
                                  reg=index[comp.name] - n))
    return out


def _face_ends(layout: Layout) -> None:
    """Fill layout.face_a / face_b (every face's ends in P, in face order)."""
    a, b = [], []
    for c in layout.channels:
        a.append(np.arange(c.lo, c.lo + c.n - 1))
        b.append(np.arange(c.lo + 1, c.lo + c.n))
        a.append([c.inlet])
        b.append([c.lo])
        if c.far is not None:
            a.append([c.lo + c.n - 1])
            b.append([c.far])
    layout.n_inner = int(sum(len(q) for q in a))
    for f in layout.lumped:
        a.append([f.a])
        b.append([f.b])
    layout.face_a = np.concatenate([np.asarray(q, int) for q in a]) if a else np.zeros(0, int)
    layout.face_b = np.concatenate([np.asarray(q, int) for q in b]) if b else np.zeros(0, int)


# --- the held pressures and the valves' positions ----------------------------------------
#: A schedule's switch time within this fraction of the clock of an interval's end acts at
#: that end. The clock, summed over advance calls, drifts from a schedule's times by a few
#: ulps, and the sliver of an interval the drift would cut off (1e-16 s at 1 s) is shorter
#: than any step can resolve: a zero-volume node's round-off gas cannot be passed in it.
SWITCH_TIME_RESOLUTION = 1e-12


def switch_resolution(t0: float, t1: float) -> float:
    """How close (s) to an end of the interval [t0, t1] a switch time counts as at it."""
    return SWITCH_TIME_RESOLUTION * max(abs(t0), abs(t1))


def held_pressures(layout: Layout, t: float) -> np.ndarray:
    """Pressure (Pa gauge) of every held entry at time t (s): a source's pressure; a
    regulator's p0 + (p_set - p0) (1 - exp(-(t - t0) / lag)), from p0, what it gave when
    p_set was set at t0 (at the start 0 gauge at t0 = 0; lag 0: p_set at once)."""
    out = np.empty(layout.n_held)
    for j, h in enumerate(layout.held):
        if h.lag > 0.0:
            out[j] = h.p0 + (h.pressure - h.p0) * -math.expm1(-(t - h.t0) / h.lag)
        else:
            out[j] = h.pressure
    return out


def open_flags(layout: Layout, positions: dict) -> np.ndarray:
    """1.0 for every face that can pass gas at the valves' ``positions`` (name -> position),
    0.0 for a closed path of a switching valve (face order)."""
    flags = np.ones(layout.n_inner + len(layout.lumped))
    for k, f in enumerate(layout.lumped):
        if f.kind == FACE_PATH and f.path not in f.comp.open_paths(positions[f.comp.name]):
            flags[layout.n_inner + k] = 0.0
    return flags


# --- fluxes --------------------------------------------------------------------------
def _inner_faces(op: _Channel, p):
    """The channel's inner faces (F, dF/dp_left, dF/dp_right): exact Kirchhoff flux, the
    harmonic interface across a jump of the cell law."""
    fk, dak, dbk = op._kirchhoff(op.left, p[:-1], p[1:], op.dist)
    if (~op.same).any():
        fi, dai, dbi = op._interface(p[:-1], p[1:])
        fk, dak, dbk = np.where(op.same, fk, fi), np.where(op.same, dak, dai), np.where(op.same, dbk, dbi)
    return fk, dak, dbk


def _end_face(op: _Channel, laws, half: float, p_from: float, p_to: float, cell_is_from: bool, held: bool):
    """The half-cell face between an end cell and its node, from ``p_from`` to ``p_to`` (Pa
    gauge): (F, dF/dp_from, dF/dp_to). At a held node, the Kirchhoff flux over the half cell
    (FluidStepper's "pressure" boundary); at a free node, the half-cell conductance
    K(p_cell) / (h / 2) at the end cell's permeability, linear in p^2 / 2 (FluidStepper's
    "valve" boundary)."""
    if held:
        r = op._kirchhoff(laws, np.array([p_from]), np.array([p_to]), np.array([half]))
        return r[0][0], r[1][0], r[2][0]
    pa, mu = op.pa, op.mu
    p_cell = p_from if cell_is_from else p_to
    k, dk = laws.permeability(np.array([p_cell]))
    k, dk = k[0], dk[0]
    # factored in gauge pressures, so it keeps its relative precision near equal pressures
    # (the kernel's form)
    dphi = 0.5 * (p_from - p_to) * (p_from + p_to + 2.0 * pa)
    s = 1.0 / (half * mu)
    d_from, d_to = k * (p_from + pa) * s, -k * (p_to + pa) * s
    if cell_is_from:
        d_from += dk * dphi * s
    else:
        d_to += dk * dphi * s
    return k * dphi * s, d_from, d_to


def _lumped_flux(layout: Layout, f: LumpedFace, P: np.ndarray):
    """(F, dF/dp_a, dF/dp_b) of one lumped face at gauge pressures P."""
    pa, gas = layout.p_atm, layout.gas
    if f.kind == FACE_VALVE:
        return f.comp.flow(P[f.a] + pa, P[f.b] + pa, gas)
    if f.kind == FACE_PATH:
        return f.comp.path_flow(P[f.a] + pa, P[f.b] + pa, gas)
    reg = f.comp  # q = M tanh((p_r - p_out) / (droop (p_set + p_atm))), p_set as set now
    scale = REGULATOR_DROOP * (layout.held[f.reg].pressure + pa)
    th = math.tanh((P[f.a] - P[f.b]) / scale)
    d = reg.max_flow * (1.0 - th * th) / scale
    return reg.max_flow * th, d, -d


def face_fluxes(layout: Layout, P: np.ndarray, flags: np.ndarray):
    """Every face's (F, dF/dp_a, dF/dp_b) at P = [x, held] (Pa gauge), in face order,
    each times its open flag."""
    F, da, db = [], [], []
    for c in layout.channels:
        p = P[c.lo:c.lo + c.n]
        op = c.op
        if c.n > 1:
            r = _inner_faces(op, p)
            F.append(r[0])
            da.append(r[1])
            db.append(r[2])
        r = _end_face(op, op.first, 0.5 * op.h[0], P[c.inlet], p[0], False, c.inlet_held)
        F.append([r[0]])
        da.append([r[1]])
        db.append([r[2]])
        if c.far is not None:
            r = _end_face(op, op.last, 0.5 * op.h[-1], p[-1], P[c.far], True, c.far_held)
            F.append([r[0]])
            da.append([r[1]])
            db.append([r[2]])
    for f in layout.lumped:
        r = _lumped_flux(layout, f, P)
        F.append([r[0]])
        da.append([r[1]])
        db.append([r[2]])
    cat = lambda parts: np.concatenate([np.asarray(q, float) for q in parts]) if parts else np.zeros(0)  # noqa: E731
    return cat(F) * flags, cat(da) * flags, cat(db) * flags


def net_inflow(layout: Layout, F: np.ndarray) -> np.ndarray:
    """Net inflow rate of every entry of P (Pa m^3/s): -F to each face's a, +F to its b."""
    f = np.zeros(layout.n_unknowns + layout.n_held)
    np.add.at(f, layout.face_a, -F)
    np.add.at(f, layout.face_b, F)
    return f


def gross_flux(layout: Layout, F: np.ndarray) -> np.ndarray:
    """Per entry of P, the sum of |F| over its faces (the residual's round-off scale)."""
    g = np.zeros(layout.n_unknowns + layout.n_held)
    np.add.at(g, layout.face_a, np.abs(F))
    np.add.at(g, layout.face_b, np.abs(F))
    return g


def masses(layout: Layout, x: np.ndarray):
    """Gas of every unknown and its capacity dm/dx: cells (p + p_atm) a(p) h (the channel
    law), free nodes (p + p_atm) V (0 at a zero-volume node). Pa m^3 and m^3."""
    m, dm = np.empty_like(x), np.empty_like(x)
    for c in layout.channels:
        s = slice(c.lo, c.lo + c.n)
        m[s], dm[s] = c.op.mass(x[s])
    s = slice(layout.n_cells, layout.n_unknowns)
    m[s] = (x[s] + layout.p_atm) * layout.volume
    dm[s] = layout.volume
    return m, dm
