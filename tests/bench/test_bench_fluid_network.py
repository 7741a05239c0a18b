"""The network section of ``pneugym bench fluid`` (pneugym.bench.fluid_network), tiny size."""

import math

from pneugym.bench.fluid_network import TARGETS, bench_network, markdown_lines, measure_network, summary_lines
from pneugym.network.components import Actuator


def test_bench_network_scales_the_benchmark_network():
    """bench_network(k, c, l) is models/network_manifold.toml with k actuators of c cells per
    connecting channel on the manifold and an l-cell supply line (cost-vs-size series)."""
    net = bench_network(5, 2, 20)
    acts = net.of_type(Actuator)
    assert [a.name for a in acts] == [f"act{k}" for k in range(1, 6)]
    assert {a.cells_per_channel for a in acts} == {2}
    assert net.components["supply_line"].cells == 20
    assert all(net.node_of(a.name, "inlet") == "manifold" for a in acts)


def test_measure_network_tiny_reports_conserving_runs_and_slopes():
    """The network section times both steppers on the same valve sequence, both conserve gas
    (mass balance <= 1e-10), and it reports the ratio and the log-log slopes it measured."""
    res = measure_network("tiny", progress=False)
    nv = res["network_vs_channels"]
    assert nv["network"]["cells"] == 190 and nv["channels"]["cells"] == 150
    for side in ("network", "channels"):
        assert nv[side]["mass_balance_error"] <= 1e-10
        assert nv[side]["best_s"] > 0 and nv[side]["work"]["steps"] > 0
    h = res["headline"]
    assert math.isfinite(h["network_over_channels"]) and h["network_over_channels"] > 0
    assert math.isfinite(h["cost_slope_cells"]) and math.isfinite(h["cost_slope_actuators"])
    assert h["meets_ratio_target"] == (h["network_over_channels"] <= TARGETS["network_over_channels"])
    assert "network" in summary_lines(res)[0] and any("slope" in line for line in markdown_lines(res))
