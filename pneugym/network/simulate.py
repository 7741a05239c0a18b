"""One network run, from rest or a saved state, sampled every ``dt_out`` (what ``pneugym
simulate --network FILE`` runs; docs/network.md "Running a network").

:func:`simulate_network` advances a network stepper for ``duration`` seconds -- the compiled
:class:`~pneugym.network.BatchedNetworkStepper` (``backend="compiled"``, the default) or the
numpy reference :class:`~pneugym.network.stepper.NetworkStepper` (``"reference"``; the two
agree to round-off) -- and records at t = 0 and every ``dt_out`` (the end last): the pressure
of every node and tank, every bladder of each actuator (``Grid.probe`` of the bladder
centres) and the two end cells of every channel, the gas in the network, the cumulative
inflow per source, every valve's flow and position, and every sensor. The valves' schedules
come from the network itself (``schedule`` of a Valve22 / Valve32). :func:`simulate_networks`
runs B networks of one topology (parameters may differ) as one compiled batch, each copy
with its own adaptive steps: copy c gives bit for bit what a run of its network alone gives.

:meth:`NetworkResult.to_json` records the whole network (:func:`network_to_dict`), the run
settings and the initial state, so :func:`simulate_network_from_settings` repeats the run
bit for bit. :func:`apply_overrides` applies ``--set NAME.FIELD=VALUE`` items to a network
dict (``gas.FIELD`` for the gas, ``NAME.bladder.FIELD`` inside an actuator's bladder table).

Units: s, Pa gauge, Pa·m³ (gas, inflow), Pa·m³/s (flows).
"""

from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from pneugym.errors import ParameterError, PneugymError, check_choice, check_positive, check_range, check_table, show
from pneugym.fluid.geometry import BladderActuator
from pneugym.fluid.laws import MAX_GAUGE_PRESSURE_PA
from pneugym.fluid.simulate import (
    MAX_CELLS,
    MAX_OUTPUT_TIMES,
    MAX_OUTPUT_VALUES,
    MAX_TIME_S,
    sample_count,
    sample_times,
)
from pneugym.network.components import CHANNELS, Actuator, Node, Tank
from pneugym.network.description import Network, network_from_dict, network_to_dict

#: Bounds checked before any work (as ``experiment valve``, declared once in
#: pneugym.fluid.simulate): samples per run, stored values and the run time, s.
MAX_OUTPUT_SAMPLES, MAX_DURATION_S = MAX_OUTPUT_TIMES, MAX_TIME_S
#: What a run's JSON is (``kind``), so a repeat can tell it from another file.
RESULT_KIND = "pneugym-network-run"
#: Network steppers: the compiled kernel (default) and the numpy reference.
BACKENDS = ("compiled", "reference")
#: What ``--backend`` may say for a network: the fluid run's names map onto these.
BACKEND_ALIASES = {"auto": "compiled", "numba": "compiled", "compiled": "compiled", "reference": "reference"}


def network_backend(name, option: str = "backend") -> str:
    """The network backend ``name`` means (``auto`` and ``numba``: ``compiled``)."""
    if not isinstance(name, str) or name not in BACKEND_ALIASES:
        raise ParameterError(f"{option} of a network run must be compiled or reference (auto and numba "
                             f"mean compiled), got {show(name)}")
    return BACKEND_ALIASES[name]


@dataclass(frozen=True)
class NetworkRunSettings:
    """How to run a network: ``duration`` and ``dt_out`` (s), the stepper's ``rtol``,
    ``fixed_step`` (s; None: adaptive steps), ``initial_pressure`` (Pa gauge of every
    cell and free node at rest; tanks start at their own ``initial_pressure_pa``) and the
    stepper's ``backend`` (:data:`BACKENDS`)."""

    duration: float = 1.0
    dt_out: float = 0.01
    rtol: float = 1e-4
    fixed_step: float | None = None
    initial_pressure: float = 0.0
    backend: str = "compiled"

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "duration", check_range("duration", self.duration, 0.0, MAX_DURATION_S, low_open=True,
                                           unit="s", scalar=True))
        set_(self, "dt_out", check_positive("dt_out", self.dt_out, "s", scalar=True))
        set_(self, "rtol", check_range("rtol", self.rtol, 1e-12, 1.0, scalar=True))
        if self.fixed_step is not None:
            set_(self, "fixed_step", check_range("fixed_step", self.fixed_step, 0.0, MAX_DURATION_S,
                                                 low_open=True, unit="s", scalar=True))
        set_(self, "initial_pressure", check_range("initial_pressure", self.initial_pressure, -1e10,
                                                   MAX_GAUGE_PRESSURE_PA, unit="Pa gauge", scalar=True))
        set_(self, "backend", check_choice("backend", self.backend, BACKENDS))

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def _bladder_channels(net: Network) -> list[Actuator]:
    return [c for c in net.of_type(Actuator) if isinstance(c.channel, BladderActuator)]


def check_network_size(net: Network) -> int:
    """The cells of every channel together, after checking they are at most
    :data:`~pneugym.fluid.simulate.MAX_CELLS` (before the stepper allocates anything)."""
    cells = sum(c.grid().n_cells for c in net.of_type(*CHANNELS))
    if cells > MAX_CELLS:
        raise ParameterError(f"network: its channels have {cells} cells together; at most {MAX_CELLS}")
    return cells


def values_per_sample(net: Network) -> int:
    """Numbers stored per sample: pressures, gas, inflows, flows, sensors."""
    return (1 + len(net.of_type(Node, Tank)) + sum(a.channel.n_bladders for a in _bladder_channels(net))
            + 2 * len(net.of_type(*CHANNELS)) + 2 * len(net.components) + 1)


class _Reader:
    """The read-outs of a network stepper (docs/network.md "The network stepper") as plain
    floats and dicts, one row per copy: the reference stepper holds one network and gives
    scalars, the compiled one B copies and gives (B, ...) arrays."""

    def __init__(self, stepper, nets: list, batched: bool):
        self.st, self.net, self.batched, self.copies = stepper, nets[0], batched, len(nets)

    def sample(self) -> list[dict]:
        st, net = self.st, self.net
        nodes = {c.name: st.node_pressure(c.name) for c in net.of_type(Node, Tank)}
        bladders = {a.name: np.asarray(st.bladder_pressures(a.name), float) for a in _bladder_channels(net)}
        ends = {c.name: np.asarray(st.channel_pressure(c.name), float) for c in net.of_type(*CHANNELS)}
        gas, inflow, inflows = st.total_gas(), st.source_inflow(), st.source_inflows()
        flows, positions, sensors = st.valve_flows(), st.positions(), st.read_sensors()
        rows = []
        for c in range(self.copies):
            def one(v, c=c):
                return v[c] if self.batched else v

            rows.append({"nodes": {k: float(one(v)) for k, v in nodes.items()},
                         "bladders": {k: one(v) for k, v in bladders.items()},
                         "ends": {k: [float(one(v)[0]), float(one(v)[-1])] for k, v in ends.items()},
                         "gas": float(one(gas)), "inflow": float(one(inflow)),
                         "inflows": {k: float(one(v)) for k, v in inflows.items()},
                         "flows": {k: float(one(v)) for k, v in flows.items()},
                         "positions": {k: str(one(v)) for k, v in positions.items()},
                         "sensors": {k: float(one(v)) for k, v in sensors.items()}})
        return rows

    def stats(self) -> list[dict]:
        per = self.st.copy_stats() if self.batched else [self.st.stats()]
        return [{k: int(v) for k, v in s.items()} for s in per]

    def final_states(self) -> list[dict]:
        if self.batched:
            return [self.st.copy_state(c) for c in range(self.copies)]
        return [self.st.get_state()]

@dataclass
class NetworkResult:
    """Samples of one network run (first row: the start; last row: the end)."""

    network: Network
    settings: NetworkRunSettings
    initial_state: dict | None
    t: np.ndarray                    #: (K,) s
    nodes: dict                      #: name -> (K,) Pa gauge (nodes and tanks)
    bladders: dict                   #: actuator -> (K, N) Pa gauge, per bladder centre
    channel_ends: dict               #: channel -> (K, 2) Pa gauge: first and last cell
    gas: np.ndarray                  #: (K,) Pa m^3
    inflow: np.ndarray               #: (K,) Pa m^3, from every source together
    inflows: dict                    #: source -> (K,) Pa m^3 (when the stepper reports them)
    valve_flows: dict                #: valve -> (K,) Pa m^3/s
    positions: dict                  #: switching valve -> (K,) position
    sensors: dict                    #: sensor -> (K,) Pa or Pa m^3/s
    stats: dict
    final_state: dict | None
    solver_seconds: float

    @property
    def mass_balance_error(self) -> float:
        """max |gas - gas(0) - (inflow - inflow(0))| / gas(0) over the samples."""
        return float(np.max(np.abs(self.gas - self.gas[0] - (self.inflow - self.inflow[0]))) / self.gas[0])

    def repeat_settings(self) -> dict:
        """Everything :func:`simulate_network_from_settings` needs to repeat this run."""
        return {"run": self.settings.to_json(), "network": network_to_dict(self.network),
                "initial_state": self.initial_state}

    def to_json(self) -> dict:
        def lists(d):
            return {k: np.asarray(v).tolist() for k, v in d.items()}

        return {
            "kind": RESULT_KIND, "backend": self.settings.backend,
            "t": self.t.tolist(), "nodes": lists(self.nodes), "bladders": lists(self.bladders),
            "channel_ends": lists(self.channel_ends), "gas": self.gas.tolist(), "inflow": self.inflow.tolist(),
            "inflows": lists(self.inflows), "valve_flows": lists(self.valve_flows),
            "positions": {k: list(v) for k, v in self.positions.items()}, "sensors": lists(self.sensors),
            "mass_balance_error": self.mass_balance_error, "stats": dict(self.stats),
            "solver_seconds": self.solver_seconds, "final_state": self.final_state,
            "settings": self.repeat_settings(),
            "units": {"t": "s", "nodes": "Pa gauge", "bladders": "Pa gauge (bladder centres)",
                      "channel_ends": "Pa gauge (first, last cell)",
                      "gas": "Pa m^3 ((p + p_atm) * volume; divide by R T for kg)",
                      "inflow": "Pa m^3 (cumulative, all sources)", "inflows": "Pa m^3 (cumulative)",
                      "valve_flows": "Pa m^3/s (in -> out; Valve32: into work)",
                      "sensors": "Pa gauge or Pa m^3/s"},
        }


def simulate_network(net: Network, settings: NetworkRunSettings = NetworkRunSettings(), *,
                     initial_state: dict | None = None) -> NetworkResult:
    """Run ``net`` for ``settings.duration`` from rest (or from ``initial_state``, a
    ``get_state()`` dict of the same backend) and sample it every ``settings.dt_out``."""
    if not isinstance(net, Network):
        raise ParameterError(f"network must be a pneugym.network.Network, got {show(net)}")
    return _run([net], settings, initial_state)[0]


def simulate_networks(nets, settings: NetworkRunSettings = NetworkRunSettings(), *,
                      rtol=None) -> list[NetworkResult]:
    """Run B networks of one topology from rest as one compiled batch (one kernel call per
    output interval; ``settings.backend`` must be ``compiled``); ``rtol``: one tolerance per
    network instead of ``settings.rtol``. Result c is bit for bit what
    :func:`simulate_network` gives for ``nets[c]`` (at its rtol), except ``solver_seconds``:
    each result holds its share (1/B) of the batch's solver time."""
    nets = list(nets) if isinstance(nets, (list, tuple)) else None
    if not nets or not all(isinstance(n, Network) for n in nets):
        raise ParameterError("networks must be a non-empty list of pneugym.network.Network")
    if not isinstance(settings, NetworkRunSettings):
        raise ParameterError(f"settings must be a NetworkRunSettings, got {show(settings)}")
    if settings.backend != "compiled":
        raise ParameterError(f"a batch of networks runs on the compiled backend, got backend = "
                             f"{settings.backend!r}")
    per_copy = [settings] * len(nets)
    if rtol is not None:
        values = list(rtol) if isinstance(rtol, (list, tuple, np.ndarray)) else []
        if len(values) != len(nets):
            raise ParameterError(f"rtol must give one value per network ({len(nets)}), got {show(rtol)}")
        per_copy = [dataclasses.replace(settings, rtol=v) for v in values]
    return _run(nets, settings, None, per_copy)


def _stepper(nets: list, settings: NetworkRunSettings, rtol):
    kw = {"rtol": rtol, "initial_pressure": settings.initial_pressure}
    if settings.fixed_step is not None:
        kw["fixed_step"] = settings.fixed_step
    if settings.backend == "reference":
        from pneugym.network.stepper import NetworkStepper

        return NetworkStepper(nets[0], **kw)
    from pneugym.network.batched import BatchedNetworkStepper

    return BatchedNetworkStepper(nets, **kw)


def _run(nets: list, settings: NetworkRunSettings, initial_state, per_copy=None) -> list[NetworkResult]:
    """Run ``nets`` (one, or a compiled batch) under ``settings``; ``per_copy``: each
    network's own settings (their rtol), as its result records them."""
    if not isinstance(settings, NetworkRunSettings):
        raise ParameterError(f"settings must be a NetworkRunSettings, got {show(settings)}")
    per_copy = per_copy or [settings] * len(nets)
    for net in nets:
        net.validate()
        check_network_size(net)
        sample_count(settings.duration, settings.dt_out, values_per_sample(net))
    rtol = per_copy[0].rtol if settings.backend == "reference" else np.array([s.rtol for s in per_copy])
    st = _stepper(nets, settings, rtol)
    if initial_state is not None:
        _set_state(st, initial_state, settings.backend)
    read = _Reader(st, nets, settings.backend == "compiled")
    t0 = float(st.t)
    times = t0 + sample_times(settings.duration, settings.dt_out)
    rows, solver = [[] for _ in nets], 0.0
    for k, ts in enumerate(times):
        if k:
            c0 = time.perf_counter()
            _advance(st, float(ts) - float(st.t))
            solver += time.perf_counter() - c0
        for out, row in zip(rows, read.sample()):
            out.append(row)
    out = []
    for net, own, copy_rows, stats, final in zip(nets, per_copy, rows, read.stats(), read.final_states()):
        res = _collect(copy_rows)
        out.append(NetworkResult(net, own, initial_state, times, res["nodes"], res["bladders"], res["ends"],
                                 res["gas"], res["inflow"], res["inflows"], res["flows"], res["positions"],
                                 res["sensors"], stats, final, solver / len(nets)))
    return out


def _set_state(st, state, backend: str) -> None:
    if not isinstance(state, dict):
        raise ParameterError(f"state must be a table (a get_state() dict), got {show(state)}")
    saved_by = "reference" if "total_inflow" in state else "compiled"  # its own fields tell
    if saved_by != backend:
        raise ParameterError(f"the state was saved by the {saved_by} network stepper; continue it with "
                             f"--backend {saved_by} (this run's backend is {backend})")
    try:
        st.set_state(state)
    except PneugymError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ParameterError(f"state is not a state of this network ({type(exc).__name__}: {exc})") from None


def _advance(st, dt: float) -> None:
    if not dt > 0:
        return
    st.advance(dt)  # a failed step is a SolverError naming its inputs


def _collect(rows: list[dict]) -> dict:
    out = {}
    for key in ("nodes", "bladders", "ends", "inflows", "flows", "sensors"):
        out[key] = {name: np.array([r[key][name] for r in rows]) for name in rows[0][key]}
    out["positions"] = {name: [r["positions"][name] for r in rows] for name in rows[0]["positions"]}
    out["gas"] = np.array([r["gas"] for r in rows])
    out["inflow"] = np.array([r["inflow"] for r in rows])
    return out


def simulate_network_from_settings(settings: dict) -> NetworkResult:
    """Repeat a run from the ``settings`` recorded in its JSON (``to_json()["settings"]``), on
    the backend it records (a run recorded before backends were recorded: the reference)."""
    check_table("settings", settings, ("run", "network"), ("initial_state",))
    run = check_table("settings.run", settings["run"], (),
                      tuple(f.name for f in dataclasses.fields(NetworkRunSettings)))
    net = network_from_dict(settings["network"], "settings.network")
    run = {"backend": "reference", **run}
    return simulate_network(net, NetworkRunSettings(**run), initial_state=settings.get("initial_state"))

# --- --set overrides on a network dict ----------------------------------------------------
def apply_overrides(data: dict, overrides) -> dict:
    """A copy of the network dict ``data`` with ``overrides`` applied: each
    ``"NAME.FIELD=VALUE"`` (or a ``(path, value)`` pair): NAME a component or ``gas``, FIELD
    a field, or a dotted path into a table field (``act1.bladder.n_bladders=6``). VALUE is a
    JSON or TOML literal, else text (:func:`pneugym.settings.parse_value`). The fields
    themselves are checked when the network is built from the result."""
    from pneugym.settings import parse_value

    out = copy.deepcopy(data)
    for item in overrides or ():
        if isinstance(item, tuple):
            key, value, where = item[0], item[1], f"parameter {item[0]!r}"
        else:
            key, sep, text = str(item).partition("=")
            where = f"--set {item!r}"
            if not sep:
                raise ParameterError(f"{where}: expected NAME.FIELD=VALUE, e.g. supply_line.length=0.5")
            value = parse_value(text)
        set_field(out, key.strip(), value, where)
    return out


def set_field(data: dict, key: str, value, where: str = "") -> None:
    """Set ``key`` ("NAME.FIELD[.SUB...]") of the network dict ``data`` in place."""
    where = where or repr(key)
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise ParameterError(f"{where}: a network setting is NAME.FIELD (a component name or gas, then a "
                             f"field), got {key!r}")
    if parts[0] == "gas":
        table = data.setdefault("gas", {})
    else:
        named = [c for c in data.get("components", []) if isinstance(c, dict) and c.get("name") == parts[0]]
        if not named:
            names = [str(c.get("name")) for c in data.get("components", []) if isinstance(c, dict)]
            raise ParameterError(f"{where}: no component named {parts[0]!r}; components: {', '.join(names)}"
                                 f" (or gas)")
        table = named[0]
    if parts[1] in ("type", "name"):
        raise ParameterError(f"{where}: a component's {parts[1]} cannot be set")
    for part in parts[1:-1]:
        sub = table.get(part)
        if sub is None:
            sub = table[part] = {}
        if not isinstance(sub, dict):
            raise ParameterError(f"{where}: {part!r} is not a table ({show(sub)})")
        table = sub
    table[parts[-1]] = value


# --- CSV and plot -------------------------------------------------------------------------
def csv_text(res: NetworkResult) -> str:
    """One row per sample: t_s, every node's and bladder's pressure (Pa gauge), the gas and
    inflows (Pa m^3), valve flows (Pa m^3/s), positions and sensors; the header names each."""
    cols = [("t_s", res.t)]
    cols += [(f"p_{n}_pa", v) for n, v in res.nodes.items()]
    for a, p in res.bladders.items():
        cols += [(f"p_{a}_b{i + 1}_pa", p[:, i]) for i in range(p.shape[1])]
    for c, p in res.channel_ends.items():
        cols += [(f"p_{c}_first_pa", p[:, 0]), (f"p_{c}_last_pa", p[:, 1])]
    cols += [("gas_pa_m3", res.gas), ("inflow_pa_m3", res.inflow)]
    cols += [(f"inflow_{n}_pa_m3", v) for n, v in res.inflows.items()]
    cols += [(f"q_{n}_pa_m3_s", v) for n, v in res.valve_flows.items()]
    cols += [(f"sensor_{n}", v) for n, v in res.sensors.items()]
    text = [(f"position_{n}", v) for n, v in res.positions.items()]
    rows = [",".join([c for c, _ in cols] + [c for c, _ in text])]
    for k in range(res.t.size):
        rows.append(",".join([f"{v[k]:.10g}" for _, v in cols] + [v[k] for _, v in text]))
    return "\n".join(rows) + "\n"


def plot(res: NetworkResult, path):
    """Four panels against time: node pressures; each actuator's mean and last bladder
    (bar gauge); valve positions (switching valves) or flows; the gas balance."""
    from pneugym.report import figure, save_figure

    fig, axes = figure(2, 2, figsize=(11.0, 7.0), sharex=True)
    (ax_n, ax_a), (ax_v, ax_g) = axes
    for name, p in res.nodes.items():
        ax_n.plot(res.t, p / 1e5, label=name)
    ax_n.set_ylabel("node pressure (bar gauge)")
    ax_n.set_title("nodes and tanks", fontsize=9)
    for k, (name, p) in enumerate(res.bladders.items()):
        line = ax_a.plot(res.t, p.mean(axis=1) / 1e5, label=f"{name} mean")[0]
        ax_a.plot(res.t, p[:, -1] / 1e5, ls="--", color=line.get_color(), label=f"{name} last bladder")
    for name, p in res.channel_ends.items():
        if name not in res.bladders:
            ax_a.plot(res.t, p[:, 1] / 1e5, ls=":", label=f"{name} far end")
    ax_a.set_ylabel("pressure (bar gauge)")
    ax_a.set_title("actuators (bladders) and channel far ends", fontsize=9)
    if res.positions:
        ticks = {}
        for k, (name, pos) in enumerate(res.positions.items()):
            order = list(_positions_of(res.network.components[name]))
            ax_v.step(res.t, [k + 0.8 * order.index(p) / max(1, len(order) - 1) for p in pos], where="post",
                      label=name)
            ticks.update({k + 0.8 * i / max(1, len(order) - 1): f"{name}: {p}" for i, p in enumerate(order)})
        ax_v.set_yticks(list(ticks), list(ticks.values()), fontsize=7)
        ax_v.set_title("valve positions", fontsize=9)
    else:
        for name, q in res.valve_flows.items():
            ax_v.plot(res.t, q, label=name)
        ax_v.set_ylabel("valve flow (Pa m^3/s)")
        ax_v.set_title("valve flows", fontsize=9)
    ax_g.plot(res.t, res.gas - res.gas[0], "k-", label="gas in the network - start")
    ax_g.plot(res.t, res.inflow - res.inflow[0], "C1--", label="inflow, all sources")
    for name, q in res.inflows.items():
        ax_g.plot(res.t, q - q[0], ":", label=f"inflow {name}")
    ax_g.set_ylabel("gas (Pa m^3)")
    ax_g.set_title(f"gas balance (error {res.mass_balance_error:.1e} of the start)", fontsize=9)
    for ax in (ax_n, ax_a, ax_v, ax_g):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    for ax in (ax_v, ax_g):
        ax.set_xlabel("time (s)")
    return save_figure(fig, path, dpi=90, tight=True)


def _positions_of(valve) -> tuple:
    return valve.positions


__all__ = ["BACKENDS", "BACKEND_ALIASES", "MAX_DURATION_S", "MAX_OUTPUT_SAMPLES", "MAX_OUTPUT_VALUES",
           "RESULT_KIND", "NetworkResult", "NetworkRunSettings", "apply_overrides", "check_network_size", "csv_text",
           "network_backend", "plot", "sample_count", "sample_times", "set_field", "simulate_network",
           "simulate_network_from_settings", "simulate_networks", "values_per_sample"]
