"""The reach tasks' documented fluid accuracy (PneuConfig's docstring), under the inlet
stream of random BendReach actions: a new inlet pressure, uniform in [0, p_max], every 50 ms.

Errors are max |p - p_ref| / p_max over the control steps and bladders, the reference being
the converged solution of the same model (Eq. 11/17 resolved, Eq. 20-23 long-wave) on a
finer grid at rtol 1e-7; the same code as ``pneugym bench env``'s accuracy table.
"""

import numpy as np
import pytest

from pneugym.bench.env_accuracy import REFERENCE_RTOL, inlet_stream, run_stream
from pneugym.envs.config import PneuConfig
from pneugym.fluid.geometry import default_longwave_cells

STEPS = 24
CFG = PneuConfig()


@pytest.fixture(scope="module")
def stream():
    return inlet_stream(CFG.p_max_pa, 1, STEPS, seed=3)


def _run(grid, rtol, stream):
    p, _, _ = run_stream(grid, CFG.gas, rtol, stream, CFG.control_period_s)
    return p / CFG.p_max_pa


@pytest.fixture(scope="module")
def converged(stream):
    act = CFG.actuator
    return {"resolved": _run(act.grid("resolved", cells_per_channel=8), REFERENCE_RTOL, stream),
            "longwave": _run(act.grid("longwave", longwave_cells=160), REFERENCE_RTOL, stream)}


def test_default_resolved_fluid_within_3e4_of_converged_eq11_17(stream, converged):
    """Eq. 11/17, the env default (2 cells per channel, rtol 1e-3): within ~2e-4 p_max in
    total, the grid adding ~3e-5 (PneuConfig: cells_per_channel, rtol)."""
    grid = CFG.actuator.grid("resolved", cells_per_channel=CFG.cells_per_channel)
    p = _run(grid, CFG.rtol, stream)
    tight = _run(grid, REFERENCE_RTOL, stream)
    ref = converged["resolved"]
    assert np.abs(p - ref).max() < 3e-4
    assert np.abs(tight - ref).max() < 5e-5          # spatial
    assert np.abs(p - tight).max() < 3e-4            # temporal
    assert np.abs(p - tight).max() > 1e-6            # (the tolerance is doing something)


def test_default_longwave_fluid_error_is_far_below_the_model_gap_eq20_23(stream, converged):
    """Eq. 20-23 on the default 40-cell grid: within ~1e-3 p_max of the converged long-wave
    solution, while the long-wave model itself is percents away from the resolved one
    when the inlet jumps every 50 ms (the grid is not what limits its accuracy)."""
    grid = CFG.actuator.grid("longwave", longwave_cells=default_longwave_cells(CFG.n_bladders))
    p = _run(grid, CFG.rtol, stream)
    err = np.abs(p - converged["longwave"]).max()
    gap = np.abs(converged["longwave"] - converged["resolved"]).max()
    assert err < 2e-3
    assert gap > 10 * err


def test_accuracy_sweep_refuses_bad_input():
    from pneugym.bench.env_accuracy import measure_accuracy
    from pneugym.errors import ParameterError

    with pytest.raises(ParameterError, match="config must be a PneuConfig"):
        measure_accuracy("tiny", config={"rtol": 1e-3}, progress=False)
    with pytest.raises(ParameterError, match="size"):
        measure_accuracy("huge", progress=False)
