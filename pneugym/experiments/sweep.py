"""Parameter sweeps of valve experiments: parallel, incremental, resumable.

A sweep runs one schedule on one base :class:`~pneugym.experiments.valve.ValveConfig` for
every point of a grid of parameter values and records the scalar results of each point
(:meth:`ValveResult.summary`: final bend, actuation delay, ...).

Parameters (:data:`PARAMETERS`): the schedule's phase durations (``open_time``,
``hold_time``, ``vent_time``: every phase of that state gets the value; ``repeat``), any
field of :class:`ValveConfig` (``bladders``, ``r_channel``, ``supply_pa``, ...; aliases in
:data:`ALIASES`, e.g. ``N``), and the groups of Eq. 29: ``pi_E`` (sets E so that the
bladders' Π_E = E w / (p_in r_bladder) has the value, p_in = the supply) and ``pi_P``
(sets p_atm = Π_P * supply). Values: a comma list, ``lin:A,B,N`` or ``geom:A,B,N``.

Results go to a JSON-lines file, one line per finished point, written (flushed and
fsynced) as each point finishes. Each line holds the point's ``key`` (its parameters as
canonical JSON) and ``base_id`` (a hash of the base configuration and schedule). Running
the same sweep again skips every point whose key is already in the file -- an interrupted
sweep resumes where it stopped; a truncated last line (a kill during the write) is
dropped. A file written for another base is refused.

Execution: ``workers=1`` runs in this process; ``workers > 1`` on a
``concurrent.futures.ProcessPoolExecutor``; ``ray=...`` on a Ray cluster (optional
dependency): ``"local"`` starts a local instance with ``workers`` CPUs, ``"auto"`` joins
the cluster this machine belongs to, ``"HOST:PORT"`` (or ``"ray://HOST:PORT"``) joins that
one (pneugym must be installed on its nodes). The points are deterministic, so every
backend gives the same numbers.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from pneugym.errors import ParameterError, check_int
from pneugym.experiments.schedule import Schedule
from pneugym.experiments.valve import ValveConfig, run_valve

SCHEDULE_PARAMETERS = ("open_time", "hold_time", "vent_time", "repeat")
GROUP_PARAMETERS = ("pi_E", "pi_P")
_CONFIG_FIELDS = tuple(f.name for f in dataclasses.fields(ValveConfig))
#: Every sweepable parameter name.
PARAMETERS = SCHEDULE_PARAMETERS + GROUP_PARAMETERS + _CONFIG_FIELDS
ALIASES = {"N": "bladders", "n_bladders": "bladders", "supply": "supply_pa",
           "conductance": "conductance_m3", "compliance": "compliance_deg_per_bar",
           "E": "youngs", "pi_e": "pi_E", "pi_p": "pi_P"}
_INT_PARAMETERS = ("repeat", "bladders", "cells_per_channel", "cells_per_bladder", "longwave_cells")
_TEXT_PARAMETERS = ("model", "longwave_form", "backend")
#: Metrics of :meth:`ValveResult.summary` that a sweep line holds.
DEFAULT_METRIC_FOR_SCHEDULE = "final_heading_deg"
DEFAULT_METRIC = "delay_s"


def canonical_parameter(name: str) -> str:
    """The canonical name of a sweep parameter (aliases allowed)."""
    if not isinstance(name, str):
        raise ParameterError(f"parameter name must be a string, got {name!r}")
    name = ALIASES.get(name.strip(), name.strip())
    if name not in PARAMETERS:
        raise ParameterError(f"unknown sweep parameter {name!r}; allowed: {', '.join(PARAMETERS)} "
                             f"(aliases: {', '.join(ALIASES)})")
    return name


def parse_values(name: str, text) -> list:
    """Values of parameter ``name`` from ``"a,b,c"``, ``"lin:A,B,N"`` or ``"geom:A,B,N"``."""
    name = canonical_parameter(name)
    if isinstance(text, (list, tuple)):
        raw = list(text)
    else:
        if not isinstance(text, str) or not text.strip():
            raise ParameterError(f"values of {name} must be a comma list, lin:A,B,N or geom:A,B,N; "
                                 f"got {text!r}")
        text = text.strip()
        kind, sep, rest = text.partition(":")
        if sep and kind in ("lin", "geom"):
            parts = [p.strip() for p in rest.split(",")]
            try:
                a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
                if len(parts) != 3:
                    raise ValueError
            except (ValueError, IndexError):
                raise ParameterError(f"values of {name}: {kind}:A,B,N needs two numbers and a "
                                     f"count, got {text!r}") from None
            n = check_int(f"number of values of {name}", n, 1, 100_000)
            if kind == "geom":
                if not (a > 0 and b > 0):
                    raise ParameterError(f"values of {name}: geom:A,B,N needs A, B > 0, got {text!r}")
                raw = np.geomspace(a, b, n).tolist()
            else:
                raw = np.linspace(a, b, n).tolist()
        else:
            raw = [v.strip() for v in text.split(",")]
            if any(not v for v in raw):
                raise ParameterError(f"values of {name}: empty entry in {text!r}")
    return [_convert(name, v) for v in raw]


def _convert(name, v):
    if name in _TEXT_PARAMETERS:
        return str(v)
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
    out, seen = [], set()
    for combo in itertools.product(*[list(v) for _, v in axes]):
        point = dict(zip(names, combo))
        k = point_key(point)
        if k not in seen:
            seen.add(k)
            out.append(point)
    return out


def point_key(params: dict) -> str:
    """Canonical JSON of a point's parameters: its identity in the results file."""
    return json.dumps(params, sort_keys=True, separators=(",", ":"))


def base_id(config: ValveConfig, schedule: Schedule) -> str:
    """12-hex hash of the base configuration and schedule (what every point shares)."""
    text = json.dumps({"config": config.to_json(), "schedule": schedule.to_text()},
                      sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def point_setup(config: ValveConfig, schedule: Schedule, params: dict):
    """(config, schedule) of one point; ParameterError for a bad value."""
    sched = schedule
    repeat = 1
    cfg_params = {}
    for name, value in params.items():
        name = canonical_parameter(name)
        if name in ("open_time", "hold_time", "vent_time"):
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
        res = run_valve(sched, cfg)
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


def _finite_or_none(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


class ResultStore:
    """The JSON-lines results file: one finished point per line, appended as they finish."""

    def __init__(self, path):
        self.path = Path(path)

    def load(self, bid: str | None = None) -> dict:
        """{key: record} of the complete lines; drops a truncated last line from the file.

        ParameterError if a line belongs to another base (``bid``) or a middle line is
        not valid JSON.
        """
        if not self.path.exists():
            return {}
        data = self.path.read_bytes()
        complete = data.rfind(b"\n") + 1  # a line counts once its newline is on disk
        records = {}
        for k, line in enumerate(data[:complete].split(b"\n")[:-1]):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                if not isinstance(rec, dict) or "key" not in rec:
                    raise ValueError("no key")
            except ValueError:
                raise ParameterError(f"results file {str(self.path)!r}: line {k + 1} is not a "
                                     f"sweep record; move the file away or pass --fresh") from None
            if bid is not None and rec.get("base_id") != bid:
                raise ParameterError(
                    f"results file {str(self.path)!r} holds a sweep of another base "
                    f"configuration/schedule (base_id {rec.get('base_id')!r}, this sweep "
                    f"{bid!r}); use another --out or pass --fresh to start over")
            records[rec["key"]] = rec
        if complete < len(data):  # the tail of a line cut by a kill: drop it
            with self.path.open("r+b") as fh:
                fh.truncate(complete)
        return records

    def append(self, record: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = json.dumps(record, sort_keys=True, allow_nan=False) + "\n"
        with self.path.open("a") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())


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

    def values(self, metric: str) -> list:
        return [None if r.get("metrics") is None else r["metrics"].get(metric) for r in self.records]


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def run_sweep(points: Sequence[dict], config: ValveConfig, schedule: Schedule, path, *,
              workers: int | None = None, ray: str | None = None, progress: bool = True,
              fresh: bool = False, max_points: int | None = None,
              on_record: Callable[[dict], None] | None = None) -> SweepReport:
    """Run every point not already in the results file ``path``; see the module docstring.

    ``max_points`` stops after that many newly computed points (a deliberate interruption,
    for tests and for chunking a long sweep). ``on_record`` is called with each new record.
    """
    if not isinstance(config, ValveConfig):
        raise ParameterError(f"config must be a ValveConfig, got {type(config).__name__}")
    if not isinstance(schedule, Schedule):
        raise ParameterError(f"schedule must be a Schedule, got {type(schedule).__name__}")
    workers = _default_workers() if workers is None else check_int("workers", workers, 1, 4096)
    if ray is not None and ray not in ("local", "auto") and ":" not in str(ray):
        raise ParameterError(f"ray must be local, auto or HOST:PORT, got {ray!r}")
    if max_points is not None:
        max_points = check_int("max_points", max_points, 0)
    points = [dict(p) for p in points]
    if not points:
        raise ParameterError("a sweep needs at least one point")
    for p in points:  # validate every point before anything runs
        point_setup(config, schedule, p)
    bid = base_id(config, schedule)
    store = ResultStore(path)
    if fresh and store.path.exists():
        store.path.unlink()
    done = store.load(bid)
    keys = [point_key(p) for p in points]
    todo = [(k, p) for k, p in zip(keys, points) if k not in done]
    todo = list({k: (k, p) for k, p in todo}.values())
    skipped = len(points) - len(todo)
    if max_points is not None:
        todo = todo[:max_points]

    t0 = time.perf_counter()
    computed = 0

    def record(rec):
        nonlocal computed
        store.append(rec)
        done[rec["key"]] = rec
        computed += 1
        if on_record is not None:
            on_record(rec)

    backend = "serial"
    if todo:
        if ray:
            backend = "ray"
            _run_ray(todo, config, schedule, bid, ray, workers, progress, record)
        elif workers > 1 and len(todo) > 1:
            backend = "processes"
            _run_processes(todo, config, schedule, bid, workers, progress, record)
        else:
            _run_serial(todo, config, schedule, bid, progress, record)
    params = list(dict.fromkeys(n for p in points for n in p))
    return SweepReport(store.path, [done[k] for k in keys if k in done], computed, skipped,
                       time.perf_counter() - t0, backend, workers, params)


def _bar(total, progress):
    from tqdm.auto import tqdm

    return tqdm(total=total, disable=not progress, desc="sweep", unit="point", leave=True)


def _run_serial(todo, config, schedule, bid, progress, record):
    with _bar(len(todo), progress) as bar:
        for _, p in todo:
            record(run_point(config, schedule, p, bid))
            bar.update()


def _mp_context():
    methods = multiprocessing.get_all_start_methods()
    # fork is fastest (the numba kernel is already loaded); the pool is made before any
    # helper thread (tqdm's monitor) exists.
    return multiprocessing.get_context("fork" if "fork" in methods else None)


def _run_processes(todo, config, schedule, bid, workers, progress, record):
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=_mp_context())
    try:
        pending = {pool.submit(run_point, config, schedule, p, bid) for _, p in todo}
        with _bar(len(todo), progress) as bar:
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    record(fut.result())
                    bar.update()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _run_ray(todo, config, schedule, bid, address, workers, progress, record):
    try:
        import ray
    except ImportError:
        raise ParameterError("--ray needs the optional dependency ray: pip install ray") from None
    started = False
    if not ray.is_initialized():
        kwargs = dict(include_dashboard=False, log_to_driver=False)
        try:
            if address == "local":
                ray.init(num_cpus=workers, **kwargs)
            else:  # "auto" or HOST:PORT (ray://HOST:PORT for a Ray client)
                ray.init(address=address, **kwargs)
        except (ConnectionError, RuntimeError) as exc:
            raise ParameterError(f"could not start or join Ray at {address!r}: {exc}") from None
        started = True
    try:
        remote = ray.remote(num_cpus=1)(run_point)
        cfg_ref, sched_ref = ray.put(config), ray.put(schedule)
        pending = [remote.remote(cfg_ref, sched_ref, p, bid) for _, p in todo]
        with _bar(len(todo), progress) as bar:
            while pending:
                finished, pending = ray.wait(pending, num_returns=1)
                for ref in finished:
                    record(ray.get(ref))
                    bar.update()
    finally:
        if started:
            ray.shutdown()


def write_summary(report: SweepReport, config: ValveConfig, schedule: Schedule, out_dir,
                  metric: str | None = None, plot: bool = True) -> dict:
    """``sweep.json`` (every point's parameters and metrics) and ``sweep.png`` (``metric``
    against the first parameter, one curve per value of the second)."""
    out = Path(out_dir)
    metric = metric or default_metric(report.params)
    table = {"base": {"config": config.to_json(), "schedule": schedule.to_json(),
                      "base_id": base_id(config, schedule)},
             "params": report.params, "metric": metric,
             "points": [{"params": r["params"], "metrics": r.get("metrics"), "error": r.get("error")}
                        for r in report.records],
             "computed": report.computed, "skipped": report.skipped,
             "backend": report.backend, "workers": report.workers, "seconds": report.seconds}
    paths = {"json": out / "sweep.json"}
    paths["json"].write_text(json.dumps(table, indent=1))
    if plot and report.records:
        paths["png"] = plot_sweep(report, metric, out / "sweep.png")
    return paths


def default_metric(params) -> str:
    """final_heading_deg when the first (x-axis) parameter is a schedule duration, else delay_s."""
    return DEFAULT_METRIC_FOR_SCHEDULE if params and params[0] in SCHEDULE_PARAMETERS else DEFAULT_METRIC


def plot_sweep(report: SweepReport, metric: str, path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = report.params
    p1 = names[0]
    p2 = names[1] if len(names) > 1 else None
    groups = {}
    for r in report.records:
        v = None if r.get("metrics") is None else r["metrics"].get(metric)
        g = r["params"].get(p2) if p2 else None
        groups.setdefault(g, []).append((r["params"][p1], np.nan if v is None else v))
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    xs_all = []
    for g, pts in groups.items():
        pts.sort(key=lambda xy: xy[0] if not isinstance(xy[0], str) else 0)
        x, y = zip(*pts)
        xs_all += [v for v in x if not isinstance(v, str)]
        ax.plot(x, y, "o-", ms=4, label=None if p2 is None else f"{p2} = {g:g}" if not isinstance(g, str) else f"{p2} = {g}")
    if xs_all and min(xs_all) > 0 and max(xs_all) / min(xs_all) > 20:
        from matplotlib.ticker import NullFormatter

        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(p1)
    ax.set_ylabel(metric)
    if p2:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


__all__ = ["ALIASES", "PARAMETERS", "ResultStore", "SweepReport", "base_id", "canonical_parameter",
           "default_metric", "grid_points", "parse_values", "point_key", "point_setup",
           "ray_available", "run_point", "run_sweep", "write_summary"]
