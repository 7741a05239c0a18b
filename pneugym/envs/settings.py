"""The configuration file of the envs: actuator, gas, env and arm settings in TOML.

A file has up to four tables, every field optional (the default is the paper's Fig. 4
actuator in air; units SI, pressures in Pa gauge unless named absolute)::

    [actuator]          # pneugym.fluid.BladderActuator (Eq. 18)
    n_bladders = 6
    youngs = 5e6        # Pa

    [gas]               # pneugym.fluid.Gas
    viscosity = 1.85e-5 # Pa s

    [env]               # pneugym.envs.PneuConfig (all fields but actuator and gas)
    p_max_pa = 2e5
    target_pressure_range = [0.2, 0.8]

    [arm]               # PneuGym/ArmReach's own arguments (pneugym.envs.config.ARM_ARGUMENTS)
    segment_lengths_m = [0.10, 0.05]
    actuation = "antagonistic"

Every field is documented in docs/configuration.md. This module is the env layer's
:class:`~pneugym.settings.Schema` (:func:`schema`: the tables are the fields of these
dataclasses) and the loader of :mod:`pneugym.settings` bound to it:

* :func:`load_settings` -- a file -> ``{"actuator": {...}, "gas": {...}, "env": {...}}``;
* :func:`apply_overrides` -- ``["actuator.n_bladders=6", "env.p_max_pa=2e5"]`` on top;
* :func:`settings_from_cli` -- both, for ``--config FILE`` and repeated ``--set``;
* :func:`config_from_settings` -- settings -> a validated :class:`~pneugym.envs.PneuConfig`;
* :func:`make_kwargs` -- settings -> ``gym.make`` keyword arguments;
* :func:`actuator_from_dict`, :func:`gas_from_dict` -- one table -> its object;
* :func:`settings_of` -- a PneuConfig -> the tables that make it.
"""

from __future__ import annotations

import dataclasses
import functools

from pneugym import settings as _loader
from pneugym.settings import Schema, merge_make_kwargs, parse_value

#: The tables of a PneuConfig, and then ArmReach's own arguments.
CONFIG_SECTIONS = ("actuator", "gas", "env")
SECTIONS = CONFIG_SECTIONS + ("arm",)
#: PneuConfig fields that have their own table instead of an [env] entry.
OWN_TABLES = ("actuator", "gas")


@functools.cache
def schema() -> Schema:
    """The env layer's schema: [actuator] BladderActuator, [gas] Gas, [env] PneuConfig (but
    its actuator and gas), [arm] ArmReach's arguments."""
    from pneugym.envs.config import ARM_ARGUMENTS, PneuConfig
    from pneugym.fluid import BladderActuator, Gas

    classes = {"actuator": BladderActuator, "gas": Gas, "env": PneuConfig}
    fields = {s: tuple(f.name for f in dataclasses.fields(cls)) for s, cls in classes.items()}
    fields["env"] = tuple(n for n in fields["env"] if n not in OWN_TABLES)
    fields["arm"] = tuple(ARM_ARGUMENTS)
    return Schema(fields=fields, builders=classes, main="env", own_tables=OWN_TABLES,
                  owners={"arm": "ArmReach"})


def section_fields(section: str) -> tuple[str, ...]:
    """The valid field names of a table, in declaration order."""
    return schema().fields[section]


def check_settings(settings: dict, where: str = "settings") -> dict:
    """``settings`` after checking every table and field name (values are checked when
    the objects are built)."""
    return _loader.check_settings(settings, schema(), where)


def load_settings(path) -> dict:
    """The tables of the TOML file ``path``, or of the shipped example of that name
    (``fig4_actuator.toml``: :mod:`pneugym.resources`); names checked (module docstring)."""
    return _loader.load_settings(path, schema())


def apply_overrides(settings: dict, overrides) -> dict:
    """A copy of ``settings`` with ``overrides``, each ``"section.field=value"``
    (``"section={...}"`` merges a whole table; a bare ``"field=value"`` is an [env] field)."""
    return _loader.apply_overrides(settings, overrides, schema())


def settings_from_cli(config_path=None, set_list=None) -> dict:
    """Settings of ``--config FILE`` (None: none) with the ``--set`` items on top."""
    return _loader.settings_from_cli(config_path, set_list, schema())


def make_kwargs(settings: dict) -> dict:
    """``gym.make`` keyword arguments of ``settings``: the [env] and [arm] fields, and the
    [actuator] and [gas] tables as dicts (PneuConfig builds their objects)."""
    return _loader.make_kwargs(settings, schema())


def actuator_from_dict(table: dict, where: str = "actuator"):
    """A :class:`~pneugym.fluid.BladderActuator` from a table of its fields (checked)."""
    return _loader.build(schema(), "actuator", table, where)


def gas_from_dict(table: dict, where: str = "gas"):
    """A :class:`~pneugym.fluid.Gas` from a table of its fields (checked)."""
    return _loader.build(schema(), "gas", table, where)


def config_from_settings(settings: dict, where: str = "settings"):
    """The :class:`~pneugym.envs.PneuConfig` of ``settings`` (tables as :func:`load_settings`
    returns them; a missing table or field keeps its default)."""
    check_settings(settings, where)
    sc = schema()
    objects = {name: _loader.build(sc, name, settings[name], where) for name in OWN_TABLES if name in settings}
    return _loader.build(sc, "env", settings.get("env", {}), where, **objects)


def settings_of(config) -> dict:
    """The tables of a :class:`~pneugym.envs.PneuConfig` (what a file would hold to make it)."""
    def plain(value):
        return list(value) if isinstance(value, tuple) else value

    out = {s: {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
           for s, obj in (("actuator", config.actuator), ("gas", config.gas))}
    out["env"] = {n: plain(getattr(config, n)) for n in section_fields("env")}
    return out


__all__ = ["CONFIG_SECTIONS", "OWN_TABLES", "SECTIONS", "actuator_from_dict", "apply_overrides", "check_settings",
           "config_from_settings", "gas_from_dict", "load_settings", "make_kwargs", "merge_make_kwargs",
           "parse_value", "schema", "section_fields", "settings_from_cli", "settings_of"]
