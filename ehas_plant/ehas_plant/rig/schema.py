"""Typed, validated parameter blocks built from plain dictionaries (parsed YAML).

Every block is a frozen dataclass whose fields carry their unit, a one-line doc,
the thesis reference and their bounds in the field metadata (see :func:`param`).
:func:`from_dict` builds a block from a mapping and raises :class:`ConfigError`
naming the dotted key of whatever is missing, unknown, non-finite or out of range.
:func:`to_dict` is its inverse; :func:`flatten` gives the dotted names used as
ROS parameters.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from ..errors import ConfigError

T = TypeVar('T')

__all__ = ['param', 'choice', 'from_dict', 'to_dict', 'flatten', 'unflatten', 'describe', 'merge']


def param(default: Any = dataclasses.MISSING, *, unit: str, doc: str, ref: str = '',
          minimum: float | None = None, maximum: float | None = None,
          exclusive_minimum: bool = False) -> Any:
    """Declare a numeric parameter field with unit, doc, thesis reference and bounds."""
    meta = {'unit': unit, 'doc': doc, 'ref': ref, 'minimum': minimum, 'maximum': maximum,
            'exclusive_minimum': exclusive_minimum}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def choice(default: Any = dataclasses.MISSING, *, choices: tuple[str, ...], doc: str,
           ref: str = '') -> Any:
    """Declare a string field restricted to ``choices``."""
    meta = {'unit': '', 'doc': doc, 'ref': ref, 'choices': choices}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def from_dict(cls: type[T], data: Any, path: str = '') -> T:
    """Build dataclass ``cls`` from ``data``, validating every field.

    Raises
    ------
    ConfigError
        On a missing, unknown, non-numeric, non-finite or out-of-range value;
        the message names the dotted key, e.g. ``'plant.valve.overlap_voltage'``.
    """
    where = path or cls.__name__
    if not isinstance(data, Mapping):
        raise ConfigError(f'{where!r}: expected a mapping, got {type(data).__name__} {data!r}')
    hints = _field_types(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f'{where!r}: unknown key(s) {unknown}; valid keys are {sorted(names)}')
    kwargs = {}
    for f in dataclasses.fields(cls):
        key = f'{path}.{f.name}' if path else f.name
        if f.name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f'missing parameter {key!r} ({f.metadata.get("doc", "")})')
            continue
        kwargs[f.name] = _convert(hints[f.name], f, data[f.name], key)
    obj = cls(**kwargs)
    check = getattr(obj, 'validate', None)
    if check is not None:
        check(path)
    return obj


def _convert(hint: Any, f: dataclasses.Field, value: Any, key: str) -> Any:
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, key)
    if 'choices' in f.metadata:
        if value not in f.metadata['choices']:
            raise ConfigError(f'parameter {key!r} = {value!r}; valid choices are {list(f.metadata["choices"])}')
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f'parameter {key!r} must be an integer, got {value!r}')
        number: float = value
    elif hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f'parameter {key!r} must be a number, got {value!r}')
        number = float(value)
        if not math.isfinite(number):
            raise ConfigError(f'parameter {key!r} must be finite, got {value!r}')
    elif hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f'parameter {key!r} must be true or false, got {value!r}')
        return value
    elif hint is str:
        if not isinstance(value, str):
            raise ConfigError(f'parameter {key!r} must be a string, got {value!r}')
        return value
    else:
        return value
    lo, hi = f.metadata.get('minimum'), f.metadata.get('maximum')
    unit = f.metadata.get('unit', '')
    if lo is not None and (number < lo or (f.metadata.get('exclusive_minimum') and number == lo)):
        op = '>' if f.metadata.get('exclusive_minimum') else '>='
        raise ConfigError(f'parameter {key!r} = {value!r} {unit} must be {op} {lo}')
    if hi is not None and number > hi:
        raise ConfigError(f'parameter {key!r} = {value!r} {unit} must be <= {hi}')
    return number


def to_dict(obj: Any) -> dict[str, Any]:
    """Inverse of :func:`from_dict` (nested plain dict)."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        out[f.name] = to_dict(v) if dataclasses.is_dataclass(v) else v
    return out


def flatten(data: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested mapping -> ``{'a.b.c': value}`` (the ROS parameter naming)."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f'{prefix}.{k}' if prefix else str(k)
        if isinstance(v, Mapping):
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`flatten`."""
    out: dict[str, Any] = {}
    for key, v in flat.items():
        node = out
        parts = key.split('.')
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = v
    return out


def merge(base: Mapping[str, Any], *overlays: Mapping[str, Any] | None) -> dict[str, Any]:
    """Deep merge of nested mappings; later overlays win key by key."""
    out: dict[str, Any] = {k: (merge(v) if isinstance(v, Mapping) else v) for k, v in base.items()}
    for over in overlays:
        for k, v in (over or {}).items():
            if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
                out[k] = merge(out[k], v)
            else:
                out[k] = merge(v) if isinstance(v, Mapping) else v
    return out


def describe(cls: type, prefix: str = '') -> dict[str, dict[str, Any]]:
    """Dotted name -> field metadata (unit, doc, ref, bounds, python type) of ``cls``."""
    out: dict[str, dict[str, Any]] = {}
    hints = _field_types(cls)
    for f in dataclasses.fields(cls):
        key = f'{prefix}.{f.name}' if prefix else f.name
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out.update(describe(hint, key))
        else:
            out[key] = dict(f.metadata, type=hint,
                            required=f.default is dataclasses.MISSING,
                            default=None if f.default is dataclasses.MISSING else f.default)
    return out
