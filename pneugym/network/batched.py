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
from pneugym.network._assembly import switch_resolution
from pneugym.network._tables import HELD_FIXED, build
from pneugym.network.components import (
    CHANNELS,
    FlowSensor,
    PressureSensor,
    PressureSource,
)
from pneugym.network.description import Network

#: Most unknowns of one batch (copies x (cells + nodes)).
MAX_BATCH_UNKNOWNS = 10_000_000
#: The fields of a :meth:`BatchedNetworkStepper.get_state` (counters and last_live may be
#: left out).
STATE_FIELDS = ("t", "x", "gas", "gas_lo", "state", "inflow", "gas0", "positions")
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
        # switching valves: positions per copy (scheduled ones follow the clock)
        self._switching = {name: net_v for name, net_v in
                           ((v, nets[0].components[v]) for v in lay.switching)}
        self._position = {name: [nets[c].components[name].position_at(0.0) for c in range(b)]
                          for name in self._switching}
        self._fopen = np.ones((b, len(lay.faces)))
        self._apply_positions()
        # per held entry, its pressure at the end of the last interval if it was live then
        # (NaN: not live, or no interval yet): the jump of the next interval's boundary data
        self._last_live = np.full((b, lay.n_held), np.nan)

    # --- plumbing -----------------------------------------------------------------------
    def _masses(self):
        mval, dm = np.empty_like(self._mem.x), np.empty_like(self._mem.x)
        for c in range(self.batch_size):
            kn.copy_masses(self._mem.x[c], tuple(self._par), tuple(self._top), c, mval[c], dm[c])
        return mval, dm

    def _apply_positions(self):
        for name, paths in self.layout.switching.items():
            for c in range(self.batch_size):
                open_ = set(self._switching[name].open_paths(self._position[name][c]))
                for pair, e in paths.items():
                    self._fopen[c, e] = 1.0 if pair in open_ else 0.0

    def _held_now(self, t):
        top, par = self._top, self._par
        out = np.empty((self.batch_size, self.layout.n_held))
        for c in range(self.batch_size):
            for j in range(self.layout.n_held):
                out[c, j] = kn.held_pressure(int(top.held_kind[j]), par.held_p[c, j], par.held_p0[c, j],
                                             par.held_lag[c, j], t)
        return out

    def _node_pressures(self, held):
        """(B, NF + NH) pressures of every node (free from the state, held given)."""
        return np.concatenate([self._mem.x[:, self.layout.n_cells:], held], axis=1)

    def _parts(self):
        """The interval's (open flags (B, E), node modes (B, NF), live held entries (B, NH)):
        a held entry is live when an open face touches it; a zero-volume node is settled,
        or pinned when its group (zero-volume nodes joined by open faces) has no open face
        to anything that holds gas or a pressure (the reference's ``_interval_parts``)."""
        lay = self.layout
        nf, nh = lay.n_free, lay.n_held
        zero = self._par.vol[0] == 0.0
        b = self.batch_size
        mode = np.zeros((b, nf), dtype=np.int64)
        live = np.zeros((b, nh), dtype=np.bool_)
        ends = [j for j in lay.ch_in] + [j for j in lay.ch_far if j >= 0]
        for c in range(b):
            faces = [(a, q) for e, (a, q) in enumerate(zip(lay.face_a, lay.face_b)) if self._fopen[c, e] > 0]
            for j in ends + [a for f in faces for a in f]:
                if j >= nf:
                    live[c, j - nf] = True
            parent = list(range(nf))

            def root(j):
                while parent[j] != j:
                    j = parent[j]
                return j

            for a, q in faces:
                if a < nf and q < nf and zero[a] and zero[q]:
                    parent[root(a)] = root(q)
            anchored = set()
            for j in ends:
                if j < nf and zero[j]:
                    anchored.add(root(j))
            for a, q in faces:
                for near, far in ((a, q), (q, a)):
                    if near < nf and zero[near] and not (far < nf and zero[far]):
                        anchored.add(root(near))
            for j in range(nf):
                if zero[j]:
                    mode[c, j] = kn.ZERO_SETTLED if root(j) in anchored else kn.ZERO_PINNED
        return self._fopen, mode, live

    def _jump(self, held, live, fixed):
        """(B,) the jump of the live boundary pressures at the start of an interval, Pa: for a
        held entry live in the last interval too, its change since; for one newly live, its
        difference to the pressures at the other ends of its open faces (FluidStepper's
        inlet jump, entry by entry; the reference's ``_jump``). 0 with fixed steps."""
        lay, x = self.layout, self._mem.x
        b, nf = self.batch_size, lay.n_free
        jump = np.zeros(b)
        if fixed:
            return jump
        pn = self._node_pressures(held)
        for c in range(b):
            for j in np.flatnonzero(live[c]):
                last = self._last_live[c, j]
                if not np.isnan(last):
                    jump[c] = max(jump[c], abs(held[c, j] - last))
                    continue
                node = nf + j
                others = [x[c, lo] for k, (_, lo, _) in enumerate(lay.channels) if lay.ch_in[k] == node]
                others += [x[c, lo + n - 1] for k, (_, lo, n) in enumerate(lay.channels) if lay.ch_far[k] == node]
                for e, (a, q) in enumerate(zip(lay.face_a, lay.face_b)):
                    if self._fopen[c, e] > 0 and node in (a, q):
                        others.append(pn[c, q if a == node else a])
                if others:
                    jump[c] = max(jump[c], float(np.max(np.abs(held[c, j] - np.array(others)))))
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
        saved = ([a.copy() for a in mem], {k: list(v) for k, v in self._position.items()}, self._fopen.copy(),
                 self._last_live.copy())
        edges = [t0] + self._switch_times(t0, t1) + [t1]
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
            for dst, src in zip(mem, saved[0]):
                dst[...] = src
            mem.status.fill(sc.OK)
            self._position, self._fopen, self._last_live = saved[1:]
            self.t = t0
            raise
        return self

    def _schedule_positions(self, t):
        changed = False
        for name, v in self._switching.items():
            if v.driven_by == "schedule":
                for c in range(self.batch_size):
                    pos = self.networks[c].components[name].position_at(t)
                    changed |= pos != self._position[name][c]
                    self._position[name][c] = pos
        if changed:
            self._apply_positions()

    def _solver_error(self, k, a, b) -> SolverError:
        rs = self._mem.resume[k]
        code = int(self._mem.status[k])
        what = {sc.FAILED_TOO_MANY_STEPS: f"it needed more than max_steps={self.max_steps:,} step attempts",
                sc.FAILED_BELOW_FLOOR: f"no step kept every pressure above its floor (one reached "
                                       f"{float(rs[sc.RS_WORST_FLOOR]):.6g} Pa)",
                sc.FAILED_STEP_TOO_SMALL: "the step fell below the time resolution of the interval ("
                + {sc.REJ_NEWTON: "Newton did not converge", sc.REJ_ERROR: "the error test kept failing",
                   sc.REJ_MAX_PRINCIPLE: "steps overshot the range of the held pressures",
                   sc.REJ_FLOOR: "steps took a pressure below its floor"}.get(int(rs[sc.RS_REASON]),
                                                                                "steps kept failing") + ")"}
        return SolverError(f"network copy {k}: the solve from t={a:g} s to t={b:g} s stopped at "
                           f"t={a + float(rs[sc.RS_T]):.9g} s after {int(rs[sc.RS_ATTEMPTS]):,} step attempts "
                           f"(last step tried {float(rs[sc.RS_H_TRIED]):.3g} s): {what.get(code, 'failed')}. "
                           f"Every copy is left as it was before this call. What may help: a larger rtol, "
                           f"a shorter dt, a larger max_steps.")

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
        b = self.batch_size
        items = [positions] * b if isinstance(positions, str) else list(positions)
        if len(items) != b:
            raise ParameterError(f"set_position {valve_name!r}: give one position or {b}, got {len(items)}")
        items = [check_choice(f"{v.kind} {valve_name!r} position", p, v.positions) for p in items]
        self._position[valve_name] = items
        self._apply_positions()

    def set_source_pressure(self, source_name: str, pressures) -> None:
        """Set a pressure source's gauge pressure, Pa (one for every copy, or B of them): a step
        that acts from the next :meth:`advance` (whose first step is shortened as after any
        boundary jump). The new pressure is not part of :meth:`get_state`."""
        comp = self.networks[0].components.get(source_name)
        js = [j for j, (_, kind, src) in enumerate(self.layout.held) if src == source_name and kind == HELD_FIXED]
        if not isinstance(comp, PressureSource) or not js:
            names = [c.name for c in self.networks[0].of_type(PressureSource)]
            raise ParameterError(f"set_source_pressure: no pressure_source named {source_name!r}; pressure "
                                 f"sources: {', '.join(names) or 'none'}")
        p = _per_copy(f"pressure_source {source_name!r} pressure_pa", pressures, self.batch_size)
        bad = ~((p > -self._par.pa) & (p <= MAX_GAUGE_PRESSURE_PA))
        if bad.any():
            c = int(np.flatnonzero(bad)[0])
            raise ParameterError(f"pressure_source {source_name!r} pressure_pa must be in (-p_atm = "
                                 f"{-float(self._par.pa[c]):g}, {MAX_GAUGE_PRESSURE_PA:g}] Pa gauge, got {p[c]:g}")
        for j in js:
            self._par.held_p[:, j] = p

    def positions(self) -> dict:
        """Each switching valve's position per copy (a list of B names)."""
        return {name: list(p) for name, p in self._position.items()}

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
        out = {k: v[c:c + 1] for k, v in full.items() if k not in ("t", "positions")}
        out["t"] = full["t"]
        out["positions"] = {name: p[c:c + 1] for name, p in full["positions"].items()}
        return out

    def get_state(self) -> dict:
        """Everything :meth:`set_state` needs to go on bit for bit (JSON-able)."""
        mem = self._mem
        return {"t": self.t, "x": mem.x.tolist(), "gas": mem.gas.tolist(), "gas_lo": mem.gas_lo.tolist(),
                "state": mem.state.tolist(), "inflow": mem.inflow.tolist(), "counters": mem.counters.tolist(),
                "gas0": self._gas0.tolist(), "positions": self.positions(),
                "last_live": [[None if np.isnan(v) else float(v) for v in row] for row in self._last_live]}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` dict of a stepper of the same networks, after
        checking every field; ParameterError naming the field."""
        arrays, counters, positions, last = self._checked_state(state)
        mem = self._mem
        mem.x[:], mem.gas[:], mem.gas_lo[:] = arrays["x"], arrays["gas"], arrays["gas_lo"]
        mem.state[:], mem.inflow[:], self._gas0[:] = arrays["state"], arrays["inflow"], arrays["gas0"]
        if counters is not None:
            mem.counters[:] = counters
        self.t = arrays["t"]
        self._position = positions
        self._apply_positions()
        self._last_live = last

    def _checked_state(self, state):
        """The fields of ``state`` as arrays, each checked: finite, of this stepper's shape,
        pressures above the floor, gas positive and held by the pressures, counts integers."""
        mem, n = self._mem, self.n_unknowns
        check_table("state", state, STATE_FIELDS, ("counters", "last_live"))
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
            out[name] = [check_choice(f"state positions.{name}[{c}]", p, v.positions) for c, p in enumerate(items)]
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
