"""Building frozen config sections from TOML tables, with key-level errors.

Each section is a frozen dataclass with a ``SECTION`` class variable; its
``__post_init__`` validates with the helpers below, which name the key and
the allowed range in one line.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Protocol, TypeVar

from hil.errors import ConfigError


class Section(Protocol):
    SECTION: ClassVar[str]
    __dataclass_fields__: ClassVar[dict[str, Any]]


S = TypeVar("S", bound=Section)


def _coerce(section: str, key: str, hint: Any, value: Any) -> Any:
    origin = typing.get_origin(hint)
    where = f"{section}.{key}"
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} = {value!r}: must be a number")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: must be an integer")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: must be true or false")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: must be a string")
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, Sequence) or isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: must be a list")
        if len(args) == 2 and args[1] is Ellipsis:
            if not dataclasses.is_dataclass(args[0]):
                return tuple(_coerce(section, key, args[0], v) for v in value)
            # An array of tables ([[can.drive]]): an error names the entry, counted from 1.
            out = []
            for i, v in enumerate(value, 1):
                try:
                    out.append(_coerce(section, key, args[0], v))
                except ConfigError as exc:
                    raise ConfigError(f"[[{section}.{key}]] number {i}: {exc}") from None
            return tuple(out)
        if len(value) != len(args):
            raise ConfigError(f"{where} = {value!r}: must be a list of {len(args)} values")
        return tuple(_coerce(section, key, a, v) for a, v in zip(args, value, strict=True))
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _coerce(section, key, members[0], value)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint) and hasattr(hint, "SECTION"):
        if isinstance(value, hint):
            return value
        return build_section(hint, value)  # type: ignore[type-var]
    if typing.get_origin(hint) is typing.Literal:
        allowed = typing.get_args(hint)
        if value not in allowed:
            choices = ", ".join(repr(a) for a in allowed)
            raise ConfigError(f"{where} = {value!r}: must be one of {choices}")
        return value
    return value


def build_section(cls: type[S], data: Mapping[str, Any]) -> S:
    """Build ``cls`` from a TOML table; unknown keys and wrong types are refused."""
    section = cls.SECTION
    if not isinstance(data, Mapping):
        raise ConfigError(f"[{section}] must be a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - fields)
    if unknown:
        allowed = ", ".join(sorted(fields))
        raise ConfigError(f"[{section}] unknown key {unknown[0]!r}; allowed keys: {allowed}")
    kwargs = {k: _coerce(section, k, hints[k], v) for k, v in data.items()}
    return cls(**kwargs)


def _num(value: float, where: str) -> float:
    if not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r}: must be finite")
    return value


def positive(obj: Section, key: str) -> None:
    value = getattr(obj, key)
    where = f"{obj.SECTION}.{key}"
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if not math.isfinite(v) or v <= 0:
            raise ConfigError(f"{where} = {value!r}: must be > 0")


def non_negative(obj: Section, key: str) -> None:
    value = getattr(obj, key)
    where = f"{obj.SECTION}.{key}"
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if not math.isfinite(v) or v < 0:
            raise ConfigError(f"{where} = {value!r}: must be >= 0")


def in_range(
    obj: Section, key: str, lo: float, hi: float, *, open_lo: bool = False, open_hi: bool = False
) -> None:
    value = getattr(obj, key)
    where = f"{obj.SECTION}.{key}"
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        _num(v, where)
        bad_lo = v <= lo if open_lo else v < lo
        bad_hi = v >= hi if open_hi else v > hi
        if bad_lo or bad_hi:
            lb = "(" if open_lo else "["
            rb = ")" if open_hi else "]"
            raise ConfigError(f"{where} = {value!r}: must be in {lb}{lo:g}, {hi:g}{rb}")


def finite(obj: Section, key: str) -> None:
    value = getattr(obj, key)
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        _num(v, f"{obj.SECTION}.{key}")


def require(cond: bool, obj: Section, key: str, rule: str) -> None:
    if not cond:
        raise ConfigError(f"{obj.SECTION}.{key} = {getattr(obj, key)!r}: {rule}")
