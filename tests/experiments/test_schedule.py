"""Valve schedules: parsing, event files, and clear errors for bad input."""

import json

import pytest

from pneugym.errors import ParameterError
from pneugym.experiments.schedule import DEFAULT_SCHEDULE, Phase, Schedule, read_events


def test_parse_phase_list_and_round_trip():
    s = Schedule.parse("supply:0.5, hold:1,vent:0.25")
    assert [(p.state, p.duration) for p in s.phases] == [("supply", 0.5), ("hold", 1.0), ("vent", 0.25)]
    assert s.duration == pytest.approx(1.75)
    assert s.switch_times() == [0.0, 0.5, 1.5]
    assert Schedule.parse(s.to_text()) == s
    assert Schedule.from_events(s.to_events()) == s
    assert Schedule.parse(DEFAULT_SCHEDULE).duration == pytest.approx(2.0)


def test_aliases_are_stored_canonically():
    s = Schedule.parse("Supply:1,SEALED:1,exhaust:1,closed:1")
    assert [p.state for p in s.phases] == ["supply", "hold", "vent", "hold"]


def test_state_at_is_right_continuous():
    s = Schedule.parse("supply:1,hold:1")
    assert s.state_at(0.0) == "supply"
    assert s.state_at(0.999) == "supply"
    assert s.state_at(1.0) == "hold"
    assert s.state_at(5.0) == "hold"


def test_repeat_and_with_durations():
    s = Schedule.parse("supply:0.5,hold:1").repeated(3)
    assert len(s.phases) == 6 and s.duration == pytest.approx(4.5)
    t = s.with_durations("supply", 0.2)
    assert t.duration == pytest.approx(3.6)
    with pytest.raises(ParameterError, match="no 'vent' phase"):
        s.with_durations("vent", 1.0)
    with pytest.raises(ParameterError, match="repeat"):
        s.repeated(0)


@pytest.mark.parametrize("text, match", [
    ("", "schedule must be"),
    ("supply", "STATE:SECONDS"),
    ("supply:0.5,,hold:1", "empty phase"),
    ("blow:1", "valve state must be one of supply, hold, vent"),
    ("supply:x", "must be a number of seconds"),
    ("supply:-1", "finite and > 0"),
    ("supply:0", "finite and > 0"),
    ("supply:inf", "finite and > 0"),
    ("supply:nan", "finite and > 0"),
])
def test_bad_phase_lists_raise_clear_errors(text, match):
    with pytest.raises(ParameterError, match=match):
        Schedule.parse(text)


def test_phase_checks_its_fields():
    with pytest.raises(ParameterError, match="valve state"):
        Phase("pump", 1.0)
    with pytest.raises(ParameterError, match="> 0"):
        Phase("supply", -0.1)
    with pytest.raises(ParameterError, match="at least one phase"):
        Schedule(())


def test_events_with_end_and_implicit_hold_before_the_first():
    s = Schedule.from_events([(0.5, "supply"), (1.0, "hold"), (2.0, "vent"), (3.0, "end")])
    assert [(p.state, p.duration) for p in s.phases] == [
        ("hold", 0.5), ("supply", 0.5), ("hold", 1.0), ("vent", 1.0)]
    s2 = Schedule.from_events([(0, "supply"), (1, "vent")], duration=4.0)
    assert [(p.state, p.duration) for p in s2.phases] == [("supply", 1.0), ("vent", 3.0)]


@pytest.mark.parametrize("events, duration, match", [
    ([], None, "at least one"),
    ([(0, "supply"), (0, "hold"), (1, "end")], None, "strictly increasing"),
    ([(0, "supply"), (1, "end"), (2, "hold")], None, "'end' must be the last"),
    ([(0, "supply"), (1, "hold")], None, r"'end'\) event or a total duration"),
    ([(0, "supply"), (1, "hold")], 0.5, "must be after the last event"),
    ([(0, "supply"), (1, "end")], 3.0, "duration"),
    ([(-1, "supply"), (1, "end")], None, "finite and >= 0"),
    ([(0, "supply", 3)], None, "pair"),
    ([(1, "end")], None, "only an 'end'"),
    ([(0, "boil"), (1, "end")], None, "valve state"),
])
def test_bad_events_raise_clear_errors(events, duration, match):
    with pytest.raises(ParameterError, match=match):
        Schedule.from_events(events, duration)


def test_event_files_json_and_csv(tmp_path):
    want = Schedule.parse("supply:0.5,hold:1,vent:0.5")
    p1 = tmp_path / "a.json"
    p1.write_text(json.dumps([[0, "supply"], [0.5, "hold"], [1.5, "vent"], [2.0, "end"]]))
    p2 = tmp_path / "b.json"
    p2.write_text(json.dumps({"events": [{"time": 0, "state": "supply"}, {"t": 0.5, "state": "hold"},
                                         {"time_s": 1.5, "state": "vent"}]}))
    p3 = tmp_path / "c.csv"
    p3.write_text("# inflate, hold, deflate\ntime_s,state\n0,supply\n0.5,hold\n1.5,vent\n2.0,end\n")
    p4 = tmp_path / "d.csv"
    p4.write_text("0,supply\n0.5,hold\n\n1.5,vent\n")
    assert Schedule.load(p1) == want
    assert Schedule.load(p2, duration=2.0) == want
    assert Schedule.load(p3) == want
    assert Schedule.load(p4, duration=2.0) == want


@pytest.mark.parametrize("name, text, match", [
    ("x.txt", "0,supply", "must end in .json or .csv"),
    ("x.json", "{not json", "not valid JSON"),
    ("x.json", '{"phases": []}', "'events' list"),
    ("x.json", '[{"time": 0}]', "needs 'time' and 'state'"),
    ("x.json", '[[0, "supply", 1]]', "must be \\[time_s, state\\]"),
    ("x.csv", "0,supply,extra\n", "must be 'time_s,state'"),
    ("x.csv", "time,state\n", "holds no events"),
    ("x.csv", "0,supply\nsoon,hold\n1,end\n", "number of seconds"),
])
def test_bad_event_files_raise_clear_errors(tmp_path, name, text, match):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ParameterError, match=match):
        Schedule.load(path)


def test_missing_event_file_is_a_parameter_error(tmp_path):
    with pytest.raises(ParameterError, match="cannot read events file"):
        read_events(tmp_path / "nope.json")


def test_deeply_nested_event_json_is_a_parameter_error(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ParameterError, match="nested too deeply"):
        Schedule.load(path, 1.0)


def test_the_older_state_name_open_is_read_as_supply_with_a_warning():
    """One vocabulary (the 3/2 valve's supply/hold/vent): a schedule or a saved run that says
    ``open`` still runs, as ``supply``, and says the name is deprecated."""
    from pneugym.fluid.valve import valve_inlet

    with pytest.warns(FutureWarning, match="'open' is now called 'supply'"):
        s = Schedule.parse("open:0.5,hold:1")
    assert [p.state for p in s.phases] == ["supply", "hold"]
    with pytest.warns(FutureWarning, match="'open' is now called 'supply'"):
        assert valve_inlet("open", 1e5, None) == valve_inlet("supply", 1e5, None)
