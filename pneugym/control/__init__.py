"""Baselines a control engineer would write for the regulator-fed tasks (BendReach, Track).

* :class:`~pneugym.control.pid.PID` -- the one PID law (feed-forward, conditional
  integration, filtered derivative, limits) of every baseline, and :data:`~pneugym.control.pid.GAINS`,
  the one gain table.
* :class:`~pneugym.control.pid.PIDFeedForward` -- feed-forward of the target's static
  pressure (ahead by a lead time, which anticipates a moving target) plus PID on the tip
  heading error, with a filtered derivative; gains by :mod:`~pneugym.control.tuning` (the
  earlier grid search is :func:`~pneugym.control.pid.tune`).
* :class:`~pneugym.control.identify.IdentifyThenAct` -- for an unknown compliance: read c
  off the first step of a fill at full supply, fill to a share of the target's gas, hold.
* :mod:`~pneugym.control.tuning` -- the one tuning protocol of every baseline (bounded
  Nelder-Mead on the tuning seeds; ``pneugym baselines tune``).
* :class:`~pneugym.control.mpc.MPC` -- model-predictive control with pneugym's own solver
  as the model: from ``env.unwrapped.get_state()`` it simulates a small set of candidate
  command sequences on a second environment and applies the first command of the best.

* :mod:`~pneugym.control.policies` -- the scripted baselines by name (:func:`make_policy`);
  :mod:`~pneugym.control.residual` -- residual RL on ArmReach as a wrapper of the env.

The controllers are policies (``policy(obs, info) -> action``, ``reset(seed)``), also made by name by
:func:`pneugym.control.make_policy` (``"pid"``, ``"identify"``, ``"mpc"``); a saved model by
:func:`pneugym.sb3.make_policy`.
"""

from pneugym.control.mpc import MPC
from pneugym.control.pid import GAINS, PID, PIDFeedForward, PIDPolicy, tune
from pneugym.control.policies import make_policy

__all__ = ["GAINS", "MPC", "PID", "PIDFeedForward", "PIDPolicy", "make_policy", "tune"]
