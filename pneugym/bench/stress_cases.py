"""Stress cases of the fluid stepper and the environments (the *measure* layer's inputs).

A :class:`StressCase` is one random actuator, gas, grid, control step and inlet schedule
(the parameter mapping of Eq. 29 is in :mod:`pneugym.bench.stress`); :func:`random_case`,
:func:`long_case` and :func:`through_flow_case` draw or build them, :func:`build_stepper` and
:func:`apply_action` turn one into a FluidStepper and its inlet, step by step.
:data:`ENV_SCENARIOS` and :func:`adversarial_actions` are the environment scenarios.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass

import numpy as np

from pneugym.fluid import BladderActuator, FluidStepper, Gas, SegmentedChannel
from pneugym.fluid import scheme as sc
from pneugym.fluid.dimensionless import p_atm_for_pi_P, youngs_for_pi_E
from pneugym.fluid.valve import set_valve

MODELS = ("resolved", "longwave", "uniform")
BACKENDS = ("numba", "reference")
#: Inlet actions of a schedule: (kind, value) pairs. ``value`` is P = p / p_in for
#: "pressure" and for the valve reservoir; "supply" and "vent" are valves to p_in and 0.
INLET_ACTIONS = ("pressure", "supply", "vent", "sealed", "suction")

#: Fixed geometry and gas: the Fig. 4 actuator and air (the fluid layer's defaults); the
#: uniform tube has the connecting channels' radius and wall.
FIG4 = BladderActuator()
AIR = Gas()
R_CHANNEL = FIG4.r_channel


@dataclass(frozen=True)
class StressCase:
    """One stress case; ``schedule`` holds one inlet action per control step.

    Each action is ``(kind, value)``: ``("pressure", P)`` holds the inlet at P * p_in
    (``"suction"``: at ``P_floor * (1 - value)``, i.e. a fraction ``value`` above the
    floor), ``("supply", _)`` / ``("vent", _)`` open the valve to p_in / atmosphere,
    ``("sealed", _)`` closes it. ``ramp`` makes pressure actions ramp linearly to their
    value over the step (``advance(dt, inlet_pressure_end=...)``) instead of jumping.
    """

    model: str = "resolved"
    n_bladders: int = 10
    cells: int = 50
    pi_E: float = 0.5
    pi_P: float = 1.0
    p_in: float = 1e5
    dt: float = 0.1
    schedule: tuple = (("pressure", 1.0),)
    outlet: tuple = ("sealed", 0.0)
    backend: str = "numba"
    rtol: float = 1e-4
    conductance: float | None = None
    ramp: bool = False
    initial: float = 0.0  # uniform initial gauge pressure / p_in (above the floor)
    #: radius of the connecting channels (the uniform tube's radius), m; the through-flow
    #: case widens it to 1 mm, so the gas passing per step is 10^4 times what the channel holds
    r_channel: float = R_CHANNEL

    @property
    def n_steps(self) -> int:
        return len(self.schedule)

    @property
    def p_floor_rel(self) -> float:
        """Lowest allowed boundary pressure divided by p_in: max(-Π_P, -Π_E)."""
        return max(-self.pi_P, -self.pi_E)

    def label(self) -> str:
        return (f"{self.model}/{self.backend} N={self.n_bladders} cells={self.cells} "
                f"Pi_E={self.pi_E:.3g} Pi_P={self.pi_P:.3g} p_in={self.p_in:.3g} Pa "
                f"dt={self.dt:.3g} s steps={self.n_steps} rtol={self.rtol:g}")

    def summary(self) -> dict:
        d = asdict(self)
        d.pop("schedule")
        kinds = [a[0] for a in self.schedule]
        d["n_steps"] = self.n_steps
        d["schedule_kinds"] = {k: kinds.count(k) for k in INLET_ACTIONS if k in kinds}
        return d


def youngs_modulus(case: StressCase) -> float:
    """E = Π_E p_in r_ref / w_ref for the softest tube (module docstring)."""
    if case.model == "uniform":
        return youngs_for_pi_E(case.pi_E, case.p_in, case.r_channel, FIG4.w_channel)
    return youngs_for_pi_E(case.pi_E, case.p_in, FIG4.r_bladder, FIG4.w_bladder)


def build_grid(case: StressCase):
    """The grid of a case (cell count as close to ``case.cells`` as the model allows)."""
    E = youngs_modulus(case)
    if case.model == "uniform":
        return SegmentedChannel.uniform(FIG4.length, case.r_channel, FIG4.w_channel, E,
                                        max(1, case.cells)).grid()
    act = dataclasses.replace(FIG4, n_bladders=case.n_bladders, r_channel=case.r_channel, youngs=E)
    if case.model == "longwave":
        return act.grid("longwave", longwave_cells=max(2, case.cells))
    per = max(2, round(case.cells / case.n_bladders))
    cpc = max(1, math.ceil(0.75 * per))
    return act.grid("resolved", cells_per_channel=cpc, cells_per_bladder=max(1, per - cpc))


def build_stepper(case: StressCase, *, max_principle_slack: float = 1.0):
    """The FluidStepper of a case (its grid, air at p_atm = Π_P p_in, its far end held or sealed)."""
    grid = build_grid(case)
    gas = dataclasses.replace(AIR, p_atm=p_atm_for_pi_P(case.pi_P, case.p_in))
    st = FluidStepper(grid, gas, rtol=case.rtol, backend=case.backend,
                      initial_pressure=case.initial * case.p_in,
                      max_principle_slack=max_principle_slack)
    kind, value = case.outlet
    if kind == "pressure":
        st.set_outlet("pressure", pressure=_outlet_pressure(case, value))
    return st


def _outlet_pressure(case: StressCase, value: float) -> float:
    return max(value, case.p_floor_rel * 0.5) * case.p_in

#: The valve actions of a schedule as states of the three-way valve (pneugym.fluid.valve).
_VALVE_STATE = {"supply": "supply", "sealed": "hold", "vent": "vent"}


def apply_action(st, case: StressCase, action) -> float | None:
    """Set the inlet for one control step; returns the ramp end pressure (Pa) or None."""
    kind, value = action
    if kind in _VALVE_STATE:
        set_valve(st, _VALVE_STATE[kind], case.p_in, case.conductance)
        return None
    # suction: a fraction ``value`` of |floor| above the stepper's own floor (which keeps a
    # 1e-9 relative margin from max(-p_atm, collapse))
    p = float(st.p_floor[0]) * (1.0 - value) if kind == "suction" else value * case.p_in
    if case.ramp and st.in_kind[0] == sc.BC_PRESSURE:
        return p
    st.set_inlet("pressure", pressure=p)
    return None

# --- random cases (the command; the tests build cases with hypothesis) --------------------

def _log_uniform(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def random_schedule(rng, n_steps: int, style: str | None = None) -> tuple:
    """One inlet action per step. Styles: random switching, alternating extremes, suction."""
    style = style or rng.choice(["random", "alternate", "suction", "steps"])
    if style == "blocks":  # random actions held for 1..200 steps (long runs)
        out = []
        while len(out) < n_steps:
            out += [random_schedule(rng, 1, "random")[0]] * int(rng.integers(1, 201))
        return tuple(out[:n_steps])
    out = []
    for k in range(n_steps):
        if style == "alternate":
            out.append(("pressure", 1.0) if k % 2 == 0 else ("suction", 1e-6))
        elif style == "suction":
            out.append(("suction", float(10 ** rng.uniform(-9, 0))) if rng.random() < 0.7
                       else ("pressure", float(rng.uniform(0, 1))))
        elif style == "steps":
            out.append(("pressure", 1.0 if (k // max(1, n_steps // 4)) % 2 == 0 else 0.0))
        else:
            kind = INLET_ACTIONS[rng.integers(len(INLET_ACTIONS))]
            if kind == "pressure":
                val = float(rng.choice([0.0, 1.0, rng.uniform(0, 1)]))
            elif kind == "suction":
                val = float(10 ** rng.uniform(-9, 0))
            else:
                val = 0.0
            out.append((kind, val))
    return tuple(out)


def random_case(rng, n_steps: int, *, max_cells: int = 2000, reference: bool | None = None
                ) -> StressCase:
    """A case drawn over the whole parameter space of the stress run (see the module docstring)."""
    model = MODELS[rng.integers(len(MODELS))]
    n_b = int(round(_log_uniform(rng, 1, 100)))
    cells = int(round(_log_uniform(rng, 10, max_cells)))
    if model == "resolved":
        cells = max(cells, 2 * n_b)
    if reference is None:
        reference = cells <= 60 and rng.random() < 0.3
    if reference:  # the numpy reference costs ~1 ms per step: keep its cases small
        cells = min(cells, 60)
        n_b = max(1, min(n_b, cells // 2))
    outlet = ("sealed", 0.0) if rng.random() < 0.7 else ("pressure", float(rng.uniform(-0.5, 1)))
    g = None if rng.random() < 0.5 else _log_uniform(rng, 1e-16, 1e-9)
    pi_E, pi_P = _log_uniform(rng, 1e-2, 1e4), _log_uniform(rng, 1e-2, 1e3)
    # at rest, partly filled, or partly evacuated (a fraction of the floor max(-Π_P, -Π_E))
    initial = float(rng.choice([0.0, 0.0, rng.uniform(0, 1),
                                rng.uniform(0, 0.999) * max(-pi_P, -pi_E)]))
    return StressCase(
        model=model, n_bladders=n_b, cells=cells, pi_E=pi_E, pi_P=pi_P,
        p_in=_log_uniform(rng, 1e3, 1e6), dt=_log_uniform(rng, 1e-5, 10.0),
        schedule=random_schedule(rng, n_steps), outlet=outlet,
        backend="reference" if reference else "numba",
        rtol=float(rng.choice([1e-3, 1e-4] if reference else [1e-3, 1e-4, 1e-6])), conductance=g,
        ramp=bool(rng.random() < 0.25), initial=initial,
    )


def long_case(rng, n_steps: int) -> StressCase:
    """A small, fast case for a long run: long-wave or uniform tube, 10-20 cells, random
    inlet actions held for 1-200 control steps of 1e-4..1e-2 s."""
    model = "longwave" if rng.random() < 0.5 else "uniform"
    return StressCase(model=model, n_bladders=10, cells=int(rng.integers(10, 21)),
                      pi_E=_log_uniform(rng, 1e-1, 1e3), pi_P=_log_uniform(rng, 1e-1, 1e2),
                      p_in=_log_uniform(rng, 1e4, 1e6), dt=_log_uniform(rng, 1e-4, 1e-2),
                      schedule=random_schedule(rng, n_steps, "blocks"), backend="numba",
                      rtol=1e-3)


def through_flow_case(n_steps: int, backend: str = "numba") -> StressCase:
    """Gas flowing through the Fig. 4 actuator with 1 mm connecting channels: inlet held
    at 1 bar, far end held at 0, ``n_steps`` control steps of 50 ms. About
    10^4 times the gas in the channel passes it every control step, so a bookkeeping sum
    that loses digits shows as a mass-balance drift growing with the steps (it reached
    4.4e-9 after 2e4 steps before the compensated sums and the separate linearised
    boundary corrections)."""
    return StressCase(model="resolved", n_bladders=10, cells=50, pi_E=0.5, pi_P=1.0, p_in=1e5,
                      dt=0.05, schedule=(("pressure", 1.0),) * n_steps,
                      outlet=("pressure", 0.0), backend=backend, rtol=1e-4,
                      r_channel=1e-3)


# --- environments -----------------------------------------------------------------------

ENV_IDS = ("PneuGym/BendReach-v0", "PneuGym/ValveReach-v0")
SOFT_RANDOM = dict(randomize_pi_e=(0.05, 20.0), randomize_pi_p=(0.05, 20.0),
                   randomize_viscosity=(0.2, 5.0), randomize_compliance=(0.5, 2.0))
#: (env id, action style, settings): each env under random, alternating-extreme,
#: out-of-range and held-supply actions, over default, long-wave, 10 bar, lagged-regulator,
#: long- and short-period and domain-randomised configurations.
ENV_SCENARIOS = (
    ("PneuGym/BendReach-v0", "random", {}),
    ("PneuGym/BendReach-v0", "alternate", {"p_max_pa": 1e6, "fluid_model": "longwave"}),
    ("PneuGym/BendReach-v0", "out_of_range", {"regulator_lag_s": 0.02, **SOFT_RANDOM}),
    ("PneuGym/BendReach-v0", "alternate", {"control_period_s": 1.0, "p_max_pa": 5e5,
                                           "randomize_pi_e": (0.05, 1.0)}),
    ("PneuGym/ValveReach-v0", "random", {}),
    ("PneuGym/ValveReach-v0", "alternate", {"p_max_pa": 1e6, **SOFT_RANDOM}),
    ("PneuGym/ValveReach-v0", "hold_supply", {"fluid_model": "longwave", "control_period_s": 1e-3}),
    ("PneuGym/ValveReach-v0", "random", {"control_period_s": 0.5, "p_max_pa": 1e6,
                                         "randomize_pi_e": (0.05, 1.0)}),
)


def scenario_label(k: int) -> str:
    env_id, style, _ = ENV_SCENARIOS[k]
    return f"E{k} {env_id.split('/')[-1]} {style}"


def scenario_settings(k: int) -> str:
    return ", ".join(f"{a}={b}" for a, b in ENV_SCENARIOS[k][2].items()) or "defaults"


def adversarial_actions(space, rng, n: int, style: str):
    """Actions for an env's action space: random, alternating extremes, out of range (Box:
    beyond [-1, 1] by up to 1e30, which the env clips), or the supply held open."""
    import gymnasium as gym

    out = []
    discrete = isinstance(space, gym.spaces.Discrete)
    for k in range(n):
        if discrete:
            if style == "alternate":
                a = space.start + (0 if k % 2 == 0 else space.n - 1)
            elif style == "hold_supply":
                a = space.start if k % 50 else space.start + 1
            else:
                a = int(space.sample())
            out.append(int(a))
            continue
        lo, hi = space.low, space.high
        if style == "alternate":
            a = lo if k % 2 == 0 else hi
        elif style == "out_of_range":
            a = np.where(rng.random(space.shape) < 0.5, lo - 10.0 ** rng.uniform(-3, 3),
                         hi + 10.0 ** rng.uniform(-3, 3))
            if k % 7 == 0:  # huge but finite in float32
                a = np.full(space.shape, 1e30 if k % 14 else -1e30)
        elif style == "hold_supply":
            a = hi
        else:
            a = rng.uniform(lo, hi)
        out.append(np.asarray(a, dtype=space.dtype))
    return out


def bad_actions(space):
    """Actions the env must refuse with ValueError (non-finite; out of range for Discrete)."""
    import gymnasium as gym

    if isinstance(space, gym.spaces.Discrete):
        return [space.start + space.n, space.start - 1, 0.5, float("nan"), "supply"]
    return [np.full(space.shape, np.nan, dtype=space.dtype),
            np.full(space.shape, np.inf, dtype=space.dtype),
            np.full(space.shape, -np.inf, dtype=space.dtype)]



# --- random networks ------------------------------------------------------------

#: Source kinds of a random network: an ideal pressure, a lagged regulator, a finite tank.
NETWORK_SOURCES = ("pressure", "regulator", "tank")
#: How each actuator of a random network hangs on the manifold.
NETWORK_BRANCHES = ("direct", "tube", "orifice", "check_valve", "valve22")


@dataclass(frozen=True)
class NetworkCase:
    """A random network (its ``network_to_dict`` form, valve schedules inside), run for
    ``n_steps`` control steps of ``dt`` seconds at ``rtol`` from rest."""

    data: dict
    dt: float
    n_steps: int
    rtol: float = 1e-4
    source: str = "pressure"

    def network(self):
        from pneugym.network.description import network_from_dict

        return network_from_dict(self.data, "stress network")

    @property
    def schedule(self) -> tuple:
        """(valve, schedule) of every scheduled valve."""
        return tuple((c["name"], c["schedule"]) for c in self.data["components"] if c.get("schedule"))

    def _count(self, kind: str) -> int:
        return sum(c["type"] == kind for c in self.data["components"])

    def bounds(self) -> tuple[float, float]:
        """The maximum-principle range, Pa gauge: the rest state (0), every source's and
        regulator's pressure and every tank's initial pressure."""
        values = [0.0]
        for c in self.data["components"]:
            values += [float(c[k]) for k in ("pressure_pa", "set_pressure_pa", "initial_pressure_pa") if k in c]
        return min(values), max(values)

    def label(self) -> str:
        tubes = [c["length"] for c in self.data["components"] if c["type"] == "tube"]
        return (f"network {self.source} actuators={self._count('actuator')} tubes={len(tubes)} "
                f"({min(tubes):.2g}..{max(tubes):.2g} m) dt={self.dt:.3g} s steps={self.n_steps} rtol={self.rtol:g}")

    def summary(self) -> dict:
        return {"source": self.source, "dt": self.dt, "n_steps": self.n_steps, "rtol": self.rtol,
                "actuators": self._count("actuator"), "network": self.data}


def _random_schedule_of(rng, positions, span: float) -> list:
    """Switching events [(t, position)] at random times in (0, span) s."""
    times = np.sort(rng.uniform(0.0, span, int(rng.integers(0, 6))))
    times = np.unique(times[times > 0])
    return [[float(t), str(rng.choice(positions))] for t in times]


def _flow_fields(rng) -> dict:
    """An ISO 6358 element (C, b) that chokes at bar-level drops, or (1 in 4) a linear one."""
    if rng.random() < 0.25:
        return {"conductance_m3": _log_uniform(rng, 1e-13, 1e-11)}
    return {"C": _log_uniform(rng, 1e-10, 1e-8), "b": float(rng.uniform(0.0, 0.8))}


def _tube_fields(rng, length_range=(0.01, 2.0)) -> dict:
    """A tube of 1 cm - 2 m, 0.5-2 mm bore, rigid or with a polyurethane wall."""
    radius = float(rng.uniform(0.5e-3, 2e-3))
    out = {"length": _log_uniform(rng, *length_range), "radius": radius, "cells": int(rng.integers(3, 9))}
    if rng.random() < 0.5:
        out["rigid"] = True
    else:
        out.update(wall=radius * float(rng.uniform(0.3, 0.8)), youngs=_log_uniform(rng, 1e7, 1e8))
    return out


def random_network_case(rng, n_steps: int, *, max_actuators: int = 8) -> NetworkCase:
    """A random network: a pressure source, regulator or (small, so it runs empty) tank; a
    supply tube of 1 cm - 2 m; a 3/2 valve with a random schedule; a manifold (no volume or
    0.1-10 uL); 1-``max_actuators`` actuators, each directly on the manifold or behind a tube,
    an orifice, a check valve or a scheduled 2/2 valve; sometimes a leak to the atmosphere."""
    dt = _log_uniform(rng, 1e-3, 0.2)
    span = dt * n_steps
    p_src = _log_uniform(rng, 2e4, 3e5)
    source = str(rng.choice(NETWORK_SOURCES))
    comps, conns = [], []

    def add(kind, name, **fields):
        comps.append({"type": kind, "name": name, **fields})

    def join(port, node):
        conns.append({"port": port, "node": node})

    def volume(p_zero=0.4):
        return 0.0 if rng.random() < p_zero else _log_uniform(rng, 1e-7, 1e-5)

    if source == "tank":
        add("tank", "source", volume_m3=_log_uniform(rng, 1e-7, 1e-5), initial_pressure_pa=p_src)
    elif source == "regulator":
        add("regulator", "source", set_pressure_pa=p_src, lag_s=_log_uniform(rng, 1e-3, 0.1),
            max_flow=_log_uniform(rng, 0.1, 100.0))
    else:
        add("pressure_source", "source", pressure_pa=p_src)
    add("node", "n_source", volume_m3=0.0)
    add("atmosphere", "atmosphere")
    add("node", "exhaust", volume_m3=0.0)
    add("tube", "supply", **_tube_fields(rng))
    add("node", "valve_in", volume_m3=volume())
    manifold = volume(0.3)
    add("node", "manifold", volume_m3=manifold)
    start = str(rng.choice(["supply", "hold", "vent"]))
    add("valve32", "valve", position=start, schedule=_random_schedule_of(rng, ["supply", "hold", "vent"], span),
        **_flow_fields(rng))
    join("source.out", "n_source")
    join("atmosphere.out", "exhaust")
    join("supply.inlet", "n_source")
    join("supply.far", "valve_in")
    join("valve.supply", "valve_in")
    join("valve.work", "manifold")
    join("valve.vent", "exhaust")
    for i in range(int(rng.integers(1, max_actuators + 1))):
        act = f"act{i + 1}"
        add("actuator", act, bladder={"n_bladders": int(rng.integers(1, 11))},
            cells_per_channel=int(rng.integers(1, 3)))
        branch = str(rng.choice(NETWORK_BRANCHES))
        if branch == "direct":
            join(f"{act}.inlet", "manifold")
            continue
        node = f"n_{act}"
        add("node", node, volume_m3=volume())
        join(f"{act}.inlet", node)
        if branch == "tube":
            add("tube", f"line{i + 1}", **_tube_fields(rng))
            join(f"line{i + 1}.inlet", "manifold")
            join(f"line{i + 1}.far", node)
            continue
        name = f"{branch}{i + 1}"
        if branch == "orifice":
            add("orifice", name, C=_log_uniform(rng, 1e-10, 1e-8), b=float(rng.uniform(0.0, 0.8)))
        elif branch == "check_valve":
            add("check_valve", name, C=_log_uniform(rng, 1e-10, 1e-8), b=float(rng.uniform(0.0, 0.8)),
                cracking_pressure_pa=float(rng.choice([0.0, rng.uniform(0.0, 2e4)])))
        else:
            add("valve22", name, position=str(rng.choice(["open", "closed"])),
                schedule=_random_schedule_of(rng, ["open", "closed"], span), **_flow_fields(rng))
        join(f"{name}.in", "manifold")
        join(f"{name}.out", node)
    if manifold > 0 and rng.random() < 0.3:  # (with no volume it would close a loop of valves)
        add("orifice", "leak", C=_log_uniform(rng, 1e-11, 1e-9), b=float(rng.uniform(0.0, 0.8)))
        join("leak.in", "manifold")
        join("leak.out", "exhaust")
    add("pressure_sensor", "p_manifold", at="manifold")
    add("flow_sensor", "q_valve", at="valve")
    data = {"components": comps, "connections": conns}
    return NetworkCase(data, dt, n_steps, rtol=float(rng.choice([1e-3, 1e-4])), source=source)
