"""Baselines a control engineer would write for the regulator-fed tasks (BendReach, Track).

* :class:`~pneugym.control.pid.PIDFeedForward` -- feed-forward of the target's static
  pressure (ahead by a lead time, which anticipates a moving target) plus PID on the tip
  heading error; gains by grid search on tuning seeds (:func:`~pneugym.control.pid.tune`).
* :class:`~pneugym.control.mpc.MPC` -- model-predictive control with pneugym's own solver
  as the model: from ``env.unwrapped.get_state()`` it simulates a small set of candidate
  command sequences on a second environment and applies the first command of the best.

Both are policies (``policy(obs, info) -> action``, ``reset(seed)``), also made by name by
:func:`pneugym.envs.policies.make_policy` (``"pid"``, ``"mpc"``).
"""

from pneugym.control.mpc import MPC
from pneugym.control.pid import PIDFeedForward, tune

__all__ = ["MPC", "PIDFeedForward", "tune"]
