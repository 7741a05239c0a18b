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
    check_choice,
    check_finite,
    check_int,
    check_positive,
    check_range,
    show,
)
from pneugym.fluid import scheme as sc
from pneugym.network import _kernel as kn
from pneugym.network._tables import build
from pneugym.network.components import (
    CHANNELS,
    FlowSensor,
    PressureSensor,
    Tank,
)
from pneugym.network.description import Network

#: Most unknowns of one batch (copies x (cells + nodes)).
MAX_BATCH_UNKNOWNS = 10_000_000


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
    parallel : spread the copies over numba's threads (default False, as FluidStepper)
    """

    def __init__(self, networks_or_network, *, batch=None, rtol=1e-4, atol=None, fixed_step=None,
                 initial_pressure=0.0, max_steps: int = sc.MAX_STEPS_PER_CALL,
                 max_principle_slack: float = 1.0, parallel: bool = False):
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
        if not isinstance(parallel, (bool, np.bool_)):
            raise ParameterError(f"parallel must be True or False, got {parallel!r}")
        self.parallel = bool(parallel)
        self._chunk = max(sc.CHUNK_MIN_STEPS, sc.CHUNK_CELL_STEPS // max(n, 1))
        self._mem = kn.new_memory(b, n, lay.n_held)
        p0 = _per_copy("initial_pressure", initial_pressure, b)
        x = np.repeat(p0[:, None], n, axis=1)
        m = lay.n_cells
        tank = ~np.isnan(init)
        x[:, m:][tank] = init[tank]
        floor = -self._par.pa[:, None]
        if not np.all(x[:, m:] > floor) or not all(np.all(x[c, lo:lo + k] > self._par.floor[c, i])
                                                   for c in range(b) for i, (_, lo, k) in enumerate(lay.channels)):
            raise ParameterError("initial_pressure must be above -p_atm and every channel's collapse pressure "
                                 f"(docs/model.md C9), got {show(initial_pressure)}")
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
        self._last_open = None      # the open flags at the end of the last call (None: no call yet)
        self._last_held = None      # the held pressures at the end of the last call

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

    def _jump(self, held):
        """(B,) the jump of the boundary data at the start of a call, Pa: of each held
        pressure since the last call, and across each face that has just opened (on the
        first call: every face that touches a held node), as FluidStepper's inlet jump."""
        lay, x = self.layout, self._mem.x
        pn = self._node_pressures(held)
        nf = lay.n_free
        jump = np.zeros(self.batch_size)
        if self._last_held is not None and held.size:
            jump = np.max(np.abs(held - self._last_held), axis=1)
        first = self._last_open is None
        for k, (_, lo, n) in enumerate(lay.channels):
            for j, cell in ((lay.ch_in[k], lo), (lay.ch_far[k], lo + n - 1)):
                if j >= nf and first:
                    jump = np.maximum(jump, np.abs(pn[:, j] - x[:, cell]))
        for e in range(len(lay.faces)):
            a, b = lay.face_a[e], lay.face_b[e]
            opened = self._fopen[:, e] > 0 if first else (self._fopen[:, e] > 0) & (self._last_open[:, e] == 0)
            if first and a < nf and b < nf:
                continue
            jump = np.where(opened, np.maximum(jump, np.abs(pn[:, a] - pn[:, b])), jump)
        return jump

    def _switch_times(self, t0, t1):
        times = sorted({t for v in self._switching.values() for t, _ in v.schedule if t0 < t < t1})
        return times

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
                 self._last_open, self._last_held)
        edges = [t0] + self._switch_times(t0, t1) + [t1]
        settings = (self.rtol, self.atol, h, self.max_principle_slack, self.max_steps, self._chunk)
        kernel = kn.advance_batch_parallel if self.parallel else kn.advance_batch
        top, par = tuple(self._top), tuple(self._par)
        try:
            for a, b in zip(edges[:-1], edges[1:]):
                self._schedule_positions(a)
                held = self._held_now(a)
                jump = self._jump(held)
                mem.status[0] = sc.NOT_STARTED
                failed = kernel(top, par, self._fopen, settings, tuple(mem), a, b, jump)
                while failed == -2:
                    failed = kernel(top, par, self._fopen, settings, tuple(mem), a, b, jump)
                if failed >= 0:
                    raise self._solver_error(failed, a, b)
                self._last_open = self._fopen.copy()
                self._last_held = self._held_now(b)
            self.t = t1
        except BaseException:
            for dst, src in zip(mem, saved[0]):
                dst[...] = src
            mem.status.fill(sc.OK)
            self._position, self._fopen, self._last_open, self._last_held = saved[1:]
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
        """(B,) pressure of a node, free or held, or of a tank's node (Pa gauge)."""
        lay = self.layout
        comp = self.networks[0].components.get(name)
        if isinstance(comp, Tank):
            name = self.networks[0].node_of(name, "out")
        if name not in lay.node_id or name.endswith(".internal"):
            raise ParameterError(f"no node or tank named {name!r}")
        j = lay.node_id[name]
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
        """(B,) (gas now - gas at the start - source inflow) / gas at the start, each summed exactly."""
        mem = self._mem
        return np.array([math.fsum([*mem.gas[c], *mem.gas_lo[c], -self._gas0[c], *(-mem.inflow[c].ravel())])
                         / self._gas0[c] for c in range(self.batch_size)])

    def gas_consistency_error(self) -> np.ndarray:
        """(B,) largest |m(x) - carried gas| / carried gas over the cells and the nodes with a
        volume (Newton's tolerance, not mass loss)."""
        mval, _ = self._masses()
        keep = np.ones(self.n_unknowns, bool)
        keep[self.layout.n_cells:] = self._par.vol[0] > 0
        gap = np.abs(mval - self._mem.gas)[:, keep] / self._mem.gas[:, keep]
        return gap.max(axis=1)

    def stats(self) -> dict:
        """Work summed over the copies: steps, rejected, newton_iterations,
        max_newton_per_step (the most over copies), linear_solves."""
        cnt = self._mem.counters
        return {"steps": int(cnt[:, sc.N_STEPS].sum()), "rejected": int(cnt[:, sc.N_REJECTED].sum()),
                "newton_iterations": int(cnt[:, sc.N_NEWTON].sum()),
                "max_newton_per_step": int(self._mem.state[:, kn.NS_MAX_NEWTON].max()),
                "linear_solves": int(cnt[:, kn.N_SOLVES].sum())}

    # --- state --------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything :meth:`set_state` needs to go on bit for bit (JSON-able)."""
        mem = self._mem
        return {"t": self.t, "x": mem.x.tolist(), "gas": mem.gas.tolist(), "gas_lo": mem.gas_lo.tolist(),
                "state": mem.state.tolist(), "inflow": mem.inflow.tolist(), "counters": mem.counters.tolist(),
                "gas0": self._gas0.tolist(), "positions": self.positions(),
                "last_open": None if self._last_open is None else self._last_open.tolist(),
                "last_held": None if self._last_held is None else self._last_held.tolist()}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` dict of a stepper of the same networks."""
        mem = self._mem
        try:
            arrays = {k: np.asarray(state[k], dtype=float) for k in ("x", "gas", "gas_lo", "state", "inflow", "gas0")}
            for k, ref in (("x", mem.x), ("gas", mem.gas), ("gas_lo", mem.gas_lo), ("state", mem.state),
                           ("inflow", mem.inflow), ("gas0", self._gas0)):
                if arrays[k].shape != ref.shape:
                    raise ParameterError(f"set_state: {k} must have shape {ref.shape}, got {arrays[k].shape}")
            positions = state["positions"]
            t = float(state["t"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ParameterError(f"set_state: not a state of this stepper ({exc})") from None
        for name in self._switching:
            if name not in positions:
                raise ParameterError(f"set_state: no position for valve {name!r}")
        mem.x[:], mem.gas[:], mem.gas_lo[:] = arrays["x"], arrays["gas"], arrays["gas_lo"]
        mem.state[:], mem.inflow[:], self._gas0[:] = arrays["state"], arrays["inflow"], arrays["gas0"]
        mem.counters[:] = np.asarray(state.get("counters", mem.counters), dtype=np.int64)
        self.t = t
        self._position = {name: list(positions[name]) for name in self._switching}
        self._apply_positions()
        lo, lh = state.get("last_open"), state.get("last_held")
        self._last_open = None if lo is None else np.asarray(lo, float)
        self._last_held = None if lh is None else np.asarray(lh, float)


__all__ = ["BatchedNetworkStepper"]
