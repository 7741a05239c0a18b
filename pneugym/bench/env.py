"""``pneugym bench env``: environment throughput against Gymnasium's own MuJoCo envs.

Measured in one run, with one loop for every environment (seeded random actions from the
action space, ``reset`` when an episode ends, resets inside the timing):

* **single env** steps/s of the PneuGym ids (:data:`PNEU_IDS`) made with
  ``gymnasium.make`` (default wrappers), against ``Reacher-v5``, ``Pusher-v5`` and
  ``InvertedPendulum-v5`` made the same way;
* **vector env** env-steps/s (B x vector steps / s) of the PneuGym vector entry points at
  B = 1, 8, 64, 256 (one batched fluid solve per step), against Gymnasium's ``SyncVectorEnv``
  of the Gymnasium peers at the same B;
* **memory**: peak of traced Python allocations (tracemalloc, env construction + steps; C
  allocations inside MuJoCo are not traced) and, per single env in a fresh subprocess, the
  growth of the resident set size (``ru_maxrss``) from after the imports to after the steps;
* **cost per step against bladders** N = 5, 10, 30, 100 for the resolved and long-wave
  models (the cell count follows: 5N resolved, max(40, 4N) long-wave), with the fluid work
  per step;
* **threads**: the batched vector env (B = 16 BendReach) with the fluid kernel serial
  against numba-parallel (``fluid_parallel``), with 0, 1 and 2 busy-loop processes beside
  it (spawned and always killed by the benchmark), to show what the threaded loop costs
  on a shared machine (see docs/threads.md);
* a **cProfile** of BendReach steps: the top entries by own time and by cumulative time;
* the **fluid accuracy** of the env settings against their cost (error of the bladder
  pressures against a converged solution under random-action inlet streams, both models,
  a few tolerances and grids, and the gap between the two models): see
  :mod:`pneugym.bench.env_accuracy`.

Every timing is the best of ``repeats`` runs (environment construction and the first reset
outside the timer; the fluid kernel is compiled before).
"""

from __future__ import annotations

import cProfile
import io
import json
import math
import os
import pstats
import subprocess
import sys
import time
import tracemalloc
from dataclasses import asdict, dataclass

import numpy as np

from pneugym.bench import _timing as tm
from pneugym.bench.env_accuracy import accuracy_markdown, measure_accuracy
from pneugym.report import figure, markdown_table, save_figure

PNEU_IDS = ("PneuGym/BendReach-v0", "PneuGym/ValveReach-v0", "PneuGym/Track-v0", "PneuGym/ArmReach-v0",
            "PneuGym/BendReachUncertain-v0")
#: Gymnasium's MuJoCo peers: two reach tasks (Reacher: a 2-link arm; Pusher: a 7-DoF arm)
#: and a small control task.
PEER_IDS = ("Reacher-v5", "Pusher-v5", "InvertedPendulum-v5")


@dataclass(frozen=True)
class Size:
    single_steps_pneu: int
    single_steps_peer: int
    batch_sizes: tuple[int, ...]
    vector_env_steps: int          # env-steps per timed vector run (at least 8 vector steps)
    peer_batch_sizes: tuple[int, ...]
    bladders: tuple[int, ...]
    bladder_steps: int
    profile_steps: int
    repeats: int
    memory_steps: int
    rss_subprocess: bool
    thread_vector_steps: int       # vector steps per timed run of the threads table


#: The threads table: batch size and the busy-loop processes run beside it.
THREAD_NUM_ENVS = 16
THREAD_BUSY_PROCESSES = (0, 1, 2)


SIZES = {
    "full": Size(3000, 20000, (1, 8, 64, 256), 20000, (1, 8, 64, 256), (5, 10, 30, 100), 1000,
                 1000, 3, 300, True, 400),
    "quick": Size(600, 4000, (1, 8, 64, 256), 4000, (1, 8, 64), (5, 10, 30, 100), 200, 300, 3,
                  100, True, 120),
    "tiny": Size(20, 50, (1, 4), 16, (1, 2), (5, 10), 10, 10, 1, 5, False, 4),
}


def _import_envs():
    import gymnasium as gym

    import pneugym.envs  # noqa: F401 - registers the PneuGym ids

    return gym


def _single_loop(env, steps: int, seed: int = 0) -> int:
    """``steps`` random steps with resets; returns the number of resets."""
    space = env.action_space
    resets = 0
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(space.sample())
        if terminated or truncated:
            env.reset()
            resets += 1
    return resets


def _vector_loop(envs, steps: int) -> None:
    space = envs.action_space
    for _ in range(steps):
        envs.step(space.sample())


def _make_single(gym, env_id, **kwargs):
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    return env


def _make_vector(gym, env_id, b, **kwargs):
    mode = "vector_entry_point" if env_id.startswith("PneuGym/") else "sync"
    envs = gym.make_vec(env_id, num_envs=b, vectorization_mode=mode, **kwargs)
    envs.reset(seed=0)
    envs.action_space.seed(0)
    return envs


def _time_single(gym, env_id, steps, repeats, **kwargs):
    env = _make_single(gym, env_id, **kwargs)
    _single_loop(env, min(steps, 5))  # first steps (lazy set-up) outside the timing
    wall, resets, runs = tm.best_of(lambda: _single_loop(env, steps), repeats)
    out = {"env_id": env_id, "steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
           "us_per_step": 1e6 * wall / steps, "resets_per_run": resets, "repeats": runs}
    core = getattr(env.unwrapped, "core", None)
    if core is not None:
        out["cells"] = int(core.stepper.n_cells)
        out["n_bladders"] = int(core.n_bladders)
    env.close()
    return out


def _fluid_work_per_step(gym, env_id, steps, **kwargs) -> dict:
    """Average fluid work counters per step over ``steps`` random steps (untimed).

    ``info["fluid_work"]`` counts from the start of the episode, so per-step work is the
    difference between consecutive steps (restarting from the reset ``info``).
    """
    env = gym.make(env_id, **kwargs)
    _, info = env.reset(seed=0)
    env.action_space.seed(0)
    names = list(info["fluid_work"])
    prev = np.array([info["fluid_work"][k] for k in names], dtype=float)
    totals = np.zeros(len(names))
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        now = np.array([info["fluid_work"][k] for k in names], dtype=float)
        totals += now - prev
        prev = now
        if terminated or truncated:
            _, info = env.reset()
            prev = np.array([info["fluid_work"][k] for k in names], dtype=float)
    env.close()
    return {k: float(v) / steps for k, v in zip(names, totals)}


def _traced_peak(fn) -> float:
    """Peak traced Python allocation (MiB) while ``fn`` runs."""
    tracemalloc.start()
    try:
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 2**20


_RSS_SCRIPT = r"""
import json, resource, sys
import gymnasium as gym
import pneugym.envs
from pneugym.fluid._kernel import warm_up


def status(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0  # kB -> MiB
    return None


warm_up()
env_id, steps = sys.argv[1], int(sys.argv[2])
before = status("VmRSS")
env = gym.make(env_id)
env.reset(seed=0)
env.action_space.seed(0)
for _ in range(steps):
    _, _, te, tr, _ = env.step(env.action_space.sample())
    if te or tr:
        env.reset()
after = status("VmRSS")
print(json.dumps({"rss_before_env_mib": before, "rss_after_steps_mib": after,
                  "env_rss_growth_mib": None if before is None else after - before,
                  "peak_rss_mib": status("VmHWM"),
                  "ru_maxrss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""


def _rss_subprocess(env_id: str, steps: int) -> dict:
    env = dict(os.environ)
    try:
        out = subprocess.run([sys.executable, "-c", _RSS_SCRIPT, env_id, str(steps)],
                             capture_output=True, text=True, timeout=300, env=env, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])
    except (subprocess.SubprocessError, ValueError, IndexError) as exc:
        return {"error": f"{type(exc).__name__}: {str(exc)[:200]}"}


def _profile(gym, steps: int, top: int = 15) -> dict:
    env = _make_single(gym, "PneuGym/BendReach-v0")
    _single_loop(env, 5)
    prof = cProfile.Profile()
    prof.enable()
    _single_loop(env, steps)
    prof.disable()
    env.close()
    stats = pstats.Stats(prof)
    total = stats.total_tt

    def rows(key):
        stats.sort_stats(key)
        out = []
        for func in stats.fcn_list[:top]:
            cc, nc, tt, ct, _ = stats.stats[func]
            filename, line, name = func
            short = filename
            site, pkg = "site-packages" + os.sep, "pneugym" + os.sep
            if site in filename:
                short = filename[filename.index(site) + len(site):]
            elif pkg in filename:
                short = filename[filename.index(pkg):]
            out.append({"function": f"{short}:{line}({name})", "ncalls": nc,
                        "tottime_s": tt, "cumtime_s": ct,
                        "tottime_us_per_step": 1e6 * tt / steps,
                        "cumtime_us_per_step": 1e6 * ct / steps})
        return out

    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(top)
    return {"env_id": "PneuGym/BendReach-v0", "steps": steps,
            "profiled_total_s": total, "profiled_us_per_step": 1e6 * total / steps,
            "top_by_tottime": rows("tottime"), "top_by_cumtime": rows("cumulative"),
            "note": "cProfile adds overhead per Python call, so per-step times here exceed the "
                    "unprofiled ones"}


def measure_threads(vector_steps: int = 120, repeats: int = 3, *, num_envs: int = THREAD_NUM_ENVS,
                    busy: tuple[int, ...] = THREAD_BUSY_PROCESSES, progress: bool = False) -> dict:
    """Env-steps/s of the batched BendReach vector env, serial against numba-parallel fluid,
    with 0, 1, 2 ... busy-loop processes beside it.

    The two envs run in turns (best of ``repeats`` each) under the same load, so drifts in
    the machine's load hit both. Returns rows {busy_processes, serial, parallel, ratio,
    load_average} and the numba threading layer and thread count the parallel runs had.
    """
    gym = _import_envs()
    import numba

    envs = {mode: _make_vector(gym, PNEU_IDS[0], num_envs, fluid_parallel=(mode == "parallel"))
            for mode in ("serial", "parallel")}
    try:
        for e in envs.values():
            _vector_loop(e, 3)  # compile and start the thread pool outside the timing
        rows = []
        for n in tm.progress(busy, desc="threads", enabled=progress):
            with tm.busy_cores(n):
                time.sleep(0.5)  # let the scheduler spread the spinners
                best = {mode: math.inf for mode in envs}
                for _ in range(max(1, repeats)):
                    for mode, e in envs.items():
                        t0 = time.perf_counter()
                        _vector_loop(e, vector_steps)
                        best[mode] = min(best[mode], time.perf_counter() - t0)
                load = tm.load_average()
            rate = {mode: num_envs * vector_steps / w for mode, w in best.items()}
            rows.append({"busy_processes": n, "serial_env_steps_per_s": rate["serial"],
                         "parallel_env_steps_per_s": rate["parallel"],
                         "parallel_over_serial": rate["parallel"] / rate["serial"],
                         "load_average": load})
    finally:
        for e in envs.values():
            e.close()
    try:
        layer = numba.threading_layer()
    except ValueError:  # pragma: no cover - no parallel region ran
        layer = None
    return {"env_id": PNEU_IDS[0], "num_envs": num_envs, "vector_steps": vector_steps,
            "repeats": repeats, "numba_threads": numba.config.NUMBA_NUM_THREADS,
            "threading_layer": layer, "cpu_count": os.cpu_count(), "rows": rows}


def threads_markdown(th: dict) -> list[str]:
    """The threads table (markdown lines)."""
    out = ["", f"Batched {th['env_id']} vector env, B = {th['num_envs']}, random actions: fluid "
           f"kernel serial (`fluid_parallel=False`, the default) against numba-parallel "
           f"({th['numba_threads']} threads, `{th['threading_layer']}` layer, "
           f"{th['cpu_count']} cores), with busy-loop processes beside it:", "",
           markdown_table(("busy processes", "serial env-steps/s", "parallel env-steps/s", "parallel / serial",
                           "load average (1, 5, 15 min)"),
                          [(r["busy_processes"], f"{r['serial_env_steps_per_s']:,.0f}",
                            f"{r['parallel_env_steps_per_s']:,.0f}", f"{r['parallel_over_serial']:.2f}",
                            r["load_average"]) for r in th["rows"]])]
    return out


def measure(size: str = "quick", *, progress: bool = True) -> dict:
    """Run the env benchmark at ``size`` ("tiny", "quick" or "full"); returns the results."""
    cfg = SIZES[tm.check_size(size)]
    gym = _import_envs()
    from pneugym.fluid._kernel import warm_up

    warm_up()
    started = time.perf_counter()
    res = {"benchmark": "env", "size": size, "machine": tm.machine_info(),
           "settings": {**asdict(cfg), "loop": "action_space.sample() (seeded 0) -> step; reset "
                        "when terminated or truncated; gymnasium.make default wrappers",
                        "timing": "best of `repeats` runs (runs slower than 3 s are not repeated)"},
           "single": [], "vector": [], "memory": [], "bladders": []}

    tasks = [(e, cfg.single_steps_pneu) for e in PNEU_IDS] + [(e, cfg.single_steps_peer) for e in PEER_IDS]
    for env_id, steps in tm.progress(tasks, desc="single envs", enabled=progress):
        res["single"].append(_time_single(gym, env_id, steps, cfg.repeats))

    vtasks = [(e, b) for e in PNEU_IDS for b in cfg.batch_sizes]
    vtasks += [(e, b) for e in PEER_IDS for b in cfg.peer_batch_sizes]
    for env_id, b in tm.progress(vtasks, desc="vector envs", enabled=progress):
        envs = _make_vector(gym, env_id, b)
        steps = max(8, cfg.vector_env_steps // b)
        _vector_loop(envs, 2)
        wall, _, runs = tm.best_of(lambda: _vector_loop(envs, steps), cfg.repeats)
        res["vector"].append({"env_id": env_id, "num_envs": b, "vector_steps": steps,
                              "mode": "vector_entry_point" if env_id in PNEU_IDS else "sync",
                              "wall_s": wall, "env_steps_per_s": b * steps / wall,
                              "vector_steps_per_s": steps / wall, "repeats": runs})
        envs.close()

    for env_id in tm.progress(PNEU_IDS + PEER_IDS, desc="memory", enabled=progress):
        def run_once(env_id=env_id):
            env = _make_single(gym, env_id)
            _single_loop(env, cfg.memory_steps)
            env.close()
        rec = {"env_id": env_id, "tracemalloc_peak_mib": _traced_peak(run_once),
               "tracemalloc_steps": cfg.memory_steps}
        if cfg.rss_subprocess:
            rec["rss"] = _rss_subprocess(env_id, max(cfg.memory_steps, 100))
        res["memory"].append(rec)
    for b in cfg.batch_sizes[-1:]:
        def run_vec(b=b):
            envs = _make_vector(gym, PNEU_IDS[0], b)
            _vector_loop(envs, 8)
            envs.close()
        res["memory"].append({"env_id": PNEU_IDS[0], "num_envs": b,
                              "tracemalloc_peak_mib": _traced_peak(run_vec), "tracemalloc_steps": 8})

    from pneugym.fluid import BladderActuator

    btasks = [(n, m) for n in cfg.bladders for m in ("resolved", "longwave")]
    for n, model in tm.progress(btasks, desc="bladders", enabled=progress):
        kw = {"actuator": BladderActuator(n_bladders=n), "fluid_model": model}
        rec = _time_single(gym, PNEU_IDS[0], cfg.bladder_steps, cfg.repeats, **kw)
        rec.update(model=model, n_bladders=n,
                   fluid_work_per_step=_fluid_work_per_step(gym, PNEU_IDS[0],
                                                            min(cfg.bladder_steps, 200), **kw))
        res["bladders"].append(rec)
    for model in ("resolved", "longwave"):
        pts = [r for r in res["bladders"] if r["model"] == model]
        if len(pts) >= 2:
            res.setdefault("bladders_loglog_slope", {})[model] = {
                "us_per_step_vs_cells": tm.loglog_slope([p["cells"] for p in pts],
                                                        [p["us_per_step"] for p in pts]),
                "us_per_step_vs_bladders": tm.loglog_slope([p["n_bladders"] for p in pts],
                                                           [p["us_per_step"] for p in pts])}

    res["threads"] = measure_threads(cfg.thread_vector_steps, cfg.repeats, progress=progress)
    res["profile"] = _profile(gym, cfg.profile_steps)
    res["accuracy"] = measure_accuracy(size, progress=progress)
    res["headline"] = _headline(res)
    res["elapsed_s"] = time.perf_counter() - started
    res["machine"]["load_average_at_end"] = tm.load_average()
    return res


def _headline(res) -> dict:
    single = {r["env_id"]: r["steps_per_s"] for r in res["single"]}
    out = {"single_steps_per_s": single}
    for pid in PNEU_IDS:
        for peer in PEER_IDS:
            if pid in single and peer in single:
                out[f"{pid.split('/')[1]}_vs_{peer}"] = single[pid] / single[peer]
    vec = {}
    for r in res["vector"]:
        vec.setdefault(r["env_id"], {})[r["num_envs"]] = r["env_steps_per_s"]
    out["vector_env_steps_per_s"] = vec
    best = {k: max(v.values()) for k, v in vec.items()}
    out["vector_best_env_steps_per_s"] = best
    acc = res.get("accuracy")
    if acc:
        out["default_fluid_error"] = {p["model"]: p["total_error"] for p in acc["points"] if p["default"]}
        out["longwave_vs_resolved_gap"] = acc["model_gap"]["max"]
    return out


def plot(res: dict, path) -> None:
    """Single-env steps/s, vector env-steps/s against B, cost against bladders, memory and
    (when measured) the env fluid's error against its cost."""
    acc = res.get("accuracy")
    fig, ax = figure(1, 5 if acc else 4, figsize=(21 if acc else 16, 3.8))
    colors = {"PneuGym/BendReach-v0": "tab:red", "PneuGym/ValveReach-v0": "tab:purple",
              "PneuGym/Track-v0": "tab:orange", "PneuGym/ArmReach-v0": "tab:brown",
              "PneuGym/BendReachUncertain-v0": "tab:pink",
              "Reacher-v5": "tab:blue", "Pusher-v5": "tab:cyan", "InvertedPendulum-v5": "tab:green"}
    names = [r["env_id"] for r in res["single"]]
    vals = [r["steps_per_s"] for r in res["single"]]
    ax[0].bar(range(len(names)), vals, color=[colors.get(n, "0.5") for n in names])
    ax[0].set_xticks(range(len(names)), [n.replace("PneuGym/", "") for n in names], rotation=20,
                     fontsize=7)
    ax[0].set_yscale("log")
    ax[0].set_ylabel("steps / s (single env)", fontsize=8)
    for i, v in enumerate(vals):
        ax[0].text(i, v, f"{v:,.0f}", ha="center", va="bottom", fontsize=7)
    ax[0].set_title("single env, random actions", fontsize=9)

    by = {}
    for r in res["vector"]:
        by.setdefault(r["env_id"], []).append(r)
    for env_id, rs in by.items():
        rs = sorted(rs, key=lambda r: r["num_envs"])
        ax[1].loglog([r["num_envs"] for r in rs], [r["env_steps_per_s"] for r in rs], "-o", ms=3,
                     color=colors.get(env_id, "0.5"),
                     label=env_id.replace("PneuGym/", "")
                     + (" (sync)" if env_id in PEER_IDS else " (batched)"))
    ax[1].set_xlabel("num_envs B", fontsize=8)
    ax[1].set_ylabel("env-steps / s", fontsize=8)
    ax[1].legend(fontsize=6)
    ax[1].set_title("vector env", fontsize=9)

    for model, marker in (("resolved", "o"), ("longwave", "s")):
        rs = sorted([r for r in res["bladders"] if r["model"] == model], key=lambda r: r["n_bladders"])
        if not rs:
            continue
        slope = res.get("bladders_loglog_slope", {}).get(model, {}).get("us_per_step_vs_cells")
        ax[2].loglog([r["cells"] for r in rs], [r["us_per_step"] for r in rs], "-" + marker, ms=3,
                     label=f"BendReach {model}" + (f" (slope {slope:.2f})" if slope is not None else ""))
        for r in rs:
            ax[2].annotate(f"N={r['n_bladders']}", (r["cells"], r["us_per_step"]), fontsize=6)
    ax[2].set_xlabel("cells", fontsize=8)
    ax[2].set_ylabel("us per step", fontsize=8)
    ax[2].legend(fontsize=6)
    ax[2].set_title("cost per step vs bladders / cells", fontsize=9)

    mem = [r for r in res["memory"] if "num_envs" not in r]
    labels = [r["env_id"].replace("PneuGym/", "") for r in mem]
    x = np.arange(len(mem))
    ax[3].bar(x - 0.2, [r["tracemalloc_peak_mib"] for r in mem], 0.4, label="tracemalloc peak")
    rss = [r.get("rss", {}).get("env_rss_growth_mib") for r in mem]
    if any(v is not None for v in rss):
        ax[3].bar(x + 0.2, [v or 0 for v in rss], 0.4, label="RSS growth (subprocess)")
    ax[3].set_xticks(x, labels, rotation=20, fontsize=7)
    ax[3].set_ylabel("MiB", fontsize=8)
    ax[3].legend(fontsize=6)
    ax[3].set_title("memory per single env", fontsize=9)
    if acc:
        _plot_accuracy(ax[4], acc)
    from matplotlib.ticker import NullFormatter

    for a in ax:
        a.tick_params(labelsize=7)
        a.grid(True, lw=0.3)
        if a.get_xscale() == "log":
            a.xaxis.set_minor_formatter(NullFormatter())
    fig.suptitle(f"PneuGym envs vs Gymnasium MuJoCo envs (load avg "
                 f"{res['machine'].get('load_average_1_5_15min')})", fontsize=10)
    save_figure(fig, path, dpi=72, tight=True)


def _plot_accuracy(ax, acc: dict) -> None:
    """Total error of the bladder pressures against solve time per control step."""
    for model, color in (("resolved", "tab:red"), ("longwave", "tab:orange")):
        pts = [p for p in acc["points"] if p["model"] == model]
        for value in sorted({p["value"] for p in pts}):
            row = sorted((p for p in pts if p["value"] == value), key=lambda p: p["rtol"])
            ax.loglog([p["us_per_control_step"] for p in row], [p["total_error"] for p in row],
                      "-o", ms=3, color=color, alpha=0.4 + 0.6 * (value == max(q["value"] for q in pts)),
                      label=f"{model}, {row[0]['cells']} cells")
            for p in row:
                ax.annotate(f"{p['rtol']:g}", (p["us_per_control_step"], p["total_error"]), fontsize=5)
        for p in pts:
            if p["default"]:
                ax.plot(p["us_per_control_step"], p["total_error"], "*", ms=11, color=color,
                        label=f"{model} default")
    ax.axhline(acc["model_gap"]["max"], color="0.4", ls=":", lw=1,
               label="long-wave vs resolved model gap")
    ax.set_xlabel("us of solve per control step", fontsize=8)
    ax.set_ylabel("max bladder-pressure error / p_max", fontsize=8)
    ax.legend(fontsize=5, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("env fluid: error vs cost (points: rtol)", fontsize=9)


def summary(res: dict) -> str:
    lines = [f"env benchmark ({res['size']}), load average {res['machine'].get('load_average_1_5_15min')}"]
    for r in res["single"]:
        lines.append(f"  {r['env_id']:24s} {r['steps_per_s']:10,.0f} steps/s  "
                     f"({r['us_per_step']:.0f} us/step)")
    for env_id, v in res["headline"]["vector_env_steps_per_s"].items():
        lines.append(f"  {env_id:24s} vector: " + ", ".join(f"B={b}: {s:,.0f}" for b, s in v.items())
                     + " env-steps/s")
    for r in res["bladders"]:
        lines.append(f"  BendReach N={r['n_bladders']:3d} {r['model']:8s} ({r['cells']} cells): "
                     f"{r['us_per_step']:.0f} us/step")
    for p in res.get("accuracy", {}).get("points", []):
        if p["default"]:
            lines.append(f"  default {p['model']} fluid ({p['cells']} cells, rtol {p['rtol']:g}): error "
                         f"{p['total_error']:.1e} p_max, {p['us_per_control_step']:.0f} us per control step")
    for r in res.get("threads", {}).get("rows", []):
        lines.append(f"  threads, {r['busy_processes']} busy: serial {r['serial_env_steps_per_s']:,.0f}, "
                     f"parallel {r['parallel_env_steps_per_s']:,.0f} env-steps/s "
                     f"({r['parallel_over_serial']:.2f}x)")
    top = res["profile"]["top_by_tottime"][:3]
    lines.append("  profile (own time): " + "; ".join(
        f"{t['function']} {t['tottime_us_per_step']:.0f} us/step" for t in top))
    return "\n".join(lines)


def _int_keys(table: dict):
    """``(name, {int(B): value})`` pairs: the B keys are strings after a JSON round trip."""
    return [(name, {int(k): x for k, x in v.items()}) for name, v in table.items()]


def markdown(res: dict) -> str:
    """The tables of docs/benchmarks.md (env part), from a results dict."""
    m = res["machine"]
    out = [f"Measured {m.get('time_utc')} on {m.get('cpu')} ({m.get('cpu_count')} cores), "
           f"load average {m.get('load_average_1_5_15min')} at the start and "
           f"{m.get('load_average_at_end')} at the end; size `{res['size']}`.", "",
           markdown_table(("env (gymnasium.make, random actions, resets included)", "steps/s", "us/step"),
                          [(r["env_id"], f"{r['steps_per_s']:,.0f}", f"{r['us_per_step']:.0f}")
                           for r in res["single"]])]
    bs = sorted({r["num_envs"] for r in res["vector"]})
    out += ["", "Vector envs, env-steps/s (PneuGym: batched `vector_entry_point`; "
            "Gymnasium: `SyncVectorEnv`):", "",
            markdown_table(("env",) + tuple(f"B={b}" for b in bs),
                           [(env_id,) + tuple(f"{v[b]:,.0f}" if b in v else "-" for b in bs)
                            for env_id, v in _int_keys(res["headline"]["vector_env_steps_per_s"])])]
    out += ["", "BendReach-v0 cost per step against bladders (fluid work per 50 ms step, random "
            "actions):", "",
            markdown_table(("N", "model", "cells", "us/step", "internal steps", "rejected", "Newton iterations"),
                           [(r["n_bladders"], r["model"], r["cells"], f"{r['us_per_step']:.0f}",
                             f"{w['steps']:.1f}", f"{w['rejected_steps']:.2f}", f"{w['newton_iterations']:.1f}")
                            for r in res["bladders"] for w in [r["fluid_work_per_step"]]])]
    sl = res.get("bladders_loglog_slope", {})
    if sl:
        out += ["", "Log-log slope of us/step against cells: " + ", ".join(
            f"{k} {v['us_per_step_vs_cells']:.2f}" for k, v in sl.items())]
    rows = []
    for r in res["memory"]:
        name = r["env_id"] + (f" (vector, B={r['num_envs']})" if "num_envs" in r else "")
        rss = r.get("rss", {}).get("env_rss_growth_mib")
        rows.append((name, f"{r['tracemalloc_peak_mib']:.2f}", "-" if rss is None else f"{rss:.1f}"))
    out += ["", markdown_table(("env", "tracemalloc peak (MiB)", "RSS growth, fresh process (MiB)"), rows)]
    if res.get("threads"):
        out += threads_markdown(res["threads"])
    p = res["profile"]
    out += ["", f"cProfile of {p['steps']} BendReach-v0 steps ({p['profiled_us_per_step']:.0f} us/step "
            "under the profiler), top by own time:", "",
            markdown_table(("function", "calls", "own us/step", "cumulative us/step"),
                           [(f"`{t['function']}`", t["ncalls"], f"{t['tottime_us_per_step']:.1f}",
                             f"{t['cumtime_us_per_step']:.1f}") for t in p["top_by_tottime"][:10]])]
    if res.get("accuracy"):
        out += accuracy_markdown(res["accuracy"])
    return "\n".join(out)
