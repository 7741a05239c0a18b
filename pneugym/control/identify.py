"""Identify-then-act: the baseline for a BendReach whose compliance c is unknown.

The gas does not care about c: at full supply from rest, the bladder pressures follow the
same course whatever the compliance, and the tip heading is c * sum(p_n) (Eq. 19). So the
heading after k steps at full supply is s * h_nom(k), with h_nom the nominal actuator's
(simulated once, on a copy of the env with c = c_nom) and s = c / c_nom the unknown factor:
least squares over the fill steps so far gives s. The controller

1. fills at full supply (u = 1) from the reset, estimating s at every step;
2. switches (latched) once the gas let in -- the integral of the supply's flow sensor,
   ``info["gas_mass_pa_m3"]`` minus the gas at rest -- reaches ``share`` times the gas of the
   uniform state that holds the target, p_req = theta_target / (N s c_nom) (theta_target from
   the target's position alone, as the nominal feed-forward of
   :class:`~pneugym.control.pid.PIDFeedForward`; the gas of a uniform pressure from the
   nominal model);
3. then holds u = p_req / p_max + Kp e + Ki int(e dt), e the heading error over
   N s c_nom p_max, clipped to [0, 1] (conditional integration, as the PID).

It reads the tip, the target and the gas let in, never the episode's c or target pressure.
Parameters ``(share, kp, ki)``: :data:`PARAMS` (tuned by :mod:`pneugym.control.tuning` on
the tuning seeds). Only c may be randomised (the nominal fill is the model): a config that
randomises Pi_E, Pi_P or the viscosity is refused.
"""

from __future__ import annotations

import math

import numpy as np

from pneugym.control.pid import regulated_task, saturate
from pneugym.errors import ParameterError, check_nonnegative, check_range

#: (share, Kp, Ki [1/s]) of ``--policy identify``: the tuning protocol
#: (:mod:`pneugym.control.tuning`, 240 evaluations of 32 tuning episodes of
#: PneuGym/BendReachUncertain-v0, -0.630 there; docs/uncertain.md).
PARAMS = (0.716, 2.44, 0.0)
#: Pressure points (0 .. p_max) of the nominal uniform-gas table.
TABLE_POINTS = 201


class IdentifyThenAct:
    """Fill at full supply while estimating c, switch at a share of the target's gas, then
    hold with PI (see the module docstring)."""

    def __init__(self, env, params=None):
        self.task, self.config = regulated_task(env)
        if self.task.name != "bend":
            raise ParameterError("policy identify is for BendReach (a fixed target), not "
                                 f"{self.task.name}")
        cfg = self.config
        for name in ("randomize_pi_e", "randomize_pi_p", "randomize_viscosity"):
            if tuple(getattr(cfg, name)) != (1.0, 1.0):
                raise ParameterError(f"{name} must be (1, 1) for policy identify (only the "
                                     f"compliance may be unknown), got {getattr(cfg, name)!r}")
        share, kp, ki = PARAMS if params is None else params
        self.share = check_range("share", share, 0.0, 2.0)
        self.kp = check_nonnegative("kp", kp)
        self.ki = check_nonnegative("ki", ki)
        self.dt = cfg.control_period_s
        self.n = cfg.n_bladders
        self.full_bend = cfg.n_bladders * cfg.compliance * cfg.p_max_pa  # rad at u = 1, nominal c
        self._nominal_model(env)
        self.reset()

    def _nominal_model(self, env) -> None:
        """h_nom(k) at full supply, and the gas of a uniform pressure, from the nominal plant."""
        model = type(env.unwrapped)(config=self.config.replace(randomize_compliance=(1.0, 1.0)))
        steps = getattr(getattr(env, "spec", None), "max_episode_steps", None) or 120
        _, info = model.reset(seed=0)
        headings = [info["tip_heading_rad"]]
        for _ in range(steps):
            _, _, _, _, info = model.step(np.ones(1, np.float32))
            headings.append(info["tip_heading_rad"])
        self.h_nom = np.asarray(headings)
        physics = model.core.physics
        self.mass_rest = float(physics.mass_rest[0])
        self.fill_mass = float(physics.mass_full[0]) - self.mass_rest  # one fill, Pa m^3
        self.p_table = np.linspace(0.0, self.config.p_max_pa, TABLE_POINTS)
        self.fill_table = (np.array([physics.uniform_mass(0, p) for p in self.p_table])
                           - self.mass_rest) / self.fill_mass  # fills, 0 .. 1
        model.close()

    def reset(self, seed=None):
        self.step = 0
        self.filling = True
        self.s_hh = self.s_nn = 0.0
        self.integral = 0.0

    @property
    def factor(self) -> float:
        """The estimate of s = c / c_nom (1 before the first fill step)."""
        return self.s_hh / self.s_nn if self.s_nn > 0.0 else 1.0

    def _required(self, info) -> float:
        """u_req = p_req / p_max of the target with the estimated c (may exceed 1)."""
        x, y = info["target_m"]
        heading = 2.0 * self.n * math.atan2(y, x) / (self.n + 1)
        return heading / (self.full_bend * self.factor)

    def command(self, info) -> float:
        """The set point u in [0, 1] (fraction of p_max) for this step."""
        k, h = self.step, float(info["tip_heading_rad"])
        self.step += 1
        if self.filling and 0 < k < self.h_nom.size and abs(self.h_nom[k]) > 1e-9:
            self.s_hh += h * self.h_nom[k]
            self.s_nn += self.h_nom[k] ** 2
        u_req = self._required(info)
        if self.filling:
            fill = (info["gas_mass_pa_m3"] - self.mass_rest) / self.fill_mass  # gas let in, fills
            target = np.interp(min(u_req, 1.0) * self.config.p_max_pa, self.p_table, self.fill_table)
            self.filling = k == 0 or fill < self.share * target
            if self.filling:
                return 1.0
        error = u_req - h / (self.full_bend * self.factor)
        raw = u_req + self.kp * error + self.ki * (self.integral + error * self.dt)
        u, self.integral = saturate(raw, error, self.integral, self.dt)
        return u

    def __call__(self, obs, info):
        return np.array([2.0 * self.command(info) - 1.0], dtype=np.float32)
