"""Bad data is refused before any fit, with one line naming the file, the row and the column."""

import pytest

from pneugym.errors import ParameterError
from pneugym.fit import ActuatorModel, NetworkModel, read_experiment
from pneugym.fit.data import write_experiment
from pneugym.fit.synthetic import template

GOOD = "time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.05,1e5,5e4\n0.1,1e5,8e4\n"


def _write(tmp_path, text, name="run.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def model():
    return ActuatorModel({})


def test_good_file_reads(tmp_path, model):
    exp = read_experiment(_write(tmp_path, GOOD), model)
    assert exp.columns == ["bladder_0_pa"] and exp.n_samples == 3 and exp.inlet_pa[0] == 1e5


@pytest.mark.parametrize("text, words", [
    ("time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.05,1e5,nan\n0.1,1e5,8e4\n", ["row 2", "column bladder_0_pa", "NaN"]),
    ("time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.05,1e5,x\n0.1,1e5,8e4\n",
     ["row 2", "column bladder_0_pa", "not a number"]),
    ("time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.1,1e5,5e4\n0.05,1e5,8e4\n", ["row 3", "column time_s", "before"]),
    ("time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.05,1e5,5e4\n0.05,1e5,8e4\n", ["row 3", "column time_s", "repeats"]),
    ("time_s,inlet_pa,bladder_12_pa\n0,1e5,0\n0.05,1e5,5e4\n0.1,1e5,8e4\n", ["column bladder_12_pa", "10 bladders"]),
    ("time_s,inlet_pa,tip_x_m\n0,1e5,0\n0.05,1e5,5e4\n0.1,1e5,8e4\n", ["column tip_x_m", "cannot produce"]),
    ("time_s,inlet_pa,bladder_0_pa\n0,1,0\n0.05,1,0.5\n0.1,1,0.8\n", ["column inlet_pa", "bar"]),
    ("time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.05,1e5,0.5\n0.1,1e5,0.8\n", ["column bladder_0_pa", "bar"]),
    ("time_s,inlet_pa,tip_angle_rad\n0,1e5,0\n0.05,1e5,20\n0.1,1e5,30\n", ["row 2", "column tip_angle_rad", "degrees"]),
    ("time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.01,1e5,5e4\n0.02,1e5,8e4\n", ["shorter than the control period"]),
    ("time_s,bladder_0_pa\n0,0\n0.05,5e4\n0.1,8e4\n", ["no inlet_pa column"]),
    ("time_s,inlet_pa\n0,1e5\n0.05,1e5\n0.1,1e5\n", ["no measured column"]),
    ("time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.05,1e5\n0.1,1e5,8e4\n", ["row 2", "2 fields for 3 columns"]),
    ("time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.05,1e5,-2e5\n0.1,1e5,8e4\n", ["row 2", "column bladder_0_pa",
                                                                          "-p_atm"]),
    ("time_s,inlet_pa,bladder_0_pa\n0,1e5,0\n0.1,1e5,8e4\n", ["at least 3 samples"]),
    ("inlet_pa,bladder_0_pa\n1e5,0\n1e5,5e4\n1e5,8e4\n", ["no time_s column"]),
    ("time_s,inlet_pa,inlet_pa\n0,1e5,0\n0.05,1e5,5e4\n0.1,1e5,8e4\n", ["column inlet_pa appears twice"]),
])
def test_bad_data_is_refused_naming_file_row_and_column(tmp_path, model, text, words):
    path = _write(tmp_path, text)
    with pytest.raises(ParameterError) as err:
        read_experiment(path, model)
    msg = str(err.value)
    assert str(path) in msg and "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_missing_file_and_network_columns(tmp_path):
    from test_fit_network import line_network

    with pytest.raises(ParameterError, match="does not exist"):
        read_experiment(tmp_path / "none.csv", ActuatorModel({}))
    net = NetworkModel(line_network())
    cases = [("time_s,inlet_pa,p_tank\n0,1e5,0\n0.05,1e5,5e4\n0.1,1e5,8e4\n", "position_VALVE"),
             ("time_s,position_valve,p_tank\n0,open,0\n0.05,half,5e4\n0.1,open,8e4\n",
              r"row 2 .*column position_valve"),
             ("time_s,position_pump,p_tank\n0,open,0\n0.05,open,5e4\n0.1,open,8e4\n", "no action-driven"),
             ("time_s,p_nowhere\n0,0\n0.05,5e4\n0.1,8e4\n", "no sensor of that name"),
             ("time_s,source_src_pa,p_tank\n0,0,0\n0.05,-3e5,5e4\n0.1,1e5,8e4\n", r"row 2 .*source_src_pa.*-p_atm"),
             ("time_s,source_tank_pa,p_tank\n0,0,0\n0.05,1e5,5e4\n0.1,1e5,8e4\n", "no sensor of that name")]
    for text, words in cases:
        with pytest.raises(ParameterError, match=words):
            read_experiment(_write(tmp_path, text), net)
    exp = read_experiment(_write(tmp_path, "time_s,source_src_pa,p_tank\n0,0,0\n0.05,1e5,5e4\n0.1,1e5,8e4\n"), net)
    assert list(exp.sources["src"]) == [0.0, 1e5, 1e5] and exp.columns == ["p_tank"]
    back = read_experiment(write_experiment(tmp_path / "w.csv", exp), net)
    assert (back.sources["src"] == exp.sources["src"]).all()


def test_written_experiment_reads_back_bit_for_bit(tmp_path, model):
    exp = template(0.2, 100, ["bladder_3_pa"], inlet=[(0.0, 1e5), (0.1, 0.3333e5)])
    exp.measured["bladder_3_pa"][:] = exp.t * 1e5 / 3
    back = read_experiment(write_experiment(tmp_path / "w.csv", exp), model)
    assert (back.t == exp.t).all() and (back.inlet_pa == exp.inlet_pa).all()
    assert (back.measured["bladder_3_pa"] == exp.measured["bladder_3_pa"]).all()
