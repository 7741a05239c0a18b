"""Least squares on synthetic data: the estimate recovers the parameters that made the data,
its standard errors cover the truth at the rate the Gaussian law gives (3 sigma: 99.7 %),
and parameter sets the thin-shell law cannot separate are named."""

import numpy as np
import pytest

from pneugym.fit import ActuatorModel, FitOptions, fit, parse_free
from pneugym.fit.synthetic import synthetic, template

#: a cheap actuator (3 bladders, 6 cells): one fit of two parameters takes ~0.05 s
CHEAP = {"actuator": {"n_bladders": 3, "length": 0.03}, "env": {"cells_per_channel": 1}}
TRUTH = {"actuator.youngs": 1e7, "actuator.r_channel": 5e-5}


def _cheap_run():
    return template(1.0, 50, ["bladder_0_pa", "bladder_2_pa"], inlet=[(0.0, 1e5), (0.5, 2e4)])


def test_recovers_youngs_and_r_channel_of_fig4_from_7_s_of_two_bladders():
    """The target case: 7 s at 100 Hz of bladders 0 and 9 with 300 Pa noise, started 50 % and
    20 % off; the estimate lands within 3 standard errors and within 1 % of the truth."""
    truth = ActuatorModel({})
    exp = template(7.0, 100, ["bladder_0_pa", "bladder_9_pa"], inlet=[(0.0, 1e5), (3.5, 3e4)])
    data = synthetic(truth, exp, 300.0, seed=3)
    model = ActuatorModel({"actuator": {"youngs": 1.5e7, "r_channel": 4e-5}})
    free = [parse_free("actuator.youngs", model), parse_free("actuator.r_channel", model)]
    res = fit(model, [data], free)  # sigma estimated per column
    for name, value in TRUTH.items():
        assert abs(res.value(name) - value) <= 3 * res.std_error(name)
        assert abs(res.value(name) / value - 1) < 0.01
    assert res.chi2_per_dof == pytest.approx(1.0, abs=0.05)
    for sigma in res.sigma[data.name].values():
        assert sigma == pytest.approx(300.0, rel=0.1)
    assert res.warnings == []
    out = res.to_json()
    assert set(out["parameters"]["actuator.youngs"]) >= {"value", "std_error", "initial", "bounds"}
    assert out["parameters"]["actuator.youngs"]["initial"] == 1.5e7
    assert np.allclose(np.diag(res.correlation), 1.0)


def test_compliance_from_tip_angle_and_two_experiments_together():
    """Eq. 19: tip heading = c * sum of bladder pressures; c and E fitted from two runs (a
    step and a ramp, inlet linear between samples) at once."""
    truth = ActuatorModel({**CHEAP, "env": {**CHEAP["env"], "compliance_rad_per_pa": 1e-6}})
    a = template(1.0, 50, ["tip_angle_rad"], inlet=[(0.0, 8e4)], name="step")
    b = template(1.0, 50, ["tip_angle_rad", "bladder_1_pa"], inlet=[(0.0, 0.0), (0.2, 5e4), (0.4, 1e5)],
                 name="ramp")
    b = type(b)(b.t, b.measured, np.interp(b.t, [0, 0.6], [0, 1e5]), inlet="linear", name="ramp")
    data = [synthetic(truth, a, 1e-3, 1), synthetic(truth, b, {"tip_angle_rad": 1e-3, "bladder_1_pa": 400.0}, 2)]
    model = ActuatorModel(CHEAP)
    free = [parse_free("env.compliance_rad_per_pa", model), parse_free("actuator.youngs", model)]
    res = fit(model, data, free, FitOptions(sigma={"tip_angle_rad": 1e-3, "bladder_1_pa": 400.0}))
    assert abs(res.value("env.compliance_rad_per_pa") - 1e-6) <= 3 * res.std_error("env.compliance_rad_per_pa")
    assert abs(res.value("actuator.youngs") - 1e7) <= 3 * res.std_error("actuator.youngs")
    assert set(res.residual_rms) == {"step", "ramp"}


def _coverage(draws, start):
    model = ActuatorModel(CHEAP)
    exp = _cheap_run()
    names = list(TRUTH)
    truth = list(TRUTH.values())
    initial = ActuatorModel({"actuator": {**CHEAP["actuator"], "youngs": truth[0] * start,
                                          "r_channel": truth[1] / start}, "env": CHEAP["env"]})
    free = [parse_free(n, initial) for n in names]
    hits = np.zeros(len(names), int)
    for seed in range(draws):
        data = synthetic(model, exp, 500.0, seed)
        res = fit(initial, [data], free, FitOptions(sigma=500.0))
        hits += np.abs(res.values - truth) <= 3 * res.std_errors
    return hits


def test_standard_errors_cover_the_truth_in_95_of_100_noise_draws():
    """Coverage: |estimate - truth| <= 3 standard errors in >= 95 of 100 draws (Gaussian: 99.7)."""
    hits = _coverage(100, 1.0)
    assert np.all(hits >= 95), hits


@pytest.mark.slow
def test_coverage_from_a_start_30_percent_off():
    hits = _coverage(100, 1.3)
    assert np.all(hits >= 95), hits


def test_youngs_with_both_walls_is_flagged_as_not_separable():
    """The thin-shell law sees only E*w_channel and E*w_bladder (r/(E w)): freeing E and both
    walls leaves a direction the data cannot see; the warning names the three."""
    model = ActuatorModel(CHEAP)
    data = synthetic(model, _cheap_run(), 500.0, 0)
    free = [parse_free(n, model) for n in ("actuator.youngs", "actuator.w_channel", "actuator.w_bladder")]
    res = fit(model, [data], free, FitOptions(sigma=500.0))
    text = " ".join(res.warnings)
    assert "youngs*w_channel" in text
    generic = [w for w in res.warnings if w.startswith("the data cannot separate")]
    assert generic and all(n in generic[0] for n in ("youngs", "w_channel", "w_bladder"))
    assert res.condition_number > 1e3
    # two of the three are separable: no warning
    res2 = fit(model, [data], free[:2], FitOptions(sigma=500.0))
    assert res2.warnings == []
    assert res2.condition_number < 1e3


def test_a_trial_point_the_solver_cannot_run_is_rejected_not_fatal():
    """A solver failure at a trial point is a rejected step (the trust region shrinks); at the
    starting point it is a clear error."""
    from pneugym.errors import ParameterError, SolverError

    class Fragile(ActuatorModel):
        """Fails below 5.5 MPa, at its first Jacobian (one side) and at the first trial step."""

        calls = 0

        def simulate(self, names, values, exp):
            values = np.asarray(values)
            self.calls += values.shape[0] == 1
            if self.calls in (2, 4) or np.any(values[:, 0] < 5.5e6):
                raise SolverError("too soft for this test")
            return super().simulate(names, values, exp)

    data = synthetic(ActuatorModel(CHEAP), _cheap_run(), 500.0, 0)
    model = Fragile({"actuator": {**CHEAP["actuator"], "youngs": 3e7}, "env": CHEAP["env"]})
    free = [parse_free("actuator.youngs=6e6:1e8", model)]
    res = fit(model, [data], free, FitOptions(sigma=500.0))
    assert abs(res.value("actuator.youngs") - 1e7) <= 3 * res.std_error("actuator.youngs")
    assert any("could not be run" in w for w in res.warnings), res.warnings
    low = Fragile({"actuator": {**CHEAP["actuator"], "youngs": 5e6}, "env": CHEAP["env"]})
    with pytest.raises(ParameterError, match="starting point"):
        fit(low, [data], [parse_free("actuator.youngs", low)], FitOptions(sigma=500.0))
