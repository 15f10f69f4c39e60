"""Typed parameter sets: frozen dataclasses whose fields carry unit and description.

Every tunable of the bridge is a field of a frozen dataclass with a default and
``metadata={"unit": "[m/s]", "doc": "..."}``. From that single source this module
builds the object from a YAML mapping (rejecting unknown keys and wrong types
with the key path) and the Markdown parameter tables of the docs.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from dbw_bridge.errors import ConfigError

T = TypeVar("T")


def param(default: Any, unit: str, doc: str, **kwargs: Any) -> Any:
    """A dataclass field with a default, a unit (e.g. ``"[m/s]"``) and a one-line description."""
    metadata = {"unit": unit, "doc": doc}
    if isinstance(default, (list, dict, set)) or dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: default, metadata=metadata, **kwargs)
    return dataclasses.field(default=default, metadata=metadata, **kwargs)


def did_you_mean(word: str, candidates: typing.Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest candidate, or an empty string."""
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against the annotation ``tp``; ints are accepted for floats."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigError as error:
                errors.append(str(error))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{where}: {value!r} is not one of {tp}")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping of {tp.__name__} keys, got {value!r}")
        return from_mapping(tp, value, where)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        value = float(value)
        if math.isnan(value):
            raise ConfigError(f"{where}: NaN is not allowed")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected a list of {len(args)} values, got {value!r}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(args, value)))
    if typing.get_origin(tp) is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(map(repr, allowed))}")
        return value
    return value


def from_mapping(cls: type[T], mapping: Mapping[str, Any] | None, where: str) -> T:
    """Build the frozen dataclass ``cls`` from ``mapping``; defaults fill the rest.

    Unknown keys and wrong types raise :class:`ConfigError` naming ``where.key``.
    The dataclass's ``__post_init__`` may raise ``ValueError`` for a bad range;
    that becomes a ``ConfigError`` at ``where``.
    """
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {mapping!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for key, value in mapping.items():
        key = str(key)
        if key not in fields:
            raise ConfigError(f"{where}.{key}: unknown key{did_you_mean(key, fields)}")
        kwargs[key] = _coerce(value, hints[key], f"{where}.{key}")
    try:
        return cls(**kwargs)
    except ValueError as error:
        raise ConfigError(f"{where}: {error}") from error


def iter_params(cls: type, prefix: str = "") -> typing.Iterator[tuple[str, Any, str, str]]:
    """(dotted name, default, unit, description) of every field, nested dataclasses expanded."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        name = f"{prefix}{f.name}"
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None  # type: ignore[misc]
        )
        if dataclasses.is_dataclass(hints[f.name]):
            yield from iter_params(hints[f.name], prefix=f"{name}.")
            continue
        yield name, default, f.metadata.get("unit", ""), f.metadata.get("doc", "")


def markdown_table(cls: type, prefix: str = "") -> str:
    """The Markdown table (parameter, default, unit, description) of ``cls``."""
    lines = ["| parameter | default | unit | description |", "|---|---|---|---|"]
    for name, default, unit, doc in iter_params(cls, prefix):
        lines.append(f"| `{name}` | `{default!r}` | {unit} | {doc} |")
    return "\n".join(lines) + "\n"
