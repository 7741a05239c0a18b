import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

try:  # one thread: with 2 cores, torch's default threading slows PPO 10-25x under load
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass


def _import_every_pneugym_module() -> None:
    """Import the whole package before any test draws hypothesis examples.

    Hypothesis mixes "local constants" into its draws, collected from the local modules in
    sys.modules; which pneugym modules earlier tests happened to import then changed which
    stress cases a derandomized test drew (a case could pass alone and fail in the suite).
    With every module loaded up front, the draws depend on the source only."""
    import importlib
    import pkgutil

    import pneugym

    for info in pkgutil.walk_packages(pneugym.__path__, "pneugym."):
        if not info.name.endswith("__main__"):  # that one runs the command line
            importlib.import_module(info.name)


_import_every_pneugym_module()


@pytest.fixture(autouse=True)
def _numpy_raises():
    """Floating-point trouble (overflow, invalid, divide) fails the test instead of hiding."""
    with np.errstate(all="raise", under="ignore"):
        yield
