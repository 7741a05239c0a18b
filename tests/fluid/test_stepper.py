"""The stepper's contract: conservation, batching, backends, boundary conditions, errors."""

import numpy as np
import pytest

from pneugym.errors import ParameterError
from pneugym.fluid import BladderActuator, FluidStepper, Gas, SegmentedChannel
from pneugym.fluid import scheme as sc
from pneugym.fluid.geometry import Grid
from pneugym.fluid.laws import CellLaws, UserLaws, shell_area, shell_permeability

ACT = BladderActuator()


def _valve_schedule(stepper, n=40, dt=0.05, seed=0):
    """Random valve states every control step: supply, hold, vent, held pressure."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        state = rng.integers(4)
        if state == 0:
            stepper.set_inlet("valve", 1e5)
        elif state == 1:
            stepper.set_inlet("sealed")
        elif state == 2:
            stepper.set_inlet("valve", 0.0)
        else:
            stepper.set_inlet("pressure", rng.uniform(0, 2e5))
        stepper.advance(dt)


@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_mass_minus_inflow_is_constant(model):
    """Discrete conservation of Eq. 11: mass - cumulative inflow constant to 1e-10 relative,
    through valve switching, venting, sealing and an open far end."""
    s = FluidStepper(ACT.grid(model), rtol=1e-4)
    s.set_outlet("pressure", 2e4)
    _valve_schedule(s)
    assert abs(s.mass_balance_error()[0]) < 1e-10
    assert s.work()["steps"] > 40


@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_pressures_hold_the_carried_gas(model):
    """The gas per cell is the state (Eq. 11 in mass form); the pressures solve m(p) = gas
    to Newton's tolerance, a fraction NEWTON_KAPPA of the step tolerance, which does not
    grow with the steps."""
    s = FluidStepper(ACT.grid(model), rtol=1e-4)
    s.set_outlet("pressure", 2e4)
    _valve_schedule(s)
    g = s.grids[0]
    assert s.mass()[0] == pytest.approx(g.gas_content(s.p[0], s.p_atm[0]), rel=1e-6)
    assert s.gas_consistency_error()[0] <= 2 * sc.NEWTON_KAPPA * 1e-4 * 2e5


def test_pressure_state_is_read_only():
    """p is derived from the carried gas; writing it would desynchronise the two."""
    s = FluidStepper(ACT.grid("resolved"))
    with pytest.raises(ValueError, match="read-only"):
        s.p[0, 0] = 1.0


def test_sealed_channel_keeps_its_gas():
    """A sealed channel redistributes its gas but holds the amount (no inflow)."""
    s = FluidStepper(ACT.grid("resolved"), rtol=1e-4)
    s.set_inlet("pressure", 1e5)
    s.advance(0.3)
    m = s.mass()[0]
    q = s.inflow[0]
    s.set_inlet("sealed")
    s.advance(2.0)
    assert s.inflow[0] == pytest.approx(q, rel=1e-14)
    assert s.mass()[0] == pytest.approx(m, rel=1e-12)
    p = s.probe_pressure()[0]
    assert p.max() - p.min() < 0.3 * (p.max() + 1)  # it evens out


def test_batch_equals_one_by_one():
    """B channels with different geometry, gas, tolerance and boundaries in one call equal
    the same channels run alone (to 1e-12)."""
    acts = [BladderActuator(), BladderActuator(youngs=5e6), BladderActuator(r_channel=70e-6)]
    gases = [Gas(), Gas(viscosity=30e-6), Gas(p_atm=0.5e5)]
    grids = [a.grid("resolved") for a in acts]
    batch = FluidStepper(grids, gases, rtol=1e-4)
    singles = [FluidStepper(g, gs, rtol=1e-4) for g, gs in zip(grids, gases)]
    inlets = [("pressure", 1e5), ("valve", 2e5), ("pressure", 5e4)]
    for k, (kind, pr) in enumerate(inlets):
        batch.set_inlet(kind, pr, channels=[k])
        singles[k].set_inlet(kind, pr)
    batch.set_outlet("pressure", 1e4, channels=[2])
    singles[2].set_outlet("pressure", 1e4)
    for _ in range(5):
        batch.advance(0.1)
        for s in singles:
            s.advance(0.1)
    one = np.vstack([s.p for s in singles])
    assert np.abs(batch.p - one).max() <= 1e-12 * 1e5
    assert np.allclose(batch.inflow, [s.inflow[0] for s in singles], rtol=1e-12, atol=0)


def test_kernel_single_tube_permeability_equals_the_mixture_formula():
    """Eq. 16, K = (pi/8) r(p)^4 = (1 + T p)^4 / R: the kernel's one-tube and two-tube
    shortcuts against its general harmonic mixture 1 / sum_j R_j (1 + T_j p)^-4 (padded
    with an empty tube)."""
    from pneugym.fluid._kernel import _perm

    laws = ACT.grid("resolved").laws
    R1, T1 = laws.res_coef[:1], laws.res_comp[:1]
    R2, T2 = np.pad(R1, ((0, 0), (0, 1))), np.pad(T1, ((0, 0), (0, 1)))
    for p in (-4e4, 0.0, 1e5, 1e6):
        k1, dk1 = _perm(R1, T1, 0, p)
        k2, dk2 = _perm(R2, T2, 0, p)
        assert k1 == pytest.approx(k2, rel=1e-14) and dk1 == pytest.approx(dk2, rel=1e-14)
        k_law, _ = laws.take(np.array([0])).permeability(np.array([p]))
        assert k1 == pytest.approx(k_law[0], rel=1e-12)  # the numpy law the reference uses
    # the long-wave laws: two tubes, K = u0^4 u1^4 / (R0 u1^4 + R1 u0^4) and its derivative
    lw = ACT.grid("longwave").laws
    R2, T2 = lw.res_coef[:1], lw.res_comp[:1]
    R3, T3 = np.pad(R2, ((0, 0), (0, 1))), np.pad(T2, ((0, 0), (0, 1)))  # the general loop
    for p in (-4e4, 0.0, 1e5, 1e6):
        k2, dk2 = _perm(R2, T2, 0, p)
        k3, dk3 = _perm(R3, T3, 0, p)
        assert k2 == pytest.approx(k3, rel=1e-13) and dk2 == pytest.approx(dk3, rel=1e-12)



def _quadrature_face_fluxes(laws, h, p, p_in, p_out, pa, mu):
    """Eq. 17 Kirchhoff fluxes of the interior faces and both ends by the 3-point rule, and
    their derivatives by differentiating the rule (numpy, independent of the kernel)."""
    x, w = np.asarray(sc.GL_X), np.asarray(sc.GL_W)
    pl = np.r_[p_in, p[:-1], p[-1]]
    pr = np.r_[p[0], p[1:], p_out]
    dist = np.r_[0.5 * h[0], 0.5 * (h[:-1] + h[1:]), 0.5 * h[-1]]
    cell = np.r_[0, np.arange(len(p) - 1), len(p) - 1]  # the law of each face
    face_laws = laws.take(cell)
    q = pr[:, None] + (pl - pr)[:, None] * x[None, :]
    k, dk = face_laws.permeability(q)
    g, dg = k * (q + pa), dk * (q + pa) + k
    c = 1.0 / (mu * dist)
    dp = pl - pr
    return (dp * (g @ w) * c, ((g @ w) + dp * ((dg * x) @ w)) * c,
            (-(g @ w) + dp * ((dg * (1 - x)) @ w)) * c)


@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_kernel_fluxes_equal_the_quadrature_fluxes(model):
    """Eq. 17 Kirchhoff fluxes against the 3-point rule and its differentiated weights
    (numpy). One tube: the kernel's value-only rule with the end-point derivatives g(p_l),
    -g(p_r) -- the integrand is a degree-5 polynomial, so the rule is exact and they are
    its derivatives; the long-wave mixtures (rational K, one-division closed form for two
    tubes) use the rule's own derivatives (Fig. 4 grid, a filling profile, the inlet held
    at 1 bar and the far end at 0.3 bar)."""
    from pneugym.fluid import _kernel as K

    grid = ACT.grid(model)
    st = FluidStepper(grid, rtol=1e-4, backend="numba")
    h, A, S, R, T, same = st._h[0], st._A[0], st._S[0], st._R[0], st._T[0], st._same[0]
    m = grid.n_cells
    # a filling profile: 1 bar at the inlet face, decaying along the channel, with noise
    x = np.linspace(0.0, 1.0, m)
    p = 9e4 * np.exp(-3.0 * x) + 2e3 * np.random.default_rng(0).standard_normal(m)
    f, dfa, dfb, gross, gc = (np.zeros(m) for _ in range(5))
    f_in, df_in, f_out, df_out = K._fluxes(p, h, A, S, R, T, same, 1e5, 18.5e-6, sc.BC_PRESSURE,
                                           1e5, 0.0, sc.BC_PRESSURE, 3e4, f, dfa, dfb, gross, gc, True)
    flux, d_left, d_right = _quadrature_face_fluxes(grid.laws, grid.widths, p, 1e5, 3e4, 1e5, 18.5e-6)
    kirchhoff = np.flatnonzero(np.r_[True, same[: m - 1], True])  # faces 0..m (0: inlet)
    faces = f_in - np.r_[0.0, np.cumsum(f)]  # F_{k+1/2} from the cells' net inflows
    assert faces[-1] == pytest.approx(f_out, rel=1e-9)
    assert np.allclose(faces[kirchhoff], flux[kirchhoff], rtol=1e-9, atol=0)
    d_left_got = np.r_[np.nan, dfa[: m - 1], df_out]   # dF / d(left cell), face by face
    d_right_got = np.r_[df_in, dfb[: m - 1], np.nan]  # dF / d(right cell)
    rtol = 1e-12
    for i in kirchhoff:
        if i > 0:
            assert d_left_got[i] == pytest.approx(d_left[i], rel=rtol), i
        if i < m:
            assert d_right_got[i] == pytest.approx(d_right[i], rel=rtol), i


@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_kernel_agrees_with_reference(model):
    """The compiled kernel and the numpy reference run the same scheme: same step sequence
    (work counters) and the same pressures to 1e-9 relative. A stale numba cache of the
    scheme constants (see scheme.py) fails here."""
    runs = {}
    for backend in ("numba", "reference"):
        s = FluidStepper(ACT.grid(model), rtol=1e-4, backend=backend)
        s.set_outlet("pressure", 1e4)
        _valve_schedule(s, n=10, dt=0.1, seed=3)
        runs[backend] = s
    a, b = runs["numba"], runs["reference"]
    assert a.work() == b.work()
    assert np.abs(a.p - b.p).max() < 1e-9 * 1e5
    assert a.inflow[0] == pytest.approx(b.inflow[0], rel=1e-9)


def test_user_laws_equal_thin_shell_laws():
    """User-supplied a(x,p), K(x,p) (Eq. 11) written as the thin-shell Eq. 13/16 give the
    same solution as the built-in laws (reference backend; derivatives by differences)."""
    r, w, E = 50e-6, 5e-6, 10e6
    ch = SegmentedChannel.uniform(0.02, r, w, E, cells=20)
    g = ch.grid()
    user = UserLaws(g.centres, lambda x, p: shell_area(p, r, w, E),
                    lambda x, p: shell_permeability(p, r, w, E), collapse=-E * w / r)
    gu = Grid(g.widths, user, np.zeros(g.n_cells - 1, bool))
    gi = Grid(g.widths, g.laws, np.zeros(g.n_cells - 1, bool))  # same face formula as the user grid
    out = []
    for grid in (gu, gi):
        s = FluidStepper(grid, rtol=1e-5, backend="reference")
        s.set_inlet("pressure", 1e5)
        s.advance(0.1)
        out.append(s.p[0].copy())
    assert np.abs(out[0] - out[1]).max() < 1e-5 * 1e5
    assert out[0][-1] > 1e3  # the gas has travelled down the tube


def test_thin_shell_laws_eq13_eq16():
    """Eq. 12/13/16: r(p) = r(1 + p r/(E w)); a = pi r(p)^2; K = (pi/8) r(p)^4."""
    r, w, E, p = 1e-3, 5e-6, 10e6, 1e5
    rp = r * (1 + p * r / (E * w))
    assert rp == pytest.approx(3 * r)  # docs/model.md C4: the Fig. 4 bladders triple at 1 bar
    laws = CellLaws.single_tube(r, w, E)
    a, da = laws.area(np.array([p]))
    k, dk = laws.permeability(np.array([p]))
    assert a[0] == pytest.approx(np.pi * rp**2)
    assert k[0] == pytest.approx(np.pi / 8 * rp**4)
    eps = 1.0
    def central(law):
        return (law(np.array([p + eps]))[0][0] - law(np.array([p - eps]))[0][0]) / (2 * eps)

    assert da[0] == pytest.approx(central(laws.area), rel=1e-6)
    assert dk[0] == pytest.approx(central(laws.permeability), rel=1e-6)


def test_longwave_averages_eq22_eq23():
    """Eq. 22 (volume-averaged area) and Eq. 23 (resistance-averaged permeability)."""
    act = BladderActuator(channel_fraction=0.3)
    laws = act.longwave_laws(1)
    p = 4e4
    a1 = shell_area(p, act.r_channel, act.w_channel, act.youngs)
    a2 = shell_area(p, act.r_bladder, act.w_bladder, act.youngs)
    k1 = shell_permeability(p, act.r_channel, act.w_channel, act.youngs)
    k2 = shell_permeability(p, act.r_bladder, act.w_bladder, act.youngs)
    l1, l2 = act.channel_length, act.bladder_length
    a, _ = laws.area(np.array([p]))
    k, _ = laws.permeability(np.array([p]))
    assert a[0] == pytest.approx((a1 * l1 + a2 * l2) / act.cell_length, rel=1e-13)
    assert k[0] == pytest.approx(k1 * k2 * act.cell_length / (l2 * k1 + l1 * k2), rel=1e-13)
    dom = act.longwave_laws(1, "dominant")  # Eq. 25: bladder volume, channel resistance
    assert dom.area(np.array([p]))[0][0] == pytest.approx(a2 * l2 / act.cell_length, rel=1e-13)
    assert dom.permeability(np.array([p]))[0][0] == pytest.approx(k1 * act.cell_length / l1, rel=1e-13)
    # ... and it is the limit of the full averages when the bladders dwarf the channels
    assert a[0] == pytest.approx(dom.area(np.array([p]))[0][0], rel=1e-2)
    assert k[0] == pytest.approx(dom.permeability(np.array([p]))[0][0], rel=1e-2)


def test_valve_vents_and_fills():
    """A valve to atmosphere empties the channel toward 0 gauge; to a supply, fills it."""
    s = FluidStepper(ACT.grid("longwave"), rtol=1e-4)
    s.set_inlet("valve", 1e5)
    s.advance(20.0)
    assert s.probe_pressure()[0].min() > 0.95e5
    s.set_inlet("valve", 0.0)
    s.advance(20.0)
    assert s.probe_pressure()[0].max() < 0.05e5
    # discrete maximum principle: never below the lowest boundary value by more than the
    # documented slack (max_principle_slack * atol, atol = rtol * 1 bar here)
    assert s.p.min() >= -1e-4 * 1e5
    assert s.max_principle_overshoot[0] <= 1e-4 * 1e5


def test_gas_at_rest_is_not_solved():
    """No solve while the gas is at rest and the inlet agrees (work counters stay zero)."""
    s = FluidStepper(ACT.grid("resolved"))
    s.set_inlet("pressure", 0.0)
    s.advance(1.0)
    assert s.work()["steps"] == 0
    s.set_inlet("pressure", 1e3)
    s.advance(0.05)
    assert s.work()["steps"] > 0


def test_inlet_ramp_reaches_its_end_value():
    s = FluidStepper(ACT.grid("longwave"))
    s.set_inlet("pressure", 0.0)
    s.advance(0.2, inlet_pressure_end=5e4)
    assert s.inlet_pressure()[0] == 5e4
    assert 0 < s.probe_pressure()[0][0] < 5e4


@pytest.mark.parametrize("kwargs,name", [
    (dict(r_channel=-1e-6), "channel radius"),
    (dict(w_bladder=0.0), "bladder wall thickness"),
    (dict(youngs=float("nan")), "Young's modulus"),
    (dict(length=0.0), "length"),
    (dict(n_bladders=0), "n_bladders"),
    (dict(channel_fraction=1.0), "channel_fraction"),
])
def test_bad_geometry_is_rejected(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        BladderActuator(**kwargs)


def test_bad_gas_and_settings_are_rejected():
    with pytest.raises(ParameterError, match="viscosity"):
        Gas(viscosity=0.0)
    with pytest.raises(ParameterError, match="p_atm"):
        Gas(p_atm=-1.0)
    with pytest.raises(ParameterError, match="model"):
        ACT.grid("euler")
    with pytest.raises(ParameterError, match="rtol"):
        FluidStepper(ACT.grid(), rtol=0.0)
    s = FluidStepper(ACT.grid())
    with pytest.raises(ParameterError, match="dt"):
        s.advance(-1.0)
    with pytest.raises(ParameterError, match="dt"):
        s.advance(float("nan"))
    with pytest.raises(ParameterError, match="inlet kind"):
        s.set_inlet("open")
    with pytest.raises(ParameterError, match="inlet pressure"):
        s.set_inlet("pressure", float("inf"))


def test_suction_past_collapse_is_a_clear_error():
    """docs/model.md C9: the Fig. 4 bladders collapse at -E w / r = -0.5 bar gauge; any boundary
    pressure at or below that (or below -p_atm) is refused with the limit in the message."""
    s = FluidStepper(ACT.grid())
    assert ACT.collapse_pressure() == pytest.approx(-0.5e5)
    with pytest.raises(ParameterError, match="collapse"):
        s.set_inlet("pressure", -0.5e5)
    with pytest.raises(ParameterError, match="collapse"):
        s.set_inlet("valve", -0.6e5)
    s.set_inlet("pressure", -0.45e5)  # just above the limit is allowed and stays above it
    s.advance(2.0)
    assert s.p.min() > -0.5e5
    hard = FluidStepper(BladderActuator(youngs=1e9).grid())  # stiff walls: -p_atm binds first
    with pytest.raises(ParameterError, match="absolute pressure"):
        hard.set_inlet("pressure", -1.2e5)


@pytest.mark.parametrize("backend, parallel", [("numba", False), ("numba", True), ("reference", False)])
def test_a_failed_call_leaves_every_channel_as_it_was(backend, parallel):
    """advance() is atomic over the batch: if one channel fails (SolverError), all channels,
    the clock, the inflow and the integrator memory stay as before the call, so no mass
    balance breaks and the next call is the one that would have followed. (A real failure:
    a 1000 bar step into one of the Fig. 4 actuators, Pi_E = 5e-4.)"""
    from pneugym.errors import SolverError

    s = FluidStepper([ACT.grid("resolved")] * 2, rtol=1e-3, backend=backend, parallel=parallel)
    s.set_inlet("pressure", 1e5)
    s.advance(0.2)
    before = (s.p.copy(), s.t, s.inflow.copy(), s._state.copy(), s._cell_gas.copy())
    s.set_inlet("pressure", [5e4, 1e8])
    with pytest.raises(SolverError, match="channel 1"):
        s.advance(0.05)
    np.testing.assert_array_equal(s.p, before[0])
    assert s.t == before[1]
    np.testing.assert_array_equal(s.inflow, before[2])
    np.testing.assert_array_equal(s._state, before[3])
    np.testing.assert_array_equal(s._cell_gas, before[4])
    assert np.all(np.abs(s.mass_balance_error()) < 1e-10)
    s.set_inlet("pressure", 5e4)
    s.advance(0.2)  # and it carries on from there
    assert np.all(np.abs(s.mass_balance_error()) < 1e-10)
    assert s.t == pytest.approx(0.4)


def test_channel_selection_is_checked():
    s = FluidStepper([ACT.grid("longwave")] * 2)
    with pytest.raises(ParameterError, match="channels"):
        s.set_inlet("pressure", 1e5, channels=[2])
    with pytest.raises(ParameterError, match="channels"):
        s.set_inlet("pressure", 1e5, channels=[True])
    s.set_inlet("pressure", 1e5, channels=np.array([False, True]))
    assert list(s.inlet_pressure()) == [0.0, 1e5]


def test_parallel_batch_equals_serial_batch():
    """Channels spread over cores (numba prange) give the serial kernel's results exactly."""
    grids = [BladderActuator(youngs=e).grid("resolved") for e in (5e6, 10e6, 20e6, 40e6, 10e6)]
    runs = []
    for parallel in (True, False):
        s = FluidStepper(grids, rtol=1e-3, parallel=parallel)
        _valve_schedule(s, n=15, seed=5)
        runs.append(s)
    assert runs[0].parallel and not runs[1].parallel
    np.testing.assert_array_equal(runs[0].p, runs[1].p)
    np.testing.assert_array_equal(runs[0].inflow, runs[1].inflow)
    assert runs[0].work() == runs[1].work()


def test_stage_one_predictor_is_exact_for_quadratics():
    """scheme.predictor_weights: mode 2 reproduces any quadratic in time through the last
    step's start (-h), stage-1 point (-(1 - G) h) and end (0) at t = c; mode 1 (the first
    step after a boundary jump) is the line through start and end; mode 0 (no step yet)."""
    h, c = 3e-3, sc.GAMMA * 5e-3
    q = lambda t: 2.0 - 7.0 * t + 40.0 * t * t  # noqa: E731
    mode, l0, l1, l2 = sc.predictor_weights(3, True, h, c)
    assert mode == 2
    assert l0 * q(-h) + l1 * q(-sc.B1 * h) + l2 * q(0.0) == pytest.approx(q(c), rel=1e-12)
    assert l0 + l1 + l2 == pytest.approx(1.0, rel=1e-12)
    mode, _, _, l2 = sc.predictor_weights(1, True, h, c)
    line = lambda t: 2.0 - 7.0 * t  # noqa: E731
    assert mode == 1 and line(0.0) + l2 * (line(0.0) - line(-h)) == pytest.approx(line(c), rel=1e-12)
    assert sc.predictor_weights(1, False, h, c)[0] == 2
    assert sc.predictor_weights(0, False, h, c)[0] == 0


def test_end_pressure_is_the_last_cell_or_the_held_outlet():
    """end_pressure(): the far-end cell's pressure where the end is sealed, the held outlet
    pressure where it is held (per channel)."""
    s = FluidStepper([ACT.grid("longwave")] * 2, rtol=1e-4)
    s.set_inlet("pressure", 5e4)
    s.advance(0.3)
    np.testing.assert_array_equal(s.end_pressure(), s.p[:, -1])
    s.set_outlet("pressure", 2e4, channels=[1])
    end = s.end_pressure()
    assert end[0] == s.p[0, -1] and end[1] == 2e4


@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_compiled_probe_equals_numpy_probe(model):
    """Grid.probe_into (the envs' compiled read-out) and Grid.probe (numpy) interpolate the
    bladder-centre pressures with the same arithmetic: equal to the last bit."""
    g = ACT.grid(model)
    p = np.random.default_rng(0).uniform(0.0, 1e5, size=(3, g.n_cells))
    out = np.empty((3, g.probe_left.size))
    np.testing.assert_array_equal(g.probe_into(p, out), g.probe(p))


def test_a_copy_advances_as_the_original_and_keeps_its_own_views():
    """FluidStepper.copy: the copy's compensated gas terms and resume records are views into
    its own memory (a field-by-field copy left them pointing at stale arrays, so mass() and
    mass_balance_error() of a copy read old values)."""
    import copy

    st = FluidStepper([BladderActuator().grid()] * 2)
    st.set_inlet("valve", 1e5)
    st.advance(0.05)
    twin = st.copy()
    assert copy.deepcopy(st)._buf is not st._buf
    assert np.shares_memory(twin._cell_lo, twin._buf) and not np.shares_memory(twin._buf, st._buf)
    assert np.shares_memory(twin._resume, twin._aux)
    for s in (st, twin):
        s.set_inlet("pressure", 7e4)
        s.advance(0.2)
    assert np.array_equal(twin.p, st.p) and np.array_equal(twin.mass(), st.mass())
    assert np.array_equal(twin.mass_balance_error(), st.mass_balance_error())


@pytest.mark.parametrize("change, words", [
    (lambda st: st._p.__setitem__((0, 1), np.nan), "stepper p[0, 1] must be finite"),
    (lambda st: st._p.__setitem__((0, 1), -2e5), "stepper p[0, 1] must be finite and >"),
    (lambda st: st._cell_gas.__setitem__((0, 1), 1.0), "cell gas does not match its pressures"),
    (lambda st: setattr(st, "t", float("inf")), "stepper t must be finite"),
    (lambda st: st.counters.__setitem__((0, 0), -1), "stepper counters[0, 0] must be an integer"),
    (lambda st: st._state.__setitem__((0, sc.ST_INFLOW), np.nan), "stepper state[0, 1] must be finite"),
])
def test_check_state_refuses_a_state_the_stepper_cannot_reach(change, words):
    """check_state passes a stepper after steps and names the field of one changed by hand
    (non-finite, below the floor, gas off its pressures, a negative counter)."""
    st = FluidStepper(ACT.grid("resolved"))
    st.set_inlet("pressure", 1e5)
    st.advance(0.01)
    assert st.check_state() is st
    change(st)
    with pytest.raises(ParameterError) as err:
        st.check_state()
    assert words in str(err.value)
