"""Command-line overrides for the frozen config dataclasses.

Every config in the project is a frozen dataclass (possibly nesting others). ``override``
returns a copy with ``section.field=value`` assignments applied, parsing each value by the
field's declared type, so that ``--set model.hidden_dim=96 train.batch_size=4`` works for any
field without per-field flags.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any, Iterable


def _parse_value(text: str, annotation: Any, current: Any) -> Any:
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if annotation is bool or isinstance(current, bool):
        lowered = text.lower()
        if lowered in ("1", "true", "yes", "on"):
            return True
        if lowered in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"expected a boolean, got {text!r}")
    if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
        if text.lower() in ("none", "null") and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        return _parse_value(text, non_none[0], current)
    if origin is tuple or isinstance(current, tuple):
        values = json.loads(text) if text.startswith("[") else [v for v in text.split(",") if v]
        item_type = args[0] if args else (type(current[0]) if current else str)
        return tuple(_parse_value(str(v), item_type, None) for v in values)
    if annotation is int or isinstance(current, int):
        return int(text)
    if annotation is float or isinstance(current, float):
        return float(text)
    return text


def override(config: Any, assignments: Iterable[str]) -> Any:
    """Return ``config`` with ``dotted.field=value`` assignments applied.

    Raises ``KeyError`` naming the unknown field (and the valid ones) and ``ValueError`` for a
    value that does not parse as the field's type.
    """
    for assignment in assignments:
        if "=" not in assignment:
            raise ValueError(f"override {assignment!r} is not of the form field=value")
        path, text = assignment.split("=", 1)
        config = _set(config, path.strip().split("."), text.strip(), path)
    return config


def _set(config: Any, path: list[str], text: str, full_path: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(config)}
    name = path[0]
    if name not in fields:
        raise KeyError(f"unknown config field {full_path!r}; {type(config).__name__} has: {', '.join(fields)}")
    current = getattr(config, name)
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise KeyError(f"config field {name!r} in {full_path!r} has no sub-fields")
        return dataclasses.replace(config, **{name: _set(current, path[1:], text, full_path)})
    hints = typing.get_type_hints(type(config))
    try:
        value = _parse_value(text, hints.get(name, type(current)), current)
    except (ValueError, json.JSONDecodeError) as error:
        raise ValueError(f"cannot set {full_path}={text!r}: {error}") from None
    return dataclasses.replace(config, **{name: value})


def to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dict of a (nested) config dataclass."""
    return dataclasses.asdict(config)


def from_dict(cls: type, values: dict[str, Any]) -> Any:
    """Rebuild a (nested) config dataclass from ``to_dict`` output (JSON lists become tuples).

    Unknown keys raise ``KeyError``; missing keys take the dataclass defaults, so a checkpoint
    written before a field was added still loads. A class may rename fields of older dicts with
    a classmethod ``upgrade_fields(values) -> values``.
    """
    if hasattr(cls, "upgrade_fields"):
        values = cls.upgrade_fields(values)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - names
    if unknown:
        raise KeyError(f"unknown {cls.__name__} fields {sorted(unknown)}")
    kwargs = {}
    for name, value in values.items():
        annotation = hints[name]
        if dataclasses.is_dataclass(annotation) and isinstance(value, dict):
            value = from_dict(annotation, value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)
