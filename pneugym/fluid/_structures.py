"""The named parts of the fluid kernel's arguments, built in one place.

:class:`~pneugym.fluid.stepper.FluidStepper` hands :func:`pneugym.fluid._kernel.advance_batch`
four groups of arrays (indexed [b, ...] by channel) and the interval; the kernel takes
each channel's slice of them as the per-channel parts (:class:`Channel`, :class:`Face`,
:class:`Controls`, :class:`Scratch`). They cross the Python -> kernel boundary as plain
tuples in the field order below (numba types a plain tuple in C, a namedtuple in Python:
~3x slower to dispatch), and the kernel names them again with these classes.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

#: The batch's cell laws: widths h (B, m) m; area and resistance coefficients and
#: compliances A, S, R, T (B, m, J) (docs/model.md Eq. 13/16); same (B, m - 1) bool, True
#: where a face joins cells of one law; p_atm, viscosity mu and the cells' floor (B,).
Laws = namedtuple("Laws", "h A S R T same pa mu floor")
#: The batch's boundaries: inlet kind (B,) int, inlet pressure at t0 and at t1 (B,) Pa
#: gauge (a linear ramp between), valve conductance (B,) m^3 (0: no valve), far-end kind
#: (B,) int and pressure (B,) Pa gauge.
Boundaries = namedtuple("Boundaries", "in_kind in_p0 in_p1 g_in out_kind p_out")
#: The step controller's settings: rtol, atol (B,) (atol <= 0: automatic), fixed step s
#: (0: adaptive), max-principle slack, rest tolerance, step attempts per call and per chunk.
Settings = namedtuple("Settings", "rtol atol h_fixed mp_slack rest_tol max_steps chunk")
#: What the kernel keeps: the integrator memory between calls state (B, N_STATE) (columns
#: scheme.ST_*), work counters (B, 5), per-channel status (B,), buf (6, B, m) (gas low parts,
#: predictor history, the saved state: _kernel.save_state), aux (B, N_RESUME + N_STATE)
#: (resume records, columns scheme.RS_*, and the saved memory).
Memory = namedtuple("Memory", "state counters status buf aux")

#: One channel's laws (rows of :class:`Laws`, without the floor).
Channel = namedtuple("Channel", "h A S R T same pa mu")
#: One channel's boundary values at one stage: inlet kind, pressure and conductance,
#: far-end kind and pressure.
Face = namedtuple("Face", "in_kind p_in g_in out_kind p_out")
#: One channel's step-controller settings (scalars of :class:`Settings`).
Controls = namedtuple("Controls", "rtol atol h_fixed mp_slack rest_tol max_steps chunk")
#: One channel's work arrays (m,): the stage fluxes, face derivatives (dfa, dfb), gross
#: face flux, one-tube integrand, cell gas and capacity, stage right side and pressures,
#: the Newton matrix (lo, di, up), its right side and solution, Thomas scratch (cp, dq), the
#: error estimate: the rows of one (N_SCRATCH, m) array the kernel allocates per channel
#: and call (one allocation; kept per stepper it would cost 150 bytes a cell).
Scratch = namedtuple("Scratch", "f_1 f_2 dfa dfb gross gc mval dm psi p_1 p_2 lo di up rhs dx cp dq est")
N_SCRATCH = len(Scratch._fields)


def build_laws(grids, p_atm, mu, floor) -> Laws:
    """The :class:`Laws` of a batch of thin-shell grids (coefficients padded to the most
    tubes J of any grid), contiguous float64 (bool for ``same``)."""
    J = max(g.laws.area_coef.shape[1] for g in grids)

    def stack(name):
        return np.stack([np.pad(getattr(g.laws, name), ((0, 0), (0, J - getattr(g.laws, name).shape[1])))
                         for g in grids])

    same = np.stack([g.same_law if g.n_cells > 1 else np.ones(1, bool) for g in grids])
    return Laws(np.stack([g.widths for g in grids]).astype(float), stack("area_coef"), stack("area_comp"),
                stack("res_coef"), stack("res_comp"), same, p_atm, mu, floor)


def new_memory(batch: int, cells: int) -> Memory:
    """Zeroed kernel memory of a batch (the last inlet kind -1: none yet)."""
    from pneugym.fluid import scheme as sc

    state = np.zeros((batch, sc.N_STATE))
    state[:, sc.ST_LAST_KIND] = -1.0
    return Memory(state, np.zeros((batch, len(sc.COUNTER_NAMES)), dtype=np.int64),
                  np.zeros(batch, dtype=np.int64), np.zeros((6, batch, cells)),
                  np.zeros((batch, sc.N_RESUME + sc.N_STATE)))
