"""Hypothesis strategies for :class:`pneugym.bench.stress.StressCase` (shared by the stress tests).

Every draw is a *valid* case: boundary pressures above max(-p_atm, collapse), cells and
bladders in the stress ranges. Exponents are drawn uniformly, so each decade of Π_E
(1e-2..1e4), Π_P (1e-2..1e3), p_in (1e3..1e6 Pa) and dt (1e-5..10 s) is equally likely.
"""

from __future__ import annotations

from hypothesis import HealthCheck, Phase, seed, settings
from hypothesis import strategies as st

from pneugym.bench.stress import MODELS, StressCase

#: Reproducible in CI (a fixed seed, so every parametrization of a test draws the same
#: cases -- derandomize alone would mix the parameter into the seed), no example database,
#: no deadline (the first example loads the numba cache), no shrinking (a slow case shrinks
#: for minutes; the failure message prints the full case, which ``run_case`` reruns).
STRESS = dict(deadline=None, derandomize=True, database=None,
              phases=(Phase.explicit, Phase.generate),
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SEED = 20260813


def stress_settings(max_examples: int):
    """settings(...) and seed(SEED) in one decorator."""
    def deco(fn):
        return seed(SEED)(settings(max_examples=max_examples, **STRESS)(fn))
    return deco


def _decade(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False).map(lambda e: 10.0 ** e)


ACTIONS = st.one_of(
    st.tuples(st.just("pressure"), st.sampled_from([0.0, 1.0]) | st.floats(0.0, 1.0)),
    st.tuples(st.just("suction"), _decade(-9, 0)),   # a fraction of |floor| above the floor
    st.tuples(st.sampled_from(["supply", "vent", "sealed"]), st.just(0.0)),
)
VALVE_ACTIONS = st.tuples(st.sampled_from(["supply", "vent", "sealed", "pressure"]), st.just(1.0))


@st.composite
def stress_cases(draw, *, models=MODELS, backends=("numba",), max_cells=300, max_steps=10,
                 rtols=(1e-3, 1e-4, 1e-6), actions=ACTIONS, min_steps=1):
    model = draw(st.sampled_from(models))
    n_b = draw(st.integers(1, 100))
    cells = int(round(draw(_decade(1.0, 3.3))))         # 10 .. 2000 before the cap
    cells = min(cells, max_cells)
    if model == "resolved":
        n_b = min(n_b, max_cells // 2)
        cells = max(cells, 2 * n_b)
    pi_E, pi_P = draw(_decade(-2, 4)), draw(_decade(-2, 3))
    # initial state: at rest, partly filled, or partly evacuated (a fraction of the floor)
    initial = draw(st.just(0.0) | st.floats(0.0, 1.0)
                   | st.floats(0.0, 0.999).map(lambda u: u * max(-pi_P, -pi_E)))
    return StressCase(
        model=model, n_bladders=n_b, cells=cells,
        pi_E=pi_E, pi_P=pi_P, p_in=draw(_decade(3, 6)),
        dt=draw(_decade(-5, 1)),
        schedule=tuple(draw(st.lists(actions, min_size=min_steps, max_size=max_steps))),
        outlet=draw(st.sampled_from([("sealed", 0.0)]) | st.tuples(st.just("pressure"),
                                                                    st.floats(-0.5, 1.0))),
        backend=draw(st.sampled_from(backends)),
        rtol=draw(st.sampled_from(rtols)),
        conductance=draw(st.none() | _decade(-16, -9)),
        ramp=draw(st.booleans()),
        initial=initial,
    )
