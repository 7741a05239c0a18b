"""The compiled and the reference network stepper behind ``simulate --network``, ``experiment
valve/sweep --network`` (docs/network.md, "Running a network"): they agree to round-off, a
run repeats bit for bit on the backend it records, and a sweep's points of one topology run
as one compiled batch that equals running each point alone.

Each test names the law or contract it checks. The networks are small (a 3-bladder actuator
behind an orifice and a short tube) and the runs 50 ms, so the module stays fast.
"""

import json

import numpy as np
import pytest
from _nettools import P_SRC, small_network

from pneugym.cli import main
from pneugym.errors import ParameterError
from pneugym.experiments.network import NetworkValveConfig, run_network_valve_batch
from pneugym.experiments.schedule import Schedule
from pneugym.experiments.sweep import ResultStore, grid_points, point_key, run_sweep, sweep_units
from pneugym.network import Node, network_to_dict
from pneugym.network.simulate import NetworkRunSettings, simulate_network, simulate_networks

#: The kernel's agreement with the reference (test_network_kernel.py): 1e-8 of 1 bar.
ROUND_OFF_PA = 1e-8 * P_SRC
RUN = ["--duration", "0.05", "--dt-out", "0.01"]
SCHED = Schedule.parse("supply:0.05")
SERIES = ("nodes", "bladders", "channel_ends", "valve_flows", "sensors", "inflows")
SAME_WORK = ("steps", "rejected", "newton_iterations", "max_newton_per_step")






def _simulate(tmp_path, name, *argv):
    js = tmp_path / f"{name}.json"
    assert main(["simulate", *argv, "--json", str(js)]) == 0
    return json.loads(js.read_text())


def _keys(d, depth=2):
    """The nested key structure of a JSON dict (to compare the fields of two outputs)."""
    if not isinstance(d, dict) or depth == 0:
        return None
    return {k: _keys(v, depth - 1) for k, v in d.items()}


def _without_timing(d):
    d = dict(d)
    d.pop("solver_seconds")
    return d


@pytest.mark.parametrize("fixed", [[], ["--fixed-step", "1e-3"]], ids=["adaptive", "fixed"])
def test_both_backends_give_the_same_fields_and_agree_to_round_off(tmp_path, net_file, fixed):
    """The compiled kernel transcribes the reference (same SDIRK2 steps, Newton iterations and
    verdicts), so the two runs have the same JSON fields, the same accepted and rejected
    steps, and every pressure and flow within the kernel's round-off (1e-8 of the source
    pressure); gas - inflow is conserved by both (<= 1e-12 of the gas)."""
    ref = _simulate(tmp_path, "ref", "--network", str(net_file), *RUN, *fixed, "--backend", "reference")
    cmp = _simulate(tmp_path, "cmp", "--network", str(net_file), *RUN, *fixed)  # compiled is the default
    assert (ref["backend"], cmp["backend"]) == ("reference", "compiled")
    assert (ref["settings"]["run"]["backend"], cmp["settings"]["run"]["backend"]) == ("reference", "compiled")
    # the same fields; final_state is each stepper's own state (see the --state test)
    assert _keys(dict(ref, final_state=None)) == _keys(dict(cmp, final_state=None))
    assert {k: ref["stats"][k] for k in SAME_WORK} == {k: cmp["stats"][k] for k in SAME_WORK}
    assert ref["stats"]["steps"] >= 40 and ref["stats"]["newton_iterations"] > 0
    assert ref["t"] == cmp["t"] and ref["positions"] == cmp["positions"]
    for key in SERIES:
        for name in ref[key]:
            a, b = np.asarray(ref[key][name]), np.asarray(cmp[key][name])
            pressure = key in ("nodes", "bladders", "channel_ends") or name == "p_tip"
            # flows (Pa m^3/s) and inflows (Pa m^3): the same relative round-off
            tol = ROUND_OFF_PA if pressure else 1e-8 * float(np.max(np.abs(a)))
            assert np.max(np.abs(a - b)) <= tol, (key, name)
    gas_ref, gas_cmp = np.asarray(ref["gas"]), np.asarray(cmp["gas"])
    assert np.max(np.abs(gas_ref - gas_cmp)) <= 1e-8 * gas_ref[0]
    assert max(ref["mass_balance_error"], cmp["mass_balance_error"]) <= 1e-12
    assert np.asarray(ref["bladders"]["act"])[-1].max() > 0.1 * P_SRC  # compared on a real fill


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_a_rerun_repeats_bit_for_bit_on_the_recorded_backend(tmp_path, net_file, backend):
    """--rerun reads the backend from the JSON's settings and repeats the run there: every
    number the same bits (solver time aside). A JSON recorded before backends were recorded
    (no settings.run.backend) reruns on the reference, the only stepper there was."""
    first = _simulate(tmp_path, "first", "--network", str(net_file), *RUN, "--backend", backend)
    again = _simulate(tmp_path, "again", "--rerun", str(tmp_path / "first.json"))
    assert again["backend"] == backend
    assert _without_timing(first) == _without_timing(again)
    if backend == "reference":
        old = dict(first, settings=dict(first["settings"], run=dict(first["settings"]["run"])))
        old["settings"]["run"].pop("backend")
        (tmp_path / "old.json").write_text(json.dumps(old))
        older = _simulate(tmp_path, "older", "--rerun", str(tmp_path / "old.json"))
        assert older["backend"] == "reference" and _without_timing(older) == _without_timing(first)


def test_a_rerun_takes_no_backend_and_a_bad_backend_is_one_line(tmp_path, net_file, capsys):
    """--backend would change a recorded run, so --rerun refuses it; a network backend other
    than compiled/reference (auto and numba mean compiled) is refused before any work."""
    _simulate(tmp_path, "first", "--network", str(net_file), *RUN)
    assert main(["simulate", "--rerun", str(tmp_path / "first.json"), "--backend", "reference"]) == 2
    assert "--backend" in capsys.readouterr().err
    assert main(["simulate", "--network", str(net_file), *RUN, "--backend", "fast"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "compiled or reference" in err[0], err
    auto = _simulate(tmp_path, "auto", "--network", str(net_file), *RUN, "--backend", "numba")
    assert auto["backend"] == "compiled"


def test_a_state_continues_on_the_backend_that_saved_it(tmp_path, net_file, capsys):
    """A compiled run's final_state continues a compiled run: 0.03 s then 0.02 s from its
    state ends where one 0.05 s run ends (the same steps from the same state, to round-off);
    the reference stepper refuses that state with one line naming the backend to use."""
    whole = _simulate(tmp_path, "whole", "--network", str(net_file), *RUN)
    _simulate(tmp_path, "first", "--network", str(net_file), "--duration", "0.03", "--dt-out", "0.01")
    second = _simulate(tmp_path, "second", "--network", str(net_file), "--state", str(tmp_path / "first.json"),
                       "--duration", "0.02", "--dt-out", "0.01")
    assert second["t"][-1] == pytest.approx(0.05, abs=1e-12)
    np.testing.assert_allclose(second["bladders"]["act"][-1], whole["bladders"]["act"][-1], rtol=0,
                               atol=ROUND_OFF_PA)
    assert main(["simulate", "--network", str(net_file), "--state", str(tmp_path / "first.json"), *RUN,
                 "--backend", "reference"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "saved by the compiled" in err[0] and "--backend compiled" in err[0], err


def test_a_batch_of_networks_equals_each_network_run_alone():
    """Each copy of a BatchedNetworkStepper takes its own adaptive steps at its own rtol, so
    simulate_networks on three networks of one topology (other tube lengths, orifice sizes
    and tolerances) gives, copy by copy, every number a run of that network alone gives."""
    nets = [small_network(0.1, C=1e-9), small_network(0.3), small_network(0.6, C=4e-9)]
    rtols = [1e-4, 3e-4, 1e-5]
    settings = NetworkRunSettings(duration=0.05, dt_out=0.01)
    batch = simulate_networks(nets, settings, rtol=rtols)
    for net, rtol, res in zip(nets, rtols, batch):
        alone = simulate_network(net, NetworkRunSettings(duration=0.05, dt_out=0.01, rtol=rtol))
        assert _without_timing(res.to_json()) == _without_timing(alone.to_json())
    assert batch[0].stats != batch[2].stats  # the copies did take their own steps
    with pytest.raises(ParameterError, match="another topology"):
        simulate_networks([small_network(cells=8), small_network(cells=6)], settings)
    with pytest.raises(ParameterError, match="compiled backend"):
        simulate_networks(nets, NetworkRunSettings(duration=0.05, backend="reference"))


def _config(**kw):
    return NetworkValveConfig(network_to_dict(small_network()), dt_out=0.01, **kw)


def _metrics(rep):
    return {r["key"]: r["metrics"] for r in rep.records}


def test_a_network_sweep_runs_one_batch_equal_to_per_point_runs(tmp_path):
    """The points of a sweep of the tube's length and the orifice's C share one topology, so
    they run as ONE compiled batch; each point's metrics are bit for bit those of the same
    point run alone (compiled), and within round-off of the reference stepper's (response
    times within 1e-9 s, the same step counts)."""
    points = grid_points([("line.length", [0.1, 0.4]), ("orifice.C", [1e-9, 4e-9])])
    batched = run_sweep(points, _config(), SCHED, tmp_path / "b.jsonl", workers=1, progress=False)
    alone = run_sweep(points, _config(), SCHED, tmp_path / "a.jsonl", workers=1, progress=False, batch=False)
    ref = run_sweep(points, _config(backend="reference"), SCHED, tmp_path / "r.jsonl", workers=1,
                    progress=False)
    assert (batched.batches, batched.batched) == ([4], 4)
    assert (alone.batches, alone.batched, ref.batches, ref.batched) == ([], 0, [], 0)
    assert all(r["batch"]["size"] == 4 and r["error"] is None for r in batched.records)
    assert _metrics(batched) == _metrics(alone)
    responses = [m["response_s"] for m in _metrics(batched).values()]
    assert len(set(responses)) == 4  # the parameters do change the run
    for key, m in _metrics(ref).items():
        got = _metrics(batched)[key]
        assert abs(got["response_s"] - m["response_s"]) <= 1e-9
        assert (got["steps"], got["rejected"]) == (m["steps"], m["rejected"])


def test_points_of_other_cell_counts_run_in_separate_batches_or_alone(tmp_path):
    """A batch needs equal cell counts: a sweep of the tube's cells runs its points one by
    one; crossed with a length, each cell count's points form their own batch."""
    cells = run_sweep(grid_points([("line.cells", [4, 8])]), _config(), SCHED, tmp_path / "c.jsonl", workers=1,
                      progress=False)
    assert (cells.batches, cells.batched) == ([], 0)
    assert all("batch" not in r and r["error"] is None for r in cells.records)
    points = grid_points([("line.cells", [4, 8]), ("line.length", [0.1, 0.4])])
    both = run_sweep(points, _config(), SCHED, tmp_path / "b.jsonl", workers=1, progress=False)
    assert (both.batches, both.batched) == ([2, 2], 4)
    units = sweep_units([(point_key(p), p) for p in points], _config(), SCHED)
    assert [sorted({p["line.cells"] for _, p in u}) for u in units] == [[4], [8]]
    # two workers: each batch is split so both work (one compiled batch per worker)
    assert [len(u) for u in sweep_units([(point_key(p), p) for p in points[:2]], _config(), SCHED, 2)] == [1, 1]


def test_the_batch_key_leaves_out_parameters_only():
    """Runs share a batch key when only numbers that are parameters differ (lengths, C, the
    gas); a cell count, a zero node volume, another schedule or the reference backend each
    give another key (None for the reference: it never batches)."""
    from pneugym.experiments.network import batch_key

    def key(net, sched=SCHED, **kw):
        return batch_key(sched, NetworkValveConfig(network_to_dict(net), **kw))

    net = small_network()
    other = small_network(0.7, C=5e-9)
    other.gas = type(other.gas)(viscosity=1.9e-5)
    assert key(net) == key(other)
    assert key(net) != key(small_network(cells=6))
    zero = small_network()
    zero.components["manifold"] = Node("manifold", 0.0)
    assert key(net) != key(zero)
    assert key(net) != key(net, Schedule.parse("supply:0.04"))
    assert key(net, backend="reference") is None


def test_a_batched_sweep_resumes_and_a_failed_batch_runs_its_points_alone(tmp_path, monkeypatch):
    """Batches keep the sweep's contracts: max_points stops after a batch of that many, a
    rerun skips the recorded points and batches the rest; a batch whose solve fails runs
    its points one by one, each recording its own outcome."""
    import pneugym.experiments.sweep as sw

    points = grid_points([("line.length", [0.1, 0.2, 0.3, 0.4])])
    path = tmp_path / "s.jsonl"
    first = run_sweep(points, _config(), SCHED, path, workers=1, progress=False, max_points=2)
    assert (first.computed, first.batches) == (2, [2])
    rest = run_sweep(points, _config(), SCHED, path, workers=1, progress=False)
    assert (rest.computed, rest.skipped, rest.batches) == (2, 2, [2])
    assert len(ResultStore(path).load()) == 4

    def fails(runs):
        raise ParameterError("one copy failed")

    monkeypatch.setattr(sw, "run_network_valve_batch", fails)
    fallback = run_sweep(points, _config(), SCHED, tmp_path / "f.jsonl", workers=1, progress=False)
    assert fallback.batches == [4] and fallback.batched == 0 and fallback.computed == 4
    assert all(r["error"] is None and "batch" not in r for r in fallback.records)
    assert _metrics(fallback) == _metrics(rest)  # the points alone give what the batches gave


def test_a_batch_of_valve_runs_needs_one_duration_and_the_compiled_backend():
    """run_network_valve_batch runs one sampling for all: other durations, or the reference
    backend, are refused with a ParameterError naming what must agree."""
    with pytest.raises(ParameterError, match="compiled backend and one duration"):
        run_network_valve_batch([(SCHED, _config()), (Schedule.parse("supply:0.04"), _config())])
    with pytest.raises(ParameterError, match="compiled backend"):
        run_network_valve_batch([(SCHED, _config(backend="reference"))] * 2)


def test_cli_sweep_says_how_its_points_ran(tmp_path, net_file, capsys):
    """experiment sweep --network prints and records (sweep.json) how many points ran in
    compiled batches and how many alone; --no-batch and --backend reference run them one by
    one; --no-batch without --network is refused."""
    base = ["experiment", "sweep", "--network", str(net_file), "--schedule", "supply:0.05", "--dt-out", "0.01",
            "--param", "line.length", "--values", "0.1,0.3,0.5", "--workers", "1", "--no-progress", "--no-plots"]
    assert main([*base, "--out", str(tmp_path / "b")]) == 0
    assert "compiled: 3 in 1 compiled batch(es) of 3, 0 one by one" in capsys.readouterr().out
    d = json.loads((tmp_path / "b" / "sweep.json").read_text())
    assert (d["batches"], d["points_in_batches"], d["points_alone"]) == ([3], 3, 0)
    assert main([*base, "--out", str(tmp_path / "n"), "--no-batch"]) == 0
    assert "compiled: one by one" in capsys.readouterr().out
    assert main([*base, "--out", str(tmp_path / "r"), "--backend", "reference"]) == 0
    assert "reference: one by one" in capsys.readouterr().out
    assert main(["experiment", "sweep", "--param", "supply_time", "--values", "0.1", "--no-batch",
                 "--out", str(tmp_path / "x")]) == 2
    assert "--no-batch go with --network" in capsys.readouterr().err
