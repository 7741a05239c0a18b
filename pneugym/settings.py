"""The configuration file loader: TOML tables of settings, checked against a schema.

This module has no schema of its own: the layer whose objects a file configures hands it one
(a :class:`Schema`: the tables, their fields and the class each table builds). The env layer's
schema -- the actuator, gas, env and arm tables of a PneuConfig and ArmReach -- and the
functions bound to it are :mod:`pneugym.envs.settings`; that is what a user calls::

    [actuator]          # pneugym.fluid.BladderActuator (Eq. 18)
    n_bladders = 6

    [env]               # pneugym.envs.PneuConfig (all fields but actuator and gas)
    p_max_pa = 2e5

Here, each taking the ``schema``:

* :func:`load_settings` -- a file -> ``{"actuator": {...}, "gas": {...}, "env": {...}}``;
* :func:`apply_overrides` -- ``["actuator.n_bladders=6", "env.p_max_pa=2e5"]`` on top;
* :func:`settings_from_cli` -- both, for ``--config FILE`` and repeated ``--set``;
* :func:`make_kwargs` -- settings -> keyword arguments (the main and extra tables' fields,
  the own tables as dicts);
* :func:`build` -- one table -> its object;

and, schema-free, :func:`parse_value` (a ``--set`` value) and :func:`merge_make_kwargs`.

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


@dataclasses.dataclass(frozen=True)
class Schema:
    """What a settings file may hold.

    ``fields``: section -> its valid field names (in declaration order); ``builders``:
    section -> the class (or callable) its table builds, for the sections that build one;
    ``main``: the section a bare ``field=value`` is a field of; ``own_tables``: fields of
    ``main`` that have their own section instead (their tables are dicts in
    :func:`make_kwargs`); ``owners``: section -> who takes it, for the hint of a field given
    in ``main`` that belongs there (``{"arm": "ArmReach"}``)."""

    fields: dict
    builders: dict
    main: str = "env"
    own_tables: tuple = ()
    owners: dict = dataclasses.field(default_factory=dict)

    @property
    def sections(self) -> tuple:
        return tuple(self.fields)


def _check_section(schema: Schema, section: str, table, where: str) -> dict:
    """``table`` after checking it is a table of known fields of ``section``."""
    if section not in schema.fields:
        raise ParameterError(f"{where}: unknown section [{section}]; valid sections: "
                             f"{', '.join(schema.sections)}")
    if not isinstance(table, dict):
        raise ParameterError(f"{where}: [{section}] must be a table of fields, got {table!r}")
    valid = schema.fields[section]
    for name in table:
        if name not in valid:
            hint = ""
            if section == schema.main and name in schema.own_tables:
                hint = f" (it has its own [{name}] section)"
            elif section == schema.main:
                for other, owner in schema.owners.items():
                    if name in schema.fields[other]:
                        hint = f" (it is {owner}'s: [{other}] {name}, --set {other}.{name}=...)"
                        break
            raise ParameterError(f"{where}: unknown setting {name!r} (no such field in [{section}]){hint}; "
                                 f"valid fields: {', '.join(valid)}")
    return table


def check_settings(settings: dict, schema: Schema, where: str = "settings") -> dict:
    """``settings`` after checking every table and field name against ``schema`` (values are
    checked when the objects are built)."""
    if not isinstance(settings, dict):
        raise ParameterError(f"{where}: settings must be a table, got {settings!r}")
    for section, table in settings.items():
        _check_section(schema, section, table, where)
    return settings


def load_settings(path, schema: Schema) -> dict:
    """The tables of the TOML file ``path``, or of the shipped example of that name
    (``fig4_actuator.toml``: :mod:`pneugym.resources`); names checked against ``schema``."""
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
    return check_settings(data, schema, str(path))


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


def apply_overrides(settings: dict, overrides, schema: Schema) -> dict:
    """A copy of ``settings`` with ``overrides``, each ``"section.field=value"``.

    ``"section={...}"`` merges a whole table (JSON or TOML inline table); a bare
    ``"field=value"`` is a field of ``schema.main``. Values are parsed by :func:`parse_value`.
    """
    out = copy.deepcopy(check_settings(settings, schema))
    for item in overrides or ():
        where = f"--set {item!r}"
        key, sep, text = str(item).partition("=")
        key = key.strip()
        if not sep or not key:
            raise ParameterError(f"{where}: expected section.field=value (KEY=VALUE), e.g. "
                                 f"actuator.n_bladders=6")
        value = parse_value(text)
        parts = key.split(".")
        if len(parts) == 1 and key in schema.fields:
            table = _check_section(schema, key, value, where)
            out.setdefault(key, {}).update(table)
            continue
        if len(parts) == 1:
            parts = [schema.main, key]
        if len(parts) != 2:
            raise ParameterError(f"{where}: a key is section.field (sections: {', '.join(schema.sections)}), "
                                 f"got {key!r}")
        section, name = parts
        _check_section(schema, section, {name: value}, where)
        out.setdefault(section, {})[name] = value
    return out


def settings_from_cli(config_path, set_list, schema: Schema) -> dict:
    """Settings of ``--config FILE`` (None: none) with the ``--set`` items on top."""
    base = load_settings(config_path, schema) if config_path else {}
    return apply_overrides(base, set_list or [], schema)


def make_kwargs(settings: dict, schema: Schema) -> dict:
    """Keyword arguments of ``settings``: the fields of every table that is not an own
    table, and the own tables as dicts (the main object builds theirs)."""
    check_settings(settings, schema)
    out = {}
    for section in schema.sections:
        if section not in schema.own_tables:
            out.update(settings.get(section, {}))
    out.update({name: dict(settings[name]) for name in schema.own_tables if name in settings})
    return out


def merge_make_kwargs(base: dict, overrides: dict, own_tables=("actuator", "gas")) -> dict:
    """``base`` keyword arguments with ``overrides`` on top; an own table (actuator, gas)
    given as a dict on both sides is merged field by field."""
    out = dict(base)
    for key, value in overrides.items():
        if key in own_tables and isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def build(schema: Schema, section: str, table, where: str, **objects):
    """``section``'s object from ``table`` (plus already built ``objects``), errors prefixed;
    an object of the section's class is returned as it is."""
    cls = schema.builders[section]
    if isinstance(cls, type) and isinstance(table, cls):
        return table
    try:
        return cls(**_check_section(schema, section, table, where), **objects)
    except ParameterError as exc:
        raise ParameterError(f"{where}: [{section}] {exc}") from None


__all__ = ["Schema", "apply_overrides", "build", "check_settings", "load_settings", "make_kwargs",
           "merge_make_kwargs", "parse_value", "settings_from_cli"]
