"""Pressure -> bending: the one place that owns the compliance c and its units.

Eq. 19 of the paper, with theta_0 = 0 at the fixed base::

    theta_n - theta_{n-1} = c * p_n  (+ c2 * p_n**2 + c3 * p_n**3 + ...)

p_n is the gauge pressure of bladder n (Pa), theta_n - theta_{n-1} the *relative* angle of
joint n (rad) and c the compliance (rad/Pa).  The paper prints c = 3e-5 "Pa^-1, meaning 3 deg
per bar"; only 3e-5 deg/Pa = 5.24e-7 rad/Pa is consistent (docs/model.md C5), and that is the
default here.  The higher-order terms are the extension the paper suggests after Fig. 10.

Sign convention
---------------
The chain lies along +x at rest, with its base at the origin; a *positive* relative angle turns
the chain counter-clockwise in its (x, y) plane, so positive gauge pressure bends the tip
toward +y.  The paper writes Theta_n = -P (Eq. 31), i.e. it bends toward -y: mirror y (and the
heading) to compare with its figures; its D_tip of Eq. 34 is the negative of ``d_tip`` here.

Geometry of the discrete chain: link k (k = 1..N) has length l and heading
phi_k = sum_{n<=k} (theta_n - theta_{n-1}); joint n sits at the proximal end of link n, so the
tip is x = sum_k l cos(phi_k), y = sum_k l sin(phi_k).  Everything is SI; degrees and bar
appear only in the two conversion helpers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numba import njit
from scipy.integrate import cumulative_simpson, cumulative_trapezoid, simpson

from pneugym.errors import ParameterError, check_finite, check_int, check_positive

PA_PER_BAR = 1.0e5
DEFAULT_COMPLIANCE_DEG_PER_BAR = 3.0  # the paper's c: 3 deg per bar per bladder (docs/model.md C5)
DEFAULT_COMPLIANCE_RAD_PER_PA = float(np.deg2rad(DEFAULT_COMPLIANCE_DEG_PER_BAR)) / PA_PER_BAR


def compliance_from_deg_per_bar(deg_per_bar: float) -> float:
    """Compliance in rad/Pa from degrees of relative bend per bar of gauge pressure."""
    return float(np.deg2rad(check_finite("deg_per_bar", deg_per_bar))) / PA_PER_BAR


def compliance_to_deg_per_bar(compliance_rad_per_pa: float) -> float:
    """Degrees of relative bend per bar from a compliance in rad/Pa."""
    c = check_finite("compliance_rad_per_pa", compliance_rad_per_pa)
    return float(np.rad2deg(c)) * PA_PER_BAR


def _check_pressure_array(p, name: str = "p") -> np.ndarray:
    """Finite float array (any shape); ParameterError naming ``name`` otherwise."""
    try:
        arr = np.asarray(p, dtype=float)
        ok = bool(np.isfinite(arr).all())  # method .all(): 3x faster than np.all on small arrays
    except (TypeError, ValueError):
        ok = False
    if not ok:
        check_finite(name, p)  # raises the standard message
    return arr


def _polynomial_angle(p: np.ndarray, coeffs: tuple[float, ...]) -> np.ndarray:
    """sum_k coeffs[k-1] * p**k (Horner), rad.  ParameterError if it overflows."""
    if len(coeffs) == 1 and abs(coeffs[0]) <= 1.0:
        return coeffs[0] * p  # |c p| <= |p| cannot overflow: skip the errstate (~1 us)
    with np.errstate(over="ignore", invalid="ignore"):
        acc = np.zeros_like(p)
        for coef in reversed(coeffs):
            acc = (acc + coef) * p
    if not np.all(np.isfinite(acc)):
        raise ParameterError("p is too large for the pressure->angle polynomial "
                             "(the angles overflow); pass gauge pressures in Pa")
    return acc


@njit(cache=True)
def chain_tip(rows, scale, link_length, out):
    """Rows (M, N) times scale (M,) = relative joint angles, rad -> out (M, 3): tip x, y (m)
    and heading (rad), x = l sum_k cos(phi_k), y = l sum_k sin(phi_k),
    phi_k = sum_{n<=k} rel_n (one pass). With rows of pressures (Pa) and scale the
    compliance c (rad/Pa) this is Eq. 19's linear law; with angles, scale 1."""
    for b in range(rows.shape[0]):
        c = scale[b]
        phi = 0.0
        x = 0.0
        y = 0.0
        for k in range(rows.shape[1]):
            phi += c * rows[b, k]
            x += math.cos(phi)
            y += math.sin(phi)
        out[b, 0] = link_length * x
        out[b, 1] = link_length * y
        out[b, 2] = phi
    return out


def linear_tip_poses(p, compliance_rad_per_pa, link_length_m: float, out=None) -> np.ndarray:
    """(M, 3) tip poses of M chains under Eq. 19's linear law, theta_n - theta_{n-1} = c_m p_n.

    ``p`` (M, N) bladder gauge pressures (Pa, C-contiguous float), ``compliance_rad_per_pa``
    (M,) one c per chain (rad/Pa). Unchecked: the batched fast path of the environments
    (:meth:`Mechanics.tip_poses` is the checked one); ``out`` (M, 3) is filled if given.
    """
    if out is None:
        out = np.empty((p.shape[0], 3))
    return chain_tip(p, compliance_rad_per_pa, link_length_m, out)


@dataclass(frozen=True)
class Mechanics:
    """Planar chain of ``n_links`` rigid links, one bladder per joint (Eq. 19).

    Parameters
    ----------
    n_links : int >= 1
        Number of links = number of bladders N.
    link_length_m : float > 0
        Length of each link (m); the chain is ``n_links * link_length_m`` long.
    compliance_rad_per_pa : float > 0
        Linear compliance c of one bladder (rad/Pa); default 3 deg/bar.
    higher_order : tuple of float
        (c2, c3, ...) in rad/Pa^2, rad/Pa^3, ...: relative angle = c p + c2 p^2 + c3 p^3 + ...
    """

    n_links: int
    link_length_m: float
    compliance_rad_per_pa: float = DEFAULT_COMPLIANCE_RAD_PER_PA
    higher_order: tuple[float, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "n_links", check_int("n_links", self.n_links, low=1))
        object.__setattr__(self, "link_length_m",
                           check_positive("link_length_m", self.link_length_m, "m"))
        object.__setattr__(self, "compliance_rad_per_pa",
                           check_positive("compliance_rad_per_pa", self.compliance_rad_per_pa,
                                          "rad/Pa"))
        try:
            terms = tuple(self.higher_order)
        except TypeError:
            raise ParameterError(f"higher_order must be a sequence of numbers (c2, c3, ...), "
                                 f"got {self.higher_order!r}") from None
        terms = tuple(float(check_finite(f"higher_order[{i}]", t)) for i, t in enumerate(terms))
        object.__setattr__(self, "higher_order", terms)

    # -- derived sizes -------------------------------------------------------------------
    @property
    def chain_length_m(self) -> float:
        """Total length N * l (m)."""
        return self.n_links * self.link_length_m

    @property
    def total_compliance_rad_per_pa(self) -> float:
        """Tip heading per pascal of uniform pressure in the linear law, N * c (rad/Pa)."""
        return self.n_links * self.compliance_rad_per_pa

    @property
    def coefficients(self) -> tuple[float, ...]:
        """(c, c2, c3, ...) of the pressure->relative-angle polynomial (rad/Pa^k)."""
        return (self.compliance_rad_per_pa, *self.higher_order)

    def bladder_positions(self) -> np.ndarray:
        """Bladder centres along the chain, as fractions X in (0, 1) (Eq. 18 layout).

        Eq. 18 puts bladder n on [(2n-1)/(2N), n/N]; its centre is (4n-1)/(4N).
        """
        n = np.arange(1, self.n_links + 1)
        return (4 * n - 1) / (4 * self.n_links)

    # -- the map ---------------------------------------------------------------------------
    def _pressures(self, p) -> np.ndarray:
        arr = _check_pressure_array(p, "p")
        if arr.ndim == 0 or arr.shape[-1] != self.n_links:
            raise ParameterError(f"p must have shape (..., {self.n_links}) (one gauge pressure "
                                 f"in Pa per bladder), got shape {arr.shape}")
        return arr

    def angle_of_pressure(self, p) -> np.ndarray:
        """Relative bend of one bladder at gauge pressure ``p`` (Pa) -> rad, any shape."""
        return _polynomial_angle(_check_pressure_array(p, "p"), self.coefficients)

    def joint_angles(self, p) -> np.ndarray:
        """Relative joint angles theta_n - theta_{n-1} (rad), shape of ``p`` = (..., N)."""
        return _polynomial_angle(self._pressures(p), self.coefficients)

    def absolute_angles(self, p) -> np.ndarray:
        """Link headings phi_k = sum_{n<=k} (theta_n - theta_{n-1}) (rad), shape (..., N)."""
        return np.cumsum(self.joint_angles(p), axis=-1)

    def chain_points(self, p) -> np.ndarray:
        """Base, joints and tip in the chain plane (m), shape (..., N+1, 2); row 0 = base."""
        phi = self.absolute_angles(p)
        seg = self.link_length_m * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        zero = np.zeros(seg.shape[:-2] + (1, 2))
        return np.concatenate([zero, np.cumsum(seg, axis=-2)], axis=-2)

    def tip_pose(self, p):
        """Tip (x_m, y_m, heading_rad) by the analytic chain sum; arrays over leading dims.

        x = sum_k l cos(phi_k), y = sum_k l sin(phi_k), heading = phi_N (not wrapped).
        """
        rel = self.joint_angles(p)
        pose = self.tip_poses(rel.reshape(-1, self.n_links), angles=True)
        if rel.ndim == 1:
            return float(pose[0, 0]), float(pose[0, 1]), float(pose[0, 2])
        lead = rel.shape[:-1]
        return pose[:, 0].reshape(lead), pose[:, 1].reshape(lead), pose[:, 2].reshape(lead)

    def tip_poses(self, p, *, angles: bool = False) -> np.ndarray:
        """(M, 3) tip x (m), y (m), heading (rad) for M pressure rows p (M, N), Pa (or, with
        ``angles=True``, rows of relative joint angles, rad): the batched :meth:`tip_pose`."""
        linear = not angles and not self.higher_order  # c p is formed in the chain sum
        rows = np.ascontiguousarray(self._pressures(p) if linear else p if angles else
                                    self.joint_angles(p), dtype=float)
        if rows.ndim != 2 or rows.shape[1] != self.n_links:
            raise ParameterError(f"p must have shape (M, {self.n_links}), got shape {rows.shape}")
        scale = np.full(rows.shape[0], self.compliance_rad_per_pa if linear else 1.0)
        return chain_tip(rows, scale, self.link_length_m, np.empty((rows.shape[0], 3)))

    def steady_tip(self, p_uniform):
        """Tip pose when every bladder holds the same gauge pressure ``p_uniform`` (Pa).

        This is the steady state of a sealed actuator; ``p_uniform`` may be a scalar or an
        array (then each output has its shape).
        """
        pu = _check_pressure_array(p_uniform, "p_uniform")
        return self.tip_pose(np.repeat(pu[..., None], self.n_links, axis=-1))

    def normalised_tip_deflection(self, p):
        """y_tip / (N l): the discrete counterpart of D_tip (Eq. 34), over leading dims."""
        _, y, _ = self.tip_pose(p)
        return y / self.chain_length_m

    def d_tip(self, pressure, *, n_quad: int = 4097) -> float:
        """Eq. 34 for this chain's (possibly nonlinear) law; see :func:`d_tip`.

        The long-wave limit of N bladders with relative bend f(p) each is the angle density
        dTheta/dX = N f(P(X)), so Theta(X) = N int_0^X f(P) dX'.
        """
        def density(values):
            return self.n_links * self.angle_of_pressure(values)
        return _d_tip(pressure, density, n_quad)


def d_tip(pressure, total_compliance_rad_per_pa: float, *, n_quad: int = 4097) -> float:
    """Continuous tip deflection of Eq. 34, D_tip = int_0^1 sin Theta(X) dX (in chain lengths).

    Theta(X) = kappa * int_0^X P(X') dX' is the cumulative bend angle (rad) of the long-wave
    beam, with kappa = ``total_compliance_rad_per_pa`` = N c, the tip heading per pascal of
    uniform pressure (Eq. 19/31 in the continuum limit).  ``pressure`` is either a callable
    P(X) (Pa, vectorised over X in [0, 1]) or samples at X = linspace(0, 1, len) (linear
    interpolation between them).  Sign as in this module: positive pressure -> positive D_tip.

    The discrete chain's y_tip/L converges to this at first order in 1/N (each cell's bend is
    lumped at the cell's proximal end; see tests/test_mechanics.py).
    """
    kappa = check_finite("total_compliance_rad_per_pa", total_compliance_rad_per_pa)

    def density(values):
        return kappa * values
    return _d_tip(pressure, density, n_quad)


def beam_shape(P, X, kappa):
    """The continuous beam of Eq. 34 through samples P(X): ``(x(X), y(X))`` in beam lengths.

    Theta(X) = kappa int_0^X P dX', x = int_0^X cos Theta, y = int_0^X sin Theta, by the
    trapezoidal rule on the nodes X (in [0, 1], increasing); kappa (rad) is the tip heading at
    uniform P = 1 (N theta*). The shape of the beam whose tip offset is :func:`d_tip`
    (y(1) -> D_tip as the nodes refine). Sign as in this module: positive P bends toward +y.
    """
    X = np.asarray(X, float)
    theta = float(kappa) * cumulative_trapezoid(np.asarray(P, float), X, initial=0.0)
    return (cumulative_trapezoid(np.cos(theta), X, initial=0.0),
            cumulative_trapezoid(np.sin(theta), X, initial=0.0))


def _d_tip(pressure, density: Callable[[np.ndarray], np.ndarray], n_quad) -> float:
    n_quad = check_int("n_quad", n_quad, low=3)
    if n_quad % 2 == 0:
        n_quad += 1  # Simpson wants an even number of intervals
    x = np.linspace(0.0, 1.0, n_quad)
    if callable(pressure):
        values = _check_pressure_array(pressure(x), "pressure(X)")
        values = np.broadcast_to(values, x.shape)
    else:
        samples = _check_pressure_array(pressure, "pressure")
        if samples.ndim != 1 or samples.size < 2:
            raise ParameterError(f"pressure samples must be a 1-D array of at least 2 values at "
                                 f"X = linspace(0, 1, n), got shape {samples.shape}")
        values = np.interp(x, np.linspace(0.0, 1.0, samples.size), samples)
    theta = cumulative_simpson(density(values), x=x, initial=0.0)
    return float(simpson(np.sin(theta), x=x))
