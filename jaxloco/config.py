"""Config trees of frozen dataclasses, overridable by dotted names from the command line.

``override(cfg, ["ppo.num_envs=1024", "env.rewards.feet_slide=-0.1"])`` returns a new tree;
values are parsed by the declared type of the field, so a typo or a wrong type is an error
that names the field instead of a silent no-op.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any, Iterable


class ConfigError(ValueError):
    """A bad override or config file; the message names the field."""


def _parse(text: str, kind: Any, name: str) -> Any:
    origin = typing.get_origin(kind)
    try:
        if kind is bool:
            low = text.lower()
            if low not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(text)
            return low in ("true", "1", "yes")
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
        if kind is str:
            return text
        if origin is tuple:
            args = typing.get_args(kind)
            items = [t for t in text.strip("()[] ").split(",") if t.strip()]
            item_kind = args[0]
            if len(args) != 2 or args[1] is not Ellipsis:
                if len(items) != len(args):
                    raise ValueError(f"expected {len(args)} values")
                return tuple(_parse(t.strip(), k, name) for t, k in zip(items, args))
            return tuple(_parse(t.strip(), item_kind, name) for t in items)
        if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
            args = [a for a in typing.get_args(kind) if a is not type(None)]
            if text.lower() == "none":
                return None
            return _parse(text, args[0], name)
    except ValueError as err:
        raise ConfigError(f"bad value {text!r} for {name} ({kind}): {err}") from None
    raise ConfigError(f"{name} has type {kind}, which cannot be set from the command line")


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _set(cfg: Any, path: list[str], text: str, full: str) -> Any:
    if not dataclasses.is_dataclass(cfg):
        raise ConfigError(f"{full}: {path[0]!r} is not a config section")
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    head = path[0]
    if head not in fields:
        known = ", ".join(sorted(fields))
        raise ConfigError(f"unknown config field {full!r}: {type(cfg).__name__} has {known}")
    value = getattr(cfg, head)
    if len(path) > 1:
        return dataclasses.replace(cfg, **{head: _set(value, path[1:], text, full)})
    if dataclasses.is_dataclass(value):
        raise ConfigError(f"{full} is a section; set one of its fields")
    return dataclasses.replace(cfg, **{head: _parse(text, _hints(type(cfg))[head], full)})


def override(cfg: Any, assignments: Iterable[str]) -> Any:
    """Apply ``name.sub=value`` assignments to a frozen config tree."""
    for item in assignments:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form name=value")
        name, text = item.split("=", 1)
        cfg = _set(cfg, name.strip().split("."), text.strip(), name.strip())
    return cfg


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict (JSON-ready) of a config tree."""
    return dataclasses.asdict(cfg)


def from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a config tree of type ``cls`` from ``to_dict`` output."""
    hints = _hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        kind, value = hints[f.name], data[f.name]
        if dataclasses.is_dataclass(kind):
            value = from_dict(kind, value)
        elif typing.get_origin(kind) is tuple and value is not None:
            value = tuple(value)
        kwargs[f.name] = value
    unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ConfigError(f"{cls.__name__} has no fields {sorted(unknown)}")
    return cls(**kwargs)


def dumps(cfg: Any) -> str:
    return json.dumps(to_dict(cfg), indent=2, sort_keys=True)
