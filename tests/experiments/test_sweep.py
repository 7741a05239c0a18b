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
from pneugym.experiments.sweep import (ResultStore, grid_points, parse_values, point_key,
                                       ray_available, run_sweep)

CFG = ValveConfig(bladders=4, dt_out=0.02)
SCHED = Schedule.parse("open:0.3,hold:0.3")
POINTS = grid_points([("open_time", [0.1, 0.2, 0.3]), ("pi_E", [0.5, 2.0])])


def test_parse_values():
    assert parse_values("open_time", "0.1, 0.2,0.5") == [0.1, 0.2, 0.5]
    assert parse_values("pi_E", "geom:1,100,3") == pytest.approx([1, 10, 100])
    assert parse_values("hold_time", "lin:0,1,5") == pytest.approx([0, 0.25, 0.5, 0.75, 1])
    assert parse_values("N", "10,30") == [10, 30]
    assert parse_values("model", "resolved,longwave") == ["resolved", "longwave"]
    assert parse_values("conductance", "ideal,1e-15") == ["ideal", 1e-15]


@pytest.mark.parametrize("name, text, match", [
    ("bogus", "1", "unknown sweep parameter"),
    ("bladders", "10,12.5", "integers"),
    ("open_time", "0.1,,0.2", "empty entry"),
    ("open_time", "a,b", "numbers"),
    ("pi_E", "geom:0,10,3", "A, B > 0"),
    ("pi_E", "lin:1,2", "two numbers and a count"),
    ("open_time", "inf", "finite"),
])
def test_bad_values_raise(name, text, match):
    with pytest.raises(ParameterError, match=match):
        parse_values(name, text)


def test_grid_is_the_product_without_duplicates():
    pts = grid_points([("open_time", [0.1, 0.2, 0.1]), ("N", [3, 4])])
    assert pts == [{"open_time": 0.1, "bladders": 3}, {"open_time": 0.1, "bladders": 4},
                   {"open_time": 0.2, "bladders": 3}, {"open_time": 0.2, "bladders": 4}]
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
        fh.write('{"key": "{\\"open_time\\": 0.2')  # a kill in the middle of a write
    rep = run_sweep(POINTS[:3], CFG, SCHED, path, workers=1, progress=False)
    assert rep.skipped == 2 and rep.computed == 1
    text = path.read_text()
    assert text.startswith(good) and len(text.splitlines()) == 3


def test_results_of_another_base_are_refused(tmp_path):
    path = tmp_path / "s.jsonl"
    run_sweep(POINTS[:1], CFG, SCHED, path, workers=1, progress=False)
    other = Schedule.parse("open:0.3,hold:0.5")
    with pytest.raises(ParameterError, match="another base"):
        run_sweep(POINTS[:1], CFG, other, path, workers=1, progress=False)
    rep = run_sweep(POINTS[:1], CFG, other, path, workers=1, progress=False, fresh=True)
    assert rep.computed == 1


def test_killed_cli_sweep_resumes_without_recomputing(tmp_path):
    """Run the CLI, SIGKILL it after its first finished point, resume, check the file."""
    out = tmp_path / "sw"
    args = ["experiment", "sweep", "--param", "pi_E", "--values", "0.5,1,2,4", "--schedule",
            "open:20", "--bladders", "30", "--workers", "1", "--out", str(out), "--no-progress",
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
    assert main(["experiment", "sweep", "--param", "open_time", "--values", "0.1,0.2",
                 "--param2", "N", "--values2", "3,4", "--schedule", "open:0.1,hold:0.2",
                 "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    table = json.loads((out / "sweep.json").read_text())
    assert table["metric"] == "final_heading_deg" and len(table["points"]) == 4
    assert (out / "sweep.png").stat().st_size > 1000
    assert "4 computed" in capsys.readouterr().out
    assert main(["experiment", "sweep", "--param", "open_time", "--values", "0.1",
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

    def wait(self, refs, num_returns=1):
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
