"""The ``pneugym`` command: --help, the simulate contract, one-line errors for bad input."""

import json
import subprocess
import sys

import pytest

from pneugym.cli import main
from pneugym.fluid import BladderActuator, Gas


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    assert "simulate" in capsys.readouterr().out


def test_simulate_writes_the_documented_json(tmp_path):
    out = tmp_path / "fig4.json"
    assert main(["simulate", "--json", str(out), "--times", "0.5,1,2"]) == 0
    d = json.loads(out.read_text())
    n = BladderActuator().n_bladders
    assert d["t"] == [0.0, 0.5, 1.0, 2.0]
    assert len(d["x_bladder"]) == n
    assert [len(r) for r in d["p_bladder"]] == [n] * 4
    assert len(d["p_end"]) == len(d["mass"]) == len(d["inflow"]) == 4
    assert "Pa*m^3" in d["mass_units"]
    for key in ("steps", "rejected_steps", "newton_iterations", "jacobians"):
        assert d[key] > 0
    balance = [m - d["mass"][0] - q for m, q in zip(d["mass"], d["inflow"])]
    assert max(abs(b) for b in balance) < 1e-10 * d["mass"][0]
    assert 0 < d["p_bladder"][-1][-1] < d["p_bladder"][-1][0] < 1e5


def test_simulate_defaults_match_the_dataclasses():
    """The CLI's documented defaults are the paper's Fig. 4 values held by the dataclasses."""
    from types import SimpleNamespace

    from pneugym.cli import build_parser
    from pneugym.commands._options import ACTUATOR_DEFAULTS, actuator_and_gas

    # the flags default to None (so --config/--set can fill them); --help quotes these values
    args = SimpleNamespace(**ACTUATOR_DEFAULTS)
    a, g = BladderActuator(), Gas()
    assert (args.length, args.bladders) == (a.length, a.n_bladders)
    assert (args.r_channel, args.r_bladder) == (a.r_channel, a.r_bladder)
    assert (args.wall, args.youngs) == (a.w_channel, a.youngs) and a.w_channel == a.w_bladder
    assert (args.viscosity, args.p_atm) == (g.viscosity, g.p_atm)
    from pneugym.commands import experiment
    from pneugym.mechanics import DEFAULT_COMPLIANCE_DEG_PER_BAR

    assert experiment.DEFAULT_COMPLIANCE_DEG_PER_BAR == DEFAULT_COMPLIANCE_DEG_PER_BAR
    # and what a run without flags builds is exactly the dataclasses' defaults
    assert actuator_and_gas(build_parser().parse_args(["simulate"])) == (a, g)


@pytest.mark.parametrize("argv,word", [
    (["--r-channel", "-1e-6"], "radius"),
    (["--viscosity", "0"], "viscosity"),
    (["--model", "euler"], "model"),
    (["--times", "1,x"], "times"),
    (["--outlet", "open"], "outlet"),
    (["--p-in=-9e4"], "inlet pressure"),
    (["--bladders", "0"], "n_bladders"),
])
def test_simulate_bad_input_is_one_line_without_traceback(argv, word):
    r = subprocess.run([sys.executable, "-m", "pneugym", "simulate", *argv], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and word in lines[0], r.stderr


# --- the parsers: no abbreviations, --version ----------------------------------------------

def _all_parsers(parser):
    import argparse

    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _all_parsers(sub)


def test_no_parser_takes_abbreviated_options(capsys):
    """--out must not be read as --outlet: allow_abbrev is off on every (sub)parser."""
    from pneugym.cli import build_parser

    parsers = list(_all_parsers(build_parser()))
    assert len(parsers) > 8 and all(p.allow_abbrev is False for p in parsers)
    with pytest.raises(SystemExit) as e:
        main(["simulate", "--out", "1e4"])
    assert e.value.code == 2 and "unrecognized arguments: --out" in capsys.readouterr().err


def test_version(capsys):
    from pneugym import __version__

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"pneugym {__version__}"


# --- simulate: a JSON that describes the run, CSV and plot -----------------------------------

def test_simulate_json_records_every_setting_and_repeats_the_run(tmp_path):
    from pneugym.fluid.simulate import simulate_from_settings

    js, csv, png = tmp_path / "a" / "r.json", tmp_path / "r.csv", tmp_path / "r.png"
    assert main(["simulate", "--json", str(js), "--csv", str(csv), "--plot", str(png), "--times", "0.2,0.4",
                 "--bladders", "4", "--wall-bladder", "6e-6", "--channel-fraction", "0.4",
                 "--youngs", "8e6", "--viscosity", "2e-5", "--outlet", "2e4"]) == 0
    d = json.loads(js.read_text())
    s = d["settings"]
    assert s["actuator"] == dict(length=0.1, n_bladders=4, r_channel=50e-6, r_bladder=1e-3, w_channel=5e-6,
                                 w_bladder=6e-6, youngs=8e6, channel_fraction=0.4)
    assert s["gas"]["viscosity"] == 2e-5 and s["gas"]["p_atm"] == 1e5
    assert s["grid"]["model"] == "resolved" and s["grid"]["cells"] == 4 * 5
    assert s["solver"]["rtol"] == 1e-4 and s["outlet"] == 2e4 and s["times"] == [0.2, 0.4]
    again = simulate_from_settings(s)  # the JSON alone repeats the run
    assert again.p_bladder.tolist() == d["p_bladder"]
    rows = csv.read_text().splitlines()
    assert rows[0].split(",")[:2] == ["t_s", "p1_pa"] and len(rows) == 1 + 3
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 5000


@pytest.mark.parametrize("text, times", [
    ("lin:0,0.2,5", [0.05, 0.1, 0.15, 0.2]),       # t = 0 is the rest row already
    ("geom:0.01,1,3", [0.01, 0.1, 1.0]),
    ("0.1, 0.3", [0.1, 0.3]),
])
def test_simulate_times_take_the_value_grammar_of_every_command(tmp_path, text, times):
    out = tmp_path / "t.json"
    assert main(["simulate", "--json", str(out), "--times", text]) == 0
    assert json.loads(out.read_text())["t"] == pytest.approx([0.0, *times], rel=1e-12)


def test_simulate_samples_densely_by_default_and_plots_a_few_profiles(tmp_path):
    from pneugym.commands.simulate import PLOT_PROFILES, profile_rows

    out = tmp_path / "d.json"
    assert main(["simulate", "--json", str(out), "--plot", str(tmp_path / "d.png")]) == 0
    t = json.loads(out.read_text())["t"]
    assert len(t) == 201 and t[-1] == 5.0 and max(b - a for a, b in zip(t, t[1:])) <= 0.025 + 1e-12
    rows = profile_rows(t, PLOT_PROFILES)
    assert 1 < len(rows) <= PLOT_PROFILES and rows[-1] == 200 and 0 not in rows


def test_simulate_times_must_be_a_sequence():
    from pneugym.errors import ParameterError
    from pneugym.fluid.simulate import simulate

    with pytest.raises(ParameterError, match="times must be a sequence of seconds"):
        simulate(times="1,2")


# --- bounds (checked before anything is allocated) -------------------------------------------

def test_output_sizes_are_bounded_with_the_limit_in_the_message():
    import numpy as np

    from pneugym.errors import ParameterError
    from pneugym.fluid.simulate import MAX_OUTPUT_TIMES, check_output_times, simulate

    limit = f"at most {MAX_OUTPUT_TIMES} output times.*got {MAX_OUTPUT_TIMES + 1}"
    with pytest.raises(ParameterError, match=limit):
        check_output_times(np.arange(1.0, MAX_OUTPUT_TIMES + 2))
    with pytest.raises(ParameterError, match=r"<= 1e\+06 s"):
        simulate(times=[1e9])
    with pytest.raises(ParameterError, match="10000 bladders x 101 cells = 1010000 cells; at most 100000"):
        simulate(BladderActuator(n_bladders=10_000), cells_per_channel=100)


def test_chain_bench_links_are_bounded(capsys):
    assert main(["chain-bench", "--links", "100000"]) == 2
    err = capsys.readouterr().err
    assert "links" in err and "1000" in err and "100000" in err
    assert main(["chain-bench", "--sizes", "320by240"]) == 2
    assert "WxH" in capsys.readouterr().err


# --- output paths: checked before the work, one line for an OS error -------------------------

@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if the simulation runs: a bad output must be refused before it."""
    import pneugym.fluid.simulate as fs

    def boom(*a, **k):
        raise AssertionError("the simulation ran before the output path was checked")

    monkeypatch.setattr(fs, "simulate", boom)


def _bad_paths(tmp_path):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    return {"empty": ("", "needs a file name"), "a folder": (str(tmp_path), "is a folder"),
            "long name": (str(tmp_path / ("n" * 300 + ".json")), "at most"),
            "under a file": (str(a_file / "r.json"), "is a file, not a folder"),
            "in /proc": ("/proc/x/b.json", "cannot create the folder")}


@pytest.mark.parametrize("case", ["empty", "a folder", "long name", "under a file", "in /proc"])
@pytest.mark.parametrize("option", ["--json", "--csv", "--plot"])
def test_simulate_refuses_a_bad_output_before_running(tmp_path, capsys, no_simulation, case, option):
    path, words = _bad_paths(tmp_path)[case]
    assert main(["simulate", option, path]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and option in err[0] and words in err[0], err


def test_prepare_output_creates_folders_and_probes(tmp_path):
    from pneugym.outputs import prepare_output

    p = prepare_output(tmp_path / "x" / "y" / "r.json", "--json")
    assert p.parent.is_dir() and list(p.parent.iterdir()) == []  # the probe is gone
    d = prepare_output(tmp_path / "d1" / "d2", "--out", kind="dir")
    assert d.is_dir()
    from pneugym.errors import ParameterError

    p.write_text("1")
    with pytest.raises(ParameterError, match="--out .* is a file; give a folder"):
        prepare_output(p, "--out", kind="dir")


def test_atomic_write_leaves_the_old_file_when_the_write_fails(tmp_path):
    import errno

    from pneugym.outputs import atomic_output

    target = tmp_path / "r.json"
    target.write_text("old")
    with pytest.raises(OSError):
        with atomic_output(target) as tmp:
            tmp.write_text("half")
            raise OSError(errno.ENOSPC, "No space left on device", str(tmp))
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_an_os_error_while_writing_is_one_line_naming_the_path(tmp_path, monkeypatch, capsys):
    import errno

    import pneugym.outputs as out

    def full_disk(path, text):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(out, "write_text", full_disk)
    js = tmp_path / "r.json"
    assert main(["simulate", "--json", str(js), "--times", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"pneugym simulate: error: {js}: No space left on device"]


@pytest.mark.parametrize("argv, words", [
    (["bench", "fluid", "--json", "/proc/x/b.json", "--size", "tiny"], "--json '/proc/x/b.json'"),
    (["bench", "env", "--plot", "", "--size", "tiny"], "--plot needs a file name"),
    (["bench", "fluid", "--plot", "{tmp}/p.txt", "--size", "tiny"], "--plot must end in"),
    (["bench", "stress", "--json", "{tmp}", "--cases", "1"], "--json '{tmp}' is a folder"),
    (["reproduce", "fig4", "--out", "{tmp}/file.txt"], "--out '{tmp}/file.txt' is a file"),
    (["experiment", "valve", "--out", "{tmp}/file.txt"], "--out '{tmp}/file.txt' is a file"),
    (["experiment", "valve", "--video", "{tmp}/v.avi"], "--video must end in"),
    (["experiment", "sweep", "--param", "supply_time", "--values", "0.1", "--out", "{tmp}/file.txt"],
     "--out '{tmp}/file.txt' is a file"),
])
def test_every_command_checks_its_outputs_before_the_work(tmp_path, monkeypatch, capsys, argv, words):
    import pneugym.bench.env as benv
    import pneugym.bench.fluid as bfluid
    import pneugym.bench.stress as bstress
    import pneugym.experiments.reproduce as rep
    import pneugym.experiments.sweep as sw
    import pneugym.experiments.valve as valve

    def boom(*a, **k):
        raise AssertionError("the work started before the outputs were checked")

    for mod, name in ((bfluid, "measure"), (benv, "measure"), (bstress, "random_case"),
                      (rep, "reproduce"), (valve, "run_valve"), (sw, "run_sweep")):
        monkeypatch.setattr(mod, name, boom)
    (tmp_path / "file.txt").write_text("x")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words.replace("{tmp}", str(tmp_path)) in err[0], err


def test_a_slow_solver_warm_up_says_it_is_compiling_once(monkeypatch, capsys):
    """A cold numba cache compiles for ~20 s: say so on stderr, once; a warm one says nothing."""
    import time

    import pneugym.commands._options as opts
    import pneugym.fluid._kernel as kernel

    monkeypatch.setattr(opts, "COMPILE_NOTICE_AFTER_S", 0.05)
    monkeypatch.setattr(kernel, "warm_up", lambda: time.sleep(0.5))
    opts.warm_up_solver("auto")
    assert capsys.readouterr().err == "compiling the solver (first run only, ~20 s)...\n"
    monkeypatch.setattr(kernel, "warm_up", lambda: None)
    opts.warm_up_solver("auto")
    opts.warm_up_solver("reference")
    time.sleep(0.1)
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("argv, words", [
    (["rollout", "--plot", "{tmp}/file.txt/p.png"], "is a file, not a folder"),
    (["rollout", "--plot", "{tmp}/p.txt"], "--plot must end in"),
    (["rollout", "--video", "{tmp}"], "--video must end in"),
    (["rollout", "--video", "/proc/x/v.mp4"], "--video '/proc/x/v.mp4'"),
])
def test_rollout_checks_its_outputs_before_the_episode(tmp_path, monkeypatch, capsys, argv, words):
    """A rollout must not run an episode whose video or plot cannot be written."""
    import gymnasium

    def boom(*a, **k):
        raise AssertionError("the episode started before the outputs were checked")

    monkeypatch.setattr(gymnasium, "make", boom)
    (tmp_path / "file.txt").write_text("x")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words.replace("{tmp}", str(tmp_path)) in err[0], err


def test_rollout_writes_its_plot_and_video_atomically(tmp_path):
    """The rollout's files appear whole, under their own names, with no temporary left over."""
    plot, video = tmp_path / "sub" / "r.png", tmp_path / "v.gif"
    assert main(["rollout", "--policy", "static", "--steps", "3", "--plot", str(plot),
                 "--video", str(video)]) == 0
    assert plot.stat().st_size > 0 and video.stat().st_size > 0
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["r.png", "v.gif"]


@pytest.mark.parametrize("change, words", [
    (lambda s: s["grid"].update(cells=float("nan")), "settings.grid.cells must be an integer"),
    (lambda s: s["grid"].update(cells="20"), "settings.grid.cells must be an integer"),
    (lambda s: s["grid"].update(cells=51), "settings.grid.cells = 51 but the recorded grid has 50 cells"),
    (lambda s: s.update(extra=1), "settings: unknown field(s) 'extra'"),
    (lambda s: s["solver"].update(extra=1), "settings.solver: unknown field(s) 'extra'"),
    (lambda s: s["actuator"].update(lenght=1), "settings.actuator: unknown field(s) 'lenght'"),
    (lambda s: s.pop("times"), "settings: missing field(s) times"),
])
def test_a_fluid_rerun_refuses_garbage_as_a_network_rerun_does(tmp_path, capsys, change, words):
    """The one-actuator --rerun checks its settings as the network one does: an unknown or
    missing field, or a recorded cell count that the grid does not have, is one line."""
    js = tmp_path / "r.json"
    assert main(["simulate", "--json", str(js), "--times", "0.01"]) == 0
    data = json.loads(js.read_text())
    change(data["settings"])
    js.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["simulate", "--rerun", str(js)]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1
