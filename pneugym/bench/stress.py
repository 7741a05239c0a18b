"""Numerical stability stress runs of the fluid stepper and the environments (issue 8).

This module owns the stress *cases* (one random actuator, gas, grid, control step and
inlet schedule), the *invariants* checked on every control step of a case, and the long
run behind ``pneugym bench stress``. ``tests/stress/`` drives the same code with
hypothesis at a modest example count; the command samples many more cases (numpy
generator, fixed seed) plus 1e5-step runs and 1e5-step environment rollouts.

Parameter mapping (Eq. 29). Geometry is fixed -- the paper's Fig. 4 actuator
(L = 0.1 m, r_1 = 50 um, r_2 = 1 mm, w_1 = w_2 = 5 um) for the ``"resolved"`` and
``"longwave"`` models, and a uniform tube of r = 50 um, w = 5 um, L = 0.1 m for
``"uniform"`` -- and a case draws the inlet pressure scale p_in (Pa gauge, up to 10 bar)
and the two groups Π_E, Π_P. Then::

    p_atm = Π_P p_in,        E = Π_E p_in r_ref / w_ref,

where r_ref / w_ref is the *softest* tube: the bladder (r_2 / w_2 = 200) for the bladder
actuator, the tube itself for the uniform channel. So Π_E is the group of the tube that
deforms most and collapses first: its collapse pressure is -E w / r = -Π_E p_in, and the
connecting channels of the actuator have Π_E,1 = 20 Π_E. In gauge pressure divided by
p_in, every boundary value must lie above P_floor = max(-Π_P, -Π_E).

Invariants (checked after every control step; a violation is recorded with its step):

* ``finite``: pressures, mass and inflow finite;
* ``floor``: p + p_atm > 0 and p above the collapse pressure in every cell;
* ``max_principle``: every cell within [lo - tol, hi + tol], where [lo, hi] is the range
  of the initial state and of every boundary value applied so far (held pressures,
  valve reservoirs with G > 0, a held far end). The stepper rejects a step whose
  excursion beyond the range of the state before it exceeds ``max_principle_slack * atol``
  (atol = rtol * the pressure scale of the interval when not given), so one step may
  leave [lo, hi] by at most that much. The tolerance used here is
  ``tol = max_principle_slack * rtol * max(|lo|, |hi|, 1 Pa) + 1e-9 (max|p| + p_atm)`` (the
  second term: Newton converges to 1e-12 of the absolute pressure; a 1000x margin covers
  round-off). Excursions are reported in Pa and as a multiple of ``tol``; excursions
  could in principle pile up over many steps, so they are measured against the *global*
  range, not the per-step one the stepper enforces;
* ``mass_balance``: |mass_balance_error()| <= 1e-10, i.e. |mass - initial - inflow| over
  the larger of the initial and the current mass. The stepper carries each cell's gas as
  its state and updates it with the same stage fluxes that enter the inflow, so this is
  round-off of the additions (about 1e-11 at worst, measured);
* ``mass_balance_handled``: the same imbalance over the gas handled so far (the largest gas
  content plus the gross net inflow) <= 1e-10: a soft tube that fills and vents handles
  far more gas than it holds at the end;
* ``gas_consistency``: the pressures hold the gas the stepper carries:
  ``gas_consistency_error()`` (the largest |m(p) - m| / (dm/dp) over the cells, Pa) <=
  0.2 * rtol * max(|lo|, |hi|, 1 Pa). Newton stops at NEWTON_KAPPA (atol + rtol |p|) <=
  0.1 of that scale; the rest is round-off of the stiff face fluxes (c F >> m in the small
  channel cells), measured up to 0.03 of it with Newton converged to 1e-12;
* ``newton``: per control step, Newton iterations / (accepted + rejected step attempts)
  <= 2 * NEWTON_MAX_ITER (two stages), jacobians == Newton iterations, and the counters
  never decrease;
* ``exception``: ``advance`` raises nothing but SolverError;
* ``solver_error``: a :class:`~pneugym.errors.SolverError` must name the channel and the
  time, and leave a finite state above the floor (the case then stops; a SolverError is
  counted, not a violation: it is the documented answer to an unrecoverable step);
* ``valid_case``: no ParameterError for a boundary value the case means to be valid
  (suction is placed a fraction above the stepper's own floor ``p_floor``).

Cases: :func:`random_case` (the command) and ``tests/stress/_stress_strategies.py``
(hypothesis) draw the model (resolved / long-wave / uniform tube), 1-100 bladders, 10-2000
cells, Π_E in [1e-2, 1e4], Π_P in [1e-2, 1e3], p_in in [1e3, 1e6] Pa, control steps of
1e-5..10 s, rtol 1e-3 / 1e-4 / 1e-6, the backend (numpy reference only for <= 60 cells),
a sealed or held far end, a valve conductance, ramps, and one inlet action per control
step (random switching among held pressure, suction toward the floor, valve to supply,
valve to atmosphere, sealed; alternating extremes; suction runs; fill/vent blocks).
:func:`long_case` is a small grid for 1e5-step runs; :func:`through_flow_case` (the last
long run when there are two or more) holds 1 bar at the inlet of the Fig. 4 actuator with
1 mm channels and its far end at 0, so the gas passing it every control step is 10^4 times
what it holds: the mass balance over a long run (issue 15).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np

from pneugym.errors import ParameterError, SolverError
from pneugym.fluid import BladderActuator, FluidStepper, Gas, SegmentedChannel
from pneugym.fluid import scheme as sc
from pneugym.fluid.dimensionless import p_atm_for_pi_P, youngs_for_pi_E
from pneugym.fluid.valve import set_valve

MODELS = ("resolved", "longwave", "uniform")
BACKENDS = ("numba", "reference")
#: Inlet actions of a schedule: (kind, value) pairs. ``value`` is P = p / p_in for
#: "pressure" and for the valve reservoir; "supply" and "vent" are valves to p_in and 0.
INLET_ACTIONS = ("pressure", "supply", "vent", "sealed", "suction")
MASS_BALANCE_LIMIT = 1e-10
#: ``gas_consistency`` limit, as a fraction of the tolerance rtol * pressure scale.
GAS_CONSISTENCY_LIMIT = 0.2
NEWTON_PER_ATTEMPT_LIMIT = 2 * sc.NEWTON_MAX_ITER
#: Round-off allowance of the max-principle check, as a fraction of max|p| + p_atm.
ROUNDOFF = 1e-9

#: Fixed geometry and gas: the Fig. 4 actuator and air (the fluid layer's defaults); the
#: uniform tube has the connecting channels' radius and wall.
FIG4 = BladderActuator()
AIR = Gas()
R_CHANNEL = FIG4.r_channel


@dataclass(frozen=True)
class StressCase:
    """One stress case; ``schedule`` holds one inlet action per control step.

    Each action is ``(kind, value)``: ``("pressure", P)`` holds the inlet at P * p_in
    (``"suction"``: at ``P_floor * (1 - value)``, i.e. a fraction ``value`` above the
    floor), ``("supply", _)`` / ``("vent", _)`` open the valve to p_in / atmosphere,
    ``("sealed", _)`` closes it. ``ramp`` makes pressure actions ramp linearly to their
    value over the step (``advance(dt, inlet_pressure_end=...)``) instead of jumping.
    """

    model: str = "resolved"
    n_bladders: int = 10
    cells: int = 50
    pi_E: float = 0.5
    pi_P: float = 1.0
    p_in: float = 1e5
    dt: float = 0.1
    schedule: tuple = (("pressure", 1.0),)
    outlet: tuple = ("sealed", 0.0)
    backend: str = "numba"
    rtol: float = 1e-4
    conductance: float | None = None
    ramp: bool = False
    initial: float = 0.0  # uniform initial gauge pressure / p_in (above the floor)
    #: radius of the connecting channels (the uniform tube's radius), m; the through-flow
    #: case widens it to 1 mm, so the gas passing per step is 10^4 times what the channel holds
    r_channel: float = R_CHANNEL

    @property
    def n_steps(self) -> int:
        return len(self.schedule)

    @property
    def p_floor_rel(self) -> float:
        """Lowest allowed boundary pressure divided by p_in: max(-Π_P, -Π_E)."""
        return max(-self.pi_P, -self.pi_E)

    def label(self) -> str:
        return (f"{self.model}/{self.backend} N={self.n_bladders} cells={self.cells} "
                f"Pi_E={self.pi_E:.3g} Pi_P={self.pi_P:.3g} p_in={self.p_in:.3g} Pa "
                f"dt={self.dt:.3g} s steps={self.n_steps} rtol={self.rtol:g}")

    def summary(self) -> dict:
        d = asdict(self)
        d.pop("schedule")
        kinds = [a[0] for a in self.schedule]
        d["n_steps"] = self.n_steps
        d["schedule_kinds"] = {k: kinds.count(k) for k in INLET_ACTIONS if k in kinds}
        return d


def youngs_modulus(case: StressCase) -> float:
    """E = Π_E p_in r_ref / w_ref for the softest tube (module docstring)."""
    if case.model == "uniform":
        return youngs_for_pi_E(case.pi_E, case.p_in, case.r_channel, FIG4.w_channel)
    return youngs_for_pi_E(case.pi_E, case.p_in, FIG4.r_bladder, FIG4.w_bladder)


def build_grid(case: StressCase):
    """The grid of a case (cell count as close to ``case.cells`` as the model allows)."""
    E = youngs_modulus(case)
    if case.model == "uniform":
        return SegmentedChannel.uniform(FIG4.length, case.r_channel, FIG4.w_channel, E,
                                        max(1, case.cells)).grid()
    act = dataclasses.replace(FIG4, n_bladders=case.n_bladders, r_channel=case.r_channel, youngs=E)
    if case.model == "longwave":
        return act.grid("longwave", longwave_cells=max(2, case.cells))
    per = max(2, round(case.cells / case.n_bladders))
    cpc = max(1, math.ceil(0.75 * per))
    return act.grid("resolved", cells_per_channel=cpc, cells_per_bladder=max(1, per - cpc))


def build_stepper(case: StressCase, *, max_principle_slack: float = 1.0):
    """The FluidStepper of a case (its grid, air at p_atm = Π_P p_in, its far end held or sealed)."""
    grid = build_grid(case)
    gas = dataclasses.replace(AIR, p_atm=p_atm_for_pi_P(case.pi_P, case.p_in))
    st = FluidStepper(grid, gas, rtol=case.rtol, backend=case.backend,
                      initial_pressure=case.initial * case.p_in,
                      max_principle_slack=max_principle_slack)
    kind, value = case.outlet
    if kind == "pressure":
        st.set_outlet("pressure", pressure=_outlet_pressure(case, value))
    return st


def _outlet_pressure(case: StressCase, value: float) -> float:
    return max(value, case.p_floor_rel * 0.5) * case.p_in


@dataclass
class CaseResult:
    """What one case measured (all floats are worst values over its steps)."""

    label: str
    group: str
    steps_run: int = 0
    violations: list = field(default_factory=list)
    mass_balance: float = 0.0          # |mass_balance_error()|: imbalance / initial mass
    mass_balance_handled: float = 0.0  # imbalance / (largest mass so far + gross inflow)
    newton_per_step: float = 0.0       # worst over control steps: iterations / attempts
    newton_per_accepted: float = 0.0   # worst over control steps: iterations / accepted
    excursion_pa: float = 0.0          # worst excursion beyond the global range, Pa
    excursion_rel: float = 0.0         # the same, as a multiple of the tolerance
    gas_gap_rel: float = 0.0           # gas_consistency_error() over rtol * pressure scale
    stepper_overshoot_pa: float = 0.0  # the stepper's own max_principle_overshoot
    rejected: int = 0
    steps: int = 0
    newton: int = 0
    solver_error: str | None = None
    exception: str | None = None       # an undocumented exception from advance()
    parameter_error: str | None = None
    truncated: bool = False            # stopped early by max_work
    seconds: float = 0.0
    _m0: float = 0.0
    _mass_max: float = 0.0
    _gross: float = 0.0
    _inflow_prev: float = 0.0

    def violate(self, step: int, name: str, detail: str) -> None:
        if len(self.violations) < 20:
            self.violations.append({"step": step, "invariant": name, "detail": detail})


#: The valve actions of a schedule as states of the three-way valve (pneugym.fluid.valve).
_VALVE_STATE = {"supply": "open", "sealed": "hold", "vent": "vent"}


def apply_action(st, case: StressCase, action) -> float | None:
    """Set the inlet for one control step; returns the ramp end pressure (Pa) or None."""
    kind, value = action
    if kind in _VALVE_STATE:
        set_valve(st, _VALVE_STATE[kind], case.p_in, case.conductance)
        return None
    # suction: a fraction ``value`` of |floor| above the stepper's own floor (which keeps a
    # 1e-9 relative margin from max(-p_atm, collapse))
    p = float(st.p_floor[0]) * (1.0 - value) if kind == "suction" else value * case.p_in
    if case.ramp and st.in_kind[0] == sc.BC_PRESSURE:
        return p
    st.set_inlet("pressure", pressure=p)
    return None


def boundary_values(st, ramp_end) -> list[float]:
    """Boundary pressures that drive the channel during the coming step (Pa gauge)."""
    out = []
    k = st.in_kind[0]
    if k in (sc.BC_PRESSURE, sc.BC_VALVE):  # every case's valve has a conductance > 0
        out.append(float(st.in_p[0]))
        if ramp_end is not None:
            out.append(float(ramp_end))
    if st.out_kind[0] == sc.BC_PRESSURE:
        out.append(float(st.out_p[0]))
    return out


def run_case(case: StressCase, *, group: str | None = None, max_principle_slack: float = 1.0,
             max_work: int | None = None, progress=None) -> CaseResult:
    """Run ``case`` and check every invariant after every control step.

    ``max_work`` (accepted + rejected internal steps) stops a case early, between control
    steps, once it has cost that much (``truncated`` is then set): a few corners of the
    space (2000 cells at rtol 1e-6 over 10 s steps) take 1e5 internal steps per control step.
    """
    res = CaseResult(case.label(), group or f"{case.model}/{case.backend}")
    t0 = time.perf_counter()
    try:
        st = build_stepper(case, max_principle_slack=max_principle_slack)
    except ParameterError as exc:  # a case generator bug: every case is meant to be valid
        res.parameter_error = str(exc)
        res.violate(0, "valid_case", f"construction raised ParameterError: {exc}")
        return res
    pa = float(st.p_atm[0])
    collapse = float(st.collapse[0])
    lo = float(st.p.min())
    hi = float(st.p.max())
    prev = st.work()
    res._m0 = res._mass_max = float(st.mass()[0])
    for n, action in enumerate(case.schedule):
        try:
            ramp_end = apply_action(st, case, action)
        except ParameterError as exc:
            res.parameter_error = str(exc)
            res.violate(n, "valid_case", f"set_inlet{action} raised ParameterError: {exc}")
            break
        for v in boundary_values(st, ramp_end):
            lo, hi = min(lo, v), max(hi, v)
        try:
            st.advance(case.dt, inlet_pressure_end=ramp_end)
        except SolverError as exc:
            res.solver_error = str(exc)
            msg = str(exc)
            if not ("channel" in msg and "t=" in msg):
                res.violate(n, "solver_error", f"message does not name channel and time: {msg}")
            p = st.p
            if not (np.all(np.isfinite(p)) and np.all(p + pa > 0) and np.all(p > collapse)):
                res.violate(n, "solver_error", "state after SolverError is not finite/above floor")
            # the state it leaves must still balance (a call advances all or nothing)
            _check_state(st, res, n, pa, collapse, lo, hi, case.rtol, max_principle_slack)
            break
        except Exception as exc:  # noqa: BLE001 -- anything else is undocumented
            res.exception = f"{type(exc).__name__}: {exc}"
            res.violate(n, "exception", f"advance raised {type(exc).__name__}: {exc}")
            break
        res.steps_run = n + 1
        _check_state(st, res, n, pa, collapse, lo, hi, case.rtol, max_principle_slack)
        w = st.work()
        d = {k: w[k] - prev[k] for k in w}
        if any(v < 0 for v in d.values()):
            res.violate(n, "newton", f"work counters decreased: {d}")
        attempts = d["steps"] + d["rejected_steps"]
        if attempts:
            per = d["newton_iterations"] / attempts
            res.newton_per_step = max(res.newton_per_step, per)
            if per > NEWTON_PER_ATTEMPT_LIMIT:
                res.violate(n, "newton", f"{per:.3g} Newton iterations per attempt")
        if d["steps"]:
            res.newton_per_accepted = max(res.newton_per_accepted,
                                          d["newton_iterations"] / d["steps"])
        if d["jacobians"] != d["newton_iterations"]:
            res.violate(n, "newton", f"jacobians {d['jacobians']} != iterations {d['newton_iterations']}")
        prev = w
        if progress is not None:
            progress(1)
        if max_work is not None and w["steps"] + w["rejected_steps"] >= max_work:
            res.truncated = n + 1 < case.n_steps
            break
    w = st.work()
    res.rejected, res.steps, res.newton = w["rejected_steps"], w["steps"], w["newton_iterations"]
    res.stepper_overshoot_pa = float(st.max_principle_overshoot[0])
    res.seconds = time.perf_counter() - t0
    return res


def _check_state(st, res: CaseResult, n, pa, collapse, lo, hi, rtol, slack) -> None:
    p = st.p[0]
    mass, inflow = st.mass()[0], st.inflow[0]
    if not (np.all(np.isfinite(p)) and math.isfinite(mass) and math.isfinite(inflow)):
        res.violate(n, "finite", f"non-finite state (mass={mass}, inflow={inflow})")
        return
    pmin, pmax = float(p.min()), float(p.max())
    if not (pmin + pa > 0):
        res.violate(n, "floor", f"absolute pressure {pmin + pa:g} Pa <= 0")
    if not (pmin > collapse):
        res.violate(n, "floor", f"pressure {pmin:g} Pa at or below collapse {collapse:g} Pa")
    tol = slack * rtol * max(abs(lo), abs(hi), 1.0) + ROUNDOFF * (max(abs(pmin), abs(pmax)) + pa)
    exc = max(0.0, lo - pmin, pmax - hi)
    res.excursion_pa = max(res.excursion_pa, exc)
    res.excursion_rel = max(res.excursion_rel, exc / tol)
    if exc > tol:
        res.violate(n, "max_principle", f"excursion {exc:.3g} Pa beyond [{lo:.6g}, {hi:.6g}] "
                                        f"(tol {tol:.3g} Pa)")
    mb = abs(float(st.mass_balance_error()[0]))
    res.mass_balance = max(res.mass_balance, mb)
    if not mb <= MASS_BALANCE_LIMIT:
        res.violate(n, "mass_balance", f"|mass balance error| = {mb:.3g} (of the larger of the "
                                       f"initial and current mass)")
    # the same imbalance per gas handled: largest content so far plus the gross inflow
    res._mass_max = max(res._mass_max, mass)
    res._gross += abs(inflow - res._inflow_prev)
    res._inflow_prev = inflow
    mh = abs(mass - res._m0 - inflow) / (res._mass_max + res._gross)
    res.mass_balance_handled = max(res.mass_balance_handled, mh)
    if not mh <= MASS_BALANCE_LIMIT:
        res.violate(n, "mass_balance_handled", f"|mass - initial - inflow| = {mh:.3g} of the gas "
                                               f"handled (largest content + gross inflow)")
    scale = rtol * max(abs(lo), abs(hi), 1.0)
    gap = float(st.gas_consistency_error()[0]) / scale
    res.gas_gap_rel = max(res.gas_gap_rel, gap)
    if not gap <= GAS_CONSISTENCY_LIMIT:
        res.violate(n, "gas_consistency", f"a cell's pressure is {gap * scale:.3g} Pa from the one "
                                          f"that holds its gas ({gap:.3g} x tol)")


# --- random cases (the command; the tests build cases with hypothesis) --------------------

def _log_uniform(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def random_schedule(rng, n_steps: int, style: str | None = None) -> tuple:
    """One inlet action per step. Styles: random switching, alternating extremes, suction."""
    style = style or rng.choice(["random", "alternate", "suction", "steps"])
    if style == "blocks":  # random actions held for 1..200 steps (long runs)
        out = []
        while len(out) < n_steps:
            out += [random_schedule(rng, 1, "random")[0]] * int(rng.integers(1, 201))
        return tuple(out[:n_steps])
    out = []
    for k in range(n_steps):
        if style == "alternate":
            out.append(("pressure", 1.0) if k % 2 == 0 else ("suction", 1e-6))
        elif style == "suction":
            out.append(("suction", float(10 ** rng.uniform(-9, 0))) if rng.random() < 0.7
                       else ("pressure", float(rng.uniform(0, 1))))
        elif style == "steps":
            out.append(("pressure", 1.0 if (k // max(1, n_steps // 4)) % 2 == 0 else 0.0))
        else:
            kind = INLET_ACTIONS[rng.integers(len(INLET_ACTIONS))]
            if kind == "pressure":
                val = float(rng.choice([0.0, 1.0, rng.uniform(0, 1)]))
            elif kind == "suction":
                val = float(10 ** rng.uniform(-9, 0))
            else:
                val = 0.0
            out.append((kind, val))
    return tuple(out)


def random_case(rng, n_steps: int, *, max_cells: int = 2000, reference: bool | None = None
                ) -> StressCase:
    """A case drawn over the whole parameter space of issue 8 (see the module docstring)."""
    model = MODELS[rng.integers(len(MODELS))]
    n_b = int(round(_log_uniform(rng, 1, 100)))
    cells = int(round(_log_uniform(rng, 10, max_cells)))
    if model == "resolved":
        cells = max(cells, 2 * n_b)
    if reference is None:
        reference = cells <= 60 and rng.random() < 0.3
    if reference:  # the numpy reference costs ~1 ms per step: keep its cases small
        cells = min(cells, 60)
        n_b = max(1, min(n_b, cells // 2))
    outlet = ("sealed", 0.0) if rng.random() < 0.7 else ("pressure", float(rng.uniform(-0.5, 1)))
    g = None if rng.random() < 0.5 else _log_uniform(rng, 1e-16, 1e-9)
    pi_E, pi_P = _log_uniform(rng, 1e-2, 1e4), _log_uniform(rng, 1e-2, 1e3)
    # at rest, partly filled, or partly evacuated (a fraction of the floor max(-Π_P, -Π_E))
    initial = float(rng.choice([0.0, 0.0, rng.uniform(0, 1),
                                rng.uniform(0, 0.999) * max(-pi_P, -pi_E)]))
    return StressCase(
        model=model, n_bladders=n_b, cells=cells, pi_E=pi_E, pi_P=pi_P,
        p_in=_log_uniform(rng, 1e3, 1e6), dt=_log_uniform(rng, 1e-5, 10.0),
        schedule=random_schedule(rng, n_steps), outlet=outlet,
        backend="reference" if reference else "numba",
        rtol=float(rng.choice([1e-3, 1e-4] if reference else [1e-3, 1e-4, 1e-6])), conductance=g,
        ramp=bool(rng.random() < 0.25), initial=initial,
    )


def long_case(rng, n_steps: int) -> StressCase:
    """A small, fast case for a long run: long-wave or uniform tube, 10-20 cells, random
    inlet actions held for 1-200 control steps of 1e-4..1e-2 s."""
    model = "longwave" if rng.random() < 0.5 else "uniform"
    return StressCase(model=model, n_bladders=10, cells=int(rng.integers(10, 21)),
                      pi_E=_log_uniform(rng, 1e-1, 1e3), pi_P=_log_uniform(rng, 1e-1, 1e2),
                      p_in=_log_uniform(rng, 1e4, 1e6), dt=_log_uniform(rng, 1e-4, 1e-2),
                      schedule=random_schedule(rng, n_steps, "blocks"), backend="numba",
                      rtol=1e-3)


def through_flow_case(n_steps: int, backend: str = "numba") -> StressCase:
    """Gas flowing through the Fig. 4 actuator with 1 mm connecting channels (issue 15 item
    4): inlet held at 1 bar, far end held at 0, ``n_steps`` control steps of 50 ms. About
    10^4 times the gas in the channel passes it every control step, so a bookkeeping sum
    that loses digits shows as a mass-balance drift growing with the steps (it reached
    4.4e-9 after 2e4 steps before the compensated sums and the separate linearised
    boundary corrections)."""
    return StressCase(model="resolved", n_bladders=10, cells=50, pi_E=0.5, pi_P=1.0, p_in=1e5,
                      dt=0.05, schedule=(("pressure", 1.0),) * n_steps,
                      outlet=("pressure", 0.0), backend=backend, rtol=1e-4,
                      r_channel=1e-3)


# --- environments -----------------------------------------------------------------------

ENV_IDS = ("PneuGym/BendReach-v0", "PneuGym/ValveReach-v0")
SOFT_RANDOM = dict(randomize_pi_e=(0.05, 20.0), randomize_pi_p=(0.05, 20.0),
                   randomize_viscosity=(0.2, 5.0), randomize_compliance=(0.5, 2.0))
#: (env id, action style, settings): each env under random, alternating-extreme,
#: out-of-range and held-supply actions, over default, long-wave, 10 bar, lagged-regulator,
#: long- and short-period and domain-randomised configurations.
ENV_SCENARIOS = (
    ("PneuGym/BendReach-v0", "random", {}),
    ("PneuGym/BendReach-v0", "alternate", {"p_max_pa": 1e6, "fluid_model": "longwave"}),
    ("PneuGym/BendReach-v0", "out_of_range", {"regulator_lag_s": 0.02, **SOFT_RANDOM}),
    ("PneuGym/BendReach-v0", "alternate", {"control_period_s": 1.0, "p_max_pa": 5e5,
                                           "randomize_pi_e": (0.05, 1.0)}),
    ("PneuGym/ValveReach-v0", "random", {}),
    ("PneuGym/ValveReach-v0", "alternate", {"p_max_pa": 1e6, **SOFT_RANDOM}),
    ("PneuGym/ValveReach-v0", "hold_supply", {"fluid_model": "longwave", "control_period_s": 1e-3}),
    ("PneuGym/ValveReach-v0", "random", {"control_period_s": 0.5, "p_max_pa": 1e6,
                                         "randomize_pi_e": (0.05, 1.0)}),
)


def scenario_label(k: int) -> str:
    env_id, style, _ = ENV_SCENARIOS[k]
    return f"E{k} {env_id.split('/')[-1]} {style}"


def scenario_settings(k: int) -> str:
    return ", ".join(f"{a}={b}" for a, b in ENV_SCENARIOS[k][2].items()) or "defaults"


def adversarial_actions(space, rng, n: int, style: str):
    """Actions for an env's action space: random, alternating extremes, out of range (Box:
    beyond [-1, 1] by up to 1e30, which the env clips), or the supply held open."""
    import gymnasium as gym

    out = []
    discrete = isinstance(space, gym.spaces.Discrete)
    for k in range(n):
        if discrete:
            if style == "alternate":
                a = space.start + (0 if k % 2 == 0 else space.n - 1)
            elif style == "hold_supply":
                a = space.start if k % 50 else space.start + 1
            else:
                a = int(space.sample())
            out.append(int(a))
            continue
        lo, hi = space.low, space.high
        if style == "alternate":
            a = lo if k % 2 == 0 else hi
        elif style == "out_of_range":
            a = np.where(rng.random(space.shape) < 0.5, lo - 10.0 ** rng.uniform(-3, 3),
                         hi + 10.0 ** rng.uniform(-3, 3))
            if k % 7 == 0:  # huge but finite in float32
                a = np.full(space.shape, 1e30 if k % 14 else -1e30)
        elif style == "hold_supply":
            a = hi
        else:
            a = rng.uniform(lo, hi)
        out.append(np.asarray(a, dtype=space.dtype))
    return out


def _bad_actions(space):
    """Actions the env must refuse with ValueError (non-finite; out of range for Discrete)."""
    import gymnasium as gym

    if isinstance(space, gym.spaces.Discrete):
        return [space.start + space.n, space.start - 1, 0.5, float("nan"), "supply"]
    return [np.full(space.shape, np.nan, dtype=space.dtype),
            np.full(space.shape, np.inf, dtype=space.dtype),
            np.full(space.shape, -np.inf, dtype=space.dtype)]


@dataclass
class EnvResult:
    label: str
    steps_run: int = 0
    episodes: int = 0
    violations: list = field(default_factory=list)
    bad_rejected: int = 0
    solver_work: int = 0
    seconds: float = 0.0

    def violate(self, step, name, detail):
        if len(self.violations) < 20:
            self.violations.append({"step": step, "invariant": name, "detail": detail})


def run_env(env_id: str, n_steps: int, style: str, seed: int = 0, settings: dict | None = None,
            bad_every: int = 500, progress=None, label: str | None = None) -> EnvResult:
    """Roll ``env_id`` for ``n_steps`` under ``style`` actions; check obs, reward and info.

    Every ``bad_every`` steps the env is also offered the actions it must refuse
    (:func:`_bad_actions`): each must raise ValueError and leave the env usable. Any other
    exception from ``step`` / ``reset`` is a violation, as is a non-finite observation,
    reward or info value, an observation outside the observation space, or reward terms
    that do not sum to the reward.
    """
    import gymnasium as gym

    import pneugym.envs  # noqa: F401  (registers the ids)

    settings = settings or {}
    tag = ",".join(f"{k}={v}" for k, v in settings.items())
    res = EnvResult(label or (f"{env_id.split('/')[-1]} {style}" + (f" [{tag}]" if tag else "")))
    t0 = time.perf_counter()
    env = gym.make(env_id, **settings)
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    try:
        obs, info = env.reset(seed=seed)
        res.episodes = 1
        _check_obs(res, 0, obs, env.observation_space)
        for k, a in enumerate(adversarial_actions(env.action_space, rng, n_steps, style)):
            if bad_every and k % bad_every == bad_every // 2:
                for bad in _bad_actions(env.action_space):
                    try:
                        env.step(bad)
                    except ValueError:
                        res.bad_rejected += 1
                    except Exception as exc:  # noqa: BLE001
                        res.violate(k, "bad_action", f"{bad!r}: {type(exc).__name__} (not ValueError): {exc}")
                    else:
                        res.violate(k, "bad_action", f"action {bad!r} accepted without ValueError")
            try:
                obs, reward, term, trunc, info = env.step(a)
            except Exception as exc:  # noqa: BLE001
                res.violate(k, "exception", f"step({a!r}) raised {type(exc).__name__}: {exc}")
                break
            res.steps_run = k + 1
            _check_obs(res, k, obs, env.observation_space)
            if not (isinstance(reward, (float, int, np.floating)) and math.isfinite(reward)):
                res.violate(k, "reward", f"reward {reward!r} not a finite number")
            terms = [v for key, v in info.items() if key.startswith("reward_")]
            if terms and not math.isclose(sum(terms), reward, rel_tol=1e-12, abs_tol=1e-12):
                res.violate(k, "reward", f"reward terms {terms} do not sum to {reward}")
            for key, v in info.items():
                if isinstance(v, (float, np.floating, np.ndarray)) and not np.all(np.isfinite(v)):
                    res.violate(k, "info", f"info[{key!r}] = {v}")
            if progress is not None:
                progress(1)
            if term or trunc:
                res.solver_work += sum(info.get("fluid_work", {}).values())
                obs, info = env.reset()
                res.episodes += 1
                _check_obs(res, k, obs, env.observation_space)
    except Exception as exc:  # noqa: BLE001 -- e.g. reset raising
        res.violate(res.steps_run, "exception", f"{type(exc).__name__}: {exc}")
    finally:
        env.close()
    res.seconds = time.perf_counter() - t0
    return res


def _check_obs(res, k, obs, space):
    if not np.all(np.isfinite(obs)):
        res.violate(k, "observation", f"non-finite observation {obs}")
    elif not space.contains(obs):
        res.violate(k, "observation", f"observation outside observation_space: {obs}")


# --- the summary table ------------------------------------------------------------------

INVARIANT_NAMES = ("finite", "floor", "max_principle", "mass_balance", "mass_balance_handled",
                   "gas_consistency", "newton", "exception", "solver_error", "valid_case")
COLUMNS = ("group", "cases", "control steps", "cases violating", "worst |mass balance|",
           "worst imbalance / gas handled", "worst gas gap (x tol)", "worst Newton it. / attempt",
           "worst excursion (x tol)", "worst excursion (Pa)", "rejected / accepted steps",
           "SolverErrors", "other exceptions", "stopped by --max-work")


def summarize(results: Sequence[CaseResult], env_results: Sequence[EnvResult] = ()) -> dict:
    """Rows per group plus a total, per-invariant counts, and every violation (JSON-ready)."""
    groups: dict[str, list] = {}
    for r in results:
        groups.setdefault(r.group, []).append(r)
    rows = []
    for name in sorted(groups) + ["total"]:
        rs = list(results) if name == "total" else groups[name]
        if not rs:
            continue
        rows.append({
            "group": name, "cases": len(rs), "control_steps": sum(r.steps_run for r in rs),
            "cases_violating": sum(bool(r.violations) for r in rs),
            "worst_mass_balance": max(r.mass_balance for r in rs),
            "worst_mass_balance_handled": max(r.mass_balance_handled for r in rs),
            "worst_gas_gap_rel": max(r.gas_gap_rel for r in rs),
            "worst_newton_per_attempt": max(r.newton_per_step for r in rs),
            "worst_newton_per_accepted": max(r.newton_per_accepted for r in rs),
            "worst_excursion_rel": max(r.excursion_rel for r in rs),
            "worst_excursion_pa": max(r.excursion_pa for r in rs),
            "worst_stepper_overshoot_pa": max(r.stepper_overshoot_pa for r in rs),
            "rejected": sum(r.rejected for r in rs), "accepted": sum(r.steps for r in rs),
            "solver_errors": sum(r.solver_error is not None for r in rs),
            "exceptions": sum(r.exception is not None for r in rs),
            "truncated": sum(r.truncated for r in rs),
            "seconds": sum(r.seconds for r in rs),
        })
    by_invariant = {name: sum(any(v["invariant"] == name for v in r.violations) for r in results)
                    for name in INVARIANT_NAMES}
    envs = [{"env": e.label, "steps": e.steps_run, "episodes": e.episodes,
             "violations": len(e.violations), "bad_actions_rejected": e.bad_rejected,
             "seconds": e.seconds} for e in env_results]
    bad = [{"case": r.label, **v} for r in results for v in r.violations[:3]]
    bad += [{"case": e.label, **v} for e in env_results for v in e.violations[:3]]
    errors = [{"case": r.label, "message": r.solver_error} for r in results if r.solver_error]
    return {"rows": rows, "cases_by_invariant": by_invariant, "envs": envs,
            "violations": bad, "solver_errors": errors}


def _fmt_row(r: dict) -> list[str]:
    return [r["group"], str(r["cases"]), str(r["control_steps"]), str(r["cases_violating"]),
            f"{r['worst_mass_balance']:.1e}", f"{r['worst_mass_balance_handled']:.1e}",
            f"{r['worst_gas_gap_rel']:.1e}",
            f"{r['worst_newton_per_attempt']:.2f}", f"{r['worst_excursion_rel']:.1e}",
            f"{r['worst_excursion_pa']:.1e}", f"{r['rejected']} / {r['accepted']}",
            str(r["solver_errors"]), str(r["exceptions"]), str(r["truncated"])]


def _env_rows(summary):
    rows = [["env scenario", "steps", "episodes", "violations",
             "refused actions (ValueError)", "s"]]
    return rows + [[e["env"], str(e["steps"]), str(e["episodes"]), str(e["violations"]),
                    str(e["bad_actions_rejected"]), f"{e['seconds']:.1f}"] for e in summary["envs"]]


def format_table(summary: dict, markdown: bool = False, *, details: bool = True) -> str:
    out = [_table([list(COLUMNS)] + [_fmt_row(r) for r in summary["rows"]], markdown)]
    counts = summary["cases_by_invariant"]
    out.append(_table([["invariant", "cases violating"]]
                      + [[k, str(v)] for k, v in counts.items()], markdown))
    if summary["envs"]:
        out.append(_table(_env_rows(summary), markdown))
    if details and summary["violations"]:
        out.append("Violations (first 3 per case, first 25 shown):\n" + "\n".join(
            f"- {v['case']} step {v['step']}: {v['invariant']}: {v['detail']}"
            for v in summary["violations"][:25]))
    return "\n\n".join(out)


def _table(rows, markdown):
    if markdown:
        rows = [[c.replace("|", "\\|") for c in r] for r in rows]
        head = "| " + " | ".join(rows[0]) + " |"
        sep = "|" + "|".join("---" for _ in rows[0]) + "|"
        return "\n".join([head, sep] + ["| " + " | ".join(r) + " |" for r in rows[1:]])
    w = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(r))
                     for r in rows)


# --- the command ------------------------------------------------------------------------

def add_arguments(parser) -> None:
    parser.add_argument("--cases", type=int, default=150,
                        help="random fluid cases over the whole parameter space (default 150)")
    parser.add_argument("--steps", type=int, default=20,
                        help="control steps per random case (default 20)")
    parser.add_argument("--long-cases", type=int, default=3,
                        help="long runs (small grids, random inlet actions held 1-200 steps; "
                             "from 2 on, the last is the through-flow run: 1 mm channels, 1 bar "
                             "to a far end held at 0; default 3)")
    parser.add_argument("--long-steps", type=int, default=100_000,
                        help="control steps per long run (default 100000)")
    parser.add_argument("--env-steps", type=int, default=10_000,
                        help=f"steps per environment scenario ({len(ENV_SCENARIOS)} scenarios; "
                             "default 10000, at most 100000; 0 skips the environments)")
    parser.add_argument("--max-cells", type=int, default=2000,
                        help="largest grid of a random case (default 2000)")
    parser.add_argument("--max-work", type=int, default=30_000,
                        help="stop a random case after this many internal solver steps "
                             "(default 30000; 2000 cells at rtol 1e-6 take 1e5 per control step)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--json", metavar="FILE", help="write the summary, every violation "
                                                       "and the failing cases here")
    parser.add_argument("--markdown", metavar="FILE",
                        help="also write the report as markdown (e.g. docs/stress.md)")


def run(args) -> int:
    """``pneugym bench stress``: returns 0 when no invariant was violated, else 1."""
    from tqdm import tqdm

    from pneugym.errors import check_int

    n_cases = check_int("cases", args.cases, 0)
    n_steps = check_int("steps", args.steps, 1)
    n_long = check_int("long-cases", args.long_cases, 0)
    long_steps = check_int("long-steps", args.long_steps, 1)
    env_steps = check_int("env-steps", args.env_steps, 0, 100_000)

    max_cells = check_int("max-cells", args.max_cells, 10)
    max_work = check_int("max-work", args.max_work, 1)
    from pneugym.outputs import prepare_output, write_text

    # check the output files before hours of work, not after
    json_path = None if args.json is None else prepare_output(args.json, "--json")
    md_path = None if args.markdown is None else prepare_output(args.markdown, "--markdown")
    rng = np.random.default_rng(args.seed)
    started = time.perf_counter()
    results: list[CaseResult] = []
    failing_cases = []
    env_results: list[EnvResult] = []

    def record(case, r):
        results.append(r)
        if r.violations or r.solver_error:
            failing_cases.append({**case.summary(), "label": r.label, "schedule":
                                  list(case.schedule) if case.n_steps <= 100 else "(long)"})

    # three progress bars: random cases (one tick a case), long runs and environments
    # (one tick a step)
    with tqdm(total=n_cases, unit="case", desc="random cases", mininterval=0.5) as bar:
        for _ in range(n_cases):
            case = random_case(rng, n_steps, max_cells=max_cells)
            bar.set_postfix_str(f"{case.model}/{case.backend} {case.cells} cells", refresh=False)
            record(case, run_case(case, max_work=max_work))
            bar.update(1)
    if n_long:
        with tqdm(total=n_long * long_steps, unit="step", desc="long runs", mininterval=0.5,
                  unit_scale=True) as bar:
            for k in range(n_long):
                through = n_long >= 2 and k == n_long - 1
                case = through_flow_case(long_steps) if through else long_case(rng, long_steps)
                r = run_case(case, group="through-flow" if through else "long runs",
                             progress=bar.update)
                bar.update(case.n_steps - r.steps_run)
                record(case, r)
    if env_steps:
        with tqdm(total=env_steps * len(ENV_SCENARIOS), unit="step", desc="environments",
                  mininterval=0.5, unit_scale=True) as bar:
            for k, (env_id, style, settings) in enumerate(ENV_SCENARIOS):
                bar.set_postfix_str(scenario_label(k), refresh=False)
                e = run_env(env_id, env_steps, style, seed=args.seed + k, settings=settings,
                            progress=bar.update, label=scenario_label(k))
                bar.update(env_steps - e.steps_run)
                env_results.append(e)
    summary = summarize(results, env_results)
    summary["command"] = (f"pneugym bench stress --cases {n_cases} --steps {n_steps} "
                          f"--long-cases {n_long} --long-steps {long_steps} --env-steps "
                          f"{env_steps} --max-cells {max_cells} --max-work {max_work} "
                          f"--seed {args.seed}")
    summary["seconds"] = time.perf_counter() - started
    summary["code"] = _code_version()
    summary["failing_cases"] = failing_cases
    print(format_table(summary))
    print(f"\n{summary['command']}: {summary['seconds']:.0f} s")
    if json_path is not None:
        write_text(json_path, json.dumps(summary, indent=1, default=str))
    if md_path is not None:
        write_text(md_path, markdown_report(summary))
    bad = any(r["cases_violating"] for r in summary["rows"]) or any(e["violations"] for e in summary["envs"])
    return 1 if bad else 0


def _code_version() -> str:
    """git commit of the checkout, and whether the fluid/env code differs from it."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, text=True,
                              capture_output=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "pneugym/fluid",
                                "pneugym/envs"], cwd=root, text=True, capture_output=True,
                               timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if not head:
        return "unknown"
    files = sorted({line[3:].strip() for line in dirty.splitlines() if line.strip()})
    return head + (f" + uncommitted changes in {', '.join(files)}" if files else "")


def markdown_report(summary: dict) -> str:
    """The markdown report (docs/stress.md): the command, the tables, the definitions."""
    doc = (__doc__ or "").split("Parameter mapping", 1)[1]
    parts = [
        "# Numerical stability stress results\n",
        f"Measured with `{summary['command']}` ({summary['seconds']:.0f} s, code "
        f"{summary.get('code', 'unknown')}). Written by the "
        "command (`--markdown`); rerun it to refresh. Every case and action stream is drawn "
        "from the seed, so the run is reproducible.\n",
        "## Fluid stepper\n",
        _table([list(COLUMNS)] + [_fmt_row(r) for r in summary["rows"]], True) + "\n",
        "Groups are model/backend for the random cases (`uniform` is a straight tube, "
        "`SegmentedChannel.uniform`); *long runs* are 1e5-step cases; *through-flow* is "
        "the last long run when there are two or more: gas held at 1 bar flowing through the "
        "Fig. 4 actuator with 1 mm channels to a far end held at 0 (`through_flow_case`), "
        "10^4 times its content passing every control step. *cases violating*: "
        "cases with at least one failed invariant check; *worst |mass balance|*: largest "
        "|mass_balance_error()| = |mass - initial - inflow| / max(initial, current mass) after any control "
        f"step (limit {MASS_BALANCE_LIMIT:g}); *imbalance / gas handled*: the same imbalance "
        "over the largest gas content so far plus the gross net inflow; *gas gap*: "
        "largest gas_consistency_error() over rtol x the pressure scale (limit "
        f"{GAS_CONSISTENCY_LIMIT:g}); *Newton it. / "
        "attempt*: largest Newton iterations per internal step attempt within one control "
        f"step (two stages; limit {NEWTON_PER_ATTEMPT_LIMIT}); *excursion*: largest distance "
        "of any cell beyond the range of the initial state and every boundary value so far, "
        "as a multiple of the tolerance below and in Pa; *rejected / accepted*: internal "
        "steps; *other exceptions*: anything but SolverError out of `advance`.\n",
        _table([["invariant", "cases violating"]]
               + [[k, str(v)] for k, v in summary["cases_by_invariant"].items()], True) + "\n",
    ]
    if summary["envs"]:
        parts += ["## Environments\n", _table(_env_rows(summary), True) + "\n",
                  "Settings of each scenario (`gym.make(id, **settings)`); every 500 steps the "
                  "env is also offered NaN/inf actions (Box) or -1, 3, 0.5, NaN, 'supply' "
                  "(Discrete), each of which must raise ValueError and leave the env usable:\n",
                  "\n".join(f"- E{k}: {scenario_settings(k)}" for k in range(len(ENV_SCENARIOS)))
                  + "\n"]
    if summary["violations"]:
        parts += ["## Violations (first 3 per case, first 60)\n", "\n".join(
            f"- {v['case']} step {v['step']}: {v['invariant']}: {v['detail']}"
            for v in summary["violations"][:60]) + "\n"]
    if summary["solver_errors"]:
        parts += ["## SolverErrors\n", "\n".join(f"- {e['case']}: {e['message']}"
                                                 for e in summary["solver_errors"][:40]) + "\n"]
    parts += ["## Reading the mass balance\n",
              "The stepper carries each cell's gas, not its pressure, as the conserved state "
              "and updates it with the same stage fluxes that enter the cumulative inflow, so "
              "`|mass balance|` is round-off of those additions. (Up to commit 3e777cb the gas "
              "was recomputed from the pressures after every step, and the Newton residual "
              "left in the stiff channel cells added up to 1.1e-7 in soft tubes and with "
              "through-flow.) Since issue 15 the cell gas and the inflow are compensated "
              "(double-double) sums, and a Newton update accepted on linearised fluxes hands "
              "its boundary corrections on apart from the boundary fluxes (added to an inlet "
              "flux 10^4 times the channel's gas they were rounded away: a drift of 4.4e-9 "
              "after 2e4 through-flow steps, 6e-4 in an 810-bar fill against a held far "
              "end); docs/solver-limits.md says exactly what the figure measures. "
              "*gas gap* is what the pressures owe the carried gas, "
              "`gas_consistency_error()` as a multiple of the tolerance: round-off of the stiff "
              "face fluxes, which does not add up over steps. Minimal reproducers of the bugs "
              "these runs found are in `tests/stress/test_known_bugs.py`.\n",
              "## Parameter mapping and invariants\n", "Parameter mapping" + doc]
    return "\n".join(parts)
