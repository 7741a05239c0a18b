"""The compiled network kernel (pneugym.network._kernel, BatchedNetworkStepper): each test
names the equation or law it checks."""

import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from pneugym.errors import ParameterError, SolverError
from pneugym.fluid import BladderActuator, FluidStepper
from pneugym.network import (
    Actuator,
    Atmosphere,
    BatchedNetworkStepper,
    CheckValve,
    LinearValve,
    Network,
    Node,
    Orifice,
    PressureSource,
    Regulator,
    Tank,
    Tube,
    Valve32,
    load_network,
    stepper_boundary,
)
from pneugym.network import _kernel as kn
from pneugym.network.stepper import NetworkStepper


def _orifice_network(c=2e-9, v_manifold=2e-7, p_src=3e5):
    """source -> orifice -> node (V) -> tube -> node (V) -> linear valve -> atmosphere (the
    reference stepper's test network)."""
    net = Network()
    net.add(PressureSource("src", p_src), Node("supply"), Orifice("orifice", C=c, b=0.3),
            Node("manifold", v_manifold), Tube("line", 0.3, 1e-3, 3e-4, 5e7, cells=12), Node("end", 1e-7),
            LinearValve("leak", 2e-13), Node("exhaust"), Atmosphere("atm"))
    net.connect("src.out", "supply").connect("orifice.in", "supply").connect("orifice.out", "manifold")
    net.connect("line.inlet", "manifold").connect("line.far", "end").connect("leak.in", "end")
    net.connect("leak.out", "exhaust").connect("atm.out", "exhaust")
    return net


def _manifold(supply_c=2e-9, set_pa=1e5, n_bladders=3):
    """A regulator, a supply line, a 3/2 valve and a manifold with two actuators (the bench
    network, smaller)."""
    net = Network()
    net.add(Regulator("reg", set_pa, lag_s=0.01, max_flow=100.0), Node("reg_out"), Node("valve_in", 5e-7),
            Node("manifold", 2e-6), Node("exhaust"), Atmosphere("atm"),
            Tube("line", 0.5, 1.25e-3, 7.5e-4, 5e7, cells=10), Valve32("valve", C=supply_c, b=0.3),
            Actuator("a1", BladderActuator(n_bladders=n_bladders)),
            Actuator("a2", BladderActuator(n_bladders=n_bladders)))
    net.connect("reg.out", "reg_out").connect("line.inlet", "reg_out").connect("line.far", "valve_in")
    net.connect("valve.supply", "valve_in").connect("valve.vent", "exhaust").connect("atm.out", "exhaust")
    net.connect("valve.work", "manifold").connect("a1.inlet", "manifold").connect("a2.inlet", "manifold")
    return net


# --- the linear solve -----------------------------------------------------------------------
def _random_system(rng, n_free, n_held, channels, faces, zero_volume):
    """A random well-posed Newton system with the network's sparsity: channels (n cells, inlet
    node, far node or -1), node faces (a, b); diagonally dominant (an M-matrix, as the Newton
    matrix dm/dx - c df/dx of a network is), with some general (non-symmetric) entries."""
    m = sum(n for n, _, _ in channels)
    w = kn._new_work(m, n_free, n_held, len(channels), len(faces))
    top = kn.Topology(np.cumsum([0] + [n for n, _, _ in channels])[:-1].astype(np.int64),
                      np.array([n for n, _, _ in channels], np.int64), np.array([i for _, i, _ in channels], np.int64),
                      np.array([f for _, _, f in channels], np.int64), np.zeros(len(faces), np.int64),
                      np.array([a for a, _ in faces], np.int64), np.array([b for _, b in faces], np.int64),
                      np.zeros(n_held, np.int64), n_free)
    dense = np.zeros((m + n_free, m + n_free))
    lo = 0
    for k, (n, ji, jf) in enumerate(channels):
        s = slice(lo, lo + n)
        w.lo[s] = -rng.uniform(0, 1, n)
        w.up[s] = -rng.uniform(0, 1, n)
        w.lo[lo] = 0.0
        w.up[lo + n - 1] = 0.0
        w.coup[k] = -rng.uniform(0.1, 1, 4)
        if ji >= n_free:
            w.coup[k, [0, 2]] = 0.0
        if not 0 <= jf < n_free:
            w.coup[k, [1, 3]] = 0.0
        w.di[s] = rng.uniform(0.01, 1, n) + np.abs(w.lo[s]) + np.abs(w.up[s])
        w.di[lo] += abs(w.coup[k, 0])
        w.di[lo + n - 1] += abs(w.coup[k, 1])
        for i in range(lo, lo + n):
            dense[i, i] = w.di[i]
            if i > lo:
                dense[i, i - 1] = w.lo[i]
            if i < lo + n - 1:
                dense[i, i + 1] = w.up[i]
        if ji < n_free:
            dense[lo, m + ji] += w.coup[k, 0]
            dense[m + ji, lo] += w.coup[k, 2]
        if 0 <= jf < n_free:
            dense[lo + n - 1, m + jf] += w.coup[k, 1]
            dense[m + jf, lo + n - 1] += w.coup[k, 3]
        lo += n
    G = np.zeros((n_free, n_free))
    for a, b in faces:
        if a < n_free and b < n_free:
            G[a, b] -= rng.uniform(0, 1)
            G[b, a] -= rng.uniform(0, 1)
    col = np.abs(dense[m:, :m]).sum(axis=1)
    G[np.diag_indices(n_free)] = (0.0 if zero_volume else rng.uniform(0.01, 1, n_free)) + np.abs(G).sum(axis=1) \
        + col + rng.uniform(0.01, 0.1, n_free)
    w.G[:] = G
    dense[m:, m:] += G
    return top, w, dense


@pytest.mark.parametrize("seed", range(6))
def test_schur_elimination_equals_a_sparse_direct_solve(seed):
    """Eliminating each channel's tridiagonal block onto the node unknowns (Thomas sweeps
    carrying the end-node columns, a dense node system, back-substitution) solves A x = r
    exactly: it agrees with scipy's sparse LU of the whole matrix to round-off, on random
    well-posed systems with channels joined at either end to free or held nodes, both ends
    on one node, node-to-node faces and zero-volume nodes."""
    rng = np.random.default_rng(seed)
    n_free, n_held = int(rng.integers(0, 5)), 2
    nodes = n_free + n_held
    channels = [(int(rng.integers(1, 9)), int(rng.integers(0, nodes)), int(rng.integers(-1, nodes)))
                for _ in range(int(rng.integers(1, 6)))]
    channels.append((4, 0, 0) if n_free else (3, n_free, -1))  # both ends on one node
    faces = [(int(rng.integers(0, nodes)), int(rng.integers(0, nodes))) for _ in range(3)]
    faces = [(a, b) for a, b in faces if a != b]
    top, w, dense = _random_system(rng, n_free, n_held, channels, faces, zero_volume=seed % 2 == 1)
    rhs = rng.normal(size=dense.shape[0])
    out = np.zeros_like(rhs)
    assert kn.solve(rhs, out, top, w)
    ref = spsolve(sp.csc_matrix(dense), rhs)
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(dense @ out, rhs, rtol=0, atol=1e-12 * np.abs(rhs).max() * np.abs(dense).max())


def _kernel_matrix(st, x, c, t=0.0):
    """The kernel's Newton matrix of copy 0 at x (dense) and its solve for a right side."""
    fopen, mode, _ = st._parts()
    dense = np.zeros((x.size, x.size))
    kn.newton_columns(x, tuple(st._par), tuple(st._top), fopen[0], mode[0], 0, t, c, dense)
    return dense, lambda rhs: _kernel_solve(st, x, c, t, rhs)


def _kernel_solve(st, x, c, t, rhs):
    fopen, mode, _ = st._parts()
    out = np.zeros_like(rhs)
    assert kn.newton_system(x, tuple(st._par), tuple(st._top), fopen[0], mode[0], 0, t, c, rhs, out)
    return out


def test_newton_matrix_is_the_jacobian_of_the_residual():
    """The matrix the Schur solve inverts is dm/dx - c df/dx of the kernel's own fluxes
    (every face: channel inner and end faces on held and free nodes, an orifice, a linear
    valve, a regulator, a 3/2 valve path), against central differences of m(x) - c f(x); and
    the Schur solve equals spsolve of it."""
    net = _manifold()
    net.add(Orifice("bleed", C=1e-9, b=0.4), Node("side", 1e-7), LinearValve("leak", 2e-13))
    net.connect("bleed.in", "valve_in").connect("bleed.out", "side").connect("leak.in", "side")
    net.connect("leak.out", "manifold")
    st = BatchedNetworkStepper(net)
    st.set_position("valve", "supply")
    rng = np.random.default_rng(5)
    x = rng.uniform(1e4, 1.5e5, st.n_unknowns)
    c = 2e-4
    dense, solve_ = _kernel_matrix(st, x, c, t=0.003)
    fopen = st._parts()[0][0]

    def residual(y):
        f = np.zeros(st.n_unknowns + st.layout.n_held)
        kn.copy_fluxes(y, tuple(st._par), tuple(st._top), fopen, 0, 0.003, f, np.zeros((len(st.layout.faces), 3)),
                       np.zeros((len(st.layout.channels), 3)), np.zeros((len(st.layout.channels), 3)))
        mval, dm = np.empty_like(y), np.empty_like(y)
        kn.copy_masses(y, tuple(st._par), tuple(st._top), 0, mval, dm)
        return mval - c * f[:y.size]

    fd = np.empty_like(dense)
    for j in range(x.size):
        d = 1e-3 * (abs(x[j]) + 1e5) * 1e-3
        e = np.zeros_like(x)
        e[j] = d
        fd[:, j] = (residual(x + e) - residual(x - e)) / (2 * d)
    np.testing.assert_allclose(dense, fd, rtol=1e-6, atol=1e-7 * np.abs(dense).max())
    rhs = rng.normal(size=x.size)
    np.testing.assert_allclose(solve_(rhs), spsolve(sp.csc_matrix(dense), rhs), rtol=1e-10)


def test_schur_solve_equals_a_direct_solve_of_the_reference_newton_matrix():
    """At a non-uniform state of a network with a zero-volume node, node volumes, a
    regulator, a 3/2 valve, an orifice and held entries, the kernel's Newton matrix equals
    the reference stepper's (its own sparse assembly of every face), and the Schur solve
    equals spsolve of the reference's matrix to round-off."""
    pytest.importorskip("pneugym.network._assembly", reason="the adaptive reference stepper (branch net)")
    from pneugym.network._assembly import held_pressures

    net = _manifold()
    ref = NetworkStepper(net)
    bat = BatchedNetworkStepper(net)
    ref.set_position("valve", "supply")
    bat.set_position("valve", "supply")
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 2e5, ref.layout.n_unknowns)
    c, t = 1e-4, 0.004
    a_ref = ref._evaluate(x, held_pressures(ref.layout, t), c, ref._interval_parts(ref.positions_at(0.0))).A
    dense, solve_ = _kernel_matrix(bat, x, c, t)
    np.testing.assert_allclose(dense, a_ref.toarray(), rtol=1e-12, atol=1e-13 * np.abs(dense).max())
    rhs = rng.normal(size=x.size)
    np.testing.assert_allclose(solve_(rhs), spsolve(a_ref.tocsc(), rhs), rtol=1e-10)


# --- equal to today's stepper and to the reference ----------------------------------------
@pytest.mark.parametrize("fixed", [1e-3, None])
def test_one_actuator_network_equals_fluidstepper(fixed):
    """Source -> node -> actuator (far end open to a second source) is FluidStepper's pressure
    inlet and pressure outlet: the same face laws, SDIRK2 stages, predictors, Newton tests,
    error estimate and step controller, so (fixed and adaptive steps) the same pressures and
    inflow to round-off (here: bit for bit)."""
    act = Actuator("act", BladderActuator(n_bladders=3), far_end="open")
    net = Network()
    net.add(act, PressureSource("src", 5e4), PressureSource("sink", 1e4), Node("inlet"), Node("far"))
    net.connect("src.out", "inlet").connect("act.inlet", "inlet").connect("sink.out", "far").connect("act.far", "far")
    ns = BatchedNetworkStepper(net, fixed_step=fixed)
    fs = FluidStepper(act.grid(), fixed_step=fixed, rest_tolerance=0.0)
    fs.set_inlet("pressure", pressure=5e4)
    fs.set_outlet("pressure", pressure=1e4)
    for dt in (0.01, 0.0235, 0.05):
        ns.advance(dt)
        fs.advance(dt)
        np.testing.assert_allclose(ns.channel_pressure("act")[0], fs.p[0], rtol=0, atol=1e-12 * 1.5e5)
    assert ns.stats()["steps"] == fs.work()["steps"]
    assert float(ns.source_inflow()[0]) == pytest.approx(float(fs.inflow[0]), rel=1e-12)


@pytest.mark.parametrize("fixed", [5e-4, None])
def test_one_actuator_behind_a_valve_equals_fluidstepper_valve_inlet(fixed):
    """A linear valve into a zero-volume node at the actuator's inlet is FluidStepper's "valve"
    inlet: the valve G (p^2 drop) / (2 mu) in series with the half cell's conductance at the
    first cell's permeability, both linear in p^2 / 2. The junction is settled to round-off
    before each evaluation, so (fixed and adaptive steps) the pressures and inflow agree to
    round-off, the step counts exactly."""
    net = Network.single_actuator(BladderActuator(n_bladders=3), 8e4, LinearValve("v", 3e-12))
    bnd = stepper_boundary(net)
    ns = BatchedNetworkStepper(net, fixed_step=fixed)
    fs = FluidStepper(bnd["channel"].grid(), fixed_step=fixed)
    fs.set_inlet("valve", **bnd["inlet"][1])
    for _ in range(4):
        ns.advance(0.02)
        fs.advance(0.02)
        np.testing.assert_allclose(ns.channel_pressure("actuator")[0], fs.p[0], rtol=0, atol=1e-9 * 1.8e5)
    assert fs.p[0, -1] > 100.0
    assert ns.stats()["steps"] == fs.work()["steps"]
    assert float(ns.source_inflow()[0]) == pytest.approx(float(fs.inflow[0]), rel=1e-9)
    assert abs(ns.mass_balance_error()[0]) < 1e-12


def _with_tanks_and_check_valve():
    """The small manifold with a 6 bar tank bleeding into the manifold through a choked
    orifice, and a check valve from the manifold into a receiver tank."""
    net = _manifold()
    net.add(Tank("tank", 2e-6, 5e5), Node("tank_node"), Orifice("bleed", C=1e-9, b=0.4),
            CheckValve("check", C=1e-9, b=0.3, cracking_pressure_pa=2e3, opening_pa=5e3),
            Tank("receiver", 1e-6), Node("receiver_node"))
    net.connect("tank.out", "tank_node").connect("bleed.in", "tank_node").connect("bleed.out", "manifold")
    net.connect("check.in", "manifold").connect("check.out", "receiver_node").connect("receiver.out", "receiver_node")
    return net


NETWORKS = {"orifice": _orifice_network, "manifold": _manifold, "tanks_check": _with_tanks_and_check_valve,
            "bench": lambda: load_network("models/network_manifold.toml")}


@pytest.mark.parametrize("fixed", [2e-4, None])
@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_agrees_with_the_reference_stepper(name, fixed):
    """Every component the reference NetworkStepper has (channels, nodes with and without
    volume, tanks, sources, the atmosphere, a regulator, linear, ISO 6358 and check valves,
    a 3/2 valve switched supply/hold/vent), fixed and adaptive steps: the kernel gives the
    same pressures and gas to round-off, and the same steps, rejections and Newton
    iterations (the same decisions, transcribed)."""
    pytest.importorskip("pneugym.network._assembly", reason="the adaptive reference stepper (branch net)")
    net = NETWORKS[name]()
    ref = NetworkStepper(net, fixed_step=fixed)
    bat = BatchedNetworkStepper(net, fixed_step=fixed)
    switching = isinstance(net.components.get("valve"), Valve32)
    for pos in ("supply", "hold", "vent", "supply"):
        if switching:
            ref.set_position("valve", pos)
            bat.set_position("valve", pos)
        ref.advance(0.02)
        bat.advance(0.02)
        np.testing.assert_allclose(bat._mem.x[0], ref.x, rtol=0, atol=1e-8 * 1e5)
    for key in ("steps", "rejected", "newton_iterations"):
        assert bat.stats()[key] == ref.stats()[key]
    assert float(bat.total_gas()[0]) == pytest.approx(ref.total_gas(), rel=1e-12)
    for src, q in ref.source_inflows().items():
        assert float(bat.source_inflows()[src][0]) == pytest.approx(q, rel=1e-9, abs=1e-12)
    for valve, q in ref.valve_flows().items():
        assert float(bat.valve_flows()[valve][0]) == pytest.approx(q, rel=1e-7, abs=1e-9)


def test_batch_equals_independent_copies():
    """B networks of one topology with different parameters (valve conductance, regulator set
    pressure) advanced in one call give bit for bit what each gives alone: each copy takes its
    own adaptive steps."""
    nets = [_manifold(supply_c=c, set_pa=p) for c, p in ((2e-9, 1e5), (5e-9, 2e5), (1e-9, 5e4))]
    batch = BatchedNetworkStepper(nets)
    alone = [BatchedNetworkStepper(n) for n in nets]
    for pos in ("supply", "hold", "vent", "supply"):
        batch.set_position("valve", pos)
        batch.advance(0.03)
        for k, s in enumerate(alone):
            s.set_position("valve", pos)
            s.advance(0.03)
            np.testing.assert_array_equal(batch._mem.x[k], s._mem.x[0])
            np.testing.assert_array_equal(batch.source_inflow()[k], s.source_inflow()[0])
    assert len({float(v) for v in batch.node_pressure("manifold")}) == 3


# --- conservation ---------------------------------------------------------------------------
def test_mass_balance_through_switching_choking_check_valve_and_tank():
    """Gas in the network minus the integrated source flows is constant to <= 1e-10 relative
    through 3/2 valve switching (supply, hold, vent), a choked orifice from a 6 bar tank
    running down into the manifold, and a check valve from the manifold into a receiver;
    the check valve never passes gas backwards (its flow >= 0, the receiver never loses gas)
    though the manifold falls below the receiver at every vent."""
    net = _with_tanks_and_check_valve()
    st = BatchedNetworkStepper(net)
    g0 = float(st.total_gas()[0])
    last = -1.0
    below = 0
    for pos in ["supply", "hold", "vent"] * 4:
        st.set_position("valve", pos)
        st.advance(0.025)
        assert abs(st.mass_balance_error()[0]) <= 1e-10
        assert st.valve_flows()["check"][0] >= 0.0
        receiver = float(st.node_pressure("receiver")[0])
        assert receiver >= last - 1e-9 * (last + 1e5)   # (to Newton's tolerance)
        last = receiver
        below += int(st.node_pressure("manifold")[0] < receiver - 1e4)
    assert below >= 3                               # the check valve was reverse-biased
    assert last > 1e4                               # and it did pass gas forward
    assert abs(float(st.source_inflows()["atm"][0])) > 0.1 * g0   # gas left through the vent
    assert st.node_pressure("tank")[0] < 2e5        # the tank ran down
    assert st.gas_consistency_error()[0] < 1e-6


# --- controls, limits, positions ------------------------------------------------------------
def test_a_schedule_equals_setting_the_position_at_the_switch_time():
    """A scheduled switch ends the interval at its time: advancing a scheduled valve over
    the switch gives bit for bit what advancing to the switch, setting the position and
    advancing on gives."""
    sched = _manifold()
    sched.components["valve"] = Valve32("valve", position="supply", schedule=((0.013, "vent"),), C=2e-9, b=0.3)
    act = _manifold()
    a = BatchedNetworkStepper(sched)
    b = BatchedNetworkStepper(act)
    a.advance(0.03)
    b.set_position("valve", "supply")
    b.advance(0.013)
    b.set_position("valve", "vent")
    b.advance(0.03 - 0.013)
    np.testing.assert_allclose(a._mem.x[0], b._mem.x[0], rtol=0, atol=1e-9 * 2e5)
    assert a.positions()["valve"] == ["vent"]
    c = BatchedNetworkStepper(sched)
    c.advance(0.013)                       # ends on the switch: the read-outs see it
    assert c.positions()["valve"] == ["vent"]
    assert c.valve_flows()["valve"][0] < 0  # the manifold venting
    with pytest.raises(ParameterError, match="schedule"):
        a.set_position("valve", "hold")


def test_chunked_calls_and_the_step_cap():
    """A long call returns to Python between chunks and goes on bit for bit as one call; past
    max_steps it raises SolverError and every copy stays as it was (all or none); a fixed
    step that needs more than max_steps is refused up front."""
    net = _orifice_network()
    one = BatchedNetworkStepper(net, batch=2)
    many = BatchedNetworkStepper(net, batch=2)
    many._chunk = 3
    one.advance(0.05)
    many.advance(0.05)
    np.testing.assert_array_equal(one._mem.x, many._mem.x)
    capped = BatchedNetworkStepper(net, max_steps=5)
    x0 = capped._mem.x.copy()
    with pytest.raises(SolverError, match="max_steps"):
        capped.advance(0.05)
    np.testing.assert_array_equal(capped._mem.x, x0)
    assert capped.t == 0.0
    with pytest.raises(ParameterError, match="max_steps"):
        capped.advance(1.0, fixed_step=1e-3)


def test_regulator_delivers_at_most_its_flow_limit():
    """A regulator face q = max_flow tanh(k (p_r - p_out) / max_flow) into a large rigid tank
    far below the set pressure delivers its flow limit: the gas passed over 10 ms is
    max_flow x 10 ms to 1e-6, and it counts as the regulator's source inflow."""
    net = Network()
    net.add(Regulator("reg", 3e5, lag_s=0.0, max_flow=2.0), Node("out"), Orifice("o", C=1e-6, b=0.5),
            Tank("tank", 1.0), Node("t"))
    net.connect("reg.out", "out").connect("o.in", "out").connect("o.out", "t").connect("tank.out", "t")
    st = BatchedNetworkStepper(net, fixed_step=1e-4)
    st.advance(0.01)
    assert st.source_inflows()["reg"][0] == pytest.approx(2.0 * 0.01, rel=1e-6)
    assert abs(st.mass_balance_error()[0]) < 1e-12


def test_bad_batches_and_valve_names_are_refused():
    """Networks of different topology in one batch, set_position on an unknown valve or to an
    unknown position, and a read-out of an unknown channel are ParameterErrors naming it."""
    with pytest.raises(ParameterError, match="topology"):
        BatchedNetworkStepper([_manifold(), _manifold(n_bladders=4)])
    st = BatchedNetworkStepper(_manifold(), batch=2)
    with pytest.raises(ParameterError, match="no switching valve"):
        st.set_position("nope", "vent")
    with pytest.raises(ParameterError, match="position"):
        st.set_position("valve", "open")
    with pytest.raises(ParameterError, match="one position or 2"):
        st.set_position("valve", ["vent"] * 3)
    with pytest.raises(ParameterError, match="no channel"):
        st.channel_pressure("manifold")
    with pytest.raises(ParameterError, match="no bladders"):
        st.bladder_pressures("line")
    with pytest.raises(ParameterError, match="no node"):
        st.node_pressure("nowhere")


def test_the_benchmark_network_runs_with_sensors_and_flows():
    """models/network_manifold.toml: sensors read the manifold pressure and the valve flow
    (the net flow into the valve's work port), the state round-trips through get_state /
    set_state bit for bit."""
    net = load_network("models/network_manifold.toml")
    st = BatchedNetworkStepper(net)
    st.set_position("valve", "supply")
    st.advance(0.05)
    s = st.read_sensors()
    assert s["p_manifold"][0] == pytest.approx(float(st.node_pressure("manifold")[0]))
    assert s["q_valve"][0] == pytest.approx(float(st.valve_flows()["valve"][0]))
    assert s["q_valve"][0] > 0
    saved = st.get_state()
    st.advance(0.05)
    other = BatchedNetworkStepper(net)
    other.set_state(saved)
    other.advance(0.05)
    np.testing.assert_array_equal(st._mem.x, other._mem.x)
    assert math.isfinite(float(st.gas_consistency_error()[0]))
