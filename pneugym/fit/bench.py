"""``pneugym bench fit``: how long a fit takes, and how the time grows with the number of free
parameters and of experiments.

Every case fits synthetic data (:mod:`pneugym.fit.synthetic`: the model's own response to
steps of the inlet, 300 Pa of Gaussian noise on each bladder pressure, 0.002 rad on the tip
heading) from a start away from the truth (each free parameter x 1.3, or / 1.3 for every
second one), and the timing is the wall time of :func:`pneugym.fit.fit` alone (the best of
``repeats``; set-up, data generation and numba's cache load are outside it):

* **headline**: two parameters (``actuator.youngs``, ``actuator.r_channel``) of the paper's
  Fig. 4 actuator from one 7 s run at 100 Hz of bladders 0 and 9 (the target: at
  most 1 s), with sigma given and with sigma estimated per column;
* **parameters**: 1 to 5 free parameters (the headline's, then ``actuator.r_bladder``,
  ``env.compliance_rad_per_pa``, ``actuator.w_bladder``) on the same run with the tip
  heading measured too;
* **experiments**: the two headline parameters from 1, 2 and 4 runs of 7 s (steps to
  different pressures) fitted together;
* **coverage** (:func:`coverage`): over 100 noise draws, how often the estimate of each of
  the two headline parameters is within 1, 2 and 3 standard errors of the truth, on a cheap
  3-bladder actuator (sigma given) and on the headline case (sigma estimated).

Each point records the fit's model evaluations and Jacobians and the channel-runs they
cost (an evaluation runs 1 channel per experiment, a Jacobian P), so time per channel-run
shows what the batching buys.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from pneugym.errors import check_choice
from pneugym.fit.estimate import FitOptions, fit
from pneugym.fit.models import ActuatorModel, parse_free
from pneugym.fit.synthetic import synthetic, template

HEADLINE_TARGET_S = 1.0
PARAMETERS = ("actuator.youngs", "actuator.r_channel", "actuator.r_bladder", "env.compliance_rad_per_pa",
              "actuator.w_bladder")
NOISE = {"bladder_0_pa": 300.0, "bladder_9_pa": 300.0, "bladder_2_pa": 300.0, "tip_angle_rad": 2e-3}
#: inlet steps of the k-th experiment (Pa from each time on, s)
INLETS = ([(0.0, 1e5), (3.5, 3e4)], [(0.0, 6e4), (3.5, 1e5)], [(0.0, 1.5e5), (2.0, 5e4)],
          [(0.0, 3e4), (1.0, 9e4), (4.0, 0.0)])


@dataclass(frozen=True)
class Size:
    """A benchmark size: the actuator settings, run length (s) and rate (Hz), the parameter
    counts and experiment counts measured, and the repeats of each timing."""

    settings: dict
    duration_s: float
    rate_hz: float
    columns: tuple
    parameter_counts: tuple
    experiment_counts: tuple
    repeats: int
    coverage: tuple = ()


SIZES = {
    "tiny": Size({"actuator": {"n_bladders": 3, "length": 0.03}, "env": {"cells_per_channel": 1}}, 1.0, 50.0,
                 ("bladder_0_pa", "bladder_2_pa"), (1, 2), (1, 2), 1, (("cheap", 10),)),
    "quick": Size({}, 7.0, 100.0, ("bladder_0_pa", "bladder_9_pa"), (1, 2, 3), (1, 2), 2, (("cheap", 100),)),
    "full": Size({}, 7.0, 100.0, ("bladder_0_pa", "bladder_9_pa"), (1, 2, 3, 4, 5), (1, 2, 4), 3,
                 (("cheap", 100), ("headline", 100))),
}
#: the coverage cases: (settings, duration s, rate Hz, columns, inlet steps, noise Pa, sigma given)
COVERAGE = {
    "cheap": ({"actuator": {"n_bladders": 3, "length": 0.03}, "env": {"cells_per_channel": 1}}, 1.0, 50.0,
              ("bladder_0_pa", "bladder_2_pa"), [(0.0, 1e5), (0.5, 2e4)], 500.0, True),
    "headline": ({}, 7.0, 100.0, ("bladder_0_pa", "bladder_9_pa"), INLETS[0], 300.0, False),
}


def _start(settings: dict, names) -> ActuatorModel:
    """The model with each free parameter 30 % off the truth (alternately up and down)."""
    truth = ActuatorModel(settings)
    values = [truth.free_initial(n)[0] * (1.3 if k % 2 == 0 else 1 / 1.3) for k, n in enumerate(names)]
    return ActuatorModel(truth.settings_with(names, values))


def _case(size: Size, names, n_exp: int, columns, sigma_given: bool) -> dict:
    truth = ActuatorModel(size.settings)
    runs = [template(size.duration_s, size.rate_hz, columns, inlet=INLETS[k % len(INLETS)], name=f"run{k}")
            for k in range(n_exp)]
    data = [synthetic(truth, r, NOISE, seed=k) for k, r in enumerate(runs)]
    model = _start(size.settings, names)
    free = [parse_free(n, model) for n in names]
    options = FitOptions(sigma={c: NOISE[c] for c in columns} if sigma_given else None)
    best, res = math.inf, None
    for _ in range(size.repeats):
        t0 = time.perf_counter()
        res = fit(model, data, free, options)
        best = min(best, time.perf_counter() - t0)
    truth_values = [truth.free_initial(n)[0] for n in names]
    err = [abs(v / t - 1) for v, t in zip(res.values, truth_values)]
    within = [abs(v - t) <= 3 * s for v, t, s in zip(res.values, truth_values, res.std_errors)]
    channel_runs = n_exp * (res.evaluations + res.jacobians * len(names))
    return {"parameters": list(names), "experiments": n_exp, "columns": list(columns), "sigma_given": sigma_given,
            "samples_per_experiment": runs[0].n_samples, "seconds": best, "evaluations": res.evaluations,
            "jacobians": res.jacobians, "channel_runs": channel_runs, "seconds_per_channel_run": best / channel_runs,
            "relative_error": err, "within_3_std_errors": within, "chi2_per_dof": res.chi2_per_dof,
            "warnings": res.warnings}


def measure(size: str = "full", progress=None) -> dict:
    """Every case of ``size`` ("tiny", "quick", "full"); ``progress(text)`` is told each."""
    size_name = check_choice("size", size, tuple(SIZES))
    s = SIZES[size_name]
    say = progress or (lambda text: None)
    # load (or compile) the kernel outside every timing
    ActuatorModel(s.settings).simulate([], [[]], template(0.1, 100, [s.columns[0]], inlet=[(0.0, 1e5)]))
    out = {"size": size_name, "duration_s": s.duration_s, "rate_hz": s.rate_hz, "repeats": s.repeats,
           "settings": s.settings, "target_s": HEADLINE_TARGET_S}
    say("headline")
    out["headline"] = [_case(s, PARAMETERS[:2], 1, s.columns, given) for given in (True, False)]
    out["parameters"] = []
    cols = s.columns + ("tip_angle_rad",)
    for p in s.parameter_counts:
        say(f"{p} parameters")
        out["parameters"].append(_case(s, PARAMETERS[:p], 1, cols, True))
    out["experiments"] = []
    for e in s.experiment_counts:
        say(f"{e} experiments")
        out["experiments"].append(_case(s, PARAMETERS[:2], e, s.columns, True))
    out["coverage"] = []
    for name, draws in s.coverage:
        say(f"coverage, {name}: {draws} noise draws")
        out["coverage"].append(coverage(name, draws))
    out["slopes"] = {"parameters": _slope([c["parameters"].__len__() for c in out["parameters"]],
                                          [c["seconds"] for c in out["parameters"]]),
                     "experiments": _slope([c["experiments"] for c in out["experiments"]],
                                           [c["seconds"] for c in out["experiments"]])}
    return out


def coverage(case: str, draws: int) -> dict:
    """How often |estimate - truth| <= 3 (and 1, 2) standard errors over ``draws`` noise
    draws (seeds 0..draws-1) of a :data:`COVERAGE` case, youngs and r_channel free, started
    30 % off. The Gaussian law gives 68.3, 95.4 and 99.7 %."""
    settings, duration, rate, columns, inlet, noise, given = COVERAGE[case]
    names = PARAMETERS[:2]
    truth = ActuatorModel(settings)
    values = np.array([truth.free_initial(n)[0] for n in names])
    model = _start(settings, names)
    free = [parse_free(n, model) for n in names]
    run = template(duration, rate, columns, inlet=inlet)
    hits = np.zeros((3, len(names)), int)
    seconds = []
    for seed in range(draws):
        data = synthetic(truth, run, noise, seed)
        t0 = time.perf_counter()
        res = fit(model, [data], free, FitOptions(sigma=noise if given else None))
        seconds.append(time.perf_counter() - t0)
        z = np.abs(res.values - values) / res.std_errors
        hits += z[None, :] <= np.array([1.0, 2.0, 3.0])[:, None]
    return {"case": case, "draws": draws, "parameters": list(names), "sigma_given": given, "noise": noise,
            "duration_s": duration, "rate_hz": rate, "columns": list(columns),
            "within_1_se": hits[0].tolist(), "within_2_se": hits[1].tolist(), "within_3_se": hits[2].tolist(),
            "median_fit_seconds": float(np.median(seconds))}


def _slope(x, y) -> float:
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return float(np.polyfit(x, y, 1)[0]) if np.unique(x).size > 1 else math.nan


def _rows(cases, key):
    rows = []
    for c in cases:
        err = ", ".join(f"{e:.2%}" for e in c["relative_error"])
        rows.append((len(c["parameters"]) if key == "parameters" else c["experiments"], f"{c['seconds']:.3f}",
                     c["evaluations"], c["jacobians"], c["channel_runs"], f"{1e3 * c['seconds_per_channel_run']:.1f}",
                     err, "yes" if all(c["within_3_std_errors"]) else "no"))
    return rows


def markdown(res: dict) -> str:
    """The tables of docs/fit.md."""
    def table(header, rows):
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        return "\n".join(lines + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows])

    head = ("", "wall s", "evaluations", "Jacobians", "channel-runs", "ms per channel-run", "error vs truth",
            "within 3 SE")
    h = res["headline"]
    out = [table(("sigma",) + head[1:], [("given",) + r[1:] for r in _rows(h[:1], "parameters")]
                 + [("estimated",) + r[1:] for r in _rows(h[1:], "parameters")]),
           "", table(("free parameters",) + head[1:], _rows(res["parameters"], "parameters")),
           "", table(("experiments",) + head[1:], _rows(res["experiments"], "experiments")),
           "", table(("coverage case", "draws", "sigma", "within 1 SE", "within 2 SE", "within 3 SE",
                      "median fit s"),
                     [(f"{c['case']}: {c['duration_s']:g} s at {c['rate_hz']:g} Hz, {len(c['columns'])} bladders",
                       c["draws"], "given" if c["sigma_given"] else "estimated",
                       *(" / ".join(str(h) for h in c[k]) for k in ("within_1_se", "within_2_se", "within_3_se")),
                       f"{c['median_fit_seconds']:.3f}") for c in res.get("coverage", [])]),
           "", f"log-log slope of time: {res['slopes']['parameters']:.2f} against parameters, "
               f"{res['slopes']['experiments']:.2f} against experiments."]
    return "\n".join(out)


def summary(res: dict) -> str:
    h = res["headline"]
    verdict = "meets" if h[0]["seconds"] <= res["target_s"] else "misses"
    return (f"fit: 2 parameters from one {res['duration_s']:g} s run at {res['rate_hz']:g} Hz in "
            f"{h[0]['seconds']:.3f} s (sigma given), {h[1]['seconds']:.3f} s (sigma estimated): {verdict} the "
            f"{res['target_s']:g} s target; time slope {res['slopes']['parameters']:.2f} against parameters, "
            f"{res['slopes']['experiments']:.2f} against experiments\n" + markdown(res))


def plot(res: dict, path) -> None:
    """Wall time against free parameters and against experiments."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key, label in ((axes[0], "parameters", "free parameters"), (axes[1], "experiments", "experiments")):
        cases = res[key]
        x = [len(c["parameters"]) if key == "parameters" else c["experiments"] for c in cases]
        ax.plot(x, [c["seconds"] for c in cases], "o-", label="fit wall time")
        ax.axhline(res["target_s"], color="0.6", ls="--", lw=0.8, label=f"{res['target_s']:g} s")
        ax.set_xlabel(label)
        ax.set_ylabel("s")
        ax.set_xticks(x)
        ax.legend(fontsize=8)
    fig.suptitle(f"pneugym bench fit ({res['size']}): {res['duration_s']:g} s runs at {res['rate_hz']:g} Hz; "
                 f"headline {res['headline'][0]['seconds']:.3f} s", fontsize=9)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)


__all__ = ["HEADLINE_TARGET_S", "SIZES", "markdown", "measure", "plot", "summary"]
