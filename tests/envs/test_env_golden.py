"""Golden trajectories: a change of the numbers an env produces fails loudly here.

The checksums are sha256 digests of the float64 bytes of the observations and rewards of
a seeded 50-step run (seeded random actions), recorded on the commit before the env layer
was split into physics / task / env. A refactoring must leave them unchanged. A change
that is *meant* to change trajectories (a new solver default, a new reward) must bump the
env version (``-v0`` -> ``-v1``, with a line in the Version History of the manual) and
then update the digests here. (They are bitwise: a different CPU, numba or libm may round
differently; the single-vs-vector and determinism tests do not depend on that.)
"""

import hashlib

import gymnasium as gym
import numpy as np
import pytest
from _envtools import BEND, VALVE, rollout, sample_actions

DR = {"randomize_pi_e": (0.5, 2.0), "randomize_pi_p": (0.8, 1.25),
      "randomize_viscosity": (0.5, 2.0), "randomize_compliance": (0.7, 1.4)}
CASES = {
    "bend": (BEND, {}),
    "valve": (VALVE, {}),
    "bend-lag-end-dr": (BEND, {"regulator_lag_s": 0.02, "observation": "end", **DR}),
    "valve-longwave-none-dr": (VALVE, {"fluid_model": "longwave", "observation": "none", **DR}),
}
# Recorded on 71544c9 (x86-64, numba 0.68); "valve" re-recorded after the Newton fix of
# known bug 16 (a linearised acceptance could leave the gas gap open), which moved this run
# by at most 4.5e-7 in the observations and 2.8e-8 in the rewards: far below the solver's
# accuracy, so the id keeps its version (CHANGELOG.md, version policy).
GOLDEN = {
    "bend": "07c201c26b8013580265aa405fccc8cb69c72ec7e6ddac4a70475f1f476b5923",
    "bend-lag-end-dr": "7291b52c36136721cbb2eac430e7f6b40f9fb95e0f7ada1947419eee0d7b903f",
    "valve": "e8de6d16342525dce6a339fd6a400e6cb697b59e3226d94e606a6febce4d5db4",
    "valve-longwave-none-dr": "358555f2b154894ee8e60a1726f9cececb53ea6f3e9dc351564e7ff61a2cec19",
}


def trajectory_digest(env_id: str, settings: dict, steps: int = 50, seed: int = 3) -> str:
    """sha256 of the float64 bytes of the observations, then the rewards, of one run."""
    env = gym.make(env_id, **settings)
    obs, rewards, _ = rollout(env, sample_actions(env_id, steps, seed=seed), seed=seed)
    env.close()
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(obs, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(rewards, dtype=np.float64).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("name", sorted(CASES))
def test_trajectories_match_the_recorded_checksums(name):
    env_id, settings = CASES[name]
    assert trajectory_digest(env_id, settings) == GOLDEN[name], (
        f"{name}: the trajectory changed; if that is intended, bump the env version and "
        "record the new digests (see the module docstring)")
