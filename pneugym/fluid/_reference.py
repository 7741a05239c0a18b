"""The readable specification of the stepper: one channel, the scheme of :mod:`pneugym.fluid.scheme`.

This module says what the stepper does and why; :mod:`pneugym.fluid._kernel` is its fast
(numba) transcription, and both take the step controller's decisions with the same
compiled functions of :mod:`pneugym.fluid.scheme` (one definition). Slower than the
kernel (per-call numpy overhead) but written as vectorised physics, and it accepts any
laws object with ``area(p)``, ``permeability(p)`` and ``take(idx)`` -- so user-supplied laws
a(x, p), q_1(x, p) (Eq. 11) run here. ``tests/fluid/test_stepper.py::test_kernel_agrees_with_reference``
and ``tests/fluid/test_kernel_stages.py`` check that both agree.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_banded

from pneugym.fluid import scheme as sc


class _Channel:
    """The finite-volume operator of one channel: masses, fluxes and the Jacobian."""

    def __init__(self, widths, laws, same_law, p_atm, mu):
        self.h = np.asarray(widths, float)
        self.laws = laws
        self.same = np.asarray(same_law, bool)
        self.pa = float(p_atm)
        self.mu = float(mu)
        m = self.h.size
        self.left = laws.take(np.arange(m - 1))       # law of the left cell of each face
        self.right = laws.take(np.arange(1, m))
        self.first = laws.take(np.array([0]))
        self.last = laws.take(np.array([m - 1]))
        self.dist = 0.5 * (self.h[:-1] + self.h[1:])
        self.gl_x = np.asarray(sc.GL_X)
        self.gl_w = np.asarray(sc.GL_W)

    # --- laws --------------------------------------------------------------------------
    def mass(self, p):
        """Cell masses (p + p_atm) a(p) h and their derivatives, Pa m^3."""
        a, da = self.laws.area(p)
        return (p + self.pa) * a * self.h, (a + (p + self.pa) * da) * self.h

    def _kirchhoff(self, laws, pl, pr, dist):
        """int_pr^pl K(q)(q + p_atm) dq / (mu dist), by 3-point Gauss-Legendre."""
        dp = pl - pr
        q = pr[:, None] + dp[:, None] * self.gl_x[None, :]
        k, dk = laws.permeability(q)
        g = k * (q + self.pa)
        dg = dk * (q + self.pa) + k
        s = g @ self.gl_w
        c = 1.0 / (self.mu * dist)
        return (dp * s * c, (s + dp * ((dg * self.gl_x) @ self.gl_w)) * c,
                (-s + dp * ((dg * (1 - self.gl_x)) @ self.gl_w)) * c)

    def _interface(self, pl, pr):
        """Harmonic half-cell conductances at the mean pressure, for faces across law jumps."""
        pm = 0.5 * (pl + pr)
        kl, dkl = self.left.permeability(pm)
        kr, dkr = self.right.permeability(pm)
        hl, hr = self.h[:-1], self.h[1:]
        g = 1.0 / (0.5 * hl / kl + 0.5 * hr / kr)
        dg = g * g * (0.5 * hl * dkl / kl**2 + 0.5 * hr * dkr / kr**2)
        dphi = 0.5 * (pl - pr) * (pl + pr + 2.0 * self.pa)
        return (g * dphi / self.mu, (g * (pl + self.pa) + 0.5 * dg * dphi) / self.mu,
                (-g * (pr + self.pa) + 0.5 * dg * dphi) / self.mu)

    def fluxes(self, p, bc):
        """Net inflow rate of each cell, boundary fluxes, Jacobian pieces, and per cell the
        sum of |flux| through its two faces (the round-off scale of the residual)."""
        pl, pr = p[:-1], p[1:]
        fk, dak, dbk = self._kirchhoff(self.left, pl, pr, self.dist)
        fi, dai, dbi = self._interface(pl, pr) if (~self.same).any() else (fk, dak, dbk)
        face = np.where(self.same, fk, fi)
        da = np.where(self.same, dak, dai)
        db = np.where(self.same, dbk, dbi)
        f_in = df_in = f_out = df_out = 0.0
        if bc.in_kind == sc.BC_PRESSURE:
            r = self._kirchhoff(self.first, np.array([bc.p_in]), p[:1], np.array([0.5 * self.h[0]]))
            f_in, df_in = r[0][0], r[2][0]
        elif bc.in_kind == sc.BC_VALVE and bc.g_in > 0:
            k0, dk0 = self.first.permeability(p[:1])
            rt = 1.0 / bc.g_in + 0.5 * self.h[0] / k0[0]
            dphi = 0.5 * (bc.p_in - p[0]) * (bc.p_in + p[0] + 2.0 * self.pa)
            f_in = dphi / (rt * self.mu)
            df_in = (-(p[0] + self.pa) / rt + dphi * 0.5 * self.h[0] * dk0[0] / k0[0] ** 2 / rt**2) / self.mu
        if bc.out_kind == sc.BC_PRESSURE:
            r = self._kirchhoff(self.last, p[-1:], np.array([bc.p_out]), np.array([0.5 * self.h[-1]]))
            f_out, df_out = r[0][0], r[1][0]
        f = np.zeros_like(p)
        f[:-1] -= face
        f[1:] += face
        f[0] += f_in
        f[-1] -= f_out
        gross = np.zeros_like(p)
        gross[:-1] += np.abs(face)
        gross[1:] += np.abs(face)
        gross[0] += abs(f_in)
        gross[-1] += abs(f_out)
        return f, f_in, f_out, (da, db, df_in, df_out), gross

    def newton_matrix(self, dm, c, jac):
        """Banded (1, 1) form of dm/dp - c df/dp."""
        da, db, df_in, df_out = jac
        ab = np.zeros((3, dm.size))
        diag = dm.copy()
        diag[1:] -= c * db
        diag[:-1] += c * da
        diag[0] -= c * df_in
        diag[-1] += c * df_out
        ab[1] = diag
        ab[0, 1:] = c * db        # upper: d R_i / d p_{i+1} = c dF_{i+1/2}/dp_{i+1}
        ab[2, :-1] = -c * da      # lower: d R_i / d p_{i-1} = -c dF_{i-1/2}/dp_{i-1}
        return ab

    def valid(self, p):
        if not np.all(np.isfinite(p)) or np.any(p + self.pa <= 0):
            return False
        return bool(np.all(p > self.laws.collapse_limit()))


class _BC:
    def __init__(self, in_kind, p_in, g_in, out_kind, p_out):
        self.in_kind, self.p_in, self.g_in, self.out_kind, self.p_out = in_kind, p_in, g_in, out_kind, p_out


def _newton(ch, p, psi, c, bc, counters, box, tol_abs, tol_rel, memo):
    """Damped Newton for m(p) - c f(p) = psi; returns (p, f, F_in, F_out, dF_in, dF_out, ab)
    or None (failed). The boundary fluxes are F_in + dF_in and F_out + dF_out: the d's are
    the linearised corrections of an update accepted without evaluating (else 0), kept
    apart because through a wide channel F_in ~ F_out >> the gas in it, and F_in + d would
    round d away at the scale of F_in (the mass balance drifted by that every step).

    Converged (after at least one correction: a predictor inside the tolerance is not a
    solution -- the relaxation below the tolerance would stall, and a settled channel never
    reach rest) when every cell's residual in pressure units, |r_i| / (dm_i/dp), is below
    ``tol_abs + tol_rel |p_i|`` plus its round-off floor (its terms are as large as m, psi
    and c |F|): the gas the step hands on, psi + c f(p), then differs from m(p) by no more
    than that, cell by cell. Iterates are kept inside ``box`` (a margin around the step's
    maximum-principle range): a damped Newton that cannot fly off from a near-collapse
    state. ``memo``: the last contraction observed in this call (0 before any) and the
    residual it was observed from, updated (consecutive stages have nearly the same Newton
    matrix, so the next solve's first correction uses it: scheme.newton_contraction)."""
    prev = 0.0
    for it in range(sc.NEWTON_MAX_ITER + 1):
        with np.errstate(all="ignore"):  # a diverging iterate is caught below, not raised
            f, f_in, f_out, jac, gross = ch.fluxes(p, bc)
            mval, dm = ch.mass(p)
            counters[sc.N_FLUXES] += 1
            r = mval - psi - c * f
            floor = sc.ROUNDOFF_FLOOR * (mval + np.abs(psi) + c * gross)
            norm = float(np.max(np.abs(r) / (dm * (tol_abs + tol_rel * np.abs(p)) + floor)))
        if not norm <= 1e300:  # NaN or inf
            return None
        ab = ch.newton_matrix(dm, c, jac)
        if it > 0:  # observed contraction of the residual, and from where
            memo[0], memo[1] = norm / prev, prev
        verdict = sc.newton_verdict(it, norm, prev)
        if verdict == sc.NEWTON_CONVERGED:
            return p, f, f_in, f_out, 0.0, 0.0, ab
        if verdict == sc.NEWTON_FAILED:  # out of iterations, or the residual stopped shrinking
            return None
        theta = sc.newton_contraction(it, norm, prev, memo[0], memo[1])
        prev = norm
        try:
            with np.errstate(all="ignore"):
                dx = solve_banded((1, 1), ab, -r)
        except (np.linalg.LinAlgError, ValueError):  # singular or non-finite: a failed solve
            return None
        counters[sc.N_NEWTON] += 1
        counters[sc.N_JACOBIANS] += 1
        if not np.all(np.isfinite(dx)):
            return None
        q = np.clip(p + dx, box[0], box[1])
        clipped = bool(np.any(q != p + dx))
        p = q
        if not ch.valid(p):
            return None
        if sc.linear_accept(theta, clipped, norm):
            # the residual left after this update, at the expected contraction, is inside
            # the tolerance: accept without evaluating, with the fluxes linearised about the
            # last evaluation, face by face, so they still telescope (the carried gas
            # psi + c f then equals m(p) to second order in the update)
            da, db, df_in, df_out = jac
            d = da * dx[:-1] + db * dx[1:]
            f[:-1] -= d  # (f is this iteration's own array)
            f[1:] += d
            f[0] += df_in * dx[0]
            f[-1] -= df_out * dx[-1]
            # ... provided the carried gas holds the new pressures to the tolerance: the
            # contraction of the last solve can be far off where the mass law bends (near
            # collapse), so check m(p) - psi - c f, which costs no flux evaluation, and
            # iterate on from here when it is too wide
            mval, dm = ch.mass(p)
            with np.errstate(all="ignore"):
                gap = float(np.max(np.abs(mval - psi - c * f)
                                   / (dm * (tol_abs + tol_rel * np.abs(p))
                                      + sc.ROUNDOFF_FLOOR * (mval + np.abs(psi) + c * gross))))
            if gap <= 1.0:  # the carried gas holds the new pressures (else iterate on)
                return p, f, f_in, f_out, df_in * dx[0], df_out * dx[-1], ab
    return None


def error_estimate(ab, f_1, f_2, p_2, cap, h, atol, rtol):
    """The step's local error in tolerances: ERR_CONST h (f_2 - f_1), the difference to the
    embedded first-order solution, mapped to pressure through the stage-2 Newton matrix
    ``ab`` (banded; Shampine's filtering for stiff problems), each cell weighed by its share
    ``cap / cap.max()`` of the gas capacity dm/dp (see advance_one)."""
    est = solve_banded((1, 1), ab, sc.ERR_CONST * h * (f_2 - f_1))
    return float(np.max(np.abs(est) * (cap / cap.max()) / (atol + rtol * np.abs(p_2))))


def advance_one(p, cell_gas, cell_lo, widths, laws, same_law, p_atm, mu, floor, in_kind, in_p0,
                in_p1, g_in, out_kind, p_out, t0, t1, rtol, atol, h_fixed, mp_slack, rest_tol,
                max_steps, state, counters, rs):
    """Advance one channel from t0 to t1 in place (the specification of the kernel's
    ``_advance_one``). Python code, so Ctrl-C interrupts it anywhere; there are no chunks.

    ``cell_gas`` holds the gas of each cell, (p + p_atm) a h in Pa m^3: the conserved state,
    as a compensated sum with ``cell_lo`` (Kahan-Babuska-Neumaier: cell_lo collects the
    rounding error of every update). It is updated with the stages' fluxes, the same numbers
    that enter the inflow (state[ST_INFLOW] + state[ST_INFLOW_LO], a double-double), so the
    channel's gas minus its inflow stays constant to round-off of the flux arithmetic, not of
    the sums; ``p`` solves m(p) = cell_gas to the Newton tolerance, an error that does not add
    up over steps (it would if the gas were recomputed from p after each step).

    Returns OK or a failure code: FAILED_STEP_TOO_SMALL, FAILED_BELOW_FLOOR (the step fell
    below the time resolution, the last rejection for a cell at or below ``floor``),
    FAILED_TOO_MANY_STEPS (``max_steps`` attempts in this call); ``rs`` (scheme.RS_*) then
    says where and why. ``state`` (columns scheme.ST_*) is the memory kept between calls."""
    ch = _Channel(widths, laws, same_law, p_atm, mu)
    span = t1 - t0
    if span <= 0:
        return sc.OK
    live = in_kind == sc.BC_PRESSURE or (in_kind == sc.BC_VALVE and g_in > 0)
    bscale = max(max(abs(in_p0), abs(in_p1)) if live else 0.0,
                 abs(p_out) if out_kind == sc.BC_PRESSURE else 0.0)
    auto = rtol * max(np.abs(p).max(), bscale, 1.0)
    if atol <= 0:  # automatic: rtol times the pressure scale of this interval
        atol = auto
    # the rest test's tolerance: rest_tol times the smaller of atol and the automatic one,
    # so a given atol, however large, cannot hide a boundary jump
    rest_tol = rest_tol * min(atol, auto)
    if rest_tol > 0:
        bvals = []
        if live:
            bvals += [in_p0, in_p1]
        if out_kind == sc.BC_PRESSURE:
            bvals += [p_out]
        vals = np.concatenate([p, bvals])
        if vals.max() - vals.min() <= rest_tol:
            state[sc.ST_LAST_INLET], state[sc.ST_LAST_KIND] = in_p1, in_kind
            return sc.OK  # gas at rest and boundaries agree: nothing moves, skip the solve
    slope = (in_p1 - in_p0) / span
    bc_at = lambda tt: _BC(in_kind, in_p0 + slope * tt, g_in, out_kind, p_out)  # noqa: E731
    t = 0.0  # time since t0: the step floor then depends on the interval, not the clock
    h = h_fixed if h_fixed > 0 else (state[sc.ST_H_LAST] if state[sc.ST_H_LAST] > 0 else 1e-3 * span)
    # A jump of the boundary pressure at the start of the call starts a fast inlet
    # transient; the step that suits it scales as sqrt(atol / jump) (second-order error
    # estimate), with a constant learned from the previous jump.
    jump = sc.inlet_jump(live, h_fixed, state[sc.ST_LAST_KIND], in_kind, state[sc.ST_LAST_INLET], in_p0, p[0])
    if live and h_fixed <= 0:
        h = sc.jump_limited_step(h, jump, atol, state[sc.ST_JUMP_CONST])
    # Newton's tolerance: a fraction of the step's error tolerance, or (fixed steps, for
    # convergence studies) near round-off
    tol = sc.newton_tolerances(h_fixed, atol, rtol, ch.pa)
    first = True
    h_min = 16.0 * np.finfo(float).eps * span  # steps below this vanish in t
    m_n = cell_gas
    p_old = p1_old = None  # start and stage-1 pressures of the last accepted step (this call)
    h_old, n_acc = 0.0, 0
    memo = [0.0, 1.0]  # the last Newton contraction seen in this call, and from where
    attempts = 0
    rs[sc.RS_REASON], rs[sc.RS_WORST_FLOOR], rs[sc.RS_ATOL] = sc.REJ_NONE, np.inf, atol

    def stop(code):
        rs[sc.RS_T], rs[sc.RS_ATTEMPTS] = t, attempts
        return code

    while t < span:
        if attempts >= max_steps:
            return stop(sc.FAILED_TOO_MANY_STEPS)
        attempts += 1
        last = False
        h_unclipped = h
        if t + h >= span - 1e-12 * span:
            h, last = span - t, True
        rs[sc.RS_H_TRIED] = h
        c = sc.GAMMA * h
        bnd = [p.min(), p.max()]  # the step's maximum-principle range
        if live:
            bnd += [in_p0 + slope * t, in_p0 + slope * (t + h)]
        if out_kind == sc.BC_PRESSURE:
            bnd += [p_out]
        wide = 0.25 * (max(bnd) - min(bnd)) + atol
        box = (min(bnd) - wide, max(bnd) + wide)
        # stage 1 (backward-Euler-like, to t + GAMMA h), predictor from the last accepted
        # step (scheme.predictor_weights); stage 2 (to t + h) extrapolated from p and p_1
        mode, l0, l1, l2 = sc.predictor_weights(n_acc, jump > atol, h_old, c)
        guess = p.copy() if mode == 0 else p + l2 * (p - p_old) if mode == 1 else l0 * p_old + l1 * p1_old + l2 * p
        r1 = _newton(ch, guess if ch.valid(guess) else p.copy(), m_n, c, bc_at(t + c), counters, box, *tol, memo)
        r2 = None
        if r1 is not None:
            p_1, f_1, fin_1, fout_1, din_1, dout_1, _ = r1
            guess = p + (p_1 - p) / sc.GAMMA
            if not ch.valid(guess):
                guess = p_1.copy()
            r2 = _newton(ch, guess, m_n + sc.B1 * h * f_1, c, bc_at(t + h), counters, box, *tol, memo)
        if r2 is None:
            counters[sc.N_REJECTED] += 1
            rs[sc.RS_REASON] = sc.REJ_NEWTON
            h *= sc.NEWTON_FAIL_SHRINK
            if h < h_min:
                return stop(sc.FAILED_STEP_TOO_SMALL)
            continue
        p_2, f_2, fin_2, fout_2, din_2, dout_2, ab = r2
        err = 0.0
        if h_fixed <= 0:
            # error estimate, filtered through the stage-2 Newton matrix; each cell weighed
            # by its share of gas capacity dm/dp: the tolerance is on the gas content, so the
            # tiny channel cells (quasi-static, slaved to their neighbours) do not force
            # steps down to their 1e-8 s relaxation time
            err = error_estimate(ab, f_1, f_2, p_2, ch.mass(p_2)[1], h, atol, rtol)
        over = max(0.0, float(np.max(min(bnd) - p_2)), float(np.max(p_2 - max(bnd))))
        low = float(p_2.min())
        # discrete maximum principle: the new state stays within the range of the old one
        # and of this step's boundary values (beyond a slack tied to the tolerance) -- and
        # the slack never takes a cell to or below the floor (-p_atm, or the collapse
        # pressure of the channel's softest tube): such a step is retried smaller
        if not low > floor:
            counters[sc.N_REJECTED] += 1
            rs[sc.RS_REASON] = sc.REJ_FLOOR
            rs[sc.RS_WORST_FLOOR] = min(rs[sc.RS_WORST_FLOOR], low)
            h *= sc.NEWTON_FAIL_SHRINK
            if h_fixed > 0 or h < h_min:
                return stop(sc.FAILED_BELOW_FLOOR)
            continue
        if h_fixed <= 0 and over > mp_slack * atol:
            err = max(err, 2.0)
            rs[sc.RS_REASON] = sc.REJ_MAX_PRINCIPLE
        elif h_fixed <= 0 and not err <= 1.0:
            rs[sc.RS_REASON] = sc.REJ_ERROR
        if h_fixed <= 0 and not err <= 1.0:
            counters[sc.N_REJECTED] += 1
            h *= sc.rejected_step_factor(err)
            if h < h_min:
                return stop(sc.FAILED_STEP_TOO_SMALL)
            continue
        counters[sc.N_STEPS] += 1
        state[sc.ST_OVERSHOOT] = max(state[sc.ST_OVERSHOOT], over)
        # the net boundary inflow of each stage, F_in - F_out (exact where they nearly
        # cancel, as in a through-flow) plus the linearised corrections (small)
        net_1 = (fin_1 - fout_1) + (din_1 - dout_1)
        net_2 = (fin_2 - fout_2) + (din_2 - dout_2)
        state[sc.ST_INFLOW], state[sc.ST_INFLOW_LO] = sc.dd_add(
            state[sc.ST_INFLOW], state[sc.ST_INFLOW_LO], h * (sc.B1 * net_1 + sc.B2 * net_2))
        p_old, p1_old, h_old, n_acc = p.copy(), p_1, h, n_acc + 1
        p[:] = p_2
        x = h * (sc.B1 * f_1 + sc.B2 * f_2)  # compensated: the rounding error goes to cell_lo
        s = m_n + x
        bp = s - m_n
        cell_lo += (m_n - (s - bp)) + (x - bp)
        m_n[:] = s
        t = span if last else t + h
        if h_fixed <= 0:
            fac = sc.accepted_step_factor(float(err))
            if first and jump > atol and not last:  # learn the jump's step constant
                state[sc.ST_JUMP_CONST] = sc.jump_constant(h, fac, jump, atol)
            first = False
            if last:  # the next call starts from the step this one would have taken
                state[sc.ST_H_LAST] = max(h_unclipped, h * fac)
            else:
                h *= fac
    state[sc.ST_LAST_INLET], state[sc.ST_LAST_KIND] = in_p1, in_kind
    return stop(sc.OK)
