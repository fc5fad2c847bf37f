"""Typed configs: YAML -> frozen dataclasses, dotted overrides, unknown keys rejected.

    cfg = load_config(SimulateConfig, "configs/simulate.yaml", ["num_snippets=4", "simulate.num_actors=1"])

Every value is checked against the dataclass field type (int, float, str, bool, ``X | None``,
``Literal[...]``, ``tuple[...]``, nested dataclasses); a wrong type or an unknown key raises
:class:`ConfigError` naming the dotted key and the source (file or override).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A config file or override does not fit the job's config dataclass."""


def _coerce(value: Any, tp: Any, key: str, source: str) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        options = get_args(tp)
        if type(None) in options and (value is None or (isinstance(value, str) and value.lower() == "none")):
            return (
                None  # `key=none` on the command line; a plain str field keeps "none" (refiner.method=none)
            )
        for opt in options:
            if opt is type(None):
                continue
            try:
                return _coerce(value, opt, key, source)
            except ConfigError:
                continue
        raise ConfigError(f"{source}: '{key}' = {value!r} fits none of {tp}")
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{source}: '{key}' = {value!r} must be one of {list(get_args(tp))}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{source}: '{key}' = {value!r} must be a list")
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]", source) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{source}: '{key}' needs {len(args)} items, got {len(value)}")
        return tuple(_coerce(v, a, f"{key}[{i}]", source) for i, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            keys = ", ".join(f"{key}.{f.name}" for f in dataclasses.fields(tp))
            raise ConfigError(f"{source}: '{key}' is a group of keys ({keys}), not a value: got {value!r}")
        return _build(tp, value, key, source)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: '{key}' = {value!r} must be true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: '{key}' = {value!r} must be an integer")
        return value
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads 5e-4 (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{source}: '{key}' = {value!r} must be a number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{key}' = {value!r} must be a string")
        return value
    raise ConfigError(f"{source}: '{key}' has an unsupported type {tp}")


def _unknown_key(cls: type, key: str, shown: str, source: str) -> ConfigError:
    """The error for ``key`` that ``cls`` lacks; a key it lists in its ``moved_keys`` ClassVar (old
    key -> where it lives now) names its new place."""
    moved = getattr(cls, "moved_keys", {})
    if key in moved:
        return ConfigError(f"{source}: unknown key '{shown}' in {cls.__name__}: it is {moved[key]}")
    known = sorted(f.name for f in dataclasses.fields(cls))
    return ConfigError(f"{source}: unknown key '{shown}' in {cls.__name__} (known: {known})")


def _build(cls: type[T], data: dict, prefix: str, source: str) -> T:
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            raise _unknown_key(cls, k, f"{prefix}.{k}" if prefix else k, source)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            full = f"{prefix}.{f.name}" if prefix else f.name
            kwargs[f.name] = _coerce(data[f.name], hints[f.name], full, source)
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise ConfigError(f"{source}: {cls.__name__}: {err}") from err
    except ValueError as err:  # a __post_init__ check: its message starts with the field name
        raise ConfigError(f"{source}: {prefix + '.' if prefix else ''}{err}") from err


def _merge(base: dict, update: dict) -> dict:
    out = dict(base)
    for k, v in update.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def parse_override(text: str) -> dict:
    """``"a.b=3"`` -> ``{"a": {"b": 3}}``; the value is parsed as YAML (``x=1e-3``, ``x=[1,2]``)."""
    if "=" not in text:
        raise ConfigError(f"override '{text}' must look like key.sub=value")
    key, raw = text.split("=", 1)
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"override '{text}' has an empty key")
    value = yaml.safe_load(raw) if raw.strip() else ""
    nested: dict = {}
    cur = nested
    parts = key.split(".")
    for part in parts[:-1]:
        cur = cur.setdefault(part, {})
    cur[parts[-1]] = value
    return nested


def to_dict(cfg: Any) -> Any:
    """A config dataclass as plain YAML-able data (tuples become lists)."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, tuple | list):
        return [to_dict(v) for v in cfg]
    return cfg


def load_config(cls: type[T], path: str | Path | None = None, overrides: typing.Sequence[str] = ()) -> T:
    """Build ``cls`` from its defaults, then the YAML file at ``path``, then each dotted override."""
    data: dict = {}
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"config file not found: {p}")
        loaded = yaml.safe_load(p.read_text()) or {}
        if not isinstance(loaded, dict):
            raise ConfigError(f"{p}: top level must be a mapping")
        _build(cls, loaded, "", str(p))  # reject unknown keys / wrong types naming the file
        data = loaded
    for text in overrides:
        update = parse_override(text)
        _build_partial_check(cls, update, text)
        data = _merge(data, update)
    return _build(cls, data, "", "config")


def _build_partial_check(cls: type, update: dict, text: str) -> None:
    """Reject an override whose key does not exist, naming the override."""
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k, v in update.items():
        if k not in names:
            raise _unknown_key(cls, k, k, f"override '{text}'")
        tp = hints[k]
        if isinstance(v, dict) and dataclasses.is_dataclass(tp):
            _build_partial_check(tp, v, text)
        else:
            _coerce(v, tp, k, f"override '{text}'")


def require_at_least(cfg: Any, minimum: dict[str, float]) -> None:
    """A ``__post_init__`` check: each named field is >= its minimum (the message names the field;
    the loader prefixes its dotted path)."""
    for name, low in minimum.items():
        if getattr(cfg, name) < low:
            raise ValueError(f"{name} must be >= {low}, got {getattr(cfg, name)}")


def from_dict(cls: type[T], data: dict, source: str = "dict") -> T:
    """Build ``cls`` from plain data (as ``to_dict`` wrote it), with the same checks as a YAML file."""
    return _build(cls, data, "", source)
