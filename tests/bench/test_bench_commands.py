"""``pneugym bench fluid|env|stress`` at the tiny size: they run and write valid JSON and PNG.

Nothing timed is asserted (the numbers depend on the machine and its load); the checks are
on structure, on finiteness, and on the one correctness property a benchmark relies on:
the scipy peer solves the same discretisation as the stepper.
"""

from __future__ import annotations

import json
import math
import sys
import types

import pytest

from pneugym.cli import main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert 1_000 < len(data) < 200_000
    from matplotlib.image import imread

    assert imread(str(path)).ndim == 3


def _finite_nonneg(v):
    return isinstance(v, (int, float)) and v >= 0


def test_bench_fluid_tiny(tmp_path, capsys):
    js, png, md = tmp_path / "f.json", tmp_path / "f.png", tmp_path / "f.md"
    assert main(["bench", "fluid", "--size", "tiny", "--json", str(js), "--plot", str(png),
                 "--markdown", str(md), "--no-progress"]) == 0
    assert "| headline | measured | target |" in md.read_text()
    assert "speedup vs best scipy" in capsys.readouterr().out
    d = json.loads(js.read_text())
    _check_png(png)
    assert d["benchmark"] == "fluid" and d["size"] == "tiny"
    assert d["machine"]["cpu_count"] >= 1
    assert "speedup_vs_scipy_at_1e-4" in d
    methods = {p["method"] for p in d["points"]}
    assert "pneugym" in methods and any(m.startswith("scipy-") for m in methods)
    ok = [p for p in d["points"] if p["status"] == "ok"]
    assert ok
    for p in ok:
        assert p["wall_s"] > 0
        assert _finite_nonneg(p["error_temporal"]) and _finite_nonneg(p["error_total"])
        assert p["problem"] in d["problems"] and p["cells"] > 0
    for name, prob in d["problems"].items():
        # the peer's discretisation is the stepper's: Radau and the stepper agree to their
        # tolerances (1e-6 at this size), far below any error a benchmark point reports
        assert prob["radau_check"]["status"] == "ok"
        assert prob["radau_check"]["max_difference"] < 1e-5, name
        assert _finite_nonneg(prob["total_reference"]["estimated_error"])
    loop = d["control_loop"]
    assert loop["steps"] == 6 and loop["radau_check"]["max_difference"] < 1e-5
    for w in d["cost_vs_cells"]["stepper_work_split"].values():
        assert len(w["cells"]) == len(w["steps"]) >= 2 and all(s > 0 for s in w["steps"])
        assert math.isfinite(w["slope_per_flux_evaluation"])
    assert all(_finite_nonneg(p["error"]) for p in loop["points"] if p["status"] == "ok")
    cells = d["cost_vs_cells"]
    assert {p["model"] for p in cells["points"]} == {"resolved", "longwave"}
    assert "resolved/pneugym" in cells["loglog_slope"]
    head = d["headline"]
    assert head["reruns"]["rounds"] >= 1
    assert head["reruns"]["fig4_default_settings"]["stepper_best_s"] > 0
    for key in ("speedup_vs_scipy_at_1e-4", "control_loop_speedup_vs_scipy_at_1e-4",
                "cost_slope_cells", "targets_met", "fig4_stepper_default_settings"):
        assert key in head


def test_bench_env_tiny(tmp_path, capsys):
    js, png, md = tmp_path / "e.json", tmp_path / "e.png", tmp_path / "e.md"
    assert main(["bench", "env", "--size", "tiny", "--json", str(js), "--plot", str(png),
                 "--markdown", str(md), "--no-progress"]) == 0
    assert "| PneuGym/BendReach-v0 |" in md.read_text()
    assert "steps/s" in capsys.readouterr().out
    d = json.loads(js.read_text())
    _check_png(png)
    ids = {r["env_id"] for r in d["single"]}
    assert ids == {"PneuGym/BendReach-v0", "PneuGym/ValveReach-v0", "PneuGym/Track-v0",
                   "PneuGym/ArmReach-v0", "PneuGym/BendReachUncertain-v0", "Reacher-v5", "Pusher-v5",
                   "InvertedPendulum-v5"}
    assert all(r["steps_per_s"] > 0 for r in d["single"] + d["bladders"])
    assert all(r["env_steps_per_s"] > 0 for r in d["vector"])
    assert {r["num_envs"] for r in d["vector"] if r["env_id"].startswith("PneuGym/")} >= {1}
    assert all(r["tracemalloc_peak_mib"] > 0 for r in d["memory"])
    assert {(r["n_bladders"], r["model"]) for r in d["bladders"]} >= {(5, "resolved")}
    assert all(r["cells"] > 0 and r["fluid_work_per_step"]["steps"] >= 0 for r in d["bladders"])
    # work per step is a difference of the episode counters: a few internal steps, not hundreds
    assert all(0 < r["fluid_work_per_step"]["steps"] < 100 for r in d["bladders"])
    prof = d["profile"]
    assert prof["top_by_tottime"] and prof["top_by_cumtime"]
    assert all({"function", "ncalls", "tottime_s", "cumtime_s"} <= set(t) for t in prof["top_by_tottime"])
    acc = d["accuracy"]
    assert {p["model"] for p in acc["points"] if p["default"]} == {"resolved", "longwave"}
    for p in acc["points"]:
        for key in ("total_error", "temporal_error", "spatial_error"):
            assert 0 < p[key] < 1e-2, (p["model"], key)
        assert p["us_per_control_step"] > 0 and p["work_per_control_step"]["steps"] > 0
    assert all(r["reference_check"] < 1e-3 for r in acc["references"].values())
    assert acc["model_gap"]["max"] > acc["model_gap"]["mean"] > 0
    assert set(d["headline"]["default_fluid_error"]) == {"resolved", "longwave"}
    assert "Fluid accuracy of the reach tasks" in md.read_text()


def test_bench_stress_delegates(monkeypatch, capsys):
    import pneugym.bench

    seen = {}
    fake = types.ModuleType("pneugym.bench.stress")
    fake.add_arguments = lambda p: p.add_argument("--cases", type=int, default=7)
    fake.run = lambda args: seen.setdefault("cases", args.cases) and 0
    monkeypatch.setitem(sys.modules, "pneugym.bench.stress", fake)
    monkeypatch.setattr(pneugym.bench, "stress", fake, raising=False)
    assert main(["bench", "stress", "--cases", "3"]) == 0
    assert seen == {"cases": 3}


def test_bench_stress_missing_module_says_so(monkeypatch, capsys):
    import pneugym.bench

    monkeypatch.setitem(sys.modules, "pneugym.bench.stress", None)  # import raises ImportError
    monkeypatch.delattr(pneugym.bench, "stress", raising=False)
    assert main(["bench", "stress"]) == 1
    assert "pneugym.bench.stress" in capsys.readouterr().err


def test_bench_needs_a_subcommand(capsys):
    with pytest.raises(SystemExit) as e:
        main(["bench"])
    assert e.value.code == 2
