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
from numba import njit, prange

from pneugym.fluid._kernel import FLUX_MATH, _kirchhoff, _mass, _newton_matrix, _tube_flux, _valid_at
from pneugym.fluid._kernel import _fluxes as _channel_fluxes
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
)
from pneugym.network import iso6358
from pneugym.network._tables import FACE_CHECK, FACE_ISO, FACE_LINEAR, HELD_REGULATOR, Params, Topology

#: Columns of the per-copy integrator memory kept between calls.
(NS_H_LAST, NS_OVERSHOOT, NS_JUMP_CONST, NS_MAX_NEWTON) = range(4)
N_NSTATE = 4
#: Work counters: the fluid kernel's five (scheme.COUNTER_NAMES) and the linear solves.
N_SOLVES = 5
N_COUNTERS = 6

#: One copy's parameters: the rows of :class:`~pneugym.network._tables.Params` (pa, mu scalars).
Net = namedtuple("Net", "h A S R T same pa mu floor vol held_p held_p0 held_lag face_par")
#: Work arrays of one copy. Unknown-sized (n = M + NF; f and gross n + NH, the held rows
#: last): stage fluxes f_1, f_2, gross face flux, gas mval and capacity dm, stage right side
#: psi, stage pressures p_1, p_2, Newton right side rhs and step dx, error estimate est.
#: Cell-sized (M): face derivatives dfa, dfb, one-tube integrand gc, the channel blocks
#: (lo, di, up), their Thomas factors (cp, den), forward scratch dq, the block solutions for
#: the end unit vectors u, v. Channel-sized (K, 3): inlet and far face (F, dF/dcell,
#: dF/dnode); (K, 4) the couplings (ca, cb, da, db). Node faces (E, 3): (F, dF/dp_a,
#: dF/dp_b). Held rows' linearised corrections hc_1, hc_2 (NH). Node pressures pn (NF + NH).
#: The node block G (NF, NF), its Schur copy Gw, the node right side ry.
Work = namedtuple("Work", "f_1 f_2 gross mval dm psi p_1 p_2 rhs dx est dfa dfb gc lo di up cp den dq u v "
                          "ein eout coup nface hc_1 hc_2 pn G Gw ry")


def _rebound(fn, name, **replace):
    """``fn`` compiled under ``name`` with some of its globals replaced (one source for a
    Python law and its compiled form)."""
    glob = dict(fn.__globals__)
    glob.update(replace)
    twin = types.FunctionType(fn.__code__, glob, name, fn.__defaults__, fn.__closure__)
    twin.__qualname__ = name
    return njit(cache=True)(twin)


_smooth_opening = _rebound(iso6358.smooth_opening, "smooth_opening_njit")
#: :func:`pneugym.network.iso6358.check_valve_flow_scalar`, compiled from its own source.
check_valve_flow_njit = _rebound(iso6358.check_valve_flow_scalar, "check_valve_flow_njit",
                                 smooth_opening=_smooth_opening, iso6358_flow_scalar=iso6358.iso6358_flow_njit)


@njit(cache=True, error_model="numpy")
def held_pressure(kind, p, p0, lag, t):
    """A held node's pressure at time t (s): a fixed value, or a regulator's lagged set point
    p + (p0 - p) exp(-t / lag) (lag 0: p), Pa gauge."""
    if kind == HELD_REGULATOR and lag > 0.0:
        return p + (p0 - p) * math.exp(-t / lag)
    return p


@njit(cache=True, error_model="numpy", fastmath=FLUX_MATH)
def face_law(kind, par, pa_abs, pb_abs):
    """(F, dF/dp_a, dF/dp_b) of a node face from a to b at absolute pressures (Pa):
    Pa m^3/s and m^3/s. Linear valve G ((p_a)^2 - (p_b)^2) / (2 mu) (par[0] = G/mu); ISO
    6358 (k, b); check valve (k, b, cracking, opening); regulator max_flow tanh(k (p_a -
    p_b) / max_flow)."""
    if kind == FACE_LINEAR:
        g = par[0]
        return 0.5 * g * ((pa_abs - pb_abs) * (pa_abs + pb_abs)), g * pa_abs, -g * pb_abs
    if kind == FACE_ISO:
        return iso6358.iso6358_flow_njit(pa_abs, pb_abs, par[0], par[1])
    if kind == FACE_CHECK:
        return check_valve_flow_njit(pa_abs, pb_abs, par[0], par[1], par[2], par[3])
    qmax = par[0]
    th = math.tanh(par[1] * (pa_abs - pb_abs) / qmax)
    d = par[1] * (1.0 - th * th)
    return qmax * th, d, -d


@njit(cache=True, error_model="numpy")
def _set_held(net, top, pn, t):
    nf = top.n_free
    for j in range(top.held_kind.shape[0]):
        pn[nf + j] = held_pressure(top.held_kind[j], net.held_p[j], net.held_p0[j], net.held_lag[j], t)


@njit(cache=True, error_model="numpy", fastmath=FLUX_MATH)
def evaluate(x, net, top, fopen, f, w):
    """Every face flux at the unknowns ``x`` (node pressures w.pn: the free ones are copied
    from x, the held ones must be set): f receives the net inflow of each unknown and (rows
    n.. ) of each held node, w.gross the sum of |F| over each one's faces, w the face
    derivatives."""
    h, A, S, R, T, same, pa, mu = net.h, net.A, net.S, net.R, net.T, net.same, net.pa, net.mu
    m = h.shape[0]
    nf = top.n_free
    pn = w.pn
    gross, dfa, dfb, gc = w.gross, w.dfa, w.dfb, w.gc
    for j in range(nf):
        pn[j] = x[m + j]
    for i in range(m, f.shape[0]):
        f[i] = 0.0
        gross[i] = 0.0
    one_tube = R.shape[1] == 1
    for k in range(top.ch_lo.shape[0]):
        lo = top.ch_lo[k]
        n = top.ch_n[k]
        hi = lo + n
        p = x[lo:hi]
        hk = h[lo:hi]
        Rk = R[lo:hi]
        Tk = T[lo:hi]
        _channel_fluxes(p, hk, A[lo:hi], S[lo:hi], Rk, Tk, same[lo:hi], pa, mu, BC_SEALED, 0.0, 0.0, BC_SEALED,
                        0.0, f[lo:hi], dfa[lo:hi], dfb[lo:hi], gross[lo:hi], gc[lo:hi], True)
        # inlet face, node -> first cell: FluidStepper's pressure inlet over the half cell
        j = top.ch_in[k]
        q = pn[j]
        if one_tube:
            F, wt = _tube_flux(Rk, Tk, 0, q, p[0], pa, mu, 0.5 * hk[0])
            dfc = -gc[lo] * wt
            u = 1.0 + Tk[0, 0] * q
            u *= u
            dfn = u * u * (q + pa) * wt
        else:
            F, dfn, dfc = _kirchhoff(Rk, Tk, 0, q, p[0], pa, mu, 0.5 * hk[0])
        w.ein[k, 0] = F
        w.ein[k, 1] = dfc
        w.ein[k, 2] = dfn
        f[lo] += F
        f[m + j] -= F
        gross[lo] += abs(F)
        gross[m + j] += abs(F)
        # far face, last cell -> node
        j = top.ch_far[k]
        if j >= 0:
            q = pn[j]
            if one_tube:
                F, wt = _tube_flux(Rk, Tk, n - 1, p[n - 1], q, pa, mu, 0.5 * hk[n - 1])
                dfc = gc[hi - 1] * wt
                u = 1.0 + Tk[n - 1, 0] * q
                u *= u
                dfn = -u * u * (q + pa) * wt
            else:
                F, dfc, dfn = _kirchhoff(Rk, Tk, n - 1, p[n - 1], q, pa, mu, 0.5 * hk[n - 1])
            w.eout[k, 0] = F
            w.eout[k, 1] = dfc
            w.eout[k, 2] = dfn
            f[hi - 1] -= F
            f[m + j] += F
            gross[hi - 1] += abs(F)
            gross[m + j] += abs(F)
    for e in range(top.face_kind.shape[0]):
        if fopen[e] == 0.0:
            w.nface[e, 0] = 0.0
            w.nface[e, 1] = 0.0
            w.nface[e, 2] = 0.0
            continue
        a = top.face_a[e]
        b = top.face_b[e]
        F, da, db = face_law(top.face_kind[e], net.face_par[e], pn[a] + pa, pn[b] + pa)
        w.nface[e, 0] = F
        w.nface[e, 1] = da
        w.nface[e, 2] = db
        f[m + a] -= F
        f[m + b] += F
        gross[m + a] += abs(F)
        gross[m + b] += abs(F)


@njit(cache=True, error_model="numpy")
def masses(x, net, top, mval, dm):
    """Gas of every unknown and dm/dx: the cells' channel law, (p + p_atm) V at a node."""
    m = net.h.shape[0]
    for k in range(top.ch_lo.shape[0]):
        lo = top.ch_lo[k]
        hi = lo + top.ch_n[k]
        _mass(x[lo:hi], net.h[lo:hi], net.A[lo:hi], net.S[lo:hi], net.pa, mval[lo:hi], dm[lo:hi])
    for j in range(top.n_free):
        mval[m + j] = (x[m + j] + net.pa) * net.vol[j]
        dm[m + j] = net.vol[j]


@njit(cache=True, error_model="numpy")
def build_matrix(dm, c, net, top, fopen, w):
    """The Newton matrix dm/dx - c df/dx from the last :func:`evaluate`: the channel blocks
    (w.lo, w.di, w.up, through the fluid kernel's ``_newton_matrix``), the couplings of each
    channel's end cells to free end nodes w.coup[k] = (ca, cb, da, db) (row of the first cell
    in the inlet node's column, of the last cell in the far node's, of the inlet node in the
    first cell's column, of the far node in the last cell's) and the node block w.G."""
    m = net.h.shape[0]
    nf = top.n_free
    G = w.G
    for a in range(nf):
        for b in range(nf):
            G[a, b] = 0.0
        G[a, a] = dm[m + a]
    for k in range(top.ch_lo.shape[0]):
        lo = top.ch_lo[k]
        hi = lo + top.ch_n[k]
        jf = top.ch_far[k]
        df_out = w.eout[k, 1] if jf >= 0 else 0.0
        _newton_matrix(dm[lo:hi], w.dfa[lo:hi], w.dfb[lo:hi], w.ein[k, 1], df_out, c, w.lo[lo:hi], w.di[lo:hi],
                       w.up[lo:hi])
        ji = top.ch_in[k]
        w.coup[k, 0] = 0.0
        w.coup[k, 2] = 0.0
        if ji < nf:
            w.coup[k, 0] = -c * w.ein[k, 2]
            w.coup[k, 2] = c * w.ein[k, 1]
            G[ji, ji] += c * w.ein[k, 2]
        w.coup[k, 1] = 0.0
        w.coup[k, 3] = 0.0
        if 0 <= jf < nf:
            w.coup[k, 1] = c * w.eout[k, 2]
            w.coup[k, 3] = -c * w.eout[k, 1]
            G[jf, jf] -= c * w.eout[k, 2]
    for e in range(top.face_kind.shape[0]):
        if fopen[e] == 0.0:
            continue
        a = top.face_a[e]
        b = top.face_b[e]
        da = c * w.nface[e, 1]
        db = c * w.nface[e, 2]
        if a < nf:
            G[a, a] += da
            if b < nf:
                G[a, b] += db
        if b < nf:
            G[b, b] -= db
            if a < nf:
                G[b, a] -= da


@njit(cache=True, error_model="numpy")
def _thomas_factor(lo, di, up, cp, den):
    """Forward elimination of a tridiagonal block: the pivots den and ratios cp (the
    arithmetic of the fluid kernel's ``_thomas``, so a solve gives its bits)."""
    m = di.shape[0]
    den[0] = di[0]
    cp[0] = up[0] / di[0]
    for i in range(1, m):
        den[i] = di[i] - lo[i] * cp[i - 1]
        cp[i] = up[i] / den[i]


@njit(cache=True, error_model="numpy")
def _thomas_apply(lo, cp, den, rhs, x, dq):
    m = den.shape[0]
    dq[0] = rhs[0] / den[0]
    for i in range(1, m):
        dq[i] = (rhs[i] - lo[i] * dq[i - 1]) / den[i]
    x[m - 1] = dq[m - 1]
    for i in range(m - 2, -1, -1):
        x[i] = dq[i] - cp[i] * x[i + 1]


@njit(cache=True, error_model="numpy")
def _thomas_first(lo, cp, den, x, dq):
    """The block's solution for the unit vector at its first cell."""
    m = den.shape[0]
    dq[0] = 1.0 / den[0]
    for i in range(1, m):
        dq[i] = (0.0 - lo[i] * dq[i - 1]) / den[i]
    x[m - 1] = dq[m - 1]
    for i in range(m - 2, -1, -1):
        x[i] = dq[i] - cp[i] * x[i + 1]


@njit(cache=True, error_model="numpy")
def _thomas_last(cp, den, x):
    """The block's solution for the unit vector at its last cell."""
    m = den.shape[0]
    x[m - 1] = 1.0 / den[m - 1]
    for i in range(m - 2, -1, -1):
        x[i] = 0.0 - cp[i] * x[i + 1]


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


@njit(cache=True, error_model="numpy")
def solve(rhs, out, top, w):
    """Solve (Newton matrix) out = rhs exactly by block elimination onto the node unknowns
    (module docstring); the matrix is that of :func:`build_matrix` and is left unchanged.
    False when the node system is singular."""
    nf = top.n_free
    m = rhs.shape[0] - nf
    Gw, ry = w.Gw, w.ry
    for a in range(nf):
        ry[a] = rhs[m + a]
        for b in range(nf):
            Gw[a, b] = w.G[a, b]
    for k in range(top.ch_lo.shape[0]):
        lo = top.ch_lo[k]
        n = top.ch_n[k]
        hi = lo + n
        lok, cpk, denk, dqk = w.lo[lo:hi], w.cp[lo:hi], w.den[lo:hi], w.dq[lo:hi]
        _thomas_factor(lok, w.di[lo:hi], w.up[lo:hi], cpk, denk)
        _thomas_apply(lok, cpk, denk, rhs[lo:hi], out[lo:hi], dqk)
        ji = top.ch_in[k]
        jf = top.ch_far[k]
        free_in = ji < nf
        free_far = 0 <= jf < nf
        ca, cb, da, db = w.coup[k, 0], w.coup[k, 1], w.coup[k, 2], w.coup[k, 3]
        if free_in:
            _thomas_first(lok, cpk, denk, w.u[lo:hi], dqk)
            ry[ji] -= da * out[lo]
            Gw[ji, ji] -= da * w.u[lo] * ca
            if free_far:
                Gw[jf, ji] -= db * w.u[hi - 1] * ca
        if free_far:
            _thomas_last(cpk, denk, w.v[lo:hi])
            ry[jf] -= db * out[hi - 1]
            Gw[jf, jf] -= db * w.v[hi - 1] * cb
            if free_in:
                Gw[ji, jf] -= da * w.v[lo] * cb
    if nf > 0:
        if not _dense_solve(Gw, ry):
            return False
        for a in range(nf):
            out[m + a] = ry[a]
        for k in range(top.ch_lo.shape[0]):
            lo = top.ch_lo[k]
            hi = lo + top.ch_n[k]
            ji = top.ch_in[k]
            jf = top.ch_far[k]
            if ji < nf:
                s = w.coup[k, 0] * ry[ji]
                for i in range(lo, hi):
                    out[i] -= s * w.u[i]
            if 0 <= jf < nf:
                s = w.coup[k, 1] * ry[jf]
                for i in range(lo, hi):
                    out[i] -= s * w.v[i]
    return True


@njit(cache=True, error_model="numpy")
def _norm(mval, psi, c, f, gross, dm, x, tol_abs, tol_rel, G, m):
    """Largest |m_i - psi_i - c f_i| over its tolerance cap_i (tol_abs + tol_rel |x_i|) plus
    the round-off floor (the fluid kernel's norm); cap_i = dm_i, and at a zero-volume node
    (dm = 0) the node's Newton diagonal c sum dF/dp (its inflows' sensitivity: the residual
    in pressure units). inf for a NaN."""
    norm = 0.0
    for i in range(x.shape[0]):
        cap = dm[i]
        if cap == 0.0 and i >= m:
            cap = G[i - m, i - m]
        r = mval[i] - psi[i] - c * f[i]
        floor = ROUNDOFF_FLOOR * (mval[i] + abs(psi[i]) + c * gross[i])
        den = cap * (tol_abs + tol_rel * abs(x[i])) + floor
        if r == 0.0:
            continue
        v = abs(r) / den
        if not v <= 1e300:
            return np.inf
        norm = max(norm, v)
    return norm


@njit(cache=True, error_model="numpy")
def _valid(x, net, top):
    """Every cell's laws hold at x, and every node's absolute pressure is positive."""
    m = net.h.shape[0]
    for i in range(m):
        if not _valid_at(net.S, net.T, i, x[i], net.pa):
            return False
    for i in range(m, x.shape[0]):
        if not (math.isfinite(x[i]) and x[i] + net.pa > 0.0):
            return False
    return True


@njit(cache=True, error_model="numpy")
def _clip_junctions(x, net, top, fopen, pn):
    """Keep each zero-volume node inside the range of the pressures at the other ends of
    its (open) faces, at the current iterate; True if one was moved."""
    m = net.h.shape[0]
    nf = top.n_free
    moved = False
    for j in range(nf):
        if net.vol[j] != 0.0:
            continue
        lo_ = np.inf
        hi_ = -np.inf
        for k in range(top.ch_lo.shape[0]):
            if top.ch_in[k] == j:
                q = x[top.ch_lo[k]]
                lo_ = min(lo_, q)
                hi_ = max(hi_, q)
            if top.ch_far[k] == j:
                q = x[top.ch_lo[k] + top.ch_n[k] - 1]
                lo_ = min(lo_, q)
                hi_ = max(hi_, q)
        for e in range(top.face_kind.shape[0]):
            if fopen[e] == 0.0:
                continue
            o = -1
            if top.face_a[e] == j:
                o = top.face_b[e]
            elif top.face_b[e] == j:
                o = top.face_a[e]
            if o < 0:
                continue
            q = x[m + o] if o < nf else pn[o]
            lo_ = min(lo_, q)
            hi_ = max(hi_, q)
        q = x[m + j]
        if lo_ <= hi_:
            if q < lo_:
                x[m + j] = lo_
                moved = True
            elif q > hi_:
                x[m + j] = hi_
                moved = True
    return moved


@njit(cache=True, error_model="numpy")
def _linearise(dx, f, hc, net, top, fopen, w):
    """Correct the fluxes f by their linearisation dF = dF/dp dx, face by face (so they still
    telescope); the held rows' corrections go to hc (kept apart, as the fluid kernel keeps
    its boundary corrections apart)."""
    m = net.h.shape[0]
    nf = top.n_free
    for j in range(hc.shape[0]):
        hc[j] = 0.0
    for k in range(top.ch_lo.shape[0]):
        lo = top.ch_lo[k]
        hi = lo + top.ch_n[k]
        for i in range(lo, hi - 1):
            d = w.dfa[i] * dx[i] + w.dfb[i] * dx[i + 1]
            f[i] -= d
            f[i + 1] += d
        j = top.ch_in[k]
        d = w.ein[k, 1] * dx[lo]
        if j < nf:
            d += w.ein[k, 2] * dx[m + j]
        f[lo] += d
        if j < nf:
            f[m + j] -= d
        else:
            hc[j - nf] -= d
        j = top.ch_far[k]
        if j >= 0:
            d = w.eout[k, 1] * dx[hi - 1]
            if j < nf:
                d += w.eout[k, 2] * dx[m + j]
            f[hi - 1] -= d
            if j < nf:
                f[m + j] += d
            else:
                hc[j - nf] += d
    for e in range(top.face_kind.shape[0]):
        if fopen[e] == 0.0:
            continue
        a = top.face_a[e]
        b = top.face_b[e]
        d = 0.0
        if a < nf:
            d += w.nface[e, 1] * dx[m + a]
        if b < nf:
            d += w.nface[e, 2] * dx[m + b]
        if a < nf:
            f[m + a] -= d
        else:
            hc[a - nf] -= d
        if b < nf:
            f[m + b] += d
        else:
            hc[b - nf] += d


@njit(cache=True, error_model="numpy")
def _newton(x, psi, c, f, hc, net, top, fopen, w, counters, x_lo, x_hi, tol_abs, tol_rel, memo):
    """Solve m(x) - c f(x) = psi for x in place (held pressures already in w.pn), iterates
    kept inside [x_lo, x_hi] and each zero-volume node inside its neighbours' range; f
    receives the stage's fluxes, hc the held rows' linearised corrections. Returns True when
    converged; the Newton matrix of the last evaluation stays in w. The transcription of
    the fluid kernel's ``_newton`` (and the reference's)."""
    m = net.h.shape[0]
    n = x.shape[0]
    mval, dm, gross, rhs, dx = w.mval, w.dm, w.gross, w.rhs, w.dx
    for j in range(hc.shape[0]):
        hc[j] = 0.0
    prev = 0.0
    for it in range(NEWTON_MAX_ITER + 1):
        evaluate(x, net, top, fopen, f, w)
        masses(x, net, top, mval, dm)
        counters[N_FLUXES] += 1
        build_matrix(dm, c, net, top, fopen, w)
        norm = _norm(mval, psi, c, f, gross, dm, x, tol_abs, tol_rel, w.G, m)
        if not norm <= 1e300:
            return False
        for i in range(n):
            rhs[i] = -(mval[i] - psi[i] - c * f[i])
        if it > 0:
            memo[0] = norm / prev
            memo[1] = prev
        verdict = newton_verdict(it, norm, prev)
        if verdict == NEWTON_CONVERGED:
            return True
        if verdict == NEWTON_FAILED:
            return False
        theta = newton_contraction(it, norm, prev, memo[0], memo[1])
        prev = norm
        if not solve(rhs, dx, top, w):
            return False
        counters[N_NEWTON] += 1
        counters[N_JACOBIANS] += 1
        counters[N_SOLVES] += 1
        clipped = False
        for i in range(n):
            q = x[i] + dx[i]
            if not math.isfinite(q):
                return False
            if q < x_lo:
                q = x_lo
                clipped = True
            elif q > x_hi:
                q = x_hi
                clipped = True
            x[i] = q
        if _clip_junctions(x, net, top, fopen, w.pn):
            clipped = True
        if not _valid(x, net, top):
            return False
        if linear_accept(theta, clipped, norm):
            _linearise(dx, f, hc, net, top, fopen, w)
            masses(x, net, top, mval, dm)
            if _norm(mval, psi, c, f, gross, dm, x, tol_abs, tol_rel, w.G, m) <= 1.0:
                return True
            for j in range(hc.shape[0]):
                hc[j] = 0.0
    return False


@njit(cache=True, error_model="numpy")
def _error_estimate(f_1, f_2, x_2, dm, hstep, atol, rtol, top, w):
    """The step's local error in tolerances: ERR_CONST h (f_2 - f_1) through the stage-2
    Newton matrix (the whole network's, by :func:`solve`) into w.est, each unknown weighed
    by its share of gas capacity dm/dp (0 at a zero-volume node)."""
    n = x_2.shape[0]
    for i in range(n):
        w.rhs[i] = ERR_CONST * hstep * (f_2[i] - f_1[i])
    if not solve(w.rhs, w.est, top, w):
        return np.inf
    cmax = 0.0
    for i in range(n):
        cmax = max(cmax, dm[i])
    err = 0.0
    for i in range(n):
        e = abs(w.est[i]) * (dm[i] / cmax) / (atol + rtol * abs(x_2[i]))
        if e > err:
            err = e
    return err


@njit(cache=True, error_model="numpy")
def _held_range(net, top, t_a, t_b, lo_, hi_):
    """(lo, hi) widened by every held node's pressure at times t_a and t_b (s)."""
    for j in range(top.held_kind.shape[0]):
        for t in (t_a, t_b):
            q = held_pressure(top.held_kind[j], net.held_p[j], net.held_p0[j], net.held_lag[j], t)
            lo_ = min(lo_, q)
            hi_ = max(hi_, q)
    return lo_, hi_


@njit(cache=True, error_model="numpy")
def _new_work(m, nf, nh, k, e):
    n = m + nf
    rows = np.empty((11, n + nh))
    cells = np.empty((11, max(m, 1)))
    return Work(rows[0], rows[1], rows[2], rows[3, :n], rows[4, :n], rows[5, :n], rows[6, :n], rows[7, :n],
                rows[8, :n], rows[9, :n], rows[10, :n], cells[0], cells[1], cells[2], cells[3], cells[4], cells[5],
                cells[6], cells[7], cells[8], cells[9], cells[10], np.zeros((k, 3)), np.zeros((k, 3)),
                np.zeros((k, 4)), np.zeros((e, 3)), np.zeros(nh), np.zeros(nh), np.empty(nf + nh),
                np.zeros((nf, nf)), np.zeros((nf, nf)), np.zeros(nf))


@njit(cache=True, error_model="numpy")
def _advance_copy(x, cm, cl, net, top, fopen, ctl, t0, t1, jump0, state, inflow, counters, rs, x_old, x1_old):
    """Advance one copy from t0 to t1 (s, absolute: regulators follow the clock) in place, at
    most ``chunk`` step attempts at a time: the fluid kernel's ``_advance_one`` over the
    network. ``cm`` + ``cl`` is the carried gas of every unknown (compensated), ``inflow``
    (NH, 2) the double-double gas passed by each held node, ``state`` the memory between
    calls (NS_*), ``rs`` the resume record (scheme.RS_*), ``x_old``, ``x1_old`` the
    predictor history. ``jump0`` is the jump of the held/boundary pressures at the start of
    the call (Pa, from Python). Returns OK, IN_PROGRESS or a failure code."""
    rtol, atol, h_fixed, mp_slack, max_steps, chunk = ctl
    m = net.h.shape[0]
    n = x.shape[0]
    nf = top.n_free
    nh = top.held_kind.shape[0]
    K = top.ch_lo.shape[0]
    w = _new_work(m, nf, nh, K, top.face_kind.shape[0])
    f_1, f_2, dm, psi, p_1, p_2 = w.f_1, w.f_2, w.dm, w.psi, w.p_1, w.p_2
    m_n = cm
    memo = np.empty(2)
    span = t1 - t0
    if rs[RS_PHASE] == 0.0:  # a new call
        if span <= 0.0:
            return OK
        if atol <= 0.0:
            scale = 0.0
            for i in range(n):
                scale = max(scale, abs(x[i]))
            lo_h, hi_h = _held_range(net, top, t0, t1, np.inf, -np.inf)
            if nh > 0:
                scale = max(scale, max(abs(lo_h), abs(hi_h)))
            atol = rtol * max(scale, 1.0)
        hstep = h_fixed if h_fixed > 0.0 else state[NS_H_LAST]
        if not hstep > 0.0:
            hstep = 1e-3 * span
        jump = jump0 if h_fixed <= 0.0 else 0.0
        if h_fixed <= 0.0:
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
        newton_before = counters[N_NEWTON]
        last = False
        h_unclipped = hstep
        if t + hstep >= span - 1e-12 * span:
            hstep = span - t
            last = True
        rs[RS_H_TRIED] = hstep
        c = GAMMA * hstep
        # the step's maximum-principle range: the unknowns and every held pressure
        lo_b = x[0]
        hi_b = x[0]
        for i in range(n):
            lo_b = min(lo_b, x[i])
            hi_b = max(hi_b, x[i])
        lo_b, hi_b = _held_range(net, top, t0 + t, t0 + t + hstep, lo_b, hi_b)
        wide = 0.25 * (hi_b - lo_b) + atol
        lo_n = lo_b - wide
        hi_n = hi_b + wide
        # stage 1, predictor from the last accepted step
        mode, l0, l1, l2 = predictor_weights(n_acc, jump > atol, h_old, c)
        for i in range(n):
            psi[i] = m_n[i]
            if mode == 0:
                p_1[i] = x[i]
            elif mode == 1:
                p_1[i] = x[i] + l2 * (x[i] - x_old[i])
            else:
                p_1[i] = l0 * x_old[i] + l1 * x1_old[i] + l2 * x[i]
        if not _valid(p_1, net, top):
            for i in range(n):
                p_1[i] = x[i]
        _set_held(net, top, w.pn, t0 + t + c)
        ok = _newton(p_1, psi, c, f_1, w.hc_1, net, top, fopen, w, counters, lo_n, hi_n, tol_abs, tol_rel, memo)
        if ok:
            for i in range(n):
                psi[i] = m_n[i] + B1 * hstep * f_1[i]
                p_2[i] = x[i] + (p_1[i] - x[i]) / GAMMA
            if not _valid(p_2, net, top):
                for i in range(n):
                    p_2[i] = p_1[i]
            _set_held(net, top, w.pn, t0 + t + hstep)
            ok = _newton(p_2, psi, c, f_2, w.hc_2, net, top, fopen, w, counters, lo_n, hi_n, tol_abs, tol_rel,
                         memo)
        if not ok:
            counters[N_REJECTED] += 1
            rs[RS_REASON] = REJ_NEWTON
            hstep *= NEWTON_FAIL_SHRINK
            if hstep < h_min:
                status = FAILED_STEP_TOO_SMALL
                break
            continue
        err = 0.0
        if h_fixed <= 0.0:
            err = _error_estimate(f_1, f_2, p_2, dm, hstep, atol, rtol, top, w)
            counters[N_SOLVES] += 1
        over = 0.0
        below = False
        low = np.inf
        for i in range(n):
            over = max(over, lo_b - p_2[i], p_2[i] - hi_b)
        for k in range(K):  # the floor: each channel's (collapse or -p_atm), -p_atm at nodes
            for i in range(top.ch_lo[k], top.ch_lo[k] + top.ch_n[k]):
                if not p_2[i] > net.floor[k]:
                    below = True
                    low = min(low, p_2[i])
        for i in range(m, n):
            if not p_2[i] > -net.pa:
                below = True
                low = min(low, p_2[i])
        if below:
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
        state[NS_MAX_NEWTON] = max(state[NS_MAX_NEWTON], counters[N_NEWTON] - newton_before)
        for j in range(nh):  # gas from each held node: minus its row, plus the corrections
            r1 = (0.0 - f_1[n + j]) + (0.0 - w.hc_1[j])
            r2 = (0.0 - f_2[n + j]) + (0.0 - w.hc_2[j])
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
def _settle(mem):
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
               p.held_p[b], p.held_p0[b], p.held_lag[b], p.face_par[b])


@njit(cache=True, error_model="numpy")
def _advance_one_copy(b, topology, params, fopen, settings, memory, t0, t1, jump):
    top = Topology(*topology)
    mem = Memory(*memory)
    net = _copy_net(params, b)
    rtol, atol, h_fixed, mp_slack, max_steps, chunk = settings
    return _advance_copy(mem.x[b], mem.gas[b], mem.gas_lo[b], net, top, fopen[b],
                         (rtol[b], atol[b], h_fixed, mp_slack, max_steps, chunk), t0, t1, jump[b], mem.state[b],
                         mem.inflow[b], mem.counters[b], mem.resume[b], mem.x_old[b], mem.x1_old[b])


def _advance_batch(topology, params, fopen, settings, memory, t0, t1, jump):
    """Advance every copy from t0 to t1 (s), at most ``chunk`` step attempts per copy per
    call: -1 when all reached t1, -2 when one is still in progress (call again), else the
    first copy that failed (then every copy is put back as it was). ``topology``,
    ``params``: :mod:`pneugym.network._tables` (as plain tuples); ``fopen`` (B, E) the node
    faces' open flags; ``settings`` (rtol (B,), atol (B,), fixed step, max-principle slack,
    max_steps, chunk); ``memory``: :data:`Memory` as a tuple; ``jump`` (B,) Pa. The caller
    sets memory.status[0] = NOT_STARTED before the first chunk of a call."""
    mem = Memory(*memory)
    _save(mem)
    for b in prange(mem.status.shape[0]):
        if mem.status[b] == IN_PROGRESS:
            mem.status[b] = _advance_one_copy(b, topology, params, fopen, settings, memory, t0, t1, jump)
    return _settle(mem)


def _compiled_as(fn, name, **options):
    twin = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    twin.__qualname__ = name
    twin.__doc__ = fn.__doc__
    return njit(cache=True, error_model="numpy", **options)(twin)


advance_batch = _compiled_as(_advance_batch, "advance_batch")
advance_batch_parallel = _compiled_as(_advance_batch, "advance_batch_parallel", parallel=True)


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
def newton_system(x, params, topology, fopen, b, t, c, rhs, out):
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
    build_matrix(w.dm, c, net, top, fopen, w)
    for i in range(n):
        w.rhs[i] = rhs[i]
    return solve(w.rhs, out, top, w)


@njit(cache=True, error_model="numpy")
def newton_columns(x, params, topology, fopen, b, t, c, out):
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
    build_matrix(w.dm, c, net, top, fopen, w)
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
