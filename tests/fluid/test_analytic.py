"""Tests of pneugym.fluid.analytic: steady profiles (Eq. 32-33) and fronts (Eq. 35-40)."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import erfc

from pneugym.errors import ParameterError
from pneugym.fluid.analytic import (
    PAPER_FRONT_CONSTANTS,
    erf_profile,
    front_eta,
    front_eta_threshold,
    incompressible_steady_profile,
    pme_front_pde,
    similarity_profile,
    steady_G,
    steady_profile,
)
from pneugym.fluid.dimensionless import REGIMES, mobility, porous_medium_limit

# (Π_E, Π_P): FEM case, Fig. 7 a/b, Fig. 4 bladders and channels, deep small-Π corner.
STEADY_CASES = [(100.0, 0.1), (1.0, 0.01), (1000.0, 0.01), (0.5, 1.0), (10.0, 1.0), (1e-3, 1e-3)]


# --- steady state, Eq. 32-33 -----------------------------------------------------------


def test_eq33_G_is_antiderivative_of_flux_coefficient():
    P = np.linspace(-0.05, 1.2, 7)
    pe, pp = 3.0, 0.2
    h = 1e-5
    dG = (steady_G(P + h, pe, pp) - steady_G(P - h, pe, pp)) / (2 * h)
    np.testing.assert_allclose(dG, 30 * (P + pp) * (P + pe) ** 4, rtol=1e-8)
    np.testing.assert_allclose(steady_G(P, pe, pp),
                               6 * (P + pp) * (P + pe) ** 5 - (P + pe) ** 6, rtol=1e-13)


@pytest.mark.parametrize("pe, pp", STEADY_CASES)
def test_eq33_profile_solves_eq32_with_flux_constant(pe, pp):
    X = np.linspace(0.05, 0.95, 19)
    h = 1e-3
    P = steady_profile(X, pe, pp)
    Pk = [steady_profile(X + k * h, pe, pp) for k in (-2, -1, 1, 2)]
    dP = (Pk[0] - 8 * Pk[1] + 8 * Pk[2] - Pk[3]) / (12 * h)  # fourth-order difference
    flux = 8 * mobility(P, pe, pp) * dP  # (P+Π_P)(P+Π_E)^4 P' of Eq. 32
    assert np.ptp(flux) < 1e-6 * abs(flux.mean())
    assert np.all(flux < 0)


@pytest.mark.parametrize("pe, pp", STEADY_CASES)
def test_eq33_boundary_values_and_errata2_orientation(pe, pp):
    X = np.linspace(0.0, 1.0, 11)
    P = steady_profile(X, pe, pp)
    assert P[0] == 1.0 and P[-1] == 0.0  # P(0) = 1, P(1) = 0
    assert np.all(np.diff(P) < 0)
    G = lambda p: steady_G(p, pe, pp)  # noqa: E731
    # docs/model.md C2: the profile obeys Eq. 33 with X replaced by 1 - X, not the printed form.
    lhs = (G(1.0) - G(0.0)) * X
    np.testing.assert_allclose(G(P) - G(0.0), (G(1.0) - G(0.0)) * (1 - X), rtol=1e-9,
                               atol=1e-12 * abs(G(1.0) - G(0.0)))
    assert not np.allclose(G(P) - G(0.0), lhs, rtol=1e-3)


@pytest.mark.parametrize("pe, pp", [(1.0, 0.01), (0.5, 1.0), (10.0, 1.0)])
def test_eq33_matches_scalar_root_solve(pe, pp):
    X = np.linspace(0.0, 1.0, 9)
    G = lambda p: steady_G(p, pe, pp)  # noqa: E731
    ref = [brentq(lambda p, x=x: G(p) - (G(1.0) - (G(1.0) - G(0.0)) * x), -1e-9, 1 + 1e-9,
                  xtol=1e-15) for x in X]
    np.testing.assert_allclose(steady_profile(X, pe, pp), ref, atol=1e-12)


def test_eq33_general_inlet_outlet_values_and_reverse_flow():
    X = np.linspace(0.0, 1.0, 41)
    for P_in, P_out in [(1.0, 0.3), (0.2, 0.7), (10.0, 0.0), (0.5, -0.4)]:
        P = steady_profile(X, 2.0, 0.5, P_in=P_in, P_out=P_out)
        assert P[0] == pytest.approx(P_in, abs=1e-14) and P[-1] == pytest.approx(P_out, abs=1e-14)
        G = steady_G(P, 2.0, 0.5)
        Gi, Go = steady_G(P_in, 2.0, 0.5), steady_G(P_out, 2.0, 0.5)
        np.testing.assert_allclose(G, Gi - (Gi - Go) * X, rtol=1e-12, atol=1e-12 * abs(Gi - Go))
    np.testing.assert_allclose(steady_profile(X, 2.0, 0.5, P_in=0.4, P_out=0.4), 0.4)


def test_eq33_scalar_in_scalar_out():
    P = steady_profile(0.5, 100.0, 0.1)
    assert isinstance(P, float) and 0.0 < P < 1.0


def test_eq33_incompressible_limit_is_fifth_power_linear():
    X = np.linspace(0.0, 1.0, 21)
    for pe in (0.3, 1.0, 100.0):
        P = incompressible_steady_profile(X, pe)
        np.testing.assert_allclose((P + pe) ** 5, (1 + pe) ** 5 * (1 - X) + pe**5 * X, rtol=1e-13)
        # Π_P -> ∞ in the compressible profile: the difference shrinks like 1/Π_P.
        errs = [np.max(np.abs(steady_profile(X, pe, pp) - P)) for pp in (1e2, 1e4, 1e6)]
        assert errs[1] < 0.02 * errs[0] and errs[2] < 0.02 * errs[1] and errs[2] < 1e-5
    P = incompressible_steady_profile(X, 2.0, P_in=0.5, P_out=1.5)
    np.testing.assert_allclose((P + 2) ** 5, 2.5**5 * (1 - X) + 3.5**5 * X, rtol=1e-13)


def test_eq33_rigid_incompressible_limit_is_linear():
    X = np.linspace(0.0, 1.0, 21)
    for big in (1e4, 1e7):
        tol = 3.0 / big
        np.testing.assert_allclose(steady_profile(X, big, big), 1 - X, atol=tol)
        np.testing.assert_allclose(incompressible_steady_profile(X, big), 1 - X, atol=tol)


# --- similarity solutions, Eq. 37-39 ---------------------------------------------------

PME_CASES = [(1 / 48, 2.0), (1 / 40, 2.5), (1 / 16, 2.0), (0.3, 1.5), (2.0, 4.0)]


@pytest.mark.parametrize("C, m", PME_CASES)
def test_eq38_similarity_profile_solves_the_ode(C, m):
    eta_f = front_eta(C, m, 1)
    h = eta_f / 4000
    eta = np.linspace(2 * h, 0.95 * eta_f, 60)
    f = lambda e: similarity_profile(C, m, 1, e)  # noqa: E731
    u2 = (f(eta + h) ** m - 2 * f(eta) ** m + f(eta - h) ** m) / h**2
    f1 = (f(eta + h) - f(eta - h)) / (2 * h)
    residual = u2 + eta / (2 * C) * f1
    assert np.max(np.abs(residual)) < 1e-5 * np.max(np.abs(u2))
    # Eq. 39 and the front: f(0) = 1, f = 0 from eta_f on.
    assert f(0.0) == pytest.approx(1.0, abs=1e-12)
    assert np.all(f(np.array([eta_f, 1.01 * eta_f, 10 * eta_f])) == 0.0)
    # Local front law: f^(m-1) ~ (m-1) eta_f / (2 C m) (eta_f - eta).
    s = 1e-4 * eta_f
    slope = f(eta_f - s) ** (m - 1) / s
    assert slope == pytest.approx((m - 1) * eta_f / (2 * C * m), rel=1e-3)


@pytest.mark.parametrize("m", [1.5, 2.0, 2.5, 3.0])
def test_eq38_front_scales_with_sqrt_C(m):
    ratios = [front_eta(C, m, 1) / math.sqrt(C) for C in (1e-3, 1 / 48, 1.0, 100.0)]
    np.testing.assert_allclose(ratios, ratios[0], rtol=1e-9)


def test_eq38_front_does_not_depend_on_n():
    assert front_eta(1 / 48, 2.0, 3.0) == front_eta(1 / 48, 2.0, 1.0)
    eta = np.linspace(0, 0.3, 7)
    np.testing.assert_allclose(similarity_profile(1 / 48, 2, 3, eta, variable="P"),
                               similarity_profile(1 / 48, 2, 3, eta) ** (1 / 3), rtol=1e-14)


def test_eq38_linear_case_is_erfc():
    eta = np.linspace(0.0, 3.0, 31)
    for C in (1 / 8, 1.0, 7.0):
        ref = erfc(eta / (2 * math.sqrt(C)))
        np.testing.assert_allclose(similarity_profile(C, 1, 1, eta), ref, rtol=1e-14)
        np.testing.assert_allclose(erf_profile(eta, C), ref, rtol=1e-14)
    assert front_eta(1.0, 1.0, 1.0) == math.inf
    # The degenerate solutions tend to erfc as m -> 1 (error about (m - 1) / 4).
    errs = [np.max(np.abs(similarity_profile(1.0, m, 1, eta) - erf_profile(eta, 1.0)))
            for m in (1.2, 1.05, 1.02)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 0.01


def test_front_threshold():
    C = 1 / 8
    eta = front_eta_threshold(C, 1, 1, 0.05)
    assert erf_profile(eta, C) == pytest.approx(0.05, rel=1e-12)
    # Degenerate case: a tiny threshold approaches the true front from inside.
    eta_f = front_eta(1 / 48, 2, 3)
    assert 0.0 < eta_f - front_eta_threshold(1 / 48, 2, 3, 1e-6) < 1e-4
    # A threshold on P = Q^(1/n) is a threshold Q = threshold^n.
    assert front_eta_threshold(1 / 48, 2, 3, 0.5, "P") == pytest.approx(
        front_eta_threshold(1 / 48, 2, 3, 0.125), rel=1e-12)


# --- Eq. 35 by a direct PDE solution (docs/model.md C8, second method) ---------------------------


@pytest.mark.parametrize("C, m, tol", [(1 / 48, 2.0, 1e-3), (1 / 40, 2.5, 1e-3),
                                       (1 / 16, 2.0, 1e-3), (0.3, 1.5, 5e-3)])
def test_eq35_pde_front_matches_eq38_ode_front(C, m, tol):
    # Measured: relative error 2e-4 (m = 2), 5e-4 (m = 2.5), 2e-3 (m = 1.5) on this grid.
    res = pme_front_pde(C, m, 1, cells=200, growth=0.01)
    assert res.eta_f == pytest.approx(front_eta(C, m, 1), rel=tol)
    # The profile itself follows the similarity solution.
    f = similarity_profile(C, m, 1, res.X / math.sqrt(res.T_end))
    assert np.max(np.abs(res.Q - f)) < 20 * tol


def test_eq35_pde_front_scales_as_sqrt_T():
    a = pme_front_pde(1 / 48, 2.0, 3, T_end=1.0, cells=100, growth=0.01)
    b = pme_front_pde(1 / 48, 2.0, 3, T_end=4.0, cells=100, growth=0.01)
    assert b.x_front == pytest.approx(2 * a.x_front, rel=1e-9)  # exact discrete similarity
    assert b.eta_f == pytest.approx(a.eta_f, rel=1e-9)


# --- Eq. 40 front constants against the paper (docs/model.md C8) ---------------------------------


def test_paper_front_constants_table():
    assert set(PAPER_FRONT_CONSTANTS) == set(REGIMES)
    paper = {k: v.paper for k, v in PAPER_FRONT_CONSTANTS.items()}
    assert paper == {"viscous-elastic-compressible": 0.34, "viscous-elastic": 0.32,
                     "viscous-compressible": 0.58, "linearized": 0.99}
    for name, row in PAPER_FRONT_CONSTANTS.items():
        lim = porous_medium_limit(name, pi_E=1.0, pi_P=1.0)
        assert (row.m, row.n) == (lim.m, lim.n)
        if row.m > 1:
            assert row.ode == round(front_eta(row.C, row.m, row.n), 6)
            assert row.pde == pytest.approx(row.ode, abs=2e-6)
            assert abs(row.ode - row.paper) < 0.011  # the paper's values are rounded read-offs
            assert row.threshold == 0.0
        else:
            assert row.ode == row.pde == math.inf
            assert front_eta_threshold(row.C, 1, 1, row.threshold) == pytest.approx(0.99)
    assert PAPER_FRONT_CONSTANTS["viscous-compressible"].C == 1 / 16


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize("call, name", [
    (lambda: front_eta(0.0, 2, 1), "C"),
    (lambda: front_eta(-1.0, 2, 1), "C"),
    (lambda: front_eta(1.0, 0.5, 1), "m"),
    (lambda: front_eta(float("nan"), 2, 1), "C"),
    (lambda: front_eta(1.0, 2, 0), "n"),
    (lambda: similarity_profile(1.0, 2, 1, -0.1), "eta"),
    (lambda: similarity_profile(1.0, 2, 1, float("nan")), "eta"),
    (lambda: similarity_profile(1.0, 2, 1, 0.1, variable="p"), "variable"),
    (lambda: erf_profile(0.1, 0.0), "C"),
    (lambda: front_eta_threshold(1.0, 1, 1, 1.0), "threshold"),
    (lambda: front_eta_threshold(1.0, 1, 1, 0.0), "threshold"),
    (lambda: pme_front_pde(1.0, 1.0, 1), "m"),
    (lambda: pme_front_pde(1.0, 2.0, 1, cells=5), "cells"),
    (lambda: pme_front_pde(1.0, 2.0, 1, T_end=0.0), "T_end"),
    (lambda: steady_profile(1.1, 1.0, 1.0), "X"),
    (lambda: steady_profile(-0.1, 1.0, 1.0), "X"),
    (lambda: steady_profile(np.array([0.5, np.nan]), 1.0, 1.0), "X"),
    (lambda: steady_profile(0.5, 0.0, 1.0), "pi_E"),
    (lambda: steady_profile(0.5, 1.0, -1.0), "pi_P"),
    (lambda: steady_profile(0.5, 1.0, 0.3, P_out=-0.3), "P_out"),
    (lambda: steady_profile(0.5, 1.0, 0.3, P_in=math.inf), "P_in"),
    (lambda: incompressible_steady_profile(2.0, 1.0), "X"),
    (lambda: incompressible_steady_profile(0.5, 1.0, P_out=-1.0), "P_out"),
    (lambda: steady_G(0.5, 1.0, 0.0), "pi_P"),
])
def test_bad_input_raises_parameter_error(call, name):
    with pytest.raises(ParameterError, match=rf"\b{name}\b"):
        call()
