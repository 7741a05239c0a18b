"""Measured responses: the CSV data format of ``pneugym fit``, read and checked.

One file is one experiment, one row per sample::

    time_s,inlet_pa,bladder_0_pa,bladder_9_pa,tip_angle_rad
    0.00,100000,2.1,-0.4,0.0003
    0.01,100000,8123.0,0.9,0.0011

* ``time_s`` (s), strictly increasing; the model starts at rest at the first time.
* ``inlet_pa`` (Pa gauge): the applied inlet pressure, held from its sample to the next
  (``inlet="hold"``) or ramped linearly between samples (``inlet="linear"``). A network
  takes no inlet column: its action-driven valves take ``position_VALVE`` columns
  (``supply``, ``hold``, ``vent``, ``open``, ``closed``) and its pressure sources
  ``source_NAME_pa`` columns (Pa gauge), each held from its sample to the next; a source
  without a column holds the pressure of the description.
* measured columns: ``bladder_K_pa`` (gauge pressure at the centre of 0-based bladder K,
  Pa), ``tip_angle_rad`` (the tip's heading of Eq. 19, rad), or, for a network, the name of
  any pressure sensor (Pa gauge) or flow sensor (Pa m^3/s).

Bad data is refused with a :class:`~pneugym.errors.ParameterError` naming the file, the row
(1-based data row; the header is line 1) and the column.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pneugym.errors import ParameterError, check_choice

TIME = "time_s"
INLET = "inlet_pa"
POSITION_PREFIX = "position_"
SOURCE_PREFIX, SOURCE_SUFFIX = "source_", "_pa"
INLET_MODES = ("hold", "linear")
#: Most rows of one data file (10^7 samples of a 1 kHz sensor is almost 3 hours).
MAX_ROWS = 10_000_000
#: Largest gauge pressure a data file may hold, Pa (1000 bar: larger is another unit).
MAX_PRESSURE_PA = 1e8
#: A pressure column whose largest magnitude is below this while the inlet's is above
#: :data:`MIN_INLET_PA` is taken for bar or MPa (Pa is asked for).
MIN_INLET_PA = 100.0
#: Largest tip heading, rad (two turns; more is degrees).
MAX_ANGLE_RAD = 4 * math.pi


@dataclass(frozen=True)
class Experiment:
    """One measured run: sample times (s), the applied inputs and the measured columns.

    ``inlet_pa`` (Pa gauge, one per sample; None for a network), ``positions`` (valve ->
    one position name per sample), ``sources`` (a network's pressure source -> Pa gauge per
    sample), ``measured`` (column -> values per sample, in the
    column's unit), ``inlet`` ("hold" or "linear"), ``initial_pressure_pa`` (the rest
    pressure at the first sample, Pa gauge), ``name`` (the file, for messages)."""

    t: np.ndarray
    measured: dict
    inlet_pa: np.ndarray | None = None
    positions: dict = field(default_factory=dict)
    inlet: str = "hold"
    initial_pressure_pa: float = 0.0
    name: str = "experiment"
    sources: dict = field(default_factory=dict)

    def __post_init__(self):
        check_choice("inlet", self.inlet, INLET_MODES)
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.size < 3:
            raise ParameterError(f"{self.name}: an experiment needs at least 3 samples, got {t.size}")
        object.__setattr__(self, "t", t)
        if not self.measured:
            raise ParameterError(f"{self.name}: no measured column (bladder_K_pa, tip_angle_rad or a sensor)")
        for name, v in self.measured.items():
            if np.shape(v) != t.shape:
                raise ParameterError(f"{self.name}: column {name} has {np.size(v)} values for {t.size} samples")

    @property
    def n_samples(self) -> int:
        return self.t.size

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def columns(self) -> list:
        """The measured column names, in file order."""
        return list(self.measured)


def _where(path, row=None, column=None) -> str:
    out = str(path)
    if row is not None:
        out += f" row {row} (line {row + 1})"
    if column is not None:
        out += f", column {column}"
    return out


def _number(path, row, column, text) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(f"{_where(path, row, column)}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ParameterError(f"{_where(path, row, column)}: {text!r} is not finite (NaN or inf are not data; "
                             f"drop the row)")
    return value


def read_table(path) -> tuple[list, list]:
    """(header, rows of text) of the CSV file ``path``, checked for shape."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise ParameterError(f"data file {str(path)!r} does not exist") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ParameterError(f"{path}: not a readable CSV file ({exc})") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise ParameterError(f"{path}: empty file (a header line is needed: {TIME},{INLET},...)")
    header = [c.strip() for c in rows[0]]
    seen = set()
    for name in header:
        if not name:
            raise ParameterError(f"{path} line 1: an empty column name")
        if name in seen:
            raise ParameterError(f"{path} line 1: column {name} appears twice")
        seen.add(name)
    if TIME not in header:
        raise ParameterError(f"{path} line 1: no {TIME} column (columns: {', '.join(header)})")
    data = rows[1:]
    if len(data) > MAX_ROWS:
        raise ParameterError(f"{path}: {len(data)} rows; at most {MAX_ROWS}")
    for i, r in enumerate(data, start=1):
        if len(r) != len(header):
            raise ParameterError(f"{_where(path, i)}: {len(r)} fields for {len(header)} columns")
    return header, [[c.strip() for c in r] for r in data]


def read_experiment(path, model, *, inlet: str = "hold", initial_pressure_pa: float = 0.0) -> Experiment:
    """The :class:`Experiment` of the CSV file ``path`` for ``model`` (an
    :class:`~pneugym.fit.models.ActuatorModel` or :class:`~pneugym.fit.models.NetworkModel`,
    which says which columns it can produce), after checking every value."""
    check_choice("inlet", inlet, INLET_MODES)
    header, rows = read_table(path)
    if len(rows) < 3:
        raise ParameterError(f"{path}: {len(rows)} data rows; a run needs at least 3 samples")
    cols = {name: [r[j] for r in rows] for j, name in enumerate(header)}
    t = np.array([_number(path, i, TIME, v) for i, v in enumerate(cols[TIME], start=1)])
    for i in range(1, t.size):
        if not t[i] > t[i - 1]:
            what = "repeats" if t[i] == t[i - 1] else "is before"
            raise ParameterError(f"{_where(path, i + 1, TIME)}: time {t[i]:g} s {what} row {i}'s {t[i - 1]:g} s "
                                 f"(times must increase strictly)")
    if t[-1] - t[0] < model.min_duration_s:
        raise ParameterError(f"{path}: the run lasts {t[-1] - t[0]:g} s, shorter than the control period "
                             f"{model.min_duration_s:g} s (env.control_period_s)")
    inlet_pa = None
    positions, measured, sources = {}, {}, {}
    for name in header:
        if name == TIME:
            continue
        if name == INLET:
            if not model.takes_inlet:
                raise ParameterError(f"{_where(path, None, INLET)}: a network takes {SOURCE_PREFIX}NAME{SOURCE_SUFFIX} "
                                     f"columns for its pressure sources and {POSITION_PREFIX}VALVE columns for its "
                                     f"valves")
            inlet_pa = np.array([_number(path, i, name, v) for i, v in enumerate(cols[name], start=1)])
            _check_pressures(path, name, inlet_pa, model.p_atm)
            continue
        if name.startswith(POSITION_PREFIX):
            valve = name[len(POSITION_PREFIX):]
            allowed = model.valve_positions(valve, f"{_where(path, None, name)}")
            for i, v in enumerate(cols[name], start=1):
                if v not in allowed:
                    raise ParameterError(f"{_where(path, i, name)}: position {v!r}; valve {valve} takes "
                                         f"{', '.join(allowed)}")
            positions[valve] = tuple(cols[name])
            continue
        if name.startswith(SOURCE_PREFIX) and name.endswith(SOURCE_SUFFIX) and model.is_source(
                name[len(SOURCE_PREFIX):-len(SOURCE_SUFFIX)]):
            values = np.array([_number(path, i, name, v) for i, v in enumerate(cols[name], start=1)])
            _check_pressures(path, name, values, model.p_atm)
            sources[name[len(SOURCE_PREFIX):-len(SOURCE_SUFFIX)]] = values
            continue
        kind = model.column_kind(name, str(path))
        values = np.array([_number(path, i, name, v) for i, v in enumerate(cols[name], start=1)])
        if kind == "pressure":
            _check_pressures(path, name, values, model.p_atm)
        elif kind == "angle":
            bad = np.flatnonzero(np.abs(values) > MAX_ANGLE_RAD)
            if bad.size:
                raise ParameterError(f"{_where(path, int(bad[0]) + 1, name)}: {values[bad[0]]:g} rad is more than "
                                     f"two turns (4 pi); give radians, not degrees")
        measured[name] = values
    if model.takes_inlet and inlet_pa is None:
        raise ParameterError(f"{path} line 1: no {INLET} column (the applied inlet gauge pressure, Pa)")
    if not measured:
        raise ParameterError(f"{path} line 1: no measured column; the model produces {model.column_help()}")
    scale = float(np.max(np.abs(inlet_pa))) if inlet_pa is not None else 0.0
    if inlet_pa is not None and 0.0 < scale < MIN_INLET_PA:
        raise ParameterError(f"{_where(path, None, INLET)}: the largest inlet pressure is {scale:g}; that is bar or "
                             f"MPa, not Pa (give gauge pressures in Pa)")
    for name, values in measured.items():
        big = float(np.max(np.abs(values)))
        if scale >= MIN_INLET_PA and model.column_kind(name) == "pressure" and 0.0 < big < 1e-3 * scale:
            raise ParameterError(f"{_where(path, None, name)}: the largest value is {big:g} for an inlet of "
                                 f"{scale:g} Pa; that is bar or MPa, not Pa")
    return Experiment(t, measured, inlet_pa, positions, inlet, float(initial_pressure_pa), str(path), sources)


def _check_pressures(path, name, values, p_atm) -> None:
    low = np.flatnonzero(values <= -p_atm)
    if low.size:
        i = int(low[0])
        raise ParameterError(f"{_where(path, i + 1, name)}: {values[i]:g} Pa gauge is at or below -p_atm = "
                             f"{-p_atm:g} Pa (a gauge pressure in Pa is asked for)")
    high = np.flatnonzero(np.abs(values) > MAX_PRESSURE_PA)
    if high.size:
        i = int(high[0])
        raise ParameterError(f"{_where(path, i + 1, name)}: {values[i]:g} is above {MAX_PRESSURE_PA:g} Pa "
                             f"(1000 bar); give gauge pressures in Pa")


def write_experiment(path, exp: Experiment, predicted: dict | None = None) -> Path:
    """Write ``exp`` (or its ``predicted`` columns in place of the measured ones) as CSV."""
    columns = predicted if predicted is not None else exp.measured
    header = [TIME] + ([INLET] if exp.inlet_pa is not None else [])
    header += [POSITION_PREFIX + v for v in exp.positions]
    header += [SOURCE_PREFIX + v + SOURCE_SUFFIX for v in exp.sources] + list(columns)
    lines = [",".join(header)]
    for k in range(exp.n_samples):
        row = [repr(float(exp.t[k]))]
        if exp.inlet_pa is not None:
            row.append(repr(float(exp.inlet_pa[k])))
        row += [p[k] for p in exp.positions.values()]
        row += [repr(float(p[k])) for p in exp.sources.values()]
        row += [repr(float(v[k])) for v in columns.values()]
        lines.append(",".join(row))
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    return path


__all__ = ["Experiment", "INLET", "INLET_MODES", "POSITION_PREFIX", "TIME", "read_experiment",
           "read_table", "write_experiment"]
