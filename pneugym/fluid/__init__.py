"""The fluid layer: compressible viscous gas in an elastic channel (paper Eq. 11-40).

Knows nothing of MuJoCo or Gymnasium. Main entry points:

* :class:`~pneugym.fluid.geometry.BladderActuator` (Eq. 18, Fig. 4 defaults) and its
  :meth:`grid` for the resolved (Eq. 11/17) or long-wave (Eq. 20-23, 25) model;
* :class:`~pneugym.fluid.stepper.FluidStepper`: the batched implicit stepper;
* :mod:`~pneugym.fluid.analytic` and :mod:`~pneugym.fluid.dimensionless`: Eq. 28-40.
"""

from pneugym.fluid.geometry import BladderActuator, Grid, Segment, SegmentedChannel
from pneugym.fluid.stepper import DEFAULT_VALVE_CONDUCTANCE, FluidStepper, Gas

__all__ = ["BladderActuator", "DEFAULT_VALVE_CONDUCTANCE", "FluidStepper", "Gas", "Grid",
           "Segment", "SegmentedChannel"]
