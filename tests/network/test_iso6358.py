"""The ISO 6358 flow law (pneugym.network.iso6358) against its formula, in every regime."""

import math

import numpy as np
import pytest
from numba import njit

from pneugym.errors import ParameterError
from pneugym.fluid import Gas
from pneugym.network.iso6358 import (
    R_LAMINAR,
    RHO_REF,
    T_REF,
    check_valve_flow_scalar,
    flow_coefficient,
    iso6358_flow,
    iso6358_flow_njit,
    iso6358_flow_scalar,
    iso6358_laminar_slope,
)

K = 3e-3  # m^3/s
P1 = 6e5  # Pa absolute


def ellipse(r, b):
    """ISO 6358-1 subsonic factor sqrt(1 - ((r - b)/(1 - b))^2)."""
    return math.sqrt(1.0 - ((r - b) / (1.0 - b)) ** 2)


@pytest.mark.parametrize("b", [0.2, 0.528, 0.9])
def test_choked_flow_is_k_p1(b):
    """Choked (r <= b): q = k p1, whatever p2 (ISO 6358-1, q_m = C rho0 p1 sqrt(T0/T))."""
    for r in (0.01 * b, 0.5 * b, b):
        q, d1, d2 = iso6358_flow_scalar(P1, r * P1, K, b)
        assert q == pytest.approx(K * P1, rel=1e-14)
        assert d1 == pytest.approx(K, rel=1e-14) and d2 == 0.0


@pytest.mark.parametrize("b", [0.0, 0.3, 0.528, 0.9])
@pytest.mark.parametrize("frac", [0.01, 0.3, 0.7, 0.99])
def test_subsonic_flow_is_the_iso_ellipse(b, frac):
    """Subsonic (b < r < r_lam): q = k p1 sqrt(1 - ((r - b)/(1 - b))^2) (ISO 6358-1)."""
    r = b + frac * (R_LAMINAR - b)
    q, _, _ = iso6358_flow_scalar(P1, r * P1, K, b)
    assert q == pytest.approx(K * P1 * ellipse(r, b), rel=1e-13)


@pytest.mark.parametrize("b", [0.0, 0.3, 0.528, 0.9])
def test_laminar_branch_is_the_hermite_quadratic(b):
    """Laminar (r_lam <= r <= 1): q = k p1 (s0 d + s1 d^2), d = 1 - r, matching the ellipse's
    value and slope at r_lam; at r_lam it equals ISO 6358-3's own laminar segment."""
    w, big_d = 1.0 - b, 1.0 - R_LAMINAR
    u = (R_LAMINAR - b) / w
    f_l = math.sqrt(1 - u * u)
    g_l = u / (w * f_l)
    s0 = (2 * f_l - g_l * big_d) / big_d
    s1 = (g_l * big_d - f_l) / big_d**2
    for r in (R_LAMINAR, 0.9995, 0.99999, 1.0):
        d = 1.0 - r
        q, _, _ = iso6358_flow_scalar(P1, r * P1, K, b)
        assert q == pytest.approx(K * P1 * (s0 * d + s1 * d * d), rel=1e-12, abs=1e-18)
    iso_linear_at_rlam = K * P1 * f_l * (1 - R_LAMINAR) / (1 - R_LAMINAR)
    assert iso6358_flow_scalar(P1, R_LAMINAR * P1, K, b)[0] == pytest.approx(iso_linear_at_rlam, rel=1e-12)
    # s0 is a difference of O(1/(1 - r_lam)) terms: the last-bit rounding of f_l and g_l,
    # which a compiled kernel may contract differently on another CPU, grows ~1000-fold.
    assert iso6358_laminar_slope(b) == pytest.approx(s0, rel=1e-12)
    # linear in dp as dp -> 0: q / dp -> k s0
    dp = 1e-3
    assert iso6358_flow_scalar(P1, P1 - dp, K, b)[0] / dp == pytest.approx(K * s0, rel=1e-6)


def test_laminar_branch_is_monotone_in_the_pressure_drop():
    """The Hermite segment never turns back: q increases with p1 - p2 over the whole branch."""
    for b in (0.0, 0.5, 0.95, 0.998):
        p2 = np.linspace(R_LAMINAR, 1.0, 2001) * P1
        q, _, d2 = iso6358_flow(P1, p2, K, b)
        assert np.all(np.diff(q) < 0) and np.all(d2 < 0)


def test_reverse_flow_is_the_mirror_image():
    """q(p1, p2) = -q(p2, p1), and the derivatives swap with it."""
    for b in (0.0, 0.4):
        for p2 in (1e5, 5.9e5, 5.9999e5):
            q, d1, d2 = iso6358_flow_scalar(P1, p2, K, b)
            qr, d1r, d2r = iso6358_flow_scalar(p2, P1, K, b)
            assert qr == -q and d1r == -d2 and d2r == -d1
    assert iso6358_flow_scalar(P1, P1, K, 0.3) == (0.0, K * iso6358_laminar_slope(0.3), -K * iso6358_laminar_slope(0.3))


def _points(b):
    """(p1, p2) in every regime, both directions."""
    ratios = [0.5 * b, b + 0.3 * (R_LAMINAR - b), 0.5 * (R_LAMINAR + 1), 1.0 - 1e-5]
    if b == 0.0:
        ratios = ratios[1:]
    pts = [(P1, r * P1) for r in ratios]
    return pts + [(p2, p1) for p1, p2 in pts]


@pytest.mark.parametrize("b", [0.0, 0.3, 0.9])
def test_derivatives_match_finite_differences_in_every_regime(b):
    """Analytic dq/dp1, dq/dp2 against central differences (choked, subsonic, laminar, reverse)."""
    for p1, p2 in _points(b):
        q, d1, d2 = iso6358_flow_scalar(p1, p2, K, b)
        h = 1e-7 * max(p1, p2) * (1 - R_LAMINAR)
        fd1 = (iso6358_flow_scalar(p1 + h, p2, K, b)[0] - iso6358_flow_scalar(p1 - h, p2, K, b)[0]) / (2 * h)
        fd2 = (iso6358_flow_scalar(p1, p2 + h, K, b)[0] - iso6358_flow_scalar(p1, p2 - h, K, b)[0]) / (2 * h)
        scale = K * iso6358_laminar_slope(b)
        assert d1 == pytest.approx(fd1, rel=1e-5, abs=1e-7 * scale)
        assert d2 == pytest.approx(fd2, rel=1e-5, abs=1e-7 * scale)


@pytest.mark.parametrize("b", [0.0, 0.3, 0.9])
def test_flow_and_first_derivative_are_continuous_at_every_join(b):
    """C1: the jumps of q, dq/dp1 and dq/dp2 across r = b, r = r_lam and dp = 0 vanish
    linearly with the distance delta (a kink would leave a jump as delta -> 0)."""
    joins = [R_LAMINAR * P1, P1] + ([b * P1] if b > 0 else [])
    for p2_join in joins:
        jumps = []
        for delta in (1e-3, 1e-4):
            h = delta * P1 * (1 - R_LAMINAR)
            lo = np.array(iso6358_flow_scalar(P1, p2_join - h, K, b))
            hi = np.array(iso6358_flow_scalar(P1, p2_join + h, K, b))
            jumps.append(np.abs(hi - lo)[1:])
        assert np.all(jumps[1] <= 0.2 * jumps[0] + 1e-12 * K), (p2_join, jumps)


def test_numpy_njit_and_scalar_forms_agree():
    b = 0.35
    p1 = np.array([6e5, 6e5, 6e5, 6e5, 1e5, 3e5])
    p2 = np.array([1e5, 4e5, 5.999e5, 6e5, 6e5, 2.9999e5])
    q, d1, d2 = iso6358_flow(p1, p2, K, b)
    for i in range(p1.size):
        s = iso6358_flow_scalar(p1[i], p2[i], K, b)
        j = iso6358_flow_njit(p1[i], p2[i], K, b)
        np.testing.assert_allclose([q[i], d1[i], d2[i]], s, rtol=1e-14, atol=0)
        np.testing.assert_allclose(j, s, rtol=1e-14, atol=0)


def test_flow_coefficient_is_c_rho0_rt_at_reference_temperature():
    """k = C rho0 R T sqrt(T0/T): at T = T0, choked flow k p1 / (R T) = C rho0 p1 kg/s."""
    gas = Gas(temperature=T_REF)
    c = 1e-8
    assert flow_coefficient(c, gas) / gas.rt == pytest.approx(c * RHO_REF, rel=1e-15)
    hot = Gas(temperature=4 * T_REF)
    assert flow_coefficient(c, hot) / hot.rt == pytest.approx(c * RHO_REF / 2, rel=1e-15)


def test_bad_arguments_are_named():
    with pytest.raises(ParameterError, match="critical pressure ratio b"):
        iso6358_flow(P1, 1e5, K, 0.9995)
    with pytest.raises(ParameterError, match="flow coefficient k"):
        iso6358_flow(P1, 1e5, -1.0, 0.3)
    with pytest.raises(ParameterError, match="absolute"):
        iso6358_flow(0.0, 1e5, K, 0.3)


def test_check_valve_blocks_reverse_flow_and_opens_smoothly():
    """No flow below the cracking pressure or in reverse; full ISO flow past cracking +
    opening; C1 at both ends of the smoothstep; derivatives match finite differences."""
    crack, opening = 2e4, 1e4
    args = (K, 0.3, crack, opening)
    assert check_valve_flow_scalar(1e5, 3e5, *args) == (0.0, 0.0, 0.0)
    assert check_valve_flow_scalar(1.1e5, 1e5, *args) == (0.0, 0.0, 0.0)
    full = check_valve_flow_scalar(2e5, 1e5, *args)
    assert full == iso6358_flow_scalar(2e5, 1e5, K, 0.3)
    for dp in (crack + 0.3 * opening, crack + 0.9 * opening):
        p1, p2 = 1e5 + dp, 1e5
        q, d1, d2 = check_valve_flow_scalar(p1, p2, *args)
        h = 1e-2
        fd1 = (check_valve_flow_scalar(p1 + h, p2, *args)[0] - check_valve_flow_scalar(p1 - h, p2, *args)[0]) / (2 * h)
        fd2 = (check_valve_flow_scalar(p1, p2 + h, *args)[0] - check_valve_flow_scalar(p1, p2 - h, *args)[0]) / (2 * h)
        assert d1 == pytest.approx(fd1, rel=1e-6) and d2 == pytest.approx(fd2, rel=1e-6)
    for edge in (crack, crack + opening):
        lo = np.array(check_valve_flow_scalar(1e5 + edge - 1e-3, 1e5, *args))
        hi = np.array(check_valve_flow_scalar(1e5 + edge + 1e-3, 1e5, *args))
        assert np.all(np.abs(hi - lo)[1:] < 1e-5 * K)


@njit(cache=False)
def _series_residual(p, ps, pa, k1, b1, k2, b2):
    """Gas balance of a node between two ISO 6358 elements (compiled caller of the law)."""
    q_in, _, d_in = iso6358_flow_njit(ps, p, k1, b1)
    q_out, d_out, _ = iso6358_flow_njit(p, pa, k2, b2)
    return q_in - q_out, d_in - d_out


@pytest.mark.parametrize("b1, b2, k_ratio", [(0.3, 0.3, 1.0), (0.528, 0.1, 0.2), (0.0, 0.9, 5.0),
                                            (0.9, 0.0, 1e-3), (0.5, 0.5, 1e3)])
@pytest.mark.parametrize("start", [1.0, 6.0])
def test_newton_converges_across_the_regime_changes(b1, b2, k_ratio, start):
    """Newton on the pressure of a volumeless node between two orifices in series (supply
    6 bar abs, exhaust 1 bar abs), iterates kept in the maximum-principle bracket [pa, ps],
    converges from either end whichever regimes it crosses (choked, subsonic, laminar): the
    C1 law has no kink to make it cycle. (Unbracketed, an overshoot below b2 pa makes both
    elements choked towards the node and the derivative exactly zero -- the reason the
    network stepper must keep a node inside its neighbours' pressures or give it volume.)"""
    ps, pa = 6e5, 1e5
    p = start * 1e5 * (1 + 1e-9)
    for iteration in range(60):
        r, dr = _series_residual(p, ps, pa, K, b1, K * k_ratio, b2)
        p_new = min(max(p - r / dr, pa), ps)
        step, p = p_new - p, p_new
        if abs(step) < 1e-12 * ps:
            break
    else:
        pytest.fail(f"Newton did not converge: p = {p}, residual {r}")
    r, _ = _series_residual(p, ps, pa, K, b1, K * k_ratio, b2)
    assert pa < p < ps and abs(r) <= 1e-9 * K * ps
    assert iteration < 40


def test_plot_script_makes_the_figure(tmp_path):
    from pneugym.network.plot_iso6358 import main

    out = tmp_path / "iso.png"
    main(str(out))
    assert out.stat().st_size > 10_000
