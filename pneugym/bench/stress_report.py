"""The stress runs' analysis and report: per-group worst values, tables, the markdown report.

:func:`summarize` (analyse) reduces the :class:`~pneugym.bench.stress_measure.CaseResult` and
:class:`~pneugym.bench.stress_measure.EnvResult` lists to JSON-ready rows; :func:`format_table`
and :func:`markdown_report` (report) print them with the report kit
(:mod:`pneugym.report`).
"""

from __future__ import annotations

from typing import Sequence

from pneugym.bench.stress_cases import ENV_SCENARIOS, scenario_settings
from pneugym.bench.stress_measure import CaseResult, EnvResult
from pneugym.report import markdown_table, text_table
from pneugym.testing.stepper_checks import GAS_CONSISTENCY_LIMIT, LAWS, MASS_BALANCE_LIMIT, NEWTON_PER_ATTEMPT_LIMIT

#: Every invariant a case can violate: the stepper's laws (pneugym.testing.LAWS), then the
#: run's own (exception, solver_error, valid_case: see stress_measure.run_case).
INVARIANT_NAMES = tuple(LAWS) + ("exception", "solver_error", "valid_case")
COLUMNS = ("group", "cases", "control steps", "cases violating", "worst |mass balance|",
           "worst imbalance / gas handled", "worst gas gap (x tol)", "worst Newton it. / attempt",
           "worst excursion (x tol)", "worst excursion (Pa)", "rejected / accepted steps",
           "SolverErrors", "other exceptions", "stopped by --max-work")

#: The section of docs/stress.md on checking a user's own stepper (pneugym.testing).
CHECKING_YOUR_STEPPER = """## Checking your own stepper

The invariants below are a public checker, `pneugym.testing.check_stepper` (shaped like
Stable-Baselines3's `check_env`: one small check per law, each with a message naming it).
Take a snapshot before a step, advance, and check:

```python
from pneugym.fluid import BladderActuator, FluidStepper
from pneugym.testing import GasLedger, StepperSnapshot, check_stepper

stepper = FluidStepper([BladderActuator().grid()] * 4, rtol=1e-4)   # the stepper to check
ledger = GasLedger.start(stepper)            # optional: mass balance over the gas handled
for p in (5e4, 1e5, 0.0):                    # inlet pressures, Pa gauge
    stepper.set_inlet("pressure", pressure=p)
    before = StepperSnapshot.take(stepper)
    stepper.advance(0.05)                    # s
    check_stepper(stepper, before, ledger=ledger)   # raises InvariantError naming each law
```

The laws (`pneugym.testing.LAWS`): `finite`; `floor` (absolute pressure positive, above the
collapse pressure, docs/model.md C9); `max_principle` (no cell beyond the range of the state
before the step and the boundary values that drove it, or `bounds=(lo, hi)`, plus the
tolerance below); `mass_balance` (<= 1e-10 of the gas); `mass_balance_handled` (with a
ledger); `gas_consistency`; `newton` (iterations per attempt, one jacobian per iteration,
counters never decrease). `raise_on_violation=False` returns the `StepCheck` (violations and
worst values) instead; `laws=[...]` checks a subset; batched steppers are checked per channel
and a message names the channel. This page's runs call the same function after every control
step, against the range since the start of the case.
"""


#: What the report defines, after its heading "Parameter mapping": the parameter mapping
#: (Eq. 29), the invariants, the cases and the networks of the stress runs.
DEFINITIONS = """ (Eq. 29). Geometry is fixed -- the paper's Fig. 4 actuator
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

Invariants (checked after every control step; a violation is recorded with its step; the
first seven are the laws of :func:`pneugym.testing.check_stepper`):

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
what it holds: the mass balance over a long run.

Networks (``--networks N``; group *networks*): :func:`random_network_case` draws a
pressure source, a lagged regulator or a small tank (which runs empty), a supply tube of
1 cm - 2 m (0.5-2 mm bore, rigid or with a polyurethane wall), a 3/2 valve with a random
schedule (ISO 6358 C and b, choked at bar-level drops and laminar near equilibrium, or a
linear conductance), a manifold with no volume or 0.1-10 uL, and 1-8 Fig. 4 actuators of 1-10
bladders, each on the manifold directly or behind a tube, an orifice, a check valve or a
scheduled 2/2 valve, sometimes a leak to the atmosphere; control steps of 1e-3..0.2 s, rtol
1e-3 or 1e-4, from rest. :func:`run_network_case` checks after every control step ``finite``,
``floor``, ``max_principle`` (the range of the rest state, the sources and the tanks' initial
pressures, with the tolerance above), ``mass_balance`` (<= 1e-10 of the initial gas),
``gas_consistency`` (the network stepper's relative gap <= rtol), ``newton`` and
``exception``; the Newton iterations per attempt and the most in one step are reported.
"""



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
    """The summary's tables (fluid groups, cases per invariant, environments) and the first
    violations, as aligned text or (``markdown``) markdown."""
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


def _table(rows, markdown: bool) -> str:
    """``rows[0]`` is the header: a markdown table or aligned text (the report kit)."""
    return (markdown_table if markdown else text_table)(rows[0], rows[1:])


def markdown_report(summary: dict) -> str:
    """The markdown report (docs/stress.md): the command, the tables, the definitions (the
    parameter mapping and invariants, :data:`DEFINITIONS`)."""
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
    parts += [CHECKING_YOUR_STEPPER, "## Reading the mass balance\n",
              "The stepper carries each cell's gas, not its pressure, as the conserved state "
              "and updates it with the same stage fluxes that enter the cumulative inflow, so "
              "`|mass balance|` is round-off of those additions. (Up to commit 3e777cb the gas "
              "was recomputed from the pressures after every step, and the Newton residual "
              "left in the stiff channel cells added up to 1.1e-7 in soft tubes and with "
              "through-flow.) Since then the cell gas and the inflow are compensated "
              "(double-double) sums, and a Newton update accepted on linearised fluxes hands "
              "its boundary corrections on apart from the boundary fluxes (added to an inlet "
              "flux 10^4 times the channel's gas they were rounded away: a drift of 4.4e-9 "
              "after 2e4 through-flow steps, 6e-4 in an 810-bar fill against a held far "
              "end); docs/solver-limits.md says exactly what the figure measures. "
              "*gas gap* is what the pressures owe the carried gas, "
              "`gas_consistency_error()` as a multiple of the tolerance: round-off of the stiff "
              "face fluxes, which does not add up over steps. Minimal reproducers of the bugs "
              "these runs found are in `tests/stress/test_known_bugs.py`.\n",
              "## Parameter mapping and invariants\n", "Parameter mapping" + DEFINITIONS]
    return "\n".join(parts)
