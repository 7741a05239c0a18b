"""Tests of pneugym.fluid.dimensionless: Eq. 28-30 and the porous-medium limits of Eq. 35."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pneugym.errors import ParameterError
from pneugym.fluid import dimensionless as dl
from pneugym.fluid.dimensionless import (
    REGIMES,
    front_position,
    mobility,
    p_atm_for_pi_P,
    p_in_for_pi_P,
    pi_E,
    pi_P,
    porous_medium_limit,
    regime,
    storage,
    time_scale,
    youngs_for_pi_E,
)

# --- Eq. 29: the paper's stated numbers (docs/model.md C4 and the FEM check) -------------------


def test_eq29_fig4_and_fem_groups():
    # Fig. 4: 1 bar gauge inlet, 1 bar atmosphere, E = 10 MPa, w = 5 um.
    assert pi_P(1e5, 1e5) == pytest.approx(1.0)
    assert pi_E(10e6, 5e-6, 1e5, 50e-6) == pytest.approx(10.0)  # channels
    assert pi_E(10e6, 5e-6, 1e5, 1e-3) == pytest.approx(0.5)  # bladders
    # FEM (Fig. 9/10): r_c = w_c = 1 um, E = 101 MPa, p_in = 1.01 MPa, p_atm = 1.01e5 Pa.
    assert pi_P(1.01e5, 1.01e6) == pytest.approx(0.1)
    assert pi_E(101e6, 1e-6, 1.01e6, 1e-6) == pytest.approx(100.0)


def test_eq29_broadcasts():
    out = pi_E(10e6, 5e-6, np.array([1e5, 2e5]), 50e-6)
    np.testing.assert_allclose(out, [10.0, 5.0])


# --- Eq. 28 (docs/model.md C6) and Eq. 40 (docs/model.md C7) -------------------------------------------

ARGS = dict(mu=18.5e-6, pi_E=10.0, l_s=0.1, p_in=1e5, r_c=50e-6, l_path=1.3e-2, l_cell=1e-2)


def test_eq29_inverses_give_back_the_groups():
    # Fig. 4 bladders: Π_E = 0.5 at 1 bar, r = 1 mm, w = 5 um <=> E = 10 MPa; Π_P = 1 <=> p_atm = p_in.
    assert youngs_for_pi_E(0.5, 1e5, 1e-3, 5e-6) == pytest.approx(10e6)
    assert p_atm_for_pi_P(1.0, 1e5) == pytest.approx(1e5)
    assert p_in_for_pi_P(0.1, 1.01e5) == pytest.approx(1.01e6)  # the FEM check's 1.01 MPa
    for pe, pp, p_in in [(1e-2, 1e3, 1e3), (2.0, 0.3, 2e5), (1e4, 1e-2, 1e6)]:
        assert pi_E(youngs_for_pi_E(pe, p_in, 50e-6, 5e-6), 5e-6, p_in, 50e-6) == pytest.approx(pe)
        assert pi_P(p_atm_for_pi_P(pp, p_in), p_in) == pytest.approx(pp)
        assert pi_P(1e5, p_in_for_pi_P(pp, 1e5)) == pytest.approx(pp)


@pytest.mark.parametrize("call, name", [
    (lambda: youngs_for_pi_E(0.0, 1e5, 1e-3, 5e-6), "pi_E"),
    (lambda: youngs_for_pi_E(1.0, 1e5, 1e-3, -1.0), "w"),
    (lambda: p_atm_for_pi_P(1.0, float("nan")), "p_in"),
    (lambda: p_in_for_pi_P(-1.0, 1e5), "pi_P"),
])
def test_eq29_inverses_reject_bad_parameters_naming_them(call, name):
    with pytest.raises(ParameterError, match=name):
        call()


def test_eq28_time_scale_is_inverse_of_printed_T():
    a = ARGS
    t = 2.7
    # Second expression of Eq. 28: T = p_in/(mu Π_E^2) (r_c/l_s)^2 ((l1+l2)/l_cell)^2 t.
    T_printed = (a["p_in"] / (a["mu"] * a["pi_E"] ** 2) * (a["r_c"] / a["l_s"]) ** 2
                 * (a["l_path"] / a["l_cell"]) ** 2 * t)
    assert t / time_scale(**a) == pytest.approx(T_printed, rel=1e-14)


def test_eq40_front_position_matches_X_front_times_l_s():
    a = ARGS
    eta_f, t = 0.33, np.array([0.0, 0.5, 4.0])
    x = front_position(eta_f, t, a["p_in"], a["mu"], a["pi_E"], a["r_c"], a["l_path"], a["l_cell"])
    for l_s in (0.01, 0.1, 3.0):  # l_s cancels (docs/model.md C7: printed r_c/l_s is wrong)
        ts = time_scale(**{**a, "l_s": l_s})
        np.testing.assert_allclose(x, l_s * eta_f * np.sqrt(t / ts), rtol=1e-13)
    # The printed Eq. 40 (extra 1/l_s) would disagree with X_front l_s unless l_s = 1 m.
    printed = (np.sqrt(a["p_in"] / a["mu"]) * (eta_f / a["pi_E"]) * (a["r_c"] / a["l_s"])
               * (a["l_path"] / a["l_cell"]) * np.sqrt(t))
    assert not np.allclose(printed[1:], x[1:])


def test_path_shorter_than_cell_is_rejected():
    with pytest.raises(ParameterError, match="l_path"):
        time_scale(**{**ARGS, "l_path": 0.5e-2})


# --- Eq. 30 (docs/model.md C1): storage and mobility --------------------------------------------


def _printed_storage(P, pi_E, pi_P):
    """The printed left side of Eq. 30 (the docs/model.md C1 slip)."""
    return (P + pi_P) * (3.0 * P + 2.0 * pi_P + pi_E)


def _mass(P, pi_E, pi_P):
    return (P + pi_P) * (P + pi_E) ** 2


@settings(max_examples=60, deadline=None)
@given(st.floats(1e-3, 1e3), st.floats(1e-3, 1e3), st.floats(0.0, 2.0))
def test_eq30_storage_is_derivative_of_gas_mass(pe, pp, P):
    # Five-point central difference: exact for the cubic mass up to rounding.
    h = 1e-3 * (P + pe + pp)
    f = [_mass(P + k * h, pe, pp) for k in (-2, -1, 1, 2)]
    fd = (f[0] - 8.0 * f[1] + 8.0 * f[2] - f[3]) / (12.0 * h)
    assert storage(P, pe, pp) == pytest.approx(fd, rel=1e-9)


def test_eq30_mobility_formula():
    P = np.linspace(0.0, 1.0, 5)
    np.testing.assert_allclose(mobility(P, 2.0, 0.3), (P + 0.3) * (P + 2.0) ** 4 / 8.0)


# Parameter values that go deeper into each regime as eps -> 0 (Eq. 35 conditions).
def _pis(name, eps):
    return {
        "viscous-elastic-compressible": (eps, 0.7 * eps),
        "viscous-elastic": (eps, 1.0 / eps),
        "viscous-compressible": (1.0 / eps, eps),
        "linearized": (1.0 / eps, 3.0 / eps),
    }[name]


def _fitted_limit(stor, P, pe, pp):
    """(C, m, n) from power-law fits of storage ~ K' P^(n-1) and mobility ~ K P^(nm-1)."""
    S, M = stor(P, pe, pp), mobility(P, pe, pp)
    n = np.polyfit(np.log(P), np.log(S), 1)[0] + 1.0
    m = (np.polyfit(np.log(P), np.log(M), 1)[0] + 1.0) / n
    C = np.median(M / (m * S * P ** (n * (m - 1.0))))
    return C, m, n


def _limit_error(stor, name, eps):
    pe, pp = _pis(name, eps)
    C, m, n = _fitted_limit(stor, np.geomspace(0.3, 1.0, 9), pe, pp)
    ref = porous_medium_limit(name, pi_E=pe, pi_P=pp)
    return max(abs(C / ref.C - 1.0), abs(m - ref.m), abs(n - ref.n))


@pytest.mark.parametrize("name", REGIMES)
def test_eq35_limits_follow_from_eq30_power_laws(name):
    errs = [_limit_error(storage, name, eps) for eps in (1e-2, 1e-3, 1e-4, 1e-5)]
    assert all(b < 0.2 * a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 1e-3


@pytest.mark.parametrize("name", ["viscous-elastic", "viscous-compressible", "linearized"])
def test_printed_eq30_left_side_misses_the_paper_limits(name):
    # docs/model.md C1: with the printed first factor (P+Π_P) the fitted (C, m, n) stay far from the
    # paper's. (Deep in the viscous-elastic-compressible regime both factors tend to P.)
    assert _limit_error(_printed_storage, name, 1e-5) > 0.3


def _eq30_rate(stor, P, Px, Pxx, pe, pp):
    dmob = ((P + pe) ** 4 + 4.0 * (P + pp) * (P + pe) ** 3) / 8.0
    return (dmob * Px**2 + mobility(P, pe, pp) * Pxx) / stor(P, pe, pp)


def _pme_rate(lim, P, Px, Pxx):
    C, m, n = lim
    q = n * m
    return C * m * ((q - 1.0) * P ** (q - 2.0) * Px**2 + P ** (q - 1.0) * Pxx) / P ** (n - 1.0)


def _operator_error(stor, name, eps):
    pe, pp = _pis(name, eps)
    X = np.linspace(0.0, 1.0, 21)
    P, Px, Pxx = 0.4 + 0.5 * X - 0.2 * X**2, 0.5 - 0.4 * X, -0.4 + 0.0 * X
    lim = porous_medium_limit(name, pi_E=pe, pi_P=pp)
    a, b = _eq30_rate(stor, P, Px, Pxx, pe, pp), _pme_rate(lim, P, Px, Pxx)
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.mark.parametrize("name", REGIMES)
def test_eq30_operator_reduces_to_eq35_pme(name):
    # dP/dT from Eq. 30 on a test profile vs dP/dT = (dQ/dT)/(n P^(n-1)) from Eq. 35.
    errs = [_operator_error(storage, name, eps) for eps in (1e-2, 1e-3, 1e-4)]
    assert all(b < 0.2 * a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 2e-3
    if name != "viscous-elastic-compressible":
        assert _operator_error(_printed_storage, name, 1e-4) > 0.3


# --- regimes ---------------------------------------------------------------------------


def test_regime_names_follow_fig11():
    assert regime(0.01, 0.01) == "viscous-elastic-compressible"
    assert regime(0.01, 100.0) == "viscous-elastic"
    assert regime(100.0, 0.01) == "viscous-compressible"
    assert regime(100.0, 100.0) == "linearized"
    assert regime(100.0, 0.1) == "viscous-compressible"  # the FEM case


def test_porous_medium_limit_values():
    assert porous_medium_limit("viscous-elastic") == (1 / 40, 2.5, 2.0)
    assert porous_medium_limit("viscous-elastic-compressible") == (1 / 48, 2.0, 3.0)
    assert porous_medium_limit("viscous-compressible", pi_E=4.0) == (1.0, 2.0, 1.0)
    lim = porous_medium_limit((10.0, 20.0))
    assert lim.m == lim.n == 1.0
    assert lim.C == pytest.approx(20.0 * 1000.0 / (8.0 * 50.0))
    assert porous_medium_limit((0.01, 0.01)) == porous_medium_limit("viscous-elastic-compressible")


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize("call, name", [
    (lambda: pi_P(0.0, 1e5), "p_atm"),
    (lambda: pi_P(1e5, -1.0), "p_in"),
    (lambda: pi_E(10e6, float("nan"), 1e5, 1e-3), "w"),
    (lambda: time_scale(**{**ARGS, "mu": -1.0}), "mu"),
    (lambda: front_position(math.inf, 1.0, 1e5, 1e-5, 1.0, 1e-6, 1.0, 1.0), "eta_f"),
    (lambda: front_position(0.3, -1.0, 1e5, 1e-5, 1.0, 1e-6, 1.0, 1.0), "t"),
    (lambda: storage(0.5, 0.0, 1.0), "pi_E"),
    (lambda: mobility(float("nan"), 1.0, 1.0), "P"),
    (lambda: storage(-2.0, 1.0, 5.0), "P"),
    (lambda: regime(-1.0, 1.0), "pi_E"),
    (lambda: porous_medium_limit("turbulent"), "regime"),
    (lambda: porous_medium_limit("viscous-compressible"), "pi_E"),
    (lambda: porous_medium_limit("linearized", pi_E=2.0), "pi_P"),
    (lambda: porous_medium_limit((1.0,)), "regime"),
])
def test_bad_input_raises_parameter_error(call, name):
    with pytest.raises(ParameterError, match=name):
        call()


def test_module_exports():
    assert set(dl.__all__) >= {"pi_P", "pi_E", "time_scale", "front_position", "storage",
                               "mobility", "regime", "porous_medium_limit"}
