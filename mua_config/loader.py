"""Strict typed configuration: frozen dataclasses with defaults in code, overridden by TOML tables.

``from_mapping(cls, data, where)`` builds a (possibly nested) frozen dataclass from a mapping; an
unknown key, a missing section or a value of the wrong type is a ``ConfigFileError`` naming the
dotted key, e.g. ``planner.n_samples: expected int, got 'forty'``. Defaults live in the dataclasses;
a config file overrides only what differs.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigFileError(ValueError):
    """A config file or mapping that does not fit the typed config (one line, names the key)."""


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigFileError as exc:
                errors.append(str(exc))
        raise ConfigFileError(errors[0] if errors else f"{where}: bad value {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigFileError(f"{where}: expected one of {list(args)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise ConfigFileError(f"{where}: expected a table, got {value!r}")
        return from_mapping(tp, value, where)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigFileError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigFileError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigFileError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigFileError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigFileError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigFileError(f"{where}: expected a string, got {value!r}")
        return value
    if isinstance(tp, type) and issubclass(tp, Path):
        if not isinstance(value, str | Path):
            raise ConfigFileError(f"{where}: expected a path, got {value!r}")
        return Path(value)
    if isinstance(tp, type) and hasattr(tp, "__members__"):  # Enum
        try:
            return tp(value)
        except ValueError:
            members = [m.value for m in tp]  # type: ignore[attr-defined]
            raise ConfigFileError(f"{where}: expected one of {members}, got {value!r}") from None
    return value


def from_mapping(cls: type[T], data: Mapping[str, Any], where: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and bad types raise ``ConfigFileError``."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in data.items():
        dotted = f"{where}.{key}" if where else key
        if key not in fields:
            raise ConfigFileError(f"{dotted}: unknown key (known: {', '.join(sorted(fields))})")
        kwargs[key] = _coerce(value, hints[key], dotted)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigFileError):
            raise
        raise ConfigFileError(f"{where or cls.__name__}: {exc}") from None


def replace_from_mapping(obj: T, data: Mapping[str, Any], where: str = "") -> T:
    """A copy of dataclass ``obj`` with the keys of ``data`` overridden (same checks as ``from_mapping``)."""
    current = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init}  # type: ignore[arg-type]
    merged: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{where}.{key}" if where else key
        if key not in current:
            raise ConfigFileError(f"{dotted}: unknown key (known: {', '.join(sorted(current))})")
        old = current[key]
        if dataclasses.is_dataclass(old) and isinstance(value, Mapping):
            merged[key] = replace_from_mapping(old, value, dotted)
        else:
            merged[key] = value
    flat = {k: v for k, v in merged.items() if not dataclasses.is_dataclass(v)}
    built = from_mapping(type(obj), flat, where)
    nested = {k: v for k, v in merged.items() if dataclasses.is_dataclass(v)}
    keep = {k: v for k, v in current.items() if k not in merged}
    return dataclasses.replace(built, **keep, **nested)  # type: ignore[type-var]


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a syntax error becomes a one-line ``ConfigFileError`` naming the file."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigFileError(f"{p}: no such config file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigFileError(f"{p}: {exc}") from None


def to_dict(obj: Any) -> Any:
    """A dataclass (nested) as plain TOML/JSON-friendly data."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "value") and hasattr(type(obj), "__members__"):
        return obj.value
    return obj
