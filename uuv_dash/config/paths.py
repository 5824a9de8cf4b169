"""Dotted config paths (``"limits.nu_max[0]"``): the one parser, reading and replacing values,
a field's metadata, every leaf path, and ``--set``'s ``SECTION.FIELD=JSON``."""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from typing import Any, Literal, TypeVar, Union

from uuv_dash.config.codec import _constant, _section_list_item, from_dict, to_dict
from uuv_dash.config.fields import ConfigError, _fmt, _hints, field_meta

S = TypeVar("S")


def split_path(dotted: str) -> tuple[list[str], int | None]:
    """``"limits.nu_max[0]"`` -> (["limits", "nu_max"], 0); ``"mpc.np"`` -> (["mpc", "np"], None).

    The one parser of dotted config paths (``with_values``, ``get_path``, ``path_meta``, the
    dashboard's widgets and the change classification all use it). Raises ConfigError for an
    index that is not a whole number.
    """
    index: int | None = None
    key_path = dotted
    if dotted.endswith("]") and "[" in dotted:
        key_path, _, idx = dotted[:-1].rpartition("[")
        if not (idx.isascii() and idx.isdigit()):
            raise ConfigError(dotted, "index must be a whole number")
        index = int(idx)
    return key_path.split("."), index


def get_path(cfg: Any, dotted: str) -> Any:
    """The value at a dotted path of a config (or of any section, relative to it)."""
    parts, index = split_path(dotted)
    node: Any = cfg
    for depth, part in enumerate(parts):
        if not dataclasses.is_dataclass(node) or part not in {f.name for f in
                                                                dataclasses.fields(node)}:
            raise ConfigError(".".join(parts[: depth + 1]), "unknown key")
        node = getattr(node, part)
    if index is None:
        return node
    if not isinstance(node, tuple) or index >= len(node):
        raise ConfigError(dotted, "index out of range")
    return node[index]


def field_info(root: type, dotted: str, cfg: Any = None) -> dict[str, Any]:
    """:func:`~uuv_dash.config.path_meta` of a dotted path below section ``root``."""
    parts, index = split_path(dotted)
    cls: Any = root
    node: Any = cfg
    meta: dict[str, Any] = {}
    tp: Any = root
    for depth, part in enumerate(parts):
        candidates = [node.__class__] if dataclasses.is_dataclass(node) else (
            list(typing.get_args(cls)) if typing.get_origin(cls) in (Union, types.UnionType)
            else [cls])
        owner = next((c for c in candidates if dataclasses.is_dataclass(c)
                      and part in _hints(c)), None)
        if owner is None:
            raise ConfigError(".".join(parts[: depth + 1]), "unknown key")
        tp = _hints(owner)[part]
        meta = field_meta(owner, part)
        default = getattr(owner(), part)
        node = getattr(node, part) if node is not None else None
        cls = tp
    args = typing.get_args(tp)
    vector = typing.get_origin(tp) is tuple
    length = (meta.get("length") or (None if args[-1] is Ellipsis else len(args))) if vector \
        else None
    if index is not None:
        if not vector:
            raise ConfigError(dotted, "not a vector field")
        if length is not None and index >= length:
            raise ConfigError(dotted, "index out of range")
        tp, vector, length = args[0], False, None
        default = default[index] if index < len(default) else None
    meta = {**_NO_META, **meta}  # a field without spec() has the defaults
    if meta["choices"] is not None:  # a snapshot of a live view (the controller names)
        meta["choices"] = tuple(meta["choices"])
    return {**meta, "type": tp, "vector": vector, "length": length, "default": default,
            "item": _type_name(args[0] if vector else tp)}


def _type_name(tp: Any) -> str:
    if tp in (float, int, bool, str):
        return tp.__name__
    if typing.get_origin(tp) is Literal:
        return "str"
    return "list"


_NO_META: dict[str, Any] = {"lo": None, "hi": None, "open_lo": False, "choices": None,
                            "length": None, "unit": "", "help": "", "log": False,
                            "typical": None}


def leaf_paths(cfg: Any, prefix: str = "") -> list[str]:
    """Every scalar field of ``cfg`` as a dotted path, vectors element by element
    (``"limits.nu_max[0]"``); ``meta.versions`` and a list of sections (``faults.events``) as
    one path each."""
    out: list[str] = []
    for f in dataclasses.fields(cfg):
        value, path = getattr(cfg, f.name), f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            out += leaf_paths(value, path + ".")
        elif isinstance(value, tuple) and f.name != "versions" \
                and _section_list_item(_hints(type(cfg))[f.name]) is None:
            out += [f"{path}[{i}]" for i in range(len(value))]
        else:
            out.append(path)
    return out


def with_values(cfg: S, values: dict[str, Any]) -> S:
    """A copy of ``cfg`` with dotted-path fields replaced, validated as a whole.

    Paths are ``section.field`` or ``section.field[i]`` (one element of a vector), e.g.
    ``{"mpc.np": 20, "limits.nu_max[0]": 2.5}``. Unknown paths raise :class:`ConfigError`.
    ``{"vehicle": {"name": NAME}}`` (or ``vehicle.name`` set to another shipped vehicle's name)
    takes that vehicle's data, its thrusters and all-healthy faults for them
    (``config.vehicle.choose_vehicle``), unless the same call sets those too.
    """
    data = to_dict(cfg, complete=True)
    before = data.get("vehicle", {}).get("name") if isinstance(data, dict) else None
    for dotted, value in values.items():
        _set_path(data, dotted, value)
    if isinstance(data, dict) and isinstance(data.get("vehicle"), dict) \
            and ("vehicle" in values or "vehicle.name" in values):
        from uuv_dash.config.vehicle import choose_vehicle  # the vehicle sections build on us

        data = choose_vehicle(data, before, values)
    return from_dict(type(cfg), data)


def _set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    parts, index = split_path(dotted)
    node: Any = data
    for depth, part in enumerate(parts[:-1]):
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(".".join(parts[: depth + 1]), "unknown section")
        node = node[part]
    last = parts[-1]
    if not isinstance(node, dict) or last not in node:
        raise ConfigError(".".join(parts), "unknown key")
    if index is None:
        node[last] = value
        return
    if not isinstance(node[last], list) or index >= len(node[last]):
        raise ConfigError(dotted, "index out of range")
    node[last] = list(node[last])
    node[last][index] = value


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse ``section.field=JSON`` (a bare word that is not JSON is taken as a string)."""
    path, sep, raw = text.partition("=")
    if not sep or not path.strip():
        raise ConfigError("", f"--set expects SECTION.FIELD=VALUE, got {_fmt(text)}")
    try:
        value = json.loads(raw, parse_constant=_constant)
    except (ValueError, RecursionError):  # not JSON: a bare word
        value = raw
    return path.strip(), value
