"""The exceptions pneugym raises on purpose, and the checks that raise them.

Every check names the parameter and the allowed range, so a user never sees a NaN or an
exception from deep inside numpy for a bad input.
"""

from __future__ import annotations

import math

import numpy as np


class PneugymError(Exception):
    """Base class of every error pneugym raises on purpose."""


class ParameterError(PneugymError, ValueError):
    """A parameter is outside its allowed range (the message names both)."""


class SolverError(PneugymError, RuntimeError):
    """The fluid solver could not advance (Newton failed even at the smallest step)."""


def _as_array(name: str, value) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return arr


def check_finite(name: str, value):
    """Return ``value`` as float (or float array) after checking it is finite."""
    arr = _as_array(name, value)
    return float(arr) if arr.ndim == 0 else arr


def check_positive(name: str, value, unit: str = ""):
    """Return ``value`` after checking it is finite and > 0."""
    arr = _as_array(name, value)
    if not np.all(arr > 0):
        raise ParameterError(f"{name} must be > 0{' ' + unit if unit else ''}, got {value!r}")
    return float(arr) if arr.ndim == 0 else arr


def check_nonnegative(name: str, value, unit: str = ""):
    """Return ``value`` after checking it is finite and >= 0."""
    arr = _as_array(name, value)
    if not np.all(arr >= 0):
        raise ParameterError(f"{name} must be >= 0{' ' + unit if unit else ''}, got {value!r}")
    return float(arr) if arr.ndim == 0 else arr


def check_range(name: str, value, low=-math.inf, high=math.inf, *, low_open=False,
                high_open=False, unit: str = ""):
    """Return ``value`` after checking ``low <= value <= high`` (open ends if asked)."""
    arr = _as_array(name, value)
    ok_low = arr > low if low_open else arr >= low
    ok_high = arr < high if high_open else arr <= high
    if not (np.all(ok_low) and np.all(ok_high)):
        lb = "(" if low_open else "["
        hb = ")" if high_open else "]"
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{name} must be in {lb}{low:g}, {high:g}{hb}{u}, got {value!r}")
    return float(arr) if arr.ndim == 0 else arr


def check_int(name: str, value, low: int = 1, high: int | None = None) -> int:
    """Return ``value`` as int after checking it is an integer in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ParameterError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if value < low or (high is not None and value > high):
        rng = f"[{low}, {high}]" if high is not None else f">= {low}"
        raise ParameterError(f"{name} must be an integer {rng}, got {value}")
    return value


def check_choice(name: str, value, choices):
    """Return ``value`` after checking it is one of ``choices``."""
    if value not in choices:
        raise ParameterError(f"{name} must be one of {', '.join(map(str, choices))}; got {value!r}")
    return value
