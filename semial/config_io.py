"""Configs as plain data: frozen dataclasses <-> dicts <-> TOML, never pickles.

``from_plain`` rebuilds a (nested) frozen dataclass from a dict, strictly: unknown keys are
refused with the list of keys that exist, and every value is checked by pydantic against the
field's type hint (a bool is not an int, a tuple has its length, ``Annotated`` ranges and
``Literal`` choices hold) and by the dataclass's own ``__post_init__`` (cross-field checks).
Every problem is reported at once, each naming its key (as ``--set`` spells it), the value
given and what is allowed: first every unknown key and non-finite number in any table,
then, once those are right, every value the fields' types refuse.

pydantic was chosen over cattrs because it also checks ranges and choices declared on the
fields themselves (``Annotated[float, Field(gt=0)]``), so config classes state their
constraints once, beside their docstrings, and plain stdlib dataclasses elsewhere in the
code (map, flight, planner configs) are validated by the same call.

TOML has no null, so ``to_plain`` leaves out fields that are None and whose default is None
too (loading restores them); a None anywhere else is an error. The other way, a field whose
type admits None takes the string ``"none"`` as None (``--set evaluation.scene=none``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tomllib
import typing
from functools import cache
from pathlib import Path
from typing import Any, TypeVar

import pydantic
import tomli_w

from sim3d.errors import UserError
from sim3d.files import write_atomic

__all__ = [
    "STRICT",
    "ConfigError",
    "flatten",
    "from_plain",
    "load_toml",
    "to_plain",
    "write_toml_atomic",
]

T = TypeVar("T")

STRICT = pydantic.ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
"""pydantic settings of semial's config dataclasses."""


class ConfigError(UserError, ValueError):
    """A config file or override does not fit the config's fields."""


def flatten(table: dict, prefix: str = "") -> dict:
    """Nested tables -> dotted keys: ``{"mission": {"budget_s": 600}}`` becomes
    ``{"mission.budget_s": 600}`` (a sweep's grid axes, results.csv's columns)."""
    out = {}
    for key, value in table.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{full}."))
        else:
            out[full] = value
    return out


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


def _dataclass_in(tp: Any) -> type | None:
    """The dataclass a field's type hint names (also inside ``X | None``), else None."""
    if dataclasses.is_dataclass(tp):
        return tp
    for arg in typing.get_args(tp):
        if dataclasses.is_dataclass(arg):
            return arg
    return None


def _check_keys_and_numbers(cls: type, data: Any, path: str) -> list[str]:
    """Problems (unknown keys, naming the ones that exist; non-finite numbers), all of
    them, recursively; ``path`` is the dotted key of ``data`` ("" at the root)."""
    if not isinstance(data, dict):
        return [f"{path or 'config'} must be a table of settings, got {data!r}"]
    problems = []
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        problems.append(
            f"unknown key(s) {', '.join(unknown)} in {path or cls.__name__}; the keys that "
            f"exist are: {', '.join(fields)}"
        )
    hints = typing.get_type_hints(cls, include_extras=True)
    for key, value in data.items():
        if key not in fields:
            continue
        sub = _dataclass_in(hints[key])
        where = f"{path}.{key}" if path else key
        if sub is not None and isinstance(value, dict):
            problems += _check_keys_and_numbers(sub, value, where)
        else:
            problems += _check_finite(value, where)
    return problems


def _nones(cls: type, data: dict) -> dict:
    """``data`` with the string "none" (any case) replaced by None in the fields of ``cls``
    (recursively) whose type admits None: TOML and ``--set`` cannot write a null."""
    hints = typing.get_type_hints(cls, include_extras=True)
    out = dict(data)
    for key, value in data.items():
        hint = hints[key]
        sub = _dataclass_in(hint)
        if sub is not None and isinstance(value, dict):
            out[key] = _nones(sub, value)
        elif isinstance(value, str) and value.lower() == "none" and _admits_none(hint):
            out[key] = None
    return out


def _admits_none(hint: Any) -> bool:
    if typing.get_origin(hint) is typing.Annotated:
        hint = typing.get_args(hint)[0]
    return type(None) in typing.get_args(hint)


def _check_finite(value: Any, where: str) -> list[str]:
    if isinstance(value, float) and not math.isfinite(value):
        return [f"{where}: must be a finite number, got {value}"]
    problems = []
    if isinstance(value, list | tuple):
        for v in value:
            problems += _check_finite(v, where)
    if isinstance(value, dict):
        for k, v in value.items():
            problems += _check_finite(v, f"{where}.{k}")
    return problems[:1] if isinstance(value, list | tuple) else problems


@cache
def _adapter(cls: type) -> pydantic.TypeAdapter:
    return pydantic.TypeAdapter(cls)


def _message(error: dict, root: str) -> str:
    loc = [str(p) for p in error["loc"]]
    # Tuples report the index of a bad item; name the field and say which item.
    while loc and loc[-1].isdigit():
        loc.pop()
    key = ".".join([root, *loc]) if root else ".".join(loc) or "config"
    msg = error["msg"]
    if error["type"] == "value_error":
        text = msg.removeprefix("Value error, ")
        # A root-level __post_init__ check names its keys itself.
        return f"{key}: {text}" if loc or root else text
    if error["type"] == "missing" and error["loc"] and str(error["loc"][-1]).isdigit():
        msg = f"too few values (item {error['loc'][-1]} is missing)"
    return f"{key}: {msg[0].lower()}{msg[1:]}, got {error['input']!r}"


def from_plain(cls: type[T], data: dict, where: str | None = None) -> T:
    """Build dataclass ``cls`` from ``data``; missing keys take the defaults. Raises
    ConfigError naming every key that is unknown or whose value is not allowed.

    ``where`` prefixes the key names in messages (e.g. ``planner_options``); by default
    keys are named from the root, as ``--set`` spells them (``mission.budget_s``)."""
    root = where or ""
    problems = _check_keys_and_numbers(cls, data, root)
    if problems:  # the values' own checks follow once the keys and numbers are right
        raise ConfigError("; ".join(problems))
    data = _nones(cls, data)
    try:
        text = json.dumps(data, default=str)
    except ValueError as err:
        raise ConfigError(f"{root or 'config'}: cannot read the values ({err})") from None
    try:
        return _adapter(cls).validate_json(text, strict=True)
    except pydantic.ValidationError as err:
        problems = [_message(e, root) for e in err.errors(include_url=False)]
        raise ConfigError("; ".join(problems)) from None


def load_toml(path: str | os.PathLike) -> dict:
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path} is a folder; give a .toml file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"config file {path} is not valid TOML: {err}") from None


def write_toml_atomic(path: str | os.PathLike, data: dict) -> Path:
    """Write TOML next to its final place, then rename over it (never half-written)."""
    return write_atomic(path, tomli_w.dumps(data))
