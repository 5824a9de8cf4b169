"""Dict and JSON conversion of config sections: ``to_dict`` / ``from_dict`` (every error names
its field path), the strict JSON parser (size-limited, no NaN/Infinity, no duplicate keys) and
the writer that keeps vectors on one line."""

from __future__ import annotations

import dataclasses
import functools
import json
import types
import typing
from typing import Any, Union

from uuv_dash.config.fields import MAX_DOCUMENT_BYTES, MAX_LIST_LENGTH, ConfigError, _fmt, _hints


def to_dict(section: Any, complete: bool = False) -> dict[str, Any]:
    """Plain JSON-ready dict of a section (tuples become lists; ``meta.versions`` a mapping).
    Fields declared ``omit_default`` are left out while at their default unless ``complete``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        if not complete and f.metadata.get("omit_default") and value == _default(f):
            continue
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value, complete)
        elif f.name == "versions":
            out[f.name] = dict(value)
        else:
            out[f.name] = _plain(value)
    return out


def _default(f: dataclasses.Field) -> Any:
    return f.default_factory() if f.default is dataclasses.MISSING else f.default  # type: ignore[misc]


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):  # an entry of a list of sections (faults.events)
        return to_dict(value)
    return [_plain(v) for v in value] if isinstance(value, tuple) else value


def _section_list_item(tp: Any) -> type | None:
    """The section type of a ``tuple[Section, ...]`` field (a list of objects), else None."""
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        if dataclasses.is_dataclass(item):
            return item  # type: ignore[return-value]
    return None


def _sections_from_list(item_tp: type, value: Any, path: str) -> Any:
    """Build every entry of a list of sections, each error naming ``path[i].field``."""
    if not isinstance(value, list):
        return value  # the field check names the wrong type
    if len(value) > MAX_LIST_LENGTH:
        raise ConfigError(path, f"list is too long ({len(value)} > {MAX_LIST_LENGTH})")
    return tuple(from_dict(item_tp, v, f"{path}[{i}]") for i, v in enumerate(value))


def from_dict(cls: type, data: Any, path: str = "") -> Any:
    """Build section ``cls`` from a parsed JSON object; every error names its field path."""
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected an object, got {_fmt(data)}")
    dup = getattr(data, "duplicate", None)
    if dup is not None:
        raise ConfigError(f"{path}.{dup}" if path else dup, "duplicate key")
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        key = unknown[0] if unknown[0].isprintable() and len(unknown[0]) <= 60 \
            else repr(unknown[0][:60])
        where = f"{path}.{key}" if path else key
        raise ConfigError(where, f"unknown key (known: {', '.join(sorted(names))})")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        sub = f"{path}.{name}" if path else name
        tp = hints[name]
        if typing.get_origin(tp) in (Union, types.UnionType):
            kwargs[name] = _union_from_dict(tp, value, sub)
        elif dataclasses.is_dataclass(tp):
            kwargs[name] = from_dict(tp, value, sub)
        elif (item_tp := _section_list_item(tp)) is not None:
            kwargs[name] = _sections_from_list(item_tp, value, sub)
        elif name == "versions":
            if not isinstance(value, dict) or not all(
                    isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
                raise ConfigError(sub, "expected an object of string versions")
            kwargs[name] = tuple(sorted(value.items()))
        else:
            kwargs[name] = value
    try:
        return cls(**kwargs)
    except ConfigError as err:
        raise err.under(path) from None


def _union_from_dict(tp: Any, data: Any, path: str) -> Any:
    """The member of a union of sections (the reference kinds) that ``data``'s ``kind`` names,
    the first member's kind when it names none."""
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected an object, got {_fmt(data)}")
    kinds = _kinds(tp)
    kind = data.get("kind", next(iter(kinds)))
    if not isinstance(kind, str) or kind not in kinds:
        raise ConfigError(f"{path}.kind", f"must be one of {', '.join(kinds)}; "
                                          f"got {_fmt(kind)}")
    return from_dict(kinds[kind], data, path)


@functools.cache
def _kinds(tp: Any) -> dict[str, type]:
    """``kind`` value -> section of a union of sections, in the union's order."""
    return {typing.get_args(_hints(c)["kind"])[0]: c for c in typing.get_args(tp)}


def _constant(name: str) -> float:
    # NaN/Infinity parse to floats so that the field check rejects them *with* the field's path.
    return float(name.replace("Infinity", "inf"))


class _Object(dict):
    """A parsed JSON object that remembers a repeated key, so that ``from_dict`` can name it
    with its full path (the parser's hook does not know where in the document it is)."""

    duplicate: str | None = None


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out = _Object()
    for key, value in pairs:
        if key in out and out.duplicate is None:
            out.duplicate = key
        out[key] = value
    return out


def parse_json(text: str | bytes) -> Any:
    """Parse JSON strictly: size-limited, no NaN/Infinity, no duplicate keys."""
    size = len(text) if isinstance(text, bytes) else len(text.encode("utf-8", "surrogatepass"))
    if size > MAX_DOCUMENT_BYTES:
        raise ConfigError("", f"document is too large ({size} bytes > {MAX_DOCUMENT_BYTES})")
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as err:
            raise ConfigError("", f"not UTF-8 text ({err.reason} at byte {err.start})") from None
    try:
        return json.loads(text, parse_constant=_constant, object_pairs_hook=_no_duplicates)
    except ConfigError:
        raise
    except json.JSONDecodeError as err:
        raise ConfigError("", f"malformed JSON: {err.msg} at line {err.lineno} "
                              f"column {err.colno}") from None
    except ValueError as err:  # e.g. an integer literal with more digits than Python parses
        raise ConfigError("", f"malformed JSON: {err}") from None
    except RecursionError:
        raise ConfigError("", "document is nested too deeply") from None


def _write(value: Any, depth: int) -> str:
    """Indented JSON with vectors of scalars on one line (readable presets, stable diffs)."""
    pad, inner = "  " * depth, "  " * (depth + 1)
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {_write(v, depth + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        return "[\n" + ",\n".join(inner + _write(v, depth + 1) for v in value) + "\n" + pad + "]"
    return json.dumps(value, allow_nan=False)
