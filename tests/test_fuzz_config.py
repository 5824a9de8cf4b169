"""Property-based fuzzing of every way a config gets in: ``config.loads``, the CLI, the dashboard.

Two promises are checked against generated inputs, starting from valid documents (each preset and
the defaults) and changing them:

* an invalid document raises exactly one :class:`ConfigError` - never another exception type -
  and its ``path`` names the field at fault (``""`` only for whole-document problems such as
  malformed JSON or an oversized file);
* a valid document, including extreme but legal ones, simulates to the end with finite records
  and, for ``mpc-smc``, no command outside the limits. A legal config the plant cannot survive
  must stop cleanly with the status ``"diverged"``.

Runs are short (2-5 s simulated) and example counts modest; ``derandomize=True`` makes every CI
run try the same inputs. The bugs it found are pinned as regression tests at the end.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tempfile
import types
import typing
import warnings
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st
from support import run_cli

from uuv_dash import cli
from uuv_dash import config as conf
from uuv_dash.config import ConfigError
from uuv_dash.dashboard import files as dash_files
from uuv_dash.metrics import metrics
from uuv_dash.sim import DivergedError, Simulation

ROOT = Path(__file__).resolve().parents[1]
PRESETS = sorted((ROOT / "presets").glob("*.json"))
BASE_DOCS: list[dict[str, Any]] = [conf.to_dict(conf.RunConfig())] + [
    json.loads(p.read_text(encoding="utf-8")) for p in PRESETS]

FUZZ = settings(deadline=None, derandomize=True, max_examples=150,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SIMS = settings(deadline=None, derandomize=True, max_examples=60,
                suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------------------------------
# A catalogue of the schema's leaves, walked from the dataclasses and a concrete document
# ---------------------------------------------------------------------------------------------


Key = str | int
"""A key of a document path: a field name, or the index of an entry of a list of sections."""


def dotted(keys: tuple[Key, ...]) -> str:
    """The path of ``keys`` as errors name it: ``faults.events[0].thruster``."""
    out = ""
    for k in keys:
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else k)
    return out


@dataclasses.dataclass(frozen=True)
class Leaf:
    """One scalar or vector field of a document: its key path, dotted path, type and limits."""

    keys: tuple[Key, ...]
    tp: Any
    meta: dict[str, Any]

    @property
    def path(self) -> str:
        return dotted(self.keys)

    @property
    def in_list(self) -> bool:
        """A field of an entry of a list of sections (``faults.events[0].at``)."""
        return any(isinstance(k, int) for k in self.keys)


def _section_type(cls: type, name: str, value: Any) -> type | None:
    tp = typing.get_type_hints(cls)[name]
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return conf.REFERENCE_KINDS[value.get("kind", "spiral")]
    return tp if dataclasses.is_dataclass(tp) else None


def _entry_type(cls: type, name: str) -> type | None:
    """The section type of the entries of a list-of-sections field, else None."""
    tp = typing.get_type_hints(cls)[name]
    item = typing.get_args(tp)[0] if typing.get_origin(tp) is tuple else None
    return item if dataclasses.is_dataclass(item) else None


def leaves(doc: dict[str, Any], cls: type = conf.RunConfig,
           prefix: tuple[Key, ...] = ()) -> list[Leaf]:
    out: list[Leaf] = []
    for name, value in doc.items():
        sub = _section_type(cls, name, value)
        if sub is not None:
            out += leaves(value, sub, (*prefix, name))
            continue
        out.append(Leaf((*prefix, name), typing.get_type_hints(cls)[name],
                        conf.field_meta(cls, name)))
        entry = _entry_type(cls, name)
        if entry is not None:  # the list itself is a leaf, and so is every entry's field
            for i, item in enumerate(value):
                out += leaves(item, entry, (*prefix, name, i))
    return out


def sections(doc: dict[str, Any], cls: type = conf.RunConfig,
             prefix: tuple[Key, ...] = ()) -> list[tuple[tuple[Key, ...], type]]:
    out = [(prefix, cls)]
    for name, value in doc.items():
        sub = _section_type(cls, name, value)
        if sub is not None:
            out += sections(value, sub, (*prefix, name))
        elif (entry := _entry_type(cls, name)) is not None:
            for i, item in enumerate(value):
                out += sections(item, entry, (*prefix, name, i))
    return out


CATALOGUE = [(i, leaf) for i, doc in enumerate(BASE_DOCS) for leaf in leaves(doc)]
SECTIONS = [(i, keys, cls) for i, doc in enumerate(BASE_DOCS) for keys, cls in sections(doc)]


def _bounded_number(leaf: Leaf) -> bool:
    numeric = leaf.tp in (int, float) or (typing.get_origin(leaf.tp) is tuple
                                          and typing.get_args(leaf.tp)[0] in (int, float))
    return numeric and (leaf.meta.get("lo") is not None or leaf.meta.get("hi") is not None)


NUMERIC = [(i, leaf) for i, leaf in CATALOGUE if _bounded_number(leaf)]


def put(doc: dict[str, Any], keys: tuple[Key, ...], value: Any) -> dict[str, Any]:
    """A deep copy of ``doc`` with ``keys`` set to ``value``."""
    out = copy.deepcopy(doc)
    node = out
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    return out


def get(doc: dict[str, Any], keys: tuple[Key, ...]) -> Any:
    for k in keys:
        doc = doc[k]
    return doc


def names_field(err: ConfigError, path: str) -> bool:
    """True if ``err.path`` is ``path`` or one of its elements (``path[2]``, ``path[1][0]``)."""
    return err.path == path or err.path.startswith(path + "[")


def load_error(text: str | bytes) -> ConfigError:
    """The ConfigError that loading ``text`` raises; fails the test on success or on any other
    exception type (pytest.raises would let the other type through as an error anyway, but this
    says which promise broke)."""
    try:
        conf.loads(text)
    except ConfigError as err:
        assert err.message, "a ConfigError without a message"
        assert str(err).startswith(err.path), "the message must lead with the field path"
        return err
    except Exception as err:  # the promise under test: nothing else escapes
        pytest.fail(f"{type(err).__name__} escaped loads(): {err}")
    pytest.fail("an invalid document was accepted")


# ---------------------------------------------------------------------------------------------
# Strategies for bad values
# ---------------------------------------------------------------------------------------------

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12),
                    st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=12))
json_junk = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=20)
not_a_number = st.one_of(st.none(), st.booleans(), st.text(max_size=8),
                         st.lists(scalars, max_size=3), st.dictionaries(st.text(max_size=4),
                                                                         scalars, max_size=2))


def wrong_for(tp: Any, meta: dict[str, Any]) -> st.SearchStrategy[Any]:
    """Values that can never be valid for a field of type ``tp``."""
    origin = typing.get_origin(tp)
    if tp is float:
        return not_a_number
    if tp is int:
        return st.one_of(not_a_number, st.floats(allow_nan=False, allow_infinity=False).filter(
            lambda x: not x.is_integer()))
    if tp is bool:
        return st.one_of(st.none(), st.integers(), st.floats(allow_nan=False), st.text(),
                         st.lists(scalars, max_size=2))
    if tp is str:
        bad = st.one_of(st.none(), st.booleans(), st.integers(), st.lists(scalars, max_size=2),
                        st.integers(10_001, 10_050).map(lambda n: "x" * n))
        if meta.get("choices"):
            bad = st.one_of(bad, st.text(max_size=10).filter(lambda s: s not in meta["choices"]))
        return bad
    if origin is Literal:
        return st.one_of(st.text(max_size=10).filter(lambda s: s not in conf.REFERENCE_KINDS),
                         not_a_number)
    if dataclasses.is_dataclass(tp):  # an entry of a list of sections must be an object
        return st.one_of(st.none(), st.booleans(), st.integers(), st.text(max_size=5),
                         st.lists(scalars, max_size=3))
    if origin is tuple:
        args = typing.get_args(tp)
        item = args[0]
        n = meta.get("length") if args[-1] is Ellipsis else len(args)
        shapes: list[st.SearchStrategy[Any]] = [
            st.one_of(st.none(), st.booleans(), st.integers(), st.text(max_size=5),
                      st.dictionaries(st.text(max_size=3), scalars, max_size=2))]
        if n is not None:
            shapes.append(st.lists(st.just(1.0) if item in (int, float) else st.just([1.0] * 3),
                                   max_size=8).filter(lambda xs: len(xs) != n))
            shapes.append(st.tuples(st.integers(0, n - 1), wrong_for(item, {})).map(
                lambda iv: [iv[1] if j == iv[0] else (1 if item is int else
                            1.0 if item is float else [1.0, 2.0, 3.0]) for j in range(n)]))
        else:  # variable length: some element is wrong
            shapes.append(st.lists(wrong_for(item, {}), min_size=1, max_size=4))
        return st.one_of(*shapes)
    raise AssertionError(f"no strategy for {tp!r}")


@st.composite
def wrong_type_case(draw: st.DrawFn) -> tuple[dict[str, Any], Leaf]:
    i, leaf = draw(st.sampled_from(CATALOGUE))
    if leaf.keys == ("meta", "versions"):
        value = draw(st.one_of(st.none(), st.integers(), st.lists(scalars),
                               st.dictionaries(st.text(max_size=4), st.integers(), min_size=1,
                                               max_size=2)))
    else:
        value = draw(wrong_for(leaf.tp, leaf.meta))
    return put(BASE_DOCS[i], leaf.keys, value), leaf


def _outside(lo: float | None, hi: float | None, open_lo: bool, integer: bool
             ) -> st.SearchStrategy[float | int]:
    options: list[st.SearchStrategy[float | int]] = []
    if lo is not None:
        if integer:
            options.append(st.integers(int(lo) - 10**6, int(lo) - 1))
        else:
            below = st.floats(1e-6, 1e6).map(lambda u: lo - max(abs(lo), 1.0) * u)
            options.append(st.one_of(below, st.just(float(lo))) if open_lo else below)
    if hi is not None:
        if integer:
            options.append(st.integers(int(hi) + 1, int(hi) + 10**6))
        else:
            options.append(st.floats(1e-6, 1e6).map(lambda u: hi + max(abs(hi), 1.0) * u))
    return st.one_of(*options)


@st.composite
def out_of_range_case(draw: st.DrawFn) -> tuple[dict[str, Any], str]:
    i, leaf = draw(st.sampled_from(NUMERIC))
    m = leaf.meta
    if typing.get_origin(leaf.tp) is tuple:
        item = typing.get_args(leaf.tp)[0]
        value = list(get(BASE_DOCS[i], leaf.keys))
        j = draw(st.integers(0, len(value) - 1))
        value[j] = draw(_outside(m["lo"], m["hi"], m["open_lo"], item is int))
        return put(BASE_DOCS[i], leaf.keys, value), f"{leaf.path}[{j}]"
    value = draw(_outside(m["lo"], m["hi"], m["open_lo"], leaf.tp is int))
    return put(BASE_DOCS[i], leaf.keys, value), leaf.path


# ---------------------------------------------------------------------------------------------
# Invalid documents: one ConfigError naming the field, nothing else
# ---------------------------------------------------------------------------------------------


@FUZZ
@given(wrong_type_case())
def test_wrong_type_names_the_field(case: tuple[dict[str, Any], Leaf]) -> None:
    doc, leaf = case
    err = load_error(json.dumps(doc))
    if leaf.keys[-1] == "kind":  # another kind is checked before that kind's fields
        assert err.path == leaf.path
    else:
        assert names_field(err, leaf.path), (err.path, leaf.path)


@FUZZ
@given(out_of_range_case())
def test_out_of_range_names_the_field(case: tuple[dict[str, Any], str]) -> None:
    doc, path = case
    err = load_error(json.dumps(doc))
    assert err.path == path
    assert "must be" in err.message


@FUZZ
@given(st.sampled_from(CATALOGUE), st.sampled_from(["NaN", "Infinity", "-Infinity", "1e999",
                                                    "-1e400"]), st.data())
def test_nan_and_infinity_name_the_field(item: tuple[int, Leaf], literal: str,
                                         data: st.DataObject) -> None:
    i, leaf = item
    current = get(BASE_DOCS[i], leaf.keys)
    sentinel = "__NONFINITE__"
    if isinstance(current, list) and current and not isinstance(current[0], list):
        j = data.draw(st.integers(0, len(current) - 1))
        value: Any = [sentinel if k == j else v for k, v in enumerate(current)]
    else:
        value = sentinel
    text = json.dumps(put(BASE_DOCS[i], leaf.keys, value)).replace(f'"{sentinel}"', literal)
    err = load_error(text)
    assert names_field(err, leaf.path), (err.path, leaf.path)


@FUZZ
@given(st.sampled_from(SECTIONS), st.text(min_size=1, max_size=20), json_junk)
def test_unknown_key_names_itself(section: tuple[int, tuple[Key, ...], type], key: str,
                                  value: Any) -> None:
    i, keys, cls = section
    if key in {f.name for f in dataclasses.fields(cls)}:
        return
    doc = copy.deepcopy(BASE_DOCS[i])
    get(doc, keys)[key] = value
    err = load_error(json.dumps(doc))
    shown = key if key.isprintable() and len(key) <= 60 else repr(key[:60])  # quoted if odd
    assert err.path == dotted((*keys, shown))
    assert err.message.startswith("unknown key")


LIMIT_PAIRS = st.integers(0, 3)


@st.composite
def inconsistent_case(draw: st.DrawFn) -> tuple[dict[str, Any], str]:
    """Values each in range that contradict another field."""
    doc = copy.deepcopy(draw(st.sampled_from(BASE_DOCS)))
    kind = draw(st.sampled_from(["nc>np", "nu_min>=nu_max", "dnu_min>=0", "dnu_max<=0",
                                 "inner_dt", "omega", "repeat", "speeds", "points",
                                 "schedule order"]))
    i = draw(LIMIT_PAIRS)
    lim, ref = doc["limits"], doc["reference"]
    if kind == "schedule order":  # steps must come in increasing time
        times = sorted(draw(st.lists(st.floats(0.0, 100.0), min_size=2, max_size=5,
                                     unique=True)))
        j = draw(st.integers(1, len(times) - 1))
        times[j] = draw(st.floats(0.0, times[j - 1]))  # the first out of order
        doc["disturbance"]["schedule"] = [{"at": t} for t in times]
        return doc, f"disturbance.schedule[{j}].at"
    if kind == "nc>np":
        doc["mpc"]["np"] = draw(st.integers(1, 99))
        doc["mpc"]["nc"] = draw(st.integers(doc["mpc"]["np"] + 1, 100))
        return doc, "mpc.nc"
    if kind == "nu_min>=nu_max":
        hi = draw(st.floats(-50, 50))
        lim["nu_max"][i], lim["nu_min"][i] = hi, draw(st.floats(hi, 50))
        return doc, f"limits.nu_min[{i}]"
    if kind == "dnu_min>=0":
        lim["dnu_min"][i] = draw(st.floats(0, 50))
        return doc, f"limits.dnu_min[{i}]"
    if kind == "dnu_max<=0":
        lim["dnu_max"][i] = draw(st.floats(-50, 0))
        return doc, f"limits.dnu_max[{i}]"
    if kind == "inner_dt":
        doc["mpc"]["sample_time"] = 0.1
        doc["sim"]["inner_dt"] = draw(st.sampled_from([0.03, 0.07, 0.011, 0.15, 0.099]))
        return doc, "sim.inner_dt"
    if kind == "omega":
        doc["reference"] = {"kind": "spiral", "omega": draw(st.sampled_from([0.0, -0.0]))}
        return doc, "reference.omega"
    points = draw(st.lists(st.tuples(*[st.integers(-5, 5)] * 3).map(list), min_size=2,
                           max_size=6, unique_by=tuple))
    doc["reference"] = ref = {"kind": "waypoints", "points": points, "speeds": [0.5]}
    if kind == "repeat":
        j = draw(st.integers(1, len(points)))
        ref["points"] = [*points[:j], points[j - 1], *points[j:]]
        return doc, f"reference.points[{j}]"
    if kind == "speeds":
        n_seg = len(points) - 1
        n = draw(st.integers(2, 8).filter(lambda k: k != n_seg))
        ref["speeds"] = [0.5] * n
        return doc, "reference.speeds"
    ref["points"] = points[:draw(st.integers(0, 1))]
    return doc, "reference.points"


@FUZZ
@given(inconsistent_case())
def test_inconsistent_values_name_the_field(case: tuple[dict[str, Any], str]) -> None:
    doc, path = case
    assert load_error(json.dumps(doc)).path == path


@settings(FUZZ, max_examples=25)
@given(st.sampled_from([(i, leaf) for i, leaf in CATALOGUE
                        if typing.get_origin(leaf.tp) is tuple and leaf.keys[-1] != "versions"]),
       st.integers(conf.MAX_LIST_LENGTH + 1, 20_000))
def test_huge_arrays_are_refused_by_length(item: tuple[int, Leaf], n: int) -> None:
    i, leaf = item
    err = load_error(json.dumps(put(BASE_DOCS[i], leaf.keys, [0] * n)))
    assert err.path == leaf.path
    assert "too long" in err.message


@settings(FUZZ, max_examples=40)
@given(st.sampled_from(CATALOGUE),
       st.integers(2, 30_000), st.sampled_from(["[", '{"a":']))
@example((0, Leaf(("mpc", "q"), Any, {})), 980, "[")
def test_deeply_nested_junk_is_a_config_error(item: tuple[int, Leaf], depth: int,
                                              opener: str) -> None:
    i, leaf = item
    closer = "]" if opener == "[" else "}"
    inner = opener * depth + ("1" if opener != "[" else "") + closer * depth
    text = json.dumps(put(BASE_DOCS[i], leaf.keys, "__DEEP__")).replace('"__DEEP__"', inner)
    err = load_error(text)
    if len(text) > conf.MAX_DOCUMENT_BYTES:
        assert err.path == "" and "too large" in err.message
    elif err.path:  # parsed, then refused where it sits
        assert names_field(err, leaf.path), (err.path, leaf.path)
    else:
        assert "nested too deeply" in err.message


@FUZZ
@given(st.sampled_from(range(len(BASE_DOCS))), st.data())
def test_malformed_json_is_a_document_error(i: int, data: st.DataObject) -> None:
    text = conf.dumps(conf.from_dict(conf.RunConfig, BASE_DOCS[i]))
    how = data.draw(st.sampled_from(["truncate", "delete", "insert", "replace"]))
    a = data.draw(st.integers(0, len(text) - 1))
    b = data.draw(st.integers(a, min(len(text), a + 20)))
    junk = data.draw(st.text(alphabet='{}[]:,"\\ etnaflsu0123456789.-+eE\x00\n', min_size=1,
                             max_size=8))
    mutated = {"truncate": text[:a], "delete": text[:a] + text[b:],
               "insert": text[:a] + junk + text[a:],
               "replace": text[:a] + junk + text[b:]}[how]
    try:
        conf.loads(mutated)  # a mutation can still be a valid (or differently invalid) document
    except ConfigError as err:
        if err.message.startswith("malformed JSON"):
            assert err.path == ""
            assert "line" in err.message and "column" in err.message
    except Exception as err:
        pytest.fail(f"{type(err).__name__} escaped loads(): {err}")


@FUZZ
@given(st.one_of(st.binary(max_size=300), st.text(max_size=300)))
@example(b"\xff\xfe{}")
@example(b'{"name": "\xc3"}')
@example("\ufeff{}")
@example("")
@example("[]")
@example("null")
@example("1e999")
def test_arbitrary_bytes_never_escape_as_another_exception(raw: bytes | str) -> None:
    try:
        cfg = conf.loads(raw)
    except ConfigError:
        return
    except Exception as err:
        pytest.fail(f"{type(err).__name__} escaped loads(): {err}")
    assert conf.loads(conf.dumps(cfg)) == cfg  # only "{}" and the like get here


@settings(FUZZ, max_examples=300)
@given(st.sampled_from(range(len(BASE_DOCS))), st.data(), json_junk)
def test_junk_anywhere_is_valid_or_a_field_error(i: int, data: st.DataObject,
                                                 value: Any) -> None:
    doc = BASE_DOCS[i]
    keys = data.draw(st.sampled_from([leaf.keys for leaf in leaves(doc)]
                                     + [k for j, k, _cls in SECTIONS if k and j == i]))
    try:
        cfg = conf.loads(json.dumps(put(doc, keys, value)))
    except ConfigError as err:
        # The document is still an object, so whatever is wrong is some field's fault.
        assert err.path, f"no field named for a bad value at {'.'.join(keys)}: {err}"
        assert err.path.split(".")[0].split("[")[0] == keys[0]
        return
    except Exception as err:
        pytest.fail(f"{type(err).__name__} escaped loads(): {err}")
    assert conf.loads(conf.dumps(cfg)) == cfg


def test_document_size_limit_is_exact() -> None:
    body = '{"name": "x"}'
    padded = body + " " * (conf.MAX_DOCUMENT_BYTES - len(body))
    assert conf.loads(padded.encode()).name == "x"  # exactly at the limit: accepted
    err = load_error((padded + " ").encode())
    assert err.path == "" and "too large" in err.message


@settings(FUZZ, max_examples=60)
@given(st.sampled_from(CATALOGUE), st.data())
def test_with_values_errors_name_the_field(item: tuple[int, Leaf], data: st.DataObject) -> None:
    """The dashboard and ``--set`` go through ``with_values``: same promise, dotted paths."""
    i, leaf = item
    if leaf.keys[-1] in ("kind", "versions") or leaf.in_list:
        return  # with_values sets a list of sections as a whole (tested in test_plant_events)
    cfg = conf.from_dict(conf.RunConfig, BASE_DOCS[i])
    value = data.draw(wrong_for(leaf.tp, leaf.meta))
    with pytest.raises(ConfigError) as info:
        conf.with_values(cfg, {leaf.path: value})
    assert names_field(info.value, leaf.path)


# ---------------------------------------------------------------------------------------------
# The CLI: exit 2 and one line naming the field, never a traceback
# ---------------------------------------------------------------------------------------------


def _bad_doc() -> st.SearchStrategy[tuple[str, str]]:
    """(document text, the field path its error must name)."""
    return st.one_of(
        wrong_type_case().map(lambda c: (json.dumps(c[0]), c[1].path)),
        out_of_range_case().map(lambda c: (json.dumps(c[0]), c[1])),
        inconsistent_case().map(lambda c: (json.dumps(c[0]), c[1])),
    )


@settings(FUZZ, max_examples=60)
@given(_bad_doc())
def test_cli_rejects_bad_documents_with_exit_2(case: tuple[str, str]) -> None:
    text, path = case
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "bad.json"
        f.write_text(text, encoding="utf-8")
        out = Path(tmp) / "out.json"
        code, stdout, stderr = run_cli(["run", str(f), "--json", str(out)])
        assert not out.exists(), "nothing is written for a rejected config"
    assert code == cli.EXIT_BAD_INPUT
    assert stdout == ""
    assert "Traceback" not in stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert f": {path}" in lines[0]


@settings(FUZZ, max_examples=60)
@given(st.sampled_from([leaf for i, leaf in CATALOGUE if i == 0 and leaf.keys[-1]
                        not in ("kind", "versions")]), st.data())
def test_cli_rejects_bad_set_with_exit_2(leaf: Leaf, data: st.DataObject) -> None:
    value = data.draw(wrong_for(leaf.tp, leaf.meta))
    raw = value if isinstance(value, str) and not _is_json(value) else json.dumps(value)
    if "\n" in raw or "\r" in raw:
        return  # a real shell argument; argparse passes it through unchanged anyway
    code, stdout, stderr = run_cli(["run", str(PRESETS[0]), f"--set={leaf.path}={raw}"])
    assert code == cli.EXIT_BAD_INPUT, stderr
    assert stdout == "" and "Traceback" not in stderr
    assert len(stderr.splitlines()) == 1 and leaf.path in stderr


def _is_json(text: str) -> bool:
    try:
        json.loads(text)
    except ValueError:
        return False
    return True


@settings(FUZZ, max_examples=40)
@given(st.text(st.characters(categories=["L", "N", "P", "S", "Zs"]), max_size=30))
@example("mpc.np")
@example("=3")
@example("mpc.nope=1")
@example("mpc.q[7]=1")
@example("mpc.q[x]=1")
@example("nosuch.section.deep=1")
def test_cli_rejects_malformed_set_with_exit_2(text: str) -> None:
    try:
        path, value = conf.parse_assignment(text)
        conf.with_values(conf.RunConfig(), {path: value})
    except ConfigError:
        pass
    else:
        return  # a valid assignment, e.g. "name=x"
    code, _, stderr = run_cli(["run", str(PRESETS[0]), f"--set={text}"])
    assert code == cli.EXIT_BAD_INPUT
    assert "Traceback" not in stderr and len(stderr.splitlines()) == 1


# ---------------------------------------------------------------------------------------------
# The dashboard's import path
# ---------------------------------------------------------------------------------------------


@settings(FUZZ, max_examples=80)
@given(st.one_of(_bad_doc().map(lambda c: (c[0].encode(), c[1])),
                 st.binary(max_size=200).map(lambda b: (b, None))))
def test_dashboard_import_raises_only_config_errors(case: tuple[bytes, str | None]) -> None:
    content, path = case
    try:
        cfg = dash_files.import_bytes(content)
    except ConfigError as err:
        if path is not None:
            assert names_field(err, path)
        return
    except Exception as err:
        pytest.fail(f"{type(err).__name__} escaped import_bytes(): {err}")
    assert path is None and cfg == conf.loads(content)


def test_dashboard_import_refuses_oversized_files() -> None:
    body = b'{"name": "x"}'
    assert dash_files.import_bytes(body + b" " * (dash_files.MAX_UPLOAD_BYTES - len(body))
                                   ).name == "x"
    with pytest.raises(ConfigError) as info:
        dash_files.import_bytes(body + b" " * (dash_files.MAX_UPLOAD_BYTES + 1))
    assert info.value.path == "" and "too large" in info.value.message


# ---------------------------------------------------------------------------------------------
# Valid documents: extreme but legal configs run to the end
# ---------------------------------------------------------------------------------------------


def logu(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Log-uniform floats in [lo, hi] (hits tiny and huge weights alike)."""
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: min(hi, max(lo, 10.0**e)))


def vec(s: st.SearchStrategy[Any], n: int = 4) -> st.SearchStrategy[tuple[Any, ...]]:
    return st.tuples(*[s] * n)


REFERENCES = st.one_of(
    st.builds(lambda r, w, c: {"kind": "spiral", "radius": r, "omega": w, "climb_rate": c},
              logu(0.05, 50.0), st.floats(0.05, 2.0) | st.floats(-2.0, -0.05),
              st.floats(-1.0, 1.0)),
    st.builds(lambda pts, v: {"kind": "waypoints", "points": pts, "speeds": [v]},
              st.lists(st.tuples(*[st.integers(-20, 20)] * 3), min_size=2, max_size=6,
                       unique=True).map(lambda pts: [list(p) for p in pts]),
              logu(0.05, 3.0)),
    st.builds(lambda n, sp: {"kind": "lawnmower", "lanes": n, "speed": sp},
              st.integers(1, 6), logu(0.05, 2.0)),
)


# Faults within the first seconds (the runs are 2-5 s), any thruster, dead to healthy.
FAULTS = st.builds(
    lambda health, events, aware: {"efficiency": health, "events": events, "aware": aware},
    vec(st.one_of(st.just(1.0), st.floats(0.0, 1.0)), 5),
    st.lists(st.builds(lambda n, t, e: {"thruster": n, "at": t, "efficiency": e},
                       st.integers(1, 5), st.floats(0.0, 4.0), st.floats(0.0, 1.0)),
             max_size=3),
    st.booleans())
SCHEDULES = st.lists(st.builds(
    lambda t, c, tau, ramp: {"at": t, "current": c, "tau": tau, "ramp_s": ramp},
    st.floats(0.0, 4.0), vec(st.floats(-1.0, 1.0), 3), vec(st.floats(-50.0, 50.0)),
    st.one_of(st.just(0.0), st.floats(0.0, 3.0))),
    max_size=3, unique_by=lambda s: s["at"]).map(lambda xs: sorted(xs, key=lambda s: s["at"]))


@st.composite
def legal_config(draw: st.DrawFn, wild: bool = False) -> conf.RunConfig:
    """A legal config; ``wild`` spans the whole legal range of the plant and gains too."""
    T = draw(st.sampled_from([0.02, 0.05, 0.1, 0.2, 0.5]))
    inner = draw(st.sampled_from([d for d in (0.005, 0.01, 0.02, 0.05)
                                  if d <= T and abs(T / d - round(T / d)) < 1e-9]))
    n_p = draw(st.integers(1, 60))
    n_c = draw(st.integers(1, min(n_p, 30)))
    nu_max = draw(vec(logu(1e-3, 50.0)))
    nu_min = tuple(-x for x in draw(vec(logu(1e-3, 50.0))))
    # A plausible starting speed, inside or outside the limits (the MPC then ramps back).
    nu0 = draw(vec(st.floats(-1.0, 1.0)))
    weight = st.one_of(st.just(0.0), logu(1e-6, 1e8))
    v: dict[str, Any] = {
        "controller": "mpc-smc", "reference": draw(REFERENCES),
        "mpc": {"np": n_p, "nc": n_c, "sample_time": T, "q": draw(vec(weight)),
                "r": draw(vec(logu(1e-9, 1e8)))},
        "limits": {"nu_max": nu_max, "nu_min": nu_min,
                   "dnu_max": draw(vec(logu(1e-4, 50.0))),
                   "dnu_min": tuple(-x for x in draw(vec(logu(1e-4, 50.0))))},
        "initial_state": {"eta": draw(vec(st.floats(-20, 20))), "nu": nu0},
        "disturbance": {"current": draw(vec(st.floats(-5.0, 5.0), 3)),
                        "mass_mismatch": draw(st.floats(-0.5, 0.5)),
                        "damping_mismatch": draw(st.floats(-0.5, 0.5)),
                        "tau": draw(vec(st.floats(-100.0, 100.0))),
                        "noise_eta_std": draw(vec(st.floats(0.0, 0.05))),
                        "noise_nu_std": draw(vec(st.floats(0.0, 0.05)))},
        "smc": {"lam": draw(vec(logu(0.01, 50.0))), "k": draw(vec(logu(1e-3, 2e3))),
                "gamma": draw(vec(st.one_of(st.just(0.0), logu(1e-3, 1e3)))),
                "command_hold": draw(st.sampled_from(["ramp", "step"])),
                "feedforward": draw(st.booleans())},
        "sim": {"duration": draw(st.floats(2.0, 5.0)), "inner_dt": inner,
                "seed": draw(st.integers(0, 2**32 - 1))},
        "thrusters": {"allocation": draw(st.sampled_from(conf.ALLOCATIONS)),
                      "allocation_weights": draw(vec(logu(0.01, 100.0)))},
        "faults": draw(FAULTS),
    }
    v["disturbance"]["schedule"] = draw(SCHEDULES)
    if wild:
        v["vehicle"] = {"mass": draw(logu(1.0, 1e5)), "iz": draw(logu(0.01, 1e5)),
                        "added_mass": draw(vec(st.floats(-1e5, 0.0))),
                        "linear_damping": draw(vec(st.one_of(st.just(0.0), logu(1e-3, 1e5)))),
                        "quadratic_damping": draw(vec(st.one_of(st.just(0.0),
                                                                logu(1e-3, 1e5))))}
        v["thrusters"].update({"f_max": draw(logu(0.1, 1e5)), "saturate": draw(st.booleans()),
                               "alpha_deg": draw(st.floats(5.0, 85.0))})
        v["smc"]["k"] = draw(vec(st.one_of(st.just(0.0), logu(1e-3, 1e7))))
        v["smc"]["gamma"] = draw(vec(st.one_of(st.just(0.0), logu(1e-3, 1e7))))
        v["disturbance"]["tau"] = draw(vec(st.floats(-1e4, 1e4)))
        v["disturbance"]["mass_mismatch"] = draw(st.floats(-0.9, 1.0))
        v["disturbance"]["damping_mismatch"] = draw(st.floats(-0.9, 1.0))
        v["disturbance"]["noise_nu_std"] = draw(vec(st.floats(0.0, 10.0)))
        v["initial_state"]["nu"] = draw(vec(st.floats(-20.0, 20.0)))
    return conf.from_dict(conf.RunConfig, json.loads(json.dumps(v)))


FINITE_FIELDS = ("eta", "nu", "eta_d", "nu_d", "nu_cmd", "dnu_cmd", "tau", "thrust", "s",
                 "tau_est")


def record_is_finite(rec: Any) -> bool:
    arrays = [getattr(rec, name) for name in FINITE_FIELDS]
    if rec.predicted is not None:
        arrays.append(rec.predicted)
    return all(np.isfinite(a).all() for a in arrays) and math.isfinite(rec.solve_time_s)


def expected_steps(cfg: conf.RunConfig) -> int:
    """Control periods a full run takes (the simulator's own time arithmetic)."""
    period, k = cfg.inner_steps * cfg.sim.inner_dt, 0
    while k * period < cfg.sim.duration - 1e-9:
        k += 1
    return k


EXTREMES = {
    "Np=Nc=1": {"mpc.np": 1, "mpc.nc": 1},
    "Np=60": {"mpc.np": 60, "mpc.nc": 30},
    "Np=Nc=60": {"mpc.np": 60, "mpc.nc": 60},
    "tiny weights": {"mpc.q": [1e-8] * 4, "mpc.r": [1e-9] * 4},
    "huge weights": {"mpc.q": [1e8] * 4, "mpc.r": [1e8] * 4},
    "q huge, r tiny": {"mpc.q": [1e8] * 4, "mpc.r": [1e-9] * 4},
    "q zero": {"mpc.q": [0.0] * 4},
    "limits near zero": {"limits.nu_min": [-1e-3] * 4, "limits.nu_max": [1e-3] * 4,
                         "limits.dnu_min": [-1e-4] * 4, "limits.dnu_max": [1e-4] * 4},
    "strong current": {"disturbance.current": [5.0, -5.0, 2.0]},
    "50% mismatch": {"disturbance.mass_mismatch": 0.5, "disturbance.damping_mismatch": -0.5},
    "-50% mismatch": {"disturbance.mass_mismatch": -0.5, "disturbance.damping_mismatch": 0.5},
    "step hold, no feedforward": {"smc.command_hold": "step", "smc.feedforward": False},
    "long period": {"mpc.sample_time": 2.0, "sim.inner_dt": 0.01, "mpc.np": 3, "mpc.nc": 2},
    "short period": {"mpc.sample_time": 0.005, "sim.inner_dt": 0.005},
}


@pytest.mark.parametrize("preset", PRESETS, ids=lambda p: p.stem)
@pytest.mark.parametrize("name", list(EXTREMES))
def test_extreme_legal_configs_run_clean(preset: Path, name: str) -> None:
    cfg = conf.with_values(conf.load(str(preset)), {**EXTREMES[name], "sim.duration": 2.0})
    sim = Simulation(cfg)
    records = sim.run()
    assert not sim.diverged, f"{name} diverged at t = {sim.t:.2f} s"
    assert len(records) == expected_steps(cfg)
    assert all(record_is_finite(r) for r in records)
    assert metrics(records, cfg)["cmd_limit_violations"] == 0


@SIMS
@given(legal_config())
def test_legal_configs_run_to_the_end_within_limits(cfg: conf.RunConfig) -> None:
    assert conf.loads(conf.dumps(cfg)) == cfg
    sim = Simulation(cfg)
    records = sim.run()
    assert not sim.diverged, f"a plausible legal config diverged at t = {sim.t:.2f} s"
    assert len(records) == expected_steps(cfg)
    assert all(record_is_finite(r) for r in records)
    m = metrics(records, cfg)
    assert m["cmd_limit_violations"] == 0
    assert m["solver_failures"] == sum(r.status.startswith("fallback") for r in records)
    if m["solver_failures"]:
        event("solver fallback used")


# Legal configs an explicit RK4 step cannot survive (damping / mass x inner_dt far above 2.8).
STIFF = conf.with_values(conf.RunConfig(), {
    "vehicle.mass": 1.0, "vehicle.added_mass": [0.0] * 4, "vehicle.linear_damping": [1e5] * 4,
    "sim.inner_dt": 0.05, "sim.duration": 2.0})
FAST_START = conf.with_values(conf.RunConfig(), {
    "vehicle.quadratic_damping": [1e5] * 4, "initial_state.nu": [20.0, -20.0, 20.0, 20.0],
    "sim.inner_dt": 0.1, "mpc.sample_time": 0.1, "sim.duration": 2.0})


@settings(SIMS, max_examples=100)
@given(legal_config(wild=True))
@example(STIFF)
@example(FAST_START)
def test_any_legal_config_finishes_or_stops_as_diverged(cfg: conf.RunConfig) -> None:
    """Across the whole legal range the plant can blow up (a stiff, barely damped or
    unsaturated vehicle); that must end the run with status "diverged", never an exception."""
    sim = Simulation(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # see test_faults: overflow warnings
        records = sim.run()
    assert records
    event("diverged" if sim.diverged else "ran to the end")
    if any(r.status.startswith("fallback") for r in records):
        event("solver fallback used")
    if sim.diverged:
        assert records[-1].status == "diverged"
        assert all(r.status != "diverged" for r in records[:-1])
        with pytest.raises(DivergedError):
            sim.step()
        ok = records[:-1]
    else:
        assert len(records) == expected_steps(cfg)
        ok = records
    assert all(np.isfinite(np.concatenate([r.eta, r.nu])).all() for r in ok)
    if ok:
        with warnings.catch_warnings():  # norms of huge (finite) states on the way up overflow
            warnings.simplefilter("ignore", RuntimeWarning)
            assert metrics(ok, cfg)["cmd_limit_violations"] == 0


@settings(SIMS, max_examples=20)
@given(legal_config())
def test_cli_runs_legal_configs_and_writes_strictly_parsable_csv(cfg: conf.RunConfig) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        f, out_json, out_csv = (Path(tmp) / n for n in ("cfg.json", "m.json", "r.csv"))
        f.write_text(conf.dumps(cfg), encoding="utf-8")
        code, stdout, stderr = run_cli(["run", str(f), "--json", str(out_json),
                                        "--csv", str(out_csv)])
        assert code == 0, stderr
        doc = json.loads(out_json.read_text(encoding="utf-8"))
        rows = out_csv.read_text(encoding="utf-8").splitlines()
        assert sorted(p.name for p in Path(tmp).iterdir()) == ["cfg.json", "m.json", "r.csv"]
    assert conf.from_dict(conf.RunConfig, doc["config"]) == cfg
    assert doc["metrics"]["cmd_limit_violations"] == 0
    assert len(rows) == expected_steps(cfg) + 1
    assert stdout.startswith(f"{cfg.name or f}: mpc-smc")


# ---------------------------------------------------------------------------------------------
# Regressions: loader and CLI bugs this fuzzing found (fixed; see docs/reliability.md)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("text", "path"), [
    ('{"mpc": {"np": 1' + "0" * 5000 + "}}", ""),  # more digits than Python parses: the parser
    ('{"vehicle": {"mass": 1' + "0" * 400 + "}}", "vehicle.mass"),  # an int beyond float
], ids=["5000 digits", "int beyond float"])
def test_huge_integers_are_config_errors(text: str, path: str) -> None:
    assert load_error(text).path == path


@pytest.mark.parametrize("kind", ["[1]", "{}", "1", "null", "true"])
def test_non_string_reference_kind_is_a_config_error(kind: str) -> None:
    assert load_error('{"reference": {"kind": ' + kind + "}}").path == "reference.kind"


def test_duplicate_key_names_its_section() -> None:
    assert load_error('{"mpc": {"np": 3, "np": 4}}').path == "mpc.np"
    assert load_error('{"name": "a", "name": "b"}').path == "name"


@pytest.mark.parametrize("raw", ["[" * 100_000, "1" * 5000], ids=["deep", "digits"])
def test_cli_set_with_pathological_json_exits_2(raw: str) -> None:
    # Not JSON, so taken as a bare word: a string, which mpc.np (an integer) refuses.
    code, _, stderr = run_cli(["run", str(PRESETS[0]), f"--set=mpc.np={raw}"])
    assert code == cli.EXIT_BAD_INPUT and "Traceback" not in stderr
    assert len(stderr.splitlines()) == 1 and "mpc.np" in stderr


def test_unknown_key_with_control_characters_prints_one_line(tmp_path: Path) -> None:
    f = tmp_path / "bad.json"
    f.write_text(json.dumps({"mpc": {"np\n\x1b[2Jx": 1}}), encoding="utf-8")
    code, _, stderr = run_cli(["run", str(f)])
    assert code == cli.EXIT_BAD_INPUT
    assert len(stderr.splitlines()) == 1 and "\x1b" not in stderr and "mpc." in stderr


def test_cli_json_output_is_strict_json(tmp_path: Path) -> None:
    out = tmp_path / "m.json"
    cfg = conf.with_values(conf.load(str(PRESETS[0])), {"sim.duration": 3.0})
    f = tmp_path / "cfg.json"
    f.write_text(conf.dumps(cfg), encoding="utf-8")
    assert run_cli(["run", str(f), "--json", str(out)])[0] == 0

    def refuse(name: str) -> float:
        raise ValueError(f"{name} is not JSON")

    doc = json.loads(out.read_text(encoding="utf-8"), parse_constant=refuse)
    assert doc["metrics"]["rms_position_error_after_5s_m"] is None  # a 3 s run has no "after 5 s"


def test_strings_must_be_encodable_text() -> None:
    assert load_error('{"name": "\\ud800"}').path == "name"
    assert load_error('{"meta": {"preset": "a\\udfffb"}}').path == "meta.preset"
