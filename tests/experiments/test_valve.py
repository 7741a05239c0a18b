"""Valve experiments: conservation, the sealed hold, venting, sampling, output files, CLI."""

import csv
import json
import math

import numpy as np
import pytest

from pneugym.cli import main
from pneugym.errors import ParameterError
from pneugym.experiments import Schedule, ValveConfig, run_valve
from pneugym.experiments.valve import crossing_time, render_video, sample_times
from pneugym.fluid.simulate import simulate

SMALL = dict(bladders=4, dt_out=0.01)


@pytest.fixture(scope="module")
def cycle():
    """open 0.3 s, hold 0.4 s, vent 0.3 s on a 4-bladder actuator (resolved)."""
    return run_valve(Schedule.parse("supply:0.3,hold:0.4,vent:0.3"), ValveConfig.from_params(**SMALL))


def test_sampling_grid_and_valve_states(cycle):
    t = cycle.t
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0) and t.size == 101
    assert np.allclose(np.diff(t), 0.01)
    assert cycle.valve[0] == "supply" and cycle.valve[29] == "supply"
    assert cycle.valve[30] == "hold" and cycle.valve[69] == "hold"
    assert cycle.valve[70] == "vent" and cycle.valve[-1] == "vent"
    assert cycle.p_bladder.shape == (101, 4)
    assert np.all(cycle.p_bladder[0] == 0.0)


def test_switch_between_samples_is_honoured():
    res = run_valve(Schedule.parse("supply:0.123,hold:0.5,vent:0.0371"), ValveConfig.from_params(**SMALL))
    assert res.valve[12] == "supply" and res.valve[13] == "hold"
    assert res.t[-1] == pytest.approx(0.6601) and res.valve[-1] == "vent"
    m = res.mass[13:63]  # 0.13 .. 0.62 s: all inside the hold
    assert np.ptp(m) / m.mean() < 1e-12


def test_sample_times_end_on_the_schedule_end():
    t = sample_times(0.25, 0.1)
    assert np.allclose(t, [0, 0.1, 0.2, 0.25])
    assert np.allclose(sample_times(0.3, 0.1), [0, 0.1, 0.2, 0.3])
    assert np.allclose(sample_times(0.05, 0.1), [0, 0.05])


def test_mass_is_conserved(cycle):
    """mass(t) - mass(0) = cumulative inflow through the valve, to round-off."""
    assert cycle.mass_balance_error < 1e-11
    assert np.allclose(cycle.mass_kg, cycle.mass / ValveConfig().gas.rt)
    opened = np.array([s == "supply" for s in cycle.valve])
    assert np.all(np.diff(cycle.mass[: opened.sum()]) > 0)  # filling


def test_sealed_hold_keeps_the_mass_constant_while_pressure_redistributes(cycle):
    hold = np.flatnonzero([s == "hold" for s in cycle.valve])
    k = np.concatenate([hold, [hold[-1] + 1]])  # from the switch at 0.3 s to the one at 0.7 s
    m = cycle.mass[k]
    assert np.ptp(m) / m.mean() < 1e-12
    assert np.allclose(cycle.inflow[k], cycle.inflow[k[0]], rtol=0, atol=1e-14 * m.mean())
    p = cycle.p_bladder[k]
    assert np.ptp(p[0]) > np.ptp(p[-1])  # the trapped gas evens out along the actuator
    assert cycle.tip_heading[k[-1]] > cycle.tip_heading[k[0]]  # and the far bladders bend


def test_vent_returns_the_pressure_toward_zero():
    cfg = ValveConfig.from_params(bladders=4, dt_out=0.1)
    res = run_valve(Schedule.parse("supply:1,vent:15"), cfg)
    vent = np.flatnonzero([s == "vent" for s in res.valve])
    pmax = res.p_bladder.max(axis=1)
    assert pmax[vent[0]] > 0.3 * cfg.supply_pa
    assert np.all(np.diff(res.mass[vent]) < 0)  # gas leaves
    assert np.all(np.diff(pmax[vent]) <= 1e-6 * cfg.supply_pa)
    assert pmax[-1] < 0.005 * cfg.supply_pa
    assert np.all(res.p_bladder > -1e-6 * cfg.supply_pa)  # no suction below atmosphere
    assert res.inflow[-1] < res.inflow[vent[0]]


def test_ideal_valve_open_matches_the_pressure_step_of_simulate():
    cfg = ValveConfig.from_params(bladders=10, conductance_m3="ideal", dt_out=0.25, rtol=1e-6)
    res = run_valve(Schedule.parse("supply:1"), cfg)
    ref = simulate(cfg.actuator, times=[0.25, 0.5, 0.75, 1.0], rtol=1e-6)
    assert np.allclose(res.p_bladder, ref.p_bladder, rtol=0, atol=20.0)  # Pa, of 1e5


def test_finite_conductance_slows_the_fill():
    s = Schedule.parse("supply:0.5")
    fast = run_valve(s, ValveConfig.from_params(conductance_m3="ideal", **SMALL))
    slow = run_valve(s, ValveConfig.from_params(conductance_m3=1e-16, **SMALL))
    assert slow.mass[-1] < fast.mass[-1]
    assert slow.p_bladder[-1, 0] < fast.p_bladder[-1, 0]


def test_tip_pose_follows_the_mechanics(cycle):
    mech = cycle.config.mechanics()
    x, y, h = mech.tip_pose(cycle.p_bladder[55])
    assert (cycle.tip_x[55], cycle.tip_y[55], cycle.tip_heading[55]) == pytest.approx((x, y, h))
    assert cycle.summary()["steady_heading_deg"] == pytest.approx(4 * 3.0)  # 3 deg/bar x 4


def test_summary_delay_and_crossing_time():
    assert crossing_time([0, 1, 2], [0, 0.5, 1.0], 0.75) == pytest.approx(1.5)
    assert crossing_time([0, 1, 2], [0, 0.5, 1.0], 2.0) is None
    assert crossing_time([0, 1], [0, -1.0], -0.5) == pytest.approx(0.5)
    res = run_valve(Schedule.parse("supply:8"), ValveConfig.from_params(bladders=4, dt_out=0.02))
    s = res.summary()
    assert 0 < s["delay_s"] < 8
    k = int(np.searchsorted(res.t, s["delay_s"]))
    assert res.tip_y[k - 1] < 0.9 * s["steady_tip_y_m"] <= res.tip_y[k]


def test_longwave_model_runs_and_conserves():
    res = run_valve(Schedule.parse("supply:0.2,hold:0.2"), ValveConfig.from_params(model="longwave", **SMALL))
    assert res.mass_balance_error < 1e-11


def test_pi_groups_and_with_params():
    cfg = ValveConfig()
    assert cfg.pi_E == pytest.approx(0.5) and cfg.pi_E_channel == pytest.approx(10.0)
    assert cfg.pi_P == pytest.approx(1.0)  # docs/model.md C4
    c2 = cfg.with_params(pi_E=4.0, pi_P=0.5)
    assert c2.pi_E == pytest.approx(4.0) and c2.pi_P == pytest.approx(0.5)
    assert c2.supply_pa == cfg.supply_pa
    with pytest.raises(ParameterError, match="unknown parameter"):
        cfg.with_params(bogus=1)


@pytest.mark.parametrize("kw, match", [
    (dict(conductance_m3=-1.0), "conductance_m3"),
    (dict(conductance_m3="wide"), "conductance_m3"),
    (dict(bladders=0), "bladders"),
    (dict(supply_pa=-1e5), "supply_pa"),
    (dict(dt_out=0.0), "dt_out"),
    (dict(model="exact"), "model"),
    (dict(wall=-1e-6), "wall"),
])
def test_bad_config_raises(kw, match):
    with pytest.raises(ParameterError, match=match):
        ValveConfig.from_params(**kw)


def test_save_writes_csv_json_and_plots(cycle, tmp_path):
    paths = cycle.save(tmp_path)
    rows = list(csv.reader(open(paths["csv"])))
    assert rows[0][:3] == ["t_s", "valve", "p1_pa"] and "tip_heading_rad" in rows[0]
    assert len(rows) == 1 + cycle.t.size
    assert rows[40][1] == "hold"
    data = json.loads(paths["json"].read_text())
    assert np.array(data["p_bladder"]).shape == (101, 4)
    assert data["valve"][-1] == "vent"
    assert set(data["tip"]) == {"x", "y", "heading"}
    assert data["summary"]["mass_balance_error"] < 1e-11
    for k in ("heatmap", "tip"):
        assert paths[k].stat().st_size > 1000


def test_cli_valve_writes_files_and_reports_bad_input(tmp_path, capsys):
    out = tmp_path / "run"
    events = tmp_path / "ev.csv"
    events.write_text("time_s,state\n0,supply\n0.2,hold\n0.3,end\n")
    assert main(["experiment", "valve", "--events", str(events), "--bladders", "3", "--out", str(out),
                 "--no-plots", "--conductance", "ideal"]) == 0
    assert (out / "valve.csv").exists() and (out / "valve.json").exists()
    assert "mass balance error" in capsys.readouterr().out
    assert main(["experiment", "valve", "--schedule", "supply:soon", "--out", str(out)]) == 2
    assert "must be a number of seconds" in capsys.readouterr().err
    assert main(["experiment", "valve", "--schedule", "supply:1", "--events", str(events)]) == 2
    assert "not both" in capsys.readouterr().err


def test_render_video_gif(tmp_path):
    res = run_valve(Schedule.parse("supply:0.2,vent:0.1"), ValveConfig.from_params(bladders=3, dt_out=0.05))
    path = render_video(res, tmp_path / "v.gif", fps=10, speed=0.5, size=(64, 48))
    import imageio.v3 as iio

    frames = iio.imread(path, index=None)
    assert frames.shape[0] == res.t.size and frames.shape[1] == 48
    assert frames.shape[2] > 64  # the pressure panel is beside the frame
    assert math.isfinite(res.summary()["final_heading_deg"])


def test_cli_defaults_are_the_valve_config_defaults():
    """What ``pneugym experiment valve`` runs by default is ValveConfig() (paper Fig. 4)."""
    from pneugym.cli import build_parser
    from pneugym.commands.experiment import _config, _schedule
    from pneugym.experiments.schedule import DEFAULT_SCHEDULE

    for sub in ("valve", "sweep"):
        argv = ["experiment", sub] + (["--param", "supply_time", "--values", "1"] if sub == "sweep" else [])
        args = build_parser().parse_args(argv)
        assert _config(args) == ValveConfig()
        assert _schedule(args) == Schedule.parse(DEFAULT_SCHEDULE)


def test_sample_counts_and_durations_are_bounded_before_allocation():
    from pneugym.experiments.valve import MAX_DURATION_S, MAX_OUTPUT_SAMPLES

    with pytest.raises(ParameterError, match=f"2000000002 samples; at most {MAX_OUTPUT_SAMPLES} per run"):
        run_valve(Schedule.parse("supply:2"), ValveConfig.from_params(dt_out=1e-9))
    assert MAX_DURATION_S == 1e6
    with pytest.raises(ParameterError, match=r"lasts 1e\+09 s; at most 1e\+06 s"):
        run_valve(Schedule.parse("supply:1e9"))
    with pytest.raises(ParameterError, match="pressures; at most 10000000"):
        run_valve(Schedule.parse("supply:100"), ValveConfig.from_params(bladders=1000, dt_out=0.01))


@pytest.mark.parametrize("argv, words", [
    (["--schedule", ""], "schedule must be a list like"),
    (["--dt-out", "1e-9"], "samples; at most 1000000"),
    (["--schedule", "supply:1e9"], "at most 1e+06 s"),
])
def test_cli_valve_refuses_empty_schedules_and_huge_runs(tmp_path, capsys, argv, words):
    assert main(["experiment", "valve", "--out", str(tmp_path / "o"), *argv]) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "o" / "valve.csv").exists()


def test_channel_fraction_and_separate_walls(tmp_path, capsys):
    """valve takes --channel-fraction (as sweep's channel_fraction), and --wall-channel /
    --wall-bladder set w_1 and w_2 apart (--wall still sets both)."""
    out = tmp_path / "cf"
    assert main(["experiment", "valve", "--schedule", "supply:0.1", "--bladders", "3", "--channel-fraction",
                 "0.3", "--wall-bladder", "8e-6", "--out", str(out), "--no-plots"]) == 0
    cfg = json.loads((out / "valve.json").read_text())["config"]
    assert cfg["channel_fraction"] == 0.3 and cfg["wall_bladder"] == 8e-6 and cfg["wall_channel"] is None
    c = ValveConfig.from_params(wall=5e-6, wall_bladder=8e-6)
    act = c.actuator
    assert (act.w_channel, act.w_bladder) == (5e-6, 8e-6)
    assert c.pi_E == pytest.approx(10e6 * 8e-6 / (1e5 * 1e-3))
    assert c.pi_E_channel == pytest.approx(10e6 * 5e-6 / (1e5 * 50e-6))
    assert c.with_params(pi_E=2.0).pi_E == pytest.approx(2.0)  # E is set from the bladder wall


def test_one_actuator_description_and_one_pi_mapping():
    """ValveConfig holds BladderActuator and Gas (their defaults are its defaults); the flat
    names map onto them; the Π inverses and the valve mapping are the shared ones."""
    from pneugym.experiments.valve import CONFIG_PARAMETERS
    from pneugym.fluid import BladderActuator, Gas
    from pneugym.fluid import dimensionless as dl
    from pneugym.fluid.dimensionless import p_atm_for_pi_P, p_in_for_pi_P, youngs_for_pi_E
    from pneugym.fluid.valve import valve_inlet

    cfg = ValveConfig()
    assert cfg.actuator == BladderActuator() and cfg.gas == Gas()
    c = ValveConfig.from_params(bladders=3, wall=4e-6, wall_channel=3e-6, viscosity=2e-5, youngs=5e6)
    assert (c.actuator.n_bladders, c.actuator.w_channel, c.actuator.w_bladder) == (3, 3e-6, 4e-6)
    assert c.gas.viscosity == 2e-5 and c.actuator.youngs == 5e6
    assert CONFIG_PARAMETERS[:4] == ("length", "bladders", "r_channel", "r_bladder")
    E = youngs_for_pi_E(2.0, 1e5, 1e-3, 5e-6)
    assert dl.pi_E(E, 5e-6, 1e5, 1e-3) == pytest.approx(2.0)
    assert dl.pi_P(p_atm_for_pi_P(0.3, 2e5), 2e5) == pytest.approx(0.3)
    assert dl.pi_P(1e5, p_in_for_pi_P(0.3, 1e5)) == pytest.approx(0.3)
    assert valve_inlet("hold", 1e5, 1e-12) == ("sealed", {})
    assert valve_inlet("vent", 1e5, 1e-12) == ("valve", {"pressure": 0.0, "conductance": 1e-12})
    assert valve_inlet("supply", 1e5, math.inf) == ("pressure", {"pressure": 1e5})
    with pytest.raises(ParameterError, match="valve state"):
        valve_inlet("ajar", 1e5, 1e-12)


@pytest.mark.parametrize("field, value, words", [
    ("supply_pa", [1e5], "supply_pa must be a single number"),
    ("supply_pa", 1e300, "supply_pa must be in (0, 1e+09] Pa gauge"),
    ("rtol", [1e-4], "rtol must be a single number"),
    ("dt_out", "0.01", "dt_out must be a real number"),
])
def test_valve_config_scalars_are_converted_or_refused(field, value, words):
    """A checked value is stored converted, or refused naming the field."""
    from pneugym.errors import ParameterError

    with pytest.raises(ParameterError) as info:
        ValveConfig(**{field: value})
    assert words in str(info.value), str(info.value)
