"""How much a supply line adds to the delay of the paper's Fig. 4 actuator (docs/network.md,
"Supply-line delay")::

    python -m pneugym.commands._plot_supply_delay docs/network_supply_delay.png [--json FILE]
        [--backend compiled|reference]

An ideal 1 bar source feeds the Fig. 4 actuator (:class:`~pneugym.fluid.BladderActuator`
defaults, far end sealed, from rest) directly, or through 0.3-2 m of 4 mm bore polyurethane
tubing (rigid, or with its real 1 mm wall and E = 50 MPa; 6 x 4 mm tube). Each run is
``pneugym experiment valve --network`` with one 5 s open phase; the response time is the time
to 90 % of the actuator's mean bladder pressure rise (:mod:`pneugym.experiments.network`).
The ten tube runs share one topology (rigid and elastic tubes differ only in parameters), so
on the compiled backend (the default) they run as one batch.
"""

from __future__ import annotations

import json
import time

import numpy as np

from pneugym.experiments.network import NetworkValveConfig, run_network_valve_batch
from pneugym.experiments.schedule import Schedule
from pneugym.fluid import BladderActuator
from pneugym.network import Actuator, Network, Node, PressureSource, Tube, network_to_dict

LENGTHS_M = (0.3, 0.5, 1.0, 1.5, 2.0)
RADIUS_M, WALL_M, YOUNGS_PA = 2e-3, 1e-3, 5e7
SUPPLY_PA, OPEN_S, DT_OUT_S = 1e5, 5.0, 0.005


def supply_network(length: float | None, rigid: bool = True) -> Network:
    """source -> [source node] -> tube (``length`` m; None: no tube) -> [inlet] -> actuator."""
    net = Network()
    net.add(PressureSource("source", SUPPLY_PA), Node("source_node"), Actuator("actuator", BladderActuator()))
    net.connect("source.out", "source_node")
    if length is None:
        return net.connect("actuator.inlet", "source_node")
    wall = {} if rigid else {"wall": WALL_M, "youngs": YOUNGS_PA}
    net.add(Tube("supply_line", length, RADIUS_M, rigid=rigid, cells=20, **wall), Node("inlet"))
    net.connect("supply_line.inlet", "source_node").connect("supply_line.far", "inlet")
    return net.connect("actuator.inlet", "inlet")


def measure(lengths=LENGTHS_M, rtol: float = 1e-4, backend: str = "compiled") -> dict:
    """Response times (s) of the actuator alone and behind each supply line (``seconds``:
    each run's wall time; in a batch, its share of the batch's)."""
    sched = Schedule.parse(f"supply:{OPEN_S}")

    def config(net):
        return NetworkValveConfig(network_to_dict(net), dt_out=DT_OUT_S, rtol=rtol, backend=backend)

    def row(res, seconds):
        s = res.summary()
        return {"response_s": s["response_actuator_s"], "final_pa": s["final_pressure_actuator_pa"],
                "mass_balance_error": s["mass_balance_error"], "steps": s["steps"], "seconds": seconds,
                "t": res.run.t.tolist(), "mean_pa": res.signals()["actuator"].tolist()}

    def one(net):
        c0 = time.perf_counter()
        res = config(net).run(sched)
        return row(res, time.perf_counter() - c0)

    tubes = [(kind, L) for kind in ("rigid", "elastic") for L in lengths]
    nets = [supply_network(L, kind == "rigid") for kind, L in tubes]
    c0 = time.perf_counter()
    if backend == "compiled":
        batch = run_network_valve_batch([(sched, config(net)) for net in nets])
        share = (time.perf_counter() - c0) / len(nets)
        rows = [row(res, share) for res in batch]
    else:
        rows = [one(net) for net in nets]
    out = {"lengths_m": list(lengths), "radius_m": RADIUS_M, "wall_m": WALL_M, "youngs_pa": YOUNGS_PA,
           "supply_pa": SUPPLY_PA, "rtol": rtol, "backend": backend, "none": one(supply_network(None)),
           "tube_seconds": time.perf_counter() - c0}
    for kind in ("rigid", "elastic"):
        out[kind] = [r for (k, _), r in zip(tubes, rows) if k == kind]
    return out


def plot(data: dict, path):
    from pneugym.report import figure, save_figure

    fig, (ax1, ax2) = figure(1, 2, figsize=(10.0, 3.8))
    base = data["none"]["response_s"]
    for kind, style in (("rigid", "o-"), ("elastic", "s--")):
        added = [1e3 * (r["response_s"] - base) for r in data[kind]]
        ax1.plot(data["lengths_m"], added, style, label=f"{kind} tube" + (
            "" if kind == "rigid" else f" (wall {1e3 * data['wall_m']:g} mm, E {data['youngs_pa'] / 1e6:g} MPa)"))
    ax1.axhline(0.0, color="0.6", lw=0.8)
    ax1.set_xlabel("supply line length (m), 4 mm bore")
    ax1.set_ylabel("added response time (ms)")
    ax1.set_title(f"Fig. 4 actuator: {base:.3f} s to 90 % alone", fontsize=9)
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    t = np.asarray(data["none"]["t"])
    ax2.plot(t, np.asarray(data["none"]["mean_pa"]) / 1e5, "k-", label="no supply line")
    for kind, style in (("rigid", "-"), ("elastic", "--")):
        r = data[kind][-1]
        ax2.plot(r["t"], np.asarray(r["mean_pa"]) / 1e5, style, label=f"{data['lengths_m'][-1]:g} m, {kind}")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("mean bladder pressure (bar gauge)")
    ax2.set_title("1 bar step at the source", fontsize=9)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    return save_figure(fig, path, dpi=100, tight=True)


def run(out, json_path=None, backend: str = "compiled") -> dict:
    """Measure (on ``backend``), write the figure ``out`` (and the numbers to ``json_path``),
    print one line per run; the measured numbers."""
    if backend == "compiled":
        from pneugym.network.batched import warm_up

        warm_up()
    c0 = time.perf_counter()
    data = measure(backend=backend)
    seconds = time.perf_counter() - c0
    plot(data, out)
    rows = [("none", None, data["none"])] + [(k, L, r) for k in ("rigid", "elastic")
                                              for L, r in zip(data["lengths_m"], data[k])]
    for kind, L, r in rows:
        print(f"{kind:8s} {'-' if L is None else f'{L:g} m':>6s}: response {r['response_s']:.4f} s, "
              f"mass balance {r['mass_balance_error']:.1e}, {r['steps']} steps, {r['seconds']:.2f} s")
    print(f"{backend}: {seconds:.1f} s in all")
    if json_path:
        from pneugym.outputs import write_text

        write_text(json_path, json.dumps({k: v for k, v in data.items()}, indent=1))
    return data
