"""The exceptions pneugym raises on purpose, and the checks that raise them.

Every check names the parameter and the allowed range, so a user never sees a NaN or an
exception from deep inside numpy for a bad input. Where a number is expected, the checks
refuse strings (``'1e5'`` is not silently 10^5), booleans (``True`` is not 1) and complex
numbers (no imaginary part dropped with a warning); ``scalar=True`` also refuses
sequences and arrays, for fields that must hold one number. Each check returns the
converted value (a float, or a float array), which the caller stores.
"""

from __future__ import annotations

import math
import numbers
import reprlib

import numpy as np


class PneugymError(Exception):
    """Base class of every error pneugym raises on purpose."""


class ParameterError(PneugymError, ValueError):
    """A parameter is outside its allowed range (the message names both)."""


class SolverError(PneugymError, RuntimeError):
    """The fluid solver could not advance (Newton failed even at the smallest step)."""


_short = reprlib.Repr()
_short.maxstring = _short.maxother = 60


def show(value) -> str:
    """A short repr for error messages (a 10^8-element list prints its first few)."""
    return _short.repr(value)


#: numpy dtype kinds that hold real numbers (signed, unsigned, float); bool is "b"
_REAL_KINDS = "iuf"
_NOT_NUMBERS = (str, bytes, bool, np.bool_, complex, np.complexfloating)


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _as_array(name: str, value, scalar: bool = False) -> np.ndarray:
    """``value`` as a finite float array (0-d for a number); ParameterError otherwise."""
    what = "a real number" if scalar else "a real number or an array of them"
    if isinstance(value, _NOT_NUMBERS):
        raise ParameterError(f"{name} must be {what}, got {show(value)}")
    try:
        arr = np.asarray(value)
        if arr.dtype.kind == "O":  # Fractions, or a list mixing numbers with something else
            if not all(_is_real(v) for v in arr.flat):
                raise TypeError
            arr = arr.astype(float)
        elif arr.dtype.kind not in _REAL_KINDS:  # strings, bools, complex, dates
            raise TypeError
        else:
            arr = arr.astype(float, copy=False)
    except (TypeError, ValueError, OverflowError):  # ValueError: a ragged list
        raise ParameterError(f"{name} must be {what}, got {show(value)}") from None
    if scalar and arr.ndim:
        raise ParameterError(f"{name} must be a single number, got an array of shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {show(value)}")
    return arr


#: Number types the hottest checks take without building an array (exact types: a bool is
#: not a number here, and a subclass goes the long way).
_FAST_FLOATS = (float, np.float64)


def check_finite(name: str, value, *, scalar: bool = False):
    """Return ``value`` as float (or float array) after checking it is finite."""
    if type(value) in _FAST_FLOATS and -math.inf < value < math.inf:  # the per-step call's fast path
        return float(value)
    arr = _as_array(name, value, scalar)
    return float(arr) if arr.ndim == 0 else arr


def check_positive(name: str, value, unit: str = "", *, scalar: bool = False):
    """Return ``value`` as float (or float array) after checking it is finite and > 0."""
    if type(value) in _FAST_FLOATS and 0.0 < value < math.inf:  # the per-step call's fast path
        return float(value)
    arr = _as_array(name, value, scalar)
    if not np.all(arr > 0):
        raise ParameterError(f"{name} must be > 0{' ' + unit if unit else ''}, got {show(value)}")
    return float(arr) if arr.ndim == 0 else arr


def check_nonnegative(name: str, value, unit: str = "", *, scalar: bool = False):
    """Return ``value`` as float (or float array) after checking it is finite and >= 0."""
    arr = _as_array(name, value, scalar)
    if not np.all(arr >= 0):
        raise ParameterError(f"{name} must be >= 0{' ' + unit if unit else ''}, got {show(value)}")
    return float(arr) if arr.ndim == 0 else arr


def check_range(name: str, value, low=-math.inf, high=math.inf, *, low_open=False,
                high_open=False, unit: str = "", scalar: bool = False):
    """Return ``value`` as float (or float array) after checking ``low <= value <= high``
    (open ends if asked)."""
    arr = _as_array(name, value, scalar)
    ok_low = arr > low if low_open else arr >= low
    ok_high = arr < high if high_open else arr <= high
    if not (np.all(ok_low) and np.all(ok_high)):
        lb = "(" if low_open else "["
        hb = ")" if high_open else "]"
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{name} must be in {lb}{low:g}, {high:g}{hb}{u}, got {show(value)}")
    return float(arr) if arr.ndim == 0 else arr


def check_int(name: str, value, low: int = 1, high: int | None = None) -> int:
    """Return ``value`` as int after checking it is an integer in [low, high] (a float
    with an integer value, such as 4.0, is accepted; bools and strings are not)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ParameterError(f"{name} must be an integer, got {show(value)}")
    value = int(value)
    if value < low or (high is not None and value > high):
        rng = f"[{low}, {high}]" if high is not None else f">= {low}"
        raise ParameterError(f"{name} must be an integer {rng}, got {show(value)}")
    return value


def check_choice(name: str, value, choices):
    """Return ``value`` after checking it is one of ``choices``."""
    try:  # an array compared with a name gives an array, not a yes or no
        ok = not isinstance(value, (np.ndarray, bool, np.bool_)) and value in choices
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ParameterError(f"{name} must be one of {', '.join(map(str, choices))}; got {show(value)}")
    return value


# --- saved states ---------------------------------------------------------------------
#: The largest count a state may hold (an int64 counter).
MAX_COUNT = 2**63 - 1


def check_table(where: str, table, keys, optional=()) -> dict:
    """Return ``table`` after checking it is a dict holding every one of ``keys``, and no
    key that is neither in ``keys`` nor in ``optional``."""
    if not isinstance(table, dict):
        raise ParameterError(f"{where} must be a table (dict), got {show(table)}")
    missing = [str(k) for k in keys if k not in table]
    if missing:
        raise ParameterError(f"{where}: missing field(s) {', '.join(missing)}")
    unknown = [show(k) for k in table if k not in keys and k not in optional]
    if unknown:
        raise ParameterError(f"{where}: unknown field(s) {', '.join(unknown)}; valid: "
                             f"{', '.join(map(str, (*keys, *optional)))}")
    return table


def _index(arr: np.ndarray, ok: np.ndarray) -> tuple:
    return tuple(int(i) for i in np.argwhere(~ok)[0]) if arr.ndim else ()


def check_array(name: str, value, shape, low=-math.inf, high=math.inf, *, low_open=False,
                unit: str = "") -> np.ndarray:
    """Return ``value`` as a float array of ``shape`` after checking every entry is a
    finite real number with ``low <= v <= high`` (``low`` may be an array of ``shape``;
    ``low_open``: ``v > low``); the error names the first bad entry."""
    if isinstance(value, _NOT_NUMBERS):
        raise ParameterError(f"{name} must be an array of real numbers, got {show(value)}")
    try:  # a list element by element: numpy would read [True, 2] as [1, 2]
        arr = np.asarray(value, dtype=object) if isinstance(value, (list, tuple)) else np.asarray(value)
        if arr.dtype.kind == "O" and not all(_is_real(v) for v in arr.flat):
            raise TypeError
        if arr.dtype.kind not in _REAL_KINDS + "O":
            raise TypeError
        arr = arr.astype(float)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{name} must be an array of real numbers, got {show(value)}") from None
    if arr.shape != tuple(shape):
        raise ParameterError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    low = np.broadcast_to(np.asarray(low, float), arr.shape)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(arr) & ((arr > low) if low_open else (arr >= low)) & (arr <= high)
    if not ok.all():
        i = _index(arr, ok)
        where = f"{name}[{', '.join(map(str, i))}]" if i else name
        rng = f"{'>' if low_open else '>='} {low[i]:g}" if np.isfinite(low[i]) else ""
        rng += (" and " if rng and high < math.inf else "") + (f"<= {high:g}" if high < math.inf else "")
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{where} must be finite{' and ' + rng if rng else ''}{u}, got {float(arr[i])!r}")
    return arr


def check_counts(name: str, value, shape) -> np.ndarray:
    """Return ``value`` as an int64 array of ``shape`` after checking every entry is an
    integer in [0, :data:`MAX_COUNT`] (no bools, strings or fractions)."""
    flat = np.asarray(value, dtype=object) if not isinstance(value, _NOT_NUMBERS) else None
    if flat is None or flat.shape != tuple(shape):
        got = show(value) if flat is None else f"shape {flat.shape}"
        raise ParameterError(f"{name} must be an array of counts of shape {tuple(shape)}, got {got}")
    for i, v in np.ndenumerate(flat):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            ok = isinstance(v, (float, np.floating)) and float(v).is_integer() and 0 <= v <= MAX_COUNT
        else:
            ok = 0 <= int(v) <= MAX_COUNT
        if not ok:
            where = f"{name}[{', '.join(map(str, i))}]" if i else name
            raise ParameterError(f"{where} must be an integer in [0, 2^63 - 1], got {show(v)}")
    return flat.astype(np.int64)


def check_generator(name: str, value):
    """Return ``value`` after checking it is a numpy random Generator."""
    if not isinstance(value, np.random.Generator):
        raise ParameterError(f"{name} must be a numpy random Generator, got {show(value)}")
    return value


#: The value-list grammar of every command: ``"a,b,c"``, ``"lin:A,B,N"`` or ``"geom:A,B,N"``.
VALUE_LIST_FORMS = "a comma list, lin:A,B,N or geom:A,B,N"


def parse_value_list(name: str, text, max_count: int = 100_000) -> list:
    """The entries of ``text`` in the one value-list grammar (:data:`VALUE_LIST_FORMS`):
    ``lin``/``geom`` give N floats evenly or geometrically spaced from A to B; a comma list
    gives its entries as stripped strings (the caller converts them). At most ``max_count``."""
    if not isinstance(text, str) or not text.strip():
        raise ParameterError(f"{name} must be {VALUE_LIST_FORMS}; got {show(text)}")
    text = text.strip()
    kind, sep, rest = text.partition(":")
    if sep and kind in ("lin", "geom"):
        parts = [p.strip() for p in rest.split(",")]
        try:
            if len(parts) != 3:
                raise ValueError
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise ParameterError(f"{name}: {kind}:A,B,N needs two numbers and a count, got "
                                 f"{show(text)}") from None
        n = check_int(f"number of values of {name}", n, 1, max_count)
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ParameterError(f"{name}: {kind}:A,B,N needs finite A and B, got {show(text)}")
        if kind == "geom":
            if not (a > 0 and b > 0):
                raise ParameterError(f"{name}: geom:A,B,N needs A, B > 0, got {show(text)}")
            return np.geomspace(a, b, n).tolist()
        return np.linspace(a, b, n).tolist()
    items = text.split(",")
    if len(items) > max_count:
        raise ParameterError(f"{name}: at most {max_count} values, got {len(items)}")
    raw = [v.strip() for v in items]
    if any(not v for v in raw):
        raise ParameterError(f"{name}: empty entry in {show(text)}")
    return raw
