"""The one compiled call after each control period: accounting, read-out, rewards, observation.

:func:`post_step` takes the arrays of a :class:`~pneugym.envs.physics.PneuPhysics` and of
its task bundled once, at reset, in a :class:`PostStepArrays` (a named tuple: inside the
kernel every array is reached by its name, so two of them cannot be swapped silently), and
the stepper's live outputs, which the stepper may replace between calls. Bundling them
made the four compiled helpers of a step, each with 6-11 positional arrays, one call.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from pneugym.fluid.geometry import interpolate_rows
from pneugym.mechanics import chain_tip

#: Indices of the scalars in ``PostStepArrays.params``.
DT, LENGTH, P_MAX, LINK_LENGTH, DISTANCE_WEIGHT, GAS_WEIGHT, SENSORS = range(7)


class PostStepArrays(NamedTuple):
    """What :func:`post_step` reads and writes, by name (B channels, N bladders, S
    observation entries). Physics: ``work``, ``seen_work`` (B, counters) int64,
    ``inflow``, ``last_inflow``, ``seen_inflow``, ``gas``, ``mass_rest``, ``mass_full``,
    ``elapsed``, ``compliance`` (B,), ``bladder_p`` (B, N), ``tip`` (B, 3), the probe
    layout ``probe_left``, ``probe_right`` (N,) int, ``probe_weight`` (N,). Task:
    ``target`` (B, 2) m, ``distance`` (B,) lengths, ``inlet``, ``end`` (B,) Pa,
    ``reward_distance``, ``reward_gas`` (B,), ``obs`` (B, S) float32, ``bounds`` (2, S).
    ``params`` (7,): see the index constants (SENSORS: 0 none, 1 end, 2 all)."""

    work: np.ndarray
    seen_work: np.ndarray
    inflow: np.ndarray
    last_inflow: np.ndarray
    seen_inflow: np.ndarray
    gas: np.ndarray
    mass_rest: np.ndarray
    mass_full: np.ndarray
    elapsed: np.ndarray
    compliance: np.ndarray
    bladder_p: np.ndarray
    tip: np.ndarray
    probe_left: np.ndarray
    probe_right: np.ndarray
    probe_weight: np.ndarray
    target: np.ndarray
    distance: np.ndarray
    inlet: np.ndarray
    end: np.ndarray
    reward_distance: np.ndarray
    reward_gas: np.ndarray
    obs: np.ndarray
    bounds: np.ndarray
    params: np.ndarray


@njit(cache=True)
def post_step(a, p, counters, inflow, inlet, end, active, account, readout):
    """After a control period (``account``) or a reset (not): the solver work and net
    inflow of each ``active`` channel, then (``readout``: every channel kinematic) the
    bladder pressures and tip poses from the cell pressures ``p`` (B, cells), then
    distances, sensors (``inlet``, ``end``, Pa), reward terms and the observation.
    Returns False if an observation entry is not finite."""
    if account:
        _account(a, counters, inflow, active)
    if readout:
        interpolate_rows(p, a.probe_left, a.probe_right, a.probe_weight, a.bladder_p)
        chain_tip(a.bladder_p, a.compliance, a.params[LINK_LENGTH], a.tip)
    length = a.params[LENGTH]
    for b in range(a.tip.shape[0]):
        a.distance[b] = math.hypot(a.tip[b, 0] - a.target[b, 0], a.tip[b, 1] - a.target[b, 1]) / length
        a.inlet[b] = inlet[b]
        a.end[b] = end[b]
    _rewards(a)
    return _observe(a)


@njit(cache=True)
def _account(a, counters, inflow, active):
    """Work and net inflow (Pa m^3) since the last step (the stepper's totals minus those
    seen then) added to the episode's; channels not ``active`` take no inflow and no time."""
    dt = a.params[DT]
    for b in range(counters.shape[0]):
        for j in range(counters.shape[1]):
            a.work[b, j] += counters[b, j] - a.seen_work[b, j]
            a.seen_work[b, j] = counters[b, j]
        step = inflow[b] - a.seen_inflow[b]
        a.seen_inflow[b] = inflow[b]
        a.last_inflow[b] = step if active[b] else 0.0
        a.inflow[b] += a.last_inflow[b]
        a.gas[b] = a.mass_rest[b] + a.inflow[b]
        if active[b]:
            a.elapsed[b] += dt


@njit(cache=True)
def _rewards(a):
    """-w_d * distance (in lengths) and -w_g * max(0, step inflow) over the gas that fills
    the actuator from 0 to p_max (mass_full - mass_rest, Pa m^3)."""
    w_d, w_g = a.params[DISTANCE_WEIGHT], a.params[GAS_WEIGHT]
    for b in range(a.distance.shape[0]):
        a.reward_distance[b] = -w_d * a.distance[b]
        a.reward_gas[b] = -w_g * max(a.last_inflow[b], 0.0) / (a.mass_full[b] - a.mass_rest[b])


@njit(cache=True)
def _observe(a):
    """Fill ``a.obs`` (B, S) float32, clipped to the bounds; False if an entry is not
    finite. Layout: tip x, y / L, heading (rad), target x, y / L, inlet / p_max, then
    (SENSORS 1) the far end / p_max or (SENSORS 2) every bladder / p_max."""
    length, p_max, sensors = a.params[LENGTH], a.params[P_MAX], int(a.params[SENSORS])
    low, high, out = a.bounds[0], a.bounds[1], a.obs
    vals = np.empty(out.shape[1])
    for b in range(out.shape[0]):
        vals[0] = a.tip[b, 0] / length
        vals[1] = a.tip[b, 1] / length
        vals[2] = a.tip[b, 2]
        vals[3] = a.target[b, 0] / length
        vals[4] = a.target[b, 1] / length
        vals[5] = a.inlet[b] / p_max
        if sensors == 1:
            vals[6] = a.end[b] / p_max
        elif sensors == 2:
            for j in range(a.bladder_p.shape[1]):
                vals[6 + j] = a.bladder_p[b, j] / p_max
        for j in range(out.shape[1]):
            v = vals[j]
            if not math.isfinite(v):
                return False
            out[b, j] = min(max(v, low[j]), high[j])
    return True
