"""``pneugym baselines report``: docs/benchmark.md's tables from the saved per-episode records."""

import json
from pathlib import Path

import numpy as np
import pytest

from pneugym.cli import main
from pneugym.errors import ParameterError
from pneugym.experiments import benchmark_report as br

ROOT = Path(__file__).resolve().parents[1]


def _summary(rets, seeds=None, ms=None):
    seeds = range(len(rets)) if seeds is None else seeds
    return {"return_mean": float(np.mean(rets)), "compute_ms_per_step": ms,
            "per_episode": [{"seed": s, "return": float(r)} for s, r in zip(seeds, rets)]}


def _write(folder, name, policies):
    (folder / name).write_text(json.dumps({"policies": policies}))


@pytest.mark.parametrize("agent, base, expected", [
    # a few large wins, most episodes lost: the mean and its interval favour the agent,
    # but it does not win most episodes -> ties, never beats
    (np.r_[np.full(10, 5.0), np.full(90, -0.1)], np.zeros(100), "ties"),
    (np.full(100, 0.1) + 0.01 * np.sin(np.arange(100)), np.zeros(100), "beats"),
    (-np.full(100, 0.1) + 0.01 * np.sin(np.arange(100)), np.zeros(100), "loses"),
    # the mirror: the interval is below zero, but the agent wins most episodes -> ties
    (np.r_[np.full(60, 0.01), np.full(40, -1.0)], np.zeros(100), "ties"),
    # wins most, mean up, but the interval straddles zero -> ties
    (np.r_[np.full(60, 1.0), np.full(40, -1.4)], np.zeros(100), "ties"),
])
def test_verdict_needs_the_interval_and_most_wins(agent, base, expected):
    mean, ci, _, wins, n = br.paired(agent, base)
    assert br.verdict(mean, ci, wins, n) == expected


def test_ties_when_the_mean_is_up_but_most_episodes_are_lost(tmp_path):
    """The rule, end to end: a row whose agent wins big in 10 episodes and loses the other 90."""
    agent = np.r_[np.full(10, 5.0), np.full(90, -0.1)] - 1.0
    _write(tmp_path, "t.json", {"a": _summary(agent), "b": _summary(np.full(100, -1.0)),
                                "weak": _summary(np.full(100, -3.0)),
                                "mpc": _summary(np.full(100, -0.5), ms=12.0)})
    row = br.Row("`T`", ("t.json", "absent.json"), ("a",), ("weak", "b"), "mpc")
    cells = br.row_cells(row, tmp_path)
    assert cells[3].startswith("b ")  # the best baseline by mean, not the first named
    assert cells[6] == "10 / 100" and cells[7] == "ties"
    assert "12.0 ms/step" in cells[8] and "ahead in 100 / 100" in cells[8]


def test_rows_refuse_records_of_other_seeds(tmp_path):
    _write(tmp_path, "a.json", {"a": _summary([1.0, 2.0])})
    _write(tmp_path, "b.json", {"b": _summary([1.0, 2.0], seeds=[5, 6])})
    with pytest.raises(ParameterError, match="other seeds"):
        br.load_records(tmp_path, ("a.json", "b.json"))


def test_report_writes_between_the_markers_and_check_says_when_stale(tmp_path):
    _write(tmp_path, "bench_valvereach.json", {"valvereach_ppo": _summary(np.full(4, -1.0)),
                                               "pid": _summary(np.full(4, -2.0))})
    page = tmp_path / "page.md"
    page.write_text("before\n<!-- report: main -->\nstale\n<!-- /report: main -->\nafter\n")
    argv = ["baselines", "report", "--results", str(tmp_path), "--page", str(page)]
    assert main([*argv, "--check"]) == 1
    assert main(argv) == 0
    text = page.read_text()
    assert text.startswith("before\n") and text.endswith("after\n") and "stale" not in text
    assert "| `ValveReach-v0` | registered | PPO −1.000" not in text  # minus signs are ASCII
    assert "| `ValveReach-v0` | registered | PPO -1.000 ± 0.000 |" in text
    assert "| **beats** |" in text
    assert main([*argv, "--check"]) == 0


def test_the_committed_page_is_what_the_committed_records_give():
    assert br.report(ROOT / "docs" / "benchmark.md", ROOT / "train" / "results", check=True), (
        "docs/benchmark.md's tables differ from train/results: run `pneugym baselines report`")


def test_every_record_the_tables_name_is_committed_and_every_row_is_written():
    """A row whose record went missing would silently drop out of the page."""
    for name, rows in br.TABLES.items():
        for row in rows:
            for f in row.files:
                assert (ROOT / "train" / "results" / f).is_file(), f"{name}: {f}"
            cells = br.row_cells(row, ROOT / "train" / "results")
            assert cells is not None, f"{name}: {row.task}"
            labels = set(br.load_records(ROOT / "train" / "results", row.files))
            named = set(row.agents) | set(row.baselines) | ({row.privileged} - {None})
            assert named <= labels, f"{name}: {row.task}: {sorted(named - labels)}"
