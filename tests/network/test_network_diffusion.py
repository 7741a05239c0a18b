"""Filling a sealed volume through a long rigid tube against the linearised diffusion limit
(pneugym.fluid.analytic.erf_profile), in the network stepper."""

import math

import numpy as np

from pneugym.fluid import analytic
from pneugym.network import Network, Node, PressureSource, Tube
from pneugym.network.stepper import NetworkStepper

L1, L2, RADIUS = 1.2, 0.8, 0.5e-3  # m: a supply line, a zero-volume joint, a sealed tube


def _filling(dp: float):
    """A pressure step dp (Pa) at the inlet of 1.2 m + 0.8 m of rigid 0.5 mm tube joined at
    a zero-volume node, sealed at the far end: the largest error / dp at the joint and at
    the sealed end over t = 0.1 ... 1 tau (tau = L^2 / D) against the erfc image series."""
    net = Network()
    net.add(PressureSource("src", dp), Node("in"), Tube("line", L1, RADIUS, rigid=True, cells=30), Node("joint"),
            Tube("end", L2, RADIUS, rigid=True, cells=20, far_end="sealed"))
    net.connect("src.out", "in").connect("line.inlet", "in").connect("line.far", "joint").connect("end.inlet", "joint")
    grid = net.components["end"].grid()
    # linearised about the initial pressure: a p_t = (K p_atm / mu) p_xx, D = K p_atm / (mu a)
    area = float(grid.laws.area(np.zeros(1))[0][0])
    k = float(grid.laws.permeability(np.zeros(1))[0][0])
    diff = k * net.gas.p_atm / (net.gas.viscosity * area)
    length = L1 + L2

    def linear(x, t):
        """dp sum_n (-1)^n [erfc((2nL + x) / 2 sqrt(D t)) + erfc((2(n+1)L - x) / 2 sqrt(D t))]:
        the inlet step in a tube sealed at x = L, by images."""
        terms = [(-1) ** n * (analytic.erf_profile((2 * n * length + x) / math.sqrt(t), diff)
                              + analytic.erf_profile((2 * (n + 1) * length - x) / math.sqrt(t), diff))
                 for n in range(20)]
        return dp * math.fsum(terms)

    ns = NetworkStepper(net, rtol=1e-5)
    tau = length**2 / diff
    x_end = length - 0.5 * grid.widths[-1]   # the last cell's centre
    err = 0.0
    for t in (0.1 * tau, 0.3 * tau, 0.6 * tau, tau):
        ns.advance(t - ns.t)
        err = max(err, abs(ns.node_pressure("joint") - linear(L1, t)) / dp,
                  abs(ns.channel_pressure("end")[-1] - linear(x_end, t)) / dp)
    return err, ns


def test_filling_a_sealed_tube_approaches_the_linearised_erfc_limit():
    """Small pressure steps into a long sealed rigid tube follow the linearised diffusion
    p_t = D p_xx (D = K p_atm / (mu a) = r^2 p_atm / (8 mu)) with the sealed end by images of
    erfc: the error is below 0.4 dp / p_atm (measured 1.2e-2 at 4 kPa, 5.9e-3 at 2 kPa,
    3.0e-3 at 1 kPa, 1.5e-3 at 500 Pa,
    7.1e-4 at 250 Pa, relative to dp), and it shrinks in proportion to the step -- the
    linearisation's, not the discretisation's, error."""
    big, _ = _filling(2e3)
    small, ns = _filling(5e2)
    assert big <= 0.4 * 2e3 / 1e5 and small <= 0.4 * 5e2 / 1e5
    assert small <= 0.3 * big           # 4x smaller step, ~4x smaller error
    assert small >= 0.2 * big           # ... and not less: the rest is below it
    assert abs(ns.mass_balance_error()) <= 1e-12
