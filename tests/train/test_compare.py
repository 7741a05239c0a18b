"""train/compare.py: paired differences per seed and their 95 % interval."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "train"))
import compare  # noqa: E402


def _summary(returns, seeds):
    r = np.asarray(returns, float)
    return {"return_mean": r.mean(), "return_ci95": 1.96 * r.std(ddof=1) / np.sqrt(r.size),
            "tracking_error_mean": 0.01, "final_distance_mean": 0.02, "unsettled_fraction": 0.0,
            "compute_ms_per_step": None,
            "per_episode": [{"seed": s, "return": float(x)} for s, x in zip(seeds, r)]}


def test_paired_difference_is_the_mean_of_per_seed_differences(tmp_path):
    rng = np.random.default_rng(0)
    base = rng.normal(-3.0, 1.0, 50)
    a, b = base + 0.5 + rng.normal(0, 0.1, 50), base
    path = tmp_path / "e.json"
    path.write_text(json.dumps({"policies": {"agent": _summary(a, range(50)),
                                             "pid": _summary(b, range(50))}}))
    pols = compare.load([path])
    mean, ci, wins, n = compare.paired(pols["agent"], pols["pid"])
    d = a - b
    assert mean == pytest.approx(d.mean()) and ci == pytest.approx(1.96 * d.std(ddof=1) / np.sqrt(50))
    assert (wins, n) == (int((d > 0).sum()), 50)
    assert "+0.5" in compare.table(pols, "agent") or "+0.4" in compare.table(pols, "agent")


def test_files_with_other_seeds_are_refused(tmp_path):
    p1, p2 = tmp_path / "a.json", tmp_path / "b.json"
    p1.write_text(json.dumps({"policies": {"x": _summary([1.0, 2.0], [0, 1])}}))
    p2.write_text(json.dumps({"policies": {"y": _summary([1.0, 2.0], [5, 6])}}))
    with pytest.raises(SystemExit, match="other seeds"):
        compare.load([p1, p2])


def test_a_missing_or_foreign_file_is_one_line(tmp_path):
    with pytest.raises(SystemExit, match="cannot read it"):
        compare.load([tmp_path / "none.json"])
    other = tmp_path / "other.json"
    other.write_text("[1, 2]")
    with pytest.raises(SystemExit, match="not a train/evaluate.py JSON"):
        compare.load([other])


def test_beats_needs_the_interval_above_zero_and_most_episodes_won():
    assert compare.verdict(0.10, 0.05, 60, 100) == "beats"
    assert compare.verdict(0.10, 0.05, 40, 100) == "ties"  # the mean from a few big wins
    assert compare.verdict(0.03, 0.05, 62, 100) == "ties"  # the interval holds zero
    assert compare.verdict(-0.10, 0.05, 10, 100) == "loses to"


def test_median_is_the_median_of_per_seed_differences(tmp_path):
    a, b = [1.0, 2.0, 10.0], [0.0, 2.5, 0.0]
    pols = {"a": _summary(a, range(3)), "b": _summary(b, range(3))}
    assert compare.median_difference(pols["a"], pols["b"]) == pytest.approx(1.0)
    assert "| +1.000 |" in compare.table(pols, "a")
