"""Helpers shared by the benchmarks: best-of-n timing, machine description, cost-at-error
look-ups, log-log fits, JSON output and the Agg backend for plots.

Nothing here imports the fluid or env layers, so it is cheap to import.
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing
import os
import platform
import sys
import time
from typing import Callable, Iterable, Sequence

import numpy as np

SIZES = ("tiny", "quick", "full")


class BudgetExceeded(Exception):
    """Raised from inside a timed callback when a run exceeds its wall-clock budget."""


def best_of(fn: Callable, repeats: int = 3, *, setup: Callable | None = None,
            slow_s: float = 3.0):
    """Time ``fn`` up to ``repeats`` times; return (best wall seconds, last result, runs).

    With ``setup``, each run calls ``fn(setup())`` and only ``fn`` is timed (build a fresh
    solver there); without it, ``fn()``. A single run slower than ``slow_s`` is not
    repeated: its noise is small next to its length, and repeating it would cost minutes.
    """
    best = math.inf
    result = None
    runs = 0
    for _ in range(max(1, int(repeats))):
        state = setup() if setup is not None else None
        t0 = time.perf_counter()
        result = fn(state) if setup is not None else fn()
        wall = time.perf_counter() - t0
        runs += 1
        best = min(best, wall)
        if wall > slow_s:
            break
    return best, result, runs


def _spin(started) -> None:  # pragma: no cover - runs in a child process
    """Keep one core busy until killed (the target of :func:`busy_cores`)."""
    started.set()
    while True:
        pass


@contextlib.contextmanager
def busy_cores(n: int, *, start_timeout_s: float = 30.0):
    """Run ``n`` busy-loop processes for the duration of the ``with`` block.

    They stand for other programs sharing the machine. Spawned (not forked: no copy of
    this process's threads or GL contexts) and always terminated and joined on exit, also
    when the block raises.
    """
    ctx = multiprocessing.get_context("spawn")
    procs = []
    try:
        for _ in range(int(n)):
            started = ctx.Event()
            proc = ctx.Process(target=_spin, args=(started,), daemon=True)
            proc.start()
            procs.append(proc)
            if not started.wait(start_timeout_s):
                raise RuntimeError(f"a busy-loop process did not start within {start_timeout_s:g} s")
        yield procs
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.join(5.0)
            if proc.is_alive():  # pragma: no cover - terminate() ignored
                proc.kill()
                proc.join()


def load_average() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (AttributeError, OSError):  # pragma: no cover - not on Linux
        return None


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:  # pragma: no cover
        pass
    return platform.processor() or platform.machine()


def git_revision() -> str | None:
    """The checkout's commit (with "+dirty" when it has local changes), if it is a git tree."""
    import subprocess

    here = os.path.dirname(os.path.abspath(__file__))
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty else "")


def machine_info() -> dict:
    """What the numbers were measured on (and how loaded the machine was)."""
    info = {
        "git": git_revision(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "load_average_1_5_15min": load_average(),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    for mod in ("numpy", "scipy", "numba", "gymnasium", "mujoco"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - a missing optional package is just not reported
            pass
    return info


def pareto(points: Iterable[tuple[float, float]]) -> list[tuple[float, float]]:
    """(cost, error) points that no other point beats in both, sorted by cost."""
    pts = sorted((float(c), float(e)) for c, e in points if np.isfinite(c) and np.isfinite(e))
    out = []
    for c, e in pts:
        if not out or e < out[-1][1]:
            out.append((c, e))
    return out


def cheapest_meeting(points: Iterable[tuple[float, float]], tol: float):
    """Smallest cost among measured (cost, error) points with error <= tol (None if none)."""
    ok = [c for c, e in points if np.isfinite(c) and np.isfinite(e) and e <= tol]
    return min(ok) if ok else None


def interpolated_cost(points: Iterable[tuple[float, float]], tol: float):
    """Cost at which the Pareto front crosses error = tol, interpolated in log-log between the
    two front points that bracket tol (None when the front does not reach tol; the cheapest
    point when it already meets tol)."""
    front = pareto(points)
    if not front:
        return None
    if front[0][1] <= tol:
        return front[0][0]
    for (c0, e0), (c1, e1) in zip(front, front[1:]):
        if e0 > tol >= e1:
            if e1 <= 0:
                return c1
            w = (math.log(tol) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(c0) + w * (math.log(c1) - math.log(c0)))
    return None


def loglog_slope(x: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of log y against log x."""
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    if np.unique(x).size < 2:
        return float("nan")
    return float(np.polyfit(x, y, 1)[0])


def jsonable(obj):
    """Convert numpy scalars / arrays (and non-finite floats, as None) for json.dump."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path, data: dict) -> None:
    with open(path, "w") as fh:
        json.dump(jsonable(data), fh, indent=1, allow_nan=False)


def progress(iterable, *, desc: str, enabled: bool = True, total: int | None = None):
    """A tqdm bar on stderr (a plain iterator when disabled)."""
    if not enabled:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, desc=desc, total=total, leave=False, file=sys.stderr,
                dynamic_ncols=True)


def check_size(size: str) -> str:
    from pneugym.errors import check_choice

    return check_choice("size", size, SIZES)
