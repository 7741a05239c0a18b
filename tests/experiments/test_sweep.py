"""Sweeps: value parsing, parallel == serial, resume without recomputation, Ray."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from pneugym.cli import main
from pneugym.errors import ParameterError
from pneugym.experiments import Schedule, ValveConfig
from pneugym.experiments.sweep import (
    ResultStore,
    grid_points,
    parse_values,
    point_key,
    ray_available,
    run_point,
    run_sweep,
)

CFG = ValveConfig.from_params(bladders=4, dt_out=0.02)
SCHED = Schedule.parse("supply:0.3,hold:0.3")
POINTS = grid_points([("supply_time", [0.1, 0.2, 0.3]), ("pi_E", [0.5, 2.0])])


def test_parse_values():
    assert parse_values("supply_time", "0.1, 0.2,0.5") == [0.1, 0.2, 0.5]
    assert parse_values("pi_E", "geom:1,100,3") == pytest.approx([1, 10, 100])
    assert parse_values("hold_time", "lin:0,1,5") == pytest.approx([0, 0.25, 0.5, 0.75, 1])
    assert parse_values("N", "10,30") == [10, 30]
    assert parse_values("model", "resolved,longwave") == ["resolved", "longwave"]
    assert parse_values("conductance", "ideal,1e-15") == ["ideal", 1e-15]


@pytest.mark.parametrize("name, text, match", [
    ("bogus", "1", "unknown sweep parameter"),
    ("bladders", "10,12.5", "integers"),
    ("supply_time", "0.1,,0.2", "empty entry"),
    ("supply_time", "a,b", "numbers"),
    ("pi_E", "geom:0,10,3", "A, B > 0"),
    ("pi_E", "lin:1,2", "two numbers and a count"),
    ("supply_time", "inf", "finite"),
])
def test_bad_values_raise(name, text, match):
    with pytest.raises(ParameterError, match=match):
        parse_values(name, text)


def test_grid_is_the_product_without_duplicates():
    pts = grid_points([("supply_time", [0.1, 0.2, 0.1]), ("N", [3, 4])])
    assert pts == [{"supply_time": 0.1, "bladders": 3}, {"supply_time": 0.1, "bladders": 4},
                   {"supply_time": 0.2, "bladders": 3}, {"supply_time": 0.2, "bladders": 4}]
    with pytest.raises(ParameterError, match="swept once"):
        grid_points([("N", [3]), ("bladders", [4])])


def test_bad_point_is_refused_before_anything_runs(tmp_path):
    with pytest.raises(ParameterError, match="no 'vent' phase"):
        run_sweep([{"vent_time": 1.0}], CFG, SCHED, tmp_path / "s.jsonl", workers=1, progress=False)
    assert not (tmp_path / "s.jsonl").exists()


def _metrics(report):
    return {r["key"]: r["metrics"] for r in report.records}


def test_parallel_equals_serial(tmp_path):
    ser = run_sweep(POINTS, CFG, SCHED, tmp_path / "serial.jsonl", workers=1, progress=False)
    par = run_sweep(POINTS, CFG, SCHED, tmp_path / "par.jsonl", workers=2, progress=False)
    assert ser.backend == "serial" and par.backend == "processes"
    assert ser.computed == par.computed == len(POINTS)
    assert _metrics(ser) == _metrics(par)  # bit for bit: the points are deterministic
    assert len({r["pid"] for r in par.records}) >= 1 and all(
        r["pid"] != os.getpid() for r in par.records)
    # the final bend grows with the open time, and the order of records is the request order
    assert [r["params"] for r in ser.records] == POINTS
    h = ser.values("final_heading_deg")
    assert h[0] < h[2] < h[4]


def test_resume_skips_finished_points(tmp_path):
    path = tmp_path / "s.jsonl"
    seen = []
    first = run_sweep(POINTS, CFG, SCHED, path, workers=1, progress=False, max_points=2,
                      on_record=seen.append)
    assert first.computed == 2 and len(first.records) == 2
    before = {r["key"]: (r["finished_at"], r["pid"]) for r in ResultStore(path).load().values()}
    again = []
    second = run_sweep(POINTS, CFG, SCHED, path, workers=2, progress=False, on_record=again.append)
    assert second.skipped == 2 and second.computed == len(POINTS) - 2
    assert {r["key"] for r in again}.isdisjoint(before)  # nothing finished is recomputed
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert len(lines) == len(POINTS) == len({x["key"] for x in lines})
    for x in lines:
        if x["key"] in before:
            assert (x["finished_at"], x["pid"]) == before[x["key"]]
    third = run_sweep(POINTS, CFG, SCHED, path, workers=2, progress=False)
    assert third.computed == 0 and third.skipped == len(POINTS)


def test_truncated_last_line_is_dropped_and_redone(tmp_path):
    path = tmp_path / "s.jsonl"
    run_sweep(POINTS[:2], CFG, SCHED, path, workers=1, progress=False)
    good = path.read_text()
    with path.open("a") as fh:
        fh.write('{"key": "{\\"supply_time\\": 0.2')  # a kill in the middle of a write
    rep = run_sweep(POINTS[:3], CFG, SCHED, path, workers=1, progress=False)
    assert rep.skipped == 2 and rep.computed == 1
    text = path.read_text()
    assert text.startswith(good) and len(text.splitlines()) == 3


def test_results_of_another_base_are_refused(tmp_path):
    path = tmp_path / "s.jsonl"
    run_sweep(POINTS[:1], CFG, SCHED, path, workers=1, progress=False)
    other = Schedule.parse("supply:0.3,hold:0.5")
    with pytest.raises(ParameterError, match="another base"):
        run_sweep(POINTS[:1], CFG, other, path, workers=1, progress=False)
    rep = run_sweep(POINTS[:1], CFG, other, path, workers=1, progress=False, fresh=True)
    assert rep.computed == 1


def test_killed_cli_sweep_resumes_without_recomputing(tmp_path):
    """Run the CLI, SIGKILL it after its first finished point, resume, check the file."""
    out = tmp_path / "sw"
    args = ["experiment", "sweep", "--param", "pi_E", "--values", "0.5,1,2,4", "--schedule",
            "supply:20", "--bladders", "30", "--workers", "1", "--out", str(out), "--no-progress",
            "--no-plots"]
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.Popen([sys.executable, "-m", "pneugym", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    path = out / "sweep.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_text().count("\n") >= 1:
            break
        time.sleep(0.02)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    before = {r["key"]: r for r in ResultStore(path).load().values()}
    assert 1 <= len(before) <= 4
    print(f"killed after {len(before)} of 4 points")
    assert main(args) == 0
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert len(lines) == 4 == len({x["key"] for x in lines})
    for x in lines:
        if x["key"] in before:
            assert x == before[x["key"]]  # untouched: not recomputed
        else:
            assert x["pid"] == os.getpid()
    table = json.loads((out / "sweep.json").read_text())
    assert [p["params"]["pi_E"] for p in table["points"]] == [0.5, 1.0, 2.0, 4.0]
    delays = [p["metrics"]["delay_s"] for p in table["points"]]
    assert all(d is not None for d in delays)


def test_cli_sweep_two_parameters(tmp_path, capsys):
    out = tmp_path / "sw2"
    assert main(["experiment", "sweep", "--param", "supply_time", "--values", "0.1,0.2",
                 "--param2", "N", "--values2", "3,4", "--schedule", "supply:0.1,hold:0.2",
                 "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    table = json.loads((out / "sweep.json").read_text())
    assert table["metric"] == "final_heading_deg" and len(table["points"]) == 4
    assert (out / "sweep.png").stat().st_size > 1000
    assert "4 computed" in capsys.readouterr().out
    assert main(["experiment", "sweep", "--param", "supply_time", "--values", "0.1",
                 "--param2", "N", "--out", str(out)]) == 2
    assert "go together" in capsys.readouterr().err


class _FakeRay:
    """Just enough of the ray API, run in-process: tests the glue without a cluster."""

    def __init__(self):
        self.calls, self._up = [], False

    def is_initialized(self):
        return self._up

    def init(self, **kwargs):
        self.calls.append(("init", kwargs))
        self._up = True

    def shutdown(self):
        self.calls.append(("shutdown", {}))
        self._up = False

    def put(self, obj):
        return ("ref", obj)

    def get(self, ref):
        return ref[1]

    def wait(self, refs, num_returns=1, timeout=None):  # as ray.wait
        return refs[:num_returns], refs[num_returns:]

    def remote(self, **opts):
        def wrap(fn):
            class Remote:
                @staticmethod
                def remote(*args):
                    args = [a[1] if isinstance(a, tuple) and a and a[0] == "ref" else a for a in args]
                    return ("ref", fn(*args))
            return Remote
        return wrap


def test_ray_glue_with_a_fake_ray(tmp_path, monkeypatch):
    fake = _FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    pts = POINTS[:3]
    rep = run_sweep(pts, CFG, SCHED, tmp_path / "r.jsonl", workers=2, ray="local", progress=False)
    ser = run_sweep(pts, CFG, SCHED, tmp_path / "s.jsonl", workers=1, progress=False)
    assert rep.backend == "ray" and rep.computed == 3 and _metrics(rep) == _metrics(ser)
    assert fake.calls[0] == ("init", {"num_cpus": 2, "include_dashboard": False,
                                      "log_to_driver": False})
    assert fake.calls[-1][0] == "shutdown"
    run_sweep(pts, CFG, SCHED, tmp_path / "r2.jsonl", ray="10.0.0.1:6379", progress=False)
    assert fake.calls[-2][1]["address"] == "10.0.0.1:6379"
    with pytest.raises(ParameterError, match="local, auto or HOST:PORT"):
        run_sweep(pts, CFG, SCHED, tmp_path / "r3.jsonl", ray="somewhere", progress=False)


@pytest.mark.slow  # starting a Ray instance takes 7-30 s on a loaded 2-core machine
@pytest.mark.skipif(not ray_available(), reason="ray is not installed (optional: pip install ray)")
def test_ray_local_equals_serial(tmp_path):
    pts = POINTS[:3]
    ser = run_sweep(pts, CFG, SCHED, tmp_path / "serial.jsonl", workers=1, progress=False)
    ray_rep = run_sweep(pts, CFG, SCHED, tmp_path / "ray.jsonl", workers=2, ray="local",
                        progress=False)
    assert ray_rep.backend == "ray" and ray_rep.computed == 3
    assert _metrics(ser) == _metrics(ray_rep)
    assert point_key(pts[0]) in _metrics(ray_rep)


# --- outputs, locks, failed points, mixing, bad lines, signals --------------------------------

def _lines(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_unknown_metric_is_refused_before_the_sweep(tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["experiment", "sweep", "--param", "supply_time", "--values", "0.1", "--metric", "bogus",
                 "--out", str(out), "--no-progress"]) == 2
    assert "unknown metric 'bogus'; allowed: final_heading_deg" in capsys.readouterr().err
    assert not (out / "sweep.jsonl").exists()


def test_metrics_list_is_the_summary_keys():
    from pneugym.experiments import run_valve
    from pneugym.experiments.valve import METRICS

    cfg = ValveConfig.from_params(bladders=2, dt_out=0.05)
    keys = set(run_valve(Schedule.parse("supply:0.05"), cfg).summary())
    assert set(METRICS) == keys - {"solver_seconds"}


def test_grid_size_is_bounded_before_it_is_built():
    from pneugym.experiments.sweep import MAX_POINTS

    with pytest.raises(ParameterError, match=f"100000 x 100000 = 10000000000 points; at most {MAX_POINTS}"):
        grid_points([("supply_time", range(100_000)), ("hold_time", range(100_000))])


def test_a_second_sweep_into_the_same_file_is_refused_while_the_first_holds_the_lock(tmp_path):
    from pneugym.experiments.sweep import SweepError

    path = tmp_path / "s.jsonl"
    with ResultStore(path).lock():  # another sweep is running
        with pytest.raises(SweepError, match=f"another sweep \\(pid {os.getpid()}\\) is writing"):
            run_sweep(POINTS[:1], CFG, SCHED, path, workers=1, progress=False)
    assert not path.exists()
    assert run_sweep(POINTS[:1], CFG, SCHED, path, workers=1, progress=False).computed == 1  # released


def test_failed_points_are_kept_and_computed_again_with_retry_failed(tmp_path):
    from pneugym.experiments.sweep import base_id

    path = tmp_path / "s.jsonl"
    run_sweep(POINTS[:2], CFG, SCHED, path, workers=1, progress=False)
    lines = _lines(path)
    failed = dict(lines[0], metrics=None, error="SolverError: Newton failed")  # as a failed run writes it
    assert failed["base_id"] == base_id(CFG, SCHED)
    path.write_text(json.dumps(failed) + "\n" + json.dumps(lines[1]) + "\n")
    again = run_sweep(POINTS[:2], CFG, SCHED, path, workers=1, progress=False)
    assert again.computed == 0 and again.records[0]["error"]  # a failure counts as done...
    retry = run_sweep(POINTS[:2], CFG, SCHED, path, workers=1, progress=False, retry_failed=True)
    assert retry.computed == 1 and retry.records[0]["error"] is None  # ...until asked again
    assert retry.records[0]["metrics"] == lines[0]["metrics"]
    assert ResultStore(path).load()[lines[0]["key"]]["error"] is None  # the last line wins


def test_a_sweep_of_other_parameters_is_refused_naming_the_difference(tmp_path, capsys):
    out = tmp_path / "sw"
    base = ["--schedule", "supply:0.1,hold:0.1", "--bladders", "3", "--workers", "1", "--out", str(out),
            "--no-progress", "--no-plots"]
    assert main(["experiment", "sweep", "--param", "supply_time", "--values", "0.1", *base]) == 0
    table = (out / "sweep.json").read_text()
    capsys.readouterr()
    assert main(["experiment", "sweep", "--param", "hold_time", "--values", "0.2", *base]) == 2
    err = capsys.readouterr().err
    assert "parameters supply_time there, hold_time here" in err
    assert (out / "sweep.json").read_text() == table and len(_lines(out / "sweep.jsonl")) == 1
    assert main(["experiment", "sweep", "--param", "supply_time", "--values", "0.1", *base[:-4],
                 "--youngs", "5e6", *base[-4:]]) == 2
    assert "youngs = 10000000.0 there, 5000000.0 here" in capsys.readouterr().err


def test_bad_lines_are_quarantined_not_fatal(tmp_path):
    from pneugym.experiments.sweep import SweepWarning

    path = tmp_path / "s.jsonl"
    run_sweep(POINTS[:3], CFG, SCHED, path, workers=1, progress=False)
    lines = path.read_text().splitlines()
    kept = {json.loads(x)["key"]: json.loads(x) for x in (lines[0], lines[2])}
    path.write_text(lines[0] + "\nnot json at all\n" + "[" * 100_000 + "\n" + lines[2] + "\n")
    with pytest.warns(SweepWarning, match=r"2 unreadable line\(s\) \(line 2, 3\) moved to .*s.jsonl.bad"):
        rep = run_sweep(POINTS[:3], CFG, SCHED, path, workers=1, progress=False)
    assert rep.computed == 1 and rep.skipped == 2  # only the lost point is computed again
    assert (tmp_path / "s.jsonl.bad").read_text().splitlines()[0] == "not json at all"
    recs = _lines(path)
    assert len(recs) == 3 and all(kept[r["key"]] == r for r in recs if r["key"] in kept)


_REAL_RUN_POINT = run_point


def _dies_on_the_second(config, schedule, params, bid=""):
    """run_point, but the worker computing POINTS[1] is killed (as the OOM killer would)."""
    if params == POINTS[1]:
        os.kill(os.getpid(), signal.SIGKILL)
    return _REAL_RUN_POINT(config, schedule, params, bid)


def test_a_dead_worker_is_one_error_that_says_what_was_kept(tmp_path, monkeypatch):
    import pneugym.experiments.sweep as sw
    from pneugym.experiments.sweep import SweepError

    monkeypatch.setattr(sw, "run_point", _dies_on_the_second)
    path = tmp_path / "s.jsonl"
    with pytest.raises(SweepError, match="a worker process died .* are kept in .*s.jsonl"):
        run_sweep(POINTS[:3], CFG, SCHED, path, workers=2, progress=False)
    # what finished before the pool broke (often nothing: the others were queued) is intact
    assert all(r["error"] is None for r in ResultStore(path).load().values())


def test_ray_connection_times_out_with_a_clear_error(tmp_path, monkeypatch):
    import pneugym.experiments.sweep as sw

    class Unreachable(_FakeRay):
        def init(self, **kwargs):
            time.sleep(3)

    monkeypatch.setitem(sys.modules, "ray", Unreachable())
    monkeypatch.setattr(sw, "RAY_CONNECT_TIMEOUT_S", 0.2)
    t0 = time.monotonic()
    with pytest.raises(ParameterError, match="could not start or join Ray at '10.9.9.9:6379' within 0.2 s"):
        run_sweep(POINTS[:1], CFG, SCHED, tmp_path / "r.jsonl", ray="10.9.9.9:6379", progress=False)
    assert time.monotonic() - t0 < 2


def _children(pid):
    """PIDs whose parent is ``pid`` (from /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = open(f"/proc/{d}/stat").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d))
    return out


def _alive(pid):
    """Running (not gone, not a zombie waiting for a reaper)."""
    try:
        stat = open(f"/proc/{pid}/stat").read()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _start_slow_sweep(out):
    # each point samples 6e5 times (> 10 s): the workers are busy when the signal comes
    args = ["experiment", "sweep", "--param", "pi_E", "--values", "0.5,1,2,4", "--schedule", "supply:60",
            "--dt-out", "1e-4", "--bladders", "10", "--workers", "2", "--out", str(out), "--no-progress",
            "--no-plots"]
    proc = subprocess.Popen([sys.executable, "-m", "pneugym", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    workers = []
    while time.monotonic() < deadline and proc.poll() is None and len(workers) < 2:
        time.sleep(0.05)
        workers = _children(proc.pid)
    assert len(workers) == 2, f"the sweep did not start its 2 workers: {proc.poll()}"
    return proc, workers


def _wait_gone(pids, timeout=10):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stopped_sweep_stops_its_workers_and_says_what_was_kept(tmp_path, sig):
    proc, workers = _start_slow_sweep(tmp_path / "sw")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err
    assert f"sweep stopped by {signal.Signals(sig).name}" in err and "run the same command again" in err
    assert "kept in" in err
    assert _wait_gone(workers) == []


def test_a_killed_sweep_leaves_no_orphan_workers(tmp_path):
    proc, workers = _start_slow_sweep(tmp_path / "sw")
    proc.kill()
    proc.wait(timeout=10)
    assert _wait_gone(workers, timeout=5) == []  # PR_SET_PDEATHSIG: they die with the sweep, not
    # after their > 10 s point


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the dropped _Stop
def test_a_stop_signal_that_python_drops_still_stops_the_sweep():
    """Python drops an exception raised in a weakref callback or __del__ (there a signal
    handler's _Stop is only printed as "Exception ignored"): a SIGTERM arriving while a
    SIGINT/SIGTERM-stoppable sweep's parent imports a module got lost that way and the sweep
    ran on. The handler also records the signal, and the runners check it."""
    import pneugym.experiments.sweep as sw

    class SignalsWhileFinalised:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # the handler runs between these bytecodes; its raise is dropped
                pass

    with pytest.raises(sw._Stop) as stop:
        with sw._stop_on_signals():
            obj = SignalsWhileFinalised()
            del obj  # the _Stop raised inside __del__ is dropped by Python
            sw._check_stop()
    assert stop.value.signum == signal.SIGTERM and sw._STOP_REQUESTED == []


def test_the_older_parameter_open_time_is_read_as_supply_time():
    """One vocabulary: ``open_time`` still names the supply phases' duration, with a warning."""
    from pneugym.experiments.sweep import canonical_parameter

    with pytest.warns(FutureWarning, match="'open_time' is now called 'supply_time'"):
        assert canonical_parameter("open_time") == "supply_time"
