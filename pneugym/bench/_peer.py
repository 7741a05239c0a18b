"""The scipy peer of the fluid stepper, on the stepper's own discretisation.

:class:`ScipyPeer` writes the finite-volume equations of one channel (cell masses
m_i = (p_i + p_atm) a(p_i) h_i, net inflow rates f_i from :mod:`pneugym.fluid._reference`)
in pressure form,

    dp/dt = f(p) / C(p),   C = dm/dp,

and hands them to :func:`scipy.integrate.solve_ivp`. The Jacobian is tridiagonal:

* ``jac="fd"``: scipy's finite differences with that sparsity (``jac_sparsity`` for
  BDF / Radau, ``lband = uband = 1`` for LSODA) -- what a user gets from the brief
  "banded sparsity on the same RHS";
* ``jac="analytic"``: the exact Jacobian, J = diag(1/C) df/dp - diag(f C'/C^2), from the
  operator's own flux derivatives and C' = (2 a' + (p + p_atm) a'') h of the thin-shell
  area law (scipy's best case: its finite-difference Jacobian loses Newton convergence on
  this problem at tight tolerances, see docs/benchmarks.md).

``rhs="numpy"`` evaluates f with the numpy reference operator; ``rhs="compiled"`` calls the
stepper's compiled numba flux and mass kernels from Python, which separates what the
integrator costs from what interpreted numpy costs.

The inlet is a held pressure that may depend on time (``p_in(t)``); the far end is sealed.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sps
from scipy.integrate import solve_ivp

from pneugym.bench._timing import BudgetExceeded
from pneugym.fluid import _reference as ref
from pneugym.fluid import scheme as sc

METHODS = ("BDF", "Radau", "LSODA")
JACOBIANS = ("analytic", "fd")
RHS_KINDS = ("numpy", "compiled")


class ScipyPeer:
    """One channel's ODE system dp/dt = f(p)/C(p) for solve_ivp (see the module docstring)."""

    def __init__(self, grid, gas, *, rhs: str = "numpy"):
        if rhs not in RHS_KINDS:
            raise ValueError(f"rhs must be one of {RHS_KINDS}, got {rhs!r}")
        self.grid = grid
        self.n = n = grid.n_cells
        self.pa = float(gas.p_atm)
        self.mu = float(gas.viscosity)
        self.rhs_kind = rhs
        laws = grid.laws
        self.A, self.S = np.asarray(laws.area_coef, float), np.asarray(laws.area_comp, float)
        self.h = np.asarray(grid.widths, float)
        self.ch = ref._Channel(grid.widths, laws, grid.same_law, self.pa, self.mu)
        if rhs == "compiled":
            from pneugym.fluid import _kernel

            self._K = _kernel
            self.R = np.ascontiguousarray(laws.res_coef, float)
            self.T = np.ascontiguousarray(laws.res_comp, float)
            self.A, self.S = np.ascontiguousarray(self.A), np.ascontiguousarray(self.S)
            self.same = np.ascontiguousarray(grid.same_law if n > 1 else np.ones(1), dtype=np.bool_)
            self._f = np.empty(n)
            self._dfa = np.empty(max(n - 1, 1))
            self._dfb = np.empty(max(n - 1, 1))
            self._gross = np.empty(n)
            self._m = np.empty(n)
            self._dm = np.empty(n)
            self._gc = np.empty(n)
        self.p_in = lambda t: 0.0
        self.nfev = 0
        self._deadline = np.inf
        idx = np.arange(n)
        self._rows = np.r_[idx, idx[:-1], idx[1:]]
        self._cols = np.r_[idx, idx[1:], idx[:-1]]
        self.sparsity = sps.csc_matrix((np.ones(3 * n - 2), (self._rows, self._cols)), shape=(n, n))

    def set_inlet(self, p_in) -> None:
        """Inlet gauge pressure, Pa: a number or a callable of t (s)."""
        self.p_in = p_in if callable(p_in) else (lambda t, v=float(p_in): v)

    # --- the ODE ---------------------------------------------------------------------
    def _operator(self, t, p, want_jac):
        """f(p), C(p) and (when asked) the flux derivatives (da, db, dF_in/dp_0)."""
        p_in = self.p_in(t)
        if self.rhs_kind == "compiled":
            K = self._K
            f_in, df_in, _, _ = K._fluxes(p, self.h, self.A, self.S, self.R, self.T, self.same,
                                          self.pa, self.mu, sc.BC_PRESSURE, p_in, 0.0,
                                          sc.BC_SEALED, 0.0, self._f, self._dfa, self._dfb,
                                          self._gross, self._gc, want_jac)
            K._mass(p, self.h, self.A, self.S, self.pa, self._m, self._dm)
            jac = (self._dfa[: self.n - 1], self._dfb[: self.n - 1], df_in) if want_jac else None
            return self._f, self._dm, jac
        bc = ref._BC(sc.BC_PRESSURE, p_in, 0.0, sc.BC_SEALED, 0.0)
        f, _, _, (da, db, df_in, _), _ = self.ch.fluxes(p, bc)
        _, dm = self.ch.mass(p)
        return f, dm, (da, db, df_in)

    def rhs(self, t, p):
        self.nfev += 1
        if self.nfev % 64 == 0 and time.perf_counter() > self._deadline:
            raise BudgetExceeded
        f, dm, _ = self._operator(t, p, False)
        return f / dm

    def _jac_parts(self, t, p):
        f, dm, (da, db, df_in) = self._operator(t, p, True)
        u = 1.0 + self.S * p[:, None]
        a1 = (2.0 * self.A * self.S * u).sum(1)
        a2 = (2.0 * self.A * self.S * self.S).sum(1)
        dC = (2.0 * a1 + (p + self.pa) * a2) * self.h
        diag = np.zeros(self.n)
        diag[:-1] -= da
        diag[1:] += db
        diag[0] += df_in
        diag = diag / dm - f * dC / dm**2
        up = -db / dm[:-1]          # d(dp_k/dt)/dp_{k+1}
        lo = da / dm[1:]            # d(dp_{k+1}/dt)/dp_k
        return diag, up, lo

    def jac_sparse(self, t, p):
        d, u, lo = self._jac_parts(t, p)
        return sps.csc_matrix((np.r_[d, u, lo], (self._rows, self._cols)), shape=(self.n, self.n))

    def jac_banded(self, t, p):
        d, u, lo = self._jac_parts(t, p)
        J = np.zeros((3, self.n))
        J[0, 1:] = u
        J[1] = d
        J[2, :-1] = lo
        return J

    def jac_dense(self, t, p):
        return self.jac_sparse(t, p).toarray()

    # --- solving -----------------------------------------------------------------------
    def options(self, method: str, jac: str) -> dict:
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if jac == "analytic":
            if method == "LSODA":
                return {"jac": self.jac_banded, "lband": 1, "uband": 1}
            return {"jac": self.jac_sparse}
        if jac == "fd":
            if method == "LSODA":
                return {"lband": 1, "uband": 1}
            return {"jac_sparsity": self.sparsity}
        raise ValueError(f"jac must be one of {JACOBIANS}, got {jac!r}")

    def solve(self, t_span, y0, *, method, rtol, atol, jac="analytic", t_eval=None,
              budget_s: float = np.inf):
        """solve_ivp on this system; raises BudgetExceeded past ``budget_s`` wall seconds."""
        self._deadline = time.perf_counter() + budget_s
        return solve_ivp(self.rhs, t_span, np.asarray(y0, float), method=method, rtol=rtol,
                         atol=atol, t_eval=t_eval, **self.options(method, jac))

    def warm_up(self) -> None:
        """First calls outside any timing (numba dispatch, scipy imports)."""
        p = np.zeros(self.n)
        self.rhs(0.0, p)
        self.jac_sparse(0.0, p)
