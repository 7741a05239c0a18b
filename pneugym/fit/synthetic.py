"""Synthetic measurements: a model's response with Gaussian noise, written as a data file.

What the tests, the ``fit`` benchmark and docs/fit.md fit: data made from known parameters,
so the estimate can be checked against the truth. As a command::

    python -m pneugym.fit.synthetic --set actuator.youngs=8e6 --duration 7 --rate 100 \\
        --inlet 0:1e5,3.5:3e4 --columns bladder_0_pa,bladder_9_pa --noise 300 --seed 1 --out run.csv

(``--config FILE`` or ``--network FILE`` as for ``pneugym fit``; for a network, ``--positions
VALVE=0:closed,0.1:open`` drives an action-driven valve and ``--sources SOURCE=0:0,0.1:1e5``
a pressure source, instead of ``--inlet``.)
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from pneugym.errors import ParameterError, PneugymError, check_positive, check_range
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


def main(argv=None) -> int:
    from pneugym.fit.data import write_experiment
    from pneugym.fit.models import ActuatorModel, NetworkModel

    p = argparse.ArgumentParser(prog="python -m pneugym.fit.synthetic", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default=None, help="actuator settings file (TOML)")
    p.add_argument("--network", default=None, help="network description instead")
    p.add_argument("--set", dest="set_items", action="append", default=[], help="KEY=VALUE (repeatable)")
    p.add_argument("--duration", type=float, default=7.0, help="s (default 7)")
    p.add_argument("--rate", type=float, default=100.0, help="samples per second (default 100)")
    p.add_argument("--inlet", default="0:1e5", help="inlet steps TIME:PA,... (default 0:1e5)")
    p.add_argument("--positions", action="append", default=[], help="VALVE=TIME:POSITION,... (network)")
    p.add_argument("--sources", action="append", default=[], help="SOURCE=TIME:PA,... (network pressure source)")
    p.add_argument("--columns", default="bladder_0_pa", help="measured columns, comma list")
    p.add_argument("--noise", action="append", default=[], help="VALUE or COLUMN=VALUE (repeatable; default 0)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="the CSV to write")
    args = p.parse_args(argv)
    try:
        if args.network:
            model = NetworkModel.from_file(args.network, args.set_items)
        else:
            model = ActuatorModel.from_file(args.config, args.set_items)
        positions = {}
        for item in args.positions:
            valve, _, text = item.partition("=")
            positions[valve.strip()] = steps(text, "--positions")
        sources = {}
        for item in args.sources:
            name, _, text = item.partition("=")
            sources[name.strip()] = steps(text, "--sources")
        noise = {}
        for item in args.noise:
            key, sep, value = item.partition("=")
            noise[key.strip() if sep else "*"] = float(value if sep else key)
        cols = [c.strip() for c in args.columns.split(",") if c.strip()]
        for c in cols:
            model.column_kind(c)
        noise = {c: noise.get(c, noise.get("*", 0.0)) for c in cols}
        exp = template(args.duration, args.rate, cols, inlet=None if args.network else steps(args.inlet),
                       positions=positions, sources=sources)
        write_experiment(args.out, synthetic(model, exp, noise, args.seed))
    except (PneugymError, ValueError) as exc:
        print(f"pneugym.fit.synthetic: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


__all__ = ["held", "steps", "synthetic", "template"]
