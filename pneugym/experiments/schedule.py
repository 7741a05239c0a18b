"""Valve schedules: what the inlet valve does, and when.

A :class:`Schedule` is a sequence of :class:`Phase` s, each a valve state held for a
duration (s). The three states are those of a three-way inlet valve:

* ``"supply"`` -- the inlet connects to the supply (a reservoir at the supply pressure);
* ``"hold"``  -- the valve is closed: the inlet is sealed, the gas inside is trapped;
* ``"vent"``  -- the inlet connects to the atmosphere (0 Pa gauge).

Aliases accepted on input: ``seal``/``sealed``/``close``/``closed`` = hold, ``exhaust`` =
vent (they are stored under the canonical name); the older ``open`` is read as ``supply``
with a deprecation warning.

Two ways to write one:

* a phase list, ``"supply:0.5,hold:1,vent:0.5"`` (:meth:`Schedule.parse`);
* a list of switching events ``(time_s, state)`` (:meth:`Schedule.from_events`,
  :meth:`Schedule.load` for a JSON or CSV file). Event times are absolute, strictly
  increasing and >= 0; before the first event the valve is closed (``hold``); the run ends
  at an ``"end"`` event (which must be the last) or at a given total duration.

:meth:`Schedule.repeated` repeats the whole cycle. Everything here is pure Python.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

from pneugym.errors import ParameterError, check_int
from pneugym.fluid.valve import DEPRECATED_STATES, VALVE_STATES, valve_state

END = "end"
ALIASES = {"supply": "supply", "hold": "hold", "seal": "hold", "sealed": "hold",
           "close": "hold", "closed": "hold", "vent": "vent", "exhaust": "vent"}
#: The default of ``pneugym experiment valve``: inflate, hold, deflate.
DEFAULT_SCHEDULE = "supply:0.5,hold:1,vent:0.5"
_TIME_EPS = 1e-12  # relative tolerance when comparing times


def canonical_state(state) -> str:
    """The canonical valve state for ``state`` (case-insensitive, aliases allowed)."""
    if isinstance(state, str) and state.strip().lower() in DEPRECATED_STATES:
        return valve_state(state.strip().lower())
    if not isinstance(state, str) or state.strip().lower() not in ALIASES:
        raise ParameterError(f"valve state must be one of {', '.join(VALVE_STATES)} (aliases: "
                             f"{', '.join(k for k in ALIASES if k not in VALVE_STATES)}), "
                             f"got {state!r}")
    return ALIASES[state.strip().lower()]


def _seconds(name: str, value, *, allow_zero: bool) -> float:
    try:
        t = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number of seconds, got {value!r}") from None
    if not math.isfinite(t) or t < 0 or (t == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ParameterError(f"{name} must be finite and {bound} s, got {value!r}")
    return t


@dataclass(frozen=True)
class Phase:
    """One valve state (``supply``, ``hold`` or ``vent``) held for ``duration`` seconds (> 0)."""

    state: str
    duration: float

    def __post_init__(self):
        object.__setattr__(self, "state", canonical_state(self.state))
        object.__setattr__(self, "duration",
                           _seconds(f"duration of the {self.state!r} phase", self.duration,
                                    allow_zero=False))


@dataclass(frozen=True)
class Schedule:
    """A valve schedule: phases held one after the other from t = 0."""

    phases: tuple[Phase, ...]

    def __post_init__(self):
        phases = tuple(self.phases)
        if not phases:
            raise ParameterError("a schedule needs at least one phase, e.g. 'supply:0.5'")
        for k, ph in enumerate(phases):
            if not isinstance(ph, Phase):
                raise ParameterError(f"phases[{k}] must be a Phase, got {ph!r}")
        object.__setattr__(self, "phases", phases)

    # -- construction -----------------------------------------------------------------
    @classmethod
    def parse(cls, text: str) -> "Schedule":
        """``"supply:0.5,hold:1,vent:0.5"`` -> Schedule (durations in s)."""
        if not isinstance(text, str) or not text.strip():
            raise ParameterError(f"schedule must be a list like {DEFAULT_SCHEDULE!r}, got {text!r}")
        phases = []
        for k, item in enumerate(text.split(",")):
            item = item.strip()
            if not item:
                raise ParameterError(f"schedule {text!r}: empty phase at position {k + 1}")
            state, sep, dur = item.partition(":")
            if not sep:
                raise ParameterError(f"schedule {text!r}: phase {item!r} must be STATE:SECONDS, "
                                     f"e.g. 'supply:0.5'")
            phases.append(Phase(state, _seconds(f"schedule {text!r}: duration of {item!r}",
                                                dur.strip(), allow_zero=False)))
        return cls(tuple(phases))

    @classmethod
    def from_events(cls, events, duration: float | None = None) -> "Schedule":
        """Switching events ``[(time_s, state), ...]`` -> Schedule.

        Times are absolute (s), >= 0 and strictly increasing. The valve is closed (hold)
        before the first event. The run ends at an ``"end"`` event (only allowed last) or,
        without one, at ``duration`` (total run time, s, after the last event).
        """
        try:
            items = [tuple(e) for e in events]
        except TypeError:
            raise ParameterError(f"events must be a list of (time_s, state) pairs, got {events!r}") from None
        if not items:
            raise ParameterError("events must hold at least one (time_s, state) pair")
        times, states = [], []
        for k, item in enumerate(items):
            if len(item) != 2:
                raise ParameterError(f"event {k + 1} must be a (time_s, state) pair, got {item!r}")
            t = _seconds(f"time of event {k + 1}", item[0], allow_zero=True)
            s = item[1]
            if isinstance(s, str) and s.strip().lower() == END:
                if k != len(items) - 1:
                    raise ParameterError(f"event {k + 1}: 'end' must be the last event")
                s = END
            else:
                s = canonical_state(s)
            if times and not t > times[-1]:
                raise ParameterError(f"event times must be strictly increasing: event {k + 1} at "
                                     f"{t:g} s follows {times[-1]:g} s")
            times.append(t)
            states.append(s)
        if states[-1] == END:
            if duration is not None and abs(float(duration) - times[-1]) > _TIME_EPS * max(1.0, times[-1]):
                raise ParameterError(f"events end at {times[-1]:g} s ('end' event) but duration "
                                     f"{duration!r} s was also given")
            if len(times) == 1:
                raise ParameterError("events hold only an 'end' event")
            end = times[-1]
            times, states = times[:-1], states[:-1]
        else:
            if duration is None:
                raise ParameterError("events need a final (time_s, 'end') event or a total "
                                     "duration (--duration) to say when the run stops")
            end = _seconds("duration", duration, allow_zero=False)
            if not end > times[-1]:
                raise ParameterError(f"duration {end:g} s must be after the last event at "
                                     f"{times[-1]:g} s")
        phases = []
        if times[0] > 0:
            phases.append(Phase("hold", times[0]))
        bounds = times[1:] + [end]
        for t0, t1, s in zip(times, bounds, states):
            phases.append(Phase(s, t1 - t0))
        return cls(tuple(phases))

    @classmethod
    def load(cls, path, duration: float | None = None) -> "Schedule":
        """Read switching events from a ``.json`` or ``.csv`` file (see :func:`read_events`)."""
        return cls.from_events(read_events(path), duration)

    def repeated(self, n: int) -> "Schedule":
        """The schedule run ``n`` >= 1 times back to back."""
        n = check_int("repeat", n, 1, 100_000)
        return Schedule(self.phases * n)

    def with_durations(self, state: str, duration: float) -> "Schedule":
        """A copy in which every phase of ``state`` lasts ``duration`` seconds (for sweeps)."""
        state = canonical_state(state)
        if not any(p.state == state for p in self.phases):
            raise ParameterError(f"the schedule {self.to_text()!r} has no {state!r} phase to set "
                                 f"the duration of")
        return Schedule(tuple(Phase(p.state, duration) if p.state == state else p
                              for p in self.phases))

    # -- queries --------------------------------------------------------------------------
    @property
    def duration(self) -> float:
        """Total run time, s."""
        return float(math.fsum(p.duration for p in self.phases))

    def switch_times(self) -> list[float]:
        """Start time of every phase (s); the first is 0."""
        out, t = [], 0.0
        for p in self.phases:
            out.append(t)
            t += p.duration
        return out

    def state_at(self, t: float) -> str:
        """State in effect at time ``t`` (right-continuous: a switch at t counts; the last
        phase's state at and after the end)."""
        starts = self.switch_times()
        state = self.phases[0].state
        for s, p in zip(starts, self.phases):
            if t >= s - _TIME_EPS * max(1.0, s):
                state = p.state
        return state

    def to_text(self) -> str:
        """The phase-list form, ``"supply:0.5,hold:1"`` (round-trips through :meth:`parse`)."""
        return ",".join(f"{p.state}:{p.duration:.17g}" for p in self.phases)

    def to_events(self) -> list[tuple[float, str]]:
        """Switching events with a final ``"end"`` (round-trips through :meth:`from_events`)."""
        return [(t, p.state) for t, p in zip(self.switch_times(), self.phases)] + [(self.duration, END)]

    def to_json(self) -> dict:
        return {"phases": [{"state": p.state, "duration_s": p.duration} for p in self.phases],
                "text": self.to_text(), "duration_s": self.duration}


def read_events(path) -> list[tuple[float, str]]:
    """Switching events from a file.

    ``.json``: a list of ``[time_s, state]`` pairs or of ``{"time": t, "state": s}``
    objects (``"t"`` or ``"time_s"`` also work), optionally wrapped as ``{"events": [...]}``.
    ``.csv``: rows ``time_s,state``; an optional header row and ``#`` comment lines are
    skipped.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".csv"):
        raise ParameterError(f"events file must end in .json or .csv, got {str(path)!r}")
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f"cannot read events file {str(path)!r}: {exc.strerror or exc}") from None
    if suffix == ".json":
        return _events_from_json(text, path)
    return _events_from_csv(text, path)


def _events_from_json(text: str, path: Path):
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ParameterError(f"events file {str(path)!r} is not valid JSON: {exc}") from None
    except RecursionError:  # json.loads recurses once per level of nesting
        raise ParameterError(f"events file {str(path)!r}: the JSON is nested too deeply; expected "
                             f"a list of [time_s, state] pairs") from None
    if isinstance(data, dict):
        if "events" not in data:
            raise ParameterError(f"events file {str(path)!r}: a JSON object needs an 'events' list")
        data = data["events"]
    if not isinstance(data, list):
        raise ParameterError(f"events file {str(path)!r}: expected a list of events")
    events = []
    for k, item in enumerate(data):
        if isinstance(item, dict):
            t = next((item[key] for key in ("time", "t", "time_s") if key in item), None)
            if t is None or "state" not in item:
                raise ParameterError(f"events file {str(path)!r}: event {k + 1} needs 'time' and "
                                     f"'state', got {item!r}")
            events.append((t, item["state"]))
        elif isinstance(item, (list, tuple)) and len(item) == 2:
            events.append(tuple(item))
        else:
            raise ParameterError(f"events file {str(path)!r}: event {k + 1} must be [time_s, state] "
                                 f"or {{'time': ..., 'state': ...}}, got {item!r}")
    return events


def _events_from_csv(text: str, path: Path):
    events = []
    rows = [r for r in csv.reader(io.StringIO(text))
            if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    for k, row in enumerate(rows):
        cells = [c.strip() for c in row]
        if len(cells) != 2:
            raise ParameterError(f"events file {str(path)!r}: row {k + 1} must be 'time_s,state', "
                                 f"got {','.join(row)!r}")
        if k == 0:
            try:
                float(cells[0])
            except ValueError:
                continue  # a header row
        events.append((cells[0], cells[1]))
    if not events:
        raise ParameterError(f"events file {str(path)!r} holds no events")
    return events


__all__ = ["ALIASES", "DEFAULT_SCHEDULE", "END", "Phase", "Schedule", "VALVE_STATES",
           "canonical_state", "read_events"]
