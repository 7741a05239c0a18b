import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

try:  # one thread: with 2 cores, torch's default threading slows PPO 10-25x under load
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass


@pytest.fixture(autouse=True)
def _numpy_raises():
    """Floating-point trouble (overflow, invalid, divide) fails the test instead of hiding."""
    with np.errstate(all="raise", under="ignore"):
        yield
