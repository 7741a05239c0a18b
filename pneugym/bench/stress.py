"""Numerical stability stress runs of the fluid stepper and the environments.

The run is split in layers: :mod:`~pneugym.bench.stress_cases` (the *cases*: one random
actuator, gas, grid, control step and inlet schedule; the env scenarios),
:mod:`~pneugym.bench.stress_measure` (the runs, checked on every control step by
:func:`pneugym.testing.check_stepper`) and :mod:`~pneugym.bench.stress_report` (the summary,
tables and markdown report); this module is what ``pneugym bench stress`` calls (its options
are in :mod:`pneugym.commands._bench_stress`). ``tests/stress/`` drives the same code with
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

from __future__ import annotations

import json

from pneugym.bench.stress_cases import (
    BACKENDS,
    ENV_IDS,
    ENV_SCENARIOS,
    INLET_ACTIONS,
    MODELS,
    NETWORK_BRANCHES,
    NETWORK_SOURCES,
    NetworkCase,
    StressCase,
    adversarial_actions,
    apply_action,
    bad_actions,
    build_grid,
    build_stepper,
    long_case,
    random_case,
    random_network_case,
    random_schedule,
    scenario_label,
    scenario_settings,
    through_flow_case,
    youngs_modulus,
)
from pneugym.bench.stress_measure import (
    CaseResult,
    EnvResult,
    Measured,
    measure,
    run_case,
    run_env,
    run_network_case,
)
from pneugym.bench.stress_report import COLUMNS, INVARIANT_NAMES, format_table, markdown_report, summarize
from pneugym.commands._bench_stress import add_arguments
from pneugym.testing.stepper_checks import (
    GAS_CONSISTENCY_LIMIT,
    MASS_BALANCE_LIMIT,
    NEWTON_PER_ATTEMPT_LIMIT,
    ROUNDOFF,
)


def run(args) -> int:
    """``pneugym bench stress`` (``args`` from :func:`add_arguments`): check the budget and the
    output files, measure, print the tables, write JSON / markdown; 0 when no invariant was
    violated, else 1."""
    from pneugym.errors import check_int
    from pneugym.outputs import prepare_output, write_text

    budget = dict(n_cases=check_int("cases", args.cases, 0), n_steps=check_int("steps", args.steps, 1),
                  n_long=check_int("long-cases", args.long_cases, 0),
                  long_steps=check_int("long-steps", args.long_steps, 1),
                  env_steps=check_int("env-steps", args.env_steps, 0, 100_000),
                  max_cells=check_int("max-cells", args.max_cells, 10),
                  max_work=check_int("max-work", args.max_work, 1),
                  n_networks=check_int("networks", args.networks, 0, 100_000))
    # check the output files before hours of work, not after
    json_path = None if args.json is None else prepare_output(args.json, "--json")
    md_path = None if args.markdown is None else prepare_output(args.markdown, "--markdown")
    m = measure(**budget, seed=args.seed)
    summary = summarize(m.results, m.env_results)
    b = budget
    summary["command"] = (f"pneugym bench stress --cases {b['n_cases']} --steps {b['n_steps']} "
                          f"--long-cases {b['n_long']} --long-steps {b['long_steps']} --env-steps "
                          f"{b['env_steps']} --networks {b['n_networks']} --max-cells {b['max_cells']} "
                          f"--max-work {b['max_work']} --seed {args.seed}")
    summary["seconds"] = m.seconds
    summary["code"] = _code_version()
    summary["failing_cases"] = m.failing_cases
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
                                "pneugym/envs", "pneugym/network"], cwd=root, text=True, capture_output=True,
                               timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if not head:
        return "unknown"
    files = sorted({line[3:].strip() for line in dirty.splitlines() if line.strip()})
    return head + (f" + uncommitted changes in {', '.join(files)}" if files else "")


__all__ = ["BACKENDS", "COLUMNS", "NETWORK_BRANCHES", "NETWORK_SOURCES", "NetworkCase", "random_network_case",
           "run_network_case", "ENV_IDS", "ENV_SCENARIOS", "GAS_CONSISTENCY_LIMIT", "INLET_ACTIONS",
           "INVARIANT_NAMES", "MASS_BALANCE_LIMIT", "MODELS", "NEWTON_PER_ATTEMPT_LIMIT", "ROUNDOFF",
           "CaseResult", "EnvResult", "Measured", "StressCase", "add_arguments", "adversarial_actions",
           "apply_action", "bad_actions", "build_grid", "build_stepper", "format_table", "long_case",
           "markdown_report", "measure", "random_case", "random_schedule", "run", "run_case", "run_env",
           "scenario_label", "scenario_settings", "summarize", "through_flow_case", "youngs_modulus"]
