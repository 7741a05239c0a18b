"""Synthetic measurements: a model's response with Gaussian noise, written as a data file.

What the tests, the ``fit`` benchmark and docs/fit.md fit: data made from known parameters,
so the estimate can be checked against the truth. The command is ``pneugym synthetic``
(:mod:`pneugym.commands.synthetic`).
"""

from __future__ import annotations

import numpy as np

from pneugym.errors import ParameterError, check_positive, check_range
from pneugym.fit.data import Experiment


def steps(text: str, what: str = "--inlet") -> list:
    """``"0:1e5,3.5:3e4"`` -> [(0.0, "1e5"), (3.5, "3e4")]: values from each time on (s)."""
    out = []
    for item in str(text).split(","):
        t, sep, v = item.partition(":")
        try:
            t = float(t)
        except ValueError:
            t = None
        if not sep or t is None or not v.strip():
            raise ParameterError(f"{what}: expected TIME:VALUE,TIME:VALUE,..., got {text!r}")
        out.append((t, v.strip()))
    if [t for t, _ in out] != sorted({t for t, _ in out}):
        raise ParameterError(f"{what}: the times must increase, got {text!r}")
    return out


def held(t: np.ndarray, schedule: list):
    """The schedule's value at each time (the last entry at or before it; the first before)."""
    times = np.array([s for s, _ in schedule])
    idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(schedule) - 1)
    return [schedule[i][1] for i in idx]


def template(duration_s: float, rate_hz: float, columns, *, inlet=None, positions=None, sources=None,
             initial_pressure_pa: float = 0.0, name: str = "synthetic") -> Experiment:
    """An experiment of ``duration_s`` sampled at ``rate_hz`` with zero data in ``columns``:
    the inputs (``inlet`` steps [(t, Pa)], ``positions`` {valve: [(t, position)]}, a network's
    ``sources`` {source: [(t, Pa)]}) to simulate."""
    duration_s = check_range("duration", duration_s, 1e-3, 1e5, unit="s", scalar=True)
    rate_hz = check_positive("rate", rate_hz, "Hz", scalar=True)
    n = int(round(duration_s * rate_hz))
    if not 2 <= n <= 10_000_000:
        raise ParameterError(f"duration x rate gives {n} samples; 2 to 10^7 are allowed")
    t = np.arange(n + 1) / rate_hz
    inlet_pa = None if inlet is None else np.array([float(v) for v in held(t, inlet)])
    pos = {v: tuple(held(t, s)) for v, s in (positions or {}).items()}
    src = {v: np.array([float(x) for x in held(t, s)]) for v, s in (sources or {}).items()}
    return Experiment(t, {c: np.zeros_like(t) for c in columns}, inlet_pa, pos,
                      initial_pressure_pa=initial_pressure_pa, name=name, sources=src)


def synthetic(model, exp: Experiment, noise, seed: int = 0, names=(), values=()) -> Experiment:
    """``exp`` with its columns replaced by ``model``'s response (the free ``names`` at
    ``values``, or the model as it is) plus Gaussian noise of standard deviation ``noise``
    (a number, or column -> number, in the columns' units)."""
    rng = np.random.default_rng(seed)
    pred = model.simulate(list(names), np.atleast_2d(np.asarray(values, dtype=float)) if names else [[]], exp)
    out = {}
    for c in exp.columns:
        s = noise.get(c, 0.0) if isinstance(noise, dict) else noise
        s = check_range(f"noise of {c}", s, 0.0, np.inf, scalar=True)
        out[c] = pred[c][0] + (rng.normal(0.0, s, exp.n_samples) if s > 0 else 0.0)
    return Experiment(exp.t, out, exp.inlet_pa, exp.positions, exp.inlet, exp.initial_pressure_pa, exp.name,
                      exp.sources)


__all__ = ["held", "steps", "synthetic", "template"]
