"""``ehas config show``: a rig's resolved description as a commented rig file.

The output is the rig as every entry point sees it: ``extends:`` resolved, ``--set`` and the run
options applied, and the schema's defaults of the top-level blocks (``timing``, ``io``, ``demand``,
``supply``, ``plan``) written out, so nothing the plant, the controllers or the bringup read is
hidden. Every value the schema knows carries a comment with its document string, unit, range and
thesis reference (the same text a node's ROS parameter descriptor gives). The text is valid YAML
and a valid rig file: loading it back gives the same rig (``tests/test_config_show.py``), so it is
a start for a user's own rig.
"""
from __future__ import annotations

import math
from typing import Any

import yaml

from ehas_plant.runtime.node_parameters import rig_key_meta
from ehas_plant.rig.description import Rig, rig_from_dict
from ehas_plant.rig.schema import to_dict

__all__ = ['resolved_description', 'commented_yaml', 'show']

#: top-level blocks whose parsed object holds every field (the file's values and the schema defaults)
_FILLED_BLOCKS = ('timing', 'io', 'demand', 'supply', 'plan')


def resolved_description(rig: Rig) -> dict[str, Any]:
    """The rig's description with the run options applied and the defaults of the top-level blocks filled in.

    Loading it (:func:`ehas_plant.rig.description.rig_from_dict`) gives the same rig; checked before it is returned.
    """
    from .bringup import effective_raw
    raw = effective_raw(rig)
    raw.pop('extends', None)
    for block in _FILLED_BLOCKS:
        obj = getattr(rig, block, None)
        if obj is None or not isinstance(raw.get(block, {}), dict):
            continue
        try:
            full = to_dict(obj)
        except TypeError:                 # not a schema dataclass
            continue
        candidate = dict(raw, **{block: {**full, **raw.get(block, {})}})
        try:
            again = rig_from_dict(candidate, rig.source)
        except Exception:                 # a default the file's own section cannot take: keep the file's
            continue
        if getattr(again, block) == obj:
            raw = candidate
    return raw


def _scalar(value: Any) -> str:
    if isinstance(value, float) and math.isfinite(value):
        return repr(value)
    return yaml.safe_dump(value, default_flow_style=True, width=10_000).strip().removesuffix('\n...').strip()


def _comment(key: str, plan_schema: type | None = None) -> str:
    meta = rig_key_meta(key, plan_schema)
    if not meta:
        return ''
    parts = [meta.get('doc', '')]
    unit = meta.get('unit') or ''
    if unit and unit != '1':
        parts[0] += f' [{unit}]'
    lo, hi = meta.get('minimum'), meta.get('maximum')
    if lo is not None or hi is not None:
        op = '>' if meta.get('exclusive_minimum') else '>='
        parts.append(f'{op} {lo:g}' + (f', <= {hi:g}' if hi is not None else '') if lo is not None
                     else f'<= {hi:g}')
    if meta.get('choices'):
        parts.append('one of ' + ', '.join(meta['choices']))
    if meta.get('ref'):
        parts.append(str(meta['ref']))
    return '  # ' + '; '.join(p for p in parts if p)


def _emit(node: Any, path: str, indent: int, out: list[str], plan_schema: type | None = None) -> None:
    pad = ' ' * indent
    for key, value in node.items():
        dotted = f'{path}.{key}' if path else str(key)
        k = _scalar(key) if not isinstance(key, str) or not key.isidentifier() else key
        if isinstance(value, dict) and value:
            out.append(f'{pad}{k}:')
            _emit(value, dotted, indent + 2, out, plan_schema)
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            out.append(f'{pad}{k}:')
            for item in value:
                name = item.get('name')
                sub = f'{dotted}.{name}' if isinstance(name, str) else dotted
                lines: list[str] = []
                _emit(item, sub, indent + 4, lines, plan_schema)
                lines[0] = f'{pad}  - ' + lines[0].lstrip()
                out.extend(lines)
        else:
            out.append(f'{pad}{k}: {_scalar(value)}{_comment(dotted, plan_schema)}')


def commented_yaml(description: dict[str, Any], header: str = '', plan_schema: type | None = None) -> str:
    """``description`` as block YAML with a schema comment on every known value (``plan_schema``: the rig's plan
    settings class, for the ``plan`` section's comments)."""
    out = [f'# {line}' if line else '#' for line in header.splitlines()]
    _emit(description, '', 0, out, plan_schema)
    return '\n'.join(out) + '\n'


def show(rig: Rig, command: str = '') -> str:
    """The text ``ehas config show`` prints for ``rig``."""
    header = (f'rig {rig.name!r}, resolved from {rig.source}' + (f' by: {command}' if command else '') +
              '\nevery value the plant, the controllers and the bringup read; a valid rig file')
    return commented_yaml(resolved_description(rig), header,
                          type(rig.plan) if rig.plan is not None else None)
