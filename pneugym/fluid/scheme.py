"""The time-integration scheme shared by the compiled kernel and the numpy reference.

Alexander's two-stage SDIRK method (1977), L-stable and second order, applied to the mass
form dm/dt = f(p) of the finite-volume equations, m = (p + p_atm) a(p) h:

    stage 1:  m(p_1) - G h f(p_1) = m_n                          (at t + G h)
    stage 2:  m(p_2) - G h f(p_2) = m_n + (1 - G) h f(p_1)       (at t + h)

with G = 1 - 1/sqrt(2); p_{n+1} = p_2 (stiffly accurate). Both stages share the Newton
coefficient G h. The cell gas m is the carried state: an accepted step sets
m_{n+1} = m_n + h ((1 - G) f(p_1) + G f(p_2)) with fluxes that telescope between cells, and
the cumulative inflow is integrated with the same weights and boundary fluxes, so mass
minus inflow is constant to round-off whatever Newton's tolerance. Newton solves each stage
to a fraction NEWTON_KAPPA of the error tolerance (below), so p_{n+1} holds m_{n+1} to that.

Why this method and not TR-BDF2: an RL agent changes the inlet pressure every control
step, which makes the initial data of each step inconsistent (a pressure jump at the inlet
face). TR-BDF2 evaluates f at the start of the step, where that jump makes it huge, and its
error estimate then forces steps down to the 1e-7 s relaxation time of the first channel
cells. This SDIRK evaluates f only at implicit stage values, after the stiff transient has
been damped (L-stability), so the step size follows the physical (bladder) time scales.

Local error estimate: ERR_CONST * h * (f(p_2) - f(p_1)), the difference to the embedded
first-order solution m_n + h f(p_1), mapped to pressure through the stage-2 Newton matrix
(Shampine's filtering for stiff problems). It is O(h^2), so steps change by
SAFETY * err^(-1/2) within [FAC_MIN, FAC_MAX], and the accepted second-order solution is
more accurate than the tolerance (local extrapolation).
"""

import math
from dataclasses import dataclass

from numba import njit

from pneugym.errors import SolverError

GAMMA = 1.0 - 1.0 / math.sqrt(2.0)
B1 = 1.0 - GAMMA            # weight of f(p_1) in the second stage and the final update
B2 = GAMMA                  # weight of f(p_2)
ERR_CONST = GAMMA

SAFETY = 0.9
FAC_MIN = 0.2
FAC_MAX = 5.0
ORDER_EXP = 1.0 / 2.0

NEWTON_MAX_ITER = 10
# Newton stops when every cell's residual, in pressure units |r_i| / (dm_i/dp), is below
# NEWTON_KAPPA times the step's error tolerance (atol + rtol |p_i|) -- with fixed steps
# (convergence studies, no error tolerance) below NEWTON_TOL (|p_i| + p_atm) -- plus the
# residual's round-off floor ROUNDOFF_FLOOR (m_i + |psi_i| + c |F|) / (dm_i/dp). The gas
# is the conserved state, so the tolerance costs accuracy, never mass.
NEWTON_KAPPA = 0.05
# After a correction, Newton also stops when the residual it would leave, at the contraction
# observed so far in this solve (or, after its first correction, in the last solve of the
# same call -- consecutive stages have nearly the same Newton matrix -- times
# max(1, norm / the residual it was observed from), as Newton's quadratic convergence
# says), theta * norm in units of the tolerance above, is below this; the update is then taken with the fluxes
# linearised about the last evaluation, so the gas stays conserved either way -- provided
# the gas it carries on, psi + c f, holds the new pressures to the tolerance above (checked
# at no flux evaluation; else Newton iterates on: the contraction of the last solve can be
# far off where the mass law bends, near collapse).
NEWTON_LINEAR_ACCEPT = 1.0
NEWTON_TOL = 1e-12
ROUNDOFF_FLOOR = 16 * 2.220446049250313e-16
NEWTON_FAIL_SHRINK = 0.25   # step factor after a failed Newton solve
#: Default slack of the maximum-principle test, in units of atol (FluidStepper and the
#: network stepper): a step whose state leaves the range of its start and boundary
#: values by more is rejected.
MAX_PRINCIPLE_SLACK = 1.0
#: Default rest tolerance, in units of atol: an interval whose state and live boundary
#: values all lie within it of each other is skipped (nothing moves).
REST_TOLERANCE = 1e-3

@njit(cache=True)
def predictor_weights(n_accepted, after_jump, h_last, c):
    """The stage-1 Newton predictor, from the last accepted step (length ``h_last``, s) of
    the same call, at ``c`` = GAMMA h past its end: (mode, l0, l1, l2).

    mode 0 (no step yet): the current pressure p. Mode 1 (one step, the first after a
    boundary jump, which is no smooth history): the line through that step's start p_old
    and end p, p + l2 (p - p_old). Mode 2: the quadratic through its start, its stage-1
    value p1_old (at G h_last) and its end, l0 p_old + l1 p1_old + l2 p, which makes the
    predictor error O(h^3) instead of O(h^2) and saves a Newton iteration in about one
    stage in five on the envs' control loop. (Shared by the kernel and the reference.)
    """
    if n_accepted == 0:
        return 0, 0.0, 0.0, 0.0
    if n_accepted == 1 and after_jump:
        return 1, 0.0, 0.0, c / h_last
    x0 = -h_last            # node of p_old, relative to the end of the last step
    x1 = -B1 * h_last       # node of p1_old (= x0 + GAMMA h_last)
    l0 = (c - x1) * c / ((x0 - x1) * x0)
    l1 = (c - x0) * c / ((x1 - x0) * x1)
    l2 = (c - x0) * (c - x1) / (x0 * x1)
    return 2, l0, l1, l2


# Three-point Gauss-Legendre rule on [0, 1]: exact for the degree-5 polynomial
# K(q)(q + p_atm) of one thin-shell tube, so the Kirchhoff flux is exact there.
GL_X = (0.5 - 0.5 * math.sqrt(0.6), 0.5, 0.5 + 0.5 * math.sqrt(0.6))
GL_W = (5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0)

# Boundary kinds (inlet and outlet)
BC_PRESSURE = 0   # Dirichlet: the boundary face is held at a pressure
BC_VALVE = 1      # through a lumped viscous conductance to a reservoir pressure
BC_SEALED = 2     # no flux

# status codes returned per channel
OK = 0
FAILED_STEP_TOO_SMALL = 1   # the step fell below the time resolution of the interval
FAILED_TOO_MANY_STEPS = 2   # more than max_steps step attempts in one call
FAILED_BELOW_FLOOR = 3      # no step small enough keeps every cell above the floor
IN_PROGRESS = 4             # (kernel) the chunk of steps ran out: call again to go on
NOT_STARTED = -1            # (stepper) set before a call; the kernel's first chunk clears it

# why the last step attempt of a channel was rejected (kept for SolverError messages)
REJ_NONE, REJ_NEWTON, REJ_ERROR, REJ_MAX_PRINCIPLE, REJ_FLOOR = range(5)

#: The last rejection's reason (REJ_*) in words, for a SolverError.
REJECTION_REASONS = {REJ_NEWTON: "Newton did not converge", REJ_ERROR: "the error test kept failing",
                     REJ_MAX_PRINCIPLE: "steps overshot the range of the boundary values",
                     REJ_FLOOR: "steps took a pressure below its floor"}


@dataclass(frozen=True)
class Failure:
    """How a step loop stopped, for its SolverError: the solve's interval ``t0``..``t1`` (s),
    the time it reached (s), its step attempts, the last step it tried (s), the FAILED_*
    ``code``, the last rejection's REJ_* ``reason``, the ``max_steps`` allowed and the lowest
    pressure a rejected step reached (Pa gauge)."""

    t0: float
    t1: float
    t_reached: float
    attempts: int
    h_tried: float
    code: int
    reason: int
    max_steps: int
    worst: float = math.inf

    @classmethod
    def from_resume(cls, rs, code, t0, t1, max_steps) -> "Failure":
        """The failure a resume record (RS_*) of the kernel or the reference holds."""
        return cls(t0, t1, t0 + float(rs[RS_T]), int(rs[RS_ATTEMPTS]), float(rs[RS_H_TRIED]), int(code),
                   int(rs[RS_REASON]), max_steps, float(rs[RS_WORST_FLOOR]))


def solver_error(who: str, failure: Failure, *, floor: str, left: str, helps, drive: str = "") -> SolverError:
    """The one SolverError text of every stepper: ``who`` failed where and why (``floor``
    says what a step must keep above which floor), the numbers that drove it (``drive``),
    what is ``left`` as it was, and what may help (``helps``, a list; a call that ran out of
    steps gets max_steps first)."""
    f = failure
    h_min = ROUNDOFF_FLOOR * (f.t1 - f.t0)
    if f.code == FAILED_TOO_MANY_STEPS:
        why = f"it needed more than max_steps={f.max_steps:,} steps in one call"
        helps = [f"a larger max_steps (now {f.max_steps:,})"] + [h for h in helps if "max_steps" not in h]
    elif f.code == FAILED_BELOW_FLOOR:
        why = f"no step kept {floor} (a step left one at {f.worst:.6g} Pa)"
    else:
        why = (f"the step size fell below the time resolution of the interval ({h_min:.3g} s) "
               f"({REJECTION_REASONS.get(f.reason, 'steps kept failing')})")
    return SolverError(f"{who}: the solve from t={f.t0:g} s to t={f.t1:g} s stopped at t={f.t_reached:.9g} s "
                       f"after {f.attempts:,} step attempts (last step tried {f.h_tried:.3g} s): {why}. "
                       f"{drive + ' ' if drive else ''}{left} What may help: {', '.join(helps)}.")


#: Step attempts (accepted + rejected) one channel may take in one ``advance`` call by
#: default (FluidStepper(max_steps=...)): far above any control step's few to few thousand,
#: and about a minute of work on the largest grids, so that a setting that would take
#: forever (fixed_step=1e-300, an atol of 1e-300 Pa on a stiff channel) fails with a message.
MAX_STEPS_PER_CALL = 1_000_000
#: The compiled kernel returns to Python (where Ctrl-C is seen) after about this many
#: cell-steps per channel, max(CHUNK_MIN_STEPS, CHUNK_CELL_STEPS // cells) step attempts
#: (~0.05-0.2 s of work), and goes on where it stopped: the same numbers, bit for bit.
CHUNK_CELL_STEPS = 1 << 21
CHUNK_MIN_STEPS = 64

# columns of the per-channel resume record of a call in progress (kernel and reference)
(RS_PHASE, RS_T, RS_H, RS_H_OLD, RS_N_ACC, RS_MEMO0, RS_MEMO1, RS_FIRST, RS_JUMP, RS_ATOL,
 RS_ATTEMPTS, RS_REASON, RS_H_TRIED, RS_WORST_FLOOR) = range(14)
N_RESUME = 14

# columns of the per-channel integrator memory kept between calls (FluidStepper._state)
(ST_H_LAST, ST_INFLOW, ST_OVERSHOOT, ST_JUMP_CONST, ST_LAST_INLET, ST_LAST_KIND,
 ST_INFLOW_LO) = range(7)
N_STATE = 7

#: A saved state (FluidStepper, the network steppers) is refused when its time is past
#: MAX_STATE_TIME_S (s), when its carried gas differs from the gas its pressures hold by
#: more than STATE_GAS_TOL of it (Newton's tolerance is below rtol of it), or when gas -
#: gas at the start - inflow exceeds STATE_BALANCE_TOL of the gas (those sums are exact to
#: round-off): such a state was changed by hand.
MAX_STATE_TIME_S = 1e9
STATE_GAS_TOL = 1e-3
STATE_BALANCE_TOL = 1e-9
#: A cell's compensation term (the low part of its double-double gas) is round-off: at most
#: this share of the cell's gas, or, for a cell that holds next to none (a shut zero-volume
#: node keeps ~1e-28 Pa m^3), of 1e-12 of the whole gas.
STATE_COMPENSATION_TOL = 1e-6


def compensation_is_round_off(gas, lo) -> bool:
    """Whether every compensation term ``lo`` is round-off of its cell's ``gas`` (Pa m^3)
    by :data:`STATE_COMPENSATION_TOL`."""
    scale = [max(abs(g), 1e-12 * math.fsum(abs(v) for v in gas)) for g in gas]
    return all(abs(d) <= STATE_COMPENSATION_TOL * s for d, s in zip(lo, scale))

# work counters, columns of the counters array
N_STEPS, N_REJECTED, N_NEWTON, N_JACOBIANS, N_FLUXES = range(5)
COUNTER_NAMES = ("steps", "rejected_steps", "newton_iterations", "jacobians", "flux_evaluations")

# NOTE for developers: numba caches the compiled kernel (pneugym/fluid/__pycache__) and
# does not notice when a constant or function above (predictor_weights is compiled into it)
# changes. After editing this file, delete that
# cache; tests/fluid/test_stepper.py::test_kernel_agrees_with_reference catches a stale one.


# --- the step controller's decisions, shared by the kernel and the reference ------------
# (compiled; the reference calls them from Python, so both run one definition. The
# reference, pneugym.fluid._reference, explains how they fit together.)

NEWTON_GO_ON, NEWTON_CONVERGED, NEWTON_FAILED = 0, 1, -1


@njit(cache=True)
def newton_tolerances(h_fixed, atol, rtol, p_atm):
    """(tol_abs Pa, tol_rel) of Newton's stopping test: NEWTON_KAPPA of the step's error
    tolerance, or with fixed steps (no error tolerance) NEWTON_TOL of |p| + p_atm."""
    if h_fixed > 0.0:
        return NEWTON_TOL * p_atm, NEWTON_TOL
    return NEWTON_KAPPA * atol, NEWTON_KAPPA * rtol


@njit(cache=True)
def newton_verdict(it, norm, prev):
    """After evaluating the residual of iteration ``it`` (``norm`` in tolerances, ``prev``
    the last one's): converged (at least one correction made), failed (out of iterations,
    or the residual stopped shrinking after two corrections) or go on."""
    if norm <= 1.0 and it > 0:
        return NEWTON_CONVERGED
    if it == NEWTON_MAX_ITER or (it >= 2 and norm >= prev):
        return NEWTON_FAILED
    return NEWTON_GO_ON


@njit(cache=True)
def newton_contraction(it, norm, prev, memo_theta, memo_norm):
    """The contraction expected of the next correction: the one seen so far in this solve,
    or (first correction) the last solve's ``memo_theta``, scaled up by norm / memo_norm
    (the residual it was seen from) when this one is larger, as Newton's quadratic
    convergence says."""
    if it > 0:
        return norm / prev
    return memo_theta * max(1.0, norm / memo_norm)


@njit(cache=True)
def linear_accept(theta, clipped, norm):
    """Take the correction just made without evaluating the fluxes again: the residual it
    leaves at contraction ``theta`` is inside the tolerance (and no iterate was clipped)."""
    return theta > 0.0 and not clipped and theta * norm <= NEWTON_LINEAR_ACCEPT


@njit(cache=True, error_model="numpy", inline="always")
def weighted_error(est, dm, x, atol, rtol):
    """The local error in tolerances, max_i |est_i| (dm_i / max dm) / (atol + rtol |x_i|):
    the error estimate ``est`` (Pa) of each unknown weighed by its share of the gas
    capacity dm/dp (m^3; 0 at a zero-volume node), at the new pressures ``x`` (Pa)."""
    n = x.shape[0]
    cmax = 0.0
    for i in range(n):
        cmax = max(cmax, dm[i])
    err = 0.0
    for i in range(n):
        e = abs(est[i]) * (dm[i] / cmax) / (atol + rtol * abs(x[i]))
        if e > err:
            err = e
    return err


@njit(cache=True)
def accepted_step_factor(err):
    """Factor of the next step after an accepted one with error ``err`` (in tolerances)."""
    if err == 0.0:
        return FAC_MAX
    return min(FAC_MAX, max(FAC_MIN, SAFETY * err ** (-ORDER_EXP)))


@njit(cache=True)
def rejected_step_factor(err):
    """Factor of the retried step after an error test failed with ``err`` > 1 (inf, NaN:
    the smallest)."""
    if err < 1e300:
        return max(FAC_MIN, SAFETY * err ** (-ORDER_EXP))
    return FAC_MIN


@njit(cache=True)
def inlet_jump(live, h_fixed, last_kind, in_kind, last_inlet, in_p0, p_first):
    """Jump of the inlet pressure at the start of a call, Pa: from the last call's end value
    (same inlet kind) or from the first cell's pressure; 0 for a closed inlet or fixed steps."""
    if not live or h_fixed > 0.0:
        return 0.0
    if last_kind == in_kind:
        return abs(in_p0 - last_inlet)
    return abs(in_p0 - p_first)


@njit(cache=True)
def jump_limited_step(h, jump, atol, jump_const):
    """The first step after an inlet jump: at most jump_const sqrt(atol / jump) (the step of
    a second-order error estimate on the transient, constant learned at the last jump)."""
    if jump > atol and jump_const > 0.0:
        return min(h, jump_const * math.sqrt(atol / jump))
    return h


@njit(cache=True)
def jump_constant(h, fac, jump, atol):
    """The constant of :func:`jump_limited_step` learned from the first accepted step ``h``
    after a jump (and its step factor ``fac``, at most 2)."""
    return h * min(fac, 2.0) * math.sqrt(jump / atol)


@njit(cache=True, inline="always", error_model="numpy")
def dd_add(hi, lo, x):
    """(hi + lo) + x as a renormalised double-double (hi, lo), |lo| <= ulp(hi) / 2: Knuth's
    TwoSum twice, exact in strict IEEE arithmetic (this module compiles the accumulation
    without fastmath). hi is then the correctly rounded running sum: a long sum of small
    increments into a large total loses nothing."""
    s = hi + x
    bp = s - hi
    e = (hi - (s - bp)) + (x - bp)
    c = lo + e
    h2 = s + c
    bq = h2 - s
    return h2, (s - (h2 - bq)) + (c - bq)
