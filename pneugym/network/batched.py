"""B networks of one topology advanced together by the compiled kernel.

:class:`BatchedNetworkStepper` is the fast twin of the numpy reference
:class:`pneugym.network.stepper.NetworkStepper` (the same scheme, faces, components and
read-outs, with a leading batch axis): ``advance(dt)`` runs
:func:`pneugym.network._kernel.advance_batch`, which eliminates each channel's tridiagonal
Newton block onto the node unknowns (docs/network.md, "The compiled kernel"). The copies
share the topology (components, connections, cell counts, far ends, zero-volume nodes,
switching-valve laws and schedules); every parameter may differ between them. Each copy
takes its own adaptive steps, so B copies give bit for bit what B one-copy steppers give.
"""

from __future__ import annotations

import math

import numpy as np

from pneugym.errors import (
    ParameterError,
    SolverError,
    check_array,
    check_choice,
    check_counts,
    check_finite,
    check_int,
    check_positive,
    check_range,
    check_table,
    show,
)
from pneugym.fluid import scheme as sc
from pneugym.fluid.laws import MAX_GAUGE_PRESSURE_PA
from pneugym.network import _kernel as kn
from pneugym.network._assembly import REGULATOR_DROOP, switch_resolution
from pneugym.network._tables import FACE_REGULATOR, HELD_REGULATOR, build
from pneugym.network.components import (
    CHANNELS,
    FlowSensor,
    PressureSensor,
    PressureSource,
    Regulator,
)
from pneugym.network.description import Network

#: Most unknowns of one batch (copies x (cells + nodes)).
MAX_BATCH_UNKNOWNS = 10_000_000
#: The fields of a :meth:`BatchedNetworkStepper.get_state` (counters, last_live and held may
#: be left out: held, the set pressures, then are the networks' own).
STATE_FIELDS = ("t", "x", "gas", "gas_lo", "state", "inflow", "gas0", "positions")
STATE_OPTIONAL = ("counters", "last_live", "held")
#: The rows of a state's ``held`` table, each (B, NH): set pressure, Pa gauge; a regulator's
#: output when it was set, Pa gauge; the time it was set, s.
HELD_ROWS = ("p", "p0", "t0")
MAX_STATE_TIME_S, STATE_GAS_TOL, STATE_BALANCE_TOL = sc.MAX_STATE_TIME_S, sc.STATE_GAS_TOL, sc.STATE_BALANCE_TOL
STATE_COMPENSATION_TOL, compensation_is_round_off = sc.STATE_COMPENSATION_TOL, sc.compensation_is_round_off
#: Defaults as FluidStepper's (declared once, in the scheme): the maximum-principle slack
#: and the rest tolerance, in units of atol.
MAX_PRINCIPLE_SLACK = sc.MAX_PRINCIPLE_SLACK
REST_TOLERANCE = sc.REST_TOLERANCE


def _networks(networks_or_network, batch):
    if isinstance(networks_or_network, Network):
        b = 1 if batch is None else check_int("batch", batch, 1, 10**6)
        return [networks_or_network] * b
    try:
        nets = list(networks_or_network)
    except TypeError:
        nets = []
    if not nets or not all(isinstance(n, Network) for n in nets):
        raise ParameterError(f"networks must be a Network or a non-empty sequence of them, got "
                             f"{show(networks_or_network)}")
    if batch is not None and check_int("batch", batch, 1, 10**6) != len(nets):
        raise ParameterError(f"batch = {batch} but {len(nets)} networks were given")
    return nets


def _per_copy(name, value, b):
    arr = np.asarray(check_finite(name, value), dtype=float)
    if arr.ndim == 0:
        return np.full(b, float(arr))
    if arr.shape != (b,):
        raise ParameterError(f"{name} must be a scalar or have shape ({b},), got shape {arr.shape}")
    return arr.copy()


def position_codes(label, positions, names, b) -> np.ndarray:
    """(B,) index into ``names`` of each position: one name for every copy, or B of them;
    ParameterError naming ``label`` and the allowed names."""
    if isinstance(positions, str):
        return np.full(b, names.index(check_choice(label, positions, names)), dtype=np.int64)
    try:
        items = np.asarray(list(positions), dtype=object)
    except TypeError:
        raise ParameterError(f"{label} must be one of {', '.join(map(repr, names))} or a list of {b} of them, got "
                             f"{show(positions)}") from None
    if items.shape != (b,):
        raise ParameterError(f"{label}: give one position or {b}, got {items.size}")
    codes = np.full(b, -1, dtype=np.int64)
    for k, name in enumerate(names):
        codes[items == name] = k
    if (codes < 0).any():
        c = int(np.flatnonzero(codes < 0)[0])
        check_choice(f"{label}[{c}]", items[c], names)
    return codes


class BatchedNetworkStepper:
    """Advance B networks of one topology (compiled kernel).

    networks_or_network : a :class:`~pneugym.network.Network` (repeated ``batch`` times) or
        a sequence of B networks of one topology (parameters may differ)
    rtol : relative tolerance of the local error per step (scalar or (B,))
    atol : absolute tolerance (Pa); default rtol times each interval's pressure scale
    fixed_step : default fixed step (s) of :meth:`advance`; None: adaptive steps
    initial_pressure : gauge pressure of every cell and free node at the start, Pa (scalar
        or (B,)); a tank's node starts at the tank's pressure
    max_steps : step attempts one copy may take in one advance (then SolverError; with fixed
        steps a call that needs more is refused up front)
    """

    def __init__(self, networks_or_network, *, batch=None, rtol=1e-4, atol=None, fixed_step=None,
                 initial_pressure=0.0, max_steps: int = sc.MAX_STEPS_PER_CALL,
                 max_principle_slack: float = MAX_PRINCIPLE_SLACK, rest_tolerance: float = REST_TOLERANCE):
        nets = _networks(networks_or_network, batch)
        self.networks = nets
        self.batch_size = b = len(nets)
        self.layout, self._top, self._par, init, self._grids = build(nets)
        lay = self.layout
        self.n_unknowns = n = lay.n_unknowns
        if b * n > MAX_BATCH_UNKNOWNS:
            raise ParameterError(f"a batch must hold at most {MAX_BATCH_UNKNOWNS:,} unknowns, got {b:,} x {n:,}")
        self.rtol = _per_copy("rtol", check_range("rtol", rtol, 1e-12, 1.0), b)
        self.atol = np.zeros(b) if atol is None else _per_copy("atol", check_positive("atol", atol, "Pa"), b)
        self.fixed_step = None if fixed_step is None else check_positive("fixed_step", fixed_step, "s", scalar=True)
        self.max_steps = check_int("max_steps", max_steps, 1, 10**12)
        self.max_principle_slack = check_positive("max_principle_slack", max_principle_slack, scalar=True)
        self.rest_tolerance = check_range("rest_tolerance", rest_tolerance, 0.0, 1.0, scalar=True)
        self._chunk = max(sc.CHUNK_MIN_STEPS, sc.CHUNK_CELL_STEPS // max(n, 1))
        self._mem = kn.new_memory(b, n, lay.n_held)
        p0 = _per_copy("initial_pressure", check_range("initial_pressure", initial_pressure, high=MAX_GAUGE_PRESSURE_PA,
                                                       unit="Pa gauge"), b)
        x = np.repeat(p0[:, None], n, axis=1)
        m = lay.n_cells
        tank = ~np.isnan(init)
        x[:, m:][tank] = init[tank]
        cell_channel = np.repeat(np.arange(len(lay.channels)), [n for _, _, n in lay.channels])
        floor = np.concatenate([self._par.floor[:, cell_channel], np.repeat(-self._par.pa[:, None], lay.n_free,
                                                                            axis=1)], axis=1)
        self._floor = floor
        if not np.all(x > floor):
            raise ParameterError(f"initial_pressure must be above the floor of every cell and node (-p_atm, and "
                                 f"each channel's collapse pressure, docs/model.md C9), got {show(initial_pressure)}")
        self._mem.x[:] = x
        self._mem.gas[:] = self._masses()[0]
        self._gas0 = np.array([math.fsum(row) for row in self._mem.gas])
        self.t = 0.0
        # switching valves: a position code per copy (an index into the valve's positions;
        # scheduled ones follow the clock), and per valve the open flag of each of its faces
        # at each position
        self._switching = {name: nets[0].components[name] for name in lay.switching}
        self._codes = {name: np.array([v.positions.index(nets[c].components[name].position_at(0.0))
                                       for c in range(b)], dtype=np.int64)
                       for name, v in self._switching.items()}
        self._flags = {name: (np.array(list(paths.values()), dtype=np.int64),
                              np.array([[1.0 if pair in set(v.open_paths(pos)) else 0.0 for pair in paths]
                                        for pos in v.positions]))
                       for name, paths in lay.switching.items() for v in (self._switching[name],)}
        self._fopen = np.ones((b, len(lay.faces)))
        self._apply_positions()
        # per held entry, its pressure at the end of the last interval if it was live then
        # (NaN: not live, or no interval yet): the jump of the next interval's boundary data
        self._last_live = np.full((b, lay.n_held), np.nan)
        # scratch of the compiled per-interval parts
        self._zero = np.ascontiguousarray(self._par.vol[0] == 0.0)
        self._mode = np.zeros((b, lay.n_free), dtype=np.int64)
        self._live = np.zeros((b, lay.n_held), dtype=np.bool_)
        self._scratch = (np.zeros(lay.n_free, dtype=np.int64), np.zeros(lay.n_free, dtype=np.bool_))
        # per held entry, the highest floor of a channel end joined to it (a set pressure must
        # stay above it); the node faces of the regulators, with their held entries
        self._held_floor = np.full((b, lay.n_held), -np.inf)
        for k, (j_in, j_far) in enumerate(zip(lay.ch_in, lay.ch_far)):
            for j in (j_in, j_far):
                if j >= lay.n_free:
                    self._held_floor[:, j - lay.n_free] = np.maximum(self._held_floor[:, j - lay.n_free],
                                                                     self._par.floor[:, k])
        self._initial_held = {k: getattr(self._par, f"held_{k}").copy() for k in HELD_ROWS}
        self._set_points = {}  # name -> what set_pressure needs of it (see _set_point)
        self._regulator_faces = [(e, lay.face_a[e] - lay.n_free) for e, f in enumerate(lay.faces)
                                 if f[3] == FACE_REGULATOR]

    # --- plumbing -----------------------------------------------------------------------
    def _masses(self):
        mval, dm = np.empty_like(self._mem.x), np.empty_like(self._mem.x)
        for c in range(self.batch_size):
            kn.copy_masses(self._mem.x[c], tuple(self._par), tuple(self._top), c, mval[c], dm[c])
        return mval, dm

    def _apply_positions(self):
        for name, (faces, flags) in self._flags.items():
            self._fopen[:, faces] = flags[self._codes[name]]

    def _held_now(self, t):
        """(B, NH) pressure of every held entry at time t (s), Pa gauge."""
        par = self._par
        return kn.held_pressures(self._top.held_kind, par.held_p, par.held_p0, par.held_t0, par.held_lag, t,
                                 np.empty((self.batch_size, self.layout.n_held)))

    def _parts(self):
        """The interval's (open flags (B, E), node modes (B, NF), live held entries (B, NH)),
        compiled for every copy at once (:func:`~pneugym.network._kernel.interval_parts`)."""
        top = self._top
        kn.interval_parts(top.face_a, top.face_b, top.ch_in, top.ch_far, self._zero, self._fopen, self._mode,
                          self._live, *self._scratch)
        return self._fopen, self._mode, self._live

    def _jump(self, held, live, fixed):
        """(B,) the jump of the live boundary pressures at the start of an interval, Pa
        (:func:`~pneugym.network._kernel.boundary_jumps`); 0 with fixed steps."""
        jump = np.zeros(self.batch_size)
        if not fixed:
            top = self._top
            kn.boundary_jumps(self._mem.x, held, self._last_live, live, self._fopen, top.ch_lo, top.ch_n,
                              top.ch_in, top.ch_far, top.face_a, top.face_b, jump)
        return jump

    def _switch_times(self, t0, t1):
        """The reference's: switch times inside (t0, t1), but for those within the clock's
        round-off of an end, which act at that end."""
        tol = switch_resolution(t0, t1)
        return sorted({t for v in self._switching.values() for t, _ in v.schedule if t0 + tol < t < t1 - tol})

    # --- stepping -----------------------------------------------------------------------
    def advance(self, dt: float, *, fixed_step: float | None = None) -> "BatchedNetworkStepper":
        """Advance every copy by ``dt`` s (adaptive, or in steps of ``fixed_step``); the
        interval ends at every scheduled switch. A call advances all copies or none: on a
        failure SolverError names the copy and everything stays as it was."""
        dt = check_positive("dt", dt, "s", scalar=True)
        h = self.fixed_step if fixed_step is None else check_positive("fixed_step", fixed_step, "s", scalar=True)
        h = 0.0 if h is None else float(h)
        t0, t1 = self.t, self.t + float(dt)
        if h > 0.0 and (t1 - t0) > self.max_steps * h:
            raise ParameterError(f"fixed_step={h:g} s would take {(t1 - t0) / h:.3g} steps over this interval of "
                                 f"{t1 - t0:g} s, more than max_steps={self.max_steps:,}: use fixed_step >= "
                                 f"{(t1 - t0) / self.max_steps:.6g} s, a larger max_steps or shorter intervals")
        mem = self._mem
        edges = [t0] + self._switch_times(t0, t1) + [t1]
        # what to put back if the call fails: the kernel keeps the start of an interval itself,
        # so a call of one interval needs no copy of the memory
        saved = ([a.copy() for a in mem] if len(edges) > 2 else None, {k: v.copy() for k, v in self._codes.items()},
                 self._fopen.copy(), self._last_live.copy(), mem.counters.copy())
        entered = False
        settings = (self.rtol, self.atol, h, self.max_principle_slack, self.rest_tolerance, self.max_steps,
                    self._chunk)
        kernel = kn.advance_batch
        top, par = tuple(self._top), tuple(self._par)
        try:
            for a, b in zip(edges[:-1], edges[1:]):
                self._schedule_positions(a + switch_resolution(a, b))  # (a switch just after a acts from a)
                parts = self._parts()
                jump = self._jump(self._held_now(a), parts[2], h > 0.0)
                mem.status[0] = sc.NOT_STARTED
                entered = True
                failed = kernel(top, par, parts, settings, tuple(mem), a, b, jump)
                while failed == -2:
                    failed = kernel(top, par, parts, settings, tuple(mem), a, b, jump)
                if failed >= 0:
                    raise self._solver_error(failed, a, b)
                self._last_live = np.where(parts[2], self._held_now(b), np.nan)
                self.t = b
            self.t = t1
            self._schedule_positions(t1)  # the read-outs see a switch at t1 (as the reference)
        except BaseException:
            if saved[0] is not None:
                for dst, src in zip(mem, saved[0]):
                    dst[...] = src
            elif entered:
                kn.restore(mem)  # (the predictor history is rebuilt by the next call)
                mem.counters[:] = saved[4]
            mem.status.fill(sc.OK)
            self._codes, self._fopen, self._last_live = saved[1:4]
            self.t = t0
            raise
        return self

    def _schedule_positions(self, t):
        changed = False
        for name, v in self._switching.items():
            if v.driven_by == "schedule":  # (the copies share their schedules: one topology)
                code = v.positions.index(v.position_at(t))
                codes = self._codes[name]
                changed |= bool(np.any(codes != code))
                codes[:] = code
        if changed:
            self._apply_positions()

    def _solver_error(self, k, a, b) -> SolverError:
        failure = sc.Failure.from_resume(self._mem.resume[k], self._mem.status[k], a, b, self.max_steps)
        return sc.solver_error(f"network copy {k}", failure, floor="every pressure above its floor",
                               left="Every copy is left as it was before this call.",
                               helps=["a larger rtol", "a shorter dt", "a larger max_steps"])

    # --- valves -------------------------------------------------------------------------
    def set_position(self, valve_name: str, positions) -> None:
        """Set an action-driven Valve22/Valve32 (one position for every copy, or B of them);
        it acts from the next :meth:`advance`."""
        v = self._switching.get(valve_name)
        if v is None:
            raise ParameterError(f"set_position: no switching valve named {valve_name!r}; switching valves: "
                                 f"{', '.join(self._switching) or 'none'}")
        if v.driven_by != "action":
            raise ParameterError(f"set_position: {v.kind} {valve_name!r} follows its schedule, not the action")
        self._codes[valve_name] = position_codes(f"{v.kind} {valve_name!r} position", positions, v.positions,
                                                 self.batch_size)
        self._apply_positions()

    def set_pressure(self, name: str, pressures) -> None:
        """Set the gauge pressure (Pa) of a pressure source, or the set pressure of a regulator
        (one for every copy, or B of them), from now on: it acts from the next
        :meth:`advance`. A source steps (the next advance's first step is shortened as after
        any boundary jump); a regulator's output goes on from what it gives now toward the
        new set pressure with its lag, and its droop scales with the new set pressure. The
        set pressures are part of :meth:`get_state`."""
        par = self._par
        js, label, low = self._set_point(name)
        p = _per_copy(label, pressures, self.batch_size)
        bad = ~((p > low) & (p <= MAX_GAUGE_PRESSURE_PA))
        if bad.any():
            c = int(np.flatnonzero(bad)[0])
            raise ParameterError(f"{label} must be in ({float(low[c]):g}, {MAX_GAUGE_PRESSURE_PA:g}] Pa gauge "
                                 f"(above -p_atm and the collapse pressure of a channel joined to it, "
                                 f"docs/model.md C9), got {p[c]:g}")
        now = self._held_now(self.t)
        for j in js:
            if self._top.held_kind[j] == HELD_REGULATOR:  # its output lags on from what it gives now
                par.held_p0[:, j], par.held_t0[:, j] = now[:, j], self.t
            par.held_p[:, j] = p
        self._set_droop()

    def _set_point(self, name: str):
        """(held entries, label, lowest pressure per copy, Pa gauge) of source or regulator
        ``name`` (kept: set_pressure runs every control step); ParameterError if none."""
        out = self._set_points.get(name)
        if out is None:
            lay = self.layout
            js = [j for j, (_, _, src) in enumerate(lay.held) if src == name]
            comp = self.networks[0].components.get(name)
            if not isinstance(comp, (PressureSource, Regulator)) or not js:
                names = [c.name for c in self.networks[0].of_type(PressureSource, Regulator)]
                raise ParameterError(f"set_pressure: no pressure_source or regulator named {name!r}; they are: "
                                     f"{', '.join(names) or 'none'}")
            field = "pressure_pa" if isinstance(comp, PressureSource) else "set_pressure_pa"
            low = np.maximum(-self._par.pa, self._held_floor[:, js].max(axis=1))
            out = self._set_points[name] = (js, f"{comp.kind} {name!r} {field}", low)
        return out

    def set_source_pressure(self, source_name: str, pressures) -> None:
        """:meth:`set_pressure` of a pressure source (the older name)."""
        if not isinstance(self.networks[0].components.get(source_name), PressureSource):
            names = [c.name for c in self.networks[0].of_type(PressureSource)]
            raise ParameterError(f"set_source_pressure: no pressure_source named {source_name!r}; pressure "
                                 f"sources: {', '.join(names) or 'none'}")
        self.set_pressure(source_name, pressures)

    def _set_droop(self) -> None:
        """Each regulator face's droop scale from its regulator's set pressure now."""
        par = self._par
        for e, j in self._regulator_faces:
            par.face_par[:, e, 1] = REGULATOR_DROOP * (par.held_p[:, j] + par.pa)

    def set_points(self) -> dict:
        """Each pressure source's and regulator's (set) pressure per copy, Pa gauge ((B,) each)."""
        return {src: self._par.held_p[:, j].copy() for j, (_, _, src) in enumerate(self.layout.held)
                if isinstance(self.networks[0].components.get(src), (PressureSource, Regulator))}

    def positions(self) -> dict:
        """Each switching valve's position per copy (a list of B names)."""
        return {name: [self._switching[name].positions[k] for k in codes.tolist()]
                for name, codes in self._codes.items()}

    # --- read-outs ----------------------------------------------------------------------
    def _fluxes(self):
        """Per copy: node faces (E, 3), channel inlet and far faces (K, 3), node pressures."""
        lay = self.layout
        out = []
        for c in range(self.batch_size):
            f = np.zeros(lay.n_unknowns + lay.n_held)
            faces = np.zeros((len(lay.faces), 3))
            ein, eout = np.zeros((len(lay.channels), 3)), np.zeros((len(lay.channels), 3))
            pn = kn.copy_fluxes(self._mem.x[c], tuple(self._par), tuple(self._top), self._fopen[c], c, self.t, f,
                                faces, ein, eout)
            out.append((faces, ein, eout, pn, f))
        return out

    def node_pressure(self, name: str) -> np.ndarray:
        """(B,) pressure (Pa gauge) of a node, free or held (a tank: its node; a regulator:
        its lagged output pressure)."""
        lay = self.layout
        j = lay.node_id.get(name)
        if j is None:
            raise ParameterError(f"no node, tank or regulator named {name!r}")
        if j < lay.n_free:
            return self._mem.x[:, lay.n_cells + j].copy()
        return self._held_now(self.t)[:, j - lay.n_free]

    def node_gas(self, name: str) -> np.ndarray:
        """(B,) gas a free node holds (a tank: its node with the tank's volume), Pa m^3: the
        carried state, so its changes are exactly the node's net inflow (0 for a volumeless
        node; a held node holds no gas of its own and is refused)."""
        lay = self.layout
        j = lay.node_id.get(name)
        if j is None or j >= lay.n_free:
            raise ParameterError(f"no free node or tank named {name!r}")
        return self._mem.gas[:, lay.n_cells + j].copy()

    def channel_pressure(self, name: str) -> np.ndarray:
        """(B, cells) cell pressures of a tube or actuator, Pa gauge."""
        lo, n = self.layout.channel(name)
        return self._mem.x[:, lo:lo + n].copy()

    def bladder_pressures(self, name: str) -> np.ndarray:
        """(B, bladders) pressure at each bladder centre of a BladderActuator (Grid.probe)."""
        p = self.channel_pressure(name)
        if self._grids[0][name].probe_x.size == 0:
            raise ParameterError(f"BatchedNetworkStepper: {name!r} has no bladders (not a BladderActuator)")
        return np.stack([self._grids[c][name].probe(p[c]) for c in range(self.batch_size)])

    def valve_flows(self) -> dict:
        """Each valve's flow (Pa m^3/s, (B,)): a two-port valve in -> out, a Valve32 the net flow
        into ``work``, a regulator what it delivers."""
        lay = self.layout
        per = self._fluxes()
        out = {}
        for e, (name, a, b, _) in enumerate(lay.faces):
            q = np.array([faces[e, 0] for faces, *_ in per])
            sign = -1.0 if (a, b) == ("work", "vent") else 1.0
            out[name] = out.get(name, 0.0) + sign * q
        return out

    def read_sensors(self) -> dict:
        """Each sensor's reading (B,): pressure sensors Pa gauge, flow sensors Pa m^3/s."""
        out = {}
        flows = None
        for s in self.networks[0].of_type(PressureSensor, FlowSensor):
            if isinstance(s, FlowSensor):
                flows = self.valve_flows() if flows is None else flows
                out[s.name] = flows[s.at]
                continue
            target = self.networks[0].components[s.at]
            if isinstance(target, CHANNELS):
                out[s.name] = (self.bladder_pressures(s.at)[:, s.bladder] if s.bladder is not None
                               else self.channel_pressure(s.at)[:, -1])
            else:
                out[s.name] = self.node_pressure(s.at)
        return out

    def _source_names(self):
        return [src for _, _, src in self.layout.held]

    def source_inflows(self) -> dict:
        """Cumulative gas each source, atmosphere and regulator has passed into the network,
        Pa m^3, (B,) each."""
        inflow = self._mem.inflow
        return {name: inflow[:, j, 0] + inflow[:, j, 1] for j, name in enumerate(self._source_names())}

    def total_gas(self) -> np.ndarray:
        """(B,) gas in the network (cells and free nodes), Pa m^3: the carried state."""
        return np.array([math.fsum(np.concatenate([g, lo])) for g, lo in zip(self._mem.gas, self._mem.gas_lo)])

    def source_inflow(self) -> np.ndarray:
        """(B,) gas all held nodes have passed into the network, Pa m^3."""
        return np.array([math.fsum(row.ravel()) for row in self._mem.inflow])

    def mass_balance_error(self) -> np.ndarray:
        """(B,) (gas now - gas at the start - source inflow) / max(gas at the start, gas now),
        each summed exactly."""
        mem = self._mem
        now = self.total_gas()
        return np.array([math.fsum([*mem.gas[c], *mem.gas_lo[c], -self._gas0[c], *(-mem.inflow[c].ravel())])
                         / max(self._gas0[c], now[c]) for c in range(self.batch_size)])

    def gas_consistency_error(self) -> np.ndarray:
        """(B,) largest |m(x) - carried gas| / carried gas over the cells and the nodes with a
        volume (Newton's tolerance, not mass loss)."""
        mval, _ = self._masses()
        keep = np.ones(self.n_unknowns, bool)
        keep[self.layout.n_cells:] = self._par.vol[0] > 0
        gap = np.abs(mval - self._mem.gas)[:, keep] / self._mem.gas[:, keep]
        return gap.max(axis=1)

    def stats(self) -> dict:
        """Work summed over the copies: accepted steps, rejected attempts, Newton corrections
        (outer), the most in one step (both stages; the most over copies), linear solves
        (Newton, settling, error estimates) and flux evaluations (the settling's included)."""
        cnt = self._mem.counters
        return {"steps": int(cnt[:, sc.N_STEPS].sum()), "rejected": int(cnt[:, sc.N_REJECTED].sum()),
                "newton_iterations": int(cnt[:, sc.N_NEWTON].sum()),
                "max_newton_per_step": int(self._mem.state[:, kn.NS_MAX_NEWTON].max()),
                "linear_solves": int(cnt[:, kn.N_SOLVES].sum()),
                "flux_evaluations": int(cnt[:, sc.N_FLUXES].sum())}

    def copy_stats(self) -> list:
        """:meth:`stats` of each copy on its own (a list of B dicts)."""
        cnt, most = self._mem.counters, self._mem.state[:, kn.NS_MAX_NEWTON]
        return [{"steps": int(cnt[c, sc.N_STEPS]), "rejected": int(cnt[c, sc.N_REJECTED]),
                 "newton_iterations": int(cnt[c, sc.N_NEWTON]), "max_newton_per_step": int(most[c]),
                 "linear_solves": int(cnt[c, kn.N_SOLVES]), "flux_evaluations": int(cnt[c, sc.N_FLUXES])}
                for c in range(self.batch_size)]

    # --- state --------------------------------------------------------------------------
    def copy_state(self, c: int) -> dict:
        """The :meth:`get_state` of copy ``c`` alone: the state of a one-copy stepper of its
        network (JSON-able), which goes on bit for bit from it."""
        c = check_int("copy", c, 0, self.batch_size - 1)
        full = self.get_state()
        out = {k: v[c:c + 1] for k, v in full.items() if k not in ("t", "positions", "held")}
        out["t"] = full["t"]
        for table in ("positions", "held"):
            out[table] = {name: rows[c:c + 1] for name, rows in full[table].items()}
        return out

    def get_state(self) -> dict:
        """Everything :meth:`set_state` needs to go on bit for bit (JSON-able)."""
        mem = self._mem
        return {"t": self.t, "x": mem.x.tolist(), "gas": mem.gas.tolist(), "gas_lo": mem.gas_lo.tolist(),
                "state": mem.state.tolist(), "inflow": mem.inflow.tolist(), "counters": mem.counters.tolist(),
                "gas0": self._gas0.tolist(), "positions": self.positions(),
                "held": {k: getattr(self._par, f"held_{k}").tolist() for k in HELD_ROWS},
                "last_live": [[None if np.isnan(v) else float(v) for v in row] for row in self._last_live]}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` dict of a stepper of the same networks, after
        checking every field; ParameterError naming the field."""
        arrays, counters, positions, last = self._checked_state(state)
        held = self._checked_held(state, arrays["t"])
        mem = self._mem
        mem.x[:], mem.gas[:], mem.gas_lo[:] = arrays["x"], arrays["gas"], arrays["gas_lo"]
        mem.state[:], mem.inflow[:], self._gas0[:] = arrays["state"], arrays["inflow"], arrays["gas0"]
        if counters is not None:
            mem.counters[:] = counters
        self.t = arrays["t"]
        self._codes = positions
        self._apply_positions()
        self._last_live = last
        for k, row in held.items():
            getattr(self._par, f"held_{k}")[:] = row
        self._set_droop()

    def _checked_state(self, state):
        """The fields of ``state`` as arrays, each checked: finite, of this stepper's shape,
        pressures above the floor, gas positive and held by the pressures, counts integers."""
        mem, n = self._mem, self.n_unknowns
        check_table("state", state, STATE_FIELDS, STATE_OPTIONAL)
        out = {"t": check_range("state t", state["t"], 0.0, MAX_STATE_TIME_S, unit="s", scalar=True),
               "x": check_array("state x", state["x"], mem.x.shape, self._floor, low_open=True, unit="Pa gauge")}
        vol = np.ones(n, bool)
        vol[self.layout.n_cells:] = self._par.vol[0] > 0
        # a cell or a node with a volume holds gas; a zero-volume node's is round-off
        out["gas"] = check_array("state gas", state["gas"], mem.gas.shape, np.where(vol, 0.0, -math.inf),
                                 low_open=True, unit="Pa m^3")
        for k, shape, low in (("gas_lo", mem.gas_lo.shape, -math.inf), ("state", mem.state.shape, 0.0),
                              ("inflow", mem.inflow.shape, -math.inf), ("gas0", self._gas0.shape, 0.0)):
            out[k] = check_array(f"state {k}", state[k], shape, low, low_open=k == "gas0")
        counters = None if "counters" not in state else check_counts("state counters", state["counters"],
                                                                      mem.counters.shape)
        self._check_gas(out, vol)
        return out, counters, self._checked_positions(state["positions"]), self._checked_last(state)

    def _check_gas(self, out, vol) -> None:
        """The carried gas against the pressures (:data:`STATE_GAS_TOL`) and against the
        start and the inflow (:data:`STATE_BALANCE_TOL`)."""
        for c in range(self.batch_size):
            mval, dm = np.empty(self.n_unknowns), np.empty(self.n_unknowns)
            kn.copy_masses(out["x"][c], tuple(self._par), tuple(self._top), c, mval, dm)
            gas = out["gas"][c]
            gap = np.abs(mval - gas)[vol] / gas[vol]
            if gap.size and not gap.max() <= STATE_GAS_TOL:
                raise ParameterError(f"state: copy {c}'s carried gas does not match its pressures x (relative "
                                     f"gap {gap.max():.3g}, at most {STATE_GAS_TOL:g}): gas or x was changed")
            if not compensation_is_round_off(gas, out["gas_lo"][c]):
                raise ParameterError(f"state gas_lo: copy {c}'s compensation terms must be below "
                                     f"{STATE_COMPENSATION_TOL:g} of its gas (they are round-off)")
            now = math.fsum([*gas, *out["gas_lo"][c]])
            imbalance = math.fsum([now, -out["gas0"][c], *(-out["inflow"][c].ravel())])
            if not abs(imbalance) <= STATE_BALANCE_TOL * max(out["gas0"][c], now):
                raise ParameterError(f"state: copy {c}'s gas - gas0 - inflow = {imbalance:.3g} Pa m^3, more than "
                                     f"{STATE_BALANCE_TOL:g} of its gas: gas0 or inflow was changed")

    def _checked_positions(self, positions) -> dict:
        check_table("state positions", positions, tuple(self._switching))
        out = {}
        for name, v in self._switching.items():
            items = positions[name]
            if not isinstance(items, list) or len(items) != self.batch_size:
                raise ParameterError(f"state positions.{name} must be a list of {self.batch_size} positions, "
                                     f"got {show(items)}")
            out[name] = position_codes(f"state positions.{name}", items, v.positions, self.batch_size)
        return out

    def _checked_held(self, state, t) -> dict:
        """The set pressures of ``state`` (the networks' own where it has none), checked."""
        table = state.get("held")
        if table is None:
            return {k: self._initial_held[k] for k in HELD_ROWS}
        check_table("state held", table, HELD_ROWS)
        shape, par = self._par.held_p.shape, self._par
        low = np.maximum(-par.pa[:, None], self._held_floor)
        atm_low = np.broadcast_to(-par.pa[:, None], shape)
        out = {"p": check_array("state held.p", table["p"], shape, low, MAX_GAUGE_PRESSURE_PA, low_open=True,
                                unit="Pa gauge"),
               "p0": check_array("state held.p0", table["p0"], shape, atm_low, MAX_GAUGE_PRESSURE_PA,
                                 low_open=True, unit="Pa gauge"),
               "t0": check_array("state held.t0", table["t0"], shape, 0.0, t, unit="s")}
        fixed = self._top.held_kind != HELD_REGULATOR
        if np.any(out["p0"][:, fixed] != 0.0) or np.any(out["t0"][:, fixed] != 0.0):
            raise ParameterError("state held: p0 and t0 of a pressure source or the atmosphere must be 0 "
                                 "(only a regulator's output lags)")
        atm = [j for j, (_, _, src) in enumerate(self.layout.held)
               if not isinstance(self.networks[0].components.get(src), (PressureSource, Regulator))]
        if np.any(out["p"][:, atm] != self._initial_held["p"][:, atm]):
            raise ParameterError("state held.p: the atmosphere's pressure is its network's (0 Pa gauge)")
        return out

    def _checked_last(self, state) -> np.ndarray:
        rows = state.get("last_live")
        if rows is None:
            return np.full_like(self._last_live, np.nan)
        shape = self._last_live.shape
        if not isinstance(rows, list) or len(rows) != shape[0] or not all(
                isinstance(r, list) and len(r) == shape[1] for r in rows):
            raise ParameterError(f"state last_live must be {shape[0]} lists of {shape[1]} pressures (Pa "
                                 f"gauge) or nulls, got {show(rows)}")
        nulls = np.array([[v is None for v in r] for r in rows], bool).reshape(shape)
        vals = [[0.0 if v is None else v for v in r] for r in rows]
        out = check_array("state last_live", vals, shape, unit="Pa gauge")
        out[nulls] = np.nan
        return out

def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel on a small network (a source, an
    orifice, a node and a 2-cell tube), so that a timed run measures the solver."""
    from pneugym.network.components import Node, Orifice, PressureSource, Tube

    net = Network()
    net.add(PressureSource("src", 1e4), Node("supply"), Orifice("orifice", C=1e-9), Node("end", 1e-9),
            Tube("tube", 0.01, 1e-3, rigid=True, cells=2, far_end="sealed"))
    net.connect("src.out", "supply").connect("orifice.in", "supply").connect("orifice.out", "end")
    net.connect("tube.inlet", "end")
    st = BatchedNetworkStepper(net, batch=2)
    st.advance(1e-3)
    st.advance(1e-3, fixed_step=5e-4)
    st.valve_flows()


__all__ = ["BatchedNetworkStepper", "warm_up"]
