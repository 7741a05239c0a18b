"""The reset-seed ranges of every experiment, named once and disjoint.

Every published number (docs/) comes from the **test** episodes; baseline gains are tuned on
**tuning** episodes, a training run picks its best model on **validation** episodes, and a
training run's own environments reset from **training** seeds. No episode of one range is
an episode of another (``tests/test_seeds.py`` checks it, training environments included),
so neither a baseline nor an agent has seen a test episode.
"""

from __future__ import annotations

from dataclasses import dataclass

from pneugym.errors import check_int


@dataclass(frozen=True)
class SeedRange:
    """Reset seeds ``start`` .. ``start + size - 1`` for one purpose."""

    name: str
    start: int
    size: int

    @property
    def stop(self) -> int:
        return self.start + self.size

    def seeds(self, count: int) -> range:
        """The first ``count`` seeds of the range (ParameterError past its end)."""
        check_int(f"episodes of the {self.name} range", count, 1, self.size)
        return range(self.start, self.start + count)


TEST = SeedRange("test", 0, 1_000)
TUNING = SeedRange("tuning", 5_000, 5_000)
VALIDATION = SeedRange("validation", 100_000, 10_000)
#: training runs: run seed s resets its channel i with TRAINING.start + s * MAX_TRAINING_ENVS + i
TRAINING = SeedRange("training", 1_000_000, 10**9)
MAX_TRAINING_ENVS = 4_096
RANGES = (TEST, TUNING, VALIDATION, TRAINING)


def training_reset_seed(run_seed: int, num_envs: int) -> int:
    """The reset seed of channel 0 of a training run with seed ``run_seed`` (channel i adds
    i): inside :data:`TRAINING`, and no two run seeds share a channel's seed."""
    check_int("num_envs", num_envs, 1, MAX_TRAINING_ENVS)
    run_seed = check_int("seed", run_seed, 0, TRAINING.size // MAX_TRAINING_ENVS - 1)
    return TRAINING.start + run_seed * MAX_TRAINING_ENVS
