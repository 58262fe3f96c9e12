"""Configs as plain data: frozen dataclasses <-> dicts <-> TOML, never pickles.

``from_plain`` rebuilds a (nested) frozen dataclass from a dict and refuses unknown keys,
naming the keys that exist. TOML has no null, so ``to_plain`` leaves out fields that are
None and whose default is None too (loading restores them); a None anywhere else is an error.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import tomli_w

__all__ = ["ConfigError", "from_plain", "to_plain", "load_toml", "write_toml_atomic"]

T = TypeVar("T")


class ConfigError(ValueError):
    """A config file or override does not fit the config's fields."""


def to_plain(config: Any) -> Any:
    """A dataclass (nested) -> dict of TOML-able values."""
    if dataclasses.is_dataclass(config):
        out = {}
        for f in dataclasses.fields(config):
            value = getattr(config, f.name)
            if value is None:
                if f.default is None:
                    continue
                raise ConfigError(f"{type(config).__name__}.{f.name} is None; TOML cannot hold it")
            out[f.name] = to_plain(value)
        return out
    if isinstance(config, tuple | list):
        return [to_plain(v) for v in config]
    if isinstance(config, dict):
        return {str(k): to_plain(v) for k, v in config.items()}
    return config


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where} must be a table of {tp.__name__} settings, got {value!r}")
        return from_plain(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        for option in options:
            if dataclasses.is_dataclass(option) and isinstance(value, dict):
                return from_plain(option, value, where)
        return _convert(options[0], value, where) if len(options) == 1 else value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, where) for v in value)
        return tuple(_convert(a, v, where) for a, v in zip(args, value, strict=False))
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if tp in (int, float, str, bool) and not isinstance(value, tp):
        raise ConfigError(f"{where} must be a {tp.__name__}, got {value!r}")
    return value


def from_plain(cls: type[T], data: dict, where: str | None = None) -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys raise ConfigError naming the
    known ones; missing keys take the defaults."""
    where = where or cls.__name__
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(unknown)} in {where}; the keys that exist are: "
            f"{', '.join(fields)}"
        )
    hints = typing.get_type_hints(cls)
    kwargs = {k: _convert(hints[k], v, f"{where}.{k}") for k, v in data.items()}
    return cls(**kwargs)


def load_toml(path: str | os.PathLike) -> dict:
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config file {path} is not valid TOML: {err}") from None


def write_toml_atomic(path: str | os.PathLike, data: dict) -> Path:
    """Write TOML next to its final place, then rename over it (never half-written)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(tomli_w.dumps(data).encode())
    os.replace(tmp, path)
    return path
