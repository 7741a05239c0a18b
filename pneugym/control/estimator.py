"""A non-privileged MPC: the shooting MPC of :mod:`pneugym.control.mpc` on an estimated state.

:class:`MPC` plans from ``env.unwrapped.get_state()``, the plant's exact state (gas field,
regulator, the episode's compliance): a privileged headroom reference. :class:`EstimatedMPC`
(``--policy mpc_estimated``) plans the same way from the state of :class:`StateEstimator`,
which reads only what the agent's observation carries and the commands it sent itself:

* **gas state**: an observer copy of the actuator with the *nominal* parameters, started in
  the documented starting state (gas at rest, 0 Pa gauge; every reset is) and advanced by
  each command sent to the plant (open-loop prediction). The gas does not depend on the
  compliance c (Eq. 19 maps pressures to angles after the flow), so where only c is unknown
  the prediction is the plant's gas exactly; any other mismatch (a regulator lag the model
  lacks, say) is not corrected, which the shifted settings of docs/benchmark.md measure;
* **compliance** (where the env randomises it): least squares of the observed tip heading
  on the predicted sum of bladder pressures, heading = c sum(p_n) (Eq. 19), over the steps
  so far, c_hat = sum(h S) / sum(S^2); the observer's and the plan's c is c_hat
  (c_nom before the first pressurised step);
* **model error** (``model_settings``): the observer and the plan may be given a model
  other than the env's config, to measure what a wrong model costs;
* **target**: the observed target (``info["target_m"]``, observation entries 3-4); on
  Track the target signal the observation previews 1 s ahead (``task.target_fraction``,
  what the ``pid`` baseline's lead feed-forward reads too); the plan looks 0.3 s ahead.

The observer's reset draws nothing from the plant's seed (it resets with seed 0 and then
takes the observed target). ``innovation`` records, per step, the largest gap between the
observed and the predicted bladder pressures (fraction of p_max; the observation carries
them with ``observation="all"``): a diagnostic, never fed back.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pneugym.control.mpc import MPC
from pneugym.control.pid import regulated_task
from pneugym.errors import ParameterError

#: Sum of predicted bladder pressures (fraction of N p_max) below which a step does not
#: enter the compliance fit (the heading of a near-empty actuator is mostly noise).
MIN_FIT_PRESSURE = 0.02


class StateEstimator:
    """The observer of the module docstring, for one regulator-fed actuator."""

    def __init__(self, env, model_settings: dict | None = None):
        self.task, self.config = regulated_task(env)
        cfg = self.config
        for name in ("randomize_pi_e", "randomize_pi_p", "randomize_viscosity"):
            if tuple(getattr(cfg, name)) != (1.0, 1.0):
                raise ParameterError(f"{name} must be (1, 1) for the state estimator (only the "
                                     f"compliance may be unknown), got {getattr(cfg, name)!r}")
        self.fit_c = tuple(cfg.randomize_compliance) != (1.0, 1.0)
        self.plant_task = env.unwrapped.task
        model_cfg = cfg.replace(randomize_compliance=(1.0, 1.0), **dict(model_settings or {}))
        self.model = type(env.unwrapped)(config=model_cfg)
        self.c_nom = float(cfg.compliance)
        self.n, self.p_max = cfg.n_bladders, cfg.p_max_pa
        self.innovation: list[float] = []
        self.started = False

    def reset(self) -> None:
        """Forget the episode; the next :meth:`observe` starts the observer at rest."""
        self.started = False

    def _set_compliance(self, c: float) -> None:
        physics = self.model.core.physics
        physics.compliance[0] = c
        physics.mechs[0] = dataclasses.replace(physics.mechs[0], compliance_rad_per_pa=c)

    def observe(self, info, action=None) -> None:
        """Take the observation after a reset (``action`` None) or after the plant stepped
        with ``action``."""
        model = self.model
        if action is None or not self.started:
            model.reset(seed=0)
            task = model.task
            if hasattr(self.plant_task, "signal"):  # Track: the previewed target signal
                task.signal[0] = self.plant_task.signal[0]
                task._update_targets(model.core.physics, np.ones(1, bool), 0.0)
            self._take_target(info)
            self.s_hs = self.s_ss = 0.0
            self._set_compliance(self.c_nom)
            self.started = True
            return
        model.step(np.asarray(action, np.float32))
        physics = model.core.physics
        predicted = physics.bladder_p[0]
        if "bladder_pressure_pa" in info and self.config.observation == "all":
            observed = np.asarray(info["bladder_pressure_pa"], float)
            self.innovation.append(float(np.max(np.abs(observed - predicted))) / self.p_max)
        self._take_target(info)
        if self.fit_c:
            s = float(np.sum(predicted))
            if s > MIN_FIT_PRESSURE * self.n * self.p_max:
                self.s_hs += float(info["tip_heading_rad"]) * s
                self.s_ss += s * s
                self._set_compliance(self.s_hs / self.s_ss)

    def _take_target(self, info) -> None:
        """The observed target; with c known (no randomised c), its static pressure too (the
        inverse of the observed position, which is what ``target_pressure_pa`` is then)."""
        task = self.model.task
        task.target[0] = np.asarray(info["target_m"], float)
        if not self.fit_c:
            task.target_pressure[0] = float(info["target_pressure_pa"])

    @property
    def compliance(self) -> float:
        """The current estimate of c (rad/Pa)."""
        return float(self.model.core.physics.compliance[0])

    def state(self) -> dict:
        """The estimated state, in the form of ``env.unwrapped.get_state()``."""
        return self.model.get_state()

    def close(self) -> None:
        self.model.close()


class EstimatedMPC(MPC):
    """:class:`MPC` planning from :class:`StateEstimator`'s state (non-privileged); the
    planning copy has the nominal parameters, with the estimated compliance.
    ``model_settings`` ({PneuConfig field: value}) make the observer's and the plan's model
    differ from the env's config (a model error, e.g. ``{"regulator_lag_s": 0.0}`` on a
    plant with a lag); default none: the env's documented model."""

    privileged = False

    def __init__(self, env, model_settings: dict | None = None, **kwargs):
        self.estimator = StateEstimator(env, model_settings)
        super().__init__(env, **kwargs)
        self.model.close()
        self.model = type(self.env)(config=self.estimator.model.config)
        self.tail_pid._physics = self.model.core.physics
        self.tail_pid.task = self.model.task
        self._last_action = None

    def reset(self, seed=None):
        super().reset(seed)
        self.estimator.reset()
        self._last_action = None

    def plan_state(self, obs, info) -> dict:
        """The estimator's state after it took this observation (inside ``step_ms``)."""
        self.estimator.observe(info, self._last_action)
        return self.estimator.state()

    def __call__(self, obs, info):
        action = super().__call__(obs, info)
        self._last_action = action
        return action

    def close(self):
        super().close()
        self.estimator.close()
