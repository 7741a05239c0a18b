"""The network section of ``pneugym bench fluid``: the compiled network kernel against
independent channels, per 50 ms control step.

* **Network against channels.** The benchmark network, ``models/network_manifold.toml`` (a
  regulator, a 1 m supply line of 40 cells, a 3/2 valve, a manifold and three 10-bladder
  actuators of 50 cells each), advanced by :class:`~pneugym.network.BatchedNetworkStepper`
  one 50 ms control step at a time, the valve set each step to a seeded random position
  (supply, hold, vent); against a :class:`~pneugym.fluid.FluidStepper` batch of the three
  actuators' channels (the same actuator cells) behind today's three-way valve inlet
  (:func:`pneugym.fluid.valve.set_valve`, 1 bar supply) on the same position sequence.
  Both at rtol 1e-4, timed interleaved in the same process (round after round,
  alternating which goes first), each the best of its rounds: the machine is shared, and
  interleaving exposes both to the same load.
* **Cost against cells**: the same network with every actuator's ``cells_per_channel`` and
  the supply line's cells scaled together; and **against actuators**: 1 to 8 actuators on
  the manifold. Log-log slopes of the wall time per control step.
* **Batching**: the benchmark network in batches of B copies (each copy its own seeded
  random valve sequence), the wall time per copy against B = 1.
* **One actuator**: the network of one 10-bladder actuator behind a pressure source
  (``Network.single_actuator``, rtol 1e-3, the environments' grid) with a seeded random
  source pressure set every control step (``set_pressure``), against FluidStepper channels
  with the same inlet pressures, per copy at B = 1 and at the largest B.

Every timing is of the control loop alone (the stepper is built, and numba has compiled,
outside the timer).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pneugym.bench import _timing as tm
from pneugym.resources import shipped

#: The benchmark network (models/).
NETWORK_FILE = "network_manifold.toml"
#: Control step, s; supply pressure of the channels' valve, Pa gauge (the regulator's).
CONTROL_STEP_S = 0.05
SUPPLY_PA = 1e5
#: Targets: network cost per control step at most this many times the channels';
#: cost against cells and against actuators linear.
TARGETS = {"network_over_channels": 3.0, "cost_slope_cells": 1.0, "cost_slope_actuators": 1.0,
           "batch_per_copy_over_single": 0.35, "one_actuator_network_over_channel": 1.1}


@dataclass(frozen=True)
class NetworkSize:
    """The sweep of one size: control steps per run, interleaved rounds, the cell levels
    (actuator cells_per_channel; the supply line has 10 cells per level), actuator counts."""

    steps: int
    rounds: int
    cell_levels: tuple[int, ...]
    actuators: tuple[int, ...]
    batches: tuple[int, ...] = (1, 16, 64)
    seed: int = 0


NETWORK_SIZES = {
    "full": NetworkSize(steps=100, rounds=7, cell_levels=(1, 2, 4, 8, 16), actuators=(1, 2, 3, 4, 6, 8)),
    "quick": NetworkSize(steps=40, rounds=5, cell_levels=(1, 2, 4, 8), actuators=(1, 2, 4, 8)),
    "tiny": NetworkSize(steps=4, rounds=1, cell_levels=(1, 2), actuators=(1, 2), batches=(1, 4)),
}


def network_path() -> Path:
    """Absolute path of the shipped models/network_manifold.toml."""
    return shipped("model", NETWORK_FILE)


def bench_network(n_actuators: int = 3, cells_per_channel: int = 4, line_cells: int = 40):
    """The benchmark network with ``n_actuators`` copies of its actuator on the manifold,
    each with ``cells_per_channel``, and a supply line of ``line_cells``."""
    from dataclasses import replace

    from pneugym.network import load_network

    net = load_network(network_path())
    comps = net.components
    comps["supply_line"] = replace(comps["supply_line"], cells=line_cells)
    if n_actuators < 1:
        raise ValueError("n_actuators must be >= 1")
    base = comps["act1"]
    for name in [c for c in comps if c.startswith("act")]:
        if name != "act1":
            del comps[name]
            net.connections = [c for c in net.connections if c[0] != name]
    comps["act1"] = replace(base, cells_per_channel=cells_per_channel)
    for k in range(2, n_actuators + 1):
        net.add(replace(base, name=f"act{k}", cells_per_channel=cells_per_channel))
        net.connect(f"act{k}.inlet", "manifold")
    return net.validate()


def valve_sequence(steps: int, seed: int) -> list[str]:
    """A seeded random 3/2 valve position per control step."""
    rng = np.random.default_rng(seed)
    return [("supply", "hold", "vent")[k] for k in rng.integers(0, 3, steps)]


def _network_loop(net, seq):
    from pneugym.network import BatchedNetworkStepper

    st = BatchedNetworkStepper(net)
    t0 = time.perf_counter()
    for pos in seq:
        st.set_position("valve", pos)
        st.advance(CONTROL_STEP_S)
    wall = time.perf_counter() - t0
    return wall, {"work": st.stats(), "mass_balance_error": float(abs(st.mass_balance_error()[0])),
                  "cells": st.layout.n_cells, "unknowns": st.n_unknowns}


def _batch_loop(net, seqs):
    """The network in a batch of len(seqs[0]) copies, copy c on the valve sequence seqs[:, c]."""
    from pneugym.network import BatchedNetworkStepper

    st = BatchedNetworkStepper(net, batch=seqs.shape[1])
    t0 = time.perf_counter()
    for row in seqs:
        st.set_position("valve", list(row))
        st.advance(CONTROL_STEP_S)
    wall = time.perf_counter() - t0
    return wall, {"work": st.stats(), "mass_balance_error": float(np.max(np.abs(st.mass_balance_error())))}


def one_actuator():
    """(the one-actuator network, its actuator's grid): the environments' default actuator
    (10 bladders, 2 cells per channel) behind a pressure source, sealed far end."""
    from pneugym.envs.config import PneuConfig
    from pneugym.network import Network
    from pneugym.network.components import Actuator

    cfg = PneuConfig()
    act = Actuator("actuator", cfg.actuator, cells_per_channel=cfg.cells_per_channel)
    return Network.single_actuator(act, 0.0), act.grid(), cfg.p_max_pa


def _one_actuator_loop(kind, pressures):
    """One actuator per copy, its inlet set to pressures[k] (B,) each control step: the
    network (``set_pressure`` of its source) or FluidStepper channels (a pressure inlet)."""
    from pneugym.fluid import FluidStepper
    from pneugym.network import BatchedNetworkStepper

    net, grid, _ = one_actuator()
    b = pressures.shape[1]
    st = BatchedNetworkStepper(net, batch=b, rtol=1e-3) if kind == "network" else FluidStepper([grid] * b, rtol=1e-3)
    t0 = time.perf_counter()
    for row in pressures:
        if kind == "network":
            st.set_pressure("supply_source", row)
        else:
            st.set_inlet("pressure", row)
        st.advance(CONTROL_STEP_S)
    wall = time.perf_counter() - t0
    work = st.stats() if kind == "network" else st.work()
    return wall, {"steps": int(work["steps"])}


def _channel_loop(grids, seq):
    from pneugym.fluid import FluidStepper
    from pneugym.fluid.valve import set_valve

    st = FluidStepper(grids)
    t0 = time.perf_counter()
    for pos in seq:
        set_valve(st, pos, SUPPLY_PA, None)
        st.advance(CONTROL_STEP_S)
    wall = time.perf_counter() - t0
    return wall, {"work": st.work(), "mass_balance_error": float(np.max(np.abs(st.mass_balance_error()))),
                  "cells": st.n_cells * st.batch_size}


def _actuator_grids(net):
    from pneugym.network.components import Actuator

    return [c.grid() for c in net.of_type(Actuator)]


def _interleaved(jobs: dict, rounds: int) -> dict:
    """Time each job (name -> callable returning (wall, info)) once per round, round after
    round, the order reversed every other round; best wall of each, all rounds kept."""
    out = {name: {"rounds_s": []} for name in jobs}
    names = list(jobs)
    for r in range(rounds):
        for name in (names if r % 2 == 0 else names[::-1]):
            wall, info = jobs[name]()
            out[name]["rounds_s"].append(wall)
            out[name].update(info)
    for name in names:
        out[name]["best_s"] = min(out[name]["rounds_s"])
    return out


def _slope(xs, ys):
    ok = [(x, y) for x, y in zip(xs, ys) if y is not None and y > 0]
    if len(ok) < 2:
        return None
    return tm.loglog_slope([x for x, _ in ok], [y for _, y in ok])


def measure_network(size: str = "quick", *, progress: bool = True) -> dict:
    """The network section's results dict (see the module docstring)."""
    cfg = NETWORK_SIZES[size]
    seq = valve_sequence(cfg.steps, cfg.seed)
    steps = cfg.steps
    out = {"settings": asdict(cfg) | {"control_step_s": CONTROL_STEP_S, "supply_pa": SUPPLY_PA, "rtol": 1e-4,
                                      "network_file": f"models/{NETWORK_FILE}",
                                      "valve_positions": "seeded random supply/hold/vent each step"},
           "targets": TARGETS}
    # warm up (numba compiles or loads its cache) outside every timer
    warm = bench_network(1, 1, 10)
    _network_loop(warm, seq[:2])
    _channel_loop(_actuator_grids(warm), seq[:2])
    # 1. the benchmark network against three independent channels
    net = bench_network()
    grids = _actuator_grids(net)
    main = _interleaved({"network": lambda: _network_loop(net, seq), "channels": lambda: _channel_loop(grids, seq)},
                        cfg.rounds)
    for rec in main.values():
        rec["per_control_step_s"] = rec["best_s"] / steps
    ratio = main["network"]["best_s"] / main["channels"]["best_s"]
    per_round = [a / b for a, b in zip(main["network"]["rounds_s"], main["channels"]["rounds_s"])]
    out["network_vs_channels"] = main | {"ratio": ratio, "ratio_per_round": per_round}
    # 2. cost against cells (actuators and supply line refined together)
    pts = []
    for lev in tm.progress(cfg.cell_levels, desc="network cost vs cells", enabled=progress):
        n = bench_network(3, lev, 10 * lev)
        g = _actuator_grids(n)
        rec = _interleaved({"network": lambda n=n: _network_loop(n, seq),
                            "channels": lambda g=g: _channel_loop(g, seq)}, cfg.rounds)
        pts.append({"cells_per_channel": lev, "line_cells": 10 * lev, "network_cells": rec["network"]["cells"],
                    "channel_cells": rec["channels"]["cells"],
                    "network_per_step_s": rec["network"]["best_s"] / steps,
                    "channels_per_step_s": rec["channels"]["best_s"] / steps,
                    "network_steps": rec["network"]["work"]["steps"],
                    "channel_steps": rec["channels"]["work"]["steps"]})
    out["cost_vs_cells"] = {"points": pts,
                            "loglog_slope_network": _slope([p["network_cells"] for p in pts],
                                                           [p["network_per_step_s"] for p in pts]),
                            "loglog_slope_channels": _slope([p["channel_cells"] for p in pts],
                                                            [p["channels_per_step_s"] for p in pts])}
    # 3. cost against the number of actuators
    pts = []
    for k in tm.progress(cfg.actuators, desc="network cost vs actuators", enabled=progress):
        n = bench_network(k)
        rec = _interleaved({"network": lambda n=n: _network_loop(n, seq)}, cfg.rounds)["network"]
        pts.append({"actuators": k, "network_cells": rec["cells"], "network_per_step_s": rec["best_s"] / steps,
                    "network_steps": rec["work"]["steps"]})
    out["cost_vs_actuators"] = {"points": pts,
                                "loglog_slope_actuators": _slope([p["actuators"] for p in pts],
                                                                 [p["network_per_step_s"] for p in pts]),
                                "loglog_slope_cells": _slope([p["network_cells"] for p in pts],
                                                             [p["network_per_step_s"] for p in pts])}
    # 4. batching: the wall time per copy against B = 1
    rng = np.random.default_rng(cfg.seed + 1)
    names = np.array(["supply", "hold", "vent"])
    seqs = names[rng.integers(0, 3, (steps, max(cfg.batches)))]
    rec = _interleaved({b: (lambda b=b: _batch_loop(net, seqs[:, :b])) for b in cfg.batches}, cfg.rounds)
    single = rec[1]["best_s"]
    out["batching"] = {"points": [{"batch": b, "per_copy_per_step_s": rec[b]["best_s"] / b / steps,
                                   "per_copy_over_single": rec[b]["best_s"] / b / single,
                                   "steps": rec[b]["work"]["steps"]} for b in cfg.batches]}
    # 5. one actuator: network against FluidStepper channels, B = 1 and the largest B
    _, _, p_max = one_actuator()
    big = max(cfg.batches)
    pressures = rng.uniform(0.0, p_max, (steps, big))
    one = {}
    for b in (1, big):
        r = _interleaved({kind: (lambda kind=kind, b=b: _one_actuator_loop(kind, pressures[:, :b]))
                          for kind in ("network", "channels")}, cfg.rounds)
        one[b] = {"network_per_copy_per_step_s": r["network"]["best_s"] / b / steps,
                  "channels_per_copy_per_step_s": r["channels"]["best_s"] / b / steps,
                  "ratio": r["network"]["best_s"] / r["channels"]["best_s"],
                  "network_steps": r["network"]["steps"], "channel_steps": r["channels"]["steps"]}
    out["one_actuator"] = {"points": [{"batch": b} | v for b, v in one.items()]}
    out["headline"] = {"network_over_channels": ratio,
                       "network_per_control_step_ms": 1e3 * main["network"]["per_control_step_s"],
                       "channels_per_control_step_ms": 1e3 * main["channels"]["per_control_step_s"],
                       "cost_slope_cells": out["cost_vs_cells"]["loglog_slope_network"],
                       "cost_slope_actuators": out["cost_vs_actuators"]["loglog_slope_actuators"],
                       "meets_ratio_target": bool(ratio <= TARGETS["network_over_channels"]),
                       "batch_per_copy_over_single": out["batching"]["points"][-1]["per_copy_over_single"],
                       "one_actuator_ratio_single": one[1]["ratio"], "one_actuator_ratio_batch": one[big]["ratio"]}
    return out


def summary_lines(res: dict) -> list[str]:
    """Terminal lines of the network section."""
    h = res["headline"]
    nv = res["network_vs_channels"]
    fmt = lambda v: "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"  # noqa: E731
    return [f"  network (models/{NETWORK_FILE}, {nv['network']['cells']} cells) per 50 ms control step: "
            f"{h['network_per_control_step_ms']:.2f} ms vs 3 channels ({nv['channels']['cells']} cells) "
            f"{h['channels_per_control_step_ms']:.2f} ms: {h['network_over_channels']:.2f}x (target <= "
            f"{TARGETS['network_over_channels']:g}x)",
            f"  network cost slope vs cells {fmt(h['cost_slope_cells'])}, vs actuators "
            f"{fmt(h['cost_slope_actuators'])} (target ~1)",
            f"  network per copy at B={res['batching']['points'][-1]['batch']}: {h['batch_per_copy_over_single']:.2f}x "
            f"of B=1 (target <= {TARGETS['batch_per_copy_over_single']:g}x)",
            f"  one actuator, network / FluidStepper: {h['one_actuator_ratio_single']:.2f}x at B=1, "
            f"{h['one_actuator_ratio_batch']:.2f}x per copy at B={res['batching']['points'][-1]['batch']} "
            f"(target <= {TARGETS['one_actuator_network_over_channel']:g}x)"]


def markdown_lines(res: dict) -> list[str]:
    """Markdown of the network section (for docs/benchmarks)."""
    from pneugym.report import markdown_table

    nv, h = res["network_vs_channels"], res["headline"]
    out = ["", f"Network (`models/{NETWORK_FILE}`) against three independent channels, per 50 ms control "
               f"step ({res['settings']['steps']} steps, {res['settings']['valve_positions']}; best of "
               f"{res['settings']['rounds']} interleaved rounds):", ""]
    rows = []
    for name, what in (("network", "BatchedNetworkStepper, whole network"),
                       ("channels", "FluidStepper, the 3 actuators' channels")):
        r = nv[name]
        rows.append((what, r["cells"], f"{1e3 * r['per_control_step_s']:.2f} ms", r["work"]["steps"],
                     f"{r['mass_balance_error']:.1e}"))
    out.append(markdown_table(("stepper", "cells", "wall per control step", "steps", "mass balance"), rows))
    out += ["", f"Ratio network / channels: **{h['network_over_channels']:.2f}x** (target <= "
                f"{TARGETS['network_over_channels']:g}x; per round: "
                + ", ".join(f"{v:.2f}" for v in nv["ratio_per_round"]) + ")."]
    cv = res["cost_vs_cells"]
    out += ["", "Cost against cells (cells_per_channel of every actuator; supply line 10 cells per level):", ""]
    out.append(markdown_table(("cells_per_channel", "network cells", "network per step", "channel cells",
                               "channels per step"),
                              [(p["cells_per_channel"], p["network_cells"], f"{1e3 * p['network_per_step_s']:.2f} ms",
                                p["channel_cells"], f"{1e3 * p['channels_per_step_s']:.2f} ms")
                               for p in cv["points"]]))
    ca = res["cost_vs_actuators"]
    out += ["", f"Log-log slope against cells: network {cv['loglog_slope_network']:.2f}, channels "
                f"{cv['loglog_slope_channels']:.2f}.", "", "Cost against actuators on the manifold:", ""]
    out.append(markdown_table(("actuators", "network cells", "network per step"),
                              [(p["actuators"], p["network_cells"], f"{1e3 * p['network_per_step_s']:.2f} ms")
                               for p in ca["points"]]))
    out += ["", f"Log-log slope against actuators: {ca['loglog_slope_actuators']:.2f} (against the network's "
                f"cells: {ca['loglog_slope_cells']:.2f})."]
    bt = res["batching"]["points"]
    out += ["", "Batching: the benchmark network in B copies (each its own random valve sequence), per copy "
                f"against B = 1 (target at the largest B <= {TARGETS['batch_per_copy_over_single']:g}x):", ""]
    out.append(markdown_table(("B", "per copy per control step", "per copy / B = 1", "steps"),
                              [(p["batch"], f"{1e3 * p['per_copy_per_step_s']:.3f} ms",
                                f"{p['per_copy_over_single']:.2f}", p["steps"]) for p in bt]))
    oa = res["one_actuator"]["points"]
    out += ["", "One actuator (10 bladders, rtol 1e-3) behind a pressure source set at random every control "
                "step: the network against FluidStepper channels, per copy (target <= "
                f"{TARGETS['one_actuator_network_over_channel']:g}x):", ""]
    out.append(markdown_table(("B", "network per copy", "FluidStepper per copy", "network / FluidStepper",
                               "steps (network, channels)"),
                              [(p["batch"], f"{1e6 * p['network_per_copy_per_step_s']:.1f} us",
                                f"{1e6 * p['channels_per_copy_per_step_s']:.1f} us", f"{p['ratio']:.2f}",
                                f"{p['network_steps']}, {p['channel_steps']}") for p in oa]))
    return out
