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

WHEEL_TESTS = "test_wheel.py"


def pytest_collection_finish(session):
    """Start tests/_wheel_job.py in the background once the wheel tests are collected: it
    runs on the second core while the other tests run (tests/test_wheel.py reads it)."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    if any(item.nodeid.split("::")[0].endswith(WHEEL_TESTS) for item in session.items):
        out = tempfile.mkdtemp(prefix="pneugym-wheel-")
        job = Path(__file__).with_name("_wheel_job.py")
        proc = subprocess.Popen([sys.executable, str(job), out], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
        session.config._pneugym_wheel_job = (proc, Path(out))


def pytest_sessionfinish(session, exitstatus):
    """An interrupted session leaves no wheel job behind, and no session its folder."""
    import os
    import shutil
    import signal

    job = getattr(session.config, "_pneugym_wheel_job", None)
    if job is not None:
        if job[0].poll() is None:
            os.killpg(job[0].pid, signal.SIGKILL)
            job[0].wait()
        shutil.rmtree(job[1], ignore_errors=True)


@pytest.fixture(autouse=True)
def _numpy_raises():
    """Floating-point trouble (overflow, invalid, divide) fails the test instead of hiding."""
    with np.errstate(all="raise", under="ignore"):
        yield
