"""The benchmarks' shared helpers and the scipy peer (no timing is asserted)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneugym.bench import _timing as tm


def test_cost_at_error_lookups():
    pts = [(1.0, 1e-2), (2.0, 1e-3), (4.0, 1e-5), (3.0, 5e-3)]  # (3, 5e-3) is dominated
    assert tm.pareto(pts) == [(1.0, 1e-2), (2.0, 1e-3), (4.0, 1e-5)]
    assert tm.cheapest_meeting(pts, 1e-3) == 2.0
    assert tm.cheapest_meeting(pts, 1e-6) is None
    # log-log interpolation between (2, 1e-3) and (4, 1e-5): half way in log error
    assert tm.interpolated_cost(pts, 1e-4) == pytest.approx(2.0 * math.sqrt(2.0))
    assert tm.interpolated_cost(pts, 1.0) == 1.0
    assert tm.interpolated_cost(pts, 1e-9) is None


def test_loglog_slope_and_json():
    x = np.array([10, 20, 40, 80])
    assert tm.loglog_slope(x, 3.0 * x**1.5) == pytest.approx(1.5)
    assert math.isnan(tm.loglog_slope([5, 5], [1, 2]))
    assert tm.jsonable({"a": np.float64(np.nan), "b": np.arange(2), "c": (np.int64(3), np.bool_(True))}) == \
        {"a": None, "b": [0, 1], "c": [3, True]}


def test_stepper_work_split_separates_step_count_from_cost_per_evaluation():
    from pneugym.bench.fluid import stepper_work_split

    cells = [40, 80, 160, 320, 640]
    # long-wave-like: 10 more steps per doubling, two evaluations a step, each costing
    # 1e-8 s per cell (linear); resolved-like: the same steps at every size
    pts = [{"model": "longwave", "method": "pneugym", "cells": n,
            "work": {"steps": 100 + 10 * k, "flux_evaluations": 2 * (100 + 10 * k)},
            "wall_s": 1e-8 * n * 2 * (100 + 10 * k)} for k, n in enumerate(cells)]
    pts += [{"model": "resolved", "method": "pneugym", "cells": n,
             "work": {"steps": 121, "flux_evaluations": 290}, "wall_s": 1e-8 * n * 290}
            for n in cells]
    pts += [{"model": "resolved", "method": "scipy-BDF", "cells": 40, "work": {}, "wall_s": 1.0}]
    split = stepper_work_split(pts)
    assert split["longwave"]["steps_per_doubling"] == pytest.approx(10.0)
    assert split["longwave"]["slope_per_flux_evaluation"] == pytest.approx(1.0)
    assert split["resolved"]["steps_per_doubling"] == pytest.approx(0.0, abs=1e-9)
    assert split["resolved"]["steps"] == [121] * 5


def test_best_of_times_only_the_run_and_stops_repeating_slow_runs():
    made = []
    wall, result, runs = tm.best_of(lambda s: s * 2, 3, setup=lambda: made.append(1) or len(made))
    assert (result, runs, len(made)) == (6, 3, 3) and wall >= 0
    _, _, runs = tm.best_of(lambda: None, 5, slow_s=-1.0)
    assert runs == 1


@pytest.mark.parametrize("rhs", ["numpy", "compiled"])
@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_peer_jacobian_is_the_derivative_of_its_rhs(rhs, model):
    from pneugym.bench._peer import ScipyPeer
    from pneugym.fluid import BladderActuator, Gas

    grid = BladderActuator(n_bladders=3).grid(model, cells_per_channel=2, longwave_cells=12)
    peer = ScipyPeer(grid, Gas(), rhs=rhs)
    peer.set_inlet(lambda t: 1e5 * min(t, 1.0))
    p = np.linspace(7e4, 1e3, grid.n_cells)
    t = 0.8
    jac = peer.jac_dense(t, p)
    assert np.allclose(peer.jac_banded(t, p)[1], np.diag(jac))
    num = np.empty_like(jac)
    for j in range(grid.n_cells):
        e = np.zeros(grid.n_cells)
        e[j] = 1.0
        num[:, j] = (peer.rhs(t, p + e) - peer.rhs(t, p - e)) / 2.0
    assert np.max(np.abs(num - jac)) <= 1e-6 * np.max(np.abs(jac))


def test_compiled_and_numpy_rhs_agree():
    from pneugym.bench._peer import ScipyPeer
    from pneugym.fluid import BladderActuator, Gas

    grid = BladderActuator(n_bladders=4).grid("resolved")
    a, b = ScipyPeer(grid, Gas(), rhs="numpy"), ScipyPeer(grid, Gas(), rhs="compiled")
    for peer in (a, b):
        peer.set_inlet(1e5)
    p = np.linspace(9e4, 0.0, grid.n_cells)
    ra, rb = a.rhs(0.0, p), b.rhs(0.0, p)
    assert np.max(np.abs(ra - rb)) <= 1e-12 * np.max(np.abs(ra))


def test_report_kit_tables_and_figures(tmp_path):
    from pneugym.report import figure, markdown_table, save_figure

    assert markdown_table(("a", "b"), [(1, "x"), (2.5, None)]).splitlines() == [
        "| a | b |", "|---|---|", "| 1 | x |", "| 2.5 | None |"]
    fig, ax = figure(figsize=(2, 2))
    ax.plot([0, 1], [0, 1])
    path = save_figure(fig, tmp_path / "f.png", dpi=50, tight=True)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["f.png"]  # no temporary file left


def test_report_kit_escapes_pipes_and_aligns_text():
    from pneugym.report import markdown_table, text_table

    assert markdown_table(("worst |mass balance|",), [("|x|",)]).splitlines() == [
        "| worst \\|mass balance\\| |", "|---|", "| \\|x\\| |"]
    assert text_table(("group", "n"), [("long runs", 3), ("total", 120)]).splitlines() == [
        "group        n", "long runs    3", "total      120"]
