"""Typed dataclass configs: build them from plain dicts with one-line errors.

Every config in vbes is a dataclass with defaults. :func:`from_dict` turns a nested dict
(from a JSON file, a CLI, or ``gymnasium.make`` keyword arguments) into one, refusing
unknown fields and values of the wrong type with a :class:`ConfigError` that names the
dotted path of the field, so ``vbes`` can print it on one line and exit non-zero.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A config field is unknown or holds a value that is not what it must be."""


def _check(path: str, value: Any, hint: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _check(path, value, arg)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0] if errors else f"{path}: expected {hint}, got {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{path}: expected one of {list(args)}, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{path}: expected {len(args)} values, got {len(value)}")
            items = [_check(f"{path}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args, strict=True))]
        else:
            inner = args[0] if args else Any
            items = [_check(f"{path}[{i}]", v, inner) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping for {hint.__name__}, got {value!r}")
        return from_dict(hint, value, path)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return value
    if isinstance(hint, type) and not isinstance(value, hint):
        raise ConfigError(f"{path}: expected {hint.__name__}, got {value!r}")
    return value


def from_dict(cls: type[T], data: dict[str, Any] | None, path: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and bad types raise ConfigError."""
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - fields)
    prefix = f"{path}." if path else ""
    if unknown:
        raise ConfigError(
            f"{prefix}{unknown[0]}: unknown option for {cls.__name__} (known: {', '.join(sorted(fields))})"
        )
    kwargs = {k: _check(f"{prefix}{k}", v, hints[k]) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as err:
        if path and not str(err).startswith(path):
            raise ConfigError(f"{prefix}{err}") from None
        raise


def to_dict(config: Any) -> dict[str, Any]:
    """Plain nested dict of a config (tuples become lists), for saving next to results."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(config)


def require(condition: bool, field: str, expected: str, value: Any) -> None:
    """Raise a ConfigError ``"field: expected ..., got value"`` unless ``condition``."""
    if not condition:
        raise ConfigError(f"{field}: expected {expected}, got {value!r}")


def read_json(path: Any, missing: str = "no such file") -> Any:
    """Parse a JSON file; a missing file or bad JSON is a one-line ConfigError naming it."""
    import json
    from pathlib import Path

    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: {missing}") from None
    except OSError as err:
        raise ConfigError(f"{path}: unreadable ({err.strerror})") from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not UTF-8 text (byte {err.start}); expected a JSON file") from None
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path}: invalid JSON ({err.msg} at line {err.lineno})") from None


def deep_merge(base: dict[str, Any], *overrides: dict[str, Any]) -> dict[str, Any]:
    """``base`` with each override applied in turn; nested dicts merge key by key.

    Dataclass instances among the overrides are taken as they are (not merged).
    """
    out = dict(base)
    for override in overrides:
        for key, value in override.items():
            if isinstance(value, dict) and isinstance(out.get(key), dict):
                out[key] = deep_merge(out[key], value)
            else:
                out[key] = value
    return out


def config_or_overrides(cls: type[T], defaults: T, config: T | dict[str, Any] | None, options: dict[str, Any]) -> T:
    """An env's config: ``config`` as given (then no keyword ``options``), or ``defaults`` with
    ``config`` (a dict of fields) and ``options`` merged over it, field by field."""
    if isinstance(config, cls):
        if options:
            raise ConfigError(f"{next(iter(options))}: pass options either in config or as keywords")
        return config
    return from_dict(cls, deep_merge(to_dict(defaults), config or {}, options))
