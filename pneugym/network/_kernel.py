"""Compiled (numba) kernel of the network stepper: B networks of one topology in one call.

The fast path of :class:`pneugym.network.batched.BatchedNetworkStepper`, transcribing the
reference :mod:`pneugym.network.stepper` (whose docstring is the specification) with the
scheme and the step controller of the fluid kernel, :mod:`pneugym.fluid._kernel`, whose
``_advance_one`` this generalises from one channel to a network. Face laws are the fluid
kernel's own functions (inner faces, the half-cell inlet face), the ISO 6358 law is
:func:`pneugym.network.iso6358.iso6358_flow_njit`, and the controller's decisions are the
compiled functions of :mod:`pneugym.fluid.scheme`. Copies are advanced one after another,
each with its own adaptive step sequence, so a batched call gives bit for bit the results
of one-copy calls.

**The Newton solve.** The Newton matrix dm/dx - c df/dx of a network is a tridiagonal block
per channel, coupled to the rest only through its end cells and the nodes its ends join,
plus a small block among the free nodes (node volumes, valves). :func:`_solve` eliminates
each channel block onto the node unknowns exactly (a Schur complement): one Thomas
factorisation per channel, solved for the right-hand side and for the two unit vectors at
its ends (only where the end joins a free node), gives each channel's contribution to a
dense NF x NF node system; that is solved with partial pivoting and the channels' cells
follow by back-substitution. Nothing is split or lagged: the result is the direct solve of
the whole system, to round-off (tests/network/test_network_kernel.py checks it against a
sparse direct solve).

Index conventions: :mod:`pneugym.network._tables`. Pressures gauge (Pa), fluxes
(p + p_atm) m^3/s.
"""

from __future__ import annotations

import math
import types
from collections import namedtuple

import numpy as np
from numba import njit

from pneugym.fluid import _kernel as _fluid
from pneugym.fluid._kernel import FLUX_MATH, _kirchhoff, _perm, _tube_flux
from pneugym.fluid.scheme import (
    B1,
    B2,
    BC_SEALED,
    ERR_CONST,
    FAILED_BELOW_FLOOR,
    FAILED_STEP_TOO_SMALL,
    FAILED_TOO_MANY_STEPS,
    GAMMA,
    IN_PROGRESS,
    N_FLUXES,
    N_JACOBIANS,
    N_NEWTON,
    N_REJECTED,
    N_RESUME,
    N_STEPS,
    NEWTON_CONVERGED,
    NEWTON_FAIL_SHRINK,
    NEWTON_FAILED,
    NEWTON_MAX_ITER,
    NOT_STARTED,
    OK,
    REJ_ERROR,
    REJ_FLOOR,
    REJ_MAX_PRINCIPLE,
    REJ_NEWTON,
    REJ_NONE,
    ROUNDOFF_FLOOR,
    RS_ATOL,
    RS_ATTEMPTS,
    RS_FIRST,
    RS_H,
    RS_H_OLD,
    RS_H_TRIED,
    RS_JUMP,
    RS_MEMO0,
    RS_MEMO1,
    RS_N_ACC,
    RS_PHASE,
    RS_REASON,
    RS_T,
    RS_WORST_FLOOR,
    accepted_step_factor,
    dd_add,
    jump_constant,
    jump_limited_step,
    linear_accept,
    newton_contraction,
    newton_tolerances,
    newton_verdict,
    predictor_weights,
    rejected_step_factor,
    weighted_error,
)
from pneugym.fluid.valve import linear_valve_flow_njit
from pneugym.network import iso6358
from pneugym.network._tables import (
    FACE_CHECK,
    FACE_ISO,
    FACE_LINEAR,
    FACE_REGULATOR,
    HELD_REGULATOR,
    Params,
    Topology,
)

#: Columns of the per-copy integrator memory kept between calls.
(NS_H_LAST, NS_OVERSHOOT, NS_JUMP_CONST, NS_MAX_NEWTON) = range(4)
N_NSTATE = 4
#: Free-node modes: a node with a volume, a zero-volume node settled before each
#: evaluation, a zero-volume node pinned (its group has no open face to anything that holds
#: gas or pressure: its pressure is undetermined and kept).
ZERO_SETTLED, ZERO_PINNED = 1, 2
#: Settling the zero-volume nodes stops when the last correction moved none by more than
#: this fraction of its absolute pressure, or after SETTLE_MAX_ITER corrections (the
#: reference's values).
SETTLE_TOL = 1e-13
SETTLE_MAX_ITER = 50
#: Work counters: the fluid kernel's five (scheme.COUNTER_NAMES) and the linear solves.
N_SOLVES = 5
N_COUNTERS = 6

#: One copy's parameters: the rows of :class:`~pneugym.network._tables.Params` (pa, mu scalars).
Net = namedtuple("Net", "h A S R T same pa mu floor vol held_p held_p0 held_t0 held_lag face_par")
#: Work arrays of one copy. Unknown-sized (n = M + NF; f and gross n + NH, the held rows
#: last): stage fluxes f_1, f_2, gross face flux, gas mval and capacity dm, stage right side
#: psi, stage pressures p_1, p_2, Newton right side rhs and step dx, error estimate est.
#: Cell-sized (M): face derivatives dfa, dfb, one-tube integrand gc, the channel blocks
#: (lo, di, up), their Thomas factors (cp, den), forward scratch dq, the block solutions for
#: the end unit vectors u, v. Channel-sized (K, 3): inlet and far face (F, dF/dcell,
#: dF/dnode); (K, 4) the couplings (ca, cb, da, db). Node faces (E, 3): (F, dF/dp_a,
#: dF/dp_b). Held rows' linearised corrections hc_1, hc_2 (NH). Node pressures pn (NF + NH).
#: The node block G (NF, NF), its Schur copy Gw (also the settling's matrix), the node
#: right side ry, the settled rows' compact index zidx (NF); the settling's per settled row
#: sign bracket zlow, zhigh, Newton derivative zdiag, gross flux zgross, last move zstep and
#: whether it shares an open face with another settled row, zcoupled (NF).
Work = namedtuple("Work", "f_1 f_2 gross mval dm psi p_1 p_2 rhs dx est dfa dfb gc lo di up cp den dq u v "
                          "ein eout coup nface hc_1 hc_2 pn G Gw ry zidx zlow zhigh zdiag zgross zstep zcoupled")


def _rebound(fn, name, options=None, **replace):
    """``fn`` (a Python function or a numba dispatcher's) compiled under its own ``name``
    (numba's cache is named after the function) with numba ``options`` and some of its
    globals replaced: one source for a law and its compiled or inlined forms."""
    fn = getattr(fn, "py_func", fn)
    glob = dict(fn.__globals__)
    glob.update(replace)
    twin = types.FunctionType(fn.__code__, glob, name, fn.__defaults__, fn.__closure__)
    twin.__qualname__ = name
    return njit(cache=True, **(options or {}))(twin)


#: The fluid kernel's channel functions, inlined here (the same source): a network calls them
#: once per channel, and a call passes every array of its arguments.
_INLINE = {"inline": "always", "error_model": "numpy"}
_channel_fluxes = _rebound(_fluid._fluxes, "network_channel_fluxes", _INLINE | {"fastmath": FLUX_MATH})
_mass = _rebound(_fluid._mass, "network_mass", _INLINE | {"fastmath": FLUX_MATH})
_newton_matrix = _rebound(_fluid._newton_matrix, "network_newton_matrix", _INLINE)

_smooth_opening = _rebound(iso6358.smooth_opening, "smooth_opening_njit")
#: :func:`pneugym.network.iso6358.check_valve_flow_scalar`, compiled from its own source.
check_valve_flow_njit = _rebound(iso6358.check_valve_flow_scalar, "check_valve_flow_njit",
                                 smooth_opening=_smooth_opening, iso6358_flow_scalar=iso6358.iso6358_flow_njit)


@njit(cache=True, error_model="numpy")
def held_pressure(kind, p, p0, t0, lag, t):
    """A held entry's pressure at time t (s), Pa gauge: a fixed value, or a regulator's
    output p0 + (p - p0) (1 - exp(-(t - t0) / lag)) lagging toward its set pressure p from
    p0, what it gave when p was set at t0 (at the start: 0 gauge at t0 = 0; lag 0: p at
    once) -- the reference's formula."""
    if kind == HELD_REGULATOR and lag > 0.0:
        return p0 + (p - p0) * -math.expm1(-(t - t0) / lag)
    return p


@njit(cache=True, error_model="numpy")
def held_pressures(kind, p, p0, t0, lag, t, out):
    """:func:`held_pressure` of every copy and held entry at time t (s) into ``out`` (B, NH);
    ``p``, ``p0``, ``t0``, ``lag`` (B, NH), ``kind`` (NH,)."""
    for c in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[c, j] = held_pressure(kind[j], p[c, j], p0[c, j], t0[c, j], lag[c, j], t)
    return out


@njit(cache=True, error_model="numpy", fastmath=FLUX_MATH)
def face_law(kind, par, pa_abs, pb_abs):
    """(F, dF/dp_a, dF/dp_b) of a valve face from a to b at absolute pressures (Pa): Pa m^3/s
    and m^3/s. Linear valve G ((p_a)^2 - (p_b)^2) / (2 mu) (par[0] = G/mu); ISO 6358 (k, b);
    check valve (k, b, cracking, opening)."""
    if kind == FACE_LINEAR:
        return linear_valve_flow_njit(pa_abs, pb_abs, par[0])
    if kind == FACE_ISO:
        return iso6358.iso6358_flow_njit(pa_abs, pb_abs, par[0], par[1])
    return check_valve_flow_njit(pa_abs, pb_abs, par[0], par[1], par[2], par[3])


@njit(cache=True, error_model="numpy", fastmath=FLUX_MATH)
def node_face(kind, par, pa_, pb_, p_atm):
    """(F, dF/dp_a, dF/dp_b) of a node face at gauge pressures pa_, pb_ (Pa): a valve's law
    (:func:`face_law`), or a regulator's max_flow tanh((p_r - p_out) / scale), scale =
    REGULATOR_DROOP (p_set + p_atm) (par = max_flow, scale)."""
    if kind == FACE_REGULATOR:
        th = math.tanh((pa_ - pb_) / par[1])
        d = par[0] * (1.0 - th * th) / par[1]
        return par[0] * th, d, -d
    return face_law(kind, par, pa_ + p_atm, pb_ + p_atm)


@njit(cache=True, error_model="numpy", fastmath=FLUX_MATH)
def end_face(R, T, i, gc_i, p_node, p_cell, held, inlet, pa, mu, half):
    """(F, dF/dp_cell, dF/dp_node) of the half-cell face between end cell i of a channel and
    its node, F from the node to the cell at the inlet (``inlet``), from the cell to the node
    at the far end. At a held node: the Kirchhoff flux over the half cell (FluidStepper's
    "pressure" boundary; exact for one tube, whose one-tube integrand at the cell is gc_i /
    R). At a free node: the half-cell conductance K(p_cell) / (h / 2) at the end cell's
    permeability, linear in p^2 / 2 (FluidStepper's "valve" boundary)."""
    if held:
        if R.shape[1] == 1:
            if inlet:
                F, wt = _tube_flux(R, T, i, p_node, p_cell, pa, mu, half)
            else:
                F, wt = _tube_flux(R, T, i, p_cell, p_node, pa, mu, half)
            u = 1.0 + T[i, 0] * p_node
            u *= u
            gn = u * u * (p_node + pa) * wt
            if inlet:
                return F, -gc_i * wt, gn
            return F, gc_i * wt, -gn
        if inlet:
            F, dfn, dfc = _kirchhoff(R, T, i, p_node, p_cell, pa, mu, half)
        else:
            F, dfc, dfn = _kirchhoff(R, T, i, p_cell, p_node, pa, mu, half)
        return F, dfc, dfn
    k0, dk0 = _perm(R, T, i, p_cell)
    s = 1.0 / (half * mu)
    if inlet:
        dphi = 0.5 * (p_node - p_cell) * (p_node + p_cell + 2.0 * pa)
        return k0 * dphi * s, (-k0 * (p_cell + pa) + dk0 * dphi) * s, k0 * (p_node + pa) * s
    dphi = 0.5 * (p_cell - p_node) * (p_cell + p_node + 2.0 * pa)
    return k0 * dphi * s, (k0 * (p_cell + pa) + dk0 * dphi) * s, -k0 * (p_node + pa) * s


@njit(cache=True, error_model="numpy", inline="always")
def _set_held(net, top, pn, t):
    nf = top.n_free
    net_held_lag = net.held_lag
    net_held_p = net.held_p
    net_held_p0 = net.held_p0
    net_held_t0 = net.held_t0
    top_held_kind = top.held_kind
    for j in range(top_held_kind.shape[0]):
        pn[nf + j] = held_pressure(top_held_kind[j], net_held_p[j], net_held_p0[j], net_held_t0[j],
                                   net_held_lag[j], t)


@njit(cache=True, error_model="numpy", inline="always")
def evaluate(x, net, top, fopen, f, w):
    """Every face flux at the unknowns ``x`` (node pressures w.pn: the free ones are copied
    from x, the held ones must be set): f receives the net inflow of each unknown and (rows
    n.. ) of each held node, w.gross the sum of |F| over each one's faces, w the face
    derivatives."""
    net_A = net.A
    net_R = net.R
    net_S = net.S
    net_T = net.T
    net_face_par = net.face_par
    net_h = net.h
    net_mu = net.mu
    net_pa = net.pa
    net_same = net.same
    top_ch_far = top.ch_far
    top_ch_in = top.ch_in
    top_ch_lo = top.ch_lo
    top_ch_n = top.ch_n
    top_face_a = top.face_a
    top_face_b = top.face_b
    top_face_kind = top.face_kind
    top_n_free = top.n_free
    w_dfa = w.dfa
    w_dfb = w.dfb
    w_ein = w.ein
    w_eout = w.eout
    w_gc = w.gc
    w_gross = w.gross
    w_nface = w.nface
    w_pn = w.pn
    h, A, S, R, T, same, pa, mu = net_h, net_A, net_S, net_R, net_T, net_same, net_pa, net_mu
    m = h.shape[0]
    nf = top_n_free
    pn = w_pn
    gross, dfa, dfb, gc = w_gross, w_dfa, w_dfb, w_gc
    for j in range(nf):
        pn[j] = x[m + j]
    for i in range(m, f.shape[0]):
        f[i] = 0.0
        gross[i] = 0.0
    for k in range(top_ch_lo.shape[0]):
        lo = top_ch_lo[k]
        n = top_ch_n[k]
        hi = lo + n
        p = x[lo:hi]
        hk = h[lo:hi]
        Rk = R[lo:hi]
        Tk = T[lo:hi]
        _channel_fluxes(p, hk, A[lo:hi], S[lo:hi], Rk, Tk, same[lo:hi], pa, mu, BC_SEALED, 0.0, 0.0, BC_SEALED,
                        0.0, f[lo:hi], dfa[lo:hi], dfb[lo:hi], gross[lo:hi], gc[lo:hi], True)
        # inlet face (node -> first cell) and far face (last cell -> node): end_face
        j = top_ch_in[k]
        F, dfc, dfn = end_face(Rk, Tk, 0, gc[lo], pn[j], p[0], j >= nf, True, pa, mu, 0.5 * hk[0])
        w_ein[k, 0] = F
        w_ein[k, 1] = dfc
        w_ein[k, 2] = dfn
        f[lo] += F
        f[m + j] -= F
        gross[lo] += abs(F)
        gross[m + j] += abs(F)
        j = top_ch_far[k]
        if j >= 0:
            F, dfc, dfn = end_face(Rk, Tk, n - 1, gc[hi - 1], pn[j], p[n - 1], j >= nf, False, pa, mu,
                                   0.5 * hk[n - 1])
            w_eout[k, 0] = F
            w_eout[k, 1] = dfc
            w_eout[k, 2] = dfn
            f[hi - 1] -= F
            f[m + j] += F
            gross[hi - 1] += abs(F)
            gross[m + j] += abs(F)
    for e in range(top_face_kind.shape[0]):
        if fopen[e] == 0.0:
            w_nface[e, 0] = 0.0
            w_nface[e, 1] = 0.0
            w_nface[e, 2] = 0.0
            continue
        a = top_face_a[e]
        b = top_face_b[e]
        F, da, db = node_face(top_face_kind[e], net_face_par[e], pn[a], pn[b], pa)
        w_nface[e, 0] = F
        w_nface[e, 1] = da
        w_nface[e, 2] = db
        f[m + a] -= F
        f[m + b] += F
        gross[m + a] += abs(F)
        gross[m + b] += abs(F)


@njit(cache=True, error_model="numpy", inline="always")
def masses(x, net, top, mval, dm):
    """Gas of every unknown and dm/dx: the cells' channel law, (p + p_atm) V at a node."""
    net_A = net.A
    net_S = net.S
    net_h = net.h
    net_pa = net.pa
    net_vol = net.vol
    top_ch_lo = top.ch_lo
    top_ch_n = top.ch_n
    top_n_free = top.n_free
    m = net_h.shape[0]
    for k in range(top_ch_lo.shape[0]):
        lo = top_ch_lo[k]
        hi = lo + top_ch_n[k]
        _mass(x[lo:hi], net_h[lo:hi], net_A[lo:hi], net_S[lo:hi], net_pa, mval[lo:hi], dm[lo:hi])
    for j in range(top_n_free):
        mval[m + j] = (x[m + j] + net_pa) * net_vol[j]
        dm[m + j] = net_vol[j]


@njit(cache=True, error_model="numpy", inline="always")
def build_matrix(dm, c, net, top, fopen, mode, w):
    """The Newton matrix dm/dx - c df/dx from the last :func:`evaluate`: the channel blocks
    (w.lo, w.di, w.up, through the fluid kernel's ``_newton_matrix``), the couplings of each
    channel's end cells to free end nodes w.coup[k] = (ca, cb, da, db) (row of the first cell
    in the inlet node's column, of the last cell in the far node's, of the inlet node in the
    first cell's column, of the far node in the last cell's) and the node block w.G. A
    settled zero-volume row whose diagonal vanishes (every face closed or choked towards
    it) gets 1 there; a pinned row is the identity (the reference's matrix)."""
    net_h = net.h
    top_ch_far = top.ch_far
    top_ch_in = top.ch_in
    top_ch_lo = top.ch_lo
    top_ch_n = top.ch_n
    top_face_a = top.face_a
    top_face_b = top.face_b
    top_face_kind = top.face_kind
    top_n_free = top.n_free
    w_G = w.G
    w_coup = w.coup
    w_dfa = w.dfa
    w_dfb = w.dfb
    w_di = w.di
    w_ein = w.ein
    w_eout = w.eout
    w_lo = w.lo
    w_nface = w.nface
    w_up = w.up
    m = net_h.shape[0]
    nf = top_n_free
    G = w_G
    for a in range(nf):
        for b in range(nf):
            G[a, b] = 0.0
        G[a, a] = dm[m + a]
    for k in range(top_ch_lo.shape[0]):
        lo = top_ch_lo[k]
        hi = lo + top_ch_n[k]
        jf = top_ch_far[k]
        df_out = w_eout[k, 1] if jf >= 0 else 0.0
        _newton_matrix(dm[lo:hi], w_dfa[lo:hi], w_dfb[lo:hi], w_ein[k, 1], df_out, c, w_lo[lo:hi], w_di[lo:hi],
                       w_up[lo:hi])
        ji = top_ch_in[k]
        w_coup[k, 0] = 0.0
        w_coup[k, 2] = 0.0
        if ji < nf:
            w_coup[k, 0] = -c * w_ein[k, 2]
            w_coup[k, 2] = c * w_ein[k, 1]
            G[ji, ji] += c * w_ein[k, 2]
        w_coup[k, 1] = 0.0
        w_coup[k, 3] = 0.0
        if 0 <= jf < nf:
            w_coup[k, 1] = c * w_eout[k, 2]
            w_coup[k, 3] = -c * w_eout[k, 1]
            G[jf, jf] -= c * w_eout[k, 2]
    for e in range(top_face_kind.shape[0]):
        if fopen[e] == 0.0:
            continue
        a = top_face_a[e]
        b = top_face_b[e]
        da = c * w_nface[e, 1]
        db = c * w_nface[e, 2]
        if a < nf:
            G[a, a] += da
            if b < nf:
                G[a, b] += db
        if b < nf:
            G[b, b] -= db
            if a < nf:
                G[b, a] -= da
    for j in range(nf):
        if mode[j] == ZERO_PINNED:
            for q in range(nf):
                G[j, q] = 0.0
            G[j, j] = 1.0
        elif mode[j] == ZERO_SETTLED and G[j, j] == 0.0:
            G[j, j] = 1.0


@njit(cache=True, error_model="numpy", inline="always")
def _block_solve(lo, di, up, rhs, x, cp, den, dq, u, first, v, last):
    """Thomas sweeps of one channel block for the right side (into x) and, with ``first`` /
    ``last``, for the unit vectors at its first / last cell (into u / v), in one forward and
    one backward pass. The right side's arithmetic is the fluid kernel's ``_thomas``, so a
    channel between held nodes gives its bits; the pivots den and ratios cp are kept."""
    m = di.shape[0]
    den[0] = di[0]
    cp[0] = up[0] / di[0]
    dq[0] = rhs[0] / di[0]
    uq = 1.0 / di[0]
    if first:
        u[0] = uq
    for i in range(1, m):
        d = di[i] - lo[i] * cp[i - 1]
        den[i] = d
        cp[i] = up[i] / d
        dq[i] = (rhs[i] - lo[i] * dq[i - 1]) / d
        if first:
            uq = (0.0 - lo[i] * uq) / d
            u[i] = uq
    x[m - 1] = dq[m - 1]
    if last:
        v[m - 1] = 1.0 / den[m - 1]
    for i in range(m - 2, -1, -1):
        x[i] = dq[i] - cp[i] * x[i + 1]
        if first:
            u[i] = u[i] - cp[i] * u[i + 1]
        if last:
            v[i] = 0.0 - cp[i] * v[i + 1]


@njit(cache=True, error_model="numpy")
def _dense_solve(G, y):
    """Solve G z = y in place (z into y, G destroyed) by Gaussian elimination with partial
    pivoting; False when a pivot is zero or not finite."""
    n = y.shape[0]
    for col in range(n):
        piv = col
        best = abs(G[col, col])
        for r in range(col + 1, n):
            if abs(G[r, col]) > best:
                best = abs(G[r, col])
                piv = r
        if not (best > 0.0 and best < np.inf):
            return False
        if piv != col:
            for q in range(col, n):
                G[col, q], G[piv, q] = G[piv, q], G[col, q]
            y[col], y[piv] = y[piv], y[col]
        inv = 1.0 / G[col, col]
        for r in range(col + 1, n):
            fac = G[r, col] * inv
            if fac != 0.0:
                for q in range(col + 1, n):
                    G[r, q] -= fac * G[col, q]
                y[r] -= fac * y[col]
    for r in range(n - 1, -1, -1):
        s = y[r]
        for q in range(r + 1, n):
            s -= G[r, q] * y[q]
        y[r] = s / G[r, r]
    return True


@njit(cache=True, error_model="numpy", inline="always")
def solve(rhs, out, top, w):
    """Solve (Newton matrix) out = rhs exactly by block elimination onto the node unknowns
    (module docstring); the matrix is that of :func:`build_matrix` and is left unchanged.
    False when the node system is singular."""
    top_ch_far = top.ch_far
    top_ch_in = top.ch_in
    top_ch_lo = top.ch_lo
    top_ch_n = top.ch_n
    top_n_free = top.n_free
    w_G = w.G
    w_Gw = w.Gw
    w_coup = w.coup
    w_cp = w.cp
    w_den = w.den
    w_di = w.di
    w_dq = w.dq
    w_lo = w.lo
    w_ry = w.ry
    w_u = w.u
    w_up = w.up
    w_v = w.v
    nf = top_n_free
    m = rhs.shape[0] - nf
    Gw, ry = w_Gw, w_ry
    for a in range(nf):
        ry[a] = rhs[m + a]
        for b in range(nf):
            Gw[a, b] = w_G[a, b]
    for k in range(top_ch_lo.shape[0]):
        lo = top_ch_lo[k]
        n = top_ch_n[k]
        hi = lo + n
        ji = top_ch_in[k]
        jf = top_ch_far[k]
        free_in = ji < nf
        free_far = 0 <= jf < nf
        _block_solve(w_lo[lo:hi], w_di[lo:hi], w_up[lo:hi], rhs[lo:hi], out[lo:hi], w_cp[lo:hi], w_den[lo:hi],
                     w_dq[lo:hi], w_u[lo:hi], free_in, w_v[lo:hi], free_far)
        ca, cb, da, db = w_coup[k, 0], w_coup[k, 1], w_coup[k, 2], w_coup[k, 3]
        if free_in:
            ry[ji] -= da * out[lo]
            Gw[ji, ji] -= da * w_u[lo] * ca
            if free_far:
                Gw[jf, ji] -= db * w_u[hi - 1] * ca
        if free_far:
            ry[jf] -= db * out[hi - 1]
            Gw[jf, jf] -= db * w_v[hi - 1] * cb
            if free_in:
                Gw[ji, jf] -= da * w_v[lo] * cb
    if nf > 0:
        if not _dense_solve(Gw, ry):
            return False
        for a in range(nf):
            out[m + a] = ry[a]
        for k in range(top_ch_lo.shape[0]):
            lo = top_ch_lo[k]
            hi = lo + top_ch_n[k]
            ji = top_ch_in[k]
            jf = top_ch_far[k]
            if ji < nf:
                s = w_coup[k, 0] * ry[ji]
                for i in range(lo, hi):
                    out[i] -= s * w_u[i]
            if 0 <= jf < nf:
                s = w_coup[k, 1] * ry[jf]
                for i in range(lo, hi):
                    out[i] -= s * w_v[i]
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _norm(mval, psi, c, f, gross, dm, x, tol_abs, tol_rel, G, m, mode):
    """Largest |m_i - psi_i - c f_i| over its tolerance w_i (tol_abs + tol_rel |x_i|) plus
    the round-off floor ROUNDOFF_FLOOR (m_i + |psi_i| + c gross_i) (the fluid kernel's norm):
    w_i = dm_i, at a zero-volume node |its Newton diagonal| (the residual in pressure units);
    pinned nodes do not count. inf for a NaN."""
    norm = 0.0
    for i in range(x.shape[0]):
        cap = dm[i]
        if i >= m:
            md = mode[i - m]
            if md == ZERO_PINNED:
                continue
            if md == ZERO_SETTLED:
                cap = abs(G[i - m, i - m])
        r = mval[i] - psi[i] - c * f[i]
        floor = ROUNDOFF_FLOOR * (mval[i] + abs(psi[i]) + c * gross[i])
        v = abs(r) / (cap * (tol_abs + tol_rel * abs(x[i])) + floor)
        if not v <= 1e300:
            if r == 0.0:
                continue
            return np.inf
        norm = max(norm, v)
    return norm


@njit(cache=True, error_model="numpy", inline="always")
def _valid(x, net, top):
    """Every pressure finite and above its floor: a channel's cells above the channel's
    (-p_atm or its softest tube's collapse pressure), nodes above -p_atm."""
    net_floor = net.floor
    net_h = net.h
    net_pa = net.pa
    top_ch_lo = top.ch_lo
    top_ch_n = top.ch_n
    m = net_h.shape[0]
    for k in range(top_ch_lo.shape[0]):
        for i in range(top_ch_lo[k], top_ch_lo[k] + top_ch_n[k]):
            if not (x[i] > net_floor[k] and x[i] < np.inf):
                return False
    for i in range(m, x.shape[0]):
        if not (x[i] > -net_pa and x[i] < np.inf):
            return False
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _neighbour_range(x, net, top, fopen, pn, j):
    """[min, max] of the pressures at the other ends of node j's open faces (inf, -inf if
    it has none)."""
    net_h = net.h
    top_ch_far = top.ch_far
    top_ch_in = top.ch_in
    top_ch_lo = top.ch_lo
    top_ch_n = top.ch_n
    top_face_a = top.face_a
    top_face_b = top.face_b
    top_face_kind = top.face_kind
    top_n_free = top.n_free
    m = net_h.shape[0]
    nf = top_n_free
    lo_ = np.inf
    hi_ = -np.inf
    for k in range(top_ch_lo.shape[0]):
        if top_ch_in[k] == j:
            q = x[top_ch_lo[k]]
            lo_ = min(lo_, q)
            hi_ = max(hi_, q)
        if top_ch_far[k] == j:
            q = x[top_ch_lo[k] + top_ch_n[k] - 1]
            lo_ = min(lo_, q)
            hi_ = max(hi_, q)
    for e in range(top_face_kind.shape[0]):
        if fopen[e] == 0.0:
            continue
        o = -1
        if top_face_a[e] == j:
            o = top_face_b[e]
        elif top_face_b[e] == j:
            o = top_face_a[e]
        if o < 0:
            continue
        q = x[m + o] if o < nf else pn[o]
        lo_ = min(lo_, q)
        hi_ = max(hi_, q)
    return lo_, hi_


@njit(cache=True, error_model="numpy", inline="always")
def _settle(x, psi, c, net, top, fopen, mode, w, counters):
    """Settle the zero-volume rows: solve g_j = -psi_j - c f_j = 0 for their own pressures,
    the rest of x fixed, by the reference's safeguarded Newton (``NetworkStepper._settle``,
    transcribed decision by decision): each row's g rises with its own pressure, so a row
    takes its Newton iterate where that stays inside its bracket -- its neighbours' pressure
    range, narrowed by the signs of g seen so far -- else the bracket's midpoint (a choked
    or closed face can make the derivative vanish). Stops at round-off: every |g| below
    ROUNDOFF_FLOOR (|psi_j| + c gross_j), or no row moved by more than SETTLE_TOL of its
    absolute pressure, or after SETTLE_MAX_ITER corrections. Held pressures in w.pn."""
    net_R = net.R
    net_T = net.T
    net_face_par = net.face_par
    net_h = net.h
    net_mu = net.mu
    net_pa = net.pa
    top_ch_far = top.ch_far
    top_ch_in = top.ch_in
    top_ch_lo = top.ch_lo
    top_ch_n = top.ch_n
    top_face_a = top.face_a
    top_face_b = top.face_b
    top_face_kind = top.face_kind
    top_n_free = top.n_free
    w_Gw = w.Gw
    w_dq = w.dq
    w_pn = w.pn
    w_ry = w.ry
    w_zidx = w.zidx
    w_zlow = w.zlow
    w_zhigh = w.zhigh
    w_zdiag = w.zdiag
    w_zgross = w.zgross
    w_zstep = w.zstep
    w_zcoupled = w.zcoupled
    m = net_h.shape[0]
    nf = top_n_free
    pa, mu, h, R, T = net_pa, net_mu, net_h, net_R, net_T
    pn, J, g, idx = w_pn, w_Gw, w_ry, w_zidx
    nz = 0
    for j in range(nf):
        idx[j] = -1
        if mode[j] == ZERO_SETTLED:
            idx[j] = nz
            nz += 1
    if nz == 0:
        return
    for z in range(nz):
        w_zlow[z] = -np.inf   # the sign bracket: g < 0 seen at zlow, g > 0 at zhigh
        w_zhigh[z] = np.inf
        w_zcoupled[z] = 0
    for e in range(top_face_kind.shape[0]):  # rows joined to another settled row
        if fopen[e] == 0.0:
            continue
        a = top_face_a[e]
        b = top_face_b[e]
        if a < nf and b < nf and idx[a] >= 0 and idx[b] >= 0:
            w_zcoupled[idx[a]] = 1
            w_zcoupled[idx[b]] = 1
    for _ in range(SETTLE_MAX_ITER):
        for j in range(nf):
            pn[j] = x[m + j]
        for a in range(nz):
            g[a] = 0.0
            w_zgross[a] = 0.0
            for b in range(nz):
                J[a, b] = 0.0
        for k in range(top_ch_lo.shape[0]):  # channel ends on a settled node
            lo = top_ch_lo[k]
            n = top_ch_n[k]
            j = top_ch_in[k]
            if j < nf and idx[j] >= 0:
                F, dfc, dfn = end_face(R[lo:lo + n], T[lo:lo + n], 0, 0.0, pn[j], x[lo], False, True, pa, mu,
                                       0.5 * h[lo])
                g[idx[j]] -= F
                w_zgross[idx[j]] += abs(F)
                J[idx[j], idx[j]] += c * dfn
            j = top_ch_far[k]
            if 0 <= j < nf and idx[j] >= 0:
                i = lo + n - 1
                F, dfc, dfn = end_face(R[lo:lo + n], T[lo:lo + n], n - 1, 0.0, pn[j], x[i], False, False, pa, mu,
                                       0.5 * h[i])
                g[idx[j]] += F
                w_zgross[idx[j]] += abs(F)
                J[idx[j], idx[j]] -= c * dfn
        for e in range(top_face_kind.shape[0]):
            if fopen[e] == 0.0:
                continue
            a = top_face_a[e]
            b = top_face_b[e]
            za = idx[a] if a < nf else -1
            zb = idx[b] if b < nf else -1
            if za < 0 and zb < 0:
                continue
            F, da, db = node_face(top_face_kind[e], net_face_par[e], pn[a], pn[b], pa)
            if za >= 0:
                g[za] -= F
                w_zgross[za] += abs(F)
                J[za, za] += c * da
                if zb >= 0:
                    J[za, zb] += c * db
            if zb >= 0:
                g[zb] += F
                w_zgross[zb] += abs(F)
                J[zb, zb] -= c * db
                if za >= 0:
                    J[zb, za] -= c * da
        counters[N_FLUXES] += 1
        # the right side of the correction, psi + c f = -g (g the reference's residual);
        # settled when every row's residual is at round-off
        done = True
        for j in range(nf):
            z = idx[j]
            if z >= 0:
                g[z] = psi[m + j] + c * g[z]
                if not abs(g[z]) <= ROUNDOFF_FLOOR * (abs(psi[m + j]) + c * w_zgross[z]):
                    done = False
        if done:
            return
        for j in range(nf):  # the sign brackets and the clipping range, at the iterate now
            z = idx[j]
            if z < 0:
                continue
            p = x[m + j]
            if g[z] > 0.0:   # too little pressure: the root lies above
                w_zlow[z] = max(w_zlow[z], p)
            elif g[z] < 0.0:
                w_zhigh[z] = min(w_zhigh[z], p)
            w_zdiag[z] = J[z, z]   # the Newton derivative, before a vanished one is made 1
            if J[z, z] == 0.0:
                J[z, z] = 1.0
        counters[N_SOLVES] += 1
        solved = _dense_solve(J[:nz, :nz], g[:nz])
        if solved:
            for z in range(nz):
                solved = solved and math.isfinite(g[z])
        moved = 0.0
        for j in range(nf):
            z = idx[j]
            if z < 0:
                continue
            nlo, nhi = _neighbour_range(x, net, top, fopen, pn, j)
            lo_ = max(nlo, w_zlow[z])
            hi_ = min(nhi, w_zhigh[z])
            if not lo_ <= hi_:  # its neighbours moved past an old sign: drop that sign
                lo_, hi_ = min(lo_, hi_), max(lo_, hi_)
            # a row joined to another settled row: its sign bracket assumed that row fixed,
            # but Newton moves both, so its iterate need only lie within its neighbours
            near_lo, near_hi = (nlo, nhi) if w_zcoupled[z] else (lo_, hi_)
            p = x[m + j]
            q = p + g[z] if solved else np.nan
            if not (w_zdiag[z] != 0.0 and q >= near_lo and q <= near_hi):
                q = 0.5 * (lo_ + hi_)
            step = abs(q - p) / (abs(p) + pa)
            w_zstep[z] = step
            moved = max(moved, step)
            w_dq[z] = q
        for j in range(nf):  # every row moves at once (the ranges above saw the old ones)
            if idx[j] >= 0:
                x[m + j] = w_dq[idx[j]]
        if not moved > SETTLE_TOL:
            return
        # a sign seen at the old pressures of a row's settled neighbours says nothing now
        for e in range(top_face_kind.shape[0]):
            if fopen[e] == 0.0:
                continue
            a = top_face_a[e]
            b = top_face_b[e]
            if a < nf and b < nf and idx[a] >= 0 and idx[b] >= 0:
                for near, far in ((idx[a], idx[b]), (idx[b], idx[a])):
                    if w_zstep[far] > SETTLE_TOL:
                        w_zlow[near] = -np.inf
                        w_zhigh[near] = np.inf


@njit(cache=True, error_model="numpy", inline="always")
def _linearise(dx, f, hc, net, top, fopen, w):
    """Correct the fluxes f by their linearisation dF = dF/dp dx, face by face (so they still
    telescope); the held rows' corrections go to hc (kept apart, as the fluid kernel keeps
    its boundary corrections apart)."""
    net_h = net.h
    top_ch_far = top.ch_far
    top_ch_in = top.ch_in
    top_ch_lo = top.ch_lo
    top_ch_n = top.ch_n
    top_face_a = top.face_a
    top_face_b = top.face_b
    top_face_kind = top.face_kind
    top_n_free = top.n_free
    w_dfa = w.dfa
    w_dfb = w.dfb
    w_ein = w.ein
    w_eout = w.eout
    w_nface = w.nface
    m = net_h.shape[0]
    nf = top_n_free
    for j in range(hc.shape[0]):
        hc[j] = 0.0
    for k in range(top_ch_lo.shape[0]):
        lo = top_ch_lo[k]
        hi = lo + top_ch_n[k]
        for i in range(lo, hi - 1):
            d = w_dfa[i] * dx[i] + w_dfb[i] * dx[i + 1]
            f[i] -= d
            f[i + 1] += d
        j = top_ch_in[k]
        d = w_ein[k, 1] * dx[lo]
        if j < nf:
            d += w_ein[k, 2] * dx[m + j]
        f[lo] += d
        if j < nf:
            f[m + j] -= d
        else:
            hc[j - nf] -= d
        j = top_ch_far[k]
        if j >= 0:
            d = w_eout[k, 1] * dx[hi - 1]
            if j < nf:
                d += w_eout[k, 2] * dx[m + j]
            f[hi - 1] -= d
            if j < nf:
                f[m + j] += d
            else:
                hc[j - nf] += d
    for e in range(top_face_kind.shape[0]):
        if fopen[e] == 0.0:
            continue
        a = top_face_a[e]
        b = top_face_b[e]
        d = 0.0
        if a < nf:
            d += w_nface[e, 1] * dx[m + a]
        if b < nf:
            d += w_nface[e, 2] * dx[m + b]
        if a < nf:
            f[m + a] -= d
        else:
            hc[a - nf] -= d
        if b < nf:
            f[m + b] += d
        else:
            hc[b - nf] += d


@njit(cache=True, error_model="numpy", inline="always")
def _reverses_a_check_valve(dx, top, fopen, w):
    """Whether the fluxes linearised along dx send gas back through an open check valve
    face (F + dF < 0; the reference's ``_linear_stage`` test)."""
    top_face_a = top.face_a
    top_face_b = top.face_b
    top_face_kind = top.face_kind
    w_nface = w.nface
    nf = top.n_free
    m = dx.shape[0] - nf
    for e in range(top_face_kind.shape[0]):
        if fopen[e] == 0.0 or top_face_kind[e] != FACE_CHECK:
            continue
        a = top_face_a[e]
        b = top_face_b[e]
        da = w_nface[e, 1] * dx[m + a] if a < nf else 0.0
        db = w_nface[e, 2] * dx[m + b] if b < nf else 0.0
        if w_nface[e, 0] + (da + db) < 0.0:
            return True
    return False


@njit(cache=True, error_model="numpy")
def _newton(x, psi, c, f, hc, net, top, part, w, counters, x_lo, x_hi, tol_abs, tol_rel, memo):
    """Solve m(x) - c f(x) = psi for x in place (held pressures already in w.pn), iterates
    kept inside [x_lo, x_hi], the zero-volume rows settled before every evaluation; f
    receives the stage's fluxes, hc the held rows' linearised corrections. Returns the
    number of corrections made, or -1 if it failed; the Newton matrix of the last evaluation
    stays in w. The transcription of the reference's ``_newton`` (the fluid kernel's, with
    the settling)."""
    fopen, mode = part
    m = net.h.shape[0]
    n = x.shape[0]
    mval, dm, gross, rhs, dx = w.mval, w.dm, w.gross, w.rhs, w.dx
    for j in range(hc.shape[0]):
        hc[j] = 0.0
    _settle(x, psi, c, net, top, fopen, mode, w, counters)
    prev = 0.0
    done = 0
    for it in range(NEWTON_MAX_ITER + 1):
        evaluate(x, net, top, fopen, f, w)
        masses(x, net, top, mval, dm)
        counters[N_FLUXES] += 1
        build_matrix(dm, c, net, top, fopen, mode, w)
        norm = _norm(mval, psi, c, f, gross, dm, x, tol_abs, tol_rel, w.G, m, mode)
        if not norm <= 1e300:
            return -1
        for i in range(n):
            rhs[i] = -(mval[i] - psi[i] - c * f[i])
        if it > 0 and prev > 0.0:  # (a zero first residual says nothing of the contraction)
            memo[0] = norm / prev
            memo[1] = prev
        verdict = newton_verdict(it, norm, prev)
        if verdict == NEWTON_CONVERGED:
            return done
        if verdict == NEWTON_FAILED:
            return -1
        theta = newton_contraction(it, norm, prev, memo[0], memo[1])
        prev = norm
        counters[N_SOLVES] += 1
        if not solve(rhs, dx, top, w):
            return -1
        counters[N_NEWTON] += 1
        counters[N_JACOBIANS] += 1
        done += 1
        clipped = False
        for i in range(n):
            q = x[i] + dx[i]
            if q < x_lo:
                q = x_lo
                clipped = True
            elif q > x_hi:
                q = x_hi
                clipped = True
            x[i] = q
        if not _valid(x, net, top):
            return -1
        if linear_accept(theta, clipped, norm) and not _reverses_a_check_valve(dx, top, fopen, w):
            _linearise(dx, f, hc, net, top, fopen, w)
            masses(x, net, top, mval, dm)
            if _norm(mval, psi, c, f, gross, dm, x, tol_abs, tol_rel, w.G, m, mode) <= 1.0:
                return done
            for j in range(hc.shape[0]):
                hc[j] = 0.0
        _settle(x, psi, c, net, top, fopen, mode, w, counters)
    return -1


@njit(cache=True, error_model="numpy", inline="always")
def _error_estimate(f_1, f_2, x_2, dm, hstep, atol, rtol, net, top, w):
    """The step's local error in tolerances: ERR_CONST h (f_2 - f_1) (0 at zero-volume
    rows) through the stage-2 Newton matrix (the whole network's, by :func:`solve`) into
    w.est, each unknown weighed by its share of gas capacity dm/dp (0 at a zero-volume node)."""
    net_h = net.h
    net_vol = net.vol
    top_n_free = top.n_free
    w_est = w.est
    w_rhs = w.rhs
    n = x_2.shape[0]
    m = net_h.shape[0]
    for i in range(n):
        w_rhs[i] = ERR_CONST * hstep * (f_2[i] - f_1[i])
    for j in range(top_n_free):
        if net_vol[j] == 0.0:
            w_rhs[m + j] = 0.0
    if not solve(w_rhs, w_est, top, w):
        return np.inf
    return weighted_error(w_est, dm, x_2, atol, rtol)


@njit(cache=True, error_model="numpy", inline="always")
def _gassy_range(x, net, top):
    """(lo, hi) of the pressures of the unknowns that hold gas (cells, nodes with a volume)."""
    net_h = net.h
    net_vol = net.vol
    m = net_h.shape[0]
    lo_ = np.inf
    hi_ = -np.inf
    for i in range(x.shape[0]):
        if i >= m and net_vol[i - m] == 0.0:
            continue
        lo_ = min(lo_, x[i])
        hi_ = max(hi_, x[i])
    if lo_ > hi_:  # (no unknown holds gas)
        for i in range(x.shape[0]):
            lo_ = min(lo_, x[i])
            hi_ = max(hi_, x[i])
    return lo_, hi_


@njit(cache=True, error_model="numpy", inline="always")
def _live_range(net, top, live, t_a, t_b, lo_, hi_):
    """(lo, hi) widened by every live held entry's pressure at times t_a and t_b (s)."""
    net_held_lag = net.held_lag
    net_held_p = net.held_p
    net_held_p0 = net.held_p0
    net_held_t0 = net.held_t0
    top_held_kind = top.held_kind
    for j in range(top_held_kind.shape[0]):
        if live[j]:
            for t in (t_a, t_b):
                q = held_pressure(top_held_kind[j], net_held_p[j], net_held_p0[j], net_held_t0[j],
                                  net_held_lag[j], t)
                lo_ = min(lo_, q)
                hi_ = max(hi_, q)
    return lo_, hi_


@njit(cache=True, error_model="numpy")
def _new_work(m, nf, nh, k, e):
    n = m + nf
    rows = np.empty((11, n + nh))
    cells = np.empty((11, max(m, nf, 1)))
    return Work(rows[0], rows[1], rows[2], rows[3, :n], rows[4, :n], rows[5, :n], rows[6, :n], rows[7, :n],
                rows[8, :n], rows[9, :n], rows[10, :n], cells[0], cells[1], cells[2], cells[3], cells[4], cells[5],
                cells[6], cells[7], cells[8], cells[9], cells[10], np.zeros((k, 3)), np.zeros((k, 3)),
                np.zeros((k, 4)), np.zeros((e, 3)), np.zeros(nh), np.zeros(nh), np.empty(nf + nh),
                np.zeros((nf, nf)), np.zeros((nf, nf)), np.zeros(nf), np.zeros(nf, dtype=np.int64), np.zeros(nf),
                np.zeros(nf), np.zeros(nf), np.zeros(nf), np.zeros(nf), np.zeros(nf, dtype=np.int64))


@njit(cache=True, error_model="numpy")
def _advance_copy(x, cm, cl, net, top, part, ctl, t0, t1, jump0, state, inflow, counters, rs, x_old, x1_old):
    """Advance one copy from t0 to t1 (s, absolute: regulators follow the clock) in place, at
    most ``chunk`` step attempts at a time: the reference's ``_interval`` and ``_steps`` (the
    fluid kernel's ``_advance_one`` over the network). ``part`` = (open flag per node face,
    node mode per free node (0 volume, ZERO_SETTLED, ZERO_PINNED), live flag per held
    entry); ``cm`` + ``cl`` the carried gas of every unknown (compensated), ``inflow``
    (NH, 2) the double-double gas passed by each held entry, ``state`` the memory between
    calls (NS_*), ``rs`` the resume record (scheme.RS_*), ``x_old``, ``x1_old`` the
    predictor history, ``jump0`` the jump of the live held pressures at the start (Pa).
    Returns OK, IN_PROGRESS or a failure code."""
    fopen, mode, live = part
    rtol, atol_given, h_fixed, mp_slack, rest_tol, max_steps, chunk = ctl
    m = net.h.shape[0]
    n = x.shape[0]
    nf = top.n_free
    nh = top.held_kind.shape[0]
    K = top.ch_lo.shape[0]
    w = _new_work(m, nf, nh, K, top.face_kind.shape[0])
    f_1, f_2, dm, psi, p_1, p_2 = w.f_1, w.f_2, w.dm, w.psi, w.p_1, w.p_2
    hc_1, hc_2, pn = w.hc_1, w.hc_2, w.pn
    vol = net.vol
    m_n = cm
    memo = np.empty(2)
    span = t1 - t0
    any_live = False
    for j in range(nh):
        any_live = any_live or live[j]
    if rs[RS_PHASE] == 0.0:  # a new call
        if span <= 0.0:
            return OK
        lo_g, hi_g = _gassy_range(x, net, top)
        lo_v, hi_v = _live_range(net, top, live, t0, t1, np.inf, -np.inf)
        scale = max(abs(lo_g), abs(hi_g))
        if any_live:
            scale = max(scale, abs(lo_v), abs(hi_v))
        auto = rtol * max(scale, 1.0)
        atol = atol_given if atol_given > 0.0 else auto
        # at rest: the gas and every live boundary agree within rest_tol min(atol, auto)
        if rest_tol > 0.0 and max(hi_g, hi_v) - min(lo_g, lo_v) <= rest_tol * min(atol, auto):
            return OK
        hstep = h_fixed if h_fixed > 0.0 else state[NS_H_LAST]
        if not hstep > 0.0:
            hstep = 1e-3 * span
        jump = jump0 if h_fixed <= 0.0 else 0.0
        if any_live and h_fixed <= 0.0:
            hstep = jump_limited_step(hstep, jump, atol, state[NS_JUMP_CONST])
        rs[RS_PHASE] = 1.0
        rs[RS_T] = 0.0
        rs[RS_H] = hstep
        rs[RS_H_OLD] = 0.0
        rs[RS_N_ACC] = 0.0
        rs[RS_MEMO0] = 0.0
        rs[RS_MEMO1] = 1.0
        rs[RS_FIRST] = 1.0
        rs[RS_JUMP] = jump
        rs[RS_ATOL] = atol
        rs[RS_ATTEMPTS] = 0.0
        rs[RS_REASON] = REJ_NONE
        rs[RS_H_TRIED] = 0.0
        rs[RS_WORST_FLOOR] = np.inf
    t = rs[RS_T]
    hstep = rs[RS_H]
    h_old = rs[RS_H_OLD]
    n_acc = int(rs[RS_N_ACC])
    memo[0] = rs[RS_MEMO0]
    memo[1] = rs[RS_MEMO1]
    first = rs[RS_FIRST] != 0.0
    jump = rs[RS_JUMP]
    atol = rs[RS_ATOL]
    attempts = int(rs[RS_ATTEMPTS])
    tol_abs, tol_rel = newton_tolerances(h_fixed, atol, rtol, net.pa)
    h_min = 16.0 * 2.220446049250313e-16 * span
    budget = chunk
    status = OK
    while t < span:
        if attempts >= max_steps:
            status = FAILED_TOO_MANY_STEPS
            break
        if budget <= 0:
            status = IN_PROGRESS
            break
        budget -= 1
        attempts += 1
        last = False
        h_unclipped = hstep
        if t + hstep >= span - 1e-12 * span:
            hstep = span - t
            last = True
        rs[RS_H_TRIED] = hstep
        c = GAMMA * hstep
        # the step's maximum-principle range: the unknowns that hold gas and the live held
        # entries at the step's two ends; Newton's box a margin around it
        lo_b, hi_b = _gassy_range(x, net, top)
        lo_b, hi_b = _live_range(net, top, live, t0 + t, t0 + t + hstep, lo_b, hi_b)
        wide = 0.25 * (hi_b - lo_b) + atol
        lo_n = lo_b - wide
        hi_n = hi_b + wide
        # stage 1, predictor from the last accepted step
        mode_p, l0, l1, l2 = predictor_weights(n_acc, jump > atol, h_old, c)
        for i in range(n):
            psi[i] = m_n[i]
            if mode_p == 0:
                p_1[i] = x[i]
            elif mode_p == 1:
                p_1[i] = x[i] + l2 * (x[i] - x_old[i])
            else:
                p_1[i] = l0 * x_old[i] + l1 * x1_old[i] + l2 * x[i]
        if not _valid(p_1, net, top):
            for i in range(n):
                p_1[i] = x[i]
        _set_held(net, top, pn, t0 + t + c)
        it1 = _newton(p_1, psi, c, f_1, hc_1, net, top, (fopen, mode), w, counters, lo_n, hi_n, tol_abs,
                      tol_rel, memo)
        it2 = -1
        if it1 >= 0:
            for i in range(n):
                psi[i] = m_n[i] + B1 * hstep * f_1[i]
                p_2[i] = x[i] + (p_1[i] - x[i]) / GAMMA
            if not _valid(p_2, net, top):
                for i in range(n):
                    p_2[i] = p_1[i]
            _set_held(net, top, pn, t0 + t + hstep)
            it2 = _newton(p_2, psi, c, f_2, hc_2, net, top, (fopen, mode), w, counters, lo_n, hi_n, tol_abs,
                          tol_rel, memo)
        if it2 < 0:
            counters[N_REJECTED] += 1
            rs[RS_REASON] = REJ_NEWTON
            hstep *= NEWTON_FAIL_SHRINK
            if hstep < h_min:
                status = FAILED_STEP_TOO_SMALL
                break
            continue
        err = 0.0
        if h_fixed <= 0.0:
            counters[N_SOLVES] += 1
            err = _error_estimate(f_1, f_2, p_2, dm, hstep, atol, rtol, net, top, w)
        over = 0.0
        for i in range(n):
            if i >= m and vol[i - m] == 0.0:
                continue
            over = max(over, lo_b - p_2[i], p_2[i] - hi_b)
        if not _valid(p_2, net, top):
            low = np.inf
            for i in range(n):
                low = min(low, p_2[i])
            counters[N_REJECTED] += 1
            rs[RS_REASON] = REJ_FLOOR
            rs[RS_WORST_FLOOR] = min(rs[RS_WORST_FLOOR], low)
            hstep *= NEWTON_FAIL_SHRINK
            if h_fixed > 0.0 or hstep < h_min:
                status = FAILED_BELOW_FLOOR
                break
            continue
        if h_fixed <= 0.0 and over > mp_slack * atol:
            err = max(err, 2.0)
            rs[RS_REASON] = REJ_MAX_PRINCIPLE
        elif h_fixed <= 0.0 and not (err <= 1.0):
            rs[RS_REASON] = REJ_ERROR
        if h_fixed <= 0.0 and not (err <= 1.0):
            counters[N_REJECTED] += 1
            hstep *= rejected_step_factor(err)
            if hstep < h_min:
                status = FAILED_STEP_TOO_SMALL
                break
            continue
        # accept
        counters[N_STEPS] += 1
        if over > state[NS_OVERSHOOT]:
            state[NS_OVERSHOOT] = over
        state[NS_MAX_NEWTON] = max(state[NS_MAX_NEWTON], it1 + it2)
        for j in range(nh):  # gas from each held entry: minus its row, plus the corrections
            r1 = (0.0 - f_1[n + j]) + (0.0 - hc_1[j])
            r2 = (0.0 - f_2[n + j]) + (0.0 - hc_2[j])
            inflow[j, 0], inflow[j, 1] = dd_add(inflow[j, 0], inflow[j, 1], hstep * (B1 * r1 + B2 * r2))
        for i in range(n):
            x_old[i] = x[i]
            x1_old[i] = p_1[i]
            x[i] = p_2[i]
            dlt = hstep * (B1 * f_1[i] + B2 * f_2[i])  # compensated (Neumaier)
            s_ = m_n[i] + dlt
            bp = s_ - m_n[i]
            cl[i] += (m_n[i] - (s_ - bp)) + (dlt - bp)
            m_n[i] = s_
        h_old = hstep
        n_acc += 1
        t = span if last else t + hstep
        if h_fixed <= 0.0:
            fac = accepted_step_factor(err)
            if first and jump > atol and not last:
                state[NS_JUMP_CONST] = jump_constant(hstep, fac, jump, atol)
            first = False
            if last:
                state[NS_H_LAST] = max(h_unclipped, hstep * fac)
            else:
                hstep *= fac
    rs[RS_T] = t
    rs[RS_H] = hstep
    rs[RS_H_OLD] = h_old
    rs[RS_N_ACC] = n_acc
    rs[RS_MEMO0] = memo[0]
    rs[RS_MEMO1] = memo[1]
    rs[RS_FIRST] = 1.0 if first else 0.0
    rs[RS_ATTEMPTS] = attempts
    if status == IN_PROGRESS:
        return status
    rs[RS_PHASE] = 0.0
    if status == OK:  # the zero-volume nodes at the final state, for the read-outs
        for i in range(n):
            psi[i] = 0.0
        _set_held(net, top, pn, t1)
        _settle(x, psi, 1.0, net, top, fopen, mode, w, counters)
    return status


#: What the kernel keeps per copy (leading axis B): the unknowns x, their carried gas gas
#: and its low parts gas_lo, the predictor history x_old, x1_old (B, n); state (B, N_NSTATE);
#: inflow (B, NH, 2); counters (B, N_COUNTERS); status (B,); resume (B, N_RESUME); and the saved
#: state of the call in progress (x, gas, gas_lo, state, inflow) to put back on failure.
Memory = namedtuple("Memory", "x gas gas_lo x_old x1_old state inflow counters status resume "
                              "s_x s_gas s_gas_lo s_state s_inflow")


def new_memory(batch, n, nh) -> Memory:
    z = lambda *shape: np.zeros(shape)  # noqa: E731
    return Memory(z(batch, n), z(batch, n), z(batch, n), z(batch, n), z(batch, n), z(batch, N_NSTATE),
                  z(batch, nh, 2), np.zeros((batch, N_COUNTERS), dtype=np.int64), np.zeros(batch, dtype=np.int64),
                  z(batch, N_RESUME), z(batch, n), z(batch, n), z(batch, n), z(batch, N_NSTATE), z(batch, nh, 2))


@njit(cache=True, error_model="numpy")
def _save(mem):
    if mem.status[0] != NOT_STARTED:
        return
    mem.s_x[:, :] = mem.x
    mem.s_gas[:, :] = mem.gas
    mem.s_gas_lo[:, :] = mem.gas_lo
    mem.s_state[:, :] = mem.state
    mem.s_inflow[:, :, :] = mem.inflow
    for b in range(mem.status.shape[0]):
        mem.status[b] = IN_PROGRESS


@njit(cache=True, error_model="numpy")
def restore(mem):
    """Put every copy back as it was when the call began (and forget any call in progress)."""
    mem.x[:, :] = mem.s_x
    mem.gas[:, :] = mem.s_gas
    mem.gas_lo[:, :] = mem.s_gas_lo
    mem.state[:, :] = mem.s_state
    mem.inflow[:, :, :] = mem.s_inflow
    for b in range(mem.status.shape[0]):
        mem.resume[b, RS_PHASE] = 0.0


@njit(cache=True, error_model="numpy")
def _settle_status(mem):
    for b in range(mem.status.shape[0]):
        if mem.status[b] != OK and mem.status[b] != IN_PROGRESS:
            restore(mem)
            return b
    for b in range(mem.status.shape[0]):
        if mem.status[b] == IN_PROGRESS:
            return -2
    return -1


@njit(cache=True, error_model="numpy")
def _copy_net(params, b):
    p = Params(*params)
    return Net(p.h[b], p.A[b], p.S[b], p.R[b], p.T[b], p.same[b], p.pa[b], p.mu[b], p.floor[b], p.vol[b],
               p.held_p[b], p.held_p0[b], p.held_t0[b], p.held_lag[b], p.face_par[b])


@njit(cache=True, error_model="numpy")
def _advance_one_copy(b, topology, params, parts, settings, memory, t0, t1, jump):
    top = Topology(*topology)
    mem = Memory(*memory)
    net = _copy_net(params, b)
    fopen, mode, live = parts
    rtol, atol, h_fixed, mp_slack, rest_tol, max_steps, chunk = settings
    return _advance_copy(mem.x[b], mem.gas[b], mem.gas_lo[b], net, top, (fopen[b], mode[b], live[b]),
                         (rtol[b], atol[b], h_fixed, mp_slack, rest_tol, max_steps, chunk), t0, t1, jump[b],
                         mem.state[b], mem.inflow[b], mem.counters[b], mem.resume[b], mem.x_old[b], mem.x1_old[b])


def _advance_batch(topology, params, parts, settings, memory, t0, t1, jump):
    """Advance every copy from t0 to t1 (s), at most ``chunk`` step attempts per copy per
    call: -1 when all reached t1, -2 when one is still in progress (call again), else the
    first copy that failed (then every copy is put back as it was). ``topology``,
    ``params``: :mod:`pneugym.network._tables` (as plain tuples); ``parts`` the interval's
    (open flags (B, E) float, node modes (B, NF) int, live held entries (B, NH) bool);
    ``settings`` (rtol (B,), atol (B,) (<= 0: automatic), fixed step (0: adaptive),
    max-principle slack, rest tolerance, max_steps, chunk); ``memory``: :data:`Memory` as
    a tuple; ``jump`` (B,) Pa. The caller sets memory.status[0] = NOT_STARTED before the
    first chunk of a call."""
    mem = Memory(*memory)
    _save(mem)
    for b in range(mem.status.shape[0]):
        if mem.status[b] == IN_PROGRESS:
            mem.status[b] = _advance_one_copy(b, topology, params, parts, settings, memory, t0, t1, jump)
    return _settle_status(mem)


#: Copies are advanced one after another. (A numba-parallel build of this loop, as the fluid
#: kernel has, took over 18 CPU-minutes to compile here and was left out.)
advance_batch = njit(cache=True, error_model="numpy")(_advance_batch)


# --- the per-interval parts of every copy (what BatchedNetworkStepper.advance needs) ------
@njit(cache=True, error_model="numpy")
def _root(parent, j):
    while parent[j] != j:
        j = parent[j]
    return j


@njit(cache=True, error_model="numpy")
def interval_parts(face_a, face_b, ch_in, ch_far, zero, fopen, mode, live, parent, anchored):
    """Fill ``mode`` (B, NF) and ``live`` (B, NH) from the open flags ``fopen`` (B, E): a held
    entry is live when a channel end or an open face touches it; a zero-volume node is
    settled, or pinned when its group (zero-volume nodes joined by open faces) has no open
    face to anything that holds gas or a pressure (the reference's ``_interval_parts``).
    ``zero`` (NF,) marks the zero-volume nodes; ``parent``, ``anchored`` (NF,) are scratch."""
    nf = zero.shape[0]
    for c in range(fopen.shape[0]):
        live[c, :] = False
        for k in range(ch_in.shape[0]):
            for j in (ch_in[k], ch_far[k]):
                if j >= nf:
                    live[c, j - nf] = True
        for e in range(face_a.shape[0]):
            if fopen[c, e] > 0.0:
                for j in (face_a[e], face_b[e]):
                    if j >= nf:
                        live[c, j - nf] = True
        for j in range(nf):
            parent[j] = j
            anchored[j] = False
        for e in range(face_a.shape[0]):
            a, q = face_a[e], face_b[e]
            if fopen[c, e] > 0.0 and a < nf and q < nf and zero[a] and zero[q]:
                parent[_root(parent, a)] = _root(parent, q)
        for k in range(ch_in.shape[0]):
            for j in (ch_in[k], ch_far[k]):
                if 0 <= j < nf and zero[j]:
                    anchored[_root(parent, j)] = True
        for e in range(face_a.shape[0]):
            if fopen[c, e] > 0.0:
                a, q = face_a[e], face_b[e]
                a_zero = a < nf and zero[a]
                q_zero = q < nf and zero[q]
                if a_zero and not q_zero:
                    anchored[_root(parent, a)] = True
                if q_zero and not a_zero:
                    anchored[_root(parent, q)] = True
        for j in range(nf):
            mode[c, j] = 0
            if zero[j]:
                mode[c, j] = ZERO_SETTLED if anchored[_root(parent, j)] else ZERO_PINNED


@njit(cache=True, error_model="numpy")
def boundary_jumps(x, held, last_live, live, fopen, ch_lo, ch_n, ch_in, ch_far, face_a, face_b, jump):
    """Fill ``jump`` (B,) with the jump of the live boundary pressures at the start of an
    interval, Pa: for a held entry live in the last interval too, its change since
    (``last_live``, NaN where it was not live); for one newly live, its difference to the
    pressures at the other ends of its open faces (FluidStepper's inlet jump, entry by
    entry; the reference's ``_jump``). ``x`` (B, n) the unknowns, ``held`` (B, NH) the held
    pressures now."""
    nf = x.shape[1] - int(ch_n.sum())
    m = x.shape[1] - nf
    for c in range(x.shape[0]):
        worst = 0.0
        for j in range(held.shape[1]):
            if not live[c, j]:
                continue
            p = held[c, j]
            if not math.isnan(last_live[c, j]):
                worst = max(worst, abs(p - last_live[c, j]))
                continue
            node = nf + j
            for k in range(ch_lo.shape[0]):
                if ch_in[k] == node:
                    worst = max(worst, abs(p - x[c, ch_lo[k]]))
                if ch_far[k] == node:
                    worst = max(worst, abs(p - x[c, ch_lo[k] + ch_n[k] - 1]))
            for e in range(face_a.shape[0]):
                if fopen[c, e] > 0.0 and (face_a[e] == node or face_b[e] == node):
                    other = face_b[e] if face_a[e] == node else face_a[e]
                    q = x[c, m + other] if other < nf else held[c, other - nf]
                    worst = max(worst, abs(p - q))
        jump[c] = worst


@njit(cache=True, error_model="numpy")
def copy_fluxes(x, params, topology, fopen, b, t, out_f, out_faces, out_ein, out_eout):
    """Copy b's fluxes at its state x and time t (s): net inflow per unknown and held node
    (out_f), node faces (E, 3), channel end faces (K, 3) (read-outs)."""
    top = Topology(*topology)
    net = _copy_net(params, b)
    m = net.h.shape[0]
    w = _new_work(m, top.n_free, top.held_kind.shape[0], top.ch_lo.shape[0], top.face_kind.shape[0])
    _set_held(net, top, w.pn, t)
    evaluate(x, net, top, fopen, out_f, w)
    out_faces[:, :] = w.nface
    out_ein[:, :] = w.ein
    out_eout[:, :] = w.eout
    return w.pn.copy()


@njit(cache=True, error_model="numpy")
def copy_masses(x, params, topology, b, mval, dm):
    """Copy b's gas per unknown at x, and dm/dx."""
    masses(x, _copy_net(params, b), Topology(*topology), mval, dm)


@njit(cache=True, error_model="numpy")
def newton_system(x, params, topology, fopen, mode, b, t, c, rhs, out):
    """(Tests) Copy b's Newton matrix at x, time t and coefficient c, applied through
    :func:`solve` to rhs: out = A^-1 rhs; returns False if singular."""
    top = Topology(*topology)
    net = _copy_net(params, b)
    m = net.h.shape[0]
    n = x.shape[0]
    w = _new_work(m, top.n_free, top.held_kind.shape[0], top.ch_lo.shape[0], top.face_kind.shape[0])
    _set_held(net, top, w.pn, t)
    evaluate(x, net, top, fopen, w.f_1, w)
    masses(x, net, top, w.mval, w.dm)
    build_matrix(w.dm, c, net, top, fopen, mode, w)
    for i in range(n):
        w.rhs[i] = rhs[i]
    return solve(w.rhs, out, top, w)


@njit(cache=True, error_model="numpy")
def newton_columns(x, params, topology, fopen, mode, b, t, c, out):
    """(Tests) Copy b's Newton matrix at x as a dense (n, n) array, assembled column by
    column from the face derivatives (the matrix :func:`solve` inverts)."""
    top = Topology(*topology)
    net = _copy_net(params, b)
    m = net.h.shape[0]
    nf = top.n_free
    w = _new_work(m, nf, top.held_kind.shape[0], top.ch_lo.shape[0], top.face_kind.shape[0])
    _set_held(net, top, w.pn, t)
    evaluate(x, net, top, fopen, w.f_1, w)
    masses(x, net, top, w.mval, w.dm)
    build_matrix(w.dm, c, net, top, fopen, mode, w)
    out[:, :] = 0.0
    for k in range(top.ch_lo.shape[0]):
        lo = top.ch_lo[k]
        hi = lo + top.ch_n[k]
        for i in range(lo, hi):
            out[i, i] = w.di[i]
            if i > lo:
                out[i, i - 1] = w.lo[i]
            if i < hi - 1:
                out[i, i + 1] = w.up[i]
        ji = top.ch_in[k]
        jf = top.ch_far[k]
        if ji < nf:
            out[lo, m + ji] += w.coup[k, 0]
            out[m + ji, lo] += w.coup[k, 2]
        if 0 <= jf < nf:
            out[hi - 1, m + jf] += w.coup[k, 1]
            out[m + jf, hi - 1] += w.coup[k, 3]
    for a in range(nf):
        for q in range(nf):
            out[m + a, m + q] += w.G[a, q]
