"""Building frozen config dataclasses from mappings, and their parameter tables.

Each field carries ``metadata={"unit": ..., "doc": ..., "min": ..., "max": ...}``
(``min``/``max`` optional, inclusive). One source of truth: the loader, the
range checks and the Markdown table all read the same metadata.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterator, Mapping
from typing import Any, TypeVar

from dbw_bridge.errors import ConfigError

T = TypeVar("T")


def param(default: Any, unit: str, doc: str, minimum: float | None = None,
          maximum: float | None = None) -> Any:
    """A dataclass field with a default, a unit, a one-line doc and an optional range."""
    metadata: dict[str, Any] = {"unit": unit, "doc": doc}
    if minimum is not None:
        metadata["min"] = minimum
    if maximum is not None:
        metadata["max"] = maximum
    if dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: default, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def check_ranges(obj: Any) -> None:
    """Raise ``ValueError("name: problem")`` for a field of the wrong type or out of range."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        default = f.default if f.default is not dataclasses.MISSING else None
        if isinstance(default, bool) or f.type in ("bool", bool):
            if not isinstance(value, bool):
                raise ValueError(f"{f.name}: expected true or false, got {value!r}")
            continue
        if dataclasses.is_dataclass(value):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{f.name}: expected a number, got {value!r}")
        if math.isnan(value):
            raise ValueError(f"{f.name}: must not be NaN")
        low = f.metadata.get("min")
        high = f.metadata.get("max")
        if low is not None and value < low:
            raise ValueError(f"{f.name}: {value!r} is below the minimum {low!r}")
        if high is not None and value > high:
            raise ValueError(f"{f.name}: {value!r} is above the maximum {high!r}")


def did_you_mean(word: str, candidates: list[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest candidate, or an empty string."""
    close = difflib.get_close_matches(word, candidates, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def from_mapping(cls: type[T], mapping: Mapping[str, Any], where: str,
                 base: T | None = None) -> T:
    """Build ``cls`` from ``mapping``, starting from ``base`` (or the defaults).

    Nested dataclass fields take nested mappings, which override the base's
    nested instance key by key. Unknown keys, wrong types and out-of-range
    values raise :class:`ConfigError` naming the key path.
    """
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {mapping!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    values: dict[str, Any] = {}
    for key, value in mapping.items():
        path = f"{where}.{key}"
        if key not in fields:
            raise ConfigError(f"{path}: unknown key{did_you_mean(str(key), list(fields))}")
        current = getattr(base, key) if base is not None else None
        if current is None and fields[key].default_factory is not dataclasses.MISSING:
            current = fields[key].default_factory()
        if dataclasses.is_dataclass(current):
            values[key] = from_mapping(type(current), value, path, current)
        elif isinstance(value, Mapping):
            raise ConfigError(f"{path}: expected a value, got a mapping")
        else:
            values[key] = float(value) if _wants_float(fields[key], value) else value
    try:
        if base is not None:
            return dataclasses.replace(base, **values)  # type: ignore[type-var]
        return cls(**values)
    except ValueError as error:
        raise ConfigError(f"{where}.{error}") from error
    except TypeError as error:  # a required field is missing
        raise ConfigError(f"{where}: {error}") from error


def _wants_float(f: dataclasses.Field[Any], value: Any) -> bool:
    default = f.default
    return (isinstance(default, float) and isinstance(value, int)
            and not isinstance(value, bool))


def parameter_rows(obj: Any, prefix: str = "",
                   context: str = "") -> Iterator[tuple[str, Any, str, str]]:
    """``(name, default, unit, doc)`` for every leaf field, nested names dotted.

    A nested field's doc is prefixed with its parent's doc, which says what
    ``in`` and ``out`` are for the nested units.
    """
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        doc = f.metadata.get("doc", "")
        if dataclasses.is_dataclass(value):
            yield from parameter_rows(value, f"{prefix}{f.name}.", f"{doc}: ")
        else:
            yield (f"{prefix}{f.name}", value, f.metadata.get("unit", ""), context + doc)


def format_default(value: Any) -> str:
    """YAML spelling of a default for the docs table."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and math.isinf(value):
        return ".inf" if value > 0 else "-.inf"
    return repr(value)
