"""The time-integration scheme shared by the compiled kernel and the numpy reference.

TR-BDF2 (Bank et al. 1985; the method of MATLAB's ``ode23tb``), applied to the mass form
dm/dt = f(p) of the finite-volume equations, m = (p + p_atm) a(p) h:

    stage 1 (trapezoidal, t -> t + GAMMA h):  m(p_g) - D h f(p_g) = m_n + D h f_n
    stage 2 (BDF2 on t, t + GAMMA h, t + h):  m(p_1) - D h f(p_1) = C1 m(p_g) - C0 m_n

with GAMMA = 2 - sqrt(2), so both stages share the coefficient D = GAMMA/2. The method is
second order and L-stable, and because every stage updates the mass m with fluxes that
telescope between cells, the channel mass changes by exactly the boundary fluxes: the
cumulative inflow is integrated with the same weights, so mass minus inflow is constant
to round-off (given converged Newton iterations).

The local error estimate is ERR_CONST * h * (f_n/GAMMA - f_g/(GAMMA(1-GAMMA)) + f_1/(1-GAMMA)),
a divided-difference estimate of C h^3 m''' with C = (-3 GAMMA^2 + 4 GAMMA - 2)/(12 (2 - GAMMA)),
mapped to pressure through the stage-2 Newton matrix (Shampine's filtering for stiff
problems). Steps grow or shrink by SAFETY * err^(-1/3), within [FAC_MIN, FAC_MAX].
"""

import math

GAMMA = 2.0 - math.sqrt(2.0)
D = GAMMA / 2.0
C1 = 1.0 / (GAMMA * (2.0 - GAMMA))
C0 = (1.0 - GAMMA) ** 2 / (GAMMA * (2.0 - GAMMA))
LTE_CONST = (-3.0 * GAMMA**2 + 4.0 * GAMMA - 2.0) / (12.0 * (2.0 - GAMMA))
ERR_CONST = 2.0 * LTE_CONST
ERR_W0 = 1.0 / GAMMA
ERR_W1 = -1.0 / (GAMMA * (1.0 - GAMMA))
ERR_W2 = 1.0 / (1.0 - GAMMA)

SAFETY = 0.9
FAC_MIN = 0.2
FAC_MAX = 5.0
ORDER_EXP = 1.0 / 3.0

NEWTON_MAX_ITER = 10
NEWTON_TOL = 1e-12          # converged when the predicted update error < this * (p + p_atm)
NEWTON_FAIL_SHRINK = 0.25   # step factor after a failed Newton solve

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
FAILED_STEP_TOO_SMALL = 1

# work counters, columns of the counters array
N_STEPS, N_REJECTED, N_NEWTON, N_JACOBIANS, N_FLUXES = range(5)
COUNTER_NAMES = ("steps", "rejected_steps", "newton_iterations", "jacobians", "flux_evaluations")

# NOTE for developers: numba caches the compiled kernel (pneugym/fluid/__pycache__) and
# does not notice when a constant above changes. After editing this file, delete that
# cache; tests/fluid/test_kernel_vs_reference.py catches a stale one.
