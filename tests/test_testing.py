"""pneugym.testing.check_stepper: each law holds on a real stepper and fails, by name, on a
stepper that breaks it (a thin proxy over a real FluidStepper with one reading falsified)."""

from __future__ import annotations

import numpy as np
import pytest

from pneugym.fluid import BladderActuator, FluidStepper, Gas
from pneugym.testing import LAWS, GasLedger, InvariantError, StepperSnapshot, check_stepper


def _stepper(batch: int = 1, **kw) -> FluidStepper:
    grid = BladderActuator().grid("longwave", longwave_cells=20)
    return FluidStepper([grid] * batch, Gas(), rtol=1e-4, **kw)


class _Falsified:
    """A FluidStepper whose readings pass through, except those overridden."""

    def __init__(self, stepper, **override):
        self._st, self._over = stepper, override

    def __getattr__(self, name):
        if name in self._over:
            value = self._over[name]
            return (lambda: value) if callable(getattr(self._st, name)) else value
        return getattr(self._st, name)


def test_a_fill_and_vent_keep_every_law():
    st = _stepper()
    ledger = GasLedger.start(st)
    for kind, p in [("pressure", 1e5), ("valve", 0.0), ("sealed", None), ("pressure", -0.4e5)]:
        st.set_inlet(kind, **({} if p is None else {"pressure": p}))
        before = StepperSnapshot.take(st)
        st.advance(0.05)
        check = check_stepper(st, before, ledger=ledger)
        assert check.ok and check.mass_balance <= 1e-12
        assert 2.0 <= check.newton_per_attempt <= 20
        assert check.excursion_rel <= 1.0 and check.gas_gap_rel <= 0.2


def test_batched_stepper_names_the_broken_channel():
    st = _stepper(batch=3)
    st.set_inlet("pressure", pressure=np.array([1e5, 2e5, 3e5]))
    before = StepperSnapshot.take(st)
    st.advance(0.05)
    assert check_stepper(st, before).ok
    mb = np.array([0.0, 0.0, 1e-6])
    with pytest.raises(InvariantError, match="mass_balance.*channel 2: ") as e:
        check_stepper(_Falsified(st, mass_balance_error=mb), before)
    assert [v.law for v in e.value.violations] == ["mass_balance"]


@pytest.mark.parametrize("law, override, words", [
    ("finite", lambda st: {"p": np.full_like(st.p, np.nan)}, "non-finite state"),
    ("floor", lambda st: {"p": np.full_like(st.p, -2e5)}, "absolute pressure"),
    ("floor", lambda st: {"p": np.full_like(st.p, st.collapse[0] - 1.0)}, "collapse"),
    ("max_principle", lambda st: {"p": np.full_like(st.p, 1.5e5)}, "excursion"),
    ("mass_balance", lambda st: {"mass_balance_error": np.array([2e-10])}, "mass balance error"),
    ("gas_consistency", lambda st: {"gas_consistency_error": np.array([1e5])}, "holds its gas"),
    ("newton", lambda st: {"work": {**st.work(), "jacobians": st.work()["jacobians"] + 1}}, "jacobians"),
    ("newton", lambda st: {"work": {**st.work(), "newton_iterations": 10 ** 6,
                                    "jacobians": 10 ** 6}}, "iterations per attempt"),
])
def test_each_law_fails_with_a_message_naming_it(law, override, words):
    st = _stepper()
    st.set_inlet("pressure", pressure=1e5)
    before = StepperSnapshot.take(st)
    st.advance(0.05)
    bad = _Falsified(st, **override(st))
    # a wide range, so that a falsified pressure breaks only the law it is meant to
    bounds = None if law == "max_principle" else (-1e6, 1e6)
    check = check_stepper(bad, before, bounds=bounds, raise_on_violation=False)
    assert {v.law for v in check.violations} == {law}, check.violations
    with pytest.raises(InvariantError) as e:
        check_stepper(bad, before, bounds=bounds)
    msg = str(e.value)
    assert words in msg and LAWS[law] in msg


def test_ledger_measures_the_imbalance_over_the_gas_handled_since_its_start():
    """A ledger started after a step balances; one that saw a leak of 1e-9 of the gas fails."""
    st = _stepper()
    ledger = GasLedger.start(st)
    st.set_inlet("pressure", pressure=1e5)
    before = StepperSnapshot.take(st)
    st.advance(0.05)
    leak = 1e-9 * float(st.mass()[0])
    assert check_stepper(st, before, ledger=GasLedger.start(st)).ok
    fake = _Falsified(st, mass=st.mass() + leak)
    check = check_stepper(fake, before, ledger=ledger, laws=["mass_balance_handled"],
                          raise_on_violation=False)
    assert [v.law for v in check.violations] == ["mass_balance_handled"]
    assert check.mass_balance_handled > 1e-10


def test_bounds_and_law_selection():
    st = _stepper()
    st.set_inlet("pressure", pressure=1e5)
    before = StepperSnapshot.take(st)
    st.advance(0.05)
    # the range of a run that never went above 0.5 bar: the fill breaks it
    check = check_stepper(st, before, bounds=(0.0, 0.5e5), laws=["max_principle"], raise_on_violation=False)
    assert [v.law for v in check.violations] == ["max_principle"]
    assert check_stepper(st, before, laws=["finite", "floor"]).ok
    with pytest.raises(ValueError, match="unknown law"):
        check_stepper(st, before, laws=["energy"])


def test_the_docs_example_runs():
    """docs/stress.md, "Checking your own stepper", runs as written (and is the report's text)."""
    from pathlib import Path

    from pneugym.bench.stress_report import CHECKING_YOUR_STEPPER

    doc = (Path(__file__).resolve().parents[1] / "docs" / "stress.md").read_text()
    assert CHECKING_YOUR_STEPPER in doc
    code = CHECKING_YOUR_STEPPER.split("```python\n", 1)[1].split("```", 1)[0]
    names = {}
    exec(code, names)
    assert names["stepper"].work()["steps"] > 0
