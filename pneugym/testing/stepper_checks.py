"""The invariants of a fluid stepper's step, as small checks: one law, one message each.

Shaped like Stable-Baselines3's ``check_env``: each ``_check_*`` function states one contract
and returns the :class:`Violation` s of it (empty when it holds); :func:`check_stepper`
composes them. Take a :class:`StepperSnapshot` before a step, advance, then check::

    before = StepperSnapshot.take(stepper)
    stepper.advance(dt)
    check_stepper(stepper, before)          # raises InvariantError naming each broken law

The laws (``LAWS``; pressures in Pa gauge, gas in Pa m^3):

* ``finite``: pressures, gas and cumulative inflow finite;
* ``floor``: absolute pressure p + p_atm > 0 and p above the thin-shell collapse pressure
  -E w / r in every cell (docs/model.md C9);
* ``max_principle``: the discrete maximum principle: every cell within [lo - tol, hi + tol],
  [lo, hi] the range of the state before the step and of the boundary values that drove it,
  tol = max_principle_slack rtol max(|lo|, |hi|, 1 Pa) + 1e-9 (max|p| + p_atm) (the stepper's
  own acceptance test plus Newton's round-off);
* ``mass_balance``: |mass_balance_error()| <= 1e-10: gas - initial gas - inflow, of the gas;
* ``mass_balance_handled`` (with a :class:`GasLedger`): the same imbalance <= 1e-10 of the gas
  handled so far (largest content plus gross net inflow);
* ``gas_consistency``: the pressures hold the carried gas: gas_consistency_error() <=
  0.2 rtol max(|lo|, |hi|, 1 Pa);
* ``newton``: Newton converged within its budget: iterations per step attempt (accepted +
  rejected) <= 2 NEWTON_MAX_ITER (two stages), one jacobian per iteration, and no work counter
  decreased since the snapshot.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pneugym.fluid import scheme as sc

MASS_BALANCE_LIMIT = 1e-10
#: ``gas_consistency`` limit, as a fraction of the tolerance rtol * pressure scale.
GAS_CONSISTENCY_LIMIT = 0.2
NEWTON_PER_ATTEMPT_LIMIT = 2 * sc.NEWTON_MAX_ITER
#: Round-off allowance of the max-principle check, as a fraction of max|p| + p_atm.
ROUNDOFF = 1e-9

#: Every law :func:`check_stepper` checks, in order, with what it states.
LAWS = {
    "finite": "pressures, gas and inflow are finite",
    "floor": "absolute pressure is positive and above the collapse pressure (docs/model.md C9)",
    "max_principle": "discrete maximum principle: no cell leaves the range of the state and "
                     "the boundary values, beyond the tolerance",
    "mass_balance": f"mass balance: |gas - initial - inflow| <= {MASS_BALANCE_LIMIT:g} of the gas",
    "mass_balance_handled": f"mass balance: |gas - initial - inflow| <= {MASS_BALANCE_LIMIT:g} "
                            "of the gas handled (largest content + gross inflow)",
    "gas_consistency": f"gas consistency: the pressures hold the carried gas to "
                       f"{GAS_CONSISTENCY_LIMIT:g} x rtol x the pressure scale",
    "newton": f"Newton converged: <= {NEWTON_PER_ATTEMPT_LIMIT} iterations per step attempt, one "
              "jacobian per iteration, work counters never decrease",
}


@dataclass(frozen=True)
class Violation:
    """One broken law: its name (a key of :data:`LAWS`) and what was measured."""

    law: str
    detail: str

    def __str__(self) -> str:
        return f"{self.law} ({LAWS.get(self.law, self.law)}): {self.detail}"


class InvariantError(AssertionError):
    """A stepper broke one or more laws; ``violations`` lists them."""

    def __init__(self, violations):
        self.violations = list(violations)
        super().__init__(f"{len(self.violations)} invariant violation(s):\n  "
                         + "\n  ".join(str(v) for v in self.violations))


@dataclass(frozen=True)
class StepperSnapshot:
    """What the checks compare after a step with before it: pressures (Pa gauge, (B, cells)),
    gas and cumulative inflow (Pa m^3, (B,)) and the work counters."""

    p: np.ndarray
    mass: np.ndarray
    inflow: np.ndarray
    work: dict

    @classmethod
    def take(cls, stepper) -> StepperSnapshot:
        return cls(np.array(stepper.p, dtype=float), np.array(stepper.mass(), dtype=float),
                   np.array(stepper.inflow, dtype=float), dict(stepper.work()))


@dataclass
class GasLedger:
    """The gas a stepper has handled since :meth:`start` (Pa m^3 per channel): initial and
    largest content, gross net inflow; :func:`check_stepper` updates it on every check."""

    initial: np.ndarray
    start_inflow: np.ndarray
    largest: np.ndarray
    gross: np.ndarray
    last_inflow: np.ndarray

    @classmethod
    def start(cls, stepper) -> GasLedger:
        m = np.array(stepper.mass(), dtype=float)
        q = np.array(stepper.inflow, dtype=float)
        return cls(m, q, m.copy(), np.zeros_like(m), q.copy())

    def record(self, mass: np.ndarray, inflow: np.ndarray) -> np.ndarray:
        """Add the step's gas (``inflow``: the stepper's cumulative inflow); returns
        |mass - initial - inflow since the start| / gas handled, per channel."""
        self.largest = np.maximum(self.largest, mass)
        self.gross = self.gross + np.abs(inflow - self.last_inflow)
        self.last_inflow = np.array(inflow, dtype=float)
        return np.abs(mass - self.initial - (inflow - self.start_inflow)) / (self.largest + self.gross)


def boundary_pressures(stepper, ramp_end=None) -> list[np.ndarray]:
    """Boundary pressures (Pa gauge, one (B,) array each) that drive a step: a held or valve
    inlet (every valve with G > 0 drives toward its reservoir), the end of an inlet ramp
    (``ramp_end``, as passed to ``advance(inlet_pressure_end=...)``), a held far end. Channels
    whose boundary is sealed get NaN (ignored by :func:`pressure_range`)."""
    driven = np.isin(stepper.in_kind, (sc.BC_PRESSURE, sc.BC_VALVE))
    out = [np.where(driven, stepper.in_p, np.nan)]
    if ramp_end is not None:
        out.append(np.where(driven, np.broadcast_to(np.asarray(ramp_end, float), driven.shape), np.nan))
    out.append(np.where(stepper.out_kind == sc.BC_PRESSURE, stepper.out_p, np.nan))
    return out


def pressure_range(p, boundary=()) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) per channel (Pa) of the cell pressures ``p`` (B, cells) and ``boundary``
    values (each (B,), NaN where absent)."""
    lo, hi = np.min(p, axis=1), np.max(p, axis=1)
    for b in boundary:
        lo, hi = np.fmin(lo, b), np.fmax(hi, b)
    return lo, hi


@dataclass
class StepCheck:
    """What :func:`check_stepper` measured (worst channel) and the laws it found broken."""

    violations: list = field(default_factory=list)
    mass_balance: float = 0.0          # |mass_balance_error()|
    mass_balance_handled: float = 0.0  # the imbalance over the gas handled (with a ledger)
    excursion_pa: float = 0.0          # distance beyond [lo, hi], Pa
    excursion_rel: float = 0.0         # the same over the tolerance
    gas_gap_rel: float = 0.0           # gas_consistency_error() over rtol * pressure scale
    newton_per_attempt: float = 0.0    # Newton iterations / step attempts since the snapshot
    newton_per_accepted: float = 0.0   # Newton iterations / accepted steps since the snapshot

    @property
    def ok(self) -> bool:
        return not self.violations


@dataclass
class _Step:
    """One check's inputs: the stepper after the step, the snapshot before, the range."""

    stepper: object
    before: StepperSnapshot | None
    lo: np.ndarray
    hi: np.ndarray
    rtol: np.ndarray
    slack: float
    ledger: GasLedger | None
    out: StepCheck

    def where(self, k: int) -> str:
        return f"channel {k}: " if self.lo.size > 1 else ""


def _worst(values) -> tuple[int, float]:
    k = int(np.argmax(values))
    return k, float(values[k])


def _check_finite(s: _Step) -> list[Violation]:
    st = s.stepper
    mass, inflow = np.asarray(st.mass()), np.asarray(st.inflow)
    bad = ~(np.all(np.isfinite(st.p), axis=1) & np.isfinite(mass) & np.isfinite(inflow))
    return [Violation("finite", f"{s.where(k)}non-finite state (mass={mass[k]}, inflow={inflow[k]})")
            for k in np.flatnonzero(bad)]


def _check_floor(s: _Step) -> list[Violation]:
    st = s.stepper
    pmin, pa, collapse = np.min(st.p, axis=1), np.asarray(st.p_atm), np.asarray(st.collapse)
    out = []
    for k in range(pmin.size):
        if not (pmin[k] + pa[k] > 0):
            out.append(Violation("floor", f"{s.where(k)}absolute pressure {pmin[k] + pa[k]:g} Pa <= 0"))
        if not (pmin[k] > collapse[k]):
            out.append(Violation("floor", f"{s.where(k)}pressure {pmin[k]:g} Pa at or below collapse "
                                          f"{collapse[k]:g} Pa"))
    return out


def _check_max_principle(s: _Step) -> list[Violation]:
    p = s.stepper.p
    pmin, pmax = np.min(p, axis=1), np.max(p, axis=1)
    pa = np.asarray(s.stepper.p_atm)
    tol = (s.slack * s.rtol * np.maximum(np.maximum(np.abs(s.lo), np.abs(s.hi)), 1.0)
           + ROUNDOFF * (np.maximum(np.abs(pmin), np.abs(pmax)) + pa))
    exc = np.maximum(0.0, np.maximum(s.lo - pmin, pmax - s.hi))
    s.out.excursion_pa = max(s.out.excursion_pa, float(np.max(exc)))
    s.out.excursion_rel = max(s.out.excursion_rel, float(np.max(exc / tol)))
    return [Violation("max_principle", f"{s.where(k)}excursion {exc[k]:.3g} Pa beyond [{s.lo[k]:.6g}, "
                                       f"{s.hi[k]:.6g}] (tol {tol[k]:.3g} Pa)")
            for k in np.flatnonzero(~(exc <= tol))]


def _check_mass_balance(s: _Step) -> list[Violation]:
    mb = np.abs(np.asarray(s.stepper.mass_balance_error(), float))
    k, worst = _worst(mb)
    s.out.mass_balance = max(s.out.mass_balance, worst)
    return [Violation("mass_balance", f"{s.where(k)}|mass balance error| = {mb[k]:.3g} (of the larger "
                                      "of the initial and current mass)")
            for k in np.flatnonzero(~(mb <= MASS_BALANCE_LIMIT))]


def _check_mass_balance_handled(s: _Step) -> list[Violation]:
    if s.ledger is None:
        return []
    mh = s.ledger.record(np.asarray(s.stepper.mass(), float), np.asarray(s.stepper.inflow, float))
    s.out.mass_balance_handled = max(s.out.mass_balance_handled, float(np.max(mh)))
    return [Violation("mass_balance_handled", f"{s.where(k)}|mass - initial - inflow| = {mh[k]:.3g} of "
                                              "the gas handled (largest content + gross inflow)")
            for k in np.flatnonzero(~(mh <= MASS_BALANCE_LIMIT))]


def _check_gas_consistency(s: _Step) -> list[Violation]:
    scale = s.rtol * np.maximum(np.maximum(np.abs(s.lo), np.abs(s.hi)), 1.0)
    gap = np.asarray(s.stepper.gas_consistency_error(), float) / scale
    s.out.gas_gap_rel = max(s.out.gas_gap_rel, float(np.max(gap)))
    return [Violation("gas_consistency", f"{s.where(k)}a cell's pressure is {gap[k] * scale[k]:.3g} Pa "
                                         f"from the one that holds its gas ({gap[k]:.3g} x tol)")
            for k in np.flatnonzero(~(gap <= GAS_CONSISTENCY_LIMIT))]


def _check_newton(s: _Step) -> list[Violation]:
    if s.before is None:
        return []
    w = s.stepper.work()
    d = {k: w[k] - s.before.work.get(k, 0) for k in w}
    out = []
    if any(v < 0 for v in d.values()):
        out.append(Violation("newton", f"work counters decreased: {d}"))
    attempts = d["steps"] + d["rejected_steps"]
    if attempts:
        per = d["newton_iterations"] / attempts
        s.out.newton_per_attempt = max(s.out.newton_per_attempt, per)
        if per > NEWTON_PER_ATTEMPT_LIMIT:
            out.append(Violation("newton", f"{per:.3g} Newton iterations per attempt"))
    if d["steps"]:
        s.out.newton_per_accepted = max(s.out.newton_per_accepted, d["newton_iterations"] / d["steps"])
    if d["jacobians"] != d["newton_iterations"]:
        out.append(Violation("newton", f"jacobians {d['jacobians']} != iterations {d['newton_iterations']}"))
    return out


#: The checks, in the order :func:`check_stepper` runs them (``finite`` first: when the state is
#: not finite the other laws of the state, :data:`_STATE_LAWS`, are skipped).
CHECKS = {"finite": _check_finite, "floor": _check_floor, "max_principle": _check_max_principle,
          "mass_balance": _check_mass_balance, "mass_balance_handled": _check_mass_balance_handled,
          "gas_consistency": _check_gas_consistency, "newton": _check_newton}

_STATE_LAWS = ("floor", "max_principle", "mass_balance", "mass_balance_handled", "gas_consistency")


def check_stepper(stepper, before: StepperSnapshot | None = None, *, bounds=None, ramp_end=None,
                  ledger: GasLedger | None = None, laws=None, max_principle_slack: float | None = None,
                  raise_on_violation: bool = True) -> StepCheck:
    """Check every law of :data:`LAWS` on ``stepper`` (a FluidStepper) after a step.

    ``before``: the :class:`StepperSnapshot` taken before the step (without it, the range is the
    current state's and ``newton`` is skipped). ``bounds``: ``(lo, hi)`` (Pa, scalars or (B,)) of
    the maximum principle, e.g. the range since the start of a long run; default: the range of
    ``before.p`` and of the boundary values that drove the step (:func:`boundary_pressures`,
    with ``ramp_end`` for a ramped inlet). ``ledger``: a :class:`GasLedger` enables
    ``mass_balance_handled``. ``laws``: the names to check (default all). ``max_principle_slack``:
    default the stepper's. Raises :class:`InvariantError` listing every violation (unless
    ``raise_on_violation`` is false); returns the :class:`StepCheck` with the worst values.
    """
    names = list(CHECKS) if laws is None else list(laws)
    unknown = [n for n in names if n not in CHECKS]
    if unknown:
        raise ValueError(f"unknown law(s) {unknown}; known: {', '.join(CHECKS)}")
    if bounds is None:
        ref = stepper.p if before is None else before.p
        lo, hi = pressure_range(ref, boundary_pressures(stepper, ramp_end))
    else:
        n = stepper.p.shape[0]
        lo, hi = (np.broadcast_to(np.asarray(b, float), (n,)) for b in bounds)
    slack = stepper.max_principle_slack if max_principle_slack is None else max_principle_slack
    s = _Step(stepper, before, lo, hi, np.asarray(stepper.rtol, float), float(slack), ledger, StepCheck())
    broken = False  # a non-finite state: the other state laws are not meaningful
    for name in names:
        if broken and name in _STATE_LAWS:
            continue
        found = CHECKS[name](s)
        s.out.violations += found
        broken = broken or (name == "finite" and bool(found))
    if raise_on_violation and s.out.violations:
        raise InvariantError(s.out.violations)
    return s.out


__all__ = ["CHECKS", "GAS_CONSISTENCY_LIMIT", "GasLedger", "InvariantError", "LAWS", "MASS_BALANCE_LIMIT",
           "NEWTON_PER_ATTEMPT_LIMIT", "ROUNDOFF", "StepCheck", "StepperSnapshot", "Violation",
           "boundary_pressures", "check_stepper", "pressure_range"]
