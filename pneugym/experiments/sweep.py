"""Parameter sweeps of valve experiments: parallel, incremental, resumable.

A sweep runs one schedule on one base :class:`~pneugym.experiments.valve.ValveConfig` for
every point of a grid of parameter values and records the scalar results of each point
(:meth:`ValveResult.summary`: final bend, actuation delay, ...).

Parameters (:data:`PARAMETERS`): the schedule's phase durations (``supply_time``,
``hold_time``, ``vent_time``: every phase of that state gets the value; the older
``open_time`` is read as ``supply_time``, with a deprecation warning; ``repeat``), any
parameter of :class:`ValveConfig` by its flat name
(:data:`~pneugym.experiments.valve.CONFIG_PARAMETERS`: ``bladders``, ``r_channel``,
``supply_pa``, ...; aliases in :data:`ALIASES`, e.g. ``N``), and the groups of Eq. 29:
``pi_E`` (sets E so that the bladders' Π_E = E w / (p_in r_bladder) has the value, p_in =
the supply) and ``pi_P`` (sets p_atm = Π_P * supply). Values: a comma list, ``lin:A,B,N``
or ``geom:A,B,N``.

Results go to a JSON-lines file, one line per finished point, written (flushed and
fsynced) as each point finishes. Each line holds the point's ``key`` (its parameters as
canonical JSON) and ``base_id`` (a hash of the base configuration and schedule). Running
the same sweep again skips every point whose key is already in the file -- an interrupted
sweep resumes where it stopped; a truncated last line (a kill during the write) is
dropped; a line that cannot be read is moved to ``FILE.bad`` (with a warning) and its point
computed again. A failed point (its line has an ``error``) counts as done unless
``retry_failed`` is given. Beside the file, ``FILE.spec.json`` records what the sweep is
(its parameter names, base configuration and schedule): a sweep of other parameters, or of
another base, is refused with the difference named, so two sweeps never mix their lines.

One sweep at a time writes a results file: an exclusive lock (``FILE.lock``, ``flock``,
released by the operating system when the process dies) refuses a second one.
Stopping: SIGINT or SIGTERM stops the workers and raises :class:`SweepStopped` saying
what was kept; pool workers also die with the sweep when it is killed (SIGKILL), by
``PR_SET_PDEATHSIG`` on Linux and by watching their parent elsewhere. A worker that
dies (killed, out of memory) ends the sweep with :class:`SweepError`; the finished points
are kept.

Network sweeps (a :class:`~pneugym.experiments.network.NetworkValveConfig` on the compiled
backend) run the points that share a topology, schedule and sampling (only parameters such
as a tube's length or an orifice's C differ; :func:`~pneugym.experiments.network.batch_key`)
as one :class:`~pneugym.network.BatchedNetworkStepper` batch: one compiled call per output
interval for all of them, each point with its own adaptive steps, so its record is bit for
bit the one a run of that point alone gives. Points whose cell counts (or schedule) differ
run one by one. A batch is split into ``workers`` parts (at most :data:`MAX_BATCH_POINTS`
points each) that run like single points; its records are written when it finishes (a
stopped sweep keeps the batches that finished). A batch that fails (one copy's solve
fails, so all stop) runs its points one by one, so each failed point records its own error.

Sweeps of other work: a *sweep task* (:func:`is_task`: ``to_json``, ``sweep_check``,
``sweep_run``) in place of the valve configuration, with no schedule, runs its points on the
same back ends, with the same results file, resume, lock and stop (``pneugym fit --each``
runs many fits so).

Execution: ``workers=1`` runs in this process; ``workers > 1`` on a
``concurrent.futures.ProcessPoolExecutor``; ``ray=...`` on a Ray cluster (optional
dependency): ``"local"`` starts a local instance with ``workers`` CPUs, ``"auto"`` joins
the cluster this machine belongs to, ``"HOST:PORT"`` (or ``"ray://HOST:PORT"``) joins that
one (pneugym must be installed on its nodes). The points are deterministic, so every
backend gives the same numbers.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from pneugym.errors import ParameterError, PneugymError, check_int, parse_value_list
from pneugym.experiments.network import NetworkValveConfig, batch_key, run_network_valve_batch
from pneugym.experiments.schedule import Schedule
from pneugym.experiments.valve import CONFIG_PARAMETERS, METRICS, ValveConfig, run_valve
from pneugym.outputs import write_text
from pneugym.report import figure, save_figure

SCHEDULE_PARAMETERS = ("supply_time", "hold_time", "vent_time", "repeat")
#: Older parameter names, still read (with a deprecation warning).
DEPRECATED_PARAMETERS = {"open_time": "supply_time"}
GROUP_PARAMETERS = ("pi_E", "pi_P")
#: Every sweepable parameter name.
PARAMETERS = SCHEDULE_PARAMETERS + GROUP_PARAMETERS + CONFIG_PARAMETERS
ALIASES = {"N": "bladders", "n_bladders": "bladders", "supply": "supply_pa",
           "conductance": "conductance_m3", "compliance": "compliance_deg_per_bar",
           "E": "youngs", "pi_e": "pi_E", "pi_p": "pi_P"}
_INT_PARAMETERS = ("repeat", "bladders", "cells_per_channel", "cells_per_bladder", "longwave_cells")
_TEXT_PARAMETERS = ("model", "longwave_form", "backend")
#: Metrics of :meth:`ValveResult.summary` that a sweep line holds.
DEFAULT_METRIC_FOR_SCHEDULE = "final_heading_deg"
DEFAULT_METRIC = "delay_s"
#: The most points one sweep may have (the grid is checked before it is built).
MAX_POINTS = 1_000_000
#: Seconds to wait for Ray to start or join a cluster before giving up.
RAY_CONNECT_TIMEOUT_S = 60.0
#: The most points of one compiled batch of a network sweep (results are written per batch).
MAX_BATCH_POINTS = 64


class SweepError(PneugymError, RuntimeError):
    """A sweep could not go on (a worker died, another sweep holds the results file); the
    message says what was kept."""

    exit_status = 1


class SweepStopped(SweepError):
    """The sweep was stopped by a signal (SIGINT, SIGTERM); the message says what was kept."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum
        self.exit_status = 128 + signum


def check_metric(metric: str, config=None) -> str:
    """``metric`` after checking it is one of :data:`~pneugym.experiments.valve.METRICS` (or,
    for a network ``config``, of its ``metrics()``)."""
    allowed = config.metrics() if isinstance(config, NetworkValveConfig) else METRICS
    if metric not in allowed:
        raise ParameterError(f"unknown metric {metric!r}; allowed: {', '.join(allowed)}")
    return metric


def canonical_parameter(name: str) -> str:
    """The canonical name of a sweep parameter (aliases allowed)."""
    if not isinstance(name, str):
        raise ParameterError(f"parameter name must be a string, got {name!r}")
    name = ALIASES.get(name.strip(), name.strip())
    if name in DEPRECATED_PARAMETERS:
        new = DEPRECATED_PARAMETERS[name]
        warnings.warn(f"sweep parameter {name!r} is now called {new!r}; {name!r} will stop being accepted in a "
                      f"later release", FutureWarning, stacklevel=2)
        name = new
    if "." in name:  # NAME.FIELD of a network experiment (checked by NetworkValveConfig.with_params)
        return name
    if name not in PARAMETERS:
        raise ParameterError(f"unknown sweep parameter {name!r}; allowed: {', '.join(PARAMETERS)} "
                             f"(aliases: {', '.join(ALIASES)})")
    return name


def parse_values(name: str, text) -> list:
    """Values of parameter ``name`` from ``"a,b,c"``, ``"lin:A,B,N"`` or ``"geom:A,B,N"``."""
    name = canonical_parameter(name)
    raw = list(text) if isinstance(text, (list, tuple)) else parse_value_list(f"values of {name}", text)
    return [_convert(name, v) for v in raw]


def _convert(name, v):
    if name in _TEXT_PARAMETERS:
        return str(v)
    if "." in name:  # a network field: a number, a bool, a table or a text, as --set reads it
        from pneugym.settings import parse_value

        return parse_value(v) if isinstance(v, str) else v
    if name in _INT_PARAMETERS:
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ParameterError(f"values of {name} must be integers, got {v!r}") from None
        if not f.is_integer():
            raise ParameterError(f"values of {name} must be integers, got {v!r}")
        return int(f)
    if name == "conductance_m3" and isinstance(v, str) and v.lower() in ("ideal", "inf"):
        return "ideal"
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"values of {name} must be numbers, got {v!r}") from None
    if not math.isfinite(f):
        raise ParameterError(f"values of {name} must be finite, got {v!r}")
    return f


def grid_points(axes: Sequence[tuple[str, Sequence]]) -> list[dict]:
    """The Cartesian product of ``[(name, values), ...]`` as a list of {name: value} dicts
    (the first axis varies slowest); duplicates are dropped, order kept."""
    names = [canonical_parameter(n) for n, _ in axes]
    if len(set(names)) != len(names):
        raise ParameterError(f"each parameter may be swept once, got {names}")
    count = math.prod(len(list(v)) for _, v in axes)
    if count > MAX_POINTS:
        raise ParameterError(f"the grid has {' x '.join(str(len(list(v))) for _, v in axes)} = "
                             f"{count} points; at most {MAX_POINTS} per sweep")
    out, seen = [], set()
    for combo in itertools.product(*[list(v) for _, v in axes]):
        point = dict(zip(names, combo))
        k = point_key(point)
        if k not in seen:
            seen.add(k)
            out.append(point)
    return out


def is_task(config) -> bool:
    """True for a sweep task: an object other than a valve configuration that a sweep runs point
    by point, with ``to_json()`` (the base every point shares, hashed into the base id),
    ``sweep_check(params)`` (ParameterError for a bad point, before anything runs) and
    ``sweep_run(params) -> dict`` (the point's metrics; JSON-able). It is pickled to process
    workers and Ray, so it must pickle; its schedule is None."""
    return callable(getattr(config, "sweep_run", None)) and callable(getattr(config, "sweep_check", None))


def point_key(params: dict) -> str:
    """Canonical JSON of a point's parameters: its identity in the results file."""
    return json.dumps(params, sort_keys=True, separators=(",", ":"))


def base_id(config: ValveConfig, schedule: Schedule) -> str:
    """12-hex hash of the base configuration and schedule (what every point shares)."""
    text = json.dumps({"config": config.to_json(), "schedule": None if schedule is None else schedule.to_text()},
                      sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def point_setup(config: ValveConfig, schedule: Schedule, params: dict):
    """(config, schedule) of one point; ParameterError for a bad value."""
    if is_task(config):
        config.sweep_check(params)
        return config, schedule
    sched = schedule
    repeat = 1
    cfg_params = {}
    for name, value in params.items():
        name = canonical_parameter(name)
        if name in ("supply_time", "hold_time", "vent_time"):
            sched = sched.with_durations(name[:-5], value)
        elif name == "repeat":
            repeat = check_int("repeat", value, 1, 100_000)
        else:
            cfg_params[name] = value
    if repeat > 1:
        sched = sched.repeated(repeat)
    return config.with_params(**cfg_params), sched


def run_point(config: ValveConfig, schedule: Schedule, params: dict, bid: str = "") -> dict:
    """Run one point; the record written as one JSON line (top level so it pickles)."""
    t0 = time.perf_counter()
    record = {"key": point_key(params), "base_id": bid, "params": params}
    try:
        cfg, sched = point_setup(config, schedule, params)
        if is_task(cfg):
            metrics = dict(cfg.sweep_run(params))
            metrics.setdefault("solver_seconds", None)
        else:
            res = cfg.run(sched) if isinstance(cfg, NetworkValveConfig) else run_valve(sched, cfg)
            metrics = res.summary()
        record["solver_seconds"] = metrics.pop("solver_seconds")  # keep metrics deterministic
        record["metrics"] = _finite_or_none(metrics)
        record["error"] = None
    except Exception as exc:  # a failed point is recorded, the sweep goes on
        record["metrics"] = None
        record["error"] = f"{type(exc).__name__}: {exc}"
    record["elapsed_s"] = time.perf_counter() - t0
    record["pid"] = os.getpid()
    record["finished_at"] = time.time()
    return record


def run_unit(config, schedule: Schedule, points: list, bid: str = "") -> list:
    """Run one unit of a sweep: a single point (:func:`run_point`) or a batch of network
    points of one :func:`~pneugym.experiments.network.batch_key` (:func:`run_batch`); the
    records, in the order of ``points`` (top level so it pickles)."""
    if len(points) == 1:
        return [run_point(config, schedule, points[0], bid)]
    return run_batch(config, schedule, points, bid)


def run_batch(config: NetworkValveConfig, schedule: Schedule, points: list, bid: str = "") -> list:
    """Run network ``points`` of one batch key as one compiled batch; each record is the one
    :func:`run_point` writes (the same metrics, bit for bit) plus ``batch``: the batch's
    size and wall time. If the batch fails, its points run one by one."""
    t0 = time.perf_counter()
    try:
        runs = [point_setup(config, schedule, p)[::-1] for p in points]
        results = run_network_valve_batch(runs)
    except Exception:  # one copy failed (all stop together): each point records its own outcome
        return [run_point(config, schedule, p, bid) for p in points]
    elapsed = time.perf_counter() - t0
    out = []
    for p, res in zip(points, results):
        metrics = res.summary()
        rec = {"key": point_key(p), "base_id": bid, "params": p,
               "solver_seconds": metrics.pop("solver_seconds"), "metrics": _finite_or_none(metrics),
               "error": None, "elapsed_s": elapsed / len(points), "pid": os.getpid(),
               "batch": {"size": len(points), "elapsed_s": elapsed}}
        rec["finished_at"] = time.time()
        out.append(rec)
    return out


def sweep_units(todo: list, config, schedule: Schedule, parts: int = 1) -> list:
    """The units a sweep runs (lists of (key, params)): network points that share a batch key
    in batches (split into at least ``parts`` of at most :data:`MAX_BATCH_POINTS`), every
    other point alone."""
    if not isinstance(config, NetworkValveConfig) or config.backend != "compiled":
        return [[item] for item in todo]
    groups = {}
    for item in todo:
        try:
            cfg, sched = point_setup(config, schedule, item[1])
            key = batch_key(sched, cfg)
        except Exception:  # the point's own run records the error
            key = None
        groups.setdefault(("alone", item[0]) if key is None else key, []).append(item)
    units = []
    for items in groups.values():
        n = max(-(-len(items) // MAX_BATCH_POINTS), min(parts, len(items)))
        size, extra = divmod(len(items), n)
        lo = 0
        for k in range(n):
            hi = lo + size + (k < extra)
            units.append(items[lo:hi])
            lo = hi
    return units


def _finite_or_none(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


class ResultStore:
    """The JSON-lines results file: one finished point per line, appended as they finish.

    Beside it: ``FILE.bad`` (lines that could not be read, moved there), ``FILE.spec.json``
    (what the sweep is) and ``FILE.lock`` (held while a sweep writes).
    """

    def __init__(self, path):
        self.path = Path(path)
        self.bad_path = self.path.with_name(self.path.name + ".bad")
        self.spec_path = self.path.with_name(self.path.name + ".spec.json")
        self.lock_path = self.path.with_name(self.path.name + ".lock")

    def load(self, bid: str | None = None, params: Sequence[str] | None = None) -> dict:
        """{key: record} of the complete lines (the last line of a key wins).

        Drops a truncated last line from the file; moves lines that are not sweep records
        to :attr:`bad_path` with a warning. ParameterError if a line belongs to another base
        (``bid``) or to a sweep of other parameters (``params``).
        """
        if not self.path.exists():
            return {}
        data = self.path.read_bytes()
        complete = data.rfind(b"\n") + 1  # a line counts once its newline is on disk
        records, good, bad = {}, [], []
        for k, line in enumerate(data[:complete].split(b"\n")[:-1]):
            if not line.strip():
                continue
            rec = _parse_record(line)
            if rec is None:
                bad.append((k + 1, line))
                continue
            if bid is not None and rec.get("base_id") != bid:
                raise ParameterError(
                    f"results file {str(self.path)!r} holds a sweep of another base "
                    f"configuration/schedule (base_id {rec.get('base_id')!r}, this sweep "
                    f"{bid!r}); use another --out or pass --fresh to start over")
            if params is not None and sorted(rec["params"]) != sorted(params):
                raise ParameterError(
                    f"results file {str(self.path)!r} holds a sweep of {', '.join(sorted(rec['params']))}; "
                    f"this sweep is of {', '.join(sorted(params))}: use another --out (or --fresh "
                    f"to discard those results)")
            records[rec["key"]] = rec
            good.append(line)
        if bad:
            self._quarantine(bad, good)
        elif complete < len(data):  # the tail of a line cut by a kill: drop it
            with self.path.open("r+b") as fh:
                fh.truncate(complete)
        return records

    def _quarantine(self, bad, good) -> None:
        """Append the unreadable lines to :attr:`bad_path`, rewrite the file without them."""
        with self.bad_path.open("ab") as fh:
            fh.write(b"".join(line + b"\n" for _, line in bad))
            fh.flush()
            os.fsync(fh.fileno())
        write_text(self.path, "".join(line.decode("utf-8", "replace") + "\n" for line in good))
        where = ", ".join(str(k) for k, _ in bad[:10]) + (", ..." if len(bad) > 10 else "")
        warnings.warn(f"results file {str(self.path)!r}: {len(bad)} unreadable line(s) (line {where}) "
                      f"moved to {str(self.bad_path)!r}; their points are computed again",
                      SweepWarning, stacklevel=3)

    def append(self, record: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = json.dumps(record, sort_keys=True, allow_nan=False) + "\n"
        with self.path.open("a") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())

    def check_spec(self, spec: dict) -> None:
        """Refuse this sweep when :attr:`spec_path` says the results belong to another sweep
        (naming what differs)."""
        if self.spec_path.exists():
            try:
                old = json.loads(self.spec_path.read_text())
            except (ValueError, RecursionError, UnicodeDecodeError):
                old = None
            if isinstance(old, dict) and old != spec:
                raise ParameterError(f"results file {str(self.path)!r} holds another sweep "
                                     f"(another base or other parameters): {_spec_difference(old, spec)}; "
                                     f"use another --out or pass --fresh to start over")

    def write_spec(self, spec: dict) -> None:
        if not self.spec_path.exists():
            write_text(self.spec_path, json.dumps(spec, indent=1, sort_keys=True) + "\n")

    def remove(self) -> None:
        """Delete the results and the spec (``--fresh``); the quarantine file is kept."""
        for p in (self.path, self.spec_path):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()

    @contextlib.contextmanager
    def lock(self):
        """Hold the exclusive lock of the results file; SweepError if another sweep has it."""
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise SweepError(f"another sweep (pid {holder}) is writing {str(self.path)!r}; wait "
                             f"for it to finish or give another --out") from None
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            yield fd
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


class SweepWarning(UserWarning):
    """Something in a results file was set aside (e.g. unreadable lines)."""


def _parse_record(line: bytes):
    """The record of one line, or None when the line is not a sweep record."""
    try:
        rec = json.loads(line)
    except (ValueError, RecursionError):
        return None
    if not isinstance(rec, dict) or not isinstance(rec.get("key"), str) \
            or not isinstance(rec.get("params"), dict):
        return None
    return rec


def sweep_spec(config: ValveConfig, schedule: Schedule, params: Sequence[str]) -> dict:
    """What a sweep is, apart from its values: parameter names, base configuration, schedule."""
    return {"params": sorted(params), "base_id": base_id(config, schedule),
            "config": json.loads(json.dumps(config.to_json(), default=str)),
            "schedule": None if schedule is None else schedule.to_text()}


def _spec_difference(old: dict, new: dict) -> str:
    parts = []
    if old.get("params") != new["params"]:
        parts.append(f"parameters {', '.join(old.get('params') or [])} there, "
                     f"{', '.join(new['params'])} here")
    if old.get("schedule") != new["schedule"]:
        parts.append(f"schedule {old.get('schedule')!r} there, {new['schedule']!r} here")
    oc, nc = old.get("config") or {}, new["config"]
    for k in sorted(set(oc) | set(nc)):
        if oc.get(k) != nc.get(k):
            parts.append(f"{k} = {oc.get(k)!r} there, {nc.get(k)!r} here")
    return "; ".join(parts[:6]) or "the recorded base differs"


@dataclass
class SweepReport:
    """What :func:`run_sweep` did: the records of all requested points, in request order."""

    path: Path
    records: list
    computed: int
    skipped: int
    seconds: float
    backend: str
    workers: int
    params: list = field(default_factory=list)
    batches: list = field(default_factory=list)  #: sizes of the compiled batches planned (network sweeps)
    batched: int = 0  #: points computed in a compiled batch (the rest ran one by one)

    def values(self, metric: str) -> list:
        return [None if r.get("metrics") is None else r["metrics"].get(metric) for r in self.records]


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def run_sweep(points: Sequence[dict], config: ValveConfig, schedule: Schedule, path, *,
              workers: int | None = None, ray: str | None = None, progress: bool = True,
              fresh: bool = False, max_points: int | None = None, retry_failed: bool = False,
              on_record: Callable[[dict], None] | None = None, batch: bool = True) -> SweepReport:
    """Run every point not already in the results file ``path``; see the module docstring.

    ``max_points`` stops after that many newly computed points (a deliberate interruption,
    for tests and for chunking a long sweep). ``retry_failed`` computes the points whose
    earlier line holds an error again. ``on_record`` is called with each new record.
    ``batch=False`` runs every network point on its own (no compiled batches).
    """
    task = is_task(config)
    if not task and not isinstance(config, (ValveConfig, NetworkValveConfig)):
        raise ParameterError(f"config must be a ValveConfig, a NetworkValveConfig or a sweep task, got "
                             f"{type(config).__name__}")
    if not task and not isinstance(schedule, Schedule):
        raise ParameterError(f"schedule must be a Schedule, got {type(schedule).__name__}")
    workers = _default_workers() if workers is None else check_int("workers", workers, 1, 4096)
    if ray is not None and ray not in ("local", "auto") and ":" not in str(ray):
        raise ParameterError(f"ray must be local, auto or HOST:PORT, got {ray!r}")
    if max_points is not None:
        max_points = check_int("max_points", max_points, 0)
    points = [dict(p) for p in points]
    if not points:
        raise ParameterError("a sweep needs at least one point")
    if len(points) > MAX_POINTS:
        raise ParameterError(f"a sweep may have at most {MAX_POINTS} points, got {len(points)}")
    for p in points:  # validate every point before anything runs
        point_setup(config, schedule, p)
    names = list(dict.fromkeys(n if task else canonical_parameter(n) for p in points for n in p))
    bid = base_id(config, schedule)
    spec = sweep_spec(config, schedule, names)
    store = ResultStore(path)
    with store.lock() as lock_fd:
        if fresh:
            store.remove()
        store.check_spec(spec)
        done = store.load(bid, names)
        store.write_spec(spec)
        keys = [point_key(p) for p in points]
        todo = [(k, p) for k, p in zip(keys, points)
                if k not in done or (retry_failed and done[k].get("error"))]
        todo = list({k: (k, p) for k, p in todo}.values())
        skipped = len(points) - len(todo)
        if max_points is not None:
            todo = todo[:max_points]

        t0 = time.perf_counter()
        computed = batched = 0

        def record(rec):
            nonlocal computed, batched
            store.append(rec)
            done[rec["key"]] = rec
            computed += 1
            batched += "batch" in rec
            if on_record is not None:
                on_record(rec)

        def kept() -> str:
            have = sum(1 for k in set(keys) if k in done)
            return (f"{computed} point(s) computed in this run, {have} of {len(set(keys))} in "
                    f"total, are kept in {str(store.path)!r}; run the same command again to resume")

        backend = "serial"
        units = sweep_units(todo, config, schedule, workers) if batch else [[item] for item in todo]
        batches = [len(u) for u in units if len(u) > 1]
        if todo:
            try:
                # a pool or Ray run polls for the stop: a handler that raised would fire inside
                # fork hooks and finalisers while workers start, where Python drops the raise
                with _stop_on_signals(raise_now=not ray and not (workers > 1 and len(units) > 1)):
                    if ray:
                        backend = "ray"
                        _run_ray(units, config, schedule, bid, ray, workers, progress, record)
                    elif workers > 1 and len(units) > 1:
                        backend = "processes"
                        _run_processes(units, config, schedule, bid, workers, progress, record, lock_fd)
                    else:
                        _run_serial(units, config, schedule, bid, progress, record)
            except _Stop as stop:
                name = signal.Signals(stop.signum).name
                raise SweepStopped(f"sweep stopped by {name}: the workers were stopped; {kept()}",
                                   stop.signum) from None
            except _WorkerDied as exc:
                raise SweepError(f"a worker process died while computing a point ({exc}; killed, "
                                 f"or out of memory?); the points it was running were not "
                                 f"recorded; {kept()}") from None
    return SweepReport(store.path, [done[k] for k in keys if k in done], computed, skipped,
                       time.perf_counter() - t0, backend, workers, names, batches, batched)


class _Stop(BaseException):
    """Raised in the main thread by SIGINT/SIGTERM while a sweep runs (not an Exception, so
    a point's own error handling does not swallow it)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


class _WorkerDied(Exception):
    """A pool worker died (concurrent.futures' BrokenProcessPool)."""


@contextlib.contextmanager
def _stop_on_signals(raise_now: bool = True):
    """Turn SIGINT and SIGTERM into :class:`_Stop` while the block runs (main thread only;
    elsewhere signals cannot be handled and the block runs as it is).

    ``raise_now``: the handler raises at once (a serial run, interrupted mid-point); else it
    only records the signal and the runner's :func:`_check_stop` raises at its next poll."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        _STOP_REQUESTED.append(signum)
        if raise_now:
            raise _Stop(signum)

    _STOP_REQUESTED.clear()
    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        _STOP_REQUESTED.clear()


#: Signals the handler of :func:`_stop_on_signals` has seen. Python drops an exception a
#: signal handler raises while a weakref callback or ``__del__`` runs (e.g. inside the import
#: machinery), so the runners also check this after each unit and while they wait.
_STOP_REQUESTED: list = []


def _check_stop() -> None:
    if _STOP_REQUESTED:
        raise _Stop(_STOP_REQUESTED[0])


def _bar(total, progress):
    from tqdm.auto import tqdm

    return tqdm(total=total, disable=not progress, desc="sweep", unit="point", leave=True)


def _points(unit) -> list:
    return [p for _, p in unit]


def _run_serial(units, config, schedule, bid, progress, record):
    with _bar(sum(map(len, units)), progress) as bar:
        for unit in units:
            for rec in run_unit(config, schedule, _points(unit), bid):
                record(rec)
                bar.update()
            _check_stop()


def _mp_context():
    methods = multiprocessing.get_all_start_methods()
    # fork is fastest (the numba kernel is already loaded); the pool is made before any
    # helper thread (tqdm's monitor) exists.
    return multiprocessing.get_context("fork" if "fork" in methods else None)


def _die_with_parent(parent_pid: int) -> None:
    """Make this process end when ``parent_pid`` does (a SIGKILLed sweep leaves no orphans):
    PR_SET_PDEATHSIG on Linux, else a thread that watches the parent."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(1, signal.SIGKILL, 0, 0, 0) == 0:  # 1 = PR_SET_PDEATHSIG
                if os.getppid() != parent_pid:  # the parent died before prctl took effect
                    os._exit(1)
                return
        except (OSError, AttributeError):  # pragma: no cover - no prctl in this libc
            pass

    def watch():  # pragma: no cover - not Linux
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _worker_init(parent_pid: int, lock_fd: int | None) -> None:
    """Pool worker start: die with the parent, leave SIGINT to the parent (it stops the
    workers and reports), and drop the inherited lock descriptor (the parent's lock is
    released when the parent's descriptor closes, not held on by an orphan)."""
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if lock_fd is not None:
        with contextlib.suppress(OSError):
            os.close(lock_fd)


def _stop_pool(pool) -> None:
    """Kill the pool's workers now (they compute one point for seconds; waiting is not stopping)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.kill()
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(timeout=5)


def _run_processes(units, config, schedule, bid, workers, progress, record, lock_fd=None):
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=min(workers, len(units)), mp_context=_mp_context(),
                               initializer=_worker_init, initargs=(os.getpid(), lock_fd))
    try:
        pending = {pool.submit(run_unit, config, schedule, _points(u), bid) for u in units}
        with _bar(sum(map(len, units)), progress) as bar:
            while pending:
                _check_stop()
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                for fut in finished:
                    try:
                        recs = fut.result()
                    except BrokenProcessPool as exc:
                        raise _WorkerDied(str(exc) or "the pool broke") from None
                    for rec in recs:
                        record(rec)
                        bar.update()
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _ray_init(ray, address: str, workers: int) -> None:
    """ray.init with a time limit: joining an unreachable HOST:PORT otherwise waits for minutes."""
    kwargs = dict(include_dashboard=False, log_to_driver=False)
    outcome = {}

    def connect():
        try:
            if address == "local":
                ray.init(num_cpus=workers, **kwargs)
            else:  # "auto" or HOST:PORT (ray://HOST:PORT for a Ray client)
                ray.init(address=address, **kwargs)
            outcome["ok"] = True
        except BaseException as exc:  # reported in the caller's thread
            outcome["error"] = exc

    thread = threading.Thread(target=connect, name="ray-connect", daemon=True)
    thread.start()
    thread.join(RAY_CONNECT_TIMEOUT_S)
    if thread.is_alive():
        raise ParameterError(f"could not start or join Ray at {address!r} within "
                             f"{RAY_CONNECT_TIMEOUT_S:g} s (is the head node running and reachable "
                             f"from here?)")
    exc = outcome.get("error")
    if exc is not None:
        raise ParameterError(f"could not start or join Ray at {address!r}: {exc}") from None


def _run_ray(units, config, schedule, bid, address, workers, progress, record):
    try:
        import ray
    except ImportError:
        raise ParameterError("--ray needs the optional dependency ray: pip install ray") from None
    started = False
    if not ray.is_initialized():
        _ray_init(ray, address, workers)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(run_unit)
        cfg_ref, sched_ref = ray.put(config), ray.put(schedule)
        pending = [remote.remote(cfg_ref, sched_ref, _points(u), bid) for u in units]
        with _bar(sum(map(len, units)), progress) as bar:
            while pending:
                _check_stop()
                finished, pending = ray.wait(pending, num_returns=1, timeout=0.2)
                for ref in finished:
                    for rec in ray.get(ref):
                        record(rec)
                        bar.update()
    finally:
        if started:
            ray.shutdown()


def write_summary(report: SweepReport, config: ValveConfig, schedule: Schedule, out_dir,
                  metric: str | None = None, plot: bool = True) -> dict:
    """``sweep.json`` (every point's parameters and metrics) and ``sweep.png`` (``metric``
    against the first parameter, one curve per value of the second)."""
    out = Path(out_dir)
    metric = check_metric(metric or default_metric(report.params, config), config)
    table = {"base": {"config": config.to_json(), "schedule": schedule.to_json(),
                      "base_id": base_id(config, schedule)},
             "params": report.params, "metric": metric,
             "points": [{"params": r["params"], "metrics": r.get("metrics"), "error": r.get("error")}
                        for r in report.records],
             "computed": report.computed, "skipped": report.skipped,
             "backend": report.backend, "workers": report.workers, "seconds": report.seconds,
             "batches": report.batches, "points_in_batches": report.batched,
             "points_alone": report.computed - report.batched}
    paths = {"json": out / "sweep.json"}
    write_text(paths["json"], json.dumps(table, indent=1))
    if plot and report.records:
        paths["png"] = plot_sweep(report, metric, out / "sweep.png")
    return paths


def default_metric(params, config=None) -> str:
    """final_heading_deg when the first (x-axis) parameter is a schedule duration, else delay_s;
    for a network: response_s (the slowest actuator's response time)."""
    if isinstance(config, NetworkValveConfig):
        return "response_s"
    return DEFAULT_METRIC_FOR_SCHEDULE if params and params[0] in SCHEDULE_PARAMETERS else DEFAULT_METRIC


def plot_sweep(report: SweepReport, metric: str, path) -> Path:
    """``metric`` against the first parameter, one curve per value of the second."""
    names = report.params
    p1 = names[0]
    p2 = names[1] if len(names) > 1 else None
    groups = {}
    for r in report.records:
        v = None if r.get("metrics") is None else r["metrics"].get(metric)
        g = r["params"].get(p2) if p2 else None
        groups.setdefault(g, []).append((r["params"][p1], np.nan if v is None else v))
    fig, ax = figure(figsize=(6.0, 4.0))
    xs_all = []
    for g, pts in groups.items():
        pts.sort(key=lambda xy: xy[0] if not isinstance(xy[0], str) else 0)
        x, y = zip(*pts)
        xs_all += [v for v in x if not isinstance(v, str)]
        label = None if p2 is None else f"{p2} = {g}" if isinstance(g, str) else f"{p2} = {g:g}"
        ax.plot(x, y, "o-", ms=4, label=label)
    if xs_all and min(xs_all) > 0 and max(xs_all) / min(xs_all) > 20:
        from matplotlib.ticker import NullFormatter

        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(p1)
    ax.set_ylabel(metric)
    if p2:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=100, tight=True)


__all__ = ["ALIASES", "MAX_BATCH_POINTS", "MAX_POINTS", "PARAMETERS", "ResultStore", "SweepError", "SweepReport",
           "SweepStopped", "SweepWarning", "base_id", "canonical_parameter", "check_metric",
           "default_metric", "grid_points", "is_task", "parse_values", "point_key", "point_setup",
           "ray_available", "run_batch", "run_point", "run_sweep", "run_unit", "sweep_spec", "sweep_units",
           "write_summary"]
