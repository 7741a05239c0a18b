"""The readable reference stepper of a network (numpy): the specification the compiled
network kernel transcribes (docs/network.md, "The network stepper").

**Unknowns and faces** (:mod:`pneugym.network._assembly`): x holds every channel's cell
pressures, then every free node's pressure (Pa gauge); held entries (sources, the
atmosphere, each regulator's lagged output) follow in ``P = [x, held]``. Every flux is a
face a -> b of P with F and its two derivatives, subtracted from a and added to b.

**Time scheme**: FluidStepper's (:mod:`pneugym.fluid.scheme`, :mod:`pneugym.fluid._reference`),
over the whole network: SDIRK2 in mass form, the same predictors, Newton tolerances,
verdicts and linearised acceptance, the error estimate filtered through the stage-2 Newton
matrix and weighed by gas capacity, the step controller, maximum-principle rejection, the
floor test, the rest test and the step after a boundary jump. The Newton matrix
dm/dx - G h df/dx (tridiagonal channel blocks coupled through the node unknowns) is solved
exactly by a sparse direct solve.

**Zero-volume nodes** are algebraic rows (no gas, dm/dp = 0: their inflows sum to zero).
Before each residual evaluation their pressures are *settled*: Newton on their rows alone,
each iterate clipped to the range of the pressures at the other ends of its open faces,
to round-off. The outer Newton step is then the one of the network with these nodes
eliminated exactly, so a valve -> zero-volume node -> channel gives FluidStepper's "valve"
boundary to round-off. Their residual counts in pressure units through the Newton
matrix's diagonal, and their error-estimate weight is 0.

**Intervals**: :meth:`NetworkStepper.advance` ends intervals at every schedule switch
time; a valve's position (schedule or :meth:`~NetworkStepper.set_position`) is constant
within one, and each interval is one FluidStepper ``advance`` call (its own predictor
history, the step carried over between calls).

**Mass**: the carried state is the gas of every unknown (compensated sums), updated from
the accepted stages' fluxes; what each held entry passes is integrated with the same
weights (double-double), so gas minus source inflow is constant to round-off.
"""

from __future__ import annotations

import copy
import math
import warnings
from collections import namedtuple

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import spsolve

from pneugym.errors import (
    MAX_COUNT,
    ParameterError,
    check_array,
    check_choice,
    check_int,
    check_positive,
    check_range,
    check_table,
)
from pneugym.fluid import scheme as sc
from pneugym.fluid.laws import MAX_GAUGE_PRESSURE_PA
from pneugym.network._assembly import (
    FACE_PATH,
    build_layout,
    face_fluxes,
    gross_flux,
    held_pressures,
    masses,
    net_inflow,
    open_flags,
    switch_resolution,
)
from pneugym.network.components import (
    CHANNELS,
    CheckValve,
    FlowSensor,
    PressureSensor,
    PressureSource,
    Regulator,
    Valve32,
)

#: Settling the zero-volume nodes stops when the last correction moved none by more than
#: this fraction of its absolute pressure (Newton converges quadratically, so the pressures
#: are then at round-off) or after SETTLE_MAX_ITER corrections.
SETTLE_TOL = 1e-13
SETTLE_MAX_ITER = 50
#: Attempts, accepted and rejected steps, ... kept by :meth:`NetworkStepper.stats`.
STAT_NAMES = ("steps", "rejected", "newton_iterations", "max_newton_per_step", "linear_solves",
              "flux_evaluations")
#: The attributes that hold the state (what :meth:`NetworkStepper.advance` puts back when it
#: fails).
_STATE_ATTRS = ("x", "_gas", "_gas_lo", "_inflow", "_total", "_action", "t", "_gas0", "_h_last", "_jump_const",
                "_overshoot", "_last_live", "_stats")
#: The fields of a :meth:`NetworkStepper.get_state`.
STATE_FIELDS = ("t", "x", "gas", "gas_lo", "gas0", "inflow", "total_inflow", "positions", "h_last",
                "jump_const", "overshoot", "last_live", "stats")
#: The rows of a state's ``held`` table (may be left out: the network's own): each held
#: entry's set pressure (Pa gauge), a regulator's output when it was set (Pa gauge), and the
#: time it was set (s).
HELD_ROWS = ("p", "p0", "t0")

#: One evaluation of the network: faces (F, dF/dp_a, dF/dp_b), net inflow f and gross
#: flux over P, the Newton matrix A (sparse, over x) and its diagonal.
Evaluation = namedtuple("Evaluation", "F da db f gross A diag")
#: A solved stage: pressures x, net inflow f over P (unknown rows with the linearised
#: correction of an accepted update; held rows without it), the held rows' correction
#: df_held, the Newton matrix A of the last evaluation, and the corrections made.
Stage = namedtuple("Stage", "x f df_held A iterations")
#: The fixed parts of one interval: open flags per face, live held entries, zero-volume
#: rows that are settled and the rows that are pinned (a zero-volume group with no open
#: face to anything else).
Interval = namedtuple("Interval", "flags live settle pinned zero")


class NetworkStepper:
    """Advance one network in time (numpy reference; docs/network.md).

    network : a validated :class:`~pneugym.network.Network`
    rtol : relative tolerance of the local error per step (atol: rtol times the pressure
        scale of each interval, as FluidStepper's default)
    fixed_step : default step (s) for :meth:`advance`; None: adaptive steps
    initial_pressure : gauge pressure of every cell and free node at the start (Pa); a node
        joined to tanks starts at their (volume-weighted) initial pressure
    max_steps : step attempts one interval may take before a SolverError
    """

    def __init__(self, network, *, rtol: float = 1e-4, fixed_step: float | None = None,
                 initial_pressure: float = 0.0, max_steps: int = sc.MAX_STEPS_PER_CALL):
        network.validate()
        self.network = network
        self.layout = lay = build_layout(network)
        self.p_atm = lay.p_atm
        self.rtol = check_range("rtol", rtol, 1e-12, 1.0, scalar=True)
        self.fixed_step = None if fixed_step is None else _positive_step(fixed_step)
        self.max_steps = check_int("max_steps", max_steps, 1, 10**12)
        p0 = check_range("initial_pressure", initial_pressure, high=MAX_GAUGE_PRESSURE_PA, unit="Pa gauge", scalar=True)
        x = np.full(lay.n_unknowns, float(p0))
        for name, p in lay.start.items():
            x[lay.index[name]] = p
        self._floor = lay.floor
        bad = ~(x > self._floor)
        if bad.any():
            raise ParameterError(f"NetworkStepper: initial_pressure must be > {float(self._floor[bad].max()):g} "
                                 f"Pa gauge (the floor of every cell and node), got {p0:g}")
        self._zero = lay.zero_volume
        # faces that pass gas one way only (check valves)
        self._one_way = np.zeros(lay.n_inner + len(lay.lumped), bool)
        self._one_way[lay.n_inner:] = [isinstance(f.comp, CheckValve) for f in lay.lumped]
        self.x = x
        self._gas = masses(lay, x)[0]           # carried gas of every unknown, Pa m^3
        self._gas_lo = np.zeros_like(x)          # its compensation (Neumaier)
        self._gas0 = math.fsum(self._gas)
        self._inflow = np.zeros((lay.n_held, 2))  # per held entry, double-double, Pa m^3
        self._total = [0.0, 0.0]                 # all of them, double-double
        self.t = 0.0
        self._action = {v.name: v.position for v in lay.switching if v.driven_by == "action"}
        self._h_last = 0.0        # the step the last interval would have taken next (s)
        self._jump_const = 0.0    # scheme.jump_limited_step's constant, learned at a jump
        self._overshoot = 0.0     # largest accepted max-principle excursion (Pa)
        self._last_live = {}      # held entry -> its pressure at the end of the last interval
        self._stats = dict.fromkeys(STAT_NAMES, 0)
        self._held_start = [h.pressure for h in lay.held]  # the network's own set points

    # --- valves ------------------------------------------------------------------------
    def positions(self) -> dict:
        """Every switching valve's position now (a schedule's at t, else the last set)."""
        return self.positions_at(self.t)

    def set_position(self, valve_name: str, position: str) -> None:
        """Set an action-driven Valve22 / Valve32 to ``position``, from the next advance."""
        valve = self.network.components.get(valve_name)
        if valve not in self.layout.switching:
            raise ParameterError(f"NetworkStepper.set_position: {valve_name!r} is not a switching valve "
                                 f"(valve22 or valve32) of this network")
        if valve_name not in self._action:
            raise ParameterError(f"{valve.kind} {valve_name!r}: its position follows its schedule; "
                                 f"set_position is for valves without one")
        self._action[valve_name] = check_choice(f"{valve.kind} {valve_name!r} position", position,
                                                valve.positions)

    def set_pressure(self, name: str, pressure: float) -> None:
        """Set a pressure source's gauge pressure or a regulator's set pressure (Pa) from now
        on (the compiled stepper's :meth:`~pneugym.network.BatchedNetworkStepper.set_pressure`):
        a source steps, a regulator's output goes on from what it gives now toward it."""
        comp = self.network.components.get(name)
        js = [j for j, h in enumerate(self.layout.held) if h.source == name]
        if not isinstance(comp, (PressureSource, Regulator)) or not js:
            names = [c.name for c in self.network.of_type(PressureSource, Regulator)]
            raise ParameterError(f"set_pressure: no pressure_source or regulator named {name!r}; they are: "
                                 f"{', '.join(names) or 'none'}")
        label = f"{comp.kind} {name!r} {'pressure_pa' if isinstance(comp, PressureSource) else 'set_pressure_pa'}"
        low = max([-self.p_atm] + [self._held_floor(j) for j in js])
        p = check_range(label, pressure, low, MAX_GAUGE_PRESSURE_PA, low_open=True, unit="Pa gauge", scalar=True)
        now = held_pressures(self.layout, self.t)
        for j in js:
            h = self.layout.held[j]
            if h.lag >= 0.0:  # a regulator: its output lags on from what it gives now
                h.p0, h.t0 = float(now[j]), self.t
            h.pressure = p

    def _held_floor(self, j: int) -> float:
        """The highest floor (Pa gauge) of a channel end joined to held entry ``j``."""
        k = self.layout.n_unknowns + j
        return max([c.floor for c in self.layout.channels if k in (c.inlet, c.far)] + [-math.inf])

    def set_points(self) -> dict:
        """Each pressure source's and regulator's (set) pressure now, Pa gauge."""
        return {h.source: h.pressure for h in self.layout.held
                if isinstance(self.network.components.get(h.source), (PressureSource, Regulator))}

    def _switch_times(self, t0: float, t1: float) -> list:
        """Schedule switch times inside (t0, t1), sorted, but for those within the clock's
        round-off of an end (switch_resolution), which act at that end."""
        tol = switch_resolution(t0, t1)
        times = {s for v in self.layout.switching for s, _ in v.schedule if t0 + tol < s < t1 - tol}
        return sorted(times)

    # --- the operator ---------------------------------------------------------------------
    def _interval_parts(self, positions: dict) -> Interval:
        """The open faces, live held entries and zero-volume rows of an interval."""
        lay = self.layout
        n = lay.n_unknowns
        flags = open_flags(lay, positions)
        on = flags > 0
        a, b = lay.face_a[on], lay.face_b[on]
        live = np.zeros(lay.n_held, bool)
        live[a[a >= n] - n] = True
        live[b[b >= n] - n] = True
        pinned = _floating_rows(self._zero, a, b, n)
        zero = self._zero & ~pinned
        return Interval(flags, live, np.flatnonzero(zero), pinned, zero)

    def _evaluate(self, x, held, c, part: Interval) -> Evaluation:
        """Faces, net inflows and the Newton matrix dm/dx - c df/dx at x."""
        lay = self.layout
        P = np.concatenate([x, held])
        F, da, db = face_fluxes(lay, P, part.flags)
        self._stats["flux_evaluations"] += 1
        f = net_inflow(lay, F)
        gross = gross_flux(lay, F)
        A, diag = self._newton_matrix(masses(lay, x)[1], c, da, db, part)
        return Evaluation(F, da, db, f, gross, A, diag)

    def _newton_matrix(self, dm, c, da, db, part: Interval):
        """dm/dx - c df/dx over x (sparse): a face a -> b adds c dF/dp to row a and
        subtracts it from row b. A zero-volume row whose diagonal vanishes (every face
        closed or choked towards it) gets 1 there; pinned rows are the identity. Returns
        the matrix and its diagonal as the faces give it (before those fixes)."""
        n = self.layout.n_unknowns
        fa, fb = self.layout.face_a, self.layout.face_b
        diag = dm.astype(float).copy()
        np.add.at(diag, fa[fa < n], c * da[fa < n])
        np.add.at(diag, fb[fb < n], -c * db[fb < n])
        rows = np.concatenate([fa, fb])
        cols = np.concatenate([fb, fa])
        vals = np.concatenate([c * db, -c * da])
        keep = (rows < n) & (cols < n)
        rows, cols, vals = rows[keep], cols[keep], vals[keep]
        live_row = ~part.pinned[rows]
        fixed = np.where(part.pinned | (self._zero & (diag == 0.0)), 1.0, diag)
        idx = np.arange(n)
        A = sp.csc_matrix((np.concatenate([vals[live_row], fixed]),
                           (np.concatenate([rows[live_row], idx]), np.concatenate([cols[live_row], idx]))),
                          shape=(n, n))
        return A, diag

    def _solve(self, A, rhs):
        """A^-1 rhs, or None when the solve fails (singular, non-finite)."""
        self._stats["linear_solves"] += 1
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            try:
                out = spsolve(A, rhs)
            except (RuntimeError, ValueError):
                return None
        out = np.atleast_1d(out)
        return out if np.all(np.isfinite(out)) else None

    def _gassy(self, x):
        """The pressures of the unknowns that hold gas (cells, nodes with a volume): the
        state's pressure scale and range (a zero-volume node lies between its neighbours)."""
        return x if self._zero.all() else x[~self._zero]

    def _valid(self, x) -> bool:
        return bool(np.all(np.isfinite(x)) and np.all(x > self._floor))

    # --- zero-volume nodes ------------------------------------------------------------------
    def _neighbour_range(self, P, part: Interval):
        """Per settled zero-volume row, [min, max] of the pressures at the other ends of its
        open faces (inf, -inf where it has none)."""
        n = self.layout.n_unknowns
        on = part.flags > 0
        a, b = self.layout.face_a[on], self.layout.face_b[on]
        lo, hi = np.full(n, np.inf), np.full(n, -np.inf)
        for near, far in ((a, b), (b, a)):
            k = (near < n)
            np.minimum.at(lo, near[k], P[far[k]])
            np.maximum.at(hi, near[k], P[far[k]])
        return lo[part.settle], hi[part.settle]

    def _settle(self, x, psi, c, held, part: Interval):
        """Solve the zero-volume rows g = -psi - c f = 0 for their own pressures, the rest of
        x fixed. Each row's g increases with its own pressure (every face law passes less
        into a node as its pressure rises), so a safeguarded Newton: the Newton iterate of
        those rows where it stays inside the row's bracket -- its neighbours' pressure range,
        narrowed by the signs of g seen so far -- else the bracket's midpoint (a choked or
        closed face can make the derivative vanish). Stops at round-off (|g| below its floor,
        or no pressure moved by more than SETTLE_TOL)."""
        z = part.settle
        if z.size == 0:
            return x
        x = x.copy()
        low, high = np.full(z.size, -np.inf), np.full(z.size, np.inf)  # sign brackets
        link = self._zero_links(part)
        coupled = np.asarray(link.sum(axis=1)).ravel() > 0
        for _ in range(SETTLE_MAX_ITER):
            ev = self._evaluate(x, held, c, part)
            g = -psi[z] - c * ev.f[z]
            if np.all(np.abs(g) <= sc.ROUNDOFF_FLOOR * (np.abs(psi[z]) + c * ev.gross[z])):
                break
            low = np.where(g < 0, np.maximum(low, x[z]), low)
            high = np.where(g > 0, np.minimum(high, x[z]), high)
            nlo, nhi = self._neighbour_range(np.concatenate([x, held]), part)
            lo, hi = np.maximum(nlo, low), np.minimum(nhi, high)
            empty = ~(lo <= hi)  # a group's neighbours moved past an old sign: drop that
            lo, hi = np.where(empty, np.minimum(lo, hi), lo), np.where(empty, np.maximum(lo, hi), hi)
            dz = self._solve(ev.A[z][:, z], -g)
            cand = x[z] + (dz if dz is not None else np.nan)
            # a row joined to another settled row: its sign bracket assumed that row fixed,
            # but Newton moves both, so its candidate need only lie within its neighbours
            near_lo, near_hi = np.where(coupled, nlo, lo), np.where(coupled, nhi, hi)
            newton = (ev.diag[z] != 0.0) & (cand >= near_lo) & (cand <= near_hi)
            new = np.where(newton, cand, 0.5 * (lo + hi))
            step = np.abs(new - x[z]) / (np.abs(x[z]) + self.p_atm)
            moved = float(np.max(step))
            x[z] = new
            if not moved > SETTLE_TOL:
                break
            # a sign seen at the old pressures of a row's settled neighbours says nothing now
            stale = coupled & (link @ (step > SETTLE_TOL).astype(float) > 0)
            low, high = np.where(stale, -np.inf, low), np.where(stale, np.inf, high)
        return x

    def _zero_links(self, part: Interval):
        """(k, k) 0/1 matrix over the settled rows: 1 where two share an open face."""
        n = self.layout.n_unknowns
        on = part.flags > 0
        a, b = self.layout.face_a[on], self.layout.face_b[on]
        pos = np.full(n + self.layout.n_held, -1)
        pos[part.settle] = np.arange(part.settle.size)
        k = (pos[a] >= 0) & (pos[b] >= 0)
        m = part.settle.size
        link = sp.coo_matrix((np.ones(2 * int(k.sum())), (np.concatenate([pos[a[k]], pos[b[k]]]),
                                                           np.concatenate([pos[b[k]], pos[a[k]]]))), shape=(m, m))
        return (link.tocsr() > 0).astype(float)

    # --- Newton ------------------------------------------------------------------------
    def _norm(self, r, x, psi, c, ev: Evaluation, tol, part: Interval) -> float:
        """Largest residual in tolerances: |r| / (w (tol_abs + tol_rel |x|) + round-off
        floor), w the gas capacity dm/dx (a zero-volume row: the Newton matrix's diagonal,
        1 where it vanishes);
        pinned rows do not count."""
        mval, dm = masses(self.layout, x)
        # a zero-volume row whose faces pass nothing (all closed, a check valve shut) weighs
        # 1, its Newton matrix's diagonal: its residual, the round-off gas it carries, can
        # no longer be moved by any pressure (the compiled kernel's weight)
        w = np.where(part.zero, np.where(ev.diag == 0.0, 1.0, np.abs(ev.diag)), dm)
        floor = sc.ROUNDOFF_FLOOR * (mval + np.abs(psi) + c * ev.gross[:x.size])
        with np.errstate(all="ignore"):
            q = np.abs(r) / (w * (tol[0] + tol[1] * np.abs(x)) + floor)
        q[part.pinned] = 0.0
        return float(np.max(q)) if q.size else 0.0

    def _newton(self, x, psi, c, held, part: Interval, box, tol, memo):
        """Newton for m(x) - c f(x) = psi (FluidStepper's verdicts and linearised
        acceptance): a :class:`Stage`, or None (failed)."""
        n = self.layout.n_unknowns
        x = self._settle(x, psi, c, held, part)
        prev, done = 0.0, 0
        for it in range(sc.NEWTON_MAX_ITER + 1):
            with np.errstate(all="ignore"):
                ev = self._evaluate(x, held, c, part)
                r = masses(self.layout, x)[0] - psi - c * ev.f[:n]
                norm = self._norm(r, x, psi, c, ev, tol, part)
            if not norm <= 1e300:
                return None
            if it > 0 and prev > 0:
                memo[0], memo[1] = norm / prev, prev
            verdict = sc.newton_verdict(it, norm, prev)
            if verdict == sc.NEWTON_CONVERGED:
                return Stage(x, ev.f, np.zeros(len(held)), ev.A, done)
            if verdict == sc.NEWTON_FAILED:
                return None
            theta = sc.newton_contraction(it, norm, prev, memo[0], memo[1])
            prev = norm
            dx = self._solve(ev.A, -r)
            self._stats["newton_iterations"] += 1
            done += 1
            if dx is None:
                return None
            y = x + dx
            x = np.clip(y, box[0], box[1])
            if not self._valid(x):
                return None
            if sc.linear_accept(theta, bool(np.any(x != y)), norm):
                stage = self._linear_stage(x, dx, psi, c, ev, tol, part, done)
                if stage is not None:
                    return stage
            x = self._settle(x, psi, c, held, part)
        return None

    def _linear_stage(self, x, dx, psi, c, ev: Evaluation, tol, part, done):
        """Accept the update dx without evaluating: the fluxes linearised about the last
        evaluation face by face (so they still telescope) -- provided the carried gas
        psi + c f then holds the new pressures to the tolerance (else None: iterate on)."""
        n = self.layout.n_unknowns
        dX = np.concatenate([dx, np.zeros(self.layout.n_held)])
        dF = ev.da * dX[self.layout.face_a] + ev.db * dX[self.layout.face_b]
        # a check valve passes gas one way only: an update across its shutting, linearised,
        # would send gas back through it (the fluxes must be evaluated there)
        if np.any(self._one_way & (ev.F + dF < 0.0)):
            return None
        df = net_inflow(self.layout, dF)
        f = ev.f.copy()
        f[:n] += df[:n]
        with np.errstate(all="ignore"):
            gap = self._norm(masses(self.layout, x)[0] - psi - c * f[:n], x, psi, c, ev, tol, part)
        if gap <= 1.0:
            return Stage(x, f, df[n:], ev.A, done)
        return None

    # --- time stepping -----------------------------------------------------------------
    def advance(self, dt: float, *, fixed_step: float | None = None) -> "NetworkStepper":
        """Advance by ``dt`` seconds: adaptive steps, or steps of ``fixed_step`` (or the
        constructor's) with the last one of each interval shortened to land on its end.
        Intervals end at every schedule switch time. On failure a SolverError, and the
        stepper is left as it was before the call."""
        dt = _positive_step(dt, "dt")
        h_fix = fixed_step if fixed_step is not None else self.fixed_step
        h_fix = 0.0 if h_fix is None else _positive_step(h_fix)
        if h_fix and dt > self.max_steps * h_fix:
            raise ParameterError(f"fixed_step={h_fix:g} s would take {dt / h_fix:.3g} steps over dt = {dt:g} s, "
                                 f"more than max_steps = {self.max_steps:,}")
        saved = {k: copy.copy(getattr(self, k)) for k in _STATE_ATTRS}  # copies of arrays, dicts, lists
        t0, t_end = self.t, self.t + dt
        try:
            for t1 in self._switch_times(t0, t_end) + [t_end]:
                self._interval(t0, t1, h_fix)
                t0 = self.t = t1
        except BaseException:
            for k, v in saved.items():
                setattr(self, k, v)
            raise
        self.t = t_end
        return self

    def _interval(self, t0: float, t1: float, h_fix: float) -> None:
        """Advance from t0 to t1 with every valve's position held: FluidStepper's
        ``advance_one`` for the whole network."""
        lay = self.layout
        # a switch within round-off after t0 acts from t0 (_switch_times)
        part = self._interval_parts(self.positions_at(t0 + switch_resolution(t0, t1)))
        span = t1 - t0
        held0, held1 = held_pressures(lay, t0), held_pressures(lay, t1)
        live_vals = np.concatenate([held0[part.live], held1[part.live]])
        bscale = float(np.max(np.abs(live_vals))) if live_vals.size else 0.0
        gassy = self._gassy(self.x)
        atol = self.rtol * max(float(np.max(np.abs(gassy))), bscale, 1.0)
        vals = np.concatenate([gassy, live_vals])
        if vals.max() - vals.min() <= sc.REST_TOLERANCE * atol:
            self._last_live = {int(j): float(held1[j]) for j in np.flatnonzero(part.live)}
            return  # at rest, every live boundary agreeing: nothing moves
        live = bool(part.live.any())
        h = h_fix if h_fix > 0 else (self._h_last if self._h_last > 0 else 1e-3 * span)
        jump = self._jump(part, held0, h_fix)
        if live and h_fix <= 0:
            h = sc.jump_limited_step(h, jump, atol, self._jump_const)
        tol = sc.newton_tolerances(h_fix, atol, self.rtol, self.p_atm)
        run = _Run(t0, span, h, atol, jump, tol, part, h_fix)
        self._steps(run)
        # the zero-volume nodes at the final state (an update accepted linearised leaves
        # them to second order), so the read-outs see their inflows sum to zero
        self.x = self._settle(self.x, np.zeros_like(self.x), 1.0, held1, part)
        self._last_live = {int(j): float(held1[j]) for j in np.flatnonzero(part.live)}

    def positions_at(self, t: float) -> dict:
        """Every switching valve's position for an interval starting at t (s)."""
        return {v.name: self._action[v.name] if v.name in self._action else v.position_at(t)
                for v in self.layout.switching}

    def _jump(self, part: Interval, held0, h_fix) -> float:
        """Jump of the live boundary pressures at the start of an interval (Pa): for a held
        entry live in the last interval too, its change since; for one newly live, its
        difference to the entries at the other ends of its open faces (FluidStepper's
        scheme.inlet_jump, entry by entry). 0 with fixed steps."""
        if h_fix > 0 or not part.live.any():
            return 0.0
        n = self.layout.n_unknowns
        P = np.concatenate([self.x, held0])
        on = part.flags > 0
        a, b = self.layout.face_a[on], self.layout.face_b[on]
        jump = 0.0
        for j in np.flatnonzero(part.live):
            if int(j) in self._last_live:
                jump = max(jump, abs(held0[j] - self._last_live[int(j)]))
            else:
                ends = np.concatenate([b[a == n + j], a[b == n + j]])
                jump = max(jump, float(np.max(np.abs(held0[j] - P[ends]))))
        return jump

    def _box(self, run, x, t, h):
        """The step's maximum-principle range (its bounds) and Newton's box around it."""
        lay = self.layout
        live = run.part.live
        gassy = self._gassy(x)
        bnd = [gassy.min(), gassy.max()]
        if live.any():
            for tt in (t, t + h):
                v = held_pressures(lay, run.t0 + tt)[live]
                bnd += [v.min(), v.max()]
        lo, hi = min(bnd), max(bnd)
        wide = 0.25 * (hi - lo) + run.atol
        return (lo, hi), (lo - wide, hi + wide)

    def _steps(self, run) -> None:
        """The step loop of one interval (the structure of _reference.advance_one)."""
        lay = self.layout
        n = lay.n_unknowns
        t, h = 0.0, run.h
        adaptive = run.h_fix <= 0
        first = True
        h_min = sc.ROUNDOFF_FLOOR * run.span
        x_old = x1_old = None
        h_old, n_acc, attempts = 0.0, 0, 0
        memo = [0.0, 1.0]
        while t < run.span:
            if attempts >= self.max_steps:
                self._fail(run, t, h, attempts, sc.FAILED_TOO_MANY_STEPS, sc.REJ_NONE)
            attempts += 1
            last, h_unclipped = False, h
            if t + h >= run.span - 1e-12 * run.span:
                h, last = run.span - t, True
            c = sc.GAMMA * h
            x = self.x
            (lo, hi), box = self._box(run, x, t, h)
            mode, l0, l1, l2 = sc.predictor_weights(n_acc, run.jump > run.atol, h_old, c)
            guess = x.copy() if mode == 0 else x + l2 * (x - x_old) if mode == 1 else l0 * x_old + l1 * x1_old + l2 * x
            held_1 = held_pressures(lay, run.t0 + t + c)
            held_2 = held_pressures(lay, run.t0 + t + h)
            s1 = self._newton(guess if self._valid(guess) else x.copy(), self._gas, c, held_1, run.part, box,
                              run.tol, memo)
            s2 = None
            if s1 is not None:
                guess = x + (s1.x - x) / sc.GAMMA
                if not self._valid(guess):
                    guess = s1.x.copy()
                s2 = self._newton(guess, self._gas + sc.B1 * h * s1.f[:n], c, held_2, run.part, box, run.tol, memo)
            if s2 is None:
                self._stats["rejected"] += 1
                h_tried, h = h, h * sc.NEWTON_FAIL_SHRINK
                if h < h_min:
                    self._fail(run, t, h_tried, attempts, sc.FAILED_STEP_TOO_SMALL, sc.REJ_NEWTON)
                continue
            err = self._error(s1, s2, h, run.atol) if adaptive else 0.0
            x2 = s2.x
            gassy = self._gassy(x2)
            over = max(0.0, float(np.max(lo - gassy)), float(np.max(gassy - hi)))
            if not np.all(x2 > self._floor):
                self._stats["rejected"] += 1
                h_tried, h = h, h * sc.NEWTON_FAIL_SHRINK
                if not adaptive or h < h_min:
                    self._fail(run, t, h_tried, attempts, sc.FAILED_BELOW_FLOOR, sc.REJ_FLOOR, float(np.min(x2)))
                continue
            overshot = adaptive and over > sc.MAX_PRINCIPLE_SLACK * run.atol
            if overshot:
                err = max(err, 2.0)
            if adaptive and not err <= 1.0:
                self._stats["rejected"] += 1
                h_tried, h = h, h * sc.rejected_step_factor(err)
                if h < h_min:
                    self._fail(run, t, h_tried, attempts, sc.FAILED_STEP_TOO_SMALL,
                               sc.REJ_MAX_PRINCIPLE if overshot else sc.REJ_ERROR)
                continue
            self._accept(s1, s2, h)
            self._overshoot = max(self._overshoot, over)
            x_old, x1_old, h_old, n_acc = x.copy(), s1.x, h, n_acc + 1
            t = run.span if last else t + h
            if adaptive:
                fac = sc.accepted_step_factor(float(err))
                if first and run.jump > run.atol and not last:
                    self._jump_const = sc.jump_constant(h, fac, run.jump, run.atol)
                first = False
                if last:
                    self._h_last = max(h_unclipped, h * fac)
                else:
                    h *= fac

    def _error(self, s1: Stage, s2: Stage, h, atol) -> float:
        """The step's local error in tolerances: ERR_CONST h (f_2 - f_1) mapped to pressure
        through the stage-2 Newton matrix, each unknown weighed by its share of the gas
        capacity (zero-volume nodes: 0)."""
        n = self.layout.n_unknowns
        rhs = sc.ERR_CONST * h * (s2.f[:n] - s1.f[:n])
        rhs[self._zero] = 0.0
        est = self._solve(s2.A, rhs)
        if est is None:
            return np.inf
        cap = masses(self.layout, s2.x)[1]
        return float(np.max(np.abs(est) * (cap / cap.max()) / (atol + self.rtol * np.abs(s2.x))))

    def _accept(self, s1: Stage, s2: Stage, h) -> None:
        """Carry the step: the gas of every unknown (compensated) and each held entry's
        inflow (double-double) from the two stages' fluxes."""
        n = self.layout.n_unknowns
        self._stats["steps"] += 1
        self._stats["max_newton_per_step"] = max(self._stats["max_newton_per_step"],
                                                 s1.iterations + s2.iterations)
        src1, src2 = -s1.f[n:], -s2.f[n:]
        d1, d2 = -s1.df_held, -s2.df_held
        for j in range(self.layout.n_held):
            self._inflow[j] = sc.dd_add(self._inflow[j, 0], self._inflow[j, 1],
                                        h * (sc.B1 * (src1[j] + d1[j]) + sc.B2 * (src2[j] + d2[j])))
        net1, net2 = float(np.sum(src1)) + float(np.sum(d1)), float(np.sum(src2)) + float(np.sum(d2))
        self._total = list(sc.dd_add(self._total[0], self._total[1], h * (sc.B1 * net1 + sc.B2 * net2)))
        inc = h * (sc.B1 * s1.f[:n] + sc.B2 * s2.f[:n])
        s = self._gas + inc
        bp = s - self._gas
        self._gas_lo = self._gas_lo + ((self._gas - (s - bp)) + (inc - bp))
        self._gas = s
        self.x = s2.x

    def _fail(self, run, t, h, attempts, code, reason, worst=math.inf):
        failure = sc.Failure(run.t0, run.t0 + run.span, run.t0 + t, attempts, h, code, reason, self.max_steps, worst)
        raise sc.solver_error("NetworkStepper", failure, floor="every pressure above its floor",
                              left="The network is left as it was before this call.",
                              helps=["a larger rtol", "a shorter dt", "a larger max_steps"])

    # --- read-outs ---------------------------------------------------------------------
    def _channel(self, name: str):
        for c in self.layout.channels:
            if c.name == name:
                return c
        raise ParameterError(f"NetworkStepper: no tube or actuator named {name!r}")

    def channel_pressure(self, name: str) -> np.ndarray:
        """Cell pressures (Pa gauge) of the channel ``name``."""
        c = self._channel(name)
        return self.x[c.lo:c.lo + c.n].copy()

    def bladder_pressures(self, name: str) -> np.ndarray:
        """Pressure (Pa gauge) at each bladder centre of the actuator ``name`` (Grid.probe)."""
        c = self._channel(name)
        if c.grid.probe_x.size == 0:
            raise ParameterError(f"NetworkStepper: {name!r} has no bladders (not a BladderActuator)")
        return np.asarray(c.grid.probe(self.x[c.lo:c.lo + c.n]), float)

    def node_pressure(self, name: str) -> float:
        """Pressure (Pa gauge) of a node, free or held (a tank: its node; a regulator: its
        lagged output pressure)."""
        k = self.layout.index.get(name)
        if k is None:
            raise ParameterError(f"NetworkStepper: no node, tank or regulator named {name!r}")
        n = self.layout.n_unknowns
        return float(self.x[k] if k < n else held_pressures(self.layout, self.t)[k - n])

    def _faces_now(self):
        lay = self.layout
        P = np.concatenate([self.x, held_pressures(lay, self.t)])
        return face_fluxes(lay, P, open_flags(lay, self.positions()))[0]

    def node_flows(self) -> dict:
        """Net flow (Pa m^3/s) from each held entry into the network at the current state
        (keyed by the node, or the regulator's name)."""
        n = self.layout.n_unknowns
        f = net_inflow(self.layout, self._faces_now())
        return {h.name: -float(f[n + j]) for j, h in enumerate(self.layout.held)}

    def valve_flows(self) -> dict:
        """Flow (Pa m^3/s) through each valve and regulator now: forward (in -> out,
        regulator -> out); a Valve32, the net flow into ``work``."""
        F = self._faces_now()
        out = {}
        for k, f in enumerate(self.layout.lumped):
            q = float(F[self.layout.n_inner + k])
            name = f.comp.name
            if f.kind == FACE_PATH and isinstance(f.comp, Valve32) and f.path == ("work", "vent"):
                out[name] = out.get(name, 0.0) - q
            else:
                out[name] = out.get(name, 0.0) + q
        return out

    def read_sensors(self) -> dict:
        """Every sensor's reading now: pressure sensors Pa gauge (a node or tank; a bladder
        centre; else a channel's far-end cell), flow sensors Pa m^3/s (valve_flows)."""
        out, flows = {}, None
        comps = self.network.components
        for s in self.network.of_type(PressureSensor, FlowSensor):
            if isinstance(s, FlowSensor):
                flows = self.valve_flows() if flows is None else flows
                out[s.name] = flows[s.at]
            elif isinstance(comps[s.at], CHANNELS):
                out[s.name] = (float(self.bladder_pressures(s.at)[s.bladder]) if s.bladder is not None
                               else float(self.channel_pressure(s.at)[-1]))
            else:
                out[s.name] = self.node_pressure(s.at)
        return out

    def source_inflows(self) -> dict:
        """Cumulative gas (Pa m^3) each source, atmosphere and regulator has passed into
        the network (negative: taken out)."""
        return {h.source: float(self._inflow[j, 0] + self._inflow[j, 1]) for j, h in enumerate(self.layout.held)}

    def total_gas(self) -> float:
        """Gas in the network (cells and free nodes, tanks included), Pa m^3: the carried state."""
        return math.fsum(self._gas) + math.fsum(self._gas_lo)

    def source_inflow(self) -> float:
        """Gas all held entries have passed into the network, Pa m^3."""
        return self._total[0] + self._total[1]

    def mass_balance_error(self) -> float:
        """(gas now - gas at the start - source inflow) / max(gas at the start, gas now)."""
        imbalance = math.fsum([*self._gas, *self._gas_lo, -self._gas0, -self._total[0], -self._total[1]])
        return imbalance / max(self._gas0, self.total_gas())

    def gas_consistency_error(self) -> float:
        """Largest |m(x) - carried gas| / carried gas over the unknowns that hold gas
        (Newton's tolerance, not mass loss; zero-volume nodes hold none)."""
        held = ~self._zero
        gap = np.abs(masses(self.layout, self.x)[0] - self._gas)[held]
        return float(np.max(gap / self._gas[held])) if gap.size else 0.0

    def stats(self) -> dict:
        """Work so far: accepted steps, rejected attempts, Newton corrections (outer), the
        most in one step (both stages), sparse solves (Newton, settling, error estimates)
        and flux evaluations."""
        return dict(self._stats)

    # --- state ---------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything that decides the next step, as JSON-able lists and numbers."""
        return {"t": self.t, "x": self.x.tolist(), "gas": self._gas.tolist(), "gas_lo": self._gas_lo.tolist(),
                "gas0": self._gas0, "inflow": self._inflow.tolist(), "total_inflow": list(self._total),
                "positions": dict(self._action), "h_last": self._h_last, "jump_const": self._jump_const,
                "overshoot": self._overshoot, "last_live": {str(k): v for k, v in self._last_live.items()},
                "stats": dict(self._stats),
                "held": {k: [getattr(h, "pressure" if k == "p" else k) for h in self.layout.held]
                         for k in HELD_ROWS}}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` of this network, after checking every field (finite,
        of this network's shape, pressures above the floor, gas positive and held by the
        pressures, counts integers); ParameterError naming the field."""
        n, m = self.layout.n_unknowns, self.layout.n_held
        check_table("state", state, STATE_FIELDS, ("held",))
        t = check_range("state t", state["t"], 0.0, sc.MAX_STATE_TIME_S, unit="s", scalar=True)
        held = self._checked_held(state.get("held"), t)
        x = check_array("state x", state["x"], (n,), self._floor, low_open=True, unit="Pa gauge")
        gas = check_array("state gas", state["gas"], (n,), np.where(self._zero, -math.inf, 0.0), low_open=True,
                          unit="Pa m^3")  # a zero-volume node's gas is round-off
        lo = check_array("state gas_lo", state["gas_lo"], (n,))
        inflow = check_array("state inflow", state["inflow"], (m, 2), unit="Pa m^3")
        total = check_array("state total_inflow", state["total_inflow"], (2,), unit="Pa m^3")
        gas0 = check_positive("state gas0", state["gas0"], "Pa m^3", scalar=True)
        steps = [check_range(f"state {k}", state[k], 0.0, unit=u, scalar=True)
                 for k, u in (("h_last", "s"), ("jump_const", ""), ("overshoot", "Pa"))]
        self._check_gas(x, gas, lo, math.fsum([gas0, *total]))
        positions = self._checked_positions(state["positions"])
        last = self._checked_last(state["last_live"])
        check_table("state stats", state["stats"], (), STAT_NAMES)
        stats = {k: check_int(f"state stats.{k}", state["stats"].get(k, 0), 0, MAX_COUNT) for k in STAT_NAMES}
        self.x, self._gas, self._gas_lo, self._inflow = x, gas, lo, inflow
        self._action = positions
        self.t, self._gas0, self._total, self._last_live, self._stats = t, gas0, list(total), last, stats
        self._h_last, self._jump_const, self._overshoot = steps
        for h, p, p0, t0 in zip(self.layout.held, *held):
            h.pressure, h.p0, h.t0 = p, p0, t0

    def _checked_held(self, table, t) -> tuple:
        """(set pressures, regulator starts, their times) of a state's ``held`` table, checked
        (the network's own where there is none)."""
        lay = self.layout
        if table is None:
            return list(self._held_start), [0.0] * lay.n_held, [0.0] * lay.n_held
        check_table("state held", table, HELD_ROWS)
        m = lay.n_held
        low = [max(-self.p_atm, self._held_floor(j)) for j in range(m)]
        p = check_array("state held.p", table["p"], (m,), np.array(low), MAX_GAUGE_PRESSURE_PA, low_open=True,
                        unit="Pa gauge")
        p0 = check_array("state held.p0", table["p0"], (m,), -self.p_atm, MAX_GAUGE_PRESSURE_PA, low_open=True,
                         unit="Pa gauge")
        t0 = check_array("state held.t0", table["t0"], (m,), 0.0, t, unit="s")
        for j, h in enumerate(lay.held):
            if h.lag < 0.0 and (p0[j] != 0.0 or t0[j] != 0.0):
                raise ParameterError("state held: p0 and t0 of a pressure source or the atmosphere must be 0 "
                                     "(only a regulator's output lags)")
            if not isinstance(self.network.components.get(h.source), (PressureSource, Regulator)) and p[j] != 0.0:
                raise ParameterError("state held.p: the atmosphere's pressure is its network's (0 Pa gauge)")
        return p.tolist(), p0.tolist(), t0.tolist()

    def _check_gas(self, x, gas, lo, start) -> None:
        """The carried gas against the pressures and against ``start`` (gas0 - inflow)."""
        held = ~self._zero
        gap = np.abs(masses(self.layout, x)[0] - gas)[held] / gas[held]
        if gap.size and not gap.max() <= sc.STATE_GAS_TOL:
            raise ParameterError(f"state: the carried gas does not match its pressures x (relative gap "
                                 f"{gap.max():.3g}, at most {sc.STATE_GAS_TOL:g}): gas or x was changed")
        if not sc.compensation_is_round_off(gas, lo):
            raise ParameterError(f"state gas_lo: the compensation terms must be below "
                                 f"{sc.STATE_COMPENSATION_TOL:g} of the gas (round-off)")
        now = math.fsum([*gas, *lo])
        if not abs(now - start) <= sc.STATE_BALANCE_TOL * now:
            raise ParameterError(f"state: gas - gas0 - total_inflow = {now - start:.3g} Pa m^3, more than "
                                 f"{sc.STATE_BALANCE_TOL:g} of the gas: gas0 or total_inflow was changed")

    def _checked_positions(self, positions) -> dict:
        check_table("state positions", positions, tuple(self._action))
        valves = {v.name: v for v in self.layout.switching}
        return {k: check_choice(f"state positions.{k}", positions[k], valves[k].positions) for k in self._action}

    def _checked_last(self, last) -> dict:
        m = self.layout.n_held
        check_table("state last_live", last, (), tuple(str(j) for j in range(m)))
        return {int(k): check_range(f"state last_live.{k}", v, unit="Pa gauge", scalar=True)
                for k, v in last.items()}

#: One interval's settings: start t0 (s), span (s), first step h (s), atol (Pa), the
#: boundary jump (Pa), Newton's (tol_abs, tol_rel), the interval's parts, the fixed step (0:
#: adaptive).
_Run = namedtuple("_Run", "t0 span h atol jump tol part h_fix")


def _positive_step(value, name: str = "fixed_step") -> float:
    return check_range(name, value, 0.0, math.inf, low_open=True, high_open=True, unit="s", scalar=True)


def _floating_rows(zero, a, b, n) -> np.ndarray:
    """Zero-volume rows in a group (joined through open faces among zero-volume nodes) with
    no open face to anything else: their pressure is undetermined, so it is kept."""
    pinned = np.zeros(n, bool)
    if not zero.any():
        return pinned
    both = (a < n) & (b < n)
    inner = both & zero[np.minimum(a, n - 1)] & zero[np.minimum(b, n - 1)]
    g = sp.coo_matrix((np.ones(int(inner.sum())), (a[inner], b[inner])), shape=(n, n))
    _, label = connected_components(g, directed=False)
    anchored = np.zeros(n, bool)
    for near, far in ((a, b), (b, a)):
        k = near < n
        out = k & ~((far < n) & zero[np.minimum(far, n - 1)])   # a face to a cell, a volume or a held entry
        anchored[label[near[out]]] = True
    return zero & ~anchored[label]
