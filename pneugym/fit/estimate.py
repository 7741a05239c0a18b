"""Bounded nonlinear least squares of a model's free parameters on measured experiments.

The fit minimises sum over experiments e, columns c and samples k of
((model - data) / sigma_ec)^2 with :func:`scipy.optimize.least_squares` (trust-region
reflective, bounds kept), on the log of every positive parameter (each parameter's
:class:`~pneugym.fit.models.FreeParameter` variable). The Jacobian is a forward finite
difference: the P perturbed copies of one experiment run as **one** stepper batch
(:meth:`simulate` of the model), and the point itself comes from the evaluation the
optimiser has just made.

Noise: sigma_ec from ``sigma`` (a number for every column, or per column name), else
estimated: first from the data's second differences, then, after each fit, from the
residuals (RMS with the degrees of freedom shared out by samples), refitted until it settles.

Uncertainties: the covariance of the fit variables is (J^T J)^-1 of the weighted Jacobian at
the solution; a log-scale parameter's standard error is value * its variable's standard
error (first order), in the parameter's own unit. Identifiability: the singular values of
the weighted Jacobian (its condition number); every singular direction along which the
data pin the parameters to worse than a factor of e (one standard error), or whose singular
value is below :data:`SINGULAR_RATIO` of the largest, is named as a combination the data
cannot separate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from pneugym.errors import ParameterError, SolverError, check_int, check_positive, check_range
from pneugym.fit.models import FreeParameter, check_free_set

#: A singular value below this fraction of the largest is a direction the data cannot see.
SINGULAR_RATIO = 1e-4
#: A direction whose fit-variable standard error exceeds this (1: a factor of e for
#: log-scale parameters) is not determined by the data.
MAX_DIRECTION_STD = 1.0
#: The residual (in sigma) of a trial point the model cannot run (the step is rejected).
FAILED_RESIDUAL = 1e4
#: Most re-estimations of sigma from the residuals (each a refit from the last solution).
MAX_REWEIGHTS = 4


@dataclass(frozen=True)
class FitOptions:
    """How to fit: ``sigma`` (None: estimate every column; a number: every column; a dict
    column -> number, ``"*"`` for every other column, the rest estimated; in the columns'
    units), ``fd_step`` (finite
    difference step of the fit variables: relative for log-scale parameters),
    ``max_evaluations`` (model evaluations of the optimiser, each fit), ``xtol``, ``ftol``
    (scipy's tolerances)."""

    sigma: object = None
    fd_step: float = 1e-3
    max_evaluations: int = 200
    xtol: float = 1e-6
    ftol: float = 1e-10

    def __post_init__(self):
        check_range("fd_step", self.fd_step, 1e-8, 0.1, scalar=True)
        check_int("max_evaluations", self.max_evaluations, 2, 100_000)
        check_range("xtol", self.xtol, 1e-15, 1e-1, scalar=True)
        check_range("ftol", self.ftol, 1e-15, 1e-1, scalar=True)
        sigma = self.sigma
        if sigma is not None and not isinstance(sigma, dict):
            check_positive("sigma", sigma, scalar=True)
        elif isinstance(sigma, dict):
            for k, v in sigma.items():
                check_positive(f"sigma of column {k}", v, scalar=True)


@dataclass
class FitResult:
    """The estimate: per free parameter value, standard error (its unit), initial value and
    bounds; the correlation matrix; chi2 per degree of freedom; per experiment and column the
    residual RMS and the sigma used (and whether it was estimated); identifiability (the
    weighted Jacobian's condition number, warnings); work and time."""

    parameters: list
    values: np.ndarray
    std_errors: np.ndarray
    correlation: np.ndarray
    chi2_per_dof: float
    dof: int
    residual_rms: dict
    sigma: dict
    sigma_estimated: dict
    condition_number: float
    singular_values: np.ndarray
    warnings: list
    predictions: list
    experiments: list
    evaluations: int
    jacobians: int
    seconds: float
    success: bool
    message: str
    reweights: int = 0
    kinds: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def names(self) -> list:
        return [p.name for p in self.parameters]

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])

    def std_error(self, name: str) -> float:
        return float(self.std_errors[self.names.index(name)])

    def to_json(self) -> dict:
        """FIT.json: parameters, correlation, chi2_per_dof, residual RMS per column,
        identifiability and the run's bookkeeping (non-finite numbers as null)."""
        def num(x):
            x = float(x)
            return x if math.isfinite(x) else None

        params = {}
        for p, v, s in zip(self.parameters, self.values, self.std_errors):
            params[p.name] = {"value": num(v), "std_error": num(s),
                              "relative_std_error": num(s / abs(v)) if v else None, "initial": p.initial,
                              "bounds": list(p.bounds), "unit": p.unit,
                              "scale": "log" if p.log else "linear"}
        return {
            "kind": "pneugym-fit",
            "parameters": params,
            "correlation": {"names": self.names, "matrix": [[num(x) for x in row] for row in self.correlation]},
            "chi2_per_dof": num(self.chi2_per_dof),
            "dof": self.dof,
            "residual_rms": self.residual_rms,
            "sigma": self.sigma,
            "sigma_estimated": self.sigma_estimated,
            "identifiability": {"condition_number": num(self.condition_number),
                                "singular_values": [num(s) for s in self.singular_values],
                                "warnings": list(self.warnings)},
            "experiments": [{"file": e.name, "samples": e.n_samples, "duration_s": e.duration_s,
                             "columns": e.columns} for e in self.experiments],
            "optimizer": {"method": "scipy.optimize.least_squares (trf, bounded)", "success": self.success,
                          "message": self.message, "evaluations": self.evaluations, "jacobians": self.jacobians,
                          "sigma_reweights": self.reweights, "seconds": self.seconds},
            **self.extra,
        }


def _noise_guess(y: np.ndarray) -> float:
    """Noise sigma of a smooth signal from its second differences (median absolute deviation)."""
    d2 = np.diff(y, 2)
    mad = float(np.median(np.abs(d2 - np.median(d2)))) if d2.size else 0.0
    return max(mad / 0.6745 / math.sqrt(6.0), _sigma_floor(y))


def _sigma_floor(y: np.ndarray) -> float:
    """The smallest sigma a column is given (noise-free data: 1e-6 of its largest value)."""
    return max(1e-6 * float(np.max(np.abs(y))), 1e-12)


class _Problem:
    """The residual vector and its batched Jacobian in the fit variables."""

    def __init__(self, model, experiments, free, fd_step):
        self.model, self.experiments, self.free = model, experiments, free
        self.names = [p.name for p in free]
        self.fd_step = fd_step
        self.lo = np.array([p.to_u(p.bounds[0]) for p in free], dtype=float)
        self.hi = np.array([p.to_u(p.bounds[1]) for p in free], dtype=float)
        self.keys = [(e, c) for e in range(len(experiments)) for c in experiments[e].columns]
        self.weights = {k: 1.0 for k in self.keys}
        self.cache = {}
        self.evaluations = self.jacobians = self.failed = 0
        self.n_residuals = sum(experiments[e].n_samples for e, _ in self.keys)

    def values(self, U) -> np.ndarray:
        U = np.atleast_2d(U)
        return np.stack([[p.from_u(u) for p, u in zip(self.free, row)] for row in U])

    def predict(self, U) -> list:
        """Per experiment: column -> (B, samples) for B rows of fit variables (one batch each)."""
        vals = self.values(U)
        return [self.model.simulate(self.names, vals, e) for e in self.experiments]

    def raw(self, preds, b) -> np.ndarray:
        return np.concatenate([(preds[e][c][b] - self.experiments[e].measured[c]) / self.weights[(e, c)]
                               for e, c in self.keys])

    def residuals(self, u) -> np.ndarray:
        key = np.asarray(u, dtype=float).tobytes()
        if key not in self.cache:
            self.evaluations += 1
            try:
                preds = self.predict(u)
            except (SolverError, ParameterError) as exc:
                if self.evaluations == 1:
                    raise ParameterError(f"the model cannot run at the starting point: {exc}") from None
                # a trial step into parameters the model cannot run: a residual so large that the
                # optimiser rejects the step and shrinks its trust region
                self.failed += 1
                return np.full(self.n_residuals, FAILED_RESIDUAL)
            self.cache = {key: preds}  # keep the last point only
        return self.raw(self.cache[key], 0)

    def jacobian(self, u) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        r0 = self.residuals(u)
        p = u.size
        steps = np.full(p, self.fd_step)
        steps[u + steps > self.hi] *= -1.0  # step inward at an upper bound
        U = np.repeat(u[None, :], p, axis=0) + np.diag(steps)
        self.jacobians += 1
        try:
            preds = self.predict(U)
        except (SolverError, ParameterError):
            U = np.repeat(u[None, :], p, axis=0) - np.diag(steps)  # the other side
            steps = -steps
            try:
                preds = self.predict(U)
            except (SolverError, ParameterError) as exc:
                raise ParameterError(f"the model cannot run next to {dict(zip(self.names, self.values(u)[0]))} "
                                     f"for the finite-difference Jacobian: {exc}") from None
        return np.stack([(self.raw(preds, j) - r0) / steps[j] for j in range(p)], axis=1)


def _statistics(prob: _Problem, u, r, J):
    """(covariance of u, singular values, right singular vectors) of the weighted Jacobian."""
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    inv = np.full_like(s, math.inf)
    ok = s > 0
    inv[ok] = 1.0 / s[ok] ** 2
    with np.errstate(invalid="ignore"):
        cov = (vt.T * inv) @ vt if np.all(ok) else np.full((s.size, s.size), math.inf)
    return cov, s, vt


def _direction_text(free, v) -> str:
    v = v / v[np.argmax(np.abs(v))]
    parts = []
    for p, x in zip(free, v):
        if abs(x) < 0.05:
            continue
        short = p.name.split(".", 1)[-1] if p.name.startswith(("actuator.", "env.")) else p.name
        parts.append(f"{short}^{x:+.2f}" if p.log else f"{x:+.2f}*{short}/{p.scale:g}")
    return " ".join(parts)


def identifiability(free, s, vt) -> tuple:
    """(condition number, warnings) of the weighted Jacobian's singular values ``s`` and
    right singular vectors ``vt`` in the fit variables."""
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    out = []
    for i in range(s.size):
        weak = s[i] <= SINGULAR_RATIO * s[0] or not s[i] > 1.0 / MAX_DIRECTION_STD
        if not weak:
            continue
        v = vt[i]
        names = [p.name for p, x in zip(free, v / np.max(np.abs(v))) if abs(x) >= 0.05]
        if s[i] > 0:
            spread = 1.0 / s[i]
            how = (f"it is pinned only to a factor {math.exp(spread):.3g}" if all(p.log for p in free)
                   else f"its standard error is {spread:.3g} in fit units")
            how += f" (singular value {s[i]:.3g}, {s[i] / s[0]:.2g} of the largest)"
        else:
            how = "the data do not see it at all"
        if len(names) == 1:
            out.append(f"{names[0]} is not determined by the data: {how}")
        else:
            out.append(f"the data cannot separate {', '.join(names)}: along the combination "
                       f"{_direction_text(free, v)} {how}")
    return cond, out


def _sigmas(options: FitOptions, experiments) -> tuple:
    """({(e, c): sigma or None}, {(e, c): estimated?})."""
    given, estimated = {}, {}
    spec = options.sigma
    for e, exp in enumerate(experiments):
        for c in exp.columns:
            if isinstance(spec, dict):
                v = spec.get(c, spec.get("*"))
            else:
                v = spec
            given[(e, c)] = None if v is None else float(v)
            estimated[(e, c)] = v is None
    if isinstance(spec, dict):
        known = {c for exp in experiments for c in exp.columns}
        for c in spec:
            if c != "*" and c not in known:
                raise ParameterError(f"--sigma {c}=...: no data file has a column {c} (columns: "
                                     f"{', '.join(sorted(known))})")
    return given, estimated


def _predictions_at(prob: _Problem, u) -> list:
    """The predictions at ``u`` (from the cache when the optimiser ended there)."""
    key = np.asarray(u, dtype=float).tobytes()
    if key not in prob.cache:
        prob.evaluations += 1
        prob.cache = {key: prob.predict(u)}
    return prob.cache[key]


def fit(model, experiments, free, options: FitOptions = FitOptions()) -> FitResult:
    """Fit the ``free`` :class:`~pneugym.fit.models.FreeParameter` s of ``model`` to the
    :class:`~pneugym.fit.data.Experiment` s (several are fitted together)."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    free = check_free_set(free)
    experiments = list(experiments)
    if not experiments:
        raise ParameterError("no experiment: give at least one --data FILE")
    prob = _Problem(model, experiments, free, options.fd_step)
    given, estimated = _sigmas(options, experiments)
    for k in prob.keys:
        e, c = k
        prob.weights[k] = given[k] if given[k] is not None else _noise_guess(experiments[e].measured[c])
    u = np.array([p.to_u(p.initial) for p in free], dtype=float)
    u = np.clip(u, prob.lo, prob.hi)
    n_total = sum(experiments[e].n_samples for e, _ in prob.keys)
    n_par = len(free)
    if n_total <= n_par:
        raise ParameterError(f"{n_total} data points for {n_par} free parameters: more data are needed")
    reweights = 0
    while True:
        used = dict(prob.weights)
        sol = least_squares(prob.residuals, u, jac=prob.jacobian, bounds=(prob.lo, prob.hi), method="trf",
                            x_scale=1.0, xtol=options.xtol, ftol=options.ftol, gtol=1e-12,
                            max_nfev=options.max_evaluations)
        u = sol.x
        if not any(estimated.values()) or reweights >= MAX_REWEIGHTS:
            break
        preds = _predictions_at(prob, u)
        change = 0.0
        for k in prob.keys:
            if not estimated[k]:
                continue
            e, c = k
            res = preds[e][c][0] - experiments[e].measured[c]
            n = res.size
            new = max(math.sqrt(float(res @ res) / (n - n_par * n / n_total)),
                      _sigma_floor(experiments[e].measured[c]))
            change = max(change, abs(math.log(new / prob.weights[k])))
            prob.weights[k] = new
        reweights += 1
        if change < 0.02:
            break
    preds = _predictions_at(prob, u)
    r = prob.residuals(u)
    # the optimiser's Jacobian at its solution, rescaled to the final weights
    ratio = np.concatenate([np.full(experiments[e].n_samples, used[(e, c)] / prob.weights[(e, c)])
                            for e, c in prob.keys])
    J = sol.jac * ratio[:, None]
    cov, s, vt = _statistics(prob, u, r, J)
    values = prob.values(u)[0]
    var_u = np.diag(cov)
    std_u = np.sqrt(np.where(np.isfinite(var_u), var_u, math.inf))
    std = np.array([v * su if p.log else p.scale * su for p, v, su in zip(free, values, std_u)])
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        corr = cov / np.outer(std_u, std_u)
    corr = np.where(np.isfinite(corr), corr, np.nan)
    np.fill_diagonal(corr, 1.0)
    dof = n_total - n_par
    chi2 = float(r @ r) / dof
    cond, warns = identifiability(free, s, vt)
    warns = list(model.non_separable(prob.names)) + warns
    rms, sig, est = {}, {}, {}
    for e, c in prob.keys:
        res = preds[e][c][0] - experiments[e].measured[c]
        name = experiments[e].name
        rms.setdefault(name, {})[c] = float(math.sqrt(float(res @ res) / res.size))
        sig.setdefault(name, {})[c] = float(prob.weights[(e, c)])
        est.setdefault(name, {})[c] = bool(estimated[(e, c)])
    for p, v, x, lo, hi in zip(free, values, u, prob.lo, prob.hi):
        if x - lo <= 1e-6 * (hi - lo) or hi - x <= 1e-6 * (hi - lo):
            warns.append(f"{p.name} = {v:.6g} {p.unit} ended at a bound [{p.bounds[0]:g}, {p.bounds[1]:g}]: its "
                         f"standard error means little; widen the bounds (--free {p.name}=LOW:HIGH)")
    if prob.failed:
        warns.append(f"{prob.failed} trial point(s) of the optimiser could not be run (solver failure or a "
                     f"parameter out of the model's range) and were rejected")
    if sol.status == 0:
        warns.append(f"the optimiser stopped after {options.max_evaluations} evaluations without meeting its "
                     f"tolerances: the estimate may not be the minimum (raise --max-evaluations, or free fewer "
                     f"parameters)")
    predictions = [{c: preds[e][c][0] for c in exp.columns} for e, exp in enumerate(experiments)]
    return FitResult(free, values, std, corr, chi2, dof, rms, sig, est, cond, s, warns, predictions, experiments,
                     prob.evaluations, prob.jacobians, time.perf_counter() - t0, bool(sol.success),
                     str(sol.message), reweights,
                     {c: model.column_kind(c) for exp in experiments for c in exp.columns})


__all__ = ["FitOptions", "FitResult", "FreeParameter", "fit", "identifiability"]
