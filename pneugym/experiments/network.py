"""Valve experiments on a network: a :class:`~pneugym.experiments.schedule.Schedule` drives one
switching valve of a network description (``pneugym experiment valve --network FILE``).

The schedule's states map onto the valve's positions: ``supply`` -> "supply" (Valve32) or
"open" (Valve22), ``hold`` -> "hold" / "closed", ``vent`` -> "vent" (a Valve22 has none).
They are written into the valve's ``schedule`` field, so the run's JSON (which records the
whole network) repeats it. A network without a switching valve takes a schedule of one
``supply`` phase: its sources act from t = 0, the ideal valve at the source.

**Response time** of an actuator: the time from the start of the first ``supply`` phase until
its mean bladder pressure (the quantity the tip heading follows, Eq. 19: heading =
compliance x the sum of the bladder pressures) first reaches 90 % of the way from its value
at that start to its value at the end of the phase (linear interpolation between samples;
None if never). Channels that are not a BladderActuator use their far-end cell. The sweep
metric ``response_s`` is the slowest actuator's.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pneugym.errors import ParameterError, check_positive, check_range, show
from pneugym.experiments.schedule import Schedule
from pneugym.network.components import Actuator, Valve22, Valve32
from pneugym.network.description import load_network, network_from_dict, network_to_dict
from pneugym.network.simulate import (
    NetworkResult,
    NetworkRunSettings,
    apply_overrides,
    network_backend,
    simulate_network,
    simulate_networks,
)
from pneugym.outputs import write_text

RESPONSE_FRACTION = 0.9
#: Positions of each switching valve for the schedule states.
STATE_POSITIONS = {Valve32: {"supply": "supply", "hold": "hold", "vent": "vent"},
                   Valve22: {"supply": "open", "hold": "closed"}}
#: The run's own fields :meth:`NetworkValveConfig.with_params` takes besides NAME.FIELD.
RUN_PARAMETERS = ("dt_out", "rtol", "fixed_step", "backend")
#: Metrics of every network run (plus response_NAME_s and final_pressure_NAME_pa per actuator).
BASE_METRICS = ("response_s", "mass_balance_error", "steps", "rejected", "newton_iterations")


@dataclass(frozen=True)
class NetworkValveConfig:
    """A network (its :func:`network_to_dict` form), the switching ``valve`` the schedule
    drives (None: the only one without a schedule of its own, if any), ``dt_out`` (s),
    ``rtol``, ``fixed_step`` (s; None: adaptive) and the stepper's ``backend``
    ("compiled" or "reference", :data:`pneugym.network.simulate.BACKENDS`)."""

    network: dict = field(repr=False)
    valve: str | None = None
    dt_out: float = 0.01
    rtol: float = 1e-4
    fixed_step: float | None = None
    backend: str = "compiled"

    def __post_init__(self):
        net = network_from_dict(self.network)
        object.__setattr__(self, "network", network_to_dict(net))
        object.__setattr__(self, "dt_out", check_positive("dt_out", self.dt_out, "s", scalar=True))
        object.__setattr__(self, "rtol", check_range("rtol", self.rtol, 1e-12, 1.0, scalar=True))
        if self.fixed_step is not None:
            object.__setattr__(self, "fixed_step", check_positive("fixed_step", self.fixed_step, "s", scalar=True))
        object.__setattr__(self, "backend", network_backend(self.backend))
        self.driven_valve(net)

    @classmethod
    def load(cls, path, overrides=(), **kw) -> NetworkValveConfig:
        """The network file ``path`` with ``--set`` ``overrides`` (NAME.FIELD=VALUE)."""
        return cls(apply_overrides(network_to_dict(load_network(path)), overrides), **kw)

    def driven_valve(self, net=None):
        """The switching valve the schedule drives, or None (a network without one)."""
        net = network_from_dict(self.network) if net is None else net
        valves = net.of_type(Valve22, Valve32)
        if self.valve is not None:
            v = net.components.get(self.valve)
            if not isinstance(v, (Valve22, Valve32)):
                names = ", ".join(x.name for x in valves) or "none"
                raise ParameterError(f"valve {self.valve!r}: not a switching valve of the network "
                                     f"(its switching valves: {names})")
            return v
        free = [v for v in valves if v.driven_by == "action"]
        if len(free) > 1:
            raise ParameterError(f"the network has {len(free)} switching valves without a schedule "
                                 f"({', '.join(v.name for v in free)}); name the one to drive (--valve)")
        return free[0] if free else None

    def with_params(self, **params) -> NetworkValveConfig:
        """A copy with ``NAME.FIELD`` values set in the network (``gas.FIELD`` too) and the run
        fields of :data:`RUN_PARAMETERS` replaced."""
        run = {k: params.pop(k) for k in list(params) if k in RUN_PARAMETERS}
        bad = sorted(k for k in params if "." not in k)
        if bad:
            raise ParameterError(f"unknown parameter(s) {', '.join(bad)} of a network experiment; allowed: "
                                 f"NAME.FIELD (a component's field, e.g. supply_line.length) and "
                                 f"{', '.join(RUN_PARAMETERS)}")
        data = apply_overrides(self.network, [(k, v) for k, v in params.items()])
        kw = {"valve": self.valve, "dt_out": self.dt_out, "rtol": self.rtol, "fixed_step": self.fixed_step,
              "backend": self.backend}
        kw.update(run)
        return NetworkValveConfig(data, **kw)

    def to_json(self) -> dict:
        return {"network": self.network, "valve": self.valve, "dt_out": self.dt_out, "rtol": self.rtol,
                "fixed_step": self.fixed_step, "backend": self.backend}

    def run_settings(self, schedule: Schedule) -> NetworkRunSettings:
        """The settings of a run of ``schedule`` (its duration, this config's sampling and solver)."""
        return NetworkRunSettings(duration=schedule.duration, dt_out=self.dt_out, rtol=self.rtol,
                                  fixed_step=self.fixed_step, backend=self.backend)

    def metrics(self) -> tuple[str, ...]:
        """The metric names of this network's runs (what a sweep can plot)."""
        acts = [c["name"] for c in self.network["components"] if c["type"] == "actuator"]
        return BASE_METRICS + tuple(f"response_{a}_s" for a in acts) + tuple(
            f"final_pressure_{a}_pa" for a in acts)

    def scheduled_network(self, schedule: Schedule):
        """The network with ``schedule`` written into the driven valve."""
        if not isinstance(schedule, Schedule):
            raise ParameterError(f"schedule must be a Schedule, got {show(schedule)}")
        data = copy.deepcopy(self.network)
        valve = self.driven_valve()
        if valve is None:
            if [p.state for p in schedule.phases] != ["supply"]:
                raise ParameterError(f"the network has no switching valve for the schedule to drive; it takes "
                                     f"one supply phase (its sources act from t = 0), got {schedule.to_text()!r}")
            return network_from_dict(data)
        table = STATE_POSITIONS[type(valve)]
        positions = []
        for ph in schedule.phases:
            if ph.state not in table:
                raise ParameterError(f"{valve.kind} {valve.name!r} has no position for the state {ph.state!r} "
                                     f"(its positions: {', '.join(valve.positions)})")
            positions.append(table[ph.state])
        entry = next(c for c in data["components"] if c.get("name") == valve.name)
        entry["position"] = positions[0]
        entry["schedule"] = [[t, p] for t, p in zip(schedule.switch_times()[1:], positions[1:])]
        return network_from_dict(data, f"network with the schedule on {valve.name!r}")

    def run(self, schedule: Schedule) -> NetworkValveResult:
        """Run ``schedule`` on the network from rest (:func:`run_network_valve`)."""
        return run_network_valve(schedule, self)


@dataclass
class NetworkValveResult:
    """A network run driven by a schedule, and its response times."""

    config: NetworkValveConfig
    schedule: Schedule
    run: NetworkResult

    @property
    def solver_seconds(self) -> float:
        return self.run.solver_seconds

    def signals(self) -> dict:
        """Per actuator: the mean bladder pressure (far-end cell if not a BladderActuator), Pa."""
        out = {}
        for a in self.run.network.of_type(Actuator):
            p = self.run.bladders.get(a.name)
            out[a.name] = p.mean(axis=1) if p is not None else self.run.channel_ends[a.name][:, 1]
        return out

    def open_phase(self) -> tuple[float, float] | None:
        """(start, end) of the first supply phase, s (None: no supply phase)."""
        starts = self.schedule.switch_times()
        for ph, t0 in zip(self.schedule.phases, starts):
            if ph.state == "supply":
                return t0, t0 + ph.duration
        return None

    def summary(self) -> dict:
        out, window, resps = {}, self.open_phase(), []
        t = self.run.t - self.run.t[0]
        for name, sig in self.signals().items():
            resp, final = response_time(t, sig, *window) if window is not None else (None, None)
            out[f"response_{name}_s"], out[f"final_pressure_{name}_pa"] = resp, final
            resps.append(resp)
        out["response_s"] = None if not resps or None in resps else max(resps)
        s = self.run.stats
        out.update(mass_balance_error=self.run.mass_balance_error, steps=s.get("steps", 0),
                   rejected=s.get("rejected", 0), newton_iterations=s.get("newton_iterations", 0),
                   solver_seconds=self.run.solver_seconds)
        return out

    def to_json(self) -> dict:
        out = self.run.to_json()
        out.update(config={k: v for k, v in self.config.to_json().items() if k != "network"},
                   schedule=self.schedule.to_json(), summary=self.summary(),
                   response_definition=f"time from the start of the first supply phase until an actuator's "
                                       f"mean bladder pressure first reaches {RESPONSE_FRACTION:g} of the "
                                       f"way from its value then to its value at the end of that phase")
        return out

    def save(self, out_dir, *, plots: bool = True, stem: str = "valve") -> dict:
        """``stem.json``, ``stem.csv`` and (``plots``) ``stem.png`` in ``out_dir``."""
        from pneugym.network.simulate import csv_text, plot

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"json": write_text(out / f"{stem}.json", json.dumps(self.to_json(), indent=1)),
                 "csv": write_text(out / f"{stem}.csv", csv_text(self.run))}
        if plots:
            paths["plot"] = plot(self.run, out / f"{stem}.png")
        return paths


def response_time(t, signal, start: float, end: float) -> tuple[float | None, float]:
    """(response time, final value) of ``signal`` over [start, end] (s): the time after
    ``start`` at which it first gets :data:`RESPONSE_FRACTION` of the way from its value at
    ``start`` to its value at the last sample at or before ``end``; None if never."""
    t, v = np.asarray(t, float), np.asarray(signal, float)
    tol = 1e-9 * max(1.0, end)
    inside = np.flatnonzero((t >= start - tol) & (t <= end + tol))
    if inside.size < 2:
        return None, float(v[inside[-1]]) if inside.size else float("nan")
    tw, vw = t[inside], v[inside]
    v0, vf = vw[0], vw[-1]
    if vf == v0:
        return None, float(vf)
    s = math.copysign(1.0, vf - v0)
    level = v0 + RESPONSE_FRACTION * (vf - v0)
    k = int(np.flatnonzero(s * (vw - level) >= 0)[0])
    a, b = vw[k - 1], vw[k]
    return float(tw[k - 1] + (tw[k] - tw[k - 1]) * (level - a) / (b - a) - tw[0]), float(vf)


def run_network_valve(schedule: Schedule, config: NetworkValveConfig) -> NetworkValveResult:
    """Run ``schedule`` on ``config``'s network from rest for the schedule's duration."""
    if not isinstance(config, NetworkValveConfig):
        raise ParameterError(f"config must be a NetworkValveConfig, got {show(config)}")
    net = config.scheduled_network(schedule)
    return NetworkValveResult(config, schedule, simulate_network(net, config.run_settings(schedule)))


def batch_key(schedule: Schedule, config: NetworkValveConfig):
    """What runs of (``schedule``, ``config``) share when they can run as one compiled batch
    (hashable), or None when they cannot (the reference backend): the network's description
    with every number that is only a parameter left out (sizes, moduli, conductances,
    pressures, volumes other than zero, the gas), so its components, connections, integer
    fields (cell counts), texts, flags, zero-volume nodes and valve schedules, plus the
    schedule, sampling and fixed step. Equal keys mean one topology; the batch's stepper
    checks it again (ParameterError otherwise)."""
    if config.backend != "compiled":
        return None
    return (_shape(config.network), schedule.to_text(), schedule.duration, config.dt_out, config.fixed_step,
            config.valve)


def _shape(value, key: str = ""):
    if key == "schedule":
        return json.dumps(value)
    if key == "volume_m3":
        return "zero" if value == 0 else "volume"
    if isinstance(value, dict):
        return tuple((k, _shape(v, k)) for k, v in value.items() if k != "gas")
    if isinstance(value, (list, tuple)):
        return tuple(_shape(v) for v in value)
    if isinstance(value, float):
        return float
    return value


def run_network_valve_batch(runs) -> list[NetworkValveResult]:
    """Run every (schedule, config) of ``runs`` as ONE compiled batch (one kernel call per
    output interval for all of them); they must share their :func:`batch_key` (rtol may
    differ). Result c equals :func:`run_network_valve` of run c bit for bit, except that
    each holds its share of the batch's solver time."""
    runs = list(runs)
    shared = {(c.backend, s.duration, c.dt_out, c.fixed_step) for s, c in runs}
    if len(shared) != 1 or next(iter(shared))[0] != "compiled":
        raise ParameterError("a batch of network runs needs the compiled backend and one duration, dt_out and "
                             "fixed_step (parameters may differ)")
    nets = [c.scheduled_network(s) for s, c in runs]  # the stepper checks they share one topology
    settings = runs[0][1].run_settings(runs[0][0])
    rtol = [c.rtol for _, c in runs]
    results = simulate_networks(nets, settings, rtol=rtol)
    return [NetworkValveResult(c, s, res) for (s, c), res in zip(runs, results)]


__all__ = ["BASE_METRICS", "RESPONSE_FRACTION", "RUN_PARAMETERS", "STATE_POSITIONS", "NetworkValveConfig",
           "NetworkValveResult", "batch_key", "response_time", "run_network_valve", "run_network_valve_batch"]
