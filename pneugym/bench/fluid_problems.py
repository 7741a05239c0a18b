"""The problems and sizes of ``pneugym bench fluid`` (what is measured; see :mod:`pneugym.bench.fluid`).

* :class:`Problem` -- an actuator, a model, an inlet history and the grid levels;
* :class:`Size` and :data:`SIZES` -- the sweep at each size (tiny, quick, full);
* the shared settings: :data:`OUTPUT_TIMES` (s), :data:`P_IN` (Pa gauge), :data:`ERROR_TARGET`
  (of p_in), :data:`CONTROL_DT` (s), :data:`TARGETS` and the scipy variants.
"""

from __future__ import annotations

from dataclasses import dataclass

OUTPUT_TIMES = (0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
P_IN = 1.0e5            # Pa gauge, the Fig. 4 inlet step (docs/model.md C4)
ERROR_TARGET = 1e-4     # of p_in
CONTROL_DT = 0.025      # s
TARGETS = {
    "fig4_solver_seconds_at_1e-4": 7e-3,
    "speedup_vs_scipy_at_1e-4": 20.0,
    "control_loop_speedup_more_than_single_run": True,
    "cost_slope_cells": 1.0,
}
#: scipy variants: (method, jacobian, rhs)
ALL_VARIANTS = tuple((m, j, r) for m in ("BDF", "Radau", "LSODA")
                     for j, r in (("analytic", "numpy"), ("fd", "numpy"), ("analytic", "compiled")))


@dataclass(frozen=True)
class Problem:
    """One benchmark problem: actuator, model, inlet history and the grid levels.

    A grid *level* is ``cells_per_channel`` for the resolved model and the number of cells
    for the long-wave model.
    """

    name: str
    description: str
    n_bladders: int
    model: str
    ramp_s: float | None      # None: inlet stepped at t = 0; else linear ramp over ramp_s
    default: int
    levels: tuple[int, ...]
    ref_levels: tuple[int, int, int]

    def grid(self, level: int):
        from pneugym.fluid import BladderActuator

        act = BladderActuator(n_bladders=self.n_bladders)
        if self.model == "resolved":
            return act.grid("resolved", cells_per_channel=level)
        return act.grid("longwave", longwave_cells=level)

    def grid_label(self, level: int) -> dict:
        return {"cells_per_channel": level, "cells_per_bladder": 1} if self.model == "resolved" \
            else {"longwave_cells": level}

    def inlet(self, t: float) -> float:
        if self.ramp_s is None:
            return P_IN
        return P_IN * min(t / self.ramp_s, 1.0)

    def knots(self) -> list[float]:
        """Times where the inlet history has a kink (scipy restarts there)."""
        return [] if self.ramp_s is None else [self.ramp_s]


def _fig4(n, model, default, levels, refs):
    what = "resolved (Eq. 11/17)" if model == "resolved" else "long-wave (Eq. 20-23)"
    return Problem(f"fig4_N{n}_{model}", f"Fig. 4 actuator, {n} bladders, {what}, inlet step "
                   "to 1 bar gauge at t = 0, far end sealed", n, model, None, default, levels, refs)


SMOOTH_DESCRIPTION = ("smooth problem: the 10-bladder long-wave channel (a uniform tube with the "
                      "Eq. 22/23 averaged laws), inlet ramped linearly 0 -> 1 bar gauge over "
                      "0-1 s then held, far end sealed")


@dataclass(frozen=True)
class Size:
    problems: tuple[Problem, ...]
    stepper_rtols: tuple[float, ...]
    scipy_rtols: tuple[float, ...]
    variants: tuple[tuple[str, str, str], ...]
    ref_rtol_temporal: float
    ref_rtol_total: float
    radau_rtol: float
    repeats: int
    budget_s: float
    control_steps: int
    control_stepper_rtols: tuple[float, ...]
    control_scipy_rtols: tuple[float, ...]
    control_variants: tuple[tuple[str, str, str], ...]
    control_check_rtol: float
    cells_resolved: tuple[int, ...]
    cells_longwave: tuple[int, ...]
    cells_variants: tuple[tuple[str, str, str], ...] = (("LSODA", "analytic", "numpy"),
                                                        ("LSODA", "analytic", "compiled"))
    radau_budget_s: float = 600.0
    headline_rounds: int = 5
    headline_pause_s: float = 2.0


_HALF_DECADES = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6)

SIZES = {
    "full": Size(
        problems=(_fig4(10, "resolved", 4, (1, 2, 4, 8), (8, 16, 32)),
                  _fig4(30, "resolved", 4, (1, 2, 4, 8), (8, 16, 32)),
                  _fig4(10, "longwave", 40, (20, 40, 80, 160), (160, 320, 640)),
                  _fig4(30, "longwave", 120, (30, 60, 120, 240), (240, 480, 960)),
                  Problem("smooth_ramp_longwave", SMOOTH_DESCRIPTION, 10, "longwave", 1.0, 40,
                          (20, 40, 80, 160), (160, 320, 640))),
        stepper_rtols=_HALF_DECADES,
        scipy_rtols=(1e-2, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6),
        variants=ALL_VARIANTS,
        ref_rtol_temporal=1e-10, ref_rtol_total=1e-9, radau_rtol=1e-12,
        repeats=3, budget_s=10.0,
        control_steps=200,
        control_stepper_rtols=_HALF_DECADES,
        control_scipy_rtols=(1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 1e-6),
        control_variants=ALL_VARIANTS,
        control_check_rtol=1e-10,
        cells_resolved=(2, 4, 8, 16, 32, 64),
        cells_longwave=(40, 80, 160, 320, 640, 1280, 2560),
    ),
    "quick": Size(
        problems=(_fig4(10, "resolved", 4, (2, 4), (4, 8, 16)),
                  _fig4(30, "resolved", 4, (2, 4), (4, 8, 16)),
                  _fig4(10, "longwave", 40, (20, 40), (80, 160, 320)),
                  _fig4(30, "longwave", 120, (60, 120), (120, 240, 480)),
                  Problem("smooth_ramp_longwave", SMOOTH_DESCRIPTION, 10, "longwave", 1.0, 40,
                          (20, 40), (80, 160, 320))),
        stepper_rtols=(1e-3, 3e-4, 1e-4, 1e-5),
        scipy_rtols=(1e-3, 1e-4, 1e-5),
        variants=(("BDF", "analytic", "numpy"), ("Radau", "analytic", "numpy"),
                  ("LSODA", "analytic", "numpy"), ("LSODA", "fd", "numpy"),
                  ("LSODA", "analytic", "compiled")),
        ref_rtol_temporal=1e-9, ref_rtol_total=1e-8, radau_rtol=1e-10,
        repeats=3, budget_s=5.0,
        control_steps=80,
        control_stepper_rtols=(1e-3, 3e-4, 1e-4, 1e-5),
        control_scipy_rtols=(1e-3, 1e-4, 1e-5),
        control_variants=(("BDF", "analytic", "numpy"), ("LSODA", "analytic", "numpy"),
                          ("LSODA", "analytic", "compiled")),
        control_check_rtol=1e-9,
        cells_resolved=(2, 4, 8, 16),
        cells_longwave=(40, 80, 160, 320),
        radau_budget_s=120.0,
        headline_rounds=2,
        headline_pause_s=0.5,
    ),
    "tiny": Size(
        problems=(_fig4(10, "resolved", 2, (1, 2), (2, 4, 8)),
                  Problem("smooth_ramp_longwave", SMOOTH_DESCRIPTION, 10, "longwave", 1.0, 20,
                          (20,), (20, 40, 80))),
        stepper_rtols=(1e-3, 1e-4),
        scipy_rtols=(1e-3, 1e-5),
        variants=(("LSODA", "analytic", "numpy"), ("BDF", "analytic", "compiled")),
        ref_rtol_temporal=1e-6, ref_rtol_total=1e-6, radau_rtol=1e-6,
        repeats=1, budget_s=5.0,
        control_steps=6,
        control_stepper_rtols=(1e-3, 1e-4),
        control_scipy_rtols=(1e-5,),
        control_variants=(("LSODA", "analytic", "numpy"),),
        control_check_rtol=1e-6,
        cells_resolved=(1, 2),
        cells_longwave=(20, 40),
        radau_budget_s=30.0,
        headline_rounds=1,
        headline_pause_s=0.0,
    ),
}
