"""``pneugym bench stress`` (the options of pneugym.commands._bench_stress, pneugym.bench.stress.run)
on a tiny budget."""

from __future__ import annotations

import argparse
import json

import pytest

from pneugym.bench import stress
from pneugym.commands._bench_stress import add_arguments
from pneugym.errors import ParameterError


def _args(*argv):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(list(argv))


def test_defaults_are_the_documented_ones():
    a = _args()
    assert (a.cases, a.steps, a.long_cases, a.long_steps, a.env_steps, a.networks) == (
        150, 20, 3, 100_000, 10_000, 20)


def test_tiny_run_writes_json_and_markdown(tmp_path, capsys):
    js, md = tmp_path / "s.json", tmp_path / "s.md"
    rc = stress.run(_args("--cases", "3", "--steps", "3", "--long-cases", "1", "--long-steps",
                          "50", "--env-steps", "30", "--networks", "1", "--max-cells", "40", "--seed", "3",
                          "--json", str(js), "--markdown", str(md)))
    out = capsys.readouterr().out
    summary = json.loads(js.read_text())
    total = summary["rows"][-1]
    assert total["group"] == "total" and total["cases"] == 5
    assert [r["cases"] for r in summary["rows"] if r["group"] == "networks"] == [1]
    assert total["control_steps"] <= 3 * 3 + 50 + 3
    assert set(summary["cases_by_invariant"]) == set(stress.INVARIANT_NAMES)
    assert len(summary["envs"]) == len(stress.ENV_SCENARIOS)
    assert all(e["steps"] == 30 for e in summary["envs"])
    violated = any(r["cases_violating"] for r in summary["rows"]) or any(
        e["violations"] for e in summary["envs"])
    assert rc == (1 if violated else 0)
    for col in ("worst |mass balance|", "worst Newton it. / attempt", "worst excursion (x tol)",
                "SolverErrors", "rejected / accepted steps"):
        assert col in out and col in md.read_text()
    assert "pneugym bench stress --cases 3" in md.read_text()


def test_bad_budget_is_a_parameter_error():
    with pytest.raises(ParameterError, match="env-steps"):
        stress.run(_args("--env-steps", "200000"))
    with pytest.raises(ParameterError, match="steps"):
        stress.run(_args("--steps", "0"))


def test_random_cases_cover_the_space():
    import numpy as np

    rng = np.random.default_rng(1)
    cases = [stress.random_case(rng, 5) for _ in range(300)]
    assert {c.model for c in cases} == set(stress.MODELS)
    assert {c.backend for c in cases} == {"numba", "reference"}
    pe = [c.pi_E for c in cases]
    pp = [c.pi_P for c in cases]
    assert min(pe) < 0.03 and max(pe) > 3e3 and min(pp) < 0.03 and max(pp) > 300
    assert max(c.cells for c in cases) > 1000 and min(c.cells for c in cases) <= 12
    assert max(c.n_bladders for c in cases) >= 80 and min(c.n_bladders for c in cases) == 1
    assert min(c.dt for c in cases) < 3e-5 and max(c.dt for c in cases) > 3.0
    assert max(c.p_in for c in cases) > 5e5
    kinds = {a[0] for c in cases for a in c.schedule}
    assert kinds == set(stress.INLET_ACTIONS)
    assert all(c.cells <= 60 for c in cases if c.backend == "reference")
