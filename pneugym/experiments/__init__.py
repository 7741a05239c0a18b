"""Scripted experiments and paper reproductions (``pneugym experiment``, ``pneugym reproduce``).

* :mod:`~pneugym.experiments.schedule` -- valve schedules (phase lists, event files);
* :mod:`~pneugym.experiments.valve` -- a schedule run on an actuator: pressures, mass, tip;
* :mod:`~pneugym.experiments.sweep` -- parameter sweeps, parallel (processes or Ray),
  written one JSON line per point and resumable;
* :mod:`~pneugym.experiments.reproduce` -- the paper's Figs. 4, 5, 7, 8, 10, 11.

Builds on :mod:`pneugym.fluid` and :mod:`pneugym.mechanics`; imports MuJoCo only to render
a video, and matplotlib only to plot.
"""

from pneugym.experiments.schedule import DEFAULT_SCHEDULE, VALVE_STATES, Phase, Schedule
from pneugym.experiments.valve import ValveConfig, ValveResult, run_valve

__all__ = ["DEFAULT_SCHEDULE", "Phase", "Schedule", "VALVE_STATES", "ValveConfig", "ValveResult",
           "run_valve"]
