"""Config trees of frozen dataclasses, overridable by dotted names from the command line.

``override(cfg, ["ppo.num_envs=1024", "env.rewards.feet_slide=-0.1"])`` returns a new tree;
values are parsed by the declared type of the field, so a typo or a wrong type is an error
that names the field instead of a silent no-op.

Besides dataclasses, a section may be a ``dict[str, X]`` with fixed keys (a task's reward
table: one entry per term), entered by key like a field; a new key is refused. A dataclass
that names a ``SHORTHAND`` field takes a bare value for it: ``env.rewards.feet_slide=-0.1``
sets that term's ``weight``.

Every tree that ``override`` or ``from_dict`` returns has passed ``validate``: each float is
finite and each section's own ``validate()`` (ranges, choices, divisibility) holds, so a bad
value is one error naming its dotted field before anything runs or is written.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from typing import Any, Iterable


class ConfigError(ValueError):
    """A bad override or config file; the message names the field."""


class FieldError(ConfigError):
    """A field holding a value it may not. A section's ``validate()`` names its own fields by
    their short names; ``validate`` puts the section's dotted path in front."""

    def __init__(self, field: str, value: Any, allowed: str):
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"{field} = {value!r} is not allowed; it must be {allowed}")

    def within(self, section: str) -> "FieldError":
        return FieldError(f"{section}.{self.field}" if section else self.field, self.value,
                          self.allowed)


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def validate(cfg: Any, path: str = "") -> Any:
    """Check a config tree (``path``: its dotted name): every float finite, reward weights
    and tuple entries included, and every dataclass section's own ``validate()`` method.
    Returns ``cfg``; raises FieldError naming the dotted field and what it may hold."""
    if dataclasses.is_dataclass(cfg):
        for f in dataclasses.fields(cfg):
            validate(getattr(cfg, f.name), _join(path, f.name))
        check = getattr(cfg, "validate", None)
        if callable(check):
            try:
                check()
            except FieldError as err:
                raise err.within(path) from None
    elif isinstance(cfg, dict):
        for key, value in cfg.items():
            validate(value, _join(path, str(key)))
    elif isinstance(cfg, (tuple, list)):
        if any(isinstance(v, float) and not math.isfinite(v) for v in cfg):
            raise FieldError(path, cfg, "finite numbers")
        for value in cfg:
            if not isinstance(value, float):
                validate(value, path)
    elif isinstance(cfg, float) and not math.isfinite(cfg):
        raise FieldError(path, cfg, "a finite number")
    return cfg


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


def _set_value(cfg: Any, kind: Any, path: list[str], text: str, full: str) -> Any:
    """``cfg`` (of declared type ``kind``) with ``path`` inside it set from ``text``."""
    if path:
        return _set(cfg, path, text, full)
    if dataclasses.is_dataclass(cfg):
        shorthand = getattr(cfg, "SHORTHAND", None)
        if shorthand is None:
            raise ConfigError(f"{full} is a section; set one of its fields")
        return _set(cfg, [shorthand], text, full)
    if isinstance(cfg, dict):
        raise ConfigError(f"{full} is a section; set one of its entries")
    return _parse(text, kind, full)


def _set(cfg: Any, path: list[str], text: str, full: str) -> Any:
    head = path[0]
    if isinstance(cfg, dict):
        if head not in cfg:
            known = ", ".join(sorted(cfg))
            raise ConfigError(f"unknown config entry {full!r}: the table has {known}")
        kind = type(cfg[head]) if not isinstance(cfg[head], bool) else bool
        new = _set_value(cfg[head], kind, path[1:], text, full)
        return {**cfg, head: new}
    if not dataclasses.is_dataclass(cfg):
        raise ConfigError(f"{full}: {head!r} is not a config section")
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    if head not in fields:
        known = ", ".join(sorted(fields))
        raise ConfigError(f"unknown config field {full!r}: {type(cfg).__name__} has {known}")
    new = _set_value(getattr(cfg, head), _hints(type(cfg))[head], path[1:], text, full)
    return dataclasses.replace(cfg, **{head: new})


def override(cfg: Any, assignments: Iterable[str]) -> Any:
    """Apply ``name.sub=value`` assignments to a frozen config tree, then ``validate`` the
    result (so that values checked together, such as a batch and its minibatches, may be
    set in any order)."""
    for item in assignments:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form name=value")
        name, text = item.split("=", 1)
        cfg = _set(cfg, name.strip().split("."), text.strip(), name.strip())
    return validate(cfg)


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict (JSON-ready) of a config tree."""
    return dataclasses.asdict(cfg)


def _from_value(kind: Any, value: Any) -> Any:
    """A JSON value rebuilt as the declared type ``kind``."""
    if dataclasses.is_dataclass(kind) and isinstance(value, dict):
        return _build(kind, value)
    origin = typing.get_origin(kind)
    if origin is tuple and value is not None:
        return tuple(value)
    if origin is dict and value is not None:
        item = typing.get_args(kind)[1]
        return {k: _from_value(item, v) for k, v in value.items()}
    return value


def from_dict(cls: type, data: dict[str, Any], path: str = "") -> Any:
    """Rebuild a config tree of type ``cls`` from ``to_dict`` output, validated (``path``:
    the tree's dotted name in a larger one, for the errors)."""
    return validate(_build(cls, data), path)


def _build(cls: type, data: dict[str, Any]) -> Any:
    hints = _hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        kwargs[f.name] = _from_value(hints[f.name], data[f.name])
    unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ConfigError(f"{cls.__name__} has no fields {sorted(unknown)}")
    return cls(**kwargs)


def dumps(cfg: Any) -> str:
    return json.dumps(to_dict(cfg), indent=2)  # in the tree's order, as config.json
