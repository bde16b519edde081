"""Type checks of config overrides before the config validates their ranges.

``make(..., **{"sim.duration": "ten"})`` should say that ``sim.duration`` must be a
number, not that ``'ten'`` lies outside [0.05, 86400] s. :func:`check_field_types` walks
dotted overrides (``"sim.duration"``), whole sections (``sim={"duration": 10}``) and
scenario dicts against the type hints of the config dataclasses
(:class:`~formation_env.config.EnvConfig` and its sections) and raises
:class:`FieldTypeError` naming the field for a value of the wrong kind:

- ``float`` fields (``float | None`` too, which also take None): a real number (an int,
  a float, a numpy number; not a bool, not a string);
- ``int`` fields: an integer, or a float with an integral value (the config's own checks
  then decide);
- ``tuple[float, ...]``-like fields: a list or tuple whose items pass the item check
  (``formation.distance[1] must be a number``);
- nested records (``model.robot``, ``faults.intervals[]``, ``obstacles.fixed[]``): each
  field of each mapping.

Everything else (unknown fields, strings, bools, ranges) is left to the config, which
names the field and its allowed range as before.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import types
import typing
from collections.abc import Mapping
from typing import Any

import numpy as np

from formation_env.config import EnvConfig

SCENARIO_KEYS = ("preset",)
"""Keys of a scenario dict that are not config fields (``preset``: the base scenario)."""


class FieldTypeError(TypeError, ValueError):
    """A config field given a value of the wrong kind (``"<field> must be a number; got
    'ten'"``). A ValueError too, as every other config error is."""


@functools.cache
def field_hints(cls: type) -> dict[str, Any]:
    """Resolved type hints of a config dataclass's fields."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _is_integer(value: Any) -> bool:
    return _is_number(value) and (isinstance(value, numbers.Integral) or float(value).is_integer())


def _check(name: str, hint: Any, value: Any) -> None:
    """FieldTypeError if ``value`` does not fit ``hint`` (module docstring)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return
        rest = [h for h in options if h is not type(None)]
        if len(rest) == 1:
            _check(name, rest[0], value)
        return
    if hint is float:
        if not _is_number(value):
            raise FieldTypeError(f"{name} must be a number; got {value!r}")
    elif hint is int:
        if not _is_integer(value):
            raise FieldTypeError(f"{name} must be an integer; got {value!r}")
    elif dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if isinstance(value, Mapping):
            check_record(name, hint, value)
    elif origin is tuple and isinstance(value, (list, tuple)):
        args = typing.get_args(hint)
        for i, item in enumerate(value):
            if len(args) == 2 and args[1] is Ellipsis:
                item_hint = args[0]
            elif i < len(args):
                item_hint = args[i]
            else:
                break  # a length error: the config's to report
            _check(f"{name}[{i}]", item_hint, item)


def check_record(prefix: str, cls: type, data: Mapping[str, Any]) -> None:
    """Check every known field of ``data`` (a mapping of one config record ``cls``; unknown
    fields are the config's to report), naming fields ``<prefix>.<field>``."""
    hints = field_hints(cls)
    for key, value in data.items():
        if key in hints:
            _check(f"{prefix}.{key}" if prefix else str(key), hints[key], value)


def expand_dotted(changes: Mapping[str, Any]) -> dict[str, Any]:
    """``{"sim.duration": 10, "sim": {"env_dt": 0.1}}`` -> nested dicts (later keys win)."""
    out: dict[str, Any] = {}
    for key, value in changes.items():
        parts = str(key).split(".")
        node = out
        for part in parts[:-1]:
            child = node.get(part)
            if not isinstance(child, dict):
                child = node[part] = {}
            node = child
        leaf = parts[-1]
        if isinstance(value, Mapping) and isinstance(node.get(leaf), dict):
            node[leaf] = {**node[leaf], **value}
        else:
            node[leaf] = value
    return out


def check_field_types(changes: Mapping[str, Any]) -> None:
    """Type-check dotted overrides, whole sections or a scenario dict against the config's
    fields (module docstring); FieldTypeError naming the first bad field."""
    data = {k: v for k, v in expand_dotted(changes).items() if k not in SCENARIO_KEYS}
    check_record("", EnvConfig, data)


__all__ = [
    "FieldTypeError",
    "SCENARIO_KEYS",
    "check_field_types",
    "check_record",
    "expand_dotted",
    "field_hints",
]
