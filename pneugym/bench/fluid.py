"""``pneugym bench fluid``: wall time against error for the fluid stepper and its scipy peer.

What is measured (every timing is the best of ``repeats`` runs of the solve alone; set-up,
numba compilation and probing are outside the timer):

* **Single runs** of 5 s from rest, outputs at :data:`OUTPUT_TIMES`, on five problems:
  the paper's Fig. 4 actuator (inlet stepped to 1 bar gauge at t = 0, far end sealed) with
  10 and 30 bladders, resolved (Eq. 11/17) and long-wave (Eq. 20-23); and a *smooth*
  problem, the long-wave 10-bladder channel (a uniform tube with the averaged laws) with the
  inlet ramped linearly from 0 to 1 bar over the first second and then held (no jump, so
  the solution is smooth in space and time and the schemes show their nominal orders).
  The stepper runs over a range of rtol on several grids; scipy's ``solve_ivp`` (BDF,
  Radau, LSODA; atol = rtol * p_in; outputs by ``t_eval``) over a range of rtol on the
  default grid of each problem, on the same discretisation (:mod:`pneugym.bench._peer`).
* **Errors**: max over output times and bladders of |p - p_ref| / p_in. *Temporal*: against
  the stepper at rtol :attr:`Size.ref_rtol_temporal` on the same grid, itself checked against
  scipy Radau at rtol :attr:`Size.radau_rtol` (difference reported). *Total*: against the
  stepper (rtol :attr:`Size.ref_rtol_total`) on the finest of three grids refined by 2; the
  error of that reference is estimated by Richardson, |p_f - p_m| / (2^q - 1), with the order
  q observed on the three grids.
* **Control loop**: 200 control steps of 25 ms (5 s) on the default Fig. 4 grid, the inlet
  pressure drawn uniformly in [0, 1 bar] (seeded) and held over each step; the stepper with
  one ``advance`` per step against one ``solve_ivp`` restart per step; error at the 200
  step ends against the stepper at rtol ``ref_rtol_temporal`` on the same sequence.
* **Cost against cells** at rtol 1e-4: wall seconds per simulated second as the resolved
  grid (cells per connecting channel) and the long-wave grid are refined; log-log slopes.
* **Network** (:mod:`~pneugym.bench.fluid_network`): the benchmark network
  (models/network_manifold.toml) per 50 ms control step with its 3/2 valve switching,
  against three independent channels of its actuators, interleaved; cost against cells
  and against the number of actuators.

Headlines (``results["headline"]``): ``speedup_vs_scipy_at_1e-4`` = best scipy variant's wall
time / the stepper's, each at the *cheapest measured point* with temporal error <= 1e-4 p_in
(log-log interpolated figures are given beside them), on the Fig. 4 default grid (N = 10,
resolved); the same for the control loop; and the cost slope.

The work is split in layers: :mod:`~pneugym.bench.fluid_problems` (what is measured),
:mod:`~pneugym.bench.fluid_measure` (the timed runs), :mod:`~pneugym.bench.fluid_analysis`
(costs, speedups, headlines) and :mod:`~pneugym.bench.fluid_report` (plot, summary, tables);
this module is what ``pneugym bench fluid`` calls.
"""

from __future__ import annotations

from pneugym.bench.fluid_analysis import stepper_work_split
from pneugym.bench.fluid_measure import measure
from pneugym.bench.fluid_problems import (
                                          ALL_VARIANTS,
                                          CONTROL_DT,
                                          ERROR_TARGET,
                                          OUTPUT_TIMES,
                                          P_IN,
                                          SIZES,
                                          TARGETS,
                                          Problem,
                                          Size,
)
from pneugym.bench.fluid_report import markdown, plot, summary

__all__ = ["ALL_VARIANTS", "CONTROL_DT", "ERROR_TARGET", "OUTPUT_TIMES", "P_IN", "SIZES", "TARGETS",
           "Problem", "Size", "markdown", "measure", "plot", "stepper_work_split", "summary"]
