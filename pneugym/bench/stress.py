"""Numerical stability stress runs of the fluid stepper and the environments.

The run is split in layers: :mod:`~pneugym.bench.stress_cases` (the *cases*: one random
actuator, gas, grid, control step and inlet schedule; the env scenarios),
:mod:`~pneugym.bench.stress_measure` (the runs, checked on every control step by
:func:`pneugym.testing.check_stepper`) and :mod:`~pneugym.bench.stress_report` (the summary,
tables and markdown report); this module is what ``pneugym bench stress`` calls (its options
are in :mod:`pneugym.commands._bench_stress`). ``tests/stress/`` drives the same code with
hypothesis at a modest example count; the command samples many more cases (numpy
generator, fixed seed) plus 1e5-step runs and 1e5-step environment rollouts.

The definitions -- the parameter mapping (Eq. 29), the invariants checked after every
control step, the cases and the networks -- are :data:`~pneugym.bench.stress_report.DEFINITIONS`
(the report prints them).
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
from pneugym.bench.stress_report import (
    COLUMNS,
    DEFINITIONS,
    INVARIANT_NAMES,
    format_table,
    markdown_report,
    summarize,
)
from pneugym.testing.stepper_checks import (
    GAS_CONSISTENCY_LIMIT,
    MASS_BALANCE_LIMIT,
    NEWTON_PER_ATTEMPT_LIMIT,
    ROUNDOFF,
)


def run(args) -> int:
    """``pneugym bench stress`` (``args``: any object with the attributes of the options of
    :func:`pneugym.commands._bench_stress.add_arguments`): check the budget and the output
    files, measure, print the tables, write JSON / markdown; 0 when no invariant was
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
           "CaseResult", "DEFINITIONS", "EnvResult", "Measured", "StressCase", "adversarial_actions",
           "apply_action", "bad_actions", "build_grid", "build_stepper", "format_table", "long_case",
           "markdown_report", "measure", "random_case", "random_schedule", "run", "run_case", "run_env",
           "scenario_label", "scenario_settings", "summarize", "through_flow_case", "youngs_modulus"]
