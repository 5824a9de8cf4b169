"""Field checking shared by construction and loading: ``spec`` (a field with its limits, unit
and help), ``ConfigError`` (naming the field's dotted path) and the ``Section`` mixin that checks
every field of a frozen dataclass at construction."""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from dataclasses import field
from typing import Any, Literal, Union

SCHEMA_VERSION = 2
"""2: vehicles as data (thrusters.units, the 6-DOF vehicle fields, plant); a version-1
document reads unchanged (``config.vehicle.upgrade``)."""
MAX_DOCUMENT_BYTES = 1_000_000
MAX_LIST_LENGTH = 2000

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]
Vec5 = tuple[float, float, float, float, float]
DOF_NAMES = ("u", "v", "w", "r")
ALLOCATIONS = ("pinv", "scaled", "qp")
N_THRUSTERS = 5


class ConfigError(ValueError):
    """An invalid configuration. ``path`` is the dotted field path (``""`` for the document)."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)

    def under(self, prefix: str) -> ConfigError:
        """The same error seen from a parent section called ``prefix``."""
        if not prefix:
            return self
        joined = prefix if not self.path else (
            f"{prefix}{self.path}" if self.path.startswith("[") else f"{prefix}.{self.path}"
        )
        return ConfigError(joined, self.message)


def spec(
    default: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    open_lo: bool = False,
    choices: typing.Sequence[str] | None = None,
    length: int | None = None,
    unit: str = "",
    help: str = "",
    log: bool = False,
    omit_default: bool = False,
) -> Any:
    """A dataclass field with validation metadata (bounds are inclusive unless ``open_lo``).

    ``log`` marks a weight or gain whose useful values span decades: searches (``tune``,
    ``sweep --sample``) draw it on a log scale. ``omit_default``: ``to_dict`` leaves the
    field out while it holds its default, so that documents written before the field existed
    stay in canonical form."""
    meta = {"lo": lo, "hi": hi, "open_lo": open_lo, "choices": choices, "length": length,
            "unit": unit, "help": help, "log": log, "omit_default": omit_default}
    if dataclasses.is_dataclass(default):
        return field(default_factory=lambda: default, metadata=meta)
    return field(default=default, metadata=meta)


def field_meta(cls: type, name: str) -> dict[str, Any]:
    """Validation metadata of field ``name`` of section ``cls`` (for widgets and messages)."""
    return dict(next(f for f in dataclasses.fields(cls) if f.name == name).metadata)


# ---------------------------------------------------------------------------------------------
# Field checking shared by construction and loading
# ---------------------------------------------------------------------------------------------


def _fmt(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _check_number(path: str, value: Any, meta: dict[str, Any], integer: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an integer" if integer else "a number"
        raise ConfigError(path, f"expected {kind}, got {_fmt(value)}")
    if integer and not isinstance(value, int):
        if not (isinstance(value, float) and value.is_integer()):
            raise ConfigError(path, f"expected an integer, got {_fmt(value)}")
        value = int(value)
    if not integer:
        try:
            value = float(value)
        except OverflowError:  # an integer literal beyond the float range
            raise ConfigError(path, f"must be finite, got {_fmt(value)}") from None
        if not math.isfinite(value):
            raise ConfigError(path, f"must be finite, got {value!r}")
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and (value < lo or (meta.get("open_lo") and value == lo)):
        rel = ">" if meta.get("open_lo") else ">="
        raise ConfigError(path, f"must be {rel} {lo:g}, got {_fmt(value)}")
    if hi is not None and value > hi:
        raise ConfigError(path, f"must be <= {hi:g}, got {_fmt(value)}")
    return value


def _check_value(path: str, tp: Any, value: Any, meta: dict[str, Any]) -> Any:
    """Check (and normalise: list -> tuple, int -> float) one value against type ``tp``."""
    origin = typing.get_origin(tp)
    if tp is float:
        return _check_number(path, value, meta, integer=False)
    if tp is int:
        return _check_number(path, value, meta, integer=True)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true or false, got {_fmt(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {_fmt(value)}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(path, f"must be one of {', '.join(choices)}; got {_fmt(value)}")
        if len(value) > 10_000:
            raise ConfigError(path, "string is too long (over 10000 characters)")
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            raise ConfigError(path, "string is not valid Unicode (lone surrogate)") from None
        return value
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(path, f"must be {typing.get_args(tp)[0]!r}, got {_fmt(value)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(path, f"expected a list, got {_fmt(value)}")
        if len(value) > MAX_LIST_LENGTH:
            raise ConfigError(path, f"list is too long ({len(value)} > {MAX_LIST_LENGTH})")
        if len(args) == 2 and args[1] is Ellipsis:
            item_tp, n = args[0], meta.get("length")
        else:
            item_tp, n = args[0], len(args)
        if n is not None and len(value) != n:
            raise ConfigError(path, f"expected {n} values, got {len(value)}")
        inner = dict(meta, length=None)
        return tuple(_check_value(f"{path}[{i}]", item_tp, v, inner) for i, v in enumerate(value))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, tp):
            raise ConfigError(path, f"expected a {tp.__name__} section, got {_fmt(value)}")
        return value
    if origin in (Union, types.UnionType):
        if not isinstance(value, typing.get_args(tp)):
            raise ConfigError(path, f"expected a reference section, got {_fmt(value)}")
        return value
    raise TypeError(f"unsupported config type {tp!r} at {path}")  # programming error


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """Resolved field types of a section (cached: resolving them dominated validation time)."""
    return typing.get_type_hints(cls)


class Section:
    """Mixin: type and range checks of every field at construction, then ``_consistency``."""

    def __post_init__(self) -> None:
        hints = _hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = _check_value(f.name, hints[f.name], getattr(self, f.name), dict(f.metadata))
            object.__setattr__(self, f.name, value)
        self._consistency()

    def _consistency(self) -> None:
        """Cross-field checks; raise ConfigError with the field path relative to this section."""
