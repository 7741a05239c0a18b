"""The public fluid stepper: B independent channels advanced together.

:class:`FluidStepper` holds the state of a batch of channels (the gas in every cell and
the gauge pressure that holds it, the cumulative inflow, work counters) and advances it
over requested intervals with the adaptive, L-stable, conservative SDIRK2 scheme of
:mod:`pneugym.fluid.scheme`.
Each channel may have its own geometry, gas, boundary conditions and tolerance; all
channels of one stepper share the cell count and the time. The compiled kernel
(``backend="numba"``) and the numpy reference (``backend="reference"``) run the same
scheme.

Boundary conditions, per channel, switchable between any two calls to :meth:`advance`:

* inlet ``"pressure"``: the inlet face is held at a gauge pressure (it may ramp linearly
  within one call: ``advance(dt, inlet_pressure_end=...)``);
* inlet ``"valve"``: the inlet connects through a lumped viscous conductance G (m^3;
  flux = G ((p_r + p_atm)^2 - (p_0 + p_atm)^2) / (2 mu)) to a reservoir at gauge pressure
  p_r -- a supply, or 0 for atmosphere;
* inlet ``"sealed"``: no flux (a closed valve);
* far end ``"sealed"`` (default) or ``"pressure"``.

Every boundary pressure must be above -p_atm (absolute pressure positive) and above the
thin-shell collapse pressure -E w / r of every tube (docs/model.md C9); the scheme's
discrete maximum principle then keeps every cell above both. Every boundary and initial
pressure must also be at most :data:`~pneugym.fluid.laws.MAX_GAUGE_PRESSURE_PA` (10 kbar),
which keeps the gas content and the permeabilities finite. The accepted range of every
input is listed in docs/inputs.md.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numba import njit

from pneugym.errors import (
    ParameterError,
    SolverError,
    check_array,
    check_choice,
    check_counts,
    check_finite,
    check_positive,
    check_range,
    show,
)
from pneugym.fluid import scheme as sc
from pneugym.fluid._kernel import (
    advance_batch,
    advance_batch_parallel,
    all_at_rest,
    end_pressures,
    rest_mask,
    restore_state,
    save_state,
    settle,
)
from pneugym.fluid._structures import build_laws, new_memory
from pneugym.fluid.geometry import Grid
from pneugym.fluid.laws import MAX_GAUGE_PRESSURE_PA, CellLaws

INLET_KINDS = {"pressure": sc.BC_PRESSURE, "valve": sc.BC_VALVE, "sealed": sc.BC_SEALED}
OUTLET_KINDS = {"pressure": sc.BC_PRESSURE, "sealed": sc.BC_SEALED}
BACKENDS = ("auto", "numba", "reference")

#: A given atol must lie in [ATOL_MIN_REL, ATOL_MAX_REL] times each channel's p_atm
#: (docs/solver-limits.md): above, the tolerance is as large as the pressures a channel
#: can hold below ambient and the solution means nothing; below, it is under the
#: round-off of the absolute pressure.
ATOL_MIN_REL = 1e-12
ATOL_MAX_REL = 1e-2

#: Default valve conductance, m^3: a short, wide restriction (about the conductance of a
#: 1 mm long tube of 0.3 mm radius), so the valve is fast next to the actuator channels.
DEFAULT_VALVE_CONDUCTANCE = float(np.pi / 8 * (0.3e-3) ** 4 / 1e-3)

#: Number types the per-call checks take as they are (no bool: ``type(True)`` is bool);
#: anything else goes through the check_* helpers, which refuse strings, bools, complex.
_PLAIN_REALS = (float, int, np.float64)

#: Most cells of one batch (channels x cells): the state and the laws of 10^7 cells take
#: about a gigabyte, so a larger batch is refused before anything is allocated.
MAX_BATCH_CELLS = 10_000_000

#: Accepted ranges of the Gas fields (SI): every gas and ambient a pneumatic actuator
#: meets, with room; within them R T >= 1 J/kg, so mass in kg stays finite.
VISCOSITY_RANGE = (1e-7, 1.0)                 # Pa s (gases are 1e-6 .. 1e-4)
P_ATM_RANGE = (1.0, 1e10)                     # Pa absolute
GAS_CONSTANT_RANGE = (1.0, 1e5)               # J/(kg K) (hydrogen: 4124)
TEMPERATURE_RANGE = (1.0, 1e4)                # K


@dataclass(frozen=True)
class Gas:
    """Gas and ambient properties (SI). ``specific_gas_constant * temperature`` converts
    pneugym's mass unit, (p + p_atm) * volume in Pa m^3, to kg."""

    viscosity: float = 18.5e-6
    p_atm: float = 1e5
    specific_gas_constant: float = 287.05
    temperature: float = 293.15

    def __post_init__(self):
        for name, (low, high), unit in (("viscosity", VISCOSITY_RANGE, "Pa s"),
                                        ("p_atm", P_ATM_RANGE, "Pa (absolute)"),
                                        ("specific_gas_constant", GAS_CONSTANT_RANGE, "J/(kg K)"),
                                        ("temperature", TEMPERATURE_RANGE, "K")):
            object.__setattr__(self, name, check_range(name, getattr(self, name), low, high, unit=unit,
                                                       scalar=True))

    @property
    def rt(self) -> float:
        """R * T, J/kg: mass in kg = (p + p_atm) * volume / (R T)."""
        return self.specific_gas_constant * self.temperature


def _per_channel(name, value, batch):
    """``value`` as (batch,) finite floats (a number is repeated); ParameterError naming
    ``name`` for strings, bools, complex numbers, non-finite values or another shape."""
    arr = check_finite(name, value)
    if np.ndim(arr) == 0:
        return np.full(batch, arr)
    if arr.shape != (batch,):
        raise ParameterError(f"{name} must be a scalar or have shape ({batch},), got shape {arr.shape}")
    return arr


def _instances(name, value, cls) -> list:
    """``value`` (one ``cls`` or a non-empty sequence of them) as a list; ParameterError
    naming ``name`` otherwise."""
    if isinstance(value, cls):
        return [value]
    try:
        items = list(value)
    except TypeError:
        items = None
    if not items or not all(isinstance(v, cls) for v in items):
        raise ParameterError(f"{name} must be a {cls.__name__} or a non-empty sequence of them, "
                             f"got {show(value)}")
    return items


@njit(cache=True)
def _all_within(values, low, high):
    """True when every value (1-D) is > low and <= high (False for NaN)."""
    for v in values:
        if not (v > low and v <= high):
            return False
    return True


def _check_conductance(value, n) -> np.ndarray:
    """Valve conductance(s), m^3, as (n,) floats; ParameterError unless finite and >= 0."""
    g = _per_channel("valve conductance", value, n)
    if not ((g >= 0) & (g < np.inf)).all():  # False for NaN too
        raise ParameterError(f"valve conductance must be finite and >= 0 m^3, got {value}")
    return g


class FluidStepper:
    """Advance B channels of the lubrication model (Eq. 11/17 or long-wave Eq. 20).

    Parameters
    ----------
    grids : Grid or sequence of B Grids (same cell count)
    gas : Gas or sequence of B Gas
    rtol : relative tolerance of the local error per step (default 1e-4)
    atol : absolute tolerance, Pa; default ``rtol`` times the pressure scale of each
        interval (largest |p| in the channel and at its boundaries, at least 1 Pa)
    backend : "auto" (numba when the laws allow), "numba" or "reference"
    fixed_step : if given (s), take steps of this size with no error control (for
        convergence studies); the last step of each interval is shortened to land on it
    initial_pressure : gauge pressure at rest, Pa (scalar, (B,) or (B, cells))
    parallel : spread the channels over the machine's cores (numba threads); default False.
        Serial by default because the threaded loop stalls when another process holds a
        core (measured up to 20x slower, for at most ~1.2x on an idle machine: see
        docs/threads.md). Channels are independent, so the results are the same bit for bit.
    max_steps : step attempts (accepted + rejected) one channel may take in one
        :meth:`advance` call (default :data:`~pneugym.fluid.scheme.MAX_STEPS_PER_CALL`,
        10^6); past it the call raises SolverError (and with ``fixed_step``, a call whose
        interval needs more steps is refused up front with a ParameterError). Long calls
        return to Python between chunks of steps, so Ctrl-C interrupts them; the stepper
        is then left as it was before the call. See docs/solver-limits.md.
    """

    def __init__(self, grids: Grid | Sequence[Grid], gas: Gas | Sequence[Gas] = Gas(), *,
                 rtol: float = 1e-4, atol: float | None = None, backend: str = "auto",
                 fixed_step: float | None = None, initial_pressure=0.0,
                 max_principle_slack: float = sc.MAX_PRINCIPLE_SLACK, rest_tolerance: float = sc.REST_TOLERANCE,
                 parallel: bool = False,
                 max_steps: int = sc.MAX_STEPS_PER_CALL):
        grids = _instances("grids", grids, Grid)
        m = {g.n_cells for g in grids}
        if len(m) != 1:
            raise ParameterError(f"all channels of a batch need one cell count, got {sorted(m)}")
        self.grids = grids
        self.batch_size = b = len(grids)
        self.n_cells = grids[0].n_cells
        if b * self.n_cells > MAX_BATCH_CELLS:
            raise ParameterError(f"a batch must hold at most MAX_BATCH_CELLS = {MAX_BATCH_CELLS:,} cells, "
                                 f"got {b:,} channels x {self.n_cells:,} cells")
        gases = [gas] * b if isinstance(gas, Gas) else _instances("gas", gas, Gas)
        if len(gases) != b:
            raise ParameterError(f"gas must be one Gas or {b} of them, got {len(gases)}")
        self.gases = gases
        self.rtol = _per_channel("rtol", check_range("rtol", rtol, 1e-12, 1.0, low_open=False), b)
        self.atol = None if atol is None else _per_channel("atol", check_positive("atol", atol, "Pa"), b)
        self.fixed_step = 0.0 if fixed_step is None else check_positive("fixed_step", fixed_step, "s",
                                                                        scalar=True)
        self.max_principle_slack = check_positive("max_principle_slack", max_principle_slack, scalar=True)
        self.rest_tolerance = check_range("rest_tolerance", rest_tolerance, 0.0, 1.0, scalar=True)
        check_choice("backend", backend, BACKENDS)
        all_cell = all(isinstance(g.laws, CellLaws) for g in grids)
        if backend == "auto":
            backend = "numba" if all_cell else "reference"
        if backend == "numba" and not all_cell:
            raise ParameterError("backend 'numba' needs thin-shell CellLaws; use backend='reference' for user laws")
        self.backend = backend
        if not isinstance(parallel, (bool, np.bool_)):
            raise ParameterError(f"parallel must be True or False, got {parallel!r}")
        self.parallel = bool(parallel)

        self.p_atm = np.array([g.p_atm for g in gases])
        self.mu = np.array([g.viscosity for g in gases])
        self.collapse = np.array([g.laws.collapse_limit() for g in grids])
        # boundary pressures must exceed this (a 1e-9 relative margin keeps round-off in
        # -E w / r from letting the exact limit through)
        self.p_floor = np.maximum(-self.p_atm, self.collapse) * (1.0 - 1e-9)
        self._floor_max = float(self.p_floor.max())
        if backend == "numba":  # the kernel's laws (_structures.Laws, the floor set below)
            laws = build_laws(grids, self.p_atm, self.mu, None)
            self._h, self._A, self._S, self._R, self._T, self._same = laws[:6]

        p0 = np.asarray(check_finite("initial_pressure", initial_pressure))
        if p0.ndim == 1 and p0.size == b:
            p0 = p0[:, None]                      # one uniform pressure per channel
        elif p0.ndim == 1 and b == 1 and p0.size == self.n_cells:
            p0 = p0[None, :]                      # one channel's cell pressures
        if p0.ndim > 2 or not all(s in (1, t) for s, t in zip(p0.shape[::-1], (self.n_cells, b))):
            raise ParameterError(f"initial_pressure must be a scalar, shape ({b},) or ({b}, {self.n_cells}), "
                                 f"got {p0.shape}")
        p0 = np.broadcast_to(p0, (b, self.n_cells))
        self._check_pressure("initial_pressure", p0)
        self._p = np.array(p0, dtype=float)
        # the conserved state: gas per cell, Pa m^3 (p solves m(p) = _cell_gas, see _kernel)
        self._cell_gas = np.stack([g.cell_gas(self._p[k], self.p_atm[k]) for k, g in enumerate(grids)])
        self.t = 0.0
        # the kernel's memory (_structures.Memory): per-channel integrator memory (columns
        # scheme.ST_*: h_last, inflow, worst max-principle excursion, jump step constant,
        # last inlet pressure and kind, inflow low part), work counters, status, the low
        # parts of the cell gas (compensated sums) with the kernel's history and saved
        # state (_kernel.save_state), and the resume records (scheme.RS_*)
        memory = new_memory(b, self.n_cells)
        self._state, self.counters, self._status, self._buf, self._aux = memory
        self.in_kind = np.full(b, sc.BC_PRESSURE, dtype=np.int64)
        self.in_p = np.zeros(b)
        self.out_kind = np.full(b, sc.BC_SEALED, dtype=np.int64)
        self.out_p = np.zeros(b)
        self._cell_lo = self._buf[0]
        self._mass0 = np.array([math.fsum(row) for row in self._cell_gas])
        self._rest_out = np.zeros(b, dtype=np.bool_)
        self._auto_atol = np.zeros(b)
        self._g_kernel = np.zeros(b)  # valve conductance (m^3) as the kernel reads it (0 = none)
        self._init_limits(atol, max_steps)

    def _init_limits(self, atol, max_steps) -> None:
        """Step bounds, the atol range, the cells' floor and the kernel's scratch."""
        from pneugym.errors import check_int

        m = self.n_cells
        self.max_steps = check_int("max_steps", max_steps, 1, 10**12)
        if self.atol is not None:
            lo, hi = ATOL_MIN_REL * self.p_atm, ATOL_MAX_REL * self.p_atm
            bad = ~((self.atol >= lo) & (self.atol <= hi))
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise ParameterError(
                    f"atol must be in [{lo[k]:g}, {hi[k]:g}] Pa ({ATOL_MIN_REL:g} to "
                    f"{ATOL_MAX_REL:g} of p_atm = {self.p_atm[k]:g} Pa), got {atol!r}; leave "
                    f"atol=None for rtol times the pressure scale of each interval")
        # no accepted step leaves a cell at or below this (Pa gauge): -p_atm, or the
        # collapse pressure of the softest tube (the boundary values stay above p_floor)
        self.cell_floor = np.maximum(-self.p_atm, self.collapse)
        # step attempts per channel between returns to Python (Ctrl-C): ~2e6 cell-steps
        self._chunk = max(sc.CHUNK_MIN_STEPS, sc.CHUNK_CELL_STEPS // m)
        self._resume = self._aux[:, :sc.N_RESUME]  # resume records of a call in progress

    def copy(self) -> "FluidStepper":
        """An independent copy that advances exactly as this stepper would, bit for bit.

        Its arrays are its own (grids and gases are immutable and shared), and the views
        into them (the compensated gas terms, the resume records) point into its own."""
        out = copy.copy(self)
        for name, value in vars(self).items():
            if isinstance(value, np.ndarray):
                setattr(out, name, value.copy())
        out._cell_lo = out._buf[0]
        out._resume = out._aux[:, :sc.N_RESUME]
        return out

    def __deepcopy__(self, memo) -> "FluidStepper":
        return self.copy()

    @property
    def inflow(self) -> np.ndarray:
        """Cumulative net inflow of gas through the boundaries of each channel since it was
        made, Pa m^3 (shape (B,); a read-only view of the integrator's record). The record is
        a compensated (double-double) sum; this is its correctly rounded value."""
        view = self._state[:, sc.ST_INFLOW]
        view.flags.writeable = False
        return view

    @property
    def p(self) -> np.ndarray:
        """Gauge pressure of every cell, Pa, shape (B, cells) (a read-only view: the state
        advances only through :meth:`advance`)."""
        view = self._p.view()
        view.flags.writeable = False
        return view

    # --- boundary conditions ---------------------------------------------------------
    def _check_pressure(self, name, p, idx=slice(None)):
        """Raise unless the pressures ``p`` (Pa gauge floats; one per channel of ``idx``, or
        one per cell of each) are finite, at most MAX_GAUGE_PRESSURE_PA and above each
        channel's floor: -p_atm (absolute pressure positive) and the thin-shell collapse
        pressure -E w / r (docs/model.md C9)."""
        if _all_within(p.ravel(), self._floor_max, MAX_GAUGE_PRESSURE_PA):
            return  # within every channel's range (compiled: the hot paths)
        if not np.all(np.isfinite(p)):
            raise ParameterError(f"{name} must be finite, got {show(p)}")
        if np.any(p > MAX_GAUGE_PRESSURE_PA):
            raise ParameterError(f"{name} must be <= MAX_GAUGE_PRESSURE_PA = {MAX_GAUGE_PRESSURE_PA:g} Pa "
                                 f"gauge, got {float(np.max(p)):g}")
        floor = self.p_floor[idx]
        floor = np.broadcast_to(floor.reshape(floor.shape + (1,) * (p.ndim - 1)), p.shape)
        bad = ~(p > floor)
        if np.any(bad):
            raise ParameterError(
                f"{name} must be > {float(np.max(floor[bad])):g} Pa gauge (absolute pressure "
                f"positive and above the thin-shell collapse pressure -E w / r, docs/model.md C9), "
                f"got {float(np.min(p[bad])):g}")

    def _channels(self, channels):
        """Channel selection (None, indices or a boolean mask) as an index array."""
        if channels is None:
            return np.arange(self.batch_size)
        if isinstance(channels, (bool, np.bool_, str)):
            raise ParameterError(f"channels must be indices in [0, {self.batch_size - 1}] or a mask of "
                                 f"shape ({self.batch_size},), got {channels!r}")
        try:
            idx = np.atleast_1d(np.asarray(channels))
        except (TypeError, ValueError):  # a ragged list
            idx = np.array(["?"])
        if idx.size == 0:
            return np.zeros(0, dtype=np.int64)  # no channel: a call that changes nothing
        if idx.dtype == bool:
            if idx.shape != (self.batch_size,):
                raise ParameterError(f"channels mask must have shape ({self.batch_size},), got {idx.shape}")
            return np.flatnonzero(idx)
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer) or (
                idx.size and (idx.min() < 0 or idx.max() >= self.batch_size)):
            raise ParameterError(f"channels must be indices in [0, {self.batch_size - 1}], got {show(channels)}")
        return idx

    def set_inlet(self, kind: str | Sequence[str] = "pressure", pressure=None, conductance=None,
                  channels=None) -> None:
        """Set the inlet of some or all channels: "pressure", "valve" or "sealed".

        ``pressure`` (Pa gauge; scalar or one per channel) is the held pressure or the
        valve's reservoir pressure; ``conductance`` (m^3) the valve's (default
        :data:`DEFAULT_VALVE_CONDUCTANCE`). A sealed inlet keeps its last pressure setting.
        """
        code = INLET_KINDS.get(kind) if isinstance(kind, str) else None
        if channels is None and code is not None and (conductance is None or type(conductance) is float
                                                      or np.ndim(conductance) == 0):
            # the hot paths of the envs: one setting for every channel (np.ndim(None) == 0);
            # everything is checked before anything is set
            if type(conductance) is float and 0.0 <= conductance < np.inf:
                g = conductance  # the envs' valve: a valid float (NaN fails the test)
            elif conductance is not None:
                g = float(_check_conductance(conductance, 1)[0])
            else:
                g = DEFAULT_VALVE_CONDUCTANCE
            if pressure is not None and (type(pressure) is float or np.ndim(pressure) == 0):
                # a float as is (the envs); anything else through the check that refuses
                # strings, bools and complex numbers
                pr = float(pressure) if type(pressure) in _PLAIN_REALS else check_finite("inlet pressure",
                                                                                         pressure)
                if not (pr > self._floor_max and pr <= MAX_GAUGE_PRESSURE_PA):
                    self._check_pressure("inlet pressure", np.full(self.batch_size, pr))
                self.in_p.fill(pr)
            elif pressure is not None:
                pr = pressure if type(pressure) is np.ndarray and pressure.dtype == np.float64 \
                    and pressure.shape == self.in_p.shape else \
                    _per_channel("inlet pressure", pressure, self.batch_size)
                self._check_pressure("inlet pressure", pr)
                np.copyto(self.in_p, pr)
            self._g_kernel.fill(g if code == sc.BC_VALVE else 0.0)
            self.in_kind.fill(code)
            return
        idx = slice(None) if channels is None else self._channels(channels)
        n = self.batch_size if channels is None else idx.size
        if isinstance(kind, str):
            if kind not in INLET_KINDS:
                check_choice("inlet kind", kind, tuple(INLET_KINDS))
            codes = np.full(n, INLET_KINDS[kind], dtype=np.int64)
        else:
            try:
                kinds = list(kind)
            except TypeError:
                raise ParameterError(f"inlet kind must be one of {', '.join(INLET_KINDS)} or a sequence "
                                     f"of them, got {show(kind)}") from None
            if len(kinds) != n:
                raise ParameterError(f"kind must be one name or {n} of them, got {len(kinds)}")
            codes = np.array([INLET_KINDS[check_choice("inlet kind", k, tuple(INLET_KINDS))]
                              for k in kinds], dtype=np.int64)
        if pressure is not None:
            pr = _per_channel("inlet pressure", pressure, n)
            self._check_pressure("inlet pressure", pr, idx)  # a sealed inlet keeps it for later
            self.in_p[idx] = pr
        valve = codes == sc.BC_VALVE
        if conductance is not None or valve.any():
            g = _check_conductance(DEFAULT_VALVE_CONDUCTANCE if conductance is None else conductance, n)
            self._g_kernel[idx] = np.where(valve, g, 0.0)
        else:
            self._g_kernel[idx] = 0.0
        self.in_kind[idx] = codes

    def set_outlet(self, kind: str = "sealed", pressure=None, channels=None) -> None:
        """Set the far end: "sealed" or "pressure" (held at ``pressure`` Pa gauge)."""
        idx = self._channels(channels)
        code = OUTLET_KINDS[check_choice("outlet kind", kind, tuple(OUTLET_KINDS))]
        if code == sc.BC_PRESSURE:
            if pressure is None:
                raise ParameterError("outlet 'pressure' needs a pressure (Pa gauge)")
            pr = _per_channel("outlet pressure", pressure, idx.size)
            self._check_pressure("outlet pressure", pr, idx)
            self.out_p[idx] = pr
        self.out_kind[idx] = code

    # --- stepping ----------------------------------------------------------------------
    def advance(self, dt: float, *, inlet_pressure_end=None) -> "FluidStepper":
        """Advance all channels by ``dt`` seconds.

        With ``inlet_pressure_end`` (Pa gauge; scalar or (B,)), the inlet or reservoir
        pressure ramps linearly from its current value to this one over the interval and
        keeps it afterwards. A call advances all channels or none: if one fails, SolverError
        names it and every channel, the clock and the inflow stay as they were.
        """
        if not (type(dt) in _PLAIN_REALS and 0.0 < dt < np.inf):
            dt = check_positive("dt", dt, "s", scalar=True)  # refuses '1e5', True, [0.05]
        b = self.batch_size
        p_start = self.in_p
        if inlet_pressure_end is None:
            p_end = p_start
        else:
            p_end = _per_channel("inlet_pressure_end", inlet_pressure_end, b)
            self._check_pressure("inlet pressure (inlet_pressure_end)", p_end)
        # atol <= 0 tells the kernel to use rtol times each channel's pressure scale
        atol = self._auto_atol if self.atol is None else self.atol
        t0, t1 = self.t, self.t + float(dt)
        if self.fixed_step and (t1 - t0) > self.max_steps * self.fixed_step:
            self._refuse_fixed_step(t1 - t0)
        status = self._status
        status[0] = sc.NOT_STARTED  # the first chunk keeps the state to put back (_roll_back)
        try:
            if self.backend == "numba":  # the kernel puts every channel back if one fails
                kernel = advance_batch_parallel if self.parallel else advance_batch
                # the named parts of _structures, as plain tuples (cheaper to dispatch);
                # built per call from the attributes, so a copy of the stepper (copy())
                # advances its own arrays
                laws = (self._h, self._A, self._S, self._R, self._T, self._same, self.p_atm, self.mu,
                        self.cell_floor)
                bounds = (self.in_kind, p_start, p_end, self._g_kernel, self.out_kind, self.out_p)
                settings = (self.rtol, atol, self.fixed_step, self.max_principle_slack,
                            self.rest_tolerance, self.max_steps, self._chunk)
                memory = (self._state, self.counters, status, self._buf, self._aux)
                failed = kernel(self._p, self._cell_gas, laws, bounds, settings, memory, t0, t1)
                while failed == -2:  # a chunk ran out: back in Python (Ctrl-C), then on
                    failed = kernel(self._p, self._cell_gas, laws, bounds, settings, memory, t0, t1)
            else:
                failed = self._advance_reference(p_start, p_end, t0, t1, atol)
            if failed >= 0:
                raise self._solver_error(failed, t0, t1, p_start, p_end, atol)
            if p_end is not p_start:
                self.in_p = p_end.copy()
            self.t = t1  # the commit: from here on the call has happened
        except SolverError:
            raise
        except BaseException:  # KeyboardInterrupt (between chunks) or anything unforeseen
            if self.t != t1:
                self._roll_back(p_start)
            raise
        return self

    def _roll_back(self, p_start) -> None:
        """Put every channel back as it was before the call in progress (if it had begun)."""
        self.in_p = p_start
        if self._status[0] != sc.NOT_STARTED:
            restore_state(self._p, self._cell_gas, self._state, self._buf, self._aux)
        self._status.fill(sc.OK)

    def _refuse_fixed_step(self, span) -> None:
        n = span / self.fixed_step
        raise ParameterError(
            f"fixed_step={self.fixed_step:g} s would take {n:.3g} steps over this interval of "
            f"{span:g} s, more than max_steps={self.max_steps:,}: for this interval use "
            f"fixed_step >= {span / self.max_steps:.6g} s (or raise max_steps, or advance "
            f"over shorter intervals)")

    def _solver_error(self, k, t0, t1, p_start, p_end, atol) -> SolverError:
        """The SolverError of channel k's failure: where, why, the numbers that drove it and
        what would help."""
        failure = sc.Failure.from_resume(self._resume[k], self._status[k], t0, t1, self.max_steps)
        name = ("-p_atm (zero absolute pressure)" if self.cell_floor[k] == -self.p_atm[k]
                else "the collapse pressure -E w / r of the channel's softest tube")
        helps = ["smaller inlet steps or a ramp (advance(dt, inlet_pressure_end=...))", "a larger rtol", "a shorter dt"]
        if failure.code == sc.FAILED_TOO_MANY_STEPS:
            helps = ["a larger rtol or atol" if self.atol is not None else "a larger rtol", "a shorter dt"]
        elif failure.code == sc.FAILED_BELOW_FLOOR:
            helps = ["boundary pressures further above the floor", "a stiffer tube (larger E w / r)",
                     "a ramp instead of a jump", "a smaller rtol"]
        drive = self._drive_description(k, p_start, p_end, atol, sc.ROUNDOFF_FLOOR * (t1 - t0))
        return sc.solver_error(f"channel {k}", failure,
                               floor=f"every cell above the floor {self.cell_floor[k]:.6g} Pa gauge, {name}",
                               left=f"Every channel is left as it was before this call (t={t0:g} s).", helps=helps,
                               drive=drive)

    def _drive_description(self, k, p_start, p_end, atol, h_min) -> str:
        """The inputs that set the channel's hardest time scale, in words and numbers."""
        g, gas = self.grids[k], self.gases[k]
        kinds = {v: n for n, v in INLET_KINDS.items()}
        kind = kinds.get(int(self.in_kind[k]), "?")
        p_in = float(p_start[k])
        last = float(self._state[k, sc.ST_LAST_INLET])
        same = int(self._state[k, sc.ST_LAST_KIND]) == int(self.in_kind[k])
        ref = last if same else float(self._p[k, 0])
        parts = []
        if kind == "sealed":
            parts.append("inlet sealed")
        else:
            what = "held at" if kind == "pressure" else "a valve to a reservoir at"
            ramp = "" if p_end[k] == p_start[k] else f", ramping to {float(p_end[k]):.6g} Pa"
            parts.append(f"inlet {what} {p_in:.6g} Pa gauge{ramp} (a jump of {p_in - ref:.3g} Pa "
                         f"from {'the last setting' if same else 'the first cell'}, {ref:.6g} Pa)")
        if self.out_kind[k] == sc.BC_PRESSURE:
            parts.append(f"far end held at {float(self.out_p[k]):.6g} Pa")
        # the fastest relaxation: the first cell's capacity over its inlet half-face
        # conductance, at the cell's pressure and at the inlet's (a tube that balloons at a
        # high inlet pressure relaxes far faster)
        taus = []
        pressures = [float(self._p[k, 0])] + ([p_in] if kind != "sealed" else [])
        for q in pressures:
            try:
                q1 = np.array([q])
                cap = float(g.cell_capacity(q1, gas.p_atm)[0])
                kk = float(np.ravel(g.laws.take(np.array([0])).permeability(q1)[0])[0])
                taus.append(cap * gas.viscosity * 0.5 * float(g.widths[0]) / (kk * (q + gas.p_atm)))
            except Exception:  # noqa: BLE001 -- user laws without these read-outs
                pass
        tau_s = " to ".join(f"{x:.3g} s" for x in taus) if taus else "(unknown)"
        tol = float(atol[k]) if atol[k] > 0 else float(self._resume[k, sc.RS_ATOL])
        parts.append(f"on a channel of {g.n_cells} cells over {g.length:g} m (first cell "
                     f"{float(g.widths[0]):.3g} m) whose first cell relaxes in {tau_s} (its gas "
                     f"capacity times viscosity times half its width over permeability times "
                     f"absolute pressure), gas viscosity {gas.viscosity:.3g} Pa s, p_atm "
                     f"{gas.p_atm:.6g} Pa; rtol {float(self.rtol[k]):g}, atol {tol:.3g} Pa")
        text = "Driven by: " + "; ".join(parts) + "."
        if taus and min(taus) < 1e-3 * h_min:
            text += (f" A relaxation time of {min(taus):.3g} s is far below the time resolution "
                     f"of the interval ({h_min:.3g} s, 16 eps of dt): check the viscosity, the "
                     f"cell sizes and the inlet pressure (the tube's permeability there).")
        if kind != "sealed" and abs(p_in - ref) > 10.0 * gas.p_atm:
            text += (f" The inlet jump is {abs(p_in - ref) / gas.p_atm:.3g} p_atm at once.")
        return text

    def _advance_reference(self, p_start, p_end, t0, t1, atol) -> int:
        """The numpy twin of the kernel call: -1, or the first failed channel (then every
        channel is put back as it was)."""
        from pneugym.fluid._reference import advance_one

        status = self._status
        save_state(self._p, self._cell_gas, self._state, status, self._buf, self._aux)
        for k, g in enumerate(self.grids):
            status[k] = advance_one(
                self._p[k], self._cell_gas[k], self._cell_lo[k], g.widths, g.laws, g.same_law,
                self.p_atm[k], self.mu[k], self.cell_floor[k], self.in_kind[k], p_start[k],
                p_end[k], self._g_kernel[k], self.out_kind[k], self.out_p[k], t0, t1,
                self.rtol[k], atol[k], self.fixed_step, self.max_principle_slack,
                self.rest_tolerance, self.max_steps, self._state[k], self.counters[k],
                self._resume[k])
        return int(settle(status, self._p, self._cell_gas, self._state, self._buf, self._aux))

    def at_rest(self, inlet_pressure_end=None) -> np.ndarray:
        """(B,) True where :meth:`advance` would leave the channel untouched: its gas is
        uniform and no open boundary disagrees, within ``rest_tolerance * atol``. (The same
        compiled test the kernel applies, so skipping a call when all are at rest changes
        no number.)"""
        p_end = self.in_p if inlet_pressure_end is None else _per_channel(
            "inlet_pressure_end", inlet_pressure_end, self.batch_size)
        atol = self._auto_atol if self.atol is None else self.atol
        return rest_mask(self._p, self.in_kind, self.in_p, p_end, self._g_kernel, self.out_kind,
                         self.out_p, self.rtol, atol, self.rest_tolerance, self._rest_out).copy()

    def all_at_rest(self) -> bool:
        """``at_rest().all()`` for the inlet as set (no ramp), as one compiled test that
        stops at the first channel in motion."""
        atol = self._auto_atol if self.atol is None else self.atol
        return all_at_rest(self._p, self.in_kind, self.in_p, self.in_p, self._g_kernel,
                           self.out_kind, self.out_p, self.rtol, atol, self.rest_tolerance)

    # --- a saved state ---------------------------------------------------------------------
    def check_state(self, where: str = "stepper") -> "FluidStepper":
        """Return self after checking its state is one the stepper could have reached: t
        in [0, MAX_STATE_TIME_S] s, every cell pressure finite and above its channel's floor,
        the cell gas positive and held by the pressures (to STATE_GAS_TOL, scheme), the
        inlet and outlet settings and the integrator memory finite, the counters
        non-negative; else a ParameterError naming ``where`` and the field."""
        b, m = self.batch_size, self.n_cells
        check_range(f"{where} t", self.t, 0.0, sc.MAX_STATE_TIME_S, unit="s", scalar=True)
        p = check_array(f"{where} p", self._p, (b, m), self.cell_floor[:, None], MAX_GAUGE_PRESSURE_PA,
                        low_open=True, unit="Pa gauge")
        gas = check_array(f"{where} cell gas", self._cell_gas, (b, m), 0.0, low_open=True, unit="Pa m^3")
        for name in ("in_p", "out_p", "_state", "_cell_lo"):
            value = getattr(self, name)
            check_array(f"{where} {name.strip('_')}", value, np.shape(value))
        check_counts(f"{where} counters", self.counters, (b, len(sc.COUNTER_NAMES)))
        for k, g in enumerate(self.grids):
            gap = float(np.max(np.abs(g.cell_gas(p[k], self.p_atm[k]) - gas[k]) / gas[k]))
            if not gap <= sc.STATE_GAS_TOL:
                raise ParameterError(f"{where}: channel {k}'s cell gas does not match its pressures (relative gap "
                                     f"{gap:.3g}, at most {sc.STATE_GAS_TOL:g}): the state was changed")
        return self

    # --- read-outs ---------------------------------------------------------------------
    def mass(self) -> np.ndarray:
        """Gas in each channel, (p + p_atm) * volume summed over cells, Pa m^3 (shape (B,)):
        the conserved state, which the stepper updates with the same fluxes as the inflow
        (each cell's gas is carried as a compensated sum, hi + lo)."""
        return self._cell_gas.sum(axis=1) + self._cell_lo.sum(axis=1)

    def gas_consistency_error(self) -> np.ndarray:
        """(B,) largest difference over the cells, Pa, between a cell's pressure and the
        pressure that would hold the gas the stepper carries for it, |m(p) - m| / (dm/dp):
        Newton's tolerance (NEWTON_KAPPA of the step tolerance) plus round-off of the stiff
        face fluxes. It does not grow with the number of steps."""
        out = np.empty(self.batch_size)
        for k, g in enumerate(self.grids):
            gap = np.abs(g.cell_gas(self._p[k], self.p_atm[k]) - self._cell_gas[k])
            out[k] = float(np.max(gap / g.cell_capacity(self._p[k], self.p_atm[k])))
        return out

    def mass_kg(self) -> np.ndarray:
        """Gas in each channel, kg (ideal gas at the Gas temperature)."""
        return self.mass() / np.array([g.rt for g in self.gases])

    def mass_balance_error(self) -> np.ndarray:
        """(mass - initial mass - cumulative inflow) / max(initial mass, mass): zero up to
        round-off. (Relative to the larger of the two: a soft tube filled from rest can hold
        hundreds of times its initial gas, and round-off scales with what it holds.)

        Exactly what it measures (docs/solver-limits.md): the carried gas of the cells (their
        compensated sums) minus the gas at the start minus the time integral of the net
        boundary flux of every accepted stage (a double-double), each summed exactly
        (math.fsum). So the sums lose nothing; what remains is the rounding of each step's
        flux arithmetic (F_in - F_out against the cells' face differences), about 1e-16 of
        the gas that passes per step, and in through-flow not even that (the fluxes nearly
        cancel exactly). It does not see the Newton tolerance: the pressures hold the carried
        gas to that, see :meth:`gas_consistency_error`."""
        m = self.mass()
        out = np.empty(self.batch_size)
        for k in range(self.batch_size):
            imbalance = math.fsum([*self._cell_gas[k], *self._cell_lo[k], -self._mass0[k],
                                   -self._state[k, sc.ST_INFLOW], -self._state[k, sc.ST_INFLOW_LO]])
            out[k] = imbalance / max(self._mass0[k], m[k])
        return out

    def probe_pressure(self) -> np.ndarray:
        """Gauge pressure at each grid's probe points (bladder centres), Pa, shape (B, N)."""
        return np.stack([g.probe(self._p[k]) for k, g in enumerate(self.grids)])

    def end_pressure(self) -> np.ndarray:
        """Gauge pressure at the far end x = L, Pa, shape (B,)."""
        return end_pressures(self._p, self.out_kind, self.out_p)

    def inlet_pressure(self) -> np.ndarray:
        """The current inlet (or valve reservoir) pressure setting, Pa gauge, shape (B,)."""
        return self.in_p.copy()

    def work(self) -> dict:
        """Work counters summed over the batch (steps, rejected steps, Newton iterations, ...)."""
        return {name: int(self.counters[:, k].sum()) for k, name in enumerate(sc.COUNTER_NAMES)}

    @property
    def max_principle_overshoot(self) -> np.ndarray:
        """Largest accepted excursion (Pa) beyond the range of the initial and boundary values."""
        return self._state[:, 2].copy()
