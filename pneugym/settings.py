"""The configuration file: actuator, gas and environment settings in TOML.

A file has up to three tables, every field optional (the default is the paper's Fig. 4
actuator in air; units SI, pressures in Pa gauge unless named absolute)::

    [actuator]          # pneugym.fluid.BladderActuator (Eq. 18)
    n_bladders = 6
    youngs = 5e6        # Pa

    [gas]               # pneugym.fluid.Gas
    viscosity = 1.85e-5 # Pa s

    [env]               # pneugym.envs.PneuConfig (all fields but actuator and gas)
    p_max_pa = 2e5
    target_pressure_range = [0.2, 0.8]

    [arm]               # PneuGym/ArmReach's own arguments (pneugym.envs.arm.ARM_ARGUMENTS)
    segment_lengths_m = [0.10, 0.05]
    actuation = "antagonistic"

Every field is documented in docs/configuration.md. The API:

* :func:`load_settings` -- a file -> ``{"actuator": {...}, "gas": {...}, "env": {...}}``;
* :func:`apply_overrides` -- ``["actuator.n_bladders=6", "env.p_max_pa=2e5"]`` on top;
* :func:`settings_from_cli` -- both, for ``--config FILE`` and repeated ``--set``;
* :func:`config_from_settings` -- settings -> a validated :class:`~pneugym.envs.PneuConfig`;
* :func:`make_kwargs` -- settings -> ``gym.make`` keyword arguments;
* :func:`actuator_from_dict`, :func:`gas_from_dict` -- one table -> its object.

Unknown tables and fields raise a :class:`~pneugym.errors.ParameterError` that names the
file, the table and the field and lists the valid ones.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import sys

from pneugym.errors import ParameterError, show
from pneugym.resources import resolve

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: The tables of a PneuConfig, and then ArmReach's own arguments.
CONFIG_SECTIONS = ("actuator", "gas", "env")
SECTIONS = CONFIG_SECTIONS + ("arm",)
#: PneuConfig fields that have their own table instead of an [env] entry.
_OWN_TABLE = ("actuator", "gas")


def _section_class(section: str):
    from pneugym.envs.config import PneuConfig
    from pneugym.fluid import BladderActuator, Gas

    return {"actuator": BladderActuator, "gas": Gas, "env": PneuConfig}[section]


def section_fields(section: str) -> tuple[str, ...]:
    """The valid field names of a table, in declaration order."""
    if section == "arm":
        from pneugym.envs.arm import ARM_ARGUMENTS

        return ARM_ARGUMENTS
    names = tuple(f.name for f in dataclasses.fields(_section_class(section)))
    return tuple(n for n in names if n not in _OWN_TABLE) if section == "env" else names


def _check_section(section: str, table, where: str) -> dict:
    """``table`` after checking it is a table of known fields of ``section``."""
    if section not in SECTIONS:
        raise ParameterError(f"{where}: unknown section [{section}]; valid sections: "
                             f"{', '.join(SECTIONS)}")
    if not isinstance(table, dict):
        raise ParameterError(f"{where}: [{section}] must be a table of fields, got {table!r}")
    valid = section_fields(section)
    for name in table:
        if name not in valid:
            hint = ""
            if section == "env" and name in _OWN_TABLE:
                hint = f" (it has its own [{name}] section)"
            elif section == "env" and name in section_fields("arm"):
                hint = f" (it is ArmReach's: [arm] {name}, --set arm.{name}=...)"
            raise ParameterError(f"{where}: unknown setting {name!r} (no such field in [{section}]){hint}; "
                                 f"valid fields: {', '.join(valid)}")
    return table


def check_settings(settings: dict, where: str = "settings") -> dict:
    """``settings`` after checking every table and field name (values are checked when
    the objects are built)."""
    if not isinstance(settings, dict):
        raise ParameterError(f"{where}: settings must be a table, got {settings!r}")
    for section, table in settings.items():
        _check_section(section, table, where)
    return settings


def load_settings(path) -> dict:
    """The tables of the TOML file ``path``, or of the shipped example of that name
    (``fig4_actuator.toml``: :mod:`pneugym.resources`); names checked (module docstring)."""
    path = resolve(path, "model")
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"configuration file {str(path)!r} does not exist") from None
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{path}: not a readable TOML file ({exc})") from None
    except RecursionError:
        raise ParameterError(f"{path}: not a readable TOML file (nested too deeply)") from None
    return check_settings(data, str(path))


def parse_value(text: str):
    """A ``--set`` value: a JSON or TOML literal (number, bool, array, table), else the
    text itself as a string (so ``fluid_model=longwave`` needs no quotes)."""
    text = text.strip()
    try:
        try:
            return json.loads(text)
        except ValueError:
            pass
        try:
            return tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            return text
    except RecursionError:
        raise ParameterError(f"value {show(text)} nests lists or tables too deeply") from None


def apply_overrides(settings: dict, overrides) -> dict:
    """A copy of ``settings`` with ``overrides``, each ``"section.field=value"``.

    ``"section={...}"`` merges a whole table (JSON or TOML inline table); a bare
    ``"field=value"`` is an [env] field. Values are parsed by :func:`parse_value`.
    """
    out = copy.deepcopy(check_settings(settings))
    for item in overrides or ():
        where = f"--set {item!r}"
        key, sep, text = str(item).partition("=")
        key = key.strip()
        if not sep or not key:
            raise ParameterError(f"{where}: expected section.field=value (KEY=VALUE), e.g. "
                                 f"actuator.n_bladders=6")
        value = parse_value(text)
        parts = key.split(".")
        if len(parts) == 1 and key in SECTIONS:
            table = _check_section(key, value, where)
            out.setdefault(key, {}).update(table)
            continue
        if len(parts) == 1:
            parts = ["env", key]
        if len(parts) != 2:
            raise ParameterError(f"{where}: a key is section.field (sections: {', '.join(SECTIONS)}), "
                                 f"got {key!r}")
        section, name = parts
        _check_section(section, {name: value}, where)
        out.setdefault(section, {})[name] = value
    return out


def settings_from_cli(config_path=None, set_list=None) -> dict:
    """Settings of ``--config FILE`` (None: none) with the ``--set`` items on top."""
    base = load_settings(config_path) if config_path else {}
    return apply_overrides(base, set_list or [])


def make_kwargs(settings: dict) -> dict:
    """``gym.make`` keyword arguments of ``settings``: the [env] and [arm] fields, and the
    [actuator] and [gas] tables as dicts (PneuConfig builds their objects)."""
    check_settings(settings)
    out = {**settings.get("env", {}), **settings.get("arm", {})}
    out.update({name: dict(settings[name]) for name in _OWN_TABLE if name in settings})
    return out


def merge_make_kwargs(base: dict, overrides: dict) -> dict:
    """``base`` gym.make keyword arguments with ``overrides`` on top; an actuator or gas
    table given as a dict on both sides is merged field by field."""
    out = dict(base)
    for key, value in overrides.items():
        if key in _OWN_TABLE and isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def _build(section: str, table, where: str, **objects):
    """``section``'s object from ``table`` (plus already built ``objects``), errors prefixed."""
    cls = _section_class(section)
    if isinstance(table, cls):
        return table
    try:
        return cls(**_check_section(section, table, where), **objects)
    except ParameterError as exc:
        raise ParameterError(f"{where}: [{section}] {exc}") from None


def actuator_from_dict(table: dict, where: str = "actuator"):
    """A :class:`~pneugym.fluid.BladderActuator` from a table of its fields (checked)."""
    return _build("actuator", table, where)


def gas_from_dict(table: dict, where: str = "gas"):
    """A :class:`~pneugym.fluid.Gas` from a table of its fields (checked)."""
    return _build("gas", table, where)


def config_from_settings(settings: dict, where: str = "settings"):
    """The :class:`~pneugym.envs.PneuConfig` of ``settings`` (tables as :func:`load_settings`
    returns them; a missing table or field keeps its default)."""
    check_settings(settings, where)
    objects = {name: _build(name, settings[name], where) for name in _OWN_TABLE if name in settings}
    return _build("env", settings.get("env", {}), where, **objects)


def settings_of(config) -> dict:
    """The tables of a :class:`~pneugym.envs.PneuConfig` (what a file would hold to make it)."""
    def plain(value):
        return list(value) if isinstance(value, tuple) else value

    out = {s: {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
           for s, obj in (("actuator", config.actuator), ("gas", config.gas))}
    out["env"] = {n: plain(getattr(config, n)) for n in section_fields("env")}
    return out
