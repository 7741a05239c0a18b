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
from numba import from_dtype, njit, types
from numba.extending import typeof_impl

from pneugym.envs import physics as ph
from pneugym.envs import tasks as tk
from pneugym.fluid.geometry import interpolate_rows
from pneugym.mechanics import chain_tip

#: Indices of the scalars in ``PostStepArrays.params``.
DT, LENGTH, P_MAX, LINK_LENGTH, DISTANCE_WEIGHT, GAS_WEIGHT, SENSORS = range(7)


class PostStepArrays(NamedTuple):
    """What :func:`post_step` reads and writes, by name (B channels, N bladders, S
    observation entries): the physics' ``counts`` (work, seen_work), ``channel`` rows
    (:data:`pneugym.envs.physics.CHANNEL_ROWS`), ``bladder_p`` (B, N), ``tip`` (B, 3) and
    probe layout ``probe_cells`` (2, N) int (left, right cell) and ``probe_weight`` (N,);
    the task's ``task_channel`` rows (:data:`pneugym.envs.tasks.CHANNEL_ROWS`) and
    ``target`` (B, 2) m; ``obs`` (B, S) float32, its ``bounds`` (2, S) and ``params`` (7,),
    see the index constants (SENSORS: 0 none, 1 end, 2 all). (Few arrays: a call's cost
    grows with the number of arrays numba has to type.)"""

    counts: np.ndarray
    channel: np.ndarray
    bladder_p: np.ndarray
    tip: np.ndarray
    probe_cells: np.ndarray
    probe_weight: np.ndarray
    task_channel: np.ndarray
    target: np.ndarray
    obs: np.ndarray
    bounds: np.ndarray
    params: np.ndarray


#: dtype and dimensions of each field (all C-contiguous and writable, checked by :func:`bundle`).
FIELDS = {"counts": (np.int64, 3), "channel": (np.float64, 2), "bladder_p": (np.float64, 2),
          "tip": (np.float64, 2), "probe_cells": (np.int64, 2), "probe_weight": (np.float64, 1),
          "task_channel": (np.float64, 2), "target": (np.float64, 2), "obs": (np.float32, 2),
          "bounds": (np.float64, 2), "params": (np.float64, 1)}
_NUMBA_TYPE = types.NamedTuple([types.Array(from_dtype(np.dtype(dtype)), ndim, "C")
                                for dtype, ndim in FIELDS.values()], PostStepArrays)


@typeof_impl.register(PostStepArrays)
def _typeof_post_step_arrays(value, context):
    """The one numba type of every bundle (:func:`bundle` checks that each is of it): numba
    then needn't type its arrays one by one at every call, which costs ~0.15 us each."""
    return _NUMBA_TYPE


def bundle(**arrays) -> PostStepArrays:
    """A :class:`PostStepArrays` of ``arrays`` (the fields by name), after checking each
    has the dtype and dimensions of :data:`FIELDS` and is C-contiguous and writable."""
    for name, (dtype, ndim) in FIELDS.items():
        a = arrays[name]
        if not (a.dtype == dtype and a.ndim == ndim and a.flags.c_contiguous and a.flags.writeable):
            raise AssertionError(f"post-step array {name}: {a.dtype}, {a.ndim}-d, flags "
                                 f"{a.flags} (want {np.dtype(dtype)}, {ndim}-d, C, writable)")
    return PostStepArrays(**arrays)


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
        interpolate_rows(p, a.probe_cells[0], a.probe_cells[1], a.probe_weight, a.bladder_p)
        chain_tip(a.bladder_p, a.channel[ph.COMPLIANCE], a.params[LINK_LENGTH], a.tip)
    length, tip, target = a.params[LENGTH], a.tip, a.target
    distance = a.task_channel[tk.DISTANCE]
    for b in range(tip.shape[0]):
        distance[b] = math.hypot(tip[b, 0] - target[b, 0], tip[b, 1] - target[b, 1]) / length
    a.task_channel[tk.INLET, :] = inlet
    a.task_channel[tk.END, :] = end
    _rewards(a)
    return _observe(a)


@njit(cache=True)
def _account(a, counters, inflow, active):
    """Work and net inflow (Pa m^3) since the last step (the stepper's totals minus those
    seen then) added to the episode's; channels not ``active`` take no inflow and no time."""
    dt, work, seen_work = a.params[DT], a.counts[0], a.counts[1]
    total, last, seen = a.channel[ph.INFLOW], a.channel[ph.LAST_INFLOW], a.channel[ph.SEEN_INFLOW]
    gas, mass_rest, elapsed = a.channel[ph.GAS], a.channel[ph.MASS_REST], a.channel[ph.ELAPSED]
    for b in range(counters.shape[0]):
        for j in range(counters.shape[1]):
            work[b, j] += counters[b, j] - seen_work[b, j]
            seen_work[b, j] = counters[b, j]
        step = inflow[b] - seen[b]
        seen[b] = inflow[b]
        last[b] = step if active[b] else 0.0
        total[b] += last[b]
        gas[b] = mass_rest[b] + total[b]
        if active[b]:
            elapsed[b] += dt


@njit(cache=True)
def _rewards(a):
    """-w_d * distance (in lengths) and -w_g * max(0, step inflow) over the gas that fills
    the actuator from 0 to p_max (mass_full - mass_rest, Pa m^3)."""
    w_d, w_g = a.params[DISTANCE_WEIGHT], a.params[GAS_WEIGHT]
    distance, last = a.task_channel[tk.DISTANCE], a.channel[ph.LAST_INFLOW]
    full, rest = a.channel[ph.MASS_FULL], a.channel[ph.MASS_REST]
    r_dist, r_gas = a.task_channel[tk.REWARD_DISTANCE], a.task_channel[tk.REWARD_GAS]
    for b in range(distance.shape[0]):
        r_dist[b] = -w_d * distance[b]
        r_gas[b] = -w_g * max(last[b], 0.0) / (full[b] - rest[b])


@njit(cache=True)
def _observe(a):
    """Fill ``a.obs`` (B, S) float32, clipped to the bounds; False if an entry is not
    finite. Layout: tip x, y / L, heading (rad), target x, y / L, inlet / p_max, then
    (SENSORS 1) the far end / p_max or (SENSORS 2) every bladder / p_max."""
    length, p_max, sensors = a.params[LENGTH], a.params[P_MAX], int(a.params[SENSORS])
    low, high, out, tip, target = a.bounds[0], a.bounds[1], a.obs, a.tip, a.target
    inlet, end = a.task_channel[tk.INLET], a.task_channel[tk.END]
    vals = np.empty(out.shape[1])
    for b in range(out.shape[0]):
        vals[0] = tip[b, 0] / length
        vals[1] = tip[b, 1] / length
        vals[2] = tip[b, 2]
        vals[3] = target[b, 0] / length
        vals[4] = target[b, 1] / length
        vals[5] = inlet[b] / p_max
        if sensors == 1:
            vals[6] = end[b] / p_max
        elif sensors == 2:
            for j in range(a.bladder_p.shape[1]):
                vals[6 + j] = a.bladder_p[b, j] / p_max
        for j in range(out.shape[1]):
            v = vals[j]
            if not math.isfinite(v):
                return False
            out[b, j] = min(max(v, low[j]), high[j])
    return True
