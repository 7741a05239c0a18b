"""Calibration: the model of a real actuator or network from its measured responses.

``pneugym fit`` (docs/fit.md) and its Python API:

* :func:`~pneugym.fit.data.read_experiment` -- a CSV data file, checked, as an
  :class:`~pneugym.fit.data.Experiment`;
* :class:`~pneugym.fit.models.ActuatorModel` (a settings file) and
  :class:`~pneugym.fit.models.NetworkModel` (a network description), with
  :func:`~pneugym.fit.models.parse_free` for their free fields;
* :func:`~pneugym.fit.estimate.fit` -- bounded least squares (scipy), batched
  finite-difference Jacobians, standard errors, identifiability -> a
  :class:`~pneugym.fit.estimate.FitResult` (``to_json()``; :func:`~pneugym.fit.report.plot`).

Nothing in pneugym imports this package but the ``fit`` command and the ``fit`` benchmark.
"""

from pneugym.fit.data import Experiment, read_experiment, write_experiment
from pneugym.fit.estimate import FitOptions, FitResult, fit
from pneugym.fit.models import ActuatorModel, FreeParameter, NetworkModel, parse_free

__all__ = ["ActuatorModel", "Experiment", "FitOptions", "FitResult", "FreeParameter", "NetworkModel", "fit",
           "parse_free", "read_experiment", "write_experiment"]
