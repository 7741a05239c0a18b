"""Gas flow through an ISO 6358 element (orifice, valve), made C¹ for Newton.

ISO 6358-1 gives the mass flow of a pneumatic component from its sonic conductance C
(m³/(s·Pa), at the reference atmosphere ρ0, T0 of ISO 8778) and its critical pressure
ratio b, with absolute pressures p1 (upstream) >= p2 (downstream) and r = p2/p1::

    q_m = C ρ0 p1 sqrt(T0/T) f(r)          (kg/s)
    f(r) = 1                                 choked,   r <= b
    f(r) = sqrt(1 - ((r - b)/(1 - b))²)      subsonic, b < r < r_lam
    f(r) = laminar branch (below)            laminar,  r_lam <= r <= 1

pneugym's mass unit is absolute pressure × volume, so the flow here is q = q_m R T
(Pa·m³/s) = k p1 f(r) with the flow coefficient k = C ρ0 R T sqrt(T0/T) (m³/s,
:func:`flow_coefficient`).

**The laminar branch and the joins.** The subsonic ellipse has an infinite slope at r = 1
(Δp = 0), where every network sits at rest, so ISO 6358-3 replaces it above r_lam (it uses
0.999, our default :data:`R_LAMINAR`) by a segment linear in Δp: k p1 f(r_lam) (1 - r)/
(1 - r_lam). That join is continuous but has a kink -- and no straight line through
(1, 0) can be tangent to the (concave) ellipse, so a purely linear segment cannot be C¹.
pneugym uses instead the quadratic in d = 1 - r that matches the ellipse's value f_L and
slope g_L = -f'(r_lam) at r_lam (a cubic-free Hermite join)::

    f(r) = s0 d + s1 d²,   s0 = (2 f_L - g_L D)/D,   s1 = (g_L D - f_L)/D²,   D = 1 - r_lam

It is linear in Δp as Δp -> 0 (q -> k s0 Δp; s0 is about 1.5 times ISO's laminar slope),
increases monotonically in d on [0, D] (s0 > 0 for every b < r_lam), and meets the
ellipse with a continuous first derivative. The choked/subsonic join at r = b is C¹ by
itself (f'(b) = 0). Reverse flow (p2 > p1) is the same law with the ends swapped and the
sign changed, which is C¹ across Δp = 0 because f(1) = 0 and f'(1) = -s0 is finite.

So q(p1, p2) is C¹ everywhere with a Lipschitz first derivative (f'' is bounded on every
branch: on the ellipse f >= f_L > 0), which is what Newton needs for local quadratic
convergence across the regime changes; only the second derivative jumps (at r = b, r_lam
and 1/r_lam).

Three forms, one law: :func:`iso6358_flow_scalar` (plain Python), :func:`iso6358_flow_njit`
(the same function compiled with numba, for the network kernel) and :func:`iso6358_flow`
(numpy, vectorised). Each returns (q, ∂q/∂p1, ∂q/∂p2).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneugym.errors import ParameterError, check_nonnegative, check_range

#: Upper end of the subsonic regime (ISO 6358-3's laminar limit): above it, the laminar branch.
R_LAMINAR = 0.999
#: ISO 8778 reference atmosphere: density (kg/m³) and temperature (K) at which C is given.
RHO_REF = 1.185
T_REF = 293.15


def flow_coefficient(sonic_conductance, gas=None, *, rho_ref: float = RHO_REF, t_ref: float = T_REF) -> float:
    """k = C ρ0 R T sqrt(T0/T), m³/s: choked flow k p1 (Pa·m³/s) at upstream pressure p1 (Pa
    absolute), for sonic conductance C (m³/(s·Pa)) and the gas (default
    :class:`~pneugym.fluid.Gas`, air at 20 °C)."""
    from pneugym.fluid.stepper import Gas

    gas = Gas() if gas is None else gas
    c = check_nonnegative("sonic conductance C", sonic_conductance, "m^3/(s Pa)", scalar=True)
    return c * rho_ref * gas.rt * math.sqrt(t_ref / gas.temperature)


def check_critical_ratio(b, r_lam: float = R_LAMINAR) -> float:
    """b as a float after checking 0 <= b < r_lam (the subsonic regime must not be empty)."""
    return check_range("critical pressure ratio b", b, 0.0, r_lam, high_open=True, scalar=True)


@njit(cache=True)
def _laminar_join(b, r_lam):
    """(s0, s1) of the laminar branch f = s0 d + s1 d^2, d = 1 - r: the quadratic that meets
    the subsonic ellipse at r_lam with its value and slope (so the flow is C1 there)."""
    w = 1.0 - b
    u_l = (r_lam - b) / w
    f_l = math.sqrt(1.0 - u_l * u_l)
    g_l = u_l / (w * f_l)
    big_d = 1.0 - r_lam
    return (2.0 * f_l - g_l * big_d) / big_d, (g_l * big_d - f_l) / (big_d * big_d)


@njit(cache=True)
def _ratio_law(r, b, r_lam):
    """f(r) and f'(r) of the module docstring for 0 <= r <= 1 (scalar; compiled, and callable
    from Python)."""
    if r <= b:
        return 1.0, 0.0
    w = 1.0 - b
    if r < r_lam:
        u = (r - b) / w
        f = math.sqrt(1.0 - u * u)
        return f, -u / (w * f)
    s0, s1 = _laminar_join(b, r_lam)
    d = 1.0 - r
    return s0 * d + s1 * d * d, -(s0 + 2.0 * s1 * d)


def iso6358_flow_scalar(p1, p2, k, b, r_lam=R_LAMINAR):
    """(q, ∂q/∂p1, ∂q/∂p2) from end 1 to end 2, Pa·m³/s and m³/s, at absolute pressures
    p1, p2 (Pa, > 0) for flow coefficient k (m³/s, :func:`flow_coefficient`), critical
    ratio b and laminar limit r_lam (0 <= b < r_lam < 1; unchecked, for compiled callers)."""
    if p1 >= p2:
        if p1 <= 0.0:
            return 0.0, 0.0, 0.0
        r = p2 / p1
        f, df = _ratio_law(r, b, r_lam)
        return k * p1 * f, k * (f - r * df), k * df
    r = p1 / p2
    f, df = _ratio_law(r, b, r_lam)
    return -k * p2 * f, -k * df, -k * (f - r * df)


#: :func:`iso6358_flow_scalar` compiled (the same source, for the network kernel).
iso6358_flow_njit = njit(cache=True)(iso6358_flow_scalar)


def _ratio_law_array(r, b, r_lam):
    """Vectorised :func:`_ratio_law` (r an array in [0, 1])."""
    w = 1.0 - b
    u = np.clip((r - b) / w, 0.0, None)
    u_sub = np.minimum(u, (r_lam - b) / w)  # the ellipse, evaluated only where it applies
    f_sub = np.sqrt(1.0 - u_sub * u_sub)
    df_sub = -u_sub / (w * f_sub)
    s0, s1 = _laminar_join(b, r_lam)
    d = 1.0 - r
    choked, laminar = r <= b, r >= r_lam
    f = np.where(choked, 1.0, np.where(laminar, s0 * d + s1 * d * d, f_sub))
    df = np.where(choked, 0.0, np.where(laminar, -(s0 + 2.0 * s1 * d), df_sub))
    return f, df


def iso6358_flow(p1, p2, k, b, r_lam: float = R_LAMINAR):
    """Vectorised :func:`iso6358_flow_scalar` over arrays p1, p2 (Pa absolute, > 0; they
    broadcast); k (m³/s) >= 0 and 0 <= b < r_lam < 1 are checked once."""
    r_lam = check_range("laminar limit r_lam", r_lam, 0.0, 1.0, low_open=True, high_open=True, scalar=True)
    b = check_critical_ratio(b, r_lam)
    k = check_nonnegative("flow coefficient k", k, "m^3/s", scalar=True)
    p1, p2 = np.broadcast_arrays(np.asarray(p1, float), np.asarray(p2, float))
    if np.any(p1 <= 0) or np.any(p2 <= 0):
        raise ParameterError("ISO 6358 pressures p1 and p2 must be > 0 Pa (absolute)")
    forward = p1 >= p2
    up = np.where(forward, p1, p2)
    r = np.where(forward, p2, p1) / up
    f, df = _ratio_law_array(r, b, r_lam)
    q_up, d_up, d_down = k * up * f, k * (f - r * df), k * df
    sign = np.where(forward, 1.0, -1.0)
    q = sign * q_up
    dq1 = np.where(forward, d_up, -d_down)
    dq2 = np.where(forward, d_down, -d_up)
    return q, dq1, dq2


def iso6358_laminar_slope(b, r_lam: float = R_LAMINAR) -> float:
    """s0: q -> k s0 (p1 - p2) as p1 - p2 -> 0 (dimensionless; ISO 6358-3's own segment has
    slope f(r_lam)/(1 - r_lam))."""
    b = check_critical_ratio(b, r_lam)
    _, df = _ratio_law(1.0, b, r_lam)
    return -df


def smooth_opening(dp, cracking_pa, opening_pa):
    """(σ, dσ/d(dp)) of a check valve at pressure drop dp = p1 - p2 (Pa): 0 below the
    cracking pressure, 1 above cracking + opening, the C¹ smoothstep 3x² - 2x³ between
    (scalar; with σ = 0 and σ' = 0 at the closed end, σ q is C¹ wherever q is)."""
    if dp <= cracking_pa:
        return 0.0, 0.0
    x = (dp - cracking_pa) / opening_pa
    if x >= 1.0:
        return 1.0, 0.0
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x) / opening_pa


def check_valve_flow_scalar(p1, p2, k, b, cracking_pa, opening_pa, r_lam=R_LAMINAR):
    """(q, ∂q/∂p1, ∂q/∂p2) of a check valve from end 1 to end 2: σ(p1 - p2) times the ISO
    6358 flow (:func:`smooth_opening`; no reverse flow). Pa absolute, Pa·m³/s, m³/s."""
    s, ds = smooth_opening(p1 - p2, cracking_pa, opening_pa)
    if s == 0.0:
        return 0.0, 0.0, 0.0
    q, d1, d2 = iso6358_flow_scalar(p1, p2, k, b, r_lam)
    return s * q, s * d1 + ds * q, s * d2 - ds * q


__all__ = [
    "RHO_REF",
    "R_LAMINAR",
    "T_REF",
    "check_critical_ratio",
    "check_valve_flow_scalar",
    "flow_coefficient",
    "iso6358_flow",
    "iso6358_flow_njit",
    "iso6358_flow_scalar",
    "iso6358_laminar_slope",
    "smooth_opening",
]
