"""Stage tests: the compiled kernel against the readable reference, one stage at a time
(in the style of MJX's forward_test.py): the face fluxes of every face kind, the Newton
matrix and the error estimate, on the same states. A whole-run agreement
(test_stepper.py::test_kernel_agrees_with_reference) says that they agree; these say where
they would not."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_banded

from pneugym.fluid import BladderActuator, FluidStepper
from pneugym.fluid import _kernel as K
from pneugym.fluid import _reference as ref
from pneugym.fluid import scheme as sc

PA, MU = 1e5, 18.5e-6
ACT = BladderActuator()


def _parts(model):
    """(grid, kernel laws row, reference channel, a filling profile with noise)."""
    grid = ACT.grid(model)
    st = FluidStepper(grid, backend="numba")
    ch = (st._h[0], st._A[0], st._S[0], st._R[0], st._T[0], st._same[0])
    m = grid.n_cells
    p = 9e4 * np.exp(-3.0 * np.linspace(0.0, 1.0, m)) + 2e3 * np.random.default_rng(0).standard_normal(m)
    return grid, ch, ref._Channel(grid.widths, grid.laws, grid.same_law, PA, MU), p


def _kernel_fluxes(ch, p, bc):
    m = p.size
    f, dfa, dfb, gross, gc = (np.zeros(m) for _ in range(5))
    f_in, df_in, f_out, df_out = K._fluxes(p, *ch, PA, MU, bc.in_kind, bc.p_in, bc.g_in, bc.out_kind,
                                           bc.p_out, f, dfa, dfb, gross, gc, True)
    return f, f_in, f_out, (dfa[: m - 1], dfb[: m - 1], df_in, df_out), gross


BOUNDARIES = {  # inlet kind, its pressure and conductance; far-end kind and pressure
    "held_inlet_sealed_end": ref._BC(sc.BC_PRESSURE, 1e5, 0.0, sc.BC_SEALED, 0.0),
    "valve_inlet_held_end": ref._BC(sc.BC_VALVE, 1.5e5, 2e-13, sc.BC_PRESSURE, 3e4),
    "sealed_inlet_held_end": ref._BC(sc.BC_SEALED, 0.0, 0.0, sc.BC_PRESSURE, -2e4),
}


@pytest.mark.parametrize("model", ["resolved", "longwave"])
@pytest.mark.parametrize("boundary", sorted(BOUNDARIES))
def test_face_fluxes_and_derivatives_of_every_face_kind(model, boundary):
    """Same-law faces (3-point Kirchhoff rule), law jumps (harmonic half-cell conductances;
    the resolved grid's channel-bladder faces), the valve, a sealed and a held boundary:
    the net cell inflows, boundary fluxes, face derivatives and gross fluxes agree."""
    grid, ch, rch, p = _parts(model)
    bc = BOUNDARIES[boundary]
    got = _kernel_fluxes(ch, p, bc)
    want = rch.fluxes(p, bc)
    same = grid.same_law
    if model == "resolved":
        assert same.any() and not same.all()  # both face kinds present
    scale = np.abs(want[4]).max()
    assert np.allclose(got[0], want[0], rtol=0, atol=1e-12 * scale)  # net inflow per cell
    assert got[1] == pytest.approx(want[1], rel=1e-12, abs=1e-300)   # F_in
    assert got[2] == pytest.approx(want[2], rel=1e-12, abs=1e-300)   # F_out
    for name, mask in (("same-law", same), ("law jump", ~same)):
        for k in (0, 1):  # dF/d(left cell), dF/d(right cell)
            g, w = got[3][k][mask], want[3][k][mask]
            assert np.allclose(g, w, rtol=1e-11, atol=0), (name, k)
    for k in (2, 3):  # the boundary derivatives (0 for a sealed end)
        assert got[3][k] == pytest.approx(want[3][k], rel=1e-11, abs=1e-300), k
    if bc.in_kind == sc.BC_SEALED:
        assert got[1] == 0.0 and got[3][2] == 0.0
    assert np.allclose(got[4], want[4], rtol=1e-12, atol=0)


@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_newton_matrix(model):
    """The kernel's tridiagonal dm/dp - c df/dp equals the reference's banded one."""
    _, ch, rch, p = _parts(model)
    bc = BOUNDARIES["valve_inlet_held_end"]
    f, f_in, f_out, jac, gross = _kernel_fluxes(ch, p, bc)
    _, dm = rch.mass(p)
    c = sc.GAMMA * 1e-3
    m = p.size
    lo, di, up = np.zeros(m), np.zeros(m), np.zeros(m)
    dfa, dfb = np.zeros(m), np.zeros(m)
    dfa[: m - 1], dfb[: m - 1] = jac[0], jac[1]
    K._newton_matrix(dm, dfa, dfb, jac[2], jac[3], c, lo, di, up)
    ab = rch.newton_matrix(dm, c, rch.fluxes(p, bc)[3])
    assert np.allclose(di, ab[1], rtol=1e-12, atol=0)
    assert np.allclose(up[:-1], ab[0, 1:], rtol=1e-11, atol=0) and up[-1] == 0.0
    assert np.allclose(lo[1:], ab[2, :-1], rtol=1e-11, atol=0) and lo[0] == 0.0
    # and the kernel's Thomas solve is the banded solve
    rhs = np.random.default_rng(1).standard_normal(m)
    x, cp, dq = np.zeros(m), np.zeros(m), np.zeros(m)
    K._thomas(lo, di, up, rhs, x, cp, dq)
    assert np.allclose(x, solve_banded((1, 1), ab, rhs), rtol=1e-9, atol=1e-12 * np.abs(x).max())


@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_error_estimate(model):
    """The kernel's filtered, capacity-weighted error estimate equals the reference's."""
    _, ch, rch, p = _parts(model)
    bc = BOUNDARIES["held_inlet_sealed_end"]
    c, h = sc.GAMMA * 1e-3, 1e-3
    m = p.size
    f_1 = rch.fluxes(p, bc)[0]
    p_2 = p + 50.0 * np.sin(np.arange(m))
    f_2, _, _, jac, _ = rch.fluxes(p_2, bc)
    _, dm = rch.mass(p_2)
    ab = rch.newton_matrix(dm, c, jac)
    lo, di, up = np.r_[0.0, ab[2, :-1]], ab[1].copy(), np.r_[ab[0, 1:], 0.0]
    rhs, est, cp, dq = (np.zeros(m) for _ in range(4))
    atol, rtol = 90.0, 1e-3
    got = K._error_estimate(f_1, f_2, p_2, dm, h, atol, rtol, lo, di, up, rhs, est, cp, dq)
    want = ref.error_estimate(ab, f_1, f_2, p_2, dm, h, atol, rtol)
    assert got > 0.0 and got == pytest.approx(want, rel=1e-9)


def test_shared_controller_decisions():
    """The step controller's decisions (scheme.py, used by both paths) at their edges."""
    assert sc.accepted_step_factor(0.0) == sc.FAC_MAX
    assert sc.accepted_step_factor(1.0) == pytest.approx(sc.SAFETY)
    assert sc.accepted_step_factor(1e-6) == sc.FAC_MAX and sc.accepted_step_factor(1e3) == sc.FAC_MIN
    assert sc.rejected_step_factor(4.0) == pytest.approx(sc.SAFETY / 2.0)
    assert sc.rejected_step_factor(np.inf) == sc.FAC_MIN and sc.rejected_step_factor(np.nan) == sc.FAC_MIN
    assert sc.newton_verdict(0, 0.5, 0.0) == sc.NEWTON_GO_ON     # at least one correction
    assert sc.newton_verdict(1, 0.5, 3.0) == sc.NEWTON_CONVERGED
    assert sc.newton_verdict(2, 4.0, 3.0) == sc.NEWTON_FAILED    # stopped shrinking
    assert sc.newton_verdict(sc.NEWTON_MAX_ITER, 2.0, 3.0) == sc.NEWTON_FAILED
    assert sc.newton_contraction(0, 8.0, 0.0, 0.1, 2.0) == pytest.approx(0.4)  # scaled up
    assert sc.newton_contraction(2, 1.0, 4.0, 0.1, 2.0) == 0.25
    assert sc.linear_accept(0.1, False, 5.0) and not sc.linear_accept(0.1, True, 5.0)
    assert not sc.linear_accept(0.0, False, 5.0)
    assert sc.inlet_jump(True, 0.0, 0.0, 0, 1e4, 3e4, 0.0) == 2e4      # same kind: from the setting
    assert sc.inlet_jump(True, 0.0, 1.0, 0, 1e4, 3e4, 5e3) == 2.5e4    # new kind: from the cell
    assert sc.inlet_jump(True, 1e-3, 0.0, 0, 1e4, 3e4, 0.0) == 0.0     # fixed steps
    k = sc.jump_constant(1e-4, 5.0, 1e4, 1.0)
    assert sc.jump_limited_step(1.0, 1e4, 1.0, k) == pytest.approx(2e-4)
    assert sc.jump_limited_step(1.0, 0.5, 1.0, k) == 1.0                # no jump
