"""Compiled (numba) kernel: advance a batch of channels over one interval.

This is the fast path of :class:`pneugym.fluid.stepper.FluidStepper`: the transcription of
the readable specification :mod:`pneugym.fluid._reference` (which explains the scheme, the
step controller and the conserved gas), with the controller's decisions taken by the same
compiled functions of :mod:`pneugym.fluid.scheme`. One channel after another, each with its
own adaptive step sequence, so a batched call gives bit-for-bit the results of one-by-one
calls. Arguments come in the named parts of :mod:`pneugym.fluid._structures`.
``tests/fluid/test_stepper.py::test_kernel_agrees_with_reference`` and
``tests/fluid/test_kernel_stages.py`` check kernel against reference.

Conventions: gauge pressure p (Pa), flux F in (p + p_atm) * m^3/s, positive toward +x;
``f[i] = F[i-1/2] - F[i+1/2]`` is the rate of change of the cell mass (p + p_atm) a h.
"""

from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange

from pneugym.fluid._structures import (
    N_SCRATCH,
    Boundaries,
    Channel,
    Face,
    Laws,
    Memory,
    Scratch,
    Settings,
    new_memory,
)
from pneugym.fluid.scheme import (
    B1,
    B2,
    BC_PRESSURE,
    BC_VALVE,
    ERR_CONST,
    FAILED_BELOW_FLOOR,
    FAILED_STEP_TOO_SMALL,
    FAILED_TOO_MANY_STEPS,
    GAMMA,
    GL_W,
    GL_X,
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
    ST_H_LAST,
    ST_INFLOW,
    ST_INFLOW_LO,
    ST_JUMP_CONST,
    ST_LAST_INLET,
    ST_LAST_KIND,
    ST_OVERSHOOT,
    accepted_step_factor,
    dd_add,
    inlet_jump,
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

_X0, _X1, _X2 = GL_X

#: Floating-point freedom of the flux and gas-content functions: fused multiply-adds only
#: (no reassociation, no NaN/inf assumptions), ~16 % off a long-wave flux evaluation. The
#: Newton, error and step logic keep strict IEEE arithmetic; the numpy reference agrees to
#: round-off (tests/fluid/test_stepper.py::test_kernel_agrees_with_reference).
FLUX_MATH = {"contract"}
_W0, _W1, _W2 = GL_W


@njit(cache=True, inline="always", error_model="numpy", fastmath=FLUX_MATH)
def _area(A, S, i, p):
    a = 0.0
    da = 0.0
    for j in range(A.shape[1]):
        u = 1.0 + S[i, j] * p
        a += A[i, j] * u * u
        da += 2.0 * A[i, j] * S[i, j] * u
    return a, da


@njit(cache=True, inline="always", error_model="numpy", fastmath=FLUX_MATH)
def _perm(R, T, i, p):
    if R.shape[1] == 1:  # one tube (every cell of the built-in grids): K = u^4 / R, u = 1 + T p
        u = 1.0 + T[i, 0] * p
        u3 = u * u * u
        inv = 1.0 / R[i, 0]
        return u3 * u * inv, 4.0 * T[i, 0] * u3 * inv
    if R.shape[1] == 2:  # the long-wave laws: K = a b / (R0 b + R1 a), a = u0^4, b = u1^4
        u0 = 1.0 + T[i, 0] * p
        u1 = 1.0 + T[i, 1] * p
        s0 = u0 * u0
        s1 = u1 * u1
        a = s0 * s0
        b = s1 * s1
        inv = 1.0 / (R[i, 0] * b + R[i, 1] * a)  # one division for K and dK/dp
        k = a * b * inv
        da = 4.0 * T[i, 0] * s0 * u0
        db = 4.0 * T[i, 1] * s1 * u1
        return k, inv * (da * b + a * db - k * (R[i, 0] * db + R[i, 1] * da))
    res = 0.0
    dsum = 0.0
    for j in range(R.shape[1]):
        v = 1.0 / (1.0 + T[i, j] * p)
        v4 = v * v * v * v
        res += R[i, j] * v4
        dsum += 4.0 * R[i, j] * T[i, j] * v4 * v
    k = 1.0 / res
    return k, k * k * dsum


@njit(cache=True, inline="always", error_model="numpy", fastmath=FLUX_MATH)
def _g(R, T, i, q, pa):
    """Kirchhoff integrand g(q) = K(q)(q + p_atm) and its derivative (law of cell i)."""
    k, dk = _perm(R, T, i, q)
    return k * (q + pa), dk * (q + pa) + k


@njit(cache=True, error_model="numpy", fastmath=FLUX_MATH)
def _kirchhoff(R, T, i, pl, pr, pa, mu, dist):
    """Flux left -> right over ``dist`` in one law, int_pr^pl K(q)(q+pa) dq / (mu dist) by
    the 3-point rule, and the rule's derivatives with respect to pl and pr (mixtures)."""
    dp = pl - pr
    q0 = pr + _X0 * dp
    q1 = pr + _X1 * dp
    q2 = pr + _X2 * dp
    g0, dg0 = _g(R, T, i, q0, pa)
    g1, dg1 = _g(R, T, i, q1, pa)
    g2, dg2 = _g(R, T, i, q2, pa)
    s = _W0 * g0 + _W1 * g1 + _W2 * g2
    sx = _W0 * dg0 * _X0 + _W1 * dg1 * _X1 + _W2 * dg2 * _X2
    s1x = _W0 * dg0 * (1.0 - _X0) + _W1 * dg1 * (1.0 - _X1) + _W2 * dg2 * (1.0 - _X2)
    c = 1.0 / (mu * dist)
    return dp * s * c, (s + dp * sx) * c, (-s + dp * s1x) * c


@njit(cache=True, inline="always", error_model="numpy", fastmath=FLUX_MATH)
def _tube_flux(R, T, i, pl, pr, pa, mu, dist):
    """Flux left -> right over ``dist`` in the one-tube law of cell i, and w = 1/(R mu dist).

    K(q)(q + p_atm) = (1 + T q)^4 (q + p_atm) / R is a degree-5 polynomial, so the 3-point
    rule is exact, and the derivatives are the integrand at the two ends: w (1 + T p)^4
    (p + p_atm) at p_l and minus that at p_r (see :func:`_fluxes`)."""
    dp = pl - pr
    t = T[i, 0]
    q0 = pr + _X0 * dp
    q1 = pr + _X1 * dp
    q2 = pr + _X2 * dp
    u0 = 1.0 + t * q0
    u1 = 1.0 + t * q1
    u2 = 1.0 + t * q2
    u0 *= u0
    u1 *= u1
    u2 *= u2
    s = _W0 * u0 * u0 * (q0 + pa) + _W1 * u1 * u1 * (q1 + pa) + _W2 * u2 * u2 * (q2 + pa)
    w = 1.0 / (R[i, 0] * mu * dist)
    return dp * s * w, w


@njit(cache=True, error_model="numpy", fastmath=FLUX_MATH)
def _interface(R, T, k, hl, hr, pl, pr, pa, mu):
    """Flux across the law jump between cells k, k+1: harmonic half-cell conductances
    evaluated at the mean pressure."""
    pm = 0.5 * (pl + pr)
    kl, dkl = _perm(R, T, k, pm)
    kr, dkr = _perm(R, T, k + 1, pm)
    res = 0.5 * hl / kl + 0.5 * hr / kr
    g = 1.0 / res
    dg = g * g * (0.5 * hl * dkl / (kl * kl) + 0.5 * hr * dkr / (kr * kr))
    dphi = 0.5 * (pl - pr) * (pl + pr + 2.0 * pa)  # = ((pl+pa)^2 - (pr+pa)^2)/2, no cancellation
    return g * dphi / mu, (g * (pl + pa) + 0.5 * dg * dphi) / mu, (-g * (pr + pa) + 0.5 * dg * dphi) / mu


@njit(cache=True, inline="always", error_model="numpy", fastmath=FLUX_MATH)
def _tube_interface(R, T, k, hl, hr, pl, pr, pa, mu):
    """:func:`_interface` for one-tube laws, 1/K = R (1 + T p)^-4, with one division instead
    of ten: with u = 1 + T p_mean and half-cell resistances x = c / u^4 (c = h R / 2), the
    conductance is g = 1 / (x_l + x_r) = u_l^4 u_r^4 / D, D = c_l u_r^4 + c_r u_l^4."""
    pm = 0.5 * (pl + pr)
    ul = 1.0 + T[k, 0] * pm
    ur = 1.0 + T[k + 1, 0] * pm
    ul2 = ul * ul
    ur2 = ur * ur
    ul4 = ul2 * ul2
    ur4 = ur2 * ur2
    cl = 0.5 * hl * R[k, 0]
    cr = 0.5 * hr * R[k + 1, 0]
    inv = 1.0 / (cl * ur4 + cr * ul4)
    g = ul4 * ur4 * inv
    # dg/dp_mean = 4 g^2 (c_l T_l / u_l^5 + c_r T_r / u_r^5) = 4 u_l^3 u_r^3 (c_l T_l u_r^5 + c_r T_r u_l^5) / D^2
    dg = 4.0 * ul2 * ul * ur2 * ur * inv * inv * (cl * T[k, 0] * ur4 * ur + cr * T[k + 1, 0] * ul4 * ul)
    dphi = 0.5 * (pl - pr) * (pl + pr + 2.0 * pa)
    imu = 1.0 / mu
    return (g * dphi * imu, (g * (pl + pa) + 0.5 * dg * dphi) * imu,
            (-g * (pr + pa) + 0.5 * dg * dphi) * imu)


@njit(cache=True, error_model="numpy", fastmath=FLUX_MATH)
def _fluxes(p, h, A, S, R, T, same, pa, mu, in_kind, p_in, g_in, out_kind, p_out,
            f, dfa, dfb, gross, gc, want_jac):
    """Face fluxes and their derivatives; returns (F_in, dF_in/dp0, F_out, dF_out/dp_last).

    f[i] receives the net inflow rate of cell i; dfa[k], dfb[k] the derivatives of the flux
    through interior face k (between cells k, k+1) with respect to p[k] and p[k+1];
    gross[i] the sum of |flux| through the two faces of cell i (for the round-off floor of
    the Newton residual); gc is scratch (one tube: R K(p_i)(p_i + p_atm) per cell). The
    derivatives are those of the discrete fluxes: for one tube the 3-point rule is exact, so
    they are the integrand at the two ends over mu dist; for the long-wave mixtures
    (rational K, where the rule is not exact, e.g. near collapse) the rule's own.
    """
    m = p.shape[0]
    one_tube = R.shape[1] == 1
    for i in range(m):
        f[i] = 0.0
        if one_tube and want_jac:  # R times the Kirchhoff integrand at the cell's pressure
            u = 1.0 + T[i, 0] * p[i]
            u *= u
            gc[i] = u * u * (p[i] + pa)
    for k in range(m - 1):
        if not same[k]:
            if one_tube:
                fl, da, db = _tube_interface(R, T, k, h[k], h[k + 1], p[k], p[k + 1], pa, mu)
            else:
                fl, da, db = _interface(R, T, k, h[k], h[k + 1], p[k], p[k + 1], pa, mu)
        elif one_tube:
            # dF/dp_l = g(p_l) / (mu dist), dF/dp_r = -g(p_r) / (mu dist): exact for one
            # tube, whose integrand the 3-point rule integrates exactly (a same-law face
            # joins cells of identical laws, so g(p_r) is gc[k + 1] w)
            fl, w = _tube_flux(R, T, k, p[k], p[k + 1], pa, mu, 0.5 * (h[k] + h[k + 1]))
            if want_jac:
                da = gc[k] * w
                db = -gc[k + 1] * w
        else:  # mixtures: the rule is not exact, so its own derivatives
            fl, da, db = _kirchhoff(R, T, k, p[k], p[k + 1], pa, mu, 0.5 * (h[k] + h[k + 1]))
        f[k] -= fl
        f[k + 1] += fl
        if want_jac:
            dfa[k] = da
            dfb[k] = db
        a = abs(fl)
        if k == 0:
            gross[0] = a
        else:
            gross[k] += a
        gross[k + 1] = a
    # inlet face at x = 0 (flux positive into the channel)
    f_in = 0.0
    df_in = 0.0
    if in_kind == BC_PRESSURE:
        if one_tube:
            f_in, w = _tube_flux(R, T, 0, p_in, p[0], pa, mu, 0.5 * h[0])
            df_in = -gc[0] * w if want_jac else 0.0
        else:
            f_in, da, df_in = _kirchhoff(R, T, 0, p_in, p[0], pa, mu, 0.5 * h[0])
    elif in_kind == BC_VALVE and g_in > 0.0:
        k0, dk0 = _perm(R, T, 0, p[0])
        rt = 1.0 / g_in + 0.5 * h[0] / k0
        dphi = 0.5 * (p_in - p[0]) * (p_in + p[0] + 2.0 * pa)
        f_in = dphi / (rt * mu)
        df_in = (-(p[0] + pa) / rt + dphi * (0.5 * h[0] * dk0 / (k0 * k0)) / (rt * rt)) / mu
    # far end at x = L (flux positive out of the channel)
    f_out = 0.0
    df_out = 0.0
    if out_kind == BC_PRESSURE:
        if one_tube:
            f_out, w = _tube_flux(R, T, m - 1, p[m - 1], p_out, pa, mu, 0.5 * h[m - 1])
            df_out = gc[m - 1] * w if want_jac else 0.0
        else:
            f_out, df_out, db = _kirchhoff(R, T, m - 1, p[m - 1], p_out, pa, mu, 0.5 * h[m - 1])
    f[0] += f_in
    f[m - 1] -= f_out
    if m == 1:
        gross[0] = 0.0
    gross[0] += abs(f_in)
    gross[m - 1] += abs(f_out)
    return f_in, df_in, f_out, df_out


@njit(cache=True, error_model="numpy", fastmath=FLUX_MATH)
def _mass(p, h, A, S, pa, out, dout):
    total = 0.0
    for i in range(p.shape[0]):
        a, da = _area(A, S, i, p[i])
        out[i] = (p[i] + pa) * a * h[i]
        dout[i] = (a + (p[i] + pa) * da) * h[i]
        total += out[i]
    return total


@njit(cache=True, error_model="numpy")
def _thomas(lo, di, up, rhs, x, cp, dp):
    """Solve the tridiagonal system (lo[i] p[i-1] + di[i] p[i] + up[i] p[i+1] = rhs[i])."""
    m = di.shape[0]
    cp[0] = up[0] / di[0]
    dp[0] = rhs[0] / di[0]
    for i in range(1, m):
        den = di[i] - lo[i] * cp[i - 1]
        cp[i] = up[i] / den
        dp[i] = (rhs[i] - lo[i] * dp[i - 1]) / den
    x[m - 1] = dp[m - 1]
    for i in range(m - 2, -1, -1):
        x[i] = dp[i] - cp[i] * x[i + 1]


@njit(cache=True, inline="always", error_model="numpy")
def _valid_at(S, T, i, q, pa):
    """Cell i's laws hold at pressure q: finite, absolute pressure and every radius > 0."""
    if not math.isfinite(q) or q + pa <= 0.0:
        return False
    for j in range(S.shape[1]):
        if 1.0 + S[i, j] * q <= 0.0 or 1.0 + T[i, j] * q <= 0.0:
            return False
    return True


@njit(cache=True, error_model="numpy")
def _valid(p, S, T, pa):
    for i in range(p.shape[0]):
        if not _valid_at(S, T, i, p[i], pa):
            return False
    return True


@njit(cache=True, error_model="numpy")
def _newton(p, psi, c, f, ch, bc, w, counters, p_lo, p_hi, tol_abs, tol_rel, memo):
    """Solve m(p) - c f(p) = psi for p in place, iterates kept inside [p_lo, p_hi]; ``f``
    receives the stage's fluxes, ``ch`` is the channel's laws (a Channel), ``bc`` the
    stage's boundary values (a Face), ``w`` the Scratch. Returns (converged, F_in, F_out,
    dF_in, dF_out); on return (lo, di, up) of ``w`` hold the Newton matrix. The algorithm
    and why: :func:`pneugym.fluid._reference._newton`, of which this is the transcription."""
    h, A, S, R, T, same, pa, mu = ch
    dfa, dfb, gross, gc, mval, dm = w.dfa, w.dfb, w.gross, w.gc, w.mval, w.dm
    lo, di, up, rhs, dx, cp, dq = w.lo, w.di, w.up, w.rhs, w.dx, w.cp, w.dq
    m = p.shape[0]
    prev = 0.0
    for it in range(NEWTON_MAX_ITER + 1):
        f_in, df_in, f_out, df_out = _fluxes(p, h, A, S, R, T, same, pa, mu, bc.in_kind, bc.p_in,
                                             bc.g_in, bc.out_kind, bc.p_out, f, dfa, dfb, gross, gc, True)
        _mass(p, h, A, S, pa, mval, dm)
        counters[N_FLUXES] += 1
        norm = 0.0
        finite = True
        for i in range(m):  # residual and its norm (no branches: the loop vectorises)
            r = mval[i] - psi[i] - c * f[i]
            rhs[i] = -r
            floor = ROUNDOFF_FLOOR * (mval[i] + abs(psi[i]) + c * gross[i])
            v = abs(r) / (dm[i] * (tol_abs + tol_rel * abs(p[i])) + floor)
            finite = finite and v <= 1e300  # False for NaN or inf
            norm = max(norm, v)
        if not finite:
            return False, 0.0, 0.0, 0.0, 0.0
        _newton_matrix(dm, dfa, dfb, df_in, df_out, c, lo, di, up)
        if it > 0:
            memo[0] = norm / prev
            memo[1] = prev
        verdict = newton_verdict(it, norm, prev)
        if verdict == NEWTON_CONVERGED:
            return True, f_in, f_out, 0.0, 0.0
        if verdict == NEWTON_FAILED:
            return False, 0.0, 0.0, 0.0, 0.0
        theta = newton_contraction(it, norm, prev, memo[0], memo[1])
        prev = norm
        _thomas(lo, di, up, rhs, dx, cp, dq)
        counters[N_NEWTON] += 1
        counters[N_JACOBIANS] += 1
        clipped = False
        for i in range(m):
            q = p[i] + dx[i]
            if q < p_lo:
                q = p_lo
                clipped = True
            elif q > p_hi:
                q = p_hi
                clipped = True
            if not _valid_at(S, T, i, q, pa):
                return False, 0.0, 0.0, 0.0, 0.0
            p[i] = q
        if linear_accept(theta, clipped, norm):
            for k in range(m - 1):  # the fluxes linearised face by face (they telescope)
                d = dfa[k] * dx[k] + dfb[k] * dx[k + 1]
                f[k] -= d
                f[k + 1] += d
            d_in = df_in * dx[0]  # the boundary corrections, apart from the boundary fluxes
            f[0] += d_in
            d_out = df_out * dx[m - 1]
            f[m - 1] -= d_out
            _mass(p, h, A, S, pa, mval, dm)
            if _residual_norm(mval, psi, c, f, gross, dm, p, tol_abs, tol_rel) <= 1.0:
                return True, f_in, f_out, d_in, d_out
    return False, 0.0, 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy")
def _newton_matrix(dm, dfa, dfb, df_in, df_out, c, lo, di, up):
    """The tridiagonal Newton matrix dm/dp - c df/dp into (lo, di, up), from the cells'
    capacities ``dm`` and the face derivatives (see _reference._Channel.newton_matrix)."""
    m = dm.shape[0]
    lo[0] = 0.0
    up[m - 1] = 0.0
    if m == 1:
        di[0] = dm[0]
    else:
        up[0] = c * dfb[0]
        di[0] = dm[0] - c * (0.0 - dfa[0])
        for i in range(1, m - 1):
            lo[i] = -c * dfa[i - 1]
            up[i] = c * dfb[i]
            di[i] = dm[i] - c * (dfb[i - 1] - dfa[i])
        lo[m - 1] = -c * dfa[m - 2]
        di[m - 1] = dm[m - 1] - c * dfb[m - 2]
    di[0] -= c * df_in
    di[m - 1] += c * df_out


@njit(cache=True, error_model="numpy")
def _residual_norm(mval, psi, c, f, gross, dm, p, tol_abs, tol_rel):
    """Largest |m_i - psi_i - c f_i| over its tolerance dm_i (tol_abs + tol_rel |p_i|) plus
    its round-off floor (see :func:`_newton`); inf for a NaN."""
    norm = 0.0
    for i in range(p.shape[0]):
        r = mval[i] - psi[i] - c * f[i]
        floor = ROUNDOFF_FLOOR * (mval[i] + abs(psi[i]) + c * gross[i])
        v = abs(r) / (dm[i] * (tol_abs + tol_rel * abs(p[i])) + floor)
        if not v <= 1e300:
            return np.inf
        norm = max(norm, v)
    return norm


@njit(cache=True, error_model="numpy")
def _interval_atol(p, in_kind, in_p0, in_p1, g_in, out_kind, p_out, rtol, atol):
    """atol as given, or (atol <= 0) rtol times the pressure scale of the interval."""
    if atol > 0.0:
        return atol
    live = in_kind == BC_PRESSURE or (in_kind == BC_VALVE and g_in > 0.0)
    scale = max(abs(in_p0), abs(in_p1)) if live else 0.0
    if out_kind == BC_PRESSURE:
        scale = max(scale, abs(p_out))
    for i in range(p.shape[0]):
        scale = max(scale, abs(p[i]))
    return rtol * max(scale, 1.0)


@njit(cache=True, error_model="numpy")
def _rest_tolerance(p, in_kind, in_p0, in_p1, g_in, out_kind, p_out, rtol, atol, rest_tol):
    """Tolerance of the rest test, Pa: ``rest_tol`` times the smaller of atol and rtol times
    the interval's pressure scale (the automatic atol). A given atol, however large, then
    cannot hide a boundary jump: the scale includes the boundary values, so a jump J is
    seen unless J <= rest_tol * rtol * scale (1e-7 of the pressures at the defaults)."""
    auto = _interval_atol(p, in_kind, in_p0, in_p1, g_in, out_kind, p_out, rtol, 0.0)
    if atol > 0.0 and atol < auto:
        return rest_tol * atol
    return rest_tol * auto


@njit(cache=True, error_model="numpy")
def rest_mask(p, in_kind, in_p0, in_p1, g_in, out_kind, p_out, rtol, atol, rest_tol, out):
    """out[b] = True where advance_batch would skip channel b (gas at rest, boundaries agree)."""
    for b in range(p.shape[0]):
        tol = _rest_tolerance(p[b], in_kind[b], in_p0[b], in_p1[b], g_in[b], out_kind[b],
                              p_out[b], rtol[b], atol[b], rest_tol)
        out[b] = tol > 0.0 and _at_rest(p[b], in_kind[b], in_p0[b], in_p1[b], g_in[b],
                                        out_kind[b], p_out[b], tol)
    return out


@njit(cache=True, error_model="numpy")
def all_at_rest(p, in_kind, in_p0, in_p1, g_in, out_kind, p_out, rtol, atol, rest_tol):
    """True when advance_batch would skip every channel (:func:`rest_mask` all True)."""
    for b in range(p.shape[0]):
        tol = _rest_tolerance(p[b], in_kind[b], in_p0[b], in_p1[b], g_in[b], out_kind[b],
                              p_out[b], rtol[b], atol[b], rest_tol)
        if not (tol > 0.0 and _at_rest(p[b], in_kind[b], in_p0[b], in_p1[b], g_in[b],
                                       out_kind[b], p_out[b], tol)):
            return False
    return True


@njit(cache=True, error_model="numpy")
def _at_rest(p, in_kind, in_p0, in_p1, g_in, out_kind, p_out, tol):
    """True when the pressure is uniform and no boundary would drive a flow (within tol Pa)."""
    lo = p[0]
    hi = p[0]
    for i in range(p.shape[0]):
        lo = min(lo, p[i])
        hi = max(hi, p[i])
    if hi - lo > tol:
        return False
    if in_kind == BC_PRESSURE or (in_kind == BC_VALVE and g_in > 0.0):
        if max(abs(in_p0 - lo), abs(in_p0 - hi), abs(in_p1 - lo), abs(in_p1 - hi)) > tol:
            return False
    if out_kind == BC_PRESSURE and max(abs(p_out - lo), abs(p_out - hi)) > tol:
        return False
    return True


@njit(cache=True, error_model="numpy")
def _advance_one(p, cm, cl, ch, floor, bnd, ctl, t0, t1, state, counters, rs, p_old, p1_old):
    """Advance one channel from t0 to t1 in place, at most ``ctl.chunk`` step attempts at a
    time: the transcription of :func:`pneugym.fluid._reference.advance_one`, which explains
    the scheme, the step controller and the conserved gas ``cm`` + ``cl``.

    ``ch`` (Channel) and ``floor`` are the channel's laws, ``bnd`` its row of Boundaries
    (scalars), ``ctl`` its Controls, ``state`` its integrator memory (columns scheme.ST_*),
    ``rs`` its resume record (scheme.RS_*) and ``p_old``, ``p1_old`` the predictor history.
    Returns OK, IN_PROGRESS (the chunk ran out: call again with the same arguments to go on,
    bit for bit as one uninterrupted call) or a failure code (``rs`` says where and why).
    """
    h, A, S, R, T, same, pa, mu = ch
    in_kind, in_p0, in_p1, g_in, out_kind, p_out = bnd
    rtol, atol, h_fixed, mp_slack, rest_tol, max_steps, chunk = ctl
    m = p.shape[0]
    w = _scratch(np.empty((N_SCRATCH, m)))
    f_1, f_2, dm, psi, p_1, p_2 = w.f_1, w.f_2, w.dm, w.psi, w.p_1, w.p_2
    lo, di, up, rhs, cp, dq, est = w.lo, w.di, w.up, w.rhs, w.cp, w.dq, w.est
    m_n = cm  # the gas at the start of the step (updated in place when a step is accepted)
    memo = np.empty(2)  # the last Newton contraction seen in this call, and from where

    span = t1 - t0
    live = in_kind == BC_PRESSURE or (in_kind == BC_VALVE and g_in > 0.0)
    if rs[RS_PHASE] == 0.0:  # a new call
        if span <= 0.0:
            return OK
        if atol > 0.0:  # given: the rest test takes the smaller of it and the automatic one
            rest = _rest_tolerance(p, in_kind, in_p0, in_p1, g_in, out_kind, p_out, rtol, atol,
                                   rest_tol)
        else:
            atol = _interval_atol(p, in_kind, in_p0, in_p1, g_in, out_kind, p_out, rtol, atol)
            rest = rest_tol * atol  # = _rest_tolerance, without a second pass over the cells
        if rest_tol > 0.0 and _at_rest(p, in_kind, in_p0, in_p1, g_in, out_kind, p_out, rest):
            state[ST_LAST_INLET] = in_p1
            state[ST_LAST_KIND] = in_kind
            return OK
        hstep = h_fixed if h_fixed > 0.0 else state[ST_H_LAST]
        if not hstep > 0.0:
            hstep = 1e-3 * span
        jump = inlet_jump(live, h_fixed, state[ST_LAST_KIND], in_kind, state[ST_LAST_INLET], in_p0, p[0])
        if live and h_fixed <= 0.0:
            hstep = jump_limited_step(hstep, jump, atol, state[ST_JUMP_CONST])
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
    tol_abs, tol_rel = newton_tolerances(h_fixed, atol, rtol, pa)
    h_min = 16.0 * 2.220446049250313e-16 * span
    slope_in = (in_p1 - in_p0) / span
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
        # Newton's box
        lo_n = p[0]
        hi_n = p[0]
        for i in range(m):
            lo_n = min(lo_n, p[i])
            hi_n = max(hi_n, p[i])
        if live:
            lo_n = min(lo_n, min(in_p0 + slope_in * t, in_p0 + slope_in * (t + hstep)))
            hi_n = max(hi_n, max(in_p0 + slope_in * t, in_p0 + slope_in * (t + hstep)))
        if out_kind == BC_PRESSURE:
            lo_n = min(lo_n, p_out)
            hi_n = max(hi_n, p_out)
        wide = 0.25 * (hi_n - lo_n) + atol
        lo_n -= wide
        hi_n += wide
        # stage 1, predictor from the last accepted step
        mode, l0, l1, l2 = predictor_weights(n_acc, jump > atol, h_old, c)
        for i in range(m):
            psi[i] = m_n[i]
            if mode == 0:
                p_1[i] = p[i]
            elif mode == 1:
                p_1[i] = p[i] + l2 * (p[i] - p_old[i])
            else:
                p_1[i] = l0 * p_old[i] + l1 * p1_old[i] + l2 * p[i]
        if not _valid(p_1, S, T, pa):
            for i in range(m):
                p_1[i] = p[i]
        ok, fin_1, fout_1, din_1, dout_1 = _newton(
            p_1, psi, c, f_1, ch, Face(in_kind, in_p0 + slope_in * (t + c), g_in, out_kind, p_out), w,
            counters, lo_n, hi_n, tol_abs, tol_rel, memo)
        if ok:
            # stage 2, predictor extrapolated from p and p_1
            for i in range(m):
                psi[i] = m_n[i] + B1 * hstep * f_1[i]
                p_2[i] = p[i] + (p_1[i] - p[i]) / GAMMA
            if not _valid(p_2, S, T, pa):
                for i in range(m):
                    p_2[i] = p_1[i]
            ok, fin_2, fout_2, din_2, dout_2 = _newton(
                p_2, psi, c, f_2, ch, Face(in_kind, in_p0 + slope_in * (t + hstep), g_in, out_kind, p_out),
                w, counters, lo_n, hi_n, tol_abs, tol_rel, memo)
        if not ok:
            counters[N_REJECTED] += 1
            rs[RS_REASON] = REJ_NEWTON
            hstep *= NEWTON_FAIL_SHRINK
            if hstep < h_min:
                status = FAILED_STEP_TOO_SMALL
                break
            continue

        err = 0.0
        over = 0.0
        if h_fixed <= 0.0:
            err = _error_estimate(f_1, f_2, p_2, dm, hstep, atol, rtol, lo, di, up, rhs, est, cp, dq)
        # discrete maximum principle
        lo_b = p[0]
        hi_b = p[0]
        for i in range(m):
            lo_b = min(lo_b, p[i])
            hi_b = max(hi_b, p[i])
        if in_kind == BC_PRESSURE or (in_kind == BC_VALVE and g_in > 0.0):
            pa_t = in_p0 + slope_in * t
            pb_t = in_p0 + slope_in * (t + hstep)
            lo_b = min(lo_b, min(pa_t, pb_t))
            hi_b = max(hi_b, max(pa_t, pb_t))
        if out_kind == BC_PRESSURE:
            lo_b = min(lo_b, p_out)
            hi_b = max(hi_b, p_out)
        low = p_2[0]
        for i in range(m):
            over = max(over, lo_b - p_2[i], p_2[i] - hi_b)
            low = min(low, p_2[i])
        if not low > floor:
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
        if over > state[ST_OVERSHOOT]:
            state[ST_OVERSHOOT] = over
        net_1 = (fin_1 - fout_1) + (din_1 - dout_1)
        net_2 = (fin_2 - fout_2) + (din_2 - dout_2)
        state[ST_INFLOW], state[ST_INFLOW_LO] = dd_add(
            state[ST_INFLOW], state[ST_INFLOW_LO], hstep * (B1 * net_1 + B2 * net_2))
        for i in range(m):
            p_old[i] = p[i]
            p1_old[i] = p_1[i]
            p[i] = p_2[i]
            x = hstep * (B1 * f_1[i] + B2 * f_2[i])  # compensated (Neumaier)
            s_ = m_n[i] + x
            bp = s_ - m_n[i]
            cl[i] += (m_n[i] - (s_ - bp)) + (x - bp)
            m_n[i] = s_
        h_old = hstep
        n_acc += 1
        t = span if last else t + hstep
        if h_fixed <= 0.0:
            fac = accepted_step_factor(err)
            if first and jump > atol and not last:
                state[ST_JUMP_CONST] = jump_constant(hstep, fac, jump, atol)
            first = False
            if last:
                state[ST_H_LAST] = max(h_unclipped, hstep * fac)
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
    rs[RS_PHASE] = 0.0  # done or failed: the next call starts afresh
    if status == OK:
        state[ST_LAST_INLET] = in_p1
        state[ST_LAST_KIND] = in_kind
    return status


@njit(cache=True, error_model="numpy")
def _error_estimate(f_1, f_2, p_2, dm, hstep, atol, rtol, lo, di, up, rhs, est, cp, dq):
    """The local error in tolerances: ERR_CONST h (f_2 - f_1) filtered through the stage-2
    Newton matrix (lo, di, up) into ``est`` (Pa), each cell weighed by its share of gas
    capacity dm/dp (see :func:`pneugym.fluid._reference.error_estimate`)."""
    m = f_1.shape[0]
    for i in range(m):
        rhs[i] = ERR_CONST * hstep * (f_2[i] - f_1[i])
    _thomas(lo, di, up, rhs, est, cp, dq)
    return weighted_error(est, dm, p_2, atol, rtol)


@njit(cache=True, error_model="numpy")
def all_finite_above(values, floor):
    """True when every value (1-D) is finite and above ``floor`` (False for NaN)."""
    for v in values:
        if not (v > floor and v < np.inf):
            return False
    return True


@njit(cache=True, error_model="numpy")
def end_pressures(p, out_kind, out_p):
    """(B,) gauge pressure at the far end of each channel, Pa: the last cell's, or the held
    outlet pressure where the far end is held."""
    out = np.empty(p.shape[0])
    for b in range(p.shape[0]):
        out[b] = out_p[b] if out_kind[b] == BC_PRESSURE else p[b, p.shape[1] - 1]
    return out


@njit(cache=True, error_model="numpy")
def save_state(p, cm, state, status, buf, aux):
    """Keep the state a call starts from (it puts it back if a channel fails) and mark every
    channel in progress; only on the first chunk of a call (status[0] == NOT_STARTED).

    ``buf`` (6, B, cells) holds the cells' gas low parts, the predictor history p_old and
    p1_old, and the saved p, gas and gas low parts; ``aux`` (B, N_RESUME + N_STATE) the
    resume records and the saved integrator memory (packed: fewer arguments to dispatch)."""
    if status[0] != NOT_STARTED:
        return
    buf[3] = p
    buf[4] = cm
    buf[5] = buf[0]
    aux[:, N_RESUME:] = state
    for b in range(status.shape[0]):
        status[b] = IN_PROGRESS


@njit(cache=True, error_model="numpy")
def restore_state(p, cm, state, buf, aux):
    """Put every channel back as it was when the call began (and forget any call in progress)."""
    p[:, :] = buf[3]
    cm[:, :] = buf[4]
    buf[0] = buf[5]
    state[:, :] = aux[:, N_RESUME:]
    for b in range(aux.shape[0]):
        aux[b, RS_PHASE] = 0.0


@njit(cache=True, error_model="numpy")
def settle(status, p, cm, state, buf, aux):
    """After a chunk: the first failed channel (then every channel is put back as it was: a
    call advances all or none), else -2 if a channel is still in progress, else -1."""
    for b in range(status.shape[0]):
        if status[b] != OK and status[b] != IN_PROGRESS:
            restore_state(p, cm, state, buf, aux)
            return b
    for b in range(status.shape[0]):
        if status[b] == IN_PROGRESS:
            return -2
    return -1


def _advance_batch(p, cm, laws, bounds, settings, memory, t0, t1):
    """Advance every channel b of the batch from t0 to t1, at most ``settings.chunk`` step
    attempts per channel per call. ``p`` (B, m) Pa and ``cm`` (B, m) Pa m^3 are the state;
    ``laws``, ``bounds``, ``settings``, ``memory``: :mod:`pneugym.fluid._structures` (as plain
    tuples or namedtuples).

    The caller sets memory.status[0] to NOT_STARTED before the first call of an interval and
    calls again while this returns -2 (a channel is still in progress: the chunk ran out), so
    a long interval returns to Python between chunks (KeyboardInterrupt gets through; the
    caller then puts the state back with :func:`restore_state`). Returns -1 when every
    channel reached t1, or the first channel that failed (status[b] a failure code); then
    no channel has moved (the work counters keep the attempt).

    One source, compiled twice: :func:`advance_batch` (serial) and
    :func:`advance_batch_parallel` (channels over the cores; prange is range when serial).
    Channels are independent, so both give the same results bit for bit.
    """
    state, counters, status, buf, aux = memory
    save_state(p, cm, state, status, buf, aux)
    for b in prange(p.shape[0]):  # (only arrays and calls in the body: parfors stay simple)
        if status[b] == IN_PROGRESS:
            status[b] = _advance_channel(b, p, cm, laws, bounds, settings, memory, t0, t1)
    return settle(status, p, cm, state, buf, aux)


@njit(cache=True, error_model="numpy")
def _advance_channel(b, p, cm, laws, bounds, settings, memory, t0, t1):
    """Channel b of :func:`advance_batch`: its slices of the named parts, then _advance_one."""
    lw = Laws(*laws)
    bd = Boundaries(*bounds)
    st = Settings(*settings)
    mem = Memory(*memory)
    return _advance_one(
        p[b], cm[b], mem.buf[0, b],
        Channel(lw.h[b], lw.A[b], lw.S[b], lw.R[b], lw.T[b], lw.same[b], lw.pa[b], lw.mu[b]), lw.floor[b],
        (bd.in_kind[b], bd.in_p0[b], bd.in_p1[b], bd.g_in[b], bd.out_kind[b], bd.p_out[b]),
        (st.rtol[b], st.atol[b], st.h_fixed, st.mp_slack, st.rest_tol, st.max_steps, st.chunk),
        t0, t1, mem.state[b], mem.counters[b], mem.aux[b, :N_RESUME], mem.buf[1, b], mem.buf[2, b])


def _compiled_as(fn, name, **options):
    """``fn`` compiled under its own ``name`` (numba's cache files are named after the
    function, so the serial and the parallel build of one source must not share one)."""
    twin = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    twin.__qualname__ = name
    twin.__doc__ = fn.__doc__
    return njit(cache=True, error_model="numpy", **options)(twin)


advance_batch = _compiled_as(_advance_batch, "advance_batch")
advance_batch_parallel = _compiled_as(_advance_batch, "advance_batch_parallel", parallel=True)


@njit(cache=True, inline="always")
def _scratch(work):
    """The named rows of one channel's scratch (N_SCRATCH, m)."""
    return Scratch(work[0], work[1], work[2], work[3], work[4], work[5], work[6], work[7], work[8],
                   work[9], work[10], work[11], work[12], work[13], work[14], work[15], work[16],
                   work[17], work[18])


def warm_up() -> None:
    """Compile (or load from the cache) the kernel on a 2-cell channel, so that a timed run
    measures the solver and not numba."""
    from pneugym.fluid.scheme import N_RESUME as _nr

    b, m = 1, 2
    one = np.ones((b, m, 1))
    laws = Laws(np.ones((b, m)), one, one * 1e-7, one, one * 1e-7, np.ones((b, 1), dtype=np.bool_),
                np.full(b, 1e5), np.full(b, 1e-5), np.full(b, -1e5))
    bounds = Boundaries(np.zeros(b, dtype=np.int64), np.ones(b), np.ones(b), np.zeros(b),
                        np.full(b, 2, dtype=np.int64), np.zeros(b))
    settings = Settings(np.full(b, 1e-3), np.zeros(b), 0.0, 1.0, 1e-3, 1000, 1000)
    memory = new_memory(b, m)
    memory.status[:] = NOT_STARTED
    assert memory.aux.shape[1] > _nr
    advance_batch(np.zeros((b, m)), np.full((b, m), 1e5), tuple(laws), tuple(bounds), tuple(settings),
                  tuple(memory), 0.0, 1e-3)
