"""Analytic and semi-analytic solutions of the dimensionless long-wave model (Eq. 32-40).

This module owns:

* the steady profile of Eq. 32-33 (with docs/model.md C2 orientation), compressible
  (:func:`steady_profile`, :func:`steady_G`) and incompressible
  (:func:`incompressible_steady_profile`);
* the self-similar solutions of the porous-medium limits Eq. 35-39: the similarity ODE
  Eq. 38 (:func:`similarity_profile`, :func:`front_eta`), its linear error-function case
  (:func:`erf_profile`, :func:`front_eta_threshold`), and an independent direct solution
  of the PDE Eq. 35 (:func:`pme_front_pde`, on the BDF2 solver :func:`pme_solve`);
* :data:`PAPER_FRONT_CONSTANTS`, the paper's front constants next to ours (docs/model.md C8).

Everything is dimensionless: X = x_s / l_s in [0, 1], P = p / p_in, T = t / t*
(:mod:`pneugym.fluid.dimensionless`).

Front constants eta_f (X_front = eta_f T^(1/2)), see :data:`PAPER_FRONT_CONSTANTS`. ODE:
shooting on Eq. 38 (:func:`front_eta`, ~1e-10). PDE: :func:`pme_front_pde` with 3200
cells, dT = 5e-4 T and 1e-3 T, Richardson-extrapolated in dT::

    regime                         C     m    n   paper  ODE       PDE       PDE-ODE   ODE-paper
    viscous-elastic-compressible   1/48  2    3   0.34   0.329890  0.329890  -3e-8     -0.0101
    viscous-elastic                1/40  5/2  2   0.32   0.320584  0.320584  -2.4e-7   +0.0006
    viscous-compressible           1/16  2    1   0.58   0.571387  0.571387  -5e-8     -0.0086
    linearized                     1/8   1    1   0.99   no front: erfc(eta / (2 sqrt C))

The two methods agree to 1e-6 (and converge onto each other, at second order in the
grid); the paper's values are rounded read-offs 1-3 % high for two regimes. The
viscous-compressible C = Π_E^2/16 is taken at the rescaled time T Π_E^2 (C = 1/16, docs/model.md
C8). The front is where Q = P^n vanishes, the same place as P. In the linearized limit
f = erfc(eta / (2 sqrt C)) has no front, so 0.99 needs a threshold the paper does not
state, and with the paper's C = Π_P Π_E^3 / (8 (2Π_P + Π_E)) none works for all Π. With
the Π-free rescaling C = 1/8 (the analogue of C = 1/16 above) f = 0.048 (about 5 %) at
eta = 0.99; with C = 1/16 it would be f = 0.005, with C = 1 f = 0.48 (the half-value).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import solve_banded
from scipy.optimize import brentq
from scipy.special import erfc, erfcinv

from pneugym.errors import (
    ParameterError,
    SolverError,
    check_choice,
    check_finite,
    check_int,
    check_positive,
    check_range,
)
from pneugym.fluid.dimensionless import porous_medium_limit

# --------------------------------------------------------------------------------------
# Steady state, Eq. 32-33
# --------------------------------------------------------------------------------------


def steady_G(P, pi_E, pi_P):
    """G(P) = 6(P+Π_P)(P+Π_E)^5 - (P+Π_E)^6, so that dG/dP = 30 (P+Π_P)(P+Π_E)^4 (Eq. 33).

    Dimensionless; G is strictly increasing for P > max(-Π_P, -Π_E).
    """
    P = check_finite("P", P)
    pi_E = check_positive("pi_E", pi_E)
    pi_P = check_positive("pi_P", pi_P)
    return (P + pi_E) ** 5 * (5.0 * P + 6.0 * pi_P - pi_E)


def _G_increment(a, b, d):
    """30 * integral_0^d (b+t)(a+t)^4 dt = G(P0 + d) - G(P0), a = P0+Π_E, b = P0+Π_P.

    Written as a polynomial in d with positive coefficients (a, b > 0), so that it has no
    cancellation for d >= 0 however large Π_E is. Also returns its d-derivative.
    """
    c1 = b * a**4
    c2 = (4.0 * a**3 * b + a**4) / 2.0
    c3 = (6.0 * a**2 * b + 4.0 * a**3) / 3.0
    c4 = (4.0 * a * b + 6.0 * a**2) / 4.0
    c5 = (b + 4.0 * a) / 5.0
    c6 = 1.0 / 6.0
    val = d * (c1 + d * (c2 + d * (c3 + d * (c4 + d * (c5 + d * c6)))))
    der = (b + d) * (a + d) ** 4
    return 30.0 * val, 30.0 * der


def _check_X(X):
    return check_range("X", X, 0.0, 1.0)


def _check_ends(P_in, P_out, pi_E, pi_P):
    floor = -min(pi_E, pi_P)
    P_in = float(check_range("P_in", P_in, floor, math.inf, low_open=True))
    P_out = float(check_range("P_out", P_out, floor, math.inf, low_open=True))
    return P_in, P_out


def steady_profile(X, pi_E, pi_P, P_in=1.0, P_out=0.0):
    """Steady compressible profile P(X) of Eq. 32 with P(0) = P_in, P(1) = P_out (Eq. 33).

    Solves G(P(X)) = G(P_in) - [G(P_in) - G(P_out)] X (docs/model.md C2: the printed Eq. 33 has X
    and 1-X swapped) by a vectorised Newton iteration safeguarded by bisection, to about
    1e-14 in P. X in [0, 1]; P_in, P_out > max(-Π_P, -Π_E); all dimensionless.
    """
    X = _check_X(X)
    pi_E = float(check_positive("pi_E", pi_E))
    pi_P = float(check_positive("pi_P", pi_P))
    P_in, P_out = _check_ends(P_in, P_out, pi_E, pi_P)
    X = np.asarray(X, dtype=float)
    lo_end = min(P_in, P_out)
    span = abs(P_in - P_out)
    if span == 0.0:
        return np.full(X.shape, P_in)[()]
    a, b = lo_end + pi_E, lo_end + pi_P
    total, _ = _G_increment(a, b, span)
    # G(P) - G(lo_end) at X: decreasing from P_in to P_out along X.
    frac = (1.0 - X) if P_in > P_out else X
    target = total * frac
    d = _solve_increasing(lambda dd: _G_increment(a, b, dd), target, span)
    P = np.where(X == 0.0, P_in, np.where(X == 1.0, P_out, lo_end + d))
    return P[()]


def _solve_increasing(fun, target, hi, tol=1e-15, maxiter=200):
    """Root of fun(d) = target for d in [0, hi], fun increasing, fun(0) = 0 (vectorised)."""
    target = np.asarray(target, dtype=float)
    lo_b = np.zeros_like(target)
    hi_b = np.full_like(target, hi)
    # fun is convex here, so Newton from the top of the bracket converges monotonically;
    # the bracket keeps it safe anyway.
    d = hi_b.copy()
    for _ in range(maxiter):
        val, der = fun(d)
        res = val - target
        lo_b = np.where(res <= 0.0, d, lo_b)
        hi_b = np.where(res >= 0.0, d, hi_b)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(der > 0.0, res / np.where(der > 0.0, der, 1.0), np.inf)
        new = d - step
        bad = ~((new > lo_b) & (new < hi_b))
        new = np.where(bad, 0.5 * (lo_b + hi_b), new)
        done = (np.abs(new - d) <= tol * hi) | (hi_b - lo_b <= tol * hi)
        d = new
        if np.all(done):
            return d
    raise SolverError("steady_profile: Newton-bisection did not converge")  # pragma: no cover


def incompressible_steady_profile(X, pi_E, P_in=1.0, P_out=0.0):
    """Steady incompressible profile (Π_P -> ∞ in Eq. 33): (P+Π_E)^5 is linear in X.

    P(0) = P_in, P(1) = P_out > -Π_E; X in [0, 1]; dimensionless. For Π_E -> ∞ (rigid)
    the profile becomes linear. Evaluated with log1p/expm1 so large Π_E loses no digits.
    """
    X = np.asarray(_check_X(X), dtype=float)
    pi_E = float(check_positive("pi_E", pi_E))
    floor = -pi_E
    P_in = float(check_range("P_in", P_in, floor, math.inf, low_open=True))
    P_out = float(check_range("P_out", P_out, floor, math.inf, low_open=True))
    # (1 + P/Π_E)^5 - 1 at both ends, interpolated linearly, then inverted.
    e_in = np.expm1(5.0 * np.log1p(P_in / pi_E))
    e_out = np.expm1(5.0 * np.log1p(P_out / pi_E))
    w = (1.0 - X) * e_in + X * e_out
    return (pi_E * np.expm1(np.log1p(w) / 5.0))[()]


# --------------------------------------------------------------------------------------
# Self-similar solutions of the porous-medium limits, Eq. 35-39
# --------------------------------------------------------------------------------------

VARIABLES = ("Q", "P")


def _check_pme(C, m, n):
    C = float(check_positive("C", C))
    m = float(check_range("m", m, 1.0, math.inf))
    n = float(check_positive("n", n))
    return C, m, n


@functools.lru_cache(maxsize=64)
def _shot(C, m):
    """Similarity ODE in v = g^(m-1) with the front put at xi = 1 (m > 1).

    Eq. 38 in v reads v v'' = -v'^2/(m-1) - xi v'/(2 C m). Near the front
    v = a s + b s^2 + O(s^3), s = 1 - xi, a = (m-1)/(2 C m), b = -(m-1)/(4 C m^2).
    Eq. 38 is invariant under f -> λ f, eta -> λ^((m-1)/2) eta, so the solution with
    f(0) = 1 is f(eta) = (v(eta/eta_f) / v(0))^(1/(m-1)) with eta_f = v(0)^(-1/2).
    """
    a = (m - 1.0) / (2.0 * C * m)
    b = -(m - 1.0) / (4.0 * C * m * m)
    s0 = 1e-6
    y0 = [a * s0 + b * s0 * s0, -(a + 2.0 * b * s0)]

    def rhs(xi, y):
        v, dv = y
        return [dv, (-dv * dv / (m - 1.0) - xi * dv / (2.0 * C * m)) / v]

    with np.errstate(all="ignore"):
        sol = solve_ivp(rhs, (1.0 - s0, 0.0), y0, method="DOP853", rtol=1e-13, atol=1e-300,
                        dense_output=True)
    if not sol.success or not np.all(sol.y[0] > 0):  # pragma: no cover
        raise SolverError(f"similarity ODE shooting failed for C={C}, m={m}: {sol.message}")
    v0 = float(sol.y[0, -1])
    return sol.sol, v0, a, b, s0


def front_eta(C, m, n):
    """Front constant eta_f of the similarity solution of Eq. 37-39 (dimensionless).

    Q = f(eta), eta = X T^(-1/2), solves (f^m)'' + eta f' / (2C) = 0, f(0) = 1; for
    m > 1 f vanishes at the finite front eta_f (same location in Q = P^n and in P, so n
    does not enter). eta_f is proportional to sqrt(C). Returns inf for m = 1 (erfc, no
    front; see :func:`front_eta_threshold`). Accurate to about 1e-10.
    """
    C, m, n = _check_pme(C, m, n)
    if m == 1.0:
        return math.inf
    _, v0, *_ = _shot(C, m)
    return v0 ** -0.5


def erf_profile(eta, C):
    """Linear (m = n = 1) similarity profile f(eta) = erfc(eta / (2 sqrt C)); eta >= 0."""
    eta = check_range("eta", eta, 0.0, math.inf)
    C = float(check_positive("C", C))
    return erfc(np.asarray(eta, dtype=float) / (2.0 * math.sqrt(C)))[()]


def similarity_profile(C, m, n, eta, variable="Q"):
    """Self-similar profile of Eq. 37-39 at eta = X / sqrt(T) >= 0 (dimensionless).

    ``variable="Q"`` returns f = Q(eta) (the variable of Eq. 35); ``"P"`` returns
    P = f^(1/n). Zero beyond the front :func:`front_eta` for m > 1; erfc for m = 1.
    """
    C, m, n = _check_pme(C, m, n)
    eta = np.asarray(check_range("eta", eta, 0.0, math.inf), dtype=float)
    check_choice("variable", variable, VARIABLES)
    if m == 1.0:
        f = erfc(eta / (2.0 * math.sqrt(C)))
    else:
        dense, v0, a, b, s0 = _shot(C, m)
        eta_f = v0 ** -0.5
        xi = np.clip(eta / eta_f, 0.0, 1.0)
        s = 1.0 - xi
        near = s < s0
        flat = xi.ravel()
        v = np.empty_like(flat)
        far = ~near.ravel()
        if np.any(far):
            v[far] = dense(flat[far])[0]
        sn = s.ravel()[~far]
        v[~far] = a * sn + b * sn * sn
        v = np.maximum(v.reshape(eta.shape), 0.0)
        f = (v / v0) ** (1.0 / (m - 1.0))
    if variable == "P":
        f = f ** (1.0 / n)
    return f[()]


def front_eta_threshold(C, m, n, threshold, variable="Q"):
    """eta at which the similarity profile drops to ``threshold`` in (0, 1) (dimensionless).

    The finite-front substitute for the linear case (docs/model.md C8): for m = n = 1,
    eta = 2 sqrt(C) erfcinv(threshold). ``variable`` ("Q" or "P") says which of Q = P^n
    and P the threshold applies to.
    """
    C, m, n = _check_pme(C, m, n)
    threshold = float(check_range("threshold", threshold, 0.0, 1.0, low_open=True, high_open=True))
    check_choice("variable", variable, VARIABLES)
    q = threshold ** n if variable == "P" else threshold
    if m == 1.0:
        return 2.0 * math.sqrt(C) * float(erfcinv(q))
    eta_f = front_eta(C, m, n)
    return brentq(lambda e: float(similarity_profile(C, m, n, e)) - q, 0.0, eta_f,
                  xtol=1e-14 * eta_f, rtol=1e-15)


class PDEFront(NamedTuple):
    """Result of :func:`pme_front_pde`: front constant and the final profile."""

    eta_f: float  #: X_front / sqrt(T_end)
    x_front: float  #: X_front at T_end
    T_end: float
    X: np.ndarray  #: nodes
    Q: np.ndarray  #: Q at the nodes at T_end


def pme_front_pde(C, m, n, T_end=1.0, cells=400, growth=0.003):
    """Front constant of Eq. 35-36 from a direct solution of the PDE (second method, docs/model.md C8).

    Solves Q_T = C (Q^m)_XX on 0 <= X <= L with Q(0, T) = 1, Q(L, T) = 0, Q(X, 0) = 0,
    L = 4 sqrt(C T_end) (doubled until the front stays clear of it): second-order finite
    differences on ``cells`` uniform cells, variable-step BDF2 in time with steps growing as
    dT = ``growth`` * T from T ~ 0.1 h^2 / C, Newton on each step. The front X_front(T_end)
    is the root of a quadratic fitted to v = Q^(m-1) (linear near a degenerate front) where
    0.01 < v < 0.2 (a cubic, whose own bias is ~3e-8). Needs m > 1. Dimensionless.

    Measured relative error of eta_f against :func:`front_eta` (m = 2, 2.5, 4): 2e-3 at
    100 cells / growth 0.01; 5e-4 at 200 / 0.01; 2e-5 - 8e-5 at the defaults (~1 s); 1e-6
    at 3200 / 5e-4. Second order in both the grid and the growth factor; m near 1 is harder
    (m = 1.5: 3e-4 at the defaults).
    """
    C, m, n = _check_pme(C, m, n)
    if m == 1.0:
        raise ParameterError("m must be > 1 for pme_front_pde (m = 1 has no finite front)")
    T_end = float(check_positive("T_end", T_end))
    cells = check_int("cells", cells, 20)
    growth = float(check_range("growth", growth, 0.0, 0.5, low_open=True))
    length = 4.0 * math.sqrt(C * T_end)
    for _ in range(8):
        X, Q = pme_solve(C, m, T_end, cells, growth, length)
        v = Q ** (m - 1.0)
        x_front = _front_from_v(X, v, length / cells)
        if x_front < 0.75 * length:
            return PDEFront(x_front / math.sqrt(T_end), x_front, T_end, X, Q)
        length *= 2.0
    raise SolverError("pme_front_pde: the front keeps reaching the far end")  # pragma: no cover


def _front_from_v(X, v, h):
    sel = (v > 0.01) & (v < 0.2)
    idx = np.flatnonzero(sel)
    if idx.size < 5:
        raise SolverError("pme_front_pde: too few nodes near the front; raise cells")
    breaks = np.flatnonzero(np.diff(idx) > 1)  # keep the contiguous block nearest the front
    if breaks.size:
        idx = idx[breaks[-1] + 1:]
    coef = np.polyfit(X[idx], v[idx], 3)
    roots = np.roots(coef)
    roots = roots[np.isreal(roots)].real
    guess = X[idx[-1]]
    if roots.size == 0:  # pragma: no cover
        raise SolverError("pme_front_pde: front fit has no root")
    return float(roots[np.argmin(np.abs(roots - guess))])


def pme_solve(C, m, T_end, cells, growth, length):
    """Direct solution of Q_T = C (Q^m)_XX (Eq. 35) on 0 <= X <= ``length``: ``(X, Q(T_end))``.

    Q(0, T) = 1, Q(L, T) = 0, Q(X, 0) = 0; second-order differences on ``cells`` uniform
    cells (X: the ``cells + 1`` nodes), variable-step BDF2 with steps growing as
    dT = ``growth`` T from T0 = min(0.1 h^2 / C, 1e-3 T_end) (backward Euler first), Newton
    on each step (one linear solve at m = 1). The solver behind :func:`pme_front_pde`; m >= 1.
    Dimensionless.
    """
    C, m, _ = _check_pme(C, m, 1.0)
    T_end = float(check_positive("T_end", T_end))
    cells = check_int("cells", cells, 20)
    growth = float(check_range("growth", growth, 0.0, 0.5, low_open=True))
    length = float(check_positive("length", length))
    h = length / cells
    X = np.linspace(0.0, length, cells + 1)
    k_over = C / (h * h)
    T0 = min(0.1 * h * h / C, 1e-3 * T_end)
    steps = max(2, math.ceil(math.log(T_end / T0) / math.log1p(growth)))
    ratio = (T_end / T0) ** (1.0 / steps)  # T_j = T0 ratio^j, j = 0..steps
    N = cells - 1  # interior unknowns Q_1 .. Q_{N}
    Q_prev = np.zeros(N)  # at T = 0
    Q_cur = np.zeros(N)
    phi_left = 1.0
    ab = np.zeros((3, N))

    def newton(Q, rhs, alpha0, dt):
        kk = dt * k_over
        for _ in range(50):
            Qp = np.maximum(Q, 0.0)
            phi = Qp**m
            dphi = m * Qp ** (m - 1.0)
            lap = np.empty(N)
            lap[1:-1] = phi[2:] - 2.0 * phi[1:-1] + phi[:-2]
            lap[0] = phi[1] - 2.0 * phi[0] + phi_left
            lap[-1] = -2.0 * phi[-1] + phi[-2]
            res = alpha0 * Q - rhs - kk * lap
            ab[1] = alpha0 + 2.0 * kk * dphi
            ab[0, 1:] = -kk * dphi[1:]
            ab[2, :-1] = -kk * dphi[:-1]
            dQ = solve_banded((1, 1), ab, res)
            Q = Q - dQ
            if np.max(np.abs(dQ)) < 1e-13:
                return Q
        raise SolverError("pme_solve: Newton did not converge")  # pragma: no cover

    # First step: backward Euler from Q = 0 at T = 0 to T0.
    Q_cur = newton(Q_cur, Q_prev, 1.0, T0)
    T, dt_old = T0, T0
    for _ in range(steps):
        dt = T * (ratio - 1.0)
        w = dt / dt_old
        a0 = (1.0 + 2.0 * w) / (1.0 + w)
        a1 = 1.0 + w
        a2 = w * w / (1.0 + w)
        rhs = a1 * Q_cur - a2 * Q_prev
        guess = Q_cur + w * (Q_cur - Q_prev)
        Q_new = newton(guess, rhs, a0, dt)
        Q_prev, Q_cur = Q_cur, Q_new
        T += dt
        dt_old = dt
    return X, np.concatenate([[1.0], np.maximum(Q_cur, 0.0), [0.0]])


#: The former private name of :func:`pme_solve`.
_pme_run = pme_solve


# --------------------------------------------------------------------------------------
# The paper's front constants against ours (docs/model.md C8)
# --------------------------------------------------------------------------------------


class FrontConstant(NamedTuple):
    """One row of :data:`PAPER_FRONT_CONSTANTS` (all dimensionless)."""

    C: float
    m: float
    n: float
    paper: float  #: the paper's eta_f (after Eq. 40)
    ode: float  #: :func:`front_eta`, 6 digits (inf: no finite front)
    pde: float  #: :func:`pme_front_pde`, refined and extrapolated (see module docstring)
    threshold: float  #: level of f at eta = paper (0 where the front is a true front)


def _front_row(name, paper, ode, pde, C=None):
    lim = porous_medium_limit(name, pi_E=1.0, pi_P=1.0)  # pi_E = 1: the rescaled time
    C = lim.C if C is None else C
    level = float(erf_profile(paper, C)) if lim.m == 1.0 else 0.0
    return FrontConstant(C, lim.m, lim.n, paper, ode, pde, level)


#: Front constants per regime name: the paper's against ours. Viscous-compressible at the
#: rescaled time T Π_E^2 (C = 1/16); linearized at the Π-free rescaling C = 1/8, where the
#: threshold column is the erfc level that reproduces the paper's 0.99.
PAPER_FRONT_CONSTANTS = {
    "viscous-elastic-compressible": _front_row("viscous-elastic-compressible", 0.34, 0.329890,
                                               0.329890),
    "viscous-elastic": _front_row("viscous-elastic", 0.32, 0.320584, 0.320584),
    "viscous-compressible": _front_row("viscous-compressible", 0.58, 0.571387, 0.571387),
    "linearized": _front_row("linearized", 0.99, math.inf, math.inf, C=1.0 / 8.0),
}

__all__ = [
    "FrontConstant",
    "PAPER_FRONT_CONSTANTS",
    "PDEFront",
    "erf_profile",
    "front_eta",
    "front_eta_threshold",
    "incompressible_steady_profile",
    "pme_front_pde",
    "pme_solve",
    "similarity_profile",
    "steady_G",
    "steady_profile",
]
