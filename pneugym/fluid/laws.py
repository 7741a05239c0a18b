"""Constitutive laws of the channel: cross-section area a(p) and permeability K(p).

The paper's thin-shell law (Eq. 12, 13, 16) for a tube of rest radius r, wall w and
Young's modulus E::

    r(p) = r (1 + s p),   s = r / (E w)      [1/Pa]   (Eq. 12)
    a(p) = pi r^2 (1 + s p)^2                 [m^2]    (Eq. 13)
    K(p) = (pi/8) r^4 (1 + s p)^4             [m^4]    (Eq. 16, K = -q_1)

A *cell law* mixes J such tubes, which covers both the resolved model (one tube per
cell) and the long-wave averages of Eq. 21-23 (volume-weighted areas, resistance-weighted
permeabilities)::

    a(p)     = sum_j A_j (1 + S_j p)^2
    1 / K(p) = sum_j R_j (1 + T_j p)^-4

The paper's q_1 is negative (flux against the gradient); pneugym uses K = -q_1 > 0 and
writes the flux as -(K/mu) dp/dx. Pressures are gauge, in Pa.

Under suction the thin-shell radius reaches zero at p = -1/s = -E w / r (docs/model.md C9):
pneugym refuses any boundary pressure at or below that limit (see
:func:`collapse_pressure`), and the discrete maximum principle keeps the interior above it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pneugym.errors import ParameterError, check_finite, check_range, show

#: Accepted rest radius and wall thickness of a thin-shell tube, m, and Young's modulus,
#: Pa. Within them the compliance s = r/(E w) is at most 1e9 / Pa, so even at
#: MAX_GAUGE_PRESSURE (stepper) the factors (1 + s p)^4 of Eq. 13/16 stay finite.
RADIUS_RANGE_M = (1e-9, 1.0)
WALL_RANGE_M = (1e-9, 1.0)
YOUNGS_RANGE_PA = (1.0, 1e18)

#: Highest gauge pressure (Pa, 10 kbar) accepted anywhere: initial, inlet, outlet and
#: supply pressures. A hundred times any pneumatic supply (the stress tests drive 1000 bar
#: steps); it keeps (p + p_atm) a(p) h and K(p) finite for every accepted tube.
MAX_GAUGE_PRESSURE_PA = 1e9


def shell_compliance(radius, wall, youngs):
    """Radial compliance s = r/(E w) of the thin-shell law (Eq. 12), 1/Pa."""
    return np.asarray(radius, float) / (np.asarray(youngs, float) * np.asarray(wall, float))


def collapse_pressure(radius, wall, youngs):
    """Gauge pressure (Pa) at which the thin-shell radius of Eq. 12 reaches zero: -E w / r."""
    return -1.0 / shell_compliance(radius, wall, youngs)


def shell_area(p, radius, wall, youngs):
    """Cross-section area of Eq. 13, m^2."""
    return np.pi * radius**2 * (1.0 + shell_compliance(radius, wall, youngs) * p) ** 2


def shell_permeability(p, radius, wall, youngs):
    """Integral permeability K = -q_1 of Eq. 16, m^4."""
    return np.pi / 8.0 * radius**4 * (1.0 + shell_compliance(radius, wall, youngs) * p) ** 4


@dataclass(frozen=True)
class CellLaws:
    """Per-cell mixtures of thin-shell tubes (arrays of shape (cells, J)).

    ``area_coef`` A_j (m^2) and ``area_comp`` S_j (1/Pa) give a(p); ``res_coef`` R_j
    (1/m^4) and ``res_comp`` T_j (1/Pa) give 1/K(p). A zero coefficient drops a term.
    """

    area_coef: np.ndarray
    area_comp: np.ndarray
    res_coef: np.ndarray
    res_comp: np.ndarray

    def __post_init__(self):
        """Store the four tables as C-contiguous float arrays of one shape (cells >= 1,
        J >= 1), finite and >= 0, each cell with some area and some resistance: the
        compiled kernel reads them unchecked."""
        names = ("area_coef", "area_comp", "res_coef", "res_comp")
        tables = [check_finite(f"CellLaws.{n}", getattr(self, n)) for n in names]
        shape = np.shape(tables[0])
        for n, t in zip(names, tables):
            if np.ndim(t) != 2 or t.shape != shape or min(shape) < 1:
                raise ParameterError(
                    f"CellLaws.{n} must be a (cells, J) array with cells, J >= 1 and the shape of "
                    f"area_coef {shape}, got shape {np.shape(t)}")
            if not np.all(t >= 0):
                raise ParameterError(f"CellLaws.{n} must be >= 0 (a zero coefficient drops a term)")
            object.__setattr__(self, n, np.ascontiguousarray(t))
        for n in ("area_coef", "res_coef"):  # a(p) = 0 or 1/K(p) = 0 would divide by zero
            if not np.all(getattr(self, n).max(axis=1) > 0):
                raise ParameterError(f"CellLaws.{n} must have a positive term in every cell")

    @classmethod
    def single_tube(cls, radius, wall, youngs) -> "CellLaws":
        """One thin-shell tube per cell (the resolved model, Eq. 17); radius, wall (m) and
        modulus (Pa) are scalars or one per cell."""
        validate_shell("tube", radius, wall, youngs)
        r = np.atleast_1d(np.asarray(radius, float))
        try:
            s = shell_compliance(r, wall, youngs) * np.ones_like(r)
        except ValueError:
            raise ParameterError(
                f"tube radius, wall and Young's modulus must be scalars or of one length, got "
                f"shapes {np.shape(radius)}, {np.shape(wall)}, {np.shape(youngs)}") from None
        if r.ndim != 1 or s.shape != r.shape:
            raise ParameterError(f"tube radius must be a scalar or one per cell, got shape {np.shape(radius)}")
        col = lambda v: np.asarray(v, float).reshape(-1, 1)  # noqa: E731
        return cls(col(np.pi * r**2), col(s), col(8.0 / (np.pi * r**4)), col(s))

    @property
    def n_cells(self) -> int:
        return self.area_coef.shape[0]

    def collapse_limit(self) -> float:
        """Highest gauge pressure (Pa) at which any tube of any cell collapses."""
        comps = np.concatenate([self.area_comp[self.area_coef > 0], self.res_comp[self.res_coef > 0]])
        comps = comps[comps > 0]
        return float(-1.0 / comps.max()) if comps.size else -np.inf

    def take(self, idx) -> "CellLaws":
        """The laws of a subset of cells."""
        return CellLaws(self.area_coef[idx], self.area_comp[idx], self.res_coef[idx], self.res_comp[idx])

    def area(self, p):
        """a(p) and da/dp for pressures p of shape (cells,) or (cells, k)."""
        p = np.asarray(p, float)
        extra = (slice(None),) + (None,) * (p.ndim - 1) + (slice(None),)
        A, S = self.area_coef[extra], self.area_comp[extra]
        u = 1.0 + S * p[..., None]
        return (A * u * u).sum(-1), (2.0 * A * S * u).sum(-1)

    def permeability(self, p):
        """K(p) and dK/dp for pressures p of shape (cells,) or (cells, k)."""
        p = np.asarray(p, float)
        extra = (slice(None),) + (None,) * (p.ndim - 1) + (slice(None),)
        R, T = self.res_coef[extra], self.res_comp[extra]
        v = 1.0 / (1.0 + T * p[..., None])
        v4 = v**4
        resistance = (R * v4).sum(-1)
        k = 1.0 / resistance
        dk = k * k * (4.0 * R * T * v4 * v).sum(-1)
        return k, dk


def validate_shell(name: str, radius, wall, youngs, *, scalar: bool = False):
    """Radius, wall (m) and modulus (Pa) as floats (or float arrays) within RADIUS_RANGE_M,
    WALL_RANGE_M and YOUNGS_RANGE_PA; ParameterError naming the first that is not."""
    return (check_range(f"{name} radius", radius, *RADIUS_RANGE_M, unit="m", scalar=scalar),
            check_range(f"{name} wall thickness", wall, *WALL_RANGE_M, unit="m", scalar=scalar),
            check_range(f"{name} Young's modulus", youngs, *YOUNGS_RANGE_PA, unit="Pa", scalar=scalar))


__all__ = [
    "MAX_GAUGE_PRESSURE_PA",
    "RADIUS_RANGE_M",
    "WALL_RANGE_M",
    "YOUNGS_RANGE_PA",
    "CellLaws",
    "UserLaws",
    "collapse_pressure",
    "shell_area",
    "shell_compliance",
    "shell_permeability",
    "validate_shell",
]



@dataclass(frozen=True)
class UserLaws:
    """User-supplied laws a(x, p) (m^2) and K(x, p) = -q_1(x, p) (m^4), as Eq. 11 allows.

    ``area`` and ``permeability`` are callables of (x, p) with x the cell centre (m) and p
    the gauge pressure (Pa), broadcasting over arrays. Derivatives are taken by central
    differences unless ``d_area`` / ``d_permeability`` are given. Only the numpy reference
    backend runs these (the compiled kernel knows the thin-shell mixtures only).
    ``collapse`` is the gauge pressure below which the laws are invalid (Pa).

    At construction the laws are evaluated once (at p = 0, or just above ``collapse``):
    they must return finite positive values of the shape of p; every later evaluation is
    checked the same way.
    """

    x: np.ndarray
    area_fn: object
    permeability_fn: object
    d_area_fn: object = None
    d_permeability_fn: object = None
    collapse: float = -np.inf

    def __post_init__(self):
        x = check_finite("UserLaws.x", self.x)
        if np.ndim(x) != 1 or x.size < 1:
            raise ParameterError(f"UserLaws.x must be a 1-D array of cell centres (m), got shape {np.shape(x)}")
        object.__setattr__(self, "x", np.ascontiguousarray(x))
        for n in ("area_fn", "permeability_fn"):
            if not callable(getattr(self, n)):
                raise ParameterError(f"UserLaws.{n} must be a callable of (x, p), got {show(getattr(self, n))}")
        for n in ("d_area_fn", "d_permeability_fn"):
            if getattr(self, n) is not None and not callable(getattr(self, n)):
                raise ParameterError(f"UserLaws.{n} must be None or a callable of (x, p)")
        collapse = -np.inf if self.collapse == -np.inf else check_range(
            "UserLaws.collapse", self.collapse, high=MAX_GAUGE_PRESSURE_PA, unit="Pa gauge", scalar=True)
        object.__setattr__(self, "collapse", collapse)
        p = np.full(x.size, 0.0 if collapse < 0 else collapse + max(1.0, abs(collapse)) * 1e-3)
        self.area(p)
        self.permeability(p)

    @property
    def n_cells(self) -> int:
        return self.x.size

    def collapse_limit(self) -> float:
        return float(self.collapse)

    def take(self, idx) -> "UserLaws":
        return UserLaws(self.x[idx], self.area_fn, self.permeability_fn, self.d_area_fn,
                        self.d_permeability_fn, self.collapse)

    @staticmethod
    def _result(fn, x, p) -> np.ndarray:
        """fn(x, p) as a float array of p's shape; ParameterError naming fn otherwise."""
        raw = fn(x, p)
        try:
            out = np.asarray(raw)
            if out.dtype.kind not in "iuf":
                raise TypeError
            return np.broadcast_to(out.astype(float), p.shape).copy()
        except (TypeError, ValueError):
            raise ParameterError(
                f"user law {getattr(fn, '__name__', fn)!s} must return real numbers broadcastable "
                f"to the pressures' shape {p.shape}, got {show(raw)}") from None

    def _eval(self, fn, dfn, p):
        p = np.asarray(p, float)
        x = self.x.reshape((-1,) + (1,) * (p.ndim - 1))
        val = self._result(fn, x, p)
        if dfn is not None:
            der = self._result(dfn, x, p)
        else:
            step = 1e-6 * (np.abs(p) + 1e3)
            der = (self._result(fn, x, p + step) - self._result(fn, x, p - step)) / (2 * step)
        if not (np.all(np.isfinite(val)) and np.all(val > 0)):
            raise ParameterError("user law returned a non-positive or non-finite value")
        if not np.all(np.isfinite(der)):
            raise ParameterError("user law's derivative (given, or by central differences) is not finite")
        return val, der

    def area(self, p):
        return self._eval(self.area_fn, self.d_area_fn, p)

    def permeability(self, p):
        return self._eval(self.permeability_fn, self.d_permeability_fn, p)
