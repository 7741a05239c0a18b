"""Property tests of the fluid stepper over the stress run's parameter space (pneugym.bench.stress).

Each example is one :class:`StressCase`; :func:`run_case` checks after every control step
(the first seven with :func:`pneugym.testing.check_stepper`):

* ``finite``: pressures, mass and inflow finite;
* ``floor``: p + p_atm > 0 and p above the thin-shell collapse pressure;
* ``max_principle``: every cell within the range of the initial state and of all boundary
  values applied so far, up to ``max_principle_slack * rtol * scale + 1e-9 (|p| + p_atm)``
  (the stepper's own per-step acceptance test, plus round-off; see pneugym.bench.stress);
* ``mass_balance``: |mass_balance_error()| = |mass - initial - inflow| over the larger of
  the initial and current mass <= 1e-10 (the stepper carries each cell's gas as its state);
* ``mass_balance_handled``: the same imbalance over the gas handled (largest content so far
  plus gross net inflow) <= 1e-10;
* ``gas_consistency``: each cell's pressure within 0.1 tolerance of the one that holds the
  gas the stepper carries (pneugym.bench.stress);
* ``newton``: Newton iterations per step attempt <= 2 * NEWTON_MAX_ITER, counters consistent;
* ``exception``: ``advance`` raises nothing but SolverError; ``solver_error``: a SolverError
  names channel and time and leaves a finite state above the floor;
* ``valid_case``: no ParameterError for a boundary pressure just above the floor.

Every test is parametrized over the invariant, and the derandomized draws are the same for
each parametrization, so a case runs once (``_run`` caches) and each invariant passes or
fails on its own. The long runs (1e5 steps) and the largest grids are in
``pneugym bench stress``.
"""

from __future__ import annotations

import dataclasses
import functools

import pytest
from _stress_strategies import VALVE_ACTIONS, stress_cases, stress_settings
from hypothesis import given
from hypothesis import strategies as st

from pneugym.bench.stress import StressCase, run_case
from pneugym.fluid import scheme as sc
from pneugym.testing import LAWS

INVARIANTS = tuple(LAWS) + ("exception", "solver_error", "valid_case")
#: Internal step attempts after which a case stops early (keeps the folder < 90 s).
WORK_CAP = 3000
by_invariant = pytest.mark.parametrize("invariant", INVARIANTS)


@functools.lru_cache(maxsize=None)
def _run(case: StressCase, max_work: int = WORK_CAP, slack: float = 1.0):
    return run_case(case, max_work=max_work, max_principle_slack=slack)


def assert_clean(case: StressCase, res, invariant: str | None = None) -> None:
    bad = [v for v in res.violations if invariant is None or v["invariant"] == invariant]
    problems = [f"step {v['step']}: {v['invariant']}: {v['detail']}" for v in bad]
    assert not problems, (
        f"{len(problems)} '{invariant or 'any'}' violation(s) in {case.label()}\n  "
        + "\n  ".join(problems[:6]) + f"\nrerun: pneugym.bench.stress.run_case({case!r})")


@by_invariant
@stress_settings(max_examples=60)
@given(case=stress_cases())
def test_random_cases(case, invariant):
    assert_clean(case, _run(case), invariant)


@by_invariant
@stress_settings(max_examples=10)
@given(case=stress_cases(backends=("reference",), max_cells=30, max_steps=5, rtols=(1e-3, 1e-4)))
def test_small_cases_both_backends(case, invariant):
    """The numpy reference and the numba kernel, same case: both clean, same step counts."""
    ref = _run(case, 1500)
    fast = _run(dataclasses.replace(case, backend="numba"), 1500)
    assert_clean(case, ref, invariant)
    assert_clean(dataclasses.replace(case, backend="numba"), fast, invariant)
    if invariant == "newton" and not (ref.solver_error or fast.solver_error or ref.exception
                                      or fast.exception or ref.truncated or fast.truncated):
        # same scheme, same arithmetic up to round-off: a round-off difference may flip
        # an accept/reject decision or two, no more
        assert abs(ref.steps - fast.steps) <= max(2, 0.05 * ref.steps), (ref.steps, fast.steps)


@by_invariant
@stress_settings(max_examples=12)
@given(case=stress_cases(actions=VALVE_ACTIONS, min_steps=8, max_steps=16))
def test_valve_switching_every_step(case, invariant):
    """Valve to supply / to atmosphere / sealed / held pressure, a new one every step."""
    assert_clean(case, _run(case), invariant)


@by_invariant
@stress_settings(max_examples=12)
@given(case=stress_cases(actions=st.tuples(st.just("suction"), st.sampled_from([1e-9, 1e-6, 1e-3])),
                         max_steps=4),
       start=st.sampled_from([0.0, 1.0]))
def test_suction_toward_the_collapse_limit(case, start, invariant):
    """Boundary pressures a hair above max(-p_atm, -E w / r), from rest or after a fill."""
    case = dataclasses.replace(case, schedule=(("pressure", start),) + case.schedule)
    assert_clean(case, _run(case), invariant)


def test_alternating_extremes_many_steps():
    """1 bar <-> just above the floor every step, 400 steps, Fig. 4 actuator (Π_E = 0.5)."""
    case = StressCase(model="longwave", n_bladders=10, cells=40, pi_E=0.5, pi_P=1.0, p_in=1e5,
                      dt=0.05, schedule=(("pressure", 1.0), ("suction", 1e-6)) * 200)
    res = run_case(case)
    assert_clean(case, res)
    assert res.steps_run == 400 and res.solver_error is None


@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_ten_bar_step_into_soft_actuator(model):
    case = StressCase(model=model, n_bladders=30, cells=150, pi_E=0.05, pi_P=0.1, p_in=1e6,
                      dt=1.0, schedule=(("pressure", 1.0),) * 5 + (("vent", 0.0),) * 5)
    res = run_case(case)
    assert_clean(case, res)
    assert res.solver_error is None


@pytest.mark.parametrize("model", ["resolved", "longwave"])
def test_fig4_valve_cycles_conserve_mass(model):
    """The nominal regime (paper Fig. 4: Π_E 0.5 / 10, Π_P 1): every invariant, mass included."""
    case = StressCase(model=model, n_bladders=10, cells=50, pi_E=0.5, pi_P=1.0, p_in=1e5,
                      dt=0.05, schedule=(("supply", 0.0),) * 10 + (("sealed", 0.0),) * 5
                      + (("vent", 0.0),) * 10 + (("pressure", 0.5),) * 5)
    res = run_case(case)
    assert_clean(case, res)
    assert res.mass_balance <= 1e-12


def test_newton_work_counters_are_consistent():
    case = StressCase(model="resolved", n_bladders=10, cells=50, dt=0.5,
                      schedule=(("pressure", 1.0), ("sealed", 0.0), ("vent", 0.0)))
    res = run_case(case)
    assert_clean(case, res)
    assert res.newton >= 2 * res.steps      # two stages, >= 1 iteration each
    assert 2.0 <= res.newton_per_step <= 2 * sc.NEWTON_MAX_ITER


def test_max_principle_tolerance_tracks_the_slack():
    """A tighter slack makes the stepper reject more; the excursion stays inside it."""
    case = StressCase(model="uniform", cells=100, pi_E=0.2, pi_P=0.5, p_in=2e5, dt=0.2,
                      rtol=1e-3, schedule=(("pressure", 1.0), ("suction", 1e-3)) * 5)
    loose = run_case(case, max_principle_slack=1.0)
    tight = run_case(case, max_principle_slack=1e-3)
    assert_clean(case, loose, "max_principle")
    assert_clean(case, tight, "max_principle")  # checked against the tighter slack
    assert tight.rejected >= loose.rejected
