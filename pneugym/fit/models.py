"""What ``pneugym fit`` fits: an actuator (a settings file) or a network description, with
some of its fields free.

A model evaluates B parameter vectors in **one** stepper batch (:meth:`simulate`): the
actuator model puts B channels in one :class:`~pneugym.fluid.FluidStepper`, the network
model B copies in one :class:`~pneugym.network.BatchedNetworkStepper`. Each copy takes its
own adaptive steps, so the batch gives what B separate runs give; the finite-difference
Jacobian of the fit is one such call.

Free parameters are named as in ``--set``: ``actuator.youngs``, ``gas.viscosity``,
``env.compliance_rad_per_pa`` for an actuator; ``NAME.FIELD`` of any component (or
``gas.FIELD``; ``act1.bladder.youngs`` reaches into a table) for a network.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass

import numpy as np

from pneugym.errors import ParameterError, PneugymError, check_range, show
from pneugym.fit.data import Experiment

#: Fields of an actuator model that may be freed, with their units.
ACTUATOR_FREE = {"actuator.length": "m", "actuator.r_channel": "m", "actuator.r_bladder": "m",
                 "actuator.w_channel": "m", "actuator.w_bladder": "m", "actuator.youngs": "Pa",
                 "actuator.channel_fraction": "", "gas.viscosity": "Pa s", "gas.p_atm": "Pa",
                 "env.compliance_rad_per_pa": "rad/Pa"}
#: Network fields that set the topology or a count: never free.
NETWORK_FIXED = ("cells", "n_bladders", "cells_per_channel", "cells_per_bladder", "longwave_cells", "bladder",
                 "far_end", "rigid", "model", "longwave_form", "position", "schedule", "at", "type", "name")
#: Default bounds: the initial value divided and multiplied by this factor (log scale).
DEFAULT_BOUND_FACTOR = 100.0
#: Default relative tolerance of the fits' solves (tighter than the envs': the Jacobian is
#: a finite difference of solves).
DEFAULT_RTOL = 1e-5
#: A network run's shortest data (s): the envs' default control period.
NETWORK_CONTROL_PERIOD_S = 0.05


@dataclass(frozen=True)
class FreeParameter:
    """One free field: ``name``, ``initial`` value, ``bounds`` (low, high) in its ``unit``;
    ``log``: fitted on a log scale (both bounds > 0)."""

    name: str
    initial: float
    bounds: tuple
    unit: str = ""

    @property
    def log(self) -> bool:
        return self.bounds[0] > 0

    def to_u(self, value):
        """The fit's variable of ``value``: log(value), or value / scale."""
        v = np.asarray(value, dtype=float)
        return np.log(v) if self.log else v / self.scale

    def from_u(self, u):
        u = np.asarray(u, dtype=float)
        return np.exp(u) if self.log else u * self.scale

    @property
    def scale(self) -> float:
        """The unit of a linear parameter's fit variable (its initial magnitude or its range)."""
        return abs(self.initial) or (self.bounds[1] - self.bounds[0])


def parse_free(text: str, model) -> FreeParameter:
    """``NAME`` or ``NAME=LOW:HIGH`` (``--free``) as a :class:`FreeParameter` of ``model``
    (its initial value is the model's; default bounds: initial / 100 to initial * 100 within
    the field's range)."""
    if not isinstance(text, str) or not text.strip():
        raise ParameterError(f"--free: expected NAME or NAME=LOW:HIGH, got {show(text)}")
    name, sep, rng = text.partition("=")
    name = name.strip()
    initial, unit = model.free_initial(name)
    where = f"--free {text}"
    if sep:
        low_text, colon, high_text = rng.partition(":")
        try:
            low, high = float(low_text), float(high_text)
        except ValueError:
            low = high = math.nan
        if not colon or not (math.isfinite(low) and math.isfinite(high)) or not low < high:
            raise ParameterError(f"{where}: bounds must be LOW:HIGH with LOW < HIGH (numbers), got {rng!r}")
    else:
        if not initial > 0:
            raise ParameterError(f"{where}: the initial value is {initial:g}; give bounds NAME=LOW:HIGH")
        low, high = _default_bounds(model, name, initial)
    if not low <= initial <= high:
        raise ParameterError(f"{where}: the initial value {initial:g} {unit} (from the model file or --set) "
                             f"is outside the bounds [{low:g}, {high:g}]")
    for bound in (low, high):
        model.check_value(name, bound, f"{where}: bound {bound:g}")
    return FreeParameter(name, float(initial), (float(low), float(high)), unit)


def _default_bounds(model, name, initial) -> tuple:
    """initial / 100 to initial * 100 within the field's range (the factor shrinks, down to
    1.1, on a side the field refuses)."""
    out = []
    for side in (-1, 1):
        for factor in (DEFAULT_BOUND_FACTOR, 30.0, 10.0, 3.0, 1.5, 1.1):
            value = initial * factor ** side
            try:
                model.check_value(name, value, "")
            except ParameterError:
                continue
            break
        out.append(value)
    return out[0], out[1]


def check_free_set(free) -> list:
    """``free`` as a list after checking the names are distinct and there is one at least."""
    free = list(free)
    if not free:
        raise ParameterError("no free parameter: give at least one --free NAME")
    names = [f.name for f in free]
    for n in names:
        if names.count(n) > 1:
            raise ParameterError(f"--free {n} is given twice")
    return free


# --- the actuator model --------------------------------------------------------------------
class ActuatorModel:
    """One Eq. 18 actuator as the envs run it, from settings tables (``--config`` and
    ``--set``): its fluid model and grid (``env.fluid_model``, ``env.cells_per_channel``),
    its gas, and the compliance c of Eq. 19 (``env.compliance_rad_per_pa`` after
    ``env.compliance_scaling``) for ``tip_angle_rad``. ``rtol``: the solver's tolerance."""

    takes_inlet = True

    def __init__(self, settings: dict, *, rtol: float = DEFAULT_RTOL, source: str | None = None):
        from pneugym.envs.settings import check_settings, config_from_settings

        self.settings = copy.deepcopy(check_settings(settings))
        self.source = source
        self.rtol = check_range("rtol", rtol, 1e-10, 1e-2, scalar=True)
        self.config = config_from_settings(self.settings, source or "settings")
        self.n_bladders = self.config.actuator.n_bladders
        self.p_atm = self.config.gas.p_atm
        self.min_duration_s = self.config.control_period_s

    @classmethod
    def from_file(cls, path=None, overrides=(), **kw) -> "ActuatorModel":
        """The model of a settings file (None: the defaults) with ``--set`` items on top."""
        from pneugym.envs.settings import settings_from_cli

        return cls(settings_from_cli(path, list(overrides)), source=str(path) if path else None, **kw)

    # columns ------------------------------------------------------------------------------
    def column_kind(self, name: str, where: str = "") -> str:
        """"pressure" or "angle" for a column this model produces; ParameterError otherwise."""
        if name == "tip_angle_rad":
            return "angle"
        if name.startswith("bladder_") and name.endswith("_pa"):
            k = name[len("bladder_"):-len("_pa")]
            if k.isdigit() and int(k) < self.n_bladders:
                return "pressure"
            if k.isdigit():
                raise ParameterError(f"{where + ', column ' + name if where else name}: the actuator has "
                                     f"{self.n_bladders} bladders, 0 to {self.n_bladders - 1}")
        raise ParameterError(f"{where + ', column ' + name if where else 'column ' + name}: the model cannot "
                             f"produce it; it produces {self.column_help()}")

    def column_help(self) -> str:
        return f"bladder_K_pa (K = 0 to {self.n_bladders - 1}) and tip_angle_rad"

    def is_source(self, name: str) -> bool:
        return False

    def valve_positions(self, valve: str, where: str) -> tuple:
        raise ParameterError(f"{where}: an actuator has no valve (its inlet_pa column is the applied pressure)")

    # parameters ---------------------------------------------------------------------------
    def free_initial(self, name: str) -> tuple:
        """(initial value, unit) of a free field ``name``."""
        if name not in ACTUATOR_FREE:
            raise ParameterError(f"--free {name}: not a free field of an actuator; allowed: "
                                 f"{', '.join(ACTUATOR_FREE)}")
        section, field = name.split(".")
        obj = {"actuator": self.config.actuator, "gas": self.config.gas, "env": self.config}[section]
        return float(getattr(obj, field)), ACTUATOR_FREE[name]

    def check_value(self, name: str, value: float, where: str) -> None:
        try:
            self._config_with([name], [value])
        except PneugymError as exc:
            raise ParameterError(f"{where}: {exc}") from None

    def settings_with(self, names, values) -> dict:
        """The settings tables with the fields ``names`` set to ``values``."""
        out = copy.deepcopy(self.settings)
        for name, v in zip(names, values):
            section, field = name.split(".")
            out.setdefault(section, {})[field] = float(v)
        return out

    def _config_with(self, names, values):
        from pneugym.envs.settings import config_from_settings

        return config_from_settings(self.settings_with(names, values), "fit")

    # simulation ---------------------------------------------------------------------------
    def simulate(self, names, values, exp: Experiment) -> dict:
        """Column -> (B, samples) predictions of ``exp`` for B rows of ``values`` (one batch)."""
        from pneugym.fluid import FluidStepper

        configs = [self._config_with(names, row) for row in np.atleast_2d(values)]
        grids = [c.actuator.grid(c.fluid_model, cells_per_channel=c.cells_per_channel) for c in configs]
        st = FluidStepper(grids, [c.gas for c in configs], rtol=self.rtol,
                          initial_pressure=exp.initial_pressure_pa)
        n = exp.n_samples
        cells = np.empty((n, len(grids), st.n_cells))
        cells[0] = st.p
        t, inlet = exp.t, exp.inlet_pa
        linear = exp.inlet == "linear"
        for k in range(n - 1):
            if k == 0 or inlet[k] != inlet[k - 1] or linear:
                st.set_inlet("pressure", float(inlet[k]))
            if linear and inlet[k + 1] != inlet[k]:
                st.advance(float(t[k + 1] - t[k]), inlet_pressure_end=float(inlet[k + 1]))
            else:
                st.advance(float(t[k + 1] - t[k]))
            cells[k + 1] = st.p
        probes = np.stack([g.probe(cells[:, b]) for b, g in enumerate(grids)])   # (B, n, N)
        out = {}
        for col in exp.measured:
            if col == "tip_angle_rad":  # Eq. 19: the tip heading is c times the sum of the bladder pressures
                c = np.array([cfg.compliance for cfg in configs])
                out[col] = c[:, None] * probes.sum(axis=2)
            else:
                out[col] = probes[:, :, int(col[len("bladder_"):-len("_pa")])]
        return out

    def non_separable(self, names) -> list:
        """Warnings for free sets the model cannot separate by its form alone."""
        walls = {"actuator.youngs", "actuator.w_channel", "actuator.w_bladder"}
        if walls <= set(names):
            return ["youngs, w_channel and w_bladder cannot be separated: the thin-shell law sees only the "
                    "products youngs*w_channel and youngs*w_bladder (the swelling r/(E w)); free at most two "
                    "of the three"]
        return []

    def saved_text(self, names, values, suffix: str = ".toml") -> str:
        """The settings with the fitted ``values`` as the TOML text of a ``--config`` file."""
        return settings_toml(self.settings_with(names, values),
                             f"fitted by pneugym fit from {self.source or 'the default settings'}")


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise ParameterError(f"cannot write {show(value)} to TOML")


def settings_toml(settings: dict, comment: str = "") -> str:
    """Settings tables as the TOML text of a ``--config`` file (floats exact)."""
    lines = [f"# {comment}"] if comment else []
    for section, table in settings.items():
        lines += ["", f"[{section}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


# --- the network model ---------------------------------------------------------------------
def _get_field(data: dict, key: str):
    parts = key.split(".")
    if parts[0] == "gas":
        table = data.get("gas", {})
    else:
        named = [c for c in data.get("components", []) if c.get("name") == parts[0]]
        if not named:
            names = [str(c.get("name")) for c in data.get("components", [])]
            raise ParameterError(f"--free {key}: no component named {parts[0]!r}; components: {', '.join(names)} "
                                 f"(or gas)")
        table = named[0]
    for part in parts[1:]:
        if not isinstance(table, dict) or part not in table:
            raise ParameterError(f"--free {key}: no field {part!r} (fields: "
                                 f"{', '.join(table) if isinstance(table, dict) else '-'})")
        table = table[part]
    return table


class NetworkModel:
    """A network description (a dict of :func:`~pneugym.network.network_to_dict` form) with
    free ``NAME.FIELD`` fields; measured columns are its sensors, inputs its action-driven
    valves' positions. ``rtol``: the stepper's tolerance."""

    takes_inlet = False

    def __init__(self, data: dict, *, rtol: float = DEFAULT_RTOL, source: str | None = None,
                 control_period_s: float = NETWORK_CONTROL_PERIOD_S):
        from pneugym.network import FlowSensor, PressureSensor, network_from_dict, network_to_dict

        self.network = network_from_dict(data, source or "network")
        self.data = network_to_dict(self.network)
        self.source = source
        self.rtol = check_range("rtol", rtol, 1e-10, 1e-2, scalar=True)
        self.p_atm = self.network.gas.p_atm
        self.min_duration_s = float(control_period_s)
        self.sensors = {s.name: ("flow" if isinstance(s, FlowSensor) else "pressure")
                        for s in self.network.of_type(PressureSensor, FlowSensor)}

    @classmethod
    def from_file(cls, path, overrides=(), **kw) -> "NetworkModel":
        """The model of a network file with ``--set NAME.FIELD=VALUE`` items on top."""
        from pneugym.network import load_network, network_to_dict
        from pneugym.network.simulate import apply_overrides

        data = apply_overrides(network_to_dict(load_network(path)), list(overrides))
        return cls(data, source=str(path), **kw)

    def column_kind(self, name: str, where: str = "") -> str:
        kind = self.sensors.get(name)
        if kind is None:
            raise ParameterError(f"{where + ', column ' + name if where else 'column ' + name}: the network has "
                                 f"no sensor of that name; it produces {self.column_help()}")
        return kind

    def column_help(self) -> str:
        return ", ".join(self.sensors) or "nothing (it has no sensor: add a pressure_sensor)"

    def driven_valves(self) -> dict:
        from pneugym.network import Valve22, Valve32

        return {v.name: v for v in self.network.of_type(Valve22, Valve32) if v.driven_by == "action"}

    def is_source(self, name: str) -> bool:
        """True for the name of one of the network's pressure sources."""
        from pneugym.network import PressureSource

        return isinstance(self.network.components.get(name), PressureSource)

    def valve_positions(self, valve: str, where: str) -> tuple:
        driven = self.driven_valves()
        if valve not in driven:
            raise ParameterError(f"{where}: no action-driven switching valve {valve!r} (those: "
                                 f"{', '.join(driven) or 'none'}; a valve with a schedule follows it)")
        return tuple(driven[valve].positions)

    def free_initial(self, name: str) -> tuple:
        parts = name.split(".")
        if len(parts) < 2 or not all(parts):
            raise ParameterError(f"--free {name}: a network field is NAME.FIELD (a component or gas)")
        if parts[-1] in NETWORK_FIXED:
            raise ParameterError(f"--free {name}: {parts[-1]} sets the network's layout or a count and cannot be "
                                 f"fitted")
        value = _get_field(self.data, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"--free {name}: not a number ({show(value)})")
        return float(value), ""

    def check_value(self, name, value, where) -> None:
        try:
            self._network_with([name], [value])
        except PneugymError as exc:
            raise ParameterError(f"{where}: {exc}") from None

    def data_with(self, names, values) -> dict:
        from pneugym.network.simulate import set_field

        out = copy.deepcopy(self.data)
        for name, v in zip(names, values):
            set_field(out, name, float(v), f"--free {name}")
        return out

    def _network_with(self, names, values):
        from pneugym.network import network_from_dict

        return network_from_dict(self.data_with(names, values), "fit")

    def simulate(self, names, values, exp: Experiment) -> dict:
        from pneugym.network import BatchedNetworkStepper

        nets = [self._network_with(names, row) for row in np.atleast_2d(values)]
        st = BatchedNetworkStepper(nets, rtol=self.rtol, initial_pressure=exp.initial_pressure_pa)
        n = exp.n_samples
        out = {c: np.empty((len(nets), n)) for c in exp.measured}

        def read(k):
            sensors = st.read_sensors()
            for c in exp.measured:
                out[c][:, k] = sensors[c]

        read(0)
        for k in range(n - 1):
            for valve, pos in exp.positions.items():
                if k == 0 or pos[k] != pos[k - 1]:
                    st.set_position(valve, pos[k])
            for source, p in exp.sources.items():
                if k == 0 or p[k] != p[k - 1]:
                    st.set_source_pressure(source, float(p[k]))
            st.advance(float(exp.t[k + 1] - exp.t[k]))
            read(k + 1)
        return out

    def non_separable(self, names) -> list:
        return []

    def saved_text(self, names, values, suffix: str = ".toml") -> str:
        """The network with the fitted ``values``: TOML text for a ``.toml`` suffix, else JSON."""
        from pneugym.network import network_from_dict, network_to_dict
        from pneugym.network.description import network_to_toml

        net = network_from_dict(self.data_with(names, values), "fit")
        return network_to_toml(net) if suffix == ".toml" else json.dumps(network_to_dict(net), indent=1) + "\n"


__all__ = ["ACTUATOR_FREE", "ActuatorModel", "DEFAULT_RTOL", "FreeParameter", "NetworkModel", "check_free_set",
           "parse_free", "settings_toml"]
