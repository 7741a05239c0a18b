"""Many fits as one sweep: one fit per data set (each actuator of a batch) or per starting
point, on the sweep back end of :mod:`pneugym.experiments.sweep` (serial, process pool or
Ray; one JSON line per finished fit, resumable, locked, stoppable).

A :class:`FitTask` is the part every fit shares (the model's input, the free parameters and
their bounds, the fit options); a point is ``{"data": [CSV, ...]}`` plus, for a sweep of
starts, ``{"start.NAME": value}`` for free parameters. Each point's record holds, per free
parameter, ``value.NAME`` and ``std_error.NAME``, and ``chi2_per_dof``,
``condition_number``, ``warnings``, ``evaluations``, ``success`` and ``solver_seconds`` (the
fit's wall time).
"""

from __future__ import annotations

import itertools
import json
import time
from dataclasses import dataclass

from pneugym.errors import ParameterError, check_choice
from pneugym.fit.data import INLET_MODES, read_experiment
from pneugym.fit.estimate import FitOptions, fit
from pneugym.fit.models import DEFAULT_RTOL, ActuatorModel, FreeParameter, NetworkModel, parse_free

START = "start."


@dataclass(frozen=True)
class FitTask:
    """What every fit of a sweep shares: ``kind`` ("actuator" or "network") and ``source``
    (the settings tables, or the network dict, after ``--set``), the ``free`` texts
    (``NAME[=LOW:HIGH]``), ``sigma`` (as :class:`~pneugym.fit.estimate.FitOptions`), the
    ``inlet`` mode, ``initial_pressure_pa`` (Pa gauge), ``rtol``, ``fd_step`` and
    ``max_evaluations``."""

    kind: str
    source: dict
    free: tuple
    sigma: object = None
    inlet: str = "hold"
    initial_pressure_pa: float = 0.0
    rtol: float = DEFAULT_RTOL
    fd_step: float = 1e-3
    max_evaluations: int = 200

    def __post_init__(self):
        check_choice("kind", self.kind, ("actuator", "network"))
        check_choice("inlet", self.inlet, INLET_MODES)
        object.__setattr__(self, "free", tuple(self.free))
        self.parameters()  # every free name and bound checked now

    def model(self):
        cls = ActuatorModel if self.kind == "actuator" else NetworkModel
        return cls(self.source, rtol=self.rtol)

    def parameters(self) -> list:
        model = self.model()
        return [parse_free(text, model) for text in self.free]

    def to_json(self) -> dict:
        return {"kind": self.kind, "source": json.loads(json.dumps(self.source, default=str)), "free": list(self.free),
                "sigma": self.sigma, "inlet": self.inlet, "initial_pressure_pa": self.initial_pressure_pa,
                "rtol": self.rtol, "fd_step": self.fd_step, "max_evaluations": self.max_evaluations}

    def _free_with_starts(self, params: dict) -> list:
        free = self.parameters()
        by_name = {p.name: p for p in free}
        for key, value in params.items():
            if key == "data":
                continue
            if not key.startswith(START) or key[len(START):] not in by_name:
                raise ParameterError(f"a fit sweep point takes data and {START}NAME for a free NAME "
                                     f"({', '.join(by_name)}), got {key!r}")
            p = by_name[key[len(START):]]
            try:
                v = float(value)
            except (TypeError, ValueError):
                v = float("nan")
            if not p.bounds[0] <= v <= p.bounds[1]:
                raise ParameterError(f"{key} = {value!r} is outside the bounds [{p.bounds[0]:g}, {p.bounds[1]:g}] "
                                     f"of {p.name}")
            by_name[p.name] = FreeParameter(p.name, v, p.bounds, p.unit)
        return [by_name[p.name] for p in free]

    def sweep_check(self, params: dict) -> None:
        """ParameterError unless ``params`` is a point of this task (its files are read then)."""
        data = params.get("data")
        if not isinstance(data, list) or not data or not all(isinstance(d, str) for d in data):
            raise ParameterError(f"a fit sweep point needs data: a list of CSV files, got {data!r}")
        self._free_with_starts(params)

    def sweep_run(self, params: dict) -> dict:
        """Fit one point; its metrics (see the module docstring)."""
        model = self.model()
        free = self._free_with_starts(params)
        runs = [read_experiment(path, model, inlet=self.inlet, initial_pressure_pa=self.initial_pressure_pa)
                for path in params["data"]]
        t0 = time.perf_counter()
        res = fit(model, runs, free, FitOptions(sigma=self.sigma, fd_step=self.fd_step,
                                                max_evaluations=self.max_evaluations))
        out = {}
        for name, v, s in zip(res.names, res.values, res.std_errors):
            out[f"value.{name}"] = float(v)
            out[f"std_error.{name}"] = float(s)
        out.update(chi2_per_dof=res.chi2_per_dof, condition_number=res.condition_number,
                   warnings=list(res.warnings), evaluations=res.evaluations, success=res.success,
                   solver_seconds=time.perf_counter() - t0)
        return out


def sweep_points(each, data, starts) -> list:
    """The points of a fit sweep: one per file of ``each`` (or, with none, one for the ``data``
    list), crossed with every combination of ``starts`` ({NAME: [values]})."""
    sets = [[path] for path in each] if each else [list(data)]
    if not sets or not sets[0]:
        raise ParameterError("a fit sweep needs data: --each CSV (one fit per file) or --data CSV")
    names = list(starts)
    out = []
    for files in sets:
        for combo in itertools.product(*[starts[n] for n in names]):
            point = {"data": files}
            point.update({START + n: float(v) for n, v in zip(names, combo)})
            out.append(point)
    return out


__all__ = ["FitTask", "START", "sweep_points"]
