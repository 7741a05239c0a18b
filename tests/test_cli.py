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
    from pneugym.cli import build_parser

    args = build_parser().parse_args(["simulate"])
    a, g = BladderActuator(), Gas()
    assert (args.length, args.bladders, args.r_channel, args.r_bladder) == (a.length, a.n_bladders, a.r_channel, a.r_bladder)
    assert (args.wall, args.youngs) == (a.w_channel, a.youngs) and a.w_channel == a.w_bladder
    assert (args.viscosity, args.p_atm) == (g.viscosity, g.p_atm)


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
