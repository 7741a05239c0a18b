"""Dimensionless form of the long-wave model: Π groups, scales, regimes, Eq. 30 and its limits.

This module owns the paper's Eq. 28-30 and the porous-medium limits of Eq. 35:

* :func:`pi_P`, :func:`pi_E` -- the two governing groups of Eq. 29, and their inverses
  :func:`youngs_for_pi_E`, :func:`p_atm_for_pi_P`, :func:`p_in_for_pi_P` (the physical
  parameters that give chosen groups);
* :func:`time_scale`, :func:`front_position` -- the scales of Eq. 28 (docs/model.md C6) and the
  dimensional front of Eq. 40 (docs/model.md C7);
* :func:`storage`, :func:`mobility` -- the two coefficients of the dimensionless PDE
  Eq. 30 with the corrected left side (docs/model.md C1)::

      storage(P) dP/dT = d/dX [ mobility(P) dP/dX ];

* :func:`regime`, :func:`porous_medium_limit` -- the four limits of Eq. 35 (C, m, n).

Everything is plain floats in SI units (or dimensionless), numpy-broadcastable where the
argument is an array. Pressures are gauge; P = p / p_in.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pneugym.errors import ParameterError, check_choice, check_finite, check_nonnegative, check_positive

#: Names of the four asymptotic regimes (Fig. 11 a-d), in the paper's order.
REGIMES = ("viscous-elastic-compressible", "viscous-elastic", "viscous-compressible", "linearized")


def pi_P(p_atm, p_in):
    """Compressibility group Π_P = p_atm / p_in (Eq. 29); p_atm and p_in in Pa.

    Π_P -> ∞ is the incompressible limit.
    """
    p_atm = check_positive("p_atm", p_atm, "Pa")
    p_in = check_positive("p_in", p_in, "Pa")
    return p_atm / p_in


def pi_E(E, w, p_in, r):
    """Elasticity group Π_E = E w / (p_in r) (Eq. 29); E, p_in in Pa, wall w and radius r in m.

    Π_E -> ∞ is the rigid-channel limit.
    """
    E = check_positive("E", E, "Pa")
    w = check_positive("w", w, "m")
    p_in = check_positive("p_in", p_in, "Pa")
    r = check_positive("r", r, "m")
    return E * w / (p_in * r)


def youngs_for_pi_E(pi_E, p_in, r, w):
    """Young's modulus E (Pa) that gives Π_E = E w / (p_in r) (Eq. 29): E = Π_E p_in r / w.

    p_in in Pa (gauge), tube radius r and wall w in m; Π_E dimensionless. Inverse of :func:`pi_E`.
    """
    return (check_positive("pi_E", pi_E) * check_positive("p_in", p_in, "Pa")
            * check_positive("r", r, "m") / check_positive("w", w, "m"))


def p_atm_for_pi_P(pi_P, p_in):
    """Atmospheric pressure p_atm (Pa absolute) that gives Π_P = p_atm / p_in (Eq. 29): Π_P p_in."""
    return check_positive("pi_P", pi_P) * check_positive("p_in", p_in, "Pa")


def p_in_for_pi_P(pi_P, p_atm):
    """Inlet pressure p_in (Pa gauge) that gives Π_P = p_atm / p_in (Eq. 29): p_atm / Π_P."""
    return check_positive("p_atm", p_atm, "Pa") / check_positive("pi_P", pi_P)


def _check_path(l_path, l_cell):
    l_path = check_positive("l_path", l_path, "m")
    l_cell = check_positive("l_cell", l_cell, "m")
    if not np.all(np.asarray(l_path) >= np.asarray(l_cell) * (1.0 - 1e-9)):
        raise ParameterError(
            f"l_path (channel length per cell, l_1 + l_2) must be >= l_cell, got "
            f"l_path={l_path!r}, l_cell={l_cell!r}")
    return l_path, l_cell


def time_scale(mu, pi_E, l_s, p_in, r_c, l_path, l_cell):
    """Time scale t* (s) of Eq. 28 as corrected by docs/model.md C6, T = t / t*::

        t* = mu Π_E^2 l_s^2 / (p_in r_c^2) * (l_cell / l_path)^2

    mu in Pa s, l_s (actuator length), r_c, l_path = l_1 + l_2 and l_cell in m, p_in in Pa.

    The (l_cell / l_path)^2 factor is the printed Eq. 28 (and the one Eq. 40 implies).
    Note: substituting Eq. 26 into Eq. 27 literally, the path factors of ā, q̄_1 and the
    prefactor of Eq. 27 cancel, and Eq. 26 in Eq. 20 gives (l_path / l_cell)^2 instead;
    the three agree only for a straight channel (l_path = l_cell).
    """
    mu = check_positive("mu", mu, "Pa s")
    pi_E = check_positive("pi_E", pi_E)
    l_s = check_positive("l_s", l_s, "m")
    p_in = check_positive("p_in", p_in, "Pa")
    r_c = check_positive("r_c", r_c, "m")
    l_path, l_cell = _check_path(l_path, l_cell)
    return mu * pi_E**2 * l_s**2 / (p_in * r_c**2) * (l_cell / l_path) ** 2


def front_position(eta_f, t, p_in, mu, pi_E, r_c, l_path, l_cell):
    """Dimensional pressure-front position x_front (m) at time t (s): Eq. 40 with docs/model.md C7::

        x_front = eta_f sqrt(p_in / mu) (r_c / Π_E) (l_path / l_cell) t^(1/2)

    This is l_s * X_front with X_front = eta_f T^(1/2) and T = t / :func:`time_scale`
    (l_s cancels). eta_f is the dimensionless front constant (finite, > 0).
    """
    eta_f = check_positive("eta_f", eta_f)
    t = check_nonnegative("t", t, "s")
    p_in = check_positive("p_in", p_in, "Pa")
    mu = check_positive("mu", mu, "Pa s")
    pi_E = check_positive("pi_E", pi_E)
    r_c = check_positive("r_c", r_c, "m")
    l_path, l_cell = _check_path(l_path, l_cell)
    return eta_f * np.sqrt(p_in / mu) * (r_c / pi_E) * (l_path / l_cell) * np.sqrt(t)


def _check_P(P, pi_E, pi_P):
    P = check_finite("P", P)
    pi_E = check_positive("pi_E", pi_E)
    pi_P = check_positive("pi_P", pi_P)
    if not (np.all(np.asarray(P) + pi_P > 0) and np.all(np.asarray(P) + pi_E > 0)):
        raise ParameterError(
            "P must be > max(-pi_P, -pi_E) (positive absolute pressure and radius), "
            f"got P={P!r} with pi_P={pi_P!r}, pi_E={pi_E!r}")
    return P, pi_E, pi_P


def storage(P, pi_E, pi_P):
    """Left-side coefficient of Eq. 30 (corrected, docs/model.md C1): (P+Π_E)(3P+2Π_P+Π_E).

    Derivation. With Eq. 26 (one radius r_c, wall w), p = p_in P, and Π_E = E w/(p_in r_c)::

        p + p_atm = p_in (P + Π_P),    1 + p r_c/(E w) = (P + Π_E)/Π_E,
        ā   = L π r_c^2 (P+Π_E)^2 / Π_E^2,    L = l_path / l_cell,
        q̄_1 = -(π/8) r_c^4 (P+Π_E)^4 / (L Π_E^4).

    Eq. 27 then reads, with x_s = l_s X and T = t / t* (the L factors of ā, q̄_1 and of
    Eq. 27 cancel; t* = mu Π_E^2 l_s^2 / (p_in r_c^2) up to the path factor discussed in
    :func:`time_scale`)::

        d/dT [(P+Π_P)(P+Π_E)^2] = (1/8) d/dX [(P+Π_P)(P+Π_E)^4 dP/dX],

    and the chain rule gives the storage coefficient
    d/dP [(P+Π_P)(P+Π_E)^2] = (P+Π_E)^2 + 2(P+Π_P)(P+Π_E) = (P+Π_E)(3P+2Π_P+Π_E).
    The printed first factor (P+Π_P) is a slip: only (P+Π_E) reproduces the (C, m, n) the
    paper lists for Eq. 35 (see :func:`porous_medium_limit`). Dimensionless.
    """
    P, pi_E, pi_P = _check_P(P, pi_E, pi_P)
    return (P + pi_E) * (3.0 * P + 2.0 * pi_P + pi_E)


def mobility(P, pi_E, pi_P):
    """Right-side coefficient of Eq. 30: (1/8)(P+Π_P)(P+Π_E)^4 (derivation in :func:`storage`).

    It is gas density (P+Π_P) times the Poiseuille permeability (P+Π_E)^4 / 8. Dimensionless.
    """
    P, pi_E, pi_P = _check_P(P, pi_E, pi_P)
    return 0.125 * (P + pi_P) * (P + pi_E) ** 4


def regime(pi_E, pi_P):
    """Name of the asymptotic regime of Fig. 11 for scalar Π_E, Π_P (one of :data:`REGIMES`).

    A group counts as small below 1 (the paper's "Π < 1 < Π'" of Fig. 11):

    * Π_E < 1, Π_P < 1: "viscous-elastic-compressible";
    * Π_E < 1 <= Π_P: "viscous-elastic";
    * Π_P < 1 <= Π_E: "viscous-compressible";
    * 1 <= Π_E, Π_P: "linearized" (small deformation).

    The porous-medium form of Eq. 35 is accurate only deep inside a regime (Π ≪ 1 or ≫ 1).
    """
    pi_E = check_positive("pi_E", pi_E, scalar=True)
    pi_P = check_positive("pi_P", pi_P, scalar=True)
    small_E, small_P = pi_E < 1.0, pi_P < 1.0
    if small_E and small_P:
        return REGIMES[0]
    if small_E:
        return REGIMES[1]
    if small_P:
        return REGIMES[2]
    return REGIMES[3]


class PMELimit(NamedTuple):
    """Constants of the porous-medium equation Q_T = C (Q^m)_XX, Q = P^n (Eq. 35)."""

    C: float
    m: float
    n: float


def porous_medium_limit(regime_or_pis, pi_E=None, pi_P=None) -> PMELimit:
    """(C, m, n) of Eq. 35 for a regime name or a pair (Π_E, Π_P) (dimensionless).

    * "linearized" (1 ≪ Π_E, Π_P): C = Π_P Π_E^3 / (8 (2Π_P + Π_E)), m = n = 1;
    * "viscous-elastic" (Π_E ≪ 1 ≪ Π_P): C = 1/40, m = 5/2, n = 2;
    * "viscous-compressible" (Π_P ≪ 1 ≪ Π_E): C = Π_E^2 / 16, m = 2, n = 1;
    * "viscous-elastic-compressible" (Π_E, Π_P ≪ 1): C = 1/48, m = 2, n = 3.

    Given a regime name, the Π-dependent C needs ``pi_E`` (and ``pi_P`` for "linearized");
    given a pair, the regime is :func:`regime` of it. They follow from :func:`storage` and
    :func:`mobility` by keeping the leading power of each factor: storage ~ K' P^(n-1),
    mobility ~ K P^(nm-1), C = K / (K' m).
    """
    if isinstance(regime_or_pis, str):
        name = check_choice("regime", regime_or_pis, REGIMES)
    else:
        try:
            pe, pp = regime_or_pis
        except (TypeError, ValueError):
            raise ParameterError(
                f"regime must be one of {', '.join(REGIMES)} or a pair (pi_E, pi_P); "
                f"got {regime_or_pis!r}") from None
        if pi_E is not None or pi_P is not None:
            raise ParameterError("give pi_E, pi_P either as the pair or as keywords, not both")
        pi_E, pi_P = pe, pp
        name = regime(pi_E, pi_P)
    if name == "viscous-elastic":
        return PMELimit(1.0 / 40.0, 2.5, 2.0)
    if name == "viscous-elastic-compressible":
        return PMELimit(1.0 / 48.0, 2.0, 3.0)
    if pi_E is None:
        raise ParameterError(f"pi_E is required for the {name!r} regime (C depends on it)")
    pi_E = check_positive("pi_E", pi_E, scalar=True)
    if name == "viscous-compressible":
        return PMELimit(pi_E**2 / 16.0, 2.0, 1.0)
    if pi_P is None:
        raise ParameterError(f"pi_P is required for the {name!r} regime (C depends on it)")
    pi_P = check_positive("pi_P", pi_P, scalar=True)
    return PMELimit(pi_P * pi_E**3 / (8.0 * (2.0 * pi_P + pi_E)), 1.0, 1.0)


__all__ = [
    "PMELimit",
    "REGIMES",
    "front_position",
    "mobility",
    "p_atm_for_pi_P",
    "p_in_for_pi_P",
    "pi_E",
    "pi_P",
    "porous_medium_limit",
    "regime",
    "storage",
    "time_scale",
    "youngs_for_pi_E",
]
