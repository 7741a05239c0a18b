"""pneugym.mechanics: Eq. 19 (pressure -> relative joint angles), the chain tip, Eq. 34 (D_tip)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pneugym.errors import ParameterError
from pneugym.mechanics import (
    DEFAULT_COMPLIANCE_RAD_PER_PA,
    PA_PER_BAR,
    Mechanics,
    beam_shape,
    compliance_from_deg_per_bar,
    compliance_to_deg_per_bar,
    d_tip,
)

rng = np.random.default_rng(1234)


# -- compliance units (docs/model.md C5) -------------------------------------------------------------
def test_default_compliance_is_3_degrees_per_bar_errata_5():
    assert DEFAULT_COMPLIANCE_RAD_PER_PA == pytest.approx(5.235987756e-7, rel=1e-9)
    assert compliance_to_deg_per_bar(DEFAULT_COMPLIANCE_RAD_PER_PA) == pytest.approx(3.0)
    assert compliance_from_deg_per_bar(3.0) == pytest.approx(DEFAULT_COMPLIANCE_RAD_PER_PA)
    # The misprint (3e-5 rad/Pa) would be ~172 degrees per bar per bladder.
    assert compliance_to_deg_per_bar(3e-5) > 100
    mech = Mechanics(1, 0.01)
    assert np.rad2deg(mech.joint_angles([PA_PER_BAR]))[0] == pytest.approx(3.0)


# -- Eq. 19 --------------------------------------------------------------------------------
def test_eq19_relative_angles_are_c_times_pressure_with_theta0_zero():
    mech = Mechanics(7, 0.01, compliance_rad_per_pa=2e-6)
    p = rng.uniform(-5e4, 3e5, 7)
    rel = mech.joint_angles(p)
    np.testing.assert_allclose(rel, 2e-6 * p, rtol=1e-15)
    theta = mech.absolute_angles(p)  # theta_n, n = 1..N
    np.testing.assert_allclose(np.diff(np.concatenate([[0.0], theta])), 2e-6 * p, rtol=1e-12)


def test_eq19_higher_order_terms():
    c, c2, c3 = 1e-6, 2e-12, -3e-18
    mech = Mechanics(4, 0.02, compliance_rad_per_pa=c, higher_order=(c2, c3))
    p = np.array([0.0, 1e5, -2e4, 3e5])
    np.testing.assert_allclose(mech.joint_angles(p), c * p + c2 * p**2 + c3 * p**3, rtol=1e-14)
    assert mech.coefficients == (c, c2, c3)


def test_batched_over_leading_dimensions():
    mech = Mechanics(5, 0.01)
    p = rng.uniform(0, 4e5, (2, 3, 5))
    x, y, h = mech.tip_pose(p)
    assert x.shape == y.shape == h.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            assert (x[i, j], y[i, j], h[i, j]) == pytest.approx(mech.tip_pose(p[i, j]), rel=1e-14)
    assert mech.joint_angles(p).shape == (2, 3, 5)
    assert mech.chain_points(p).shape == (2, 3, 6, 2)


def test_straight_at_zero_pressure():
    mech = Mechanics(10, 0.01)
    assert mech.tip_pose(np.zeros(10)) == pytest.approx((0.1, 0.0, 0.0))


def test_sign_convention_positive_pressure_bends_toward_plus_y():
    mech = Mechanics(10, 0.01)
    _, y, heading = mech.tip_pose(np.full(10, 1e5))
    assert y > 0 and heading > 0
    _, y, heading = mech.tip_pose(np.full(10, -1e4))
    assert y < 0 and heading < 0


@pytest.mark.parametrize("n", [1, 2, 10, 30])
def test_steady_tip_matches_closed_form_sum(n):
    """Uniform pressure: phi_k = k a, and
    sum_k e^{i k a} = e^{i (N+1) a / 2} sin(N a / 2) / sin(a / 2)."""
    length = 0.1 / n
    mech = Mechanics(n, length)
    for p in (0.5e5, 1e5, 4e5):
        a = DEFAULT_COMPLIANCE_RAD_PER_PA * p
        r = length * math.sin(n * a / 2) / math.sin(a / 2)
        expected = (r * math.cos((n + 1) * a / 2), r * math.sin((n + 1) * a / 2), n * a)
        assert mech.steady_tip(p) == pytest.approx(expected, rel=1e-12, abs=1e-15)
    x, y, h = mech.steady_tip(np.array([0.0, 1e5]))
    assert x.shape == (2,) and x[0] == pytest.approx(0.1)


def test_chain_points_start_at_base_and_end_at_tip():
    mech = Mechanics(6, 0.015)
    p = rng.uniform(0, 3e5, 6)
    pts = mech.chain_points(p)
    assert pts.shape == (7, 2)
    np.testing.assert_allclose(pts[0], 0.0)
    np.testing.assert_allclose(pts[-1], mech.tip_pose(p)[:2], rtol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), 0.015, rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.lists(st.floats(-5e4, 1e6), min_size=40, max_size=40))
def test_tip_within_reach_and_heading_is_sum_of_angles(n, values):
    mech = Mechanics(n, 0.01)
    p = np.array(values[:n])
    x, y, heading = mech.tip_pose(p)
    assert math.hypot(x, y) <= mech.chain_length_m * (1 + 1e-12)
    assert heading == pytest.approx(mech.joint_angles(p).sum(), abs=1e-12)


@pytest.mark.parametrize("higher_order", [(), (1e-12,)])
def test_batched_tip_poses_equal_the_numpy_chain_sum(higher_order):
    """Mechanics.tip_poses (the compiled chain sum the envs call): Eq. 19 headings
    phi_k = sum c p_n, tip = l sum (cos phi_k, sin phi_k), against numpy's cumsum form
    (the linear law forms c p inside the chain sum, the polynomial one before it)."""
    mech = Mechanics(10, 0.01, higher_order=higher_order)
    p = rng.uniform(-4e4, 3e5, (7, 10))
    phi = np.cumsum(mech.joint_angles(p), axis=-1)
    want = np.column_stack([0.01 * np.cos(phi).sum(-1), 0.01 * np.sin(phi).sum(-1), phi[:, -1]])
    np.testing.assert_allclose(mech.tip_poses(p), want, rtol=1e-13, atol=1e-16)
    x, y, h = mech.tip_pose(p.reshape(7, 1, 10))
    assert x.shape == (7, 1) and y[3, 0] == pytest.approx(want[3, 1], rel=1e-14)
    with pytest.raises(ParameterError, match=r"shape \(\.\.\., 10\)"):
        mech.tip_poses(p[:, :4])
    with pytest.raises(ParameterError, match="finite"):
        mech.tip_poses(np.full((1, 10), np.nan))


def test_linear_tip_poses_with_one_compliance_per_chain():
    """The envs' batched fast path: row m under Eq. 19 with its own c_m equals
    Mechanics(c_m).tip_poses of that row, to the last bit."""
    from pneugym.mechanics import linear_tip_poses

    p = rng.uniform(0, 2e5, (5, 10))
    c = rng.uniform(1e-7, 1e-6, 5)
    got = linear_tip_poses(p, c, 0.01)
    for m in range(5):
        assert np.array_equal(got[m], Mechanics(10, 0.01, c[m]).tip_poses(p[m:m + 1])[0])


# -- Eq. 34 --------------------------------------------------------------------------------
def test_eq34_uniform_pressure_exact():
    """P = P0: Theta = k P0 X, so D_tip = (1 - cos k P0) / (k P0)."""
    kappa, p0 = 2e-5, 1e5
    exact = (1 - math.cos(kappa * p0)) / (kappa * p0)
    assert d_tip(lambda x: np.full_like(x, p0), kappa) == pytest.approx(exact, rel=1e-10)
    assert d_tip([p0, p0], kappa) == pytest.approx(exact, rel=1e-10)
    assert d_tip(np.zeros(5), kappa) == 0.0


def test_eq34_samples_and_callable_agree_for_linear_profile():
    """Rigid incompressible steady flow (Eq. 32 with Pi_E, Pi_P >> 1): P = p_in (1 - X)."""
    kappa = 1.5e-5
    a = d_tip(lambda x: 1e5 * (1 - x), kappa)
    b = d_tip(np.array([1e5, 0.0]), kappa)
    # Theta = k p_in (X - X^2/2): compare with an independent quadrature.
    x = np.linspace(0, 1, 200001)
    ref = np.trapezoid(np.sin(kappa * 1e5 * (x - x**2 / 2)), x)
    assert a == pytest.approx(ref, rel=1e-9) and b == pytest.approx(ref, rel=1e-9)


def test_mechanics_d_tip_uses_n_times_c_and_the_nonlinear_law():
    mech = Mechanics(20, 0.005)
    profile = lambda x: 2e5 * np.exp(-3 * x)  # noqa: E731
    assert mech.d_tip(profile) == pytest.approx(d_tip(profile, 20 * mech.compliance_rad_per_pa),
                                                rel=1e-12)
    nonlinear = Mechanics(20, 0.005, higher_order=(1e-12,))
    assert nonlinear.d_tip(profile) > mech.d_tip(profile)


def test_eq34_beam_shape_is_a_circular_arc_at_uniform_pressure():
    X = np.linspace(0.0, 1.0, 2001)
    kappa = 1.3  # rad: tip heading at P = 1
    x, y = beam_shape(np.ones_like(X), X, kappa)
    np.testing.assert_allclose(x, np.sin(kappa * X) / kappa, atol=1e-6)
    np.testing.assert_allclose(y, (1.0 - np.cos(kappa * X)) / kappa, atol=1e-6)
    x0, y0 = beam_shape(np.zeros(5), np.linspace(0, 1, 5), kappa)
    np.testing.assert_array_equal(y0, 0.0)
    np.testing.assert_allclose(x0, np.linspace(0, 1, 5))


def test_eq34_beam_shape_ends_at_d_tip_and_bends_toward_plus_y():
    X = np.linspace(0.0, 1.0, 4001)
    P = 1.0 - X  # P = p / p_in falling along the beam
    kappa = 0.8
    x, y = beam_shape(P, X, kappa)
    assert y[-1] > 0 and np.all(np.diff(x) > 0)
    assert y[-1] == pytest.approx(d_tip(lambda s: 1.0 - s, kappa), rel=1e-6)
    _, y_neg = beam_shape(-P, X, kappa)
    np.testing.assert_allclose(y_neg, -y)


def test_eq34_discrete_chain_converges_first_order():
    """y_tip / L of N links (bladder pressures sampled at the Eq. 18 bladder centres, total
    compliance N c held fixed) -> D_tip of Eq. 34 as N grows.  Measured order: 1.0 (the bend of
    each cell is lumped at the proximal end of its link, a half-cell shift of Theta)."""
    kappa = 2.0 / 1e5  # 2 rad of tip heading per bar of uniform pressure: strongly nonlinear
    profile = lambda x: 1e5 * (1 - x) ** 1.5  # noqa: E731
    exact = d_tip(profile, kappa, n_quad=20001)
    ns = np.array([32, 64, 128, 256, 512])
    errors = []
    for n in ns:
        mech = Mechanics(n, 0.1 / n, compliance_rad_per_pa=kappa / n)
        p = profile(mech.bladder_positions())
        errors.append(abs(mech.normalised_tip_deflection(p) - exact))
    errors = np.array(errors)
    order = -np.polyfit(np.log(ns), np.log(errors), 1)[0]
    assert 0.9 < order < 1.1, (order, errors)
    assert errors[-1] < 1e-3 * exact
    assert np.all(np.diff(errors) < 0)


# -- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, name", [
    (dict(n_links=0, link_length_m=0.01), "n_links"),
    (dict(n_links=2.5, link_length_m=0.01), "n_links"),
    (dict(n_links=True, link_length_m=0.01), "n_links"),
    (dict(n_links=3, link_length_m=-0.01), "link_length_m"),
    (dict(n_links=3, link_length_m=float("nan")), "link_length_m"),
    (dict(n_links=3, link_length_m=0.01, compliance_rad_per_pa=0.0), "compliance_rad_per_pa"),
    (dict(n_links=3, link_length_m=0.01, higher_order=(1e-12, float("inf"))), "higher_order"),
    (dict(n_links=3, link_length_m=0.01, higher_order=1e-12), "higher_order"),
])
def test_bad_parameters_raise_naming_them(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        Mechanics(**kwargs)


@pytest.mark.parametrize("p", [
    [1e5, float("nan"), 0.0], [1e5, float("inf"), 0.0], [1e5, 0.0], 1e5, [[1e5, 0.0, 0.0, 1.0]],
    ["a", "b", "c"],
])
def test_bad_pressures_raise_naming_p(p):
    mech = Mechanics(3, 0.01)
    for method in (mech.joint_angles, mech.absolute_angles, mech.tip_pose, mech.chain_points):
        with pytest.raises(ParameterError, match=r"\bp\b"):
            method(p)


def test_other_bad_inputs():
    mech = Mechanics(3, 0.01, higher_order=(1e-12, 1e-18))
    with pytest.raises(ParameterError, match="p_uniform"):
        mech.steady_tip(float("nan"))
    with pytest.raises(ParameterError, match="too large"):
        mech.joint_angles([1e200, 0.0, 0.0])
    with pytest.raises(ParameterError, match="pressure"):
        d_tip(lambda x: np.full_like(x, np.nan), 1e-5)
    with pytest.raises(ParameterError, match="pressure"):
        d_tip([1e5], 1e-5)
    with pytest.raises(ParameterError, match="total_compliance"):
        d_tip([1e5, 0.0], float("nan"))
    with pytest.raises(ParameterError, match="deg_per_bar"):
        compliance_from_deg_per_bar(float("inf"))


def test_mechanics_chain_and_video_do_not_import_the_fluid_layer():
    import subprocess
    import sys

    code = ("import sys, pneugym.mechanics, pneugym.chain, pneugym.video; "
            "bad = [m for m in sys.modules if m.startswith('pneugym.fluid')]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
