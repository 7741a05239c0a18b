"""Tuning, validation, training and test episodes are disjoint (pneugym.seeds): no baseline
gain and no agent has seen an episode a published result is measured on."""

import itertools
import sys
from pathlib import Path

import pytest

from pneugym.errors import ParameterError
from pneugym.seeds import MAX_TRAINING_ENVS, RANGES, TEST, TRAINING, TUNING, VALIDATION, training_reset_seed
from pneugym.training import DEFAULTS, load_config

ROOT = Path(__file__).resolve().parents[1]


def test_the_named_ranges_are_pairwise_disjoint():
    for a, b in itertools.combinations(RANGES, 2):
        assert a.stop <= b.start or b.stop <= a.start, (a, b)


def test_training_environments_reset_from_training_seeds_only():
    """Every channel of every run seed lies in TRAINING, and two run seeds share no seed."""
    for run_seed in (0, 1, 7, 999):
        first = training_reset_seed(run_seed, MAX_TRAINING_ENVS)
        assert TRAINING.start <= first and first + MAX_TRAINING_ENVS <= TRAINING.stop
        assert training_reset_seed(run_seed + 1, 1) >= first + MAX_TRAINING_ENVS
    with pytest.raises(ParameterError, match="num_envs"):
        training_reset_seed(0, MAX_TRAINING_ENVS + 1)


def test_every_shipped_config_trains_and_validates_off_the_test_episodes():
    for path in sorted((ROOT / "train" / "configs").glob("*.json")):
        cfg = load_config(path)
        first = training_reset_seed(cfg["seed"], cfg["num_envs"])
        assert TRAINING.start <= first and first + cfg["num_envs"] <= TRAINING.stop, path
        lo, hi = cfg["eval_seed"], cfg["eval_seed"] + cfg["eval_episodes"]
        assert VALIDATION.start <= lo and hi <= VALIDATION.stop, path


def test_a_config_that_validates_on_test_episodes_is_refused(tmp_path):
    cfg = tmp_path / "c.json"
    cfg.write_text("{}")
    with pytest.raises(ParameterError, match="must not be test episodes"):
        load_config(cfg, ["eval_seed=0", "eval_freq=100"])


def test_the_tools_default_to_their_range(tmp_path):
    """evaluate.py measures on the test episodes, the PID search tunes on the tuning ones."""
    import json

    from pneugym.control.pid import tune

    sys.path.insert(0, str(ROOT / "train"))
    try:
        import evaluate
    finally:
        sys.path.pop(0)
    out = tmp_path / "e.json"
    assert evaluate.main(["--policy", "static", "--episodes", "2", "--json", str(out)]) == 0
    records = json.loads(out.read_text())["policies"]["static"]["per_episode"]
    assert [r["seed"] for r in records] == list(TEST.seeds(2))
    assert tune.__defaults__[1] == TUNING.start and DEFAULTS["eval_seed"] == VALIDATION.start
