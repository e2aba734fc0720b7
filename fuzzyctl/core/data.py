"""Typed, validated dataclasses from plain data (TOML tables, JSON), and back: no eval, no pickle.

``from_data(cls, data)`` builds a frozen dataclass from a dict, recursively: an unknown key
is an error naming it and the allowed keys; a value of the wrong type is an error naming
the key, the expected type and what came. Every number must be finite: NaN and infinity
are refused where they are read, with the key named (results are JSON, and a non-finite
constant is never what was meant). ``to_data`` turns (nested) dataclasses back into plain
data. Reading TOML files and ``--set`` overrides is :mod:`fuzzyctl.config.toml`.
"""


from __future__ import annotations

import dataclasses
import functools
import math
import types
from collections.abc import Mapping, Sequence
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from fuzzyctl.errors import ConfigError

T = TypeVar("T")


def _describe(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _same_shape(value: Any, tp: Any) -> bool:
    """Whether ``value`` is the kind of data ``tp`` is read from (a list for a tuple, a
    number for a float...): then ``tp``'s complaint about it is the one to show."""
    origin = get_origin(tp) or tp
    if origin is tuple:
        return isinstance(value, Sequence) and not isinstance(value, str)
    if origin in (float, int):
        return isinstance(value, int | float) and not isinstance(value, bool)
    if origin is dict or dataclasses.is_dataclass(origin):
        return isinstance(value, Mapping)
    return False


def _convert(value: Any, tp: Any, where: str) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ConfigError as exc:
                errors.append((_same_shape(value, arg), str(exc)))
        shaped = [text for same, text in errors if same]  # a list for a tuple type...
        if len(errors) == 1 or len(shaped) == 1:
            raise ConfigError((shaped or [errors[0][1]])[0])
        raise ConfigError(f"{where}: {value!r} fits none of {_describe(tp)}")
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{where} must be one of {list(get_args(tp))}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, Sequence) or isinstance(value, str):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where} must have {len(args)} entries, got {len(value)}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in
                     enumerate(zip(value, args, strict=True)))
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where} must be a table, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        return from_data(tp, value, where=where)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where} must be a finite number, got {value!r}; give a finite "
                              "one (where no limit is meant, a large one such as 1e6)")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported type {_describe(tp)}")


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """``get_type_hints(cls)``, resolved once per class (it parses every annotation)."""
    return get_type_hints(cls)


def from_data(cls: type[T], data: Mapping[str, Any], *, where: str = "") -> T:
    """Build dataclass ``cls`` from ``data``, checking keys and types."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where or cls.__name__} must be a table, got {data!r}")
    hook = getattr(cls, "from_config", None)
    if hook is not None:
        return hook(data, where=where)
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(
            f"unknown key {prefix}{unknown[0]!s}; allowed keys here: {', '.join(sorted(fields))}"
        )
    kwargs = {}
    for name, value in data.items():
        key = f"{where}.{name}" if where else name
        kwargs[name] = _convert(value, hints[name], key)
    missing = [
        name for name, f in fields.items()
        if name not in kwargs and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"missing required key {prefix}{missing[0]}")
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}" if where else str(exc)) from None


def to_data(obj: Any) -> Any:
    """Plain, TOML/JSON-friendly data from (nested) dataclasses."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_data(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if getattr(obj, f.name) is not None}
    if isinstance(obj, tuple | list):
        return [to_data(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_data(v) for k, v in obj.items()}
    return obj
