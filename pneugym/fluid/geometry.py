"""Channel geometry and the finite-volume grids built from it.

* :class:`Segment` -- a stretch of uniform thin-shell tube (length, radius, wall, modulus).
* :class:`SegmentedChannel` -- any channel as a sequence of segments; an arbitrary
  r_c(x), w_c(x) is sampled into one segment per cell (:meth:`SegmentedChannel.from_profile`).
* :class:`BladderActuator` -- the periodic layout of Eq. 18: N cells, each a connecting
  channel (radius r_1, first part of the cell) followed by a bladder (radius r_2). Defaults
  are the paper's Fig. 4 actuator.
* :class:`Grid` -- what the stepper needs: cell widths, cell laws, which faces join cells
  of the same law, and interpolation weights for probe points (bladder centres).

The resolved model (Eq. 11/17) puts faces on every radius jump; the long-wave model
(Eq. 20) uses a uniform coarse grid with the cell-averaged laws of Eq. 21-23 (``"full"``)
or the bladder-volume / channel-resistance form of Eq. 25 (``"dominant"``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numba import njit

from pneugym.errors import ParameterError, check_choice, check_finite, check_int, check_range, show
from pneugym.fluid.laws import CellLaws, UserLaws, shell_compliance, validate_shell

MODELS = ("resolved", "longwave")
LONGWAVE_FORMS = ("full", "dominant")

#: Most cells of one grid: every count that builds a grid (cells per channel, per bladder,
#: long-wave cells, segment cells, bladders) is checked against it before anything is
#: allocated. (A million cells is 50 x the finest convergence study.)
MAX_CELLS = 1_000_000
#: Accepted length of a channel or segment, m.
LENGTH_RANGE_M = (1e-9, 1e3)
#: Accepted width of one cell, m (a segment of the shortest length split into MAX_CELLS).
WIDTH_RANGE_M = (1e-15, 1e3)
#: Most bladders of one actuator.
MAX_BLADDERS = 10_000


def _check_cell_count(name: str, cells: int) -> int:
    """``cells`` (already an int) unless it exceeds MAX_CELLS."""
    if cells > MAX_CELLS:
        raise ParameterError(f"{name} must be at most MAX_CELLS = {MAX_CELLS:,} cells, got {cells:,}")
    return cells


def _array(name: str, value, kind: str, ndim: int = 1) -> np.ndarray:
    """``value`` as a C-contiguous ``ndim``-d array: ``kind`` "f" (finite floats), "i"
    (integers) or "b" (booleans; 0/1 integers accepted)."""
    if kind == "f":
        arr = check_finite(name, value)
    else:
        arr = np.asarray(value)
        ok = arr.dtype.kind in ("iu" if kind == "i" else "b")
        if kind == "b" and arr.dtype.kind in "iu" and np.all((arr == 0) | (arr == 1)):
            ok = True
        if not ok:
            what = "integers" if kind == "i" else "booleans"
            raise ParameterError(f"{name} must be an array of {what}, got {show(value)}")
        arr = arr.astype(np.int64 if kind == "i" else np.bool_)
    if np.ndim(arr) != ndim:
        raise ParameterError(f"{name} must be a {ndim}-D array, got shape {np.shape(arr)}")
    return np.ascontiguousarray(arr)


@njit(cache=True)
def interpolate_rows(p, left, right, weight, out):
    """out[b, j] = p[b, left_j] + weight_j (p[b, right_j] - p[b, left_j])."""
    for b in range(p.shape[0]):
        for j in range(left.shape[0]):
            lo = p[b, left[j]]
            out[b, j] = lo + weight[j] * (p[b, right[j]] - lo)
    return out


@dataclass(frozen=True)
class Segment:
    """A uniform thin-shell tube stretch: length (m), rest radius (m), wall (m), modulus (Pa)."""

    length: float
    radius: float
    wall: float
    youngs: float
    cells: int = 1

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "length", check_range("segment length", self.length, *LENGTH_RANGE_M, unit="m",
                                         scalar=True))
        r, w, e = validate_shell("segment", self.radius, self.wall, self.youngs, scalar=True)
        set_(self, "radius", r)
        set_(self, "wall", w)
        set_(self, "youngs", e)
        set_(self, "cells", _check_cell_count("segment cells", check_int("segment cells", self.cells, 1)))


@dataclass(frozen=True)
class Grid:
    """Finite-volume grid: cells along [0, length] with their laws.

    ``same_law[f]`` is True where the face between cells f and f+1 joins cells of one law
    (the stepper then uses the exact Kirchhoff flux there); ``segment`` numbers the uniform
    segment each cell belongs to. ``probe_*`` interpolate cell
    values linearly to the probe points ``probe_x`` (m).
    """

    widths: np.ndarray
    laws: CellLaws
    same_law: np.ndarray
    segment: np.ndarray | None = None
    probe_x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    probe_left: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    probe_weight: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        """Check every array the compiled kernel reads unchecked (shapes, dtypes, ranges)
        and store it C-contiguous in its dtype: a bad grid fails here, not in numba."""
        set_ = object.__setattr__
        widths = _array("Grid.widths", self.widths, "f")
        n = _check_cell_count("Grid.widths", widths.size)
        if n < 1:
            raise ParameterError("Grid.widths must hold at least one cell width (m), got none")
        check_range("Grid.widths", widths, *WIDTH_RANGE_M, unit="m")
        set_(self, "widths", widths)
        if not isinstance(self.laws, (CellLaws, UserLaws)):
            raise ParameterError(f"Grid.laws must be CellLaws or UserLaws, got {type(self.laws).__name__}")
        if self.laws.n_cells != n:
            raise ParameterError(f"Grid.laws must describe the grid's {n} cells, got {self.laws.n_cells}")
        same = _array("Grid.same_law", self.same_law, "b")
        if same.size != n - 1:
            raise ParameterError(f"Grid.same_law must have one entry per inner face ({n - 1}), got {same.size}")
        set_(self, "same_law", same)
        if self.segment is not None:
            seg = _array("Grid.segment", self.segment, "i")
            if seg.size != n:
                raise ParameterError(f"Grid.segment must number each of the {n} cells, got {seg.size}")
            set_(self, "segment", seg)
        x = _array("Grid.probe_x", self.probe_x, "f")
        left = _array("Grid.probe_left", self.probe_left, "i")
        weight = _array("Grid.probe_weight", self.probe_weight, "f")
        if not (x.size == left.size == weight.size):
            raise ParameterError(f"Grid.probe_x, probe_left and probe_weight must have one length, got "
                                 f"{x.size}, {left.size}, {weight.size}")
        check_range("Grid.probe_left", left, 0, n - 1)
        check_range("Grid.probe_weight", weight, 0.0, 1.0)
        set_(self, "probe_x", x)
        set_(self, "probe_left", left)
        set_(self, "probe_weight", weight)

    @property
    def n_cells(self) -> int:
        return self.widths.size

    @property
    def length(self) -> float:
        return float(self.widths.sum())

    @property
    def faces(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(self.widths)])

    @property
    def centres(self) -> np.ndarray:
        f = self.faces
        return 0.5 * (f[1:] + f[:-1])

    def cell_gas(self, p: np.ndarray, p_atm: float) -> np.ndarray:
        """Gas in each cell at cell pressures ``p`` (Pa gauge): (p + p_atm) a(p) h, Pa m^3
        (the stepper's mass unit; divide by R T for kg)."""
        a, _ = self.laws.area(p)
        return (p + p_atm) * a * self.widths

    def cell_capacity(self, p: np.ndarray, p_atm: float) -> np.ndarray:
        """d(cell_gas)/dp per cell, m^3: (a + (p + p_atm) da/dp) h."""
        a, da = self.laws.area(p)
        return (a + (p + p_atm) * da) * self.widths

    def gas_content(self, p: np.ndarray, p_atm: float) -> float:
        """Gas in the channel at cell pressures ``p`` (Pa gauge), Pa m^3: the sum of
        :meth:`cell_gas`."""
        return float(np.sum(self.cell_gas(p, p_atm)))

    def probe(self, p: np.ndarray) -> np.ndarray:
        """Cell values (..., cells) interpolated to the probe points (..., probes)."""
        left = p[..., self.probe_left]
        right = p[..., self.probe_right]
        return left + self.probe_weight * (right - left)

    def probe_into(self, p: np.ndarray, out: np.ndarray) -> np.ndarray:
        """:meth:`probe` of (B, cells) rows into ``out`` (B, probes), compiled and unchecked
        (both C-contiguous float arrays): the per-step read-out of the environments; the
        same arithmetic, so the same bits."""
        return interpolate_rows(p, self.probe_left, self.probe_right, self.probe_weight, out)

    @property
    def probe_right(self) -> np.ndarray:
        """Index of the right cell of each probe's interpolation (cached)."""
        right = self.__dict__.get("_right")
        if right is None:  # cached on the frozen instance: probe() runs every control step
            right = np.minimum(self.probe_left + 1, self.n_cells - 1)
            object.__setattr__(self, "_right", right)
        return right

    def with_probes(self, x) -> "Grid":
        """A copy probing at points ``x`` (m); interpolation stays inside one segment."""
        x = np.atleast_1d(check_range("probe position", x, 0.0, self.length, unit="m"))
        if x.ndim != 1:
            raise ParameterError(f"probe positions must be a number or a 1-D array (m), got shape {x.shape}")
        c = self.centres
        seg = np.zeros(self.n_cells, int) if self.segment is None else self.segment
        left = np.clip(np.searchsorted(c, x) - 1, 0, self.n_cells - 1)
        weight = np.zeros_like(x)
        for k, (xi, i) in enumerate(zip(x, left)):
            if xi <= c[0]:
                left[k], weight[k] = 0, 0.0
            elif i + 1 < self.n_cells and seg[i] == seg[i + 1] and xi > c[i]:
                weight[k] = (xi - c[i]) / (c[i + 1] - c[i])
            else:  # nearest cell of the probe's own segment
                j = i + 1 if (i + 1 < self.n_cells and abs(c[i + 1] - xi) < abs(c[i] - xi)) else i
                left[k], weight[k] = j, 0.0
        return Grid(self.widths, self.laws, self.same_law, self.segment, x, left, weight)


@dataclass(frozen=True)
class SegmentedChannel:
    """A channel made of uniform segments (faces fall on every property jump)."""

    segments: tuple[Segment, ...]

    def __post_init__(self):
        try:
            segments = tuple(self.segments)
        except TypeError:
            raise ParameterError(f"segments must be a sequence of Segments, got {show(self.segments)}") from None
        if len(segments) == 0:
            raise ParameterError("segments must hold at least one Segment")
        bad = [s for s in segments if not isinstance(s, Segment)]
        if bad:
            raise ParameterError(f"segments must hold Segments only, got {show(bad[0])}")
        _check_cell_count("the segments' cells together", sum(s.cells for s in segments))
        object.__setattr__(self, "segments", segments)

    @classmethod
    def uniform(cls, length, radius, wall, youngs, cells=50) -> "SegmentedChannel":
        """A straight uniform tube (the setting of Eq. 26 when used resolved)."""
        return cls((Segment(length, radius, wall, youngs, cells),))

    @classmethod
    def from_profile(cls, length: float, radius: Callable, wall: Callable, youngs: float,
                     cells: int = 200) -> "SegmentedChannel":
        """Sample r_c(x) and w_c(x) (callables of x in m) at the centres of ``cells`` cells."""
        length = check_range("length", length, *LENGTH_RANGE_M, unit="m", scalar=True)
        cells = _check_cell_count("cells", check_int("cells", cells, 1))
        h = length / cells
        x = (np.arange(cells) + 0.5) * h
        profiles = []
        for name, fn in (("radius", radius), ("wall", wall)):
            if not callable(fn):
                raise ParameterError(f"{name} must be a callable of x (m), got {show(fn)}")
            values = check_finite(f"{name}(x)", fn(x))
            if np.shape(values) not in ((), x.shape):
                raise ParameterError(f"{name}(x) must return a number or one per cell ({cells}), "
                                     f"got shape {np.shape(values)}")
            profiles.append(np.broadcast_to(values, x.shape))
        return cls(tuple(Segment(h, float(ri), float(wi), youngs, 1) for ri, wi in zip(*profiles)))

    @property
    def length(self) -> float:
        return float(sum(s.length for s in self.segments))

    def grid(self) -> Grid:
        widths, radius, wall, youngs, seg_id = [], [], [], [], []
        for k, s in enumerate(self.segments):
            widths += [s.length / s.cells] * s.cells
            radius += [s.radius] * s.cells
            wall += [s.wall] * s.cells
            youngs += [s.youngs] * s.cells
            seg_id += [k] * s.cells
        radius, wall, youngs = map(np.asarray, (radius, wall, youngs))
        laws = CellLaws.single_tube(radius, wall, youngs)
        same = (radius[1:] == radius[:-1]) & (wall[1:] == wall[:-1]) & (youngs[1:] == youngs[:-1])
        return Grid(np.asarray(widths), laws, same, np.asarray(seg_id))


@dataclass(frozen=True)
class BladderActuator:
    """The periodic bladder actuator of Eq. 18 (defaults: the paper's Fig. 4).

    Each of the ``n_bladders`` cells of length L/N starts with a connecting channel of
    radius ``r_channel`` over ``channel_fraction`` of the cell, followed by a bladder of
    radius ``r_bladder``. The inlet is at x = 0, the far end at x = L.
    """

    length: float = 0.10
    n_bladders: int = 10
    r_channel: float = 50e-6
    r_bladder: float = 1e-3
    w_channel: float = 5e-6
    w_bladder: float = 5e-6
    youngs: float = 10e6
    channel_fraction: float = 0.5

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "length", check_range("length", self.length, *LENGTH_RANGE_M, unit="m", scalar=True))
        set_(self, "n_bladders", check_int("n_bladders", self.n_bladders, 1, MAX_BLADDERS))
        r, w, e = validate_shell("channel", self.r_channel, self.w_channel, self.youngs, scalar=True)
        set_(self, "r_channel", r)
        set_(self, "w_channel", w)
        set_(self, "youngs", e)
        r, w, _ = validate_shell("bladder", self.r_bladder, self.w_bladder, self.youngs, scalar=True)
        set_(self, "r_bladder", r)
        set_(self, "w_bladder", w)
        set_(self, "channel_fraction", check_range("channel_fraction", self.channel_fraction, 0.0, 1.0,
                                                   low_open=True, high_open=True, scalar=True))

    @property
    def cell_length(self) -> float:
        return self.length / self.n_bladders

    @property
    def channel_length(self) -> float:
        """Length l_1 of one connecting channel, m."""
        return self.cell_length * self.channel_fraction

    @property
    def bladder_length(self) -> float:
        """Length l_2 of one bladder, m."""
        return self.cell_length * (1.0 - self.channel_fraction)

    @property
    def bladder_centres(self) -> np.ndarray:
        """x of each bladder centre, m."""
        i = np.arange(self.n_bladders)
        return (i + self.channel_fraction + 0.5 * (1.0 - self.channel_fraction)) * self.cell_length

    def collapse_pressure(self) -> float:
        """Gauge pressure (Pa) at which the softest tube collapses (docs/model.md C9)."""
        s = max(shell_compliance(self.r_channel, self.w_channel, self.youngs),
                shell_compliance(self.r_bladder, self.w_bladder, self.youngs))
        return -1.0 / float(s)

    def volume_at_rest(self) -> float:
        """Gas volume at zero gauge pressure, m^3."""
        n = self.n_bladders
        return float(np.pi * n * (self.r_channel**2 * self.channel_length
                                  + self.r_bladder**2 * self.bladder_length))

    def resolved_channel(self, cells_per_channel: int = 4, cells_per_bladder: int = 1
                         ) -> SegmentedChannel:
        """The channel of Eq. 18 as alternating segments, resolved by the grid."""
        cells_per_channel = check_int("cells_per_channel", cells_per_channel, 1, MAX_CELLS)
        cells_per_bladder = check_int("cells_per_bladder", cells_per_bladder, 1, MAX_CELLS)
        _check_cell_count(f"n_bladders x (cells_per_channel + cells_per_bladder) = {self.n_bladders} x "
                          f"({cells_per_channel} + {cells_per_bladder})",
                          self.n_bladders * (cells_per_channel + cells_per_bladder))
        segs = []
        for _ in range(self.n_bladders):
            segs.append(Segment(self.channel_length, self.r_channel, self.w_channel,
                                self.youngs, cells_per_channel))
            segs.append(Segment(self.bladder_length, self.r_bladder, self.w_bladder,
                                self.youngs, cells_per_bladder))
        return SegmentedChannel(tuple(segs))

    def longwave_laws(self, cells: int, form: str = "full") -> CellLaws:
        """Cell-averaged laws of Eq. 21-23 (``"full"``) or Eq. 25 (``"dominant"``)."""
        check_choice("longwave_form", form, LONGWAVE_FORMS)
        cells = _check_cell_count("longwave_cells", check_int("longwave_cells", cells, 1))
        phi_c, phi_b = self.channel_fraction, 1.0 - self.channel_fraction
        s_c = shell_compliance(self.r_channel, self.w_channel, self.youngs)
        s_b = shell_compliance(self.r_bladder, self.w_bladder, self.youngs)
        if form == "full":  # Eq. 22 (volume average) and Eq. 23 (resistance average)
            a = [np.pi * self.r_channel**2 * phi_c, np.pi * self.r_bladder**2 * phi_b]
            r = [phi_c * 8.0 / (np.pi * self.r_channel**4), phi_b * 8.0 / (np.pi * self.r_bladder**4)]
        else:
            # Eq. 25's meaning: the bladders hold the volume, the channels make the
            # resistance -- the dominant terms of Eq. 22 and 23, each with its length
            # fraction. (Eq. 25 as printed carries (l_1 + l_2)/l_cell instead, which counts
            # the bladder area and the channel resistance over the whole cell: for Fig. 4's
            # half-and-half cells that doubles both, a 4x slower actuator.)
            a = [np.pi * self.r_bladder**2 * phi_b, 0.0]
            r = [phi_c * 8.0 / (np.pi * self.r_channel**4), 0.0]
        comp = [s_c, s_b] if form == "full" else [s_b, s_c]
        ones = np.ones((cells, 1))
        if form == "full":
            return CellLaws(ones * a, ones * comp, ones * r, ones * comp)
        return CellLaws(ones * a[:1], ones * [s_b], ones * r[:1], ones * [s_c])

    def grid(self, model: str = "resolved", *, cells_per_channel: int = 4,
             cells_per_bladder: int = 1, longwave_cells: int | None = None,
             longwave_form: str = "full") -> Grid:
        """The grid of the chosen model, probing at the bladder centres."""
        check_choice("model", model, MODELS)
        if model == "resolved":
            ch = self.resolved_channel(cells_per_channel, cells_per_bladder)
            return ch.grid().with_probes(self.bladder_centres)
        cells = default_longwave_cells(self.n_bladders) if longwave_cells is None else longwave_cells
        cells = _check_cell_count("longwave_cells", check_int("longwave_cells", cells, 2))
        laws = self.longwave_laws(cells, longwave_form)
        g = Grid(np.full(cells, self.length / cells), laws, np.ones(cells - 1, bool))
        return g.with_probes(self.bladder_centres)


def default_longwave_cells(n_bladders: int) -> int:
    """Long-wave grid size: 4 cells per bladder, at least 40 (the profile is smooth)."""
    return max(40, 4 * n_bladders)
